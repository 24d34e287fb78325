#!/usr/bin/env python3
"""Do the joint scheme's executed offsets buy anything themselves?

    .venv/bin/python scripts/joint_offsets_worth.py [SEEDS] [DURATION_S] [CONDITIONS]

defaults: 5 seeds, 10 s, the judged conditions multihop,straight_case2,lane_merge.

Each joint run (DynaRoute's data routing) keeps going as it would; on every optimised step
whose executed point has offsets (|p*| >= 0.1 m or |v*| >= 0.1 m/s of a platoon, the
scheme's ``with_offsets``), the executed vector X and the same X with its offsets
(p*, v*, a*) set to zero, routing, holds and slots kept, are evaluated on the step's
instance by ``optimizer.evaluate``, as the optimiser evaluates them. A step counts as

- offsets buy Y: zeroing them loses more Y than ``joint.y_tie`` x |Y_greedy| (the
  selection rule's tie);
- offsets lower J only: no such loss, but zeroing them raises J = J_track + J_comm;
- ride along: neither (the routing, hold and slot part of X carries the point);
- zeroed infeasible: the zeroed X violates the gap constraint G (kept apart; with zero
  offsets the first follower keeps its spacing, so only an infeasible instance gives it).
"""

from __future__ import annotations

import sys
import tempfile
from pathlib import Path

import joint_condition
import numpy as np

from dynaroute_sumo.joint import scheme as scheme_module
from dynaroute_sumo.joint.optimizer import JointInstance, evaluate, greedy_point
from dynaroute_sumo.joint.scheme import OFFSET_MIN
from dynaroute_sumo.sim.runner import execute

PROG = "joint_offsets_worth"
CONDITIONS = ("multihop", "straight_case2", "lane_merge")
CLASSES = ("offsets buy Y", "offsets lower J only", "ride along", "zeroed infeasible")


def zeroed(inst: JointInstance, x: np.ndarray) -> np.ndarray:
    """X (3G + 3P,) with its offsets set to zero, routing, holds and slots kept."""
    out = np.array(x, dtype=float)
    out[3 * inst.n_packets:] = 0.0
    return out


def classify(inst: JointInstance, x: np.ndarray, y_tie: float) -> str:
    """Which of :data:`CLASSES` the executed X's offsets fall in: X and its zeroed twin
    evaluated as two populations of one row each (so each row has its own bits), the Y
    tolerance ``y_tie`` x |Y_greedy| as the optimiser's selection takes it."""
    ev = evaluate(inst, np.stack([x, zeroed(inst, x), greedy_point(inst)]), blocks=(1, 2))
    if ev["G"][1] > 0:
        return CLASSES[3]
    y, j = ev["Y"], ev["J_track"] + ev["J_comm"]
    if y[0] - y[1] > y_tie * max(abs(y[2]), 1e-9):
        return CLASSES[0]
    if j[1] > j[0]:
        return CLASSES[1]
    return CLASSES[2]


class _Probe:
    """Classifies each optimised step's executed offsets right after the step decides
    (the instance is the one decided on: the controller has not reused its buffers yet);
    evaluating changes nothing the run does."""

    def __init__(self, y_tie: float):
        self.y_tie = y_tie
        self.steps = 0
        self.counts = dict.fromkeys(CLASSES, 0)
        self.original = scheme_module.SchemeRunner.decide

    def __enter__(self):
        probe, original = self, self.original

        def decide(runner, inst):
            d = original(runner, inst)
            if d is None:
                return d
            probe.steps += 1
            if np.any(np.abs(d.offsets[:, :2]) >= OFFSET_MIN):
                probe.counts[classify(inst, d.x, probe.y_tie)] += 1
            return d

        scheme_module.SchemeRunner.decide = decide
        return self

    def __exit__(self, *exc):
        scheme_module.SchemeRunner.decide = self.original


def main(argv: list[str]) -> int:
    seeds, duration, conditions, _ = joint_condition.seeds_duration_conditions(
        PROG, argv, 5, CONDITIONS)
    # every run's config before the first line of the table: bad input leaves no table
    configs = {(c, s): joint_condition.config(PROG, c, s, duration, {
        "joint": {"scheme": "joint"}, "data": {"enabled": True, "router": "dynaroute"}})
        for c in conditions for s in range(seeds)}
    print(f"`scripts/joint_offsets_worth.py {seeds} {duration:g} {','.join(conditions)}`: "
          "per joint run, the optimised steps whose executed offsets buy Y, only lower J, "
          "or ride along (zeroed with routing, holds and slots kept)")
    print()
    print("| condition | seed | optimised steps | steps with offsets | offsets buy Y "
          "| offsets lower J only | ride along | zeroed infeasible |")
    print("|" + " --- |" * 8)
    for (c, s), config in configs.items():
        with tempfile.TemporaryDirectory() as tmp, _Probe(config.joint.y_tie) as p:
            execute(config, Path(tmp), "offsets_worth", plots=False)
        n = sum(p.counts.values())
        print(f"| {c} | {s} | {p.steps} | {n} | "
              + " | ".join(str(p.counts[k]) for k in CLASSES) + " |", flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
