"""The per-step V2V / V2I link graph (paper section 3.1) and link staying time (eq. 14).

Nodes are the vehicles (platoon members first, then background traffic) and
the roadside units; a directed edge i -> j exists when j is within i's range
and the link's interference-free SINR reaches xi_0. Neighbours are found with
a k-d tree, so building the graph grows about linearly with the number of
vehicles (up to ``DENSE_MAX_NODES`` nodes, from one dense distance matrix, which
is cheaper there). The edge attributes live in numpy arrays (the form the
routing and packet network compute with); :meth:`LinkGraph.graph` gives the
same graph as a ``networkx.DiGraph``, built on first use.
"""

from __future__ import annotations

import functools
import gc
from dataclasses import dataclass
from functools import cached_property
from typing import TYPE_CHECKING

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.config import ChannelConfig

if TYPE_CHECKING:  # networkx and scipy are imported where used (process start-up)
    import networkx as nx

EDGE_ATTRIBUTES = ("distance_m", "sinr_db", "rate_bps", "success_prob", "staying_time_s")
SAME_HEADING_RAD = np.radians(1.0)


def staying_time(distance_m, range_m: float, speed_i, speed_j, horizon_s: float):
    """Link staying time sd, eq. 14: (R_v - d) / |v_i - v_j| [s], clamped to [0, horizon].

    For equal speeds (no relative motion) the link never expires: the horizon.
    """
    dv = np.abs(np.asarray(speed_i, dtype=float) - np.asarray(speed_j, dtype=float))
    slack = np.maximum(range_m - np.asarray(distance_m, dtype=float), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(dv > 1e-9, slack / dv, horizon_s)
    return np.minimum(t, horizon_s)


def link_expiration_time(rel_position, rel_velocity, range_m, horizon_s: float):
    """2-D link expiration time [s]: first t >= 0 with |p + v t| = R, clamped to the horizon.

    ``rel_position`` = p_j - p_i and ``rel_velocity`` = v_j - v_i, shape (n, 2)
    [m, m/s]; ``range_m`` a scalar or one range per link [m]. For vehicles
    moving apart on one line it equals eq. 14; it also covers approaching
    vehicles and different headings (lane changes, merges).
    """
    p = np.asarray(rel_position, dtype=float)
    v = np.asarray(rel_velocity, dtype=float)
    a = np.einsum("ij,ij->i", v, v)
    b = 2.0 * np.einsum("ij,ij->i", p, v)
    c = np.einsum("ij,ij->i", p, p) - np.asarray(range_m, dtype=float) ** 2
    disc = np.maximum(b * b - 4.0 * a * c, 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        t = np.where(a > 1e-12, (-b + np.sqrt(disc)) / (2.0 * a), horizon_s)
    return np.clip(np.where(c > 0, 0.0, t), 0.0, horizon_s)


@dataclass(frozen=True)
class Nodes:
    """Node attributes, one row per node: vehicles first, then RSUs."""

    names: tuple[str, ...]
    position: np.ndarray  # (n, 2) [m]
    velocity: np.ndarray  # (n, 2) [m/s]
    lane: np.ndarray  # -1 for RSUs
    platoon: np.ndarray  # '' for background vehicles and RSUs
    queue: np.ndarray  # packets waiting [-]
    n_vehicles: int


@dataclass(frozen=True)
class LinkGraph:
    nodes: Nodes
    src: np.ndarray  # edge i -> j: transmitter index, sorted
    dst: np.ndarray  # receiver index
    v2i: np.ndarray  # True for vehicle <-> RSU links
    distance_m: np.ndarray
    sinr_db: np.ndarray
    rate_bps: np.ndarray
    success_prob: np.ndarray  # eq. 17 for one beacon in one slot, N = 1
    staying_time_s: np.ndarray

    @property
    def n_edges(self) -> int:
        return len(self.src)

    @cached_property
    def graph(self) -> nx.DiGraph:
        # Tens of thousands of new dicts would trigger several cyclic garbage
        # collections (none of them can free anything here): pause the collector.
        enabled = gc.isenabled()
        gc.disable()
        try:
            return self._networkx()
        finally:
            if enabled:
                gc.enable()

    def _networkx(self) -> nx.DiGraph:
        """The same graph as a networkx DiGraph with node and edge attributes.

        Edges go straight into networkx's adjacency dicts, one source at a
        time, each edge sharing one attribute dict between ``_succ`` and
        ``_pred`` exactly as ``add_edge`` does: about 3x faster than
        ``add_edges_from`` for the ~27,000 edges of 400 vehicles.
        ``tests/comm/test_linkgraph.py`` checks it equals the ``add_edges_from`` graph.
        """
        import networkx as nx

        n = self.nodes
        g = nx.DiGraph()
        kinds = ["vehicle"] * n.n_vehicles + ["rsu"] * (len(n.names) - n.n_vehicles)
        g.add_nodes_from(
            (name, {"position": tuple(p), "velocity": tuple(v), "lane": lane,
                    "platoon": platoon, "queue": queue, "kind": kind})
            for name, p, v, lane, platoon, queue, kind in zip(
                n.names, n.position.tolist(), n.velocity.tolist(), n.lane.tolist(),
                n.platoon.tolist(), n.queue.tolist(), kinds, strict=True))
        a, b, c, d, e = (getattr(self, name).tolist() for name in EDGE_ATTRIBUTES)
        k1, k2, k3, k4, k5 = EDGE_ATTRIBUTES
        attrs = [{k1: v1, k2: v2, k3: v3, k4: v4, k5: v5}
                 for v1, v2, v3, v4, v5 in zip(a, b, c, d, e, strict=True)]
        names = n.names
        count = len(names)
        dst_names = [names[j] for j in self.dst.tolist()]
        bounds = np.searchsorted(self.src, np.arange(count + 1)).tolist()
        for u in range(count):
            lo, hi = bounds[u], bounds[u + 1]
            if hi > lo:
                g._succ[names[u]].update(zip(dst_names[lo:hi], attrs[lo:hi], strict=True))
        # Predecessors: every link exists in both directions (ranges and link
        # budgets are symmetric), so v's predecessors are its successors, each
        # holding the attribute dict of the reverse edge u -> v.
        reverse = np.searchsorted(self.src * count + self.dst, self.dst * count + self.src)
        attrs_reverse = [attrs[k] for k in reverse.tolist()]
        for v in range(count):
            lo, hi = bounds[v], bounds[v + 1]
            if hi > lo:
                g._pred[names[v]].update(zip(dst_names[lo:hi], attrs_reverse[lo:hi],
                                             strict=True))
        return g


def sinr_limited_range(channel: ChannelConfig, gain_db: float) -> float:
    """Largest distance at which the interference-free SINR still reaches xi_0 [m].

    SINR falls monotonically with distance (eq. 10), so "SINR >= xi_0" is
    "d <= this range": the k-d tree query radius is the smaller of it and
    the configured range, and no link needs filtering afterwards.
    """
    noise = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
    at_1m = ch.sinr_db(channel.tx_power_dbm + gain_db,
                       ch.path_loss_db(1.0, channel.carrier_hz, channel.eta_los_db), noise)
    return float(10.0 ** ((at_1m - channel.sinr_threshold_db) / 20.0))


# Up to this many nodes the links come from one dense distance matrix, computed per
# directed link: for a handful of vehicles that is cheaper than building and querying a
# k-d tree (0.16 against 0.22 ms at 8 vehicles and 2 RSUs); above it the k-d tree's pairs,
# computed once per pair and mirrored, win (about 45% less at 1,000 vehicles).
DENSE_MAX_NODES = 48


@dataclass(frozen=True)
class _LinkConstants:
    """What the link attributes need from the channel alone, computed once per channel."""

    v2v_reach: float
    v2i_reach: float
    noise_dbm: float
    varpi_v2v: float
    varpi_v2i: float


@functools.lru_cache(maxsize=16)
def _constants(channel: ChannelConfig) -> _LinkConstants:
    return _LinkConstants(
        v2v_reach=min(channel.v2v_range_m, sinr_limited_range(channel, 0.0)),
        v2i_reach=min(channel.rsu_range_m,
                      sinr_limited_range(channel, channel.rsu_antenna_gain_dbi)),
        noise_dbm=ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db),
        varpi_v2v=_varpi(channel, 0.0),
        varpi_v2i=_varpi(channel, channel.rsu_antenna_gain_dbi))


def _candidates_dense(pos: np.ndarray, nv: int, v2v_reach: float, v2i_reach: float
                      ) -> tuple[np.ndarray, np.ndarray]:
    """(src, dst) of every link in both directions, sorted by (src, dst), from all
    pairwise distances; the same pairs as :func:`_candidates_tree` (squared distance
    against the squared reach, as the k-d tree compares)."""
    dx = pos[:, 0][:, None] - pos[:, 0][None, :]
    dy = pos[:, 1][:, None] - pos[:, 1][None, :]
    d2 = dx * dx + dy * dy
    vehicle = np.arange(len(pos)) < nv
    v2v = vehicle[:, None] & vehicle[None, :]
    reach2 = np.where(v2v, v2v_reach * v2v_reach, v2i_reach * v2i_reach)
    linked = (d2 <= reach2) & (vehicle[:, None] | vehicle[None, :])
    np.fill_diagonal(linked, False)
    src, dst = np.nonzero(linked)
    return src.astype(np.int64), dst.astype(np.int64)


def _candidates_tree(pos: np.ndarray, nv: int, v2v_reach: float, v2i_reach: float
                     ) -> tuple[np.ndarray, np.ndarray]:
    """(i, j) with i < j of every link, one row per node pair, from a k-d tree of the
    vehicles."""
    from scipy.spatial import cKDTree

    count = len(pos)
    tree = cKDTree(pos[:nv])
    pairs = tree.query_pairs(v2v_reach, output_type="ndarray")
    v2i_veh, v2i_rsu = [], []
    if count > nv:
        for r, members in enumerate(tree.query_ball_point(pos[nv:], v2i_reach)):
            v2i_veh.extend(members)
            v2i_rsu.extend([nv + r] * len(members))
    return (np.concatenate([pairs[:, 0], np.array(v2i_veh, dtype=np.int64)]),
            np.concatenate([pairs[:, 1], np.array(v2i_rsu, dtype=np.int64)]))


def _attributes(i: np.ndarray, j: np.ndarray, nodes: Nodes, channel: ChannelConfig,
                const: _LinkConstants, horizon_s: float) -> tuple[np.ndarray, ...]:
    """(v2i, distance, SINR, rate, success probability, staying time of i -> j, staying
    time of j -> i) of the links between nodes i and j. All but the staying time are
    symmetric; the staying time differs only through eq. 14's same-heading test, which
    is made per direction as written."""
    nv, pos, vel = nodes.n_vehicles, nodes.position, nodes.velocity
    v2i = (i >= nv) | (j >= nv)
    rel_p, rel_v = pos[j] - pos[i], vel[j] - vel[i]
    distance = np.hypot(rel_p[:, 0], rel_p[:, 1])
    gain = np.where(v2i, channel.rsu_antenna_gain_dbi, 0.0)
    loss = ch.path_loss_db(distance, channel.carrier_hz, channel.eta_los_db,
                           channel.min_distance_m)
    sinr = ch.sinr_db(channel.tx_power_dbm + gain, loss, const.noise_dbm)
    varpi = np.where(v2i, const.varpi_v2i, const.varpi_v2v)
    l0 = np.where(v2i, channel.l0_v2i_m, channel.l0_v2v_m)
    prob = ch.success_probability(channel.beacon_bits, 1, channel.bandwidth_hz, channel.slot_s,
                                  varpi, distance, l0)
    # Same heading (eq. 14 applies): velocity vectors less than 1 degree apart.
    vi, vj = vel[i], vel[j]
    speed_i, speed_j = np.hypot(vi[:, 0], vi[:, 1]), np.hypot(vj[:, 0], vj[:, 1])
    dot = vi[:, 0] * vj[:, 0] + vi[:, 1] * vj[:, 1]
    cos_limit = np.cos(SAME_HEADING_RAD)
    # Eq. 14 is the expiry of vehicles drawing apart; one closing in on the other
    # (a faster vehicle behind) keeps the link until it has passed and drawn R_v
    # ahead, which the link expiration time gives.
    apart = ~v2i & (dot > 0) & (np.einsum("ij,ij->i", rel_p, rel_v) >= 0.0)
    # R_v of eq. 14 is the reach that bounds the link (the k-d tree radius), not the
    # nominal range: with the 500 m range a 161 m link "lasted" 20 s and the factor
    # never fell below a packet's remaining lifetime (DESIGN.md, staying time).
    link_range = np.where(v2i, const.v2i_reach, const.v2v_reach)
    eq14 = staying_time(distance, const.v2v_reach, speed_i, speed_j, horizon_s)
    expiry = link_expiration_time(rel_p, rel_v, link_range, horizon_s)
    staying_ij = np.where(apart & (dot >= cos_limit * speed_i * speed_j), eq14, expiry)
    staying_ji = np.where(apart & (dot >= cos_limit * speed_j * speed_i), eq14, expiry)
    return (v2i, distance, sinr, ch.shannon_rate_bps(channel.bandwidth_hz, sinr), prob,
            staying_ij, staying_ji)


def build_link_graph(nodes: Nodes, channel: ChannelConfig, horizon_s: float,
                     dense: bool | None = None) -> LinkGraph:
    """All V2V and V2I links of one step with their attributes, sorted by (src, dst).

    ``dense``: find the links from the full distance matrix (True: every directed link
    computed as it is) or a k-d tree (False: links found and computed once per node
    pair, then mirrored, which halves the work at scale); by default the matrix up to
    ``DENSE_MAX_NODES`` nodes. Both give the same graph."""
    count = len(nodes.names)
    const = _constants(channel)
    if dense is None:
        dense = count <= DENSE_MAX_NODES
    if dense:
        src, dst = _candidates_dense(nodes.position, nodes.n_vehicles, const.v2v_reach,
                                     const.v2i_reach)
        *attrs, _ = _attributes(src, dst, nodes, channel, const, horizon_s)
        return LinkGraph(nodes, src, dst, *attrs)
    i, j = _candidates_tree(nodes.position, nodes.n_vehicles, const.v2v_reach,
                            const.v2i_reach)
    *symmetric, staying_ij, staying_ji = _attributes(i, j, nodes, channel, const, horizon_s)
    # Both directions, sorted by (src, dst) (V2I: up, then down).
    src, dst = np.concatenate([i, j]), np.concatenate([j, i])
    order = np.argsort(src * count + dst)
    mirrored = [np.concatenate([a, a])[order] for a in symmetric]
    return LinkGraph(nodes, src[order], dst[order], *mirrored,
                     np.concatenate([staying_ij, staying_ji])[order])


def _varpi(channel: ChannelConfig, gain_db: float) -> float:
    return ch.varpi_linear(channel.varpi_dbm, channel.tx_power_dbm, channel.carrier_hz,
                           channel.eta_los_db, gain_db)
