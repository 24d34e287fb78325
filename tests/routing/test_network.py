"""The slotted packet network on synthetic mobility (no SUMO): every packet accounted for."""

from collections import Counter

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dynaroute_sumo.comm.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.config import load_scenario
from dynaroute_sumo.routing.network import PacketNetwork

from ..conftest import PRESET_TABLE1

SOURCES = ("s0", "s1", "s2")


def _config(straight_road, **data):
    # built on the Table-1 channel's 161 m V2V links
    return load_scenario(straight_road, override=PRESET_TABLE1,
                         extra={"data": {"enabled": True, **data},
                                               "rsu": {"positions_m": [[400.0, 15.0]]},
                                               "channel": {"rsu_range_m": 300.0}})


def _run(config, steps, seed=0, rsu_x=400.0, spacing=60.0):
    """Three sources and two relays driving along x; one RSU."""
    network = PacketNetwork(config, SOURCES, seed)
    names = SOURCES + ("r0", "r1", "rsu0")
    for k in range(steps):
        t = 0.1 * k
        x = np.array([0.0, -spacing, -2 * spacing, spacing, 2 * spacing]) + 20.0 * t
        pos = np.vstack([np.column_stack([x, np.zeros(5)]), [[rsu_x, 15.0]]])
        vel = np.vstack([np.tile([20.0, 0.0], (5, 1)), [[0.0, 0.0]]])
        nodes = Nodes(names, pos, vel, np.zeros(6, int), np.full(6, ""), np.zeros(6, int), 5)
        links = build_link_graph(nodes, config.channel, 30.0)
        access = np.random.default_rng(k).integers(0, 200, size=5)
        network.step(t, links, access, np.zeros(6), pos)
        yield network


def _accounted(network) -> bool:
    outcomes = Counter(p.outcome for p in network.packets)
    return sum(outcomes.values()) == len(network.packets) and \
        set(outcomes) <= {"delivered", "dropped", "in_flight"}


@settings(max_examples=15, deadline=None)
@given(load=st.floats(1.0, 400.0), q_max=st.integers(1, 20), deadline=st.floats(0.05, 1.0),
       router=st.sampled_from(["dynaroute", "erp", "dmpc_routing", "gpsr"]),
       seed=st.integers(0, 1000))
def test_packets_are_conserved_under_random_loads(load, q_max, deadline, router, seed):
    from ..conftest import SCENARIOS

    config = _config(SCENARIOS / "straight_road", load_pps=load, q_max=q_max,
                     deadline_s=deadline,
                     router=router)
    for network in _run(config, 15, seed):
        held = sum(len(q) for qs in network.queues.values() for q in qs)
        flying = len(network.arrivals)
        in_flight = sum(p.outcome == "in_flight" for p in network.packets)
        assert held + flying == in_flight  # in flight = queued or on the air, nothing else
        assert _accounted(network)
        per_flow = Counter(p.flow for p in network.packets)
        done = Counter(p.flow for p in network.packets if p.outcome != "in_flight")
        assert all(done[f] + sum(q.flow == f for p_q in network.queues.values() for qq in p_q
                                 for q in qq) + sum(a[2].flow == f for a in network.arrivals)
                   == n for f, n in per_flow.items())


def test_full_queue_drops_with_reason_queue_full(straight_road):
    # The RSU is out of everyone's reach, so packets pile up in 1-packet queues.
    config = _config(straight_road, load_pps=200.0, q_max=1, deadline_s=5.0, route_wait_s=5.0)
    network = list(_run(config, 10, rsu_x=5000.0))[-1]
    reasons = Counter(p.reason for p in network.packets if p.outcome == "dropped")
    assert reasons["queue_full"] > 0 and set(reasons) == {"queue_full"}


def test_deadline_drops_late_packets(straight_road):
    config = _config(straight_road, load_pps=50.0, deadline_s=0.2, route_wait_s=5.0)
    network = list(_run(config, 10, rsu_x=5000.0))[-1]
    late = [p for p in network.packets if p.reason == "deadline"]
    assert late and all(p.finished_s - p.created_s > 0.2 for p in late)
    assert not any(p.outcome == "delivered" for p in network.packets)


def test_no_route_after_waiting(straight_road):
    config = _config(straight_road, load_pps=50.0, deadline_s=5.0, route_wait_s=0.2)
    network = list(_run(config, 10, rsu_x=5000.0))[-1]
    assert any(p.reason == "no_route" for p in network.packets)


def test_packets_reach_the_rsu_over_relays(straight_road):
    config = _config(straight_road, load_pps=20.0)
    network = list(_run(config, 20, rsu_x=400.0))[-1]
    delivered = [p for p in network.packets if p.outcome == "delivered"]
    assert delivered
    assert max(len(p.path) - 1 for p in delivered) >= 2  # some needed a relay
    assert all(p.path[-1] == "rsu0" and p.path[0] == p.source for p in delivered)


def test_same_seed_same_outcomes(straight_road):
    config = _config(straight_road, load_pps=80.0)
    a = list(_run(config, 15, seed=3))[-1].packets
    b = list(_run(config, 15, seed=3))[-1].packets
    assert [(p.outcome, p.reason, p.path, p.finished_s) for p in a] == \
        [(p.outcome, p.reason, p.path, p.finished_s) for p in b]


def test_no_data_when_disabled(straight_road):
    config = load_scenario(straight_road)
    network = list(_run(config, 5))[-1]
    assert not network.active and network.packets == []


@pytest.mark.parametrize("arrival", ["periodic"])
def test_periodic_arrivals_every_interval(straight_road, arrival):
    config = _config(straight_road, arrival=arrival, interval_s=0.05)
    network = list(_run(config, 10))[-1]
    per_source = Counter(p.source for p in network.packets)
    assert all(19 <= n <= 21 for n in per_source.values())  # 1 s / 0.05 s


def test_own_queues_are_live_and_neighbours_as_heard(straight_road):
    """Defect 3 of issue 12: at the end of every step each node's own-queue entry of the
    view equals what it holds (arrivals counted, not only departures), while the heard
    queues still show the state at the step's start."""
    config = _config(straight_road, load_pps=200.0)
    changed = 0
    for network in _run(config, 10):
        view = network.view
        live = [network.held(n) for n in view.links.nodes.names]
        assert view.queue.tolist() == live
        changed += int((view.heard_queue != view.queue).any())
    assert changed > 0
def test_packets_refused_at_the_source_are_counted_not_kept(straight_road):
    """Overload at one packet per slot: records stay bounded by what the network holds,
    while every created packet is still accounted for."""
    config = _config(straight_road, load_pps=1000.0, q_max=2, deadline_s=5.0,
                     route_wait_s=5.0)
    counts = []
    for network in _run(config, 20, rsu_x=5000.0):  # the RSU out of reach: queues fill
        counts.append(len(network.packets))
    assert network.created > 5000
    assert network.created == len(network.packets) + sum(network.source_drops.values())
    assert set(network.source_drops) == set(SOURCES)
    assert counts[-1] == counts[5]  # flat: nothing new is kept once the queues are full
    assert [p.id for p in network.packets] == sorted(p.id for p in network.packets)


# -- the SINR rule on data (channel.loss_model = "sinr") --------------------------------


def _sinr_network(straight_road):
    config = load_scenario(straight_road, extra={
        "data": {"enabled": True}, "rsu": {"positions_m": [[400.0, 15.0]]},
        "channel": {"loss_model": "sinr", "channels": 2}})
    return PacketNetwork(config, SOURCES, 0), config


def _packet(size=8000):
    from dynaroute_sumo.routing.network import Packet

    return Packet(0, "s0->rsu0", "s0", "rsu0", size, 0.0)


def test_rate_follows_the_link_sinr_and_sets_the_slots(straight_road):
    network, _ = _sinr_network(straight_road)
    # vehicle 0 at the origin, 1 at 50 m, 2 at 2500 m (eq. 11: 68.1 - 68.0 = 0.2 dB)
    pos = np.array([[0.0, 0.0], [50.0, 0.0], [2500.0, 0.0]])
    near = network._slots(0, 1, _packet(), pos, 3)
    far = network._slots(0, 2, _packet(), pos, 3)
    assert near == 1 and far >= 2  # 9 Mbit/s fits 8000 bit in a 1 ms slot; 4.5 needs 2
    beacons = np.array([90 * 2, 91 * 2, 92 * 2])  # all beacons late in the step
    p_near = network._sinr_success(0, 1, 0, 0, near, pos, 3, beacons, {})
    p_far = network._sinr_success(0, 2, 0, 0, far, pos, 3, beacons, {})
    assert p_near > 0.95 and p_far < 0.01
    # the paper's rule: a fixed 4000 bit per slot, K = 2 whatever the SINR
    paper = PacketNetwork(load_scenario(straight_road, override=PRESET_TABLE1,
                                        extra={"data": {"enabled": True}}), SOURCES, 0)
    assert paper._slots(0, 1, _packet(), pos, 3) == paper._slots(0, 2, _packet(), pos, 3) == 2


def test_same_slot_data_and_beacons_interfere_and_a_sending_receiver_hears_nothing(
        straight_road):
    network, _ = _sinr_network(straight_road)
    # 0 sends to 1 (150 m); 2 sits 60 m beyond 1
    pos = np.array([[0.0, 0.0], [150.0, 0.0], [210.0, 0.0]])
    quiet = np.array([90 * 2, 91 * 2, 92 * 2])
    alone = network._sinr_success(0, 1, 0, 5, 1, pos, 3, quiet, {})
    data_hit = network._sinr_success(0, 1, 0, 5, 1, pos, 3, quiet, {5 * 2: [0, 2]})
    beacon_hit = network._sinr_success(0, 1, 0, 5, 1, pos, 3,
                                       np.array([90 * 2, 91 * 2, 5 * 2]), {})
    other_channel = network._sinr_success(0, 1, 0, 5, 1, pos, 3, quiet, {5 * 2 + 1: [2]})
    assert alone > 0.85
    assert data_hit < 0.2 * alone and beacon_hit == pytest.approx(data_hit)
    # 2 on the other channel does not interfere; 1 itself sending (data or its beacon)
    # cannot receive
    assert other_channel == pytest.approx(alone)
    assert network._sinr_success(0, 1, 0, 5, 1, pos, 3, quiet, {5 * 2 + 1: [1]}) == 0.0
    assert network._sinr_success(0, 1, 0, 5, 1, pos, 3,
                                 np.array([90 * 2, 5 * 2 + 1, 92 * 2]), {}) == 0.0
    assert network.extra_stats["sinr_half_duplex"] == 2


def test_sinr_rule_network_delivers_and_is_seeded(straight_road):
    _, config = _sinr_network(straight_road)
    config = load_scenario(straight_road, extra={
        "data": {"enabled": True, "load_pps": 40.0}, "rsu": {"positions_m": [[400.0, 15.0]]},
        "channel": {"loss_model": "sinr", "rsu_range_m": 300.0}})
    a = list(_run(config, 20, seed=2))[-1]
    b = list(_run(config, 20, seed=2))[-1]
    assert any(p.outcome == "delivered" for p in a.packets) and _accounted(a)
    assert [(p.outcome, p.path, p.finished_s) for p in a.packets] == \
        [(p.outcome, p.path, p.finished_s) for p in b.packets]
    assert sum(v for k, v in a.extra_stats.items() if k.startswith("sinr_attempts")) > 0


def test_an_rsu_downlink_is_valued_as_its_uplink_and_a_copy_at_its_own_size(straight_road):
    """I2V (an RSU relaying a control copy to a vehicle) has the RSU's antenna gain and
    L_V2I,0 like the uplink: on one link without interferers both directions succeed
    alike. A 2400-bit control copy picks its MCS for its own size, not the data's 8000."""
    network, _ = _sinr_network(straight_road)
    # vehicle 0 at the origin, vehicle 1 far away, the RSU (node 2 = nv) at 400 m, 15 m off
    pos = np.array([[0.0, 0.0], [5000.0, 0.0], [400.0, 15.0]])
    quiet = np.array([90 * 2, 91 * 2])
    up = network._sinr_success(0, 2, 0, 5, 1, pos, 2, quiet, {})
    down = network._sinr_success(2, 0, 0, 5, 1, pos, 2, quiet, {})
    assert 0.05 < up < 1.0 and down == pytest.approx(up)
    sizes = [network._radio_for(pos, 2).mcs(0, 2, bits) for bits in (2400, 8000)]
    assert sizes[0] < sizes[1]  # every rate fits 2400 bit in a slot: the most robust wins


def test_step_radio_power_and_mcs_agree_with_the_scalar_link_budget(straight_road):
    """The step's cached received power (dBm, mW) and MCS are the scalar formulas' values
    for each pair, bit for bit: eq. 11's P_TX + G - PL at sqrt(d^2 + L_0^2), the RSU's
    gain and L_V2I,0 on a link with an RSU at either end, best_mcs on link_sinr_db."""
    from dynaroute_sumo.comm import channel as ch
    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.network import StepRadio

    network, config = _sinr_network(straight_road)
    c = config.channel
    # three vehicles and two RSUs (nodes 3 and 4)
    pos = np.array([[0.0, 0.0], [45.0, 3.2], [730.0, -3.2], [400.0, 15.0], [1200.0, 15.0]])
    radio = StepRadio(c, pos, 3, network.noise_dbm)
    one_by_one = StepRadio(c, pos, 3, network.noise_dbm)
    one_by_one.WHOLE_POWER = 0  # each receiver's row on its own (a large network)
    for hop in range(5):
        assert one_by_one.power(hop) == radio.power(hop)
        assert len(one_by_one._power) == hop + 1 and len(radio._power) == 5
        dbm, mw = radio.power(hop)
        for k in range(5):
            v2i = hop >= 3 or k >= 3
            d = float(np.hypot(*(pos[k] - pos[hop])))
            scalar = (c.tx_power_dbm + (c.rsu_antenna_gain_dbi if v2i else 0.0) - float(
                ch.path_loss_db(np.hypot(d, c.l0_v2i_m if v2i else c.l0_v2v_m), c.carrier_hz,
                                c.eta_los_db, c.min_distance_m)))
            assert dbm[k] == scalar and mw[k] == float(ch.dbm_to_mw(scalar))
            for bits in (2400, 8000):
                sinr = m.link_sinr_db(d, v2i, c)
                assert radio.mcs(k, hop, bits) == int(ch.best_mcs(
                    sinr, bits, c.slot_s, network.noise_dbm, c.implementation_margin_db))
    # the network's step radio is reused for the same positions, rebuilt for others
    assert network._radio_for(pos, 3) is network._radio_for(pos, 3)
    assert network._radio_for(pos.copy(), 3) is not network._radio_for(pos, 3)


def test_sinr_batch_of_a_slot_equals_each_attempt_alone(straight_road):
    """All attempts of a slot valued on one array give each one's own P (same interference,
    same order), with None where the receiver itself sends (half-duplex)."""
    network, _ = _sinr_network(straight_road)
    pos = np.array([[0.0, 0.0], [150.0, 0.0], [210.0, 0.0], [900.0, 0.0], [980.0, 0.0]])
    beacons = np.array([90 * 2, 5 * 2, 5 * 2 + 1, 91 * 2, 95 * 2])
    active = {5 * 2: [0, 3], 6 * 2: [0, 3], 5 * 2 + 1: [2]}
    attempts = [(0, 1, 0, 8000, 2), (3, 4, 0, 8000, 2), (0, 2, 0, 2400, 1),
                (3, 2, 0, 8000, 1)]
    batch = network._sinr_batch(attempts, 5, pos, 5, beacons, active)
    alone = [network._sinr_success(i, hop, ch, 5, k, pos, 5, beacons, active, bits)
             for i, hop, ch, bits, k in attempts]
    assert batch[0] is None and batch[2] is None and batch[3] is None  # 1 and 2 send
    assert alone[0] == alone[2] == alone[3] == 0.0
    assert batch[1] == alone[1] and 0.0 < batch[1] < 1.0


def test_the_joint_schemes_sinr_rule_is_the_networks(straight_road):
    """metrics.sinr_hop_success (what the joint optimiser values a hop with) gives the
    network's success on the same geometry and slot: alone, with a same-slot interferer,
    and with the receiver sending (half-duplex)."""
    from dynaroute_sumo.routing import metrics as m

    network, config = _sinr_network(straight_road)
    pos = np.array([[0.0, 0.0], [150.0, 0.0], [210.0, 0.0]])
    quiet = np.array([90 * 2, 91 * 2, 92 * 2])
    k = network._slots(0, 1, _packet(), pos, 3)
    alone = network._sinr_success(0, 1, 0, 5, k, pos, 3, quiet, {})
    hit = network._sinr_success(0, 1, 0, 5, k, pos, 3, quiet, {5 * 2: [0, 2]})
    c = config.channel
    assert m.sinr_hop_success(8000, 150.0, False, c)[0] == pytest.approx(alone)
    at_60 = np.full(k, m.received_power_mw(60.0, False, c))
    assert m.sinr_hop_success(8000, 150.0, False, c, at_60)[0] == pytest.approx(hit)
    assert m.sinr_hop_success(8000, 150.0, False, c, np.zeros(k), np.ones(k, bool))[0] == 0.0


def test_a_held_data_packet_does_not_block_the_control_copy_behind_it(straight_road):
    """The joint scheme holds a data packet at its source (hold_until); a control copy
    queued behind it in the same FIFO is sent meanwhile, until its own deadline."""
    from collections import deque

    from dynaroute_sumo.routing.network import Packet

    network, _ = _sinr_network(straight_road)
    queues = [deque()]
    data = Packet(0, "s0->rsu0", "s0", "rsu0", 8000, 0.0, hold_until=0.5)
    copy = Packet(-1, "control", "s0", "s1", 2400, 0.05, kind="control")
    queues[0].extend([data, copy])
    assert network._head("s0", queues, 0.1) == (0, copy)
    assert network.extra_stats["control_past_held"] == 1
    late = network.control_max_age_s + 0.05 + 1e-6
    assert network._head("s0", queues, late) == (None, None)  # the copy is too old
    assert network._head("s0", queues, 0.6) == (0, data)  # the hold is over
    # without a hold, FIFO as before: the data packet goes first
    data.hold_until = -np.inf
    assert network._head("s0", queues, 0.1) == (0, data)


def test_a_planned_data_packet_waits_for_its_slot_and_the_control_copy_goes_first(
        straight_road):
    """A head-of-line packet with an eq. 24 plan is not sent by the MAC before its slot;
    the control copy behind it is, and once the plan is gone the FIFO order is back."""
    from collections import deque

    from dynaroute_sumo.routing.network import Packet

    network, _ = _sinr_network(straight_road)
    data = Packet(0, "s0->rsu0", "s0", "rsu0", 8000, 0.0, plan=[("s0", "s1", 0, 150)])
    copy = Packet(-1, "control", "s0", "s1", 2400, 0.05, kind="control")
    queues = [deque([data, copy])]
    assert network._head("s0", queues, 0.1) == (0, copy)
    data.plan = []
    assert network._head("s0", queues, 0.1) == (0, data)


def test_step_radio_mcs_of_a_whole_graph_and_of_a_slots_attempts_equal_one_link_alone(
        straight_road):
    """StepRadio's MCS on arrays (every link of a small graph at once; the attempts of a
    slot at once in a large one, WHOLE_GRAPH = 0, with every link into an RSU at the first
    attempt to one) is best_mcs on link_sinr_db of each link alone, bit for bit; a pair
    that is no link of the graph is found too."""
    from dynaroute_sumo.comm import channel as ch
    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.network import StepRadio

    network, config = _sinr_network(straight_road)
    c = config.channel
    pos = np.array([[0.0, 0.0], [45.0, 3.2], [450.0, -3.2], [9000.0, 0.0], [400.0, 15.0]])
    nodes = Nodes(("a", "b", "c", "d", "rsu0"), pos, np.zeros((5, 2)), np.zeros(5, int),
                  np.full(5, ""), np.zeros(5, int), 4)
    links = build_link_graph(nodes, c, 30.0)
    assert 0 < links.n_edges < 20  # d is out of everyone's reach

    def alone(s, r, bits):
        v2i = s >= 4 or r >= 4
        sinr = m.link_sinr_db(float(np.hypot(*(pos[r] - pos[s]))), v2i, c)
        return int(ch.best_mcs(sinr, bits, c.slot_s, network.noise_dbm,
                               c.implementation_margin_db))

    pairs = list(zip(links.src.tolist(), links.dst.tolist(), strict=True)) + [(0, 3)]
    for whole in (True, False):
        radio = StepRadio(c, pos, 4, network.noise_dbm, links)
        if not whole:
            radio.WHOLE_GRAPH = 0
            asked = [(s, r, 8000) for s, r in pairs[:3]] + [(1, 4, 8000)]
            radio.prefetch(asked)
            # what was asked and, at the first attempt to an RSU, every link into one
            into = {(v, z, 8000) for v, z in zip(*(a.tolist() for a in links.into_rsu[:2]),
                                                 strict=True)}
            assert set(radio._mcs) == set(asked) | into
            assert len(into) == 3 and radio._into_rsu == {8000}
            # with the nodes' queues given: the links into RSUs of those holding packets
            held = StepRadio(c, pos, 4, network.noise_dbm, links)
            held.WHOLE_GRAPH = 0
            held.prefetch([(1, 4, 2400)], queue=np.array([0, 0, 2, 1, 0]))
            assert set(held._mcs) == {(1, 4, 2400), (2, 4, 2400)}
            assert held.mcs(2, 4, 2400) == alone(2, 4, 2400)
        for bits in (2400, 8000):
            for s, r in pairs:
                assert radio.mcs(s, r, bits) == alone(s, r, bits)
        if whole:  # the graph's links in one go, the non-link on its own
            assert len(radio._mcs) == 2 * (links.n_edges + 1)
            assert set(radio._whole) == {2400, 8000}
    assert len({alone(s, r, 8000) for s, r in pairs}) > 1  # the links' MCS differ


def test_a_node_whose_packets_are_made_later_is_skipped_until_then(straight_road):
    """The slot loop leaves a node alone while its queue heads are all made later in the
    step (nothing to send or drop) and sends the packet in the first slot it exists,
    as visiting it every slot does; a new packet queued at it clears the wait."""
    from dynaroute_sumo.routing.network import Packet

    network, config = _sinr_network(straight_road)
    slot = config.channel.slot_s
    late = Packet(0, "s0->rsu0", "s0", "rsu0", 8000, 0.0305)
    network._enqueue("s0", late, 0.0)
    queues = network.queues["s0"]
    assert network._head("s0", queues, 0.0) == (None, None)
    network._note_wake("s0", queues, 0.0)
    assert network._wake["s0"] == 0.0305
    now = next(k * slot for k in range(100) if k * slot >= 0.0305)  # the 31st slot
    assert network._head("s0", queues, now) == (0, late)
    early = Packet(1, "s0->rsu0", "s0", "rsu0", 8000, 0.0)
    network._enqueue("s0", early, 0.0)
    assert "s0" not in network._wake
    # a head held by the joint scheme: left alone until it is made, released or expires
    held = Packet(2, "s1->rsu0", "s1", "rsu0", 8000, 0.05, hold_until=0.5)
    network._enqueue("s1", held, 0.0)
    network._note_wake("s1", network.queues["s1"], 0.0)
    assert network._wake["s1"] == 0.05  # made later: made first
    network._wake.clear()
    network._note_wake("s1", network.queues["s1"], 0.06)
    assert network._wake["s1"] == 0.5  # released
    held.hold_until = 5.0
    network._note_wake("s1", network.queues["s1"], 0.06)
    deadline = 0.05 + config.data.deadline_s
    assert deadline - 1e-5 < network._wake["s1"] < deadline  # expires (_head drops it)
    assert network._head("s1", network.queues["s1"], deadline + slot) == (None, None)
    assert held.outcome == "dropped" and held.reason == "deadline"
    # a planned head (the schedule sends it), or a control copy behind a held head
    # (_head sends it past the head): visited every slot
    for other in ({"plan": [("s2", "rsu0", 0, 7)]}, {"hold_until": 0.5}):
        network._wake.clear()
        head = Packet(3, "s2->rsu0", "s2", "rsu0", 8000, 0.0, **other)
        network._enqueue("s2", head, 0.0)
        if "hold_until" in other:
            copy = Packet(-1, "control", "s2", "s3", 400, -5.0, kind="control")
            network.queues["s2"][0].append(copy)  # behind the head (too old to send)
        network._note_wake("s2", network.queues["s2"], 0.01)
        assert "s2" not in network._wake
        network.queues.pop("s2")


def test_step_radio_slots_are_the_mcs_rates_slot_count(straight_road):
    """StepRadio.slots (K and the attempt counter, kept per link) is _mcs_slots at the
    link's MCS, for every link and size, asked once or again."""
    from dynaroute_sumo.routing.network import StepRadio, _mcs_slots

    network, config = _sinr_network(straight_road)
    c = config.channel
    pos = np.array([[0.0, 0.0], [45.0, 3.2], [450.0, -3.2], [400.0, 15.0]])
    nodes = Nodes(("a", "b", "c", "rsu0"), pos, np.zeros((4, 2)), np.zeros(4, int),
                  np.full(4, ""), np.zeros(4, int), 3)
    links = build_link_graph(nodes, c, 30.0)
    radio = StepRadio(c, pos, 3, network.noise_dbm, links)
    seen = set()
    for _ in range(2):
        for s, r in zip(links.src.tolist(), links.dst.tolist(), strict=True):
            for bits in (2400, 8000, 40000):
                k, counter = radio.slots(s, r, bits)
                assert (k, counter) == _mcs_slots(bits, radio.mcs(s, r, bits), c.slot_s)
                seen.add(k)
    assert len(seen) > 1  # sizes and rates give different K


def test_per_node_counts_are_the_list_in_graph_order():
    """_per_node (the step's held / relayed / received arrays from the nodes with an entry)
    equals the per-name list it replaces: 0 without an entry, a node off the graph left
    out, int64."""
    from dynaroute_sumo.routing.network import _per_node

    names = ("v0", "v1", "v2", "rsu0")
    index = {name: k for k, name in enumerate(names)}
    counts = {"v2": 3, "gone": 5, "rsu0": 1}
    got = _per_node(index, counts)
    assert got.dtype == np.int64
    assert got.tolist() == np.array([counts.get(n, 0) for n in names]).tolist() == [0, 0, 3, 1]


def test_nearest_rsu_on_one_array_is_each_sources_own_argmin():
    """_nearest_rsu (every source's destination at once) is the per-source argmin it
    replaces, ties to the first RSU included."""
    from dynaroute_sumo.routing.network import _nearest_rsu

    rng = np.random.default_rng(9)
    pos = np.vstack([rng.uniform(0, 3000, (60, 2)), [[500.0, 15.0], [1500.0, 15.0],
                                                     [2500.0, 15.0]]])
    pos[5] = [1000.0, 15.0]  # as near to RSU 0 as to RSU 1
    got = _nearest_rsu(pos, 60, list(range(60)))
    assert got == {i: int(np.argmin(np.hypot(*(pos[60:] - pos[i]).T))) for i in range(60)}
    assert got[5] == 0 and len(set(got.values())) == 3


def test_skipping_nodes_with_held_or_later_heads_is_visiting_them_every_slot(straight_road):
    """The slot loop's waits (_note_wake: heads made later, held by the joint scheme until
    a time inside or past the step, or expiring while held) give the packets, their
    outcomes and times, and the random stream that visiting every node every slot
    gives."""
    config = load_scenario(straight_road, extra={
        "data": {"enabled": True, "load_pps": 150.0, "deadline_s": 0.15},
        "rsu": {"positions_m": [[400.0, 15.0]]}, "channel": {"channels": 2}})

    def hold(view, heads):  # some heads held into the step, some past their deadline
        for _, packet in heads:
            if packet.id % 3:
                packet.hold_until = view.now + (packet.id % 7) * 0.03

    def run(visit_every_slot):
        network = PacketNetwork(config, SOURCES, 3)
        if visit_every_slot:
            network._note_wake = lambda *args: None
        names = SOURCES + ("r0", "r1", "rsu0")
        for k in range(12):
            t = 0.1 * k
            x = np.array([0.0, -60.0, -120.0, 60.0, 120.0]) + 20.0 * t
            pos = np.vstack([np.column_stack([x, np.zeros(5)]), [[400.0, 15.0]]])
            vel = np.vstack([np.tile([20.0, 0.0], (5, 1)), [[0.0, 0.0]]])
            nodes = Nodes(names, pos, vel, np.zeros(6, int), np.full(6, ""),
                          np.zeros(6, int), 5)
            links = build_link_graph(nodes, config.channel, 30.0)
            access = np.random.default_rng(k).integers(0, 200, size=5)
            network.step(t, links, access, np.zeros(6), pos, assign=hold)
        return network

    skipping, every = run(False), run(True)
    rows = [[(p.id, p.outcome, p.reason, p.finished_s, tuple(p.path), p.retries)
             for p in n.packets] for n in (skipping, every)]
    assert rows[0] == rows[1]
    assert skipping.rng.random() == every.rng.random()
    reasons = Counter(r[2] for r in rows[0])
    assert reasons["deadline"] > 0 and Counter(r[1] for r in rows[0])["delivered"] > 0
