"""Issue 12: margin fallback, Snake with external energy and ``planner.post``, honest statuses,
the 2-D mode, coherent exits of MBPF, and ``plan --compare``; each result is checked exactly."""

from __future__ import annotations

import json
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from exact_checks import assert_exactly_safe
from mission_files import assert_planner_refused, box_mission

from mbpf_uav.errors import ScenarioError
from mbpf_uav.field import Field
from mbpf_uav.planner import PlannerConfig, PlanStatus, SnakeConfig, gate, plan, plan_scenario
from mbpf_uav.planner.exits import leave_together
from mbpf_uav.planner.snake import resample, snake
from mbpf_uav.scenario import load_scenario, scenario_from_mapping
from mbpf_uav.world import Bounds, Box, World

ROOT = Path(__file__).resolve().parents[1]


def _slot_world(gap_over_diameter: float, c: float = 2.0) -> World:
    """A wall across the whole world (ground to ceiling) with one slot of the given width / (2 c)."""
    half = gap_over_diameter * c  # half of gap = ratio * 2c / 2
    return World(obstacles=[Box(min_m=(20, -40, 0), max_m=(22, -half, 30)), Box(min_m=(20, half, 0), max_m=(22, 40, 30))],
                 bounds=Bounds(min_m=(0, -40, 0), max_m=(40, 40, 30)), clearance_m=c)


# --------------------------------------------------------------------------- item 3: the margin is a preference


def test_slot_of_1_1_clearance_diameters_plans_and_is_exactly_safe():
    world = _slot_world(1.1)
    start, goal = (5.0, 3.0, 12.0), (35.0, -3.0, 14.0)
    res = plan(world, start, goal)
    assert res.ok, res.message
    assert_exactly_safe(world, res.final.points, start, goal)
    assert res.margin_m is not None and res.margin_m < PlannerConfig().margin_m  # it had to shrink
    # the path really goes through the slot: it crosses x = 21 between the two wall pieces
    pts = res.final.points
    k = int(np.flatnonzero((pts[:-1, 0] < 21) & (pts[1:, 0] >= 21))[0])
    t = (21 - pts[k, 0]) / (pts[k + 1, 0] - pts[k, 0])
    assert abs(pts[k, 1] + t * (pts[k + 1, 1] - pts[k, 1])) < 2.2


@pytest.mark.parametrize("ratio, margin", [(1.1, 0.0), (1.2, 0.25), (1.3, 0.5)])
def test_mbpf_itself_goes_through_a_slot_it_is_not_aimed_at(ratio, margin):
    """The straight line meets the wall 9 m beside the slot: the crossing's way onto the wall's end face is
    blocked by the other piece, so the chain is offered the gap between them, and MBPF (rebuilt at the
    margin the slot allows) goes through it with no detour search."""
    world = _slot_world(ratio)
    start, goal = (5.0, 9.0, 12.0), (35.0, 9.0, 12.0)
    res = plan(world, start, goal)
    assert res.ok, res.message
    assert res.margin_m == margin
    assert res.stage("shortcut").bridges == 0 and res.stage("mbpf").collision_free
    assert_exactly_safe(world, res.final.points, start, goal)


def test_a_crossing_beside_a_slot_is_offered_the_gap():
    from mbpf_uav.planner.exits import GAP_SIDE, crossing_options

    world = _slot_world(1.3)
    half = 1.3 * world.clearance_m
    fld = Field(world, safe_zone=0.05)
    span = np.array([[15.0, 4.0, 12.0], [27.0, 4.0, 12.0]])  # through the upper piece, 1.4 m beyond the slot
    options = dict(crossing_options(span, fld))
    gap = options[(1, -GAP_SIDE)]  # the gap beyond the piece's -y end face
    inside = (gap[:, 0] > 20.0 - world.clearance_m) & (gap[:, 0] < 22.0 + world.clearance_m)
    assert np.all(np.abs(gap[inside, 1]) < half - world.clearance_m + 0.1)  # in the slot, near its middle
    assert world.path_free(gap)
    assert not world.path_free(options[(1, -1)])  # the way onto the grown face runs into the other piece


def test_wide_slot_keeps_the_preferred_margin():
    world = _slot_world(3.0)
    res = plan(world, (5.0, 0.0, 12.0), (35.0, 0.0, 12.0))
    assert res.ok and res.margin_m == PlannerConfig().margin_m


def test_slot_narrower_than_the_clearance_diameter_is_no_path_not_a_colliding_path():
    world = _slot_world(0.95)
    res = plan(world, (5.0, 0.0, 12.0), (35.0, 0.0, 12.0))
    assert res.status is PlanStatus.NO_SAFE_PATH and res.reason == "no_path"
    assert "every planning margin down to 0" in res.message


# --------------------------------------------------------------------------- item 2: Snake, post, --compare


def test_snake_alone_repairs_a_chain_through_a_box_by_its_external_energy():
    world = World(obstacles=[Box(min_m=(15, -5, 0), max_m=(25, 5, 20))],
                  bounds=Bounds(min_m=(0, -30, 0), max_m=(40, 30, 40)), clearance_m=2.0)
    start, goal = np.array([2.0, 1.0, 10.0]), np.array([38.0, 2.0, 10.0])
    chain = resample(np.vstack([start, goal]), 2.0)
    assert not world.path_free(chain)
    out = snake(chain, world, SnakeConfig())
    assert_exactly_safe(world, out, start, goal)
    # without the external energy the contour only shortens: it stays in the box
    assert not world.path_free(snake(chain, world, SnakeConfig(gamma=0.0)))


def test_case2_snake_alone_is_collision_free_and_shorter_than_mbpf():
    sc = load_scenario(ROOT / "missions" / "case2.yaml")
    res = plan(sc.world, sc.start_m, sc.goal_m, replace(sc.planner, post=("snake",)))
    assert res.ok, res.message
    assert [s.stage for s in res.stages] == ["mbpf", "snake"]
    assert_exactly_safe(sc.world, res.final.points, sc.start_m, sc.goal_m)
    assert res.final.length_m < res.stage("mbpf").length_m


@pytest.mark.parametrize("post,stages", [([], ["mbpf"]), (["shortcut"], ["mbpf", "shortcut"]),
                                         (["snake"], ["mbpf", "snake"]),
                                         (["shortcut", "snake"], ["mbpf", "shortcut", "snake"]),
                                         (["shortcut", "snake", "tighten"],
                                          ["mbpf", "shortcut", "snake", "tighten"]),
                                         (["shortcut", "tighten"], ["mbpf", "shortcut", "tighten"])])
def test_post_selects_the_stages(post, stages):
    sc = scenario_from_mapping(box_mission({"post": post, "densify": False}))
    res = plan_scenario(sc)
    assert res.ok, res.message
    assert [s.stage for s in res.stages] == stages
    assert_exactly_safe(sc.world, res.final.points, sc.start_m, sc.goal_m)


@pytest.mark.parametrize("planner,key", [
    ({"post": "shortcut"}, "planner.post"),
    ({"post": ["shortcut", "shortcut"]}, "planner.post"),
    ({"post": ["vm"]}, "planner.post[0]"),
    ({"mode": "3D"}, "planner.mode"),
    ({"mode": "2d"}, "planner.altitude_m"),
    ({"altitude_m": 10}, "planner.altitude_m"),
    ({"mode": "2d", "altitude_m": 70}, "planner.altitude_m"),
    ({"mode": "2d", "altitude_m": "high"}, "planner.altitude_m"),
    ({"time_limit_s": 0}, "planner.time_limit_s"),
    ({"detour": {"growth": 1.0}}, "planner.detour.growth"),
    ({"window": 0}, "planner.window"),
    ({"cross_spans": -1}, "planner.cross_spans"),
    ({"cross_spans": 2.5}, "planner.cross_spans"),
    ({"cross_spans": "all"}, "planner.cross_spans"),
], ids=lambda v: str(v))
def test_bad_new_planner_keys_are_one_line_naming_the_key(planner, key):
    assert_planner_refused(planner, key)


def test_compare_prints_the_four_table_1_rows_and_the_default(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(ROOT / "missions" / "case2.yaml"),
                           "--compare", "--json"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(proc.stdout)["rows"]
    assert [r["method"] for r in rows] == ["MBPF", "Visibility Maps", "Snake", "Visibility Maps + Snake",
                                           "Visibility Maps + Snake + tighten"]
    mbpf = rows[0]["length_m"]
    for r in rows:
        assert set(r) == {"method", "post", "length_m", "reduction_pct", "collision_free", "status", "time_s"}
        assert r["reduction_pct"] == pytest.approx(100 * (mbpf - r["length_m"]) / mbpf, abs=0.02)
    for r in rows[1:]:  # every post-processing shortens and is free, as in the paper's table
        assert r["collision_free"] and r["length_m"] < mbpf
    assert rows[4]["length_m"] <= rows[3]["length_m"]  # tightening never lengthens the path it is given
    text = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(ROOT / "missions" / "case2.yaml"),
                           "--compare"], cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert text.returncode == 0 and "Visibility Maps + Snake" in text.stdout and "%" in text.stdout


# --------------------------------------------------------------------------- item 5: statuses


def test_time_limit_is_its_own_reason():
    sc = scenario_from_mapping(box_mission({"time_limit_s": 1e-9}))
    res = plan_scenario(sc)
    assert res.status is PlanStatus.NO_SAFE_PATH and res.reason == "time_limit"
    assert "planner.time_limit_s" in res.message


def test_gate_failure_is_its_own_reason():
    sc = scenario_from_mapping(box_mission({"post": [], "exits": False, "densify": False, "mend_rounds": 0,
                                            "cross_spans": 0}))
    res = plan_scenario(sc)  # the paper's plain MBPF chain alone, through the block: the gate refuses it
    assert not res.stage("mbpf").collision_free
    assert res.status is PlanStatus.NO_SAFE_PATH and res.reason == "gate_failed"


def test_json_has_reason_margin_and_bridges(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(box_mission({"exits": False, "mend_rounds": 0, "cross_spans": 0})), encoding="utf-8")
    proc = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(path), "--json"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    doc = json.loads(proc.stdout)
    assert doc["status"] == "ok" and doc["reason"] is None and doc["margin_m"] == 0.5
    short = next(s for s in doc["stages"] if s["name"] == "shortcut")
    assert isinstance(short["bridges"], int) and short["bridges"] >= 1  # plain MBPF cuts the block
    assert all("bridges" not in s for s in doc["stages"] if s["name"] != "shortcut")


# --------------------------------------------------------------------------- item 4: 2-D mode


def test_2d_mode_plans_at_one_height_around_what_reaches_it():
    data = box_mission({"mode": "2d", "altitude_m": 12})
    data["obstacles"].append({"type": "box", "min": [34, -25, 0], "max": [38, 25, 6]})  # low wall: flown over
    sc = scenario_from_mapping(data)
    assert sc.start_m[2] == 12 and sc.goal_m[2] == 12
    res = plan_scenario(sc)
    assert res.ok, res.message
    for stage in res.stages:
        np.testing.assert_array_equal(stage.points[:, 2], 12.0)
    assert_exactly_safe(sc.world, res.final.points, sc.start_m, sc.goal_m)
    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.trajectory import limits_from_vehicle, trajectory_from_path

    mp = mission_for_scenario(sc, res.final)
    np.testing.assert_allclose(mp.waypoints_enu[:, 2], 12.0)
    assert mp.takeoff_alt_m == pytest.approx(12.0)
    traj = trajectory_from_path(res.final.points, limits_from_vehicle(sc.vehicle), world=sc.world)
    pos = traj.states_enu(np.linspace(0.0, traj.duration_s, 200))[0]
    np.testing.assert_allclose(pos[:, 2], 12.0, atol=1e-9)


def test_2d_altitude_inside_an_obstacle_at_the_start_is_refused():
    data = box_mission({"mode": "2d", "altitude_m": 3})
    data["obstacles"].append({"type": "box", "min": [-5, -5, 0], "max": [5, 5, 5]})
    data["start"] = [0, 0, 10]  # fine in 3-D, inside the box's clearance at 3 m
    with pytest.raises(ScenarioError, match="planner.altitude_m: at 3 m: start"):
        scenario_from_mapping(data, source="m.yaml")


# --------------------------------------------------------------------------- item 1: coherent exits


def test_points_in_a_wide_low_block_leave_together_over_the_roof():
    block = Box(min_m=(20, -40, 0), max_m=(40, 40, 8))  # 80 m wide, 8 m tall: over is far shorter
    world = World(obstacles=[block], bounds=Bounds(min_m=(0, -60, 0), max_m=(60, 60, 40)), clearance_m=2.0)
    start, goal = np.array([5.0, 0.0, 6.0]), np.array([55.0, 0.0, 6.0])
    res = plan(world, start, goal, PlannerConfig(densify=None))
    assert res.ok
    mbpf = res.stage("mbpf")
    assert mbpf.collision_free  # the chain itself is free: no detour needed
    assert res.stage("shortcut").bridges == 0
    inside = (mbpf.points[:, 0] > 20) & (mbpf.points[:, 0] < 40)
    assert np.all(mbpf.points[inside, 2] > 8 + 2)  # over the roof, every one of them
    assert_exactly_safe(world, res.final.points, start, goal)
    # near-shortest over the top: start -> roof edge (clearance 2) -> roof edge -> goal
    over = 2 * np.hypot(15 - 2, 10 - 6) + 20 + 2 * 2
    assert res.final.length_m <= 1.05 * over


def test_leave_together_moves_a_run_through_a_thin_wall_to_one_side():
    world = World(obstacles=[Box(min_m=(20, -30, 0), max_m=(20.5, 30, 40))],
                  bounds=Bounds(min_m=(-5, -50, 0), max_m=(45, 50, 60)), clearance_m=2.0)
    fld = Field(world, safe_zone=0.05)
    chain = np.linspace([0.0, 0.0, 10.0], [40.0, 0.0, 10.0], 41)
    out, moved = leave_together(chain, fld)
    assert moved == 1
    near = np.abs(chain[:, 0] - 20.25) < 5
    side = out[near]
    # one side: all the run's points share the face they were moved to
    assert np.ptp(side[:, 1]) < 1e-9 and np.ptp(side[:, 2]) < 1e-9 or np.ptp(side[:, 2]) < 1e-9
    assert np.all(fld.is_safe(out[1:-1]))


def test_run_faces_answers_a_field_from_memory_and_each_field_alone():
    """The same chain asked of the same field again gets the first answer (not worked out again); another
    field of a world where the wall stands elsewhere gets its own; a changed chain gets its own."""
    from mbpf_uav.planner import exits

    def wall(x: float) -> Field:
        return Field(World(obstacles=[Box(min_m=(x, -30, 0), max_m=(x + 0.5, 30, 40))],
                           bounds=Bounds(min_m=(-5, -50, 0), max_m=(45, 50, 60)), clearance_m=2.0), safe_zone=0.05)

    chain = np.linspace([0.0, 0.0, 10.0], [40.0, 0.0, 10.0], 41)
    near, far = wall(20.0), wall(30.0)
    first = exits.run_faces(chain, near, planar=False, bounds_margin_m=0.5)
    assert exits.run_faces(chain.copy(), near, planar=False, bounds_margin_m=0.5) is first
    fresh = exits._run_faces(chain, near, planar=False, bounds_margin_m=0.5)
    assert [(i0, i1, sorted(f)) for i0, i1, f in first] == [(i0, i1, sorted(f)) for i0, i1, f in fresh]
    other = exits.run_faces(chain, far, planar=False, bounds_margin_m=0.5)
    assert [r[:2] for r in other] != [r[:2] for r in first]  # the other wall's run, not the memo's
    moved = chain.copy()
    moved[1:-1, 1] += 0.25
    assert exits.run_faces(moved, near, planar=False, bounds_margin_m=0.5) is not first
    assert exits.run_faces(chain, near, planar=True, bounds_margin_m=0.5) is not first


def _settled_across(world: World, start, goal, config: PlannerConfig):
    """The plain chain of ``config`` (descent and mending) and the planning clearance and band."""
    from mbpf_uav.planner.chain import mbpf_chain
    from mbpf_uav.planner.clearance import planning_limits
    from mbpf_uav.planner.mbpf import densify, initial_points

    fld = Field(world, safe_zone=config.safe_zone, steepness_per_m=config.steepness_per_m)
    start, goal = np.asarray(start, float), np.asarray(goal, float)
    pts = initial_points(start, goal, config.points)
    pts = pts if config.densify is None else densify(pts, fld, config.densify)
    c, band = planning_limits(world, start, goal, config.margin_m)
    out, report, _ = mbpf_chain(pts, fld, replace(config, exits=False), mend_clearance_m=c, band_m=band)
    return out, report, c, band


def test_a_segment_still_crossing_a_block_is_taken_round_it_by_the_shorter_side():
    """The plain chain's points settle on the block's front and back faces; the segment between them
    crosses it. The crossing mend moves that span round the block, by the nearer side (the block
    reaches 6 m past the line on one side, 14 m on the other), and the chain is collision-free."""
    world = World(obstacles=[Box(min_m=(20, -14, 0), max_m=(28, 6, 50))],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(50, 40, 60)), clearance_m=2.0)
    start, goal = [2.0, 0.0, 10.0], [48.0, 0.0, 10.0]
    cfg = PlannerConfig(points=30)
    without, _, c, band = _settled_across(world, start, goal, replace(cfg, cross_spans=0))
    assert not np.all(world.segments_free(without[:-1], without[1:], c, band_m=band))  # the mend rounds leave it
    out, report, c, band = _settled_across(world, start, goal, cfg)
    assert np.all(world.segments_free(out[:-1], out[1:], c, band_m=band))
    assert report.all_converged
    beside = (out[:, 0] > 20) & (out[:, 0] < 28)
    assert np.all(out[beside, 1] > 6 + c)  # past the nearer end (+y), not the far one or over the roof
    res = plan(world, start, goal, replace(cfg, exits=False))
    assert res.ok and res.stage("mbpf").collision_free and res.stage("shortcut").bridges == 0
    assert_exactly_safe(world, res.final.points, start, goal)


def test_a_climb_over_a_roof_far_longer_than_the_way_beside_is_left_to_the_detour_search(monkeypatch):
    """A tall wall across the line, each of its ends barred by a block: the ways beside it collide, and
    the way over its roof is more than CROSS_STRETCH times the shortest way. MBPF leaves that crossing
    to the detour search, which finds a shorter path than the climb."""
    import mbpf_uav.planner.chain as chain_module

    world = World(obstacles=[Box(min_m=(20, -10, 0), max_m=(22, 10, 50)),
                             Box(min_m=(12, 12, 0), max_m=(30, 30, 50)), Box(min_m=(12, -30, 0), max_m=(30, -12, 50))],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(45, 40, 60)), clearance_m=2.0)
    start, goal = [2.0, 0.0, 10.0], [42.0, 0.0, 10.0]
    cfg = PlannerConfig(exits=False, post=("shortcut",))
    res = plan(world, start, goal, cfg)
    assert res.ok and not res.stage("mbpf").collision_free and res.stage("shortcut").bridges >= 1
    assert np.max(res.stage("mbpf").points[:, 2]) < 50  # no point climbed over the wall
    assert_exactly_safe(world, res.final.points, start, goal)
    monkeypatch.setattr(chain_module, "CROSS_STRETCH", float("inf"))
    climb = plan(world, start, goal, cfg)
    assert climb.ok and climb.stage("mbpf").collision_free  # every way tried: over the roof
    assert np.max(climb.stage("mbpf").points[:, 2]) > 50 + 2
    assert res.final.length_m < climb.final.length_m


def test_ways_round_about_as_long_are_judged_by_the_line_of_sight_along_the_chain(monkeypatch):
    """A street grid (the benchmark's city, seed 2): round one building the two ways are about as long
    between the span's ends, but one is on the side the straight line passes. Judged by sight along the
    chain (the default) the final path is shorter than judged by the span's own length alone."""
    import mbpf_uav.planner.chain as chain_module
    from benchmarks.worlds import family_world

    world, start, goal = family_world("city", 2)
    cfg = PlannerConfig(chains=("plain",))
    sighted = plan(world, start, goal, cfg)
    monkeypatch.setattr(chain_module, "_by_sight", lambda *args: {})  # the first clear way round, by its length
    first = plan(world, start, goal, cfg)
    assert sighted.ok and first.ok
    assert sighted.stage("mbpf").collision_free and sighted.stage("shortcut").bridges == 0
    assert_exactly_safe(world, sighted.final.points, start, goal)
    assert sighted.final.length_m < 0.99 * first.final.length_m, (sighted.final.length_m, first.final.length_m)


def test_crossing_options_leave_out_the_faces_across_the_travel_and_come_shortest_first():
    from mbpf_uav.planner.exits import crossing_options

    world = World(obstacles=[Box(min_m=(20, -14, 0), max_m=(28, 6, 50))],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(50, 40, 60)), clearance_m=2.0)
    fld = Field(world, safe_zone=0.05)
    span = np.array([[14.0, 0.0, 10.0], [34.0, 0.0, 10.0]])  # from the front face's zone to the back's
    options = crossing_options(span, fld)
    faces = [f for f, _ in options]
    assert (0, -1) not in faces and (0, 1) not in faces  # moving along x leaves it crossing
    assert faces[0] == (1, 1)  # +y, the nearer end, first
    assert set(faces) == {(1, 1), (1, -1), (2, 1)}  # -z is the ground
    lengths = [float(np.linalg.norm(np.diff(q, axis=0), axis=1).sum()) for _, q in options]
    assert lengths == sorted(lengths)
    for _, q in options:
        np.testing.assert_array_equal(q[0], span[0])
        np.testing.assert_array_equal(q[-1], span[-1])


def test_segments_between_points_that_did_not_settle_are_not_mended():
    """A slot narrower than the safe zone: its points stop unsettled; inserting more there would not
    settle either, so the mend rounds leave those segments to the shortcut (the chain does not grow)."""
    world = _slot_world(1.2)
    start, goal = [2.0, 0.0, 15.0], [38.0, 0.0, 15.0]
    cfg = PlannerConfig(points=40, densify=None)
    out, report, c, band = _settled_across(world, start, goal, cfg)
    bare, bare_report, _, _ = _settled_across(world, start, goal, replace(cfg, mend_rounds=0, cross_spans=0))
    stuck = ~bare_report.converged
    pairs = np.flatnonzero(stuck[:-1] & stuck[1:])  # segments between two stalled points
    assert len(pairs) > 0
    # the old points stay where they descended to; between two stalled ones nothing is inserted
    where = [int(np.flatnonzero(np.all(out == p, axis=1))[0]) for p in bare]
    assert all(where[k + 1] == where[k] + 1 for k in pairs)
    assert len(out) > len(bare)  # the mend rounds did run (on the segments into and out of the slot)
    res = plan(world, start, goal, cfg)
    assert res.ok, res.message
    assert_exactly_safe(world, res.final.points, start, goal)


def test_three_box_slalom_goes_over_the_row_within_3_percent_of_the_reference():
    """Staggered boxes, each reaching one wall: each run alone picks its own side (a weave 1.28x the
    reference); runs that choose together climb over the whole row."""
    from benchmarks.reference import reference_length

    top = 20.0
    world = World(obstacles=[Box(min_m=(20, -8, 0), max_m=(26, 40, top)), Box(min_m=(40, -40, 0), max_m=(46, 8, top)),
                             Box(min_m=(60, -8, 0), max_m=(66, 40, top))],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(86, 40, 40)), clearance_m=2.0)
    start, goal = np.array([5.0, 0.0, 10.0]), np.array([81.0, 0.0, 10.0])
    ref_m, _ = reference_length(world, start, goal)
    res = plan(world, start, goal)
    assert res.ok, res.message
    assert_exactly_safe(world, res.final.points, start, goal)
    assert res.stage("mbpf").collision_free and res.stage("shortcut").bridges == 0
    assert res.final.length_m <= 1.03 * ref_m, (res.final.length_m, ref_m)
    over = (res.final.points[:, 0] > 20) & (res.final.points[:, 0] < 66)
    assert np.all(res.final.points[over, 2] > top + 2)  # over the roofs, not round the sides


def test_the_gate_refuses_a_2d_path_that_leaves_its_height():
    world = _slot_world(3.0)
    start, goal = np.array([5.0, 0.0, 12.0]), np.array([35.0, 0.0, 12.0])
    flat = np.vstack([start, [20.0, 0.0, 12.0], goal])
    assert gate(world, flat, start, goal, height_m=12.0) is None
    bent = np.vstack([start, [20.0, 0.0, 12.5], goal])
    assert gate(world, bent, start, goal) is None  # free in 3-D ...
    assert "2-D mode's height 12 m" in gate(world, bent, start, goal, height_m=12.0)  # ... but not at one height
