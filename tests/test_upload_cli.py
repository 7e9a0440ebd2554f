"""The upload, download and clear subcommands end to end against the simulated vehicle."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mbpf_uav.cli import main

sitl = pytest.importorskip("sitl_fixtures")
SimVehicle, FaultProxy = sitl.SimVehicle, sitl.FaultProxy

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "missions" / "example.yaml"


def url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def run_json(argv, capsys):
    code = main(argv)
    out = capsys.readouterr()
    return code, json.loads(out.out.strip().splitlines()[-1]) if out.out.strip() else None, out.err


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_plans_uploads_and_verifies(autopilot, capsys):
    with SimVehicle(autopilot=autopilot, port=0) as sim:
        code, payload, err = run_json(["upload", str(EXAMPLE), "--connect", url(sim.port), "--json"], capsys)
        assert code == 0, err
        assert payload["ok"] and payload["autopilot"] == autopilot
        mission = payload["transfers"][0]
        assert mission["mission_type"] == "mission" and mission["verified"]
        assert len(sim.stored_items(mission_type=0)) == mission["count"]


@pytest.mark.slow
def test_download_then_upload_from_file_round_trip(tmp_path, capsys):
    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        assert main(["upload", str(EXAMPLE), "--connect", url(sim.port), "--quiet"]) == 0
        plan = tmp_path / "back.plan"
        code, payload, err = run_json(["download", "--connect", url(sim.port), "-o", str(plan), "--json"], capsys)
        assert code == 0, err
        assert plan.exists()
        assert payload["counts"]["mission"] == len(sim.stored_items(mission_type=0))
        before = sim.stored_items(mission_type=0)
        assert main(["clear", "--connect", url(sim.port), "--quiet"]) == 0
        assert len(sim.stored_items(mission_type=0)) <= 1  # ArduPilot keeps home
        code, payload, err = run_json(["upload", "--from", str(plan), "--connect", url(sim.port), "--json"], capsys)
        assert code == 0, err
        assert len(sim.stored_items(mission_type=0)) == len(before)
        assert main(["download", "--connect", url(sim.port), "-o", str(plan), "--quiet"]) == 1  # exists


def test_silent_vehicle_exits_3_naming_the_endpoint(capsys):
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    code, payload, err = run_json(["clear", "--connect", url(port), "--heartbeat-timeout", "0.5"], capsys)
    s.close()
    assert code == 3
    assert f"127.0.0.1:{port}" in err and "ConnectError" in err


def test_bad_connection_string_exits_1_with_hint(capsys):
    assert main(["clear", "--connect", "bogus:1:2"]) == 1  # bad input, as the README's table says
    assert "udpout:HOST:PORT" in capsys.readouterr().err


def test_mavsdk_backend_through_the_cli(capsys):
    with SimVehicle(autopilot="px4", port=0) as sim:
        code, payload, err = run_json(
            ["upload", str(EXAMPLE), "--connect", f"udpout://127.0.0.1:{sim.port}", "--backend", "mavsdk",
             "--json"], capsys)
        assert code == 0, err
        assert payload["backend"] == "mavsdk" and all(t["verified"] for t in payload["transfers"])
    # MAVSDK does not sign: a bad combination of options, refused when the command line is read
    assert main(["clear", "--connect", "udpout:127.0.0.1:9", "--backend", "mavsdk",
                 "--signing-key", "00" * 32]) == 1


def test_signed_upload_through_the_cli(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("MBPF_UAV_STATE_DIR", str(tmp_path))
    key = bytes(range(7, 39))
    keyfile = tmp_path / "vehicle.key"
    keyfile.write_bytes(key)
    with SimVehicle(autopilot="ardupilot", port=0, signing_key=key) as sim:
        code, payload, err = run_json(["upload", str(EXAMPLE), "--connect", url(sim.port),
                                       "--signing-key", str(keyfile), "--json"], capsys)
        assert code == 0, err
        assert sim.rejected_unsigned == 0


@pytest.mark.slow
def test_ctrl_c_mid_upload_exits_130_and_says_what_the_vehicle_holds(tmp_path):
    """A real SIGINT to a real process, mid-upload over a slow (lossy) link."""
    with SimVehicle(autopilot="ardupilot", port=0) as sim, \
            FaultProxy(target_port=sim.port, loss=0.3, delay_s=0.05, seed=5) as proxy:
        env = dict(os.environ, PYTHONUNBUFFERED="1")
        proc = subprocess.Popen(
            [sys.executable, "-m", "mbpf_uav", "upload", str(EXAMPLE), "--connect", url(proxy.port), "--quiet"],
            cwd=ROOT, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            assert sim.wait_until(lambda s: len(s.stored_items(mission_type=0)) >= 4, 30.0)
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=30)
        finally:
            if proc.poll() is None:
                proc.kill()
        assert proc.returncode == 130, err
        assert "MissionCancelled" in err and "vehicle holds" in err


@pytest.mark.slow
@pytest.mark.parametrize("suffix", [".plan", ".waypoints"])
def test_px4_download_asks_the_vehicle_for_its_home(tmp_path, capsys, suffix):
    from mbpf_uav.formats import read_mission_file

    home = (47.397742, 8.545594, 488.25)
    with SimVehicle(autopilot="px4", port=0, home=home) as sim:
        # the mission's home (CMAC) is not the vehicle's (Zurich): uploaded anyway, on purpose
        assert main(["upload", str(EXAMPLE), "--connect", url(sim.port), "--quiet", "--force"]) == 0
        capsys.readouterr()  # the far-home warning
        out = tmp_path / f"back{suffix}"
        code, payload, err = run_json(["download", "--connect", url(sim.port), "-o", str(out), "--json"], capsys)
        assert code == 0, err
        assert payload["home"] == pytest.approx(list(home), abs=1e-6) and "warning" not in err
        loaded = read_mission_file(out)
        assert (loaded.home.lat_deg, loaded.home.lon_deg, loaded.home.alt_amsl_m) == pytest.approx(home, abs=1e-6)
        # what the vehicle holds comes back unchanged for PX4 (the .waypoints home line is dropped again)
        assert len(loaded.mission_for("px4")) == len(sim.stored_items(mission_type=0))


def test_params_the_autopilot_does_not_keep_verify_and_are_named(tmp_path, capsys):
    """A Mission Planner file with a waypoint yaw and a camera trigger's shutter time: ArduCopter keeps
    neither (recorded from the real one). The upload verifies, and says so rather than failing or
    staying silent: the vehicle will not turn to that yaw."""
    p = tmp_path / "mp.waypoints"
    p.write_text("QGC WPL 110\n"
                 "0\t1\t0\t16\t0\t0\t0\t0\t-35.363261\t149.165230\t584\t1\n"
                 "1\t0\t3\t22\t0\t0\t0\t0\t-35.363261\t149.165230\t20\t1\n"
                 "2\t0\t3\t16\t0\t0\t0\t90\t-35.362261\t149.165230\t20\t1\n"
                 "3\t0\t2\t206\t25\t50\t1\t0\t0\t0\t0\t1\n")
    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        code = main(["upload", "--from", str(p), "--connect", url(sim.port)])
        out = capsys.readouterr().out
        assert code == 0, out
        assert "the vehicle holds 2 mission field(s) as its ardupilot does, not as sent" in out
        assert "item 2 NAV_WAYPOINT: param4 90 -> 0" in out and "item 3 DO_SET_CAM_TRIGG_DIST: param2 50 -> 0" in out
        code, payload, err = run_json(["upload", "--from", str(p), "--connect", url(sim.port), "--json"], capsys)
    assert code == 0, err
    assert payload["transfers"][0]["verified"] and len(payload["transfers"][0]["vehicle_changed"]) == 2


# Ctrl-C once part or all of the upload is done: what the output says the vehicle holds is what it holds.

def _fenced(tmp_path: Path) -> Path:
    from mission_files import with_fence_and_rally

    return with_fence_and_rally(EXAMPLE, tmp_path, autopilot="ardupilot", end="land")


def _stored(sim) -> dict[str, int]:
    """The items the simulated vehicle stores, per type, as it numbers them (ArduPilot's home included)."""
    return {name: len(sim.stored_items(mission_type=t)) for t, name in enumerate(("mission", "fence", "rally"))}


def _ctrl_c_on_call(monkeypatch, module, name: str, call: int = 1) -> None:
    """``module.name`` raises KeyboardInterrupt on its ``call``-th call (as a SIGINT landing there would)."""
    real, calls = getattr(module, name), [0]

    def struck(*args, **kwargs):
        calls[0] += 1
        if calls[0] == call:
            raise KeyboardInterrupt
        return real(*args, **kwargs)

    monkeypatch.setattr(module, name, struck)


def _struck_after_the_lists_verified(tmp_path, capsys, monkeypatch, module, name: str) -> tuple[dict, str]:
    """Upload mission, fence and rally to the simulated ArduPilot with a Ctrl-C on ``module.name``'s first
    call, once all three are verified: exit 130, and the JSON says the vehicle holds each new list, as
    it does. Returns ``(payload, stderr)``."""
    _ctrl_c_on_call(monkeypatch, module, name)
    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        code, payload, err = run_json(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--json"],
                                      capsys)
        held = _stored(sim)
    assert code == 130 and payload["ok"] is False, err
    assert [t["mission_type"] for t in payload["transfers"]] == ["mission", "fence", "rally"]
    assert all(t["verified"] for t in payload["transfers"])
    assert {t["mission_type"]: t["count"] for t in payload["transfers"]} == held
    assert "after the upload was verified" in payload["error"] and "Traceback" not in err
    return payload, err


def test_ctrl_c_in_the_fence_check_after_the_upload_verified_says_the_vehicle_holds_it(tmp_path, capsys,
                                                                                     monkeypatch):
    from mbpf_uav.mavlink import vehicle_checks

    payload, err = _struck_after_the_lists_verified(tmp_path, capsys, monkeypatch, vehicle_checks, "check_fence")
    assert payload["vehicle_holds"] == {t["mission_type"]: {"state": "new", "count": t["count"]}
                                        for t in payload["transfers"]}
    assert "fence parameters were not read" in err and payload["fence_check"]["enforced"] is None


def test_ctrl_c_while_the_read_back_is_compared_says_what_a_download_shows(tmp_path, capsys, monkeypatch):
    from mbpf_uav.mavlink import verify

    _ctrl_c_on_call(monkeypatch, verify, "verify")
    with SimVehicle(autopilot="px4", port=0) as sim:
        code, payload, err = run_json(["upload", str(EXAMPLE), "--connect", url(sim.port), "--json"], capsys)
        held = len(sim.stored_items(mission_type=0))
    assert code == 130 and payload["ok"] is False, err
    (mission,) = payload["transfers"]
    assert not mission["verified"] and mission["count"] == held
    assert f"holds the new mission complete ({held} items" in mission["note"]


def test_ctrl_c_between_two_transfers_names_the_one_verified_and_nothing_else(tmp_path, capsys, monkeypatch):
    from mbpf_uav.mavlink import session

    _ctrl_c_on_call(monkeypatch, session, "_snapshot", call=2)  # before the fence is read or sent
    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        code, payload, err = run_json(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--json"],
                                      capsys)
        fence_held = len(sim.stored_items(mission_type=1))
        mission_held = len(sim.stored_items(mission_type=0))
    assert code == 130 and payload["ok"] is False, err
    (mission,) = payload["transfers"]
    assert mission["verified"] and mission["count"] == mission_held and fence_held == 0
    assert (f"the mission ({mission_held} items) was uploaded and verified; nothing else was sent"
            in payload["error"])


def test_ctrl_c_as_deliver_returns_its_report_still_says_the_vehicle_holds_the_new_lists(tmp_path, capsys,
                                                                                       monkeypatch):
    """Every list verified, and the Ctrl-C strikes as ``deliver`` returns, before its report reaches the
    command (a CI run: the JSON said only "interrupted" while the vehicle held the new mission). The
    command still says what the vehicle holds."""
    from mbpf_uav.mavlink import session

    # DeliveryReport's first call is deliver's return
    payload, _ = _struck_after_the_lists_verified(tmp_path, capsys, monkeypatch, session, "DeliveryReport")
    assert payload["vehicle_holds"] == {t["mission_type"]: {"state": "new", "count": t["count"]}
                                        for t in payload["transfers"]}


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_a_real_sigint_as_an_upload_ends_is_reported_as_a_download_shows(tmp_path, autopilot):
    """A real SIGINT to a real process at eight moments from when the vehicle holds the new
    mission to the process's end (read-back, comparison, closing the link): whatever the moment,
    what the JSON says the vehicle holds is what it holds. The CLI once lost the verified upload
    when the Ctrl-C came after it (real PX4, in CI): its JSON said only "interrupted".
    (Mid-transfer moments: test_ctrl_c_mid_upload_exits_130_and_says_what_the_vehicle_holds.)"""
    from ctrl_c_claims import mission_items_claimed
    from real_mission_cases import long_waypoints_file

    wp = long_waypoints_file(tmp_path / "long.waypoints", autopilot, 300)  # 299 items after the home line
    outcomes: dict[int, int] = {}
    for k in range(8):
        with SimVehicle(autopilot=autopilot, port=0) as sim:
            before = len(sim.stored_items(mission_type=0))
            proc = subprocess.Popen(
                [sys.executable, "-m", "mbpf_uav", "upload", "--from", str(wp), "--connect", url(sim.port),
                 "--json"], cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                stdin=subprocess.DEVNULL)
            try:
                assert sim.wait_until(lambda s: len(s.stored_items(mission_type=0)) >= 299, 30.0)
                time.sleep(0.03 * k)  # the read-back of 299 items alone takes about 0.1 s here
                proc.send_signal(signal.SIGINT)
                out, err = proc.communicate(timeout=60)
            finally:
                if proc.poll() is None:
                    proc.kill()
            held = len(sim.stored_items(mission_type=0))
        assert "Traceback" not in err, err[-1500:]
        payload = json.loads(out.strip().splitlines()[-1])
        assert mission_items_claimed(proc.returncode, payload, before, autopilot) == held, (k, payload, held)
        if proc.returncode == 130:
            assert "upload cancelled (Ctrl-C)" in payload["error"] or "after the upload was verified" in \
                payload["error"], payload["error"]
        outcomes[proc.returncode] = outcomes.get(proc.returncode, 0) + 1
    assert outcomes.get(130, 0) >= 1, outcomes  # k = 0 lands during the read-back


def test_ctrl_c_right_after_the_upload_verified_still_says_the_fence_was_not_checked(tmp_path, capsys,
                                                                                     monkeypatch):
    from mbpf_uav.commands import upload

    _ctrl_c_on_call(monkeypatch, upload.ProgressBar, "close")  # its first call follows the verified upload
    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        code, payload, err = run_json(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--json"],
                                      capsys)
    assert code == 130 and all(t["verified"] for t in payload["transfers"]), err
    assert "fence parameters were not read" in payload["error"]


def _held(sim) -> dict[str, int]:
    """The operator's items the simulated vehicle stores, per type (ArduPilot's home at mission seq 0 not)."""
    held = _stored(sim)
    held["mission"] -= 1 if sim.autopilot_name == "ardupilot" else 0
    return held


def _mission_running(sim) -> None:
    """Arm the simulated ArduPilot and start its mission (it then refuses to clear the mission)."""
    from sitl_fixtures.gcs import Gcs

    with Gcs(sim.port) as g:
        g.hello()
        assert g.command(176, 1, 4) == 0 and g.command(400, 1) == 0 and g.command(300) == 0


def test_a_clear_the_vehicle_refuses_says_what_it_still_holds_and_clears_the_rest(tmp_path, capsys):
    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        assert main(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--quiet"]) == 0
        _mission_running(sim)  # ArduPilot refuses to clear a mission while it runs
        code, payload, err = run_json(["clear", "--connect", url(sim.port), "--json"], capsys)
        held = _held(sim)
    assert code == 3 and payload["ok"] is False, err
    assert held["mission"] > 0 and held["fence"] == held["rally"] == 0
    assert payload["cleared"] == ["fence", "rally"] and list(payload["failed"]) == ["mission"]
    assert payload["holds"] == {"mission": held["mission"]} and payload["not_attempted"] == []
    assert "ERROR" in payload["failed"]["mission"]
    assert "mission NOT cleared: MissionRejected" in err
    assert f"a download shows the vehicle still holds {held['mission']} mission items" in err


def test_a_clear_whose_answer_was_lost_but_took_counts_as_cleared_with_a_note(tmp_path, capsys, monkeypatch):
    from mbpf_uav.mavlink import mission_protocol

    # fewer resends of MISSION_CLEAR_ALL than a real clear waits for: the loss below outlasts them sooner
    monkeypatch.setitem(mission_protocol.clear.__kwdefaults__, "tuning", mission_protocol.TransferTuning(max_retries=2))
    with SimVehicle(autopilot="px4", port=0) as sim, FaultProxy(sim.port) as proxy:
        assert main(["upload", str(EXAMPLE), "--connect", url(sim.port), "--quiet"]) == 0
        assert _held(sim)["mission"] > 0
        proxy.drop_next("down", 47, count=3)  # every MISSION_ACK that answers a MISSION_CLEAR_ALL
        code, payload, err = run_json(["clear", "--only", "mission", "--connect", url(proxy.port), "--json"],
                                      capsys)
        held = _held(sim)
    assert held["mission"] == 0
    assert code == 0 and payload["ok"] is True, err
    assert payload["cleared"] == ["mission"] and payload["failed"] == {} and payload["holds"] == {}
    assert len(payload["notes"]) == 1 and "did not confirm clearing the mission (MissionTimeout" in payload["notes"][0]
    assert "a download shows the vehicle holds no mission items" in payload["notes"][0]
    assert "warning: the vehicle did not confirm clearing the mission" in err


def test_ctrl_c_while_the_fence_is_cleared_reads_it_back_and_names_what_was_not_tried(tmp_path, capsys,
                                                                                    monkeypatch):
    from mbpf_uav.mavlink import mission_protocol

    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        assert main(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--quiet"]) == 0
        before = _held(sim)
        _ctrl_c_on_call(monkeypatch, mission_protocol, "_ask", call=3)  # the mission's clear and count, then this
        code, payload, err = run_json(["clear", "--connect", url(sim.port), "--json"], capsys)
        held = _held(sim)
    assert code == 130 and payload["ok"] is False, err
    assert held == {"mission": 0, "fence": before["fence"], "rally": before["rally"]} and before["rally"] > 0
    assert payload["cleared"] == ["mission"] and payload["not_attempted"] == ["rally"]
    assert payload["holds"] == {"fence": held["fence"]} and payload["error"].startswith("MissionCancelled: fence")
    line = err.strip().splitlines()[-1]
    assert line.startswith("mbpf-uav: MissionCancelled: fence clear cancelled (Ctrl-C)"), err
    assert f"fence: a download shows the vehicle still holds {held['fence']} fence items" in line
    assert "not attempted: rally (as the vehicle held them)" in line


def test_ctrl_c_while_a_refused_clear_is_read_back_says_it_is_unknown(tmp_path, capsys, monkeypatch):
    from mbpf_uav.mavlink import mission_protocol

    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        assert main(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--quiet"]) == 0
        _mission_running(sim)
        _ctrl_c_on_call(monkeypatch, mission_protocol, "_ask", call=2)  # the refused clear, then the read-back
        code, payload, err = run_json(["clear", "--connect", url(sim.port), "--json"], capsys)
    assert code == 130, err
    assert payload["cleared"] == [] and list(payload["failed"]) == ["mission"]
    assert payload["holds"] == {"mission": None} and payload["not_attempted"] == ["fence", "rally"]
    line = err.strip().splitlines()[-1]
    assert line.startswith("mbpf-uav: MissionCancelled: mission read-back cancelled (Ctrl-C)"), err
    assert "mission NOT cleared (MissionRejected" in line and "run mbpf-uav download before flying" in line
    assert "not attempted: fence, rally" in line


def test_ctrl_c_as_the_fence_clear_begins_reads_the_fence_back(tmp_path, capsys, monkeypatch):
    from mbpf_uav.mavlink import mission_protocol

    with SimVehicle(autopilot="px4", port=0) as sim:
        assert main(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--quiet"]) == 0
        before = _held(sim)
        _ctrl_c_on_call(monkeypatch, mission_protocol, "clear", call=2)  # the mission's clear ran; not the fence's
        code, payload, err = run_json(["clear", "--connect", url(sim.port), "--json"], capsys)
        held = _held(sim)
    assert code == 130, err
    assert held == {"mission": 0, "fence": before["fence"], "rally": before["rally"]} and before["fence"] > 0
    assert payload["cleared"] == ["mission"] and payload["holds"] == {"fence": before["fence"]}
    assert payload["not_attempted"] == ["rally"]
    line = err.strip().splitlines()[-1]
    assert line.startswith("mbpf-uav: MissionCancelled: clear cancelled (Ctrl-C) before the fence"), err
    assert f"fence: a download shows the vehicle still holds {before['fence']} fence items" in line


def test_ctrl_c_outside_any_transfer_says_which_type_is_unknown_and_which_untouched(tmp_path, capsys,
                                                                                   monkeypatch):
    from mbpf_uav.commands import clear
    from mbpf_uav.mavlink import mission_protocol

    with SimVehicle(autopilot="ardupilot", port=0) as sim:
        assert main(["upload", str(_fenced(tmp_path)), "--connect", url(sim.port), "--quiet"]) == 0
        _ctrl_c_on_call(monkeypatch, mission_protocol, "_ask", call=3)  # the fence's clear
        _ctrl_c_on_call(monkeypatch, clear, "_read_back")  # and again before its read-back begins
        code, payload, err = run_json(["clear", "--connect", url(sim.port), "--json"], capsys)
    assert code == 130, err
    assert payload["cleared"] == ["mission"] and payload["holds"] == {"fence": None}
    assert payload["not_attempted"] == ["rally"]
    line = err.strip().splitlines()[-1]
    assert "fence: its clear was cut short and not read back: run mbpf-uav download before flying" in line
    assert "not attempted: rally" in line
