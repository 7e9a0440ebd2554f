"""Compare what was sent with what the vehicle reads back.

A read-back is never byte-identical: each autopilot changes some fields in
its own documented way (frames, ``autocontinue``, params it does not keep,
altitudes cut to its storage unit, home at seq 0). Those allowances live in
one place, the autopilot's profile in :mod:`mbpf_uav.autopilots`;
:func:`verify` compares field by field with exactly those allowances and
returns one :class:`Mismatch` per differing field; an empty list means the
vehicle holds what was sent. Nobody reads ``current`` back as sent.

Shaping a list per flavour (ArduPilot's home item at seq 0) is
``mbpf_uav.mission.shape_for``'s job, the one builder of items.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

from mbpf_uav.autopilots import COMMAND, alt_cut_ok, item_kind, profile_for
from mbpf_uav.items import Cmd, MissionItemInt, MissionType

_LATLON_TOL_E7 = 1  # one unit of degE7 (1.1 cm): float round-trips of lat/lon
_FLOAT32_ALT_TOL_M = 1e-4  # float32 of an altitude up to ~3 km (its ulp at 584 m is 6e-5 m)
_ALT_CUT_EPS_M = 1e-4  # float noise around an altitude cut to the cm
_PARAM_REL_TOL = 1e-6  # float32 on the wire
_PARAM_ABS_TOL = 1e-4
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
    """Field-by-field differences of one item beyond what ``autopilot`` is known to change."""
    out: list[Mismatch] = []
    mt, seq = int(sent.mission_type), sent.seq
    prof = profile_for(autopilot)
    rb = prof.read_back
    kind = item_kind(sent)
    cmd = int(sent.command)

    def bad(name: str, a: float | int, b: float | int) -> None:
        out.append(Mismatch(mission_type=mt, seq=seq, field=name, sent=a, received=b))

    if int(got.command) != cmd:
        bad("command", cmd, int(got.command))
        return out  # the rest means something else for another command
    # Each field may read back as sent, or changed exactly as the profile says.
    if int(got.frame) not in (int(sent.frame), rb.held_frame(kind, int(sent.frame))):
        bad("frame", int(sent.frame), int(got.frame))
    want_ac = rb.autocontinue.get(kind, int(sent.autocontinue))
    if int(got.autocontinue) not in (int(sent.autocontinue), want_ac):
        bad("autocontinue", int(sent.autocontinue), int(got.autocontinue))
    for k, name in enumerate(("param1", "param2", "param3", "param4"), start=1):
        a, b = float(getattr(sent, name)), float(getattr(got, name))
        want, tol = rb.held_param(cmd, k, a), _PARAM_ABS_TOL
        if name == "param1" and cmd == Cmd.NAV_WAYPOINT and rb.hold_step_s > 0:
            tol = rb.hold_step_s / 2.0
        if prof.yaw_nan_any and name == "param4" and cmd in _YAW_NAN_OK and math.isnan(a):
            continue  # yaw "unset": ArduPilot may store anything
        if not (_same_float(a, b, tol) or _same_float(want, b, tol)):
            bad(name, a, b)
    for name in ("x", "y"):
        a, b = int(getattr(sent, name)), int(getattr(got, name))
        if abs(a - b) > _LATLON_TOL_E7:
            bad(name, a, b)
    step = rb.alt_step_m.get(kind, 0.0)
    za, zb = float(sent.z), float(got.z)
    z_ok = _same_float(za, zb, _FLOAT32_ALT_TOL_M) or (
        step > 0 and alt_cut_ok(za, zb, step, eps_m=_ALT_CUT_EPS_M + _PARAM_REL_TOL * abs(za))) or (
        kind == COMMAND and _same_float(rb.held_z(cmd, za), zb, _PARAM_ABS_TOL))
    if not z_ok:
        bad("z", za, zb)
    return out


def vehicle_changes(
    sent: Sequence[MissionItemInt], received: Sequence[MissionItemInt], autopilot: str
) -> list[str]:
    """The params (and z) the vehicle holds differently from what was sent, as its profile says it
    does (ArduCopter keeps no NAV_WAYPOINT yaw; DO_MOUNT_CONTROL's mode is always 2...): not
    mismatches, but worth telling the operator, since the vehicle will not do what the file says.
    """
    from mbpf_uav.formats.mavcmd import name as command_name

    rb = profile_for(autopilot).read_back
    out = []
    skip_home = profile_for(autopilot).home_at_seq0
    for s, g in zip(sent, received):
        if int(s.command) != int(g.command) or (skip_home and s.seq == 0 and int(s.mission_type) == 0):
            continue
        fields = [(f"param{k}", float(getattr(s, f"param{k}")), float(getattr(g, f"param{k}")),
                   rb.held_param(int(s.command), k, float(getattr(s, f"param{k}")))) for k in range(1, 5)]
        if item_kind(s) == COMMAND:
            fields.append(("param7", float(s.z), float(g.z), rb.held_z(int(s.command), float(s.z))))
        for name, a, b, want in fields:
            if math.isnan(a) or _same_float(a, b, _PARAM_ABS_TOL) or _same_float(a, want, _PARAM_ABS_TOL):
                continue
            if name == "param1" and int(s.command) == Cmd.NAV_WAYPOINT:
                continue  # the hold, rounded to the second: not a change of meaning
            out.append(f"item {s.seq} {command_name(int(s.command))}: {name} {a:g} -> {b:g}")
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
    skip_home = profile_for(autopilot).home_at_seq0 and mt == MissionType.MISSION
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
        home = profile_for(autopilot).home_at_seq0 and mt == MissionType.MISSION and i == 0
        if not home and compare_item(s, g, autopilot):
            break
        n += 1
    return n
