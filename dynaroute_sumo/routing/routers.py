"""Next-hop routers behind one interface: ``next_hop(view, i, packet) -> node | None``.

``view`` is the step's :class:`RoutingView` (the link graph plus queues, relay
records and predictions); ``i`` the graph index of the node holding the
packet. A router returns the graph index of the next hop, or None to keep
the packet and try again next slot. Every router sends straight to the
destination RSU when it is a neighbour (the baselines whenever it is in
range; DynaRoute when eq. 18 gives at least ``data.direct_min_prob`` or no
vehicle is a better relay), never revisits a node (loop freedom), and skips
vehicles whose queues are full.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from functools import cache, cached_property, lru_cache
from typing import Protocol

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.comm.linkgraph import LinkGraph
from dynaroute_sumo.config import PATH_FACTORS, ChannelConfig, DataConfig
from dynaroute_sumo.routing import metrics as m


@dataclass
class RoutingView:
    """What a router may read at one step (arrays in link-graph node order).

    A node knows its own queues exactly and live: ``queue`` is kept current by
    the packet network on every enqueue and dequeue. Of a neighbour it knows
    what the neighbour's last beacon carried (DESIGN.md, "What a router
    knows"): ``heard_queue``, ``heard_age_s`` old. Everything derived from
    neighbours (room, vehicle status, N^path, expected contention) is computed
    from the heard queues, so it changes only when a new beacon is heard.
    """

    links: LinkGraph
    data: DataConfig
    channel: ChannelConfig
    queue: np.ndarray  # packets each node holds, live (a node's own state) [-]
    relayed: np.ndarray  # packets each node forwarded successfully as a relay
    received: np.ndarray  # packets each node received to relay
    accel: np.ndarray  # [m/s^2]; SUMO's for vehicles, 0 for RSUs
    predicted: np.ndarray  # (n, 2) positions at the end of the DMPC horizon [m]
    now: float  # [s]
    varpi_v2v: float
    varpi_v2i: float
    heard_queue: np.ndarray | None = None  # queues as last beaconed; None = ``queue``
    heard_at: float | None = None  # when the heard queues were sent [s]
    first_slot: int = 0  # global index of the step's first slot (schedules use it)
    beacon_access: np.ndarray | None = None  # this step's beacon code per vehicle (schemes)
    # (bits, edges=None) -> eq. 18's P on every link (edge order), or on ``edges``, under
    # the SINR rule, or None: the packet network's StepRadio.link_success (the relays'
    # RSU choice reads it)
    link_success: Callable[..., np.ndarray | None] | None = None

    def __post_init__(self) -> None:
        links = self.links
        self.queue = np.asarray(self.queue, dtype=np.int64).copy()
        heard = self.queue if self.heard_queue is None else self.heard_queue
        self.heard_queue = np.asarray(heard, dtype=np.int64).copy()
        # What the derived fields below read is frozen here (read-only copies), so finding
        # them at their first use gives what finding them now would (a relay-only step
        # reads none of them).
        self.heard_queue.flags.writeable = False
        self.relayed, self.received = (np.array(x) for x in (self.relayed, self.received))
        self.relayed.flags.writeable = self.received.flags.writeable = False
        self.heard_at = self.now if self.heard_at is None else self.heard_at
        self.index = {name: k for k, name in enumerate(links.nodes.names)}
        self._neighbours: dict[int, frozenset[int]] = {}
        self.hop_terms: dict[tuple, _HopTerms] = {}  # DynaRoute's, per step (_hop_terms)
        self.relays: dict[int, _Relays] = {}  # DynaRoute's, per step (_relays)
        self.route_hops: dict[tuple, int | None] = {}  # control copies' (control_next_hop)
        self._nominal: dict[int, np.ndarray] = {}  # bits -> metrics.nominal_slots
        self._direct: dict[int, dict] = {}  # bits -> direct_success's values

    # The fields below are over every node or link of the graph, made from the heard
    # state alone (fixed for the view's life): computed when first read (a relay-only
    # step reads none of them; a step whose packets all go straight to an RSU reads
    # neither the graph's (src, dst) order nor n_path and contention).
    @cached_property
    def bounds(self) -> np.ndarray:
        """Node k's out-edges are ``bounds[k]:bounds[k + 1]``."""
        return np.searchsorted(self.links.src, np.arange(len(self.links.nodes.names) + 1))

    @cached_property
    def speed(self) -> np.ndarray:
        return np.hypot(*self.links.nodes.velocity.T)

    @cached_property
    def status(self) -> np.ndarray:
        """Eq. 20's vs_j: 1 while j's backlog is below what it can forward in one step
        (data.processing_limit); 0 for a relay that can still queue the packet (room:
        below its capacity q_max x C) but not forward it this step. RSUs always accept."""
        status = m.vehicle_status(self.heard_queue, self.data.processing_limit)
        status[self.links.nodes.n_vehicles:] = 1
        return status

    @cached_property
    def has_room(self) -> np.ndarray:
        return self.heard_queue < self.data.q_max * self.channel.channels

    @cached_property
    def n_path(self) -> np.ndarray:
        return m.neighbour_relays(self.links.src, self.links.dst, self.status)

    @cached_property
    def reliability(self) -> np.ndarray:
        return m.relay_reliability(self.relayed, self.received)

    @cached_property
    def contention(self) -> np.ndarray:
        """Expected contention at each node: its neighbours holding packets, spread over
        the channels (N of eq. 17 is the number of same-channel senders)."""
        links = self.links
        busy = (self.heard_queue[links.src] > 0).astype(float)
        return 1.0 + np.bincount(links.dst, weights=busy, minlength=len(links.nodes.names)) \
            / self.channel.channels

    @cached_property
    def _edge_into_rsu(self) -> dict[tuple[int, int], int]:
        """(vehicle, RSU) -> its edge, for every link into an RSU (``LinkGraph.into_rsu``)."""
        vehicle, rsu, edge, _ = self.links.into_rsu
        return dict(zip(zip(vehicle.tolist(), rsu.tolist(), strict=True), edge.tolist(),
                        strict=True))

    def edge(self, i: int, z: int) -> int | None:
        """The edge i -> z, None when z is not i's neighbour (a link into an RSU is found
        without the graph's (src, dst) order)."""
        nv = self.links.nodes.n_vehicles
        if z >= nv and i < nv:
            return self._edge_into_rsu.get((i, z))
        lo, hi = int(self.bounds[i]), int(self.bounds[i + 1])
        at = lo + int(np.searchsorted(self.links.dst[lo:hi], z))  # i's out-edges by dst
        return at if at < hi and self.links.dst[at] == z else None

    def nominal_slots(self, size_bits: int) -> np.ndarray:
        """``metrics.nominal_slots`` of a ``size_bits``-bit packet (kept per size)."""
        got = self._nominal.get(size_bits)
        if got is None:
            got = self._nominal[size_bits] = m.nominal_slots(size_bits, self.channel, self.data)
        return got

    def direct_success(self, i: int, z: int, size_bits: int) -> float | None:
        """Eq. 18 of DynaRoute's direct hop i -> RSU z (``_hop_terms``' p_direct at i's
        queue now) under the SINR rule, from one array: at the first ask of a step (per
        size) that of every vehicle holding packets to each RSU it links to, at its queue
        then and every shorter one (its queue shrinks as it sends), each value computed as
        ``_hop_terms`` computes it alone; None when not among them (i's queue grew since,
        z is not an RSU, or another loss model)."""
        if self.channel.loss_model != "sinr":
            return None
        got = self._direct.get(size_bits)
        if got is None:
            got = self._direct[size_bits] = self._direct_all(size_bits)
        return got.get((i, z, int(self.queue[i])))

    def _direct_all(self, size_bits: int) -> dict[tuple[int, int, int], float]:
        links = self.links
        vehicle, rsu, _, _ = links.into_rsu
        holding = self.queue[vehicle] > 0
        held = self.queue[vehicle[holding]]
        # one row per (link, queue length 1 ... held)
        i, z = np.repeat(vehicle[holding], held), np.repeat(rsu[holding], held)
        queue = np.arange(len(i)) - np.repeat(np.cumsum(held) - held, held) + 1
        pos, vel = links.nodes.position, links.nodes.velocity
        wait = (queue + 1) * self.nominal_slots(size_bits) * self.channel.slot_s
        px = pos[i, 0] + vel[i, 0] * wait - pos[z, 0]
        py = pos[i, 1] + vel[i, 1] * wait - pos[z, 1]
        p = _sinr_hop_success(size_bits, np.hypot(px, py), True, self.channel,
                              as_single=True)
        return dict(zip(zip(i.tolist(), z.tolist(), queue.tolist(), strict=True), p.tolist(),
                        strict=True))

    @cached_property
    def _staying_into_rsu(self) -> dict[int, float]:
        """edge -> staying time of every link into an RSU, on one array
        (``LinkGraph.staying_into_rsu``), at the first ask."""
        return dict(zip(self.links.into_rsu[2].tolist(),
                        self.links.staying_into_rsu().tolist(), strict=True))

    def staying_into_rsu(self, edge: int) -> float:
        """``links.staying_time_s[edge]`` of an edge into an RSU (DynaRoute's direct
        hops: those of every link into an RSU found at the first ask, and only those;
        another edge is computed alone)."""
        got = self._staying_into_rsu.get(edge)
        return got if got is not None else float(self.links.staying_of([edge])[0])

    def is_neighbour(self, i: int, j: int) -> bool:
        """Whether the link graph has the link i -> j (i's out-neighbours kept as a set)."""
        near = self._neighbours.get(i)
        if near is None:
            near = self._neighbours[i] = frozenset(
                self.links.dst[self.bounds[i]:self.bounds[i + 1]].tolist())
        return j in near

    @property
    def heard_age_s(self) -> float:
        """Age of the neighbour state the view holds [s]."""
        return self.now - float(self.heard_at)

    def out_edges(self, i: int) -> np.ndarray:
        return np.arange(self.bounds[i], self.bounds[i + 1])

    def is_rsu(self, k) -> np.ndarray:
        return np.asarray(k) >= self.links.nodes.n_vehicles

    def success(self, size_bits, distance, v2i, n_contending=1) -> np.ndarray:
        """Eq. 18 for one packet over a link with N contending senders (under the SINR
        rule: at the link's MCS, ``metrics.hop_success``)."""
        if self.channel.loss_model == "sinr" and isinstance(v2i, bool):
            return _sinr_hop_success(size_bits, distance, v2i, self.channel)
        return m.hop_success(size_bits, distance, v2i, n_contending, self.channel, self.data,
                             self.varpi_v2v, self.varpi_v2i)[0]


@dataclass(frozen=True)
class _SinrHop:
    """What eq. 18 under the SINR rule reads of the channel for one packet size, computed
    once (:func:`sinr_link_choice`); pairs are (V2V, V2I) links."""

    l0_m: tuple[float, float]  # L_0
    signal0_dbm: tuple[float, float]  # P_TX + G
    loss0_db: float  # 20 log10(4 pi f_c / c), eq. 10's constant term
    noise_dbm: float
    floor_db: float  # 10 log10 of the noise power in mW (eq. 11 without interference)
    threshold_db: np.ndarray  # per MCS, with the receiver's margin
    slots: np.ndarray  # K per MCS
    goodput: np.ndarray  # size / (K tau) per MCS


@lru_cache(maxsize=64)
def _sinr_hop(channel: ChannelConfig, size_bits: int) -> _SinrHop:
    c = channel
    noise = ch.noise_power_dbm(c.bandwidth_hz, c.noise_figure_db)
    k = ch._slots_per_mcs(float(size_bits), c.slot_s)
    return _SinrHop(
        l0_m=(c.l0_v2v_m, c.l0_v2i_m),
        signal0_dbm=tuple(float(c.tx_power_dbm + np.where(v2i, c.rsu_antenna_gain_dbi, 0.0))
                          for v2i in (False, True)),
        loss0_db=20.0 * np.log10(4.0 * np.pi * c.carrier_hz / ch.SPEED_OF_LIGHT_MPS),
        noise_dbm=noise, floor_db=ch.mw_to_dbm(ch.dbm_to_mw(noise) + np.asarray(0.0)),
        threshold_db=ch.MCS_SINR_THRESHOLD_DB + c.implementation_margin_db, slots=k,
        goodput=np.asarray(float(size_bits))[..., None] / (k * c.slot_s))


def sinr_link_choice(size_bits: int, distance, v2i, channel: ChannelConfig
                     ) -> tuple[np.ndarray, np.ndarray]:
    """``channel.mcs_choice(metrics.link_sinr_db(distance, v2i, channel), size_bits, ...)``
    (every MCS's per-slot success, the MCS the sender picks) with the same operations in
    the same order on the same shapes, and what depends on the channel alone computed
    once: routers and the packet network value a few links at a time, where numpy's
    per-call cost is most of the time. ``v2i``: a bool (links all of one kind) or an
    array."""
    h = _sinr_hop(channel, size_bits)
    c = channel
    if isinstance(v2i, bool):
        l0, signal0 = h.l0_m[v2i], h.signal0_dbm[v2i]
    else:
        l0 = np.where(v2i, h.l0_m[1], h.l0_m[0])
        signal0 = np.where(v2i, h.signal0_dbm[1], h.signal0_dbm[0])
    d = np.maximum(np.hypot(distance, l0), c.min_distance_m)
    loss = h.loss0_db + 20.0 * np.log10(d) + c.eta_los_db  # eq. 10
    sinr = signal0 - loss - h.floor_db  # eq. 11, interference-free
    s = np.asarray(sinr)[..., None]
    signal = s + h.noise_dbm + 0.0
    gap = np.maximum(h.threshold_db - s, ch.MCS_SENSITIVITY_DBM - signal)
    success = np.exp(-(10.0 ** (gap / 10.0)))  # per MCS (channel.fading_success)
    return success, np.argmax(h.goodput * success ** h.slots, axis=-1)  # channel.best_mcs


def _sinr_hop_success(size_bits: int, distance, v2i: bool, channel: ChannelConfig,
                      as_single: bool = False):
    """``metrics.hop_success(...)[0]`` under ``loss_model = "sinr"`` for links all of one
    kind (``v2i``): ``channel.chosen_success`` on :func:`sinr_link_choice`'s choice.
    ``as_single``: each element of an array of distances as a call with that distance
    alone gives it (numpy's ``**`` squares a 0-d array for K = 2, where the C library's
    pow, which arrays use, rounds otherwise now and then), which ``chosen_success`` on
    an array does not."""
    success, best = sinr_link_choice(size_bits, distance, v2i, channel)
    if not as_single or np.ndim(best) == 0:
        return ch.chosen_success(success, best, size_bits, channel.slot_s)[0]
    per_slot = ch.chosen_per_slot(success, best)
    k = ch.chosen_slots(best, size_bits, channel.slot_s)
    return np.where(k == 2, np.square(per_slot), per_slot ** k)


class Packet(Protocol):
    size_bits: int
    destination: str
    path: list[str]  # nodes visited so far, the source first
    speeds: list[float]  # their speeds when they held it [m/s]


class Router(Protocol):
    name: str

    def next_hop(self, view: RoutingView, i: int, packet: Packet) -> int | None: ...


def _vehicles_with_room(view: RoutingView, nodes: np.ndarray) -> np.ndarray:
    """Mask of the ``nodes`` that are vehicles with room in their queue (relays)."""
    return ~view.is_rsu(nodes) & view.has_room[nodes]


def _candidates(view: RoutingView, i: int, packet: Packet):
    """(edge indices to vehicles not yet visited with room, edge to the destination or None)."""
    edges = view.out_edges(i)
    dst = view.links.dst[edges]
    z = view.index.get(packet.destination)
    direct = edges[dst == z] if z is not None else edges[:0]
    vehicle = _vehicles_with_room(view, dst)
    keep = _not_visited(view, dst, packet.path)
    if keep is not None:
        vehicle &= keep
    return edges[vehicle], (int(direct[0]) if len(direct) else None), z


class GpsrRouter:
    """GPSR, greedy mode: the neighbour closest to the destination, if closer than i.

    At a local maximum (no neighbour closer) the packet waits at i and tries
    again next slot (perimeter mode is not modelled); it is dropped as
    ``no_route`` after ``data.route_wait_s`` or by its deadline.
    """

    name = "gpsr"

    def next_hop(self, view, i, packet):
        return _greedy(view, i, packet, view.links.nodes.position)


def _greedy(view: RoutingView, i: int, packet, positions: np.ndarray) -> int | None:
    """The destination if adjacent, else the neighbour whose ``positions`` entry is
    closest to the destination, if closer than i's own; None at a local maximum."""
    edges, direct, z = _candidates(view, i, packet)
    if direct is not None:
        return z
    if z is None or not len(edges):
        return None
    pz = view.links.nodes.position[z]
    to_z = np.hypot(*(positions[view.links.dst[edges]] - pz).T)
    best = int(np.argmin(to_z))
    return int(view.links.dst[edges[best]]) if to_z[best] < np.hypot(*(positions[i] - pz)) \
        else None


class DmpcRouter:
    """Greedy geographic forwarding on the positions the DMPC predicts for the end of
    its horizon (the paper's DMPC-based routing baseline): the neighbour predicted
    closest to the destination, if closer than i's own predicted position."""

    name = "dmpc_routing"

    def next_hop(self, view, i, packet):
        return _greedy(view, i, packet, view.predicted)


class ErpRouter:
    """ERP, the AI emergency routing protocol: a belief-desire-intention choice on
    current positions only (no prediction, no link lifetime).

    Beliefs per neighbour j: geographic progress towards the destination
    (fraction of the V2V range), queue congestion q_j / q_max, a hazard flag
    (j braking harder than 2 m/s^2: an emergency manoeuvre or a collision
    warning) and traffic density (j's neighbour count relative to the
    densest). Desire: deliver; forward only with progress. Intention: the
    neighbour maximising progress x (1 - congestion) x (1 - 0.8 hazard) x
    (0.5 + 0.5 density).
    """

    name = "erp"
    HAZARD_ACCEL_MPS2 = -2.0

    def __init__(self) -> None:
        self.decisions = 0  # relay choices made
        self.hazard_seen = 0  # of them, those where some candidate's hazard flag was up

    def stats(self) -> dict:
        return {"decisions": self.decisions, "hazard_seen": self.hazard_seen}

    def next_hop(self, view, i, packet):
        edges, direct, z = _candidates(view, i, packet)
        if direct is not None:
            return z
        if z is None or not len(edges):
            return None
        j, progress, score = self.scores(view, i, edges, z)
        self.decisions += 1
        self.hazard_seen += bool((view.accel[j] < self.HAZARD_ACCEL_MPS2).any())
        best = int(np.argmax(score))
        return int(j[best]) if progress[best] > 0 and score[best] > 0 else None

    def scores(self, view, i, edges, z) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(candidate relays, their progress, their intention scores) for i's ``edges``."""
        pos = view.links.nodes.position
        j = view.links.dst[edges]
        progress = (np.hypot(*(pos[i] - pos[z])) - np.hypot(*(pos[j] - pos[z]).T)) \
            / view.channel.v2v_range_m
        congestion = view.heard_queue[j] / (view.data.q_max * view.channel.channels)
        hazard = (view.accel[j] < self.HAZARD_ACCEL_MPS2).astype(float)
        density = view.n_path[j] / max(float(view.n_path.max()), 1.0)
        return j, progress, progress * (1 - congestion) * (1 - 0.8 * hazard) \
            * (0.5 + 0.5 * density)


@dataclass
class DecisionLog:
    """How DynaRoute's relay decisions went over a run (``summary.json`` "routing").

    ``decisions``: hop-by-hop choices among at least two vehicle candidates
    with progress; ``changed[f]``: those where removing factor f of eq. 19
    (setting it to 1) would have chosen another relay; ``staying_below_clamp``:
    those where some candidate's staying time (eq. 14) fell below the
    packet's remaining lifetime, so eq. 14 entered the product unclamped;
    ``status_zero``: those with a candidate of vehicle status 0 (eq. 20).
    """

    decisions: int = 0
    staying_below_clamp: int = 0
    status_zero: int = 0
    changed: dict[str, int] | None = None

    def __post_init__(self) -> None:
        self.changed = self.changed or {f: 0 for f in PATH_FACTORS}

    def as_dict(self) -> dict:
        return {"decisions": self.decisions, "staying_below_clamp": self.staying_below_clamp,
                "status_zero": self.status_zero, "changed": dict(self.changed)}


class DynaRouteRouter:
    """DynaRoute (paper 4.1): the neighbour with the highest path value (eq. 19).

    For each candidate j the link is evaluated where the vehicles will be when
    the hop transmits: positions advanced by their velocities over the time the
    packet waits in i's queue and the hop's slots; staying time (eq. 14 / 2-D
    link expiration), node weight (eq. 20), direction ratio (eq. 15), the speed
    spread along the path so far plus j (eq. 16) and eq. 18's success
    probability, with N the expected contention around j (its neighbours
    holding packets, per channel), multiply into Delta_path. The staying time
    counts up to the packet's remaining lifetime (a link outliving the
    deadline is worth no more). Only candidates with progress (direction
    ratio > 0) are taken.

    ``data.path_factors`` names the factors that enter the product (all five
    by default; the ablation drops one). ``data.queue_aware`` (off by
    default, not in the paper) multiplies by 1 / (1 + q_j): the relay's heard
    backlog in units of one hop's airtime, a latency term.
    """

    name = "dynaroute"

    def __init__(self) -> None:
        self.log = DecisionLog()

    def stats(self) -> dict:
        return self.log.as_dict()

    def next_hop(self, view, i, packet):
        route = getattr(packet, "route", None)
        if route:  # a path chosen by the scheduler or the joint optimiser
            hop = follow_route(view, i, route)
            if hop is not None:
                return hop
            packet.route = []  # the chosen path broke: back to hop-by-hop choice
        z = view.index.get(packet.destination)
        if z is not None and _hop_terms(view, i, z, packet.size_bits).j is None:
            return z  # straight to the destination: its value is not needed
        hops, values, z = self.scores(view, i, packet, log=True)
        if z is None or not len(hops):
            return None
        return int(hops[int(values.argmax())])  # every value is finite (see scores)

    def scores(self, view, i, packet, log: bool = False
               ) -> tuple[np.ndarray, np.ndarray, int | None]:
        """(candidate next hops, their path values, destination index).

        When DynaRoute would send straight to the destination (eq. 18 at least
        ``direct_min_prob``) it is the only candidate, valued by eq. 19 with the
        destination as the relay (direction ratio 1);
        candidates without progress (direction ratio <= 0: they would be worth -inf)
        are left out, so every value is finite (the staying time is clamped to the
        horizon, the direction ratio's and the velocity variance's divisors are floored,
        the rest are probabilities and weights). ``log``: count the decision in
        ``self.log`` (hop-by-hop choices only, not the beam search's probes).
        """
        z = view.index.get(packet.destination)
        if z is None:
            return np.zeros(0, int), np.zeros(0), None
        data = view.data
        terms = _hop_terms(view, i, z, packet.size_bits)
        remaining = max(data.deadline_s - (view.now - packet.created_s), data.min_link_s)
        direct = terms.direct
        if terms.j is None:  # eq. 18 at least direct_min_prob straight to z
            sigma = float(m.velocity_std(np.array(packet.speeds + [float(view.speed[i])]))) \
                if packet.speeds else 0.0
            factors = {"staying_time": min(view.staying_into_rsu(direct), remaining),
                       "node_weight": 1.0, "direction_ratio": 1.0,
                       "velocity_variance": 1.0 / max(sigma, data.sigma_floor_mps),
                       "success_probability": terms.p_direct}
            # Python floats: the same IEEE products as the relays' rows give
            value = 1.0
            for name, f in factors.items():
                if name in data.path_factors:
                    value = value * f
            return np.array([z]), np.array([value]), z
        path = _path_terms(view, i, terms, packet)
        j = path.j
        if not len(j):
            return (np.array([z]), np.array([0.0]), z) if direct is not None else \
                (np.zeros(0, int), np.zeros(0), z)
        # Eq. 19's factors, a row each in PATH_FACTORS' order. A link that outlives the
        # packet's deadline is worth no more than one that lasts exactly that long.
        factors = path.factors.copy()
        staying = np.minimum(path.staying, remaining, out=factors[_ROW["staying_time"]])
        rows = _kept_rows(data.path_factors)
        kept = factors if len(rows) == len(PATH_FACTORS) else factors[list(rows)]
        # The product of the kept rows from 1.0, left to right (numpy multiplies along an
        # axis one by one): with ``log``, also without each of them (DecisionLog's counts;
        # a factor left out multiplies by 1.0, which changes no bit).
        if log:
            products = np.multiply.reduce(np.where(_left_out(len(rows)), 1.0, kept), axis=1)
            value = products[0]
        else:
            value = np.multiply.reduce(kept, axis=0)
        if data.queue_aware:
            value = value / (1.0 + view.heard_queue[j])
        if log:
            self._log(view, j, path.status, value, products[1:], staying < remaining, data)
        return j, value, z

    def _log(self, view, j, status, value, without, below_clamp, data) -> None:
        """Count the decision and, per factor, whether removing it (``without``: the
        products without each kept factor) changes the relay."""
        if len(value) < 2:
            return
        log = self.log
        log.decisions += 1
        log.staying_below_clamp += bool(below_clamp.any())
        log.status_zero += not status.all()
        if data.queue_aware:
            without = without * (1.0 / (1.0 + view.heard_queue[j]))
        chosen = int(value.argmax())
        for row, k in zip(_kept_rows(data.path_factors), without.argmax(axis=1).tolist(),
                          strict=True):
            log.changed[PATH_FACTORS[row]] += k != chosen


_ROW = {f: k for k, f in enumerate(PATH_FACTORS)}  # eq. 19's factors' rows


@cache
def _kept_rows(path_factors: tuple[str, ...]) -> tuple[int, ...]:
    """The rows of the factors ``data.path_factors`` keeps, in PATH_FACTORS' order."""
    return tuple(k for k, f in enumerate(PATH_FACTORS) if f in path_factors)


@cache
def _left_out(n: int) -> np.ndarray:
    """(n + 1, n, 1) mask of the factors each product leaves out: none in row 0, factor r
    in row 1 + r; read-only."""
    mask = np.vstack([np.zeros((1, n), dtype=bool), np.eye(n, dtype=bool)])[:, :, None]
    mask.flags.writeable = False
    return mask


@dataclass
class _HopTerms:
    """What DynaRoute's value of a hop from node i towards destination z reads that is
    fixed within a step for one size and one own queue length (the hop's start): positions,
    velocities, the link graph and the heard state do not change within a step."""

    direct: int | None  # edge i -> z, if any
    p_direct: float | None  # eq. 18 straight to z (None: z not a neighbour)
    # the vehicles with room among i's neighbours with progress towards z (direction
    # ratio > 0; visited ones included); None when the packet goes straight to z (they
    # are not valued)
    j: np.ndarray | None
    staying: np.ndarray | None = None  # per j: eq. 14's staying time, unclamped
    status: np.ndarray | None = None  # eq. 20's vs_j
    speed: np.ndarray | None = None  # [m/s]
    # eq. 19's factors per j, a row each (_ROW): those fixed within the step filled (node
    # weight, eq. 20; direction ratio, eq. 15; success, eq. 18 at the link's MCS under the
    # SINR rule), the packet's (staying time clamped to its lifetime, velocity variance) to fill
    factors: np.ndarray | None = None
    paths: dict[tuple, _PathTerms] = field(default_factory=dict)  # per path (_path_terms)

    @cached_property
    def members(self) -> frozenset[int]:
        """j as a set (found when a packet's first :func:`_path_terms` reads it, not for
        every queue row)."""
        return frozenset(self.j.tolist())


@dataclass(frozen=True)
class _Relays:
    """The vehicles with room among node i's neighbours and what DynaRoute reads of them
    that depends neither on the destination, the packet nor i's queue (kept per step)."""

    j: np.ndarray
    staying: np.ndarray  # eq. 14's staying time of i -> j, unclamped
    node_weight: np.ndarray  # eq. 20
    status: np.ndarray
    speed: np.ndarray


def _relays(view: RoutingView, i: int) -> _Relays:
    """Node i's :class:`_Relays`, kept on the view: at the first ask of the step those of
    i and of every vehicle then holding packets with no link into an RSU (they need
    relays) on one array (``staying_of`` costs about the same for one edge or a hundred),
    later ones alone."""
    got = view.relays.get(i)
    if got is None:
        nodes = [i]
        if not view.relays:
            held = view.queue[:view.links.nodes.n_vehicles] > 0
            held[view.links.into_rsu[0]] = False
            nodes += [k for k in np.flatnonzero(held).tolist() if k != i]
        _find_relays(view, nodes)
        got = view.relays[i]
    return got


def _find_relays(view: RoutingView, nodes: list[int]) -> None:
    """The :class:`_Relays` of ``nodes`` onto ``view.relays``, each element computed as
    for its node alone."""
    links, data = view.links, view.data
    per = []
    for k in nodes:
        edges = view.out_edges(k)
        dst = links.dst[edges]
        per.append(edges[_vehicles_with_room(view, dst)])
    edges = np.concatenate(per)
    j = links.dst[edges]
    staying = links.staying_of(edges)
    weight = m.node_weight(view.status[j], view.n_path[j], view.reliability[j], data.kappa1,
                           data.kappa2, data.kappa3)
    status, speed = view.status[j], view.speed[j]
    end = np.cumsum([len(e) for e in per]).tolist()
    for k, a, b in zip(nodes, [0] + end[:-1], end, strict=True):
        view.relays[k] = _Relays(j[a:b], staying[a:b], weight[a:b], status[a:b], speed[a:b])


def _hop_terms(view: RoutingView, i: int, z: int, size_bits: int) -> _HopTerms:
    """The :class:`_HopTerms` of a ``size_bits``-bit packet at i for z, computed once per
    step and own queue length (kept on the view) and element by element as
    :meth:`DynaRouteRouter.scores` uses them, so a subset of them is what the subset's own
    computation gives."""
    key = (i, z, size_bits, int(view.queue[i]))
    cache = view.hop_terms
    got = cache.get(key)
    if got is not None:
        return got
    links, data = view.links, view.data
    pos, vel = links.nodes.position, links.nodes.velocity
    direct = view.edge(i, z)
    k = view.nominal_slots(size_bits)
    p_direct = None
    if direct is not None:
        p_direct = view.direct_success(i, z, size_bits)  # the same value, kept
        if p_direct is None:
            wait_i = (view.queue[i] + 1) * k * view.channel.slot_s  # own queue: live
            p_i = pos[i] + vel[i] * wait_i
            p_direct = float(view.success(size_bits, np.hypot(*(p_i - pos[z])), True))
    if p_direct is not None and p_direct >= data.direct_min_prob:
        got = cache[key] = _HopTerms(direct, p_direct, None)
        return got  # sent straight to z: the relays are not valued
    # The relays' terms at i's queue now and, when z is not a neighbour (no direct hop to
    # weigh), at the shorter ones not kept yet (i's queue shrinks as it sends), on one
    # array: row r at queue queues[r], each element computed as alone.
    queues = [int(view.queue[i])]
    if direct is None:
        queues += [q for q in range(queues[0] - 1, max(queues[0] - _QUEUE_ROWS, 0), -1)
                   if (i, z, size_bits, q) not in cache]
    wait = (np.array(queues, dtype=np.int64) + 1) * k * view.channel.slot_s
    p_i = pos[i] + vel[i] * wait[:, None]
    relays = _relays(view, i)
    p_j = pos[relays.j] + vel[relays.j] * wait[:, None, None]
    direction = m.direction_ratio(p_j, p_i[:, None], pos[z])
    ahead = direction > 0.0  # the others are worth -inf (no progress)
    some = ahead.any(axis=0)  # ahead at some queue length
    gap = p_j[:, some] - p_i[:, None]
    success = view.success(size_bits, np.hypot(gap[..., 0], gap[..., 1]), False,
                           view.contention[relays.j[some]])
    for row, q in enumerate(queues):
        a = ahead[row]
        j = relays.j[a]
        factors = np.empty((len(PATH_FACTORS), len(j)))
        factors[_ROW["node_weight"]] = relays.node_weight[a]
        factors[_ROW["direction_ratio"]] = direction[row, a]
        factors[_ROW["success_probability"]] = success[row, a[some]]
        cache[(i, z, size_bits, q)] = _HopTerms(
            direct, p_direct, j, relays.staying[a], relays.status[a], relays.speed[a],
            factors)
    return cache[key]


# queue lengths a node's relay terms are found for at once, its own and shorter ones
_QUEUE_ROWS = 8


@dataclass(frozen=True)
class _PathTerms:
    """A packet's candidates among :class:`_HopTerms`' (those it has not visited) and
    what their values read that is fixed for packets with the same speeds along their
    path so far: kept per hop terms (several packets of a step share a path)."""

    j: np.ndarray
    staying: np.ndarray  # eq. 14's, unclamped
    status: np.ndarray
    # _HopTerms.factors of j with the velocity variance (eq. 16) filled
    factors: np.ndarray


def _path_terms(view: RoutingView, i: int, terms: _HopTerms, packet) -> _PathTerms:
    visited = tuple(k for name in packet.path if (k := view.index.get(name)) in terms.members)
    key = (tuple(packet.speeds), visited)
    got = terms.paths.get(key)
    if got is not None:
        return got
    keep = _unseen(view, terms.j, visited) if visited else None  # loop freedom
    sel = slice(None) if keep is None else keep
    j = terms.j[sel]
    along = np.empty((len(j), len(packet.speeds) + 2))  # per candidate: the path's
    along[:, :-2] = packet.speeds  # speeds, i's and j's
    along[:, -2] = view.speed[i]
    along[:, -1] = terms.speed[sel]
    factors = terms.factors.copy() if keep is None else terms.factors[:, keep]
    np.divide(1.0, np.maximum(m.velocity_std(along), view.data.sigma_floor_mps),
              out=factors[_ROW["velocity_variance"]])
    got = terms.paths[key] = _PathTerms(j, terms.staying[sel], terms.status[sel], factors)
    return got


def _not_visited(view: RoutingView, j: np.ndarray, path: list[str]) -> np.ndarray | None:
    """Mask of the nodes ``j`` not on ``path`` (loop freedom); None when none of them is."""
    visited = [view.index[name] for name in path if name in view.index]
    return _unseen(view, j, visited) if visited else None


def _unseen(view: RoutingView, j: np.ndarray, visited) -> np.ndarray:
    """Mask of the nodes ``j`` not among the node indices ``visited``."""
    seen = np.zeros(len(view.links.nodes.names), dtype=bool)
    seen[list(visited)] = True
    return ~seen[j]


def follow_route(view: RoutingView, i: int, route: Sequence[str]) -> int | None:
    """The node after i on ``route`` if it is still i's neighbour, else None."""
    try:
        k = route.index(view.links.nodes.names[i])
    except ValueError:
        return None
    nxt = view.index.get(route[k + 1]) if k + 1 < len(route) else None
    if nxt is None or not view.is_neighbour(i, nxt):
        return None
    return nxt


@dataclass
class _Probe:
    """The packet as it would be at the end of a partial path (for the beam search)."""

    size_bits: int
    destination: str
    path: list[str]
    speeds: list[float]
    created_s: float


def candidate_paths(view: RoutingView, i: int, packet, k: int = 3, max_hops: int = 6
                    ) -> list[tuple[list[int], float]]:
    """Up to k paths from i to the packet's destination, best first: a beam search on
    DynaRoute's path values. A path's value is its first hop's Delta_path (eq. 19)
    times the eq. 18 success of the hops after it (1 for a direct hop)."""
    router = DynaRouteRouter()
    beam = [([i], 1.0, None)]  # (nodes, product of later successes, first-hop value)
    done: list[tuple[list[int], float]] = []
    size = packet.size_bits
    pos = view.links.nodes.position
    for _ in range(max_hops):
        grown = []
        for nodes, prod, first in beam:
            probe = _Probe(size, packet.destination,
                           [view.links.nodes.names[n] for n in nodes],
                           [float(view.speed[n]) for n in nodes[:-1]], packet.created_s)
            hops, values, z = router.scores(view, nodes[-1], probe)
            if z is None:
                continue
            for h in np.argsort(-values)[:k]:  # every value is finite (see scores)
                hop, value = int(hops[h]), float(values[h])
                step_p = 1.0 if first is None else float(view.success(
                    size, np.hypot(*(pos[hop] - pos[nodes[-1]])), hop >= view.links.nodes
                    .n_vehicles))
                hop_value = value if first is None else first
                path = (nodes + [hop], prod * (step_p if first is not None else 1.0),
                        hop_value)
                (done if hop == z else grown).append(path)
        beam = sorted(grown, key=lambda p: -p[1] * p[2])[:k]
        if not beam:
            break
    ranked = sorted(((nodes, prod * first) for nodes, prod, first in done),
                    key=lambda p: -p[1])
    return ranked[:k]


ROUTERS: dict[str, type] = {r.name: r for r in (DynaRouteRouter, ErpRouter, DmpcRouter,
                                                 GpsrRouter)}
