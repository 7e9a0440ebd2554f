"""Configuration of the simulated vehicle: one frozen record per concern.

``SimConfig`` is what a caller chooses (port, speed-up, limits, key);
``FlavourProfile`` is what an autopilot family does on the wire (which
request message it sends, how long it waits, whether uploads are atomic).
The two profiles below carry the facts in docs/autopilots.md.

Two clocks
----------
* **sim time** runs at ``speedup`` x wall time. Flight dynamics, the
  ``arm_delay_s`` and waypoint hold times use it.
* **protocol time** runs at ``protocol_speedup`` x wall time (1.0 by
  default, i.e. wall time). Everything that judges the *ground station's*
  pace uses it: mission re-request / cancel timers, the PX4 offboard-loss
  and ArduPilot guided-velocity timeouts, the PX4 pre-flight auto-disarm
  and the telemetry rates. A client's retry logic is therefore judged
  against the vehicle's real re-request pace even when the flight runs
  twenty times faster. ``protocol_speedup=None`` makes protocol time follow
  ``speedup`` instead (every timer scaled, as a faster-than-real-time SITL does).
"""

from __future__ import annotations

import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from types import MappingProxyType

from mbpf_uav.vehicle_options import (
    DEFAULT_RTL_ALT_M,  # one value for the planner and the simulated vehicle
)

ARDUPILOT = "ardupilot"
PX4 = "px4"

# MAV_PARAM_TYPE
PARAM_INT8, PARAM_INT32, PARAM_REAL32 = 2, 6, 9

DEFAULT_HOME = (-35.363261, 149.165230, 584.0)
TIMER_EVENTS_KEPT = 256  # the newest timer events a SimVehicle remembers for tests


@dataclass(frozen=True, kw_only=True)
class FlavourProfile:
    """How one autopilot family behaves on the mission and command protocols."""

    name: str
    mav_autopilot: int  # MAV_AUTOPILOT enum value sent in HEARTBEAT
    max_items: int  # items per mission type before MAV_MISSION_NO_SPACE
    item_retry_s: float  # protocol time without an item before re-requesting it
    transfer_timeout_s: float  # protocol time without an item before giving up
    request_int: bool  # first request of a vehicle's life: MISSION_REQUEST_INT (51) or MISSION_REQUEST (40)
    request_follows_items: bool  # later requests match the last item message received (PX4's _int_mode)
    home_at_seq0: bool  # mission item 0 is the home position
    atomic_upload: bool  # keep the old plan until the new one is complete
    opaque_ids: bool  # send a plan-version id in ACK / COUNT / CURRENT
    strips_int_frames: bool  # read frames back without the _INT suffix
    rejects_nan_params: bool  # NaN/Inf params -> MAV_MISSION_INVALID_PARAMn
    offboard_loss_s: float  # protocol time without a setpoint before leaving offboard
    guided_velocity_timeout_s: float  # protocol time a velocity target is held
    preflight_disarm_s: float  # protocol time armed on the ground before auto-disarm (0: never)
    rtl_alt_m: float  # return altitude above home (the default of rtl_alt_param)
    takeoff_default_alt_m: float  # takeoff height when NAV_TAKEOFF gives none
    rtl_alt_param: str  # the parameter that holds the return altitude
    rtl_alt_param_scale_m: float  # metres per unit of that parameter
    params_bytewise: bool  # integer parameters travel as their bytes in PARAM_VALUE's float (PX4)
    params: Mapping[str, tuple[float, int]] = field(default_factory=dict)  # name -> (default, MAV_PARAM_TYPE)


ARDUPILOT_PROFILE = FlavourProfile(
    name=ARDUPILOT,
    mav_autopilot=3,  # MAV_AUTOPILOT_ARDUPILOTMEGA
    max_items=700,
    item_retry_s=1.0,
    transfer_timeout_s=8.0,
    request_int=False,
    request_follows_items=False,  # always MISSION_REQUEST
    home_at_seq0=True,
    atomic_upload=False,
    opaque_ids=False,
    strips_int_frames=True,
    rejects_nan_params=True,
    offboard_loss_s=0.0,  # ArduPilot has no offboard mode; guided targets time out instead
    guided_velocity_timeout_s=3.0,  # GUID_TIMEOUT
    preflight_disarm_s=10.0,  # DISARM_DELAY: armed and landed this long -> disarm
    rtl_alt_m=DEFAULT_RTL_ALT_M["ardupilot"],  # RTL_ALT 1500 cm: the value the planner checks
    takeoff_default_alt_m=10.0,
    rtl_alt_param="RTL_ALT",
    rtl_alt_param_scale_m=0.01,
    params_bytewise=False,
    # the real ArduCopter SITL's defaults (PARAM_REQUEST_READ, copter.parm loaded)
    params=MappingProxyType({
        "SYSID_THISMAV": (1.0, PARAM_INT8), "RTL_ALT": (DEFAULT_RTL_ALT_M["ardupilot"] * 100.0, PARAM_INT32),
        "FENCE_ENABLE": (0.0, PARAM_INT8), "FENCE_TYPE": (7.0, PARAM_INT8), "FENCE_ACTION": (1.0, PARAM_INT8),
        "WPNAV_SPEED": (1000.0, PARAM_REAL32), "WPNAV_RADIUS": (200.0, PARAM_REAL32),
        "GUID_TIMEOUT": (3.0, PARAM_REAL32),
    }),
)

PX4_PROFILE = FlavourProfile(
    name=PX4,
    mav_autopilot=12,  # MAV_AUTOPILOT_PX4
    max_items=500,
    item_retry_s=0.25,
    transfer_timeout_s=5.0,
    request_int=False,  # observed: the first upload's first request is MISSION_REQUEST, ...
    request_follows_items=True,  # ... and MISSION_REQUEST_INT once a MISSION_ITEM_INT came
    home_at_seq0=False,
    atomic_upload=True,
    opaque_ids=True,
    strips_int_frames=False,
    rejects_nan_params=False,
    offboard_loss_s=1.0,  # COM_OF_LOSS_T
    guided_velocity_timeout_s=0.0,  # offboard loss covers it
    preflight_disarm_s=10.0,  # COM_DISARM_PRFLT
    rtl_alt_m=DEFAULT_RTL_ALT_M["px4"],  # RTL_RETURN_ALT: 30 m on the real PX4 SITL (rc.mc_defaults)
    takeoff_default_alt_m=2.5,  # MIS_TAKEOFF_ALT
    rtl_alt_param="RTL_RETURN_ALT",
    rtl_alt_param_scale_m=1.0,
    params_bytewise=True,
    # the real PX4 SITL's values (SIH quadrotor, PARAM_REQUEST_READ)
    params=MappingProxyType({
        "RTL_RETURN_ALT": (DEFAULT_RTL_ALT_M["px4"], PARAM_REAL32), "GF_ACTION": (2.0, PARAM_INT32),
        "MIS_TAKEOFF_ALT": (2.5, PARAM_REAL32), "COM_OF_LOSS_T": (1.0, PARAM_REAL32),
        "NAV_ACC_RAD": (2.0, PARAM_REAL32),
    }),
)

PROFILES = {ARDUPILOT: ARDUPILOT_PROFILE, PX4: PX4_PROFILE}


@dataclass(frozen=True, kw_only=True)
class SimConfig:
    """Everything a caller may choose about one simulated vehicle."""

    autopilot: str = ARDUPILOT  # "ardupilot" or "px4"
    port: int = 0  # UDP port on 127.0.0.1; 0 picks a free one
    speedup: float = 1.0  # sim seconds per wall second (flight dynamics)
    protocol_speedup: float | None = 1.0  # protocol s per wall s (timers judging the GCS); None: = speedup
    home: tuple[float, float, float] = DEFAULT_HOME  # lat_deg, lon_deg, alt_amsl_m
    home_set: bool = True  # False: no home yet (no GPS fix): HOME_POSITION neither streamed nor answered
    arm_delay_s: float = 0.0  # sim seconds after start before arming is allowed
    max_items: int | None = None  # None: the flavour's limit
    signing_key: bytes | None = None  # 32 bytes: accept only correctly signed messages
    utc_clock_s: Callable[[], float] = time.time  # UTC s now; the signing timestamp follows it
    max_speed_m_s: float = 12.0  # horizontal and 3-D speed limit
    max_climb_m_s: float = 2.5  # vertical speed limit upwards (WPNAV_SPEED_UP)
    max_descent_m_s: float = 1.5  # vertical speed limit downwards (WPNAV_SPEED_DN)
    max_accel_m_s2: float = 4.0  # acceleration limit
    land_speed_m_s: float = 1.0  # descent speed in LAND
    # ArduCopter LOITER / ALT_HOLD / POSHOLD / STABILIZE without RC: throttle low, descend at
    # PILOT_SPEED_UP (PILOT_SPEED_DN 0 means the same): 2.5 m/s (the body's descent limit applies)
    no_rc_descent_m_s: float = 2.5
    default_acceptance_m: float = 2.0  # waypoint radius when param2 is 0 (WPNAV_RADIUS)
    physics_dt_s: float = 0.05  # sim-time integration step (track sampled at 1/dt)
    system_id: int = 1
    component_id: int = 1
    seed: int = 0
    params: tuple[tuple[str, float], ...] = ()  # (name, value) overriding the flavour's defaults

    def __post_init__(self) -> None:
        if self.autopilot not in PROFILES:
            raise ValueError(f"autopilot must be one of {sorted(PROFILES)} (got {self.autopilot!r})")
        if self.speedup <= 0 or (self.protocol_speedup is not None and self.protocol_speedup <= 0):
            raise ValueError("speedup and protocol_speedup must be > 0")
        if self.signing_key is not None and len(self.signing_key) != 32:
            raise ValueError(f"signing_key must be 32 bytes (got {len(self.signing_key)})")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be 0..65535 (got {self.port})")
        if self.max_items is not None and self.max_items < 0:
            raise ValueError("max_items must be >= 0")
        unknown = sorted({name for name, _ in self.params} - set(self.profile.params))
        if unknown:
            raise ValueError(f"unknown {self.autopilot} parameter(s) {unknown} (known: {sorted(self.profile.params)})")

    @property
    def protocol_rate(self) -> float:
        """Protocol seconds per wall second."""
        return self.speedup if self.protocol_speedup is None else self.protocol_speedup

    @property
    def profile(self) -> FlavourProfile:
        return PROFILES[self.autopilot]

    @property
    def item_limit(self) -> int:
        return self.profile.max_items if self.max_items is None else self.max_items
