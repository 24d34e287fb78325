"""The joint optimiser (eq. 25) on small hand-made instances (no SUMO)."""

from pathlib import Path

import numpy as np
import pytest

from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.joint.optimizer import (
    FollowerCost,
    JointInstance,
    JointOptimizer,
    PacketChoices,
    _gap,
    dmpc_cost,
    evaluate,
    expected_cost,
    follower_response,
    front_of,
    greedy_point,
    offsets_shift,
    select,
    stale_cost,
)
from dynaroute_sumo.vehicles.dynamics import longitudinal_model, prediction_matrices

T = 20
REACH = 150.0
SCENARIO = Path(__file__).resolve().parents[2] / "sumo_scenarios" / "straight_road"


def _follower(node=1, predecessor=0, stale=0.0):
    phi, gamma = prediction_matrices(*longitudinal_model(0.1, 0.5), T)
    gp, gv = gamma[:, 0, :], gamma[:, 1, :]
    wp, wv = 20.5, 10.5
    H = 2.0 * (np.eye(T) + wp * gp.T @ gp + wv * gv.T @ gv)
    return FollowerCost(H, np.linalg.inv(H), np.zeros(T), np.zeros(T), wp, wv, gp, gv, 0,
                        node, predecessor, stale)


def _flat_success(d, n, v2i):
    """0.9 per contender on any link within reach (the reach is applied by evaluate)."""
    return np.where(v2i, 0.95, 0.9) ** np.asarray(n, dtype=float) * np.ones_like(d)


def _instance(packets, positions, frames=10, channels=2, discount=0.97, stale=0.0,
              beacon=lambda d, n: 0.9 ** np.asarray(n) * np.ones_like(d), collide=0.0):
    """Nodes: 0 the leader, 1 its follower (the source unless said otherwise), then relays;
    everyone at 20 m/s along x."""
    pos = np.array(positions, dtype=float)
    vel = np.tile([20.0, 0.0], (len(pos), 1))
    return JointInstance(packets=packets, position=pos, velocity=vel,
                         followers=[_follower(stale=stale)], n_platoons=1,
                         horizon_t=0.1 * np.arange(1, T + 1), spacing=10.0, safe_gap=3.2,
                         bounds=np.array([[[-3.0, 3.0], [-6.0, 6.0], [-2.5, 2.5]]]),
                         success=_flat_success, beacon_success=beacon, reach_v2v=REACH,
                         reach_v2i=400.0, interference_m=700.0, frames=frames,
                         channels=channels, frame_s=0.002, step_s=0.1, hold_steps=10,
                         discount=discount, collide=collide)


def _edge_case():
    """The follower (source) 0.8 m beyond the reach of relay A, well within B's: A is worth
    twice B per unit success."""
    positions = [[100.0, 0.0], [80.0, 0.0], [80.0 + REACH + 0.8, 0.0], [180.0, 0.0]]
    packet = PacketChoices(1, np.array([2, 3]), np.array([2.0, 1.0]), np.array([False, False]))
    return _instance([packet], positions)


def _x(inst, choice, hold, code, offsets):
    return np.concatenate([choice, hold, code, np.ravel(offsets)]).astype(float)[None]


def test_offset_shifts_by_hand():
    dp, dv = offsets_shift(np.array([[1.0, 2.0, 0.5]]), np.array([1.0, 2.0]))
    assert dp[0] == pytest.approx([1 + 2 + 0.25, 1 + 4 + 1.0])
    assert dv[0] == pytest.approx([2.5, 3.0])


def test_gap_constraint_by_hand():
    """G = max over platoons and the horizon of 2W + margin - (d - dp): the first follower
    moved ahead by dp must keep safe_gap (3.2 m) of the spacing d (10 m) to its leader."""
    inst = _edge_case()
    offsets = np.array([[0.0, 0.0, 0.0], [3.0, 0.0, 0.0], [2.0, 2.0, 0.0], [3.0, 2.0, 1.0],
                        [0.0, 2.0, -2.5]])
    G = evaluate(inst, np.vstack([_x(inst, [0], [0], [0], o) for o in offsets]))["G"]
    # dp's largest over t = 0.1 .. 2.0 s: 0, 3, 2 + 2 * 2, 3 + 2 * 2 + 1 * 2^2 / 2, and
    # 2 t - 1.25 t^2 at t = 0.8 s (inside the horizon, not at its end): 0.8
    assert G == pytest.approx([3.2 - 10.0, 3.2 - 7.0, 3.2 - 4.0, 3.2 - 1.0, 3.2 - 9.2])
    assert G[3] > 0 and np.all(G[[0, 1, 2, 4]] < 0)  # only the fourth is infeasible
    # two platoons: the tighter one sets G
    dp = np.zeros((1, 2, 3))
    dp[0, 0] = [0.5, 1.0, -2.0]
    dp[0, 1] = [8.0, 2.0, 0.0]
    assert _gap(inst, dp) == pytest.approx([3.2 - 2.0])


def test_dmpc_surrogate_is_exact_for_the_unconstrained_qp():
    inst = _edge_case()
    f = inst.followers[0]
    f.r_p[:] = 0.3  # the follower is a little off its targets already
    offsets = np.array([[[0.7, -0.4, 0.3]]])
    dp, dv = offsets_shift(offsets[:, 0], inst.horizon_t)
    rp, rv = f.r_p - dp[0], f.r_v - dv[0]
    # brute force: the inputs minimising the shifted problem, by least squares ...
    A = np.vstack([np.sqrt(f.wp) * f.gp, np.sqrt(f.wv) * f.gv, np.eye(T)])
    b = -np.concatenate([np.sqrt(f.wp) * rp, np.sqrt(f.wv) * rv, np.zeros(T)])
    U = np.linalg.lstsq(A, b, rcond=None)[0]
    # ... costed against the unshifted targets
    direct = f.wp * np.sum((f.r_p + f.gp @ U) ** 2) + f.wv * np.sum((f.r_v + f.gv @ U) ** 2) \
        + U @ U
    assert dmpc_cost(inst, offsets)[0] == pytest.approx(direct, rel=1e-9)
    assert dmpc_cost(inst, np.zeros((1, 1, 3)))[0] < dmpc_cost(inst, offsets)[0]


@pytest.mark.parametrize("products", ["einsum", "blas"])
def test_a_followers_targets_move_by_its_gains_on_each_platoons_offsets(products):
    # follower b of platoon 1 that its offsets do not move, whose neighbour platoon 0's
    # offsets move back by half of them, is follower b of platoon 0 moved by -1/2 of them
    def instance(b_platoon, gain, cross_gains):
        inst = _edge_case()
        a, b = _follower(), _follower(node=2)
        a.r_p[:], b.r_p[:], b.r_v[:] = 0.3, -0.2, 0.1
        b.platoon, b.gain, b.cross_gains = b_platoon, gain, cross_gains
        inst.followers, inst.n_platoons, inst.products = [a, b], 2, products
        return inst

    offsets = np.random.default_rng(5).uniform(-1.0, 1.0, (3, 2, 3))
    crossed = follower_response(instance(1, (0.0, 0.0), ((0, -0.5, -0.4),)), offsets)
    plain = follower_response(instance(0, (-0.5, -0.4), ()), offsets)
    assert crossed[0] == pytest.approx(plain[0], rel=1e-12)
    assert crossed[1] == pytest.approx(plain[1], rel=1e-12, abs=1e-12)
    # and its own platoon's offsets, which do not move it, change nothing of it
    moved = offsets.copy()
    moved[:, 1] += 0.5
    again = follower_response(instance(1, (0.0, 0.0), ((0, -0.5, -0.4),)), moved)
    assert again[0] == pytest.approx(crossed[0], rel=1e-12)


def test_expected_cost_and_stale_cost_by_hand():
    assert expected_cost(np.array([10.0, 4.0]), np.array([[0.9, 0.5], [1.0, 1.0]])) == \
        pytest.approx([0.1 * 10 + 0.5 * 4, 0.0])
    t = np.array([0.1, 0.2])
    # wp sum (a t^2 / 2)^2 + wv sum (a t)^2 with a = 2
    assert stale_cost(3.0, 5.0, t, 2.0) == pytest.approx(
        3.0 * (0.01 ** 2 + 0.04 ** 2) + 5.0 * (0.2 ** 2 + 0.4 ** 2))


def test_y_values_the_hop_at_its_slot_and_only_moves_vehicles_the_offset_moves():
    inst = _edge_case()
    now = _x(inst, [1], [0], [0], [0, 0, 0])
    assert evaluate(inst, now)["Y"][0] == pytest.approx(0.9)  # B, one contender
    # A is out of reach at zero offsets, at any slot ...
    for k in (0, 5, 9):
        assert evaluate(inst, _x(inst, [0], [k], [0], [0, 0, 0]))["Y"][0] == 0.0
    # ... in reach a few steps after a 3 m offset, not at once (it takes time to move)
    y = [evaluate(inst, _x(inst, [0], [k], [0], [3.0, 0, 0]))["Y"][0] for k in range(10)]
    assert y[0] == 0.0 and max(y) == pytest.approx(2.0 * 0.9 * 0.97 ** int(np.argmax(y)))
    # a packet the leader sends: the offset moves followers only
    leader = PacketChoices(0, np.array([2]), np.array([1.0]), np.array([False]))
    positions = [[0.0, 0.0], [-20.0, 0.0], [REACH + 1.0, 0.0], [300.0, 0.0]]
    lead = _instance([leader], positions)
    for off in ([0, 0, 0], [3.0, 0, 0], [-3.0, 0, 0]):
        assert evaluate(lead, _x(lead, [0], [5], [0], off))["Y"][0] == 0.0


def test_rsu_hops_use_the_v2i_model():
    positions = [[100.0, 0.0], [80.0, 0.0], [300.0, 15.0]]
    rsu = PacketChoices(1, np.array([2]), np.array([1.0]), np.array([True]))
    inst = _instance([rsu], positions)
    # 220 m: beyond the V2V reach, within the RSU's; the V2I success (0.95)
    assert evaluate(inst, _x(inst, [0], [0], [0], [0, 0, 0]))["Y"][0] == pytest.approx(0.95)


def test_two_packets_on_one_link_share_it_so_y_is_not_separable():
    positions = [[100.0, 0.0], [80.0, 0.0], [180.0, 0.0], [0.0, 0.0]]
    a = PacketChoices(1, np.array([2]), np.array([1.0]), np.array([False]))
    b = PacketChoices(1, np.array([2]), np.array([1.0]), np.array([False]))
    one_frame = _instance([a, b], positions, frames=1)
    alone = [evaluate(_instance([p], positions, frames=1),
                      _x(None, [0], [0], [0], [0, 0, 0]))["Y"][0] for p in (a, b)]
    both = evaluate(one_frame, _x(None, [0, 0], [0, 0], [0, 0], [0, 0, 0]))["Y"][0]
    assert both == pytest.approx(0.9) and both < sum(alone)  # one radio: one packet a frame
    # two senders, one frame, one channel: each hears the other (N = 2 in eq. 17)
    c = PacketChoices(3, np.array([0]), np.array([1.0]), np.array([False]))
    shared = _instance([a, c], positions, frames=1, channels=1)
    y = evaluate(shared, _x(None, [0, 0], [0, 0], [0, 0], [0, 0, 0]))["Y"][0]
    assert y == pytest.approx(2 * 0.81)
    # the greedy point sends the second packet in the next frame
    assert greedy_point(_instance([a, b], positions, frames=2, channels=1))[4:6] == \
        pytest.approx([0, 1])


def test_data_sent_now_makes_beacons_less_fresh():
    positions = [[100.0, 0.0], [80.0, 0.0], [180.0, 0.0]]
    a = PacketChoices(1, np.array([2]), np.array([1.0]), np.array([False]))
    inst = _instance([a], positions, stale=50.0, collide=0.2,
                     beacon=lambda d, n: np.where(np.asarray(n) > 1, 0.2, 0.9) * np.ones_like(d))
    now, held = (evaluate(inst, _x(None, [0], [k], [0], [0, 0, 0])) for k in (0, 1))
    assert held["p_fresh"][0, 0] == pytest.approx(0.9)
    # two activations in the step: the first hop and the relay's next one
    clear = 0.8 ** 2
    assert now["p_fresh"][0, 0] == pytest.approx(0.9 * clear + 0.2 * (1 - clear))
    assert now["J_comm"][0] == pytest.approx(50.0 * (1 - 0.9 * clear - 0.2 * (1 - clear)))


def test_joint_moves_the_platoon_to_reach_the_relay_and_sequential_does_not():
    inst = _edge_case()
    inst.followers[0].r_p[:] = 0.2  # some cost at zero offsets, so J_0 > 0
    cfg = load_scenario(SCENARIO)
    # a budget that lets metres of offset through (they cost ~100 J_0 here)
    joint = JointOptimizer(cfg, seed=2, generations=6, j_budget=1e6).solve(inst)
    assert joint.choice[0] == 0 and joint.hold[0] > 0  # A, once the offset brought it
    assert np.abs(joint.offsets[0, :2]).max() >= 0.1
    assert joint.Y > 0.9 and joint.non_greedy
    opt = JointOptimizer(cfg, seed=2, generations=6, j_budget=1e6)
    routing = opt.solve(inst, free_offsets=False)
    sequential = opt.solve(inst, free_routing=False, fixed=routing.x)
    assert routing.choice[0] == 1 and routing.hold[0] == 0  # B now: A is out of reach
    assert np.allclose(sequential.offsets, 0.0) and sequential.Y == pytest.approx(0.9)


def test_executed_point_is_on_the_front_and_satisfies_the_rule():
    inst = _edge_case()
    inst.followers[0].r_p[:] = 0.2  # some cost at zero offsets, so J_0 > 0
    d = JointOptimizer(load_scenario(SCENARIO), seed=4, generations=3, j_budget=0.5).solve(inst)
    Y, J = d.front["Y"], d.front["J"]
    assert len(front_of(np.column_stack([-Y, J]), np.zeros(len(Y)))) == len(Y)
    assert d.J <= 1.5 * d.j0 + 1e-9
    on = np.flatnonzero(d.front["chosen"])
    if len(on):  # a front point, or else the fixed point (here the greedy one)
        assert Y[on[0]] == pytest.approx(d.Y) and J[on[0]] == pytest.approx(d.J)
    else:
        assert d.Y == pytest.approx(d.y0) and d.J == pytest.approx(d.j0)
    assert d.Y >= Y[J <= 1.5 * d.j0 + 1e-9].max(initial=d.y0) - 1e-9
    assert select(np.array([1.0, 2.0, 3.0]), np.array([1.0, 1.05, 2.0]), 1.0, 0.1) == 1
    # a Y gain within the tie tolerance does not buy J
    assert select(np.array([1.0, 1.0005]), np.array([1.0, 1.05]), 1.0, 0.1, 1e-3) == 0
    assert select(np.array([1.0, 1.0005]), np.array([1.0, 1.05]), 1.0, 0.1, 0.0) == 1


def test_the_zero_offset_twin_of_a_front_point_is_executed_where_the_offsets_ride_along():
    # At zero offsets relay A is out of reach, B in reach now: in one generation every
    # point sending to B has random offsets that cost more than the J budget, so without
    # the twins the greedy point (A, Y = 0) is executed; with them, B at zero offsets
    inst = _edge_case()
    inst.followers[0].r_p[:] = 0.2  # some cost at zero offsets, so J_0 > 0
    cfg = load_scenario(SCENARIO)
    with_twins = [JointOptimizer(cfg, seed=s, generations=1).solve(inst) for s in range(4)]
    without = []
    for s in range(4):
        opt = JointOptimizer(cfg, seed=s, generations=1)
        opt.value_twins = False
        without.append(opt.solve(inst))
    for d, n in zip(with_twins, without, strict=True):
        assert d.choice[0] == 1 and np.all(d.offsets == 0.0) and d.non_greedy
        assert d.Y > 0.85 and d.J == pytest.approx(d.j0)
        assert n.Y == 0.0 and not n.non_greedy  # the greedy point
        assert d.front["chosen"].sum() == 1  # the twin is on the front
        assert d.front["Y"][d.front["chosen"]][0] == d.Y


def test_twins_are_the_distinct_rows_with_other_offsets_set_to_the_plain_ones():
    plain = np.array([0.0, 0.0, 0.0, 0.5, 0.0, 0.0])
    X = np.array([[1, 0, 2, 1.0, 0.2, 0.0],
                  [1, 0, 2, 2.0, 0.2, 0.0],  # the same twin as the row before
                  [0, 1, 0, 0.5, 0.0, 0.0]])  # plain offsets already: no twin
    cols = np.array([3, 4, 5])
    assert np.array_equal(JointOptimizer._twins(X, plain, cols),
                          [[1, 0, 2, 0.5, 0.0, 0.0]])
    assert JointOptimizer._twins(X, plain, cols[:0]).shape == (0, 6)  # offsets fixed


def test_same_seed_same_decision():
    a, b = (JointOptimizer(load_scenario(SCENARIO), seed=3, generations=2, j_budget=1e6)
            .solve(_edge_case()) for _ in range(2))
    assert np.array_equal(a.x, b.x) and a.Y == b.Y and a.J == b.J


def _sinr(inst, access):
    """The instance on the SINR rule the network executes, beacons on ``access`` codes."""
    inst.rule, inst.channel = "sinr", load_scenario(SCENARIO).channel
    inst.frame_slots, inst.step_slots = 2, 100
    inst.beacon_access = np.asarray(access)
    return inst


def test_the_rule_the_network_executes_decides_the_hop():
    # A is worth twice B, eq. 18 (here 0.9 flat) rates both alike; under the SINR rule A's
    # receiver beacons in the only frame's first slot, on the other channel (half-duplex):
    # A gets nothing there
    positions = [[100.0, 0.0], [80.0, 0.0], [180.0, 0.0], [170.0, 0.0]]
    packet = PacketChoices(1, np.array([2, 3]), np.array([2.0, 1.0]), np.array([False, False]))
    cfg = load_scenario(SCENARIO)
    paper = _instance([packet], positions, frames=1, channels=2)
    paper.hold_steps = 1
    assert JointOptimizer(cfg, seed=1).solve(paper, free_offsets=False).choice[0] == 0
    sinr = _sinr(_instance([packet], positions, frames=1, channels=2), [100, 120, 1, 140])
    sinr.hold_steps = 1
    ev = evaluate(sinr, np.vstack([_x(None, [c], [0], [0], [0, 0, 0]) for c in (0, 1)]))
    assert ev["P"][0, 0] == 0.0 and ev["P"][1, 0] > 0.9
    assert JointOptimizer(cfg, seed=1).solve(sinr, free_offsets=False).choice[0] == 1
    # with the beacon elsewhere A is back
    sinr = _sinr(_instance([packet], positions, frames=1, channels=2), [100, 120, 61, 140])
    sinr.hold_steps = 1
    assert JointOptimizer(cfg, seed=1).solve(sinr, free_offsets=False).choice[0] == 0


def test_data_in_the_beacons_slot_spoils_it_under_sinr():
    # the predecessor (0) beacons in slot 1; a packet from node 3, 20 m behind the
    # follower, in frame 0 (slots 0-1) on that channel interferes with it
    positions = [[100.0, 0.0], [80.0, 0.0], [160.0, 0.0], [60.0, 0.0]]
    packet = PacketChoices(3, np.array([2]), np.array([1.0]), np.array([False]))
    inst = _sinr(_instance([packet], positions, frames=10, channels=1, stale=50.0),
                 [1, 40, 41, 42])
    frame0, frame5, held = (evaluate(inst, _x(None, [0], [h], [f], [0, 0, 0]))
                            for h, f in ((0, 0), (0, 5), (1, 0)))
    assert held["p_fresh"][0, 0] == frame5["p_fresh"][0, 0] > 0.99
    assert frame0["p_fresh"][0, 0] < 0.5 * frame5["p_fresh"][0, 0]
    assert frame0["J_comm"][0] > frame5["J_comm"][0]
    # the follower sending in the beacon's slot hears nothing (half-duplex)
    own = PacketChoices(1, np.array([2]), np.array([1.0]), np.array([False]))
    inst = _sinr(_instance([own], positions, frames=10, channels=1, stale=50.0), [1, 40, 41, 42])
    assert evaluate(inst, _x(None, [0], [0], [0], [0, 0, 0]))["p_fresh"][0, 0] == 0.0


def test_a_data_hop_that_spoils_the_relayed_copy_costs_j_and_is_avoided():
    # No beacon gets through (P_beacon = 0); the predecessor's copy goes 0 -> RSU 5 -> 1.
    # Candidate A (node 4) forwards next to the RSU and the follower, B (node 6) far away.
    positions = [[100.0, 0.0], [80.0, 0.0], [1000.0, 0.0], [180.0, 0.0], [70.0, 0.0],
                 [90.0, 10.0], [300.0, 0.0]]
    packet = PacketChoices(3, np.array([4, 6]), np.array([1.0, 1.0]), np.array([False, False]))
    cfg = load_scenario(SCENARIO)

    def instance(paths):
        inst = _instance([packet], positions, stale=50.0, collide=0.5,
                         beacon=lambda d, n: np.zeros_like(d))
        inst.interference_m, inst.n_vehicles = 50.0, 5
        inst.control_paths, inst.control_success = paths, lambda d, v2i: 0.9
        return inst

    x = np.vstack([_x(None, [c], [0], [0], [0, 0, 0]) for c in (0, 1)])
    plain = evaluate(instance([]), x)
    assert plain["J_comm"][0] == plain["J_comm"][1] == pytest.approx(50.0)
    route = lambda paths: JointOptimizer(cfg, seed=1).solve(  # noqa: E731
        instance(paths), free_offsets=False).choice[0]
    assert route([]) == 0  # greedy: A
    relayed = evaluate(instance([[[0, 5, 1]]]), x)
    # B: both hops clear, P = 0.81; A: each hop hit with probability 0.5 by A's relay
    assert relayed["p_fresh"][1, 0] == pytest.approx(0.81)
    assert relayed["p_fresh"][0, 0] == pytest.approx(0.45 ** 2)
    assert relayed["J_comm"][0] > relayed["J_comm"][1]
    assert route([[[0, 5, 1]]]) == 1



def test_a_step_without_beacons_credits_no_relayed_copy():
    # beacons.period_s > step: on the steps between beacon rounds cosim passes code -1
    # for every vehicle and sends neither beacons nor relayed copies, so no decision
    # makes anything fresh: the copy's path of the test above buys nothing then
    positions = [[100.0, 0.0], [80.0, 0.0], [1000.0, 0.0], [180.0, 0.0], [70.0, 0.0],
                 [90.0, 10.0], [300.0, 0.0]]
    packet = PacketChoices(3, np.array([4, 6]), np.array([1.0, 1.0]), np.array([False, False]))
    inst = _instance([packet], positions, stale=50.0, collide=0.5,
                     beacon=lambda d, n: np.zeros_like(d))
    inst.interference_m, inst.n_vehicles = 50.0, 5
    inst.control_paths, inst.control_success = [[[0, 5, 1]]], lambda d, v2i: 0.9
    inst.beacon_access = np.full(5, -1)
    x = np.vstack([_x(None, [c], [0], [0], [0, 0, 0]) for c in (0, 1)])
    ev = evaluate(inst, x)
    assert (ev["p_fresh"][:, 0] == 0.0).all()
    assert ev["J_comm"][0] == ev["J_comm"][1] == pytest.approx(50.0)
    cfg = load_scenario(SCENARIO)
    assert JointOptimizer(cfg, seed=1).solve(inst, free_offsets=False).choice[0] == 0


def test_the_optimiser_from_a_config_takes_every_joint_field():
    cfg = load_scenario(SCENARIO, extra={"joint": {
        "max_packets": 3, "generations": 2, "population": 20, "algorithm": "nsga2",
        "j_budget": 0.5, "y_tie": 0.01}})
    opt = JointOptimizer(cfg, 7)
    assert (opt.max_packets, opt.generations, opt.population, opt.algorithm, opt.j_budget,
            opt.y_tie, opt.seed) == (3, 2, 20, "nsga2", 0.5, 0.01, 7)
    # a field given takes the config's place, the others stay the config's
    opt = JointOptimizer(cfg, 7, generations=4)
    assert (opt.max_packets, opt.generations, opt.algorithm) == (3, 4, "nsga2")
    with pytest.raises(TypeError, match="unknown fields \\['hold_steps'\\]"):
        JointOptimizer(cfg, 7, hold_steps=2)


def test_stacked_populations_keep_their_own_bits_through_blocks():
    """evaluate(X, blocks): populations stacked into one call get, row for row, the bits
    each has when evaluated alone (solve stacks its three points on pymoo's sample). With
    ten followers J_comm's product over followers rounds a row differently beside other
    rows, so the blocks are what keeps the bits."""
    phi, gamma = prediction_matrices(*longitudinal_model(0.1, 0.5), T)
    gp, gv = gamma[:, 0, :], gamma[:, 1, :]
    rng = np.random.default_rng(3)
    followers = []
    for k in range(10):  # a chain: follower k + 1 behind k, each a little off its targets
        wp, wv = 20.5 + k, 10.5 - 0.1 * k
        H = 2.0 * (np.eye(T) + wp * gp.T @ gp + wv * gv.T @ gv)
        followers.append(FollowerCost(H, np.linalg.inv(H), rng.normal(0, 0.3, T),
                                      rng.normal(0, 0.2, T), wp, wv, gp, gv, 0, k + 1, k,
                                      float(rng.uniform(1, 50))))
    pos = np.column_stack([100.0 - 10.0 * np.arange(11), np.zeros(11)])
    inst = JointInstance(packets=[], position=pos, velocity=np.tile([20.0, 0.0], (11, 1)),
                         followers=followers, n_platoons=1,
                         horizon_t=0.1 * np.arange(1, T + 1), spacing=10.0, safe_gap=3.2,
                         bounds=np.array([[[-3.0, 3.0], [-6.0, 6.0], [-2.5, 2.5]]]),
                         success=_flat_success,
                         beacon_success=lambda d, n: 0.9 ** np.asarray(n) * (1 - d / 1e3))
    X = np.random.default_rng(1).uniform([-3, -6, -2.5], [3, 6, 2.5], size=(59, 3))
    alone = [evaluate(inst, X[:3]), evaluate(inst, X[3:])]
    stacked = evaluate(inst, X, (3,))
    for key in ("Y", "J_track", "J_comm", "p_fresh", "G"):
        assert np.array_equal(stacked[key], np.concatenate([e[key] for e in alone])), key
    # without the blocks the same stack rounds J_comm differently somewhere
    assert not np.array_equal(evaluate(inst, X)["J_comm"], stacked["J_comm"])
    assert np.ptp(stacked["J_comm"]) > 0  # the offsets move J_comm: the check is not empty


def test_front_keeps_one_of_each_distinct_point_and_drops_the_dominated():
    """front_of by hand: duplicates (exact, or equal to 9 decimals) count once, at their
    first occurrence; a tie in one objective and worse in the other is dominated;
    infeasible points are out while any point is feasible."""
    F = np.array([[1.0, 2.0],          # 0 on the front
                  [1.0, 2.0],          # 1 a copy of 0
                  [2.0, 1.0],          # 2 on the front
                  [1.0 + 1e-12, 2.0],  # 3 0 up to rounding
                  [2.0, 2.0],          # 4 dominated by 0 and 2
                  [0.5, 3.0],          # 5 on the front
                  [3.0, 0.5],          # 6 would be on the front, but infeasible
                  [2.0, 1.0],          # 7 a copy of 2
                  [1.0, 3.0]])         # 8 ties 0 in the first objective, worse in the other
    CV = np.zeros(len(F))
    CV[6] = 0.1
    assert front_of(F, CV).tolist() == [0, 2, 5]
    # none feasible: all points compete, still one of each
    assert front_of(np.array([[1.0, 1.0], [1.0, 1.0], [0.0, 2.0]]), np.ones(3)).tolist() \
        == [0, 2]


@pytest.mark.parametrize("access", [[1, 40, 41, 42], [1, 40, 41]])
def test_sinr_tables_give_each_senders_power_at_each_receiver(access):
    """The SINR tables' data powers against metrics.received_power_mw at each distance, to
    the bit: with every sender among the beaconing vehicles (read from the beacons'
    powers) and with a sender that does not beacon (node 3 past ``beacon_access``)."""
    from dynaroute_sumo.joint.optimizer import _sinr_tables
    from dynaroute_sumo.routing import metrics as m

    positions = [[100.0, 0.0], [80.0, 0.0], [160.0, 0.0], [60.0, 0.0]]
    packets = [PacketChoices(3, np.array([2, 0]), np.array([1.0, 0.5]), np.array([False, True])),
               PacketChoices(1, np.array([2]), np.array([1.0]), np.array([False]))]
    inst = _sinr(_instance(packets, positions, frames=10, channels=1), access)
    tab, c, pos = _sinr_tables(inst), inst.channel, inst.position
    senders = (3, 1)
    # each packet's candidates as the tables pad them (with its last candidate)
    for g, (hops, v2i) in enumerate((((2, 0), (False, True)), ((2, 2), (False, False)))):
        for k, (rx, rx_v2i) in enumerate(zip(hops, v2i, strict=True)):
            for h, src in enumerate(senders):
                d = np.hypot(*(pos[src] - pos[rx]))
                assert tab["data"][g, k, h] == m.received_power_mw(d, rx_v2i, c)
    for h, src in enumerate(senders):  # at the follower (node 1)
        d = np.hypot(*(pos[src] - pos[1]))
        assert tab["data_f"][0, h] == m.received_power_mw(d, False, c)
