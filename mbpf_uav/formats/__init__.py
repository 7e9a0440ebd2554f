"""Mission files: write and read back QGroundControl ``.plan`` and QGC WPL 110 ``.waypoints``;
write GeoJSON and CSV for maps and spreadsheets.

Every writer takes the records of ``mission.py`` (``MissionItemInt``) and
every reader gives them back (:class:`~mbpf_uav.items.MissionLists`): a round trip write -> read
is identical. Files carry the frame numbers ground stations write and
ArduPilot reads back (3 relative, 0 AMSL, 10 terrain); the records carry the
``_INT`` frames (6, 5, 11) that MISSION_ITEM_INT is sent with, and readers
map one to the other (``FILE_FRAME`` / ``RECORD_FRAME``).

Files are written through :mod:`mbpf_uav.files`: atomically (temporary file in
the same directory, fsync, rename), and an existing file is replaced only with
``force=True``.
Readers raise ``FormatError`` naming the file and the line or item.
"""

from __future__ import annotations

import math
from pathlib import Path

from mbpf_uav.errors import FormatError
from mbpf_uav.geo import deg_to_e7
from mbpf_uav.items import Cmd, Frame, MissionLists

# record (MISSION_ITEM_INT) frame -> file frame, and back. 2 is MAV_FRAME_MISSION (no position).
FILE_FRAME: dict[int, int] = {Frame.GLOBAL_INT: Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT,
                              Frame.GLOBAL_TERRAIN_ALT_INT: Frame.GLOBAL_TERRAIN_ALT}
RECORD_FRAME = {0: 5, 2: 2, 3: 6, 5: 5, 6: 6, 10: 11, 11: 11}
NAN_PARAM4_OK = frozenset({Cmd.NAV_WAYPOINT, Cmd.NAV_LAND, Cmd.NAV_TAKEOFF})  # ArduPilot's only NaN


# What every reader returns: the one lists type (kept under this name for callers of the readers).
LoadedMission = MissionLists


def file_frame(frame: int) -> int:
    """The frame number a file carries for a record's frame."""
    return int(FILE_FRAME.get(frame, frame))


def record_frame(frame: int, where: str) -> int:
    """The record frame for a file's frame; FormatError for frames a mission cannot use."""
    if frame not in RECORD_FRAME:
        known = ", ".join(str(f) for f in sorted(RECORD_FRAME))
        raise FormatError(f"{where}: unknown frame {frame} (missions use global frames: {known})")
    return RECORD_FRAME[frame]


def check_command(command: int, where: str) -> int:
    """``command`` if a mission list may hold it (any MAV_CMD of the common dialect but fence/rally)."""
    from mbpf_uav.formats import mavcmd

    if not mavcmd.is_known(command):
        raise FormatError(f"{where}: unknown command {command} (not a MAV_CMD of the MAVLink common dialect)")
    if not mavcmd.is_mission_command(command):
        raise FormatError(f"{where}: command {command} {mavcmd.name(command)} is a fence or rally item,"
                          " not a mission item")
    return int(command)


def check_params(command: int, params, where: str) -> None:
    """NaN only in param4 of NAV_WAYPOINT/NAV_LAND/NAV_TAKEOFF (what ArduPilot accepts); inf never."""
    for k, v in enumerate(params, start=1):
        if math.isnan(v):
            if k == 4 and command in NAN_PARAM4_OK:
                continue
            raise FormatError(f"{where}: param{k} is NaN (only param4 of NAV_WAYPOINT, NAV_LAND and "
                              "NAV_TAKEOFF may be NaN)")
        if math.isinf(v):
            raise FormatError(f"{where}: param{k} is infinite ({v})")


def check_position(lat: float, lon: float, alt: float, where: str) -> None:
    if not math.isfinite(lat) or not -90.0 <= lat <= 90.0:
        raise FormatError(f"{where}: latitude {lat} out of range [-90, 90]")
    if not math.isfinite(lon) or not -180.0 <= lon <= 180.0:
        raise FormatError(f"{where}: longitude {lon} out of range [-180, 180]")
    if not math.isfinite(alt):
        raise FormatError(f"{where}: altitude {alt} is not finite")


def item_xy(command: int, p5: float, p6: float, where: str) -> tuple[int, int]:
    """MISSION_ITEM_INT's ``x, y`` for a file's param5 and param6.

    Latitude and longitude in degE7 for a command with a position; for one
    without, the plain numbers (DO_DIGICAM_CONTROL's shoot command, ...), as
    QGroundControl sends them and ArduPilot stores them: the fields are
    int32, so a fraction is refused rather than cut.
    """
    if has_position(command):
        return deg_to_e7(p5), deg_to_e7(p6)
    out = []
    for k, v in ((5, p5), (6, p6)):
        if not (math.isfinite(v) and float(v).is_integer() and -2**31 <= v < 2**31):
            raise FormatError(f"{where}: param{k} of {command_name(command)} must be a whole number (got {v}):"
                              " MISSION_ITEM_INT carries it as a 32-bit integer")
        out.append(int(v))
    return out[0], out[1]


def file_params_5_6(command: int, x: int, y: int) -> tuple[float, float]:
    """The file's param5 and param6 for ``x, y`` (:func:`item_xy` the other way)."""
    if has_position(command):
        return x / 1e7, y / 1e7
    return float(x), float(y)


def has_position(command: int) -> bool:
    """Params 5-7 of ``command`` are latitude, longitude, altitude (the dialect's ``hasLocation``)."""
    from mbpf_uav.formats import mavcmd

    return mavcmd.has_location(command)


def command_name(command: int) -> str:
    """The dialect's name of ``command`` without ``MAV_CMD_`` (the number when it has none)."""
    from mbpf_uav.formats import mavcmd

    return mavcmd.name(command)


def atomic_write_text(path, text: str, *, force: bool) -> Path:
    """Write ``text`` to ``path`` atomically, never over an existing file without ``force``.

    See :mod:`mbpf_uav.files`; raises FormatError naming the file.
    """
    from mbpf_uav.files import write_file

    return write_file(path, text, force=force)


def read_text(path) -> tuple[str, str]:
    """(source name, text) of a file; FormatError naming it when it cannot be read."""
    p = Path(path)
    try:
        return str(p), p.read_text(encoding="utf-8-sig")
    except FileNotFoundError:
        raise FormatError(f"{p}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise FormatError(f"{p}: cannot read ({exc})") from None


def read_mission_file(path) -> LoadedMission:
    """Read a ``.plan`` or ``.waypoints`` (also Mission Planner's ``.txt``) file."""
    suffix = Path(path).suffix.lower()
    if suffix == ".plan":
        return read_plan(path)
    if suffix in (".waypoints", ".txt"):
        return read_waypoints(path)
    raise FormatError(f"{path}: unknown mission file type {suffix or '(none)'!r} (expected .plan or .waypoints)")


# The writers and readers, imported after the shared helpers above that they use.
from mbpf_uav.formats.csv import read_csv, write_csv  # noqa: E402
from mbpf_uav.formats.geojson import geojson_text, write_geojson  # noqa: E402
from mbpf_uav.formats.qgc_plan import plan_text, read_plan, write_plan, write_plan_items  # noqa: E402
from mbpf_uav.formats.wpl import (  # noqa: E402
    read_waypoints,
    waypoints_text,
    write_waypoints,
    write_waypoints_items,
)

__all__ = [
    "LoadedMission", "MissionLists", "atomic_write_text", "geojson_text", "plan_text", "read_csv", "read_mission_file",
    "read_plan", "read_waypoints", "waypoints_text", "write_csv", "write_geojson", "write_plan",
    "write_plan_items", "write_waypoints", "write_waypoints_items",
]
