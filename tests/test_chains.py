"""``planner.chains``: both MBPF chains (coherent exits, the paper's plain chain) are post-processed and
the shorter final path that passes the exact gate is kept; each result is checked exactly."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav.errors import ScenarioError
from mbpf_uav.planner import PlannerConfig, gate, plan
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.world import Bounds, Box, World

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from benchmarks.worlds import random_world  # noqa: E402

HOME = {"lat_deg": -35.363261, "lon_deg": 149.165230, "alt_amsl_m": 584.0}


def _exactly_safe(world: World, pts: np.ndarray, start, goal) -> None:
    assert gate(world, pts, np.asarray(start, float), np.asarray(goal, float)) is None
    assert world.path_free(pts)
    assert world.path_min_clearance(pts) > world.clearance_m


def _slalom() -> tuple[World, np.ndarray, np.ndarray]:
    """Three staggered boxes, each reaching one wall: the plain chain weaves, coherent exits climb the row."""
    world = World(obstacles=[Box(min_m=(20, -8, 0), max_m=(26, 40, 20)), Box(min_m=(40, -40, 0), max_m=(46, 8, 20)),
                             Box(min_m=(60, -8, 0), max_m=(66, 40, 20))],
                  bounds=Bounds(min_m=(0, -40, 0), max_m=(86, 40, 40)), clearance_m=2.0)
    return world, np.array([5.0, 0.0, 10.0]), np.array([81.0, 0.0, 10.0])


def _each_and_both(world, start, goal, cfg: PlannerConfig = PlannerConfig()):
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
    _exactly_safe(world, both.final.points, start, goal)
    np.testing.assert_allclose(both.final.points, one[winner].final.points)  # the winner's own final path
    assert both.stage("mbpf").length_m == pytest.approx(one[winner].stage("mbpf").length_m)
    assert dict(both.chains_tried) == pytest.approx({k: one[k].final.length_m for k in one})


def test_a_chain_as_short_as_the_straight_line_stops_the_search():
    world = World(obstacles=[Box(min_m=(20, 20, 0), max_m=(25, 25, 10))],
                  bounds=Bounds(min_m=(0, -10, 0), max_m=(40, 30, 30)), clearance_m=2.0)
    start, goal = np.array([2.0, 0.0, 10.0]), np.array([38.0, 0.0, 10.0])
    res = plan(world, start, goal)
    assert res.ok and res.chain == "exits"
    assert [k for k, _ in res.chains_tried] == ["exits"]  # the plain chain was not post-processed
    assert res.final.length_m == pytest.approx(np.linalg.norm(goal - start))
    _exactly_safe(world, res.final.points, start, goal)


def test_exits_false_is_the_plain_chain_alone():
    world, start, goal = _slalom()
    res = plan(world, start, goal, PlannerConfig(exits=False))
    assert res.ok and res.chain == "plain" and [k for k, _ in res.chains_tried] == ["plain"]


def test_a_chain_that_fails_the_gate_loses_to_one_that_passes():
    """With no post-processing the plain chain cuts the block (the gate refuses it); the exits chain wins."""
    world = World(obstacles=[Box(min_m=(20, -8, 0), max_m=(30, 8, 30))],
                  bounds=Bounds(min_m=(-10, -30, 0), max_m=(70, 30, 40)), clearance_m=2.0)
    start, goal = np.array([0.0, 0.0, 10.0]), np.array([60.0, 0.0, 10.0])
    alone = plan(world, start, goal, PlannerConfig(post=(), densify=None, chains=("plain",)))
    assert not alone.ok and alone.reason == "gate_failed"
    res = plan(world, start, goal, PlannerConfig(post=(), densify=None))
    assert res.ok and res.chain == "exits"
    assert dict(res.chains_tried)["plain"] is None
    _exactly_safe(world, res.final.points, start, goal)


def _mission(planner: dict) -> dict:
    return {
        "name": "m", "home": dict(HOME), "start": [0, 0, 10], "goal": [60, 0, 10],
        "bounds": {"min": [-10, -30, 0], "max": [70, 30, 40]}, "clearance_m": 2.0,
        "obstacles": [{"type": "box", "min": [20, -8, 0], "max": [30, 8, 30]}],
        "planner": planner,
    }


@pytest.mark.parametrize("chains", [["exits"], ["plain"], ["plain", "exits"]])
def test_chains_key_is_read(chains):
    sc = scenario_from_mapping(_mission({"chains": chains}))
    assert sc.planner.chains == tuple(chains)


@pytest.mark.parametrize("planner,key", [
    ({"chains": []}, "planner.chains"),
    ({"chains": "plain"}, "planner.chains"),
    ({"chains": ["plain", "plain"]}, "planner.chains"),
    ({"chains": ["paper"]}, "planner.chains[0]"),
    ({"chains": ["exits", 3]}, "planner.chains[1]"),
    ({"chains": ["exits"], "exits": False}, "planner.chains"),
], ids=lambda v: str(v))
def test_bad_chains_are_one_line_naming_the_key(planner, key):
    with pytest.raises(ScenarioError) as exc:
        scenario_from_mapping(_mission(planner), source="m.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"m.yaml: {key}:"), msg
    assert "\n" not in msg


def test_plan_json_and_text_name_the_chain_kept(tmp_path):
    path = tmp_path / "m.json"
    path.write_text(json.dumps(_mission({})), encoding="utf-8")
    env = {**os.environ, "PYTHONPATH": str(ROOT)}
    proc = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(path), "--json"], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads(proc.stdout)
    assert doc["mbpf_chain"] in ("exits", "plain")
    text = subprocess.run([sys.executable, "-m", "mbpf_uav", "plan", str(path)], cwd=ROOT, env=env,
                          capture_output=True, text=True, timeout=120)
    assert text.returncode == 0, text.stderr
    line = next(x for x in text.stdout.splitlines() if x.startswith("mbpf chain:"))
    assert line.startswith(f"mbpf chain: {doc['mbpf_chain']} kept")
