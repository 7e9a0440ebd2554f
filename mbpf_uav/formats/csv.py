"""CSV of a mission, one row per item, for spreadsheets and quick checks.

Columns (documented in the README): ``seq, command, lat_deg, lon_deg,
rel_alt_m, east_m, north_m, up_m, name, speed_m_s, frame, param1, param2,
param3, param4``. Latitude/longitude have 7 decimals (exact degE7), metres
and speeds 3 (millimetres), params 6; ``-0.000`` is written ``0.000``.
Heights are relative to home (ArduPilot's home row: 0); ENU metres are local
coordinates relative to home. Items without a location (DO_CHANGE_SPEED,
RTL, DO_JUMP...) leave the position columns empty; ``speed_m_s`` is the
speed a DO_CHANGE_SPEED sets (param2), empty on other rows. A terrain-frame
item's ``rel_alt_m``/``up_m`` are its height above terrain.
"""

from __future__ import annotations

import csv
import io
import math

from mbpf_uav.errors import FormatError
from mbpf_uav.formats import atomic_write_text, command_name, file_frame, has_position, read_text
from mbpf_uav.geo import GeoOrigin, geodetic_to_enu
from mbpf_uav.items import Cmd, Frame

COLUMNS = ("seq", "command", "lat_deg", "lon_deg", "rel_alt_m", "east_m", "north_m", "up_m", "name",
           "speed_m_s", "frame", "param1", "param2", "param3", "param4")


def _deg(e7: int) -> str:
    sign = "-" if e7 < 0 else ""
    whole, frac = divmod(abs(int(e7)), 10_000_000)
    return f"{sign}{whole}.{frac:07d}"


def _fixed(v: float, decimals: int) -> str:
    """``v`` with ``decimals`` decimals; never ``-0.000``; ``NaN`` for NaN."""
    v = float(v)
    if math.isnan(v):
        return "NaN"
    text = f"{v:.{decimals}f}"
    return text.lstrip("-") if float(text) == 0.0 else text


def csv_text(mission, origin: GeoOrigin) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for it in mission:
        name = command_name(it.command)
        speed = _fixed(it.param2, 3) if it.command == Cmd.DO_CHANGE_SPEED else ""
        tail = [speed, file_frame(it.frame), *(_fixed(getattr(it, f"param{k}"), 6) for k in range(1, 5))]
        if not has_position(it.command):
            w.writerow([it.seq, int(it.command), "", "", "", "", "", "", name, *tail])
            continue
        amsl = it.frame in (Frame.GLOBAL_INT, Frame.GLOBAL)
        rel = float(it.z) - origin.alt_amsl_m if amsl else float(it.z)
        e, n, u = geodetic_to_enu(origin, [it.x / 1e7], [it.y / 1e7], [rel])[0]
        w.writerow([it.seq, int(it.command), _deg(it.x), _deg(it.y), _fixed(rel, 3), _fixed(e, 3), _fixed(n, 3),
                    _fixed(u, 3), "HOME" if amsl and it.seq == 0 else name, *tail])
    return buf.getvalue()


def write_csv(plan, path, *, force: bool = False):
    """Write a MissionPlan's mission as CSV (atomically)."""
    return atomic_write_text(path, csv_text(plan.mission, plan.origin), force=force)


def read_csv(path) -> list[dict[str, str]]:
    """Rows of a CSV written by :func:`write_csv` (strings, as written); checks the header."""
    source, text = read_text(path)
    rows = list(csv.reader(io.StringIO(text)))
    if not rows or tuple(rows[0]) != COLUMNS:
        raise FormatError(f"{source}: line 1: expected the header {','.join(COLUMNS)}")
    out = []
    for n, row in enumerate(rows[1:], start=2):
        if len(row) != len(COLUMNS):
            raise FormatError(f"{source}: line {n}: expected {len(COLUMNS)} comma-separated fields, got {len(row)}")
        out.append(dict(zip(COLUMNS, row, strict=True)))
    return out
