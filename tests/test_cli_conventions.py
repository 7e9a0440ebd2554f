"""Connection strings other tools use, --version, and --json that always prints one object."""

from __future__ import annotations

import json
import socket
import threading
import time

import pytest

from mbpf_uav import __version__, cli
from mbpf_uav.mavlink.link import connect, parse_endpoint


@pytest.mark.parametrize(("text", "device", "mavsdk"), [
    ("tcpin:127.0.0.1:5771", "tcpin:127.0.0.1:5771", "tcpin://127.0.0.1:5771"),
    ("tcpin://127.0.0.1:5771", "tcpin:127.0.0.1:5771", "tcpin://127.0.0.1:5771"),
    ("tcpin::5771", "tcpin:0.0.0.0:5771", "tcpin://0.0.0.0:5771"),
    ("/dev/ttyUSB0,115200", "/dev/ttyUSB0", "serial:///dev/ttyUSB0:115200"),  # MAVProxy's DEVICE,BAUD
    ("/dev/ttyUSB0:115200", "/dev/ttyUSB0", "serial:///dev/ttyUSB0:115200"),
])
def test_connection_strings_of_pymavlink_mavproxy_and_mavsdk(text, device, mavsdk):
    e = parse_endpoint(text)
    assert (e.pymavlink_device, e.mavsdk_url) == (device, mavsdk)


@pytest.mark.parametrize("text", ["tcpin:127.0.0.1", "tcpin:127.0.0.1:99999", "/dev/ttyUSB0,fast", "bogus:1:2"])
def test_malformed_connection_string_exits_1(text, capsys):
    assert cli.main(["clear", "--connect", text]) == 1
    assert "error" in capsys.readouterr().err


def _free_tcp_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_tcpin_listens_for_the_vehicle():
    """A vehicle (pymavlink, autopilot ArduPilot) dials our tcpin: listener; we hear its heartbeat."""
    from pymavlink import mavutil

    port = _free_tcp_port()
    stop = threading.Event()

    def vehicle() -> None:
        deadline = time.monotonic() + 10
        conn = None
        while conn is None and time.monotonic() < deadline and not stop.is_set():
            try:
                conn = mavutil.mavlink_connection(f"tcp:127.0.0.1:{port}", source_system=1, source_component=1,
                                                  autoreconnect=False)
            except OSError:
                time.sleep(0.05)  # our listener not up yet
        while conn is not None and not stop.is_set() and time.monotonic() < deadline:
            conn.mav.heartbeat_send(2, 3, 0, 0, 4)  # QUADROTOR, ARDUPILOTMEGA, STANDBY
            stop.wait(0.1)
        if conn is not None:
            conn.close()

    t = threading.Thread(target=vehicle, daemon=True)
    t.start()
    try:
        with connect(f"tcpin:127.0.0.1:{port}", heartbeat_timeout_s=5) as link:
            assert link.autopilot == "ardupilot"
    finally:
        stop.set()
        t.join(timeout=5)


def test_version(capsys):
    assert cli.main(["--version"]) == 0
    assert capsys.readouterr().out.strip() == f"mbpf-uav {__version__}"


def test_json_error_is_one_object_on_stdout(tmp_path, capsys):
    bad = tmp_path / "bad.waypoints"
    bad.write_text("not a mission\n")
    code = cli.main(["upload", "--from", str(bad), "--connect", "udpout:127.0.0.1:9", "--json"])
    out = capsys.readouterr()
    assert code == 1
    payload = json.loads(out.out)  # exactly one object
    assert payload["ok"] is False and "bad.waypoints" in payload["error"] and "line 1" in payload["error"]
    assert "FormatError" in out.err  # and the one line on stderr as always
