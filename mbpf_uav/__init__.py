"""mbpf-uav: plan collision-free quadrotor paths with MBPF and deliver them over MAVLink.

The public API of the core (numpy/scipy only), each name imported on first
use. The MAVLink side lives in ``mbpf_uav.mavlink`` and is imported on demand,
so importing this package never loads pymavlink, mavsdk or matplotlib.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from mbpf_uav.errors import (
    CommandError,
    ConnectError,
    EndpointError,
    FarHomeError,
    FormatError,
    LinkError,
    MbpfError,
    MissingExtraError,
    MissionBuildError,
    MissionCancelled,
    MissionRejected,
    MissionTimeout,
    MissionTransferError,
    OffboardError,
    ScenarioError,
    UnsafePathError,
    VerifyError,
)

if TYPE_CHECKING:
    from mbpf_uav.field import Field, safe_distance_m
    from mbpf_uav.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu
    from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionLists, MissionType
    from mbpf_uav.mission import (
        MissionPlan,
        mission_for_scenario,
        mission_from_path,
        to_mavlink_items,
    )
    from mbpf_uav.path import PlannedPath
    from mbpf_uav.path import PlannedPath as Path
    from mbpf_uav.planner import (
        DensifyConfig,
        PlannerConfig,
        PlanResult,
        PlanStatus,
        SnakeConfig,
        TightenConfig,
        gate,
        plan,
        plan_scenario,
    )
    from mbpf_uav.scenario import Scenario, load_scenario
    from mbpf_uav.trajectory import Limits, Setpoint, Trajectory, trajectory_from_path
    from mbpf_uav.vehicle_options import VehicleOptions
    from mbpf_uav.world import Bounds, Box, Cylinder, Prism, Sphere, World, YawedBox

# Where each public name lives. They are imported on first use (PEP 562), so
# ``mbpf-uav --help`` and ``import mbpf_uav.errors`` do not load numpy and scipy.
_HOMES = {
    "mbpf_uav.field": ("Field", "safe_distance_m"),
    "mbpf_uav.geo": ("GeoOrigin", "enu_to_geodetic", "geodetic_to_enu"),
    "mbpf_uav.items": ("Cmd", "Frame", "MissionItemInt", "MissionLists", "MissionType"),
    "mbpf_uav.mission": ("MissionPlan", "mission_for_scenario", "mission_from_path",
                         "to_mavlink_items"),
    "mbpf_uav.path": ("PlannedPath",),
    "mbpf_uav.planner": ("DensifyConfig", "PlannerConfig", "PlanResult", "PlanStatus", "SnakeConfig",
                         "TightenConfig", "gate", "plan", "plan_scenario"),
    "mbpf_uav.scenario": ("Scenario", "load_scenario"),
    "mbpf_uav.trajectory": ("Limits", "Setpoint", "Trajectory", "trajectory_from_path"),
    "mbpf_uav.vehicle_options": ("VehicleOptions",),
    "mbpf_uav.world": ("Bounds", "Box", "Cylinder", "Prism", "Sphere", "World", "YawedBox"),
}
_LAZY = {name: module for module, names in _HOMES.items() for name in names}
_RENAMED = {"Path": "PlannedPath"}  # the old name of path.PlannedPath, kept importable
_LAZY.update({old: _LAZY[new] for old, new in _RENAMED.items()})


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'mbpf_uav' has no attribute {name!r}")
    value = getattr(importlib.import_module(module), _RENAMED.get(name, name))
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))


__version__ = "0.1.0"

__all__ = [
    "Bounds",
    "Box",
    "Cmd",
    "CommandError",
    "ConnectError",
    "Cylinder",
    "DensifyConfig",
    "EndpointError",
    "FarHomeError",
    "Field",
    "FormatError",
    "Frame",
    "GeoOrigin",
    "Limits",
    "LinkError",
    "MbpfError",
    "MissingExtraError",
    "MissionBuildError",
    "MissionCancelled",
    "MissionItemInt",
    "MissionLists",
    "MissionPlan",
    "MissionRejected",
    "MissionTimeout",
    "MissionTransferError",
    "MissionType",
    "OffboardError",
    "Path",
    "PlanResult",
    "PlanStatus",
    "PlannedPath",
    "PlannerConfig",
    "Prism",
    "Scenario",
    "ScenarioError",
    "Setpoint",
    "SnakeConfig",
    "Sphere",
    "TightenConfig",
    "Trajectory",
    "UnsafePathError",
    "VehicleOptions",
    "VerifyError",
    "World",
    "YawedBox",
    "enu_to_geodetic",
    "gate",
    "geodetic_to_enu",
    "load_scenario",
    "mission_for_scenario",
    "mission_from_path",
    "plan",
    "plan_scenario",
    "safe_distance_m",
    "to_mavlink_items",
    "trajectory_from_path",
]
