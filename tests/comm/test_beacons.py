"""Beacon exchange and the inbox: who hears whom, and what the controller sees."""

import dataclasses

import numpy as np
import pytest

from dynaroute_sumo.comm.beacons import (
    BeaconExchange,
    Inbox,
    constant_acceleration_plans,
    same_channel_within,
    shift_plans,
)
from dynaroute_sumo.comm.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.config import ChannelConfig, MarkovConfig
from dynaroute_sumo.vehicles.states import VehicleStates


def _links(xs, channel):
    n = len(xs)
    pos = np.column_stack([np.array(xs, dtype=float), np.zeros(n)])
    nodes = Nodes(tuple(f"v{i}" for i in range(n)), pos, np.tile([20.0, 0.0], (n, 1)),
                  np.zeros(n, dtype=int), np.full(n, "p"), np.zeros(n, dtype=int), n)
    return build_link_graph(nodes, channel, 30.0)


def _states(n, t=0.0, speed=20.0):
    return VehicleStates(t=t, s=np.arange(n, dtype=float)[::-1] * 15, x=np.zeros(n),
                         y=np.zeros(n), speed=np.full(n, speed), accel=np.zeros(n),
                         heading=np.zeros(n), lane=np.zeros(n, dtype=int))


def test_perfect_channel_delivers_every_pair_in_range():
    c = ChannelConfig(loss_model="perfect")
    delivered, rec = BeaconExchange(c, 3, 0.1, 0).step(0.0, _links([0, 15, 900], c))
    assert delivered.tolist() == [[False, True, False], [True, False, False],
                                  [False, False, False]]
    assert rec["success"].all() and len(rec["success"]) == 2


def test_markov_channel_that_always_loses_delivers_nothing():
    c = ChannelConfig(loss_model="markov",
                      markov=MarkovConfig(p_gb=0.5, p_bg=0.5, loss_good=1.0, loss_bad=1.0))
    delivered, rec = BeaconExchange(c, 3, 0.1, 0).step(0.0, _links([0, 15, 30], c))
    assert not delivered.any() and len(rec["success"]) == 6


def test_contention_counts_same_slot_senders_in_range_of_the_receiver():
    # One slot per step and one channel: every sender collides with every other.
    c = ChannelConfig(loss_model="perfect", slot_s=0.1, channels=1)
    _, rec = BeaconExchange(c, 3, 0.1, 0).step(0.0, _links([0, 15, 30, 2000], c))
    # for each platoon pair j -> i, the third platoon vehicle interferes; the
    # background vehicle at 2000 m is out of range of every receiver
    assert (rec["n_contending"] == 2).all()
    alone = dataclasses.replace(c, slot_s=1e-6)  # 100000 slots: collisions are rare
    _, rec1 = BeaconExchange(alone, 3, 0.1, 0).step(0.0, _links([0, 15, 30, 2000], alone))
    assert rec1["sinr_db"].mean() > rec["sinr_db"].mean()


@pytest.mark.parametrize("rule", ["paper", "sinr"])
def test_paper_model_loses_beacons_and_is_seeded(rule):
    c = ChannelConfig(loss_model=rule,
                      markov=MarkovConfig(p_gb=0.15, p_bg=0.3, loss_good=0.05, loss_bad=0.9))
    links = _links([0, 15, 30, 45], c)
    a, b = BeaconExchange(c, 4, 0.1, 5), BeaconExchange(c, 4, 0.1, 5)
    ra = [a.step(0.1 * k, links)[1]["success"] for k in range(200)]
    rb = [b.step(0.1 * k, links)[1]["success"] for k in range(200)]
    assert all(np.array_equal(x, y) for x, y in zip(ra, rb, strict=True))
    ratio = np.concatenate(ra).mean()
    assert 0.4 < ratio < 0.8  # stationary Markov loss 1/3, plus fading
    other = BeaconExchange(c, 4, 0.1, 6)
    rc = [other.step(0.1 * k, links)[1]["success"] for k in range(200)]
    assert not all(np.array_equal(x, y) for x, y in zip(ra, rc, strict=True))


def test_inbox_keeps_the_last_delivered_value():
    inbox = Inbox.from_states(_states(2), horizon=5)
    later = _states(2, t=1.0, speed=25.0)
    plans = Inbox.from_states(later, horizon=5).plans[0]
    inbox.receive(np.array([[False, False], [True, False]]), plans, np.full(2, 1.0))  # 1 hears 0
    assert inbox.speed[1, 0] == 25.0 and inbox.t[1, 0] == 1.0
    assert inbox.speed[0, 1] == 20.0 and inbox.age(1.0)[0, 1] == 1.0


def test_shift_plans_by_hand():
    # s = 0, 2, 4, 6 (v = 20 m/s, dt = 0.1): shifted by 2 -> 4, 6, then 8, 10 at constant speed
    plan = np.array([[[0.0, 20.0, 0.0], [2.0, 20.0, 0.0], [4.0, 20.0, 0.0], [6.0, 20.0, 0.0]]])
    out = shift_plans(plan, np.array([2]), 0.1)
    assert out[0, :, 0] == pytest.approx([4.0, 6.0, 8.0, 10.0])
    plan[0, :, 2] = 1.0
    assert (shift_plans(plan, np.array([1]), 0.1)[0, :, 2] == [1.0, 1.0, 1.0, 0.0]).all()


def test_assumed_trajectory_shifts_by_the_age_of_the_plan():
    states = _states(2)
    inbox = Inbox.from_states(states, horizon=4)  # plans made at t = 0, s_0 = 15 m
    ahead = inbox.assumed_and_age(np.array([1]), np.array([0]), 0.3, 0.1)[0]  # 3 steps old
    assert ahead[0, 0, 0] == pytest.approx(15.0 + 3 * 2.0)  # 20 m/s * 0.3 s


def test_constant_acceleration_plans_never_reverse():
    states = dataclasses.replace(_states(1), speed=np.array([1.0]), accel=np.array([-2.0]))
    plan = constant_acceleration_plans(states, 10, 0.1)[0]
    assert (plan[:, 1] >= 0).all() and (np.diff(plan[:, 0]) >= 0).all()


# -- the SINR rule (loss_model = "sinr") -------------------------------------------

QUIET = MarkovConfig(p_gb=0.0, p_bg=1.0, loss_good=0.0, loss_bad=0.0)


def _sinr_channel(**changes):
    return ChannelConfig(loss_model="sinr", markov=QUIET, channels=2, **changes)


def _draws(c, xs, access, steps=400, data=()):
    """Success ratio per platoon link over ``steps`` draws with fixed access codes."""
    links = _links(xs, c)
    exchange = BeaconExchange(c, len(xs), 0.1, 0)
    rec = [exchange.step(0.1 * k, links, np.array(access), list(data))[1] for k in range(steps)]
    return rec[0], np.mean([r["success"] for r in rec], axis=0)


def test_half_duplex_receiver_misses_a_beacon_sent_in_its_own_slot():
    c = _sinr_channel()
    # 50 m apart: v1 -> v0 is near-certain when v0 is silent in that slot
    rec, ok = _draws(c, [0.0, 50.0], [10 * 2 + 0, 40 * 2 + 1])  # slots 10 and 40
    assert ok.min() > 0.95
    # both in slot 10, on different channels: neither hears the other (one radio)
    rec, ok = _draws(c, [0.0, 50.0], [10 * 2 + 0, 10 * 2 + 1])
    assert ok.max() == 0.0
    # the paper's rule has no half-duplex
    paper = dataclasses.replace(c, loss_model="paper")
    assert _draws(paper, [0.0, 50.0], [10 * 2 + 0, 10 * 2 + 1])[1].min() > 0.9


def test_two_same_slot_senders_interfere_and_other_channels_do_not():
    c = _sinr_channel()
    # v1 at 200 m sends to v0; the background vehicle v2 at 150 m sends in the same slot
    xs = [0.0, 200.0, 150.0]
    rec_alone, ok_alone = _draws(c, xs, [0, 10 * 2, 30 * 2])
    rec_hit, ok_hit = _draws(c, xs, [0, 10 * 2, 10 * 2])
    rec_other, ok_other = _draws(c, xs, [0, 10 * 2, 10 * 2 + 1])
    link = list(zip(rec_hit["sender"], rec_hit["receiver"], strict=True)).index((1, 0))
    # SINR at v0: 200 m against 150 m: 20 log10(150 / 200) = -2.5 dB, below the 1 dB that
    # 6 Mbit/s needs (7 dB ideal - 6 dB margin): P = exp(-10^0.35) = 0.11
    assert rec_hit["sinr_db"][link] == pytest.approx(20 * np.log10(150 / 200), abs=0.05)
    assert ok_alone[link] > 0.7 and ok_hit[link] < 0.5 * ok_alone[link]
    assert ok_other[link] == pytest.approx(ok_alone[link], abs=0.08)
    assert rec_hit["n_contending"][link] == 2 and rec_alone["n_contending"][link] == 1


def test_sinr_rule_probability_by_hand():
    c = _sinr_channel(implementation_margin_db=0.0)
    rec, _ = _draws(c, [0.0, 300.0], [0, 50 * 2], steps=1)
    # 300 m: S = 20 - 47.86 - 49.54 = -77.40 dBm, SINR 18.60 dB (noise -96 dBm); 6 Mbit/s:
    # threshold 7 dB (11.6 dB of headroom), sensitivity -82 dBm (4.6 dB): the sensitivity
    # binds, P = exp(-10^(-0.46))
    s = 20.0 - 20 * np.log10(4 * np.pi * 5.9e9 / 299_792_458.0) - 20 * np.log10(300.0)
    assert rec["sinr_db"][0] == pytest.approx(s + 96.0, abs=1e-3)
    exchange = BeaconExchange(c, 2, 0.1, 0)
    p = exchange._sinr_rule(np.array([0, 100]), np.arange(2), np.array([[0.0, 0], [300, 0]]),
                            np.array([1]), np.array([0]), np.array([300.0]))[2]
    assert p[0] == pytest.approx(np.exp(-10 ** ((-82.0 - s) / 10)), rel=1e-6)


def test_carrier_sense_defers_a_sender_that_hears_the_slot_busy():
    c = _sinr_channel(carrier_sense_range_m=300.0)
    exchange = BeaconExchange(c, 3, 0.1, 0)
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [2000.0, 0.0]])
    same = sum(len(set(exchange._sense(np.array([7, 7, 7]), np.zeros(3, int), pos)[:2])) == 1
               for _ in range(20))
    assert same == 0  # the two within 300 m never share the slot
    out = exchange._sense(np.array([7, 7, 7]), np.zeros(3, int), pos)
    assert 7 in out[:2] and out[2] == 7  # the far one keeps its slot
    # on different channels nobody defers
    assert exchange._sense(np.array([7, 7, 7]), np.array([0, 1, 0]), pos).tolist() == [7, 7, 7]
    # off: the drawn slots stand, positions or not
    off = _sinr_channel(carrier_sense_range_m=0.0)
    close = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0]])
    draws = [BeaconExchange(off, 3, 0.1, 4).draw_access(3, close) for _ in range(2)]
    assert (draws[0] == BeaconExchange(off, 3, 0.1, 4).draw_access(3)).all()
    assert (draws[0] == draws[1]).all()


def test_same_channel_within_by_hand_and_against_the_dense_matrix():
    # 0 and 1 are 100 m apart (exactly the reach), 2 is 100.5 m from 1 diagonally,
    # 3 sits on 0 but on the other channel
    pos = np.array([[0.0, 0.0], [100.0, 0.0], [160.3, 80.5], [0.0, 0.0]])
    for band_from in (0, 64):
        assert same_channel_within(pos, np.array([0, 0, 0, 1]), 100.0, band_from) == [
            [0, 1], [0, 1], [2], [3]]
    rng = np.random.default_rng(5)
    for n in (1, 2, 40, 300):
        pos = np.c_[rng.uniform(0.0, 2000.0, n), rng.uniform(-15.0, 15.0, n)]
        pos[n // 2, 0] = pos[0, 0] + 100.0  # a pair at the reach in x
        channel = rng.integers(2, size=n)
        d = np.hypot(*(pos[:, None, :] - pos[None, :, :]).transpose(2, 0, 1))
        dense = [np.flatnonzero(row).tolist()
                 for row in (d <= 100.0) & (channel[:, None] == channel[None, :])]
        assert same_channel_within(pos, channel, 100.0) == dense
        assert same_channel_within(pos, channel, 100.0, band_from=0) == dense  # the band


def test_sparse_and_dense_sinr_rule_give_the_same_bits():
    # 30 vehicles (the first 12 a platoon) and 2 RSUs on 4 km; beacons in few slots so that
    # codes are shared, data transmissions from vehicles and RSUs on top (an RSU relaying,
    # a vehicle sending data in its own beacon slot: half-duplex and its own columns)
    rng = np.random.default_rng(3)
    c = _sinr_channel(v2v_range_m=500.0)
    nv, n = 30, 12
    pos = np.vstack([np.c_[rng.uniform(0.0, 4000.0, nv), rng.choice([-1.6, -4.8], nv)],
                     [[1000.0, 15.0], [3000.0, 15.0]]])
    exchange = BeaconExchange(c, n, 0.1, 0)
    codes = exchange.slots_per_step * c.channels
    for _ in range(20):
        access = rng.integers(8, size=nv)
        data_nodes = np.r_[rng.integers(nv + 2, size=15), [0, 0]]
        data_codes = np.r_[rng.integers(8, size=15), [access[0], access[0] + c.channels]]
        access = np.r_[access, data_codes % codes]
        column_node = np.r_[np.arange(nv), data_nodes]
        near = np.hypot(*(pos[:n, None, :] - pos[None, :n, :]).transpose(2, 0, 1)) < 800.0
        i, j = np.nonzero(near & ~np.eye(n, dtype=bool))
        d = np.hypot(*(pos[j] - pos[i]).T)
        dense = exchange._sinr_rule_dense(access, column_node, pos, j, i, d)
        sparse = exchange._sinr_rule_sparse(access, column_node, pos, j, i, d)
        for a, b in zip(dense, sparse, strict=True):
            assert a.dtype == b.dtype and a.tobytes() == b.tobytes()
    assert (dense[2] == 0.0).any()  # some receiver was sending in the slot


def test_the_exchange_reads_only_the_platoons_links_of_the_graph():
    # 40 vehicles, a platoon of 3: the beacons need the platoon's links alone, so the
    # rest of the graph's edge arrays are never computed
    c = _sinr_channel()
    links = _links(np.arange(40) * 25.0, c)
    BeaconExchange(c, 3, 0.1, 0).step(0.0, links)
    assert not {"src", "distance_m", "staying_time_s", "sinr_db"} & set(vars(links))


def test_carrier_sense_defers_a_sender_whose_drawn_slot_a_deferral_took():
    # 0 and 1 drew slot 7, 2 drew slot 8, all within reach of each other: whoever of 0 and
    # 1 comes second defers to 8, so 2 (whose drawn slot no rival drew) must look too
    c = _sinr_channel(carrier_sense_range_m=300.0)
    exchange = BeaconExchange(c, 3, 0.1, 0)
    pos = np.array([[0.0, 0.0], [50.0, 0.0], [100.0, 0.0]])
    for _ in range(20):  # random orders
        out = exchange._sense(np.array([7, 7, 8]), np.zeros(3, int), pos).tolist()
        assert len(set(out)) == 3 and set(out) <= {7, 8, 9}


def _sense_by_rule(slot, channel, position, reach, slots, order):
    """Carrier sense as :meth:`BeaconExchange.draw_access` states it, sender by sender in
    ``order``: the first slot from the drawn one on (cyclically) that no already placed
    sender within ``reach`` on the same channel uses; the drawn slot when all are busy."""
    out, stuck = [None] * len(slot), 0
    for s in order:
        busy = {out[k] for k in range(len(slot)) if out[k] is not None and
                channel[k] == channel[s] and np.hypot(*(position[k] - position[s])) <= reach}
        out[s] = next(((slot[s] + j) % slots for j in range(slots)
                       if (slot[s] + j) % slots not in busy), slot[s])
        stuck += len(busy) >= slots
    return out, stuck


def test_carrier_sense_places_every_sender_as_its_rule_says_on_random_layouts():
    """300 random layouts (2 to 90 senders, so both pair searches; few drawn slots, so
    deferrals chain, and 4 slots per step, so some find every slot busy): the shortcut that
    leaves unread a sender no rival can disturb places every sender where the plain rule
    does, with the same random order."""
    import copy

    rng = np.random.default_rng(11)
    c = _sinr_channel(carrier_sense_range_m=300.0, slot_s=0.025)
    deferred = stuck = 0
    for _ in range(300):
        n = int(rng.integers(2, 91))
        exchange = BeaconExchange(c, n, 0.1, int(rng.integers(1000)))
        slots = exchange.slots_per_step
        position = np.column_stack([rng.uniform(0, rng.choice([400.0, 3000.0]), n),
                                    rng.uniform(-6, 6, n)])
        slot = rng.integers(0, rng.choice([1, 2, slots]), n)
        channel = rng.integers(0, 2, n)
        order = copy.deepcopy(exchange.rng_access).permutation(n).tolist()
        got = exchange._sense(slot, channel, position).tolist()
        want, stuck_here = _sense_by_rule(slot.tolist(), channel, position, 300.0, slots,
                                          order)
        assert got == want
        deferred += sum(g != d for g, d in zip(got, slot.tolist(), strict=True))
        stuck += stuck_here
    assert slots == 4 and deferred > 300 and stuck > 30, (deferred, stuck)


def test_assumed_is_shift_plans_of_the_held_plans_bit_for_bit():
    """The single gather of ``Inbox.assumed_and_age`` against ``shift_plans`` of the held
    plans by their ages: fresh, a few steps old, past the horizon, with a shorter and a
    longer length; the ages in steps."""
    rng = np.random.default_rng(5)
    n, horizon, dt = 4, 6, 0.1
    inbox = Inbox(t=np.zeros((n, n)), plans=rng.normal(size=(n, n, horizon + 1, 3)) * 10)
    inbox.t[:] = -dt * rng.integers(0, 2 * horizon, size=(n, n))
    receiver, sender = np.array([0, 1, 2, 3, 1, 0]), np.array([1, 0, 3, 2, 2, 3])
    for length in (None, 3, horizon, 2 * horizon):
        got, age = inbox.assumed_and_age(receiver, sender, 0.0, dt, length)
        steps = np.rint(-inbox.t[receiver, sender] / dt).astype(np.int64)
        want = shift_plans(inbox.plans[receiver, sender], steps, dt, length)
        assert got.tobytes() == want.tobytes() and (age == steps).all()
    assert steps.max() > horizon and steps.min() < horizon  # both sides of the horizon
