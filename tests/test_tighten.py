"""Tightening (``planner/tighten.py``) and the batched string pull it ends with (``shortcut.pull_string``).

Every result is checked with the exact segment test at the planning clearance, and lengths against
what geometry says the shortest path is.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from mission_files import assert_planner_refused, box_mission

from mbpf_uav.path import polyline_length
from mbpf_uav.planner import PlannerConfig, plan
from mbpf_uav.planner.clearance import planning_limits
from mbpf_uav.planner.config import TightenConfig
from mbpf_uav.planner.shortcut import PULL_PAIRS, pull_string
from mbpf_uav.planner.tighten import STRAIGHT_TOL_M, _straightened, tighten
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.world import Bounds, Box, Cylinder, Sphere, World

MARGIN = 0.5


def _pillar_world() -> World:
    """One pillar from the ground to the ceiling: the only way is round it."""
    return World(obstacles=[Cylinder(center_m=(0.0, 0.0), radius_m=5.0, z_min_m=0.0, z_max_m=40.0)],
                 bounds=Bounds(min_m=(-40, -40, 0), max_m=(40, 40, 40)), clearance_m=2.0)


def _round_pillar_m(d: float, r: float) -> float:
    """Shortest length between two points ``d`` from a disc's centre, on opposite sides, round the disc of radius r."""
    tangent = math.sqrt(d * d - r * r)
    arc = r * (math.pi - 2.0 * math.acos(r / d))
    return 2.0 * tangent + arc


def _wide_arc(d: float, r: float, z: float, n: int = 30) -> np.ndarray:
    """From (-d, 0) to (d, 0) at height z: tangents to a circle of radius r round the origin, and the arc between
    (the shape of a path the snake leaves a safe zone's width outside an obstacle)."""
    a = math.acos(r / d)
    t = np.linspace(math.pi - a, a, n)
    arc = np.column_stack([r * np.cos(t), r * np.sin(t), np.full_like(t, z)])
    return np.vstack([[-d, 0.0, z], arc, [d, 0.0, z]])


def test_a_wide_path_round_a_pillar_is_pulled_onto_the_circle_it_keeps():
    world = _pillar_world()
    wide = _wide_arc(30.0, 12.0, 10.0)
    start, goal = wide[0], wide[-1]
    c, band = planning_limits(world, start, goal, MARGIN)
    assert np.all(world.segments_free(wide[:-1], wide[1:], c, band_m=band))
    out = tighten(wide, world, TightenConfig(), margin_m=MARGIN)
    assert np.array_equal(out[0], start) and np.array_equal(out[-1], goal)
    assert np.all(world.segments_free(out[:-1], out[1:], c, band_m=band))  # free at the planning clearance
    # the segments it makes keep extra_margin_m beyond the planning clearance (room for an autopilot that
    # cuts a corner): the shortest such path wraps the circle of radius 5 + c + extra
    kept = c + TightenConfig().extra_margin_m
    assert world.path_min_clearance(out) >= kept - 1e-6
    shortest = _round_pillar_m(30.0, 5.0 + kept)
    assert polyline_length(wide) > 1.04 * shortest
    # never shorter than geometry allows (the test is exact), and within 0.5 % of it
    assert shortest - 1e-6 <= polyline_length(out) <= 1.005 * shortest
    assert len(out) <= 6  # the string pull keeps a vertex only where the path bends


def test_a_colliding_path_is_returned_as_it_is():
    world = _pillar_world()
    through = np.array([[-30.0, 0.0, 10.0], [0.0, 1.0, 10.0], [30.0, 0.0, 10.0]])
    assert np.array_equal(tighten(through, world, TightenConfig(), margin_m=MARGIN), through)


def test_a_path_at_one_height_stays_at_it():
    """What 2-D mode relies on. The sphere's centre is 2 m below the path and 8 m aside, so the shortest way
    round it in 3-D leaves that height; the tightened path wraps the grown sphere's circle at the height."""
    world = World(obstacles=[Sphere(center_m=(0.0, -8.0, 8.0), radius_m=12.0)],
                  bounds=Bounds(min_m=(-50, -50, 0), max_m=(50, 50, 50)), clearance_m=2.0)
    wide = _wide_arc(45.0, 22.0, 10.0)
    c, band = planning_limits(world, wide[0], wide[-1], MARGIN)
    assert np.all(world.segments_free(wide[:-1], wide[1:], c, band_m=band))
    flat = tighten(wide, world, TightenConfig(), margin_m=MARGIN)
    assert np.all(flat[:, 2] == 10.0)
    assert np.all(world.segments_free(flat[:-1], flat[1:], c, band_m=band))
    assert polyline_length(flat) < 0.97 * polyline_length(wide)


def test_the_default_plan_is_tightened_and_stays_exactly_free():
    world = World(obstacles=[Box(min_m=(20, -15, 0), max_m=(24, 3, 40)), Box(min_m=(40, -3, 0), max_m=(44, 15, 40))],
                  bounds=Bounds(min_m=(0, -30, 0), max_m=(70, 30, 40)), clearance_m=2.0)
    start, goal = (2.0, 0.0, 10.0), (68.0, 0.0, 10.0)
    res = plan(world, start, goal)
    assert res.ok, res.message
    assert [s.stage for s in res.stages][-2:] == ["snake", "tighten"]
    snaked, tight = res.stage("snake"), res.stage("tighten")
    assert tight.collision_free and world.path_free(tight.points)
    assert tight.length_m < snaked.length_m  # the snake left the corners wide
    assert len(tight.points) < len(snaked.points)  # and the needless vertices were dropped
    assert res.final.length_m == tight.length_m


def test_straight_stretches_lose_their_vertices_where_the_one_segment_is_free():
    """Before tightening's last string pull: collinear vertices go, the corner stays, the result is exactly free."""
    world = _pillar_world()
    leg1 = np.column_stack([np.linspace(-30.0, -10.0, 6), np.full(6, 12.0), np.full(6, 10.0)])
    leg2 = np.column_stack([np.linspace(-10.0, 30.0, 9), np.linspace(12.0, 20.0, 9), np.full(9, 10.0)])
    bent = np.vstack([leg1, leg2[1:]])
    assert np.all(world.segments_free(bent[:-1], bent[1:], 2.5))
    out = _straightened(bent, world, 2.5, 1e-3)
    assert np.array_equal(out, bent[[0, 5, len(bent) - 1]])
    assert np.all(world.segments_free(out[:-1], out[1:], 2.5))


def test_a_straight_looking_run_whose_one_segment_would_collide_is_kept():
    """A fine arc round the pillar: each vertex lies within the tolerance of its neighbours' chord, but the
    one segment joining the arc's ends would cut through the pillar, so every vertex stays."""
    world = _pillar_world()
    r = 9.0
    step = math.sqrt(8.0 * r * STRAIGHT_TOL_M) / 4.0  # a vertex lies a quarter of the tolerance off its neighbours' chord
    t = np.linspace(math.pi, 0.0, int(math.pi * r / step) + 1)
    arc = np.column_stack([r * np.cos(t), r * np.sin(t), np.full_like(t, 10.0)])
    assert np.all(world.segments_free(arc[:-1], arc[1:], 2.5))
    assert np.array_equal(_straightened(arc, world, 2.5, 1e-3), arc)


def test_pull_string_keeps_the_shortest_sub_polyline():
    """A zig-zag beside a wall: the shortest sub-polyline is not the greedy one (furthest seen first)."""
    world = World(obstacles=[Box(min_m=(10, 4, 0), max_m=(12, 30, 40))],
                  bounds=Bounds(min_m=(-10, -30, 0), max_m=(40, 30, 40)), clearance_m=1.0)
    pts = np.array([[0, 0, 5], [5, 0, 5], [11, 0, 5], [11, -2, 5], [20, 0, 5], [30, 0, 5]], dtype=float)
    out = pull_string(pts, world, 1.0, 1e-3)
    assert np.array_equal(out, pts[[0, 5]])  # the straight line is free: nothing between is kept
    walled = World(obstacles=[Box(min_m=(10, -30, 0), max_m=(12, 1, 40))],
                   bounds=Bounds(min_m=(-10, -30, 0), max_m=(40, 30, 40)), clearance_m=1.0)
    # round the wall's end at y = 1: the vertices at y = 3 are needed, the detours between are not
    bent = np.array([[0, 0, 5], [5, 3, 5], [8, 8, 5], [11, 3, 5], [14, 8, 5], [17, 3, 5], [30, 0, 5]], dtype=float)
    assert np.all(walled.segments_free(bent[:-1], bent[1:], 1.0))
    pulled = pull_string(bent, walled, 1.0, 1e-3)
    assert np.all(walled.segments_free(pulled[:-1], pulled[1:], 1.0))
    assert np.array_equal(pulled, bent[[0, 3, 6]])  # the one shortest: through (11, 3)


def test_pull_string_with_a_most_reach_joins_no_vertices_further_apart():
    """Tightening's first pull (``most_reach``): a straight line of ten vertices, free end to end, keeps every
    third vertex at a reach of 3, and only its ends without one."""
    world = _pillar_world()
    line = np.column_stack([np.linspace(-30.0, 30.0, 10), np.full(10, 20.0), np.full(10, 10.0)])
    assert np.array_equal(pull_string(line, world, 2.5, 1e-3), line[[0, 9]])
    short = pull_string(line, world, 2.5, 1e-3, most_reach=3)
    assert np.array_equal(short, line[[0, 3, 6, 9]])
    assert np.all(world.segments_free(short[:-1], short[1:], 2.5))


def test_pull_string_on_a_long_polyline_tests_a_band_of_pairs():
    world = _pillar_world()
    t = np.linspace(0.0, math.pi, 400)
    arc = np.column_stack([-30.0 * np.cos(t), 30.0 * np.sin(t), np.full_like(t, 10.0)])  # 400 vertices, far out
    out = pull_string(arc, world, 2.5, 1e-3)
    assert np.all(world.segments_free(out[:-1], out[1:], 2.5))
    reach = PULL_PAIRS // len(arc)  # a band of pairs: each kept segment skips at most this many vertices
    assert polyline_length(out) < polyline_length(arc) and len(out) <= len(arc) / reach + 1
    assert np.array_equal(out[0], arc[0]) and np.array_equal(out[-1], arc[-1])


def test_tighten_keys_are_read_and_checked():
    sc = scenario_from_mapping(box_mission({"tighten": {"spacing_m": 4.0, "sweeps": 2, "extra_margin_m": 0}}))
    assert sc.planner.tighten == TightenConfig(spacing_m=4.0, sweeps=2, extra_margin_m=0.0)
    assert scenario_from_mapping(box_mission({"tighten": False})).planner.tighten is None
    assert scenario_from_mapping(box_mission({"post": ["shortcut", "tighten"]})).planner.post == ("shortcut", "tighten")
    assert PlannerConfig().post == ("shortcut", "snake", "tighten")


@pytest.mark.parametrize("planner,key", [
    ({"tighten": {"sweeps": 0}}, "planner.tighten.sweeps"),
    ({"tighten": {"spacing_m": -1}}, "planner.tighten.spacing_m"),
    ({"tighten": {"pull": 1}}, "planner.tighten.pull"),
    ({"tighten": {"extra_margin_m": -0.1}}, "planner.tighten.extra_margin_m"),
    ({"post": ["tighten", "tighten"]}, "planner.post"),
])
def test_bad_tighten_keys_are_one_line_errors(planner, key):
    assert_planner_refused(planner, key)
