"""The command line shared by the joint scheme's scripts: [CONDITION] [SEED] [DURATION_S],
CONDITION a key of studies.experiment.SCHEME_CONDITIONS; bad input is one line, exit 2."""

from __future__ import annotations

import contextlib
import sys
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import NoReturn

from dynaroute_sumo.config import ConfigError, ScenarioConfig, deep_merge, load_scenario
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS

ROOT = Path(__file__).resolve().parents[1]


def parse(prog: str, argv: list[str], default: str) -> tuple[str, int, float]:
    """(condition, seed, duration [s]) from argv, or exit 2 with one line."""
    condition = argv[0] if argv else default
    try:
        seed = int(argv[1]) if len(argv) > 1 else 0
        duration = float(argv[2]) if len(argv) > 2 else 10.0
    except ValueError:
        fail(prog, "SEED: expected a whole number, DURATION_S: a number of seconds, got "
              f"{' '.join(argv[1:3])!r}")
    if condition not in SCHEME_CONDITIONS:
        fail(prog, f"expected one of {', '.join(SCHEME_CONDITIONS)}, got {condition!r}")
    return condition, seed, duration


def seeds_duration_conditions(prog: str, argv: list[str], default_seeds: int,
                              default_conditions: tuple[str, ...], extra: str = ""
                              ) -> tuple[int, float, list[str], list[str]]:
    """(seeds, duration [s], conditions, the rest) of a study script's ``SEEDS DURATION_S
    [EXTRA] CONDITIONS`` (``extra`` names the one argument some scripts take before
    CONDITIONS, left in the rest for the script to read), or exit 2 with one line: SEEDS a
    whole number >= 1, DURATION_S finite and positive, CONDITIONS comma-separated keys of
    SCHEME_CONDITIONS, nothing after them."""
    names = ["SEEDS", "DURATION_S", *([extra] if extra else []), "CONDITIONS"]
    if len(argv) > len(names):
        fail(prog, f"expected at most {' '.join(names)}, got {len(argv)} arguments")
    try:
        seeds = int(argv[0]) if argv else default_seeds
        duration = float(argv[1]) if len(argv) > 1 else 10.0
    except ValueError:
        fail(prog, "expected SEEDS (whole number) DURATION_S (seconds), got "
              f"{' '.join(argv[:2])!r}")
    if seeds < 1 or not 0 < duration < float("inf"):
        fail(prog, f"SEEDS must be at least 1 and DURATION_S positive, got {seeds} and "
              f"{duration}")
    at = len(names) - 1
    conditions = argv[at].split(",") if len(argv) > at else list(default_conditions)
    for c in conditions:
        parse(prog, [c], c)  # exit 2 on an unknown condition
    return seeds, duration, conditions, argv[2:at]


def config(prog: str, condition: str, seed: int, duration: float,
           extra: dict) -> ScenarioConfig:
    """The condition's scenario with ``extra`` merged in, or exit 2 with one line."""
    folder, fragment = SCHEME_CONDITIONS[condition]
    try:
        return load_scenario(ROOT / "sumo_scenarios" / folder, extra=deep_merge(
            fragment, deep_merge(extra, {"simulation": {"duration_s": duration,
                                                         "seed": seed}})))
    except ConfigError as err:
        fail(prog, str(err))


def fail(prog: str, message: str) -> NoReturn:
    """One line on stderr, ``PROG: error: MESSAGE``, and exit 2 (the scripts' bad input)."""
    print(f"{prog}: error: {message}", file=sys.stderr)
    sys.exit(2)


@contextlib.contextmanager
def decide_wrapped(wrapper: Callable) -> Iterator[None]:
    """Within the block every ``SchemeRunner.decide(runner, inst)`` is
    ``wrapper(original, runner, inst)``: the scripts' way to see (or re-solve) each deciding
    step's instance in a real run; restored on leaving, also on an error."""
    from dynaroute_sumo.joint.scheme import SchemeRunner

    original = SchemeRunner.decide
    SchemeRunner.decide = lambda runner, inst: wrapper(original, runner, inst)
    try:
        yield
    finally:
        SchemeRunner.decide = original
