#!/usr/bin/env python3
"""The joint scheme's trade-off curve: one run per J budget (joint.j_budget) in one of
the joint experiment's conditions, with what the executed decisions bought and cost.

    .venv/bin/python scripts/joint_budget_curve.py [CONDITION] [SEED] [DURATION_S]

CONDITION is a key of studies.experiment.SCHEME_CONDITIONS (default multihop).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import joint_condition
import pandas as pd

from dynaroute_sumo.sim.runner import execute

BUDGETS = (0.0, 0.1, 1.0, 10.0, 100.0)


def main(argv: list[str]) -> int:
    condition, seed, duration = joint_condition.parse("joint_budget_curve", argv, "multihop")
    # every configuration checked before the table starts
    configs = [joint_condition.config("joint_budget_curve", condition, seed, duration, {
        "joint": {"scheme": "joint", "j_budget": budget},
        "data": {"enabled": True, "router": "dynaroute"}}) for budget in BUDGETS]
    print("| j_budget | PDR | Y gain: (sum Y - sum Y_greedy) / sum Y_greedy | mean J / J_0 "
          "| steps with offsets | non-greedy | held | max |p*| [m] | max |a| [m/s^2] "
          "| min gap [m] |")
    print("|" + " --- |" * 10)
    for budget, config in zip(BUDGETS, configs, strict=True):
        with tempfile.TemporaryDirectory() as tmp:
            summary, run = execute(config, Path(tmp), "curve", plots=False)
            r = pd.read_parquet(run / "scheme.parquet")
        p_star = r.filter(regex="^p_star_").abs().max(axis=1).max()
        print(f"| {budget:g} | {summary['pdr']:.4f} | "
              f"{(r.Y - r.Y_greedy).sum() / r.Y_greedy.sum():+.4f} | "
              f"{(r.J / r.J_0).mean():.3f} | {int(r.with_offsets.sum())} | "
              f"{int(r.non_greedy.sum())} | {int((r.held > 0).sum())} | {p_star:.2f} | "
              f"{summary['max_abs_accel_follower_mps2']:.3f} | {summary['min_gap_m']:.2f} |",
              flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
