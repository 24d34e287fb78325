"""One running SUMO simulation, driven through libsumo (default) or traci (``--gui``).

The session owns the connection and is passed explicitly; nothing here uses
traci's global ``switch``. States are read through subscriptions, one batched
call per step.
"""

from __future__ import annotations

import contextlib
import io
import itertools
import os
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from dynaroute_sumo.config import ScenarioConfig
from dynaroute_sumo.sumo.binaries import sumo_binary, sumo_environment, sumo_home
from dynaroute_sumo.sumo.routes import BACKGROUND_PREFIX
from dynaroute_sumo.vehicles.platoon import Roster
from dynaroute_sumo.vehicles.states import Background, VehicleStates

BACKENDS = ("libsumo", "traci")
SUMO_DEFAULT_SPEED_MODE = 31  # every safety check of the car-following model on
_labels = itertools.count()


class VehicleLeftNetwork(RuntimeError):
    """A platoon vehicle reached the end of its route (or was removed) mid-run."""


@dataclass(frozen=True)
class Collision:
    t: float  # [s]
    collider: str
    victim: str
    kind: str  # SUMO's collision type, e.g. 'collision', 'frontal'
    lane: str


def sumo_command(config: ScenarioConfig, net: Path, routes: Path, gui: bool,
                 log: Path | None) -> list[str]:
    """The SUMO command line. Collisions are detected and reported, never resolved:
    ``--collision.action warn`` keeps both vehicles, teleporting is off."""
    # The user's own demand (network.route_files) is loaded after the platoons' routes.
    demand = [str(Path(config.directory) / name) for name in config.network.route_files]
    cmd = [
        str(sumo_binary("sumo-gui" if gui else "sumo")),
        "--net-file", str(net), "--route-files", ",".join([str(routes), *demand]),
        "--step-length", repr(config.simulation.step_s),
        "--step-method.ballistic", "true",
        "--collision.action", "warn",
        "--collision.mingap-factor", repr(config.sumo.collision_mingap_factor),
        "--collision.check-junctions", "true",
        "--time-to-teleport", "-1",
        "--eager-insert", "true",
        "--lanechange.duration", repr(config.sumo.lanechange_duration_s),
        "--seed", str(config.simulation.seed),
        "--no-step-log", "true",
        "--duration-log.disable", "true",
    ]
    if log is not None:
        cmd += ["--log", str(log)]
        if config.sumo.fcd_period_s > 0:  # every vehicle, background traffic included
            cmd += ["--fcd-output", str(log.parent / "fcd.xml"),
                    "--device.fcd.period", repr(config.sumo.fcd_period_s),
                    "--fcd-output.attributes", "x,y,speed,lane"]
    if gui:
        cmd += ["--start", "true", "--quit-on-end", "true"]
    return cmd


def _connect_traci(cmd: list[str], quiet: bool):
    """Start SUMO as a TraCI server on a free port and connect to it.

    Done by hand rather than with ``traci.start`` to poll the port every 20 ms
    (``traci.start`` waits a whole second between attempts and prints each one).
    """
    import traci
    from sumolib.miscutils import getFreeSocketPort

    port = getFreeSocketPort()
    out = subprocess.DEVNULL if quiet else None
    proc = subprocess.Popen(cmd + ["--remote-port", str(port)], env=sumo_environment(),
                            stdout=out)
    label = f"dynaroute-{os.getpid()}-{next(_labels)}"
    with contextlib.redirect_stdout(io.StringIO()):
        return traci.connect(port, numRetries=500, proc=proc, waitBetweenRetries=0.02,
                             label=label)


class SumoSession:
    """Start SUMO, insert the platoons, then ``apply`` / ``step`` / ``read_states``."""

    def __init__(self, config: ScenarioConfig, roster: Roster, net: Path, routes: Path,
                 backend: str = "libsumo", gui: bool = False, log: Path | None = None):
        if gui:
            backend = "traci"
        if backend not in BACKENDS:
            raise ValueError(f"unknown SUMO backend {backend!r}; expected one of {BACKENDS}")
        self.backend = backend
        self.roster = roster
        self._platoon_ids = frozenset(roster.ids)
        self.step_s = config.simulation.step_s
        self.lanechange_hold_s = config.simulation.duration_s + 1.0
        cmd = sumo_command(config, net, routes, gui, log)
        os.environ.setdefault("SUMO_HOME", str(sumo_home()))
        if backend == "libsumo":
            import libsumo

            libsumo.start(cmd)
            self.api = libsumo
        else:
            self.api = _connect_traci(cmd, quiet=not gui)
        from traci import constants as tc

        self._vars = (tc.VAR_DISTANCE, tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ACCELERATION,
                      tc.VAR_ANGLE, tc.VAR_LANE_INDEX)
        # Acceleration too: ERP's hazard flag needs to see a braking relay.
        self._bg_vars = (tc.VAR_POSITION, tc.VAR_SPEED, tc.VAR_ANGLE, tc.VAR_LANE_INDEX,
                         tc.VAR_ACCELERATION)
        self.api.simulationStep()  # inserts every vehicle departing at t = 0
        vehicle = self.api.vehicle
        for vid in roster.ids:
            vehicle.subscribe(vid, self._vars)
            vehicle.setSpeedMode(vid, 0)  # our speed command is final: no SUMO safety fix-up
            vehicle.setLaneChangeMode(vid, 0)  # lanes change only on our command
        if config.leader.mode == "traffic":
            # Leaders driven by SUMO's car-following model, within all its safety checks.
            for i in np.flatnonzero(roster.index == 0):
                vehicle.setSpeedMode(roster.ids[i], SUMO_DEFAULT_SPEED_MODE)
        self.background_inserted = 0
        self._subscribe_background()
        self._results: dict = {}
        self.steps_done = 0

    @property
    def t(self) -> float:
        """Simulated time since insertion [s]."""
        return self.steps_done * self.step_s

    def _subscribe_background(self) -> None:
        # Every vehicle not of a platoon is background traffic: ours (bg.*) and the
        # user's demand from network.route_files.
        for vid in self.api.simulation.getDepartedIDList():
            if vid not in self._platoon_ids:
                self.api.vehicle.subscribe(vid, self._bg_vars)
                self.background_inserted += vid.startswith(BACKGROUND_PREFIX)

    def read_background(self) -> Background:
        """Background vehicles currently on the road, from the same subscription read."""
        rows = [(vid, r) for vid, r in self._results.items() if vid not in self._platoon_ids]
        if not rows:
            return Background.empty()
        x, y, speed, angle, lane, accel = (np.array(col, dtype=float) for col in zip(
            *((r[self._bg_vars[0]][0], r[self._bg_vars[0]][1], r[self._bg_vars[1]],
               r[self._bg_vars[2]], r[self._bg_vars[3]], r[self._bg_vars[4]])
              for _, r in rows), strict=True))
        heading = np.radians(90.0 - angle)
        return Background(tuple(vid for vid, _ in rows), np.column_stack([x, y]),
                          speed[:, None] * np.column_stack([np.cos(heading), np.sin(heading)]),
                          lane.astype(int), accel)

    def read_states(self) -> VehicleStates:
        """All platoon vehicles' states from one batched subscription read.

        Call once per step, before :meth:`read_background`, which reuses the read.
        """
        results = self._results = self.api.vehicle.getAllSubscriptionResults()
        n = len(self.roster.ids)
        table = np.empty((n, 7))
        for i, vid in enumerate(self.roster.ids):
            r = results.get(vid)
            if r is None:
                raise VehicleLeftNetwork(
                    f"vehicle {vid} left the network at t = {self.t:.1f} s; the road is too "
                    "short for simulation.duration_s")
            dist, (x, y), speed, accel, angle, lane = (r[v] for v in self._vars)
            table[i] = (dist, x, y, speed, accel, angle, lane)
        heading = np.radians(90.0 - table[:, 5])  # SUMO: degrees clockwise from north
        return VehicleStates(
            t=self.t, s=self.roster.depart_pos + table[:, 0], x=table[:, 1], y=table[:, 2],
            speed=table[:, 3], accel=table[:, 4], heading=np.arctan2(np.sin(heading),
                                                                     np.cos(heading)),
            lane=table[:, 6].astype(int))

    def apply(self, speeds: np.ndarray, lane_changes: dict[int, int],
              background: dict[str, float] | None = None) -> None:
        """Command each vehicle's speed for the next step [m/s] (NaN: SUMO's model drives
        it), any lane changes, and the speeds of the background vehicles in
        ``background`` (SUMO's safety checks still apply to those)."""
        vehicle = self.api.vehicle
        for vid, v in zip(self.roster.ids, speeds.tolist(), strict=True):
            if v == v:  # not NaN
                vehicle.setSpeed(vid, v)
        for vid, v in (background or {}).items():
            if vid in self._results:
                vehicle.setSpeed(vid, v)
        for i, lane in lane_changes.items():
            vehicle.changeLane(self.roster.ids[i], int(lane), self.lanechange_hold_s)

    def step(self) -> list[Collision]:
        """Advance SUMO one step; return the collisions SUMO detected in it."""
        t = self.t
        self.api.simulationStep()
        self.steps_done += 1
        self._subscribe_background()
        return [Collision(t, c.collider, c.victim, c.type, c.lane)
                for c in self.api.simulation.getCollisions()]

    def version(self) -> str:
        return self.api.getVersion()[1]

    def close(self) -> None:
        self.api.close()

    def __enter__(self) -> SumoSession:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
