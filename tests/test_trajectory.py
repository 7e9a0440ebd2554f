"""Invariants of the time parameterisation: limits, rest at both ends, exact safety of rounded corners."""

from __future__ import annotations

import math
import subprocess
import sys

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mbpf_uav.trajectory import Limits, Setpoint, TrajectoryOptions, trajectory_from_path
from mbpf_uav.world import Bounds, Box, Sphere, World

RATE_HZ = 50.0
TOL = 1e-6  # relative slack for floating point


def _empty_world(clearance_m: float = 1.0) -> World:
    return World(obstacles=[], bounds=Bounds(min_m=(-200, -200, 0), max_m=(200, 200, 100)), clearance_m=clearance_m)


def _measured(traj, rate_hz=RATE_HZ):
    """Speed, accelerations and jerk measured by finite differences of the samples."""
    s = traj.sample_arrays(rate_hz)
    dt = 1.0 / rate_hz
    uniform = slice(0, len(s.t_s) - 1)  # the last sample may be closer than dt
    p, v, a = s.pos_ned_m[uniform], s.vel_ned_m_s[uniform], s.acc_ned_m_s2[uniform]
    return {
        "speed": np.linalg.norm(s.vel_ned_m_s, axis=1).max(initial=0.0),
        "speed_fd": (np.linalg.norm(np.diff(p, axis=0), axis=1) / dt).max(initial=0.0),
        "accel": np.linalg.norm(s.acc_ned_m_s2, axis=1).max(initial=0.0),
        "accel_fd_v": (np.linalg.norm(np.diff(v, axis=0), axis=1) / dt).max(initial=0.0),
        "accel_fd_p": (np.linalg.norm(p[2:] - 2 * p[1:-1] + p[:-2], axis=1) / dt**2).max(initial=0.0),
        "jerk_fd": (np.linalg.norm(np.diff(a, axis=0), axis=1) / dt).max(initial=0.0),
        "samples": s,
    }


def _assert_within(traj, limits: Limits):
    m = _measured(traj)
    vmax, amax = limits.speed_m_s * (1 + TOL), limits.accel_m_s2 * (1 + TOL)
    assert m["speed"] <= vmax and m["speed_fd"] <= vmax, m
    assert m["accel"] <= amax and m["accel_fd_v"] <= amax and m["accel_fd_p"] <= amax, m
    if limits.jerk_m_s3 is not None:
        assert m["jerk_fd"] <= limits.jerk_m_s3 * (1 + TOL), m
    s = m["samples"]
    assert np.allclose(s.vel_ned_m_s[[0, -1]], 0.0, atol=1e-9)
    assert np.allclose(s.acc_ned_m_s2[[0, -1]], 0.0, atol=1e-9) or limits.jerk_m_s3 is None
    return m


def _ned(p_enu):
    return np.array([p_enu[1], p_enu[0], -p_enu[2]])


def _curve_clear(traj, world: World, step_s: float = 0.01) -> bool:
    """The flown curve keeps the clearance: its chords keep it less the sag a h^2 / 8."""
    pts = traj.points_enu(step_s)
    sag = traj.limits.accel_m_s2 * step_s**2 / 8.0
    return world.path_free(pts, clearance_m=world.clearance_m - sag - 1e-9)


polylines = st.lists(
    st.tuples(*[st.floats(-40, 40, allow_nan=False)] * 2, st.floats(2, 30, allow_nan=False)),
    min_size=2,
    max_size=8,
).map(lambda rows: np.array(rows, dtype=float))
limit_sets = st.builds(
    lambda v, a, j: Limits(speed_m_s=v, accel_m_s2=a, jerk_m_s3=j),
    st.floats(0.5, 15),
    st.floats(0.3, 6),
    st.one_of(st.none(), st.floats(0.5, 20)),
)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(pts=polylines, limits=limit_sets, rounded=st.booleans())
def test_limits_are_never_exceeded_and_flight_is_rest_to_rest(pts, limits, rounded):
    world = _empty_world() if rounded else None
    traj = trajectory_from_path(pts, limits, world=world)
    m = _assert_within(traj, limits)
    s = m["samples"]
    assert s.t_s[0] == 0.0 and s.t_s[-1] == pytest.approx(traj.duration_s)
    assert np.allclose(s.pos_ned_m[0], _ned(pts[0]), atol=1e-9)
    assert np.allclose(s.pos_ned_m[-1], _ned(pts[-1]), atol=1e-9)
    flown_m = np.linalg.norm(np.diff(traj.points_enu(0.01), axis=0), axis=1).sum()
    assert traj.duration_s >= flown_m / limits.speed_m_s - 1e-9


def test_straight_leg_is_a_trapezoid_with_the_textbook_flight_time():
    limits = Limits(speed_m_s=5.0, accel_m_s2=2.0)
    traj = trajectory_from_path(np.array([[0, 0, 10], [100, 0, 10]]), limits)
    # accelerate 2.5 s over 6.25 m, cruise 87.5 m, decelerate 2.5 s
    assert traj.duration_s == pytest.approx(2.5 + 87.5 / 5.0 + 2.5)
    mid = traj.state_at(traj.duration_s / 2)
    assert (mid.vn_m_s, mid.ve_m_s, mid.vd_m_s) == pytest.approx((0.0, 5.0, 0.0))
    assert (mid.north_m, mid.east_m, mid.down_m) == pytest.approx((0.0, 50.0, -10.0))
    assert mid.yaw_rad == pytest.approx(math.pi / 2)  # heading east


def test_short_leg_never_reaches_cruise_and_peaks_in_the_middle():
    limits = Limits(speed_m_s=10.0, accel_m_s2=1.0)
    traj = trajectory_from_path(np.array([[0, 0, 5], [0, 4, 5]]), limits)
    assert traj.duration_s == pytest.approx(4.0)  # 2 s up to 2 m/s, 2 s down
    assert traj.state_at(2.0).vn_m_s == pytest.approx(2.0)


def _speed_at_vertex(turn_deg: float, world) -> float:
    a = math.radians(turn_deg)
    pts = np.array([[0, 0, 10], [30, 0, 10], [30 + 30 * math.cos(a), 30 * math.sin(a), 10]])
    traj = trajectory_from_path(pts, Limits(speed_m_s=8.0, accel_m_s2=2.0), world=world)
    s = traj.sample_arrays(500.0)
    nearest = np.argmin(np.linalg.norm(s.pos_ned_m - _ned(pts[1]), axis=1))
    return float(np.linalg.norm(s.vel_ned_m_s[nearest]))


@pytest.mark.parametrize("world", [None, _empty_world()], ids=["sharp", "rounded"])
def test_corners_slow_the_vehicle_more_the_sharper_they_turn(world):
    speeds = [_speed_at_vertex(t, world) for t in (0.0, 20.0, 60.0, 120.0, 180.0)]
    assert speeds[0] == pytest.approx(8.0)
    assert speeds[-1] == pytest.approx(0.0, abs=0.05)  # a reversal stops
    if world is None:
        assert max(speeds[1:]) == pytest.approx(0.0, abs=0.05)  # the polyline itself: stop at corners
    else:
        assert all(b <= a for a, b in zip(speeds, speeds[1:], strict=False))
        assert speeds[1] > 4.0 and speeds[2] < speeds[1] and speeds[3] < speeds[2]


def test_rounded_corner_that_would_hit_an_obstacle_is_shrunk_or_stopped_and_flown_clear():
    world = World(
        obstacles=[Sphere(center_m=(29.5, 0.5, 10.0), radius_m=0.1)],
        bounds=Bounds(min_m=(-10, -10, 0), max_m=(60, 60, 30)),
        clearance_m=0.3,
    )
    pts = np.array([[0, 0, 10], [30, 0, 10], [30, 30, 10]], dtype=float)
    assert world.path_free(pts)
    naive = trajectory_from_path(pts, Limits(speed_m_s=5, accel_m_s2=2), world=_empty_world(0.3))
    assert not _curve_clear(naive, world)  # the obstacle sits inside the full-size arc
    for jerk in (None, 3.0):
        traj = trajectory_from_path(pts, Limits(speed_m_s=5, accel_m_s2=2, jerk_m_s3=jerk), world=world)
        assert _curve_clear(traj, world)
        assert traj.checked_clearance_m == 0.3


def test_corners_never_rounded_without_a_world_and_the_polyline_is_flown():
    pts = np.array([[0, 0, 5], [10, 0, 5], [10, 10, 5], [0, 10, 8]], dtype=float)
    traj = trajectory_from_path(pts, Limits(speed_m_s=4, accel_m_s2=1.5, jerk_m_s3=2.0))
    assert traj.rounded_corners == 0 and traj.stop_corners == 2 and traj.max_deviation_m == 0.0
    flown = traj.points_enu(0.01)
    # every flown point lies on one of the legs
    a, b = pts[:-1], pts[1:]
    d = b - a
    t = np.clip(np.einsum("mkj,kj->mk", flown[:, None, :] - a[None], d) / np.sum(d * d, axis=1), 0, 1)
    foot = a[None] + t[..., None] * d[None]
    assert np.linalg.norm(flown[:, None, :] - foot, axis=2).min(axis=1).max() < 1e-9
    with pytest.raises(ValueError, match="World"):
        trajectory_from_path(pts, Limits(speed_m_s=4, accel_m_s2=1.5), options=TrajectoryOptions(corners="round"))


@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    seed=st.integers(0, 10_000),
    jerk=st.one_of(st.none(), st.floats(1.0, 10.0)),
    clearance=st.floats(0.2, 2.0),
)
def test_rounded_curve_is_exactly_clear_among_random_obstacles(seed, jerk, clearance):
    rng = np.random.default_rng(seed)
    pts = np.column_stack([rng.uniform(-30, 30, (6, 2)), rng.uniform(5, 25, 6)])
    bounds = Bounds(min_m=(-60, -60, 0), max_m=(60, 60, 40))
    obstacles = []
    for _ in range(40):  # obstacles hugging the polyline, as a planner's shortcut leaves them
        k = int(rng.integers(0, 5))
        q = pts[k] + rng.uniform(0, 1) * (pts[k + 1] - pts[k]) + rng.normal(0, 2.0, 3)
        cand = Sphere(center_m=tuple(q), radius_m=float(rng.uniform(0.1, 1.5)))
        trial = World(obstacles=[*obstacles, cand], bounds=bounds, clearance_m=clearance)
        if trial.path_free(pts):
            obstacles.append(cand)
    world = World(obstacles=obstacles, bounds=bounds, clearance_m=clearance)
    limits = Limits(speed_m_s=6.0, accel_m_s2=2.5, jerk_m_s3=jerk)
    traj = trajectory_from_path(pts, limits, world=world)
    assert _curve_clear(traj, world)
    _assert_within(traj, limits)


def test_planned_box_world_corner_keeps_clearance_with_jerk_filter():
    world = World(
        obstacles=[Box(min_m=(5, 1.001, 0), max_m=(9, 9, 20))],
        bounds=Bounds(min_m=(-20, -20, 0), max_m=(40, 40, 30)),
        clearance_m=1.0,
    )
    pts = np.array([[0, 0, 5], [10.001, 0, 5], [10.001, 12, 5], [0, 12, 5]], dtype=float)
    assert world.path_free(pts)
    traj = trajectory_from_path(pts, Limits(speed_m_s=5, accel_m_s2=2, jerk_m_s3=2), world=world)
    assert _curve_clear(traj, world)
    assert traj.rounded_corners + traj.stop_corners == 2


def test_yaw_follows_the_path_or_stays_fixed():
    pts = np.array([[0, 0, 5], [0, 20, 5], [20, 20, 5]], dtype=float)
    limits = Limits(speed_m_s=5, accel_m_s2=2)
    along = trajectory_from_path(pts, limits, world=_empty_world())
    first, last = along.state_at(0.0), along.state_at(along.duration_s)
    assert first.yaw_rad == pytest.approx(0.0)  # north
    assert last.yaw_rad == pytest.approx(math.pi / 2)  # east
    fixed = trajectory_from_path(pts, limits, yaw=1.25)
    assert {sp.yaw_rad for sp in fixed.sample(10.0)} == {1.25}


def test_sample_is_at_the_rate_and_ends_exactly_at_the_end():
    traj = trajectory_from_path(np.array([[0, 0, 5], [13, 0, 5]]), Limits(speed_m_s=3, accel_m_s2=1))
    sps = traj.sample(20.0)
    assert all(isinstance(sp, Setpoint) for sp in sps)
    t = np.array([sp.t_s for sp in sps])
    assert np.allclose(np.diff(t)[:-1], 0.05)
    assert 0 < t[-1] - t[-2] <= 0.05 + 1e-12 and t[-1] == pytest.approx(traj.duration_s)
    assert traj.state_at(-5.0) == sps[0] and traj.state_at(1e9).east_m == pytest.approx(13.0)


def test_single_point_and_bad_input():
    limits = Limits(speed_m_s=3, accel_m_s2=1)
    still = trajectory_from_path(np.array([[1.0, 2.0, 3.0], [1.0, 2.0, 3.0]]), limits)
    assert still.duration_s == 0.0 and len(still.sample(20)) == 1
    with pytest.raises(ValueError):
        trajectory_from_path(np.array([[0, 0, np.nan], [1, 0, 0]]), limits)
    with pytest.raises(ValueError):
        trajectory_from_path(np.zeros((3, 2)), limits)
    with pytest.raises(ValueError):
        trajectory_from_path(np.zeros((2, 3)), limits, yaw="north")
    with pytest.raises(ValueError):
        Limits(speed_m_s=0.0, accel_m_s2=1.0)
    with pytest.raises(ValueError):
        Limits(speed_m_s=1.0, accel_m_s2=1.0, jerk_m_s3=float("inf"))


def test_the_core_module_imports_numpy_and_scipy_only():
    code = (
        "import sys, mbpf_uav.trajectory; "
        "bad = [m for m in ('pymavlink', 'mavsdk', 'matplotlib') if m in sys.modules]; "
        "assert not bad, bad"
    )
    subprocess.run([sys.executable, "-c", code], check=True)


def test_climbs_and_descents_keep_the_vertical_speed_bounds() -> None:
    # A path that climbs steeply, runs level and descends steeply: the vertical speed of the
    # timed trajectory never exceeds the bounds, while the level leg still reaches cruise.
    from mbpf_uav.trajectory import Limits, trajectory_from_path

    pts = np.array([[0.0, 0.0, 10.0], [10.0, 0.0, 30.0], [60.0, 0.0, 30.0], [70.0, 0.0, 10.0]])
    lim = Limits(speed_m_s=5.0, accel_m_s2=2.0, climb_m_s=2.5, descent_m_s=1.5)
    traj = trajectory_from_path(pts, lim)
    v = traj.sample_arrays(50.0).vel_ned_m_s
    vd = v[:, 2]  # NED: down is positive
    assert vd.min() >= -2.5 - 1e-6 and vd.max() <= 1.5 + 1e-6
    assert np.hypot(v[:, 0], v[:, 1]).max() > 4.9  # the level leg at cruise
    free = trajectory_from_path(pts, Limits(speed_m_s=5.0, accel_m_s2=2.0))
    assert free.sample_arrays(50.0).vel_ned_m_s[:, 2].max() > 3.0  # without the bounds it would descend fast
