"""Write the SUMO route file that inserts the platoons at t = 0."""

from __future__ import annotations

import xml.etree.ElementTree as ET
from pathlib import Path

from ..config import ScenarioConfig
from ..platoon import Roster

VEHICLE_TYPE = "cav"
ROUTE = "platoon_route"


def write_routes(path: Path, config: ScenarioConfig, roster: Roster) -> Path:
    """One vType, one route, one vehicle per roster entry, all departing at t = 0.

    ``insertionChecks="none"``: the platoons start at their configured spacing,
    closer than SUMO's own car-following model would insert them.
    """
    v = config.vehicle
    root = ET.Element("routes")
    ET.SubElement(root, "vType", id=VEHICLE_TYPE, length=str(v.length_m), width=str(v.width_m),
                  minGap=str(v.min_gap_m), maxSpeed=str(v.max_speed_mps),
                  accel=str(v.a_max_mps2), decel=str(-v.a_min_mps2),
                  emergencyDecel=str(max(9.0, -v.a_min_mps2)), speedFactor="1", speedDev="0",
                  sigma="0", color="0,120,255")
    ET.SubElement(root, "route", id=ROUTE, edges=" ".join(config.network.route))
    for i, vid in enumerate(roster.ids):
        ET.SubElement(root, "vehicle", id=vid, type=VEHICLE_TYPE, route=ROUTE, depart="0",
                      departLane=str(roster.depart_lane[i]), departPos=str(roster.depart_pos[i]),
                      departSpeed=str(roster.depart_speed[i]), insertionChecks="none")
    ET.indent(root)
    ET.ElementTree(root).write(path, encoding="utf-8", xml_declaration=True)
    return path
