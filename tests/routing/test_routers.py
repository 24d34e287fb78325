"""Each router's choice on one constructed example.

Source i at x = 0 (20 m/s), destination RSU at x = 600 m (out of i's reach).
Relay A at 150 m, 35 m/s: the nearest to the destination, but leaving i's
161 m range in (161 - 150) / 15 = 0.73 s. Relay B at 110 m, 22 m/s: less
progress, but it stays, and its link is more reliable.
"""

import numpy as np
import pytest

from dynaroute_sumo.comm.linkgraph import Nodes, build_link_graph
from dynaroute_sumo.config import DataConfig
from dynaroute_sumo.routing.network import Packet
from dynaroute_sumo.routing.routers import ROUTERS, RoutingView

from ..conftest import table1_channel

NAMES = ("i", "A", "B", "rsu0")


def _view(queue=(0, 0, 0, 0), accel=(0, 0, 0, 0)):
    pos = np.array([[0.0, 0.0], [150.0, 0.0], [110.0, 0.0], [600.0, 0.0]])
    vel = np.array([[20.0, 0.0], [35.0, 0.0], [22.0, 0.0], [0.0, 0.0]])
    nodes = Nodes(NAMES, pos, vel, np.zeros(4, int), np.full(4, ""), np.array(queue), 3)
    links = build_link_graph(nodes, table1_channel(rsu_range_m=400.0), 30.0)
    channel = table1_channel(rsu_range_m=400.0)
    from dynaroute_sumo.comm import channel as ch

    varpi = ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0)
    return RoutingView(links, DataConfig(), channel, np.array(queue), np.zeros(4), np.zeros(4),
                       np.array(accel, dtype=float), pos + vel * 2.0, 0.0, varpi,
                       ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0, 10.0))


def _packet():
    return Packet(0, "i->rsu0", "i", "rsu0", 8000, 0.0, path=["i"], speeds=[])


def test_example_graph():
    view = _view()
    edges = set(zip(view.links.src.tolist(), view.links.dst.tolist(), strict=True))
    assert (0, 1) in edges and (0, 2) in edges and (0, 3) not in edges


def test_dynaroute_takes_the_relay_that_stays():
    assert ROUTERS["dynaroute"]().next_hop(_view(), 0, _packet()) == 2


def test_greedy_baselines_take_the_nearest_to_the_destination():
    for name in ("gpsr", "erp", "dmpc_routing"):
        assert ROUTERS[name]().next_hop(_view(), 0, _packet()) == 1, name


def test_erp_avoids_a_congested_or_hazardous_relay():
    assert ROUTERS["erp"]().next_hop(_view(queue=(0, 36, 0, 0)), 0, _packet()) == 2
    assert ROUTERS["erp"]().next_hop(_view(accel=(0, -3.0, 0, 0)), 0, _packet()) == 2


def test_routers_never_go_back_and_skip_full_queues():
    packet = _packet()
    packet.path = ["i", "B"]  # B already carried it
    assert ROUTERS["dynaroute"]().next_hop(_view(), 0, packet) == 1
    assert ROUTERS["gpsr"]().next_hop(_view(queue=(0, 40, 0, 0)), 0, _packet()) == 2


def test_direct_to_the_destination_when_in_reach():
    view = _view()
    relay = 1  # A is 450 m from the RSU: within its 400 m V2I range? no; B neither
    assert view.links.dst[view.out_edges(relay)].tolist().count(3) == 0
    pos = view.links.nodes.position.copy()
    pos[1] = [300.0, 0.0]  # A now 300 m from the RSU
    nodes = Nodes(NAMES, pos, view.links.nodes.velocity, np.zeros(4, int), np.full(4, ""),
                  np.zeros(4, int), 3)
    links = build_link_graph(nodes, table1_channel(rsu_range_m=400.0), 30.0)
    view2 = RoutingView(links, view.data, view.channel, view.queue, view.relayed,
                        view.received, view.accel, view.predicted, 0.0, view.varpi_v2v,
                        view.varpi_v2i)
    packet = _packet()
    packet.path = ["i", "A"]
    for name in ROUTERS:
        assert ROUTERS[name]().next_hop(view2, 1, packet) == 3, name


@pytest.mark.parametrize("name", list(ROUTERS))
def test_local_maximum_waits(name):
    # i alone with the RSU out of reach: no next hop
    pos = np.array([[0.0, 0.0], [600.0, 0.0]])
    nodes = Nodes(("i", "rsu0"), pos, np.zeros((2, 2)), np.zeros(2, int), np.full(2, ""),
                  np.zeros(2, int), 1)
    links = build_link_graph(nodes, table1_channel(rsu_range_m=400.0), 30.0)
    view = RoutingView(links, DataConfig(), table1_channel(), np.zeros(2), np.zeros(2),
                       np.zeros(2), np.zeros(2), pos, 0.0, 1e4, 1e4)
    assert ROUTERS[name]().next_hop(view, 0, _packet()) is None


def test_candidate_paths_reach_the_destination_best_first():
    from dynaroute_sumo.routing.routers import candidate_paths

    # a chain i (0) -> 150 -> 300 -> 450, RSU at 600 with 400 m reach
    xs = [0.0, 150.0, 300.0, 450.0]
    pos = np.array([[x, 0.0] for x in xs] + [[600.0, 0.0]])
    vel = np.array([[20.0, 0.0]] * 4 + [[0.0, 0.0]])
    names = ("i", "a", "b", "c", "rsu0")
    nodes = Nodes(names, pos, vel, np.zeros(5, int), np.full(5, ""), np.zeros(5, int), 4)
    links = build_link_graph(nodes, table1_channel(rsu_range_m=400.0), 30.0)
    from dynaroute_sumo.comm import channel as ch

    view = RoutingView(links, DataConfig(), table1_channel(rsu_range_m=400.0), np.zeros(5),
                       np.zeros(5), np.zeros(5), np.zeros(5), pos, 0.0,
                       ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0),
                       ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0, 10.0))
    paths = candidate_paths(view, 0, _packet(), k=3)
    assert paths and all(p[0][0] == 0 and p[0][-1] == 4 for p in paths)
    assert [v for _, v in paths] == sorted((v for _, v in paths), reverse=True)


# -- eq. 14 with the reach that bounds the link (issue 12, defect 1) -----------

def _pair_view(relayed=(0, 0, 0, 0), heard=(0, 0, 0, 0), data=None):
    """i at 0 m (20 m/s); A at 150 m, 36 m/s: drawing away, out of the 161 m reach in
    (161 - 150) / 16 = 0.69 s; B at 148 m in the next lane, 4 m/s: i closes in on it,
    the link lasts ~19 s. Both speed spreads are 8 m/s; A is the proven relay."""
    pos = np.array([[0.0, 0.0], [150.0, 0.0], [148.0, 3.2], [600.0, 0.0]])
    vel = np.array([[20.0, 0.0], [36.0, 0.0], [4.0, 0.0], [0.0, 0.0]])
    channel = table1_channel(rsu_range_m=400.0)
    nodes = Nodes(NAMES, pos, vel, np.zeros(4, int), np.full(4, ""), np.zeros(4, int), 3)
    links = build_link_graph(nodes, channel, 30.0)
    from dynaroute_sumo.comm import channel as ch

    return RoutingView(links, data or DataConfig(), channel, np.zeros(4, int),
                       np.array(relayed), np.array(relayed), np.zeros(4), pos, 0.0,
                       ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0),
                       ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0, 10.0),
                       heard_queue=np.array(heard))


def _edge(view, a, b):
    return int(np.flatnonzero((view.links.src == a) & (view.links.dst == b))[0])


def test_staying_time_counts_to_the_sinr_limited_reach():
    view = _view()  # A at 150 m, 15 m/s faster than i: (161 - 150) / 15 s
    reach = 160.975
    assert view.links.staying_time_s[_edge(view, 0, 1)] == pytest.approx((reach - 150) / 15,
                                                                          rel=1e-3)


def test_relay_about_to_leave_loses_because_of_eq14():
    from dataclasses import replace

    from dynaroute_sumo.config import PATH_FACTORS

    view = _pair_view(relayed=(0, 30, 0, 0))
    assert view.links.staying_time_s[_edge(view, 0, 1)] < 0.7  # below the 1 s clamp
    assert view.links.staying_time_s[_edge(view, 0, 2)] > 10.0
    router = ROUTERS["dynaroute"]()
    assert router.next_hop(view, 0, _packet()) == 2
    assert router.log.decisions == 1 and router.log.staying_below_clamp == 1
    assert router.log.changed["staying_time"] == 1
    without = replace(view.data, path_factors=tuple(f for f in PATH_FACTORS
                                                    if f != "staying_time"))
    assert ROUTERS["dynaroute"]().next_hop(_pair_view(relayed=(0, 30, 0, 0), data=without),
                                           0, _packet()) == 1


# -- eq. 20's vehicle status (defect 2) ------------------------------------------

def test_status_zero_relay_has_room_but_loses_on_node_weight():
    from dataclasses import replace

    from dynaroute_sumo.config import PATH_FACTORS

    data = DataConfig()
    assert data.processing_limit < data.q_max * 2  # the two limits differ
    busy = (0, 0, 30, 0)  # B can queue (30 < 40) but not forward it this step (30 >= 25)
    view = _pair_view(heard=busy)
    assert view.has_room[2] and view.status[2] == 0 and view.status[1] == 1
    # Without eq. 14 B and A are close; B's status 0 then decides against it ...
    no_stay = replace(data, path_factors=tuple(f for f in PATH_FACTORS if f != "staying_time"))
    idle = ROUTERS["dynaroute"]().next_hop(_pair_view(data=no_stay), 0, _packet())
    router = ROUTERS["dynaroute"]()
    assert router.next_hop(_pair_view(heard=busy, data=no_stay), 0, _packet()) == 1
    assert idle == 2 and router.log.status_zero == 1
    # ... and with eq. 14, B's much longer link outweighs it: chosen at status 0.
    assert ROUTERS["dynaroute"]().next_hop(view, 0, _packet()) == 2


# -- what a router knows (defect 3) ---------------------------------------------------

def test_neighbour_state_is_as_heard_not_live():
    view = _pair_view()
    view.queue[2] = 40  # B's live queue is full, but i has not heard it yet
    assert view.has_room[2]
    assert ROUTERS["dynaroute"]().next_hop(view, 0, _packet()) == 2


# -- ERP's hazard term (defect 4) --------------------------------------------------

def test_a_braking_neighbour_lowers_erps_score():
    router = ROUTERS["erp"]()
    view, braking = _view(), _view(accel=(0, -3.0, 0, 0))
    edges = view.out_edges(0)
    edges = edges[view.links.dst[edges] != 3]
    j, _, calm = router.scores(view, 0, edges, 3)
    _, _, hazard = router.scores(braking, 0, edges, 3)
    a = int(np.flatnonzero(j == 1)[0])
    assert hazard[a] == pytest.approx(0.2 * calm[a])


def test_dynaroute_cached_hop_terms_give_a_fresh_views_values():
    """The hop terms DynaRoute keeps per step (node, destination, size, own queue) give
    the values a fresh view computes: for a packet that visited a candidate (a subset of
    the kept terms), after the node's own queue grew (new terms: a longer wait) and as it
    shrinks again (the terms found with the longer queue's)."""
    router = ROUTERS["dynaroute"]()
    view = _view()
    first = router.scores(view, 0, _packet())
    visited = Packet(1, "i->rsu0", "i", "rsu0", 8000, 0.0, path=["A", "i"], speeds=[30.0])
    assert len(view.hop_terms) == 1
    for packet in (_packet(), visited):
        cached = router.scores(view, 0, packet)
        fresh = ROUTERS["dynaroute"]().scores(_view(), 0, packet)
        for a, b in zip(cached[:2], fresh[:2], strict=True):
            assert a.tolist() == b.tolist()
    assert len(view.hop_terms) == 1  # both from the same terms
    assert first[0].tolist() == [1, 2] and router.scores(view, 0, visited)[0].tolist() == [2]
    view.queue[0] = 30  # the node's own queue, live: the hop goes later
    longer = router.scores(view, 0, _packet())
    again = _view()
    again.queue[0] = 30
    fresh = ROUTERS["dynaroute"]().scores(again, 0, _packet())
    assert longer[1].tolist() == fresh[1].tolist() != first[1].tolist()
    # found with it, on one array: the terms at the 7 shorter queues (RSU not in reach)
    assert sorted(key[3] for key in view.hop_terms) == [0] + list(range(23, 31))
    for q in (29, 23):
        view.queue[0] = again.queue[0] = q
        kept = router.scores(view, 0, _packet())
        fresh = ROUTERS["dynaroute"]().scores(again, 0, _packet())
        assert kept[1].tobytes() == fresh[1].tobytes() != longer[1].tobytes()
    assert len(view.hop_terms) == 9


@pytest.mark.parametrize("relayed", [(0, 0, 0, 0), (0, 30, 0, 0), (0, 0, 30, 0)])
def test_dynaroute_factor_counts_are_the_choices_without_each_factor(relayed):
    """DecisionLog.changed[f] (all factors' counts formed on one array) is 1 exactly when a
    router without factor f (data.path_factors) picks another relay for the packet."""
    from dataclasses import replace

    from dynaroute_sumo.config import PATH_FACTORS

    router = ROUTERS["dynaroute"]()
    chosen = router.next_hop(_pair_view(relayed=relayed), 0, _packet())
    assert router.log.decisions == 1
    for f in PATH_FACTORS:
        without = replace(DataConfig(), path_factors=tuple(g for g in PATH_FACTORS if g != f))
        other = ROUTERS["dynaroute"]().next_hop(_pair_view(relayed=relayed, data=without), 0,
                                                _packet())
        assert router.log.changed[f] == int(other != chosen), f
    if relayed == (0, 30, 0, 0):  # A, the proven relay about to leave: eq. 14 decides
        assert router.log.changed["staying_time"] == 1


@pytest.mark.parametrize("v2i", [True, False])
def test_sinr_hop_success_is_hop_success_bit_for_bit(v2i):
    """The router's eq. 18 under the SINR rule (constants kept per channel, kind and size)
    gives metrics.hop_success's bits, on arrays and on single distances (0-1,500 m, two
    channels, 1 ms and 0.2 ms slots: K of 1 to 50 slots at the robust MCS or the next)."""
    from dataclasses import replace

    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.routers import _sinr_hop_success

    rng = np.random.default_rng(3)
    d = np.concatenate([rng.uniform(0.0, 1500.0, 4000), [0.0, 0.5, 1.0, 5e3]])
    slots = set()
    for channel in (table1_channel(loss_model="sinr"),
                    replace(table1_channel(loss_model="sinr"), implementation_margin_db=2.0,
                            rsu_antenna_gain_dbi=3.0, tx_power_dbm=23.0, slot_s=2e-4)):
        for size in (1000, 2400, 8000, 30000):
            expected, k = m.hop_success(size, d, v2i, 1, channel, DataConfig(), 1.0, 1.0)
            slots |= set(k.tolist())
            assert _sinr_hop_success(size, d, v2i, channel).tobytes() == expected.tobytes()
            for x in d[::50].tolist():
                one = m.hop_success(size, x, v2i, 1, channel, DataConfig(), 1.0, 1.0)[0]
                got = _sinr_hop_success(size, x, v2i, channel)
                assert np.shape(got) == np.shape(one) and float(got) == float(one)
    assert len(slots) >= 8


def test_views_lazy_arrays_and_direct_staying_are_the_eager_values():
    """n_path and contention, computed when first read, are eq. 20's N^path and the
    contention formula; staying_into_rsu is the staying time of the edge; a packet sent
    straight to the RSU keeps no relay terms."""
    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.routers import _hop_terms

    view = _view(queue=(2, 0, 5, 0))
    links = view.links
    assert "n_path" not in vars(view) and "contention" not in vars(view)
    assert view.n_path.tolist() == m.neighbour_relays(links.src, links.dst,
                                                      view.status).tolist()
    busy = (view.heard_queue[links.src] > 0).astype(float)
    assert view.contention.tolist() == (1.0 + np.bincount(
        links.dst, weights=busy, minlength=4) / view.channel.channels).tolist()
    near = _view()
    near.links.nodes.position[3] = [200.0, 0.0]  # the RSU within i's reach
    near = RoutingView(build_link_graph(near.links.nodes, near.channel, 30.0), near.data,
                       near.channel, near.queue, near.relayed, near.received, near.accel,
                       near.predicted, 0.0, near.varpi_v2v, near.varpi_v2i)
    edge = _edge(near, 0, 3)
    assert near.staying_into_rsu(edge) == float(near.links.staying_time_s[edge])
    terms = _hop_terms(near, 0, 3, 8000)
    assert terms.direct == edge and terms.p_direct >= near.data.direct_min_prob
    assert terms.j is None and terms.staying is None


def test_sinr_link_choice_is_mcs_choice_on_the_link_budget_bit_for_bit():
    """The packet network's MCS per attempt: sinr_link_choice on links of both kinds at
    once gives channel.mcs_choice(metrics.link_sinr_db(...))'s success and MCS, and
    _sinr_hop_success(as_single=True) on an array each single distance's value."""
    from dataclasses import replace

    from dynaroute_sumo.comm import channel as ch
    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.routers import _sinr_hop_success, sinr_link_choice

    rng = np.random.default_rng(4)
    d = rng.uniform(0.0, 1500.0, 5000)
    v2i = rng.random(5000) < 0.3
    for channel in (table1_channel(loss_model="sinr"),
                    replace(table1_channel(loss_model="sinr"), slot_s=2e-4,
                            implementation_margin_db=2.0, rsu_antenna_gain_dbi=3.0)):
        noise = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
        for size in (2400, 8000, 30000):
            success, mcs = ch.mcs_choice(m.link_sinr_db(d, v2i, channel), size, channel.slot_s,
                                         noise, channel.implementation_margin_db)
            got = sinr_link_choice(size, d, v2i, channel)
            assert got[0].tobytes() == success.tobytes() and got[1].tolist() == mcs.tolist()
            for kind in (True, False):
                single = [float(m.hop_success(size, x, kind, 1, channel, DataConfig(), 1.0,
                                              1.0)[0]) for x in d[:600].tolist()]
                assert _sinr_hop_success(size, d[:600], kind, channel,
                                         as_single=True).tolist() == single


def test_direct_success_is_each_direct_hops_own_value_at_every_shorter_queue():
    """RoutingView.direct_success (every holding vehicle's links into RSUs on one array)
    gives the value _hop_terms computes for the hop alone, at the queue each vehicle holds
    and every shorter one; None for a queue that grew, a vehicle holding nothing, or the
    paper's loss model."""
    from dataclasses import replace

    from dynaroute_sumo.comm import channel as ch

    rng = np.random.default_rng(6)
    n, rsus = 80, np.array([[300.0, 15.0], [900.0, 15.0]])
    pos = np.vstack([np.column_stack([rng.uniform(0, 1200, n), rng.choice([0.0, 3.2], n)]),
                     rsus])
    vel = np.vstack([np.column_stack([rng.uniform(15, 35, n), np.zeros(n)]), np.zeros((2, 2))])
    names = tuple(f"v{k}" for k in range(n)) + ("rsu0", "rsu1")
    nodes = Nodes(names, pos, vel, np.zeros(n + 2, int), np.full(n + 2, ""),
                  np.zeros(n + 2, int), n)
    queue = np.where(rng.random(n + 2) < 0.5, rng.integers(1, 5, n + 2), 0)
    queue[n:] = 0

    def view(channel):
        varpi = ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0)
        return RoutingView(build_link_graph(nodes, channel, 30.0), DataConfig(), channel,
                           queue, np.zeros(n + 2), np.zeros(n + 2), np.zeros(n + 2), pos,
                           0.0, varpi, varpi)

    sinr = table1_channel(loss_model="sinr", rsu_range_m=400.0)
    batch = view(sinr)
    checked = 0
    for i, z in zip(*(a.tolist() for a in batch.links.into_rsu[:2]), strict=True):
        for q in range(int(queue[i]) + 2):
            batch.queue[i] = q
            got = batch.direct_success(i, z, 8000)
            # _hop_terms' own computation of the hop alone
            p_i = pos[i] + vel[i] * ((np.int64(q) + 1) * batch.nominal_slots(8000)
                                     * sinr.slot_s)
            own = float(batch.success(8000, np.hypot(*(p_i - pos[z])), True))
            if 1 <= q <= queue[i]:
                assert got == own
                checked += 1
            else:
                assert got is None
        batch.queue[i] = queue[i]
    assert checked > 40
    assert view(replace(sinr, loss_model="paper")).direct_success(0, n, 8000) is None
    # the edge i -> z, into an RSU found without the graph's order, as the order gives it
    fresh = view(sinr)
    edges = dict(zip(zip(fresh.links.src.tolist(), fresh.links.dst.tolist(), strict=True),
                     range(fresh.links.n_edges), strict=True))
    for i in range(n + 2):
        for z in range(n + 2):
            assert batch.edge(i, z) == edges.get((i, z)), (i, z)


def test_view_fields_found_at_first_use_are_those_found_at_construction():
    """RoutingView's derived fields (speed, status, room, N^path, reliability,
    contention), found when first read, equal what computing them from the constructor's
    inputs gives, bit for bit, read in any order; what they read is a read-only copy, so
    nothing can change it in between (a caller's array is not frozen)."""
    from dynaroute_sumo.routing import metrics as m

    rng = np.random.default_rng(2)
    for order in (("contention", "n_path", "status"), ("status", "reliability", "speed")):
        view = _pair_view(relayed=tuple(rng.integers(0, 5, 4)), heard=(3, 0, 12, 1),
                          data=DataConfig(q_max=6, processing_limit=2))
        relayed = np.array(view.relayed)
        for name in order:
            getattr(view, name)
        links, data, c = view.links, view.data, view.channel
        status = m.vehicle_status(view.heard_queue, data.processing_limit)
        status[links.nodes.n_vehicles:] = 1
        busy = (view.heard_queue[links.src] > 0).astype(float)
        want = {"speed": np.hypot(*links.nodes.velocity.T), "status": status,
                "has_room": view.heard_queue < data.q_max * c.channels,
                "n_path": m.neighbour_relays(links.src, links.dst, status),
                "reliability": m.relay_reliability(relayed, relayed),
                "contention": 1.0 + np.bincount(links.dst, weights=busy, minlength=4)
                / c.channels}
        for name, value in want.items():
            got = getattr(view, name)
            assert got.dtype == value.dtype and np.array_equal(got, value), name
        assert view.status.tolist() == [0, 1, 0, 1] and view.has_room.tolist() == [
            True, True, False, True]
        for frozen in (view.heard_queue, view.relayed, view.received):
            with pytest.raises(ValueError, match="read-only"):
                frozen[0] = 1
    mine = np.zeros(4)
    view = RoutingView(view.links, view.data, view.channel, np.zeros(4), mine, mine,
                       np.zeros(4), view.predicted, 0.0, 1.0, 1.0)
    mine[0] = 1.0  # the caller's array stays writable; the view kept its own copy
    assert view.reliability[0] == 0.5 and view.queue.flags.writeable


def _road_view(rng, data=None, loss_model="sinr", n=60):
    """n vehicles on 1.2 km of a two-lane road at random speeds and queues (some full:
    no room; some at the processing limit: status 0) with random relay records, and an
    RSU at 1,500 m, beyond every vehicle's reach but the last few's."""
    from dynaroute_sumo.comm import channel as ch

    pos = np.vstack([np.column_stack([rng.uniform(0, 1200, n), rng.choice([0.0, 3.2], n)]),
                     [[1500.0, 15.0]]])
    vel = np.vstack([np.column_stack([rng.uniform(15, 35, n), np.zeros(n)]), [[0.0, 0.0]]])
    names = tuple(f"v{k}" for k in range(n)) + ("rsu0",)
    nodes = Nodes(names, pos, vel, np.zeros(n + 1, int), np.full(n + 1, ""),
                  np.zeros(n + 1, int), n)
    channel = table1_channel(loss_model=loss_model, rsu_range_m=400.0)
    data = data or DataConfig()
    queue = rng.choice([0, 1, 3, data.processing_limit, data.q_max * channel.channels], n + 1,
                       p=[0.5, 0.2, 0.1, 0.1, 0.1])
    queue[n:] = 0
    received = rng.integers(0, 20, n + 1)
    varpi = ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0)
    return RoutingView(build_link_graph(nodes, channel, 30.0), data, channel, queue,
                       rng.integers(0, 1 + received), received, rng.normal(0, 1, n + 1),
                       pos, 0.3, varpi, ch.varpi_linear(-96.0, 20.0, 5.9e9, 24.0, 10.0))


def _road_packets(rng, view, count=40):
    """Packets at random vehicles, some sourced there, some relayed over one or two
    vehicles (a visited neighbour among them now and then), of random ages."""
    names, nv = view.links.nodes.names, view.links.nodes.n_vehicles
    out = []
    for k in range(count):
        i = int(rng.integers(0, nv))
        hops = int(rng.integers(0, 3))
        near = view.links.dst[view.out_edges(i)]
        near = near[near < nv]
        path = [names[int(x)] for x in rng.choice(near, min(hops, len(near)), replace=False)]
        packet = Packet(k, "f", path[0] if path else names[i], "rsu0", 8000,
                        float(rng.uniform(-0.9, 0.3)), path=path + [names[i]],
                        speeds=rng.uniform(15, 35, len(path)).tolist())
        out.append((i, packet))
    return out


@pytest.mark.parametrize("loss_model", ["sinr", "paper"])
def test_dynaroute_values_are_eq19_over_the_neighbours_with_progress(loss_model):
    """On a busy road, every packet's candidates are the unvisited neighbours with room and
    progress (direction ratio > 0: the others would be worth -inf), and their values are
    eq. 19's product (factors in the paper's order) of each term computed over all of i's
    neighbours on a fresh view (its own graph, whose staying times are read whole where the
    router's are found edge by edge), bit for bit, with the decision logged or not; the terms
    kept per node and step (one node's queue changing between packets) and per path give
    the same."""
    from dataclasses import replace

    from dynaroute_sumo.routing import metrics as m

    rng = np.random.default_rng(11)
    view = _road_view(rng, loss_model=loss_model, n=150)
    assert view.links.n_edges > view.links.STAYING_WHOLE  # staying times edge by edge
    # the fresh views' graph: the same links, its own arrays (read whole)
    links = build_link_graph(view.links.nodes, view.channel, 30.0)
    router = ROUTERS["dynaroute"]()
    checked = 0
    packets = _road_packets(rng, view, 60)
    # the same paths again, older (values kept per path, each packet's lifetime its own)
    packets += [(i, replace(p, created_s=p.created_s - 0.3)) for i, p in packets]
    for k, (i, packet) in enumerate(packets):
        if k < 60:  # the node's own queue, live: growing or shrinking
            view.queue[i] = max(0, view.queue[i] + int(rng.integers(-1, 2)))
        hops, values, z = router.scores(view, i, packet, log=k % 2 == 0)
        if z is not None and list(hops) == [z]:  # straight to the RSU: no relays to check
            continue
        fresh = RoutingView(links, view.data, view.channel, view.queue, view.relayed,
                            view.received, view.accel, view.predicted, view.now,
                            view.varpi_v2v, view.varpi_v2i, heard_queue=view.heard_queue)
        pos, vel = fresh.links.nodes.position, fresh.links.nodes.velocity
        edges = fresh.out_edges(i)
        edges = edges[(fresh.links.dst[edges] < fresh.links.nodes.n_vehicles)
                      & fresh.has_room[fresh.links.dst[edges]]]
        j = fresh.links.dst[edges]
        wait = (fresh.queue[i] + 1) * fresh.nominal_slots(8000) * fresh.channel.slot_s
        p_i, p_j = pos[i] + vel[i] * wait, pos[j] + vel[j] * wait
        direction = m.direction_ratio(p_j, p_i, pos[z])
        success = fresh.success(8000, np.hypot(*(p_j - p_i).T), False, fresh.contention[j])
        weight = m.node_weight(fresh.status[j], fresh.n_path[j], fresh.reliability[j],
                               fresh.data.kappa1, fresh.data.kappa2, fresh.data.kappa3)
        along = np.array([packet.speeds + [float(fresh.speed[i]), float(s)]
                          for s in fresh.speed[j]])
        sigma = m.velocity_std(along)
        remaining = max(fresh.data.deadline_s - (fresh.now - packet.created_s),
                        fresh.data.min_link_s)
        value = (np.minimum(fresh.links.staying_time_s[edges], remaining) * weight * direction
                 * (1.0 / np.maximum(sigma, fresh.data.sigma_floor_mps)) * success)
        visited = [fresh.index[name] for name in packet.path]
        keep = (direction > 0) & ~np.isin(j, visited)
        if not keep.any():
            continue
        assert hops.tolist() == j[keep].tolist()
        assert values.tobytes() == value[keep].tobytes()
        checked += 1
    assert checked >= 40 and "staying_time_s" not in vars(view.links)


def test_dynaroute_factor_counts_on_a_busy_road_are_the_ablated_routers_choices():
    """On a busy road, DecisionLog.changed[f] counts exactly the decisions where a router
    without factor f (data.path_factors) picks another relay, and staying_below_clamp and
    status_zero the decisions with a candidate below the clamp or of status 0."""
    from dataclasses import replace

    from dynaroute_sumo.config import PATH_FACTORS

    rng = np.random.default_rng(12)
    view = _road_view(rng)
    router = ROUTERS["dynaroute"]()
    ablated = {f: (ROUTERS["dynaroute"](), replace(view, data=replace(
        view.data, path_factors=tuple(g for g in PATH_FACTORS if g != f))))
        for f in PATH_FACTORS}
    changed = dict.fromkeys(PATH_FACTORS, 0)
    decisions = below = status_zero = 0
    for i, packet in _road_packets(rng, view, 80):
        before = router.log.decisions
        chosen = router.next_hop(view, i, packet)
        if router.log.decisions == before:
            continue
        decisions += 1
        for f, (other, other_view) in ablated.items():
            changed[f] += other.next_hop(other_view, i, packet) != chosen
        hops, values, _ = ROUTERS["dynaroute"]().scores(view, i, packet)
        assert np.isfinite(values).all()  # candidates without progress are left out
        remaining = max(view.data.deadline_s - (view.now - packet.created_s),
                        view.data.min_link_s)
        below += any(view.links.staying_time_s[view.edge(i, int(h))] < remaining
                     for h in hops)
        status_zero += bool((view.status[hops] == 0).any())
    assert decisions >= 20 and router.log.decisions == decisions
    assert router.log.changed == changed and sum(changed.values()) > 0
    assert (router.log.staying_below_clamp, router.log.status_zero) == (below, status_zero)
    assert 0 < status_zero < decisions and 0 < below


def test_sinr_link_choice_follows_every_channel_field():
    """sinr_link_choice keeps its own copy of the channel model's constants: with every
    numeric ChannelConfig field changed in turn (a field the model starts to read, or
    reads differently, shows up here), it still gives channel.mcs_choice on
    metrics.link_sinr_db bit for bit, on links of both kinds (distances from 0 m, under
    the distance floor, to 2 km) and three packet sizes."""
    from dataclasses import fields, replace

    from dynaroute_sumo.comm import channel as ch
    from dynaroute_sumo.routing import metrics as m
    from dynaroute_sumo.routing.routers import sinr_link_choice

    rng = np.random.default_rng(9)
    d = np.concatenate([[0.0, 0.3, 1.0], rng.uniform(0.0, 2000.0, 800)])
    v2i = rng.random(len(d)) < 0.4
    base = table1_channel(loss_model="sinr")
    changed = []
    for f in fields(base):
        value = getattr(base, f.name)
        if isinstance(value, bool) or not isinstance(value, int | float):
            continue
        changed.append(f.name)
        c = replace(base, **{f.name: type(value)(value * 1.3 if value else 2)})
        noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
        for size in (2400, 8000, 30000):
            success, mcs = ch.mcs_choice(m.link_sinr_db(d, v2i, c), size, c.slot_s, noise,
                                         c.implementation_margin_db)
            got = sinr_link_choice(size, d, v2i, c)
            assert got[0].tobytes() == success.tobytes(), f.name
            assert got[1].tolist() == mcs.tolist(), f.name
    assert {"carrier_hz", "eta_los_db", "min_distance_m", "l0_v2i_m", "noise_figure_db",
            "implementation_margin_db", "slot_s"} <= set(changed)
