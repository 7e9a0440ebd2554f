"""Offboard flights on the real PX4 SITL (SIH quadrotor): case 2 and a slalom to the end, Hold,
and PX4's own failsafe mid-path.

Each test starts its own PX4 (instance 3, API link udp 14543), so the session
fixture's vehicle is left as the other tests expect it. PX4 runs at 2x here, and the
stream at 40 Hz of wall time, so the vehicle still gets 20 setpoints a second of its own
time (the trajectory follows the vehicle's clock).
Skipped with a reason without the SITL (``MBPF_SITL_TOOLS``).
"""

from __future__ import annotations

import threading

import pytest
import real_sitl
from pymavlink.dialects.v20 import common as mavlink
from real_missions import set_param
from real_offboard import CASE2, INSTANCE, SLALOM, altitude_after, fly, home_of, open_link, planned

from mbpf_uav.mavlink.offboard import OffboardOptions, Outcome

pytestmark = pytest.mark.px4_sitl


@pytest.fixture()
def px4(request, tmp_path):
    why = real_sitl.missing_reason("px4")
    if why:
        pytest.skip(why)
    scenario, traj = planned(request.param)
    sitl = real_sitl.start_px4(tmp_path / "px4", home=home_of(scenario), instance=INSTANCE, speedup=SPEEDUP)
    try:
        yield sitl, scenario, traj
    finally:
        sitl.stop()


SPEEDUP = 2.0


def _opts(**kw) -> OffboardOptions:
    return OffboardOptions(rate_hz=20.0 * SPEEDUP, time_scale=SPEEDUP, end="hold", arm_timeout_s=30.0, ready_timeout_s=30.0, **kw)


@pytest.mark.parametrize("px4", [CASE2, SLALOM], indirect=True, ids=["case2", "slalom"])
def test_offboard_flight_reaches_the_goal_keeping_half_the_clearance(px4):
    sitl, scenario, traj = px4
    report, flown = fly(sitl.api_connect, scenario, traj, _opts())
    assert report.outcome is Outcome.COMPLETED, report.summary()
    assert flown >= scenario.world.clearance_m / 2, report.summary()
    assert "Hold (LOITER)" in report.action and "taken" in report.action


@pytest.mark.parametrize("px4", [CASE2], indirect=True, ids=["case2"])
def test_abort_mid_flight_holds_altitude_in_hold(px4):
    sitl, scenario, traj = px4
    cancel = threading.Event()

    def on_event(msg: str) -> None:
        if msg == "following the path":
            threading.Timer(5.0 / SPEEDUP, cancel.set).start()  # 5 s of the vehicle's time

    report, _ = fly(sitl.api_connect, scenario, traj, _opts(), cancel=cancel, on_event=on_event)
    assert report.outcome is Outcome.INTERRUPTED and report.phase == "path", report.summary()
    assert report.mode == "LOITER" and "taken" in report.action
    with open_link(sitl.api_connect) as link:
        heights = altitude_after(link, 5.0)
    assert len(heights) > 5
    assert max(heights) - min(heights) < 0.5 and min(heights) > 10.0, heights


@pytest.mark.parametrize("px4", [CASE2], indirect=True, ids=["case2"])
def test_a_failsafe_of_px4_mid_flight_is_a_mode_change_in_its_own_words(px4):
    """PX4's own failsafe, made to happen: its simulated GPS loses every satellite
    (``SIM_GPS_USED`` 0, the SIH's parameter), the position estimate goes and PX4 leaves OFFBOARD
    for Altitude mode. The flight ends as ``mode_changed``, names the mode PX4 chose, quotes
    what PX4 said, and commands nothing over PX4's choice."""
    sitl, scenario, traj = px4

    lost = threading.Event()

    def lose_gps() -> None:
        # addressed to this PX4 by its system id (MAV_SYS_ID is instance + 1): on the ground-station
        # port every PX4 SITL on the machine talks, the session's vehicle too
        set_param(sitl.connect, "SIM_GPS_USED", 0.0, mavlink.MAV_PARAM_TYPE_INT32, target_system=sitl.instance + 1)
        lost.set()

    def on_event(msg: str) -> None:
        if msg == "following the path":
            threading.Thread(target=lose_gps, daemon=True).start()

    report, _ = fly(sitl.api_connect, scenario, traj, _opts(), on_event=on_event)
    assert lost.is_set(), "PX4 did not take SIM_GPS_USED 0"
    assert report.outcome is Outcome.MODE_CHANGED and report.phase == "path", report.summary()
    assert "the vehicle left OFFBOARD (now " in report.message and "PX4(" not in report.message, report.message
    assert "Failsafe" in report.message, report.message  # PX4's STATUSTEXT: "Failsafe activated"
    assert "nothing commanded" in report.action, report.summary()
