"""Leader models (vehicles/leader.py): seeded, within the vehicle's limits, and predicting
no more than the horizon when the leader cannot know its future."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.vehicles.leader import (
    LEADERS,
    StochasticLeader,
    TrafficLeader,
    front_vehicle_speeds,
    leader_plan_length,
    make_leader,
    ou_step,
)
from dynaroute_sumo.vehicles.profile import leader_acceleration
from dynaroute_sumo.vehicles.states import VehicleStates

ROOT = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "straight_road"


def _config(mode="stochastic", seed=0, **stochastic):
    extra = {"leader": {"mode": mode, "stochastic": stochastic}, "simulation": {"seed": seed}}
    return load_scenario(ROOT, extra=extra)


def _states(t, s, v, a):
    n = len(s)
    return VehicleStates(t=t, s=np.asarray(s, float), x=np.asarray(s, float), y=np.zeros(n),
                         speed=np.asarray(v, float), accel=np.asarray(a, float),
                         heading=np.zeros(n), lane=np.zeros(n, dtype=int))


def _drive(config, steps=300):
    """Accelerations and speeds of two stochastic leaders over ``steps`` steps."""
    leader = make_leader(config, np.array([20.0, 20.0]))
    dt, led = config.simulation.step_s, np.array([True, True])
    s, v, out_a, out_v = np.zeros(2), np.full(2, 20.0), [], []
    for k in range(steps):
        a = leader.acceleration(_states(k * dt, s, v, np.zeros(2)), led)
        v_next = leader.next_speed(_states(k * dt, s, v, a), led)
        s, v = s + 0.5 * (v + v_next) * dt, v_next
        out_a.append(a.copy())
        out_v.append(v.copy())
    return np.array(out_a), np.array(out_v)


def test_stochastic_leader_is_seeded():
    a0, _ = _drive(_config(seed=3))
    a1, _ = _drive(_config(seed=3))
    a2, _ = _drive(_config(seed=4))
    np.testing.assert_array_equal(a0, a1)
    assert not np.allclose(a0, a2)
    # the two leaders draw independent processes
    assert not np.allclose(a0[:, 0], a0[:, 1])


def test_stochastic_leader_deviates_from_profile_within_limits():
    config = _config(sigma_mps2=3.0)  # far beyond the limits, so clipping must act
    a, v = _drive(config)
    t = 0.1 * np.arange(len(a))
    profile = leader_acceleration(t, config.leader.profile)
    assert np.max(np.abs(a[:, 0] - profile)) > 1.0
    assert a.min() >= config.vehicle.a_min_mps2 - 1e-12
    assert a.max() <= config.vehicle.a_max_mps2 + 1e-12
    assert v.min() >= -1e-9 and v.max() <= config.vehicle.max_speed_mps + 1e-9


def test_ou_process_statistics():
    """Stationary standard deviation sigma and autocorrelation exp(-lag / tau)."""
    rng = np.random.default_rng(0)
    sigma, tau, dt = 0.5, 2.0, 0.1
    w = rng.standard_normal(4000) * sigma  # start stationary
    series = []
    for _ in range(200):
        w = ou_step(w, rng.standard_normal(len(w)), sigma, tau, dt)
        series.append(w)
    series = np.array(series)
    assert series[-1].std() == pytest.approx(sigma, rel=0.05)
    lag = int(round(tau / dt))
    corr = np.mean(series[-1] * series[-1 - lag]) / sigma**2
    assert corr == pytest.approx(np.exp(-1.0), abs=0.05)


def test_plan_length_is_the_horizon_when_the_future_is_unknown():
    T = _config().controller.dmpc.horizon_steps
    assert leader_plan_length(_config("profile")) == _config().controller.dmpc.leader_plan_steps
    assert leader_plan_length(_config("stochastic")) == T
    assert leader_plan_length(_config("traffic")) == T
    states = _states(5.0, [700.0, 650.0], [20.0, 20.0], [0.3, -0.2])
    led = np.array([True, True])
    for mode in ("stochastic", "traffic"):
        config = _config(mode)
        leader = make_leader(config, np.array([20.0, 20.0]))
        if mode == "stochastic":
            leader.acceleration(states, led)
        assert leader.plans(states, led).shape == (2, T + 1, 3)


def test_stochastic_plan_is_the_conditional_mean_not_the_future():
    """The plan holds the profile plus w(k) phi^j: it does not depend on the draws to
    come (two leaders with the same w but different futures broadcast the same plan), and
    the future it realises differs from it."""
    config = _config()
    st = config.leader.stochastic
    a, b = (StochasticLeader(config, np.array([20.0])) for _ in range(2))
    b.rng = np.random.default_rng(99)  # another future
    states = _states(0.0, [700.0], [20.0], [0.0])
    led = np.array([True])
    for leader in (a, b):
        leader.w[:] = 0.4
        leader.acceleration(states, led)
    plan_a, plan_b = a.plans(states, led), b.plans(states, led)
    np.testing.assert_array_equal(plan_a, plan_b)
    phi = np.exp(-config.simulation.step_s / st.tau_s)
    np.testing.assert_allclose(plan_a[0, 1:6, 2], 0.4 * phi ** np.arange(1, 6))
    # what the leader then does is not what it announced
    realised = []
    for k in range(1, 6):
        realised.append(a.acceleration(_states(0.1 * k, [700.0], [20.0], [0.0]), led)[0])
    assert not np.allclose(realised, plan_a[0, 1:6, 2])


def test_traffic_leader_predicts_a_decaying_acceleration():
    config = _config("traffic")
    leader = TrafficLeader(config, np.array([20.0]))
    plan = leader.plans(_states(3.0, [700.0], [20.0], [-1.0]), np.array([True]))
    decay = np.exp(-0.1 * np.arange(21) / config.leader.traffic.predict_decay_s)
    np.testing.assert_allclose(plan[0, :, 2], -decay)
    assert np.isnan(leader.next_speed(_states(3.0, [700.0], [20.0], [-1.0]),
                                      np.array([True]))).all()  # SUMO drives it


def test_front_vehicle_brakes_at_random_seeded_times():
    config = _config("traffic")
    tr = config.leader.traffic
    v = front_vehicle_speeds(config.leader, 20.0, 600, 0.1, np.random.default_rng(1))
    again = front_vehicle_speeds(config.leader, 20.0, 600, 0.1, np.random.default_rng(1))
    other = front_vehicle_speeds(config.leader, 20.0, 600, 0.1, np.random.default_rng(2))
    np.testing.assert_array_equal(v, again)
    assert not np.array_equal(v, other)
    assert v.min() < 20.0 - 0.9 * tr.brake_mps2 * tr.brake_duration_s  # it did brake
    assert v.min() >= 0.0 and v.max() <= 20.0
    assert np.all(v[: int(tr.first_brake_s / 0.1) + 1] == 20.0)
    dv = np.diff(v) / 0.1
    assert dv.min() >= -tr.brake_mps2 - 1e-9 and dv.max() <= tr.recover_mps2 + 1e-9


def test_dmpc_leader_plan_steps_follow_the_mode():
    from dynaroute_sumo.control.dmpc import DmpcController

    assert DmpcController(_config("stochastic")).leader_plan_steps == 20
    profile = dataclasses.replace(_config("profile"))
    assert DmpcController(profile).leader_plan_steps == 50


def test_unknown_mode_is_refused():
    from dynaroute_sumo.config import ConfigError

    with pytest.raises(ConfigError, match="leader.mode"):
        _config("psychic")


@pytest.mark.parametrize("mode", sorted(LEADERS))
def test_make_leader_builds_each_mode_from_the_table_and_only_the_profile_takes_kernels(mode):
    """make_leader calls LEADERS[mode] with the kernels for every mode; only the profile
    leader (a profile of fewer than 8 rows, as here) plans with them."""
    kernels = object()
    leader = make_leader(_config(mode), np.array([20.0, 20.0]), kernels)
    assert type(leader) is LEADERS[mode]
    assert getattr(leader, "kernels", None) is (kernels if mode == "profile" else None)
    assert make_leader(_config(mode), np.array([20.0, 20.0])).__dict__.get("kernels") is None
