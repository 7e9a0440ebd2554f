"""Offboard (GUIDED) flights on the real ArduCopter SITL: case 2 and a slalom to the end, and the hold.

Each test starts its own ArduCopter at speed-up 5 (instance 3), so the session
fixture's vehicle is left as the other tests expect it. The trajectory runs on
the vehicle's clock, so the speed-up needs no tuning here. Skipped with a reason
without the SITL (``MBPF_SITL_TOOLS``).
"""

from __future__ import annotations

import re
import threading

import pytest
import real_sitl
from real_offboard import CASE2, INSTANCE, SLALOM, altitude_after, fly, home_of, open_link, planned

from mbpf_uav.mavlink.offboard import OffboardOptions, Outcome

pytestmark = pytest.mark.ardupilot_sitl
SPEEDUP = 5.0


@pytest.fixture()
def copter(request, tmp_path):
    why = real_sitl.missing_reason("arducopter")
    if why:
        pytest.skip(why)
    scenario, traj = planned(request.param)
    sitl = real_sitl.start_arducopter(tmp_path / "ac", home=home_of(scenario), speedup=SPEEDUP, instance=INSTANCE)
    try:
        yield sitl, scenario, traj
    finally:
        sitl.stop()


def _opts(**kw) -> OffboardOptions:
    return OffboardOptions(time_scale=SPEEDUP, rate_hz=20.0, end="hold", arm_timeout_s=40.0, **kw)


@pytest.mark.parametrize("copter", [CASE2, SLALOM], indirect=True, ids=["case2", "slalom"])
def test_guided_flight_reaches_the_goal_keeping_half_the_clearance(copter):
    sitl, scenario, traj = copter
    report, flown = fly(sitl.connect, scenario, traj, _opts())
    assert report.outcome is Outcome.COMPLETED, report.summary()
    assert flown >= scenario.world.clearance_m / 2, report.summary()
    goal = scenario.goal_m
    end = report.position_ned_m
    assert abs(end[0] - goal[1]) < 1.0 and abs(end[1] - goal[0]) < 1.0 and abs(-end[2] - goal[2]) < 1.0


@pytest.mark.parametrize("copter", [CASE2], indirect=True, ids=["case2"])
def test_abort_mid_flight_holds_altitude_in_guided(copter):
    sitl, scenario, traj = copter
    cancel = threading.Event()

    def on_event(msg: str) -> None:
        if msg == "following the path":
            threading.Timer(traj.duration_s / SPEEDUP / 2, cancel.set).start()

    report, _ = fly(sitl.connect, scenario, traj, _opts(), cancel=cancel, on_event=on_event)
    assert report.outcome is Outcome.INTERRUPTED and report.phase == "path", report.summary()
    assert report.mode == "GUIDED" and "GUIDED hold" in report.action and "taken" in report.action
    with open_link(sitl.connect) as link:
        heights = altitude_after(link, 4.0)  # about 20 s of vehicle time at 5x
    # The hold target is where the abort found the vehicle; it brakes past it (a few metres
    # at 5 m/s) and comes back, then stays: it must settle at the target's height and never sink.
    target = float(re.search(r"GUIDED hold at .* alt (-?[\d.]+) m", report.action).group(1))
    assert len(heights) > 10
    settled = heights[len(heights) // 2:]
    assert max(settled) - min(settled) < 0.5, heights
    assert abs(settled[-1] - target) < 1.0 and min(heights) > target - 1.0, (target, heights)
