"""``[controller.dmpc] compiled`` against numpy on the 30 s straight road (DMPC, channel).

usage: bench_compiled.py [REPEAT] [SCENARIO]

Runs the scenario REPEAT times (default 5) each way, alternating in one process after a
warm-up run each way (which compiles or loads the kernels), and prints the medians (min-max)
of the per-run medians of the step's blocks (as ``make bench`` does), the DMPC step and the
real-time factor, and whether every recorded column came out bit-identical. Then it times
a fresh process's first compiled step twice, with an empty numba cache (the first run on a
machine, which compiles) and with the cache just written (every later run).
"""

from __future__ import annotations

import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.sim.cosim import STEP_BLOCKS, run
from dynaroute_sumo.sumo import build_network
from dynaroute_sumo.sumo.routes import write_routes
from dynaroute_sumo.vehicles.platoon import Roster

ROOT = Path(__file__).resolve().parents[1]
FIRST_STEP = """
import time
t0 = time.perf_counter()
from pathlib import Path
from dynaroute_sumo.config import load_scenario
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
DmpcController(config).step(states, roster.topology, Inbox.from_states(states, 50))
print(time.perf_counter() - t0)
"""


def one_run(config, net: Path):
    with tempfile.TemporaryDirectory(prefix="dynaroute-compiled-") as tmp:
        routes = write_routes(Path(tmp) / "routes.rou.xml", config, Roster.from_config(config))
        return run(config, net, routes)


def first_step_s(scenario: Path, cache: str) -> float:
    env = dict(os.environ, NUMBA_CACHE_DIR=cache)
    out = subprocess.run([sys.executable, "-c", FIRST_STEP.format(scenario=str(scenario))],
                         env=env, capture_output=True, text=True, check=True, timeout=900)
    return float(out.stdout.split()[-1])


def spread(values: list[float]) -> str:
    return f"{statistics.median(values):.3f} ({min(values):.3f}-{max(values):.3f})"


def main(argv: list[str]) -> int:
    repeat = int(argv[0]) if argv else 5
    scenario = Path(argv[1]) if len(argv) > 1 else ROOT / "sumo_scenarios" / "straight_road"
    configs = {mode: load_scenario(scenario, None,
                                   {"controller": {"dmpc": {"compiled": mode == "compiled"}}})
               for mode in ("numpy", "compiled")}
    net = build_network(configs["numpy"].directory, configs["numpy"].network)
    rows = {mode: [] for mode in configs}
    last = {}
    for config in configs.values():
        one_run(config, net)  # warm-up: imports, caches, the kernels
    for _ in range(repeat):
        for mode, config in configs.items():
            data = one_run(config, net)
            total = sum(data.timings_ms.values())
            row = {name: float(np.median(data.timings_ms[name])) for name in STEP_BLOCKS}
            row["DMPC step"] = data.controller_stats["dmpc_solve_ms_median"]
            row["whole step"] = float(np.median(total))
            row["real-time factor"] = config.steps * config.simulation.step_s / (
                float(total.sum()) / 1e3)
            rows[mode].append(row)
            last[mode] = data.recorder.columns
    load = os.getloadavg()
    print(f"{scenario.name}, {repeat} runs each way, alternating; "
          f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, load average "
          f"{load[0]:.1f} {load[1]:.1f} {load[2]:.1f}")
    print(f"{'median (min-max)':34s} {'numpy':>22s} {'compiled':>22s}  speed-up")
    for key in ("control", "DMPC step", "comm", "whole step", "real-time factor"):
        a, b = ([r[key] for r in rows[m]] for m in configs)
        up = statistics.median(a) / statistics.median(b)
        if key == "real-time factor":  # larger is faster
            up = 1 / up
        print(f"{key + (' [ms per step]' if key != 'real-time factor' else ''):34s} "
              f"{spread(a):>22s} {spread(b):>22s}  {up:.2f}")
    same = all(np.asarray(last["numpy"][k]).tobytes() == np.asarray(last["compiled"][k]).tobytes()
               for k in last["numpy"])
    print(f"recorded columns bit-identical: {same}")
    with tempfile.TemporaryDirectory(prefix="dynaroute-numba-") as cache:
        cold = first_step_s(scenario, cache)
        warm = first_step_s(scenario, cache)
    print(f"a fresh process's first compiled DMPC step, imports included: {cold:.1f} s with "
          f"an empty numba cache (compiling), {warm:.1f} s with it written")
    return 0 if same else 1


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
