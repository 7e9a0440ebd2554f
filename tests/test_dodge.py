"""Stepping aside: the bump geometry, the in-flight detour (replan_detour.py), the planner's sidestep.

Every flight is judged by an independent dense check (every 10 ms, the
intruder's true shape) and the static world's exact segment test on the
flown positions; continuity at the switch is checked on the trajectories.
"""

from __future__ import annotations

import copy
import math

import numpy as np
import pytest

from mbpf_uav.dodge import bump, offsets, ramp_for, smoothstep
from mbpf_uav.motion import CYLINDER, MovingObstacle, shape_distance
from mbpf_uav.path import arc_lengths
from mbpf_uav.planner import plan_scenario
from mbpf_uav.replan import replan
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.traffic import Report, TrafficPicture
from mbpf_uav.trajectory import Limits, offboard_options, trajectory_from_path
from mbpf_uav.world import Bounds, Box, World

LIMITS = Limits(speed_m_s=5.0, accel_m_s2=2.0)
CLEAR = 2.0
HORIZON = 20.0


# ---------------------------------------------------------------- geometry

def test_the_bump_leaves_and_rejoins_with_the_curves_own_tangent():
    line = np.array([[0.0, 0.0, 10.0], [200.0, 0.0, 10.0]])
    s = arc_lengths(line)
    pts, arc = bump(line, s, start_m=40.0, end_m=160.0, ramp_m=30.0, offset_m=np.array([0.0, 8.0, 0.0]),
                    step_m=0.5)
    assert np.array_equal(pts[0], line[0]) and np.array_equal(pts[-1], line[-1])
    y = pts[:, 1]
    assert y.max() == pytest.approx(8.0) and np.all(y[(arc >= 70.0) & (arc <= 130.0)] == pytest.approx(8.0))
    assert np.all(y[(arc <= 40.0) | (arc >= 160.0)] == 0.0)
    # slope and curvature vanish at both ends of each ramp: the quintic smoothstep
    x = np.array([0.0, 1.0])
    assert np.allclose(smoothstep(x), [0.0, 1.0])
    h = 1e-4
    assert abs((smoothstep(np.array([h])) - smoothstep(np.array([0.0])))[0] / h) < 1e-6
    assert bump(line, s, start_m=40.0, end_m=90.0, ramp_m=30.0, offset_m=np.array([0.0, 8.0, 0.0]),
                step_m=0.5) is None  # too short for two ramps


def test_offsets_clear_the_shape_each_way():
    path = np.array([[50.0, 0.0, 10.0]])
    mover = np.array([[50.0, 1.0, 11.0]])  # 1 m left of and 1 m above the path
    ways = {w.name: w for w in offsets(path, np.array([1.0, 0.0, 0.0]), mover, kinds=[CYLINDER],
                                       radius_m=np.array([4.0]), half_height_m=np.array([3.0]), clearance_m=CLEAR)}
    assert ways["left"].size_m == pytest.approx(1.0 + 4.0 + CLEAR + 1.0)
    assert ways["right"].size_m == pytest.approx(-1.0 + 4.0 + CLEAR + 1.0)
    assert ways["up"].size_m == pytest.approx(1.0 + 3.0 + CLEAR + 1.0)
    assert ways["down"].size_m == pytest.approx(-1.0 + 3.0 + CLEAR + 1.0)
    assert np.allclose(ways["left"].vector_m / ways["left"].size_m, [0.0, 1.0, 0.0])
    # the ramp turns at cruise speed within the acceleration limit: 5.77 d / L^2 * v^2 <= a
    L = ramp_for(8.0, 5.0, 2.0)
    assert 5.77 * 8.0 / L**2 * 25.0 <= 2.0 + 1e-3


# ---------------------------------------------------------------- in flight

def _line_traj(length=200.0, z=15.0):
    pts = np.array([[0.0, 0.0, z], [length, 0.0, z]])
    return trajectory_from_path(pts, LIMITS, options=offboard_options())


def _head_on(tau0: float, *, at_x=150.0, speed=3.0, radius=4.0, half=4.0, y=0.0, z=15.0):
    """An aircraft flying down the path toward the vehicle, where it is at ``tau0`` (t = 0 of the replan)."""
    return MovingObstacle(kind=CYLINDER, radius_m=radius, half_height_m=half, start_m=np.array([at_x, y, z]),
                          velocity_m_s=np.array([-speed, 0.0, 0.0]), index=0xABC001)


def _dense_gap(traj, mover, t_end) -> float:
    t = np.arange(0.0, t_end, 0.01)
    p = traj.positions_enu(np.minimum(t, traj.duration_s))
    return float(shape_distance(mover, p - mover.positions_at(t)).min())


@pytest.fixture
def world():
    return World(obstacles=[Box(min_m=(60.0, -30.0, 0.0), max_m=(90.0, -9.0, 40.0))],
                 bounds=Bounds(min_m=(-10.0, -40.0, 0.0), max_m=(210.0, 40.0, 40.0)), clearance_m=CLEAR)


def test_a_head_on_aircraft_is_passed_beside_when_no_retiming_is_clear(world):
    traj = _line_traj()
    tau0, switch = 4.0, 0.3
    m = _head_on(tau0)
    retime = replan(traj, tau0, switch, [m], clearance_m=CLEAR, horizon_s=HORIZON)
    assert not retime.safe  # the control: along the curve there is no timing that keeps clear
    dec = replan(traj, tau0, switch, [m], clearance_m=CLEAR, horizon_s=HORIZON, world=world, budget_s=math.inf)
    assert dec.safe and dec.detour, dec
    new = dec.traj
    # the same as the current trajectory until the switch: no jump in position or velocity there
    t = np.linspace(0.0, switch, 7)
    p0, v0, _, _ = traj.states_enu(tau0 + t)
    p1, v1, _, _ = new.states_enu(t)
    assert np.abs(p0 - p1).max() < 1e-3 and np.abs(v0 - v1).max() < 1e-3
    # it ends at the goal, within the limits, and its positions never jump
    assert np.allclose(new.positions_enu([new.duration_s])[0], [200.0, 0.0, 15.0], atol=1e-6)
    ts = np.arange(0.0, new.duration_s, 0.02)
    p, v, a, _ = new.states_enu(ts)
    assert np.linalg.norm(v, axis=1).max() <= LIMITS.speed_m_s + 1e-6
    assert np.linalg.norm(np.diff(v, axis=0), axis=1).max() / 0.02 <= np.sqrt(2.0) * LIMITS.accel_m_s2 + 0.05
    step = np.linalg.norm(np.diff(p, axis=0) - 0.5 * (v[1:] + v[:-1]) * 0.02, axis=1)
    assert step.max() < 0.01
    # it does leave the curve, and every flown position is clear of the static world and of the aircraft
    assert np.abs(p[:, 1:]).max() > m.radius_m
    assert world.path_free(p)
    assert _dense_gap(new, m, new.duration_s + 20.0) > CLEAR


def test_a_detour_the_world_does_not_allow_is_not_taken():
    traj = _line_traj()
    m = _head_on(4.0)
    tunnel = World(obstacles=[], bounds=Bounds(min_m=(-10.0, -3.0, 12.0), max_m=(210.0, 3.0, 18.0)),
                   clearance_m=CLEAR)
    dec = replan(traj, 4.0, 0.3, [m], clearance_m=CLEAR, horizon_s=HORIZON, world=tunnel, budget_s=math.inf)
    assert not dec.safe and not dec.detour  # no room beside, above or below: brake and hold


def test_a_detour_from_a_hold_sets_off_from_rest(world):
    """Holding on the curve (the vehicle at rest), the detour starts from rest."""
    traj = _line_traj()
    held = replan(traj, 4.0, 0.3, [_head_on(4.0)], clearance_m=CLEAR, horizon_s=HORIZON).traj
    tau = 12.0  # at rest by then
    assert np.linalg.norm(held.states_enu([tau])[1][0]) < 1e-6
    m = _head_on(4.0 + tau, at_x=150.0 - 3.0 * tau)
    dec = replan(held, tau, 0.3, [m], clearance_m=CLEAR, horizon_s=HORIZON, rest_only=True, world=world, budget_s=math.inf)
    assert dec.safe and dec.detour
    assert np.linalg.norm(dec.traj.states_enu([0.3])[1][0]) < 1e-6
    assert _dense_gap(dec.traj, m, dec.traj.duration_s + 20.0) > CLEAR


def test_a_hold_behind_an_aircraft_parked_on_the_path_ends_in_a_detour(world):
    """An aircraft hovering on the path 146 m ahead: no timing passes it, so the vehicle holds. Holding,
    it rests through the whole horizon, and the aircraft is met only after it; the detour from the
    hold still steps aside from it (before, a hold behind a parked aircraft never ended)."""
    traj = _line_traj()
    parked = MovingObstacle(kind=CYLINDER, radius_m=4.0, half_height_m=4.0, start_m=np.array([150.0, 0.0, 15.0]),
                            velocity_m_s=np.zeros(3), index=0xABC004)
    held = replan(traj, 4.0, 0.3, [parked], clearance_m=CLEAR, horizon_s=HORIZON)
    assert not held.safe and held.wait_s >= HORIZON  # the control: no timing passes it, so it holds
    tau = 12.0
    assert np.linalg.norm(held.traj.states_enu([tau])[1][0]) < 1e-6  # at rest by then
    dec = replan(held.traj, tau, 0.3, [parked], clearance_m=CLEAR, horizon_s=HORIZON, rest_only=True, world=world,
                 budget_s=math.inf)
    assert dec.safe and dec.detour, dec
    assert np.linalg.norm(dec.traj.states_enu([0.3])[1][0]) < 1e-6  # it sets off from rest
    assert np.allclose(dec.traj.positions_enu([dec.traj.duration_s])[0], [200.0, 0.0, 15.0], atol=1e-6)
    assert world.path_free(dec.traj.positions_enu(np.arange(0.0, dec.traj.duration_s, 0.05)))
    assert _dense_gap(dec.traj, parked, dec.traj.duration_s + 20.0) > CLEAR


def test_repeated_positions_do_not_refresh_a_moving_track():
    pic = TrafficPicture()
    rep = Report(icao=1, callsign="A", position_m=(0.0, 0.0, 10.0), velocity_m_s=(5.0, 0.0, 0.0), t_s=0.0)
    pic.update(rep)
    pic.update(Report(icao=1, callsign="A", position_m=(0.0, 0.0, 10.0), velocity_m_s=(5.0, 0.0, 0.0), t_s=3.0))
    assert pic.tracks[1].report.t_s == 0.0 and pic.tracks[1].messages == 2
    assert np.allclose(pic.movers(3.0)[0].start_m, [15.0, 0.0, 10.0])  # predicted from when it was heard
    assert pic.expire(5.5) == [1]  # a lost aircraft whose last report is repeated still expires
    still = Report(icao=2, callsign="B", position_m=(0.0, 0.0, 10.0), velocity_m_s=(0.0, 0.0, 0.0), t_s=0.0)
    pic.update(still)
    pic.update(Report(icao=2, callsign="B", position_m=(0.0, 0.0, 10.0), velocity_m_s=(0.0, 0.0, 0.0), t_s=3.0))
    assert pic.tracks[2].report.t_s == 3.0  # standing still: a repeat is as good as new


# ---------------------------------------------------------------- on the ground

BASE = {
    "name": "m", "home": {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0},
    "start": [0, 0, 10], "goal": [100, 0, 10], "bounds": {"min": [-20, -60, 0], "max": [120, 60, 40]},
    "clearance_m": 2.0, "obstacles": [], "vehicle": {"cruise_speed_m_s": 5.0, "max_accel_m_s2": 2.0},
}


def _plan(*movers, **top):
    d = copy.deepcopy(BASE)
    d["obstacles"] = list(movers)
    d.update(top)
    scn = scenario_from_mapping(d, source="m.yaml")
    return scn, plan_scenario(scn)


HEAD_ON_THREE = [  # bench_moving's head-on encounter 26 (seed 26, no static obstacles): refused before sidesteps
    {"type": "cylinder", "center": [174.59, -2.612], "radius_m": 2.33, "z_min_m": 9.424, "z_max_m": 17.116,
     "velocity_m_s": [-3.439, 0.0464, 0.0]},
    {"type": "sphere", "center": [109.96, 3.57, 14.368], "radius_m": 2.33, "velocity_m_s": [-2.5505, -0.2125, 0.0]},
    {"type": "cylinder", "center": [236.574, -7.492], "radius_m": 1.74, "z_min_m": 8.864, "z_max_m": 24.371,
     "velocity_m_s": [-3.7442, 0.2397, 0.0]},
]


def _gap_to(ob: dict, p: np.ndarray, t: np.ndarray) -> np.ndarray:
    """The file's numbers, written out again: distance from ``p`` at ``t`` to the obstacle's shape."""
    v = np.array(ob["velocity_m_s"])
    if ob["type"] == "sphere":
        return np.linalg.norm(p - (np.array(ob["center"]) + t[:, None] * v), axis=1) - ob["radius_m"]
    zc, hh = (ob["z_min_m"] + ob["z_max_m"]) / 2, (ob["z_max_m"] - ob["z_min_m"]) / 2
    c = np.array([*ob["center"], zc]) + t[:, None] * v
    dr = np.linalg.norm(p[:, :2] - c[:, :2], axis=1) - ob["radius_m"]
    dz = np.abs(p[:, 2] - c[:, 2]) - hh
    return np.where((dr < 0) & (dz < 0), np.maximum(dr, dz), np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)))


def test_the_planner_sidesteps_three_intruders_flying_down_the_path():
    scn, res = _plan(*HEAD_ON_THREE, start=[0, 0, 15], goal=[200, 0, 15],
                     bounds={"min": [-20, -100, 0], "max": [220, 100, 60]})
    assert res.ok, res.message
    path = res.stages[-1].points
    assert np.abs(path[:, 1:] - np.array([0.0, 15.0])).max() > 3.0  # it left the straight line
    assert scn.world.path_free(path)
    traj = res.trajectory
    t = np.arange(0.0, traj.duration_s + 40.0, 0.01)
    p = traj.positions_enu(np.minimum(t, traj.duration_s))
    assert min(float(_gap_to(ob, p, t).min()) for ob in HEAD_ON_THREE) > 2.0


def test_a_sidestep_passes_a_crossing_wall_sooner_than_the_other_mends(monkeypatch):
    wall = {"type": "cylinder", "center": [50, -50], "radius_m": 15, "z_min_m": 0, "z_max_m": 40,
            "velocity_m_s": [0, 3, 0]}
    _, side = _plan(wall)
    _, narrow = _plan(wall, bounds={"min": [-20, -8, 0], "max": [120, 8, 40]})  # no room: it waits
    import mbpf_uav.planner.spacetime as spacetime

    monkeypatch.setattr(spacetime, "_sidesteps", lambda *a, **k: [])
    _, other = _plan(wall)  # holds and frozen-copy detours only
    assert side.ok and narrow.ok and other.ok
    assert narrow.spacetime.holds and not side.spacetime.holds and not side.spacetime.detours
    assert side.spacetime.flight_time_s < min(other.spacetime.flight_time_s, narrow.spacetime.flight_time_s)
