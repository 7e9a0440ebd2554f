"""MAVLink mission item records: the exact MISSION_ITEM_INT fields, built once.

Every exporter (``formats/``) and every backend (pymavlink, MAVSDK) sends or
writes exactly these records; nobody else builds items. The numeric
constants are the MAVLink common dialect's, spelled out here so that the core
does not import pymavlink.
"""

from __future__ import annotations

from dataclasses import dataclass
from enum import IntEnum


class Frame(IntEnum):
    GLOBAL = 0  # AMSL, float lat/lon (what ArduPilot reads back for 5)
    LOCAL_NED = 1
    MISSION = 2  # no position: DO_/CONDITION_ items and RTL (what PX4 requires, QGroundControl sends)
    GLOBAL_RELATIVE_ALT = 3  # what ArduPilot reads back for 6
    GLOBAL_INT = 5
    GLOBAL_RELATIVE_ALT_INT = 6
    GLOBAL_TERRAIN_ALT = 10
    GLOBAL_TERRAIN_ALT_INT = 11


class Cmd(IntEnum):
    NAV_WAYPOINT = 16
    NAV_LOITER_UNLIM = 17
    NAV_RETURN_TO_LAUNCH = 20
    NAV_LAND = 21
    NAV_TAKEOFF = 22
    DO_CHANGE_SPEED = 178
    NAV_FENCE_POLYGON_VERTEX_INCLUSION = 5001
    NAV_FENCE_POLYGON_VERTEX_EXCLUSION = 5002
    NAV_FENCE_CIRCLE_INCLUSION = 5003
    NAV_FENCE_CIRCLE_EXCLUSION = 5004
    NAV_RALLY_POINT = 5100


class MissionType(IntEnum):
    MISSION = 0
    FENCE = 1
    RALLY = 2


@dataclass(frozen=True, kw_only=True)
class MissionItemInt:
    """One MISSION_ITEM_INT, field for field (lat/lon as degE7 integers, z in metres)."""

    seq: int
    frame: int
    command: int
    current: int = 0
    autocontinue: int = 1
    param1: float = 0.0
    param2: float = 0.0
    param3: float = 0.0
    param4: float = 0.0
    x: int = 0  # latitude, degE7
    y: int = 0  # longitude, degE7
    z: float = 0.0  # altitude, metres in the frame's reference
    mission_type: int = MissionType.MISSION

    @property
    def lat_deg(self) -> float:
        return self.x / 1e7

    @property
    def lon_deg(self) -> float:
        return self.y / 1e7
