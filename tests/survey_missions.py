"""A survey an operator would plan in QGroundControl or Mission Planner, and a world whose obstacles block some legs.

Fourteen lawnmower lines 200 m long over a 200 m x 260 m area at 30 m, each with
its heading (CONDITION_YAW), the camera switched on (DO_SET_CAM_TRIGG_DIST,
DO_DIGICAM_CONTROL) and off; a gimbal pointed down (DO_MOUNT_CONTROL), a
speed (DO_CHANGE_SPEED), one DO_JUMP that flies lines 4-13 twice, RTL at the
end: 105 items after ArduPilot's home. The files are written the way the
ground stations write them (not with mbpf-uav's writers): a QGroundControl
``.plan`` (``doJumpId``, a DO_JUMP's param1 is its target's ``doJumpId``) and
a Mission Planner ``.waypoints`` (home on line 0, 8 decimals).
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import yaml

from mbpf_uav.geo import GeoOrigin, enu_to_geodetic

HOME = GeoOrigin(lat_deg=-35.363261, lon_deg=149.165230, alt_amsl_m=584.0)
ALT_M = 30.0
LINES = 14
NAV_WAYPOINT, NAV_TAKEOFF, RTL, DO_JUMP = 16, 22, 20, 177
CONDITION_YAW, DO_CHANGE_SPEED, DO_DIGICAM_CONTROL, DO_MOUNT_CONTROL, DO_SET_CAM_TRIGG_DIST = 115, 178, 203, 205, 206
POSITION_COMMANDS = (NAV_WAYPOINT, NAV_TAKEOFF)
JUMP_SEQ = 4.0 + 7 * 4  # ArduPilot seq (home is 0) of line 4's first item, after line 2's blocked leg

# (what, obstacle): each stands on one leg of the survey, more than the clearance from every waypoint
OBSTACLES = [
    {"type": "cylinder", "center": [70, 60], "radius_m": 4, "z_min_m": 0, "z_max_m": 50, "name": "mast"},  # line 2
    {"type": "cylinder", "center": [220, 110], "radius_m": 3, "z_min_m": 0, "z_max_m": 45, "name": "pylon"},  # 4 -> 5
    {"type": "box", "min": [160, 133, 0], "max": [175, 147, 45], "name": "barn"},  # line 6
    {"type": "sphere", "center": [170, 200, 30], "radius_m": 5, "name": "balloon"},  # line 9
]
BLOCKED_LEGS = 4


def line_points(i: int) -> list[tuple[float, float]]:
    """Start, middle and end of survey line i (ENU m): even lines fly east, odd ones west."""
    y = 20.0 + 20.0 * i
    xs = (20.0, 120.0, 220.0) if i % 2 == 0 else (220.0, 120.0, 20.0)
    return [(x, y) for x in xs]


def survey_items(*, px4: bool = False) -> list[dict]:
    """The mission body (no home), each item {command, frame, params (7; lat/lon/alt for positions)}.

    ``px4``: PX4 refuses CONDITION_YAW in a mission (MAV_MISSION_UNSUPPORTED, seen on the real one),
    so each line turns the gimbal's yaw instead (DO_MOUNT_CONTROL), one item for one: the same seqs.
    """
    def at(x: float, y: float, z: float = ALT_M) -> list[float]:
        lat, lon, _ = enu_to_geodetic(HOME, np.array([[x, y, z]]))
        return [round(float(lat[0]), 8), round(float(lon[0]), 8), z]

    def cmd(command: int, p1=0.0, p2=0.0, p3=0.0, p4=0.0) -> dict:
        return {"command": command, "frame": 2, "params": [p1, p2, p3, p4, 0.0, 0.0, 0.0]}

    def wp(x: float, y: float) -> dict:
        return {"command": NAV_WAYPOINT, "frame": 3, "params": [0.0, 0.0, 0.0, 0.0, *at(x, y)]}

    items = [{"command": NAV_TAKEOFF, "frame": 3, "params": [0.0, 0.0, 0.0, 0.0, *at(0.0, 0.0)]},
             cmd(DO_CHANGE_SPEED, 1.0, 8.0, -1.0),
             {**cmd(DO_MOUNT_CONTROL, -90.0), "params": [-90.0, 0.0, 0.0, 0.0, 0.0, 0.0, 2.0]}]  # p7: mount mode
    # 2 MAVLINK_TARGETING (ArduCopter stores mode 0 as 2, so a read-back of 0 would differ)
    for i in range(LINES):
        (x0, y0), (x1, y1), (x2, y2) = line_points(i)
        heading = 90.0 if i % 2 == 0 else 270.0
        turn = ({**cmd(DO_MOUNT_CONTROL, -90.0, 0.0, heading), "params": [-90.0, 0.0, heading, 0.0, 0.0, 0.0, 2.0]}
                if px4 else cmd(CONDITION_YAW, heading, 20.0, 1.0, 0.0))
        items += [turn, wp(x0, y0),
                  cmd(DO_SET_CAM_TRIGG_DIST, 15.0, 0.0, 1.0), cmd(DO_DIGICAM_CONTROL),
                  wp(x1, y1), wp(x2, y2), cmd(DO_SET_CAM_TRIGG_DIST, 0.0)]
    items += [cmd(DO_JUMP, JUMP_SEQ, 1.0),  # line 4's CONDITION_YAW: fly lines 4 to 13 once more
              cmd(DO_CHANGE_SPEED, 1.0, 10.0, -1.0), cmd(RTL)]
    return items


def jump_target_index(items: list[dict]) -> int:
    """The index in ``items`` of the DO_JUMP's target (its param1 is an ArduPilot seq: index + 1)."""
    jump = next(it for it in items if it["command"] == DO_JUMP)
    return int(jump["params"][0]) - 1


def write_qgc_plan(path: Path, items: list[dict], *, firmware: str = "ardupilot") -> Path:
    """A QGroundControl plan file of ``items`` (firmwareType 3 ArduPilot or 12 PX4), as QGC 4 saves it."""
    out = []
    for k, it in enumerate(items):
        params = list(it["params"])
        if it["command"] == DO_JUMP:
            params[0] = float(int(params[0]))  # ArduPilot seq == QGroundControl's doJumpId (home is 0)
        entry = {"autoContinue": True, "command": it["command"], "doJumpId": k + 1, "frame": it["frame"],
                 "params": params, "type": "SimpleItem"}
        if it["command"] in POSITION_COMMANDS:
            entry.update(AMSLAltAboveTerrain=None, Altitude=params[6], AltitudeMode=1)
        out.append(entry)
    doc = {"fileType": "Plan", "geoFence": {"circles": [], "polygons": [], "version": 2},
           "groundStation": "QGroundControl",
           "mission": {"cruiseSpeed": 15, "firmwareType": 3 if firmware == "ardupilot" else 12,
                       "globalPlanAltitudeMode": 1, "hoverSpeed": 8, "items": out,
                       "plannedHomePosition": [HOME.lat_deg, HOME.lon_deg, HOME.alt_amsl_m],
                       "vehicleType": 2, "version": 2},
           "rallyPoints": {"points": [], "version": 2}, "version": 1}
    path.write_text(json.dumps(doc, indent=4))
    return path


def write_mp_waypoints(path: Path, items: list[dict]) -> Path:
    """A Mission Planner ``.waypoints`` of ``items``: home on line 0 (AMSL), then one line per item."""
    rows = ["QGC WPL 110", "\t".join(["0", "1", "0", "16", "0", "0", "0", "0", f"{HOME.lat_deg:.8f}",
                                      f"{HOME.lon_deg:.8f}", f"{HOME.alt_amsl_m:.6f}", "1"])]
    for k, it in enumerate(items, start=1):
        p = it["params"]
        rows.append("\t".join([str(k), "0", str(it["frame"]), str(it["command"]),
                               *(f"{v:.8f}" for v in p[:4]), f"{p[4]:.8f}", f"{p[5]:.8f}", f"{p[6]:.6f}", "1"]))
    path.write_text("\r\n".join(rows) + "\r\n")  # Mission Planner writes CRLF
    return path


def write_world(path: Path, *, obstacles=None, clearance_m: float = 2.0, vehicle: dict | None = None,
                extra: dict | None = None) -> Path:
    """A world file: the survey's home, bounds that cover it, the obstacles; no start or goal."""
    data = {"name": "survey-world", "home": {"lat_deg": HOME.lat_deg, "lon_deg": HOME.lon_deg,
                                             "alt_amsl_m": HOME.alt_amsl_m},
            "bounds": {"min": [-30, -30, 0], "max": [260, 320, 80]}, "clearance_m": clearance_m,
            "obstacles": OBSTACLES if obstacles is None else obstacles,
            "vehicle": {"acceptance_radius_m": 2.0, **(vehicle or {})}}
    data.update(extra or {})
    path.write_text(yaml.safe_dump(data, sort_keys=False))
    return path
