"""MAVLink mission item records: the exact MISSION_ITEM_INT fields, built once.

Every exporter (``formats/``) and every backend (pymavlink, MAVSDK) sends or
writes exactly these records; nobody else builds items. The numeric
constants are the MAVLink common dialect's, spelled out here so that the core
does not import pymavlink.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from enum import IntEnum
from typing import TYPE_CHECKING, cast

if TYPE_CHECKING:  # geo loads numpy and pymap3d: not needed to hold lists
    from mbpf_uav.geo import GeoOrigin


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
    NAV_LOITER_TURNS = 18
    NAV_LOITER_TIME = 19
    NAV_LOITER_TO_ALT = 31
    NAV_SPLINE_WAYPOINT = 82
    DO_JUMP = 177  # param1: the seq to jump to (in the vehicle's numbering), param2: repeats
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


@dataclass(frozen=True, kw_only=True)
class MissionLists:
    """The three lists a vehicle holds (mission, fence, rally), wherever they come from.

    The one type for them: a planned mission (``MissionPlan.lists``), a file
    read back (``formats.read_mission_file``) and what ``deliver`` uploads.

    Attributes
    ----------
    mission, fence, rally : tuple of MissionItemInt
        mission_type 0, 1 and 2 records, each numbered from seq 0.
    autopilot : str or None
        The autopilot ``mission`` is shaped for (``ardupilot``: home at seq 0;
        ``px4``: none); None: not known (a file that does not say).
    home : GeoOrigin or None
    source : str
        Where the lists came from (a file name), for messages.
    warnings : tuple of str
        What a reader ignored, one line each (shown to the user).
    """

    mission: tuple[MissionItemInt, ...] = ()
    fence: tuple[MissionItemInt, ...] = ()
    rally: tuple[MissionItemInt, ...] = ()
    autopilot: str | None = None
    home: GeoOrigin | None = None
    source: str = ""
    warnings: tuple[str, ...] = ()

    def mission_for(self, autopilot: str) -> tuple[MissionItemInt, ...]:
        """The mission shaped for ``autopilot`` (adds or drops ArduPilot's home item)."""
        from mbpf_uav.autopilots import profile_for
        from mbpf_uav.mission import shape_for

        return shape_for(self.mission, autopilot, _origin(self.home),
                         has_home=profile_for(self.autopilot).home_at_seq0)


def shift_jumps(items, delta: int) -> list[MissionItemInt]:
    """``items`` with every DO_JUMP's target (param1, a seq) moved by ``delta``.

    For a list that gains (+1) or loses (-1) ArduPilot's home item at seq 0:
    every item moves, so the seq a DO_JUMP names must move with it.
    """
    from dataclasses import replace

    return [replace(it, param1=float(int(it.param1) + delta)) if int(it.command) == Cmd.DO_JUMP else it
            for it in items]


def _origin(home: object) -> GeoOrigin | None:
    """``home`` as a GeoOrigin (a (lat, lon[, alt]) sequence is accepted)."""
    if home is None or hasattr(home, "lat_deg"):
        return home  # type: ignore[return-value]
    from mbpf_uav.geo import GeoOrigin

    h = tuple(cast("Iterable[float]", home))
    return GeoOrigin(lat_deg=float(h[0]), lon_deg=float(h[1]), alt_amsl_m=float(h[2]) if len(h) > 2 else 0.0)
