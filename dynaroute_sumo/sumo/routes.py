"""Write the SUMO route file that inserts the platoons at t = 0."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from dynaroute_sumo.config import ScenarioConfig, VehicleConfig, platoon_vehicle, scale_layout
from dynaroute_sumo.vehicles.platoon import Roster

VEHICLE_TYPE = "cav"
BACKGROUND_TYPE = "background"
ROUTE = "platoon_route"
BACKGROUND_PREFIX = "bg."
LEADER_TRAFFIC_TYPE = "leader_traffic"


def leader_traffic_departures(config: ScenarioConfig, roster: Roster
                              ) -> list[tuple[str, int, float, float]]:
    """(id, lane, position, speed) of the traffic ahead of each leader (``leader.mode =
    "traffic"``), front vehicle first: ``leader.traffic.vehicles`` per platoon in its
    lane, ``headway_m`` apart front to front, at the platoon's initial speed. Their ids
    start with the background prefix: they are background traffic (and beacon)."""
    if config.leader.mode != "traffic":
        return []
    tr = config.leader.traffic
    out = []
    for pid, p in config.platoons.items():
        for k in range(tr.vehicles):
            pos = p.leader_position_m + (tr.vehicles - k) * tr.headway_m
            out.append((leader_traffic_id(pid, k), p.lane, pos, p.initial_speed_mps))
    return out


def leader_traffic_id(platoon: str, k: int) -> str:
    """Id of the k-th vehicle (0 = the front one) ahead of ``platoon``'s leader."""
    return f"{BACKGROUND_PREFIX}lead.{platoon}.{k}"


def background_departures(config: ScenarioConfig, roster: Roster) -> list[tuple[str, int, float,
                                                                                 float]]:
    """(id, lane, position, speed) of every background vehicle at t = 0.

    Per lane: ``traffic.behind`` vehicles queued behind the rearmost platoon
    vehicle and ``traffic.ahead`` ahead of the foremost leader, each group
    ``traffic.clearance_m`` away from the platoons and ``traffic.headway_m``
    (``headway_ahead_m``) apart; positions before the start of the road are
    dropped. SUMO inserts them only where its car-following model finds the
    gap safe, so headways must suit their speeds. A scale scenario
    (``traffic.vehicles`` > 0) takes them from ``config.scale_layout`` instead.
    """
    tr, length = config.traffic, config.vehicle.length_m
    if tr.vehicles:  # a scale scenario: the layout places them, at the platoons' speed
        speed = next(iter(config.platoons.values())).initial_speed_mps
        return [(f"{BACKGROUND_PREFIX}{lane}.s{k}", lane, pos, speed)
                for k, (lane, pos) in enumerate(scale_layout(config).background)]
    rear = float(roster.depart_pos.min()) - length
    front = float(roster.depart_pos.max())
    out = []
    for lane in range(config.network.lanes):
        for k in range(tr.behind):
            pos = rear - tr.clearance_m - k * tr.headway_m
            if pos >= length:
                out.append((f"{BACKGROUND_PREFIX}{lane}.b{k}", lane, pos, tr.speed_behind_mps))
        for k in range(tr.ahead):
            pos = front + tr.clearance_m + length + k * tr.headway_ahead_m
            out.append((f"{BACKGROUND_PREFIX}{lane}.a{k}", lane, pos, tr.speed_ahead_mps))
    return out


def _vtype(root: ET.Element, type_id: str, v: VehicleConfig) -> None:
    """A platoon vType: our commands drive it, so no SUMO randomness (sigma 0)."""
    ET.SubElement(root, "vType", id=type_id, length=str(v.length_m), width=str(v.width_m),
                  minGap=str(v.min_gap_m), maxSpeed=str(v.max_speed_mps),
                  accel=str(v.a_max_mps2), decel=str(-v.a_min_mps2),
                  emergencyDecel=str(-v.a_min_mps2), speedFactor="1", speedDev="0",
                  sigma="0", color="0,120,255")


def write_routes(path: Path, config: ScenarioConfig, roster: Roster) -> Path:
    """One vType, one route, one vehicle per roster entry, all departing at t = 0.

    ``insertionChecks="none"``: the platoons start at their configured spacing,
    closer than SUMO's own car-following model would insert them.
    """
    v = config.vehicle
    root = ET.Element("routes")
    # One vType per vehicle model: [vehicle]'s, and one per platoon with its own.
    types = {}
    for pid in config.platoons:
        model = platoon_vehicle(config, pid)
        types[pid] = VEHICLE_TYPE if model == v else f"{VEHICLE_TYPE}.{pid}"
        if model != v:
            _vtype(root, types[pid], model)
    _vtype(root, VEHICLE_TYPE, v)
    ET.SubElement(root, "vType", id=BACKGROUND_TYPE, length=str(v.length_m),
                  width=str(v.width_m), maxSpeed=str(config.traffic.speed_ahead_mps),
                  speedFactor="1", speedDev="0", color="160,160,160")
    if config.leader.mode == "traffic":
        # SUMO's Krauss model drives the traffic ahead of the leaders (no dawdling), with
        # the platoon vehicles' braking limits.
        ET.SubElement(root, "vType", id=LEADER_TRAFFIC_TYPE, length=str(v.length_m),
                      width=str(v.width_m), minGap=str(v.min_gap_m),
                      maxSpeed=str(v.max_speed_mps), accel=str(v.a_max_mps2),
                      decel=str(-v.a_min_mps2), emergencyDecel=str(-v.a_min_mps2),
                      speedFactor="1", speedDev="0", sigma="0", color="200,120,0")
    ET.SubElement(root, "route", id=ROUTE, edges=" ".join(config.network.route))
    for i, vid in enumerate(roster.ids):
        ET.SubElement(root, "vehicle", id=vid, type=types[roster.platoon[i]], route=ROUTE,
                      depart="0",
                      departLane=str(roster.depart_lane[i]), departPos=str(roster.depart_pos[i]),
                      departSpeed=str(roster.depart_speed[i]), insertionChecks="none")
    for vid, lane, pos, speed in leader_traffic_departures(config, roster):
        ET.SubElement(root, "vehicle", id=vid, type=LEADER_TRAFFIC_TYPE, route=ROUTE,
                      depart="0", departLane=str(lane), departPos=f"{pos:.2f}",
                      departSpeed=f"{speed:.2f}", insertionChecks="none")
    # SUMO wants vehicles sorted by departure; all leave at t = 0, the platoons first.
    for vid, lane, pos, speed in background_departures(config, roster):
        ET.SubElement(root, "vehicle", id=vid, type=BACKGROUND_TYPE, route=ROUTE, depart="0",
                      departLane=str(lane), departPos=f"{pos:.2f}", departSpeed=f"{speed:.2f}")
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
