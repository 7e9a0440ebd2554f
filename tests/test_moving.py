"""Moving obstacles: the mission keys, and plans checked for space-time clearance by a dense independent check."""

from __future__ import annotations

import copy
from dataclasses import replace

import numpy as np
import pytest

from mbpf_uav.errors import ScenarioError
from mbpf_uav.motion import MovingObstacle, clearance_along, segment_segment_distance
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import scenario_from_mapping

BASE: dict = {
    "name": "moving",
    "home": {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0},
    "start": [0, 0, 10],
    "goal": [100, 0, 10],
    "bounds": {"min": [-20, -60, 0], "max": [120, 60, 40]},
    "clearance_m": 2.0,
    "obstacles": [{"type": "box", "min": [20, 15, 0], "max": [30, 25, 30]}],
    "vehicle": {"cruise_speed_m_s": 5.0, "max_accel_m_s2": 2.0},
}


def _scenario(*movers, **top):
    d = copy.deepcopy(BASE)
    d["obstacles"] = d["obstacles"] + list(movers)
    d.update(top)
    return scenario_from_mapping(d, source="m.yaml")


# ---------------------------------------------------------------- an independent judge

def _truth(ob: dict, t: np.ndarray) -> np.ndarray:
    """Where the file says the obstacle's centre is (cylinder: the axis at mid-height), written out again."""
    if ob["type"] == "sphere":
        c0 = np.array(ob["center"], float)
    else:
        c0 = np.array([*ob["center"], (ob["z_min_m"] + ob["z_max_m"]) / 2], float)
    if "velocity_m_s" in ob:
        return c0 + np.maximum(t, 0)[:, None] * np.array(ob["velocity_m_s"], float)
    tr = np.array([e if len(e) == 4 else [*e, None] for e in ob["track"]], dtype=object)
    ts = tr[:, 0].astype(float)
    out = np.repeat(c0[None], len(t), axis=0)
    out[:, 0] = np.interp(t, ts, tr[:, 1].astype(float))
    out[:, 1] = np.interp(t, ts, tr[:, 2].astype(float))
    if tr[0, 3] is not None:
        zs = tr[:, 3].astype(float) + (0 if ob["type"] == "sphere" else (ob["z_max_m"] - ob["z_min_m"]) / 2)
        out[:, 2] = np.interp(t, ts, zs)
    return out


def _gap(ob: dict, p: np.ndarray, c: np.ndarray) -> np.ndarray:
    if ob["type"] == "sphere":
        return np.linalg.norm(p - c, axis=1) - ob["radius_m"]
    dr = np.linalg.norm(p[:, :2] - c[:, :2], axis=1) - ob["radius_m"]
    dz = np.abs(p[:, 2] - c[:, 2]) - (ob["z_max_m"] - ob["z_min_m"]) / 2
    return np.where((dr < 0) & (dz < 0), np.maximum(dr, dz), np.hypot(np.maximum(dr, 0), np.maximum(dz, 0)))


def _dense_min_gap(result, movers: list[dict], after_s: float = 60.0, step_s: float = 0.002) -> float:
    traj = result.trajectory
    t = np.arange(0.0, traj.duration_s + after_s, step_s)
    p = traj.positions_enu(t)  # after the end: hovering at the goal
    return min(float(_gap(ob, p, _truth(ob, t)).min()) for ob in movers)


def _limits_hold(result, speed: float, accel: float) -> None:
    s = result.trajectory.sample_arrays(200.0)
    assert np.linalg.norm(s.vel_ned_m_s, axis=1).max() <= speed + 1e-6
    assert np.linalg.norm(s.acc_ned_m_s2, axis=1).max() <= accel + 1e-6
    # the stream is continuous: no jump in position between 5 ms samples beyond the speed limit
    assert np.linalg.norm(np.diff(s.pos_ned_m, axis=0), axis=1).max() <= speed * 0.005 + 1e-6


def _plans_clear(*movers, **top):
    scn = _scenario(*movers, **top)
    res = plan_scenario(scn)
    assert res.ok, res.message
    assert res.stages[-1].stage == "spacetime"
    gap = _dense_min_gap(res, list(movers))
    assert gap > scn.world.clearance_m, gap
    # the reported bound is a lower bound of the truth, and close to it
    assert res.spacetime.min_clearance_m <= gap + 1e-6
    assert res.spacetime.min_clearance_m > scn.world.clearance_m
    _limits_hold(res, 5.0, 2.0)
    # the timed flight follows the final path from the start to the goal
    traj = res.trajectory
    assert np.allclose(traj.positions_enu(np.array([0.0]))[0], scn.start_m)
    assert np.allclose(traj.positions_enu(np.array([traj.duration_s]))[0], scn.goal_m)
    return scn, res


def _ignoring_conflicts(scn, res) -> bool:
    """The plan that ignores the movers (the static path, flown at once) does come too close."""
    from mbpf_uav.flight import airborne_points
    from mbpf_uav.trajectory import limits_from_vehicle, trajectory_from_path

    static = res.stages[-2].points
    traj = trajectory_from_path(airborne_points(static, scn.vehicle), limits_from_vehicle(scn.vehicle),
                                world=scn.world)
    chk = clearance_along(scn.moving, lambda t: traj.states_enu(t)[0], traj.duration_s,
                          clearance_m=scn.world.clearance_m, accel_m_s2=2.0)
    return not chk.ok


CROSSING = {"type": "sphere", "center": [50, -42, 10], "radius_m": 3, "velocity_m_s": [0, 4, 0]}
HEAD_ON = {"type": "sphere", "center": [95, 0, 10], "radius_m": 2, "velocity_m_s": [-3, 0, 0]}
OVERTAKING = {"type": "sphere", "center": [20, 0, 10], "radius_m": 2, "velocity_m_s": [2, 0, 0.2]}
STOPS = {"type": "sphere", "center": [60, -30, 10], "radius_m": 3, "track": [[0, 60, -30], [6, 60, 0]]}
CYL = {"type": "cylinder", "center": [70, 40], "radius_m": 2, "z_min_m": 0, "z_max_m": 30,
       "track": [[0, 70, 40], [30, 70, -40]]}


@pytest.mark.parametrize("mover", [CROSSING, HEAD_ON, OVERTAKING, STOPS, CYL],
                         ids=["crossing", "head-on", "overtaking", "stops-on-path", "cylinder-track"])
def test_one_intruder_is_avoided_at_every_instant(mover):
    scn, res = _plans_clear(mover)
    assert _ignoring_conflicts(scn, res), "the encounter must be a real one"


def test_several_intruders_at_once():
    movers = [CROSSING, HEAD_ON, {"type": "sphere", "center": [30, 40, 10], "radius_m": 2,
                                  "velocity_m_s": [0, -4, 0]}]
    scn, res = _plans_clear(*movers)
    assert _ignoring_conflicts(scn, res)


def test_a_crossing_can_be_waited_out_with_a_hover():
    # a wall of an intruder sweeping across the whole (narrow) corridor: no way round, only waiting
    # (in the wide world a sidestep passes in front of it, sooner: test_a_sidestep_passes_a_crossing_wall)
    wall = {"type": "cylinder", "center": [50, -50], "radius_m": 15, "z_min_m": 0, "z_max_m": 40,
            "velocity_m_s": [0, 3, 0]}
    scn, res = _plans_clear(wall, bounds={"min": [-20, -8, 0], "max": [120, 8, 40]})
    assert res.spacetime.holds, "a hover was expected"
    assert res.spacetime.extra_time_s > 0.4
    t, w, at = res.spacetime.holds[0]
    v = res.trajectory.sample_arrays(50.0)
    during = (v.t_s > t + 0.05) & (v.t_s < t + w - 0.05)
    assert np.abs(v.vel_ned_m_s[during]).max() < 1e-9  # hovering means standing still


def test_static_stages_are_the_static_plan():
    """The stages before ``spacetime`` are the static world's plan, untightened (spacetime.UNTIGHTENED)."""
    scn = _scenario(CROSSING)
    res = plan_scenario(scn)
    bare = _scenario()
    static = plan_scenario(replace(bare, planner=replace(bare.planner, tighten=None)))
    assert [s.stage for s in res.stages[:-1]] == [s.stage for s in static.stages]
    assert [s.stage for s in plan_scenario(bare).stages][-1] == "tighten"  # without movers it is tightened
    for a, b in zip(res.stages[:-1], static.stages, strict=True):
        assert np.array_equal(a.points, b.points)
    assert static.trajectory is None and static.spacetime is None


def test_intruder_that_comes_to_rest_on_the_goal_is_no_safe_path():
    sitter = {"type": "sphere", "center": [100, -40, 10], "radius_m": 2, "track": [[0, 100, -40], [20, 100, 0]]}
    res = plan_scenario(_scenario(sitter))
    assert not res.ok and res.reason == "moving_obstacle"
    assert "obstacles[1] (moving sphere) comes to rest" in res.message and "goal is in its way" in res.message


def test_faster_intruder_through_the_goal_is_no_safe_path_and_says_so():
    chaser = {"type": "cylinder", "center": [0, -20], "radius_m": 8, "z_min_m": 0, "z_max_m": 40,
              "track": [[0, 0, -20], [3, 0, 0], [20, 100, 0], [90, 100, 0.01], [91, 100, 60]]}
    res = plan_scenario(_scenario(chaser))
    assert not res.ok and res.reason == "moving_obstacle", res.message
    assert "faster than the vehicle" in res.message and "obstacles[1]" in res.message


def test_messages_name_the_file_index_of_static_obstacles():
    d = copy.deepcopy(BASE)
    d["obstacles"] = [CROSSING, {"type": "box", "min": [-5, -5, 0], "max": [5, 5, 9]}]
    d["start"] = [0, 0, 10]
    with pytest.raises(ScenarioError, match=r"start: .* obstacles\[1\] \(box"):
        scenario_from_mapping(d, source="m.yaml")


@pytest.mark.parametrize("mutate, key, words", [
    (lambda o: o.update(velocity_m_s=[1, 2]), "obstacles[1].velocity_m_s", "list of 3 numbers"),
    (lambda o: o.update(track=[[0, 50, -42], [5, 50, 0]]), "obstacles[1]", "not both"),
    (lambda o: (o.pop("velocity_m_s"), o.update(track=[[0, 50, -42], [5, 50, 0], [5, 60, 0]])),
     "obstacles[1].track[2][0]", "must increase"),
    (lambda o: (o.pop("velocity_m_s"), o.update(track=[[0, 51, -42]])), "obstacles[1].track[0]", "must start where"),
    (lambda o: (o.pop("velocity_m_s"), o.update(track=[[0, 50, -42, 10], [2, 50]])), "obstacles[1].track[1]",
     "[t_s, x, y]"),
    (lambda o: (o.pop("velocity_m_s"), o.update(track=[])), "obstacles[1].track", "at least one"),
    (lambda o: o.update(no_fly=True), "obstacles[1].no_fly", "cannot be no_fly"),
    (lambda o: o.update(velocity_m_s=[0, float("nan"), 0]), "obstacles[1].velocity_m_s[1]", "finite"),
])
def test_bad_motion_is_one_line_naming_the_key(mutate, key, words):
    ob = copy.deepcopy(CROSSING)
    mutate(ob)
    d = copy.deepcopy(BASE)
    d["obstacles"] = d["obstacles"] + [ob]
    with pytest.raises(ScenarioError) as info:
        scenario_from_mapping(d, source="m.yaml")
    msg = str(info.value)
    assert msg.startswith(f"m.yaml: {key}: "), msg
    assert words in msg and "\n" not in msg


def test_a_box_cannot_move():
    d = copy.deepcopy(BASE)
    d["obstacles"][0]["velocity_m_s"] = [1, 0, 0]
    with pytest.raises(ScenarioError, match=r"obstacles\[0\]\.velocity_m_s: unknown key"):
        scenario_from_mapping(d, source="m.yaml")


def test_moving_obstacles_stay_out_of_the_static_world():
    scn = _scenario(CROSSING, CYL)
    assert len(scn.world.obstacles) == 1 and len(scn.moving) == 2
    assert [m.index for m in scn.moving] == [1, 2]
    assert scn.moving[1].positions_at([31.0])[0].tolist() == [70.0, -40.0, 15.0]  # holds after the track


# ---------------------------------------------------------------- the check itself

def test_check_bound_between_samples_is_conservative_for_curved_motion():
    # the vehicle on a circle (|a| = v^2 / R) passing a still sphere: the proved bound is below the true gap
    m = MovingObstacle(kind="sphere", radius_m=1.0, half_height_m=0.0, start_m=np.array([0.0, 0.0, 0.0]),
                       velocity_m_s=np.zeros(3))
    radius, speed = 10.0, 5.0

    def at(t):
        th = speed / radius * np.asarray(t)
        return np.column_stack([radius * np.cos(th) - 13.5, radius * np.sin(th), np.zeros_like(th)])

    acc = speed**2 / radius
    chk = clearance_along([m], at, 12.0, clearance_m=0.0, accel_m_s2=acc, step_s=0.5)
    dense = np.linalg.norm(at(np.linspace(0, 12.0, 200001)), axis=1).min() - 1.0
    assert chk.min_clearance_m <= dense
    assert dense - chk.min_clearance_m <= acc * 0.25 / 8 + 1e-9


def test_segment_segment_distance_against_sampling():
    rng = np.random.default_rng(3)
    for _ in range(40):
        p1, q1, p2, q2 = rng.normal(size=(4, 3)) * 5
        s = np.linspace(0, 1, 301)
        a = p1 + s[:, None] * (q1 - p1)
        b = p2 + s[:, None] * (q2 - p2)
        sampled = np.linalg.norm(a[:, None] - b[None], axis=2).min()
        exact = segment_segment_distance(p1, q1, p2, q2)
        assert exact <= sampled + 1e-9 and sampled - exact < 0.05


def test_bench_moving_encounter_is_a_real_one_and_the_table_runs():
    from benchmarks import bench_moving

    row = bench_moving.run_one(2, "crossing", 2, 0)
    assert row["ignoring_lost"] is True  # the intruders do meet the static plan flown at once
    assert row["ok"] and row["kept"] and row["gap_m"] > 2.0 and row["extra_s"] >= 0
    text = bench_moving.table([row])
    assert "| crossing | 1 | 1 | 1 | 1 (100 %) |" in text
