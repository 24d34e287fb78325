"""Who is who: the roster of platoon vehicles, the control topology, and gaps."""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import numpy as np

from dynaroute_sumo.config import ScenarioConfig, platoon_vehicle

NO_VEHICLE = -1


@dataclass(frozen=True)
class Topology:
    """Information flow of the controllers at one step (indices into the roster).

    A vehicle whose ``predecessor`` is NO_VEHICLE drives the leader profile.
    """

    predecessor: np.ndarray  # index of the vehicle it follows, or NO_VEHICLE
    leader: np.ndarray  # index of the leader whose data it uses, or NO_VEHICLE
    spacing: np.ndarray  # desired bumper-to-bumper spacing d_i to the predecessor [m]
    changing_lane: np.ndarray | None = None  # True while a lane change is under way

    def __post_init__(self) -> None:
        if self.changing_lane is None:
            object.__setattr__(self, "changing_lane", np.zeros(len(self.predecessor), bool))

    def with_predecessor(self, i: int, predecessor: int, leader: int) -> Topology:
        """A copy in which vehicle ``i`` follows ``predecessor`` and listens to ``leader``."""
        pred, lead = self.predecessor.copy(), self.leader.copy()
        pred[i], lead[i] = predecessor, leader
        return dataclasses.replace(self, predecessor=pred, leader=lead)

    def with_changing_lane(self, mask: np.ndarray) -> Topology:
        """A copy in which the vehicles in ``mask`` are changing lanes."""
        return dataclasses.replace(self, changing_lane=np.asarray(mask, dtype=bool))

    @property
    def profile_driven(self) -> np.ndarray:
        """Mask of the vehicles that drive the leader profile."""
        return self.predecessor == NO_VEHICLE


@dataclass(frozen=True)
class Roster:
    """The platoon vehicles in a fixed order: each platoon's leader, then its followers."""

    ids: tuple[str, ...]
    platoon: np.ndarray  # platoon id per vehicle
    index: np.ndarray  # 0 for the leader, k for the k-th follower
    depart_pos: np.ndarray  # front bumper at t = 0 along the route [m]
    depart_lane: np.ndarray
    depart_speed: np.ndarray  # [m/s]
    topology: Topology  # the platoons as configured (before any manoeuvre)

    @classmethod
    def from_config(cls, config: ScenarioConfig) -> Roster:
        ids, platoon, index, pos, lane, speed, pred, lead, spacing = ([] for _ in range(9))
        for pid, p in config.platoons.items():
            pitch = platoon_vehicle(config, pid).length_m
            first = len(ids)
            for k in range(p.n_followers + 1):
                ids.append(f"{pid}.{k}")
                platoon.append(pid)
                index.append(k)
                pos.append(p.leader_position_m - k * (pitch + p.spacing_m))
                lane.append(p.lane)
                speed.append(p.initial_speed_mps)
                pred.append(NO_VEHICLE if k == 0 else len(ids) - 2)
                lead.append(NO_VEHICLE if k == 0 else first)
                spacing.append(p.spacing_m)
        topology = Topology(np.array(pred), np.array(lead), np.array(spacing, dtype=float))
        return cls(tuple(ids), np.array(platoon), np.array(index), np.array(pos, dtype=float),
                   np.array(lane), np.array(speed, dtype=float), topology)

    @property
    def role(self) -> np.ndarray:
        """'leader' or 'follower' per vehicle, by position in its platoon."""
        return np.where(self.index == 0, "leader", "follower")

    def members(self, platoon_id: str) -> np.ndarray:
        """Roster indices of a platoon, leader first."""
        return np.flatnonzero(self.platoon == platoon_id)


@dataclass(frozen=True)
class VehicleModels:
    """Each roster vehicle's own model (``platoon_vehicle``): arrays over the roster, the
    same attribute names as ``VehicleConfig`` so a controller reads either."""

    length_m: np.ndarray  # [m]
    width_m: np.ndarray  # [m]
    min_gap_m: np.ndarray  # [m]
    max_speed_mps: np.ndarray  # [m/s]
    a_min_mps2: np.ndarray  # [m/s^2]
    a_max_mps2: np.ndarray  # [m/s^2]
    actuator_lag_s: np.ndarray  # [s]

    @classmethod
    def from_config(cls, config: ScenarioConfig) -> VehicleModels:
        rows = [platoon_vehicle(config, pid) for pid, p in config.platoons.items()
                for _ in range(p.n_followers + 1)]
        return cls(**{f.name: np.array([getattr(r, f.name) for r in rows], dtype=float)
                      for f in dataclasses.fields(cls)})

    @classmethod
    def uniform(cls, vehicle, n: int) -> VehicleModels:
        """``n`` vehicles of the one model ``vehicle`` (a VehicleConfig)."""
        return cls(**{f.name: np.full(n, float(getattr(vehicle, f.name)))
                      for f in dataclasses.fields(cls)})


def _per_vehicle(length, shape: tuple) -> np.ndarray:
    """``length`` as one value per vehicle: the array itself when it already is (the
    loop's case), else broadcast."""
    length = np.asarray(length, dtype=float)
    return length if length.shape == shape else np.broadcast_to(length, shape)


def gap_to_predecessor(s: np.ndarray, predecessor: np.ndarray, length) -> np.ndarray:
    """Bumper-to-bumper gap to the controller's predecessor along the route [m].

    ``s`` are front-bumper positions [m], ``length`` the vehicle length [m], one for all
    or one per vehicle (the predecessor's counts); NaN where there is no predecessor.
    """
    has = predecessor != NO_VEHICLE
    length = _per_vehicle(length, s.shape)
    gap = np.full(s.shape, np.nan)
    gap[has] = s[predecessor[has]] - length[predecessor[has]] - s[has]
    return gap


def same_lane_gap(s: np.ndarray, lane: np.ndarray, length) -> np.ndarray:
    """Bumper-to-bumper gap to the nearest vehicle ahead in the same lane [m].

    The physical gap a collision would close; NaN for the first vehicle of a lane.
    ``length``: one for all or one per vehicle (the one ahead counts).
    """
    order = np.lexsort((s, lane))
    s_sorted, lane_sorted = s[order], lane[order]
    length_sorted = _per_vehicle(length, s.shape)[order]
    gap_sorted = np.full(s.shape, np.nan)
    same = lane_sorted[1:] == lane_sorted[:-1]
    gap_sorted[:-1][same] = (s_sorted[1:] - length_sorted[1:] - s_sorted[:-1])[same]
    gap = np.empty_like(gap_sorted)
    gap[order] = gap_sorted
    return gap
