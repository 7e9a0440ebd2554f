"""Adversarial command lines: empty inputs never reach the vehicle, bad option values and
endpoints are refused at once with one line and exit 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mbpf_uav.cli import main
from mbpf_uav.formats.qgc_plan import plan_text
from mbpf_uav.geo import GeoOrigin

sitl = pytest.importorskip("sitl_fixtures")
SimVehicle = sitl.SimVehicle

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "missions" / "example.yaml"


def url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def _empty_inputs(tmp_path: Path) -> list[Path]:
    header_only = tmp_path / "header.waypoints"
    header_only.write_text("QGC WPL 110\r\n")
    home_only = tmp_path / "home.waypoints"
    home_only.write_text("QGC WPL 110\r\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3632610\t149.1652300\t584.0\t1\r\n")
    home = GeoOrigin(lat_deg=-35.363261, lon_deg=149.16523, alt_amsl_m=584.0)
    plans = []
    for ap in ("ardupilot", "px4"):
        p = tmp_path / f"empty_{ap}.plan"
        p.write_text(plan_text(mission=[], autopilot=ap, home=home))
        plans.append(p)
    return [header_only, home_only, *plans]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_from_an_input_without_mission_items_sends_nothing(autopilot, tmp_path, capsys):
    with SimVehicle(autopilot=autopilot, port=0) as sim:
        assert main(["upload", str(EXAMPLE), "--connect", url(sim.port), "--quiet"]) == 0
        before = sim.stored_items(mission_type=0)
        assert len(before) > 2
        for path in _empty_inputs(tmp_path):
            code = main(["upload", "--from", str(path), "--connect", url(sim.port), "--quiet"])
            err = capsys.readouterr().err
            assert code == 1, (path.name, err)
            assert str(path) in err and "no mission items" in err and "nothing was sent" in err
            assert len(err.strip().splitlines()) == 1
            assert sim.stored_items(mission_type=0) == before, f"{path.name} changed the vehicle's mission"


def test_upload_from_an_empty_input_fails_before_connecting(tmp_path, capsys):
    # no vehicle at all: the input is refused first (exit 1), not after a heartbeat wait (exit 3)
    path = _empty_inputs(tmp_path)[0]
    assert main(["upload", "--from", str(path), "--connect", "udpout:127.0.0.1:9", "--json"]) == 1
    out = capsys.readouterr()
    assert "no mission items" in out.err and "heartbeat" not in out.err
    assert not out.out or json.loads(out.out)["ok"] is False
