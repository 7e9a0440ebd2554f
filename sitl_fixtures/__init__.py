"""A simulated quadrotor autopilot speaking MAVLink 2 over UDP on 127.0.0.1.

``SimVehicle`` plays an ArduPilot or PX4 vehicle (mission, fence and rally
protocol servers, commands, GUIDED/OFFBOARD setpoints, AUTO missions, a
point-mass flight model, MAVLink 2 signing); ``FaultProxy`` sits between a
ground station and it and loses, duplicates, reorders and delays packets.
See ``config.py`` for which timers run in sim time and which in wall time.
"""

from __future__ import annotations

import os

os.environ.setdefault("MAVLINK20", "1")

import importlib  # noqa: E402
from typing import TYPE_CHECKING, Any  # noqa: E402

if TYPE_CHECKING:
    from sitl_fixtures.config import ARDUPILOT_PROFILE, PX4_PROFILE, FlavourProfile, SimConfig
    from sitl_fixtures.proxy import FaultProxy
    from sitl_fixtures.vehicle import SimVehicle

__all__ = ["ARDUPILOT_PROFILE", "PX4_PROFILE", "FaultProxy", "FlavourProfile", "SimConfig", "SimVehicle"]

# Imported on first use (PEP 562): ``mbpf-uav sim --help`` must not load pymavlink.
_LAZY = {"ARDUPILOT_PROFILE": "config", "PX4_PROFILE": "config", "FlavourProfile": "config",
         "SimConfig": "config", "FaultProxy": "proxy", "SimVehicle": "vehicle"}


def __getattr__(name: str) -> Any:
    module = _LAZY.get(name)
    if module is None:
        raise AttributeError(f"module 'sitl_fixtures' has no attribute {name!r}")
    value = getattr(importlib.import_module(f"sitl_fixtures.{module}"), name)
    globals()[name] = value
    return value
