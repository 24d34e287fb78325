"""Routing-control schemes (``--scheme``): how paths, slots and platoon offsets are chosen.

All four schemes decide at the same times (every ``joint.period_steps``), over the
same candidates (each head-of-line packet's best ``joint.candidates`` next hops by
eq. 19's path value, DynaRoute's router), with the same model and selection rule
(``optimizer.py``); they differ only in jointness:

- ``joint`` (eq. 25): next hops, holds, first-hop slots and channels (eq. 24's
  activations) and the platoons' offsets in one population;
- ``sequential``: routing and slots first (offsets held at the plain ones), then
  the offsets for that routing;
- ``route-only``: routing and slots, zero offsets;
- ``control-only``: offsets, routing fixed to DynaRoute's greedy choice (each packet
  on its best candidate, sent now in the earliest free frame);
- ``none``: whatever ``[data]`` and the controller say (the default).

Execution: a packet sent now gets its route (sender, next hop; the relays go on
hop by hop with DynaRoute) and its plan (the first hop's channel and slot), which
the packet network executes; a held packet waits at its source until the step its
hold ends (``Packet.hold_until``) and is decided again each step. The DMPC tracks
the executed offsets, which move at most ``joint.offset_step_*`` per step.
"""

from __future__ import annotations

import numpy as np

from dynaroute_sumo.comm import channel as ch
from dynaroute_sumo.comm.linkgraph import sinr_limited_range
from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.joint.optimizer import (
    Decision,
    FollowerCost,
    JointInstance,
    JointOptimizer,
    PacketChoices,
    stale_cost,
)
from dynaroute_sumo.joint.scheduler import Instance, Schedule, solve
from dynaroute_sumo.routing.control_relay import control_routes
from dynaroute_sumo.routing.metrics import nominal_slots, slots_needed
from dynaroute_sumo.routing.routers import DynaRouteRouter, RoutingView
from dynaroute_sumo.vehicles.platoon import NO_VEHICLE, Roster

SCHEMES = ("none", "joint", "sequential", "route-only", "control-only")
SCHEME_ROUTER = {"joint": "dynaroute", "sequential": "dynaroute", "route-only": "dynaroute",
                 "control-only": "dynaroute"}
OFFSET_MIN = (0.1, 0.1)  # an executed offset counts from 0.1 m (p*) or 0.1 m/s (v*)
STALE_CACHE = 1024  # stale costs S_f kept at most (the scheme clears them beyond)


def with_offsets(offsets: np.ndarray) -> bool:
    """Whether (P, 3) executed offsets count as offsets (``scheme.parquet``'s
    ``with_offsets``): p* or v* of some platoon at least :data:`OFFSET_MIN`."""
    return bool(np.any(np.abs(offsets[:, :2]) >= OFFSET_MIN))


def schedule_instance(view: RoutingView, found, config: ScenarioConfig
                      ) -> tuple[Instance, list[tuple[int, int]]]:
    """Eq. 24's instance for the candidate paths ``found`` ((node, packet, [(nodes,
    value)]) per packet) over the window of ``joint.ip_slots`` slots from the step's
    start; also the links as (sender, receiver) node pairs, in link-index order.

    Conflicts: two links whose one's sender is within the interference reach of the
    other's receiver (the V2V reach: an interferer there arrives at the noise power,
    so it at least halves the SINR and puts the link below xi_0). Links sharing a node
    never share a frame (one radio).
    """
    links: dict[tuple[int, int], int] = {}
    paths, values, deadlines, releases = [], [], [], []
    slot_s = config.channel.slot_s
    for _, packet, cands in found:
        paths.append(tuple(tuple(links.setdefault((a, b), len(links))
                                 for a, b in zip(nodes, nodes[1:], strict=False))
                           for nodes, _ in cands))
        values.append(tuple(v for _, v in cands))
        remaining = config.data.deadline_s - (view.now - packet.created_s)
        deadlines.append(max(0, int(np.floor(remaining / slot_s + 1e-9))))
        # a packet generated later in this step cannot be sent before it exists
        releases.append(max(0, int(np.ceil((packet.created_s - view.now) / slot_s - 1e-9))))
    pos = view.links.nodes.position
    keys = list(links)
    reach = sinr_limited_range(config.channel, 0.0)
    conflicts, shared = [], []
    for x, a in enumerate(keys):
        for b in keys[x + 1:]:
            if set(a) & set(b):
                shared.append((links[a], links[b]))
            elif (np.hypot(*(pos[a[0]] - pos[b[1]])) <= reach
                  or np.hypot(*(pos[b[0]] - pos[a[1]])) <= reach):
                conflicts.append((links[a], links[b]))
    window = _window(config)
    k = int(slots_needed(config.data.packet_bits, config.data.bits_per_slot))
    return Instance(tuple(paths), tuple(values), len(links), tuple(conflicts), window,
                    config.channel.channels, k, tuple(shared), tuple(deadlines),
                    tuple(releases)), keys


def _window(config: ScenarioConfig) -> int:
    return min(config.joint.ip_slots, int(round(config.simulation.step_s
                                                 / config.channel.slot_s)))


def schedule_packets(view: RoutingView, found, config: ScenarioConfig) -> Schedule:
    """Solve eq. 24 for ``found`` and give each scheduled packet its path (``route``)
    and its activations (``plan``: sender, receiver, channel, global slot per hop),
    which the packet network executes slot by slot."""
    instance, keys = schedule_instance(view, found, config)
    schedule = solve(instance, config.joint.ip_time_limit_s, config.joint.ip_node_limit)
    names = view.links.nodes.names
    for (_, packet, cands), c, plan in zip(found, schedule.choice, schedule.plans,
                                           strict=True):
        if c >= 0:
            packet.route = [names[n] for n in cands[c][0]]
            packet.plan = [(names[keys[e][0]], names[keys[e][1]], m, view.first_slot + slot)
                           for e, m, slot in plan]
    return schedule


class SchemeRunner:
    """Called by the packet network each step (``assign``) to set routes, plans, holds
    and offsets."""

    def __init__(self, config: ScenarioConfig, roster: Roster, controller):
        self.cfg = config.joint
        self.config = config
        self.roster = roster
        # the topology in force (the lane merge changes it; the co-simulation sets it)
        self.topology = roster.topology
        self.controller = controller
        self.optimizer = JointOptimizer(config, config.simulation.seed)
        if self.active:  # the optimiser's imports at the run's set-up, not in its first step
            self.optimizer.prepare()
        self.platoons = list(dict.fromkeys(roster.platoon))
        self.member = np.array([self.platoons.index(p) for p in roster.platoon], dtype=int)
        self.router = DynaRouteRouter()
        self.step = 0
        self.executed = np.zeros((len(self.platoons), 3))  # offsets in force
        self.records: list[dict] = []
        self.fronts: list[dict] = []
        self.ip_status: dict[str, int] = {}
        ch_cfg = config.channel
        # a frame is the K slots the network plans a data hop with (its MCS's under sinr)
        self.k = int(nominal_slots(config.data.packet_bits, config.channel, config.data))
        self.varpi_beacon = ch.varpi_linear(ch_cfg.varpi_dbm, ch_cfg.tx_power_dbm,
                                            ch_cfg.carrier_hz, ch_cfg.eta_los_db)
        self.beacon_mcs = int(ch.mcs_index(ch_cfg.beacon_rate_mbps * 1e6))
        # the V2V reach and interference reach (the channel's, fixed for the run)
        self.reach_v2v = sinr_limited_range(ch_cfg, 0.0)
        # per step the followers' QP Hessians are normally those of the step before, and
        # the stale costs repeat: both kept (same inputs, same bits)
        self._h: tuple[bytes, np.ndarray] | None = None
        # S_f by (wp, wv, accel, horizon, dt): everything stale_cost reads
        self._stale: dict[tuple[float, float, float, int, float], float] = {}

    @property
    def active(self) -> bool:
        return self.cfg.scheme in SCHEME_ROUTER

    def assign(self, view: RoutingView, heads) -> None:
        self.step += 1
        if (self.step - 1) % self.cfg.period_steps:
            # Not a deciding step: nothing is re-decided. The DMPC keeps tracking the
            # offsets executed at the last deciding step, packets held then stay held
            # until their hold ends, and the other packets go to the MAC, routed hop by
            # hop by DynaRoute as without a scheme.
            return
        found = self.candidates(view, heads)
        inst = self.instance(view, [c for *_, c in found])
        decision = self.decide(inst)
        if decision is None:
            return
        self.execute(view, found, inst, decision)

    # -- the instance ------------------------------------------------------------

    def candidates(self, view: RoutingView, heads) -> list[tuple[int, object, PacketChoices]]:
        """(node, packet, candidates) of the head-of-line packets a step decides: up to
        ``max_packets`` without a route or plan that have a candidate next hop."""
        # Packets created after the window's last frame starts go to the MAC when they
        # exist, as without a scheme: the window cannot send them now.
        last = view.now + (_window(self.config) - self.k) * self.config.channel.slot_s
        heads = [(i, p) for i, p in heads if not p.route and not p.plan
                 and p.created_s <= last + 1e-9][: self.cfg.max_packets]
        return [(i, p, c) for i, p in heads if (c := self._next_hops(view, i, p)) is not None]

    def _next_hops(self, view: RoutingView, i: int, packet) -> PacketChoices | None:
        """The candidates: the best next hops by path value (eq. 19), each with its value
        per unit of the success probability the router valued it with."""
        hops, values, z = self.router.scores(view, i, packet)
        if z is None or not len(hops):
            return None
        ok = np.flatnonzero(np.isfinite(values) & (values > 0))
        if not len(ok):
            return None
        best = ok[np.argsort(-values[ok], kind="stable")][: self.cfg.candidates]
        hops, values = hops[best].astype(int), values[best]
        nv = view.links.nodes.n_vehicles
        v2i = hops >= nv
        pos, vel = view.links.nodes.position, view.links.nodes.velocity
        wait = (view.queue[i] + 1) * self.k * view.channel.slot_s
        d = np.hypot(*((pos[hops] + vel[hops] * wait) - (pos[i] + vel[i] * wait)).T)
        # as the router valued them: V2I for the direct hop, V2V with the expected
        # contention around a relay
        p_router = np.empty(len(hops))
        for kind in (True, False):  # each kind's model on its own candidates only
            sel = v2i == kind
            if sel.any():
                p_router[sel] = (view.success(packet.size_bits, d[sel], True) if kind else
                                 view.success(packet.size_bits, d[sel], False,
                                              view.contention[hops[sel]]))
        lifetime = self.config.data.deadline_s - (view.now - packet.created_s)
        return PacketChoices(i, hops, values / np.maximum(p_router, 1e-12), v2i, lifetime,
                             max(0.0, packet.created_s - view.now))

    def instance(self, view: RoutingView, packets: list[PacketChoices]) -> JointInstance:
        """This step's eq. 25 instance from the view, the packets' candidates and the
        controller's last QP."""
        cfg, config = self.cfg, self.config
        dt = config.simulation.step_s
        horizon = config.controller.dmpc.horizon_steps
        followers = self._followers(view, horizon, dt)
        c = config.channel
        bits, beacon_bits = config.data.packet_bits, c.beacon_bits
        step = np.array([cfg.offset_step_p_m, cfg.offset_step_v_mps, cfg.offset_step_a_mps2])
        table = self.optimizer.bounds
        lo = np.clip(self.executed - step, table[:, 0], table[:, 1])
        hi = np.clip(self.executed + step, table[:, 0], table[:, 1])
        success = lambda d, n, v2i: view.success(bits, d, v2i, n)  # noqa: E731
        beacon = lambda d, n: ch.success_probability(  # noqa: E731
            beacon_bits, n, c.bandwidth_hz, c.slot_s, self.varpi_beacon, d, c.l0_v2v_m)
        if c.loss_model == "perfect":
            success = lambda d, n, v2i: np.ones_like(np.asarray(d, dtype=float))  # noqa: E731
            beacon = lambda d, n: np.ones_like(np.asarray(d, dtype=float))  # noqa: E731
        slots = max(1, int(round(dt / c.slot_s)))
        spacing = min(p.spacing_m for p in config.platoons.values())
        return JointInstance(
            packets=packets, position=view.links.nodes.position,
            velocity=view.links.nodes.velocity, followers=followers,
            n_platoons=len(self.platoons), horizon_t=dt * np.arange(1, horizon + 1),
            spacing=spacing, safe_gap=2 * config.safety.safe_radius_m + cfg.gap_margin_m,
            bounds=np.stack([lo, hi], axis=-1), success=success, beacon_success=beacon,
            reach_v2v=self.reach_v2v, reach_v2i=c.rsu_range_m,
            interference_m=self.reach_v2v, frames=max(1, _window(config) // self.k),
            channels=c.channels, frame_s=self.k * c.slot_s, step_s=dt,
            hold_steps=cfg.hold_steps, discount=cfg.hold_discount,
            collide=min(1.0, self.k / (slots * c.channels)),
            plain_offsets=np.clip(0.0, lo, hi), rule=c.loss_model, channel=c,
            packet_bits=bits, beacon_bits=beacon_bits,
            beacon_mcs=self.beacon_mcs, frame_slots=self.k,
            step_slots=slots, beacon_access=view.beacon_access,
            control_paths=self._control_paths(view, followers),
            control_success=lambda d, v2i: view.success(beacon_bits, d, v2i),
            control_attempts=config.data.retry_limit + 1,
            n_vehicles=view.links.nodes.n_vehicles, products=cfg.products)

    def _control_paths(self, view: RoutingView, followers: list[FollowerCost]) -> list:
        """Per follower the paths its predecessor's relayed copies take to it this step
        (``beacons.relay``: control_relay.control_routes, cut where the follower is)."""
        relay = self.config.beacons.relay
        if relay == "none" or not followers:
            return []
        routes = control_routes(view, self.topology, relay,
                                self.config.channel.beacon_bits)
        return [[route[: route.index(f.node) + 1] for origin, route in routes
                 if origin == f.predecessor and f.node in route[1:]] for f in followers]

    def _followers(self, view: RoutingView, horizon: int, dt: float) -> list[FollowerCost]:
        qp = getattr(self.controller, "last_qp", None)
        if qp is None or "h" not in qp:
            return []
        out = []
        key = qp["h"].tobytes()
        if self._h is None or self._h[0] != key or self._h[1].shape != qp["h"].shape:
            self._h = key, np.linalg.inv(qp["h"])
        h_inv = self._h[1]
        t = dt * np.arange(1, horizon + 1)
        pred = self.topology.predecessor
        for k, i in enumerate(qp["f"]):
            j = int(pred[i]) if pred[i] != NO_VEHICLE else -1
            accel = max(abs(float(view.accel[j])) if j >= 0 else 0.0,
                        self.cfg.stale_accel_mps2)
            wp, wv = float(qp["wp"][k]), float(qp["wv"][k])
            key = (wp, wv, accel, horizon, dt)
            if key not in self._stale:
                if len(self._stale) >= STALE_CACHE:  # every distinct |a| > stale_accel adds one
                    self._stale.clear()
                self._stale[key] = stale_cost(wp, wv, t, accel)
            gain, cross = self._shift_gains(qp, k, i)
            out.append(FollowerCost(qp["h"][k], h_inv[k], qp["r_p"][k], qp["r_v"][k], wp, wv,
                                    self.controller.gp, self.controller.gv,
                                    int(self.member[i]), int(i), j, self._stale[key],
                                    gain, cross))
        return out

    def _shift_gains(self, qp: dict, k: int, i: int) -> tuple[tuple[float, float], tuple]:
        """FollowerCost's ``gain`` and ``cross_gains`` for the k-th follower ``i`` of the
        controller's last step. The DMPC moves each neighbour term of its targets by its
        offset less the neighbour's (``DmpcController._offset_shift``), weighted as in the
        targets: per platoon, + for the follower's own offsets and - for a neighbour's.
        The scheme gives its platoon's offsets to the roster's followers and none to a
        leader (nor to a leader that follows since a merge)."""
        gp = self.controller.cfg.g_position_weight / float(qp["wp"][k])
        gv = self.controller.cfg.g_speed_weight / float(qp["wv"][k])
        own = int(self.member[i])
        by = {own: (0.0, 0.0)}  # platoon -> the gains on its offsets
        for weight, j in ((float(qp["pred_weight"][k]), int(qp["pred"][k])),
                          (float(qp["second_weight"][k]), int(qp["second"][k]))):
            cp, cv = weight * gp, weight * gv
            for q, g, moved in ((own, 1.0, self.roster.index[i] > 0),
                                (int(self.member[j]), -1.0, self.roster.index[j] > 0)):
                if moved:
                    b = by.get(q, (0.0, 0.0))
                    by[q] = (b[0] + g * cp, b[1] + g * cv)
        cross = tuple((q, *g) for q, g in sorted(by.items()) if q != own)
        return by[own], cross

    # -- the schemes --------------------------------------------------------------

    def decide(self, inst: JointInstance) -> Decision | None:
        """The executed decision of this step's scheme (None: nothing to decide)."""
        if not inst.packets and not inst.followers:
            return None
        opt, scheme = self.optimizer, self.cfg.scheme
        offsets = bool(inst.followers)  # no DMPC followers: nothing tracks an offset
        if scheme == "joint":
            return opt.solve(inst, free_offsets=offsets)
        if scheme == "route-only":
            return opt.solve(inst, free_offsets=False)
        if scheme == "control-only":
            return opt.solve(inst, free_routing=False, free_offsets=offsets)
        first = opt.solve(inst, free_offsets=False)  # sequential: routing, then offsets
        second = opt.solve(inst, free_routing=False, free_offsets=offsets, fixed=first.x)
        second.non_greedy = first.non_greedy
        second.solve_ms += first.solve_ms
        return second

    def execute(self, view: RoutingView, found, inst: JointInstance, d: Decision) -> None:
        names = view.links.nodes.names
        C = inst.channels
        for (i, packet, cands), c, hold, code in zip(found, d.choice, d.hold, d.code,
                                                     strict=True):
            if hold > 0:
                packet.hold_until = view.now + hold * inst.step_s - 1e-9
                continue
            hop = int(cands.hops[c])
            packet.route = [names[i], names[hop]]
            packet.plan = [(names[i], names[hop], int(code % C),
                            view.first_slot + int(code // C) * self.k)]
        self.executed = d.offsets.copy()
        follower = self.roster.index > 0
        if hasattr(self.controller, "offsets"):  # only the DMPC tracks offsets
            self.controller.offsets[:] = 0.0
            self.controller.offsets[follower] = d.offsets[self.member[follower]]
        moved = with_offsets(d.offsets)
        record = {"t": view.now, "scheme": self.cfg.scheme, "Y": d.Y, "J": d.J, "Y_greedy": d.y0,
                  "J_0": d.j0, "front_size": int(len(d.front["Y"])),
                  "front_Y": d.front["Y"].tolist(), "front_J": d.front["J"].tolist(),
                  "with_offsets": moved, "non_greedy": d.non_greedy,
                  "held": int(np.sum(d.hold > 0)), "generations": self.cfg.generations,
                  "solve_ms": d.solve_ms, "packets": inst.n_packets, "ip_status": "",
                  "mip_gap": np.nan,
                  **{f"{name}_{p}": float(d.offsets[k, j]) for k, p in enumerate(self.platoons)
                     for j, name in enumerate(("p_star", "v_star", "a_star"))}}
        self.records.append(record)
        largest_so_far = not self.fronts or len(d.front["Y"]) >= len(self.fronts[0]["Y"])
        if largest_so_far:  # keep the run's largest front for pareto.parquet
            self.fronts = [{"t": view.now, "Y": d.front["Y"], "J": d.front["J"],
                            "chosen": d.front["chosen"]}]
