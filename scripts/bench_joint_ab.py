"""The joint scheme's step time before and after a change: ``make bench``'s two default
joint rows (10 s of the straight road, and of experiment 1's multi-hop set-up, data flows
on, ``--scheme joint``, NSGA-III 1 x 56), each run a fresh process, run alternately by
another checkout's Python (before) and this one's (after), so both see the same load.

    .venv/bin/python scripts/bench_joint_ab.py BEFORE_PYTHON [REPEAT]

BEFORE_PYTHON: the interpreter of the other checkout (e.g. /work/main/.venv/bin/python; it
needs ``studies.bench.joint_extra``, in every commit from 6d771e9 on);
REPEAT: runs per row and side (default 5). Prints per row the medians over the runs of
the median step (wall clock, the bench's figure) and of the median optimiser time per
decision, before and after, and the load average.
"""

from __future__ import annotations

import sys
from pathlib import Path

from bench_scale_ab import ONE_RUN, ab_arguments, ab_table, paired_row

ROAD = Path(__file__).resolve().parent.parent / "sumo_scenarios" / "straight_road"

_RUN = ONE_RUN + """import json, numpy as np, pandas as pd
from pathlib import Path
from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS
from dynaroute_sumo.sumo import build_network
condition = SCHEME_CONDITIONS["multihop"][1] if {multihop!r} else {{}}
config = load_scenario(Path({road!r}), extra=bench.joint_extra(condition))
data = one_run(config, build_network(config.directory, config.network), "libsumo")
step = sum(data.timings_ms.values())
solve = pd.DataFrame(data.scheme_records)["solve_ms"]
print(json.dumps({{"step_ms": float(np.median(step)), "solve_ms": float(solve.median())}}))
"""


def main(argv: list[str]) -> int:
    args = ab_arguments("bench_joint_ab.py", __doc__, argv, 5)
    points = [(name, _RUN.format(road=str(ROAD), multihop=multihop))
              for name, multihop in (("straight road", False), ("multi-hop", True))]
    return ab_table("bench_joint_ab.py", args.before, args.repeat,
                    "joint, 10 s          step ms before -> after (after/before)     "
                    "optimiser ms before -> after", points,
                    lambda name, runs: paired_row(name, runs, ("step_ms", "solve_ms"),
                                                  after_over_before=True))


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
