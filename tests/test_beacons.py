"""Beacon exchange and the inbox: who hears whom, and what the controller sees."""

import dataclasses

import numpy as np

from dynaroute_sumo.beacons import BeaconExchange, Inbox
from dynaroute_sumo.config import ChannelConfig, MarkovConfig
from dynaroute_sumo.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.states import VehicleStates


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


def test_paper_model_loses_beacons_and_is_seeded():
    c = ChannelConfig(markov=MarkovConfig(p_gb=0.15, p_bg=0.3, loss_good=0.05, loss_bad=0.9))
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
    inbox = Inbox.from_states(_states(2))
    later = _states(2, t=1.0, speed=25.0)
    inbox.receive(np.array([[False, False], [True, False]]), later)  # 1 hears 0
    assert inbox.speed[1, 0] == 25.0 and inbox.t[1, 0] == 1.0
    assert inbox.speed[0, 1] == 20.0 and inbox.age(1.0)[0, 1] == 1.0
