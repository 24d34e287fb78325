"""``[controller.dmpc] compiled`` against numpy on the 30 s straight road (DMPC, channel).

usage: bench_compiled.py [REPEAT] [SCENARIO]

Runs the scenario REPEAT times (default 5) each way, alternating in one process after a
warm-up run each way (which compiles or loads the kernels): ``make bench``'s
``compiled_runs``, printed as the medians (min-max) of the per-run medians of the control
and comm blocks, the DMPC step and the real-time factor, and whether the records came out
bit-identical. Then it times a fresh process's first compiled step twice, with an empty
numba cache (the first run on a machine, which compiles) and with the cache just written
(every later run). Bad arguments: one line, exit 2.
"""

from __future__ import annotations

import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from dynaroute_sumo.config import ConfigError, load_scenario
from dynaroute_sumo.control import compiled_kernels
from dynaroute_sumo.studies.bench import compiled_config, compiled_runs, load_text
from dynaroute_sumo.sumo import build_network

ROOT = Path(__file__).resolve().parents[1]
FIRST_STEP = """
import time
t0 = time.perf_counter()
from pathlib import Path
from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.control import compiled_kernels
from dynaroute_sumo.control.dmpc import DmpcController
from dynaroute_sumo.comm.beacons import Inbox
from dynaroute_sumo.vehicles.platoon import Roster
from dynaroute_sumo.vehicles.states import VehicleStates
import numpy as np
config = load_scenario(Path({scenario!r}), None, {{"controller": {{"dmpc": {{"compiled": True}}}}}})
roster = Roster.from_config(config)
n = len(roster.ids)
states = VehicleStates(t=0.0, s=roster.depart_pos, x=roster.depart_pos, y=np.zeros(n),
                       speed=roster.depart_speed, accel=np.zeros(n), heading=np.zeros(n),
                       lane=roster.depart_lane)
kernels = compiled_kernels(config)
DmpcController(config, kernels).step(states, roster.topology, Inbox.from_states(states, 50))
print(time.perf_counter() - t0)
"""


def first_step_s(scenario: Path, cache: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    out = subprocess.run([sys.executable, "-c", FIRST_STEP.format(scenario=str(scenario))],
                         env=env, capture_output=True, text=True, check=True, timeout=900)
    return float(out.stdout.split()[-1])


def spread(stats: dict) -> str:
    return f"{stats['median']:.3f} ({stats['min']:.3f}-{stats['max']:.3f})"


def _fail(message: str) -> int:
    print(f"bench_compiled.py: {message}", file=sys.stderr)
    return 2


def main(argv: list[str]) -> int:
    if len(argv) > 2:
        return _fail(f"expected at most REPEAT and SCENARIO, got {argv}")
    try:
        repeat = int(argv[0]) if argv else 5
    except ValueError:
        return _fail(f"REPEAT: expected a whole number, got {argv[0]!r}")
    if repeat < 1:
        return _fail(f"REPEAT: expected at least 1, got {repeat}")
    scenario = Path(argv[1]) if len(argv) > 1 else ROOT / "sumo_scenarios" / "straight_road"
    try:
        config = load_scenario(scenario)
    except ConfigError as exc:
        return _fail(str(exc))
    if config.controller.name != "dmpc":
        return _fail(f"{scenario}: controller.name: expected dmpc, got {config.controller.name!r}")
    try:  # numba is the optional extra 'compiled': without it, one line, before any run
        compiled_kernels(compiled_config(config), str(scenario))
    except ConfigError as exc:
        return _fail(str(exc))
    report = compiled_runs(config, build_network(config.directory, config.network), repeat)
    print(f"{scenario.name}, {repeat} runs each way, alternating; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
          f"{load_text()}")
    print(f"{'median (min-max)':34s} {'numpy':>22s} {'compiled':>22s}  speed-up")
    a, b = report["numpy"], report["compiled"]
    rows = [("control [ms per step]", a["per_step_ms"]["control"], b["per_step_ms"]["control"]),
            ("DMPC step [ms per step]", a["dmpc_step_ms"], b["dmpc_step_ms"]),
            ("comm [ms per step]", a["per_step_ms"]["comm"], b["per_step_ms"]["comm"]),
            ("real-time factor", a["real_time_factor"], b["real_time_factor"])]
    for key, x, y in rows:
        up = x["median"] / y["median"]
        print(f"{key:34s} {spread(x):>22s} {spread(y):>22s}  "
              f"{1 / up if key == 'real-time factor' else up:.2f}")
    print(f"recorded columns bit-identical: {report['bit_identical']}")
    with tempfile.TemporaryDirectory(prefix="dynaroute-numba-") as cache:
        cold = first_step_s(scenario, cache)
        warm = first_step_s(scenario, cache)
    print(f"a fresh process's first compiled DMPC step, imports included: {cold:.1f} s with "
          f"an empty numba cache (compiling), {warm:.1f} s with it written")
    return 0 if report["bit_identical"] else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
