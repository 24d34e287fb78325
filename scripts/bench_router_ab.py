"""DynaRoute's per-hop cost before and after a change: experiment 1's multi-hop set-up
(``SCHEME_CONDITIONS["multihop"]``, 10 s, data flows routed by DynaRoute; ``make bench``'s
"multihop" joint row) without and with ``--scheme joint``, each run a fresh process, run
alternately by another checkout's Python (before) and this one's (after), so both see the
same load.

    .venv/bin/python scripts/bench_router_ab.py BEFORE_PYTHON [REPEAT]

BEFORE_PYTHON: the interpreter of the other checkout (e.g. /work/main/.venv/bin/python);
REPEAT: runs per scheme and side (default 3). Prints per scheme the medians of the step
(wall clock, the bench's figure) and of the CPU time spent in DynaRoute's per-hop
valuation per step: ``DynaRouteRouter.next_hop`` and the ``DynaRouteRouter.scores`` calls
made outside it (the joint scheme's own; process time: less moved by other processes
than the wall clock), before and after, and the load average.
"""

from __future__ import annotations

import sys
from pathlib import Path

from bench_scale_ab import ONE_RUN, ab_arguments, ab_table, paired_row

ROOT = Path(__file__).resolve().parent.parent
ROAD = ROOT / "sumo_scenarios" / "straight_road"

# Both sides run the same code string; only names both checkouts have.
_RUN = ONE_RUN + """import json, time, numpy as np
from pathlib import Path
from dynaroute_sumo.config import deep_merge, load_scenario
from dynaroute_sumo.routing.routers import DynaRouteRouter
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS
from dynaroute_sumo.sumo import build_network
spent, depth = [0.0], [0]
def timed(method):
    def run(self, *args, **kwargs):
        if depth[0]:  # scores called by next_hop: in next_hop's time already
            return method(self, *args, **kwargs)
        depth[0] += 1
        start = time.process_time()
        try:
            return method(self, *args, **kwargs)
        finally:
            spent[0] += time.process_time() - start
            depth[0] -= 1
    return run
DynaRouteRouter.next_hop = timed(DynaRouteRouter.next_hop)
DynaRouteRouter.scores = timed(DynaRouteRouter.scores)
extra = {{"simulation": {{"duration_s": 10.0}}, "data": {{"enabled": True,
         "router": "dynaroute"}}}}
if {joint!r}:
    extra["joint"] = {{"scheme": "joint"}}
config = load_scenario(Path({road!r}), extra=deep_merge(SCHEME_CONDITIONS["multihop"][1],
                                                        extra))
result = one_run(config, build_network(config.directory, config.network), "libsumo")
step = sum(result.timings_ms.values())
print(json.dumps({{"step_ms": float(np.median(step)),
                  "router_cpu_ms": spent[0] * 1e3 / len(step)}}))
"""


def main(argv: list[str]) -> int:
    args = ab_arguments("bench_router_ab.py", __doc__, argv, 3)
    points = [(scheme, _RUN.format(road=str(ROAD), joint=joint))
              for scheme, joint in (("no scheme", False), ("--scheme joint", True))]
    return ab_table("bench_router_ab.py", args.before, args.repeat, "multi-hop, 10 s      "
                    "step ms before -> after     DynaRoute CPU ms/step before -> after",
                    points, lambda name, runs: paired_row(name, runs,
                                                          ("step_ms", "router_cpu_ms")))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
