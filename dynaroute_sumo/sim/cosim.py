"""The co-simulation loop: SUMO moves the vehicles, our blocks decide, every step."""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dynaroute_sumo.comm.beacons import (
    Inbox,
    RelayLoss,
    constant_acceleration_plans,
)
from dynaroute_sumo.comm.linkgraph import LinkGraph, Nodes, build_link_graph
from dynaroute_sumo.comm.linkgraph import prepare as prepare_link_graph
from dynaroute_sumo.comm.ns3_backend import make_beacon_exchange
from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.control import Controller, compiled_kernels, make_controller
from dynaroute_sumo.control import safety as sf
from dynaroute_sumo.control.maneuver import LaneMerge
from dynaroute_sumo.joint.scheme import SchemeRunner
from dynaroute_sumo.routing.control_relay import control_routes
from dynaroute_sumo.routing.network import Packet, PacketNetwork
from dynaroute_sumo.sumo.routes import background_departures, leader_traffic_id
from dynaroute_sumo.sumo.session import Collision, SumoSession
from dynaroute_sumo.vehicles.dynamics import lagged_acceleration, next_speed
from dynaroute_sumo.vehicles.leader import (
    ProfileLeader,
    front_vehicle_speeds,
    leader_plan_length,
    make_leader,
)
from dynaroute_sumo.vehicles.platoon import (
    NO_VEHICLE,
    Roster,
    Topology,
    VehicleModels,
    gap_to_predecessor,
    same_lane_gap,
)
from dynaroute_sumo.vehicles.sensors import Radar
from dynaroute_sumo.vehicles.states import Background, VehicleStates

# The timed blocks of one step, in loop order.
STEP_BLOCKS = ("comm", "control", "commands", "sumo_step", "read_states")


@dataclass
class Recorder:
    """Per-step arrays, shape (steps + 1, vehicles); no DataFrame in the hot path."""

    steps: int
    n: int
    columns: dict[str, np.ndarray] = field(init=False)
    k: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        shape = (self.steps + 1, self.n)
        names = ("s", "x", "y", "speed", "accel", "accel_cmd", "gap", "lane_gap", "desired_gap",
                 "spacing_error", "cbf_h")
        self.columns = {name: np.full(shape, np.nan) for name in names}
        for name in ("lane", "predecessor", "cbf_mode"):
            self.columns[name] = np.zeros(shape, dtype=np.int64)
        self.columns["barrier_rule"] = np.full(shape, -1, dtype=np.int64)
        self.columns["safe_action"] = np.zeros(shape, dtype=bool)
        self.t = np.zeros(self.steps + 1)

    def record(self, states: VehicleStates, u: np.ndarray, topology: Topology,
               length: float, desired_gap: np.ndarray, cbf: tuple[np.ndarray, np.ndarray],
               controller: Controller, gap: np.ndarray) -> None:
        """Row k; ``gap``: this step's ``gap_to_predecessor``."""
        k, c = self.k, self.columns
        self.t[k] = states.t
        for name in ("s", "x", "y", "speed", "accel", "lane"):
            c[name][k] = getattr(states, name)
        c["accel_cmd"][k] = u
        c["gap"][k] = gap
        c["lane_gap"][k] = same_lane_gap(states.s, states.lane, length)
        c["desired_gap"][k] = np.where(topology.profile_driven, np.nan, desired_gap)
        c["spacing_error"][k] = c["gap"][k] - c["desired_gap"][k]
        c["predecessor"][k] = topology.predecessor
        c["cbf_mode"][k], c["cbf_h"][k] = cbf
        if hasattr(controller, "rule"):  # controllers with a barrier say which rule held
            c["barrier_rule"][k] = controller.rule
            c["safe_action"][k] = controller.safe_action
        self.k += 1


def broadcast_plans(states: VehicleStates, topology: Topology, controller: Controller,
                    config: ScenarioConfig, leader=None, kernels=None) -> np.ndarray:
    """What every vehicle broadcasts: leaders their plan (``leader``'s, by default the
    profile's) over ``leader_plan_length`` (``leader_plan_steps`` for the prearranged
    profile, the horizon T for a leader that cannot know its future), followers the
    controller's predicted trajectory over its horizon when it has one (else constant
    acceleration), continued at constant speed to the same length. ``kernels``: those
    of ``controller.dmpc.compiled`` (``compiled_kernels``), None for numpy."""
    dt = config.simulation.step_s
    length = leader_plan_length(config)
    if leader is None:
        leader = ProfileLeader(config, np.zeros(len(states.s)))
    own = getattr(controller, "plans", None)
    driven = topology.profile_driven
    followers = (~driven).nonzero()[0]  # (np.flatnonzero's result)
    if own is not None and len(followers):
        # every row is a follower's or a leader's: nothing to extrapolate
        plans = np.empty((len(states.s), length + 1, 3))
        if kernels is not None:  # the same values from a numba kernel
            kernels.extend_into(plans, followers, own, dt)
        else:
            plans[followers] = _extend(own[followers], length, dt)
    else:
        plans = constant_acceleration_plans(states, length, dt)
    led = driven.nonzero()[0]
    plans[led] = leader.plans(states, led)
    return plans


def _extend(plans: np.ndarray, length: int, dt: float) -> np.ndarray:
    """Plans (m, T+1, 3) continued at their last speed to (m, length+1, 3)."""
    T = plans.shape[1] - 1
    if length == T:
        return plans
    extra = np.arange(1, length - T + 1) * dt
    tail = np.empty((len(plans), length - T, 3))
    tail[:] = plans[:, -1:]
    tail[:, :, 0] += extra[None, :] * plans[:, -1:, 1]
    tail[:, :, 2] = 0.0
    return np.concatenate([plans, tail], axis=1)


def barrier_diagnostics(states: VehicleStates, topology: Topology, inbox: Inbox,
                        config: ScenarioConfig, models: VehicleModels,
                        gap: np.ndarray, kernels=None) -> tuple[np.ndarray, np.ndarray]:
    """(active behaviour, h of eq. 9) per vehicle from the true gap to its predecessor
    (``gap``, ``gap_to_predecessor`` of this step), with each vehicle's own model;
    ``kernels``: those of ``controller.dmpc.compiled``, None for numpy.

    h is NaN for leaders and for a predecessor in another lane that the
    vehicle is not changing towards (no conflict possible).
    """
    if kernels is not None:  # the same values from a numba kernel
        sc = config.safety
        return kernels.barrier_diagnostics(
            topology.predecessor, topology.changing_lane, states.speed, states.lane, gap,
            models.a_max_mps2, inbox.t, inbox.plans, states.t, config.simulation.step_s,
            config.controller.dmpc.horizon_steps, sc.brake_mode_mps2, sc.tau1_s, sc.tau2_s,
            sc.tau2_s**2, sc.tau3_s, sc.safe_radius_m)
    n = len(states.s)
    mode, h = np.zeros(n, dtype=np.int64), np.full(n, np.nan)
    f = (topology.predecessor != NO_VEHICLE).nonzero()[0]  # (np.flatnonzero's result)
    if not len(f):
        return mode, h
    p = topology.predecessor[f]
    T = config.controller.dmpc.horizon_steps
    mode[f] = sf.active_mode(topology.changing_lane[f],
                             _min_assumed_accel(inbox, f, p, states.t,
                                                config.simulation.step_s, T),
                             config.safety)
    gap = gap[f]
    guarded = topology.changing_lane[f] | (states.lane[f] == states.lane[p])
    value = sf.cbf_value(mode[f], gap, states.speed[f], states.speed[p], config.safety,
                         models.a_max_mps2[f])
    h[f] = np.where(guarded, value, np.nan)
    return mode, h


def _min_assumed_accel(inbox: Inbox, receiver: np.ndarray, sender: np.ndarray, now: float,
                       dt: float, length: int) -> np.ndarray:
    """The lowest acceleration of the plans ``inbox.assumed_and_age(receiver, sender, now,
    dt, length)`` gives, per pair, from the held plans' acceleration column alone (the
    same values, 0 past a plan's end) without shifting whole plans."""
    steps = np.rint((now - inbox.t[receiver, sender]) / dt).astype(np.int64)
    last = inbox.plans.shape[2] - 1
    ahead = steps[:, None] + np.arange(length + 1)
    # one gather of the held plans' accelerations at the shifted steps
    accel = inbox.plans[receiver[:, None], sender[:, None], np.minimum(ahead, last), 2]
    accel *= ahead <= last
    return accel.min(axis=1)


def routing_inputs(links: LinkGraph, states: VehicleStates, background: Background,
                   plans: np.ndarray, config: ScenarioConfig) -> tuple[np.ndarray, np.ndarray]:
    """(acceleration, position predicted at the end of the DMPC horizon) per graph node.

    Accelerations: SUMO's, platoon and background vehicles alike (0 for RSUs).
    Predicted positions: platoon vehicles' broadcast plans (displacement along
    their heading); background vehicles and RSUs: constant velocity.
    """
    n = len(states.s)
    horizon_s = config.controller.dmpc.horizon_steps * config.simulation.step_s
    accel = np.zeros(len(links.nodes.names))
    accel[:n] = states.accel
    accel[n:n + len(background.ids)] = background.accel
    predicted = links.nodes.position + links.nodes.velocity * horizon_s
    T = config.controller.dmpc.horizon_steps
    ahead = plans[:, T, 0] - plans[:, 0, 0]
    predicted[:n] = links.nodes.position[:n] + ahead[:, None] * np.column_stack(
        [np.cos(states.heading), np.sin(states.heading)])
    return accel, predicted


def link_nodes(roster: Roster, states: VehicleStates, background: Background,
               rsu_positions: np.ndarray, queue: np.ndarray | None = None) -> Nodes:
    """The link graph's nodes: platoon vehicles, then background vehicles, then RSUs."""
    nv = len(roster.ids) + len(background.ids)
    n_rsu = len(rsu_positions)
    return Nodes(
        names=roster.ids + background.ids + tuple(f"rsu{r}" for r in range(n_rsu)),
        position=np.vstack([np.column_stack([states.x, states.y]), background.position,
                            rsu_positions.reshape(-1, 2)]),
        velocity=np.vstack([states.velocity(), background.velocity, np.zeros((n_rsu, 2))]),
        lane=np.concatenate([states.lane, background.lane, np.full(n_rsu, -1)]),
        platoon=np.concatenate([roster.platoon, np.full(nv - len(roster.ids) + n_rsu, "")]),
        queue=np.zeros(nv + n_rsu, dtype=int) if queue is None else queue,
        n_vehicles=nv)


def relayed_copies(view, topology: Topology, plans: np.ndarray, plan_time: np.ndarray,
                   config: ScenarioConfig) -> list[tuple]:
    """The control copies of this beacon round (``beacons.relay``): each origin's beacon
    content, the plan made at the previous step, along the routes of control_relay."""
    return [(route, origin, plans[origin], float(plan_time[origin]))
            for origin, route in control_routes(view, topology, config.beacons.relay,
                                                config.channel.beacon_bits)]


def receive_relayed(inbox: Inbox, landed, index: dict[str, int]) -> int:
    """Put the copies that reached platoon vehicles into their inboxes (the freshest copy
    of each sender is kept); return how many made a held plan newer."""
    rows = [(index[node], p.origin, p.plan_time, p.payload) for node, p in landed
            if index.get(node, p.origin) != p.origin]
    if not rows:
        return 0
    return inbox.receive_copies(*zip(*rows, strict=True))


def _front_programs(config: ScenarioConfig, steps: int) -> dict[str, np.ndarray]:
    """The speed program of the front vehicle of each leader's traffic (``leader.mode =
    "traffic"``), by SUMO vehicle id; seeded, one independent stream per platoon."""
    if config.leader.mode != "traffic":
        return {}
    seeds = np.random.SeedSequence([config.simulation.seed, 16]).spawn(len(config.platoons))
    return {leader_traffic_id(pid, 0): front_vehicle_speeds(
        config.leader, p.initial_speed_mps, steps, config.simulation.step_s,
        np.random.default_rng(seq))
        for (pid, p), seq in zip(config.platoons.items(), seeds, strict=True)}


@dataclass(kw_only=True)
class RunData:
    """Everything a run produced, before it is written."""

    config: ScenarioConfig
    roster: Roster
    recorder: Recorder
    collisions: list[Collision]
    controller_stats: dict
    timings_ms: dict[str, np.ndarray]
    beacons: dict[str, np.ndarray]
    packets: list[Packet]
    scheme_records: list[dict]
    pareto: list[dict]
    background_vehicles: int
    background_not_inserted: int = 0  # SUMO found no safe gap for them during the run
    source_drops: dict[str, int] = field(default_factory=dict)  # queue_full at the source
    wall_time_s: float
    sumo_version: str
    backend: str
    merge_completed_s: float | None
    routing_stats: dict = field(default_factory=dict)


def run(config: ScenarioConfig, net: Path, routes: Path, backend: str = "libsumo",
        gui: bool = False, log: Path | None = None, progress=None,
        controller: Controller | None = None) -> RunData:
    """Run one scenario to the end. ``progress`` is called with the step count done;
    ``controller`` replaces the one ``controller.name`` would make (benchmarks, tests)."""
    dt, steps = config.simulation.step_s, config.steps
    models = VehicleModels.from_config(config)  # each vehicle's own (heterogeneous platoons)
    length, lag = models.length_m, models.actuator_lag_s
    roster = Roster.from_config(config)
    # ``controller.dmpc.compiled``: the numba kernels (or None), resolved once for the run
    kernels = compiled_kernels(config, str(Path(config.directory) / "scenario.toml"))
    leader = make_leader(config, roster.depart_speed, kernels)
    radar = Radar(config.sensors, len(roster.ids), dt, config.simulation.seed, length,
                  config.safety.predecessor_max_brake_mps2)
    front = _front_programs(config, steps)
    controller = (controller if controller is not None
                  else make_controller(config, kernels=kernels))
    merge = (LaneMerge(config.merge, roster, config.vehicle, config.safety)
             if config.merge.merging_platoon else None)
    recorder = Recorder(steps, len(roster.ids))
    departures = len(background_departures(config, roster))  # background vehicles at t = 0
    exchange = make_beacon_exchange(config.channel, len(roster.ids), dt,
                                    config.simulation.seed, len(roster.ids) + departures + 32)
    rsus = np.asarray(config.rsu.positions_m, dtype=float).reshape(-1, 2)
    prepare_link_graph(len(roster.ids) + departures + len(rsus))
    # Relayed control messages travel as packets of the network (beacons.relay).
    relay_loss = (RelayLoss(config.channel, exchange, len(rsus), config.simulation.seed)
                  if config.beacons.relay != "none" else None)
    network = PacketNetwork(config, roster.ids, config.simulation.seed, relay_loss)
    scheme = SchemeRunner(config, roster, controller)
    period = int(round(config.beacons.period_s / dt))  # steps between beacon rounds
    platoon_index = {vid: k for k, vid in enumerate(roster.ids)}
    relay_updates = 0
    horizon = config.simulation.duration_s
    timings = {name: np.zeros(steps) for name in STEP_BLOCKS}
    collisions: list[Collision] = []
    beacon_log: list[dict] = []
    most_background = 0
    wall_start = time.perf_counter()
    with SumoSession(config, roster, net, routes, backend=backend, gui=gui, log=log) as sumo:
        states, background = sumo.read_states(), sumo.read_background()
        plans = broadcast_plans(states, roster.topology, controller, config, leader, kernels)
        plan_time = np.full(len(roster.ids), states.t)
        inbox = Inbox.from_plans(plans, states.t)
        desired_gap = getattr(controller, "desired_gap", None)
        topology = roster.topology
        for k in range(steps + 1):
            t0 = time.perf_counter()
            links: LinkGraph = build_link_graph(link_nodes(roster, states, background, rsus),
                                                config.channel, horizon)
            beaconing = k % period == 0
            access = (exchange.draw_access(links.nodes.n_vehicles,
                                           links.nodes.position[: links.nodes.n_vehicles])
                      if beaconing else np.full(links.nodes.n_vehicles, -1))
            exchange.advance_links()
            control = None
            if relay_loss is not None:
                relay_loss.advance()
                if beaconing:
                    control = functools.partial(relayed_copies, topology=topology,
                                                plans=plans, plan_time=plan_time.copy(),
                                                config=config)
            scheme.topology = topology  # a merged platoon's predecessors and relay paths
            data_tx = (network.step(states.t, links, access,
                                    *routing_inputs(links, states, background, plans, config),
                                    assign=scheme.assign if scheme.active else None,
                                    control=control)
                       if network.active else [])
            if beaconing:
                # Beacons carry the plans made at the previous step (Algorithm 1).
                delivered, beacons = exchange.step(states.t, links, access, data_tx)
                inbox.receive(delivered, plans, plan_time)
                beacon_log.append(beacons)
            if relay_loss is not None:
                relay_updates += receive_relayed(inbox, network.take_control_landed(),
                                                 platoon_index)
            most_background = max(most_background, len(background.ids))
            tc = time.perf_counter()
            # The lane merge checks a change on the radar's reading of the new predecessor,
            # the same reading the controllers then use.
            topology, lane_changes = (merge.step(states, inbox.age(states.t),
                                                 functools.partial(radar.measure, states))
                                      if merge else (roster.topology, {}))
            u = controller.step(states, topology, inbox, radar.measure(states, topology))
            led = topology.profile_driven
            u[led] = leader.acceleration(states, led)
            plans = broadcast_plans(states, topology, controller, config, leader, kernels)
            plan_time[:] = states.t
            gap_policy = (desired_gap(states, topology) if desired_gap is not None
                          else topology.spacing)
            gap = gap_to_predecessor(states.s, topology.predecessor, length)  # once, for both
            recorder.record(states, u, topology, length, gap_policy,
                            barrier_diagnostics(states, topology, inbox, config, models, gap,
                                                kernels),
                            controller, gap)
            if k == steps:
                break
            # Followers: commanded acceleration through the powertrain lag.
            # Leaders: their plan is their realised acceleration, so speed is its integral
            # (NaN where SUMO's car-following model drives the leader).
            v_next = next_speed(states.speed, lagged_acceleration(states.accel, u, dt, lag), dt)
            v_next[led] = leader.next_speed(states, led)
            t1 = time.perf_counter()
            sumo.apply(v_next, lane_changes, {vid: float(v[k + 1]) for vid, v in front.items()})
            t2 = time.perf_counter()
            collisions += sumo.step()
            t3 = time.perf_counter()
            states, background = sumo.read_states(), sumo.read_background()
            t4 = time.perf_counter()
            for name, dt_s in zip(timings, (tc - t0, t1 - tc, t2 - t1, t3 - t2, t4 - t3),
                                  strict=True):
                timings[name][k] = dt_s
            if progress is not None:
                progress(k + 1)
        exchange.close()
        version = sumo.version()
        not_inserted = departures - sumo.background_inserted
    wall = time.perf_counter() - wall_start
    beacon_columns = {key: np.concatenate([b[key] for b in beacon_log]) for key in beacon_log[0]}
    stats = controller.stats() if hasattr(controller, "stats") else {}
    routing_stats = network.routing_stats() if network.active else {}
    if relay_loss is not None:
        routing_stats["control"]["inbox_updates"] = relay_updates
    return RunData(config=config, roster=roster, recorder=recorder, collisions=collisions,
                   controller_stats=stats,
                   timings_ms={name: 1e3 * values for name, values in timings.items()},
                   beacons=beacon_columns, packets=network.finish(),
                   scheme_records=scheme.records, pareto=scheme.fronts,
                   background_vehicles=most_background, background_not_inserted=not_inserted,
                   source_drops=dict(network.source_drops), wall_time_s=wall, sumo_version=version,
                   backend=sumo.backend,
                   merge_completed_s=merge.completed_at_s if merge else None,
                   routing_stats=routing_stats)
