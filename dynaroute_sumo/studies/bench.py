"""``dynaroute bench``: time the co-simulation loop, libsumo against traci in one run.

Each backend gets one warm-up run and ``repeat`` timed runs of the same
scenario; medians are reported with min and max, because the machine may be
shared and noisy. Per-step times are split into communication (link graph,
beacons), our control (controllers, manoeuvre, recording), sending the speed /
lane commands, SUMO's step, and reading the states back (subscriptions). The
link graph is also timed alone on a synthetic highway of 8 to 400 vehicles.
"""

from __future__ import annotations

import json
import os
import statistics
import tempfile
import time
from collections import Counter
from pathlib import Path

import numpy as np

from dynaroute_sumo.comm.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.config import ChannelConfig, deep_merge, load_scenario
from dynaroute_sumo.sim.cosim import STEP_BLOCKS, RunData, run
from dynaroute_sumo.sim.results import versions
from dynaroute_sumo.sumo import build_network
from dynaroute_sumo.sumo.routes import write_routes
from dynaroute_sumo.vehicles.platoon import Roster

BACKENDS = ("libsumo", "traci")


def _stats(values: list[float]) -> dict[str, float]:
    return {"median": statistics.median(values), "min": min(values), "max": max(values)}


def _one_run(config, net: Path, backend: str) -> RunData:
    with tempfile.TemporaryDirectory(prefix="dynaroute-bench-") as tmp:
        routes = write_routes(Path(tmp) / "routes.rou.xml", config, Roster.from_config(config))
        return run(config, net, routes, backend=backend)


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
    """Time of building the link graph (arrays, then the networkx view) vs vehicles."""
    out = {}
    for n in GRAPH_SIZES:
        nodes = highway_nodes(n)
        arrays, view = [], []
        for _ in range(repeat + 1):  # the first is a warm-up
            t0 = time.perf_counter()
            links = build_link_graph(nodes, channel, 30.0)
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
    import dataclasses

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
            data = _one_run(config, net, "libsumo")
            loop = float(sum(data.timings_ms.values()).sum()) / 1e3
            rtf.append(simulated / loop)
            comm.append(float(np.median(data.timings_ms["comm"])))
        out[router] = {"real_time_factor": _stats(rtf), "comm_ms": _stats(comm),
                       "packets": len(data.packets)}
    return out


# (algorithm, generations, population) per step; the first is the default [joint]
JOINT_SETTINGS = (("nsga3", 1, 56), ("nsga2", 1, 20), ("nsga2", 1, 56), ("nsga3", 3, 56))


def joint_tradeoff(scenario_dir: Path) -> dict:
    """The joint scheme on 10 s of the straight road per (algorithm, generations,
    population), and with the default setting on experiment 1's multi-hop set-up:
    median step and optimiser time against the front it keeps and the Y it executes."""
    import pandas as pd

    from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS

    out = {}
    multihop = SCHEME_CONDITIONS["multihop"][1]
    runs = [(f"{a} {g}x{p}", {"algorithm": a, "generations": g, "population": p}, {})
            for a, g, p in JOINT_SETTINGS]
    runs.append(("multihop " + runs[0][0], runs[0][1], multihop))
    for key, setting, condition in runs:
        config = load_scenario(scenario_dir, extra=deep_merge(condition, {
            "simulation": {"duration_s": 10.0}, "data": {"enabled": True},
            "joint": {"scheme": "joint", **setting}}))
        net = build_network(config.directory, config.network)
        data = _one_run(config, net, "libsumo")
        records = pd.DataFrame(data.scheme_records)
        step = sum(data.timings_ms.values())
        out[key] = {
            "step_ms_median": float(np.median(step)),
            "optimiser_ms_median": float(records["solve_ms"].median()),
            "front_size_median": float(records["front_size"].median()),
            "executed_Y_mean": float(records["Y"].mean()),
            "executed_J_mean": float(records["J"].mean())}
    return out


def benchmark(scenario_dir: Path, repeat: int, out: Path) -> dict:
    """Run the benchmark, print a table, write ``out`` (JSON); return the report."""
    config = load_scenario(scenario_dir)
    net = build_network(config.directory, config.network)
    simulated = config.steps * config.simulation.step_s
    report: dict = {"scenario": config.name, "steps": config.steps, "repeat": repeat,
                    "vehicles": len(Roster.from_config(config).ids), "backends": {}}
    for backend in BACKENDS:
        _one_run(config, net, backend)  # warm-up: imports, caches, first SUMO start
        loop_s, parts = [], {name: [] for name in STEP_BLOCKS}
        dmpc_ms = []
        version = ""
        for _ in range(repeat):
            data = _one_run(config, net, backend)
            version = data.sumo_version
            total = sum(data.timings_ms.values())
            loop_s.append(float(total.sum()) / 1e3)
            for name in parts:
                parts[name].append(float(np.median(data.timings_ms[name])))
            if data.controller_stats.get("dmpc_solve_ms_median") is not None:
                dmpc_ms.append(data.controller_stats["dmpc_solve_ms_median"])
        report["backends"][backend] = {
            "loop_wall_s": _stats(loop_s),
            "real_time_factor": _stats([simulated / s for s in loop_s]),
            "per_step_ms": {name: _stats(v) for name, v in parts.items()},
            "dmpc_step_ms": _stats(dmpc_ms) if dmpc_ms else None,
        }
    lib, tra = (report["backends"][b]["loop_wall_s"]["median"] for b in BACKENDS)
    report["traci_over_libsumo"] = tra / lib
    report["link_graph"] = link_graph_scaling(config.channel, max(repeat, 7))
    report["dmpc_solvers"] = dmpc_solvers(config, net)
    report["data_flows"] = data_flow_runs(scenario_dir, max(3, min(repeat, 5)))
    report["joint"] = joint_tradeoff(scenario_dir)
    report["versions"] = versions(version)
    tmp = out.with_name(f".{out.name}.tmp{os.getpid()}")
    tmp.write_text(json.dumps(report, indent=2) + "\n")
    os.replace(tmp, out)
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
    print("joint scheme, 10 s straight road (algorithm generations x population per step; "
          "multihop: experiment 1's multi-hop set-up):")
    for key, r in report["joint"].items():
        print(f"  {key:20s} step {r['step_ms_median']:6.2f} ms, optimiser "
              f"{r['optimiser_ms_median']:5.2f} ms, front {r['front_size_median']:4.0f} points, "
              f"executed Y {r['executed_Y_mean']:.3f}")
    print(f"report: {out}")
