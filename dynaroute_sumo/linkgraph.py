"""The per-step V2V / V2I link graph (paper section 3.1) and link staying time (eq. 14).

Nodes are the vehicles (platoon members first, then background traffic) and
the roadside units; a directed edge i -> j exists when j is within i's range
and the link's interference-free SINR reaches xi_0. Neighbours are found with
a k-d tree, so building the graph grows about linearly with the number of
vehicles. The edge attributes live in numpy arrays (the form the routing and
packet network compute with); :meth:`LinkGraph.graph` gives the same graph as
a ``networkx.DiGraph``, built on first use.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property

import networkx as nx
import numpy as np
from scipy.spatial import cKDTree

from . import channel as ch
from .config import ChannelConfig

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
        """The same graph as a networkx DiGraph with node and edge attributes."""
        n = self.nodes
        g = nx.DiGraph()
        for i, name in enumerate(n.names):
            g.add_node(name, position=tuple(n.position[i]), velocity=tuple(n.velocity[i]),
                       lane=int(n.lane[i]), platoon=str(n.platoon[i]), queue=int(n.queue[i]),
                       kind="vehicle" if i < n.n_vehicles else "rsu")
        names = np.array(n.names, dtype=object)
        columns = [getattr(self, a).tolist() for a in EDGE_ATTRIBUTES]
        g.add_edges_from(
            (u, v, dict(zip(EDGE_ATTRIBUTES, row, strict=True)))
            for u, v, *row in zip(names[self.src], names[self.dst], *columns, strict=True))
        return g


def build_link_graph(nodes: Nodes, channel: ChannelConfig, horizon_s: float) -> LinkGraph:
    """All V2V and V2I links of one step with their attributes."""
    nv = nodes.n_vehicles
    pos, vel = nodes.position, nodes.velocity
    tree = cKDTree(pos[:nv])
    pairs = tree.query_pairs(channel.v2v_range_m, output_type="ndarray")
    v2v_src = np.concatenate([pairs[:, 0], pairs[:, 1]])
    v2v_dst = np.concatenate([pairs[:, 1], pairs[:, 0]])
    rsu_pos = pos[nv:]
    v2i_veh, v2i_rsu = [], []
    for r, members in enumerate(tree.query_ball_point(rsu_pos, channel.rsu_range_m)
                                if len(rsu_pos) else []):
        v2i_veh.extend(members)
        v2i_rsu.extend([nv + r] * len(members))
    v2i_veh, v2i_rsu = np.array(v2i_veh, dtype=np.int64), np.array(v2i_rsu, dtype=np.int64)
    src = np.concatenate([v2v_src, v2i_veh, v2i_rsu])  # uplink then downlink
    dst = np.concatenate([v2v_dst, v2i_rsu, v2i_veh])
    v2i = np.arange(len(src)) >= len(v2v_src)

    rel_p, rel_v = pos[dst] - pos[src], vel[dst] - vel[src]
    distance = np.hypot(rel_p[:, 0], rel_p[:, 1])
    gain = np.where(v2i, channel.rsu_antenna_gain_dbi, 0.0)
    loss = ch.path_loss_db(distance, channel.carrier_hz, channel.eta_los_db,
                           channel.min_distance_m)
    noise = ch.noise_power_dbm(channel.bandwidth_hz, channel.noise_figure_db)
    sinr = ch.sinr_db(channel.tx_power_dbm + gain, loss, noise)
    keep = sinr >= channel.sinr_threshold_db
    src, dst, v2i, distance, sinr = src[keep], dst[keep], v2i[keep], distance[keep], sinr[keep]
    rel_p, rel_v = rel_p[keep], rel_v[keep]
    order = np.lexsort((dst, src))
    src, dst, v2i, distance, sinr = (a[order] for a in (src, dst, v2i, distance, sinr))
    rel_p, rel_v = rel_p[order], rel_v[order]

    varpi = np.where(v2i, _varpi(channel, channel.rsu_antenna_gain_dbi), _varpi(channel, 0.0))
    l0 = np.where(v2i, channel.l0_v2i_m, channel.l0_v2v_m)
    prob = ch.success_probability(channel.beacon_bits, 1, channel.bandwidth_hz, channel.slot_s,
                                  varpi, distance, l0)
    speed = np.hypot(vel[:, 0], vel[:, 1])
    heading = np.arctan2(vel[:, 1], vel[:, 0])
    turn = np.abs(np.angle(np.exp(1j * (heading[dst] - heading[src]))))
    same_heading = ~v2i & (turn < SAME_HEADING_RAD)
    link_range = np.where(v2i, channel.rsu_range_m, channel.v2v_range_m)
    staying = np.where(
        same_heading,
        staying_time(distance, channel.v2v_range_m, speed[src], speed[dst], horizon_s),
        link_expiration_time(rel_p, rel_v, link_range, horizon_s))
    return LinkGraph(nodes, src, dst, v2i, distance, sinr,
                     ch.shannon_rate_bps(channel.bandwidth_hz, sinr), prob, staying)


def _varpi(channel: ChannelConfig, gain_db: float) -> float:
    return ch.varpi_linear(channel.varpi_dbm, channel.tx_power_dbm, channel.carrier_hz,
                           channel.eta_los_db, gain_db)
