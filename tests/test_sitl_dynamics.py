"""The point-mass model and the item rules, without sockets."""

from __future__ import annotations

import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from sitl_fixtures import item_rules as R
from sitl_fixtures.dynamics import Limits, PointMass, goto_velocity, norm

coord = st.floats(min_value=-200, max_value=200, allow_nan=False)


@settings(max_examples=40, deadline=None, derandomize=True)
@given(goal=st.tuples(coord, coord, st.floats(min_value=-80, max_value=-1)),  # touchdown is an impact
       speed=st.floats(min_value=1.0, max_value=20.0))
def test_limits_hold_and_goal_is_reached(goal, speed) -> None:
    limits = Limits(max_speed_m_s=speed, max_accel_m_s2=4.0)
    body = PointMass(limits)
    body.pos = (0.0, 0.0, -10.0)
    dt = 0.05
    prev_v = body.vel
    slowest = min(speed, limits.max_descent_m_s)
    steps = int((math.dist(body.pos, goal) / slowest + 30.0) / dt)  # bounded by the trip
    for _ in range(steps):
        body.step(dt, goto_velocity(body.pos, (0.0, 0.0, -10.0), goal, limits))
        v = body.vel
        assert norm(v) <= speed + 1e-9
        assert -limits.max_climb_m_s - 1e-9 <= v[2] <= limits.max_descent_m_s + 1e-9
        dv = norm((v[0] - prev_v[0], v[1] - prev_v[1], v[2] - prev_v[2]))
        assert dv <= limits.max_accel_m_s2 * dt + 1e-9
        prev_v = v
        if math.dist(body.pos, goal) < 0.1 and norm(v) < 0.1:
            break
    assert math.dist(body.pos, goal) < 0.2


def _item(**kw) -> dict:
    it = {"seq": 1, "frame": 6, "command": 16, "current": 0, "autocontinue": 1, "param1": 0.0,
          "param2": 0.0, "param3": 0.0, "param4": 0.0, "x": -353632610, "y": 1491652300,
          "z": 10.0, "mission_type": 0}
    it.update(kw)
    return it


def test_item_rules_per_autopilot() -> None:
    cases = [  # (item, ArduPilot answer, PX4 answer)
        (_item(), R.ACCEPTED, R.ACCEPTED),
        (_item(frame=1), R.UNSUPPORTED_FRAME, R.UNSUPPORTED_FRAME),
        (_item(frame=11), R.ACCEPTED, R.UNSUPPORTED_FRAME),
        (_item(param2=math.inf), R.INVALID_PARAM1 + 1, R.ACCEPTED),
        (_item(param4=math.nan), R.ACCEPTED, R.ACCEPTED),
        (_item(command=178, frame=2, param4=math.nan, x=0, y=0), R.INVALID_PARAM1 + 3, R.ACCEPTED),
        (_item(command=5001, mission_type=0), R.UNSUPPORTED, R.UNSUPPORTED),
        (_item(command=5001, mission_type=1, param1=4), R.ACCEPTED, R.ACCEPTED),
        (_item(z=math.nan), R.INVALID_PARAM7, R.ACCEPTED),
        # observed on the real SITLs: PX4 takes commands without a position only in frame 2
        (_item(command=178, frame=6, param1=1, param2=5, param3=-1, x=0, y=0), R.ACCEPTED, R.UNSUPPORTED),
        (_item(command=178, frame=2, param1=1, param2=5, param3=-1, x=0, y=0), R.ACCEPTED, R.ACCEPTED),
        (_item(command=20, frame=3, x=0, y=0), R.ACCEPTED, R.UNSUPPORTED),
        (_item(command=20, frame=2, x=0, y=0), R.ACCEPTED, R.ACCEPTED),
        (_item(frame=2), R.ACCEPTED, R.UNSUPPORTED),
        (_item(command=5001, mission_type=1, param1=4, frame=2), R.UNSUPPORTED_FRAME, R.UNSUPPORTED),
        (_item(command=5100, mission_type=2, frame=2), R.UNSUPPORTED_FRAME, R.UNSUPPORTED),
    ]
    for item, ardupilot, px4 in cases:
        assert R.check_item(item, autopilot="ardupilot") == ardupilot, item
        assert R.check_item(item, autopilot="px4") == px4, item


def test_ardupilot_read_back_form() -> None:
    """The forms the real ArduCopter and PX4 SITLs returned for the same items."""
    back = R.stored_form(_item(frame=5, z=10.4684, param1=2.6, param2=1.0, autocontinue=0), autopilot="ardupilot")
    assert (back["frame"], back["param1"], back["param2"], back["autocontinue"]) == (0, 3.0, 0.0, 1)
    assert back["z"] == pytest.approx(10.46, abs=1e-6)  # cut to the cm toward zero, not rounded
    assert R.stored_form(_item(z=-3.4567), autopilot="ardupilot")["z"] == pytest.approx(-3.45, abs=1e-6)
    assert R.stored_form(_item(command=21, z=0.0), autopilot="ardupilot")["param4"] == 1.0
    speed = R.stored_form(_item(command=178, frame=2, x=0, y=0), autopilot="ardupilot")
    assert (speed["frame"], speed["autocontinue"]) == (0, 1)
    fence = R.stored_form(_item(command=5001, mission_type=1, param1=4.0), autopilot="ardupilot")
    assert (fence["frame"], fence["autocontinue"]) == (0, 0)
    rally = R.stored_form(_item(command=5100, mission_type=2, z=25.7), autopilot="ardupilot")
    assert (rally["frame"], rally["autocontinue"], rally["z"]) == (3, 0, 25.0)
    same = R.stored_form(_item(frame=6, z=10.123, param3=0.5), autopilot="px4")
    assert (same["frame"], same["z"], same["param3"]) == (6, 10.123, 0.0)
    fence = R.stored_form(_item(command=5003, mission_type=1, param1=50.0), autopilot="px4")
    assert (fence["frame"], fence["autocontinue"]) == (5, 0)
    rally = R.stored_form(_item(command=5100, mission_type=2, z=25.7), autopilot="px4")
    assert (rally["frame"], rally["autocontinue"], rally["z"]) == (6, 1, 25.7)
