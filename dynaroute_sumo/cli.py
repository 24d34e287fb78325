"""Command line: ``dynaroute run / plot / bench``."""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from dynaroute_sumo.config import ConfigError, check_name, load_scenario
from dynaroute_sumo.studies.pool import EXIT_TERMINATED, Terminated, raise_on_sigterm

EXIT_BAD_INPUT = 2
# Options of `dynaroute experiment` and the experiments that use them; any other
# given to an experiment is refused rather than silently ignored.
EXPERIMENT_OPTIONS = {
    "scenario": ("platoon", "network", "sensitivity"), "routers": ("network",),
    "loads": ("network",), "intervals": ("network",), "saturation_loads": ("network",),
    "saturation_seeds": ("network",), "no_ablation": ("network",),
    "no_queue_aware": ("network",), "controllers": ("platoon",),
    "conditions": ("platoon", "joint"), "leaders": ("sensitivity",),
    "losses": ("sensitivity",), "relays": ("sensitivity",), "scheme": ("platoon", "network"),
}
DEFAULTS = {"routers": "dynaroute,erp,dmpc_routing,gpsr", "loads": "0.1,0.25,0.5,1,2,4",
            "intervals": "0.5,2", "saturation_loads": "5,10,20,40,80", "saturation_seeds": 2,
            "no_ablation": False, "no_queue_aware": False,
            "controllers": "dmpc,cacc,ploeg,acc", "conditions": "all",
            "leaders": "profile,stochastic,traffic", "losses": "0,0.1,0.3,0.5,0.7,0.9,0.99,1",
            "relays": "none,platoon+rsu"}


def _parser() -> argparse.ArgumentParser:
    from dynaroute_sumo.control import CONTROLLERS

    parser = argparse.ArgumentParser(
        prog="dynaroute",
        description="DynaRoute co-simulation: SUMO moves the vehicles, dynaroute-sumo decides "
        "every control step how the platoons drive.")
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    run = sub.add_parser("run", help="run one scenario and write its results folder",
                         description="Run one scenario in SUMO (headless libsumo, or sumo-gui "
                         "with --gui) and write results/<scenario>/<run-id>/.")
    run.add_argument("scenario", metavar="SCENARIO_DIR", type=Path,
                     help="scenario folder holding scenario.toml (e.g. "
                     "sumo_scenarios/straight_road)")
    run.add_argument("--controller", metavar="NAME",
                     help=f"follower controller, one of: {', '.join(sorted(CONTROLLERS))} "
                     "(default: the scenario's controller.name)")
    run.add_argument("--seed", type=int, help="seed for SUMO and all random draws "
                     "(default: the scenario's simulation.seed)")
    run.add_argument("--duration", type=float, metavar="S",
                     help="simulated time [s], a multiple of the step length "
                     "(default: the scenario's simulation.duration_s)")
    run.add_argument("--router", metavar="NAME",
                     help="turn data flows on and route them with: dynaroute, erp, "
                     "dmpc_routing, gpsr (default: the scenario's data.router, flows as "
                     "data.enabled says)")
    run.add_argument("--scheme", metavar="NAME",
                     help="routing-control scheme, with data flows on: joint (NSGA-III over "
                     "next hops, holds, slots and platoon offsets together), sequential "
                     "(routing and slots, then offsets), route-only (zero offsets), "
                     "control-only (offsets, greedy routing)")
    run.add_argument("--case", type=int, metavar="N",
                     help="experiment case: 1 = packet loss on the channel, 2 = overload "
                     "(dense background traffic, harsher Markov loss); default: the "
                     "scenario's case")
    run.add_argument("--override", type=Path, metavar="FILE.toml",
                     help="TOML fragment deep-merged into scenario.toml, e.g. "
                     "'[vehicle]\\nactuator_lag_s = 0.2'")
    run.add_argument("--out", type=Path, metavar="DIR",
                     help="folder that receives the run folder (default: results/<scenario>)")
    run.add_argument("--run-id", metavar="NAME",
                     help="name of the run folder (default: <time>-<controller>-seed<N>)")
    run.add_argument("--gui", action="store_true",
                     help="watch the run in sumo-gui (through traci; slower)")
    run.add_argument("--backend", choices=("libsumo", "traci"),
                     help="SUMO connection for headless runs (default: libsumo, in-process; "
                     "--gui always uses traci)")
    run.add_argument("--no-plots", action="store_true", help="skip writing figures/")

    plot = sub.add_parser("plot", help="(re)draw the figures of a results folder",
                          description="Draw figures/*.png from a run folder's written files.")
    plot.add_argument("run_dir", metavar="RUN_DIR", type=Path, help="a run's results folder")
    plot.add_argument("--format", default="png", metavar="LIST",
                      help="comma-separated figure formats: png, pdf, svg (pdf and svg are "
                      "vector figures for a paper; default png)")

    exp = sub.add_parser("experiment", help="run one of the paper's experiments",
                         description="Run a paper experiment over controllers, channel "
                         "conditions and seeds on a process pool; write a table and figures.")
    exp.add_argument("name", choices=("platoon", "network", "joint", "sensitivity"),
                     help="platoon: experiment 2 (gap, speed, acceleration under loss); "
                     "network: experiment 1 (throughput and delay vs load and interval); "
                     "joint: the routing-control schemes; sensitivity: DMPC vs beacon loss "
                     "per leader mode")
    exp.add_argument("--scenario", type=Path, metavar="SCENARIO_DIR",
                     help="platoon, network, sensitivity: default sumo_scenarios/straight_road")
    exp.add_argument("--seeds", type=int, help="seeds per point (default 5; 2 for joint)")
    exp.add_argument("--routers", help="network: comma-separated routers")
    exp.add_argument("--loads",
                     help="network: Poisson loads as multiples of each method's saturation "
                     "load L_sat, comma-separated (default 0.1,0.25,0.5,1,2,4)")
    exp.add_argument("--intervals",
                     help="network: periodic packet intervals 1 / (x L_sat): the x, "
                     "comma-separated (default 0.5,2)")
    exp.add_argument("--saturation-loads",
                     help="network: the load sweep that measures L_sat [packets/s per "
                     "vehicle], comma-separated (default 5,10,20,40,80)")
    exp.add_argument("--saturation-seeds", type=int,
                     help="network: seeds per load of the L_sat sweep (default 2)")
    exp.add_argument("--no-ablation", action="store_true", default=None,
                     help="network: skip the eq. 19 ablation runs")
    exp.add_argument("--no-queue-aware", action="store_true", default=None,
                     help="network: skip the opt-in data.queue_aware variant")
    exp.add_argument("--controllers",
                     help="platoon: comma-separated (default: dmpc,cacc,ploeg,acc)")
    exp.add_argument("--conditions",
                     help="platoon: comma-separated, or all (default): case1 (paper channel), "
                     "case2 (overload), iid30 (30%% i.i.d. loss), bursty30 (30%% bursty "
                     "Gilbert-Elliott loss), iid99 (99%% i.i.d. loss), loss100 (no beacon "
                     "after t = 0), table1 (the paper's Table-1 channel); the same prefixed "
                     "stoch_ (stochastic leader) or traffic_ (traffic leader), with the "
                     "automotive radar; stoch_case2data (case 2 with data flows); "
                     "stoch_ideal_iid30 (stoch_iid30, ideal radar); stoch_case1data, "
                     "stoch_iid50data (50%% loss per transmission), traffic_case1data, "
                     "traffic_iid50data (data flows on), each also with _relay (beacons "
                     "relayed along the platoon and through the RSUs); stoch_ge50 (50%% "
                     "loss held per step, as iid30) and stoch_ge50_relay; joint: "
                     "straight_case1, straight_case2, lane_merge, multihop, multihop_relay. "
                     "An item "
                     "FILE.toml adds the conditions of a conditions file: each table [NAME] "
                     "is a TOML fragment merged over the scenario (joint: may name its own "
                     "scenario = DIR)")
    exp.add_argument("--override", type=Path, metavar="FILE.toml",
                     help="TOML fragment merged into the scenario of every run (each point's "
                     "own settings still win); it changes the runs' key, so runs made "
                     "without it are not reused")
    exp.add_argument("--leaders", help="sensitivity: comma-separated leader modes "
                     "(default profile,stochastic,traffic)")
    exp.add_argument("--losses", help="sensitivity: beacon loss levels in [0, 1], "
                     "comma-separated (default 0,0.1,0.3,0.5,0.7,0.9,0.99,1)")
    exp.add_argument("--relays", help="sensitivity: comma-separated beacons.relay modes "
                     "(default none,platoon+rsu)")
    exp.add_argument("--scheme", choices=("joint",),
                     help="platoon, network: also run the DMPC (platoon: row dmpc_joint) or "
                     "DynaRoute (network: variant dynaroute_joint) rows under the joint "
                     "routing-control scheme, data flows on")
    exp.add_argument("--duration", type=float, metavar="S", help="simulated time per run [s]")
    exp.add_argument("--workers", type=int, help="processes (default: all cores)")
    exp.add_argument("--out", type=Path,
                     help="output folder; finished runs in it made from the same config "
                     "and code are reused (default: results/experiment_<name>)")

    sweep = sub.add_parser("sweep", help="run a parameter sweep (process pool or Dask)",
                           description="Run every point x seed of a sweep spec (TOML) into "
                           "OUT/runs/, skipping finished runs; write OUT/sweep.parquet and "
                           "OUT/sweep.json.")
    sweep.add_argument("spec", metavar="SPEC.toml", type=Path, nargs="?",
                       help="the sweep spec (see dynaroute_sumo/studies/sweep.py or sweeps/)")
    sweep.add_argument("--workers", type=int, help="processes (default: all cores)")
    sweep.add_argument("--dask", metavar="ADDRESS|local",
                       help="run on a Dask scheduler at tcp://HOST:PORT, or 'local' for a "
                       "LocalCluster (dashboard on a free port)")
    sweep.add_argument("--out", type=Path, help="output folder (default: results/sweeps/<spec>)")
    sweep.add_argument("--collect", type=Path, metavar="DIR",
                       help="only rebuild DIR/sweep.parquet from DIR's run folders")

    sub.add_parser("fields", help="print every scenario field (type, unit, default, allowed "
                   "values, paper reference) as Markdown",
                   description="Print the scenario field reference generated from the config "
                   "dataclasses (docs/configuration.md is this output).")

    bench = sub.add_parser("bench", help="time the loop (libsumo vs traci), link graph, DMPC "
                           "solvers, routers and the joint optimiser",
                           description="Run a scenario several times after a warm-up, with "
                           "libsumo and with traci; print medians and write a JSON report.")
    bench.add_argument("scenario", metavar="SCENARIO_DIR", type=Path)
    bench.add_argument("--repeat", type=int, default=5, help="timed runs per backend (default 5)")
    bench.add_argument("--out", type=Path, default=Path("results/bench.json"),
                       help="JSON report (default: results/bench.json)")
    bench.add_argument("--docs", type=Path, metavar="DIR",
                       help="also write DIR/bench_overhead.md and DIR/bench_scale.md (make "
                       "bench: docs/, shown in the README)")

    validate = sub.add_parser("validate", help="check a model against a reference: the "
                              "abstract channel against ns-3's 802.11p",
                              description="Run the scenario's abstract channel on the ns-3 "
                              "reference geometry (validation/ns3_pdr_vs_distance.csv) and "
                              "write pdr_vs_distance.csv, bin_errors.csv and a figure.")
    validate.add_argument("what", choices=("channel",), help="channel: PDR vs distance")
    validate.add_argument("--scenario", type=Path, default=Path("sumo_scenarios/straight_road"),
                          metavar="SCENARIO_DIR", help="whose [channel] to validate "
                          "(default: sumo_scenarios/straight_road)")
    validate.add_argument("--override", type=Path, metavar="FILE.toml",
                          help="a TOML fragment merged into the scenario (e.g. other "
                          "channel parameters)")
    validate.add_argument("--seed", type=int, default=0, help="seed of the beacon draws")
    validate.add_argument("--out", type=Path, default=Path("results/validate_channel"),
                          help="output folder (default: results/validate_channel)")
    return parser


def _cmd_validate(args: argparse.Namespace) -> int:
    from dynaroute_sumo.config import MAX_SEED
    from dynaroute_sumo.studies.validate import validate_channel

    if not 0 <= args.seed <= MAX_SEED:
        raise ConfigError("command line", "--seed",
                          f"expected an integer in [0, {MAX_SEED}], got {args.seed}")
    config = load_scenario(args.scenario, override=args.override)
    try:
        errors = validate_channel(config.channel, args.out, args.seed)
    except FileNotFoundError as exc:
        raise ConfigError("dynaroute validate", "", str(exc)) from exc
    for row in errors.itertuples():
        print(f"{row.density_vpm} vehicles/m: largest |PDR - PDR_ns3| {row.max_bin_error:.3f} "
              f"at {row.at_distance_m:.0f} m (mean {row.mean_bin_error:.3f}, 50-500 m)")
    print(f"results: {args.out}")
    return 0


def _no_display() -> bool:
    return not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY"))


def _cmd_run(args: argparse.Namespace) -> int:
    from dynaroute_sumo.sim.results import new_run_id
    from dynaroute_sumo.sim.runner import execute

    if args.run_id is not None:
        check_name(args.run_id, "command line", "--run-id")
    if args.gui and args.backend == "libsumo":
        raise ConfigError("command line", "--backend", "libsumo cannot drive sumo-gui: "
                          "--gui runs through traci; drop --backend libsumo")
    if args.gui and _no_display():
        raise ConfigError("command line", "--gui", "expected a display, but neither DISPLAY "
                          "nor WAYLAND_DISPLAY is set; run without --gui (headless libsumo), "
                          "or under xvfb-run")
    extra: dict = {}
    if args.controller:
        extra.setdefault("controller", {})["name"] = args.controller
    if args.seed is not None:
        extra.setdefault("simulation", {})["seed"] = args.seed
    if args.duration is not None:
        extra.setdefault("simulation", {})["duration_s"] = args.duration
    if args.case is not None:
        extra["case"] = args.case
    if args.scheme is not None:
        from dynaroute_sumo.joint.scheme import SCHEME_ROUTER

        extra["joint"] = {"scheme": args.scheme}
        if args.scheme in SCHEME_ROUTER:
            extra["data"] = {"enabled": True, "router": SCHEME_ROUTER[args.scheme]}
    if args.router is not None:
        extra.setdefault("data", {}).update({"enabled": True, "router": args.router})
    config = load_scenario(args.scenario, args.override, extra)
    parent = args.out if args.out is not None else Path("results") / config.name
    run_id = args.run_id or new_run_id(config.controller.name, config.simulation.seed)
    from tqdm import tqdm

    with tqdm(total=config.steps, desc=f"{config.name} ({config.controller.name})",
              unit="step", leave=False, disable=None) as bar:
        result, final = execute(config, parent, run_id, backend=args.backend or "libsumo",
                                gui=args.gui,
                                plots=not args.no_plots,
                                progress=lambda k: bar.update(k - bar.n))
    print(summary_line(config.name, config.case, result, bool(config.merge.merging_platoon)))
    if result.get("background_not_inserted"):
        print(f"dynaroute: warning: SUMO could not insert {result['background_not_inserted']} "
              "background vehicles (no safe gap); see background_not_inserted in "
              "summary.json", file=sys.stderr)
    print(f"results: {final}")
    return 0


def summary_line(name: str, case: int, result: dict, merging: bool = False) -> str:
    """The one line ``dynaroute run`` prints: safety and tracking, the beacons, and, where
    they apply, the data flows and the merge."""
    parts = [f"{result['steps']} steps", f"{result['collisions']} collisions",
             f"min gap {result['min_gap_m']:.2f} m",
             f"max |spacing error| {result['max_abs_spacing_error_m']:.3f} m",
             f"beacons delivered {100 * (result['beacon_delivery_ratio'] or 0):.1f}%"]
    if result.get("router"):
        delay = result.get("mean_e2e_delay_s")
        parts.append(f"data PDR {result['pdr']:.3f}, "
                     f"{(result['throughput_bps'] or 0) / 1e6:.3f} Mbit/s, mean delay "
                     + (f"{1e3 * delay:.1f} ms" if delay is not None else "-"))
    if merging:
        done = result.get("merge_completed_s")
        parts.append(f"merge complete at {done:.1f} s" if done is not None
                     else "merge not complete")
    parts.append(f"real-time factor {result['real_time_factor']:.0f}x")
    return f"{name} case {case}: " + ", ".join(parts)


def _cmd_plot(args: argparse.Namespace) -> int:
    from dynaroute_sumo.sim.plots import plot_run

    run_dir = Path(args.run_dir)
    for name in ("timeseries.parquet", "summary.json"):
        if not (run_dir / name).is_file():
            raise ConfigError(run_dir, "", f"not a run folder: {name} is missing")
    from dynaroute_sumo.sim.plots import FORMATS

    formats = tuple(f for f in args.format.split(",") if f)
    unknown = [f for f in formats if f not in FORMATS] or ([] if formats else ["(none)"])
    if unknown:
        raise ConfigError("command line", "--format", f"expected some of "
                          f"{', '.join(FORMATS)}, got {', '.join(unknown)}")
    for path in plot_run(run_dir, formats):
        print(path)
    return 0


def _numbers(text: str, name: str) -> tuple[float, ...]:
    try:
        values = tuple(float(v) for v in text.split(",") if v)
    except ValueError:
        raise ConfigError(name, "", f"expected comma-separated numbers, got {text!r}") from None
    if not values or any(v <= 0 for v in values):
        raise ConfigError(name, "", f"expected positive numbers, got {text!r}")
    return values


def _cmd_experiment(args: argparse.Namespace) -> int:
    from dynaroute_sumo.control import CONTROLLERS
    from dynaroute_sumo.studies.experiment import (
        CONDITIONS,
        ROUTER_NAMES,
        network_experiment,
        platoon_experiment,
    )

    for option, experiments in EXPERIMENT_OPTIONS.items():
        if getattr(args, option) is not None and args.name not in experiments:
            raise ConfigError("command line", f"--{option.replace('_', '-')}",
                              f"not an option of experiment "
                              f"{args.name} (only of {', '.join(experiments)})")
        if getattr(args, option) is None and option in DEFAULTS:
            setattr(args, option, DEFAULTS[option])
    for option in ("seeds", "workers", "saturation_seeds"):
        if getattr(args, option) is not None and getattr(args, option) < 1:
            raise ConfigError("command line", f"--{option.replace('_', '-')}",
                              f"expected a positive integer, got {getattr(args, option)}")
    if args.duration is not None and not 0 < args.duration < float("inf"):
        raise ConfigError("command line", "--duration",
                          f"expected a positive finite number, got {args.duration}")
    args.scenario = args.scenario or Path("sumo_scenarios/straight_road")
    args.out = args.out or Path("results") / f"experiment_{args.name}"
    if args.override is not None:
        load_scenario(args.scenario, args.override)  # fail early on a bad override
    if args.name == "joint":
        from dynaroute_sumo.joint.scheme import SCHEME_ROUTER
        from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS, joint_experiment

        names, files = _conditions(args.conditions, SCHEME_CONDITIONS, args)
        root = Path(args.scenario).parent
        conditions = {n: SCHEME_CONDITIONS[n] for n in names} | {
            n: (str(f.get("scenario", root / "straight_road")),
                {k: v for k, v in f.items() if k != "scenario"}) for n, f in files.items()}
        out = args.out
        joint_experiment(root, out, args.seeds or 2,
                         tuple(SCHEME_ROUTER), args.duration, args.workers, conditions,
                         args.override)
        print((out / "table.md").read_text())
        print(f"results: {out}")
        return 0
    if args.name == "network":
        routers = tuple(r for r in args.routers.split(",") if r)
        unknown = [r for r in routers if r not in ROUTER_NAMES] or ([] if routers else ["-"])
        if unknown:
            raise ConfigError("--routers", "", f"expected some of {', '.join(ROUTER_NAMES)}, "
                              f"got {', '.join(unknown)}")
        seeds = args.seeds or 5
        out = args.out
        load_scenario(args.scenario)
        network_experiment(args.scenario, out, seeds, routers, _numbers(args.loads, "--loads"),
                           _numbers(args.intervals, "--intervals"), args.duration,
                           args.workers,
                           _numbers(args.saturation_loads, "--saturation-loads"),
                           args.saturation_seeds, queue_aware=not args.no_queue_aware,
                           ablation=not args.no_ablation, override=args.override,
                           scheme=args.scheme)
        print((out / "table.md").read_text())
        print(f"results: {out} (figures 1-4 in {out / 'figures'})")
        return 0
    args.seeds = args.seeds or 5
    if args.name == "sensitivity":
        return _cmd_sensitivity(args)

    controllers = tuple(c for c in args.controllers.split(",") if c)
    unknown = [g for g in controllers if g not in CONTROLLERS] or (
        [] if controllers else ["(none)"])
    if unknown:
        raise ConfigError("--controllers", "", f"expected some of {', '.join(CONTROLLERS)}, "
                          f"got {', '.join(unknown)}")
    if args.scheme == "joint":
        if "dmpc" not in controllers:
            raise ConfigError("--scheme", "", "joint adds the DMPC rows under the joint "
                              "scheme: expected dmpc among --controllers, got "
                              f"{', '.join(controllers)}")
        controllers += ("dmpc_joint",)
    load_scenario(args.scenario)  # fail early, in this process, on a bad scenario
    names, files = _conditions(args.conditions, CONDITIONS, args)
    table = platoon_experiment(args.scenario, args.out, args.seeds, controllers,
                               names + tuple(files), args.duration, args.workers, files,
                               args.override)
    print((args.out / "table.md").read_text())
    print(f"results: {args.out} ({len(table)} rows; figures in {args.out / 'figures'})")
    return 0


def _conditions(text: str, known: dict, args: argparse.Namespace
                ) -> tuple[tuple[str, ...], dict[str, dict]]:
    """``--conditions``: built-in names (or all) and conditions files (items ending in
    .toml); returns the built-in names and the files' conditions, name -> fragment."""
    from dynaroute_sumo.studies.experiment import read_conditions

    items = tuple(c for c in text.split(",") if c)
    names = tuple(known) if items == ("all",) else tuple(
        c for c in items if not c.endswith(".toml"))
    unknown = [c for c in names if c not in known] or ([] if items else ["(none)"])
    if unknown:
        raise ConfigError("--conditions", "", f"expected some of {', '.join(known)} or a "
                          f"conditions file FILE.toml, got {', '.join(unknown)}")
    files: dict[str, dict] = {}
    for item in items:
        if item.endswith(".toml"):
            for name, fragment in read_conditions(Path(item), args.scenario,
                                                  args.override).items():
                if name in known or name in files:
                    raise ConfigError(item, name, "expected a condition name not already "
                                      "defined (built in or in another file)")
                files[name] = fragment
    return names, files


def _cmd_sensitivity(args: argparse.Namespace) -> int:
    """``dynaroute experiment sensitivity``: DMPC vs beacon loss per leader mode."""
    from dynaroute_sumo.studies.sensitivity import sensitivity_experiment
    from dynaroute_sumo.vehicles.leader import LEADERS

    modes = tuple(m for m in args.leaders.split(",") if m)
    unknown = [m for m in modes if m not in LEADERS] or ([] if modes else ["(none)"])
    if unknown:
        raise ConfigError("--leaders", "", f"expected some of {', '.join(LEADERS)}, got "
                          f"{', '.join(unknown)}")
    try:
        losses = tuple(float(v) for v in args.losses.split(",") if v)
    except ValueError:
        raise ConfigError("--losses", "", f"expected numbers, got {args.losses!r}") from None
    if not losses or any(not 0 <= v <= 1 for v in losses):
        raise ConfigError("--losses", "", f"expected numbers in [0, 1], got {args.losses!r}")
    if args.seeds < 2:
        raise ConfigError("--seeds", "", "expected at least 2 (for confidence intervals)")
    from dynaroute_sumo.config import RELAY_MODES

    relays = tuple(dict.fromkeys(r for r in args.relays.split(",") if r))
    if not relays or any(r not in RELAY_MODES for r in relays):
        raise ConfigError("--relays", "", f"expected some of {', '.join(RELAY_MODES)}, got "
                          f"{args.relays!r}")
    out = args.out
    load_scenario(args.scenario)
    sensitivity_experiment(args.scenario, out, args.seeds, modes, losses, args.duration,
                           args.workers, relays, args.override)
    print((out / "table.md").read_text())
    print((out / "timing.txt").read_text().strip())
    print(f"results: {out} (figure in {out / 'figures' / 'sensitivity.png'})")
    return 0


def _cmd_sweep(args: argparse.Namespace) -> int:
    from dynaroute_sumo.studies.sweep import collect, load_spec, run_sweep

    if args.collect is not None:
        given = [f"--{k}" for k in ("workers", "dask", "out") if getattr(args, k) is not None]
        if args.spec is not None or given:
            raise ConfigError("command line", "--collect", "expected alone: it only rebuilds "
                              f"the table, got {', '.join(given or ['SPEC.toml'])} too")
        if not (args.collect / "runs").is_dir():
            raise ConfigError(args.collect, "", "not a sweep folder: runs/ is missing")
        table = collect(args.collect)
        print(f"{args.collect / 'sweep.parquet'}: {len(table)} runs")
        return 0
    if args.spec is None:
        raise ConfigError("dynaroute sweep", "", "expected SPEC.toml or --collect DIR")
    if args.workers is not None and args.workers < 1:
        raise ConfigError("--workers", "", f"expected a positive integer, got {args.workers}")
    if args.workers is not None and args.dask not in (None, "local"):
        raise ConfigError("command line", "--workers", "not used with a remote --dask "
                          "scheduler (its workers are started with `dask worker --nworkers`)")
    spec = load_spec(args.spec)
    out = args.out or Path("results") / "sweeps" / args.spec.stem
    counts = run_sweep(spec, out, args.workers, args.dask)
    if (out / "sweep.parquet").is_file():
        import pandas as pd

        from dynaroute_sumo.studies.sweep import results_markdown

        swept = sorted({key for point in spec.points for key in point})
        print(results_markdown(pd.read_parquet(out / "sweep.parquet"), swept, spec.metrics))
    print(f"sweep {args.spec}: {counts['points']} runs: {counts['done']} done, "
          f"{counts['skipped']} skipped (already complete), {counts['failed']} failed")
    print(f"results: {out / 'sweep.parquet'}")
    return 1 if counts["failed"] else 0


def _cmd_fields(args: argparse.Namespace) -> int:
    from dynaroute_sumo.config import field_reference

    print(field_reference(), end="")
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    from dynaroute_sumo.sim.folders import ensure_folder
    from dynaroute_sumo.studies.bench import benchmark

    if args.repeat < 1:
        raise ConfigError("--repeat", "", f"expected a positive integer, got {args.repeat}")
    if args.out.is_dir():
        raise ConfigError(args.out, "--out", "expected a JSON file name, got a folder")
    ensure_folder(args.out.parent)
    if args.docs is not None:
        ensure_folder(args.docs, "--docs")
    load_scenario(args.scenario)  # fail before the first run
    benchmark(args.scenario, args.repeat, args.out, args.docs)
    return 0


def main(argv: list[str] | None = None) -> int:
    args = _parser().parse_args(argv)
    raise_on_sigterm()
    command = {"run": _cmd_run, "plot": _cmd_plot, "experiment": _cmd_experiment,
               "sweep": _cmd_sweep, "bench": _cmd_bench,
               "validate": _cmd_validate, "fields": _cmd_fields}[args.command]
    try:
        return command(args)
    except ConfigError as exc:
        print(f"dynaroute: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except (FileExistsError, RuntimeError) as exc:
        print(f"dynaroute: error: {exc}", file=sys.stderr)
        return 1
    except Terminated:
        print("dynaroute: terminated; no partial results were left", file=sys.stderr)
        return EXIT_TERMINATED
    except KeyboardInterrupt:
        print("dynaroute: interrupted; no results were written", file=sys.stderr)
        return 130


if __name__ == "__main__":
    sys.exit(main())
