"""The control block's shortcuts (speed, issue 16) give the same bits as the full
computations they skip: each against the formula it replaces, written out here."""

import numpy as np
import pytest

from dynaroute_sumo.config import SafetyConfig
from dynaroute_sumo.control import safety as sf
from dynaroute_sumo.control.dmpc import BatchedQP

SC = SafetyConfig()


def _margin_in_full(mode, v_i, v_p, safety, a_max):
    dv = np.maximum(np.asarray(v_i, dtype=float) - np.asarray(v_p, dtype=float), 0.0)
    braking = dv * safety.tau1_s + dv * dv / (2.0 * a_max)
    d2 = dv * safety.tau2_s + 0.5 * a_max * safety.tau2_s**2
    d3 = ((dv + a_max * safety.tau3_s) ** 2 - dv * dv) / (2.0 * a_max)
    return (mode == sf.BRAKING) * braking + (mode == sf.LANE_CHANGE) * (d2 + d3)


def _gradient_in_full(mode, v_i, v_p, safety, a_max):
    dv = np.asarray(v_i, dtype=float) - np.asarray(v_p, dtype=float)
    closing = dv > 0
    braking = closing * (safety.tau1_s + dv / a_max)
    lane = closing * (safety.tau2_s + safety.tau3_s)
    return (mode == sf.BRAKING) * braking + (mode == sf.LANE_CHANGE) * lane


def _gradient_as_the_dmpc_takes_it(mode, v_i, v_p, safety, a_max):
    """The DMPC's gradient: zeros (its arrays' start) when all_following holds, else
    margin_gradient_terms."""
    mode = np.asarray(mode)
    dv = np.asarray(v_i, dtype=float) - np.asarray(v_p, dtype=float)
    if sf.all_following(mode, dv, a_max):
        return np.zeros(np.broadcast(mode, dv, a_max).shape)
    return sf.margin_gradient_terms(mode, dv, safety, a_max)


@pytest.mark.parametrize("shape", [(), (1,), (6,), (6, 20)])
def test_margins_in_following_mode_are_the_full_formulas_bits(shape):
    rng = np.random.default_rng(len(shape))
    for trial in range(200):
        mode = (np.zeros(shape, dtype=np.int64) if trial % 2
                else rng.integers(0, 3, shape))
        v_i, v_p = rng.uniform(-1.0, 30.0, shape), rng.uniform(0.0, 30.0, shape)
        if shape and trial % 5 == 0:  # non-finite terms and signed zeros
            v_i.flat[0], v_p.flat[0] = [(np.nan, 1.0), (np.inf, 2.0), (-0.0, 0.0),
                                        (0.0, -0.0), (5.0, 5.0)][trial // 5 % 5]
        a_max = rng.uniform(0.5, 3.0, shape[:1] + (1,) * max(len(shape) - 1, 0))
        with np.errstate(invalid="ignore"):
            for fast, full in ((sf.clearance_margin, _margin_in_full),
                               (_gradient_as_the_dmpc_takes_it, _gradient_in_full)):
                got = np.asarray(fast(mode, v_i, v_p, SC, a_max))
                want = np.asarray(full(mode, v_i, v_p, SC, a_max))
                assert got.shape == want.shape and got.tobytes() == want.tobytes()


def test_margins_in_following_mode_are_zero_and_nan_still_propagates():
    mode = np.zeros(3, dtype=np.int64)
    assert sf.clearance_margin(mode, [25.0, 20.0, 10.0], [20.0, 20.0, 15.0], SC,
                               2.5).tolist() == [0.0, 0.0, 0.0]
    with np.errstate(invalid="ignore"):
        assert np.isnan(sf.clearance_margin(mode, [np.nan, 1.0, 1.0], [0.0, 0.0, 0.0], SC,
                                            2.5)[0])
    # braking mode: dv = 5, tau1 = SC.tau1_s, a_max = 2.5
    assert sf.clearance_margin(np.array([1]), [25.0], [20.0], SC, 2.5)[0] == pytest.approx(
        5.0 * SC.tau1_s + 25.0 / 5.0)


def test_batched_qp_rebuilds_only_problems_whose_weights_changed():
    qp = BatchedQP(3, 9, 4)
    assert qp.changed_weights(np.ones(4), np.ones(4)).tolist() == [0, 1, 2, 3]  # first
    assert qp.changed_weights(np.ones(4), np.ones(4)).tolist() == []
    wp = np.array([1.0, 0.5, 1.0, 1.0])
    assert qp.changed_weights(wp, np.ones(4)).tolist() == [1]
    wv = np.array([1.0, 1.0, 1.0, 2.0])
    assert qp.changed_weights(wp, wv).tolist() == [3]
    assert qp.changed_weights(wp, wv, every=True).tolist() == [0, 1, 2, 3]


def test_worst_case_closing_batched_is_each_vehicle_alone():
    """One call over all followers (the loop's) gives each follower's value bit for bit,
    with one model for all and with one brake and lag per follower."""
    rng = np.random.default_rng(7)
    v_i, a_i, v_p = rng.uniform(0.0, 35.0, 40), rng.uniform(-3.0, 3.0, 40), rng.uniform(
        0.0, 35.0, 40)
    a_i[:4], v_p[4:8] = 0.0, 0.0  # phase boundaries
    lag, B = rng.uniform(0.1, 1.0, 40), rng.uniform(1.0, 4.0, 40)
    for b in (2.5, 3.0):
        shared = sf.worst_case_closing(v_i, a_i, v_p, 0.5, 2.5, b)
        own = sf.worst_case_closing(v_i, a_i, v_p, lag, B, b)
        for k in range(40):
            assert shared[k] == sf.worst_case_closing(v_i[k], a_i[k], v_p[k], 0.5, 2.5, b)
            assert own[k] == sf.worst_case_closing(v_i[k], a_i[k], v_p[k], lag[k], B[k], b)
    # (m, T) against the horizon's predecessor speeds (m, 1): broadcast
    grid = sf.worst_case_closing(v_i[:4, None], a_i[:4, None], rng.uniform(0, 30, (4, 20)),
                                 0.5, 2.5, 2.5)
    assert grid.shape == (4, 20) and np.all(grid >= 0.0)



# -- the second round (process start-up and set-up, brief C) ------------------------------


def test_rows_are_a_slice_only_when_every_row_is_selected():
    from dynaroute_sumo.control.dmpc import _rows

    x = np.arange(12.0).reshape(4, 3)
    assert _rows(np.ones(4, dtype=bool)) == slice(None)
    assert _rows(np.zeros(4, dtype=bool)) is None
    some = np.array([True, False, True, False])
    assert x[_rows(some)].tolist() == [[0.0, 1.0, 2.0], [6.0, 7.0, 8.0]]


def test_feasibility_is_the_same_with_and_without_non_finite_entries():
    from dynaroute_sumo.control.dmpc import _feasible

    rng = np.random.default_rng(3)
    T, m = 4, 6
    qp = {"a": rng.normal(size=(3, T, m)), "lbx": np.full((3, T), -2.0),
          "ubx": np.full((3, T), 2.0), "lba": np.full((3, m), -np.inf),
          "uba": np.full((3, m), np.inf)}
    U = rng.uniform(-1.0, 1.0, (3, T))
    assert _feasible(U, qp).tolist() == [True, True, True]
    U[1, 2] = 2.5  # out of its bounds
    assert _feasible(U, qp).tolist() == [True, False, True]
    U[2, 0] = np.nan  # not finite: infeasible, and the other rows are judged as before
    assert _feasible(U, qp).tolist() == [True, False, False]
    qp["uba"][0, 1] = (U[0] @ qp["a"][0])[1] - 1.0  # a violated row
    assert _feasible(U, qp).tolist() == [False, False, False]


SPECIAL = [0.0, -0.0, 1.0, -1.0, np.nan, np.inf, -np.inf, 2.0]


def test_the_clip_helper_is_numpys_bits_with_every_kind_of_bound():
    """vehicles.dynamics.clip, which the profile, the leaders, the DMPC (u and the gap
    governor) and the radar-only worst case use: np.clip's bits with a scalar lower and an
    array upper bound (the profile's), two scalars (the governor's), rows of bounds
    broadcast over a horizon (u's) and two arrays, on signed zeros, NaN and infinities."""
    import itertools

    from dynaroute_sumo.vehicles.dynamics import clip

    rng = np.random.default_rng(11)
    x = rng.normal(0.0, 10.0, 5000)
    upper = np.abs(rng.normal(0.0, 3.0, x.size))
    assert clip(x, 0.0, upper).tobytes() == np.clip(x, 0.0, upper).tobytes()
    assert clip(x, -0.2, 0.2).tobytes() == np.clip(x, -0.2, 0.2).tobytes()
    U, lo, hi = rng.normal(0.0, 3.0, (7, 20)), -rng.uniform(1, 4, 7), rng.uniform(0, 3, 7)
    assert (clip(U, lo[:, None], hi[:, None]).tobytes()
            == np.clip(U, lo[:, None], hi[:, None]).tobytes())
    pairs = np.array(list(itertools.product(SPECIAL, SPECIAL)))
    triples = np.array(list(itertools.product(SPECIAL, SPECIAL, SPECIAL)))
    with np.errstate(invalid="ignore"):
        assert (clip(pairs[:, 0], 0.0, pairs[:, 1]).tobytes()
                == np.clip(pairs[:, 0], 0.0, pairs[:, 1]).tobytes())
        assert (clip(*triples.T).tobytes() == np.clip(*triples.T).tobytes())


def test_leader_speed_limit_is_numpys_clip_with_array_bounds():
    import itertools

    from dynaroute_sumo.vehicles.leader import _speed_limited

    a, v = (np.array(c) for c in zip(*itertools.product(SPECIAL, SPECIAL), strict=True))
    with np.errstate(invalid="ignore"):
        assert (_speed_limited(a, v, 40.0, 0.1).tobytes()
                == np.clip(a, -v / 0.1, (40.0 - v) / 0.1).tobytes())


def test_leader_plans_are_the_step_by_step_loops_bits():
    from types import SimpleNamespace

    from dynaroute_sumo.vehicles import leader as ld

    vehicle = SimpleNamespace(a_min_mps2=-2.5, a_max_mps2=2.5, max_speed_mps=30.0)
    rng = np.random.default_rng(2)
    dt = 0.1
    for trial in range(50):
        m = 1 + trial % 4
        wanted = rng.normal(0.0, 3.0, (m, 21))
        speed = rng.uniform(0.0, 31.0, m + 1)
        speed[0] = [0.0, 0.05, 29.9, 15.0][trial % 4]  # stopping, at the speed limit
        states = SimpleNamespace(s=rng.uniform(0.0, 500.0, m + 1), speed=speed)
        led = np.arange(m)
        # the loops as they were written before (one clip per step, one step at a time)
        accel, v = np.empty_like(wanted), speed[led].copy()
        for j in range(wanted.shape[1]):
            a = np.clip(wanted[:, j], vehicle.a_min_mps2, vehicle.a_max_mps2)
            accel[:, j] = np.clip(a, -v / dt, (vehicle.max_speed_mps - v) / dt)
            v = v + accel[:, j] * dt
        want = np.zeros((m, 21, 3))
        want[:, 0, 0], want[:, 0, 1] = states.s[led], speed[led]
        for j in range(1, 21):
            b = accel[:, j - 1]
            want[:, j, 0] = want[:, j - 1, 0] + want[:, j - 1, 1] * dt + 0.5 * b * dt * dt
            want[:, j, 1] = want[:, j - 1, 1] + b * dt
        want[:, :, 2] = accel
        got = ld._limited_plan(wanted, states, led, vehicle, dt)
        assert got.tobytes() == want.tobytes()


def test_shifted_plans_with_one_step_count_per_plan_are_the_broadcast_ones():
    from dynaroute_sumo.comm.beacons import shift_plans

    rng = np.random.default_rng(5)
    plans = rng.uniform(0.0, 30.0, (5, 21, 3))
    for steps in (np.array([0, 1, 3, 20, 25]), np.full(5, 2)):
        got = shift_plans(plans, steps, 0.1)
        want = np.stack([shift_plans(plans[i:i + 1], int(s), 0.1)[0]
                         for i, s in enumerate(steps)])
        assert got.tobytes() == want.tobytes()
    # a scalar count still broadcasts over every plan
    assert shift_plans(plans, np.int64(4), 0.1, 25).shape == (5, 26, 3)


def test_shift_plans_of_some_rows_is_the_shift_of_those_rows():
    """The DMPC's own plans one step on (``rows``: gathered in the same pass) against the
    gathered plans shifted, by hand at the padded point, and against per-plan counts
    (the general branch: equal values, its padded accelerations -0.0 after negative ones)."""
    from dynaroute_sumo.comm.beacons import shift_plans

    plans = np.random.default_rng(2).normal(size=(7, 21, 3)) * 20
    rows = np.array([6, 0, 3, 3])
    got = shift_plans(plans, 1, 0.1, rows=rows)
    assert got.tobytes() == shift_plans(plans[rows], 1, 0.1).tobytes()
    assert got[:, :-1].tobytes() == plans[rows, 1:].tobytes()
    last = plans[rows, -1]
    assert got[:, -1, 0].tobytes() == (last[:, 0] + 0.1 * last[:, 1]).tobytes()
    assert (got[:, -1, 1] == last[:, 1]).all() and (got[:, -1, 2] == 0.0).all()
    assert np.array_equal(got, shift_plans(plans[rows], np.ones(len(rows), dtype=int), 0.1))
