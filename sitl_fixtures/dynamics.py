"""Point-mass quadrotor: the vehicle as a point with speed and acceleration limits.

Guidance turns a goal (follow a segment, hold a point, track a velocity)
into a desired velocity; the point mass then accelerates towards it with
a first-order response, its acceleration clipped to ``max_accel_m_s2``
and its velocity to the speed limits. Segment following keeps the vehicle
on the straight line between waypoints (along-track speed limited by the
stopping distance, cross-track error pulled in), so a flown track departs
from the planned polyline by at most about the acceptance radius at the
corners (plus the braking distance from the speed left there), as ArduPilot's and PX4's waypoint navigators do.

Frames: NED metres from home, down positive; the ground is ``down_m = 0``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

Vec = tuple[float, float, float]


@dataclass(frozen=True, kw_only=True)
class Limits:
    max_speed_m_s: float = 12.0  # 3-D speed limit
    max_climb_m_s: float = 2.5  # upward speed limit
    max_descent_m_s: float = 1.5  # downward speed limit
    max_accel_m_s2: float = 4.0  # acceleration limit
    velocity_tau_s: float = 0.4  # time constant of the velocity loop
    position_gain_1_s: float = 1.0  # position error -> velocity, near a goal
    cross_track_gain_1_s: float = 1.5  # cross-track error -> velocity


def _sub(a: Vec, b: Vec) -> Vec:
    return (a[0] - b[0], a[1] - b[1], a[2] - b[2])


def _add(a: Vec, b: Vec) -> Vec:
    return (a[0] + b[0], a[1] + b[1], a[2] + b[2])


def _scale(a: Vec, k: float) -> Vec:
    return (a[0] * k, a[1] * k, a[2] * k)


def _dot(a: Vec, b: Vec) -> float:
    return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]


def norm(a: Vec) -> float:
    return math.sqrt(_dot(a, a))


def limit_velocity(v: Vec, limits: Limits, speed_m_s: float | None = None) -> Vec:
    """Scale ``v`` (keeping its direction) into the speed and climb/descent limits."""
    vmax = limits.max_speed_m_s if speed_m_s is None else min(speed_m_s, limits.max_speed_m_s)
    k = 1.0
    n = norm(v)
    if n > vmax > 0:
        k = vmax / n
    vz = v[2] * k
    if vz < -limits.max_climb_m_s:
        k *= limits.max_climb_m_s / -vz
    elif vz > limits.max_descent_m_s:
        k *= limits.max_descent_m_s / vz
    return _scale(v, k)


def goto_velocity(
    pos: Vec, start: Vec, goal: Vec, limits: Limits, speed_m_s: float | None = None
) -> Vec:
    """Desired velocity to fly the segment ``start -> goal`` and stop at ``goal``."""
    seg = _sub(goal, start)
    seg_len = norm(seg)
    to_goal = _sub(goal, pos)
    dist = norm(to_goal)
    vmax = limits.max_speed_m_s if speed_m_s is None else min(speed_m_s, limits.max_speed_m_s)
    # braking: speed that still stops in the remaining distance (with margin)
    a_brake = 0.8 * limits.max_accel_m_s2
    if seg_len < 1e-6 or dist < 0.5:
        speed = min(vmax, math.sqrt(2 * a_brake * dist), limits.position_gain_1_s * dist)
        return limit_velocity(_scale(to_goal, speed / dist) if dist > 1e-9 else (0.0, 0.0, 0.0),
                              limits, speed_m_s)
    u = _scale(seg, 1.0 / seg_len)
    along = _dot(_sub(pos, start), u)
    remaining = seg_len - along
    cross = _sub(_sub(pos, start), _scale(u, along))
    if remaining <= 0.0:  # overshot the goal: head straight back
        speed = min(vmax, math.sqrt(2 * a_brake * dist), limits.position_gain_1_s * dist)
        return limit_velocity(_scale(to_goal, speed / dist), limits, speed_m_s)
    # The climb/descent limits shrink the achievable along-track speed on steep legs.
    along_cap = limit_velocity(_scale(u, vmax), limits, speed_m_s)
    v_along = min(norm(along_cap), math.sqrt(2 * a_brake * remaining),
                  limits.position_gain_1_s * remaining + 0.5)
    v = _add(_scale(u, v_along), _scale(cross, -limits.cross_track_gain_1_s))
    return limit_velocity(v, limits, speed_m_s)


def _allocate(acc: Vec, desired: Vec, a_max: float) -> Vec:
    """Clip ``acc`` to ``a_max``, serving its part across ``desired`` first.

    Killing sideways velocity (turning onto the new leg) gets the budget before
    speeding up along it, as a multicopter position controller does; this is
    what keeps corner overshoot near the braking distance.
    """
    a = norm(acc)
    if a <= a_max:
        return acc
    dn = norm(desired)
    if dn < 1e-6:
        return _scale(acc, a_max / a)
    u = _scale(desired, 1.0 / dn)
    par = _dot(acc, u)
    perp = _sub(acc, _scale(u, par))
    pn = norm(perp)
    if pn >= a_max:
        return _scale(perp, a_max / pn)
    budget = math.sqrt(a_max * a_max - pn * pn)
    par = max(-budget, min(budget, par))
    return _add(perp, _scale(u, par))


class PointMass:
    """Position and velocity of the vehicle, integrated with explicit Euler steps."""

    def __init__(self, limits: Limits) -> None:
        self.limits = limits
        self.pos: Vec = (0.0, 0.0, 0.0)
        self.vel: Vec = (0.0, 0.0, 0.0)

    @property
    def on_ground(self) -> bool:
        return self.pos[2] >= -0.05 and self.vel[2] >= -1e-6

    def step(self, dt_s: float, desired_vel: Vec) -> None:
        """Advance ``dt_s`` seconds while accelerating towards ``desired_vel``."""
        desired = limit_velocity(desired_vel, self.limits)
        acc = _scale(_sub(desired, self.vel), 1.0 / self.limits.velocity_tau_s)
        acc = _allocate(acc, desired, self.limits.max_accel_m_s2)
        self.vel = limit_velocity(_add(self.vel, _scale(acc, dt_s)), self.limits)
        self.pos = _add(self.pos, _scale(self.vel, dt_s))
        if self.pos[2] > 0.0:  # the ground
            self.pos = (self.pos[0], self.pos[1], 0.0)
            if self.vel[2] > 0.0:
                self.vel = (self.vel[0], self.vel[1], 0.0)

    def settle(self) -> None:
        """On the ground and disarmed: motionless."""
        self.vel = (0.0, 0.0, 0.0)
        self.pos = (self.pos[0], self.pos[1], 0.0)
