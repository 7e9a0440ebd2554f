"""Offboard flights against the simulated vehicle, both flavours, on 127.0.0.1 only.

The simulator runs ``SPEEDUP`` times faster than wall time and the streamer
flies the trajectory with ``time_scale=SPEEDUP``; the stream rate and the
heartbeat and offboard-loss timers stay in wall time on both sides.
Events (``on_event``) trigger the faults, so nothing waits for luck.
"""

from __future__ import annotations

import threading

import numpy as np
import pytest

from mbpf_uav.errors import CommandError, OffboardError
from mbpf_uav.mavlink import commands as C
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.offboard import OffboardOptions, Outcome, fly_offboard
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario
from mbpf_uav.trajectory import limits_from_vehicle, trajectory_from_path
from sitl_fixtures import FaultProxy, SimVehicle

SPEEDUP = 10.0
FOLLOWING = "following the path"


@pytest.fixture(scope="module")
def example():
    scenario = load_scenario("missions/example.yaml")
    result = plan_scenario(scenario)
    assert result.ok
    traj = trajectory_from_path(result.final.points, limits_from_vehicle(scenario.vehicle), world=scenario.world)
    return scenario, traj


def _options(**kw) -> OffboardOptions:
    base = {"time_scale": SPEEDUP, "rate_hz": 20.0, "max_tracking_error_m": 3.0, "hold_timeout_s": 10.0}
    base.update(kw)
    return OffboardOptions(**base)


def _assert_track_clear(sim: SimVehicle, world) -> None:
    """The flown track stays clear of the obstacles inflated by half the clearance (exact test)."""
    track = np.array(sim.track)
    enu = np.column_stack([track[:, 2], track[:, 1], -track[:, 3]])
    assert world.path_free(enu, clearance_m=world.clearance_m / 2)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_flies_the_planned_path_clear_of_obstacles_and_ends_as_asked(example, autopilot):
    scenario, traj = example
    end = "land" if autopilot == "ardupilot" else "loiter"
    with SimVehicle(autopilot=autopilot, speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        report = fly_offboard(link, traj, _options(end=end))
        assert report.outcome is Outcome.COMPLETED, report.summary()
        assert report.trajectory_time_s == pytest.approx(traj.duration_s)
        goal_ned = np.array([scenario.goal_m[1], scenario.goal_m[0], -scenario.goal_m[2]])
        if end == "loiter":
            assert sim.mode_name == "LOITER"
            assert np.linalg.norm(np.array(sim.position_ned()) - goal_ned) < 1.5
        else:
            assert sim.mode_name == "LAND"
            assert sim.wait_until(lambda s: not s.armed, timeout_s=20.0)
        assert report.max_tracking_error_m < scenario.world.clearance_m / 2
        _assert_track_clear(sim, scenario.world)


def test_px4_refuses_offboard_without_setpoints_so_we_stream_first(example):
    _, traj = example
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        tel = C.Telemetry(link)
        C.wait_ready(tel, timeout_s=10.0)
        with pytest.raises(CommandError, match="TEMPORARILY_REJECTED"):
            C.set_mode(tel, "OFFBOARD")
        assert sim.mode_name != "OFFBOARD" and not sim.armed
        events: list[str] = []
        report = fly_offboard(link, traj, _options(), on_event=events.append)
        assert report.outcome is Outcome.COMPLETED, report.summary()
        assert events[:2] == ["OFFBOARD", "armed after 1 attempt(s)"]


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_stream_survives_ten_percent_loss(example, autopilot):
    scenario, traj = example
    with (
        SimVehicle(autopilot=autopilot, speedup=SPEEDUP) as sim,
        FaultProxy(target_port=sim.port, loss=0.1, seed=1) as proxy,
        connect(f"udpout:127.0.0.1:{proxy.port}") as link,
    ):
        report = fly_offboard(link, traj, _options())
        assert report.outcome is Outcome.COMPLETED, report.summary()
        assert proxy.stats["dropped"] > 0
        _assert_track_clear(sim, scenario.world)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_lost_heartbeat_stops_the_stream_and_commands_hold(example, autopilot):
    scenario, traj = example
    speed = 2.0  # slow enough that the cut starts well before the end of the path
    with (
        SimVehicle(autopilot=autopilot, speedup=speed) as sim,
        FaultProxy(target_port=sim.port, seed=1) as proxy,
        connect(f"udpout:127.0.0.1:{proxy.port}") as link,
    ):

        def on_event(msg: str) -> None:
            if msg == FOLLOWING:
                proxy.cut(4.5)

        opts = _options(time_scale=speed, heartbeat_timeout_s=3.0)
        report = fly_offboard(link, traj, opts, on_event=on_event)
        assert report.outcome is Outcome.LINK_LOST, report.summary()
        assert "no heartbeat" in report.message
        assert report.trajectory_time_s < traj.duration_s
        assert report.action == "LOITER taken"
        assert sim.mode_name == "LOITER"
        assert report.position_ned_m is not None and -report.position_ned_m[2] > 5.0
        _assert_track_clear(sim, scenario.world)


def test_tracking_error_beyond_the_bound_aborts_into_rtl_when_asked(example):
    _, traj = example
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        report = fly_offboard(link, traj, _options(max_tracking_error_m=1e-3, on_abort="rtl"))
        assert report.outcome is Outcome.TRACKING_ERROR, report.summary()
        assert "off the planned path" in report.message
        assert sim.mode_name == "RTL" and report.action == "RTL taken"


def test_cancel_like_ctrl_c_stops_cleanly_and_holds(example):
    scenario, traj = example
    cancel = threading.Event()
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:

        def on_event(msg: str) -> None:
            if msg == FOLLOWING:
                cancel.set()

        report = fly_offboard(link, traj, _options(), cancel=cancel, on_event=on_event)
        assert report.outcome is Outcome.INTERRUPTED
        assert sim.mode_name == "LOITER" and "LOITER taken" in report.summary()
        assert report.trajectory_time_s < 0.5 * traj.duration_s
        _assert_track_clear(sim, scenario.world)


def test_refuses_before_arming_when_far_from_the_path_start():
    far = trajectory_from_path(np.array([[50.0, 50.0, 10.0], [60.0, 50.0, 10.0]]),
                               limits_from_vehicle(load_scenario("missions/example.yaml").vehicle))  # fmt: skip
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        with pytest.raises(OffboardError, match="from the path start"):
            fly_offboard(link, far, _options())
        assert not sim.armed
