"""The co-simulation loop: SUMO moves the vehicles, our blocks decide, every step."""

from __future__ import annotations

import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .beacons import BeaconExchange, Inbox
from .config import ScenarioConfig
from .control import Controller, make_controller
from .linkgraph import LinkGraph, Nodes, build_link_graph
from .maneuver import LaneMerge
from .platoon import Roster, Topology, gap_to_predecessor, same_lane_gap
from .profile import leader_acceleration, leader_speed
from .states import Background, VehicleStates
from .sumo.session import Collision, SumoSession
from .vehicle import lagged_acceleration, next_speed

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
        names = ("s", "x", "y", "speed", "accel", "accel_cmd", "gap", "lane_gap", "spacing_error")
        self.columns = {name: np.full(shape, np.nan) for name in names}
        self.columns["lane"] = np.zeros(shape, dtype=np.int64)
        self.columns["predecessor"] = np.zeros(shape, dtype=np.int64)
        self.t = np.zeros(self.steps + 1)

    def record(self, states: VehicleStates, u: np.ndarray, topology: Topology,
               length: float) -> None:
        k, c = self.k, self.columns
        self.t[k] = states.t
        for name in ("s", "x", "y", "speed", "accel", "lane"):
            c[name][k] = getattr(states, name)
        c["accel_cmd"][k] = u
        c["gap"][k] = gap_to_predecessor(states.s, topology.predecessor, length)
        c["lane_gap"][k] = same_lane_gap(states.s, states.lane, length)
        c["spacing_error"][k] = c["gap"][k] - topology.spacing
        c["predecessor"][k] = topology.predecessor
        self.k += 1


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


@dataclass
class RunData:
    """Everything a run produced, before it is written."""

    config: ScenarioConfig
    roster: Roster
    recorder: Recorder
    collisions: list[Collision]
    timings_ms: dict[str, np.ndarray]
    beacons: dict[str, np.ndarray]
    background_vehicles: int
    wall_time_s: float
    sumo_version: str
    backend: str
    merge_completed_s: float | None


def run(config: ScenarioConfig, net: Path, routes: Path, backend: str = "libsumo",
        gui: bool = False, log: Path | None = None, progress=None) -> RunData:
    """Run one scenario to the end. ``progress`` is called with the step count done."""
    dt, steps = config.simulation.step_s, config.steps
    profile, length = config.leader.profile, config.vehicle.length_m
    lag = config.vehicle.actuator_lag_s
    roster = Roster.from_config(config)
    controller: Controller = make_controller(config)
    merge = LaneMerge(config.merge, roster, config.vehicle) if config.merge.merging_platoon \
        else None
    recorder = Recorder(steps, len(roster.ids))
    exchange = BeaconExchange(config.channel, len(roster.ids), dt, config.simulation.seed)
    rsus = np.asarray(config.rsu.positions_m, dtype=float).reshape(-1, 2)
    horizon = config.simulation.duration_s
    timings = {name: np.zeros(steps) for name in STEP_BLOCKS}
    collisions: list[Collision] = []
    beacon_log: list[dict] = []
    most_background = 0
    wall_start = time.perf_counter()
    with SumoSession(config, roster, net, routes, backend=backend, gui=gui, log=log) as sumo:
        states, background = sumo.read_states(), sumo.read_background()
        inbox = Inbox.from_states(states)
        for k in range(steps + 1):
            t0 = time.perf_counter()
            links: LinkGraph = build_link_graph(link_nodes(roster, states, background, rsus),
                                                config.channel, horizon)
            delivered, beacons = exchange.step(states.t, links)
            inbox.receive(delivered, states)
            beacon_log.append(beacons)
            most_background = max(most_background, len(background.ids))
            tc = time.perf_counter()
            topology, lane_changes = merge.step(states) if merge else (roster.topology, {})
            u = controller.step(states, topology, inbox)
            led = topology.profile_driven
            u[led] = leader_acceleration(states.t, profile)
            recorder.record(states, u, topology, length)
            if k == steps:
                break
            # Followers: commanded acceleration through the powertrain lag.
            # Leaders: their plan is their realised acceleration, so speed is its integral.
            v_next = next_speed(states.speed, lagged_acceleration(states.accel, u, dt, lag), dt)
            v_next[led] = leader_speed(states.t + dt, roster.depart_speed[led], profile)
            t1 = time.perf_counter()
            sumo.apply(v_next, lane_changes)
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
        version = sumo.version()
    wall = time.perf_counter() - wall_start
    beacon_columns = {key: np.concatenate([b[key] for b in beacon_log]) for key in beacon_log[0]}
    return RunData(config, roster, recorder, collisions,
                   {name: 1e3 * values for name, values in timings.items()}, beacon_columns,
                   most_background, wall, version, sumo.backend,
                   merge.completed_at_s if merge else None)
