"""The MAVSDK offboard backend flies the same trajectory on the simulated PX4 (127.0.0.1 only)."""

from __future__ import annotations

import numpy as np
import pytest
import test_offboard
from test_offboard import SPEEDUP, _options

from mbpf_uav.errors import OffboardError
from mbpf_uav.mavlink.mavsdk_offboard import fly_mavsdk
from mbpf_uav.mavlink.offboard import Outcome
from sitl_fixtures import SimVehicle

pytestmark = pytest.mark.slow  # whole flights on the simulated vehicle: end to end

example = test_offboard.example  # the fixture: the same flight set-up as the pymavlink tests


def test_mavsdk_backend_flies_the_path_clear_of_obstacles_on_px4(example):
    scenario, traj = example
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim:
        report = fly_mavsdk(f"udpout://127.0.0.1:{sim.port}", traj, _options(end="loiter"))
        assert report.outcome is Outcome.COMPLETED, report.summary()
        track = np.array(sim.track)
        enu = np.column_stack([track[:, 2], track[:, 1], -track[:, 3]])
        goal_ned = np.array([scenario.goal_m[1], scenario.goal_m[0], -scenario.goal_m[2]])
        # it got to the goal, and the flown track stays clear by at least half the clearance
        assert np.min(np.linalg.norm(track[:, 1:] - goal_ned, axis=1)) < 2.0
        assert scenario.world.path_free(enu, clearance_m=scenario.world.clearance_m / 2)


def test_mavsdk_backend_refuses_ardupilot(example):
    _, traj = example
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, \
            pytest.raises(OffboardError, match="PX4 OFFBOARD only"):
        fly_mavsdk(f"udpout://127.0.0.1:{sim.port}", traj, _options())
