#!/usr/bin/env python3
"""How often each NSGA setting finds the joint decision of the constructed edge case
(tests/joint/test_optimizer.py: hold the packet, move the platoon, send to the relay
that the offset brings into reach) over 20 seeds, and its median solve time.

    .venv/bin/python scripts/joint_edge_search.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests" / "joint"))

import test_optimizer as case  # noqa: E402

from dynaroute_sumo.config import load_scenario  # noqa: E402
from dynaroute_sumo.joint.optimizer import JointOptimizer  # noqa: E402


def main() -> int:
    config = load_scenario(case.SCENARIO)
    for algorithm, population in (("nsga3", 56), ("nsga2", 20), ("nsga2", 56)):
        for generations in (1, 3):
            found, ms = 0, []
            for seed in range(20):
                inst = case._edge_case()
                inst.followers[0].r_p[:] = 0.2
                t0 = time.perf_counter()
                d = JointOptimizer(config, seed=seed, generations=generations,
                                   population=population, algorithm=algorithm,
                                   j_budget=1e6).solve(inst)
                ms.append(1e3 * (time.perf_counter() - t0))
                found += d.Y > 1.0  # the relay in reach now is worth 0.9
            print(f"{algorithm} {generations} x {population}: found {found}/20, "
                  f"median {np.median(ms):.1f} ms")
    return 0


if __name__ == "__main__":
    sys.exit(main())
