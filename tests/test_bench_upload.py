"""The upload benchmark drives each client as its users would: MAVProxy's console logic on a
scripted console (on a fake clock: a wait for a console line that never comes moves the clock
by the whole wait, so no test here depends on how fast the machine is), and one real lossless
run per client."""

from __future__ import annotations

import importlib.util
from collections import deque
from pathlib import Path

import pytest

from benchmarks import bench_upload as B

REQ = "< MISSION_REQUEST {target_system : 248, target_component : 230, seq : %d, mission_type : 0}"
SENT = "Loaded 3 waypoints in 0.02s"
ACK = "Got MISSION_ACK: TYPE_MISSION: %s"


class FakeClock:
    """``time`` for the benchmark module: ``monotonic()`` moves only when a console wait passes."""

    def __init__(self) -> None:
        self.t = 1000.0

    def monotonic(self) -> float:
        return self.t


class ScriptedConsole:
    """Answers the k-th command starting with a key with the k-th list of lines (then nothing)."""

    def __init__(self, script: dict[str, list[list[str]]], clock: FakeClock) -> None:
        self.clock = clock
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
        self.clock.t += max(0.0, timeout_s)  # nothing came for the whole wait
        return None

    def count(self, key: str) -> int:
        return sum(s.startswith(key) for s in self.sent)


@pytest.fixture(autouse=True)
def short_operator_waits(monkeypatch):
    monkeypatch.setattr(B, "START_S", 0.2)
    monkeypatch.setattr(B, "SETTLE_S", 0.2)


@pytest.fixture
def clock(monkeypatch) -> FakeClock:
    fake = FakeClock()
    monkeypatch.setattr(B, "time", fake)  # the console logic reads only time.monotonic()
    return fake


def test_mavproxy_upload_retyped_only_while_the_vehicle_has_not_answered(clock):
    con = ScriptedConsole({"wp load": [[], [REQ % 0, REQ % 1, REQ % 2, SENT, ACK % "ACCEPTED"]]}, clock)
    assert B._mavproxy_upload(con, Path("x.waypoints"), clock.monotonic() + 10) == ""
    assert con.count("wp load") == 2  # the first MISSION_COUNT was lost


def test_mavproxy_upload_failure_is_reported_not_retried(clock):
    # the last item lost: ArduPilot re-requests it, MAVProxy no longer answers, ArduPilot cancels
    con = ScriptedConsole({"wp load": [[REQ % 0, REQ % 1, REQ % 2, SENT, REQ % 2, REQ % 2,
                                        ACK % "OPERATION_CANCELLED"]]}, clock)
    assert B._mavproxy_upload(con, Path("x.waypoints"), clock.monotonic() + 10) == "upload-operation_cancelled"
    assert con.count("wp load") == 1


def test_mavproxy_upload_rides_out_invalid_sequence_and_a_lost_final_ack(clock):
    con = ScriptedConsole({"wp load": [[REQ % 0, ACK % "INVALID_SEQUENCE", REQ % 1, REQ % 2, SENT]]}, clock)
    t0 = clock.monotonic()
    assert B._mavproxy_upload(con, Path("x.waypoints"), t0 + 10) == ""  # quiet after "Loaded"
    assert con.count("wp load") == 1 and clock.monotonic() - t0 >= 0.2


def test_mavproxy_upload_gives_up_at_the_deadline(clock):
    con = ScriptedConsole({}, clock)
    assert B._mavproxy_upload(con, Path("x.waypoints"), clock.monotonic() + 0.7) == "upload-timeout"
    assert con.count("wp load") >= 2


def test_mavproxy_download_asks_again_until_counted_then_waits(clock):
    back = Path("/tmp/back.waypoints")
    con = ScriptedConsole({"wp save": [[], [ACK % "DENIED"],
                                       ["Requesting 3 waypoints t=x now=y", f"Saved 3 waypoints to {back}"]]}, clock)
    assert B._mavproxy_download(con, back, 3, clock.monotonic() + 10) == ""
    assert con.count("wp save") == 3
    short = ScriptedConsole({"wp save": [["Requesting 2 waypoints t=x now=y", f"Saved 2 waypoints to {back}"]]}, clock)
    assert B._mavproxy_download(short, back, 3, clock.monotonic() + 10) == "download-short"


@pytest.mark.slow
@pytest.mark.parametrize("client", ["mbpf-uav", "MAVSDK", "MAVProxy"])
def test_each_client_round_trips_without_loss(client):
    need = {"MAVSDK": "mavsdk", "MAVProxy": "MAVProxy"}.get(client)
    if need and importlib.util.find_spec(need) is None:
        pytest.skip(f"{need} is not installed")
    run = B.one_run(client, 12, 0.0, 0, 30.0)
    assert run.ok, run
    assert run.elapsed_s > 0
