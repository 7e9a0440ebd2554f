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

from sitl_fixtures.config import ARDUPILOT_PROFILE, PX4_PROFILE, FlavourProfile, SimConfig  # noqa: E402
from sitl_fixtures.proxy import FaultProxy  # noqa: E402
from sitl_fixtures.vehicle import SimVehicle  # noqa: E402

__all__ = ["ARDUPILOT_PROFILE", "PX4_PROFILE", "FaultProxy", "FlavourProfile", "SimConfig", "SimVehicle"]
