#!/usr/bin/env python3
"""What deciding only every ``joint.period_steps`` steps costs: Y and PDR against
deciding every step, in the joint experiment's judged conditions, paired by seed.

    .venv/bin/python scripts/joint_period.py [SEEDS] [DURATION_S] [PERIODS] [CONDITIONS]

defaults: 5 seeds, 10 s, periods 2,3,5, conditions multihop,straight_case2,lane_merge.

Y of a run is the sum over its steps of eq. 25's Y of what the step executes: on a
deciding step the executed decision's Y (scheme.parquet's Y); on a step in between,
nothing is re-decided (joint/scheme.py: the DMPC keeps the last executed offsets, the
packets go to the MAC routed by DynaRoute), so the step's Y is the model's Y of that:
each head-of-line packet on DynaRoute's best next hop, sent now in the earliest free
frame, with the offsets in force.

- "Y lost, same states": 1 - Y / Y_deciding within the period's run, where Y_deciding
  takes on the in-between steps the Y the scheme would have executed by deciding then
  (a copy of the optimiser solves that step's instance); the same states, so this is
  what skipping the decisions costs in the model.
- "Y lost vs the period-1 run": 1 - Y(period) / Y(1) of the same seed; the runs part
  after the first skipped step (other queues, other packets valued), so this mixes the
  decision's value with the runs' divergence.

Both as the mean over seeds with the paired 95% t-interval; the PDR difference to the
period-1 run likewise. No step time: the copy's solves on the in-between steps would
count in it (the bench's joint rows time period_steps = 2 without them).
"""

from __future__ import annotations

import copy
import sys
import tempfile
from pathlib import Path

import joint_condition
import numpy as np
import pandas as pd
from scipy import stats

from dynaroute_sumo.joint import scheme as scheme_module
from dynaroute_sumo.joint.optimizer import evaluate, greedy_point
from dynaroute_sumo.sim.runner import execute

PROG = "joint_period"
CONDITIONS = ("multihop", "straight_case2", "lane_merge")


class _InForce:
    """Records, per step of a run, the Y of what the joint scheme executes and the Y it
    would have executed had it decided that step (a copy of the optimiser solves the
    step's instance, so the run itself is not changed)."""

    def __init__(self):
        self.y: list[tuple[float, float]] = []  # (executed, deciding this step)
        self.original = scheme_module.SchemeRunner.assign

    def __enter__(self):
        probe = self

        def assign(runner, view, heads):
            deciding = runner.step % runner.cfg.period_steps == 0  # assign adds one
            if deciding:
                before = len(runner.records)
                probe.original(runner, view, heads)
                y = runner.records[-1]["Y"] if len(runner.records) > before else 0.0
                probe.y.append((y, y))
                return
            found = runner.candidates(view, heads)
            inst = runner.instance(view, [c for *_, c in found])
            executed = decided = 0.0
            if inst.packets:
                x = greedy_point(inst)
                x[3 * inst.n_packets:] = runner.executed.ravel()
                executed = float(evaluate(inst, x[None])["Y"][0])
                own = runner.optimizer
                runner.optimizer = copy.deepcopy(own)
                try:
                    decided = runner.decide(inst).Y
                finally:
                    runner.optimizer = own
            probe.y.append((executed, decided))
            probe.original(runner, view, heads)

        scheme_module.SchemeRunner.assign = assign
        return self

    def __exit__(self, *exc):
        scheme_module.SchemeRunner.assign = self.original


def _run(condition: str, seed: int, duration: float, period: int) -> dict:
    config = joint_condition.config(PROG, condition, seed, duration, {
        "joint": {"scheme": "joint", "period_steps": period},
        "data": {"enabled": True, "router": "dynaroute"}})
    with tempfile.TemporaryDirectory() as tmp, _InForce() as probe:
        summary, _ = execute(config, Path(tmp), "period", plots=False)
    y = np.array(probe.y).reshape(-1, 2)
    return {"condition": condition, "seed": seed, "period": period, "Y": y[:, 0].sum(),
            "Y_deciding": y[:, 1].sum(), "pdr": summary["pdr"]}


def _interval(values: np.ndarray) -> str:
    if len(values) < 2:
        return f"{values.mean():+.4f}"
    half = stats.t.ppf(0.975, len(values) - 1) * values.std(ddof=1) / np.sqrt(len(values))
    return f"{values.mean():+.4f} [{values.mean() - half:+.4f}, {values.mean() + half:+.4f}]"


def main(argv: list[str]) -> int:
    seeds, duration, conditions, rest = joint_condition.seeds_duration_conditions(
        PROG, argv, 5, CONDITIONS, extra="PERIODS")
    try:
        periods = [int(p) for p in rest[0].split(",")] if rest else [2, 3, 5]
    except ValueError:
        joint_condition.fail(PROG, f"PERIODS: expected whole numbers like 2,3,5, got {rest[0]!r}")
    if any(p < 1 for p in periods):
        joint_condition.fail(PROG, "PERIODS must be at least 1")
    periods = sorted(set(periods) - {1})  # period 1 is the reference, run once per seed
    rows = [_run(c, s, duration, p) for c in conditions for s in range(seeds)
            for p in [1, *periods]]
    table = pd.DataFrame(rows)
    print("| condition | period_steps | seeds | Y lost, same states (mean [95% t]) "
          "| Y lost vs the period-1 run | PDR | PDR - PDR(1) (mean [95% t]) |")
    print("|" + " --- |" * 7)
    for c in conditions:
        base = table[(table.condition == c) & (table.period == 1)].set_index("seed")
        for p in [1, *periods]:
            r = table[(table.condition == c) & (table.period == p)].set_index("seed")
            same = (1.0 - r.Y / r.Y_deciding).to_numpy()
            runs = (1.0 - r.Y / base.Y).to_numpy()
            print(f"| {c} | {p} | {len(r)} | {_interval(same)} | {_interval(runs)} | "
                  f"{r.pdr.mean():.4f} | {_interval((r.pdr - base.pdr).to_numpy())} |",
                  flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
