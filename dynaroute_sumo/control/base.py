"""The controller interface every follower controller implements."""

from __future__ import annotations

from typing import Protocol

import numpy as np

from ..platoon import Topology
from ..states import VehicleStates


class Controller(Protocol):
    """Maps the current states to commanded accelerations.

    ``step`` returns one commanded acceleration u per roster vehicle [m/s^2];
    entries of profile-driven vehicles (``topology.profile_driven``) are
    ignored by the loop. A controller may keep its own memory between steps
    but never writes into ``states`` or ``topology``.
    """

    name: str

    def step(self, states: VehicleStates, topology: Topology) -> np.ndarray: ...
