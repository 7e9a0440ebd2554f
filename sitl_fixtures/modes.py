"""Flight-mode tables: the numbers each autopilot puts in HEARTBEAT and DO_SET_MODE.

ArduCopter uses ``custom_mode`` as a plain number (GUIDED 4, AUTO 3,
LOITER 5, RTL 6, LAND 9, ...). PX4 packs a main mode in bits 16-23 and an
AUTO sub-mode in bits 24-31 (px4_custom_mode.h). Names are pymavlink's, so
``mavutil``'s ``flightmode`` and ``SimVehicle.mode_name`` agree.
"""

from __future__ import annotations

from dataclasses import dataclass

# MAV_MODE_FLAG
CUSTOM_MODE_ENABLED = 1
AUTO_ENABLED = 4
GUIDED_ENABLED = 8
STABILIZE_ENABLED = 16
MANUAL_INPUT_ENABLED = 64
SAFETY_ARMED = 128


class Behaviour:
    """What the vehicle does in a mode."""

    HOLD = "hold"  # keep the position held when the mode was entered
    # ArduCopter's pilot modes without RC input: the throttle reads low, so the copter
    # descends where it is (LOITER, ALT_HOLD, POSHOLD) and, once down, disarms
    NO_THROTTLE = "no_throttle"
    GUIDED = "guided"  # follow SET_POSITION_TARGET_* (ArduPilot GUIDED, PX4 OFFBOARD)
    MISSION = "mission"  # fly the stored mission
    RTL = "rtl"  # climb, fly home, land
    LAND = "land"  # descend where it is
    TAKEOFF = "takeoff"  # PX4 AUTO.TAKEOFF: climb, then hold


@dataclass(frozen=True, kw_only=True)
class Mode:
    name: str
    custom_mode: int
    base_flags: int
    behaviour: str
    armable: bool = True


_GUIDED_FLAGS = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | GUIDED_ENABLED
_MANUAL_FLAGS = CUSTOM_MODE_ENABLED | STABILIZE_ENABLED | MANUAL_INPUT_ENABLED

ARDUPILOT_MODES = {m.custom_mode: m for m in (
    Mode(name="STABILIZE", custom_mode=0, base_flags=_MANUAL_FLAGS, behaviour=Behaviour.NO_THROTTLE),
    Mode(name="ALT_HOLD", custom_mode=2, base_flags=_MANUAL_FLAGS, behaviour=Behaviour.NO_THROTTLE),
    # AUTO is not armable unless AUTO_OPTIONS says so (default: not).
    Mode(name="AUTO", custom_mode=3, base_flags=_GUIDED_FLAGS, behaviour=Behaviour.MISSION,
         armable=False),
    Mode(name="GUIDED", custom_mode=4, base_flags=_GUIDED_FLAGS, behaviour=Behaviour.GUIDED),
    Mode(name="LOITER", custom_mode=5, base_flags=_GUIDED_FLAGS, behaviour=Behaviour.NO_THROTTLE),
    Mode(name="RTL", custom_mode=6, base_flags=_GUIDED_FLAGS, behaviour=Behaviour.RTL,
         armable=False),
    Mode(name="LAND", custom_mode=9, base_flags=_GUIDED_FLAGS, behaviour=Behaviour.LAND,
         armable=False),
    Mode(name="POSHOLD", custom_mode=16, base_flags=_MANUAL_FLAGS, behaviour=Behaviour.NO_THROTTLE),
    Mode(name="BRAKE", custom_mode=17, base_flags=_GUIDED_FLAGS, behaviour=Behaviour.HOLD),
)}

PX4_MAIN_MANUAL, PX4_MAIN_ALTCTL, PX4_MAIN_POSCTL, PX4_MAIN_AUTO = 1, 2, 3, 4
PX4_MAIN_OFFBOARD, PX4_MAIN_STABILIZED = 6, 7
PX4_SUB_TAKEOFF, PX4_SUB_LOITER, PX4_SUB_MISSION, PX4_SUB_RTL, PX4_SUB_LAND = 2, 3, 4, 5, 6


def px4_custom_mode(main: int, sub: int = 0) -> int:
    return (main << 16) | (sub << 24)


_PX4_AUTO_FLAGS = CUSTOM_MODE_ENABLED | AUTO_ENABLED | GUIDED_ENABLED | STABILIZE_ENABLED
PX4_MODES = {m.custom_mode: m for m in (
    Mode(name="MANUAL", custom_mode=px4_custom_mode(PX4_MAIN_MANUAL), base_flags=_MANUAL_FLAGS,
         behaviour=Behaviour.HOLD),
    Mode(name="ALTCTL", custom_mode=px4_custom_mode(PX4_MAIN_ALTCTL), base_flags=_MANUAL_FLAGS,
         behaviour=Behaviour.HOLD),
    Mode(name="POSCTL", custom_mode=px4_custom_mode(PX4_MAIN_POSCTL), base_flags=_MANUAL_FLAGS,
         behaviour=Behaviour.HOLD),
    Mode(name="STABILIZED", custom_mode=px4_custom_mode(PX4_MAIN_STABILIZED),
         base_flags=_MANUAL_FLAGS, behaviour=Behaviour.HOLD),
    Mode(name="OFFBOARD", custom_mode=px4_custom_mode(PX4_MAIN_OFFBOARD),
         base_flags=_PX4_AUTO_FLAGS, behaviour=Behaviour.GUIDED),
    Mode(name="TAKEOFF", custom_mode=px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_TAKEOFF),
         base_flags=_PX4_AUTO_FLAGS, behaviour=Behaviour.TAKEOFF),
    Mode(name="LOITER", custom_mode=px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LOITER),
         base_flags=_PX4_AUTO_FLAGS, behaviour=Behaviour.HOLD),
    Mode(name="MISSION", custom_mode=px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_MISSION),
         base_flags=_PX4_AUTO_FLAGS, behaviour=Behaviour.MISSION),
    Mode(name="RTL", custom_mode=px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_RTL),
         base_flags=_PX4_AUTO_FLAGS, behaviour=Behaviour.RTL),
    Mode(name="LAND", custom_mode=px4_custom_mode(PX4_MAIN_AUTO, PX4_SUB_LAND),
         base_flags=_PX4_AUTO_FLAGS, behaviour=Behaviour.LAND),
)}


def table(autopilot: str) -> dict[int, Mode]:
    return ARDUPILOT_MODES if autopilot == "ardupilot" else PX4_MODES


def by_name(autopilot: str, name: str) -> Mode:
    for mode in table(autopilot).values():
        if mode.name == name:
            return mode
    raise KeyError(f"{autopilot} has no mode {name!r}")


def initial(autopilot: str) -> Mode:
    """The mode a freshly booted vehicle reports."""
    return by_name(autopilot, "STABILIZE" if autopilot == "ardupilot" else "LOITER")
