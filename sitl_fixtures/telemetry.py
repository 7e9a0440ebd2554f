"""The periodic messages a vehicle streams, built from the autopilot's state.

Rates are in *protocol* time (wall time by default): a ground station's
link-loss and heartbeat timeouts are wall-clock, so the stream it sees does
not depend on ``speedup``. ``time_boot_ms`` fields carry *sim* time, so
timestamps in the stream line up with :attr:`SimVehicle.track`.
"""

from __future__ import annotations

import math
import struct
from dataclasses import dataclass

from sitl_fixtures import geo
from sitl_fixtures import modes as M

MAV_TYPE_QUADROTOR = 2
MAV_STATE_STANDBY, MAV_STATE_ACTIVE, MAV_STATE_CRITICAL = 3, 4, 5
LANDED_ON_GROUND, LANDED_IN_AIR, LANDED_TAKEOFF, LANDED_LANDING = 1, 2, 3, 4
# SYS_STATUS sensors: gyro, accel, mag, baro, GPS, angular rate, attitude, yaw, z/alt, xy, motors, AHRS
SENSORS = 0x1 | 0x2 | 0x4 | 0x8 | 0x20 | 0x400 | 0x800 | 0x1000 | 0x2000 | 0x4000 | 0x8000 | 0x200000
# MISSION_STATE
MISSION_STATE_NO_MISSION, MISSION_STATE_NOT_STARTED, MISSION_STATE_ACTIVE, MISSION_STATE_COMPLETE = 1, 2, 3, 5


@dataclass(frozen=True, kw_only=True)
class Rates:
    """Stream rates in protocol-time Hz."""

    heartbeat_hz: float = 1.0
    sys_status_hz: float = 1.0
    position_hz: float = 5.0  # GLOBAL_POSITION_INT and LOCAL_POSITION_NED
    home_hz: float = 0.5
    mission_current_hz: float = 1.0
    extended_state_hz: float = 1.0


def heartbeat(mav: object, ap: object) -> object:
    if ap.failsafe:
        state = MAV_STATE_CRITICAL
    else:
        state = MAV_STATE_ACTIVE if ap.airborne else MAV_STATE_STANDBY
    return mav.heartbeat_encode(MAV_TYPE_QUADROTOR, ap.profile.mav_autopilot, ap.base_mode,
                                ap.mode.custom_mode, state, 3)


def sys_status(mav: object) -> object:
    return mav.sys_status_encode(SENSORS, SENSORS, SENSORS, 200, 12600, 1000, 95, 0, 0, 0, 0, 0, 0)


def global_position(mav: object, ap: object, home: tuple, sim_t: float) -> object:
    n, e, d = ap.pos
    vn, ve, vd = ap.body.vel
    lat, lon, alt = geo.ned_to_global(home, n, e, d)
    hdg = 65535
    if math.hypot(vn, ve) > 0.2:
        hdg = int(math.degrees(math.atan2(ve, vn)) % 360 * 100)
    return mav.global_position_int_encode(
        int(sim_t * 1000) & 0xFFFFFFFF, geo.to_deg_e7(lat), geo.to_deg_e7(lon), int(round(alt * 1000)),
        int(round(-d * 1000)), _cm(vn), _cm(ve), _cm(vd), hdg)


def local_position(mav: object, ap: object, sim_t: float) -> object:
    n, e, d = ap.pos
    vn, ve, vd = ap.body.vel
    return mav.local_position_ned_encode(int(sim_t * 1000) & 0xFFFFFFFF, n, e, d, vn, ve, vd)


def home_position(mav: object, home: tuple) -> object:
    return mav.home_position_encode(geo.to_deg_e7(home[0]), geo.to_deg_e7(home[1]),
                                    int(round(home[2] * 1000)), 0.0, 0.0, 0.0, [1.0, 0.0, 0.0, 0.0],
                                    0.0, 0.0, 0.0)


def extended_state(mav: object, ap: object) -> object:
    if not ap.airborne:
        landed = LANDED_ON_GROUND
    elif ap.mode.behaviour == M.Behaviour.LAND:
        landed = LANDED_LANDING
    else:
        landed = LANDED_IN_AIR
    return mav.extended_sys_state_encode(0, landed)


def mission_current(mav: object, ap: object, items: list, opaque: tuple[int, int, int]) -> tuple:
    """MISSION_CURRENT and its extension bytes (mission_id, fence_id, rally_points_id)."""
    first = 1 if ap.profile.home_at_seq0 else 0
    total = max(0, len(items) - first)
    if total == 0:
        state = MISSION_STATE_NO_MISSION
    elif ap.mode.behaviour == M.Behaviour.MISSION and ap.armed:
        state = MISSION_STATE_COMPLETE if ap._mission_done else MISSION_STATE_ACTIVE  # noqa: SLF001
    else:
        state = MISSION_STATE_NOT_STARTED
    mode = 1 if ap.mode.behaviour == M.Behaviour.MISSION else 2
    seq = min(ap.mission_seq, max(len(items) - 1, 0))
    msg = mav.mission_current_encode(seq, total, state, mode)
    ext = struct.pack("<III", *opaque) if ap.profile.opaque_ids else b""
    return msg, ext


def autopilot_version(mav: object, ap: object) -> object:
    # MAV_PROTOCOL_CAPABILITY: MISSION_FLOAT 1, PARAM_FLOAT 2, MISSION_INT 4, COMMAND_INT 8,
    # SET_POSITION_TARGET_LOCAL_NED 128, SET_POSITION_TARGET_GLOBAL_INT 256, MAVLINK2 8192,
    # MISSION_FENCE 16384, MISSION_RALLY 32768
    caps = 1 | 2 | 4 | 8 | 128 | 256 | 8192 | 16384 | 32768
    version = (4 << 24) | (5 << 16) if ap.ap == "ardupilot" else (1 << 24) | (15 << 16)
    return mav.autopilot_version_encode(caps, version, 0, 0, 0, [0] * 8, [0] * 8, [0] * 8, 0, 0,
                                        0x5157 if ap.ap == "ardupilot" else 0x5158)


def _cm(v_m_s: float) -> int:
    return max(-32768, min(32767, int(round(v_m_s * 100))))
