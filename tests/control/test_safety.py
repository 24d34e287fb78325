"""Collision cone (eqs. 6-8) on hand-placed geometries and eq. 9's barrier by hand."""

import numpy as np
import pytest

from dynaroute_sumo.config import SafetyConfig
from dynaroute_sumo.control import safety as sf

S = SafetyConfig(safe_radius_m=1.6, tau1_s=0.3, tau2_s=0.5, tau3_s=0.5)


def test_cone_approaching_head_on_is_a_collision_course():
    beta, lam = sf.collision_cone([[0.0, 0.0]], [[20.0, 0.0]], [[50.0, 0.0]], [[10.0, 0.0]],
                                  5.0)
    assert beta[0] == pytest.approx(np.arcsin(5.0 / 50.0))
    assert lam[0] == pytest.approx(0.0)
    assert sf.on_collision_course([[0, 0]], [[20, 0]], [[50, 0]], [[10, 0]], 5.0)[0]


def test_cone_receding_is_safe():
    beta, lam = sf.collision_cone([[0.0, 0.0]], [[10.0, 0.0]], [[50.0, 0.0]], [[20.0, 0.0]],
                                  5.0)
    assert lam[0] == pytest.approx(np.pi) and lam[0] >= beta[0]


def test_cone_parallel_lanes_pass_outside_the_cone():
    # j 30 m ahead and 3.2 m to the side, i 5 m/s faster: the relative velocity points
    # atan(3.2 / 30) = 0.106 rad off r_j, outside a cone of arcsin(2 / 30.17) = 0.066 rad
    beta, lam = sf.collision_cone([[0.0, 0.0]], [[25.0, 0.0]], [[30.0, 3.2]], [[20.0, 0.0]],
                                  2.0)
    assert lam[0] == pytest.approx(np.arctan2(3.2, 30.0))
    assert beta[0] == pytest.approx(np.arcsin(2.0 / np.hypot(30.0, 3.2)))
    assert not sf.on_collision_course([[0, 0]], [[25, 0]], [[30, 3.2]], [[20, 0]], 2.0)[0]


def test_cone_without_relative_motion_is_safe():
    assert not sf.on_collision_course([[0, 0]], [[20, 0]], [[15, 0]], [[20, 0]], 5.0)[0]


def test_collision_course_within_a_horizon():
    # 10 m gap beyond the 5 m zone, closing at 0.01 m/s: contact in 1000 s
    assert sf.on_collision_course([[0, 0]], [[20.01, 0]], [[15, 0]], [[20, 0]], 5.0)[0]
    assert not sf.on_collision_course([[0, 0]], [[20.01, 0]], [[15, 0]], [[20, 0]], 5.0, 5.0)[0]


def test_following_barrier_by_hand():
    # D1 = gap = 10: h = 100 - 3.2^2 = 89.76; gap 3.2 m is the boundary
    assert sf.cbf_value(sf.FOLLOWING, 10.0, 20.0, 20.0, S, 2.5) == pytest.approx(89.76)
    assert sf.cbf_value(sf.FOLLOWING, 3.2, 25.0, 20.0, S, 2.5) == pytest.approx(0.0)
    # overlapping vehicles stay unsafe (the sign of D is kept)
    assert sf.cbf_value(sf.FOLLOWING, -4.0, 20.0, 20.0, S, 2.5) == pytest.approx(-16 - 10.24)


def test_braking_barrier_by_hand():
    # dv = 2: D^1 = 2 * 0.3 + 4 / 5 = 1.4; D = 10 - 1.4 = 8.6: h = 73.96 - 10.24
    assert sf.cbf_value(sf.BRAKING, 10.0, 22.0, 20.0, S, 2.5) == pytest.approx(63.72)
    # not closing in: the braking margin vanishes
    assert sf.cbf_value(sf.BRAKING, 10.0, 19.0, 20.0, S, 2.5) == pytest.approx(89.76)


def test_lane_change_barrier_by_hand():
    # dv = 0: D^2 = 0.5 * 2.5 * 0.25 = 0.3125; D^3 = (1.25^2 - 0) / 5 = 0.3125
    # D = 8 - 0.625 = 7.375: h = 54.390625 - 10.24
    assert sf.cbf_value(sf.LANE_CHANGE, 8.0, 20.0, 20.0, S, 2.5) == pytest.approx(44.150625)


def test_barrier_slope_and_margin_gradient():
    assert sf.barrier_slope(10.0, 1.4) == pytest.approx(17.2)
    # dv = 2: braking tau1 + dv / a_max = 0.3 + 0.8; lane change tau2 + tau3 = 1.0
    dv = np.array(22.0 - 20.0)
    assert sf.margin_gradient_terms(np.array(sf.BRAKING), dv, S, 2.5) == pytest.approx(1.1)
    assert sf.margin_gradient_terms(np.array(sf.LANE_CHANGE), dv, S, 2.5) == pytest.approx(1.0)
    assert sf.margin_gradient_terms(np.array(sf.FOLLOWING), dv, S, 2.5) == 0.0
    # not closing in: no gradient in any mode
    assert sf.margin_gradient_terms(np.array(sf.BRAKING), -dv, S, 2.5) == 0.0
    assert sf.margin_gradient_terms(np.array(sf.LANE_CHANGE), -dv, S, 2.5) == 0.0


def test_active_mode():
    modes = sf.active_mode(np.array([True, False, False]), np.array([0.0, -1.0, -0.2]), S)
    assert modes.tolist() == [sf.LANE_CHANGE, sf.BRAKING, sf.FOLLOWING]
