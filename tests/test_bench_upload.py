"""The upload benchmark drives each client as its users would: MAVProxy's console logic on a
scripted console, and one real lossless run per client."""

from __future__ import annotations

import importlib.util
import time
from collections import deque
from pathlib import Path

import pytest

from benchmarks import bench_upload as B

REQ = "< MISSION_REQUEST {target_system : 248, target_component : 230, seq : %d, mission_type : 0}"
SENT = "Loaded 3 waypoints in 0.02s"
ACK = "Got MISSION_ACK: TYPE_MISSION: %s"


class ScriptedConsole:
    """Answers the k-th command starting with a key with the k-th list of lines (then nothing)."""

    def __init__(self, script: dict[str, list[list[str]]]) -> None:
        self.script = script
        self.sent: list[str] = []
        self.lines: deque[str] = deque()

    def send(self, text: str) -> None:
        self.sent.append(text)
        key = " ".join(text.split()[:2])
        k = sum(s.startswith(key) for s in self.sent)
        replies = self.script.get(key, [])
        if k <= len(replies):
            self.lines.extend(replies[k - 1])

    def wait_for(self, pred, timeout_s: float):
        while self.lines:
            line = self.lines.popleft()
            if pred(line):
                return line
        time.sleep(max(0.0, min(timeout_s, 0.01)))
        return None

    def count(self, key: str) -> int:
        return sum(s.startswith(key) for s in self.sent)


@pytest.fixture(autouse=True)
def short_operator_waits(monkeypatch):
    monkeypatch.setattr(B, "START_S", 0.2)
    monkeypatch.setattr(B, "SETTLE_S", 0.2)


def test_mavproxy_upload_retyped_only_while_the_vehicle_has_not_answered():
    con = ScriptedConsole({"wp load": [[], [REQ % 0, REQ % 1, REQ % 2, SENT, ACK % "ACCEPTED"]]})
    assert B._mavproxy_upload(con, Path("x.waypoints"), time.monotonic() + 10) == ""
    assert con.count("wp load") == 2  # the first MISSION_COUNT was lost


def test_mavproxy_upload_failure_is_reported_not_retried():
    # the last item lost: ArduPilot re-requests it, MAVProxy no longer answers, ArduPilot cancels
    con = ScriptedConsole({"wp load": [[REQ % 0, REQ % 1, REQ % 2, SENT, REQ % 2, REQ % 2,
                                        ACK % "OPERATION_CANCELLED"]]})
    assert B._mavproxy_upload(con, Path("x.waypoints"), time.monotonic() + 10) == "upload-operation_cancelled"
    assert con.count("wp load") == 1


def test_mavproxy_upload_rides_out_invalid_sequence_and_a_lost_final_ack():
    con = ScriptedConsole({"wp load": [[REQ % 0, ACK % "INVALID_SEQUENCE", REQ % 1, REQ % 2, SENT]]})
    t0 = time.monotonic()
    assert B._mavproxy_upload(con, Path("x.waypoints"), t0 + 10) == ""  # quiet after "Loaded"
    assert con.count("wp load") == 1 and time.monotonic() - t0 >= 0.2


def test_mavproxy_upload_gives_up_at_the_deadline():
    con = ScriptedConsole({})
    assert B._mavproxy_upload(con, Path("x.waypoints"), time.monotonic() + 0.7) == "upload-timeout"
    assert con.count("wp load") >= 2


def test_mavproxy_download_asks_again_until_counted_then_waits():
    back = Path("/tmp/back.waypoints")
    con = ScriptedConsole({"wp save": [[], [ACK % "DENIED"],
                                       ["Requesting 3 waypoints t=x now=y", f"Saved 3 waypoints to {back}"]]})
    assert B._mavproxy_download(con, back, 3, time.monotonic() + 10) == ""
    assert con.count("wp save") == 3
    short = ScriptedConsole({"wp save": [["Requesting 2 waypoints t=x now=y", f"Saved 2 waypoints to {back}"]]})
    assert B._mavproxy_download(short, back, 3, time.monotonic() + 10) == "download-short"


@pytest.mark.parametrize("client", ["mbpf-uav", "MAVSDK", "MAVProxy"])
def test_each_client_round_trips_without_loss(client):
    need = {"MAVSDK": "mavsdk", "MAVProxy": "MAVProxy"}.get(client)
    if need and importlib.util.find_spec(need) is None:
        pytest.skip(f"{need} is not installed")
    run = B.one_run(client, 12, 0.0, 0, 30.0)
    assert run.ok, run
    assert 0 < run.elapsed_s < 30.0
