#!/usr/bin/env python3
"""Do the joint scheme's executed offsets buy anything themselves?

    .venv/bin/python scripts/joint_offsets_worth.py [SEEDS] [DURATION_S] [CONDITIONS]

defaults: 5 seeds, 10 s, the judged conditions multihop,straight_case2,lane_merge.

Each joint run (DynaRoute's data routing) keeps going as it would. On every optimised
step a copy of the optimiser in its state before the step (``copy.deepcopy``) decides the
same instance without valuing the front's zero-offset twins (``value_twins = False``: the
selection as it was before it did), and the run's own decision is compared with it
(executed vectors that differ: the decisions the twins change). Where the decision
without the twins has offsets (|p*| >= 0.1 m or |v*| >= 0.1 m/s of a platoon, the
scheme's ``with_offsets``), its X and the same X with its offsets (p*, v*, a*) set to
zero, routing, holds and slots kept, are evaluated on the step's instance by
``optimizer.evaluate``, as the optimiser evaluates them. Such a step counts as

- offsets buy Y: zeroing them loses more Y than ``joint.y_tie`` x |Y_greedy| (the
  selection rule's tie);
- offsets lower J only: no such loss, but zeroing them raises J = J_track + J_comm;
- ride along: neither (the routing, hold and slot part of X carries the point);
- zeroed infeasible: the zeroed X violates the gap constraint G (kept apart; with zero
  offsets the first follower keeps its spacing, so only an infeasible instance gives it).

The steps with offsets that the run itself executes are counted too.
"""

from __future__ import annotations

import copy
import sys
import tempfile
from pathlib import Path

import joint_condition
import numpy as np

from dynaroute_sumo.joint.optimizer import JointInstance, evaluate, greedy_point
from dynaroute_sumo.joint.scheme import with_offsets
from dynaroute_sumo.sim.runner import execute

PROG = "joint_offsets_worth"
CONDITIONS = ("multihop", "straight_case2", "lane_merge")
CLASSES = ("offsets buy Y", "offsets lower J only", "ride along", "zeroed infeasible")


def zeroed(inst: JointInstance, x: np.ndarray, to: np.ndarray | None = None) -> np.ndarray:
    """X (3G + 3P,) with its offsets set to zero (or to ``to``, (P, 3)), routing, holds
    and slots kept."""
    out = np.array(x, dtype=float)
    out[3 * inst.n_packets:] = 0.0 if to is None else np.ravel(to)
    return out


def compare(inst: JointInstance, x: np.ndarray, y_tie: float, to: np.ndarray | None = None
            ) -> tuple[str, float, float]:
    """(class, J of X, J of its zeroed twin): which of :data:`CLASSES` the executed X's
    offsets fall in, X and the twin (offsets ``to``, default zero) evaluated as
    populations of one row each (so each row has its own bits), the Y tolerance
    ``y_tie`` x |Y_greedy| as the optimiser's selection takes it."""
    ev = evaluate(inst, np.stack([x, zeroed(inst, x, to), greedy_point(inst)]),
                  blocks=(1, 2))
    y, j = ev["Y"], ev["J_track"] + ev["J_comm"]
    if ev["G"][1] > 0:
        kind = CLASSES[3]
    elif y[0] - y[1] > y_tie * max(abs(y[2]), 1e-9):
        kind = CLASSES[0]
    elif j[1] > j[0]:
        kind = CLASSES[1]
    else:
        kind = CLASSES[2]
    return kind, float(j[0]), float(j[1])


def classify(inst: JointInstance, x: np.ndarray, y_tie: float,
             to: np.ndarray | None = None) -> str:
    """The class alone (:func:`compare`)."""
    return compare(inst, x, y_tie, to)[0]


class _Probe:
    """On each optimised step, decides the instance once more on a copy of the optimiser
    without the twins, then lets the run decide, and classifies the offsets of the
    decision without the twins; the run's decision is what the run executes (the copy
    changes nothing the run does)."""

    def __init__(self, y_tie: float):
        self.y_tie = y_tie
        self.steps = 0
        self.executed = 0  # steps whose executed point (the run's) has offsets
        self.without = 0  # steps whose decision without the twins has offsets
        self.changed = 0  # steps where the twins change the executed vector
        self.counts = dict.fromkeys(CLASSES, 0)
        self.unreachable = 0  # steps where the rate limit keeps zero out of this step's bounds
        self.ride_vs_reachable = 0  # ride along against the reachable offsets nearest zero
        self.j_raise: list[float] = []  # J(X) / J(zeroed) - 1 of the steps they ride along

    def __call__(self, original, runner, inst):
        real = runner.optimizer
        runner.optimizer = copy.deepcopy(real)
        runner.optimizer.value_twins = False
        try:
            without = original(runner, inst)
        finally:
            runner.optimizer = real
        d = original(runner, inst)
        if d is None:
            return d
        self.steps += 1
        self.executed += with_offsets(d.offsets)
        self.changed += not np.array_equal(d.x, without.x)
        if with_offsets(without.offsets):
            self.without += 1
            kind, j, j_zero = compare(inst, without.x, self.y_tie)
            self.counts[kind] += 1
            if kind == CLASSES[2]:
                self.j_raise.append(j / max(j_zero, 1e-12) - 1.0)
            plain = inst.plain_offsets
            zero_out_of_reach = bool(np.any(plain != 0.0))  # plain: the nearest reachable
            self.unreachable += zero_out_of_reach
            self.ride_vs_reachable += (classify(inst, without.x, self.y_tie, plain)
                                       if zero_out_of_reach else kind) == CLASSES[2]
        return d


def _row(condition: str, seed: str, probes: list[_Probe]) -> str:
    """One line of the table: the probes' counts summed (a run's, or a condition's)."""
    counts = [sum(p.counts[k] for p in probes) for k in CLASSES]
    raises = [r for p in probes for r in p.j_raise]
    raise_ = f"{100 * np.median(raises):.2f}%" if raises else "-"
    total = {k: sum(getattr(p, k) for p in probes)
             for k in ("steps", "executed", "without", "unreachable", "ride_vs_reachable",
                       "changed")}
    return (f"| {condition} | {seed} | {total['steps']} | {total['executed']} | "
            f"{total['without']} | " + " | ".join(map(str, counts)) + f" | {raise_} | "
            f"{total['unreachable']} | {total['ride_vs_reachable']} | {total['changed']} |")


def main(argv: list[str]) -> int:
    seeds, duration, conditions, _ = joint_condition.seeds_duration_conditions(
        PROG, argv, 5, CONDITIONS)
    # every run's config before the first line of the table: bad input leaves no table
    configs = {(c, s): joint_condition.config(PROG, c, s, duration, {
        "joint": {"scheme": "joint"}, "data": {"enabled": True, "router": "dynaroute"}})
        for c in conditions for s in range(seeds)}
    print(f"`scripts/joint_offsets_worth.py {seeds} {duration:g} {','.join(conditions)}`: "
          "per joint run, the optimised steps with executed offsets; the steps where the "
          "same state decided without valuing the zero-offset twins has offsets, and "
          "whether those offsets buy Y, only lower J, or ride along (zeroed with routing, "
          "holds and slots kept); zero out of reach: the rate limit keeps zero outside the "
          "step's bounds; ride along (reachable): against the reachable offsets nearest "
          "zero instead; the last column, the steps where the twins change the executed "
          "decision")
    print()
    print("| condition | seed | optimised steps | steps with offsets "
          "| without twins: steps with offsets | offsets buy Y "
          "| offsets lower J only | ride along | zeroed infeasible "
          "| median J raise when riding | zero out of reach | ride along (reachable) "
          "| decisions the twins change |")
    print("|" + " --- |" * 13)
    for c in conditions:
        probes = []
        for s in range(seeds):
            p = _Probe(configs[c, s].joint.y_tie)
            with tempfile.TemporaryDirectory() as tmp, joint_condition.decide_wrapped(p):
                execute(configs[c, s], Path(tmp), "offsets_worth", plots=False)
            probes.append(p)
            print(_row(c, str(s), [p]), flush=True)
        if seeds > 1:
            print(_row(c, "all", probes), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
