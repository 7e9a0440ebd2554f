"""Moving obstacles through the CLI: plan --json's trajectory, offboard --dry-run, upload's refusal."""

from __future__ import annotations

import copy
import csv
import json

import numpy as np
import pytest
import yaml

from mbpf_uav.cli import main

sitl = pytest.importorskip("sitl_fixtures")

MISSION = {
    "name": "crossing",
    "home": {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0},
    "start": [0, 0, 10],
    "goal": [100, 0, 10],
    "bounds": {"min": [-20, -60, 0], "max": [120, 60, 40]},
    "clearance_m": 2.0,
    "obstacles": [{"type": "box", "min": [20, 15, 0], "max": [30, 25, 30]},
                  {"type": "sphere", "center": [50, -42, 10], "radius_m": 3, "velocity_m_s": [0, 4, 0]}],
    "vehicle": {"cruise_speed_m_s": 5.0, "max_accel_m_s2": 2.0},
}


@pytest.fixture
def mission(tmp_path):
    p = tmp_path / "crossing.yaml"
    p.write_text(yaml.safe_dump(MISSION, sort_keys=False), encoding="utf-8")
    return p


def _sphere_gap(points_enu: np.ndarray, t: np.ndarray) -> np.ndarray:
    c = np.array([50.0, -42.0, 10.0]) + t[:, None] * np.array([0.0, 4.0, 0.0])
    return np.linalg.norm(points_enu - c, axis=1) - 3.0


def test_plan_json_has_the_trajectory_at_10_hz_and_the_table_the_space_time_clearance(mission, capsys):
    assert main(["plan", str(mission), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    traj = np.array(out["trajectory"])
    assert traj.shape[1] == 4 and np.all(np.diff(traj[:, 0]) <= 0.1 + 1e-9) and traj[0, 0] == 0.0
    assert np.allclose(traj[0, 1:], MISSION["start"]) and np.allclose(traj[-1, 1:], MISSION["goal"], atol=1e-4)
    assert _sphere_gap(traj[:, 1:], traj[:, 0]).min() > 2.0
    st = out["spacetime"]
    assert st["min_clearance_m"] > 2.0 and st["flight_time_s"] == pytest.approx(traj[-1, 0], abs=1e-3)
    assert out["stages"][-1]["name"] == "spacetime"
    assert out["stages"][-1]["min_clearance_m"] == pytest.approx(min(st["min_clearance_m"], 10.0), abs=2e-3)
    assert main(["plan", str(mission)]) == 0
    text = capsys.readouterr().out
    assert "spacetime" in text.splitlines()[4] or any(line.startswith("spacetime") for line in text.splitlines())
    assert "space-time: 1 moving obstacle(s) kept clear by at least" in text


def test_static_plan_json_has_no_trajectory(tmp_path, capsys):
    d = copy.deepcopy(MISSION)
    d["obstacles"] = d["obstacles"][:1]
    p = tmp_path / "static.yaml"
    p.write_text(yaml.safe_dump(d), encoding="utf-8")
    assert main(["plan", str(p), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert "trajectory" not in out and "spacetime" not in out


def test_offboard_dry_run_writes_the_space_time_trajectory(mission, tmp_path, capsys):
    csv_path = tmp_path / "sp.csv"
    assert main(["offboard", str(mission), "--dry-run", str(csv_path), "--rate", "20"]) == 0
    assert "moving obstacle(s) kept clear" in capsys.readouterr().out
    rows = list(csv.DictReader(csv_path.read_text().splitlines()))
    t = np.array([float(r["t_s"]) for r in rows])
    enu = np.array([[float(r["east_m"]), float(r["north_m"]), -float(r["down_m"])] for r in rows])
    assert np.all(np.diff(t) <= 0.05 + 1e-9)
    assert _sphere_gap(enu, t).min() > 2.0  # the static path flown at once would not be
    assert main(["plan", str(mission), "--json"]) == 0
    planned = np.array(json.loads(capsys.readouterr().out)["trajectory"])
    assert t[-1] == pytest.approx(planned[-1, 0], abs=1e-3)


def test_offboard_speed_replans_in_time(mission, tmp_path, capsys):
    csv_path = tmp_path / "slow.csv"
    assert main(["offboard", str(mission), "--dry-run", str(csv_path), "--speed", "3"]) == 0
    rows = list(csv.DictReader(csv_path.read_text().splitlines()))
    t = np.array([float(r["t_s"]) for r in rows])
    enu = np.array([[float(r["east_m"]), float(r["north_m"]), -float(r["down_m"])] for r in rows])
    v = np.array([[float(r["vn_m_s"]), float(r["ve_m_s"]), float(r["vd_m_s"])] for r in rows])
    assert np.linalg.norm(v, axis=1).max() <= 3.0 + 1e-6
    assert _sphere_gap(enu, t).min() > 2.0


def test_upload_refuses_moving_obstacles_unless_ignored(mission, capsys):
    with sitl.SimVehicle(autopilot="ardupilot", port=0) as sim:
        before = sim.stored_items(mission_type=0)
        code = main(["upload", str(mission), "--connect", f"udpout:127.0.0.1:{sim.port}", "--quiet"])
        err = capsys.readouterr().err
        assert code == 1
        assert "obstacles[1] moves" in err and "--ignore-moving" in err and "nothing was sent" in err
        assert len(err.strip().splitlines()) == 1
        assert sim.stored_items(mission_type=0) == before
        code = main(["upload", str(mission), "--connect", f"udpout:127.0.0.1:{sim.port}", "--quiet",
                     "--ignore-moving"])
        assert code == 0, capsys.readouterr().err
        assert len(sim.stored_items(mission_type=0)) > len(before)


# A static obstacle before the moving one and one after it: the static world numbers the last one 1,
# the file 2. Its sphere sits under the start, so the climb to the start passes through it.
NUMBERED = dict(MISSION, obstacles=[
    {"type": "box", "min": [20, 15, 0], "max": [30, 25, 30]},
    {"type": "sphere", "center": [50, -42, 10], "radius_m": 3, "velocity_m_s": [0, 4, 0]},
    {"type": "sphere", "center": [0, 0, 4], "radius_m": 2.5},
])


@pytest.fixture
def numbered(tmp_path):
    p = tmp_path / "numbered.yaml"
    p.write_text(yaml.safe_dump(NUMBERED, sort_keys=False), encoding="utf-8")
    return p


def test_upload_ignore_moving_names_the_files_obstacle(numbered, capsys):
    with sitl.SimVehicle(autopilot="ardupilot", port=0) as sim:
        before = sim.stored_items(mission_type=0)
        code = main(["upload", str(numbered), "--connect", f"udpout:127.0.0.1:{sim.port}", "--quiet",
                     "--ignore-moving"])
        err = capsys.readouterr().err
        assert code == 2, err
        assert "obstacles[2]" in err and "obstacles[1]" not in err, err
        assert sim.stored_items(mission_type=0) == before


def test_export_refuses_moving_obstacles_unless_ignored(mission, numbered, tmp_path, capsys):
    out = tmp_path / "out"
    code = main(["export", str(mission), "-o", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 1
    assert "obstacles[1] moves" in err and "--ignore-moving" in err and "nothing written" in err
    assert len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())
    assert main(["export", str(mission), "-o", str(out), "--quiet", "--ignore-moving"]) == 0
    plan = json.loads((out / "crossing.plan").read_text())
    assert len(plan["mission"]["items"]) >= 2
    # the static plan's messages name the file's obstacles
    assert main(["export", str(numbered), "-o", str(tmp_path / "out2"), "--quiet", "--ignore-moving"]) == 2
    err = capsys.readouterr().err
    assert "obstacles[2]" in err and "obstacles[1]" not in err, err
