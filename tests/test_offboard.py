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
from mbpf_uav.mavlink import control as C
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.offboard import OffboardOptions, Outcome, fly_offboard
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario
from mbpf_uav.trajectory import limits_from_vehicle, trajectory_from_path
from sitl_fixtures import FaultProxy, SimVehicle

pytestmark = pytest.mark.slow  # whole flights on the simulated vehicle: end to end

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


HOLD_ACTION = {"px4": "Hold (LOITER)", "ardupilot": "GUIDED hold"}
HOLD_MODE = {"px4": "LOITER", "ardupilot": "GUIDED"}


def _holds_height(sim: SimVehicle, for_sim_s: float) -> tuple[float, float]:
    """Altitude now and after ``for_sim_s`` more sim seconds (the vehicle left alone)."""
    before = -sim.position_ned()[2]
    t = sim.sim_time_s
    assert sim.wait_until(lambda s: s.sim_time_s >= t + for_sim_s, timeout_s=30.0)
    return before, -sim.position_ned()[2]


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

        opts = _options(time_scale=speed, heartbeat_timeout_s=3.0, lost_link_hold_s=5.0)
        report = fly_offboard(link, traj, opts, on_event=on_event)
        assert report.outcome is Outcome.LINK_LOST, report.summary()
        assert "no heartbeat" in report.message and report.phase == "path"
        assert report.trajectory_time_s < traj.duration_s
        assert report.action.startswith(HOLD_ACTION[autopilot]) and " taken (after the link came back)" in report.action
        assert sim.mode_name == HOLD_MODE[autopilot]
        assert report.position_ned_m is not None and -report.position_ned_m[2] > 5.0
        before, after = _holds_height(sim, 5.0)
        assert abs(after - before) < 0.5, (before, after)
        _assert_track_clear(sim, scenario.world)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_a_vehicle_that_stops_answering_is_caught_by_the_watchdog_within_the_timeout(example, autopilot):
    """Issue: with the vehicle frozen the stream went on for ~17.5 s. The watchdog runs in the
    stream thread on its own clock: it switches to a hold at <= timeout + one tick, and the
    flight returns after the short lost-link hold attempt, not the 15 s abort one."""
    _, traj = example
    with (
        SimVehicle(autopilot=autopilot, speedup=SPEEDUP) as sim,
        FaultProxy(target_port=sim.port, seed=1) as proxy,
        connect(f"udpout:127.0.0.1:{proxy.port}") as link,
    ):
        events: list[str] = []

        def on_event(msg: str) -> None:
            events.append(msg)
            if msg == FOLLOWING:
                proxy.cut(600.0)  # never answers again, as under SIGSTOP

        opts = _options(heartbeat_timeout_s=3.0, lost_link_hold_s=1.0, hold_timeout_s=15.0)
        report = fly_offboard(link, traj, opts, on_event=on_event)
        assert report.outcome is Outcome.LINK_LOST, report.summary()
        assert report.link_lost_after_s is not None
        assert 3.0 < report.link_lost_after_s <= 3.0 + 2.0 / opts.rate_hz
        assert "NOT confirmed" in report.action and "link lost" in report.action
        # the report came after the short attempt: 3 s + 1 s of 20 Hz ticks, far from 3 s + 15 s
        assert report.timing.sent < (report.wall_time_s + 1.0 + 0.5) * opts.rate_hz
        assert any(e.startswith("link_lost (path)") for e in events)


def test_watchdog_holds_at_the_last_position_while_the_main_loop_is_blocked():
    """The stream thread alone notices the silence: no receive runs here at all."""
    from mbpf_uav.mavlink.offboard import SetpointStreamer, _Hold

    class Recorder:
        target_system, target_component = 1, 1

        def __init__(self):
            self.sent = []

        def send(self, name, *fields):
            self.sent.append(fields)

    link = Recorder()
    age = [0.0]
    here = np.array([5.0, 6.0, -7.0])
    st = SetpointStreamer(link, OffboardOptions(rate_hz=50.0, heartbeat_timeout_s=1.0),
                          feedback=lambda: (here, np.zeros(3), 0.0), heartbeat_age=lambda: age[0])
    st.start(_Hold(np.array([50.0, 60.0, -10.0]), 0.0))
    try:
        assert not st.lost.wait(0.2)
        age[0] = 1.5
        assert st.lost.wait(2.0)
    finally:
        st.stop()
    assert st.lost_after_s == 1.5
    last = link.sent[-1]
    assert last[4] == 0x9F8  # position + yaw only
    assert tuple(last[5:8]) == (5.0, 6.0, -7.0)


@pytest.mark.parametrize("autopilot", ["px4", "ardupilot"])
def test_cancel_mid_path_holds_height(example, autopilot):
    """A hold must hold: ArduPilot stays in GUIDED on a position target (its LOITER descends
    without RC, as the simulated ArduPilot now does too); PX4 goes to Hold."""
    scenario, traj = example
    cancel = threading.Event()
    with SimVehicle(autopilot=autopilot, speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:

        def on_event(msg: str) -> None:
            if msg == FOLLOWING:
                cancel.set()

        report = fly_offboard(link, traj, _options(), cancel=cancel, on_event=on_event)
        assert report.outcome is Outcome.INTERRUPTED and report.phase == "path"
        assert sim.mode_name == HOLD_MODE[autopilot] and HOLD_ACTION[autopilot] in report.summary()
        assert report.trajectory_time_s < 0.5 * traj.duration_s
        before, after = _holds_height(sim, 8.0)
        assert before > 5.0 and abs(after - before) < 0.5, (before, after)
        _assert_track_clear(sim, scenario.world)


def test_simulated_ardupilot_loiter_descends_without_rc():
    """As the real ArduCopter does (throttle reads low): the reason a hold is not LOITER."""
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        tel = C.Telemetry(link)
        C.wait_ready(tel, timeout_s=10.0)
        C.set_mode(tel, "GUIDED")
        C.arm(tel, timeout_s=10.0)
        C.takeoff(tel, 10.0, timeout_s=20.0)
        C.set_mode(tel, "LOITER")
        assert sim.wait_until(lambda s: -s.position_ned()[2] < 3.0, timeout_s=10.0)
        assert sim.wait_until(lambda s: not s.armed, timeout_s=10.0)


def test_a_step_that_does_not_finish_is_a_timeout_not_a_mode_change(example):
    _, traj = example
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        report = fly_offboard(link, traj, _options(settle_timeout_s=0.0, settle_tolerance_m=0.0))
        assert report.outcome is Outcome.TIMED_OUT, report.summary()
        assert report.phase == "settle" and "did not finish" in report.message
        assert sim.mode_name == "LOITER"


def test_abort_during_px4_climb_is_a_flight_outcome_not_before_the_path(example):
    _, traj = example
    cancel = threading.Event()
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:

        def on_event(msg: str) -> None:
            if msg.startswith("armed"):
                # cancel once airborne: from the stream thread's point of view, any time later
                threading.Thread(target=lambda: (sim.wait_until(lambda s: -s.position_ned()[2] > 2.0, 20.0),
                                                 cancel.set()), daemon=True).start()

        report = fly_offboard(link, traj, _options(), cancel=cancel, on_event=on_event)
        assert report.outcome is Outcome.INTERRUPTED and report.phase == "climb", report.summary()
        assert report.trajectory_time_s == 0.0
        assert sim.mode_name == "LOITER"


def test_coming_closer_to_an_obstacle_than_allowed_aborts_with_the_exact_distance(example):
    scenario, traj = example
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        # half the clearance is the default; ask for more than the path keeps, so it must trip
        report = fly_offboard(link, traj, _options(min_obstacle_distance_m=100.0), world=scenario.world)
        assert report.outcome is Outcome.TOO_CLOSE, report.summary()
        assert "from an obstacle (limit 100.00 m)" in report.message
        assert report.min_obstacle_distance_m is not None and report.min_obstacle_distance_m < 100.0
        assert sim.mode_name == "GUIDED"


def test_a_flight_with_the_world_reports_the_flown_clearance(example):
    scenario, traj = example
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        report = fly_offboard(link, traj, _options(), world=scenario.world)
        assert report.outcome is Outcome.COMPLETED, report.summary()
        track = np.array(sim.track)
        enu = np.column_stack([track[:, 2], track[:, 1], -track[:, 3]])
        flown = float(np.min(scenario.world.signed_distance(enu[enu[:, 2] > 1.0])))
        assert report.min_obstacle_distance_m >= scenario.world.clearance_m / 2
        # the report sees only the position reports (sparse in sim time at this speed-up): never closer
        assert flown - 0.05 <= report.min_obstacle_distance_m < flown + 1.0


def test_arming_is_retried_with_progress_until_the_vehicle_is_ready(example):
    _, traj = example
    events: list[str] = []
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP, arm_delay_s=70.0) as sim, \
            connect(f"udpout:127.0.0.1:{sim.port}") as link:
        report = fly_offboard(link, traj, _options(), on_event=events.append)
        assert report.outcome is Outcome.COMPLETED, report.summary()
        assert report.arm_attempts > 1
        assert any(e.startswith("not armable yet") and "retrying for up to" in e for e in events), events


def test_arming_that_never_succeeds_fails_on_the_ground_with_a_clear_message(example):
    _, traj = example
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP, arm_delay_s=1e6) as sim, \
            connect(f"udpout:127.0.0.1:{sim.port}") as link:
        with pytest.raises(CommandError, match=r"arm: refused for 2 s, \d+ attempts .*not ready"):
            fly_offboard(link, traj, _options(arm_timeout_s=2.0))
        assert not sim.armed


def test_tracking_error_beyond_the_bound_aborts_into_rtl_when_asked(example):
    _, traj = example
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        report = fly_offboard(link, traj, _options(max_tracking_error_m=1e-3, on_abort="rtl"))
        assert report.outcome is Outcome.TRACKING_ERROR, report.summary()
        assert "off the planned path" in report.message
        assert sim.mode_name == "RTL" and report.action == "RTL taken"


def test_refuses_before_arming_when_far_from_the_path_start():
    far = trajectory_from_path(np.array([[50.0, 50.0, 10.0], [60.0, 50.0, 10.0]]),
                               limits_from_vehicle(load_scenario("missions/example.yaml").vehicle))  # fmt: skip
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:
        with pytest.raises(OffboardError, match="from the path start"):
            fly_offboard(link, far, _options())
        assert not sim.armed


def test_a_failsafe_of_the_vehicle_is_a_mode_change_that_gives_its_reason(example):
    """PX4 leaving OFFBOARD by itself (here: its position estimate lost) ends the flight as
    mode_changed; the report quotes what the vehicle said, and we command nothing over its choice."""
    _, traj = example
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim, connect(f"udpout:127.0.0.1:{sim.port}") as link:

        def on_event(msg: str) -> None:
            if msg == FOLLOWING:
                sim.fail_safe("ALTCTL", "Preflight Fail: No valid data from Baro 0",
                              "Failsafe activated: Autopilot disengaged, switching to Altitude mode")

        report = fly_offboard(link, traj, _options(), on_event=on_event)
        assert report.outcome is Outcome.MODE_CHANGED and report.phase == "path", report.summary()
        assert "the vehicle left OFFBOARD (now ALTCTL)" in report.message, report.message
        assert "No valid data from Baro 0" in report.message and "switching to Altitude mode" in report.message
        assert "nothing commanded" in report.summary() and sim.mode_name == "ALTCTL"
