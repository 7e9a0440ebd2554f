"""``mbpf-uav demo`` end to end on the built-in simulator, plus its failure paths and geometry helpers."""

from __future__ import annotations

import json
import time
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav import cli
from mbpf_uav import demo as D

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "missions" / ("case2.yaml" if (ROOT / "missions" / "case2.yaml").exists() else "example.yaml")

SEALED = """\
name: sealed
home: {lat_deg: -35.363261, lon_deg: 149.165230, alt_amsl_m: 584.0}
start: [0, 0, 10]
goal: [50, 0, 10]
bounds: {min: [-20, -30, 0], max: [80, 30, 40]}
clearance_m: 2.0
obstacles:   # four walls and a roof around the goal: no way in
  - {type: box, min: [43, -7, 0], max: [45, 7, 20]}
  - {type: box, min: [55, -7, 0], max: [57, 7, 20]}
  - {type: box, min: [43, -7, 0], max: [57, -5, 20]}
  - {type: box, min: [43, 5, 0], max: [57, 7, 20]}
  - {type: box, min: [43, -7, 18], max: [57, 7, 20]}
"""


@pytest.mark.slow
@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_demo_end_to_end(flavour: str, tmp_path: Path, monkeypatch, capsys) -> None:
    from mbpf_uav.formats import read_mission_file
    from mbpf_uav.formats.csv import read_csv
    from mbpf_uav.scenario import load_scenario

    reports = []
    real = D.run_demo

    def keep(options, say):
        reports.append(real(options, say))
        return reports[-1]

    monkeypatch.setattr(D, "run_demo", keep)
    out = tmp_path / "out"
    t0 = time.monotonic()
    rc = cli.main(["demo", "--mission", str(MISSION), "--out", str(out), "--autopilot", flavour])
    wall = time.monotonic() - t0
    printed = capsys.readouterr()
    assert rc == 0, printed.err
    (report,) = reports
    for step in ("plan", "export", "sim", "upload", "auto", "offboard", "check"):
        assert any(line.split("]", 1)[-1].split()[:1] == [step] for line in printed.out.splitlines()), step
    assert "demo passed" in printed.out and "PASS" in printed.out and "FAIL" not in printed.out

    # files exist and parse
    stem = report.scenario
    for suffix in ("plan", "waypoints", "geojson", "csv", "png"):
        assert (out / f"{stem}.{suffix}").stat().st_size > 0
    loaded = [read_mission_file(out / f"{stem}.{s}") for s in ("plan", "waypoints")]
    assert all(len(m.mission_for(flavour)) == report.mission_items for m in loaded)  # .waypoints: + home line
    geo = json.loads((out / f"{stem}.geojson").read_text())
    assert geo["type"] == "FeatureCollection" and geo["features"]
    assert len(read_csv(out / f"{stem}.csv")) >= report.mission_items - 1
    assert (out / f"{stem}.png").read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"

    # the report is consistent
    world = load_scenario(MISSION).world
    assert report.autopilot == flavour
    assert report.items_uploaded == report.items_verified == report.mission_items > 0
    assert report.path_length_m > 0 and report.upload_s > 0
    for f in (report.auto, report.offboard):
        assert f.free
        assert f.min_clearance_m >= world.clearance_m / 2
        assert f.min_clearance_m == pytest.approx(world.path_min_clearance(f.track_enu_m))
        assert f.flight_time_s > 0 and f.wall_s > 0
        assert 0 <= f.max_tracking_error_m < world.clearance_m
        # the judged track ends at the goal
        assert np.linalg.norm(f.track_enu_m[-1] - load_scenario(MISSION).goal_m) < 2.0
    assert report.total_s <= wall
    # the end action's own return flight is measured (and warned about), not judged
    assert report.auto.end_min_clearance_m is not None
    if report.auto.end_min_clearance_m <= world.clearance_m / 2:
        assert "WARNING" in printed.out

    # a second run into the same directory replaces the demo's own files (no --force needed)
    files = D.export_files(*_planned(MISSION, flavour), out)
    assert read_mission_file(files["plan"]).mission == loaded[0].mission
    # but not a file changed since (the user's now): that needs --force
    from mbpf_uav.errors import FormatError

    (out / f"{stem}.plan").write_text("mine")
    with pytest.raises(FormatError, match="already exists"):
        D.export_files(*_planned(MISSION, flavour), out)
    assert (out / f"{stem}.plan").read_text() == "mine"
    files = D.export_files(*_planned(MISSION, flavour), out, force=True)
    assert read_mission_file(files["plan"]).mission == loaded[0].mission


def _planned(mission: Path, flavour: str):
    from dataclasses import replace

    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario

    s = load_scenario(mission)
    s = replace(s, vehicle=replace(s.vehicle, autopilot=flavour))
    r = plan_scenario(s)
    return s, r, mission_for_scenario(s, r.final)


def test_sealed_goal_writes_nothing_and_fails(tmp_path: Path, capsys) -> None:
    mission = tmp_path / "sealed.yaml"
    mission.write_text(SEALED)
    out = tmp_path / "out"
    rc = cli.main(["demo", "--mission", str(mission), "--out", str(out)])
    err = capsys.readouterr().err
    assert rc == 2
    assert not out.exists()
    assert len(err.strip().splitlines()) == 1 and "step 'plan' failed" in err and "nothing written" in err


def test_missing_mission_names_the_step(tmp_path: Path, capsys) -> None:
    rc = cli.main(["demo", "--mission", str(tmp_path / "nope.yaml"), "--out", str(tmp_path / "out")])
    err = capsys.readouterr().err
    assert rc == 1 and "step 'plan' failed" in err and "nope.yaml" in err
    assert not (tmp_path / "out").exists()


def test_bad_speedup_is_refused(tmp_path: Path, capsys) -> None:
    # bad input (argparse's own exit 2 would read as "no safe path")
    assert cli.main(["demo", "--speedup", "0", "--out", str(tmp_path)]) == 1
    assert "--speedup" in capsys.readouterr().err


def test_track_helpers() -> None:
    track = [(0.0, 0.0, 0.0, 0.0), (1.0, 0.0, 0.0, -10.0), (2.0, 5.0, 1.0, -10.0), (3.0, 10.0, 0.0, -10.0),
             (4.0, 10.0, 0.0, -12.0)]  # fmt: skip
    t, enu = D.track_enu(track)
    assert enu[2].tolist() == [1.0, 5.0, 10.0]  # (east, north, -down)
    goal = np.array([0.0, 10.0, 10.0])
    tc, pc = D.cut_at_goal(t, enu, goal, until_s=10.0)
    assert tc.tolist() == [0.0, 1.0, 2.0, 3.0]  # the climb after the goal is cut off
    tc, _ = D.cut_at_goal(t, enu, goal, until_s=1.5)
    assert tc.tolist() == [0.0, 1.0]
    poly = np.array([[0.0, 0.0, 0.0], [0.0, 0.0, 10.0], [0.0, 10.0, 10.0]])
    d = D.distance_to_polyline(pc, poly)
    assert d == pytest.approx([0.0, 0.0, 1.0, 0.0])
    assert len(D.dedupe(np.array([[0.0, 0, 0], [0, 0, 0], [1, 0, 0], [1, 0, 0]]))) == 2


def test_failed_flight_names_the_step_and_stops_the_vehicle(tmp_path: Path, monkeypatch, capsys) -> None:
    from mbpf_uav.errors import CommandError

    sims = []
    real_sim = D._sim

    def tracked(*a, **kw):
        sims.append(real_sim(*a, **kw))
        return sims[-1]

    def refuse(*_a, **_kw):
        raise CommandError("arm: refused for 30 s (last answer: FAILED)")

    monkeypatch.setattr(D, "_sim", tracked)
    monkeypatch.setattr(D, "_fly_auto", refuse)
    rc = cli.main(["demo", "--mission", str(MISSION), "--out", str(tmp_path / "out")])
    printed = capsys.readouterr()
    assert rc == 3
    assert printed.err.strip() == ("mbpf-uav demo: step 'auto' failed: CommandError: "
                                   "arm: refused for 30 s (last answer: FAILED)")
    assert "upload " in printed.out and "offboard " not in printed.out
    assert len(sims) == 1 and not sims[0].running


def test_from_liftoff_drops_the_pad_reports_only() -> None:
    # a real vehicle on its pad reports +-mm around home; the judged track starts where it lifts off
    z = np.array([0.003, -0.007, 0.002, -0.001, 0.01, 0.3, 1.0, 5.0, 8.0, 0.4])
    enu = np.column_stack([np.zeros_like(z), np.zeros_like(z), z])
    t, p = D.from_liftoff(np.arange(len(z), dtype=float), enu)
    assert t.tolist() == [4.0, 5.0, 6.0, 7.0, 8.0, 9.0]  # after the last report at or below 0
    assert (p[:, 2] > 0).all()
    assert len(D.from_liftoff(t[:0], enu[:0])[0]) == 0
    assert len(D.from_liftoff(np.arange(3.0), enu[:3])[0]) == 0  # never airborne: nothing to judge
