"""Where a step's time goes: cProfile over the step loop of one run, as markdown.

    scripts/profile_step.py SETUP... [--top N] [--duration S] [--out-dir DIR]

Each SETUP is one of ``straight`` (the 30 s straight road, DMPC and the channel: issue 16's
200x row), ``compiled`` (the same with ``[controller.dmpc] compiled``), ``full-stack``
(10 s of the straight road with data flows, DynaRoute and the joint scheme: issue 16's 30x
row) or ``multihop`` (the joint scheme in experiment 1's multi-hop set-up: issue 15's 30 ms
row). A first run of the same set-up warms up imports and compiled kernels; the second is
profiled from its second step to its last (the run's set-up, its first step and its
results are left out). The table gives each module's and each function's own time per
step under the profiler (which inflates Python-heavy code more than C calls: the head
says by how much, against the same run's unprofiled step time); a summary table puts the
set-ups side by side by area (our control, comm, routing, joint and loop code, numpy,
pymoo, SUMO, Python's own).
"""
from __future__ import annotations

import argparse
import cProfile
import math
import pstats
import sys
from collections import defaultdict
from dataclasses import dataclass
from datetime import UTC, datetime
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from dynaroute_sumo.config import ConfigError, ScenarioConfig, deep_merge, load_scenario  # noqa: E402
from dynaroute_sumo.control import compiled_kernels  # noqa: E402
from dynaroute_sumo.studies.bench import (  # noqa: E402
    joint_extra,
    load_text,
    one_run,
    write_atomic,
)
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS  # noqa: E402
from dynaroute_sumo.sumo import build_network  # noqa: E402

SETUPS = {
    "straight": ("the 30 s straight road, DMPC and the channel", {}),
    "compiled": ("the 30 s straight road, DMPC and the channel, `[controller.dmpc] compiled`",
                 {"controller": {"dmpc": {"compiled": True}}}),
    "full-stack": ("10 s of the straight road, data flows, DynaRoute, the joint scheme",
                   joint_extra({})),  # the bench's joint rows' set-ups
    "multihop": ("10 s of experiment 1's multi-hop set-up under the joint scheme",
                 joint_extra(SCHEME_CONDITIONS["multihop"][1])),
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
    profile = cProfile.Profile()
    steps = config.steps

    def progress(done: int) -> None:  # called after each step
        if done == 1:
            profile.enable()
        elif done == steps:
            profile.disable()

    plain = one_run(config, net)
    one_run(config, net, progress=progress)
    blocks = {name: float(np.median(v[1:steps])) for name, v in plain.timings_ms.items()}
    step_ms = float(np.median(sum(plain.timings_ms.values())[1:steps]))
    return pstats.Stats(profile), blocks, step_ms, steps - 1


AREAS = (  # (area, the modules of ``where`` it sums)
    ("our control code (control/, vehicles/)", ("control/", "vehicles/")),
    ("our channel and beacons (comm/)", ("comm/",)),
    ("our routing and packet network (routing/)", ("routing/",)),
    ("our joint scheme (joint/)", ("joint/",)),
    ("our loop and SUMO interface (sim/, sumo/)", ("sim/", "sumo/")),
    ("numpy", ("numpy",)),
    ("pymoo, moocore", ("pymoo", "moocore")),
    ("SUMO (libsumo)", ("libsumo",)),
    ("Python built-ins and standard library", ("Python",)),
)


def area_of(module: str) -> str:
    return next((area for area, prefixes in AREAS if module.startswith(prefixes)), "other")


@dataclass
class Profile:
    """One set-up's profile: own time [s] and calls per module and per function, summed
    over ``steps`` profiled steps, and the unprofiled run's medians [ms]."""

    title: str
    steps: int
    step_ms: float
    blocks: dict[str, float]
    modules: dict[str, list[float]]
    functions: dict[str, list[float]]
    when: str  # "2026-12-17 23:10 UTC, load 1.0": when the profiled run ended

    @property
    def total_s(self) -> float:
        return sum(own for own, _ in self.modules.values())

    def per_step_ms(self, seconds: float) -> float:
        return 1e3 * seconds / self.steps


def setup_config(setup: str, duration_s: float | None = None) -> tuple[str, ScenarioConfig]:
    """(title, config) of a set-up; a ConfigError where it cannot run here (the compiled
    set-up without the optional numba)."""
    title, extra = SETUPS[setup]
    if duration_s is not None:
        extra = deep_merge(extra, {"simulation": {"duration_s": duration_s}})
        title = f"{title} (run for {duration_s:g} s)"
    config = load_scenario(ROOT / "sumo_scenarios" / "straight_road", extra=extra)
    compiled_kernels(config, f"profile_step.py {setup}")
    return title, config


def profile(title: str, config: ScenarioConfig) -> Profile:
    net = build_network(config.directory, config.network)
    stats, blocks, step_ms, steps = profiled_run(config, net)
    modules: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    functions: dict[str, list[float]] = defaultdict(lambda: [0.0, 0.0])
    for key, (_, calls, own, _, _) in stats.stats.items():
        module, function = where(key)
        for table, name in ((modules, module), (functions, function)):
            table[name][0] += own
            table[name][1] += calls
    when = (f"{datetime.now(UTC):%Y-%m-%d %H:%M} UTC, load "
            f"{load_text()}")
    return Profile(title, steps, step_ms, blocks, dict(modules), dict(functions), when)


HEAD = ["| own time per step [ms] | share | calls per step |", "| --- | --- | --- | --- |"]


def detail_markdown(p: Profile, top: int) -> str:
    """The set-up's prose head, then its modules' and its functions' rows (``top`` each)."""

    def rows(table: dict[str, list[float]], quote: str) -> list[str]:
        ranked = sorted(table.items(), key=lambda kv: -kv[1][0])
        out = [f"| {quote}{name}{quote} | {p.per_step_ms(own):.3f} | {own / p.total_s:.1%} | "
               f"{calls / p.steps:.1f} |" for name, (own, calls) in ranked[:top]]
        if len(ranked) > top:
            rest = sum(own for _, (own, _) in ranked[top:])
            out.append(f"| {len(ranked) - top} more | {p.per_step_ms(rest):.3f} | "
                       f"{rest / p.total_s:.1%} | |")
        return out

    return "\n".join([
        f"Profile of {p.title}: {p.steps} steps, {p.when}. Unprofiled, "
        f"the same set-up's median step is {p.step_ms:.2f} ms (block medians: "
        + ", ".join(f"{name} {value:.2f}" for name, value in p.blocks.items())
        + f"); under the profiler the steps' own times sum to "
        f"{p.per_step_ms(p.total_s):.2f} ms per step.", "",
        "| module " + HEAD[0], HEAD[1], *rows(p.modules, ""), "",
        "| function " + HEAD[0], HEAD[1], *rows(p.functions, "`"), ""])


def summary_markdown(profiles: dict[str, Profile]) -> str:
    """One table: per area, each set-up's own time per step [ms] under the profiler (and
    its share), below the unprofiled median step and the profiled sum."""
    names = list(profiles)
    lines = ["Own time per step under cProfile by area (scripts/profile_step.py; DAQP's C "
             "solve and the numba kernels count in the function that calls them).", "",
             "| area | " + " | ".join(names) + " |", "| --- |" + " --- |" * len(names),
             "| when, load average (1, 5, 15 min) | "
             + " | ".join(profiles[n].when.replace(", load ", "; ") for n in names) + " |",
             "| median step, unprofiled [ms] | "
             + " | ".join(f"{profiles[n].step_ms:.2f}" for n in names) + " |",
             "| own times summed, profiled [ms] | "
             + " | ".join(f"{profiles[n].per_step_ms(profiles[n].total_s):.2f}" for n in names)
             + " |"]
    for area in [a for a, _ in AREAS] + ["other"]:
        cells = []
        for n in names:
            p = profiles[n]
            own = sum(o for m, (o, _) in p.modules.items() if area_of(m) == area)
            cells.append(f"{p.per_step_ms(own):.3f} ({own / p.total_s:.0%})")
        lines.append(f"| {area} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(
        prog="profile_step.py", description=__doc__.split("\n\n")[0],
        formatter_class=argparse.RawDescriptionHelpFormatter, epilog=__doc__.split("\n\n", 1)[1])
    parser.add_argument("setups", nargs="+", metavar="SETUP",
                        help="what to profile: " + ", ".join(SETUPS))
    parser.add_argument("--top", type=int, default=12,
                        help="rows per table (default 12), the rest summed in one row")
    parser.add_argument("--duration", type=float, metavar="S",
                        help="simulated seconds instead of the set-ups' own")
    parser.add_argument("--out-dir", type=Path, metavar="DIR",
                        help="write DIR/profile_SETUP.md per set-up and DIR/profile_summary.md "
                        "(default: print them)")
    args = parser.parse_args(argv)
    unknown = [s for s in args.setups if s not in SETUPS]
    if unknown:
        parser.error(f"SETUP: expected one of {', '.join(SETUPS)}, got {unknown[0]!r}")
    if args.top < 1:
        parser.error(f"--top: expected a positive number of rows, got {args.top}")
    if args.duration is not None and not 0.3 <= args.duration < math.inf:
        parser.error(f"--duration: expected a finite time of at least 0.3 s (three steps), "
                     f"got {args.duration}")
    try:  # every set-up's config before the first run
        configs = {s: setup_config(s, args.duration) for s in dict.fromkeys(args.setups)}
    except ConfigError as exc:
        parser.error(str(exc))
    if args.out_dir is not None:  # before the runs: a folder that cannot be made fails now
        try:
            args.out_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            parser.error(f"--out-dir: cannot make the folder {args.out_dir}: {exc.strerror}")
    profiles = {s: profile(*configs[s]) for s in configs}
    texts = {f"profile_{s}.md": detail_markdown(p, args.top) for s, p in profiles.items()}
    texts["profile_summary.md"] = summary_markdown(profiles)
    if args.out_dir is None:
        print("\n".join(texts.values()), end="")
        return 0
    for name, text in texts.items():
        write_atomic(args.out_dir / name, text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
