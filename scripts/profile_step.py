"""Where a step's time goes: cProfile over the step loop of one run, as markdown.

    scripts/profile_step.py SETUP [--top N] [--out FILE]

SETUP is one of ``straight`` (the 30 s straight road, DMPC and the channel: issue 16's
200x row), ``compiled`` (the same with ``[controller.dmpc] compiled``), ``full-stack``
(10 s of the straight road with data flows, DynaRoute and the joint scheme: issue 16's 30x
row) or ``multihop`` (the joint scheme in experiment 1's multi-hop set-up: issue 15's 30 ms
row). A first run of the same set-up warms up imports and compiled kernels; the second is
profiled from its second step to its last (the run's set-up, its first step and its
results are left out). The table gives each module's and each function's own time per
step under the profiler (which inflates Python-heavy code more than C calls: the first
row says by how much, against the same run's unprofiled step time).
"""
from __future__ import annotations

import argparse
import cProfile
import pstats
import sys
import tempfile
from collections import defaultdict
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dynaroute_sumo.config import deep_merge, load_scenario  # noqa: E402
from dynaroute_sumo.sim.cosim import run  # noqa: E402
from dynaroute_sumo.studies.bench import load_text  # noqa: E402
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS  # noqa: E402
from dynaroute_sumo.sumo import build_network  # noqa: E402
from dynaroute_sumo.sumo.routes import write_routes  # noqa: E402
from dynaroute_sumo.vehicles.platoon import Roster  # noqa: E402

SETUPS = {
    "straight": ("the 30 s straight road, DMPC and the channel", {}),
    "compiled": ("the 30 s straight road, DMPC and the channel, `[controller.dmpc] compiled`",
                 {"controller": {"dmpc": {"compiled": True}}}),
    "full-stack": ("10 s of the straight road, data flows, DynaRoute, the joint scheme",
                   {"simulation": {"duration_s": 10.0}, "data": {"enabled": True},
                    "joint": {"scheme": "joint"}}),
    "multihop": ("10 s of experiment 1's multi-hop set-up under the joint scheme",
                 deep_merge(SCHEME_CONDITIONS["multihop"][1], {
                     "simulation": {"duration_s": 10.0}, "data": {"enabled": True},
                     "joint": {"scheme": "joint"}})),
}
PACKAGES = ("numpy", "scipy", "pymoo", "moocore", "daqp", "libsumo", "pandas")


def where(key: tuple[str, int, str]) -> tuple[str, str]:
    """(module, function) of a pstats key, named for a reader: our modules by their path
    in the package, other packages by name, C functions by what they belong to."""
    filename, line, name = key
    if filename == "~":  # a C function: "<built-in method ...>" or "<method 'x' of 'y'>"
        text = name.strip("<>")
        for package in PACKAGES:
            if package in text:
                return f"{package} (C)", text
        return "Python built-ins (C)", text
    path = Path(filename)
    parts = path.parts
    if "dynaroute_sumo" in parts:
        module = "/".join(parts[parts.index("dynaroute_sumo") + 1:])
        return module, f"{module}:{line}({name})"
    for package in PACKAGES:
        if package in parts:
            return package, f"{package}/{path.name}:{line}({name})"
    return "Python standard library", f"{path.name}:{line}({name})"


def profiled_run(config, net: Path) -> tuple[pstats.Stats, dict[str, float], float, int]:
    """Steps 1..N-1 of one run under cProfile (the profile, the unprofiled warm-up's block
    medians and median step [ms] over the same steps, the number of steps profiled)."""
    roster = Roster.from_config(config)
    profile = cProfile.Profile()
    steps = config.steps

    def progress(done: int) -> None:  # called after each step
        if done == 1:
            profile.enable()
        elif done == steps:
            profile.disable()

    with tempfile.TemporaryDirectory(prefix="dynaroute-profile-") as tmp:
        routes = write_routes(Path(tmp) / "routes.rou.xml", config, roster)
        plain = run(config, net, routes)
        run(config, net, routes, progress=progress)
    blocks = {name: float(np.median(v[1:steps])) for name, v in plain.timings_ms.items()}
    step_ms = float(np.median(sum(plain.timings_ms.values())[1:steps]))
    return pstats.Stats(profile), blocks, step_ms, steps - 1


def markdown(setup: str, top: int, duration_s: float | None = None) -> str:
    title, extra = SETUPS[setup]
    if duration_s is not None:
        extra = deep_merge(extra, {"simulation": {"duration_s": duration_s}})
        title = f"{title} (run for {duration_s:g} s)"
    config = load_scenario(ROOT / "sumo_scenarios" / "straight_road", extra=extra)
    net = build_network(config.directory, config.network)
    stats, blocks, step_ms, steps = profiled_run(config, net)
    modules: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    functions: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for key, (_, calls, own, _, _) in stats.stats.items():
        module, function = where(key)
        for table, name in ((modules, module), (functions, function)):
            table[name][0] += own
            table[name][1] += calls
    total = sum(own for own, _ in modules.values())
    per_step = 1e3 / steps

    def rows(table: dict[str, list[float]], quote: str) -> list[str]:
        ranked = sorted(table.items(), key=lambda kv: -kv[1][0])
        out = [f"| {quote}{name}{quote} | {own * per_step:.3f} | {own / total:.1%} | "
               f"{calls / steps:.1f} |" for name, (own, calls) in ranked[:top]]
        if len(ranked) > top:
            rest = sum(own for _, (own, _) in ranked[top:])
            out.append(f"| {len(ranked) - top} more | {rest * per_step:.3f} | "
                       f"{rest / total:.1%} | |")
        return out

    head = ["| own time per step [ms] | share | calls per step |", "| --- | --- | --- | --- |"]
    return "\n".join([
        f"Profile of {title}: {steps} steps, load average {load_text()}. Unprofiled, "
        f"the same set-up's median step is {step_ms:.2f} ms (block medians: "
        + ", ".join(f"{name} {value:.2f}" for name, value in blocks.items())
        + f"); under the profiler the steps' own times sum to {total * per_step:.2f} ms "
        "per step.", "",
        "| module " + head[0], head[1], *rows(modules, ""), "",
        "| function " + head[0], head[1], *rows(functions, "`"), ""])


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="profile_step.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("setup", choices=sorted(SETUPS), help="what to profile")
    parser.add_argument("--top", type=int, default=12,
                        help="rows per table (default 12), the rest summed in one row")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated seconds instead of the set-up's own")
    parser.add_argument("--out", type=Path, help="write the markdown here (default: print it)")
    args = parser.parse_args(argv)
    if args.top < 1:
        parser.error(f"--top: expected a positive number of rows, got {args.top}")
    if args.duration is not None and not args.duration >= 0.3:
        parser.error(f"--duration: expected at least 0.3 s (three steps), got {args.duration}")
    text = markdown(args.setup, args.top, args.duration)
    if args.out is None:
        print(text, end="")
        return 0
    args.out.parent.mkdir(parents=True, exist_ok=True)
    partial = args.out.with_suffix(args.out.suffix + ".partial")
    partial.write_text(text)
    partial.replace(args.out)  # nothing half-written left at OUT
    return 0


if __name__ == "__main__":
    sys.exit(main())
