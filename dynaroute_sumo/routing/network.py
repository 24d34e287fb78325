"""The slotted packet network inside each control step (paper section 4.3).

Each 0.1 s step is split into slots of ``channel.slot_s``. Sources create
data packets (Poisson or periodic) addressed to an RSU. Every vehicle keeps
one FIFO queue per channel (``data.q_max`` packets each). In each slot each
idle vehicle with a packet takes the oldest head-of-line packet of its
queues, asks its router for the next hop and transmits on that queue's
channel. Under ``channel.loss_model = "sinr"`` (the default) the sender picks
the link's 802.11p MCS from its interference-free SINR (``channel.best_mcs``),
the rate sets the K slots the packet occupies, and each slot succeeds by the
SINR rule: the receiver is not sending in it (half-duplex) and eq. 11's SINR
with every other transmission of the slot and channel (data and beacons) and
a Rayleigh fading draw clears the MCS threshold, the faded power its
sensitivity. Under ``"paper"`` (and ``"markov"``) a packet occupies K =
ceil(size / data.bits_per_slot) slots, the senders in the same slot and
channel within V2V range of the receiver set N of eq. 17, and delivery is
drawn from eq. 18. A failed hop is retried up to ``data.retry_limit``
times. Every packet ends in exactly one outcome: ``delivered``, ``dropped``
(reason ``queue_full``, ``retries``, ``deadline`` or ``no_route``: no next
hop for ``route_wait_s``, or its holder left the road) or ``in_flight`` at
the end of the run. A packet its source's full queues refuse at creation is
counted per source (``source_drops``) rather than kept as a record, so memory
stays flat under any overload.

Relayed control messages (``beacons.relay``, ``kind = "control"``) are packets
too: copies of a beacon queued at their origin (:meth:`PacketNetwork.send_control`),
following the route routing/control_relay.py gave them, through the same queues,
slots, contention and retries as data; an RSU sends them on (I2V); each hop's
success is the beacons' rule (``comm.beacons.RelayLoss``) on this network's
success probability. They are counted in ``routing_stats()["control"]``, not
kept as packet records.
"""

from __future__ import annotations

from bisect import bisect_left, insort
from collections import deque
from dataclasses import dataclass, field
from functools import cache, cached_property
from itertools import count, repeat

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.comm.linkgraph import LinkGraph
from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.routing import metrics as m
from dynaroute_sumo.routing.control_relay import control_next_hop
from dynaroute_sumo.routing.routers import ROUTERS, RoutingView, sinr_link_choice

PACKET_COLUMNS = ("id", "flow", "source", "destination", "size_bits", "created_s",
                  "finished_s", "outcome", "reason", "hops", "path", "e2e_delay_s")
DROP_REASONS = ("queue_full", "retries", "deadline", "no_route")


@dataclass(eq=False)  # a packet is itself, not its field values (queues use `in`)
class Packet:
    id: int
    flow: str
    source: str
    destination: str
    size_bits: int
    created_s: float
    path: list[str] = field(default_factory=list)
    speeds: list[float] = field(default_factory=list)
    route: list[str] = field(default_factory=list)  # a chosen path to follow, if any
    # eq. 24's schedule for it: (sender, receiver, channel, global slot) per hop to come
    plan: list[tuple[str, str, int, int]] = field(default_factory=list)
    hold_until: float = -np.inf  # the joint scheme holds it at its source until then [s]
    retries: int = 0
    waiting_since: float | None = None
    outcome: str = "in_flight"
    reason: str = ""
    finished_s: float = float("nan")
    # A relayed control message (beacons.relay) instead of data: the copy of ``origin``'s
    # beacon (platoon index), its plan ``payload`` made at ``plan_time`` [s].
    kind: str = "data"
    origin: int = -1
    plan_time: float = float("nan")
    payload: np.ndarray | None = None
    fanout: list[str] = field(default_factory=list)  # an RSU sends it on to each of these


@cache
def _mcs_slots(bits: int, mcs: int, slot_s: float) -> tuple[int, str]:
    """(K of a ``bits``-bit packet at MCS ``mcs``, its attempt counter's name)."""
    rate = ch.MCS_RATES_BPS[mcs]
    return int(ch.mcs_slots(bits, rate, slot_s)), f"sinr_attempts_{rate / 1e6:g}mbps"


def _per_node(index: dict[str, int], counts: dict[str, int]) -> np.ndarray:
    """``counts`` as an array in graph order (``index``: node -> position), 0 for a node
    without an entry; entries of nodes not in the graph are left out."""
    out = np.zeros(len(index), dtype=np.int64)
    for node, n in counts.items():
        k = index.get(node)
        if k is not None:
            out[k] = n
    return out


def _nearest_rsu(pos: np.ndarray, nv: int, vehicles: list[int]) -> dict[int, int]:
    """Vehicle -> index among the RSUs (nodes ``nv`` on) of its nearest one, the first of
    equals; each distance computed as for the vehicle alone."""
    v = np.asarray(vehicles, dtype=np.int64)
    d = np.hypot(pos[nv:, 0][None, :] - pos[v, 0][:, None],
                 pos[nv:, 1][None, :] - pos[v, 1][:, None])
    return dict(zip(v.tolist(), np.argmin(d, axis=1).tolist(), strict=True))


class StepRadio:
    """What the SINR rule needs of one step's geometry, computed once (nodes do not move
    within a step): the mean received power at a receiver from every node, in dBm and mW
    (``channel.received_power_dbm``; a link with an RSU at either end has its antenna gain
    and L_V2I,0), and the MCS of each (sender, receiver, size) (``channel.best_mcs`` on the
    link's interference-free SINR, ``metrics.link_sinr_db``). Plain lists: the slot loop
    reads single values."""

    WHOLE_GRAPH = 512  # links up to which the MCS of every link is found at once
    WHOLE_POWER = 64  # nodes up to which every receiver's power row is found at once

    def __init__(self, channel, pos: np.ndarray, nv: int, noise_dbm: float,
                 links: LinkGraph | None = None):
        self.channel, self.pos, self.nv, self.noise_dbm = channel, pos, nv, noise_dbm
        self.links = links  # the step's link graph (its links' MCS are found at once)
        self._power: dict[int, tuple[list[float], list[float]]] = {}
        self._mcs: dict[tuple[int, int, int], int] = {}
        # bits -> every link's (per-MCS success, MCS) (None: a graph without links), for
        # the sizes whose whole graph is done (_whole_graph)
        self._whole: dict[int, tuple | None] = {}
        self._into_rsu: set[int] = set()  # sizes whose links into RSUs are done (prefetch)
        self._success: dict[int, np.ndarray] = {}  # bits -> every link's P (link_success)

    def power(self, receiver: int) -> tuple[list[float], list[float]]:
        """(dBm, mW) at ``receiver`` from each node (graph order). With up to
        ``WHOLE_POWER`` nodes every receiver's row is found at the first call."""
        got = self._power.get(receiver)
        if got is None:
            n = len(self.pos)
            receivers = np.arange(n) if n <= self.WHOLE_POWER else np.array([receiver])
            c, pos = self.channel, self.pos
            v2i = (np.arange(n) >= self.nv)[None, :] | (receivers >= self.nv)[:, None]
            diff = pos[None, :, :] - pos[receivers][:, None, :]
            dbm = ch.received_power_dbm(
                c.tx_power_dbm, np.hypot(diff[..., 0], diff[..., 1]),
                np.where(v2i, c.l0_v2i_m, c.l0_v2v_m), c.carrier_hz, c.eta_los_db,
                c.min_distance_m, np.where(v2i, c.rsu_antenna_gain_dbi, 0.0))
            rows = zip(dbm.tolist(), ch.dbm_to_mw(dbm).tolist(), strict=True)
            self._power.update(zip(receivers.tolist(), rows, strict=True))
            got = self._power[receiver]
        return got

    def mcs(self, sender: int, receiver: int, bits: int) -> int:
        """The MCS ``sender`` picks for a ``bits``-bit packet to ``receiver``."""
        key = (sender, receiver, bits)
        got = self._mcs.get(key)
        if got is None:
            self.prefetch([key])
            got = self._mcs[key]
        return got

    def slots(self, sender: int, receiver: int, bits: int) -> tuple[int, str]:
        """(K, attempt counter's name) of a ``bits``-bit packet from ``sender`` to
        ``receiver`` at the MCS it picks (:meth:`mcs`)."""
        return _mcs_slots(bits, self.mcs(sender, receiver, bits), self.channel.slot_s)

    def prefetch(self, keys, queue: np.ndarray | None = None) -> None:
        """Find the MCS of every (sender, receiver, bits) of ``keys`` not known yet, on one
        array per size (the slot loop asks for a slot's attempts at once). In a small
        graph (up to ``WHOLE_GRAPH`` links) every link's is found at the first call; in a
        larger one every link into an RSU (``LinkGraph.into_rsu``) at the first attempt
        to an RSU (data goes to RSUs): from the vehicles holding packets then when
        ``queue`` (the packets each node holds, graph order) is given, else from every
        vehicle (one that gets packets later in the step asks for its own links)."""
        missing: dict[int, list[tuple[int, int]]] = {}
        for sender, receiver, bits in keys:
            if (sender, receiver, bits) not in self._mcs:
                missing.setdefault(bits, []).append((sender, receiver))
        links, nv = self.links, self.nv
        for bits, pairs in missing.items():
            if links is not None and links.n_edges <= self.WHOLE_GRAPH and \
                    bits not in self._whole:
                self._whole_graph(bits)
                pairs = [p for p in pairs if (*p, bits) not in self._mcs]  # not links
            elif links is not None and bits not in self._into_rsu and \
                    any(sender < nv <= receiver for sender, receiver in pairs):
                # a large graph: every link into an RSU at the first attempt to one
                self._into_rsu.add(bits)
                vehicle, rsu = links.into_rsu[:2]
                if queue is not None:
                    holds = queue[vehicle] > 0
                    vehicle, rsu = vehicle[holds], rsu[holds]
                self._links_mcs(vehicle, rsu, bits)
                pairs = [p for p in pairs if (*p, bits) not in self._mcs]
            if pairs:
                src, dst = (np.array(x, dtype=np.int64) for x in zip(*pairs, strict=True))
                self._links_mcs(src, dst, bits)

    def _links_mcs(self, src: np.ndarray, dst: np.ndarray, bits: int) -> None:
        """The MCS of the links ``src`` -> ``dst`` for ``bits``-bit packets, on one array:
        ``channel.best_mcs`` on the link budget (``metrics.link_sinr_db``) element by
        element, as for one link alone (``routers.sinr_link_choice``)."""
        if not len(src):
            return None
        c, pos, nv = self.channel, self.pos, self.nv
        diff = pos[dst] - pos[src]
        v2i = (dst >= nv) | (src >= nv)
        choice = sinr_link_choice(bits, np.hypot(diff[:, 0], diff[:, 1]), v2i, c)
        keys = zip(src.tolist(), dst.tolist(), repeat(bits, len(src)), strict=True)
        self._mcs.update(zip(keys, choice[1].tolist(), strict=True))
        return choice

    def link_success(self, bits: int, edges: np.ndarray | None = None) -> np.ndarray | None:
        """Eq. 18's P of a ``bits``-bit packet on every link of the step's graph (edge
        order), or on the links ``edges`` alone (the same values), under the SINR rule, as
        ``metrics.hop_success`` gives it (the links' SINR and MCS found for :meth:`mcs`
        once serve both); None under another loss model or in a graph of more than
        ``WHOLE_GRAPH`` links."""
        links = self.links
        if self.channel.loss_model != "sinr" or links is None or \
                links.n_edges > self.WHOLE_GRAPH:
            return None
        if bits in self._success:
            return self._success[bits] if edges is None else self._success[bits][edges]
        choice = self._whole[bits] if bits in self._whole else self._whole_graph(bits)
        if choice is None:  # a graph without links
            return np.zeros(0)
        if edges is not None:  # P of these links only: chosen_success's, elementwise
            return ch.chosen_success(choice[0][edges], choice[1][edges], bits,
                                     self.channel.slot_s)[0]
        self._success[bits] = ch.chosen_success(*choice, bits, self.channel.slot_s)[0]
        return self._success[bits]

    def _whole_graph(self, bits: int):
        """Every link's MCS (and the per-MCS success it was chosen on) for ``bits``."""
        choice = self._whole[bits] = self._links_mcs(self.links.src, self.links.dst, bits)
        return choice


class PacketNetwork:
    """Owns the queues, the packets and the relay records; ``step`` runs one control step."""

    def __init__(self, config: ScenarioConfig, sources: tuple[str, ...], seed: int,
                 control_loss=None):
        self.cfg = config.data
        self.channel = config.channel
        self.dt = config.simulation.step_s
        self.slots = max(1, int(round(self.dt / self.channel.slot_s)))
        self.router = ROUTERS[self.cfg.router]()
        self.rng = np.random.default_rng(np.random.SeedSequence([seed, 5]))
        self.sources = sources if self.cfg.enabled else ()
        self.next_periodic: dict[str, float] = {}
        self.queues: dict[str, list[deque[Packet]]] = {}
        self.busy_until: dict[str, int] = {}  # global slot index at which a node is free
        self.relayed: dict[str, int] = {}
        self.received: dict[str, int] = {}
        self.packets: list[Packet] = []
        # Packets refused by their source's full queues are only counted: at any load
        # above capacity they would otherwise be most of the records (memory grows
        # with the load); they never enter the network, so nothing else is known.
        self.source_drops: dict[str, int] = {}
        self.created = 0
        self.arrivals: list[tuple[int, str, Packet]] = []  # (global slot, node, packet)
        gain = self.channel.rsu_antenna_gain_dbi
        self.varpi_v2v = ch.varpi_linear(self.channel.varpi_dbm, self.channel.tx_power_dbm,
                                         self.channel.carrier_hz, self.channel.eta_los_db)
        self.varpi_v2i = ch.varpi_linear(self.channel.varpi_dbm, self.channel.tx_power_dbm,
                                         self.channel.carrier_hz, self.channel.eta_los_db, gain)
        self.noise_dbm = ch.noise_power_dbm(self.channel.bandwidth_hz,
                                            self.channel.noise_figure_db)
        self.step_index = 0
        self.view: RoutingView | None = None  # this step's view, kept live (own queues)
        self.index: dict[str, int] = {}
        self.extra_stats: dict[str, int] = {}
        self.planned: list[Packet] = []  # packets with a schedule still to execute
        self.reserved: dict[str, set[int]] = {}  # node -> global slots its schedule holds
        self.on_air_scheduled: set[int] = set()  # packets sent this slot by the schedule
        # Relayed control messages (issue 14): their loss rule (comm.beacons.RelayLoss),
        # the copies that reached a platoon vehicle (node name, packet), and counts.
        self.relay = config.beacons.relay
        self.control_loss = control_loss
        self.control_max_age_s = config.beacons.relay_max_age_s
        self.control_landed: list[tuple[str, Packet]] = []
        self.control_counts: dict[str, int] = {}
        self._radio: StepRadio | None = None  # this step's (StepRadio)
        # The slot loop visits only nodes that may hold packets (_holding: every node a
        # packet was queued at, dropped once found empty), in the order of ``queues``
        # (_rank: when its entry was made; _order: _holding in that order, kept sorted
        # as nodes come and go rather than sorted every slot); _wake: a node whose queue
        # heads are all made later in the step or held is not visited before the first
        # of them is made or released (its _head would find nothing to send or drop).
        self._holding: set[str] = set()
        self._order: list[str] = []
        self._rank: dict[str, int] = {}
        self._ranks = count()
        self._wake: dict[str, float] = {}
        self._beacons_at: tuple[np.ndarray, dict[int, list[int]], list[int]] | None = None

    @property
    def active(self) -> bool:
        return self.cfg.enabled or self.relay != "none"

    # -- bookkeeping ---------------------------------------------------------

    def _queues(self, node: str) -> list[deque[Packet]]:
        if node not in self.queues:
            self.queues[node] = [deque() for _ in range(self.channel.channels)]
            self._rank[node] = next(self._ranks)
        return self.queues[node]

    def _drop(self, packet: Packet, reason: str, t: float) -> None:
        packet.outcome, packet.reason, packet.finished_s = "dropped", reason, t
        if packet.kind == "control":
            self._control_count(f"dropped_{reason}")

    def _enqueue(self, node: str, packet: Packet, t: float) -> bool:
        queues = self._queues(node)
        q = min(queues, key=len)
        if len(q) >= self.cfg.q_max:
            self._drop(packet, "queue_full", t)
            return False
        packet.path.append(node)
        q.append(packet)
        if node not in self._holding:
            self._holding.add(node)
            insort(self._order, node, key=self._rank.__getitem__)
        self._wake.pop(node, None)
        self._count(node, 1)
        return True

    def _let_go(self, node: str) -> None:
        """The slot loop stops visiting ``node`` (until a packet is queued at it)."""
        if node in self._holding:
            self._holding.discard(node)
            del self._order[bisect_left(self._order, self._rank[node],
                                        key=self._rank.__getitem__)]

    def _count(self, node: str, change: int) -> None:
        """Keep the view's own-queue entry live: a node knows its queues exactly."""
        k = self.index.get(node)
        if self.view is not None and k is not None:
            self.view.queue[k] += change

    def held(self, node: str) -> int:
        return sum(len(q) for q in self.queues.get(node, ()))

    # -- one control step ----------------------------------------------------

    def step(self, t: float, links: LinkGraph, beacon_access: np.ndarray,
             accel: np.ndarray, predicted: np.ndarray, assign=None,
             control=None) -> list[tuple[int, int]]:
        """Run the step's slots; return the data transmissions as (access code, sender),
        access code = slot * C + channel, for the beacons' contention.

        ``beacon_access``: the beacons' access code per vehicle (graph order);
        ``accel``, ``predicted``: per node, for the routers; ``assign(view, heads)``,
        when given, may set ``route`` on the head-of-line packets of the sources
        (``heads``: (node index, packet) pairs) before the slots run; ``control(view)``,
        when given, returns the control copies to send this step (:meth:`send_control`).
        """
        names = links.nodes.names
        index = {name: k for k, name in enumerate(names)}
        nv = links.nodes.n_vehicles
        pos = links.nodes.position
        speed = np.hypot(*links.nodes.velocity.T)
        base = self.step_index * self.slots
        self.step_index += 1
        self.view, self.index = None, index
        self._radio = StepRadio(self.channel, pos, nv, self.noise_dbm, links)
        self._beacons_at = None
        self._generate(t, links, index)
        # Packets held by vehicles that left the road are lost.
        self._wake = {}
        for node in [n for n in self.queues if n not in index]:
            self._let_go(node)
            for q in self.queues.pop(node):
                for packet in q:
                    self._drop(packet, "no_route", t)
        # Every vehicle's beacon of this step carries its queue at the step's start:
        # that is what its neighbours know of it until the next one (heard_queue).
        held = _per_node(index, {n: self.held(n) for n in self.queues})
        view = RoutingView(links, self.cfg, self.channel, held,
                           _per_node(index, self.relayed), _per_node(index, self.received),
                           accel, predicted, t, self.varpi_v2v, self.varpi_v2i,
                           heard_queue=held, heard_at=t)
        self.view = view
        view.first_slot = base
        view.beacon_access = beacon_access
        view.link_success = self._radio.link_success
        if control is not None:
            self.send_control(t, links, control(view))
        if assign is not None:
            heads = [(index[s], q[0]) for s in self.sources if s in index
                     for q in self.queues.get(s, ()) if q and q[0].kind == "data"]
            assign(view, heads)
            self._take_plans(heads)
        data_access: list[tuple[int, int]] = []
        active: dict[int, list[int]] = {}  # access code -> senders busy on it this slot
        C = self.channel.channels
        wake, never = self._wake, -np.inf
        # the per-node tests of the slot loop on plain locals
        queues_of, busy_until, reserved = self.queues, self.busy_until, self.reserved
        rsu_sends = self.relay == "platoon+rsu"
        for slot in range(self.slots):
            now = t + slot * self.channel.slot_s
            g = base + slot
            if not self.arrivals and not self.planned and not any(
                    any(self.queues[n]) for n in self._holding):
                break  # nothing queued, nothing on the air: the rest of the step is idle
            view.now = now
            self._land(g, now)
            attempts = self._scheduled(g, index) if self.planned else []
            scheduled = {names[a[0]] for a in attempts}
            for node in list(self._order):
                if wake.get(node, never) > now:
                    continue  # (a node waiting for its packets holds some)
                queues = queues_of[node]
                if not any(queues):
                    self._let_go(node)
                    continue
                if busy_until.get(node, -1) > g or node in scheduled:
                    continue
                held_for = reserved.get(node)
                if held_for and any(g <= s < g + self._k for s in held_for):
                    continue  # its radio is booked by the schedule: no MAC attempt now
                i = index.get(node)
                if i is None or (i >= nv and not rsu_sends):
                    continue  # an RSU sends only relayed control messages (I2V)
                channel, packet = self._head(node, queues, now)
                if packet is None:
                    self._note_wake(node, queues, now)
                    continue
                hop = (control_next_hop(view, i, packet) if packet.kind == "control"
                       else self.router.next_hop(view, i, packet))
                if hop is None:
                    if packet.waiting_since is None:
                        packet.waiting_since = now
                    elif now - packet.waiting_since > self.cfg.route_wait_s:
                        queues[channel].remove(packet)
                        self._count(node, -1)
                        self._drop(packet, "no_route", now)
                    continue
                packet.waiting_since = None
                attempts.append((i, hop, channel, packet, queues[channel]))
            if not attempts:
                continue
            # Slots per attempt, by position: control copies all carry id -1, so an id
            # would give every copy of a slot the last one's count.
            slots_of = []
            if self.channel.loss_model == "sinr" and links.n_edges > self._radio.WHOLE_GRAPH:
                # (a small graph's links all get their MCS at the first ask)
                self._radio.prefetch([(i, hop, packet.size_bits)
                                      for i, hop, _, packet, _ in attempts], view.queue)
            for i, hop, channel, packet, _ in attempts:
                k = self._slots(i, hop, packet, pos, nv)
                slots_of.append(k)
                busy_until[names[i]] = g + k
                for s in range(k):
                    if slot + s < self.slots:
                        code = (slot + s) * C + channel
                        active.setdefault(code, []).append(i)
                        data_access.append((code, i))
            p_sinr = (self._sinr_batch([(i, hop, channel, packet.size_bits, k)
                                        for (i, hop, channel, packet, _), k
                                        in zip(attempts, slots_of, strict=True)],
                                       slot, pos, nv, beacon_access, active)
                      if self.channel.loss_model == "sinr" else [None] * len(attempts))
            for (i, hop, channel, packet, queue), k, p in zip(attempts, slots_of, p_sinr,
                                                               strict=True):
                self._transmit(i, hop, channel, packet, queue, slot, g, now, links, pos,
                               speed, beacon_access, active, names, k, p)
        self._cancel_plans(base + self.slots)
        return data_access

    # -- eq. 24's schedule, executed ---------------------------------------------

    @cached_property
    def _k(self) -> int:
        """Nominal K of a data packet (fixed by the configuration)."""
        return int(m.nominal_slots(self.cfg.packet_bits, self.channel, self.cfg))

    def _radio_for(self, pos: np.ndarray, nv: int) -> StepRadio:
        """The step's StepRadio (a new one for other positions: direct calls in tests)."""
        radio = self._radio
        if radio is None or radio.pos is not pos or radio.nv != nv:
            radio = self._radio = StepRadio(self.channel, pos, nv, self.noise_dbm)
        return radio

    def _beacon_senders(self, beacon_access: np.ndarray
                        ) -> tuple[dict[int, list[int]], list[int]]:
        """(the beacon senders per access code (ascending), ``beacon_access`` as a list),
        once per step."""
        if self._beacons_at is None or self._beacons_at[0] is not beacon_access:
            by_code: dict[int, list[int]] = {}
            codes = beacon_access.tolist()
            for b, code in enumerate(codes):
                by_code.setdefault(code, []).append(b)
            self._beacons_at = (beacon_access, by_code, codes)
        return self._beacons_at[1], self._beacons_at[2]

    def _slots(self, i: int, hop: int, packet: Packet, pos: np.ndarray, nv: int) -> int:
        """K: slots the attempt occupies; under the SINR rule its MCS's rate sets it."""
        if self.channel.loss_model != "sinr":
            return int(m.slots_needed(packet.size_bits, self.cfg.bits_per_slot))
        k, counter = self._radio_for(pos, nv).slots(i, hop, packet.size_bits)
        self._stat(counter)
        return k

    def _sinr_success(self, i, hop, channel, slot, k, pos, nv, beacon_access, active,
                      bits: int | None = None) -> float:
        """P of the attempt under the SINR rule: the product over its K slots (those inside
        the step; later ones are unknown yet) of the per-slot success with the other
        transmissions of the slot and channel as interference, 0 in a slot where the
        receiver itself sends (half-duplex). A link with an RSU at either end (V2I, and
        I2V for relayed control copies) has the RSU's antenna gain and L_V2I,0."""
        bits = self.cfg.packet_bits if bits is None else bits
        (p,) = self._sinr_batch([(i, hop, channel, bits, k)], slot, pos, nv, beacon_access,
                                active)
        if p is None:
            self._stat("sinr_half_duplex")
            return 0.0
        return p

    def _sinr_batch(self, attempts, slot, pos, nv, beacon_access, active
                    ) -> list[float | None]:
        """:meth:`_sinr_success` of every attempt (sender, receiver, channel, bits, K)
        starting in ``slot``, each slot by ``channel.slot_success``;
        None for an attempt whose receiver sends in one of its slots (P = 0: half-duplex).
        Interference is summed in the order the senders started, as one attempt alone."""
        C = self.channel.channels
        radio = self._radio_for(pos, nv)
        beacons, access = self._beacon_senders(beacon_access)
        threshold, sensitivity, noise_mw = self._sinr_constants
        out: list[float | None] = []
        sending: dict[int, set[int]] = {}  # slot -> the data senders in it, any channel
        for i, hop, channel, bits, k in attempts:
            hop_beacon_slot = access[hop] // C if hop < nv else -1
            p = 1.0
            for s in range(min(k, self.slots - slot)):
                code = (slot + s) * C + channel
                in_slot = sending.get(slot + s)
                if in_slot is None:
                    in_slot = sending[slot + s] = {n for c2 in range(C)
                                                   for n in active.get((slot + s) * C + c2, ())}
                if hop_beacon_slot == slot + s or hop in in_slot:
                    p = None
                    break
                if s == 0:
                    dbm, mw = radio.power(hop)
                    mcs = radio.mcs(i, hop, bits)
                # the interference in the order the senders started: data, then beacons
                others = [mw[n] for n in active.get(code, ()) if n != i]
                others += [mw[b] for b in beacons.get(code, ()) if b != i]
                p *= ch.slot_success(dbm[i], float(sum(others)), noise_mw,
                                     threshold[mcs], sensitivity[mcs])
            out.append(p)
        return out

    @cached_property
    def _sinr_constants(self) -> tuple[list[float], list[float], float]:
        """(per-MCS SINR threshold with the receiver's margin [dB], sensitivity [dBm],
        noise [mW]) as plain floats, for :func:`channel.slot_success`."""
        return ((ch.MCS_SINR_THRESHOLD_DB + self.channel.implementation_margin_db).tolist(),
                ch.MCS_SENSITIVITY_DBM.tolist(), float(ch.dbm_to_mw(self.noise_dbm)))

    def _take_plans(self, heads) -> None:
        """Register the plans the scheduler set on head-of-line packets."""
        for _, packet in heads:
            if packet.plan and packet not in self.planned:
                self.planned.append(packet)
                for sender, _, _, slot in packet.plan:
                    self.reserved.setdefault(sender, set()).add(slot)
                self._stat("ip_planned", len(packet.plan))

    def _stat(self, key: str, n: int = 1) -> None:
        self.extra_stats[key] = self.extra_stats.get(key, 0) + n

    def _unplan(self, packet: Packet) -> None:
        """Drop the rest of a packet's schedule (its route stays: hop by hop from here)."""
        for sender, _, _, slot in packet.plan:
            self.reserved.get(sender, set()).discard(slot)
        packet.plan = []
        if packet in self.planned:
            self.planned.remove(packet)

    def _scheduled(self, g: int, index: dict[str, int]) -> list:
        """The activations due in global slot g whose packet is at its sender, idle.

        One whose packet is elsewhere (an earlier hop failed, or it was dropped) or
        whose sender is still busy is missed: the rest of that plan is cancelled.
        """
        attempts = []
        for packet in list(self.planned):
            sender, receiver, channel, slot = packet.plan[0]
            if slot > g:
                continue
            queue = next((q for q in self.queues.get(sender, ()) if packet in q), None)
            if (slot < g or packet.outcome != "in_flight" or queue is None
                    or g * self.channel.slot_s < packet.created_s - 1e-9
                    or self.busy_until.get(sender, -1) > g or receiver not in index
                    or sender not in index):
                self._stat("ip_missed")
                self._stat("ip_cancelled", len(packet.plan) - 1)
                self._unplan(packet)
                continue
            self.reserved.get(sender, set()).discard(slot)
            packet.plan.pop(0)
            if not packet.plan:
                self.planned.remove(packet)
            self._stat("ip_executed")
            self.on_air_scheduled.add(packet.id)
            packet.waiting_since = None
            attempts.append((index[sender], index[receiver], channel, packet, queue))
        return attempts

    def _cancel_plans(self, end: int) -> None:
        """Plans cover a window inside the step; whatever is left at its end is cancelled."""
        for packet in [p for p in self.planned if p.plan[0][3] < end]:
            self._stat("ip_missed", len(packet.plan))
            self._unplan(packet)

    def _max_age(self, packet) -> float:
        """How long ``packet`` may wait after it was made before it is dropped [s]: the
        control deadline for control copies, the data deadline for data (``_head`` drops
        by it, ``_note_wake`` wakes for it)."""
        return self.control_max_age_s if packet.kind == "control" else self.cfg.deadline_s

    def _head(self, q_owner: str, queues, now):
        """Oldest head-of-line packet still within its deadline (expired ones dropped)."""
        best = None
        for c, q in enumerate(queues):
            head = q[0] if q else None
            while head is not None and now - head.created_s > self._max_age(head):
                self._drop(q.popleft(), "deadline", now)
                self._count(q_owner, -1)
                head = q[0] if q else None
            if head is None:
                continue
            # a packet the schedule plans (or the joint scheme holds) waits for its slot;
            # control copies queued behind it go on (up to their own deadline)
            if head.plan or head.hold_until > now:
                head = next((p for p in q if p.kind == "control" and not p.plan
                             and now - p.created_s <= self.control_max_age_s), None)
                if head is None:
                    continue
                self._stat("control_past_held")
            if head.created_s <= now and (best is None or head.created_s < best[1].created_s):
                best = (c, head)
        return best if best is not None else (None, None)

    def _note_wake(self, node: str, queues, now: float) -> None:
        """After ``_head`` found nothing at ``now``: every queue head is made later or held
        by the joint scheme (``hold_until``), so nothing happens at the node before the
        first head is made or released, or expires (``_head`` drops it), and the slot loop
        skips the node until then (_wake; a new packet clears it). Not when a head is
        planned (the schedule sends it) or a held queue has a control copy (``_head``
        sends those past a held head)."""
        wake = np.inf
        for q in queues:
            if not q:
                continue
            head = q[0]
            if head.plan:
                return
            if head.hold_until > now:
                if any(p.kind == "control" for p in q):
                    return
                wake = min(wake, head.hold_until)
            if head.created_s > now:
                wake = min(wake, head.created_s)
            # (a margin below the deadline: a visit early does what the loop does today)
            wake = min(wake, head.created_s + self._max_age(head) - 1e-6)
        if wake < np.inf:
            self._wake[node] = wake

    def _transmit(self, i, hop, channel, packet, queue, slot, g, now, links, pos, speed,
                  beacon_access, active, names, k, p_sinr) -> None:
        """One attempt of ``packet`` from i to ``hop`` on ``channel`` over ``k`` slots;
        ``queue`` holds it; ``p_sinr``: its SINR-rule success from :meth:`_sinr_batch`
        (None: half-duplex; unused under the other loss models)."""
        loss_model, nv = self.channel.loss_model, links.nodes.n_vehicles
        if loss_model == "perfect":
            p = 1.0
        elif loss_model == "sinr":
            if p_sinr is None:
                self._stat("sinr_half_duplex")
            p = 0.0 if p_sinr is None else p_sinr
        else:  # eq. 17's N: the other senders of the slot and channel within range of hop
            code = slot * self.channel.channels + channel
            others = [k for k in active.get(code, []) if k != i]
            beaconing = np.flatnonzero(beacon_access == code)
            near = [k for k in list(others) + [int(b) for b in beaconing if b != i]
                    if np.hypot(*(pos[k] - pos[hop])) <= self.channel.v2v_range_m]
            n = 1 + len(near)
            v2i = hop >= nv or i >= nv  # an RSU sends too (I2V: relayed control messages)
            distance = float(np.hypot(*(pos[hop] - pos[i])))
            p = m.multi_slot_success_probability(
                packet.size_bits, n, distance, self.varpi_v2i if v2i else self.varpi_v2v,
                self.channel.l0_v2i_m if v2i else self.channel.l0_v2v_m,
                self.channel.bandwidth_hz, self.channel.slot_s, self.cfg.bits_per_slot)
        sender = names[i]
        scheduled = packet.id in self.on_air_scheduled
        if scheduled:
            self.on_air_scheduled.discard(packet.id)
        got_through = (self.control_loss.passes(i, hop, p, nv) if packet.kind == "control"
                       else self.rng.random() < p)
        if got_through:
            if scheduled:
                self._stat("ip_succeeded")
            queue.remove(packet)
            if len(packet.path) > 1:  # i relayed it (the source does not count)
                self.relayed[sender] = self.relayed.get(sender, 0) + 1
            packet.retries = 0
            packet.speeds.append(float(speed[i]))
            self.arrivals.append((g + k, names[hop], packet))
            self._count(sender, -1)
        else:
            packet.retries += 1
            if scheduled:  # a scheduled hop failed: the packet goes on hop by hop
                self._stat("ip_failed")
                self._stat("ip_cancelled", len(packet.plan))
                self._unplan(packet)
            if packet.retries > self.cfg.retry_limit:
                queue.remove(packet)
                self._drop(packet, "retries", now)
                self._count(sender, -1)

    def _land(self, g: int, now: float) -> None:
        """Packets whose last slot has ended arrive at their receiver."""
        if not self.arrivals:
            return
        due = [a for a in self.arrivals if a[0] <= g]
        if not due:
            return
        self.arrivals = [a for a in self.arrivals if a[0] > g]
        for _, node, packet in due:
            if packet.kind == "control":
                self._land_control(node, packet, now)
            elif node == packet.destination:
                packet.path.append(node)
                packet.outcome, packet.finished_s = "delivered", now
            else:
                self.received[node] = self.received.get(node, 0) + 1
                self._enqueue(node, packet, now)

    # -- relayed control messages (issue 14) ------------------------------------

    def send_control(self, t: float, links: LinkGraph, copies: list[tuple]) -> None:
        """Queue control copies at their origins: ``copies`` are (route as graph node
        indices, origin first; origin's platoon index; plan; plan time) tuples. They take
        the queues, slots and retries of data packets; a full queue refuses them."""
        names, nv = links.nodes.names, links.nodes.n_vehicles
        bits = self.channel.beacon_bits
        # Copies of one origin through one RSU share the uplink; the RSU sends one
        # downlink per follower.
        uplinks: dict[tuple[int, int], Packet] = {}
        for route, origin, plan, plan_time in copies:
            if len(route) == 3 and route[1] >= nv:  # origin -> RSU -> follower
                up = uplinks.get((route[0], route[1]))
                if up is not None:
                    up.fanout.append(names[route[2]])
                    continue
                packet = uplinks[(route[0], route[1])] = Packet(
                    -1, "control", names[route[0]], names[route[1]], bits, t,
                    route=[names[route[0]], names[route[1]]], kind="control", origin=origin,
                    plan_time=plan_time, payload=plan, fanout=[names[route[2]]])
            else:
                packet = Packet(-1, "control", names[route[0]], names[route[-1]], bits, t,
                                route=[names[k] for k in route], kind="control",
                                origin=origin, plan_time=plan_time, payload=plan)
            self._enqueue(names[route[0]], packet, t)
        if copies:
            self._control_count("sent", len(copies))

    def _land_control(self, node: str, packet: Packet, now: float) -> None:
        """A copy reached ``node``: a vehicle keeps it; it goes on unless this is its end."""
        if node != packet.destination and node in packet.route:
            self.received[node] = self.received.get(node, 0) + 1
            self._enqueue(node, packet, now)
        else:
            packet.path.append(node)
            packet.outcome, packet.finished_s = "delivered", now
            for follower in packet.fanout:  # an RSU: one downlink (I2V) per follower
                down = Packet(-1, "control", node, follower, packet.size_bits,
                              packet.created_s, path=list(packet.path),
                              route=[node, follower], kind="control", origin=packet.origin,
                              plan_time=packet.plan_time, payload=packet.payload)
                self._enqueue(node, down, now)
                down.path.pop()  # the RSU is on the path once
        self.control_landed.append((node, packet))
        self._control_count("hops_delivered")

    def _control_count(self, key: str, n: int = 1) -> None:
        self.control_counts[key] = self.control_counts.get(key, 0) + n

    def take_control_landed(self) -> list[tuple[str, Packet]]:
        """The copies that reached a node since the last call, in landing order."""
        landed, self.control_landed = self.control_landed, []
        return landed

    def _generate(self, t: float, links: LinkGraph, index: dict[str, int]) -> None:
        cfg, nv = self.cfg, links.nodes.n_vehicles
        if not cfg.enabled:
            return
        rsu_names = links.nodes.names[nv:]
        if not rsu_names:
            return
        pos = links.nodes.position
        sources = links.nodes.names[:nv] if self.cfg.sources == "all" else self.sources
        nearest = None
        for source in sources:
            if source not in index:
                continue
            if cfg.arrival == "poisson":
                count = int(self.rng.poisson(cfg.load_pps * self.dt))
                if not count:  # (drawing no uniforms leaves the generator as it is)
                    continue
                times = t + self.rng.uniform(0, self.dt, count)
                times = (np.sort(times) if count > 1 else times).tolist()
            else:
                if source not in self.next_periodic:  # a random phase per source
                    self.next_periodic[source] = t + float(self.rng.uniform(0, cfg.interval_s))
                times = []
                while self.next_periodic[source] < t + self.dt:
                    times.append(max(self.next_periodic[source], t))
                    self.next_periodic[source] += cfg.interval_s
            if not len(times):
                continue
            i = index[source]
            if cfg.destination_rsu >= 0:
                dest = rsu_names[cfg.destination_rsu]
            else:
                if nearest is None:  # every source's nearest RSU on one array
                    nearest = _nearest_rsu(pos, nv, [index[s] for s in sources if s in index])
                dest = rsu_names[nearest[i]]
            for created in times:
                self.created += 1
                if min(len(q) for q in self._queues(source)) >= cfg.q_max:
                    self.source_drops[source] = self.source_drops.get(source, 0) + 1
                    continue
                packet = Packet(self.created - 1, f"{source}->{dest}", source, dest,
                                cfg.packet_bits, float(created))
                self.packets.append(packet)
                self._enqueue(source, packet, float(created))

    def routing_stats(self) -> dict:
        """The router's decision counts (``summary.json`` "routing")."""
        stats = getattr(self.router, "stats", None)
        control = {"control": dict(sorted(self.control_counts.items()))} \
            if self.relay != "none" else {}
        return {"router": self.router.name, **(stats() if stats else {}), **self.extra_stats,
                **control}

    def finish(self) -> list[Packet]:
        """All packets that entered the network (``source_drops`` counts the others);
        those not delivered or dropped stay ``in_flight``."""
        return self.packets
