"""The mission file's ``vehicle:`` section: what the aircraft and its autopilot allow."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, fields
from typing import Any

from mbpf_uav.checks import checked_number
from mbpf_uav.errors import ScenarioError

_DEFAULT_MAX_ITEMS = {"ardupilot": 700, "px4": 500}
# Where each autopilot flies home by default: ArduCopter RTL_ALT 1500 cm, PX4 RTL_RETURN_ALT 60 m.
_DEFAULT_RTL_ALT_M = {"ardupilot": 15.0, "px4": 60.0}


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
    decimation_tolerance_m: float = 0.5  # how far a mission may deviate from the planned path
    rtl_alt_m: float | None = None  # the vehicle's RTL altitude above home; None: the autopilot's default

    @property
    def item_limit(self) -> int:
        return self.max_items if self.max_items is not None else _DEFAULT_MAX_ITEMS[self.autopilot]

    @property
    def rtl_altitude_m(self) -> float:
        """Height above home at which ``end: rtl`` flies straight home (must match the vehicle's parameter)."""
        return self.rtl_alt_m if self.rtl_alt_m is not None else _DEFAULT_RTL_ALT_M[self.autopilot]

    @classmethod
    def from_mapping(cls, data: Mapping[str, Any] | None, *, where: str) -> VehicleOptions:
        """Validate a ``vehicle:`` mapping; errors name ``where`` and the key."""
        if data is None:
            return cls()
        if not isinstance(data, Mapping):
            raise ScenarioError(f"{where}: must be a mapping (got {type(data).__name__})")
        known = {f.name for f in fields(cls)}
        for key in data:
            if key not in known:
                raise ScenarioError(f"{where}.{key}: unknown key (known: {', '.join(sorted(known))})")
        out: dict[str, Any] = {}
        for key, value in data.items():
            out[key] = _check(key, value, f"{where}.{key}")
        return cls(**out)


def _positive(value: Any, where: str, *, allow_zero: bool = False) -> float:
    try:
        return checked_number(value, positive=not allow_zero, nonneg=allow_zero)
    except ValueError as exc:
        raise ScenarioError(f"{where}: {exc}") from None


def _check(key: str, value: Any, where: str) -> Any:
    if key == "autopilot":
        if value not in ("ardupilot", "px4"):
            raise ScenarioError(f"{where}: must be 'ardupilot' or 'px4' (got {value!r})")
        return value
    if key == "end":
        if value not in ("rtl", "land", "loiter"):
            raise ScenarioError(f"{where}: must be 'rtl', 'land' or 'loiter' (got {value!r})")
        return value
    if key == "max_items":
        if isinstance(value, bool) or not isinstance(value, int) or value < 3:
            raise ScenarioError(f"{where}: must be a whole number >= 3 (got {value!r})")
        return value
    if key in ("takeoff_alt_m", "max_jerk_m_s3", "rtl_alt_m") and value is None:
        return None
    if key == "hold_s":
        return _positive(value, where, allow_zero=True)
    return _positive(value, where)
