"""The vehicle's own parameters in an upload (RTL altitude, fence switch), what a failed upload
leaves, and `clear --backend mavsdk`, against the simulated vehicle over loopback."""

from __future__ import annotations

import json

import pytest
from mission_files import ROOT, with_fence_and_rally

from mbpf_uav.cli import main
from mbpf_uav.items import MissionType
from mbpf_uav.mavlink import mission_protocol as mp
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.params import read_param

sitl = pytest.importorskip("sitl_fixtures")
SimVehicle, SimConfig = sitl.SimVehicle, sitl.SimConfig

CASE2 = ROOT / "missions" / "case2.yaml"
RTL_PARAM = {"ardupilot": ("RTL_ALT", 100.0), "px4": ("RTL_RETURN_ALT", 1.0)}  # name, units per metre


def url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def run_json(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    lines = out.out.strip().splitlines()
    return code, (json.loads(lines[-1]) if lines else None), out.err


def sim_with(autopilot: str, **params: float) -> SimVehicle:
    return SimVehicle(config=SimConfig(autopilot=autopilot, params=tuple(params.items())))


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_the_simulated_vehicle_answers_param_reads_with_the_real_defaults(autopilot):
    """The values the real SITLs answered (ArduCopter: RTL_ALT 1500 cm, fence off; PX4: 30 m, GF_ACTION 2)."""
    want = ({"RTL_ALT": 1500.0, "FENCE_ENABLE": 0.0, "FENCE_TYPE": 7.0, "FENCE_ACTION": 1.0}
            if autopilot == "ardupilot" else {"RTL_RETURN_ALT": 30.0, "GF_ACTION": 2.0})
    with SimVehicle(autopilot=autopilot, port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        assert {name: read_param(link, name) for name in want} == want
        sim.set_param(RTL_PARAM[autopilot][0], 4250.0 if autopilot == "ardupilot" else 42.5)
        assert read_param(link, RTL_PARAM[autopilot][0]) == (4250.0 if autopilot == "ardupilot" else 42.5)


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
@pytest.mark.parametrize("backend", ["pymavlink", "mavsdk"])
def test_rtl_is_checked_with_the_vehicles_altitude_and_refused_when_unsafe(autopilot, backend, tmp_path, capsys):
    """case2 ending in RTL: the straight return at the vehicle's default altitude (15 m / 30 m) hits
    the block; the file's rtl_alt_m: 80 must not make it pass. Nothing is sent."""
    mission = with_fence_and_rally(CASE2, tmp_path, autopilot=autopilot, end="rtl", rtl_alt_m=80.0)
    with SimVehicle(autopilot=autopilot, port=0) as sim:
        before = [sim.stored_items(t) for t in MissionType]
        code, payload, err = run_json(["upload", str(mission), "--connect", url(sim.port), "--json",
                                       "--backend", backend], capsys)
        assert code == 2, err
        name, scale = RTL_PARAM[autopilot]
        assert f"the vehicle's {name} is {1500 / scale if autopilot == 'ardupilot' else 30:g} m" in payload["error"]
        assert payload["transfers"] == [] and [sim.stored_items(t) for t in MissionType] == before


@pytest.mark.slow  # the CLI end to end against the simulated vehicle
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_rtl_high_enough_on_the_vehicle_uploads_and_says_which_value(autopilot, tmp_path, capsys):
    mission = with_fence_and_rally(CASE2, tmp_path, autopilot=autopilot, end="rtl")
    name, per_m = RTL_PARAM[autopilot]
    with sim_with(autopilot, **{name: 42.5 * per_m}) as sim:
        code, payload, err = run_json(["upload", str(mission), "--connect", url(sim.port), "--json"], capsys)
        assert code == 0, err
        assert payload["rtl"] == {"rtl_alt_m": 42.5, "param": name, "file_rtl_alt_m": None, "source": "vehicle"}
        assert all(t["verified"] for t in payload["transfers"])
        assert main(["upload", str(mission), "--connect", url(sim.port)]) == 0
        assert f"RTL at the vehicle's {name} = 42.5 m above home" in capsys.readouterr().out


@pytest.mark.parametrize("enable, enforced", [(0, False), (1, True)])
def test_ardupilot_fence_enable_is_read_back_and_a_disabled_fence_is_warned(enable, enforced, tmp_path, capsys):
    mission = with_fence_and_rally(CASE2, tmp_path, autopilot="ardupilot")
    with sim_with("ardupilot", FENCE_ENABLE=enable) as sim:
        code, payload, err = run_json(["upload", str(mission), "--connect", url(sim.port), "--json"], capsys)
        assert code == 0, err
        check = payload["fence_check"]
        assert (check["FENCE_ENABLE"], check["FENCE_TYPE"], check["FENCE_ACTION"]) == (enable, 7, 1)
        assert check["enforced"] is enforced
        assert ("will NOT be enforced" in err) is (not enforced)


@pytest.mark.slow  # the CLI end to end against the simulated vehicle
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_failed_mission_upload_says_the_old_fence_and_rally_are_still_there(autopilot, tmp_path, capsys):
    """The mission is refused (NO_SPACE): fence and rally are never sent, and the report says the
    vehicle still holds its previous fence and rally rather than leaving them unmentioned."""
    mission = with_fence_and_rally(CASE2, tmp_path, autopilot=autopilot)
    with SimVehicle(autopilot=autopilot, port=0, max_items=6) as sim:
        assert main(["upload", str(mission), "--connect", url(sim.port), "--quiet"]) == 3  # 9-10 items
        with connect(url(sim.port), heartbeat_timeout_s=5) as link:
            from test_mission_protocol import fence, rally

            mp.upload(link, fence())
            mp.upload(link, rally())
        code, payload, err = run_json(["upload", str(mission), "--connect", url(sim.port), "--json"], capsys)
        assert code == 3 and "MAV_MISSION_NO_SPACE" in payload["error"]
        holds = payload["vehicle_holds"]
        assert holds["mission"]["state"] == "failed"
        assert holds["fence"] == {"state": "previous", "count": len(fence()),
                                  "note": f"not replaced: the vehicle still holds its previous fence"
                                          f" ({len(fence())} items) (the new fence was not sent)"}
        assert (holds["rally"]["state"], holds["rally"]["count"]) == ("previous", len(rally()))
        assert "still holds its previous fence" in err
        assert len(sim.stored_items(MissionType.FENCE)) == len(fence())


@pytest.mark.slow  # the CLI end to end against the simulated vehicle
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_clear_with_mavsdk_clears_fence_and_rally_and_prints_json(autopilot, tmp_path, capsys):
    mission = with_fence_and_rally(CASE2, tmp_path, autopilot=autopilot)
    with SimVehicle(autopilot=autopilot, port=0) as sim:
        assert main(["upload", str(mission), "--connect", url(sim.port), "--quiet"]) == 0
        assert all(sim.stored_items(t) for t in MissionType)
        code, payload, err = run_json(["clear", "--connect", url(sim.port), "--backend", "mavsdk", "--json"],
                                      capsys)
        assert code == 0, err
        assert payload["ok"] and payload["cleared"] == ["mission", "fence", "rally"] and payload["failed"] == {}
        home = 1 if autopilot == "ardupilot" else 0
        assert [len(sim.stored_items(t)) for t in MissionType] == [home, 0, 0]
