"""``upload`` compares the mission's home with the vehicle's own (HOME_POSITION) before anything is sent.

Every case runs the real command against the simulated vehicle over UDP on
127.0.0.1, and judges by what the vehicle stores: a refused upload leaves
its mission exactly as it was.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mbpf_uav.cli import main
from mbpf_uav.geo import distance_m
from mbpf_uav.items import MissionItemInt, MissionLists
from sitl_fixtures import SimVehicle
from sitl_fixtures.config import DEFAULT_HOME, SimConfig

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = str(ROOT / "missions" / "example.yaml")  # home: CMAC, = DEFAULT_HOME
FAR = (DEFAULT_HOME[0] + 0.11, DEFAULT_HOME[1], DEFAULT_HOME[2])  # 12.2 km north of the mission's home
NEAR = (DEFAULT_HOME[0] + 0.03, DEFAULT_HOME[1], DEFAULT_HOME[2])  # 3.3 km: within the default 5 km


def url(sim: SimVehicle) -> str:
    return f"udpout:127.0.0.1:{sim.port}"


def _km(home) -> float:
    return distance_m(DEFAULT_HOME[0], DEFAULT_HOME[1], home[0], home[1]) / 1000.0


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_mission_far_from_the_vehicles_home_is_refused_and_nothing_is_sent(autopilot, capsys):
    with SimVehicle(autopilot=autopilot, home=FAR) as sim:
        before = sim.stored_items(mission_type=0)
        code = main(["upload", EXAMPLE, "--connect", url(sim)])
        err = capsys.readouterr().err
        assert code == 1, err
        assert len(err.strip().splitlines()) == 1, err
        assert f"the mission's home is {_km(FAR):.1f} km from the vehicle's home at {FAR[0]:.6f},{FAR[1]:.6f}" in err
        assert "give --force to upload anyway" in err and "nothing was sent" in err and "FarHomeError" in err
        assert sim.stored_items(mission_type=0) == before
        assert sim.stored_items(mission_type=1) == [] and sim.stored_items(mission_type=2) == []


def test_force_uploads_it_with_one_warning(capsys):
    with SimVehicle(autopilot="ardupilot", home=FAR) as sim:
        code = main(["upload", EXAMPLE, "--connect", url(sim), "--force", "--json"])
        out = capsys.readouterr()
        assert code == 0, out.err
        payload = json.loads(out.out)
        assert payload["ok"] is True and all(t["verified"] for t in payload["transfers"])
        check = payload["home_check"]
        assert check["forced"] is True and check["distance_km"] == pytest.approx(_km(FAR), abs=0.01)
        assert check["vehicle_home"] == pytest.approx(list(FAR[:2]), abs=1e-6)
        warnings = [line for line in out.err.splitlines() if "warning" in line]
        assert len(warnings) == 1 and "uploading anyway (--force)" in warnings[0]
        assert len(sim.stored_items(mission_type=0)) > 2  # the new mission is there


def test_the_limit_is_an_option_and_a_near_home_says_nothing(capsys):
    with SimVehicle(autopilot="px4", home=NEAR) as sim:
        assert main(["upload", EXAMPLE, "--connect", url(sim), "--quiet"]) == 0  # 3.3 km < 5 km
        assert capsys.readouterr().err == ""
        assert main(["upload", EXAMPLE, "--connect", url(sim), "--quiet", "--max-home-distance", "2"]) == 1
        assert "(more than --max-home-distance 2 km)" in capsys.readouterr().err


def test_a_vehicle_without_a_home_is_warned_about_and_the_upload_goes_on(capsys):
    with SimVehicle(config=SimConfig(autopilot="ardupilot", home=FAR, home_set=False)) as sim:
        code = main(["upload", EXAMPLE, "--connect", url(sim), "--quiet"])
        err = capsys.readouterr().err
        assert code == 0, err
        lines = err.strip().splitlines()
        assert len(lines) == 1 and "warning: the vehicle reported no home (HOME_POSITION)" in lines[0], err
        assert len(sim.stored_items(mission_type=0)) > 2


@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_an_exported_file_is_checked_by_its_own_home(suffix, tmp_path, capsys):
    assert main(["export", EXAMPLE, "-o", str(tmp_path), "--quiet"]) == 0
    exported = next(tmp_path.glob(f"*{suffix}"))
    with SimVehicle(autopilot="ardupilot", home=FAR) as sim:
        assert main(["upload", "--from", str(exported), "--connect", url(sim)]) == 1
        assert "the mission's home is" in capsys.readouterr().err
        assert len(sim.stored_items(mission_type=0)) <= 1  # at most its own home item


def test_the_far_home_error_is_one_json_object_with_json(capsys):
    with SimVehicle(autopilot="px4", home=FAR) as sim:
        code = main(["upload", EXAMPLE, "--connect", url(sim), "--json"])
        out = capsys.readouterr()
        assert code == 1
        payload = json.loads(out.out)
        assert payload["ok"] is False and payload["error"].startswith("FarHomeError: the mission's home is")
        assert payload["transfers"] == [] and sim.stored_items(mission_type=0) == []


def test_a_mission_without_a_home_is_judged_by_its_first_position():
    from mbpf_uav.commands.upload import mission_home

    def item(seq: int, command: int, lat: float, lon: float) -> MissionItemInt:
        return MissionItemInt(seq=seq, frame=6, command=command, current=0, autocontinue=1, param1=0.0,
                              param2=0.0, param3=0.0, param4=0.0, x=round(lat * 1e7), y=round(lon * 1e7),
                              z=10.0, mission_type=0)

    lists = MissionLists(mission=(item(0, 178, 0.0, 0.0), item(1, 16, 47.5, 8.5), item(2, 16, 47.6, 8.6)))
    assert mission_home(lists) == pytest.approx((47.5, 8.5, "the mission's first position (item 1)"))
    assert mission_home(MissionLists(mission=(item(0, 20, 0.0, 0.0),))) is None  # no position: no check


@pytest.mark.slow
def test_the_mavsdk_backend_reads_the_home_too(capsys):
    pytest.importorskip("mavsdk")
    with SimVehicle(autopilot="px4", home=FAR) as sim:
        code = main(["upload", EXAMPLE, "--connect", f"udpout://127.0.0.1:{sim.port}", "--backend", "mavsdk"])
        err = capsys.readouterr().err
        assert code == 1 and "the mission's home is" in err, err
        assert sim.stored_items(mission_type=0) == []
