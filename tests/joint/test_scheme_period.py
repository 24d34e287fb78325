"""joint.period_steps > 1 in real SUMO: a decision made on a deciding step is what runs
on the steps after it that do not decide."""

from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.config import deep_merge, load_scenario
from dynaroute_sumo.joint.scheme import SchemeRunner
from dynaroute_sumo.studies.bench import one_run
from dynaroute_sumo.studies.experiment import SCHEME_CONDITIONS
from dynaroute_sumo.sumo import build_network


@pytest.fixture
def multihop_period_2(straight_road: Path):
    # a large J budget and no Y tie, so that offsets are executed within a short run (at
    # the defaults, the offsets here buy less than the tie and none is executed)
    return load_scenario(straight_road, extra=deep_merge(SCHEME_CONDITIONS["multihop"][1], {
        "simulation": {"duration_s": 3.0}, "data": {"enabled": True},
        "joint": {"scheme": "joint", "period_steps": 2, "j_budget": 100.0, "y_tie": 0.0}}))


def test_offsets_and_holds_decided_on_one_step_run_on_the_next(multihop_period_2,
                                                               monkeypatch):
    config = multihop_period_2
    seen = []
    original = SchemeRunner.assign

    def assign(runner, view, heads):
        before = len(runner.records)
        state = [(p, tuple(p.route), tuple(p.plan), p.hold_until) for _, p in heads]
        original(runner, view, heads)
        seen.append({"step": runner.step, "now": view.now,
                     "decided": len(runner.records) > before,
                     "offsets": runner.controller.offsets.copy(),
                     "heads": state, "after": [(tuple(p.route), tuple(p.plan), p.hold_until)
                                               for p, *_ in state]})

    monkeypatch.setattr(SchemeRunner, "assign", assign)
    one_run(config, build_network(config.directory, config.network), "libsumo")
    deciding = [s for s in seen if s["step"] % 2 == 1]
    between = [s for s in seen if s["step"] % 2 == 0]
    assert not any(s["decided"] for s in between) and sum(s["decided"] for s in deciding) > 5
    # the DMPC tracks, on a step that does not decide, the offsets of the step before it
    moved = 0
    for prev, s in zip(seen, seen[1:], strict=False):
        if s["step"] % 2 == 0:
            assert np.array_equal(s["offsets"], prev["offsets"])
            moved += bool(np.any(np.abs(s["offsets"]) >= 0.1))
    assert moved > 0
    # nothing is re-decided there: no head gets a route, a plan or a hold from the scheme
    for s in between:
        for (_, route, plan, hold), after in zip(s["heads"], s["after"], strict=True):
            assert after == (route, plan, hold)
    # a packet held past the next step's start stays at its source through that step:
    # delivered, it arrives only after its hold ends
    held = [(p, hold) for s in deciding for (p, *_), (_, _, hold) in zip(s["heads"], s["after"],
                                                                          strict=True)
            if hold > s["now"] + config.simulation.step_s]
    for p, hold in held:
        assert p.outcome != "delivered" or p.finished_s >= hold
