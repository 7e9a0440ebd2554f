"""``mbpf-uav demo --vehicle sitl`` / ``--vehicle px4-sitl`` end to end on the real autopilots.

Each test runs the CLI as a user would, on instance 7 (not the session
fixtures' 0 nor the offboard tests' 3), with a short mission and PX4 at speed-up 3
so each stays within about a minute, and checks what the demo reports against
the world: both flights reach the goal keeping half the clearance, the upload
verified every item, and the SITL it started is gone afterwards. Skipped with a
reason without ``MBPF_SITL_TOOLS``. The refusals without the SITL run always.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest
import real_sitl

from mbpf_uav import cli
from mbpf_uav import demo as D

INSTANCE = 7
SHORT = """\
name: short
description: one block between start and goal; short enough for the real PX4 in real time
home: {lat_deg: -35.363261, lon_deg: 149.165230, alt_amsl_m: 584.0}
start: [0, 0, 8]
goal: [40, 0, 8]
bounds: {min: [-10, -20, 0], max: [55, 20, 25]}
clearance_m: 2.0
obstacles:
  - {type: box, min: [16, -4, 0], max: [22, 4, 20], name: block}
vehicle: {autopilot: ardupilot, cruise_speed_m_s: 5.0, takeoff_alt_m: 8, end: land}
"""


def _run(tmp_path: Path, monkeypatch, vehicle: str, *extra: str):
    reports, handles = [], []
    real_run, real_start = D.run_demo, D._start_real

    def keep(options, say):
        reports.append(real_run(options, say))
        return reports[-1]

    def started(*a, **kw):
        handles.append(real_start(*a, **kw))
        return handles[-1]

    monkeypatch.setattr(D, "run_demo", keep)
    monkeypatch.setattr(D, "_start_real", started)
    mission = tmp_path / "short.yaml"
    mission.write_text(SHORT)
    rc = cli.main(["demo", "--vehicle", vehicle, "--mission", str(mission), "--out", str(tmp_path / "out"),
                   "--sitl-instance", str(INSTANCE), *extra])
    return rc, reports, handles, mission


def _check(rc, reports, handles, mission, capsys, autopilot: str) -> None:
    from mbpf_uav.scenario import load_scenario

    printed = capsys.readouterr()
    assert rc == 0, printed.err + printed.out[-3000:]
    (report,) = reports
    assert report.autopilot == autopilot and report.vehicle.startswith("real ")
    assert report.items_uploaded == report.items_verified == report.mission_items > 0
    scenario = load_scenario(mission)
    world = scenario.world
    for f in (report.auto, report.offboard):
        assert f.free, f
        assert f.min_clearance_m >= world.clearance_m / 2
        assert f.min_clearance_m == pytest.approx(world.path_min_clearance(f.track_enu_m))
        assert np.linalg.norm(f.track_enu_m[-1] - scenario.goal_m) < 2.0  # the judged track ends at the goal
        assert f.track_enu_m[:, 2].max() > scenario.start_m[2] - 1.0  # it flew, at the planned height
    assert "landed and disarmed" in report.auto.end
    assert len(handles) == 2 and not any(h.sitl.alive() for h in handles)  # both SITLs stopped
    assert not any(h.sitl.run_dir.exists() for h in handles)  # and their run directories removed
    assert real_sitl.busy_port(handles[0].sitl.kind, INSTANCE) is None


@pytest.mark.ardupilot_sitl
def test_demo_on_the_real_arducopter(tmp_path: Path, monkeypatch, capsys) -> None:
    why = real_sitl.missing_reason("arducopter")
    if why:
        pytest.skip(why)
    rc, reports, handles, mission = _run(tmp_path, monkeypatch, "sitl", "--speedup", "5")
    _check(rc, reports, handles, mission, capsys, "ardupilot")


def _sih_sensors_lost(err: str) -> bool:
    """Whether the PX4 SITL the demo kept (its log named in ``err``) lost its simulated sensors."""
    import re

    kept = re.search(r"kept in (\S+)", err)
    log = Path(kept.group(1)) / "px4.log" if kept else None
    return log is not None and log.exists() and "No valid data from Baro" in log.read_text(errors="replace")


@pytest.mark.px4_sitl
def test_demo_on_the_real_px4(tmp_path: Path, monkeypatch, capsys) -> None:
    why = real_sitl.missing_reason("px4")
    if why:
        pytest.skip(why)
    work = tmp_path
    rc, reports, handles, mission = _run(work, monkeypatch, "px4-sitl", "--speedup", "3")
    if rc != 0 and _sih_sensors_lost(said := capsys.readouterr().err):
        # PX4's own simulation stopped its barometer, compass and GPS (seen once in a loaded clean
        # run, right at arming): PX4 lost its position and failed safe, and the demo reported just
        # that. No flight can be judged on it: one fresh SITL, said in the output, then no excuse.
        print(f"the real PX4's simulated sensors stopped; demo run again. It said: {said.strip()[-400:]}")
        work = tmp_path / "again"
        work.mkdir()
        rc, reports, handles, mission = _run(work, monkeypatch, "px4-sitl", "--speedup", "3")
    _check(rc, reports, handles, mission, capsys, "px4")
    from mbpf_uav.formats import read_mission_file

    # the file says ardupilot; the demo planned, exported and flew a PX4 mission (no home item)
    exported = read_mission_file(work / "out" / "short.plan")
    assert exported.autopilot == "px4" and len(exported.mission) == reports[0].mission_items


@pytest.mark.parametrize("vehicle", ["sitl", "px4-sitl"])
def test_without_the_sitl_one_line_and_exit_1(vehicle: str, tmp_path: Path, monkeypatch, capsys) -> None:
    for env in ({}, {"MBPF_SITL_TOOLS": str(tmp_path / "nothing-here")}):
        monkeypatch.delenv("MBPF_SITL_TOOLS", raising=False)
        for k, v in env.items():
            monkeypatch.setenv(k, v)
        out = tmp_path / "out"
        rc = cli.main(["demo", "--vehicle", vehicle, "--out", str(out)])
        err = capsys.readouterr().err
        assert rc == 1
        assert len(err.strip().splitlines()) == 1, err
        assert "step 'sitl' failed" in err and "MBPF_SITL_TOOLS" in err
        assert not out.exists()  # refused before anything was written


def test_bad_combinations_are_refused(tmp_path: Path, capsys) -> None:
    out = str(tmp_path / "out")
    assert cli.main(["demo", "--vehicle", "px4-sitl", "--autopilot", "ardupilot", "--out", out]) == 1
    assert "--autopilot ardupilot" in capsys.readouterr().err
    assert cli.main(["demo", "--vehicle", "gazebo", "--out", out]) == 1
    assert not Path(out).exists()


def test_vehicle_names_agree() -> None:
    from mbpf_uav.commands import demo as command

    assert command.VEHICLES == D.VEHICLES


def test_a_busy_instance_is_refused_not_joined(tmp_path: Path, monkeypatch, capsys) -> None:
    """A SITL already on the instance's port would answer in the new one's place: refuse instead."""
    import socket

    fake = tmp_path / "tools"
    (fake / "arducopter-sitl").mkdir(parents=True)
    for name in ("arducopter", "copter.parm"):
        (fake / "arducopter-sitl" / name).write_text("exit 1\n")  # never run: the port check comes first
    monkeypatch.setenv("MBPF_SITL_TOOLS", str(fake))
    with socket.socket() as taken:
        taken.bind(("127.0.0.1", 5760 + 10 * 9))
        taken.listen()
        rc = cli.main(["demo", "--vehicle", "sitl", "--sitl-instance", "9", "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 3 and "step 'sitl' failed" in err and "127.0.0.1:5850" in err and "in use" in err
    assert os.listdir(tmp_path / "out")  # plan and export ran; nothing flew
