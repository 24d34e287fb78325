"""The joint scheme's instance from the step's state: the topology in force (after the
lane merge a follower's J_comm is about its new predecessor, not the roster's), the stale
costs S_f and the candidates' values."""

from types import SimpleNamespace

import numpy as np
import pytest

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.joint.scheme import SchemeRunner
from dynaroute_sumo.vehicles.platoon import Roster


def _qp(T, follower, h, wp=1.0, wv=1.0, pred_weight=1.0, second_weight=0.0, second=0,
        pred=None):
    """A DMPC's ``last_qp`` for one follower (by default behind the vehicle before it,
    its leader the second neighbour)."""
    return {"f": np.array([follower]), "h": h, "r_p": np.zeros((1, T)),
            "r_v": np.zeros((1, T)), "wp": np.array([wp]), "wv": np.array([wv]),
            "pred": np.array([follower - 1 if pred is None else pred]),
            "pred_weight": np.array([pred_weight]),
            "second": np.array([second]), "second_weight": np.array([second_weight])}


def _controller(config, qp, T):
    return SimpleNamespace(last_qp=qp, gp=np.eye(T), gv=np.eye(T),
                           cfg=config.controller.dmpc)


def test_followers_take_the_predecessor_of_the_topology_in_force(lane_merge):
    config = load_scenario(lane_merge)
    roster = Roster.from_config(config)
    head, tail = 4, 3  # the merge makes p1.0 follow p0.3
    T = 20
    qp = _qp(T, head, np.eye(T)[None])
    controller = _controller(config, qp, T)
    runner = SchemeRunner(config, roster, controller)
    view = SimpleNamespace(accel=np.zeros(len(roster.ids)))
    before = runner._followers(view, T, config.simulation.step_s)
    assert before[0].predecessor == -1  # p1.0 leads its own platoon in the roster
    runner.topology = roster.topology.with_predecessor(head, tail, 0)
    after = runner._followers(view, T, config.simulation.step_s)
    assert after[0].node == head and after[0].predecessor == tail


def test_followers_inverse_and_stale_cost_follow_a_changed_qp(straight_road):
    """The scheme keeps H^-1 and S_f from the step before while they hold: a new Hessian
    or a new predecessor acceleration gives the new values."""
    from dynaroute_sumo.joint.optimizer import stale_cost

    config = load_scenario(straight_road)
    roster = Roster.from_config(config)
    T, dt = 20, config.simulation.step_s
    h = np.eye(T)[None] * 2.0
    qp = _qp(T, 1, h)
    controller = _controller(config, qp, T)
    runner = SchemeRunner(config, roster, controller)
    view = SimpleNamespace(accel=np.zeros(len(roster.ids)))
    first = runner._followers(view, T, dt)[0]
    assert np.allclose(first.h_inv, np.eye(T) / 2.0)
    qp["h"] = np.eye(T)[None] * 4.0
    view.accel[0] = 3.0  # the predecessor brakes hard: more than stale_accel_mps2
    second = runner._followers(view, T, dt)[0]
    assert np.allclose(second.h_inv, np.eye(T) / 4.0)
    t = dt * np.arange(1, T + 1)
    assert second.stale_cost == stale_cost(1.0, 1.0, t, 3.0) > first.stale_cost


def test_stale_cost_follows_the_horizon_and_step_and_its_store_is_bounded(straight_road):
    """S_f depends on the horizon's times: a new horizon or step length gives the new S_f,
    not the one kept for the old times; and the kept values stay bounded in number."""
    from dynaroute_sumo.joint import scheme
    from dynaroute_sumo.joint.optimizer import stale_cost

    config = load_scenario(straight_road)
    roster = Roster.from_config(config)
    dt = config.simulation.step_s

    def qp(T):
        return _qp(T, 1, np.eye(T)[None] * 2.0)

    controller = _controller(config, qp(20), 20)
    runner = SchemeRunner(config, roster, controller)
    view = SimpleNamespace(accel=np.zeros(len(roster.ids)))
    accel = config.joint.stale_accel_mps2
    assert runner._followers(view, 20, dt)[0].stale_cost \
        == stale_cost(1.0, 1.0, dt * np.arange(1, 21), accel)
    controller.last_qp, controller.gp, controller.gv = qp(10), np.eye(10), np.eye(10)
    short = runner._followers(view, 10, dt)[0].stale_cost
    assert short == stale_cost(1.0, 1.0, dt * np.arange(1, 11), accel)
    assert runner._followers(view, 10, 2 * dt)[0].stale_cost \
        == stale_cost(1.0, 1.0, 2 * dt * np.arange(1, 11), accel) != short
    for k in range(scheme.STALE_CACHE + 5):  # a new predecessor acceleration every step
        view.accel[0] = 3.0 + 1e-3 * k
        assert runner._followers(view, 10, dt)[0].stale_cost \
            == stale_cost(1.0, 1.0, dt * np.arange(1, 11), view.accel[0])
        assert len(runner._stale) <= scheme.STALE_CACHE


def test_candidates_are_valued_each_with_its_own_kinds_model(straight_road):
    """_next_hops divides each candidate's path value by the success probability the
    router valued it with: the V2I model for an RSU, the V2V model with the relay's
    expected contention for a vehicle, on a list that mixes both."""
    config = load_scenario(straight_road, extra={"joint": {"candidates": 4}})
    roster = Roster.from_config(config)
    runner = SchemeRunner(config, roster, SimpleNamespace())
    nv = 4  # nodes 0-3 vehicles, 4-5 RSUs
    hops = np.array([4, 1, 5, 2])  # RSU, vehicle, RSU, vehicle
    values = np.array([0.9, 0.8, 0.7, 0.6])  # already in the router's order
    runner.router = SimpleNamespace(scores=lambda view, i, packet: (hops, values, 3))

    def success(bits, d, v2i, n=1):
        """A V2I model and a V2V one that differ, the latter falling with contention."""
        d = np.asarray(d, dtype=float)
        return 0.95 * np.exp(-d / 400.0) if v2i else 0.8 * np.exp(-d / 200.0) / np.asarray(n)

    pos = np.column_stack([[0.0, 40.0, 60.0, 90.0, 70.0, 120.0], np.zeros(6)])
    view = SimpleNamespace(
        links=SimpleNamespace(nodes=SimpleNamespace(
            n_vehicles=nv, position=pos, velocity=np.zeros((6, 2)))),
        queue=np.zeros(6, int), channel=config.channel, now=0.0, success=success,
        contention=np.array([1.0, 2.0, 3.0, 1.0, 1.0, 1.0]))
    packet = SimpleNamespace(size_bits=config.data.packet_bits, created_s=0.0)
    choices = runner._next_hops(view, 0, packet)
    assert choices.hops.tolist() == hops.tolist()
    assert choices.v2i.tolist() == [True, False, True, False]
    d = pos[hops, 0]  # the sender at x = 0, nobody moves
    by_hand = [success(0, d[0], True), success(0, d[1], False, 2.0),
               success(0, d[2], True), success(0, d[3], False, 3.0)]
    assert choices.base == pytest.approx(values / np.array(by_hand), rel=1e-12)


def test_offsets_move_a_followers_targets_by_its_neighbours_that_do_not_move_with_it(
        lane_merge):
    """FollowerCost's gains, by hand: the DMPC moves each neighbour term by the
    follower's offset less the neighbour's, weighted g / w as in its targets."""
    config = load_scenario(lane_merge)
    roster = Roster.from_config(config)
    g = config.controller.dmpc
    T, wp, wv = 20, 40.0, 25.0
    view = SimpleNamespace(accel=np.zeros(len(roster.ids)))
    # p0.2 (node 2): its predecessor p0.1 moves with it, its leader p0.0 does not
    qp = _qp(T, 2, np.eye(T)[None], wp, wv, pred_weight=0.5, second_weight=1.0, second=0)
    runner = SchemeRunner(config, roster, _controller(config, qp, T))
    f = runner._followers(view, T, config.simulation.step_s)[0]
    assert f.gain == pytest.approx((g.g_position_weight / wp, g.g_speed_weight / wv))
    assert f.cross_gains == ()
    # p0.1 (node 1): its predecessor is the leader (no second neighbour's weight)
    qp = _qp(T, 1, np.eye(T)[None], wp, wv, pred_weight=0.5, second_weight=0.0, second=0)
    runner.controller.last_qp = qp
    f = runner._followers(view, T, config.simulation.step_s)[0]
    assert f.gain == pytest.approx((0.5 * g.g_position_weight / wp,
                                     0.5 * g.g_speed_weight / wv))
    # after the merge p1.0 (node 4) follows p0.3, a follower of platoon 0: p1.0 leads its
    # platoon in the roster, so the scheme gives it no offset, and its predecessor term
    # moves back by platoon 0's (its second neighbour p0.0 moves with nobody): a negative
    # gain on platoon 0
    head, tail = 4, 3
    runner.topology = roster.topology.with_predecessor(head, tail, 0)
    runner.controller.last_qp = _qp(T, head, np.eye(T)[None], wp, wv, pred_weight=1.0,
                                    second_weight=1.0, second=0)
    f = runner._followers(view, T, config.simulation.step_s)[0]
    assert f.gain == (0.0, 0.0)
    (q, cp, cv), = f.cross_gains
    assert q == 0 and (cp, cv) == pytest.approx((-g.g_position_weight / wp,
                                                 -g.g_speed_weight / wv))


@pytest.mark.parametrize("merged", [False, True])
def test_the_optimisers_target_shift_is_the_dmpcs(straight_road, lane_merge, merged):
    """What the optimiser's follower model moves each follower's targets by (FollowerCost's
    gains on the platoons' offsets_shift) is what the DMPC adds to them: on the
    straight road's two platoons, and after the lane merge, where p1.0 (a leader in the
    roster, so without offsets) follows p0.3 and the chain has one leader."""
    from dynaroute_sumo.control.dmpc import DmpcController
    from dynaroute_sumo.joint.optimizer import offsets_shift

    config = load_scenario(lane_merge if merged else straight_road,
                           extra={"controller": {"name": "dmpc"}})
    roster = Roster.from_config(config)
    ctrl = DmpcController(config)
    delta = np.array([[0.7, -0.2, 0.1], [-0.4, 0.3, -0.5]])  # platoons p0, p1
    follower = roster.index > 0
    ctrl.offsets[follower] = delta[np.array([int(p[1]) for p in roster.platoon])[follower]]
    f = np.arange(1, len(roster.ids)) if merged else np.flatnonzero(follower)
    # the predecessor-leader topology: the chain in front, its leader the second
    pred = f - 1
    second = np.zeros_like(f) if merged else np.where(f < 4, 0, 4)
    rng = np.random.default_rng(3)
    trust = rng.uniform(0.2, 1.0, len(f))
    m2 = np.where(pred != second, 1.0, 0.0)
    wp, wv = rng.uniform(20.0, 40.0, len(f)), rng.uniform(10.0, 20.0, len(f))
    dp, dv = ctrl._offset_shift(f, pred, second, trust, m2, wp, wv)
    T = ctrl.horizon
    qp = {"f": f, "h": np.eye(T)[None].repeat(len(f), 0), "r_p": np.zeros((len(f), T)),
          "r_v": np.zeros((len(f), T)), "wp": wp, "wv": wv, "pred": pred,
          "pred_weight": trust, "second": second, "second_weight": m2}
    runner = SchemeRunner(config, roster, _controller(config, qp, T))
    shift = offsets_shift(delta, ctrl.t_k)
    crossed = 0
    for k, i in enumerate(f):
        (cp, cv), cross = runner._shift_gains(qp, k, int(i))
        crossed += len(cross)
        own = runner.member[i]
        want_p, want_v = cp * shift[0][own], cv * shift[1][own]
        for q, xp, xv in cross:
            want_p, want_v = want_p + xp * shift[0][q], want_v + xv * shift[1][q]
        assert dp[k] == pytest.approx(want_p, abs=1e-12)
        assert dv[k] == pytest.approx(want_v, abs=1e-12)
    assert np.abs(dp).max() > 0.1  # the offsets do move them
    assert crossed == (1 if merged else 0)  # p1.0's predecessor term, after the merge
