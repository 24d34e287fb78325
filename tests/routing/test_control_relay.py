"""Relayed control messages (beacons.relay, issue 14) on constructed cases, no SUMO."""

import functools

import numpy as np
import pytest

from dynaroute_sumo.comm.beacons import (
    BeaconExchange,
    Inbox,
    RelayLoss,
    constant_acceleration_plans,
    reception,
)
from dynaroute_sumo.comm.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.config import ConfigError, load_scenario
from dynaroute_sumo.routing.control_relay import (
    best_rsus,
    control_next_hop,
    control_routes,
    platoon_chain,
    rsu_success,
    tracked_pairs,
)
from dynaroute_sumo.routing.network import PacketNetwork
from dynaroute_sumo.routing.routers import RoutingView
from dynaroute_sumo.sim.cosim import receive_relayed, relayed_copies
from dynaroute_sumo.vehicles.platoon import NO_VEHICLE, Topology
from dynaroute_sumo.vehicles.states import VehicleStates

IDS = ("p0.0", "p0.1", "p0.2")
TOPOLOGY = Topology(np.array([NO_VEHICLE, 0, 1]), np.array([NO_VEHICLE, 0, 0]),
                    np.full(3, 10.0))
# Links that never change state: the leader -> second follower link is down for good.
STUCK = {"loss_model": "markov",
         "markov": {"p_gb": 0.0, "p_bg": 0.0, "loss_good": 0.0, "loss_bad": 1.0}}


def _config(straight_road, relay, data=None, channel=STUCK):
    return load_scenario(straight_road, extra={
        "beacons": {"relay": relay}, "channel": channel,
        "rsu": {"positions_m": [[700.0, 15.0]]},
        "data": {"enabled": data is not None, **(data or {})}})


def _states(t):
    s = np.array([700.0, 685.0, 670.0]) + 20.0 * t
    return VehicleStates(t=t, s=s, x=s, y=np.zeros(3), speed=np.full(3, 20.0),
                         accel=np.zeros(3), heading=np.zeros(3), lane=np.zeros(3, dtype=int))


def _links(states, config):
    pos = np.vstack([np.column_stack([states.x, states.y]), [[700.0, 15.0]]])
    vel = np.vstack([np.tile([20.0, 0.0], (3, 1)), [[0.0, 0.0]]])
    nodes = Nodes(IDS + ("rsu0",), pos, vel, np.zeros(4, int), np.array(["p0"] * 3 + [""]),
                  np.zeros(4, int), 3)
    return build_link_graph(nodes, config.channel, 30.0)


class _Comm:
    """One platoon's comm block as cosim wires it: beacons, then relayed copies."""

    def __init__(self, config, down=((0, 2),)):
        self.config = config
        self.exchange = BeaconExchange(config.channel, 3, 0.1, 0)
        self.exchange.markov.bad[:] = False
        for sender, receiver in down:
            self.exchange.markov.bad[sender, receiver] = True
        self.loss = RelayLoss(config.channel, self.exchange, 1, 0)
        self.loss.rsu_links.bad[:] = False
        self.network = PacketNetwork(config, IDS, 0, self.loss)
        self.inbox = Inbox.from_plans(constant_acceleration_plans(_states(0.0), 50, 0.1), 0.0)
        self.updates = 0

    def step(self, t):
        states = _states(t)
        links = _links(states, self.config)
        plans = constant_acceleration_plans(states, 50, 0.1)
        plan_time = np.full(3, t)
        access = self.exchange.draw_access(links.nodes.n_vehicles)
        self.exchange.advance_links()
        self.loss.advance()
        control = functools.partial(relayed_copies, topology=TOPOLOGY, plans=plans,
                                    plan_time=plan_time, config=self.config) \
            if self.config.beacons.relay != "none" else None
        data_tx = self.network.step(t, links, access, np.zeros(4),
                                    links.nodes.position, control=control) \
            if self.network.active else []
        delivered, _ = self.exchange.step(t, links, access, data_tx)
        self.inbox.receive(delivered, plans, plan_time)
        landed = self.network.take_control_landed() if self.network.active else []
        self.updates += receive_relayed(self.inbox, landed, {v: k for k, v in enumerate(IDS)})
        return landed


def test_tracked_pairs_and_the_chain():
    assert tracked_pairs(TOPOLOGY) == [(1, 0), (2, 1), (2, 0)]
    assert platoon_chain(TOPOLOGY, 0, 2) == [0, 1, 2]
    assert platoon_chain(TOPOLOGY, 2, 0) is None


def test_leader_message_arrives_over_two_hops_when_the_direct_link_is_down(straight_road):
    """The leader -> second follower link loses everything; relayed along the platoon, the
    leader's plan of this step reaches the second follower over the first."""
    none = _Comm(_config(straight_road, "none"))
    none.step(0.1)
    assert none.inbox.t[2, 0] == 0.0  # only the t = 0 plan: the direct beacon is lost
    assert none.inbox.t[1, 0] == pytest.approx(0.1)
    relayed = _Comm(_config(straight_road, "platoon"))
    landed = relayed.step(0.1)
    assert relayed.inbox.t[2, 0] == pytest.approx(0.1)
    chain = [p for node, p in landed if node == "p0.2" and p.origin == 0]
    assert len(chain) == 1 and chain[0].path == ["p0.0", "p0.1", "p0.2"]
    np.testing.assert_array_equal(relayed.inbox.plans[2, 0], relayed.inbox.plans[1, 0])
    assert relayed.updates == 1  # only the copy the beacon could not bring changed a plan


def test_rsu_path_when_the_platoon_link_is_down_too(straight_road):
    """Leader -> follower 2 and follower 1 -> follower 2 both down: only V2I then I2V
    brings the leader's plan (and the predecessor's)."""
    config = _config(straight_road, "platoon+rsu")
    comm = _Comm(config, down=((0, 2), (1, 2)))
    landed = comm.step(0.1)
    assert comm.inbox.t[2, 0] == pytest.approx(0.1) and comm.inbox.t[2, 1] == pytest.approx(0.1)
    paths = {tuple(p.path) for node, p in landed if node == "p0.2"}
    assert ("p0.0", "rsu0", "p0.2") in paths and ("p0.1", "rsu0", "p0.2") in paths
    platoon_only = _Comm(_config(straight_road, "platoon"), down=((0, 2), (1, 2)))
    platoon_only.step(0.1)
    assert platoon_only.inbox.t[2, 0] == 0.0


def test_routes_by_mode(straight_road):
    config = _config(straight_road, "platoon+rsu")
    states = _states(0.0)
    links = _links(states, config)
    view = RoutingView(links, config.data, config.channel, np.zeros(4), np.zeros(4),
                       np.zeros(4), np.zeros(4), links.nodes.position, 0.0, 1.0, 1.0)
    routes = control_routes(view, TOPOLOGY, "platoon+rsu", 2400)
    assert (0, [0, 1, 2]) in routes and (1, [1, 2]) in routes
    assert sorted(r for o, r in routes if 3 in r) == [[0, 3, 1], [0, 3, 2], [1, 3, 2]]
    assert [r for _, r in control_routes(view, TOPOLOGY, "platoon", 2400)] == [[0, 1, 2],
                                                                              [1, 2]]
    assert control_routes(view, TOPOLOGY, "none", 2400) == []


def test_data_load_delays_and_drops_control_copies(straight_road):
    """The relaying follower's queues full of data: the leader's copy waits behind the data
    (FIFO, shared slots) and arrives later or not at all."""
    perfect = {"loss_model": "perfect"}

    def chain_delays(data):
        comm = _Comm(_config(straight_road, "platoon", data, channel=perfect))
        delays = []
        for k in range(1, 8):
            for node, p in comm.step(0.1 * k):
                if node == "p0.2" and p.origin == 0:
                    delays.append(p.finished_s - p.created_s)
        return delays, comm.network.control_counts

    idle, idle_counts = chain_delays(None)
    loaded, loaded_counts = chain_delays({"load_pps": 900.0, "destination_rsu": 0})
    assert len(idle) == 7 and "dropped_deadline" not in idle_counts
    assert len(loaded) < len(idle) or np.mean(loaded) > 2 * np.mean(idle)
    assert sum(v for k, v in loaded_counts.items() if k.startswith("dropped")) > 0


def test_one_reception_rule():
    fading = np.array([True, False, True, False])
    markov = np.array([True, True, False, False])
    assert reception("paper", fading, markov).tolist() == [True, False, False, False]
    # the default SINR rule: its fading draw and the link state, as single-hop beacons
    assert reception("sinr", fading, markov).tolist() == [True, False, False, False]
    assert reception("markov", fading, markov).tolist() == [True, True, False, False]
    assert reception("perfect", fading, markov).all()
    # one hop on plain bools (RelayLoss.passes) gives the arrays' answer
    for model in ("paper", "sinr", "markov", "perfect"):
        rows = reception(model, fading, markov).tolist()
        one = [reception(model, f, k) for f, k in zip(fading.tolist(), markov.tolist(),
                                                      strict=True)]
        assert one == rows and all(type(x) is bool for x in one)


def test_iid_loss_applies_to_each_relayed_hop(straight_road):
    """loss_good = loss_bad = 0.3: every hop of a relayed copy is lost with p = 0.3."""
    config = _config(straight_road, "platoon", channel={
        "loss_model": "markov", "markov": {"p_gb": 0.0, "p_bg": 1.0, "loss_good": 0.3,
                                           "loss_bad": 0.3}})
    loss = RelayLoss(config.channel, BeaconExchange(config.channel, 3, 0.1, 0), 1, 7)
    got = [loss.passes(0, 1, 1.0, 3) for _ in range(4000)] + \
        [loss.passes(1, 3, 1.0, 3) for _ in range(4000)]
    assert np.mean(got) == pytest.approx(0.7, abs=0.03)


def test_bad_beacon_fields(straight_road):
    with pytest.raises(ConfigError, match="beacons.relay"):
        load_scenario(straight_road, extra={"beacons": {"relay": "flood"}})
    with pytest.raises(ConfigError, match="beacons.period_s"):
        load_scenario(straight_road, extra={"beacons": {"period_s": 0.15}})
    with pytest.raises(ConfigError, match="beacons.relay"):
        load_scenario(straight_road, extra={"beacons": {"relay": "platoon+rsu"},
                                            "rsu": {"positions_m": []}})


def test_a_relayed_hop_under_the_sinr_rule_takes_the_networks_success_draw(straight_road):
    """Under the default SINR rule a hop of a copy passes by the packet network's SINR
    success probability and the link state: a hopeless hop (p = 0) never passes, a sure
    one (p = 1) always does with a loss-free chain; in between it passes about p."""
    config = _config(straight_road, "platoon", channel={
        "loss_model": "sinr", "markov": {"p_gb": 0.0, "p_bg": 1.0, "loss_good": 0.0,
                                         "loss_bad": 0.0}})
    loss = RelayLoss(config.channel, BeaconExchange(config.channel, 3, 0.1, 0), 1, 7)
    assert not any(loss.passes(0, 1, 0.0, 3) for _ in range(200))
    assert all(loss.passes(0, 1, 1.0, 3) for _ in range(200))
    assert np.mean([loss.passes(0, 1, 0.4, 3) for _ in range(4000)]) == pytest.approx(
        0.4, abs=0.03)


def test_best_rsus_is_each_pairs_best_two_hop_product():
    """best_rsus on every tracked pair at once: per pair the RSU maximising
    P(origin -> RSU) x P(RSU -> follower), the first of equal ones, None where no RSU links
    both (by hand on three vehicles and three RSUs)."""
    from dynaroute_sumo.routing.control_relay import best_rsus

    success = np.array([[0.9, 0.5, 0.0],
                        [0.2, 0.8, 0.0],
                        [0.0, 0.0, 0.0]])
    # (follower, origin): 1 <- 0: 0.18 vs 0.40 -> RSU 1 (graph index 3 + 1); 2 <- 0: none
    assert best_rsus(success.tolist(), [(1, 0), (2, 0), (0, 1)], 3) == [4, None, 4]
    equal = [[0.5, 0.5], [0.5, 0.5]]
    assert best_rsus(equal, [(1, 0)], 2) == [2]
    assert best_rsus([[], []], [(1, 0)], 2) == [None]
    assert best_rsus(success.tolist(), [], 3) == []


def test_each_control_copy_keeps_its_own_slot_count(straight_road, monkeypatch):
    """Control copies all carry packet id -1: the slots an attempt occupies must follow
    the attempt, not its id, or two copies starting in one slot share the last one's
    count (latent while every beacon needs one slot; bites with larger beacons)."""
    comm = _Comm(_config(straight_road, "platoon+rsu"), down=((0, 2), (1, 2)))
    given, used = [], []
    slots, transmit = PacketNetwork._slots, PacketNetwork._transmit

    def spy_slots(self, i, hop, packet, pos, nv):
        slots(self, i, hop, packet, pos, nv)
        given.append((i, hop, 1 + i))  # a different count per sender
        return 1 + i

    def spy_transmit(self, i, hop, channel, packet, queue, slot, g, now, links, pos, speed,
                     beacon_access, active, names, k, p_sinr):
        used.append((i, hop, k))
        return transmit(self, i, hop, channel, packet, queue, slot, g, now, links, pos,
                        speed, beacon_access, active, names, k, p_sinr)

    monkeypatch.setattr(PacketNetwork, "_slots", spy_slots)
    monkeypatch.setattr(PacketNetwork, "_transmit", spy_transmit)
    for t in (0.1, 0.2, 0.3):
        comm.step(t)
    assert len({i for i, _, _ in given}) >= 2  # copies from more than one sender
    assert used == given


def test_relay_loss_draws_in_batches_are_the_one_at_a_time_stream(straight_road):
    """RelayLoss takes its uniforms UNIFORM_BATCH at a time, in pairs (Markov, fading):
    across batch boundaries the hops see the values rng.random() gives one by one, so
    passes() answers as drawing each value alone would."""
    from dynaroute_sumo.comm import beacons

    config = _config(straight_road, "platoon", channel={
        "loss_model": "sinr", "markov": {"p_gb": 0.3, "p_bg": 0.3, "loss_good": 0.2,
                                         "loss_bad": 0.7}})
    exchange = BeaconExchange(config.channel, 3, 0.1, 0)
    loss = RelayLoss(config.channel, exchange, 1, 7)
    alone = np.random.default_rng(np.random.SeedSequence([7, 14]).spawn(2)[0])
    m = config.channel.markov
    hops = [(0, 1), (1, 2), (0, 3), (3, 2)] * (beacons.UNIFORM_BATCH // 2)  # 2 batches
    for n, (s, r) in enumerate(hops):
        p = (n % 7) / 6.0
        bad = exchange.markov.bad[s, r] if max(s, r) < 3 else loss.rsu_links.bad[
            min(s, r), max(s, r) - 3, int(s >= 3)]
        want = (alone.random() >= (m.loss_bad if bad else m.loss_good)) \
            & (alone.random() < p)
        assert loss.passes(s, r, p, 3) is bool(want)
        if n % 50 == 0:
            exchange.advance_links()
            loss.advance()
    assert len(hops) * 2 > beacons.UNIFORM_BATCH


def test_control_routes_cached_per_topology_follow_a_changed_topology(straight_road):
    """The platoon part of the routes is reused while the topology's arrays are the same
    and found anew for a changed one (a merge: the second follower follows the leader)."""
    config = _config(straight_road, "platoon")
    links = _links(_states(0.0), config)
    view = RoutingView(links, config.data, config.channel, np.zeros(4), np.zeros(4),
                       np.zeros(4), np.zeros(4), links.nodes.position, 0.0, 1.0, 1.0)
    first = control_routes(view, TOPOLOGY, "platoon", 2400)
    first[0][1].append(99)  # a caller changing its lists changes no later answer
    assert control_routes(view, TOPOLOGY, "platoon", 2400) == [(0, [0, 1, 2]), (1, [1, 2])]
    merged = TOPOLOGY.with_predecessor(2, 0, 0)
    assert control_routes(view, merged, "platoon", 2400) == [(0, [0, 1])]  # the longest: first
    assert tracked_pairs(merged) == [(1, 0), (2, 0)]
    assert control_routes(view, TOPOLOGY, "platoon", 2400) == [(0, [0, 1, 2]), (1, [1, 2])]


def test_rsu_success_from_the_step_radio_is_hop_success_of_each_link(straight_road):
    """Under the SINR rule the RSU choice reads eq. 18's P from the packet network's
    StepRadio (link_success): bit for bit metrics.hop_success of each vehicle-RSU link
    alone; without it (another caller's view) rsu_success computes the same values."""
    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.control_relay import rsu_success
    from dynaroute_sumo.routing.network import StepRadio

    config = _config(straight_road, "platoon+rsu", channel={"loss_model": "sinr"})
    c = config.channel
    states = _states(0.0)
    states.x[:] = [640.0, 700.0, 770.0]  # three different distances to the RSU
    links = _links(states, config)
    network = PacketNetwork(config, IDS, 0)
    radio = StepRadio(c, links.nodes.position, 3, network.noise_dbm, links)
    args = (links, config.data, c, np.zeros(4), np.zeros(4), np.zeros(4), np.zeros(4),
            links.nodes.position, 0.0, 1.0, 1.0)
    with_radio = np.array(rsu_success(RoutingView(*args, link_success=radio.link_success),
                                      3, 2400))
    alone = np.array(rsu_success(RoutingView(*args), 3, 2400))
    for v in range(3):
        d = float(np.hypot(*(links.nodes.position[3] - links.nodes.position[v])))
        want = m.hop_success(2400, np.array([d]), True, 1, c, config.data, 1.0, 1.0)[0][0]
        assert with_radio[v, 0] == alone[v, 0] == want
    assert len(set(with_radio[:, 0].tolist())) == 3 and with_radio.min() > 0
    for bits in (2400, 8000):  # the MCS the links were valued at is the one they pick
        p = radio.link_success(bits)
        assert len(p) == links.n_edges
        for e, (s, r) in enumerate(zip(links.src.tolist(), links.dst.tolist(), strict=True)):
            d = float(np.hypot(*(links.nodes.position[r] - links.nodes.position[s])))
            assert p[e] == m.hop_success(bits, np.array([d]), np.array([s >= 3 or r >= 3]), 1,
                                         c, config.data, 1.0, 1.0)[0][0]
    paper = _config(straight_road, "platoon+rsu", channel={"loss_model": "paper"})
    assert StepRadio(paper.channel, links.nodes.position, 3, network.noise_dbm,
                     links).link_success(2400) is None


# -- the relays' fast paths, each against the code it replaced, bit for bit ----------


def test_receive_relayed_on_plain_rows_keeps_the_array_answer():
    """Copies with repeated (receiver, sender) pairs, equal and older plan times, copies at
    their own origin and at RSUs, in any order: receive_relayed (plain rows) holds the
    same times and plans and counts the same updates as the rows gathered into arrays."""
    from types import SimpleNamespace

    rng = np.random.default_rng(3)
    index = {v: k for k, v in enumerate(IDS)}
    for _ in range(200):
        plans = rng.normal(size=(3, 6, 3))
        start = Inbox.from_plans(plans, 0.0)
        start.t[:] = rng.choice([0.0, 0.1, 0.2], size=(3, 3))
        landed = [(str(rng.choice([*IDS, "rsu0"])), SimpleNamespace(
            origin=int(rng.integers(0, 3)), plan_time=float(rng.choice(
                [0.0, 0.1, 0.2, 0.3, 0.3 + 5e-10])), payload=rng.normal(size=(6, 3))))
            for _ in range(int(rng.integers(1, 12)))]
        rows = [(index[n], p.origin, p.plan_time, p.payload) for n, p in landed
                if n in index and index[n] != p.origin]
        want = Inbox(start.t.copy(), start.plans.copy())
        got = Inbox(start.t.copy(), start.plans.copy())
        count = want.receive_copies(*(np.array(x) for x in zip(*rows, strict=True))) \
            if rows else 0
        assert receive_relayed(got, landed, index) == count
        assert np.array_equal(got.t, want.t) and np.array_equal(got.plans, want.plans)


def _best_rsus_on_arrays(success, pairs, n_vehicles):
    """best_rsus as it was: one numpy product table and argmax over all pairs."""
    if not pairs or not success.shape[1]:
        return [None] * len(pairs)
    follower, origin = (list(x) for x in zip(*pairs, strict=True))
    p = success[origin] * success[follower]
    best = (n_vehicles + np.argmax(p, axis=1)).tolist()
    return [int(r) if ok else None for r, ok in zip(best, (p.max(axis=1) > 0).tolist(),
                                                     strict=True)]


def test_best_rsus_on_plain_floats_is_the_array_answer():
    """Random tables with ties, zeros (no link) and near-equal products: rows of plain
    floats and the array give the RSU the numpy argmax gave."""
    rng = np.random.default_rng(5)
    for _ in range(500):
        n, r = int(rng.integers(2, 9)), int(rng.integers(1, 4))
        success = rng.choice([0.0, 0.25, 0.5, 1.0, *rng.random(3).tolist()], size=(n, r))
        pairs = [(int(f), int(o)) for f, o in rng.integers(0, n, (int(rng.integers(1, 8)), 2))]
        want = _best_rsus_on_arrays(success, pairs, 10)
        assert best_rsus(success.tolist(), pairs, 10) == want


def _rsu_success_as_array(view, vehicles, size_bits):
    """rsu_success as it was: the vehicles' rows of an array, P from every link's."""
    links, nv = view.links, view.links.nodes.n_vehicles
    out = np.zeros((len(vehicles), len(links.nodes.names) - nv))
    among = np.zeros(len(links.nodes.names), dtype=bool)
    among[vehicles] = True
    edges = np.flatnonzero(among[links.src] & (links.dst >= nv))
    if len(edges):
        row = np.searchsorted(vehicles, links.src[edges])
        every = view.link_success(size_bits) if view.link_success is not None else None
        out[row, links.dst[edges] - nv] = (every[edges] if every is not None else
                                          view.success(size_bits, links.distance_m[edges],
                                                       True))
    return out


@pytest.mark.parametrize("loss_model", ["sinr", "paper"])
def test_rsu_rows_and_link_success_of_some_links_are_the_whole_graphs_values(
        straight_road, loss_model):
    """Platoons spread over three RSUs: rsu_success's rows (P of the vehicle-RSU links
    alone) equal the rows the whole graph's P gave, for two sizes and either order of
    asking; StepRadio.link_success(bits, edges) is link_success(bits)[edges]; the RSU
    each pair gets is the same."""
    from dynaroute_sumo.routing.network import StepRadio

    config = load_scenario(straight_road, extra={"channel": {"loss_model": loss_model}})
    rng = np.random.default_rng(1)
    network = PacketNetwork(config, (), 0)
    for _ in range(20):
        n, n_rsu = 6, 3
        pos = np.vstack([np.column_stack([rng.uniform(0, 1500, n), rng.uniform(-5, 0, n)]),
                         np.column_stack([[300.0, 800.0, 1300.0], np.full(n_rsu, 15.0)])])
        nodes = Nodes(tuple(f"v{k}" for k in range(n)) + ("rsu0", "rsu1", "rsu2"), pos,
                      np.zeros((n + n_rsu, 2)), np.zeros(n + n_rsu, int),
                      np.array(["p0"] * n + [""] * n_rsu), np.zeros(n + n_rsu, int), n)
        links = build_link_graph(nodes, config.channel, 30.0)
        for bits in (2400, 8000):
            whole = StepRadio(config.channel, pos, n, network.noise_dbm, links)
            part = StepRadio(config.channel, pos, n, network.noise_dbm, links)
            args = (links, config.data, config.channel, np.zeros(n + n_rsu),
                    np.zeros(n + n_rsu), np.zeros(n + n_rsu), np.zeros(n + n_rsu), pos, 0.0,
                    network.varpi_v2v, network.varpi_v2i)
            old = _rsu_success_as_array(RoutingView(*args, link_success=whole.link_success),
                                        np.arange(4), bits)
            new = rsu_success(RoutingView(*args, link_success=part.link_success), 4, bits)
            assert np.array_equal(np.array(new), old) and type(new[0][0]) is float
            pairs = [(1, 0), (2, 0), (3, 2), (3, 0)]
            assert best_rsus(new, pairs, n) == _best_rsus_on_arrays(old, pairs, n)
            if loss_model == "sinr":
                edges = np.flatnonzero(links.dst >= n)
                first = part.link_success(bits, edges)  # before the whole graph's P
                assert np.array_equal(first, whole.link_success(bits)[edges])
                assert np.array_equal(whole.link_success(bits, edges), first)  # after
            else:
                assert part.link_success(bits, np.arange(2)) is None


def test_control_next_hop_kept_per_node_and_copy_is_follow_route(straight_road):
    """The next hop a step's view keeps for (node, copy) is follow_route's, for every node
    of a route (the last: None); another copy or node is found anew, and a view of a step
    whose links lost the hop answers None."""
    from dynaroute_sumo.routing.network import Packet
    from dynaroute_sumo.routing.routers import follow_route

    config = _config(straight_road, "platoon")
    links = _links(_states(0.0), config)
    args = (config.data, config.channel, np.zeros(4), np.zeros(4), np.zeros(4),
            np.zeros(4), links.nodes.position, 0.0, 1.0, 1.0)
    view = RoutingView(links, *args)
    copies = [Packet(-1, "control", "p0.0", "p0.2", 2400, 0.0, route=list(IDS)),
              Packet(-1, "control", "p0.0", "rsu0", 2400, 0.0, route=["p0.0", "rsu0"])]
    for copy in copies:
        for i in range(4):
            for _ in range(2):  # kept, then read back
                assert control_next_hop(view, i, copy) == follow_route(view, i, copy.route)
    assert control_next_hop(view, 0, copies[0]) == 1
    assert control_next_hop(view, 1, copies[0]) == 2
    assert control_next_hop(view, 2, copies[0]) is None
    assert control_next_hop(view, 0, copies[1]) == 3
    assert len(view.route_hops) == 8
    far = _states(0.0)
    far.x[1] += 1000.0  # the second vehicle out of everyone's range
    apart = RoutingView(_links(far, config), *args)
    assert control_next_hop(apart, 0, copies[0]) is None is follow_route(apart, 0,
                                                                         copies[0].route)


def test_send_control_counts_every_copy_and_shares_an_rsu_uplink(straight_road):
    """Three copies of one origin through one RSU and one down the platoon: two packets at
    the origin (the uplink fans out to both followers), "sent" counts all four, and a round
    without copies adds no count."""
    config = _config(straight_road, "platoon+rsu", channel={"loss_model": "sinr"})
    links = _links(_states(0.0), config)
    network = PacketNetwork(config, IDS, 0, None)
    plan = np.zeros((3, 3))
    network.send_control(0.0, links, [])
    assert network.control_counts == {}
    network.send_control(0.0, links, [([0, 1, 2], 0, plan, 0.0), ([0, 3, 1], 0, plan, 0.0),
                                      ([0, 3, 2], 0, plan, 0.0), ([1, 3, 2], 1, plan, 0.0)])
    assert network.control_counts == {"sent": 4}
    held = [p for q in network.queues["p0.0"] for p in q]
    assert [(p.route, p.destination, p.fanout) for p in held] == [
        (list(IDS), "p0.2", []), (["p0.0", "rsu0"], "rsu0", ["p0.1", "p0.2"])]
    assert all(p.kind == "control" and p.origin == 0 and p.payload is plan and
               p.size_bits == config.channel.beacon_bits for p in held)
    assert [p.fanout for q in network.queues["p0.1"] for p in q] == [["p0.2"]]


@pytest.mark.parametrize("rule", ["sinr", "paper", "markov", "perfect"])
def test_relay_loss_passes_is_reception_of_its_two_draws(straight_road, rule):
    """Each hop's answer is reception(rule, fading draw < P, Markov draw >= loss level)
    of the hop's own two uniforms, under every rule and for numpy as well as plain
    probabilities (the rule's four answers are found once, from reception itself)."""
    config = _config(straight_road, "platoon", channel={
        "loss_model": rule, "markov": {"p_gb": 0.3, "p_bg": 0.3, "loss_good": 0.2,
                                       "loss_bad": 0.7}})
    exchange = BeaconExchange(config.channel, 3, 0.1, 0)
    loss = RelayLoss(config.channel, exchange, 1, 11)
    alone = np.random.default_rng(np.random.SeedSequence([11, 14]).spawn(2)[0])
    m = config.channel.markov
    answers = set()
    for n in range(600):
        s, r = [(0, 1), (1, 2), (0, 3), (3, 2)][n % 4]
        p = (n % 5) / 4.0 if n % 2 else np.float64((n % 5) / 4.0)
        bad = exchange.markov.bad[s, r] if max(s, r) < 3 else loss.rsu_links.bad[
            min(s, r), max(s, r) - 3, int(s >= 3)]
        u_markov, u_fading = alone.random(), alone.random()
        want = reception(rule, bool(u_fading < p), bool(u_markov >= (m.loss_bad if bad
                                                                    else m.loss_good)))
        got = loss.passes(s, r, p, 3)
        assert got is want
        answers.add(got)
        if n % 40 == 0:
            exchange.advance_links()
            loss.advance()
    assert answers == ({True} if rule == "perfect" else {True, False})
