"""The planner's invariants, the shape of the paper's Table 1, and every shipped mission."""

from __future__ import annotations

import glob
import os
import sys
from dataclasses import replace

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from mbpf_uav.field import Field
from mbpf_uav.path import polyline_length
from mbpf_uav.planner import (
    DensifyConfig,
    PlannerConfig,
    PlanStatus,
    SnakeConfig,
    gate,
    plan,
    plan_scenario,
)
from mbpf_uav.planner.mbpf import BOUNDS_PAD_M, densify, initial_points, settle
from mbpf_uav.planner.shortcut import shortcut
from mbpf_uav.planner.snake import snake
from mbpf_uav.scenario import load_scenario
from mbpf_uav.world import Bounds, Box, Sphere, World

sys.path.insert(0, os.path.dirname(os.path.dirname(__file__)))
from benchmarks.worlds import family_world, random_world  # noqa: E402

# the paper's plain MBPF: the points descend, nothing mends the segments between them
PAPER_MBPF = {"exits": False, "mend_rounds": 0, "cross_spans": 0}
MISSIONS = sorted(glob.glob(os.path.join(os.path.dirname(__file__), "..", "missions", "*.yaml")))


@pytest.fixture(scope="module")
def planned():
    """Every shipped mission, planned once."""
    out = {}
    for path in MISSIONS:
        sc = load_scenario(path)
        out[sc.name] = (sc, plan_scenario(sc))
    return out


def test_every_shipped_mission_plans_ok_and_exactly_free(planned):
    assert {"case1", "case2", "city", "forest", "example"} <= set(planned)
    for name, (sc, result) in planned.items():
        assert result.ok, (name, result.message)
        final = result.final
        assert final.collision_free, name
        assert gate(sc.world, final.points, sc.start_m, sc.goal_m) is None, name
        assert final.min_clearance_m > sc.world.clearance_m, name
        np.testing.assert_array_equal(final.points[0], sc.start_m)
        np.testing.assert_array_equal(final.points[-1], sc.goal_m)


def test_city_and_forest_are_the_size_promised(planned):
    assert len(planned["city"][0].world.obstacles) >= 95
    assert len(planned["forest"][0].world.obstacles) >= 290


def test_case1_mbpf_converges_but_is_long_and_postprocessing_halves_it(planned):
    """Table 1, case 1: MBPF converges (free), shortcut and snake are each >= 50 % shorter."""
    sc, result = planned["case1"]
    assert sc.planner.points == 100 and sc.planner.safe_zone == 0.0005 and sc.planner.densify is None
    mbpf = result.stage("mbpf")
    assert result.mbpf.all_converged
    assert mbpf.collision_free
    for name in ("shortcut", "snake"):
        stage = result.stage(name)
        assert stage.collision_free
        assert stage.length_m <= 0.5 * mbpf.length_m, (name, stage.length_m, mbpf.length_m)


def test_case2_mbpf_collides_and_postprocessing_repairs_and_shortens(planned):
    """Table 1, case 2: the paper's plain MBPF collides; ours (coherent exits, or the plain chain with
    its crossings mended) does not; shortcut and
    snake are free and >= 15 % shorter than our MBPF chain; the mission keeps the shorter. (The plain
    chain is not compared by length: its unsettled points stop where they got furthest out, so a
    colliding chain may be the shorter.)"""
    sc, result = planned["case2"]
    assert sc.planner.points == 255 and sc.planner.safe_zone == 0.05
    paper = plan(sc.world, sc.start_m, sc.goal_m, replace(sc.planner, **PAPER_MBPF))
    assert not paper.stage("mbpf").collision_free
    plain = plan(sc.world, sc.start_m, sc.goal_m, replace(sc.planner, exits=False))
    assert plain.stage("mbpf").collision_free  # our plain chain: its crossings mended
    ours = plan(sc.world, sc.start_m, sc.goal_m, replace(sc.planner, chains=("exits",)))
    mbpf = ours.stage("mbpf")
    assert mbpf.collision_free
    for name in ("shortcut", "snake"):
        stage = ours.stage(name)
        assert stage.collision_free
        assert stage.length_m <= 0.85 * mbpf.length_m, (name, stage.length_m, mbpf.length_m)
    assert result.final.length_m <= min(ours.final.length_m, plain.final.length_m) + 1e-9


def test_stage_names_follow_the_pipeline(planned):
    _, r1 = planned["case1"]
    assert [s.stage for s in r1.stages] == ["mbpf", "shortcut", "snake", "tighten"]
    _, rx = planned["example"]
    assert [s.stage for s in rx.stages] == ["densify", "mbpf", "shortcut", "snake", "tighten"]


def test_shortcut_never_longer_and_snake_stays_free(planned):
    for name, (_sc, result) in planned.items():
        short = result.stage("shortcut")
        assert short.length_m <= result.stage("mbpf").length_m + 1e-9 or not result.stage("mbpf").collision_free
        assert result.stage("snake").collision_free, name


def _wall_world() -> World:
    return World(obstacles=[Box(min_m=(20, -30, 0), max_m=(20.5, 30, 40))],
                 bounds=Bounds(min_m=(-5, -50, 0), max_m=(45, 50, 60)), clearance_m=2.0)


def test_thin_wall_across_the_line_is_passed_on_one_side():
    world = _wall_world()
    paper = plan(world, [0, 0, 10], [40, 0, 10], PlannerConfig(points=40, densify=None, **PAPER_MBPF))
    assert not paper.stage("mbpf").collision_free  # the paper's MBPF: points settle on both faces
    assert paper.ok and world.path_free(paper.final.points)  # the detour search repairs it
    assert paper.stage("shortcut").bridges >= 1
    plain = plan(world, [0, 0, 10], [40, 0, 10], PlannerConfig(points=40, densify=None, exits=False))
    assert plain.stage("mbpf").collision_free  # our plain chain: the crossing is taken round the wall
    assert plain.stage("shortcut").bridges == 0
    assert plain.ok and world.path_free(plain.final.points)
    ours = plan(world, [0, 0, 10], [40, 0, 10], PlannerConfig(points=40, densify=None, chains=("exits",)))
    assert ours.stage("mbpf").collision_free  # ours: the run leaves the wall by one side
    assert ours.ok and world.path_free(ours.final.points)
    both = plan(world, [0, 0, 10], [40, 0, 10], PlannerConfig(points=40, densify=None))
    assert both.ok and world.path_free(both.final.points)
    assert both.final.length_m <= min(ours.final.length_m, plain.final.length_m) + 1e-9


def test_each_improvement_can_be_switched_off():
    world = _wall_world()
    bare = plan(world, [0, 0, 10], [40, 0, 10], PlannerConfig(points=40, densify=None, shortcut=False, snake=None,
                                                                 tighten=None, **PAPER_MBPF))
    assert [s.stage for s in bare.stages] == ["mbpf"]
    assert bare.status is PlanStatus.NO_SAFE_PATH  # plain MBPF collides, and the gate says so
    with pytest.raises(Exception, match="safety gate"):
        bare.final  # noqa: B018


def test_sealed_goal_is_no_safe_path_never_a_colliding_path():
    walls = [
        Box(min_m=(40, 40, 0), max_m=(60, 41, 30)), Box(min_m=(40, 59, 0), max_m=(60, 60, 30)),
        Box(min_m=(40, 40, 0), max_m=(41, 60, 30)), Box(min_m=(59, 40, 0), max_m=(60, 60, 30)),
        Box(min_m=(40, 40, 29), max_m=(60, 60, 30)),
    ]
    world = World(obstacles=walls, bounds=Bounds(min_m=(0, 0, 0), max_m=(100, 100, 50)), clearance_m=1.0)
    result = plan(world, [5, 5, 10], [50, 50, 10], PlannerConfig(points=30))
    assert result.status is PlanStatus.NO_SAFE_PATH
    assert not result.ok


def test_invalid_start_is_reported():
    world = _wall_world()
    result = plan(world, [20.2, 0, 10], [40, 0, 10])
    assert result.status is PlanStatus.INVALID_START


def test_densify_inserts_points_only_after_unsafe_points():
    world = World(obstacles=[Sphere(center_m=(50, 0, 10), radius_m=5)],
                  bounds=Bounds(min_m=(-5, -50, 0), max_m=(105, 50, 60)), clearance_m=2.0)
    fld = Field(world, safe_zone=0.05)
    pts = initial_points(np.array([0.0, 0, 10]), np.array([100.0, 0, 10]), 11)
    dense = densify(pts, fld, DensifyConfig(sensitivity=0.25))
    assert len(dense) > len(pts)
    # the original points are all still there, in order, and every inserted point is unsafe
    orig = [i for i, p in enumerate(dense) if np.any(np.all(np.isclose(pts, p), axis=1))]
    assert len(orig) == len(pts)
    inserted = np.delete(dense, orig, axis=0)
    assert not np.any(fld.is_safe(inserted))
    assert np.all(np.diff(dense[:, 0]) > 0)  # still ordered along the segment


def test_mbpf_points_settle_in_the_safe_zone_with_fixed_endpoints():
    world = World(obstacles=[Sphere(center_m=(50, 0.5, 10), radius_m=5)],
                  bounds=Bounds(min_m=(-5, -50, 0), max_m=(105, 50, 60)), clearance_m=2.0)
    fld = Field(world, safe_zone=0.05)
    pts = initial_points(np.array([0.0, 0, 10]), np.array([100.0, 0, 10]), 50)
    out, report = settle(pts, fld, PlannerConfig())
    assert report.all_converged
    assert np.all(fld.is_safe(out[1:-1]))
    np.testing.assert_array_equal(out[0], pts[0])
    np.testing.assert_array_equal(out[-1], pts[-1])
    moved = np.linalg.norm(out - pts, axis=1) > 0
    assert np.all(~moved | ~fld.is_safe(pts))  # only points that were unsafe moved


def _three(p) -> np.ndarray:
    """A chain of one movable point between fixed ends far from it."""
    return np.array([[-40.0, 0.0, 30.0], p, [40.0, 0.0, 30.0]])


def test_a_point_bouncing_in_a_gap_narrower_than_the_safe_zone_stops_early_where_it_was_furthest_out(monkeypatch):
    """Two tall walls 6 m apart (clearance 2 m, the safe zone needs 4.94 m): the point cannot settle and
    bounces from wall to wall. It stops after STALL_ITERATIONS steps without progress, unsettled, no
    closer to the walls than it began; without the rule it runs every iteration."""
    import mbpf_uav.planner.mbpf as mbpf_module

    world = World(obstacles=[Box(min_m=(-30, 3, 0), max_m=(30, 10, 60)), Box(min_m=(-30, -10, 0), max_m=(30, -3, 60))],
                  bounds=Bounds(min_m=(-50, -20, 0), max_m=(50, 20, 60)), clearance_m=2.0)
    fld = Field(world, safe_zone=0.05)
    pts = _three([0.0, 0.3, 30.0])
    out, report = settle(pts, fld, PlannerConfig())
    assert not report.converged[1]
    assert report.iterations[1] <= mbpf_module.STALL_ITERATIONS + 3
    d0, d1 = world.signed_distance(np.vstack([pts[1], out[1]]), reach_m=20.0)
    assert d1 >= d0 - 1e-9 and abs(out[1][1]) <= 3.0  # still in the gap, at least as far out as it began
    monkeypatch.setattr(mbpf_module, "STALL_ITERATIONS", 10**6)
    _, bouncing = settle(pts, fld, PlannerConfig())
    assert not bouncing.converged[1] and bouncing.iterations[1] == PlannerConfig().max_iterations


def test_a_point_the_ceiling_holds_stops_at_once_unsettled():
    """A box reaching to 1 m under the ceiling: a point inside near its top is pushed up, the bounds hold
    it just under the ceiling, and the next step would be the same: it stops there."""
    world = World(obstacles=[Box(min_m=(-10, -10, 0), max_m=(10, 10, 39))],
                  bounds=Bounds(min_m=(-50, -50, 0), max_m=(50, 50, 40)), clearance_m=2.0)
    fld = Field(world, safe_zone=0.05)
    out, report = settle(_three([0.0, 0.0, 38.5]), fld, PlannerConfig())
    assert not report.converged[1] and report.iterations[1] <= 2
    assert out[1][2] == pytest.approx(40.0 - BOUNDS_PAD_M)


@pytest.mark.parametrize("family,seed,iterations", [("slab", 1, 60), ("forest", 0, 60), ("city", 2, 60),
                                                      ("slab", 1, 3)])
def test_settle_reports_converged_exactly_where_the_final_points_are_safe(family, seed, iterations):
    """The descent's report is what the field says at the points it returns: safe where converged, for every
    way a point stops (safe, stalled in a gap, held by the bounds, or by the iteration bound: 3 iterations),
    and with only some points movable (corner mending); the fixed points count as converged."""
    world, start, goal = family_world(family, seed)
    fld = Field(world, safe_zone=PlannerConfig().safe_zone)
    pts = densify(initial_points(start, goal, 100), fld, PlannerConfig().densify)
    cfg = replace(PlannerConfig(), max_iterations=iterations)
    movable = np.arange(len(pts)) % 3 != 0
    for mask in (None, movable):
        out, report = settle(pts, fld, cfg, movable=mask)
        judged = np.ones(len(pts), dtype=bool) if mask is None else mask.copy()
        judged[[0, -1]] = False
        np.testing.assert_array_equal(report.converged[judged], fld.is_safe(out[judged]))
        assert np.all(report.converged[~judged])
        np.testing.assert_array_equal(out[~judged], pts[~judged])  # the fixed points did not move
    _, whole = settle(pts, fld, cfg)
    if (family, iterations) == ("slab", 60):  # slab's gaps: points stall, unsettled, before the bound
        assert np.any(~whole.converged & (whole.iterations < iterations))
    if iterations == 3:  # the bound stops points still on their way
        assert np.any(~whole.converged & (whole.iterations == iterations))


def test_shortcut_output_is_free_and_no_longer_than_a_free_input():
    world, s, g = random_world(20, 3)
    pts = plan(world, s, g).stage("snake").points
    short = shortcut(pts, world, PlannerConfig()).points
    assert world.path_free(short)
    assert polyline_length(short) <= polyline_length(pts) + 1e-9


def test_snake_keeps_the_path_free_with_the_clearance():
    world, s, g = random_world(30, 5)
    short = plan(world, s, g, PlannerConfig(snake=None)).final.points
    relaxed = snake(short, world, SnakeConfig(alpha=1.0, beta=2.0))
    assert world.path_free(relaxed)
    np.testing.assert_array_equal(relaxed[0], short[0])
    np.testing.assert_array_equal(relaxed[-1], short[-1])


@settings(max_examples=15, deadline=None, suppress_health_check=[HealthCheck.too_slow], derandomize=True)
@given(n=st.integers(min_value=3, max_value=40), seed=st.integers(min_value=0, max_value=10_000))
def test_every_ok_path_on_random_worlds_is_exactly_free_and_keeps_its_endpoints(n, seed):
    world, s, g = random_world(n, seed)
    result = plan(world, s, g)
    assert result.ok, result.message  # these worlds always have a path: the ceiling is open
    pts = result.final.points
    assert world.path_free(pts)
    np.testing.assert_array_equal(pts[0], s)
    np.testing.assert_array_equal(pts[-1], g)
    assert gate(world, pts, s, g) is None


def _contour_energy(v: np.ndarray, alpha: float, beta: float) -> float:
    first = np.sum((v[1:] - v[:-1]) ** 2)
    second = np.sum((v[2:] - 2 * v[1:-1] + v[:-2]) ** 2)
    return float(alpha * first + beta * second)


@pytest.mark.parametrize("n", [3, 4, 5, 9])
def test_snake_energy_change_matches_the_whole_contour_energy(n: int) -> None:
    from mbpf_uav.planner.snake import _OFFSETS_3D as _OFFSETS
    from mbpf_uav.planner.snake import _energy

    rng = np.random.default_rng(n)
    v = rng.uniform(-5, 5, (n, 3))
    idx = np.arange(1, n - 1)
    alpha, beta, step = 0.7, 1.3, 0.4
    got = _energy(v, idx, step, alpha, beta, _OFFSETS)
    base = _contour_energy(v, alpha, beta)
    for j, i in enumerate(idx):
        for k, o in enumerate(_OFFSETS):
            moved = v.copy()
            moved[i] += step * o
            assert got[j, k] == pytest.approx(_contour_energy(moved, alpha, beta) - base, abs=1e-9)


@pytest.mark.parametrize("family", ["city", "forest"])
def test_snake_skipping_points_whose_window_did_not_move_changes_nothing(family, monkeypatch):
    """A point judged again with the same neighbours at the same proximity would stay: skipping it gives
    the same contour, bit for bit, with fewer segments tested (a shortcut path in a city and a forest)."""
    from benchmarks.worlds import family_world
    from mbpf_uav.planner import snake as snake_module

    world, s, g = family_world(family, 2)
    pts = plan(world, s, g, PlannerConfig(snake=None)).final.points
    tested = []
    real_free = World.segments_free

    def counted(self, a, b, *args, **kwargs):
        tested.append(len(np.atleast_2d(a)))
        return real_free(self, a, b, *args, **kwargs)

    monkeypatch.setattr(World, "segments_free", counted)
    config = PlannerConfig().snake
    skipped = snake(pts, world, config)
    with_skip = sum(tested)
    real_relax = snake_module._relax
    monkeypatch.setattr(snake_module, "_relax", lambda *a, **k: real_relax(*a, **k, skip_unchanged=False))
    tested.clear()
    every = snake(pts, world, config)
    np.testing.assert_array_equal(skipped, every)
    assert with_skip < sum(tested)
