"""Compare what was sent with what the vehicle reads back; shape lists per autopilot.

A read-back is never byte-identical: ArduPilot drops the ``_INT`` suffix of
frames (6 -> 3, 5 -> 0, 11 -> 10), reads ``autocontinue`` as 1, stores
altitudes in centimetres and a waypoint's hold in whole seconds, reads back
frame 0 for a command without a location (DO_*, CONDITION_*: the frame means
nothing there), and replaces mission item 0 with the real home. Nobody reads ``current`` back as sent.
:func:`verify` compares field by field with exactly those allowances and
returns one :class:`Mismatch` per differing field; an empty list means the
vehicle holds what was sent.

Shaping a list per flavour (ArduPilot's home item at seq 0) is
``mbpf_uav.mission.shape_for``'s job, the one builder of items.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mbpf_uav.formats.mavcmd import has_location
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType

_STRIP_INT = {
    Frame.GLOBAL_INT: Frame.GLOBAL,
    Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT,
    Frame.GLOBAL_TERRAIN_ALT_INT: Frame.GLOBAL_TERRAIN_ALT,
}
_LATLON_TOL_E7 = 1  # one unit of degE7 (1.1 cm): float round-trips of lat/lon
_ALT_TOL_M = 0.0051  # ArduPilot stores altitude in cm (half a cm plus float noise)
_PARAM_REL_TOL = 1e-6  # float32 on the wire
_PARAM_ABS_TOL = 1e-4
_HOLD_TOL_S = 0.5  # ArduPilot rounds NAV_WAYPOINT hold (param1) to whole seconds
_YAW_NAN_OK = frozenset({Cmd.NAV_WAYPOINT, Cmd.NAV_LAND, Cmd.NAV_TAKEOFF})


@dataclass(frozen=True, kw_only=True)
class Mismatch:
    """One field of one item that the vehicle holds differently (seq None: the count)."""

    mission_type: int
    seq: int | None
    field: str
    sent: float | int | None
    received: float | int | None

    def __str__(self) -> str:
        kind = {0: "mission", 1: "fence", 2: "rally"}.get(self.mission_type, str(self.mission_type))
        if self.seq is None:
            return f"{kind}: vehicle holds {self.received} items, {self.sent} were sent"
        return f"{kind} item {self.seq}: {self.field} sent {self.sent!r}, vehicle holds {self.received!r}"


def _same_float(a: float, b: float, tol: float) -> bool:
    if math.isnan(a) or math.isnan(b):
        return math.isnan(a) and math.isnan(b)
    if math.isinf(a) or math.isinf(b):
        return a == b
    return abs(a - b) <= max(tol, _PARAM_REL_TOL * max(abs(a), abs(b)))


def compare_item(
    sent: MissionItemInt, got: MissionItemInt, autopilot: str
) -> list[Mismatch]:
    """Field-by-field differences of one item beyond the autopilot's rounding."""
    out: list[Mismatch] = []
    mt, seq = int(sent.mission_type), sent.seq
    ardu = autopilot == "ardupilot"

    def bad(name: str, a: float | int, b: float | int) -> None:
        out.append(Mismatch(mission_type=mt, seq=seq, field=name, sent=a, received=b))

    if int(got.command) != int(sent.command):
        bad("command", int(sent.command), int(got.command))
        return out  # the rest means something else for another command
    fs, fg = int(sent.frame), int(got.frame)
    if ardu:
        fs, fg = int(_STRIP_INT.get(fs, fs)), int(_STRIP_INT.get(fg, fg))  # type: ignore[call-overload]
    if ardu and not has_location(int(sent.command)):
        fs = fg  # ArduPilot keeps no frame for a command without a location (reads back 0)
    if fs != fg:
        bad("frame", int(sent.frame), int(got.frame))
    if not ardu and int(got.autocontinue) != int(sent.autocontinue):
        bad("autocontinue", int(sent.autocontinue), int(got.autocontinue))
    for name in ("param1", "param2", "param3", "param4"):
        a, b = float(getattr(sent, name)), float(getattr(got, name))
        tol = _PARAM_ABS_TOL
        if ardu and name == "param1" and int(sent.command) == Cmd.NAV_WAYPOINT:
            tol = _HOLD_TOL_S
        if ardu and name == "param4" and int(sent.command) in _YAW_NAN_OK and math.isnan(a):
            continue  # yaw "unset": ArduPilot may store anything
        if not _same_float(a, b, tol):
            bad(name, a, b)
    for name in ("x", "y"):
        a, b = int(getattr(sent, name)), int(getattr(got, name))
        if abs(a - b) > _LATLON_TOL_E7:
            bad(name, a, b)
    z_tol = _ALT_TOL_M if ardu else 1e-3
    if not _same_float(float(sent.z), float(got.z), z_tol):
        bad("z", float(sent.z), float(got.z))
    return out


def verify(
    sent: Sequence[MissionItemInt], received: Sequence[MissionItemInt], autopilot: str
) -> list[Mismatch]:
    """Every difference between ``sent`` and ``received`` (empty: the vehicle holds it).

    On ArduPilot, mission item 0 is home: it is never compared.
    """
    mt = int(sent[0].mission_type) if sent else (int(received[0].mission_type) if received else 0)
    out: list[Mismatch] = []
    if len(sent) != len(received):
        out.append(Mismatch(mission_type=mt, seq=None, field="count", sent=len(sent), received=len(received)))
    skip_home = autopilot == "ardupilot" and mt == MissionType.MISSION
    for i, (s, g) in enumerate(zip(sent, received)):
        if skip_home and i == 0:
            continue
        out.extend(compare_item(s, g, autopilot))
    return out


def matching_prefix(
    sent: Sequence[MissionItemInt], received: Sequence[MissionItemInt], autopilot: str
) -> int:
    """How many leading items of ``received`` match ``sent`` (home counts as matching)."""
    mt = int(sent[0].mission_type) if sent else 0
    n = 0
    for i, (s, g) in enumerate(zip(sent, received)):
        home = autopilot == "ardupilot" and mt == MissionType.MISSION and i == 0
        if not home and compare_item(s, g, autopilot):
            break
        n += 1
    return n
