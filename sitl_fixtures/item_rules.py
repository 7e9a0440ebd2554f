"""What each autopilot accepts in a mission item, and how it reads it back.

``check_item`` answers the MAV_MISSION_RESULT the real autopilot gives for
one item; ``stored_form`` is the item as that autopilot hands it back on
download. Both work on dicts with MISSION_ITEM_INT field names. Every rule
below was observed on the real SITLs (ArduCopter V4.7.0-dev master
90700977c553, PX4 v1.16.0 SIH) for every item kind the planner sends.

ArduPilot (AP_Mission::mavlink_int_to_mission_cmd, sanity_check_params):
mission items take global frames or MAV_FRAME_MISSION (2); fence and rally
items need a global frame (2 -> UNSUPPORTED_FRAME); local frames ->
UNSUPPORTED_FRAME; NaN/Inf param1..4 -> INVALID_PARAM1..4 except the yaw
(param4) of NAV_WAYPOINT/NAV_LAND/NAV_TAKEOFF; latitude/longitude out of
range -> INVALID_PARAM5_X / INVALID_PARAM6_Y; unknown command -> UNSUPPORTED.
Read-back: position items drop the ``_INT`` suffix of the frame (6 -> 3),
their altitude is cut to the centimetre toward zero (10.4684 -> 10.46,
-3.4567 -> -3.45); items without a position (DO_CHANGE_SPEED, RTL) read back
with frame 0; mission items with autocontinue 1; NAV_WAYPOINT keeps its hold
(param1, whole seconds) but not param2/param3 (Copter: 0); NAV_LAND's param4
0 reads back 1; fence items read back with frame 0, autocontinue 0 and no
altitude; rally points with the frame's ``_INT`` dropped, autocontinue 0 and
the altitude cut to the whole metre toward zero (25.7 -> 25).

PX4 (MavlinkMissionManager::parse_mavlink_mission_item): a global frame
(0/3/5/6) only for commands with a position, MAV_FRAME_MISSION (2) only for
commands without one; the other combinations -> UNSUPPORTED, any other frame
-> UNSUPPORTED_FRAME. NaN is "unset" and accepted. Read-back: as sent, except
NAV_WAYPOINT's param3 (0) and fence items (frame 5, autocontinue 0).
"""

from __future__ import annotations

import math
import struct

# MAV_MISSION_RESULT
ACCEPTED = 0
ERROR = 1
UNSUPPORTED_FRAME = 2
UNSUPPORTED = 3
NO_SPACE = 4
INVALID = 5
INVALID_PARAM1 = 6
INVALID_PARAM5_X = 10
INVALID_PARAM6_Y = 11
INVALID_PARAM7 = 12
INVALID_SEQUENCE = 13
DENIED = 14
OPERATION_CANCELLED = 15

MISSION, FENCE, RALLY = 0, 1, 2
MISSION_TYPE_ALL = 255

NAV_WAYPOINT = 16
NAV_LOITER_UNLIM = 17
NAV_LOITER_TURNS = 18
NAV_LOITER_TIME = 19
NAV_RETURN_TO_LAUNCH = 20
NAV_LAND = 21
NAV_TAKEOFF = 22
NAV_LOITER_TO_ALT = 31
NAV_SPLINE_WAYPOINT = 82
NAV_DELAY = 93
CONDITION_DELAY = 112
CONDITION_DISTANCE = 114
CONDITION_YAW = 115
DO_JUMP = 177
DO_CHANGE_SPEED = 178
DO_SET_HOME = 179
DO_SET_RELAY = 181
DO_REPEAT_RELAY = 182
DO_SET_SERVO = 183
DO_REPEAT_SERVO = 184
DO_LAND_START = 189
DO_SET_ROI = 201
DO_DIGICAM_CONFIGURE = 202
DO_DIGICAM_CONTROL = 203
DO_MOUNT_CONTROL = 205
DO_SET_CAM_TRIGG_DIST = 206
DO_FENCE_ENABLE = 207
DO_GRIPPER = 211
DO_AUTOTUNE_ENABLE = 212
DO_SET_CAM_TRIGG_INTERVAL = 214
DO_GIMBAL_MANAGER_PITCHYAW = 1000
IMAGE_START_CAPTURE = 2000
IMAGE_STOP_CAPTURE = 2001
REQUEST_CAMERA_INFORMATION = 2003
DO_VTOL_TRANSITION = 3000
FENCE_RETURN_POINT = 5000
FENCE_POLYGON_INCLUSION = 5001
FENCE_POLYGON_EXCLUSION = 5002
FENCE_CIRCLE_INCLUSION = 5003
FENCE_CIRCLE_EXCLUSION = 5004
RALLY_POINT = 5100

# Commands whose x/y/z are a position.
LOCATED = frozenset({
    NAV_WAYPOINT, NAV_LOITER_UNLIM, NAV_LOITER_TURNS, NAV_LOITER_TIME, NAV_LAND,
    NAV_TAKEOFF, NAV_LOITER_TO_ALT, NAV_SPLINE_WAYPOINT, DO_SET_HOME, DO_LAND_START, DO_SET_ROI,
    FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION, FENCE_CIRCLE_INCLUSION,
    FENCE_CIRCLE_EXCLUSION, RALLY_POINT,
})
# Of those, the ones the vehicle flies to (NAV_*); a DO_* with a position (ROI, home) takes effect at once.
FLOWN = frozenset(c for c in LOCATED if c < 100)

# ArduCopter's read-back of each mission command: what becomes of param1..param4 and, for commands
# without a position, of z (param7). KEEP: as sent; a number: always that; a function: of the sent
# value. Recorded from the real ArduCopter SITL (4.7.0-dev 90700977c553) by uploading each command
# with params 1, 2, 3, 4 and z 7 (and 0 for the flags) and downloading it again; the same script
# runs against both in tests/test_readback_sim_vs_real.py. The flag rules are the simplest that
# fit those values (ArduPilot stores those params as bits or signs).
KEEP = "keep"


def _flag(v: float) -> float:
    return 1.0 if v > 0 else 0.0


def _sign(v: float) -> float:
    return -1.0 if v < 0 else 1.0


_0 = 0.0
ARDUPILOT_PARAMS = {
    NAV_WAYPOINT: (KEEP, _0, _0, _0),
    NAV_LOITER_UNLIM: (_0, _0, KEEP, _0),
    NAV_LOITER_TURNS: (KEEP, _0, KEEP, _flag),
    NAV_LOITER_TIME: (KEEP, _0, _sign, _flag),
    NAV_RETURN_TO_LAUNCH: (_0, _0, _0, _0),
    NAV_LAND: (KEEP, _0, _0, 1.0),
    NAV_TAKEOFF: (KEEP, _0, _0, _0),
    NAV_LOITER_TO_ALT: (_0, KEEP, _0, _flag),
    NAV_SPLINE_WAYPOINT: (KEEP, _0, _0, _0),
    NAV_DELAY: (KEEP, KEEP, KEEP, KEEP),
    CONDITION_DELAY: (KEEP, _0, _0, _0),
    CONDITION_DISTANCE: (KEEP, _0, _0, _0),
    CONDITION_YAW: (KEEP, KEEP, KEEP, KEEP),
    DO_JUMP: (KEEP, KEEP, _0, _0),
    DO_CHANGE_SPEED: (KEEP, KEEP, KEEP, _0),
    DO_SET_HOME: (KEEP, _0, _0, _0),
    DO_SET_RELAY: (KEEP, KEEP, _0, _0),
    DO_REPEAT_RELAY: (KEEP, KEEP, KEEP, _0),
    DO_SET_SERVO: (KEEP, KEEP, _0, _0),
    DO_REPEAT_SERVO: (KEEP, KEEP, KEEP, KEEP),
    DO_LAND_START: (_0, _0, _0, _0),
    DO_SET_ROI: (KEEP, _0, _0, _0),
    DO_DIGICAM_CONFIGURE: (KEEP, KEEP, KEEP, KEEP),
    DO_DIGICAM_CONTROL: (KEEP, KEEP, KEEP, KEEP),
    DO_MOUNT_CONTROL: (KEEP, KEEP, KEEP, _0),
    DO_SET_CAM_TRIGG_DIST: (KEEP, _0, KEEP, _0),
    DO_FENCE_ENABLE: (KEEP, _0, _0, _0),
    DO_GRIPPER: (KEEP, KEEP, _0, _0),
    DO_AUTOTUNE_ENABLE: (KEEP, _0, _0, _0),
    DO_GIMBAL_MANAGER_PITCHYAW: (KEEP, KEEP, KEEP, KEEP),
    IMAGE_START_CAPTURE: (KEEP, KEEP, KEEP, KEEP),
    IMAGE_STOP_CAPTURE: (KEEP, _0, _0, _0),
    DO_VTOL_TRANSITION: (KEEP, _0, _0, _0),
}
# z of the commands without a position: dropped (0) but for these
ARDUPILOT_Z = {DO_DIGICAM_CONFIGURE: KEEP, DO_GIMBAL_MANAGER_PITCHYAW: KEEP, DO_MOUNT_CONTROL: 2.0}

# PX4's (v1.16.0 SIH, recorded the same way): it keeps z of every command, and refuses the
# commands not listed (UNSUPPORTED), NAV_LOITER_TURNS, NAV_SPLINE_WAYPOINT and CONDITION_YAW
# included. DO_SET_ROI only with param1 0 (none) or 3 (location): anything else INVALID_PARAM1.
_ALL = (KEEP, KEEP, KEEP, KEEP)
PX4_PARAMS = {
    NAV_WAYPOINT: (KEEP, KEEP, _0, KEEP),
    NAV_LOITER_UNLIM: (_0, _0, KEEP, KEEP),
    NAV_LOITER_TIME: (KEEP, _flag, KEEP, _flag),
    NAV_RETURN_TO_LAUNCH: _ALL,
    NAV_LAND: (_0, KEEP, _0, KEEP),
    NAV_TAKEOFF: (_0, _0, _0, KEEP),
    NAV_LOITER_TO_ALT: (KEEP, KEEP, _0, _flag),
    DO_SET_ROI: (_0, _0, _0, _0),
    **{c: _ALL for c in (NAV_DELAY, CONDITION_DELAY, CONDITION_DISTANCE, DO_JUMP, DO_CHANGE_SPEED,
                         DO_DIGICAM_CONTROL, DO_MOUNT_CONTROL, DO_SET_CAM_TRIGG_DIST, DO_GRIPPER,
                         DO_SET_CAM_TRIGG_INTERVAL, DO_GIMBAL_MANAGER_PITCHYAW, IMAGE_START_CAPTURE,
                         IMAGE_STOP_CAPTURE, REQUEST_CAMERA_INFORMATION, DO_VTOL_TRANSITION)},
}
PX4_ROI_MODES = (0.0, 3.0)  # MAV_ROI_NONE, MAV_ROI_LOCATION


def _held(rule, sent: float) -> float:
    if rule == KEEP:
        return sent
    return float(rule(sent)) if callable(rule) else float(rule)


SUPPORTED_MISSION = {"ardupilot": frozenset(ARDUPILOT_PARAMS), "px4": frozenset(PX4_PARAMS)}
SUPPORTED = {
    MISSION: frozenset(ARDUPILOT_PARAMS) | frozenset(PX4_PARAMS),
    FENCE: frozenset({
        FENCE_RETURN_POINT, FENCE_POLYGON_INCLUSION, FENCE_POLYGON_EXCLUSION,
        FENCE_CIRCLE_INCLUSION, FENCE_CIRCLE_EXCLUSION,
    }),
    RALLY: frozenset({RALLY_POINT}),
}

# MAV_FRAME
FRAME_GLOBAL = 0
FRAME_LOCAL_NED = 1
FRAME_MISSION = 2
FRAME_GLOBAL_RELATIVE_ALT = 3
FRAME_GLOBAL_INT = 5
FRAME_GLOBAL_RELATIVE_ALT_INT = 6
FRAME_GLOBAL_TERRAIN_ALT = 10
FRAME_GLOBAL_TERRAIN_ALT_INT = 11

STRIP_INT = {FRAME_GLOBAL_INT: FRAME_GLOBAL, FRAME_GLOBAL_RELATIVE_ALT_INT: FRAME_GLOBAL_RELATIVE_ALT,
             FRAME_GLOBAL_TERRAIN_ALT_INT: FRAME_GLOBAL_TERRAIN_ALT}
GLOBAL_FRAMES_ARDUPILOT = frozenset({0, 3, 5, 6, 10, 11})
GLOBAL_FRAMES_PX4 = frozenset({0, 3, 5, 6})
AMSL_FRAMES = frozenset({FRAME_GLOBAL, FRAME_GLOBAL_INT})
GLOBAL_FRAMES_ALL = frozenset({0, 3, 5, 6, 10, 11})

# ArduPilot lets param4 (yaw) be NaN for these.
_YAW_MAY_BE_NAN = frozenset({NAV_WAYPOINT, NAV_LAND, NAV_TAKEOFF})

FIELDS = ("seq", "frame", "command", "current", "autocontinue", "param1", "param2",
          "param3", "param4", "x", "y", "z", "mission_type")


def item_from_message(msg: object, mission_type: int) -> dict:
    """A MISSION_ITEM_INT-shaped dict from a received MISSION_ITEM or MISSION_ITEM_INT."""
    item = {name: getattr(msg, name) for name in FIELDS if name != "mission_type"}
    item["mission_type"] = mission_type
    if msg.get_type() == "MISSION_ITEM":  # float lat/lon in degrees
        if item["frame"] in GLOBAL_FRAMES_ALL and item["command"] in LOCATED:
            item["x"] = _deg_e7(item["x"])
            item["y"] = _deg_e7(item["y"])
        else:
            item["x"] = _int_or_zero(item["x"])
            item["y"] = _int_or_zero(item["y"])
    return item


def _deg_e7(v: float) -> int:
    if not math.isfinite(v):
        return 2**31 - 1  # out of range: rejected as INVALID_PARAM5_X/6_Y where it matters
    return max(-(2**31), min(2**31 - 1, int(round(v * 1e7))))


def _int_or_zero(v: float) -> int:
    return int(v) if math.isfinite(v) and abs(v) < 2**31 else 0


def check_item(item: dict, *, autopilot: str) -> int:
    """The MAV_MISSION_RESULT the autopilot answers for this item."""
    mission_type = item["mission_type"]
    command = item["command"]
    supported = SUPPORTED_MISSION.get(autopilot) if mission_type == MISSION else SUPPORTED.get(mission_type)
    if command not in (supported or frozenset()):
        return UNSUPPORTED
    located = command in LOCATED
    frame = item["frame"]
    if autopilot == "ardupilot":
        ok_frames = GLOBAL_FRAMES_ARDUPILOT | ({FRAME_MISSION} if mission_type == MISSION else set())
        if located and frame not in ok_frames:
            return UNSUPPORTED_FRAME
        for i in range(4):
            if i == 3 and command in _YAW_MAY_BE_NAN:
                continue
            if not math.isfinite(item[f"param{i + 1}"]):
                return INVALID_PARAM1 + i
        if located:
            if not -90 * 10**7 <= item["x"] <= 90 * 10**7:
                return INVALID_PARAM5_X
            if not -180 * 10**7 <= item["y"] <= 180 * 10**7:
                return INVALID_PARAM6_Y
            if not math.isfinite(item["z"]):
                return INVALID_PARAM7
        return ACCEPTED
    # PX4: position commands in global frames, the others in MAV_FRAME_MISSION only
    if command == DO_SET_ROI and item["param1"] not in PX4_ROI_MODES:
        return INVALID_PARAM1
    if frame in GLOBAL_FRAMES_PX4:
        return ACCEPTED if located else UNSUPPORTED
    if frame == FRAME_MISSION:
        return UNSUPPORTED if located else ACCEPTED
    return UNSUPPORTED_FRAME


def _f32(v: float) -> float:
    return struct.unpack("<f", struct.pack("<f", v))[0]


def _cut(z: float, units_per_m: float) -> float:
    """ArduPilot's integer storage: float32 ``z * units`` cut toward zero, read back as float32."""
    if not math.isfinite(z):
        return z
    return _f32(math.trunc(_f32(_f32(z) * units_per_m)) / units_per_m)


def stored_form(item: dict, *, autopilot: str) -> dict:
    """The item as the autopilot reads it back (see the module docstring)."""
    out = dict(item)
    out["current"] = 0
    mission_type, command = out["mission_type"], out["command"]
    if autopilot == "ardupilot":
        if mission_type == FENCE:
            out.update(frame=FRAME_GLOBAL, autocontinue=0, z=0.0)
        elif mission_type == RALLY:
            out.update(frame=STRIP_INT.get(out["frame"], out["frame"]), autocontinue=0, z=_cut(out["z"], 1.0))
        else:
            if command in LOCATED:
                frame = FRAME_GLOBAL if out["frame"] == FRAME_MISSION else STRIP_INT.get(out["frame"], out["frame"])
                out.update(frame=frame, z=_cut(out["z"], 100.0))
            else:
                out.update(frame=FRAME_GLOBAL, z=_held(ARDUPILOT_Z.get(command, _0), out["z"]))
            out["autocontinue"] = 1
            rules = ARDUPILOT_PARAMS.get(command, (KEEP,) * 4)
            for i, rule in enumerate(rules):
                out[f"param{i + 1}"] = _held(rule, out[f"param{i + 1}"])
            if command == NAV_WAYPOINT:  # the hold, in whole seconds
                out["param1"] = float(max(0, min(65535, round(out["param1"]))))
        return out
    if mission_type == FENCE:
        out.update(frame=FRAME_GLOBAL_INT, autocontinue=0)
    elif mission_type == MISSION:
        for i, rule in enumerate(PX4_PARAMS.get(command, _ALL)):
            out[f"param{i + 1}"] = _held(rule, out[f"param{i + 1}"])
    return out


def home_item(home: tuple[float, float, float]) -> dict:
    """ArduPilot's item 0: the real home, AMSL, frame 0."""
    return {"seq": 0, "frame": FRAME_GLOBAL, "command": NAV_WAYPOINT, "current": 0,
            "autocontinue": 1, "param1": 0.0, "param2": 0.0, "param3": 0.0, "param4": 0.0,
            "x": int(round(home[0] * 1e7)), "y": int(round(home[1] * 1e7)),
            "z": float(home[2]), "mission_type": MISSION}
