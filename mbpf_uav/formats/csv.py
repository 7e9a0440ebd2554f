"""CSV of a mission, one row per item, for spreadsheets and quick checks.

Columns: ``seq, command, lat_deg, lon_deg, rel_alt_m, east_m, north_m, up_m,
name``. Latitude/longitude have 7 decimals (exact degE7), heights are
relative to home (ArduPilot's home row: 0), ENU metres are local
coordinates relative to home with millimetres. Items without a position
(DO_CHANGE_SPEED, RTL) leave the position columns empty.
"""

from __future__ import annotations

import csv
import io

from mbpf_uav.errors import FormatError
from mbpf_uav.formats import atomic_write_text, has_position, read_text
from mbpf_uav.geo import GeoOrigin, geodetic_to_enu
from mbpf_uav.items import Cmd, Frame

COLUMNS = ("seq", "command", "lat_deg", "lon_deg", "rel_alt_m", "east_m", "north_m", "up_m", "name")


def _deg(e7: int) -> str:
    sign = "-" if e7 < 0 else ""
    whole, frac = divmod(abs(int(e7)), 10_000_000)
    return f"{sign}{whole}.{frac:07d}"


def csv_text(mission, origin: GeoOrigin) -> str:
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for it in mission:
        name = Cmd(it.command).name if it.command in Cmd._value2member_map_ else ""
        if not has_position(it.command):
            w.writerow([it.seq, int(it.command), "", "", "", "", "", "", name])
            continue
        amsl = it.frame in (Frame.GLOBAL_INT, Frame.GLOBAL)
        rel = float(it.z) - origin.alt_amsl_m if amsl else float(it.z)
        e, n, u = geodetic_to_enu(origin, [it.x / 1e7], [it.y / 1e7], [rel])[0]
        w.writerow([it.seq, int(it.command), _deg(it.x), _deg(it.y), repr(rel), f"{e:.3f}", f"{n:.3f}",
                    f"{u:.3f}", "HOME" if amsl and it.seq == 0 else name])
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
