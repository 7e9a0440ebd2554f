"""Smoke test of the planner benchmark: the reference is valid and strong, the table code runs."""

from __future__ import annotations

import numpy as np
import pytest

from benchmarks.reference import reference_length
from benchmarks.worlds import random_world
from mbpf_uav.planner import plan


def test_reference_is_free_and_not_longer_than_the_planner():
    world, start, goal = random_world(10, 2)  # seed 2: the straight line is blocked
    assert not world.path_free(np.vstack([start, goal]))
    length, path = reference_length(world, start, goal)
    assert world.path_free(path)
    assert np.allclose(path[0], start) and np.allclose(path[-1], goal)
    assert length == pytest.approx(float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum()))
    ours = plan(world, start, goal)
    assert ours.ok
    assert length <= 1.03 * ours.final.length_m


def test_bench_planner_table_runs_on_one_tiny_world():
    try:
        import ompl.base  # noqa: F401
    except ImportError as exc:
        pytest.skip(f"the ompl Python package cannot be imported: {exc}")
    from benchmarks import bench_planner

    row = bench_planner.run_world(10, 2, budgets=(0.05,))
    assert [x["method"] for x in row["runs"]] == ["ours", "RRTConnect@0.05s", "RRTstar@0.05s"]
    for x in row["runs"]:
        if x["ok"]:
            assert x["length_m"] >= row["ref_m"] * 0.97
    text = bench_planner.table([row])
    assert "| 10 | ours |" in text and "RRTstar@0.05s" in text


def test_family_targets_say_met_and_missed_against_the_issue_targets():
    from benchmarks import bench_planner

    def row(family, seed, length, bridges, ours_s, peer_s):
        ours = {"ok": True, "answered": True, "length_m": length, "time_s": ours_s, "bridges": bridges}
        peer = {"ok": True, "answered": True, "length_m": 150.0, "time_s": peer_s}
        return {"family": family, "seed": seed, "ref_m": 100.0, "runs": {"ours": ours, "RRTConnect@0.5s": peer}}

    rows = [row("a", 0, 101.0, 0, 0.1, 0.2), row("a", 1, 101.5, 0, 0.1, 0.2),
            row("b", 0, 103.0, 1, 0.3, 0.1), row("b", 1, 109.0, 0, 0.3, 0.1)]
    text = bench_planner.family_targets(rows).splitlines()
    assert text[0] == ("- a: median 1.012 (<= 1.02: met), worst 1.015 (<= 1.08: met), "
                       "time 0.50x RRTConnect@0.5s's (<= 1: met)")
    assert text[1].startswith("- b: median 1.060 (<= 1.02: **missed**), worst 1.090 (<= 1.08: **missed**)")
    assert text[1].endswith("time 3.00x RRTConnect@0.5s's (<= 1: **missed**)")
    assert text[2] == ("- all 4 worlds: exactly safe 4/4, success where the reference found a path 4/4, "
                       "detour search needed in 1 (25.0%; <= 20%: **missed**)")
