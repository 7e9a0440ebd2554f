"""``planner.chains``: the MBPF chains (coherent exits, the paper's plain chain, the plain chain started
over the obstacles) are post-processed and the shortest final path that passes the exact gate is kept,
the cheaper chain first and the others only while the kept path is more than ``chain_slack`` longer than
the straight line; each result is checked exactly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from exact_checks import assert_exactly_safe
from mission_files import assert_planner_refused, box_mission

from mbpf_uav.field import Field
from mbpf_uav.path import polyline_gap_m
from mbpf_uav.planner import PlannerConfig, plan
from mbpf_uav.planner.aside import (
    SIDE_FRACTION,
    WEAVE_SLACK,
    aside_points,
    first_side,
    side_ties,
    weaves,
)
from mbpf_uav.planner.config import CHAINS
from mbpf_uav.planner.flank import flank_points
from mbpf_uav.planner.mbpf import densify, initial_points
from mbpf_uav.planner.over import ABOVE_M, over_points
from mbpf_uav.planner.pipeline import _sides_next
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.world import Bounds, Box, World

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.worlds import family_world, random_world  # noqa: E402


def _slalom() -> tuple[World, np.ndarray, np.ndarray]:
    """Three staggered boxes, each reaching one wall: the plain chain weaves, coherent exits climb the row."""
    world = World(obstacles=[Box(min_m=(20, -8, 0), max_m=(26, 40, 20)), Box(min_m=(40, -40, 0), max_m=(46, 8, 20)),
                             Box(min_m=(60, -8, 0), max_m=(66, 40, 20))],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(86, 40, 40)), clearance_m=2.0)
    return world, np.array([5.0, 0.0, 10.0]), np.array([81.0, 0.0, 10.0])


TWO_CHAINS = PlannerConfig(chains=("exits", "plain"))
# both chains post-processed in full unless one is the straight line
EVERY_CHAIN = replace(TWO_CHAINS, chain_slack=0.0, snake_gain_bound=1.0)


def _each_and_both(world, start, goal, cfg: PlannerConfig = EVERY_CHAIN):
    """The plan with each chain alone, then with both."""
    one = {k: plan(world, start, goal, replace(cfg, chains=(k,))) for k in ("exits", "plain")}
    return one, plan(world, start, goal, cfg)


@pytest.mark.parametrize("world_of,winner", [(lambda: random_world(10, 0), "plain"), (_slalom, "exits")],
                         ids=["random_world_10_seed_0", "three_box_slalom"])
def test_the_shorter_chain_is_kept_and_exactly_safe(world_of, winner):
    world, start, goal = world_of()
    one, both = _each_and_both(world, start, goal)
    assert one["exits"].ok and one["plain"].ok
    loser = "plain" if winner == "exits" else "exits"
    assert one[winner].final.length_m < one[loser].final.length_m  # the world really separates the chains
    assert both.ok and both.chain == winner
    assert_exactly_safe(world, both.final.points, start, goal)
    np.testing.assert_allclose(both.final.points, one[winner].final.points)  # the winner's own final path
    assert both.stage("mbpf").length_m == pytest.approx(one[winner].stage("mbpf").length_m)
    assert dict(both.chains_tried) == pytest.approx({k: one[k].final.length_m for k in one})


def test_a_chain_whose_shortcut_is_far_longer_is_not_smoothed_and_the_same_path_is_kept():
    """The three-box slalom: the plain chain's shortcut path is over 15 % longer than the exits chain's
    final path, so the snake (which never gains that much) is not run on it; the result is the same."""
    world, start, goal = _slalom()
    full = plan(world, start, goal, EVERY_CHAIN)
    pruned = plan(world, start, goal, replace(EVERY_CHAIN, snake_gain_bound=PlannerConfig().snake_gain_bound))
    assert full.ok and pruned.ok and full.chain == pruned.chain == "exits"
    lengths = dict(full.chains_tried)
    assert lengths["plain"] * (1 - PlannerConfig().snake_gain_bound) > lengths["exits"]  # the world separates them
    assert [k for k, _ in pruned.chains_tried] == ["exits"]  # the plain chain was shortcut, not smoothed
    np.testing.assert_allclose(pruned.final.points, full.final.points)
    assert_exactly_safe(world, pruned.final.points, start, goal)


def test_two_chains_that_shortcut_to_the_same_path_are_smoothed_once():
    """A walled yard with one gate facing away (the courtyard family, seed 0): both chains are far over
    the straight line and their shortcut paths are the same, so the snake runs on one of them."""
    world, start, goal = family_world("courtyard", 0)[:3]
    every = plan(world, start, goal, EVERY_CHAIN)
    lengths = [m for _, m in every.chains_tried]
    assert len(lengths) == 2 and lengths[0] == pytest.approx(lengths[1], abs=1e-9)  # the same path twice
    once = plan(world, start, goal)
    assert once.ok and len(once.chains_tried) == 1
    np.testing.assert_allclose(once.final.points, every.final.points)
    assert_exactly_safe(world, once.final.points, start, goal)


def test_chains_that_shortcut_the_same_way_are_smoothed_once():
    """The cup family, seed 1: the coherent-exit and the plain chain shortcut to one corner over the wall,
    2.6 m apart, closer than the clearance everywhere: only the first is smoothed, and the path kept is
    within 0.2 % of the shorter of the two smoothed alone."""
    world, start, goal = family_world("cup", 1)[:3]
    alone = {k: plan(world, start, goal, replace(PlannerConfig(), chains=(k,))) for k in ("exits", "plain")}
    ways = [r.stage("shortcut").points for r in alone.values()]
    assert not np.array_equal(*ways) and polyline_gap_m(*ways) < world.clearance_m
    kept = plan(world, start, goal)
    assert kept.ok and len(kept.chains_tried) == 1
    assert kept.final.length_m <= 1.002 * min(r.final.length_m for r in alone.values())
    assert_exactly_safe(world, kept.final.points, start, goal)


def test_polyline_gap_is_the_hausdorff_distance_and_parts_two_sides_of_an_obstacle():
    line = np.array([[0.0, 0.0, 5.0], [50.0, 0.0, 5.0]])
    assert polyline_gap_m(line, line + [0.0, 1.0, 0.0]) == pytest.approx(1.0, abs=1e-9)
    bent = np.array([[0.0, 0.0, 5.0], [25.0, 3.0, 5.0], [50.0, 0.0, 5.0]])
    assert polyline_gap_m(line, bent) == pytest.approx(3.0, abs=0.25)  # sampled every 0.5 m
    assert polyline_gap_m(bent, line) == polyline_gap_m(line, bent)
    world = World(obstacles=[Box(min_m=(23, -2, 0), max_m=(27, 2, 20))], bounds=Bounds(min_m=(0, -20, 0),
                  max_m=(50, 20, 20)), clearance_m=2.0)
    left, right = (np.array([[0.0, 0.0, 5.0], [25.0, y, 5.0], [50.0, 0.0, 5.0]]) for y in (-5.0, 5.0))
    assert world.path_free(left) and world.path_free(right)
    assert polyline_gap_m(left, right) >= 2 * world.clearance_m  # round either side: never the same way


@pytest.mark.parametrize("cfg", [PlannerConfig(), EVERY_CHAIN], ids=["default_slack", "no_slack"])
def test_a_chain_as_short_as_the_straight_line_stops_the_search(cfg):
    world = World(obstacles=[Box(min_m=(20, 20, 0), max_m=(25, 25, 10))],
                  bounds=Bounds(min_m=(0, -10, 0), max_m=(40, 30, 30)), clearance_m=2.0)
    start, goal = np.array([2.0, 0.0, 10.0]), np.array([38.0, 0.0, 10.0])
    res = plan(world, start, goal, cfg)
    assert res.ok and res.chain == "plain"  # few colliding segments: the cheap plain chain goes first
    assert [k for k, _ in res.chains_tried] == ["plain"]  # the exits chain was not post-processed
    assert res.final.length_m == pytest.approx(np.linalg.norm(goal - start))
    assert_exactly_safe(world, res.final.points, start, goal)


def test_a_path_within_the_slack_of_the_straight_line_stops_the_search():
    """random_world(10, 0): the plain chain's path is 1.2 % over the straight line, under the 5 % slack."""
    world, start, goal = random_world(10, 0)
    res = plan(world, start, goal)  # every chain listed: the first is enough
    every = plan(world, start, goal, EVERY_CHAIN)
    assert res.ok and [k for k, _ in res.chains_tried] == ["plain"]
    assert len(every.chains_tried) == 2  # without the slack the other chain is post-processed too
    straight = float(np.linalg.norm(goal - start))
    assert res.final.length_m <= (1.0 + PlannerConfig().chain_slack) * straight
    # what stopping cost is bounded by the slack: no path is shorter than the straight line
    assert res.final.length_m <= (1.0 + PlannerConfig().chain_slack) * every.final.length_m
    assert_exactly_safe(world, res.final.points, start, goal)


def test_a_path_beyond_the_slack_tries_the_other_chain():
    """The three-box slalom: the plain chain's path is far over the straight line, so exits runs and wins
    (each chain smoothed, so that both are listed in the order they ran)."""
    world, start, goal = _slalom()
    res = plan(world, start, goal, replace(TWO_CHAINS, snake_gain_bound=1.0))
    assert [k for k, _ in res.chains_tried] == ["plain", "exits"]
    assert res.ok and res.chain == "exits"
    assert dict(res.chains_tried)["plain"] > (1.0 + PlannerConfig().chain_slack) * np.linalg.norm(goal - start)
    assert_exactly_safe(world, res.final.points, start, goal)


def test_a_plain_chain_that_collides_often_goes_second():
    """Six walls across the line: the settled plain chain cuts them in many segments, so exits goes first."""
    from mbpf_uav.planner.clearance import planning_limits
    from mbpf_uav.planner.pipeline import PLAIN_FIRST_MOST_COLLIDING

    world = World(obstacles=[Box(min_m=(10 + 10 * k, -30, 0), max_m=(14 + 10 * k, 30, 20)) for k in range(6)],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(80, 40, 40)), clearance_m=2.0)
    start, goal = np.array([3.0, 0.0, 10.0]), np.array([77.0, 0.0, 10.0])
    plain = plan(world, start, goal, PlannerConfig(chains=("plain",), post=())).stage("mbpf").points
    c, band = planning_limits(world, start, goal, PlannerConfig().margin_m)
    assert np.count_nonzero(~world.segments_free(plain[:-1], plain[1:], c, band_m=band)) > PLAIN_FIRST_MOST_COLLIDING
    res = plan(world, start, goal, PlannerConfig(snake_gain_bound=1.0))  # chains listed in the order they ran
    assert res.ok and res.chains_tried[0][0] == "exits"
    assert_exactly_safe(world, res.final.points, start, goal)


@pytest.mark.parametrize("value", [-0.1, "x", 2.0, True])
def test_bad_chain_slack_is_one_line_naming_the_key(value):
    assert_planner_refused({"chain_slack": value}, "planner.chain_slack")
    assert_planner_refused({"snake_gain_bound": value}, "planner.snake_gain_bound")


def test_chain_slack_is_read():
    assert scenario_from_mapping(box_mission({"chain_slack": 0})).planner.chain_slack == 0.0
    assert scenario_from_mapping(box_mission({"snake_gain_bound": 1})).planner.snake_gain_bound == 1.0


def test_exits_false_is_the_plain_chain_alone():
    world, start, goal = _slalom()
    res = plan(world, start, goal, PlannerConfig(exits=False))
    assert res.ok and res.chain == "plain" and [k for k, _ in res.chains_tried] == ["plain"]


def test_a_chain_that_fails_the_gate_loses_to_one_that_passes():
    """With no post-processing the plain chain cuts the block (the gate refuses it); the exits chain wins."""
    world = World(obstacles=[Box(min_m=(20, -8, 0), max_m=(30, 8, 30))],
                  bounds=Bounds(min_m=(-10, -30, 0), max_m=(70, 30, 40)), clearance_m=2.0)
    start, goal = np.array([0.0, 0.0, 10.0]), np.array([60.0, 0.0, 10.0])
    paper = {"mend_rounds": 0, "cross_spans": 0}  # the paper's plain MBPF: nothing mends its segments
    alone = plan(world, start, goal, PlannerConfig(post=(), densify=None, chains=("plain",), **paper))
    assert not alone.ok and alone.reason == "gate_failed"
    res = plan(world, start, goal, PlannerConfig(post=(), densify=None, **paper))
    assert res.ok and res.chain == "exits"
    assert dict(res.chains_tried)["plain"] is None
    assert_exactly_safe(world, res.final.points, start, goal)


@pytest.mark.parametrize("chains", [["exits"], ["plain"], ["plain", "exits"], ["over", "plain"]])
def test_chains_key_is_read(chains):
    sc = scenario_from_mapping(box_mission({"chains": chains}))
    assert sc.planner.chains == tuple(chains)


@pytest.mark.parametrize("planner,key", [
    ({"chains": []}, "planner.chains"),
    ({"chains": "plain"}, "planner.chains"),
    ({"chains": ["plain", "plain"]}, "planner.chains"),
    ({"chains": ["paper"]}, "planner.chains[0]"),
    ({"chains": ["exits", 3]}, "planner.chains[1]"),
    ({"chains": ["exits"], "exits": False}, "planner.chains"),
    ({"chains": ["plain", "over"], "exits": False}, "planner.chains"),
], ids=lambda v: str(v))
def test_bad_chains_are_one_line_naming_the_key(planner, key):
    assert_planner_refused(planner, key)


def test_plan_json_and_text_name_the_chain_kept(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(box_mission({})), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(path), "--json"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["mbpf_chain"] in CHAINS
    text = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert text.returncode == 0, text.stderr
    line = next(x for x in text.stdout.splitlines() if x.startswith("mbpf chain:"))
    assert line.startswith(f"mbpf chain: {doc['mbpf_chain']} kept")


# --------------------------------------------------------------------------- the chain over the obstacles


def test_over_a_staggered_row_the_chain_over_it_beats_the_weave():
    """Slalom seed 7: five tall boxes from alternate walls; exits and plain both weave round the tips (1.21x
    the reference path); the chain started over the row flies over the four that leave room under the
    ceiling and round the fifth, which does not."""
    world, start, goal = family_world("slalom", 7)
    two = plan(world, start, goal, TWO_CHAINS)
    res = plan(world, start, goal)
    assert two.ok and res.ok and res.chain == "over"
    assert res.final.length_m < 0.9 * two.final.length_m
    assert_exactly_safe(world, res.final.points, start, goal)
    pts = res.final.points
    assert pts[:, 2].max() > 30.0  # over the row's roofs (32-38 m) ...
    tall = world.obstacles[4]  # ... but not over the fifth box (39.9 m, 0.1 m under the ceiling)
    beside = (pts[:, 0] > tall.min_m[0]) & (pts[:, 0] < tall.max_m[0])
    assert np.all(pts[beside, 1] < tall.min_m[1])


def test_over_points_climb_cross_and_descend():
    world, start, goal = _slalom()  # boxes 20 m tall, ceiling 40 m
    safe = 5.0
    pts = over_points(world, start, goal, 100, safe)
    assert len(pts) == 100 and np.array_equal(pts[0], start) and np.array_equal(pts[-1], goal)
    h = 20.0 + safe + ABOVE_M
    assert pts[:, 2].max() == pytest.approx(h)
    assert np.all(np.isclose(pts[:, 2], h) | np.isclose(pts[:, 0], start[0]) | np.isclose(pts[:, 0], goal[0]))
    assert world.path_free(pts)  # above every box: nothing left for MBPF to move


def test_no_chain_over_walls_to_the_ceiling_or_an_empty_line():
    wall = World(obstacles=[Box(min_m=(20, -40, 0), max_m=(22, -6, 40)), Box(min_m=(20, 6, 0), max_m=(22, 40, 40))],
                 bounds=Bounds(min_m=(0, -40, 0), max_m=(40, 40, 40)), clearance_m=2.0)
    start, goal = np.array([5.0, 10.0, 10.0]), np.array([35.0, 10.0, 10.0])  # the line meets the wall
    assert wall.obstacles_near(np.vstack([start, goal]), 2.0) == [1]
    assert over_points(wall, start, goal, 50, 5.0) is None  # nothing to fly over
    res = plan(wall, start, goal)
    assert res.ok and "over" not in [k for k, _ in res.chains_tried]
    empty = World(obstacles=[], bounds=wall.bounds, clearance_m=2.0)
    assert over_points(empty, start, goal, 50, 5.0) is None


def test_the_chain_over_is_never_built_in_2d_mode():
    assert "over" not in PlannerConfig(mode="2d", altitude_m=10.0).chain_kinds
    assert PlannerConfig(chains=("over",)).chain_kinds == ("plain", "over")  # plain when there is nothing to fly over
    assert PlannerConfig(exits=False).chain_kinds == ("plain",)  # the paper's chain alone


# --------------------------------------------------------------------------- the chains beside the line


def _blocks_on_the_line(n: int = 4) -> tuple[World, np.ndarray, np.ndarray]:
    """Square blocks centred on the straight line, far apart: each can be left by either side for the same length."""
    blocks = [Box(min_m=(20.0 + 25.0 * k, -5.0, 0.0), max_m=(30.0 + 25.0 * k, 5.0, 30.0)) for k in range(n)]
    world = World(obstacles=blocks, bounds=Bounds(min_m=(0, -40, 0), max_m=(40.0 + 25.0 * n, 40, 20)),
                  clearance_m=2.0)
    return world, np.array([5.0, 0.0, 10.0]), np.array([35.0 + 25.0 * n, 0.0, 10.0])


def _straight_chain(world: World, start, goal):
    cfg = PlannerConfig()
    fld = Field(world, safe_zone=cfg.safe_zone, steepness_per_m=cfg.steepness_per_m)
    return densify(initial_points(start, goal, cfg.points), fld, cfg.densify), fld


def test_side_ties_count_obstacles_met_near_their_middle_and_not_walls_met_head_on():
    world, start, goal = _blocks_on_the_line(4)
    line, fld = _straight_chain(world, start, goal)
    ties = side_ties(line, fld, planar=False)
    assert len(ties) == 4  # one point per block, the middle of the run inside it
    for tie, block in zip(ties, world.obstacles):
        assert block.min_m[0] <= tie[0] <= block.max_m[0] and abs(tie[1]) < 1e-9
    # the same blocks moved off the line: the near side is much shorter than the far side
    off = World(obstacles=[replace(b, min_m=(b.min_m[0], 2.0, 0.0), max_m=(b.max_m[0], 12.0, 30.0))
                           for b in world.obstacles], bounds=world.bounds, clearance_m=2.0)
    line, fld = _straight_chain(off, start, goal)
    assert len(side_ties(line, fld, planar=False)) == 0
    # a wall across the whole world met head on: its front and back faces are not ways round
    wall = World(obstacles=[Box(min_m=(40, -40, 0), max_m=(42, 40, 20))], bounds=world.bounds, clearance_m=2.0)
    line, fld = _straight_chain(wall, start, goal)
    assert len(side_ties(line, fld, planar=False)) == 0


def _passing(start, goal, blocks, sides) -> np.ndarray:
    """A path from ``start`` to ``goal`` that passes each block 8 m to the given side (+1 left, -1 right)."""
    mid = [(0.5 * (b.min_m[0] + b.max_m[0]), 8.0 * side, 10.0) for b, side in zip(blocks, sides)]
    return np.vstack([start, *mid, goal])


def test_a_path_weaves_when_it_passes_the_lines_obstacles_on_both_sides():
    world, start, goal = _blocks_on_the_line(4)
    line, fld = _straight_chain(world, start, goal)
    ties = side_ties(line, fld, planar=False)
    assert weaves(_passing(start, goal, world.obstacles, (1, 1, -1, 1)), ties)
    assert weaves(_passing(start, goal, world.obstacles, (-1, 1, 1, 1)), ties)
    assert not weaves(_passing(start, goal, world.obstacles, (1, 1, 1, 1)), ties)
    assert not weaves(_passing(start, goal, world.obstacles, (-1, -1, -1, -1)), ties)
    assert not weaves(_passing(start, goal, world.obstacles, (1, -1, 1, -1)), ties[:1])  # one tie: no side to keep


def test_a_path_that_weaves_through_the_street_grid_gets_a_chain_beside_the_line():
    """city seed 5: the plain chain's path is 3.9 % over the straight line, inside the 5 % slack, but it goes round
    the blocks on the diagonal by the left, then the right, then the left: the chain beside the line, which keeps
    one side, is kept, 2.4 % shorter."""
    world, start, goal = family_world("city", 5)
    straight = float(np.linalg.norm(goal - start))
    cfg = PlannerConfig()
    without = plan(world, start, goal, replace(cfg, chains=tuple(k for k in cfg.chains if k not in ("left", "right"))))
    res = plan(world, start, goal, cfg)
    assert without.ok and without.chain == "plain"
    assert (1.0 + WEAVE_SLACK) * straight < without.final.length_m <= (1.0 + cfg.chain_slack) * straight
    line, fld = _straight_chain(world, start, goal)
    assert weaves(without.final.points, side_ties(line, fld, planar=False))
    assert res.ok and res.chain in ("left", "right")
    assert res.final.length_m < 0.98 * without.final.length_m
    assert not weaves(res.final.points, side_ties(line, fld, planar=False))
    assert_exactly_safe(world, res.final.points, start, goal)


def test_a_weaving_path_within_the_weave_slack_gets_no_chain_beside_the_line(monkeypatch):
    """city seed 5 again, its plain path 3.9 % over the straight line (its shortcut path 5.7 %): with the weave
    slack above both, the search stops at the plain chain's path, as for any path within ``chain_slack``."""
    from mbpf_uav.planner import pipeline

    monkeypatch.setattr(pipeline, "WEAVE_SLACK", 0.06)
    world, start, goal = family_world("city", 5)
    res = plan(world, start, goal)
    assert res.ok and [k for k, _ in res.chains_tried] == ["plain"]


def test_aside_points_run_beside_the_line_and_only_where_it_meets_ties():
    world, start, goal = _blocks_on_the_line(4)
    line, fld = _straight_chain(world, start, goal)
    run = float(np.linalg.norm(goal - start))
    for side, sign in (("left", 1.0), ("right", -1.0)):
        pts = aside_points(line, fld, 100, side, planar=False)
        assert pts is not None and len(pts) == 100
        np.testing.assert_array_equal(pts[0], start)
        np.testing.assert_array_equal(pts[-1], goal)
        middle = pts[np.abs(pts[:, 0] - (start[0] + goal[0]) / 2) < 5.0]
        np.testing.assert_allclose(middle[:, 1], sign * SIDE_FRACTION * run)  # +y is left of travel along +x
        assert np.all(pts[:, 2] == start[2])  # a horizontal offset: 2-D mode keeps its height
    one = World(obstacles=world.obstacles[:1], bounds=world.bounds, clearance_m=2.0)
    line, fld = _straight_chain(one, start, goal)
    assert aside_points(line, fld, 100, "left", planar=False) is None  # one tie: no weave to break
    up = np.vstack([start, start + [0.0, 0.0, 8.0]])
    assert aside_points(up, fld, 100, "left", planar=False) is None  # no side to start beside


def test_in_a_street_grid_crossed_corner_to_corner_a_chain_beside_the_line_runs_down_one_street():
    """City seed 6: the straight line meets the blocks near their centres, and the chains from it weave from
    street to street (1.065x the reference); a chain started beside the line keeps to one street."""
    world, start, goal = family_world("city", 6)
    without = plan(world, start, goal, PlannerConfig(chains=("exits", "plain", "over")))
    res = plan(world, start, goal)
    assert without.ok and res.ok and res.chain in ("left", "right")
    assert res.final.length_m < 0.96 * without.final.length_m
    assert_exactly_safe(world, res.final.points, start, goal)


@pytest.mark.parametrize("shift,side", [(1.0, "right"), (-1.0, "left")])
def test_the_side_first_built_is_the_one_whose_ways_round_the_lines_ties_are_shorter(shift, side):
    """Four blocks on the line, each moved 1 m to the left (+y) or the right: the line passes nearer their
    right (or left) edges, so going round every one by that side is the shorter."""
    world, start, goal = _blocks_on_the_line(4)
    moved = World(obstacles=[Box(min_m=(b.min_m[0], b.min_m[1] + shift, b.min_m[2]),
                                 max_m=(b.max_m[0], b.max_m[1] + shift, b.max_m[2])) for b in world.obstacles],
                  bounds=world.bounds, clearance_m=2.0)
    line, fld = _straight_chain(moved, start, goal)
    assert len(side_ties(line, fld, planar=False)) == 4  # still ties: either side within the offset
    assert first_side(line, fld, planar=False) == side


def _chains_built(monkeypatch) -> list[str]:
    """The kinds of the MBPF chains the pipeline builds from now on, in order (``_build_chain`` watched)."""
    import mbpf_uav.planner.pipeline as pipeline

    built: list[str] = []
    real = pipeline._build_chain

    def spy(kind, *args, **kwargs):
        built.append(kind)
        return real(kind, *args, **kwargs)

    monkeypatch.setattr(pipeline, "_build_chain", spy)
    return built


def test_the_chain_beside_the_line_predicted_shorter_is_built_first(monkeypatch):
    """City seed 0: the line's ties are shorter to pass on the right. The right chain is built first, kept,
    and does not weave, so the left one is not built at all. Built left first, as before, the left chain
    is built and smoothed for nothing: the same path is kept."""
    import mbpf_uav.planner.pipeline as pipeline

    world, start, goal = family_world("city", 0)
    built = _chains_built(monkeypatch)
    res = plan(world, start, goal)
    assert res.ok and res.chain == "right" and "right" in built and "left" not in built
    assert not weaves(res.final.points, side_ties(*_straight_chain(world, start, goal), planar=False))
    assert_exactly_safe(world, res.final.points, start, goal)
    built.clear()
    monkeypatch.setattr(pipeline, "first_side", lambda *args, **kwargs: "left")
    left_first = plan(world, start, goal)
    assert built.index("left") < built.index("right") and left_first.chain == "right"
    assert left_first.final.length_m == pytest.approx(res.final.length_m)


def test_a_path_beyond_the_slack_that_weaves_sends_the_chains_beside_the_line_next(monkeypatch):
    """City seed 0: the plain chain's path is just over the 5 % slack and weaves from street to street. The
    chains beside the line then go next, before coherent exits (which go round every block on its own, 17 %
    longer there): the right chain ends within the slack without weaving, and exits is never built. Without
    the rule exits is built and smoothed for nothing: the same path is kept."""
    import mbpf_uav.planner.pipeline as pipeline

    monkeypatch.setattr(pipeline, "_waits_for_sides", lambda *args, **kwargs: False)  # plain is smoothed at once
    world, start, goal = family_world("city", 0)
    built = _chains_built(monkeypatch)
    res = plan(world, start, goal)
    assert res.ok and [k for k, _ in res.chains_tried] == ["plain", "right"] and "exits" not in built
    plain_m = res.chains_tried[0][1]
    assert plain_m > 1.05 * float(np.linalg.norm(goal - start))  # beyond chain_slack: every chain may run
    assert_exactly_safe(world, res.final.points, start, goal)
    built.clear()
    monkeypatch.setattr(pipeline, "_sides_next", lambda *args, **kwargs: None)  # the rule off: the order stays
    before = plan(world, start, goal)
    assert [k for k, _ in before.chains_tried] == ["plain", "exits", "right"] and "exits" in built
    assert dict(before.chains_tried)["exits"] > 1.1 * plain_m
    assert before.final.length_m == pytest.approx(res.final.length_m, rel=1e-12)


def test_a_weaving_shortcut_path_beyond_the_slack_is_not_smoothed_when_a_chain_beside_the_line_is_shorter(
        monkeypatch):
    """City seed 0: the plain chain's shortcut path is 9 % over the straight line and weaves from street to
    street. Its snake waits while the chain beside the line is built and shortcut; that shortcut path is
    shorter, so the plain chain is never smoothed, and the same path is kept as when it is smoothed first."""
    import mbpf_uav.planner.pipeline as pipeline

    world, start, goal = family_world("city", 0)
    straight = float(np.linalg.norm(goal - start))
    waited: list[tuple[str, float, bool]] = []
    real = pipeline._waits_for_sides

    def spy(cand, *args, **kwargs):
        out = real(cand, *args, **kwargs)
        waited.append((cand.chain.kind, cand.length_m, out))
        return out

    monkeypatch.setattr(pipeline, "_waits_for_sides", spy)
    built = _chains_built(monkeypatch)
    res = plan(world, start, goal)
    assert res.ok and built == ["plain", "right"] and [k for k, _ in res.chains_tried] == ["right"]
    kind, plain_shortcut_m, waits = waited[0]
    assert kind == "plain" and waits and plain_shortcut_m > 1.05 * straight
    assert res.stage("shortcut").length_m < plain_shortcut_m
    assert_exactly_safe(world, res.final.points, start, goal)
    monkeypatch.setattr(pipeline, "_waits_for_sides", lambda *args, **kwargs: False)  # the rule off
    before = plan(world, start, goal)
    assert [k for k, _ in before.chains_tried] == ["plain", "right"]
    assert before.final.length_m == pytest.approx(res.final.length_m, rel=1e-12)


def test_a_weaving_shortcut_path_is_smoothed_when_the_first_chain_beside_the_line_is_no_shorter(monkeypatch):
    """Forest seed 3: the plain chain's shortcut path is just over the slack and weaves between the trunks, so it
    waits; the left chain's shortcut path is longer, so the plain chain is smoothed then (its path ends within
    the weave slack) and the right chain is never built. The path is the one kept with the rule off."""
    import mbpf_uav.planner.pipeline as pipeline

    world, start, goal = family_world("forest", 3)
    built = _chains_built(monkeypatch)
    res = plan(world, start, goal)
    assert res.ok and res.chain == "plain" and built == ["plain", first_side(*_straight_chain(world, start, goal),
                                                                             planar=False)]
    assert [k for k, _ in res.chains_tried] == ["plain"]
    assert_exactly_safe(world, res.final.points, start, goal)
    monkeypatch.setattr(pipeline, "_waits_for_sides", lambda *args, **kwargs: False)  # the rule off
    built.clear()
    before = plan(world, start, goal)
    assert built == ["plain"] and before.final.length_m == pytest.approx(res.final.length_m, rel=1e-12)


def test_a_weaving_shortcut_path_waiting_for_the_chains_beside_the_line_is_kept_when_time_runs_out(monkeypatch):
    """City seed 0 again, the time limit reached while the right chain is built: the plain chain's shortcut path,
    waiting for its snake, is gated as it is and kept, rather than nothing."""
    import mbpf_uav.planner.pipeline as pipeline
    from mbpf_uav.planner.deadline import TimeLimitReached

    world, start, goal = family_world("city", 0)
    real = pipeline._build_chain

    def out_of_time(kind, *args, **kwargs):
        if kind in ("left", "right"):
            raise TimeLimitReached("the planning time limit was reached")
        return real(kind, *args, **kwargs)

    monkeypatch.setattr(pipeline, "_build_chain", out_of_time)
    res = plan(world, start, goal)
    assert res.ok and res.chain == "plain" and [k for k, _ in res.chains_tried] == ["plain"]
    assert [p.stage for p in res.stages][-2:] == ["mbpf", "shortcut"]  # not smoothed
    assert_exactly_safe(world, res.final.points, start, goal)


def test_the_chains_beside_the_line_move_next_in_their_order():
    order = ["plain", "exits", "over", "left", "right", "flank"]
    _sides_next(order, 0)
    assert order == ["plain", "left", "right", "exits", "over", "flank"]
    order = ["exits", "plain", "left", "right"]
    _sides_next(order, 1)
    assert order == ["exits", "plain", "left", "right"]


def test_chains_beside_the_line_are_read_and_need_a_first_chain():
    assert PlannerConfig(chains=("left",)).chain_kinds == ("plain", "left")
    assert PlannerConfig(chains=("right", "over")).chain_kinds == ("plain", "right", "over")
    assert "left" in PlannerConfig(mode="2d", altitude_m=10.0).chain_kinds  # beside, not above: 2-D mode keeps them
    sc = scenario_from_mapping(box_mission({"chains": ["plain", "left", "right"]}))
    assert sc.planner.chains == ("plain", "left", "right")
    assert_planner_refused({"chains": ["plain", "left"], "exits": False}, "planner.chains")


def test_a_chain_beside_the_line_keeps_the_heights_of_the_line_near_the_floor():
    """A 2-D plan 0.3 m above the floor: the offset moves the chain across only, never up to the bounds' pad."""
    world, start, goal = _blocks_on_the_line(3)
    low = World(obstacles=world.obstacles, bounds=replace(world.bounds, min_m=(0.0, -40.0, 0.0)), clearance_m=0.2)
    start, goal = start.copy(), goal.copy()
    start[2] = goal[2] = 0.3
    line, fld = _straight_chain(low, start, goal)
    pts = aside_points(line, fld, 50, "right", planar=True)
    assert pts is not None and np.all(pts[:, 2] == 0.3)


# --------------------------------------------------------------------------- the chain past one flank of a row


def test_past_one_flank_of_a_staggered_row_the_path_is_shorter_than_over_every_roof():
    """Slalom seed 0: without the flank chain the path flies over all five roofs (1.050x the reference);
    the flank chain passes beside the first and the last box and over the middle ones, climbing and
    descending gradually, all on one side of the line."""
    world, start, goal = family_world("slalom", 0)
    without = plan(world, start, goal, PlannerConfig(chains=tuple(c for c in CHAINS if c != "flank")))
    res = plan(world, start, goal)
    assert without.ok and res.ok and res.chain == "flank"
    assert res.final.length_m < 0.985 * without.final.length_m
    assert_exactly_safe(world, res.final.points, start, goal)
    pts = res.final.points
    first, last = world.obstacles[0], world.obstacles[-1]
    for box in (first, last):  # beside the first and the last box: under their roofs
        across = (pts[:, 0] > box.min_m[0]) & (pts[:, 0] < box.max_m[0])
        assert np.all(pts[across, 2] < box.max_m[2])
    middle = (pts[:, 0] > world.obstacles[1].min_m[0]) & (pts[:, 0] < world.obstacles[3].max_m[0])
    assert np.all(pts[middle, 1] < 0.0)  # one flank (-y) all along the middle of the row


def test_flank_points_keep_one_side_and_go_over_where_it_is_barred():
    world, start, goal = _slalom()  # three boxes, the middle one reaching the -y wall
    pts, fld = _straight_chain(world, start, goal)
    q = flank_points(pts, fld, planar=False)
    assert q is not None and len(q) == len(pts) and np.array_equal(q[0], start) and np.array_equal(q[-1], goal)
    middle = (q[:, 0] > 40.0) & (q[:, 0] < 46.0)
    assert np.all(q[middle, 2] > 20.0)  # over the box that bars the -y side ...
    outer = ((q[:, 0] > 20.0) & (q[:, 0] < 26.0)) | ((q[:, 0] > 60.0) & (q[:, 0] < 66.0))
    assert np.all(q[outer, 1] < -8.0) and np.all(q[outer, 2] == 10.0)  # ... past the others' tips, at the line's height
    assert flank_points(pts, fld, planar=True) is None  # it climbs: not in 2-D mode


def test_no_flank_chain_where_no_side_is_barred_or_nothing_is_passed_beside():
    blocks, start, goal = _blocks_on_the_line(3)  # free on every side: a side for all, over for none
    pts, fld = _straight_chain(blocks, start, goal)
    assert flank_points(pts, fld, planar=False) is None
    assert "flank" not in PlannerConfig(mode="2d", altitude_m=10.0).chain_kinds
    assert "flank" in PlannerConfig().chain_kinds
