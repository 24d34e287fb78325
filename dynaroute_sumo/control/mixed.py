"""One follower controller per platoon (``[platoons.<id>] controller``), as Plexe lets
each vehicle run its own.

Each controller sees the topology with the other platoons' vehicles masked out (no
predecessor), so it commands, plans and counts only its own followers; everything it
reads of the others (their beacons, the radar) is as before. What a vehicle broadcasts
is its own controller's plan, or constant acceleration if that controller makes none.
"""

from __future__ import annotations

import numpy as np

from dynaroute_sumo.comm.beacons import Inbox, constant_acceleration_plans
from dynaroute_sumo.vehicles.platoon import NO_VEHICLE, Topology
from dynaroute_sumo.vehicles.sensors import RadarReading
from dynaroute_sumo.vehicles.states import VehicleStates


def masked(topology: Topology, mine: np.ndarray) -> Topology:
    """``topology`` in which only the vehicles in ``mine`` follow anyone."""
    return Topology(np.where(mine, topology.predecessor, NO_VEHICLE),
                    np.where(mine, topology.leader, NO_VEHICLE), topology.spacing,
                    topology.changing_lane)


class MixedController:
    """Dispatches every vehicle to its platoon's controller (module docstring)."""

    def __init__(self, controllers: dict[str, object], owner: np.ndarray, dt: float):
        self.controllers = controllers  # controller name -> controller
        self.owner = np.asarray(owner)  # controller name per roster vehicle
        self.dt = dt
        self.name = "+".join(controllers)
        n = len(self.owner)
        self.rule = np.full(n, -1)
        self.safe_action = np.zeros(n, dtype=bool)
        self._states: VehicleStates | None = None

    def step(self, states: VehicleStates, topology: Topology, inbox: Inbox,
             radar: RadarReading | None = None) -> np.ndarray:
        self._states = states
        u = np.zeros(len(self.owner))
        self.rule[:], self.safe_action[:] = -1, False
        for name, controller in self.controllers.items():
            mine = self.owner == name
            u[mine] = controller.step(states, masked(topology, mine), inbox, radar)[mine]
            if hasattr(controller, "rule"):
                self.rule[mine] = controller.rule[mine]
                self.safe_action[mine] = controller.safe_action[mine]
        return u

    @property
    def plans(self) -> np.ndarray | None:
        """Each vehicle's own controller's plan (n, T+1, 3); constant acceleration where
        that controller makes none; None if none of them does."""
        own = {name: c.plans for name, c in self.controllers.items()
               if getattr(c, "plans", None) is not None}
        if not own or self._states is None:
            return None
        horizon = next(iter(own.values())).shape[1] - 1
        plans = constant_acceleration_plans(self._states, horizon, self.dt)
        for name, p in own.items():
            mine = self.owner == name
            plans[mine] = p[mine]
        return plans

    def desired_gap(self, states: VehicleStates, topology: Topology) -> np.ndarray:
        """The gap each controller aims at for its own followers [m]."""
        gap = np.asarray(topology.spacing, dtype=float).copy()
        for name, controller in self.controllers.items():
            policy = getattr(controller, "desired_gap", None)
            if policy is not None:
                mine = self.owner == name
                gap[mine] = policy(states, masked(topology, mine))[mine]
        return gap

    def stats(self) -> dict:
        out: dict = {}
        for controller in self.controllers.values():
            if hasattr(controller, "stats"):
                out.update(controller.stats())
        return out
