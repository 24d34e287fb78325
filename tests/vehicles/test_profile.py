import numpy as np
import pytest

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.vehicles.profile import leader_acceleration, leader_position, leader_speed

PAPER = ((3.5, 5.5, 0.5), (6.0, 7.5, 1.0), (8.0, 10.0, 0.5), (14.5, 16.5, -0.5),
         (17.0, 18.5, -1.0), (19.0, 21.0, -1.0))


def test_scenario_carries_the_paper_profile(straight_road):
    assert load_scenario(straight_road).leader.profile == PAPER


@pytest.mark.parametrize(("t", "a"), [(0.0, 0.0), (3.49, 0.0), (3.5, 0.5), (5.49, 0.5),
                                      (5.5, 0.0), (6.0, 1.0), (9.0, 0.5), (15.0, -0.5),
                                      (18.0, -1.0), (20.99, -1.0), (21.0, 0.0), (29.0, 0.0)])
def test_acceleration_by_hand(t, a):
    assert leader_acceleration(t, PAPER) == pytest.approx(a)


@pytest.mark.parametrize(("t", "v"), [
    (0.0, 20.0), (3.5, 20.0), (5.5, 21.0),          # +0.5 * 2 s
    (7.5, 22.5),                                     # +1 * 1.5 s
    (10.0, 23.5), (14.5, 23.5),                      # +0.5 * 2 s
    (16.5, 22.5), (18.5, 21.0), (21.0, 19.0), (30.0, 19.0),
])
def test_speed_is_the_integral_by_hand(t, v):
    assert leader_speed(t, 20.0, PAPER) == pytest.approx(v)


def test_position_by_hand():
    # 0..3.5 s at 20 m/s: 70 m; 3.5..5.5 s: 20*2 + 0.5*0.5*4 = 41 m.
    assert leader_position(3.5, 100.0, 20.0, PAPER) == pytest.approx(170.0)
    assert leader_position(5.5, 100.0, 20.0, PAPER) == pytest.approx(211.0)


def test_vectorised_and_consistent_with_numeric_integration():
    t = np.linspace(0.0, 30.0, 30001)
    a = leader_acceleration(t, PAPER)
    v = leader_speed(t, 20.0, PAPER)
    assert a.shape == v.shape == t.shape
    v_numeric = 20.0 + np.concatenate([[0.0], np.cumsum(a[:-1] * np.diff(t))])
    assert np.max(np.abs(v - v_numeric)) < 1e-2
    s_numeric = np.concatenate([[0.0], np.cumsum(0.5 * (v[1:] + v[:-1]) * np.diff(t))])
    assert np.max(np.abs(leader_position(t, 0.0, 20.0, PAPER) - s_numeric)) < 1e-2


def test_empty_profile_is_constant_speed():
    assert leader_speed(12.0, 15.0, ()) == pytest.approx(15.0)
    assert leader_acceleration(12.0, ()) == 0.0


def test_plan_position_and_speed_are_those_of_the_single_integrals():
    from dynaroute_sumo.vehicles.profile import _position_and_speed

    rng = np.random.default_rng(2)
    for profile in (((3.5, 5.5, 0.5), (6.0, 7.5, 1.0), (14.5, 16.5, -0.5)),
                    ((1.0, 2.0, -0.5),), ((0.0, 1.0, 1.0), (0.5, 3.0, -2.0))):
        for t0 in (0.0, 3.7, *rng.uniform(0.0, 40.0, 50)):
            k = t0 + np.arange(51) * 0.1
            position, speed = _position_and_speed(k, profile)
            assert position.tobytes() == leader_position(k, 0.0, 0.0, profile).tobytes()
            assert speed.tobytes() == leader_speed(k, 0.0, profile).tobytes()
