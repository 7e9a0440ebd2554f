"""What each autopilot is to a ground station: one profile per autopilot, in one place.

Everything the code does differently for ArduPilot and PX4 is a field of
:class:`AutopilotProfile` (home item at seq 0, download window, mode numbers,
how to hold and start an offboard flight, item limits, the RTL parameter and
its unit, whether an upload is atomic, how integer parameters travel), so no
other module compares autopilot names (``tests/test_autopilots.py`` checks it).
Plain data: the core (mission building, file formats) reads it too, so this
module imports neither pymavlink nor anything under ``mavlink/``.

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
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from types import MappingProxyType

from mbpf_uav.items import Frame, MissionItemInt, MissionType

POSITION, COMMAND, FENCE, RALLY = "position", "command", "fence", "rally"

# MAV_PARAM_TYPE values that hold integers (REAL32 = 9 and REAL64 = 10 do not)
_INT_PARAM_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}


def _frozen(d: Mapping) -> Mapping:
    return MappingProxyType(dict(d))


# What a vehicle keeps of one param: "keep" (as sent), "flag" (1 when above 0, else 0),
# "sign" (-1 when below 0, else 1), or a number it always holds (0.0: it drops the param).
Held = str | float
KEEP = "keep"


def held_value(rule: Held, sent: float) -> float:
    """``sent`` as a vehicle with ``rule`` holds it."""
    if rule == KEEP:
        return sent
    if rule == "flag":
        return 1.0 if sent > 0 else 0.0
    if rule == "sign":
        return -1.0 if sent < 0 else 1.0
    return float(rule)


@dataclass(frozen=True, kw_only=True)
class ReadBack:
    """How one autopilot hands our items back (see the module table).

    Attributes
    ----------
    frames : mapping kind -> (mapping sent frame -> held frame, or one held frame for all)
        Frames not listed read back as sent.
    autocontinue : mapping kind -> held value
        Kinds not listed read ``autocontinue`` back as sent.
    params : mapping command -> (param1, param2, param3, param4) rules
        What the vehicle keeps of each param (:data:`KEEP`, ``"flag"`` 0/1,
        ``"sign"`` -1/1, or a number it always holds); commands not listed
        keep them all.
    command_z, z : rule, mapping command -> rule
        The same for z (param7) of commands without a position: ``z`` per
        command, ``command_z`` for the others.
    alt_step_m : mapping kind -> step
        The altitude is cut toward zero to a multiple of this step; kinds not
        listed keep it (float32).
    hold_step_s : float
        NAV_WAYPOINT param1 (hold) is rounded to this step; 0: kept.
    """

    frames: Mapping[str, Mapping[int, int] | int] = field(default_factory=lambda: _frozen({}))
    autocontinue: Mapping[str, int] = field(default_factory=lambda: _frozen({}))
    params: Mapping[int, tuple[Held, Held, Held, Held]] = field(default_factory=lambda: _frozen({}))
    command_z: Held = KEEP
    z: Mapping[int, Held] = field(default_factory=lambda: _frozen({}))
    alt_step_m: Mapping[str, float] = field(default_factory=lambda: _frozen({}))
    hold_step_s: float = 0.0

    def held_param(self, command: int, index: int, sent: float) -> float:
        """What the vehicle keeps of param ``index`` (1..4) of ``command`` when ``sent`` was sent."""
        rules = self.params.get(int(command))
        return held_value(rules[index - 1] if rules else KEEP, sent)

    def held_z(self, command: int, sent: float) -> float:
        """What it keeps of z (param7) of a command without a position."""
        return held_value(self.z.get(int(command), self.command_z), sent)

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
    known : bool
        A family we plan for (ArduPilot, PX4); False: an unknown autopilot,
        treated strictly.
    home_at_seq0 : bool
        Mission item 0 is the vehicle's home (never compared, never counted).
    atomic_upload : bool
        A failed upload leaves the previous list in place (PX4); False: the
        vehicle may hold a mix (ArduPilot writes item by item).
    download_any_order : bool
        The vehicle answers requests for any seq, so several may be in flight
        (ArduPilot); False: one at a time (PX4 aborts on an out-of-order request).
    max_items : int or None
        Mission items the planner lets a mission have (ArduPilot 700, PX4 500).
    read_back : ReadBack
    yaw_nan_any : bool
        A NaN yaw (param4: "unset") may be stored as anything (ArduPilot).
    rtl_alt_param : str or None
        The parameter holding the return altitude above home.
    rtl_alt_param_scale_m : float
        Metres per unit of that parameter (ArduPilot's RTL_ALT is in cm).
    default_rtl_alt_m : float or None
        That parameter's default in metres (ArduCopter RTL_ALT 1500 cm, PX4
        RTL_RETURN_ALT 30 m): what the planner assumes until it reads the vehicle's.
    int_params_bytewise : bool
        Integer parameters travel as their bytes in PARAM_VALUE's float (PX4),
        not as a float of the same value (ArduPilot).
    fence_needs_enable : bool
        An uploaded fence is enforced only once parameters enable it (ArduPilot's
        FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION: read after a fence upload); PX4
        enforces any fence it holds.
    modes : mapping name -> numbers
        The flight modes we use, as the DO_SET_MODE params after the base mode
        (ArduCopter: the custom mode; PX4: main and sub mode).
    mode_shifts : tuple of int
        Where each of those numbers sits in HEARTBEAT ``custom_mode`` (PX4: main
        mode in bits 16-23, sub mode in 24-31).
    mission_mode, offboard_mode : str or None
        The mode that flies an uploaded mission (AUTO, MISSION) and the one that
        follows our setpoints (GUIDED, OFFBOARD); None: not flown by us.
    mission_start : str or None
        How an uploaded mission is started: ``command`` (arm in the offboard
        mode, then MAV_CMD_MISSION_START switches to AUTO: ArduCopter) or
        ``mode`` (switch to the mission mode, then arm, as a ground station's
        "start mission" does: PX4).
    offboard_start : str or None
        ``takeoff_first``: arm and take off in the offboard mode, then stream
        (ArduPilot GUIDED); ``stream_first``: setpoints must flow before the
        mode switch is accepted (PX4 OFFBOARD).
    hold : str or None
        How a flight ends in a hold: ``position_target`` (stay in GUIDED with a
        position target) or ``hold_mode`` (switch to the autopilot's hold mode).
    """

    name: str
    known: bool = True
    home_at_seq0: bool = False
    atomic_upload: bool = False
    download_any_order: bool = False
    max_items: int | None = None
    read_back: ReadBack = field(default_factory=ReadBack)
    yaw_nan_any: bool = False
    rtl_alt_param: str | None = None
    rtl_alt_param_scale_m: float = 1.0
    default_rtl_alt_m: float | None = None
    int_params_bytewise: bool = False
    fence_needs_enable: bool = False
    modes: Mapping[str, tuple[int, ...]] = field(default_factory=lambda: _frozen({}))
    # every mode the autopilot has, for naming what a vehicle reports (pymavlink's names and numbers,
    # which MAVProxy shows; tests/test_autopilots.py checks them against pymavlink's tables)
    other_modes: Mapping[str, tuple[int, ...]] = field(default_factory=lambda: _frozen({}))
    mode_shifts: tuple[int, ...] = (0,)
    mission_mode: str | None = None
    mission_start: str | None = None
    offboard_mode: str | None = None
    offboard_start: str | None = None
    hold: str | None = None

    def custom_mode(self, name: str) -> int:
        """The HEARTBEAT ``custom_mode`` that means mode ``name`` (KeyError: no such mode here)."""
        return sum(int(n) << s for n, s in zip(self.modes[name], self.mode_shifts))

    def mode_name(self, custom_mode: int) -> str | None:
        """The name of HEARTBEAT ``custom_mode``, or None when it is none of :attr:`modes`."""
        for name in self.modes:
            if self.custom_mode(name) == int(custom_mode):
                return name
        return None

    def other_mode_name(self, custom_mode: int) -> str | None:
        """The name of a mode we never command (a pilot's or a failsafe's choice: PX4's ALTCTL when
        its position is lost), from :attr:`other_modes`; None when no such mode exists."""
        mode = int(custom_mode)
        packed = (mode,) if len(self.mode_shifts) == 1 else tuple(mode >> s & 0xFF for s in self.mode_shifts)
        return next((name for name, numbers in self.other_modes.items() if tuple(numbers) == packed), None)

    def body(self, items: Sequence[MissionItemInt], mission_type: int = MissionType.MISSION
             ) -> Sequence[MissionItemInt]:
        """The operator's items of a list as the vehicle holds it (without ArduPilot's home at seq 0)."""
        return items[1:] if self.home_at_seq0 and int(mission_type) == MissionType.MISSION else items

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
    download_any_order=True,
    max_items=700,
    yaw_nan_any=True,
    default_rtl_alt_m=15.0,
    fence_needs_enable=True,
    modes=_frozen({"GUIDED": (4,), "LOITER": (5,), "RTL": (6,), "LAND": (9,), "BRAKE": (17,), "AUTO": (3,)}),
    other_modes=_frozen({name: (number,) for number, name in enumerate(
        ("STABILIZE", "ACRO", "ALT_HOLD", "AUTO", "GUIDED", "LOITER", "RTL", "CIRCLE", "POSITION", "LAND",
         "OF_LOITER", "DRIFT", None, "SPORT", "FLIP", "AUTOTUNE", "POSHOLD", "BRAKE", "THROW", "AVOID_ADSB",
         "GUIDED_NOGPS", "SMART_RTL", "FLOWHOLD", "FOLLOW", "ZIGZAG", "SYSTEMID", "AUTOROTATE", "AUTO_RTL",
         "TURTLE", "RATE_ACRO")) if name is not None}),
    mode_shifts=(0,),
    mission_mode="AUTO",
    mission_start="command",
    offboard_mode="GUIDED",
    offboard_start="takeoff_first",
    hold="position_target",
    read_back=ReadBack(
        frames=_frozen({
            POSITION: {Frame.GLOBAL_INT: Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT,
                       Frame.GLOBAL_TERRAIN_ALT_INT: Frame.GLOBAL_TERRAIN_ALT},
            COMMAND: int(Frame.GLOBAL),  # whatever was sent (seen: 2 and 6); nothing of it is a position
            FENCE: int(Frame.GLOBAL),
            RALLY: {Frame.GLOBAL_INT: Frame.GLOBAL, Frame.GLOBAL_RELATIVE_ALT_INT: Frame.GLOBAL_RELATIVE_ALT},
        }),
        autocontinue=_frozen({POSITION: 1, COMMAND: 1, FENCE: 0, RALLY: 0}),
        params=_frozen({
            16: (KEEP, 0.0, 0.0, 0.0),  # NAV_WAYPOINT: hold only (Copter keeps no radius or yaw)
            17: (0.0, 0.0, KEEP, 0.0),  # NAV_LOITER_UNLIM
            18: (KEEP, 0.0, KEEP, "flag"),  # NAV_LOITER_TURNS
            19: (KEEP, 0.0, "sign", "flag"),  # NAV_LOITER_TIME
            20: (0.0, 0.0, 0.0, 0.0),  # NAV_RETURN_TO_LAUNCH
            21: (KEEP, 0.0, 0.0, 1.0),  # NAV_LAND
            22: (KEEP, 0.0, 0.0, 0.0),  # NAV_TAKEOFF
            31: (0.0, KEEP, 0.0, "flag"),  # NAV_LOITER_TO_ALT
            82: (KEEP, 0.0, 0.0, 0.0),  # NAV_SPLINE_WAYPOINT
            112: (KEEP, 0.0, 0.0, 0.0),  # CONDITION_DELAY
            114: (KEEP, 0.0, 0.0, 0.0),  # CONDITION_DISTANCE
            177: (KEEP, KEEP, 0.0, 0.0),  # DO_JUMP
            178: (KEEP, KEEP, KEEP, 0.0),  # DO_CHANGE_SPEED
            179: (KEEP, 0.0, 0.0, 0.0),  # DO_SET_HOME
            181: (KEEP, KEEP, 0.0, 0.0),  # DO_SET_RELAY
            182: (KEEP, KEEP, KEEP, 0.0),  # DO_REPEAT_RELAY
            183: (KEEP, KEEP, 0.0, 0.0),  # DO_SET_SERVO
            189: (0.0, 0.0, 0.0, 0.0),  # DO_LAND_START
            201: (KEEP, 0.0, 0.0, 0.0),  # DO_SET_ROI
            205: (KEEP, KEEP, KEEP, 0.0),  # DO_MOUNT_CONTROL
            206: (KEEP, 0.0, KEEP, 0.0),  # DO_SET_CAM_TRIGG_DIST
            207: (KEEP, 0.0, 0.0, 0.0),  # DO_FENCE_ENABLE
            211: (KEEP, KEEP, 0.0, 0.0),  # DO_GRIPPER
            212: (KEEP, 0.0, 0.0, 0.0),  # DO_AUTOTUNE_ENABLE
            2001: (KEEP, 0.0, 0.0, 0.0),  # IMAGE_STOP_CAPTURE
            3000: (KEEP, 0.0, 0.0, 0.0),  # DO_VTOL_TRANSITION
        }),
        command_z=0.0,  # z of a command without a position is not stored, but for:
        z=_frozen({202: KEEP, 1000: KEEP, 205: 2.0}),  # DIGICAM_CONFIGURE, GIMBAL_MANAGER_PITCHYAW; MOUNT_CONTROL's mode
        alt_step_m=_frozen({POSITION: 0.01, RALLY: 1.0}),
        hold_step_s=1.0,
    ),
    rtl_alt_param="RTL_ALT",
    rtl_alt_param_scale_m=0.01,
)

PX4 = AutopilotProfile(
    name="px4",
    atomic_upload=True,
    max_items=500,
    # PX4's multicopter default (rc.mc_defaults), what the real PX4 SITL answers
    default_rtl_alt_m=30.0,
    other_modes=_frozen({"MANUAL": (1, 0), "ALTCTL": (2, 0), "POSCTL": (3, 0), "ACRO": (5, 0), "OFFBOARD": (6, 0),
                         "STABILIZED": (7, 0), "RATTITUDE": (8, 0), "TAKEOFF": (4, 2), "LOITER": (4, 3),
                         "MISSION": (4, 4), "RTL": (4, 5), "LAND": (4, 6), "RTGS": (4, 7), "FOLLOWME": (4, 8)}),
    modes=_frozen({"OFFBOARD": (6, 0), "LOITER": (4, 3), "RTL": (4, 5), "LAND": (4, 6), "TAKEOFF": (4, 2),
                   "MISSION": (4, 4), "POSCTL": (3, 0)}),
    mode_shifts=(16, 24),
    mission_mode="MISSION",
    mission_start="mode",
    offboard_mode="OFFBOARD",
    offboard_start="stream_first",
    hold="hold_mode",
    read_back=ReadBack(
        frames=_frozen({FENCE: int(Frame.GLOBAL_INT)}),
        autocontinue=_frozen({FENCE: 0}),
        params=_frozen({
            16: (KEEP, KEEP, 0.0, KEEP),  # NAV_WAYPOINT
            17: (0.0, 0.0, KEEP, KEEP),  # NAV_LOITER_UNLIM
            19: (KEEP, "flag", KEEP, "flag"),  # NAV_LOITER_TIME
            21: (0.0, KEEP, 0.0, KEEP),  # NAV_LAND
            22: (0.0, 0.0, 0.0, KEEP),  # NAV_TAKEOFF
            31: (KEEP, KEEP, 0.0, "flag"),  # NAV_LOITER_TO_ALT
            201: (0.0, 0.0, 0.0, 0.0),  # DO_SET_ROI (modes 0 and 3 only)
        }),
    ),
    rtl_alt_param="RTL_RETURN_ALT",
    int_params_bytewise=True,
)

# unknown autopilot: everything must read back as sent; ArduPilot's mode numbers (MAVLink's
# generic autopilots mostly copy them), but never flown by us (no mission or offboard mode)
GENERIC = AutopilotProfile(name="generic", known=False, modes=ARDUPILOT.modes)

PROFILES = _frozen({p.name: p for p in (ARDUPILOT, PX4, GENERIC)})


KNOWN = tuple(name for name, p in PROFILES.items() if p.known)  # the autopilots a mission file may name


def profile_for(autopilot: str | None) -> AutopilotProfile:
    """The profile of ``autopilot`` (``ardupilot``, ``px4``; anything else or None: strict ``generic``)."""
    return PROFILES.get(str(autopilot), GENERIC)


def item_kind(item: MissionItemInt) -> str:
    """``position``, ``command`` (no position: the dialect's hasLocation is false), ``fence`` or ``rally``."""
    mt = int(item.mission_type)
    if mt == MissionType.FENCE:
        return FENCE
    if mt == MissionType.RALLY:
        return RALLY
    from mbpf_uav.formats.mavcmd import (
        has_location,  # the dialect's flag (pymavlink, when first asked)
    )

    return POSITION if has_location(int(item.command)) else COMMAND


def alt_cut_ok(sent_m: float, held_m: float, step_m: float, *, eps_m: float) -> bool:
    """Is ``held_m`` ``sent_m`` cut toward zero to a multiple of ``step_m`` (within float noise)?"""
    if not (math.isfinite(sent_m) and math.isfinite(held_m)):
        return sent_m == held_m or (math.isnan(sent_m) and math.isnan(held_m))
    if abs(held_m) > eps_m and (held_m > 0) != (sent_m > 0):
        return False
    return -eps_m <= abs(sent_m) - abs(held_m) < step_m + eps_m
