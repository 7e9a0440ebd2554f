"""``mbpf-uav export``: plans and writes; nothing written on failure; --force; and plot_plan."""

from __future__ import annotations

import os
import subprocess
import sys
from dataclasses import dataclass
from enum import Enum
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav import cli
from mbpf_uav.commands import export
from mbpf_uav.formats import read_plan, read_waypoints
from mbpf_uav.geo import geodetic_to_enu
from mbpf_uav.items import Cmd
from mbpf_uav.path import make_path
from mbpf_uav.scenario import load_scenario

FIXTURES = Path(__file__).parent / "fixtures"
MISSION = FIXTURES / "straight.yaml"
ROOT = Path(__file__).resolve().parent.parent


class _Status(Enum):
    OK = "ok"
    NO_SAFE_PATH = "no_safe_path"


@dataclass
class FakeResult:
    """What export needs of a PlanResult, so these tests do not depend on the planner's progress."""

    status: _Status
    stages: tuple
    message: str = ""

    @property
    def ok(self) -> bool:
        return self.status is _Status.OK

    @property
    def final(self):
        return self.stages[-1]


def straight_result(scenario) -> FakeResult:
    pts = np.linspace(scenario.start_m, scenario.goal_m, 41)
    return FakeResult(_Status.OK, (make_path("straight", pts, scenario.world, 0.0),))


@pytest.fixture
def fake_planner(monkeypatch):
    monkeypatch.setattr(export, "_plan", straight_result)


def test_export_all_writes_four_files_that_read_back(tmp_path, fake_planner, capsys):
    assert cli.main(["export", str(MISSION), "--format", "all", "-o", str(tmp_path)]) == 0
    names = sorted(os.listdir(tmp_path))
    assert names == ["straight.csv", "straight.geojson", "straight.plan", "straight.waypoints"]
    plan = read_plan(tmp_path / "straight.plan")
    assert plan.autopilot == "px4" and len(plan.fence) == 4 + 4 + 1 and len(plan.rally) == 2
    wpl = read_waypoints(tmp_path / "straight.waypoints")
    assert wpl.home == plan.home and wpl.mission[0].command == Cmd.NAV_WAYPOINT  # the home line, PX4 too
    assert wpl.mission_for("px4") == plan.mission  # the same records in both files
    cmds = [it.command for it in plan.mission]
    assert cmds[0] == Cmd.NAV_TAKEOFF and cmds[1] == Cmd.DO_CHANGE_SPEED and cmds[-1] == Cmd.NAV_LAND
    assert cmds.count(Cmd.NAV_WAYPOINT) == 1  # the 41 collinear points decimate to start + goal
    goal = [it for it in plan.mission if it.command == Cmd.NAV_WAYPOINT][-1]
    sc = load_scenario(MISSION)
    assert np.allclose(geodetic_to_enu(sc.origin, [goal.lat_deg], [goal.lon_deg], [goal.z])[0], sc.goal_m, atol=0.01)
    out = capsys.readouterr().out
    assert "41 path points -> 2 waypoints" in out and "wrote" in out


def test_single_format_and_name(tmp_path, fake_planner):
    assert cli.main(["export", str(MISSION), "--format", "waypoints", "--format", "csv", "-o", str(tmp_path / "new"),
                     "--name", "m1", "-q"]) == 0
    assert sorted(os.listdir(tmp_path / "new")) == ["m1.csv", "m1.waypoints"]


def test_existing_files_are_replaced_only_with_force(tmp_path, fake_planner, capsys):
    (tmp_path / "straight.plan").write_text("keep me")
    assert cli.main(["export", str(MISSION), "-o", str(tmp_path)]) == 1
    err = capsys.readouterr().err
    assert "FormatError" in err and "straight.plan: already exists (use --force" in err
    assert sorted(os.listdir(tmp_path)) == ["straight.plan"]  # nothing else written either
    assert (tmp_path / "straight.plan").read_text() == "keep me"
    assert cli.main(["export", str(MISSION), "-o", str(tmp_path), "--force", "-q"]) == 0
    assert read_plan(tmp_path / "straight.plan").autopilot == "px4"


def test_nothing_is_written_when_planning_fails(tmp_path, monkeypatch, capsys):
    def no_path(scenario):
        return FakeResult(_Status.NO_SAFE_PATH, (), "the goal is sealed off")

    monkeypatch.setattr(export, "_plan", no_path)
    out = tmp_path / "out"
    assert cli.main(["export", str(MISSION), "-o", str(out)]) == 2
    assert not out.exists()
    assert "no safe path" in capsys.readouterr().err


def test_a_mission_that_cannot_be_built_writes_nothing(tmp_path, monkeypatch, capsys):
    def over_no_fly(scenario):  # a free path that flies over the no-fly box: the 2D fence forbids it
        pts = np.array([scenario.start_m, [45.0, 25.0, 30.0], scenario.goal_m])
        return FakeResult(_Status.OK, (make_path("x", pts, scenario.world, 0.0),))

    monkeypatch.setattr(export, "_plan", over_no_fly)
    assert cli.main(["export", str(MISSION), "-o", str(tmp_path / "o")]) == 1
    assert "MissionBuildError" in capsys.readouterr().err
    assert not (tmp_path / "o").exists()


def test_bad_mission_file_exits_1(tmp_path, capsys):
    bad = tmp_path / "bad.yaml"
    bad.write_text(MISSION.read_text().replace("end: land", "end: hover"))
    assert cli.main(["export", str(bad), "-o", str(tmp_path)]) == 1
    assert "vehicle.end" in capsys.readouterr().err


def test_subprocess_with_the_real_planner(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "mbpf_uav", "export", str(MISSION), "--format", "plan", "-o",
                           str(tmp_path)], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    loaded = read_plan(tmp_path / "straight.plan")
    assert [it.seq for it in loaded.mission] == list(range(len(loaded.mission)))
    assert sum(it.current for it in loaded.mission) == 1


def test_plot_plan_draws_a_png_without_pyplot(tmp_path):
    code = (
        "import sys, numpy as np\n"
        "from mbpf_uav.scenario import load_scenario\n"
        "from mbpf_uav.mission import mission_for_scenario\n"
        "from mbpf_uav.path import make_path\n"
        "from mbpf_uav import plot\n"
        "assert 'matplotlib' not in sys.modules\n"
        f"sc = load_scenario({str(MISSION)!r})\n"
        "pts = np.linspace(sc.start_m, sc.goal_m, 11)\n"
        "class R:\n"
        "    ok = True\n"
        "    stages = (make_path('mbpf', pts + [0, 3, 0], sc.world, 0.0), make_path('snake', pts, sc.world, 0.0))\n"
        "mp = mission_for_scenario(sc, pts)\n"
        f"plot.plot_plan(sc, R, mp, {str(tmp_path / 'p.png')!r})\n"
        "assert 'matplotlib.pyplot' not in sys.modules\n"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, cwd=ROOT, timeout=60)
    assert proc.returncode == 0, proc.stderr
    data = (tmp_path / "p.png").read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n" and len(data) > 20_000
