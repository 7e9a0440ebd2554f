"""QGC WPL 110 ``.waypoints`` files (Mission Planner, MAVProxy, QGroundControl).

Format: the header line ``QGC WPL 110``, then one line per item with 12
fields: index, current, frame, command, param1..param4, latitude (deg),
longitude (deg), altitude (m), autocontinue. Line 0 is the planned home
(frame 0, AMSL altitude; Mission Planner marks it ``current = 1``): Mission
Planner and QGroundControl's text loader take line 0 as home whatever it
holds, so we always write one, for PX4 missions too (PX4 has no home item:
the upload drops it again). The file holds the mission only: no fence, no
rally.

Writing: tab-separated, LF line ends (MAVSDK 4.1's importer fails on CRLF;
Mission Planner, QGroundControl and pymavlink read LF), latitude and
longitude with 7 decimals straight from the degE7 integers (exact;
pymavlink's own writer keeps only 6, about 11 cm), the other numbers as the
shortest text that reads back to the same float, and the record frames as
the file frames (6 -> 3, 5 -> 0).

Reading is as lenient as pymavlink's ``mavwp`` and Mission Planner's
``WaypointFile``: fields separated by any whitespace, ``#`` comment lines and
blank lines skipped, CRLF or LF, a home line 0 with command 0 (Mission
Planner's old files) or 16 in frame 0, marked current or not. A file whose
line 0 is anything else (e.g. a NAV_TAKEOFF in frame 3, as PX4 files of
earlier mbpf-uav versions) has no home line: that line is a mission item.
Every command of the MAVLink common dialect passes through unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Sequence

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import FormatError
from mbpf_uav.formats import (
    atomic_write_text,
    check_command,
    check_params,
    check_position,
    file_frame,
    file_params_5_6,
    has_position,
    item_xy,
    read_text,
    record_frame,
)
from mbpf_uav.geo import GeoOrigin
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionLists

HEADER = "QGC WPL 110"
_FIELDS = ("index", "current", "frame", "command", "param1", "param2", "param3", "param4",
           "latitude", "longitude", "altitude", "autocontinue")


def _num(v: float) -> str:
    v = float(v)
    if math.isnan(v):
        return "NaN"
    return repr(v)


def _params_5_6(it: MissionItemInt) -> list[str]:
    """Columns 9 and 10: latitude and longitude (7 decimals), or the plain numbers of a command without a position."""
    if has_position(it.command):
        return [_deg(it.x), _deg(it.y)]
    return [f"{v:.7f}" for v in file_params_5_6(it.command, it.x, it.y)]  # whole numbers, same columns


def _deg(e7: int) -> str:
    """degE7 integer -> exact decimal degrees with 7 decimals."""
    sign = "-" if e7 < 0 else ""
    whole, frac = divmod(abs(int(e7)), 10_000_000)
    return f"{sign}{whole}.{frac:07d}"


def _with_home(mission: Sequence[MissionItemInt], autopilot: str | None,
               home: GeoOrigin | None) -> list[MissionItemInt]:
    """The mission with a home item at seq 0: as given for ArduPilot, prepended for PX4."""
    if profile_for(autopilot).home_at_seq0 or not mission:
        return list(mission)
    if home is None:
        raise FormatError("a .waypoints file needs a home position for line 0 (none is known)")
    from dataclasses import replace

    from mbpf_uav.items import shift_jumps
    from mbpf_uav.mission import home_item

    return [home_item(home)] + [replace(it, seq=it.seq + 1) for it in shift_jumps(mission, 1)]


def waypoints_text(mission: Sequence[MissionItemInt], *, autopilot: str | None,
                   home: GeoOrigin | None = None) -> str:
    """The file's text for a mission list shaped for ``autopilot``.

    ArduPilot's list already holds home at seq 0; any other list (PX4's) gets
    the home line 0 built from ``home``, and its items move down one line.
    """
    lines = [HEADER]
    for it in _with_home(mission, autopilot, home):
        fields = [str(int(it.seq)), str(int(it.current)), str(file_frame(it.frame)), str(int(it.command)),
                  _num(it.param1), _num(it.param2), _num(it.param3), _num(it.param4),
                  *_params_5_6(it), _num(it.z), str(int(it.autocontinue))]
        lines.append("\t".join(fields))
    return "\n".join(lines) + "\n"  # LF: MAVSDK 4.1's importer fails on CRLF


def write_waypoints(plan, path, *, force: bool = False):
    """Write a MissionPlan's mission as ``.waypoints`` (atomically)."""
    text = waypoints_text(plan.mission, autopilot=plan.autopilot, home=plan.origin)
    return atomic_write_text(path, text, force=force)


def write_waypoints_items(path, *, mission, fence=(), rally=(), autopilot=None, home=None, force: bool = False):
    """Write records (e.g. read back from a vehicle); fence and rally cannot be stored in this format."""
    return atomic_write_text(path, waypoints_text(mission, autopilot=autopilot, home=home), force=force)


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


_HOME_COMMANDS = (0, int(Cmd.NAV_WAYPOINT))  # Mission Planner's old home lines carry command 0


def read_waypoints(path) -> MissionLists:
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
        line = raw.strip()
        if not line or line.startswith("#"):
            continue
        where = f"{source}: line {n}"
        parts = line.split()
        if len(parts) != len(_FIELDS):
            raise FormatError(f"{where}: expected {len(_FIELDS)} fields separated by tabs or spaces,"
                              f" got {len(parts)}")
        index = _int(parts[0], "index", where)
        if index != len(items):
            raise FormatError(f"{where}: index {index} out of order (expected {len(items)})")
        current = _int(parts[1], "current", where)
        if current not in (0, 1):
            raise FormatError(f"{where}: current must be 0 or 1 (got {current})")
        frame_in = _int(parts[2], "frame", where)
        command_in = _int(parts[3], "command", where)
        is_home = index == 0 and command_in in _HOME_COMMANDS and frame_in == 0
        if current == 1 and not is_home:
            if current_line is not None:
                raise FormatError(f"{where}: a second item marked current (the first is on line {current_line})")
            current_line = n
        command = int(Cmd.NAV_WAYPOINT) if is_home else check_command(command_in, where)
        frame = record_frame(frame_in, where)
        params = [_float(parts[4 + k], f"param{k + 1}", where) for k in range(4)]
        check_params(command, params, where)
        lat, lon, alt = (_float(parts[8 + k], _FIELDS[8 + k], where) for k in range(3))
        if has_position(command):
            check_position(lat, lon, alt, where)
        elif not math.isfinite(alt):
            raise FormatError(f"{where}: altitude (param7) is not finite ({alt})")
        autocontinue = _int(parts[11], "autocontinue", where)
        if autocontinue not in (0, 1):
            raise FormatError(f"{where}: autocontinue must be 0 or 1 (got {autocontinue})")
        x, y = item_xy(command, lat, lon, where)
        if is_home:
            home = GeoOrigin(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt)
            current = 0  # the mission's current item is after home
            frame = int(Frame.GLOBAL_INT)
        items.append(MissionItemInt(seq=index, frame=frame, command=command, current=current,
                                    autocontinue=autocontinue, param1=params[0], param2=params[1],
                                    param3=params[2], param4=params[3], x=x, y=y,
                                    z=alt))
    if home is not None and len(items) > 1 and current_line is None:
        from dataclasses import replace

        items[1] = replace(items[1], current=1)  # the first item after home, as shape_for marks it
    return MissionLists(mission=tuple(items), autopilot="ardupilot" if home is not None else None, home=home,
                         source=source)
