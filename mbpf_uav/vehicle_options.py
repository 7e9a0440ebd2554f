"""The mission file's ``vehicle:`` section: what the aircraft and its autopilot allow."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

import numpy as np

from mbpf_uav.autopilots import KNOWN, profile_for
from mbpf_uav.checks import Reader
from mbpf_uav.geo import GeoOrigin, geodetic_to_enu

# Where each autopilot flies home by default (its profile's RTL parameter default); the simulated
# vehicle in sitl_fixtures uses these same values. `upload` reads the vehicle's own value instead.
DEFAULT_RTL_ALT_M = {name: profile_for(name).default_rtl_alt_m for name in KNOWN}


@dataclass(frozen=True, kw_only=True)
class VehicleOptions:
    autopilot: str = "ardupilot"  # ardupilot | px4
    cruise_speed_m_s: float = 5.0  # DO_CHANGE_SPEED and the offboard cruise speed
    takeoff_alt_m: float | None = None  # None: the first path altitude (relative to home)
    acceptance_radius_m: float = 1.0  # NAV_WAYPOINT param2
    hold_s: float = 0.0  # NAV_WAYPOINT param1
    end: str = "loiter"  # loiter | land | rtl (hold at the goal: what both autopilots do after a mission)
    max_items: int | None = None  # None: 700 for ArduPilot, 500 for PX4
    max_accel_m_s2: float = 2.0  # offboard trajectory limit
    max_jerk_m_s3: float | None = None  # optional offboard jerk limit
    max_climb_m_s: float = 2.5  # offboard upward speed bound (ArduCopter WPNAV_SPEED_UP; PX4 allows 3)
    max_descent_m_s: float = 1.5  # offboard downward speed bound (ArduCopter WPNAV_SPEED_DN, PX4 MPC_Z_VEL_MAX_DN)
    decimation_tolerance_m: float = 0.5  # how far a mission may deviate from the planned path
    rtl_alt_m: float | None = None  # the vehicle's RTL altitude above home; None: the autopilot's default
    launch: tuple[float, float] | None = None  # ENU m where the vehicle stands before the climb; None: below the start

    @property
    def item_limit(self) -> int | None:
        return self.max_items if self.max_items is not None else profile_for(self.autopilot).max_items

    @property
    def rtl_altitude_m(self) -> float:
        """Height above home at which ``end: rtl`` flies straight home (must match the vehicle's parameter)."""
        if self.rtl_alt_m is not None:
            return self.rtl_alt_m
        default = profile_for(self.autopilot).default_rtl_alt_m
        if default is None:  # an autopilot we do not plan for: the reader refuses `end: rtl` without rtl_alt_m
            raise ValueError(f"no RTL altitude known for autopilot {self.autopilot!r}: give vehicle.rtl_alt_m")
        return default

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, *, where: str = "vehicle", reader: Reader | None = None,
                     origin: GeoOrigin | None = None) -> VehicleOptions:
        """Validate a ``vehicle:`` mapping; errors name the file, ``where`` and the key.

        ``origin`` (home) converts a ``launch: {lat_deg, lon_deg}`` to ENU metres.
        """
        r = reader or Reader("<mission>")
        if data is None:
            return cls()
        known = {f.name for f in fields(cls)}
        r.mapping(data, where, known)
        out: dict[str, Any] = {}
        for key, value in data.items():
            out[key] = _check(r, key, value, f"{where}.{key}", origin)
        return cls(**out)


def _check(r: Reader, key: str, value: Any, where: str, origin: GeoOrigin | None) -> Any:
    if key == "autopilot":
        return r.choice(value, where, KNOWN)
    if key == "end":
        return r.choice(value, where, ("rtl", "land", "loiter"))
    if key == "max_items":
        return r.integer(value, where, minimum=3, maximum=65_535)
    if key in ("takeoff_alt_m", "max_jerk_m_s3", "rtl_alt_m", "launch") and value is None:
        return None
    if key == "launch":
        return _launch(r, value, where, origin)
    if key == "hold_s":
        return r.number(value, where, nonneg=True, maximum=3600.0)
    return r.number(value, where, positive=True)


def _launch(r: Reader, value: Any, where: str, origin: GeoOrigin | None) -> tuple[float, float]:
    """``launch: [x, y]`` (ENU m) or ``{lat_deg, lon_deg}``: where the vehicle stands before the climb."""
    if isinstance(value, dict):
        r.mapping(value, where, {"lat_deg", "lon_deg"}, {"lat_deg", "lon_deg"})
        lat = r.number(value["lat_deg"], f"{where}.lat_deg", minimum=-90.0, maximum=90.0)
        lon = r.number(value["lon_deg"], f"{where}.lon_deg", minimum=-180.0, maximum=180.0)
        if origin is None:
            raise r.fail(where, "a latitude/longitude needs the mission's home")
        e = geodetic_to_enu(origin, np.array([lat]), np.array([lon]), np.array([0.0])).reshape(-1)
        return float(e[0]), float(e[1])
    v = r.vector(value, where, 2)
    return float(v[0]), float(v[1])
