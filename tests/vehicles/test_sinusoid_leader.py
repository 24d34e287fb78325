"""The sinusoidal leader (Plexe's string-stability test): its speed is the sinusoid at
every step, it broadcasts no more than the horizon T, and the amplification ratios."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pandas as pd
import pytest

from dynaroute_sumo.config import ConfigError, load_scenario
from dynaroute_sumo.sim.metrics import oscillation_ratios
from dynaroute_sumo.vehicles.leader import SinusoidLeader, leader_plan_length, make_leader
from dynaroute_sumo.vehicles.states import VehicleStates

ROOT = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "straight_road"


def _config(**sinusoid):
    return load_scenario(ROOT, extra={"leader": {"mode": "sinusoid", "sinusoid": sinusoid},
                                      "controller": {"name": "dmpc"}})


def _states(t, s, v):
    n = len(s)
    return VehicleStates(t=t, s=np.asarray(s, float), x=np.asarray(s, float), y=np.zeros(n),
                         speed=np.asarray(v, float), accel=np.zeros(n),
                         heading=np.zeros(n), lane=np.zeros(n, dtype=int))


def test_speed_is_the_sinusoid_at_every_step_and_the_plan_covers_the_horizon_only():
    config = _config(amplitude_mps=1.5, frequency_hz=0.25, start_s=1.0)
    leader = make_leader(config, np.array([20.0, 15.0]))
    assert isinstance(leader, SinusoidLeader)
    led = np.array([True, True])
    # t = 2 s: phase 2 pi 0.25 (2 - 1) = pi / 2, v = v0 + 1.5; at 2.1 s: v0 + 1.5 cos(0.05 pi)
    states = _states(2.0, [100.0, 50.0], [21.5, 16.5])
    v_next = 1.5 * np.cos(0.05 * np.pi)
    np.testing.assert_allclose(leader.next_speed(states, led), [20 + v_next, 15 + v_next])
    np.testing.assert_allclose(leader.acceleration(states, led), (v_next - 1.5) / 0.1)
    plans = leader.plans(states, led)
    T = config.controller.dmpc.horizon_steps
    assert leader_plan_length(config) == T < config.controller.dmpc.leader_plan_steps
    assert plans.shape == (2, T + 1, 3)
    t = 2.0 + 0.1 * np.arange(T + 1)
    np.testing.assert_allclose(plans[0, :, 1], 20 + 1.5 * np.sin(2 * np.pi * 0.25 * (t - 1)),
                               atol=1e-12)
    # before t0 the leader cruises
    early = _states(0.5, [0.0], [20.0])
    assert leader.acceleration(early, np.array([True, False]))[0] == 0.0


def test_a_sinusoid_beyond_the_vehicle_limits_is_refused():
    with pytest.raises(ConfigError, match="leader.sinusoid.amplitude_mps.*peak acceleration"):
        _config(amplitude_mps=3.0, frequency_hz=0.2)  # 2 pi 0.2 3 = 3.77 > 2.5 m/s^2
    with pytest.raises(ConfigError, match="within \\[0, vehicle.max_speed_mps"):
        _config(amplitude_mps=21.0, frequency_hz=0.001)


def test_amplification_ratios_by_hand():
    """Leader amplitude 1 m/s, follower 1 0.5 m/s, follower 2 1 m/s: ratios 0.5 and 2; the
    spacing errors 2 cm then 5 cm: ratio 2.5 from follower 2."""
    t = np.arange(0, 10, 0.1)
    wave = np.sin(2 * np.pi * 0.2 * t)
    rows = []
    for i, (amp, err) in enumerate(((1.0, 0.0), (0.5, 0.02), (1.0, 0.05))):
        rows.append(pd.DataFrame({"t": t, "platoon": "p0", "index": i, "vehicle": f"p0.{i}",
                                  "speed_mps": 20 + amp * wave,
                                  "spacing_error_m": err * wave}))
    ratios = oscillation_ratios(pd.concat(rows), t_from=0.0).set_index("index")
    np.testing.assert_allclose(ratios["speed_ratio"].to_numpy(), [np.nan, 0.5, 2.0],
                               rtol=1e-3)
    assert np.isnan(ratios.loc[1, "spacing_error_ratio"])
    assert ratios.loc[2, "spacing_error_ratio"] == pytest.approx(2.5, rel=1e-3)
