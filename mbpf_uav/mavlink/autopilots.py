"""What each autopilot does with what we send it: one profile per autopilot, in one place.

Every difference between an item sent and the same item downloaded again is
listed here, as observed on the real autopilots (ArduCopter V4.7.0-dev,
ArduPilot master 90700977c553, and PX4 v1.16.0 with its SIH quadrotor, both as
SITL, every item kind the planner sends):

=====================  ==================================  ==============================
item (sent frame)      ArduPilot reads back                PX4 reads back
=====================  ==================================  ==============================
seq 0 of a mission     the vehicle's own home (ignored)    the first item
position items (6)     frame 3; z cut to the cm toward     as sent (float32)
                       zero (10.4684 -> 10.46)
NAV_WAYPOINT           param2, param3 -> 0 (Copter keeps   param3 -> 0
                       them only for Plane); param1 (hold)
                       in whole seconds
NAV_LAND               param4 0 -> 1                       as sent
DO_CHANGE_SPEED, RTL   frame 0 (whatever was sent)         as sent (2; 6 is refused)
fence vertex/circle    frame 0, autocontinue 0             frame 5, autocontinue 0
rally point (6)        frame 3, autocontinue 0, z cut to   as sent
                       the whole metre toward zero
=====================  ==================================  ==============================

Anything not in the table must read back as sent (float32 rounding aside):
:mod:`mbpf_uav.mavlink.verify` compares with exactly these allowances, so a
wrong latitude, longitude or altitude is still a mismatch. The profile also
says how each autopilot encodes integer parameters and which parameter holds
its return altitude.
"""

from __future__ import annotations

import math
import struct
from collections.abc import Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from mbpf_uav.formats.mavcmd import has_location
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType

POSITION, COMMAND, FENCE, RALLY = "position", "command", "fence", "rally"

# MAV_PARAM_TYPE values that hold integers (REAL32 = 9 and REAL64 = 10 do not)
_INT_PARAM_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def _frozen(d: Mapping) -> Mapping:
    return MappingProxyType(dict(d))


@dataclass(frozen=True, kw_only=True)
class ReadBack:
    """How one autopilot hands our items back (see the module table).

    Attributes
    ----------
    frames : mapping kind -> (mapping sent frame -> held frame, or one held frame for all)
        Frames not listed read back as sent.
    autocontinue : mapping kind -> held value
        Kinds not listed read ``autocontinue`` back as sent.
    zeroed : mapping command -> param names read back as 0
    replaced : mapping (command, param name) -> (sent value, held value)
    alt_step_m : mapping kind -> step
        The altitude is cut toward zero to a multiple of this step; kinds not
        listed keep it (float32).
    hold_step_s : float
        NAV_WAYPOINT param1 (hold) is rounded to this step; 0: kept.
    """

    frames: Mapping[str, Mapping[int, int] | int] = field(default_factory=lambda: _frozen({}))
    autocontinue: Mapping[str, int] = field(default_factory=lambda: _frozen({}))
    zeroed: Mapping[int, frozenset[str]] = field(default_factory=lambda: _frozen({}))
    replaced: Mapping[tuple[int, str], tuple[float, float]] = field(default_factory=lambda: _frozen({}))
    alt_step_m: Mapping[str, float] = field(default_factory=lambda: _frozen({}))
    hold_step_s: float = 0.0

    def held_frame(self, kind: str, sent: int) -> int:
        rule = self.frames.get(kind)
        if rule is None:
            return int(sent)
        if isinstance(rule, int):
            return rule
        return int(rule.get(int(sent), sent))


@dataclass(frozen=True, kw_only=True)
class AutopilotProfile:
    """One autopilot family, as the ground station must treat it.

    Attributes
    ----------
    name : str
    home_at_seq0 : bool
        Mission item 0 is the vehicle's home (never compared).
    read_back : ReadBack
    rtl_alt_param : str or None
        The parameter holding the return altitude above home.
    rtl_alt_param_scale_m : float
        Metres per unit of that parameter (ArduPilot's RTL_ALT is in cm).
    int_params_bytewise : bool
        Integer parameters travel as their bytes in PARAM_VALUE's float (PX4),
        not as a float of the same value (ArduPilot).
    """

    name: str
    home_at_seq0: bool = False
    read_back: ReadBack = field(default_factory=ReadBack)
    rtl_alt_param: str | None = None
    rtl_alt_param_scale_m: float = 1.0
    int_params_bytewise: bool = False

    def decode_param(self, value: float, param_type: int) -> float:
        """A PARAM_VALUE's ``param_value`` as the number the parameter holds."""
        fmt = _INT_PARAM_FORMATS.get(int(param_type))
        if fmt is None:
            return float(value)
        if not self.int_params_bytewise:
            return float(value)
        raw = struct.pack("<f", float(value))
        return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])


ARDUPILOT = AutopilotProfile(
    name="ardupilot",
    home_at_seq0=True,
    read_back=ReadBack(
        frames=_frozen({
            POSITION: {Frame.GLOBAL_INT: Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT,
                       Frame.GLOBAL_TERRAIN_ALT_INT: Frame.GLOBAL_TERRAIN_ALT},
            COMMAND: int(Frame.GLOBAL),  # whatever was sent (seen: 2 and 6); nothing of it is a position
            FENCE: int(Frame.GLOBAL),
            RALLY: {Frame.GLOBAL_INT: Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT},
        }),
        autocontinue=_frozen({POSITION: 1, COMMAND: 1, FENCE: 0, RALLY: 0}),
        zeroed=_frozen({Cmd.NAV_WAYPOINT: frozenset({"param2", "param3"})}),
        replaced=_frozen({(Cmd.NAV_LAND, "param4"): (0.0, 1.0)}),
        alt_step_m=_frozen({POSITION: 0.01, RALLY: 1.0}),
        hold_step_s=1.0,
    ),
    rtl_alt_param="RTL_ALT",
    rtl_alt_param_scale_m=0.01,
)

PX4 = AutopilotProfile(
    name="px4",
    read_back=ReadBack(
        frames=_frozen({FENCE: int(Frame.GLOBAL_INT)}),
        autocontinue=_frozen({FENCE: 0}),
        zeroed=_frozen({Cmd.NAV_WAYPOINT: frozenset({"param3"})}),
    ),
    rtl_alt_param="RTL_RETURN_ALT",
    int_params_bytewise=True,
)

GENERIC = AutopilotProfile(name="generic")  # unknown autopilot: everything must read back as sent

PROFILES = _frozen({p.name: p for p in (ARDUPILOT, PX4, GENERIC)})


def profile_for(autopilot: str) -> AutopilotProfile:
    """The profile of ``autopilot`` (``ardupilot``, ``px4``; anything else: strict ``generic``)."""
    return PROFILES.get(str(autopilot), GENERIC)


def item_kind(item: MissionItemInt) -> str:
    """``position``, ``command`` (no position: the dialect's hasLocation is false), ``fence`` or ``rally``."""
    mt = int(item.mission_type)
    if mt == MissionType.FENCE:
        return FENCE
    if mt == MissionType.RALLY:
        return RALLY
    return POSITION if has_location(int(item.command)) else COMMAND


def alt_cut_ok(sent_m: float, held_m: float, step_m: float, *, eps_m: float) -> bool:
    """Is ``held_m`` ``sent_m`` cut toward zero to a multiple of ``step_m`` (within float noise)?"""
    if not (math.isfinite(sent_m) and math.isfinite(held_m)):
        return sent_m == held_m or (math.isnan(sent_m) and math.isnan(held_m))
    if abs(held_m) > eps_m and (held_m > 0) != (sent_m > 0):
        return False
    return -eps_m <= abs(sent_m) - abs(held_m) < step_m + eps_m
