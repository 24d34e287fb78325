"""The link graph on hand-placed vehicles and RSUs."""

import numpy as np
import pytest

from dynaroute_sumo.comm.linkgraph import (
    Nodes,
    _dot,
    build_link_graph,
    link_expiration_time,
    staying_time,
)

from ..conftest import table1_channel


def _nodes(xy, v, rsu=()):
    nv = len(xy)
    pos = np.vstack([np.array(xy, dtype=float), np.array(rsu, dtype=float).reshape(-1, 2)])
    vel = np.vstack([np.array(v, dtype=float), np.zeros((len(rsu), 2))])
    names = tuple(f"v{i}" for i in range(nv)) + tuple(f"rsu{r}" for r in range(len(rsu)))
    return Nodes(names, pos, vel, np.zeros(len(pos), dtype=int), np.full(len(pos), "p"),
                 np.zeros(len(pos), dtype=int), nv)


def test_staying_time_eq14_by_hand():
    # (500 - 100) / |20 - 25| = 80 s; equal speeds: the horizon
    assert staying_time(100.0, 500.0, 20.0, 25.0, 30.0) == pytest.approx(30.0)
    assert staying_time(100.0, 500.0, 20.0, 25.0, 1000.0) == pytest.approx(80.0)
    assert staying_time(100.0, 500.0, 20.0, 20.0, 300.0) == pytest.approx(300.0)
    assert staying_time(600.0, 500.0, 20.0, 25.0, 300.0) == pytest.approx(0.0)


def test_link_expiration_time_by_hand():
    # j 100 m ahead, 5 m/s faster: leaves the 500 m range after 400 / 5 = 80 s (eq. 14)
    assert link_expiration_time([[100.0, 0.0]], [[5.0, 0.0]], 500.0, 1e3) == pytest.approx(80.0)
    # j 100 m ahead, 5 m/s slower: passes, then leaves behind: (500 + 100) / 5 = 120 s
    assert link_expiration_time([[100.0, 0.0]], [[-5.0, 0.0]], 500.0, 1e3) == pytest.approx(
        120.0)
    # RSU at (50, 15) seen from a vehicle at the origin driving +x at 20 m/s, range 1000 m:
    # (50 - 20 t)^2 + 15^2 = 1000^2  ->  t = (50 + sqrt(1e6 - 225)) / 20 = 52.494 s
    assert link_expiration_time([[50.0, 15.0]], [[-20.0, 0.0]], 1000.0, 1e3) == pytest.approx(
        52.4944, abs=1e-3)
    assert link_expiration_time([[10.0, 0.0]], [[0.0, 0.0]], 500.0, 30.0) == pytest.approx(30.0)


def test_hand_placed_graph_has_exactly_the_expected_edges():
    # v0 and v1 100 m apart; v2 at 700 m is beyond the 500 m V2V range of both;
    # the RSU at (50, 15) with a 1000 m range reaches all three (xi_0 = -10 dB).
    c = table1_channel(sinr_threshold_db=-10.0)
    links = build_link_graph(_nodes([(0, 0), (100, 0), (700, 0)],
                                    [(20, 0), (25, 0), (20, 0)], rsu=[(50, 15)]), c, 1000.0)
    edges = set(zip(links.src.tolist(), links.dst.tolist(), strict=True))
    assert edges == {(0, 1), (1, 0), (0, 3), (1, 3), (2, 3), (3, 0), (3, 1), (3, 2)}
    g = links.graph
    assert set(g.edges) == {("v0", "v1"), ("v1", "v0"), ("v0", "rsu0"), ("v1", "rsu0"),
                            ("v2", "rsu0"), ("rsu0", "v0"), ("rsu0", "v1"), ("rsu0", "v2")}
    e = g.edges["v0", "v1"]
    assert e["distance_m"] == pytest.approx(100.0)
    # eq. 10-11: 20 dBm - (47.86 + 40 + 24) dB - (-96 dBm) = 4.135 dB
    assert e["sinr_db"] == pytest.approx(4.135, abs=1e-3)
    assert e["staying_time_s"] == pytest.approx(80.0)  # eq. 14: 400 m / 5 m/s
    assert 0 < e["success_prob"] < 1
    assert g.edges["v0", "rsu0"]["staying_time_s"] == pytest.approx(52.4944, abs=1e-3)
    assert g.nodes["rsu0"]["kind"] == "rsu" and g.nodes["v2"]["kind"] == "vehicle"
    assert g.nodes["v1"]["velocity"] == (25.0, 0.0)
    assert g.number_of_nodes() == 4


def test_sinr_threshold_removes_weak_links():
    c = table1_channel(sinr_threshold_db=5.0)  # v0 -> v1 at 100 m has 4.1 dB
    links = build_link_graph(_nodes([(0, 0), (100, 0)], [(20, 0), (20, 0)]), c, 100.0)
    assert links.n_edges == 0


def test_v2i_links_are_more_reliable_than_v2v_at_the_same_distance():
    c = table1_channel(sinr_threshold_db=-10.0)
    links = build_link_graph(_nodes([(0, 0), (400, 0)], [(20, 0), (20, 0)], rsu=[(400, 0)]),
                             c, 100.0)
    g = links.graph
    assert g.edges["v0", "rsu0"]["success_prob"] > g.edges["v0", "v1"]["success_prob"]


def test_graph_of_many_vehicles_matches_all_pairs():
    rng = np.random.default_rng(0)
    xy = np.column_stack([rng.uniform(0, 3000, 120), rng.choice([-1.6, -4.8], 120)])
    links = build_link_graph(_nodes(xy, np.tile([20.0, 0.0], (120, 1))),
                             table1_channel(sinr_threshold_db=-10.0), 30.0)
    d = np.hypot(*(xy[:, None, :] - xy[None, :, :]).transpose(2, 0, 1))
    expected = {(i, j) for i in range(120) for j in range(120) if i != j and d[i, j] <= 500.0}
    assert set(zip(links.src.tolist(), links.dst.tolist(), strict=True)) == expected


def test_default_xi0_limits_v2v_links_to_the_sinr_range():
    from dynaroute_sumo.comm.linkgraph import sinr_limited_range

    c = table1_channel()  # xi_0 = 0 dB: 20 - 47.86 - 24 + 96 = 44.14 dB at 1 m -> 10^(44.14/20)
    assert sinr_limited_range(c, 0.0) == pytest.approx(10 ** (44.1352 / 20), rel=1e-3)
    links = build_link_graph(_nodes([(0, 0), (150, 0), (400, 0)], [(20, 0)] * 3), c, 30.0)
    assert set(zip(links.src.tolist(), links.dst.tolist(), strict=True)) == {(0, 1), (1, 0)}


@pytest.mark.parametrize("n", [1, 3, 8, 40])
def test_dense_and_tree_candidates_give_the_same_graph(n):
    # vehicles spread so that some pairs and some RSUs are out of reach, a few in
    # other directions (a lane change, an oncoming vehicle)
    rng = np.random.default_rng(n)
    xy = np.column_stack([rng.uniform(0.0, 3000.0, n), rng.choice([-4.8, -1.6], n)])
    v = np.column_stack([rng.uniform(-30.0, 30.0, n), rng.uniform(-1.0, 1.0, n)])
    nodes = _nodes(xy, v, rsu=[(500.0, 15.0), (2500.0, 15.0)])
    channel = table1_channel(rsu_range_m=400.0)
    dense = build_link_graph(nodes, channel, 30.0, dense=True)
    tree = build_link_graph(nodes, channel, 30.0, dense=False)
    assert dense.n_edges == tree.n_edges
    for name in ("src", "dst", "v2i", "distance_m", "sinr_db", "rate_bps", "success_prob",
                 "staying_time_s"):
        np.testing.assert_array_equal(getattr(dense, name), getattr(tree, name), err_msg=name)
    assert np.all(np.diff(dense.src * len(nodes.names) + dense.dst) > 0)  # sorted, unique


@pytest.mark.parametrize("dense", [True, False])
def test_platoon_links_are_the_graphs_links_among_the_first_vehicles(dense):
    rng = np.random.default_rng(7)
    xy = np.column_stack([rng.uniform(0.0, 2000.0, 30), rng.choice([-4.8, -1.6], 30)])
    nodes = _nodes(xy, np.tile([20.0, 0.0], (30, 1)), rsu=[(500.0, 15.0), (1500.0, 15.0)])
    links = build_link_graph(nodes, table1_channel(sinr_threshold_db=-10.0), 30.0, dense)
    subsets = {n: links.platoon_links(n) for n in (1, 7, 30)}
    assert "src" not in vars(links)  # computed for those links alone
    for n, (src, dst, distance) in subsets.items():
        among = ~links.v2i & (links.src < n) & (links.dst < n)
        assert among.any() or n == 1
        np.testing.assert_array_equal(src, links.src[among])
        np.testing.assert_array_equal(dst, links.dst[among])
        assert distance.tobytes() == links.distance_m[among].tobytes()
    with pytest.raises(ValueError, match="only 30 vehicles"):
        links.platoon_links(31)


def test_edge_arrays_are_computed_when_first_read():
    links = build_link_graph(_nodes([(0, 0), (100, 0)], [(20, 0), (25, 0)]),
                             table1_channel(sinr_threshold_db=-10.0), 1000.0)
    assert "staying_time_s" not in vars(links)
    assert links.staying_time_s.tolist() == pytest.approx([80.0, 80.0])
    assert "staying_time_s" in vars(links) and "sinr_db" not in vars(links)


def test_link_expiration_time_sums_as_einsum_does():
    # the components' dot products are summed as np.einsum sums them (from 0.0, x then y),
    # signed zeros included: the same bits as the (n, 2) form had
    rng = np.random.default_rng(2)
    p, v = rng.normal(size=(5000, 2)) * 300.0, rng.normal(size=(5000, 2)) * 10.0
    p[::7, 0], p[::11, 1], v[::13] = 0.0, -0.0, -0.0
    for a, b in ((p, v), (v, v), (p, p)):
        assert (_dot(a[:, 0], a[:, 1], b[:, 0], b[:, 1]).tobytes()
                == np.einsum("ij,ij->i", a, b).tobytes())


@pytest.mark.parametrize("dense", [True, False])
def test_staying_of_some_edges_is_the_full_arrays_entries_bit_for_bit(dense):
    """LinkGraph.staying_of computes a large graph's staying times for the edges asked
    alone (the full array stays unread) and gives the full array's bits, in both
    directions of a mirrored link, for V2V and V2I edges, headings apart and alike."""
    rng = np.random.default_rng(5)
    n = 260
    xy = np.column_stack([rng.uniform(0, 3000, n), rng.choice([-3.2, 0.0, 3.2], n)])
    v = np.column_stack([rng.uniform(15, 35, n), rng.normal(0, 1, n)])
    v[::9] *= -1.0  # some oncoming
    v[::17, 1] = 0.0
    nodes = _nodes(xy, v, rsu=[[500.0, 15.0], [1500.0, 15.0], [2500.0, 15.0]])
    make = lambda: build_link_graph(nodes, table1_channel(), 30.0, dense=dense)  # noqa: E731
    links = make()
    assert links.n_edges > links.STAYING_WHOLE
    edges = np.concatenate([rng.choice(links.n_edges, 500, replace=False),
                            np.flatnonzero(links.dst >= n)])
    some = links.staying_of(edges)
    assert "staying_time_s" not in vars(links)
    full = make().staying_time_s
    assert some.tobytes() == full[edges].tobytes()
    assert links.staying_of(edges[:1]).tobytes() == full[edges[:1]].tobytes()
    assert links.staying_time_s.tobytes() == full.tobytes()  # read: then indexed
    assert links.staying_of(edges).tobytes() == full[edges].tobytes()


@pytest.mark.parametrize("dense", [True, False])
def test_links_into_rsus_are_found_without_the_graphs_order(dense):
    """LinkGraph.into_rsu lists every edge vehicle -> RSU (by vehicle, then RSU) with its
    index in the (src, dst) order, found without that order; staying_into_rsu gives their
    staying times' bits."""
    rng = np.random.default_rng(8)
    n = 200
    xy = np.column_stack([rng.uniform(0, 2500, n), rng.choice([0.0, 3.2, 6.4], n)])
    v = np.column_stack([rng.uniform(15, 35, n), rng.normal(0, 0.5, n)])
    rsu = [[300.0, 15.0], [700.0, 15.0], [1500.0, 15.0], [2400.0, 15.0]]
    nodes = _nodes(xy, v, rsu=rsu)
    links = build_link_graph(nodes, table1_channel(rsu_range_m=600.0), 30.0, dense=dense)
    vehicle, to, edge, _ = links.into_rsu
    stays = links.staying_into_rsu()
    assert not {"src", "dst", "_order", "staying_time_s"} & set(vars(links))
    expected = np.flatnonzero((links.src < n) & (links.dst >= n))
    assert edge.tolist() == expected.tolist() and len(edge) > n
    assert vehicle.tolist() == links.src[expected].tolist()
    assert to.tolist() == links.dst[expected].tolist()
    assert stays.tobytes() == links.staying_time_s[expected].tobytes()


def test_prepare_imports_the_k_d_tree_only_for_graphs_that_use_it():
    """linkgraph.prepare (called by a run before its first step) imports scipy's k-d tree
    when graphs may exceed DENSE_MAX_NODES, and not for small ones (a fresh process)."""
    import subprocess
    import sys

    code = ("import sys; from dynaroute_sumo.comm.linkgraph import DENSE_MAX_NODES, prepare; "
            "prepare(DENSE_MAX_NODES); small = 'scipy.spatial' in sys.modules; "
            "prepare(DENSE_MAX_NODES + 1); print(small, 'scipy.spatial' in sys.modules)")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                         check=True).stdout.split()
    assert out == ["False", "True"]
