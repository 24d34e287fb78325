"""The per-step V2V / V2I link graph (paper section 3.1) and link staying time (eq. 14).

Nodes are the vehicles (platoon members first, then background traffic) and
the roadside units; a directed edge i -> j exists when j is within i's range
and the link's interference-free SINR reaches xi_0. Neighbours are found with
a k-d tree, so building the graph grows about linearly with the number of
vehicles (up to ``DENSE_MAX_NODES`` nodes, from one dense distance matrix, which
is cheaper there). The edge attributes live in numpy arrays (the form the
routing and packet network compute with), each computed when first read;
:meth:`LinkGraph.graph` gives the same graph as a ``networkx.DiGraph``, built
on first use.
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
    return _expiration(p[:, 0], p[:, 1], v[:, 0], v[:, 1], range_m, horizon_s)


def _dot(ax, ay, bx, by):
    """Row-wise a . b of 2-D vectors given by their components, summed as
    ``np.einsum("ij,ij->i", a, b)`` sums (from 0.0, x then y: the same bits, signed
    zeros included)."""
    return 0.0 + ax * bx + ay * by


def _expiration(px, py, vx, vy, range_m, horizon_s: float):
    """:func:`link_expiration_time` from the components of p and v (1-D arrays)."""
    a = _dot(vx, vy, vx, vy)
    b = 2.0 * _dot(px, py, vx, vy)
    c = _dot(px, py, px, py) - np.asarray(range_m, dtype=float) ** 2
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
    """All V2V and V2I links of one step, sorted by (src, dst), with their attributes.

    Only the links are found when the graph is made (``pair_i``, ``pair_j``); every edge
    array is computed on its first read, from those links alone. A run without data flows
    reads only the platoon's links (:meth:`platoon_links`), so most of the graph is never
    computed; the packet network reads ``src``, ``dst``, ``distance_m`` and the routers
    ``staying_time_s``; nothing in a run reads ``sinr_db``, ``rate_bps`` or
    ``success_prob`` (the networkx view, tests and the bench do).
    """

    nodes: Nodes
    channel: ChannelConfig
    horizon_s: float
    # The links as found: with ``mirrored``, one row per node pair (each a link both ways,
    # computed once and mirrored); without, one row per directed link, already sorted.
    pair_i: np.ndarray
    pair_j: np.ndarray
    mirrored: bool

    @property
    def n_edges(self) -> int:
        return len(self.pair_i) * (2 if self.mirrored else 1)

    @cached_property
    def _order(self) -> np.ndarray | None:
        """Permutation of the links i -> j, then j -> i, into (src, dst) order (None when
        the links come sorted): each link's position packed below its unique key
        src * count + dst, one sort of those (cheaper than an argsort)."""
        if not self.mirrored:
            return None
        src, dst = (np.concatenate([self.pair_i, self.pair_j]),
                    np.concatenate([self.pair_j, self.pair_i]))
        count, edges = len(self.nodes.names), len(src)
        bits = max(1, (edges - 1).bit_length())
        if (count * count) << bits >= 2 ** 62:
            return np.argsort(src * count + dst)
        return np.sort(((src * count + dst) << bits) | np.arange(edges)) & ((1 << bits) - 1)

    def _edges(self, forward: np.ndarray, backward: np.ndarray | None = None) -> np.ndarray:
        """Edge values in (src, dst) order from per-link values (``backward``: those of
        the j -> i direction where they differ)."""
        if self._order is None:
            return forward
        return np.concatenate([forward, forward if backward is None else backward]
                              )[self._order]

    @cached_property
    def src(self) -> np.ndarray:  # edge i -> j: transmitter index, sorted
        return self._edges(self.pair_i, self.pair_j)

    @cached_property
    def dst(self) -> np.ndarray:  # receiver index
        return self._edges(self.pair_j, self.pair_i)

    @cached_property
    def _v2i(self) -> np.ndarray:
        nv = self.nodes.n_vehicles
        return (self.pair_i >= nv) | (self.pair_j >= nv)

    @cached_property
    def _offset(self) -> tuple[np.ndarray, np.ndarray]:
        return _offset(self.pair_i, self.pair_j, self.nodes.position)

    @cached_property
    def _distance(self) -> np.ndarray:
        return np.hypot(*self._offset)

    @cached_property
    def v2i(self) -> np.ndarray:  # True for vehicle <-> RSU links
        return self._edges(self._v2i)

    @cached_property
    def distance_m(self) -> np.ndarray:
        return self._edges(self._distance)

    @cached_property
    def _sinr(self) -> np.ndarray:
        return _sinr(self._v2i, self._distance, self.channel, _constants(self.channel))

    @cached_property
    def sinr_db(self) -> np.ndarray:
        return self._edges(self._sinr)

    @cached_property
    def rate_bps(self) -> np.ndarray:
        return self._edges(ch.shannon_rate_bps(self.channel.bandwidth_hz, self._sinr))

    @cached_property
    def success_prob(self) -> np.ndarray:  # eq. 17 for one beacon in one slot, N = 1
        return self._edges(_success(self._v2i, self._distance, self.channel,
                                    _constants(self.channel)))

    @cached_property
    def staying_time_s(self) -> np.ndarray:
        return self._edges(*_staying(self.pair_i, self.pair_j, self._offset, self._v2i,
                                     self._distance, self.nodes, _constants(self.channel),
                                     self.horizon_s))

    @cached_property
    def into_rsu(self) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
        """(vehicle, RSU, edge, pair) of every link vehicle -> RSU, by vehicle then RSU;
        ``edge`` its index in the (src, dst) order and ``pair`` its row of ``pair_i`` /
        ``pair_j`` (the link's forward direction), found without sorting the graph: a
        vehicle's RSUs are its last out-edges (RSUs come after every vehicle)."""
        nv = self.nodes.n_vehicles
        pair = np.flatnonzero(self.pair_j >= nv)  # (vehicle, RSU) rows: an RSU links
        vehicle, rsu = self.pair_i[pair], self.pair_j[pair]  # only to vehicles
        if not self.mirrored:  # directed rows in (src, dst) order: the row is the edge
            return vehicle, rsu, pair, pair
        by = np.lexsort((rsu, vehicle))
        pair, vehicle, rsu = pair[by], vehicle[by], rsu[by]
        count = len(self.nodes.names)
        end = np.cumsum(np.bincount(self.pair_i, minlength=count)
                        + np.bincount(self.pair_j, minlength=count))
        n_rsu = np.bincount(vehicle, minlength=count)
        first = np.searchsorted(vehicle, vehicle)  # the vehicle's first row here
        edge = end[vehicle] - n_rsu[vehicle] + (np.arange(len(pair)) - first)
        return vehicle, rsu, edge, pair

    def staying_into_rsu(self) -> np.ndarray:
        """``staying_time_s`` of the links :attr:`into_rsu` lists (in its order), computed
        for those links alone unless the full array is read already; the same bits."""
        vehicle, rsu, edge, pair = self.into_rsu
        if "staying_time_s" in vars(self) or self.n_edges <= self.STAYING_WHOLE:
            return self.staying_time_s[edge]
        offset = _offset(vehicle, rsu, self.nodes.position)
        return _staying(vehicle, rsu, offset, np.ones(len(pair), dtype=bool),
                        np.hypot(*offset), self.nodes, _constants(self.channel),
                        self.horizon_s)[0]

    # Graphs up to this many edges compute every staying time at the first ask of
    # :meth:`staying_of` (its per-call cost would exceed the whole array's).
    STAYING_WHOLE = 4096

    def staying_of(self, edges) -> np.ndarray:
        """``staying_time_s[edges]``, computed for those edges alone in a large graph whose
        full array is not read yet (a router valuing one hop reads one edge of ~10^5); each
        value is computed as the full array computes it, so the bits are the same."""
        edges = np.asarray(edges, dtype=np.int64)
        if "staying_time_s" in vars(self) or self.n_edges <= self.STAYING_WHOLE:
            return self.staying_time_s[edges]
        n_pairs = len(self.pair_i)
        if self._order is None:
            pair, forward = edges, np.ones(len(edges), dtype=bool)
        else:
            at = self._order[edges]
            forward = at < n_pairs
            pair = np.where(forward, at, at - n_pairs)
        i, j = self.pair_i[pair], self.pair_j[pair]
        offset = _offset(i, j, self.nodes.position)
        nv = self.nodes.n_vehicles
        ij, ji = _staying(i, j, offset, (i >= nv) | (j >= nv), np.hypot(*offset),
                          self.nodes, _constants(self.channel), self.horizon_s)
        return np.where(forward, ij, ji)

    def platoon_links(self, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(src, dst, distance [m]) of the links among the first ``n`` vehicles (the
        platoon's, V2V), in the graph's (src, dst) order, computed for those links only."""
        if n > self.nodes.n_vehicles:
            raise ValueError(f"{n} platoon vehicles, but only {self.nodes.n_vehicles} "
                             "vehicles in the graph")
        among = (self.pair_i < n) & (self.pair_j < n)
        i, j = self.pair_i[among], self.pair_j[among]
        d = np.hypot(*_offset(i, j, self.nodes.position))
        if not self.mirrored:
            return i, j, d
        src, dst = np.concatenate([i, j]), np.concatenate([j, i])
        order = np.argsort(src * n + dst)
        return src[order], dst[order], np.concatenate([d, d])[order]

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
    src, dst = np.nonzero(dx * dx + dy * dy <= _squared_reach(len(pos), nv, v2v_reach,
                                                              v2i_reach))
    return src.astype(np.int64), dst.astype(np.int64)


@functools.lru_cache(maxsize=64)
def _squared_reach(count: int, nv: int, v2v_reach: float, v2i_reach: float) -> np.ndarray:
    """(count, count) squared reach of each directed node pair, -1 where there is no link
    (a node to itself, RSU to RSU) [m^2]; read-only, one per layout size."""
    vehicle = np.arange(count) < nv
    v2v = vehicle[:, None] & vehicle[None, :]
    allowed = vehicle[:, None] | vehicle[None, :]
    np.fill_diagonal(allowed, False)
    reach2 = np.where(allowed, np.where(v2v, v2v_reach * v2v_reach, v2i_reach * v2i_reach),
                      -1.0)
    reach2.flags.writeable = False
    return reach2


def prepare(max_nodes: int) -> None:
    """Import what building graphs of up to ``max_nodes`` nodes needs (scipy's k-d tree,
    about 0.5 s, above ``DENSE_MAX_NODES``): a run calls it before its first step, so
    that step's comm block does not carry a one-off import (a short run at scale counted
    it as a third of its step time)."""
    if max_nodes > DENSE_MAX_NODES:
        from scipy.spatial import cKDTree  # noqa: F401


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


def _offset(i: np.ndarray, j: np.ndarray, position: np.ndarray
            ) -> tuple[np.ndarray, np.ndarray]:
    """p_j - p_i of each link i -> j, as (x, y) [m] (the negative of j -> i's, exactly)."""
    x, y = position[:, 0], position[:, 1]
    return x[j] - x[i], y[j] - y[i]


def _sinr(v2i: np.ndarray, distance: np.ndarray, channel: ChannelConfig,
          const: _LinkConstants) -> np.ndarray:
    """Interference-free SINR of each link, eq. 10-11 [dB]."""
    gain = np.where(v2i, channel.rsu_antenna_gain_dbi, 0.0)
    loss = ch.path_loss_db(distance, channel.carrier_hz, channel.eta_los_db,
                           channel.min_distance_m)
    return ch.sinr_db(channel.tx_power_dbm + gain, loss, const.noise_dbm)


def _success(v2i: np.ndarray, distance: np.ndarray, channel: ChannelConfig,
             const: _LinkConstants) -> np.ndarray:
    """Eq. 17's success of one beacon in one slot, N = 1, of each link [-]."""
    varpi = np.where(v2i, const.varpi_v2i, const.varpi_v2v)
    l0 = np.where(v2i, channel.l0_v2i_m, channel.l0_v2v_m)
    return ch.success_probability(channel.beacon_bits, 1, channel.bandwidth_hz, channel.slot_s,
                                  varpi, distance, l0)


def _staying(i: np.ndarray, j: np.ndarray, offset: tuple[np.ndarray, np.ndarray],
             v2i: np.ndarray, distance: np.ndarray, nodes: Nodes, const: _LinkConstants,
             horizon_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(staying time of i -> j, of j -> i) [s]: the same but for eq. 14's same-heading
    test, which is made per direction as written. ``offset``: p_j - p_i as (x, y)."""
    vx, vy = nodes.velocity[:, 0], nodes.velocity[:, 1]
    vix, viy, vjx, vjy = vx[i], vy[i], vx[j], vy[j]
    px, py = offset
    rvx, rvy = vjx - vix, vjy - viy
    speed = np.hypot(vx, vy)
    speed_i, speed_j = speed[i], speed[j]
    # Same heading (eq. 14 applies): velocity vectors less than 1 degree apart.
    dot = vix * vjx + viy * vjy
    cos_limit = np.cos(SAME_HEADING_RAD)
    # Eq. 14 is the expiry of vehicles drawing apart; one closing in on the other
    # (a faster vehicle behind) keeps the link until it has passed and drawn R_v
    # ahead, which the link expiration time gives.
    apart = ~v2i & (dot > 0) & (_dot(px, py, rvx, rvy) >= 0.0)
    # R_v of eq. 14 is the reach that bounds the link (the k-d tree radius), not the
    # nominal range: with the 500 m range a 161 m link "lasted" 20 s and the factor
    # never fell below a packet's remaining lifetime (DESIGN.md, staying time).
    link_range = np.where(v2i, const.v2i_reach, const.v2v_reach)
    eq14 = staying_time(distance, const.v2v_reach, speed_i, speed_j, horizon_s)
    expiry = _expiration(px, py, rvx, rvy, link_range, horizon_s)
    staying_ij = np.where(apart & (dot >= cos_limit * speed_i * speed_j), eq14, expiry)
    staying_ji = np.where(apart & (dot >= cos_limit * speed_j * speed_i), eq14, expiry)
    return staying_ij, staying_ji


def build_link_graph(nodes: Nodes, channel: ChannelConfig, horizon_s: float,
                     dense: bool | None = None) -> LinkGraph:
    """All V2V and V2I links of one step, sorted by (src, dst); their attributes are
    computed when read (:class:`LinkGraph`).

    ``dense``: find the links from the full distance matrix (True: every directed link
    computed as it is) or a k-d tree (False: links found and computed once per node
    pair, then mirrored, which halves the work at scale); by default the matrix up to
    ``DENSE_MAX_NODES`` nodes. Both give the same graph."""
    const = _constants(channel)
    if dense is None:
        dense = len(nodes.names) <= DENSE_MAX_NODES
    find = _candidates_dense if dense else _candidates_tree
    i, j = find(nodes.position, nodes.n_vehicles, const.v2v_reach, const.v2i_reach)
    return LinkGraph(nodes, channel, horizon_s, i, j, mirrored=not dense)


def _varpi(channel: ChannelConfig, gain_db: float) -> float:
    return ch.varpi_linear(channel.varpi_dbm, channel.tx_power_dbm, channel.carrier_hz,
                           channel.eta_los_db, gain_db)
