"""``mbpf-uav plan``: the --json shape, exit codes 0 / 1 / 2, one-line errors, and --plot."""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav import cli

ROOT = Path(__file__).resolve().parents[1]
CASE1 = ROOT / "missions" / "case1.yaml"
BAD = ROOT / "tests" / "fixtures" / "bad"
STAGE_ORDER = ["densify", "mbpf", "shortcut", "snake", "tighten"]
STAGE_KEYS = {"name", "length_m", "points", "collision_free", "min_clearance_m", "max_turn_deg", "time_s"}

SEALED = """\
name: sealed
home: {lat_deg: -35.363261, lon_deg: 149.165230, alt_amsl_m: 584.0}
start: [0, 0, 20]
goal: [50, 0, 20]
bounds: {min: [-20, -30, 0], max: [80, 30, 40]}
clearance_m: 2.0
obstacles:   # a hollow box off the ground: floor, roof, four walls; 10 m cavity, goal 5 m from every wall
  - {type: box, min: [44, -6, 14], max: [56, 6, 15]}
  - {type: box, min: [44, -6, 25], max: [56, 6, 26]}
  - {type: box, min: [44, -6, 15], max: [45, 6, 25]}
  - {type: box, min: [55, -6, 15], max: [56, 6, 25]}
  - {type: box, min: [45, -6, 15], max: [55, -5, 25]}
  - {type: box, min: [45, 5, 15], max: [55, 6, 25]}
planner: {points: 60%s}
"""


def _run(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "mbpf_uav", *args], cwd=ROOT, capture_output=True,
                          text=True, timeout=120)


def _check_shape(doc: dict) -> None:
    assert set(doc) == {"status", "reason", "margin_m", "mbpf_chain", "stages", "path", "flight", "path_geo",
                        "imports"}
    assert doc["mbpf_chain"] is None or set(doc["mbpf_chain"].split("+")) <= {"exits", "plain", "over"}
    assert len(doc["path_geo"]) == len(doc["path"])  # the same points in latitude/longitude
    assert doc["status"] in ("ok", "no_safe_path")
    assert (doc["reason"] is None) == (doc["status"] == "ok")
    assert doc["reason"] in (None, "no_path", "time_limit", "gate_failed", "flight_unsafe")
    if doc["status"] == "ok":  # the whole flight was proven, and its clearance reported
        assert doc["flight"]["ok"] is True and doc["flight"]["reason"] == ""
        assert doc["flight"]["min_clearance_m"] is None or doc["flight"]["min_clearance_m"] > 0
    names = [s["name"] for s in doc["stages"]]
    assert names, doc
    assert all(n in STAGE_ORDER for n in names), names
    assert names == sorted(names, key=STAGE_ORDER.index) and len(set(names)) == len(names), names
    for s in doc["stages"]:
        assert set(s) == STAGE_KEYS | ({"bridges"} if s["name"] == "shortcut" else set()), s
        assert isinstance(s["points"], int) and s["points"] >= 2
        assert isinstance(s["collision_free"], bool)
        for key in ("length_m", "max_turn_deg", "time_s"):
            assert isinstance(s[key], (int, float)) and s[key] >= 0
        assert s["min_clearance_m"] is None or s["min_clearance_m"] >= 0
    assert isinstance(doc["path"], list)


@pytest.fixture(scope="module")
def case1_json() -> tuple[subprocess.CompletedProcess, dict]:
    proc = _run("plan", str(CASE1), "--json")
    return proc, json.loads(proc.stdout)


def test_json_on_case1_has_the_documented_shape(case1_json) -> None:
    from mbpf_uav.scenario import load_scenario

    proc, doc = case1_json
    assert proc.returncode == 0, proc.stderr
    assert proc.stderr == ""
    assert len(proc.stdout.strip().splitlines()) == 1  # one JSON document, nothing else
    _check_shape(doc)
    assert doc["status"] == "ok"
    sc = load_scenario(CASE1)
    path = np.array(doc["path"])
    assert path.ndim == 2 and path.shape[1] == 3 and len(path) >= 2
    np.testing.assert_allclose(path[0], sc.start_m, atol=1e-4)
    np.testing.assert_allclose(path[-1], sc.goal_m, atol=1e-4)
    final = doc["stages"][-1]
    assert final["collision_free"] is True
    assert final["points"] == len(path)
    assert final["min_clearance_m"] >= sc.world.clearance_m
    # the printed (rounded) path is itself clear of the obstacles, to the rounding
    assert sc.world.path_free(path, sc.world.clearance_m - 1e-3)
    length = float(np.linalg.norm(np.diff(path, axis=0), axis=1).sum())
    assert length == pytest.approx(final["length_m"], abs=1e-2)
    # case1 turns densify off: the stages are exactly mbpf, shortcut, snake, tighten
    assert [s["name"] for s in doc["stages"]] == ["mbpf", "shortcut", "snake", "tighten"]


def test_main_in_process_matches_the_subprocess(case1_json, capsys) -> None:
    _, doc = case1_json
    assert cli.main(["plan", str(CASE1), "--json"]) == 0
    out = capsys.readouterr()
    mine = json.loads(out.out)
    _check_shape(mine)
    assert mine["path"] == doc["path"]  # the planner is deterministic
    assert [{k: v for k, v in s.items() if k != "time_s"} for s in mine["stages"]] == [
        {k: v for k, v in s.items() if k != "time_s"} for s in doc["stages"]]


def test_table_output_on_case1(capsys) -> None:
    assert cli.main(["plan", str(CASE1)]) == 0
    out = capsys.readouterr()
    lines = out.out.splitlines()
    assert lines[0].startswith("case1: ")
    assert lines[1].split()[:2] == ["stage", "length_m"]
    assert [ln.split()[0] for ln in lines[3:7]] == ["mbpf", "shortcut", "snake", "tighten"]
    assert any(ln.startswith("status: ok") for ln in lines)
    assert out.err == ""


BAD_FILES = [
    ("negative_radius.yaml", "obstacles[3].radius_m"),
    ("unknown_key.yaml", "speed_m_s"),
    ("self_intersecting.yaml", "obstacles[0].polygon"),
    ("start_in_obstacle.yaml", "start"),
    ("invalid_syntax.yaml", "line "),
    ("nan_radius.yaml", "obstacles[0].radius_m"),
]


@pytest.mark.parametrize("name,key", BAD_FILES[:3], ids=[b[0] for b in BAD_FILES[:3]])
def test_bad_file_subprocess_exit_1_one_line(name: str, key: str) -> None:
    path = BAD / name
    proc = _run("plan", str(path), "--json")
    assert proc.returncode == 1
    payload = json.loads(proc.stdout)  # --json: one object on stdout, errors included
    assert payload["status"] == "error" and str(path) in payload["error"] and key in payload["error"]
    assert "Traceback" not in proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1, proc.stderr
    assert str(path) in lines[0] and f"{key}" in lines[0]
    assert lines[0].startswith("mbpf-uav: ScenarioError: ")


@pytest.mark.parametrize("name,key", BAD_FILES, ids=[b[0] for b in BAD_FILES])
def test_bad_file_main_returns_1_one_line(name: str, key: str, capsys) -> None:
    path = BAD / name
    assert cli.main(["plan", str(path)]) == 1
    out = capsys.readouterr()
    assert out.out == ""
    lines = out.err.strip().splitlines()
    assert len(lines) == 1 and str(path) in lines[0] and key in lines[0], out.err


def test_missing_file_exit_1(tmp_path: Path) -> None:
    proc = _run("plan", str(tmp_path / "nope.yaml"))
    assert proc.returncode == 1
    assert proc.stderr.strip() == f"mbpf-uav: ScenarioError: {tmp_path / 'nope.yaml'}: no such file"


@pytest.mark.parametrize("name", ["huge_integer.yaml", "unhashable_type.yaml"])
def test_bad_number_or_type_file_without_traceback(name: str) -> None:
    proc = _run("plan", str(BAD / name))
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1


@pytest.mark.parametrize("extra,stages", [
    ("", ["densify", "mbpf"]),  # shortcut finds nothing: it stops there
    # the exact gate refuses the snake's path (tightening leaves a colliding path as it is)
    (", shortcut: false", ["densify", "mbpf", "snake", "tighten"]),
    (", shortcut: false, snake: false, tighten: false, densify: false", ["mbpf"]),  # the gate refuses raw MBPF
], ids=["full", "no_shortcut", "mbpf_only"])
def test_sealed_goal_exit_2_no_safe_path(extra: str, stages: list, tmp_path: Path) -> None:
    path = tmp_path / "sealed.yaml"
    path.write_text(SEALED % extra, encoding="utf-8")
    proc = _run("plan", str(path), "--json")
    assert proc.returncode == 2, proc.stderr
    doc = json.loads(proc.stdout)
    _check_shape(doc)
    assert doc["status"] == "no_safe_path"
    assert doc["path"] == []
    assert [s["name"] for s in doc["stages"]] == stages
    assert "Traceback" not in proc.stderr
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1 and str(path) in err[0] and "no safe path" in err[0]


def test_sealed_goal_table_never_says_ok(tmp_path: Path, capsys) -> None:
    path = tmp_path / "sealed.yaml"
    path.write_text(SEALED % "", encoding="utf-8")
    assert cli.main(["plan", str(path)]) == 2
    out = capsys.readouterr()
    assert "status: ok" not in out.out
    assert "no safe path" in out.err and "Traceback" not in out.err


def test_sealed_goal_is_a_valid_scenario(tmp_path: Path) -> None:
    # the goal really is free of the clearance: the 2 is about the topology, not bad input
    from mbpf_uav.scenario import load_scenario

    path = tmp_path / "sealed.yaml"
    path.write_text(SEALED % "", encoding="utf-8")
    sc = load_scenario(path)
    assert sc.world.points_free(sc.goal_m[None])[0]
    assert sc.world.signed_distance(sc.goal_m[None])[0] == pytest.approx(5.0)


def test_plot_writes_a_png(tmp_path: Path) -> None:
    out = tmp_path / "out.png"
    proc = _run("plan", str(CASE1), "--plot", str(out))
    assert proc.returncode == 0, proc.stderr
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    assert f"picture: {out}" in proc.stdout


def test_plot_of_a_sealed_goal_still_writes_a_png(tmp_path: Path) -> None:
    path = tmp_path / "sealed.yaml"
    path.write_text(SEALED % "", encoding="utf-8")
    out = tmp_path / "sealed.png"
    proc = _run("plan", str(path), "--plot", str(out))
    assert proc.returncode == 2
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("target", ["missing_dir/out.png", "out.txt"], ids=["missing_dir", "bad_suffix"])
def test_bad_plot_path_is_one_line_exit_1(target: str, tmp_path: Path) -> None:
    proc = _run("plan", str(CASE1), "--plot", str(tmp_path / target))
    assert proc.returncode == 1
    assert "Traceback" not in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1 and str(tmp_path / target) in proc.stderr
