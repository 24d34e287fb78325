"""Heterogeneous platoons: the MPC and the barrier use each vehicle's own model
([platoons.<id>.vehicle]: length, actuator lag, acceleration limits)."""

from __future__ import annotations

import numpy as np
import pytest

from dynaroute_sumo.comm.beacons import Inbox, constant_acceleration_plans
from dynaroute_sumo.config import ConfigError, load_scenario
from dynaroute_sumo.control.dmpc import DmpcController
from dynaroute_sumo.vehicles.dynamics import longitudinal_model, prediction_matrices
from dynaroute_sumo.vehicles.platoon import Roster, VehicleModels, gap_to_predecessor

from .conftest import make_states

P1 = {"length_m": 8.0, "actuator_lag_s": 0.2, "a_min_mps2": -2.0, "a_max_mps2": 0.3}


@pytest.fixture
def config(straight_road):
    # no leader profile: p1's leader could not drive the paper's +1 m/s^2 at a_max 0.3
    return load_scenario(straight_road, extra={"controller": {"name": "dmpc"},
                                               "leader": {"profile": []},
                                               "platoons": {"p1": {"vehicle": P1}}})


def test_each_vehicle_has_its_own_model_and_gap(config):
    models = VehicleModels.from_config(config)
    roster = Roster.from_config(config)
    p1 = roster.platoon == "p1"
    assert (models.length_m[p1] == 8.0).all() and (models.length_m[~p1] == 5.0).all()
    assert (models.actuator_lag_s[p1] == 0.2).all() and (models.a_max_mps2[~p1] == 2.5).all()
    # the platoon is placed and measured with its own length: 10 m bumper to bumper
    gap = gap_to_predecessor(roster.depart_pos, roster.topology.predecessor, models.length_m)
    np.testing.assert_allclose(gap[roster.index > 0], 10.0)


def test_the_mpc_predicts_and_bounds_each_follower_with_its_own_model(config):
    """Two followers in the same situation, 3 m too far back: p0's (a_max 2.5) accelerates
    beyond 0.3 m/s^2, p1's (a_max 0.3) stays at its own limit, and p1's prediction matrices
    are those of its 0.2 s lag."""
    ctrl = DmpcController(config)
    roster = Roster.from_config(config)
    models = VehicleModels.from_config(config)
    s = roster.depart_pos.copy()
    for i in np.flatnonzero(roster.index == 1):  # first followers 3 m farther back
        s[i:] -= np.where(roster.platoon[i:] == roster.platoon[i], 3.0, 0.0)
    states = make_states(0.0, s, np.full(len(s), 20.0), np.zeros(len(s)))
    inbox = Inbox.from_plans(constant_acceleration_plans(states, 20, 0.1), 0.0)
    u = ctrl.step(states, roster.topology, inbox)
    first = {p: int(np.flatnonzero((roster.platoon == p) & (roster.index == 1))[0])
             for p in ("p0", "p1")}
    assert u[first["p0"]] > 0.3 + 0.1
    assert u[first["p1"]] == pytest.approx(0.3, abs=1e-6)
    assert (u[roster.platoon == "p1"] <= 0.3 + 1e-9).all()
    _, gamma = prediction_matrices(*longitudinal_model(0.1, 0.2), 20)
    np.testing.assert_allclose(ctrl._model(np.array([first["p1"]]))[1][0], gamma[:, 0, :])
    assert not np.allclose(ctrl._model(np.array([first["p0"]]))[1][0], gamma[:, 0, :])
    assert models.a_max_mps2[first["p1"]] == 0.3


def test_the_joint_scheme_refuses_heterogeneous_platoons(straight_road):
    with pytest.raises(ConfigError, match="joint scheme needs one vehicle model"):
        load_scenario(straight_road, extra={"joint": {"scheme": "joint"},
                                            "controller": {"name": "dmpc"},
                                            "platoons": {"p1": {"vehicle": {"length_m": 7.0}}}})


def test_the_gathered_models_follow_a_changing_follower_set(config):
    """The per-follower model stacks are gathered once per follower set: a new set (one
    follower left, another order) gets its own followers' matrices, and the first set's
    come back when it returns."""
    ctrl = DmpcController(config)
    roster = Roster.from_config(config)
    followers = np.flatnonzero(roster.index > 0)
    sets = [followers, followers[1:], followers[::-1], followers]
    for f in sets:
        got = ctrl._model(f)
        assert len(got) == len(ctrl._per_vehicle)
        for mine, stack in zip(got, ctrl._per_vehicle, strict=True):
            np.testing.assert_array_equal(mine, stack[f])
    # p0's and p1's first followers have different lags, so the order mattered above
    first = [int(np.flatnonzero((roster.platoon == p) & (roster.index == 1))[0])
             for p in ("p0", "p1")]
    assert not np.array_equal(ctrl._per_vehicle[1][first[0]], ctrl._per_vehicle[1][first[1]])
