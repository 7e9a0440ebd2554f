"""The point-mass model and the item rules, without sockets."""

from __future__ import annotations

import math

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
    ]
    for item, ardupilot, px4 in cases:
        assert R.check_item(item, autopilot="ardupilot") == ardupilot, item
        assert R.check_item(item, autopilot="px4") == px4, item


def test_ardupilot_read_back_form() -> None:
    back = R.stored_form(_item(frame=5, z=10.123, param1=2.6, autocontinue=0), autopilot="ardupilot")
    assert (back["frame"], back["z"], back["param1"], back["autocontinue"]) == (0, 10.12, 3.0, 1)
    same = R.stored_form(_item(frame=6, z=10.123), autopilot="px4")
    assert (same["frame"], same["z"]) == (6, 10.123)
