"""mbpf-uav: plan collision-free quadrotor paths with MBPF and deliver them over MAVLink.

The public API of the core (numpy/scipy only). The MAVLink side lives in
``mbpf_uav.mavlink`` and is imported on demand, so importing this package
never loads pymavlink, mavsdk or matplotlib.
"""

from mbpf_uav.errors import (
    FormatError,
    LinkError,
    MbpfError,
    MissionBuildError,
    ScenarioError,
    UnsafePathError,
)
from mbpf_uav.field import Field, safe_distance_m
from mbpf_uav.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mission import MissionPlan, mission_for_scenario, mission_from_path, to_mavlink_items
from mbpf_uav.path import Path
from mbpf_uav.planner import PlannerConfig, PlanResult, PlanStatus, gate, plan, plan_scenario
from mbpf_uav.scenario import Scenario, load_scenario
from mbpf_uav.trajectory import Limits, Setpoint, Trajectory, trajectory_from_path
from mbpf_uav.vehicle import VehicleOptions
from mbpf_uav.world import Bounds, Box, Cylinder, Prism, Sphere, World, YawedBox

__version__ = "0.1.0"

__all__ = [
    "Bounds",
    "Box",
    "Cmd",
    "Cylinder",
    "Field",
    "FormatError",
    "Frame",
    "GeoOrigin",
    "Limits",
    "LinkError",
    "MbpfError",
    "MissionBuildError",
    "MissionItemInt",
    "MissionPlan",
    "MissionType",
    "Path",
    "PlanResult",
    "PlanStatus",
    "PlannerConfig",
    "Prism",
    "Scenario",
    "ScenarioError",
    "Setpoint",
    "Sphere",
    "Trajectory",
    "UnsafePathError",
    "VehicleOptions",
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
