"""QGC WPL 110 ``.waypoints`` files (Mission Planner, MAVProxy, QGroundControl).

Format: the header line ``QGC WPL 110``, then one line per item with 12
tab-separated fields: index, current, frame, command, param1..param4,
latitude (deg), longitude (deg), altitude (m), autocontinue. ArduPilot's
convention puts home on line 0 (frame 0, AMSL altitude; Mission Planner marks
it ``current = 1``). The file holds the mission only: no fence, no rally.

We write latitude and longitude with 7 decimals straight from the degE7
integers (exact; pymavlink's own writer keeps only 6, about 11 cm), the other
numbers as the shortest text that reads back to the same float, and the
record frames as the file frames (6 -> 3, 5 -> 0). A PX4 mission has no home
line; a file whose line 0 is a NAV_WAYPOINT in frame 0 is read as
ArduPilot-shaped with that home.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mbpf_uav.errors import FormatError
from mbpf_uav.formats import (
    LoadedMission,
    atomic_write_text,
    check_command,
    check_params,
    check_position,
    file_frame,
    is_fence_command,
    read_text,
    record_frame,
)
from mbpf_uav.geo import GeoOrigin, deg_to_e7
from mbpf_uav.items import Cmd, MissionItemInt

HEADER = "QGC WPL 110"
_FIELDS = ("index", "current", "frame", "command", "param1", "param2", "param3", "param4",
           "latitude", "longitude", "altitude", "autocontinue")


def _num(v: float) -> str:
    v = float(v)
    if math.isnan(v):
        return "NaN"
    return repr(v)


def _deg(e7: int) -> str:
    """degE7 integer -> exact decimal degrees with 7 decimals."""
    sign = "-" if e7 < 0 else ""
    whole, frac = divmod(abs(int(e7)), 10_000_000)
    return f"{sign}{whole}.{frac:07d}"


def waypoints_text(mission: Sequence[MissionItemInt]) -> str:
    """The file's text for a mission list (as shaped: ArduPilot's home item is line 0)."""
    lines = [HEADER]
    for it in mission:
        fields = [str(int(it.seq)), str(int(it.current)), str(file_frame(it.frame)), str(int(it.command)),
                  _num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                  _deg(it.x), _deg(it.y), _num(it.z), str(int(it.autocontinue))]
        lines.append("\t".join(fields))
    return "\r\n".join(lines) + "\r\n"  # Mission Planner writes CRLF; every reader accepts it


def write_waypoints(plan, path, *, force: bool = False):
    """Write a MissionPlan's mission as ``.waypoints`` (atomically)."""
    return atomic_write_text(path, waypoints_text(plan.mission), force=force)


def write_waypoints_items(path, *, mission, fence=(), rally=(), autopilot=None, force: bool = False):
    """Write records (e.g. read back from a vehicle); fence and rally cannot be stored in this format."""
    return atomic_write_text(path, waypoints_text(mission), force=force)


def _int(text: str, name: str, where: str) -> int:
    try:
        return int(text.strip())
    except ValueError:
        raise FormatError(f"{where}: {name} must be a whole number (got {text!r})") from None


def _float(text: str, name: str, where: str) -> float:
    try:
        return float(text.strip())
    except ValueError:
        raise FormatError(f"{where}: {name} must be a number (got {text!r})") from None


def read_waypoints(path) -> LoadedMission:
    """Read a QGC WPL 110 file; FormatError names the file and line."""
    source, text = read_text(path)
    lines = text.splitlines()
    if not lines or lines[0].strip() != HEADER:
        got = lines[0].strip() if lines else ""
        raise FormatError(f"{source}: line 1: expected the header {HEADER!r} (got {got!r})")
    items: list[MissionItemInt] = []
    home: GeoOrigin | None = None
    current_line: int | None = None
    for n, raw in enumerate(lines[1:], start=2):
        line = raw.rstrip(" \r\n")
        if not line.strip():
            continue
        where = f"{source}: line {n}"
        parts = line.split("\t")
        if len(parts) != len(_FIELDS):
            raise FormatError(f"{where}: expected {len(_FIELDS)} tab-separated fields, got {len(parts)}")
        index = _int(parts[0], "index", where)
        if index != len(items):
            raise FormatError(f"{where}: index {index} out of order (expected {len(items)})")
        current = _int(parts[1], "current", where)
        if current not in (0, 1):
            raise FormatError(f"{where}: current must be 0 or 1 (got {current})")
        if current == 1:
            if current_line is not None:
                raise FormatError(f"{where}: a second item marked current (the first is on line {current_line})")
            current_line = n
        frame_in = _int(parts[2], "frame", where)
        command = check_command(_int(parts[3], "command", where), where)
        if is_fence_command(command) or command == Cmd.NAV_RALLY_POINT:
            raise FormatError(f"{where}: command {command} is a fence or rally item; .waypoints holds missions only")
        frame = record_frame(frame_in, where)
        params = [_float(parts[4 + k], f"param{k + 1}", where) for k in range(4)]
        check_params(command, params, where)
        lat, lon, alt = (_float(parts[8 + k], _FIELDS[8 + k], where) for k in range(3))
        check_position(lat, lon, alt, where)  # positionless items carry 0, 0: also in range
        autocontinue = _int(parts[11], "autocontinue", where)
        if autocontinue not in (0, 1):
            raise FormatError(f"{where}: autocontinue must be 0 or 1 (got {autocontinue})")
        if index == 0 and command == Cmd.NAV_WAYPOINT and frame_in == 0:
            home = GeoOrigin(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt)
        items.append(MissionItemInt(seq=index, frame=frame, command=command, current=current,
                                    autocontinue=autocontinue, param1=params[0], param2=params[1],
                                    param3=params[2], param4=params[3], x=deg_to_e7(lat), y=deg_to_e7(lon),
                                    z=alt))
    return LoadedMission(mission=tuple(items), autopilot="ardupilot" if home is not None else None, home=home,
                         source=source)
