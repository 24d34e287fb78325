"""``dynaroute bench``: time the co-simulation loop, libsumo against traci in one run.

Each backend gets one warm-up run and ``repeat`` timed runs of the same
scenario; medians are reported with min and max, because the machine may be
shared and noisy. Per-step times are split into communication (link graph,
beacons), our control (controllers, manoeuvre, recording), sending the speed /
lane commands, SUMO's step, and reading the states back (subscriptions). The
link graph is also timed alone on a synthetic highway of 8 to 400 vehicles.
"""

from __future__ import annotations

import dataclasses
import json
import os
import statistics
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from dynaroute_sumo.comm.linkgraph import EDGE_ATTRIBUTES, Nodes, build_link_graph
from dynaroute_sumo.config import (
    ChannelConfig,
    ConfigError,
    deep_merge,
    load_scenario,
    require_numba,
)
from dynaroute_sumo.sim.cosim import STEP_BLOCKS, RunData, run
from dynaroute_sumo.sim.results import versions
from dynaroute_sumo.sumo import build_network
from dynaroute_sumo.sumo.routes import write_routes
from dynaroute_sumo.vehicles.platoon import Roster

BACKENDS = ("libsumo", "traci")


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def one_run(config, net: Path, backend: str = "libsumo", progress=None) -> RunData:
    """One run of ``config`` on ``net`` with its routes in a temporary folder (``progress``:
    :func:`~dynaroute_sumo.sim.cosim.run`'s, called with the steps done)."""
    with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
        routes = write_routes(Path(tmp) / "routes.rou.xml", config, Roster.from_config(config))
        return run(config, net, routes, backend=backend, progress=progress)


GRAPH_SIZES = (8, 50, 100, 200, 400)


def highway_nodes(n: int, headway_m: float = 30.0, rsu_spacing_m: float = 800.0,
                  seed: int = 0) -> Nodes:
    """``n`` vehicles on a two-lane road, ``headway_m`` apart per lane (33 veh/km/lane),
    speeds 18-30 m/s, RSUs every ``rsu_spacing_m``: the link-graph benchmark's layout."""
    rng = np.random.default_rng(seed)
    lane = np.arange(n) % 2
    x = (np.arange(n) // 2) * headway_m + rng.uniform(-3.0, 3.0, n)
    rsu_x = np.arange(0.0, x.max() + rsu_spacing_m, rsu_spacing_m)
    pos = np.vstack([np.column_stack([x, np.where(lane == 0, -4.8, -1.6)]),
                     np.column_stack([rsu_x, np.full(len(rsu_x), 15.0)])])
    vel = np.vstack([np.column_stack([rng.uniform(18.0, 30.0, n), np.zeros(n)]),
                     np.zeros((len(rsu_x), 2))])
    m = len(pos)
    return Nodes(tuple(f"n{i}" for i in range(m)), pos, vel,
                 np.concatenate([lane, np.full(len(rsu_x), -1)]), np.full(m, ""),
                 np.zeros(m, dtype=int), n)


def link_graph_scaling(channel: ChannelConfig, repeat: int) -> dict:
    """Time of building the link graph (every edge array, then the networkx view) vs
    vehicles."""
    out = {}
    for n in GRAPH_SIZES:
        nodes = highway_nodes(n)
        arrays, view = [], []
        for _ in range(repeat + 1):  # the first is a warm-up
            t0 = time.perf_counter()
            links = build_link_graph(nodes, channel, 30.0)
            for name in ("src", "dst", "v2i", *EDGE_ATTRIBUTES):  # computed when first read
                getattr(links, name)
            t1 = time.perf_counter()
            _ = links.graph
            t2 = time.perf_counter()
            arrays.append(1e3 * (t1 - t0))
            view.append(1e3 * (t2 - t1))
        arrays, view = arrays[1:], view[1:]
        out[str(n)] = {"edges": links.n_edges, "arrays_ms": _stats(arrays),
                       "networkx_ms": _stats(view),
                       "total_ms": _stats([a + b for a, b in zip(arrays, view, strict=True)])}
    return out


def _osqp_problem(h, a, lbx, ubx) -> tuple:
    """An OSQP problem for QPs in BatchedQP's layout (h[f] = H_f, a[f] = A_f'), with the
    input bounds as rows: min 1/2 U'HU + g'U, [lbx; lba] <= [I; A] U <= [ubx; uba]."""
    import osqp
    import scipy.sparse as sp

    blocks_p = [sp.csc_matrix(np.triu(hf)) for hf in h]
    blocks_a = [sp.csc_matrix(np.vstack([np.eye(len(hf)), af.T])) for hf, af in zip(h, a,
                                                                                     strict=True)]
    P, A = sp.block_diag(blocks_p, format="csc"), sp.block_diag(blocks_a, format="csc")
    solver = osqp.OSQP()
    m = A.shape[0]
    solver.setup(P, np.zeros(P.shape[0]), A, -np.full(m, 1e20), np.full(m, 1e20),
                 verbose=False, eps_abs=1e-5, eps_rel=1e-5, warm_starting=True,
                 polishing=False, max_iter=4000)
    return solver, A, P


def dmpc_solvers(config, net: Path, steps: int = 150) -> dict:
    """The DMPC's QPs of a straight-road run, solved by DAQP (batched, as the controller
    does), by OSQP one problem per follower and by OSQP in one block-diagonal problem:
    median time per step for all followers, and the largest |u(0)| difference to DAQP."""

    from dynaroute_sumo.control.dmpc import BatchedQP, DmpcController

    short = dataclasses.replace(config, simulation=dataclasses.replace(
        config.simulation, duration_s=steps * config.simulation.step_s))
    controller = DmpcController(short)
    controller.recorded = []
    with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
        routes = write_routes(Path(tmp) / "r.rou.xml", short, Roster.from_config(short))
        run(short, net, routes, controller=controller)
    # A lane merge turns a leader into a follower part-way: the batch and OSQP's
    # sparsity are built for one follower count, so time the steps of the most
    # common one and report how many were left out.
    shapes = [tuple(sorted((k, np.shape(v)) for k, v in qp.items()))
              for qp in controller.recorded]
    common = Counter(shapes).most_common(1)[0][0]
    problems = [qp for qp, sh in zip(controller.recorded, shapes, strict=True) if sh == common]
    skipped = len(controller.recorded) - len(problems)
    nf, T = problems[0]["g"].shape
    batch = BatchedQP(T, problems[0]["lba"].shape[1], nf)
    daqp_ms, daqp_u = [], []
    for qp in problems:
        for name, value in qp.items():
            batch.inputs[name][:] = value
        t0 = time.perf_counter()
        x = batch.solve()
        daqp_ms.append(1e3 * (time.perf_counter() - t0))
        daqp_u.append(x[:, 0])
    finite = lambda v: np.clip(v, -1e20, 1e20)  # noqa: E731
    first = problems[0]
    singles = [_osqp_problem(first["h"][f:f + 1], first["a"][f:f + 1], None, None)
               for f in range(nf)]
    block, block_a, block_p = _osqp_problem(first["h"], first["a"], None, None)
    single_ms, block_ms, single_err, block_err = [], [], [], []
    for qp, u_ref in zip(problems, daqp_u, strict=True):
        lower = np.concatenate([qp["lbx"], finite(qp["lba"])], axis=1)
        upper = np.concatenate([qp["ubx"], finite(qp["uba"])], axis=1)
        t0 = time.perf_counter()
        u0 = []
        for f, (solver, a_f, p_f) in enumerate(singles):
            data = sp_data(np.vstack([np.eye(T), qp["a"][f].T]), a_f)
            solver.update(q=qp["g"][f], l=lower[f], u=upper[f], Ax=data,
                          Px=sp_data(np.triu(qp["h"][f]), p_f))
            u0.append(solver.solve().x[0])
        single_ms.append(1e3 * (time.perf_counter() - t0))
        single_err.append(np.max(np.abs(np.array(u0) - u_ref)))
        t0 = time.perf_counter()
        dense = [np.vstack([np.eye(T), qp["a"][f].T]) for f in range(nf)]
        from scipy.linalg import block_diag

        block.update(q=qp["g"].ravel(), l=lower.ravel(), u=upper.ravel(),
                     Ax=sp_data(block_diag(*dense), block_a),
                     Px=sp_data(np.triu(block_diag(*qp["h"])), block_p))
        xb = block.solve().x.reshape(nf, T)
        block_ms.append(1e3 * (time.perf_counter() - t0))
        block_err.append(np.max(np.abs(xb[:, 0] - u_ref)))
    return {"followers": nf, "horizon": T, "steps": len(problems),
            "steps_other_follower_count": skipped,
            "daqp_batched_ms": _stats(daqp_ms),
            "osqp_per_follower_ms": _stats(single_ms),
            "osqp_block_diagonal_ms": _stats(block_ms),
            "osqp_per_follower_max_du0": float(np.max(single_err)),
            "osqp_block_diagonal_max_du0": float(np.max(block_err))}


def sp_data(dense: np.ndarray, pattern) -> np.ndarray:
    """Values of ``dense`` at the (fixed) sparsity pattern of the CSC matrix ``pattern``."""
    rows = pattern.indices
    cols = np.repeat(np.arange(pattern.shape[1]), np.diff(pattern.indptr))
    return dense[rows, cols]


def data_flow_runs(scenario_dir: Path, repeat: int) -> dict:
    """The straight road with data flows (every platoon vehicle sends 10 packets/s to the
    nearest RSU), per router: median real-time factor and comm time per step."""
    out = {}
    for router in ("dynaroute", "erp", "dmpc_routing", "gpsr"):
        config = load_scenario(scenario_dir, extra={"data": {"enabled": True,
                                                              "router": router}})
        net = build_network(config.directory, config.network)
        simulated = config.steps * config.simulation.step_s
        rtf, comm = [], []
        for _ in range(repeat):
            data = one_run(config, net, "libsumo")
            loop = float(sum(data.timings_ms.values()).sum()) / 1e3
            rtf.append(simulated / loop)
            comm.append(float(np.median(data.timings_ms["comm"])))
        out[router] = {"real_time_factor": _stats(rtf), "comm_ms": _stats(comm),
                       "packets": len(data.packets)}
    return out


RELAY_BENCH = ("none", "platoon", "platoon+rsu")


def relay_runs(scenario_dir: Path, repeat: int) -> dict:
    """The straight road (case 1, DMPC) per ``beacons.relay`` mode, the relay modes timed in
    turn within each repetition so that load on the machine falls on all alike: median
    real-time factor, comm per step and what the relays add to it (comm minus the
    single-hop comm of the same repetition), and the control copies sent per step."""
    configs = {relay: load_scenario(scenario_dir, extra={"beacons": {"relay": relay}})
               for relay in RELAY_BENCH}
    net = build_network(configs["none"].directory, configs["none"].network)
    simulated = configs["none"].steps * configs["none"].simulation.step_s
    rtf = {r: [] for r in RELAY_BENCH}
    comm = {r: [] for r in RELAY_BENCH}
    sent = {}
    one_run(configs["platoon+rsu"], net, "libsumo")  # warm-up
    for _ in range(repeat):
        for relay, config in configs.items():
            data = one_run(config, net, "libsumo")
            rtf[relay].append(simulated / (float(sum(data.timings_ms.values()).sum()) / 1e3))
            comm[relay].append(float(np.median(data.timings_ms["comm"])))
            control = data.routing_stats.get("control", {})
            sent[relay] = control.get("sent", 0) / (config.steps + 1)
    return {relay: {"real_time_factor": _stats(rtf[relay]), "comm_ms": _stats(comm[relay]),
                    "relay_ms": _stats([c - b for c, b in zip(comm[relay], comm["none"],
                                                              strict=True)]),
                    "copies_per_step": sent[relay]} for relay in RELAY_BENCH}


def _print_relays(report: dict) -> None:
    print("straight road, case 1, beacons relayed (beacons.relay), median (min-max):")
    for relay, r in report["relays"].items():
        f, c, x = r["real_time_factor"], r["comm_ms"], r["relay_ms"]
        print(f"  {relay:12s} real-time factor {f['median']:5.1f}x ({f['min']:.1f}-"
              f"{f['max']:.1f}), comm {c['median']:.3f} ms/step, of which relays "
              f"{x['median']:.3f} ms, {r['copies_per_step']:.1f} copies/step")


# (algorithm, generations, population) per step; the first is the default [joint]
JOINT_SETTINGS = (("nsga3", 1, 56), ("nsga2", 1, 20), ("nsga2", 1, 56), ("nsga3", 3, 56))
# the default setting deciding only every this many steps (joint.period_steps), on the
# straight road and the multi-hop set-up (scripts/joint_period.py measures what it loses)
JOINT_PERIODS = (2,)
# the default setting with the follower model multiplied by BLAS (joint.products, opt-in:
# not the reference bits; scripts/joint_products.py measures what it changes)
JOINT_PRODUCTS = ("blas",)


def joint_extra(condition: dict, setting: dict | None = None) -> dict:
    """The overrides of the bench's joint rows (and ``scripts/profile_step.py``'s): 10 s
    of ``condition`` with data flows under the joint scheme with ``setting``."""
    return deep_merge(condition, {"simulation": {"duration_s": 10.0},
                                  "data": {"enabled": True},
                                  "joint": {"scheme": "joint", **(setting or {})}})


def joint_tradeoff(scenario_dir: Path) -> dict:
    """The joint scheme on 10 s of the straight road per (algorithm, generations,
    population), and with the default setting on experiment 1's multi-hop set-up (also
    with ``JOINT_PERIODS`` and ``JOINT_PRODUCTS``, on both roads): median step and
    optimiser time against the front it keeps and the Y it executes."""
    import pandas as pd

    from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS

    out = {}
    multihop = SCHEME_CONDITIONS["multihop"][1]
    runs = [(f"{a} {g}x{p}", {"algorithm": a, "generations": g, "population": p}, {})
            for a, g, p in JOINT_SETTINGS]
    runs.append(("multihop " + runs[0][0], runs[0][1], multihop))
    for period in JOINT_PERIODS:
        setting = {**runs[0][1], "period_steps": period}
        runs.append((f"{runs[0][0]} period {period}", setting, {}))
        runs.append((f"multihop {runs[0][0]} period {period}", setting, multihop))
    for products in JOINT_PRODUCTS:
        setting = {**runs[0][1], "products": products}
        runs.append((f"{runs[0][0]} {products}", setting, {}))
        runs.append((f"multihop {runs[0][0]} {products}", setting, multihop))
    for key, setting, condition in runs:
        config = load_scenario(scenario_dir, extra=joint_extra(condition, setting))
        net = build_network(config.directory, config.network)
        data = one_run(config, net, "libsumo")
        records = pd.DataFrame(data.scheme_records)
        step = sum(data.timings_ms.values())
        out[key] = {
            "step_ms_median": float(np.median(step)),
            "optimiser_ms_median": float(records["solve_ms"].median()),
            "front_size_median": float(records["front_size"].median()),
            "executed_Y_mean": float(records["Y"].mean()),
            "executed_J_mean": float(records["J"].mean()),
            "real_time_factor": config.steps * config.simulation.step_s
            / (float(step.sum()) / 1e3)}
    return out


# -- cost against size: sumo_scenarios/highway_scale, one process per point -------------

SCALE_SCENARIO = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "highway_scale"
SIZES = (8, 100, 200, 400, 1000)
# Simulated seconds per size: short at large sizes to keep the bench's total time
# reasonable (the per-step medians need tens of steps, not hundreds).
SIZE_DURATION_S = {8: 10.0, 100: 10.0, 200: 5.0, 400: 3.0, 1000: 2.0}
# Runs per size point in make bench (medians): one short run is at the machine's mercy.
SIZE_REPEAT = 3


def peak_rss_mb() -> float:
    """This process's peak resident memory [MB]: VmHWM of /proc/self/status where there is
    one (Linux), else ru_maxrss. On Linux ru_maxrss is not the process's own: a child
    started by fork and exec keeps its parent's resident size at the fork as a floor, so
    every child of a large parent reported the parent's size."""
    import resource

    try:
        with open("/proc/self/status") as status:
            for line in status:
                if line.startswith("VmHWM:"):
                    return float(line.split()[1]) / 1024.0
    except OSError:
        pass
    return resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0


def _size_point(scenario_dir: str, vehicles: int, data: bool, duration_s: float) -> dict:
    """One highway_scale run in this (fresh) process: real-time factor, per-block medians,
    peak memory of the process."""
    config = load_scenario(Path(scenario_dir), extra={
        "traffic": {"vehicles": vehicles}, "data": {"enabled": data},
        "simulation": {"duration_s": duration_s}})
    net = build_network(config.directory, config.network)
    result = one_run(config, net, "libsumo")
    step = sum(result.timings_ms.values())
    roster = Roster.from_config(config)
    return {"vehicles": vehicles, "data_flows": data, "duration_s": duration_s,
            "platoon_vehicles": len(roster.ids),
            "background_vehicles": result.background_vehicles,
            "background_not_inserted": result.background_not_inserted,
            "packets": len(result.packets),
            "real_time_factor": duration_s / (float(step.sum()) / 1e3),
            "step_ms": float(np.median(step)),
            "per_step_ms": {name: float(np.median(v)) for name, v in result.timings_ms.items()},
            "peak_rss_mb": peak_rss_mb()}


def size_scaling(scenario_dir: Path = SCALE_SCENARIO, sizes=SIZES, repeat: int = 1
                 ) -> list[dict]:
    """highway_scale at each size, without and with data flows, each run in a process of
    its own (peak memory only grows within a process); with ``repeat`` > 1 every point
    runs that many times, the rounds in turn, and a point keeps the medians of its runs
    (peak memory: the largest)."""
    import subprocess
    import sys

    keys = [(n, data) for n in sizes for data in (False, True)]
    runs: dict[tuple[int, bool], list[dict]] = {key: [] for key in keys}
    for _ in range(repeat):
        for n, data in keys:
            code = ("import json; from dynaroute_sumo.studies.bench import _size_point; "
                    f"print(json.dumps(_size_point({str(scenario_dir)!r}, {n}, {data}, "
                    f"{SIZE_DURATION_S[n]!r})))")
            proc = subprocess.run([sys.executable, "-c", code], check=True,
                                  capture_output=True, text=True)
            runs[n, data].append(json.loads(proc.stdout.strip().splitlines()[-1]))
    return [_median_point(runs[key]) for key in keys]


def _median_point(runs: list[dict]) -> dict:
    """One size point from its runs: the medians of the times, the largest peak memory."""
    point = dict(runs[0], runs=len(runs))
    for name in ("real_time_factor", "step_ms"):
        point[name] = float(np.median([r[name] for r in runs]))
    point["per_step_ms"] = {name: float(np.median([r["per_step_ms"][name] for r in runs]))
                            for name in runs[0]["per_step_ms"]}
    point["peak_rss_mb"] = max(r["peak_rss_mb"] for r in runs)
    return point


def load_text(load: tuple[float, ...] | None = None) -> str:
    """The load average (1, 5, 15 min; now unless given) as timings quote it: "1.0, 1.1, 1.2"."""
    return ", ".join(f"{x:.1f}" for x in (os.getloadavg() if load is None else load))


def overhead_markdown(report: dict) -> str:
    """docs/bench_overhead.md: the straight road's loop, our overhead over bare libsumo and
    the sweep throughput, from one ``make bench``, as a table."""
    load = load_text(report["load_average"])
    lib = report["backends"]["libsumo"]
    o, w = report["overhead"], report["sweep"]
    rtf, dmpc = lib["real_time_factor"], lib["dmpc_step_ms"]
    rows = [
        ("when, load average (1, 5, 15 min) at the end", f"{report['date']}, {load}"),
        (f"{report['scenario']}, {report['vehicles']} vehicles, DMPC + channel: real-time "
         f"factor, median (min-max) of {report['repeat']} runs",
         f"{rtf['median']:.0f}x ({rtf['min']:.0f}-{rtf['max']:.0f})"),
        *((f"  per step: {name.replace('_', ' ')}", f"{v['median']:.3f} ms")
          for name, v in lib["per_step_ms"].items()),
        *((("  of control: the DMPC step (set-up + DAQP)", f"{dmpc['median']:.3f} ms"),)
          if dmpc else ()),
        *(((f"the same with `[controller.dmpc] compiled = true`, alternating with it off "
            f"({report['repeat']} runs each): real-time factor; control, DMPC step per step",
            f"{k['compiled']['real_time_factor']['median']:.0f}x against "
            f"{k['numpy']['real_time_factor']['median']:.0f}x; "
            f"{k['compiled']['per_step_ms']['control']['median']:.3f} against "
            f"{k['numpy']['per_step_ms']['control']['median']:.3f} ms, "
            f"{k['compiled']['dmpc_step_ms']['median']:.3f} against "
            f"{k['numpy']['dmpc_step_ms']['median']:.3f} ms; records "
            f"{'bit-identical' if k['bit_identical'] else 'DIFFERENT'}"),)
          if (k := report.get("compiled")) else ()),
        (f"our loop against a bare libsumo loop (set the {o['vehicles']} speeds, step), "
         "same road, alternately in one process",
         f"{o['ours_loop_s']['median'] * 1e3:.0f} ms against "
         f"{o['bare_loop_s']['median'] * 1e3:.1f} ms: {o['ratio']['median']:.0f}x "
         f"({o['ratio']['min']:.0f}-{o['ratio']['max']:.0f})"),
        (f"sweep throughput: {w['runs']} runs of {w['simulated_s_per_run']:g} s (straight "
         f"road, DMPC and CACC) on {w['workers']} workers, start-up included",
         f"{w['runs_per_hour']:.0f} runs per hour ({w['wall_s']:.1f} s)"),
        *((("process start-up, median (min-max) of 5: `dynaroute --help`; `dynaroute run "
            f"{report['scenario']} --duration 1 --no-plots`",
            f"{u['help']['median']:.2f} s ({u['help']['min']:.2f}-{u['help']['max']:.2f}); "
            f"{u['run_1s']['median']:.2f} s ({u['run_1s']['min']:.2f}-"
            f"{u['run_1s']['max']:.2f})"),) if (u := report.get("startup")) else ())]
    lines = ["| measure | value |", "| --- | --- |"]
    lines += [f"| {name} | {value} |" for name, value in rows]
    return "\n".join(lines) + "\n"


def size_table_markdown(points: list[dict]) -> str:
    """The size table as markdown, one row per point."""
    lines = ["sumo_scenarios/highway_scale (`traffic.vehicles`; 10% of them in platoons of 5 "
             "under DMPC, the channel; data flows: DynaRoute routing from every platoon "
             "vehicle), each row the median of its runs (one process per run; the "
             "real-time factor is simulated time over the summed step times), per-step "
             "medians:", "",
             "| vehicles | platoon vehicles | data flows | simulated | real-time factor | "
             "step | step per vehicle | comm | control | SUMO step | read states | peak memory |",
             "| --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- | --- |"]
    for r in points:
        b = r["per_step_ms"]
        lines.append(
            f"| {r['vehicles']} | {r['platoon_vehicles']} | {'yes' if r['data_flows'] else 'no'}"
            f" | {r['duration_s']:g} s | {r['real_time_factor']:.2f}x | {r['step_ms']:.1f} ms"
            f" | {1e3 * r['step_ms'] / r['vehicles']:.0f} us | {b['comm']:.1f} ms"
            f" | {b['control']:.1f} ms | {b['sumo_step']:.1f} ms"
            f" | {b['read_states']:.1f} ms | {r['peak_rss_mb']:.0f} MB |")
    return "\n".join(lines) + "\n"


# -- our overhead: the DMPC straight road against a bare libsumo loop ---------------------

def bare_loop_overhead(config, net: Path, repeat: int) -> dict:
    """The straight road with DMPC (our whole loop) against a bare libsumo loop that
    only sets the same vehicles' speeds (those our run commanded) and steps SUMO, run
    alternately in this process: loop times and their ratio (our overhead)."""
    import libsumo

    from dynaroute_sumo.sumo.session import sumo_command

    ours, bare = [], []
    for _ in range(repeat + 1):  # the first pair is a warm-up
        result = one_run(config, net, "libsumo")
        ours.append(float(sum(result.timings_ms.values()).sum()) / 1e3)
        speeds = result.recorder.columns["speed"][1:]  # what SUMO reached each step
        ids = result.roster.ids
        with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
            routes = write_routes(Path(tmp) / "routes.rou.xml", config, result.roster)
            libsumo.start(sumo_command(config, net, routes, False, None))
            try:
                libsumo.simulationStep()
                for vid in ids:
                    libsumo.vehicle.setSpeedMode(vid, 0)
                t0 = time.perf_counter()
                for row in speeds.tolist():
                    for vid, v in zip(ids, row, strict=True):
                        libsumo.vehicle.setSpeed(vid, v)
                    libsumo.simulationStep()
                bare.append(time.perf_counter() - t0)
            finally:
                libsumo.close()
    ours, bare = ours[1:], bare[1:]
    return {"ours_loop_s": _stats(ours), "bare_loop_s": _stats(bare),
            "ratio": _stats([a / b for a, b in zip(ours, bare, strict=True)]),
            "vehicles": len(ids), "steps": len(speeds)}


# -- sweep throughput: what a user waits for ---------------------------------------------

def sweep_throughput(scenario_dir: Path, workers: int = 2, seeds: int = 4) -> dict:
    """``dynaroute sweep`` of the straight road (10 s, DMPC and CACC x ``seeds`` seeds)
    on ``workers`` processes, timed from outside: runs per hour, start-up included."""
    import subprocess
    import sys

    with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
        spec = Path(tmp) / "bench_sweep.toml"
        spec.write_text(f"scenario = {json.dumps(str(Path(scenario_dir).resolve()))}\n"
                        f"seeds = {list(range(seeds))}\n"
                        "[base]\nsimulation = { duration_s = 10.0 }\n"
                        '[grid]\n"controller.name" = ["dmpc", "cacc"]\n')
        t0 = time.perf_counter()
        subprocess.run([sys.executable, "-m", "dynaroute_sumo.cli", "sweep", str(spec),
                        "--workers", str(workers), "--out", str(Path(tmp) / "out")],
                       check=True, capture_output=True)
        wall = time.perf_counter() - t0
    runs = 2 * seeds
    return {"runs": runs, "workers": workers, "simulated_s_per_run": 10.0, "wall_s": wall,
            "runs_per_hour": runs / wall * 3600.0}


def startup_times(scenario_dir: Path, repeat: int = 5) -> dict | None:
    """Wall time of ``dynaroute --help`` and of a 1 s ``--no-plots`` run of the scenario,
    each a fresh process (what a user waits for before a run starts), ``repeat`` times."""
    import subprocess
    import sys

    cli = [sys.executable, "-m", "dynaroute_sumo.cli"]
    out: dict[str, list[float]] = {"help": [], "run_1s": []}
    with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
        for k in range(repeat):
            for key, args in (("help", ["--help"]),
                              ("run_1s", ["run", str(scenario_dir), "--duration", "1",
                                          "--no-plots", "--out", tmp, "--run-id", f"s{k}"])):
                t0 = time.perf_counter()
                done = subprocess.run(cli + args, capture_output=True, text=True)
                if done.returncode != 0:  # reported, not fatal: the rest of the bench stands
                    print(f"bench: start-up timing skipped: `dynaroute {' '.join(args)}` "
                          f"exited {done.returncode}: {done.stderr.strip()[-200:]}",
                          file=sys.stderr)
                    return None
                out[key].append(time.perf_counter() - t0)
    return {key: _stats(v) for key, v in out.items()}


def write_atomic(path: Path, text: str) -> None:
    """``text`` at ``path`` whole or not at all (a temporary file, then a rename)."""
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    tmp.write_text(text)
    os.replace(tmp, path)


def _loop_stats(runs: list[RunData], simulated_s: float) -> dict:
    """Loop time, real-time factor, per-block and DMPC-step medians over runs of one road."""
    loop_s = [float(sum(data.timings_ms.values()).sum()) / 1e3 for data in runs]
    dmpc_ms = [data.controller_stats["dmpc_solve_ms_median"] for data in runs
               if data.controller_stats.get("dmpc_solve_ms_median") is not None]
    return {"loop_wall_s": _stats(loop_s),
            "real_time_factor": _stats([simulated_s / s for s in loop_s]),
            "per_step_ms": {name: _stats([float(np.median(data.timings_ms[name]))
                                          for data in runs]) for name in STEP_BLOCKS},
            "dmpc_step_ms": _stats(dmpc_ms) if dmpc_ms else None}


def compiled_config(config, compiled: bool = True):
    """``config`` with ``[controller.dmpc] compiled`` set to ``compiled``."""
    return dataclasses.replace(config, controller=dataclasses.replace(
        config.controller, dmpc=dataclasses.replace(config.controller.dmpc,
                                                    compiled=compiled)))


def numba_available() -> bool:
    """Whether numba imports (the compiled rows need it): ``config.require_numba``'s test."""
    try:
        require_numba("bench")
    except ConfigError:
        return False
    return True


def compiled_runs(config, net: Path, repeat: int) -> dict:
    """The road with ``[controller.dmpc] compiled`` off and on, alternately after a warm-up
    each (the warm-up compiles the kernels or loads them from numba's cache): each way's
    :func:`_loop_stats`, and whether the last runs' records are bit-identical."""
    configs = {mode: compiled_config(config, mode == "compiled")
               for mode in ("numpy", "compiled")}
    for c in configs.values():
        one_run(c, net, "libsumo")
    runs: dict[str, list[RunData]] = {mode: [] for mode in configs}
    for _ in range(repeat):
        for mode, c in configs.items():
            runs[mode].append(one_run(c, net, "libsumo"))
    simulated = config.steps * config.simulation.step_s
    a, b = (runs[mode][-1].recorder.columns for mode in configs)
    same = all(np.asarray(a[k]).tobytes() == np.asarray(b[k]).tobytes() for k in a)
    return {**{mode: _loop_stats(r, simulated) for mode, r in runs.items()},
            "bit_identical": same}


def benchmark(scenario_dir: Path, repeat: int, out: Path, docs: Path | None = None) -> dict:
    """Run the benchmark, print a table, write ``out`` (JSON) and, when ``docs`` (a
    folder) is given, docs/bench_overhead.md and docs/bench_scale.md; return the report."""
    config = load_scenario(scenario_dir)
    net = build_network(config.directory, config.network)
    simulated = config.steps * config.simulation.step_s
    report: dict = {"scenario": config.name, "steps": config.steps, "repeat": repeat,
                    "vehicles": len(Roster.from_config(config).ids), "backends": {}}
    version = ""
    for backend in BACKENDS:
        one_run(config, net, backend)  # warm-up: imports, caches, first SUMO start
        runs = [one_run(config, net, backend) for _ in range(repeat)]
        version = runs[-1].sumo_version
        report["backends"][backend] = _loop_stats(runs, simulated)
    lib, tra = (report["backends"][b]["loop_wall_s"]["median"] for b in BACKENDS)
    report["traci_over_libsumo"] = tra / lib
    # (without the optional extra numba there is no compiled row)
    report["compiled"] = compiled_runs(config, net, repeat) \
        if config.controller.name == "dmpc" and numba_available() else None
    report["link_graph"] = link_graph_scaling(config.channel, max(repeat, 7))
    report["dmpc_solvers"] = dmpc_solvers(config, net)
    report["data_flows"] = data_flow_runs(scenario_dir, max(3, min(repeat, 5)))
    report["joint"] = joint_tradeoff(scenario_dir)
    report["relays"] = relay_runs(scenario_dir, max(3, min(repeat, 5)))
    report["overhead"] = bare_loop_overhead(config, net, max(3, min(repeat, 5)))
    report["sweep"] = sweep_throughput(scenario_dir)
    report["startup"] = startup_times(scenario_dir)
    report["sizes"] = size_scaling(repeat=SIZE_REPEAT)
    report["load_average"] = os.getloadavg()
    report["date"] = time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime())
    report["versions"] = versions(version)
    write_atomic(out, json.dumps(report, indent=2) + "\n")
    if docs is not None:
        write_atomic(docs / "bench_overhead.md", overhead_markdown(report))
        write_atomic(docs / "bench_scale.md", size_table_markdown(report["sizes"]))
    _print(report, out)
    return report


def _print(report: dict, out: Path) -> None:
    print(f"{report['scenario']}: {report['steps']} steps, {report['vehicles']} vehicles, "
          f"median of {report['repeat']} runs after a warm-up (min-max)")
    for backend, r in report["backends"].items():
        wall, rtf = r["loop_wall_s"], r["real_time_factor"]
        print(f"  {backend:8s} loop {wall['median'] * 1e3:7.1f} ms "
              f"({wall['min'] * 1e3:.1f}-{wall['max'] * 1e3:.1f}), "
              f"real-time factor {rtf['median']:.0f}x")
        for name, s in r["per_step_ms"].items():
            print(f"           {name:12s} {s['median']:.4f} ms/step "
                  f"({s['min']:.4f}-{s['max']:.4f})")
    print(f"  traci / libsumo loop time: {report['traci_over_libsumo']:.1f}x")
    if (k := report["compiled"]) is not None:
        print("  [controller.dmpc] compiled, alternating with numpy: real-time factor "
              + ", ".join(f"{mode} {k[mode]['real_time_factor']['median']:.0f}x (control "
                          f"{k[mode]['per_step_ms']['control']['median']:.3f} ms/step)"
                          for mode in ("numpy", "compiled"))
              + f"; records bit-identical: {k['bit_identical']}")
    print("link graph (2 lanes, 30 m headway per lane), median (min-max) ms:")
    print("  vehicles   edges   arrays              + networkx view      = total")
    for n, r in report["link_graph"].items():
        a, g, t = r["arrays_ms"], r["networkx_ms"], r["total_ms"]
        print(f"  {n:>8} {r['edges']:>7}   {a['median']:6.2f} ({a['min']:.2f}-{a['max']:.2f})"
              f"   {g['median']:6.2f} ({g['min']:.2f}-{g['max']:.2f})   {t['median']:6.2f}")
    d = report["dmpc_solvers"]
    print(f"DMPC QPs of {d['steps']} steps, {d['followers']} followers, T = {d['horizon']}: "
          "median (min-max) ms per step, all followers together")
    lib = report["backends"]["libsumo"]["dmpc_step_ms"]
    if lib is not None:
        print(f"  {'DMPC step (set-up + DAQP), runs above':34s} {lib['median']:7.3f} "
              f"({lib['min']:.3f}-{lib['max']:.3f})  [medians of the {report['repeat']} runs]")
    for key, label in (("daqp_batched_ms", "DAQP, one batched call"),
                       ("osqp_per_follower_ms", "OSQP, one problem per follower"),
                       ("osqp_block_diagonal_ms", "OSQP, one block-diagonal problem")):
        r = d[key]
        print(f"  {label:34s} {r['median']:7.3f} ({r['min']:.3f}-{r['max']:.3f})")
    print(f"  largest |u(0) - u_DAQP(0)|: OSQP per follower {d['osqp_per_follower_max_du0']:.2e}"
          f", block-diagonal {d['osqp_block_diagonal_max_du0']:.2e} m/s^2")
    print("straight road with data flows (10 packets/s per platoon vehicle), median "
          "(min-max):")
    for router, r in report["data_flows"].items():
        f, c = r["real_time_factor"], r["comm_ms"]
        print(f"  {router:12s} real-time factor {f['median']:5.1f}x ({f['min']:.1f}-"
              f"{f['max']:.1f}), comm {c['median']:.3f} ms/step, {r['packets']} packets")
    _print_relays(report)
    print("joint scheme, 10 s straight road (algorithm generations x population per step; "
          "multihop: experiment 1's multi-hop set-up; period: joint.period_steps; blas: "
          "joint.products):")
    for key, r in report["joint"].items():
        print(f"  {key:29s} step {r['step_ms_median']:6.2f} ms, optimiser "
              f"{r['optimiser_ms_median']:5.2f} ms, front {r['front_size_median']:4.0f} points, "
              f"executed Y {r['executed_Y_mean']:.3f}, real-time factor "
              f"{r['real_time_factor']:5.1f}x")
    o = report["overhead"]
    print(f"DMPC straight road ({o['vehicles']} vehicles, {o['steps']} steps) against a bare "
          f"libsumo loop (set speeds, step): ours {o['ours_loop_s']['median'] * 1e3:.0f} ms, "
          f"bare {o['bare_loop_s']['median'] * 1e3:.1f} ms, ratio {o['ratio']['median']:.0f}x "
          f"({o['ratio']['min']:.0f}-{o['ratio']['max']:.0f})")
    w = report["sweep"]
    print(f"sweep throughput: {w['runs']} runs of {w['simulated_s_per_run']:g} s on "
          f"{w['workers']} workers in {w['wall_s']:.1f} s = {w['runs_per_hour']:.0f} runs/hour "
          "(process start-up included)")
    if (u := report["startup"]) is not None:
        print(f"process start-up, median of 5: --help {u['help']['median']:.2f} s, a 1 s "
              f"--no-plots run {u['run_1s']['median']:.2f} s")
    print(f"highway_scale, medians of {SIZE_REPEAT} runs per row, one process each "
          "(per-step medians, ms):")
    print("  vehicles platoon data  sim s   RTF     step    comm  control  sumo   read  peak MB")
    for r in report["sizes"]:
        b = r["per_step_ms"]
        flows = "yes" if r["data_flows"] else "no"
        print(f"  {r['vehicles']:8d} {r['platoon_vehicles']:7d} {flows:>4s}"
              f" {r['duration_s']:5.1f} {r['real_time_factor']:6.2f}x {r['step_ms']:8.2f} "
              f"{b['comm']:7.2f} {b['control']:7.2f} {b['sumo_step']:6.2f} "
              f"{b['read_states']:6.2f} {r['peak_rss_mb']:7.0f}")
    print(f"report: {out}")
