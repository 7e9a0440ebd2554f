"""``offboard`` listens for traffic; ``sim --traffic FILE`` flies a mission file's moving obstacles as aircraft."""

from __future__ import annotations

import argparse
import copy
import json
import threading

import yaml

from mbpf_uav.cli import main
from mbpf_uav.scenario import load_scenario
from sitl_fixtures import SimVehicle
from sitl_fixtures.__main__ import add_arguments, serve
from sitl_fixtures.traffic import TrafficScript, intruders_from_scenario

HOME = {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0}
MISSION = {
    "name": "cli-traffic", "home": HOME, "start": [0, 0, 10], "goal": [160, 0, 10],
    "bounds": {"min": [-20, -150, 0], "max": [180, 150, 60]}, "clearance_m": 2.0, "obstacles": [],
    "vehicle": {"cruise_speed_m_s": 5.0, "max_accel_m_s2": 2.0, "end": "loiter"},
    "traffic": {"radius_m": 8, "half_height_m": 5},
}


def _write(path, data) -> str:
    path.write_text(yaml.safe_dump(data))
    return str(path)


def test_offboard_replans_around_the_aircraft_a_traffic_file_flies(tmp_path, capsys):
    mission = _write(tmp_path / "m.yaml", MISSION)
    # the traffic file: the same world with one obstacle crossing the path at x = 80 (t = 0: lift-off)
    traffic = copy.deepcopy(MISSION)
    traffic["obstacles"] = [{"type": "sphere", "center": [80, -66, 10], "radius_m": 1, "velocity_m_s": [0, 3, 0]}]
    scn = load_scenario(_write(tmp_path / "t.yaml", traffic))
    script = TrafficScript(intruders=intruders_from_scenario(scn), origin=tuple(HOME.values()))
    with SimVehicle(autopilot="ardupilot", speedup=10.0, traffic=script) as sim:
        code = main(["offboard", mission, "--connect", f"udpout:127.0.0.1:{sim.port}", "--time-scale", "10",
                     "--json"])
    out, err = capsys.readouterr()
    assert code == 0, err
    report = json.loads(out)
    assert report["replans"] and report["replans"][0]["cause"].startswith("aircraft A00000")
    assert "traffic at t = " in err and "new track A00000" in err


def _sim_args(*extra) -> argparse.Namespace:
    p = argparse.ArgumentParser()
    add_arguments(p)
    return p.parse_args(["--port", "0", *extra])


def test_sim_traffic_file_errors_are_one_line(tmp_path, capsys):
    assert serve(_sim_args("--traffic", str(tmp_path / "missing.yaml"))) == 1
    err = capsys.readouterr().err
    assert err.startswith("sitl_fixtures: --traffic: ") and "missing.yaml" in err and err.count("\n") == 1
    static = _write(tmp_path / "static.yaml", MISSION)
    assert serve(_sim_args("--traffic", static)) == 1
    assert "has no moving obstacles" in capsys.readouterr().err


def test_sim_traffic_file_runs(tmp_path, capsys):
    traffic = copy.deepcopy(MISSION)
    traffic["obstacles"] = [{"type": "sphere", "center": [80, -66, 10], "radius_m": 1, "velocity_m_s": [0, 3, 0]}]
    stop = threading.Event()
    timer = threading.Timer(0.5, stop.set)
    timer.start()
    try:
        assert serve(_sim_args("--traffic", _write(tmp_path / "t.yaml", traffic)), stop) == 0
    finally:
        timer.cancel()
    assert "vehicle on udp 127.0.0.1:" in capsys.readouterr().out
