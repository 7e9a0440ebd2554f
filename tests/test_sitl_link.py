"""Signing, the fault proxy, third-party clients and clean shutdown."""

from __future__ import annotations

import os
import signal
import socket
import subprocess
import sys
import time
from pathlib import Path

import pytest

from sitl_fixtures import FaultProxy, SimVehicle, geo
from sitl_fixtures.gcs import Gcs, waypoint

HOME = (-35.363261, 149.165230, 584.0)
KEY = bytes(range(32))
PY = sys.executable
MAVPROXY = str(Path(PY).with_name("mavproxy.py"))


def wp(seq: int, n: float, e: float, alt: float, **kw) -> dict:
    lat, lon, _ = geo.ned_to_global(HOME, n, e, 0.0)
    return waypoint(seq, lat, lon, alt, **kw)


PLAN = [wp(0, 0, 0, 0), wp(1, 0, 0, 10, command=22)] + [wp(i, 15.0 * i, 3.0 * i, 12) for i in range(2, 8)]


# ---- signing -----------------------------------------------------------------
def test_signing_accepts_signed_and_counts_the_rest() -> None:
    with SimVehicle("ardupilot", signing_key=KEY) as sim:
        with Gcs(sim.port, signing_key=KEY) as good:
            good.hello()
            assert good.command(176, 1, 4) == 0 and sim.mode_name == "GUIDED"
        with Gcs(sim.port, system_id=250) as plain, Gcs(sim.port, system_id=251,
                                                        signing_key=bytes(32)) as wrong:
            plain.hello()  # telemetry still reaches it (signed; it does not check)
            before = sim.rejected_unsigned
            assert plain.command(176, 1, 5, timeout_s=0.5) is None
            assert wrong.command(176, 1, 5, timeout_s=0.5) is None
            assert plain.upload(PLAN[:3], timeout_s=0.5) is None
            assert sim.mode_name == "GUIDED" and len(sim.stored_items()) == 1
            assert sim.rejected_unsigned >= before + 3


def test_signing_rejects_a_replayed_packet() -> None:
    from sitl_fixtures import signing, wire

    with SimVehicle("ardupilot", signing_key=KEY) as sim, \
            socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        mav = wire.new_codec(255, 190)
        signing.enable_outgoing(mav, KEY)
        packet = wire.pack(mav, mav.command_long_encode(1, 1, 176, 0, 1, 4, 0, 0, 0, 0, 0))
        s.sendto(packet, ("127.0.0.1", sim.port))
        assert sim.wait_until(lambda v: v.mode_name == "GUIDED", 2.0)
        s.sendto(wire.pack(mav, mav.command_long_encode(1, 1, 176, 0, 1, 5, 0, 0, 0, 0, 0)),
                 ("127.0.0.1", sim.port))
        assert sim.wait_until(lambda v: v.mode_name == "LOITER", 2.0)
        before = sim.rejected_unsigned
        s.sendto(packet, ("127.0.0.1", sim.port))  # the GUIDED command again, same timestamp
        assert sim.wait_until(lambda v: v.rejected_unsigned == before + 1, 2.0)
        assert sim.mode_name == "LOITER"


# ---- fault proxy ---------------------------------------------------------------
def test_proxy_counts_are_seeded_and_reproducible() -> None:
    def run(seed: int) -> dict:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
            sink.bind(("127.0.0.1", 0))
            sink.settimeout(0.5)
            with FaultProxy(sink.getsockname()[1], loss=0.3, duplicate=0.2, reorder=0.1,
                            seed=seed, direction="up") as proxy, \
                    socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as src:
                for i in range(200):
                    src.sendto(i.to_bytes(2, "big"), ("127.0.0.1", proxy.port))
                got = []
                try:
                    while len(got) < 400:
                        got.append(int.from_bytes(sink.recvfrom(10)[0], "big"))
                except TimeoutError:
                    pass
                stats = proxy.stats
            assert stats["forwarded"] == len(got)
            assert stats["dropped"] + len(set(got)) == 200
            return stats
    a, b = run(7), run(7)
    assert a == b and a["dropped"] > 30 and a["duplicated"] > 10 and a["reordered"] > 5


def test_a_datagrams_fate_does_not_depend_on_the_traffic_before_it() -> None:
    # The same 100 messages sent twice each, alone and with other datagrams interleaved at random
    # (as telemetry interleaves with a mission transfer): with the same seed the same sends are
    # lost. A resend of the same content is a new occurrence with a fate of its own.
    import random

    def delivered(noise: int) -> dict[int, int]:
        got: dict[int, int] = {i: 0 for i in range(100)}
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as sink:
            sink.bind(("127.0.0.1", 0))
            with FaultProxy(sink.getsockname()[1], loss=0.3, seed=5, direction="up") as proxy, \
                    socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as src:

                def send(data: bytes, n: int) -> None:
                    # one at a time, so no socket buffer overflows and drops on its own
                    src.sendto(data, ("127.0.0.1", proxy.port))
                    deadline = time.monotonic() + 2.0
                    while proxy.stats["up"] < n and time.monotonic() < deadline:
                        time.sleep(0.0005)

                def drain(timeout_s: float) -> None:
                    sink.settimeout(timeout_s)
                    try:
                        while True:
                            d = sink.recvfrom(64)[0]
                            if len(d) == 2:
                                got[int.from_bytes(d, "big")] += 1
                    except (TimeoutError, BlockingIOError):
                        pass

                rng, n = random.Random(noise), 0
                for i in [*range(100), *range(100)]:
                    for _ in range(rng.randrange(3) if noise else 0):
                        n += 1
                        send(b"noise-%d" % rng.randrange(10**9), n)
                    n += 1
                    send(i.to_bytes(2, "big"), n)
                    if n % 20 == 0:
                        drain(0.0)
                drain(0.3)
                assert proxy.stats["up"] == n
        return got

    quiet, busy, busier = delivered(0), delivered(1), delivered(2)
    assert 20 < sum(2 - k for k in quiet.values()) < 120  # about 30 % of the 200 sends lost
    assert quiet == busy == busier


def test_upload_through_a_lossy_link_completes(tmp_path: Path) -> None:
    # PX4 re-requests every 250 ms: a client that answers whatever is asked gets through.
    # The proxy draws each datagram's fate from its content and occurrence, so seed 3 loses
    # the same mission messages however telemetry interleaves on a loaded machine.
    with SimVehicle("px4") as sim, FaultProxy(sim.port, loss=0.2, duplicate=0.1, reorder=0.1,
                                              seed=3) as proxy, Gcs(proxy.port) as g:
        g.hello()
        items = [dict(it, seq=it["seq"] - 1) for it in PLAN[1:]]
        ack = None
        for _ in range(5):  # the final ACK itself may be lost: retry the whole upload
            ack = g.upload(items, timeout_s=6.0)
            if ack is not None:
                break
        assert ack is not None and ack.type == 0
        assert [it["x"] for it in sim.stored_items()] == [it["x"] for it in items]
        assert proxy.stats["dropped"] > 0
        # the loss hit the mission traffic and the vehicle's re-request timer recovered from it
        assert any(name == "mission_rerequest" for name, _, _ in sim.timer_events)


def test_duplicates_make_ardupilot_answer_invalid_sequence() -> None:
    with SimVehicle("ardupilot") as sim, FaultProxy(sim.port, duplicate=1.0, direction="up") as proxy, \
            Gcs(proxy.port) as g:
        g.hello()
        g.mav.mission_count_send(1, 1, 3, 0)
        acks = []
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline:
            m = g.recv(["MISSION_REQUEST", "MISSION_ACK"], 2.0, cond=lambda m: m.target_system == 255)
            if m is None:
                break
            if m.get_type() == "MISSION_ACK":
                acks.append(m.type)
                if m.type == 0:
                    break
            else:
                g.send_item(PLAN[m.seq])
        assert 13 in acks and acks[-1] == 0 and len(sim.stored_items()) == 3


def test_cut_silences_both_ways_then_recovers() -> None:
    with SimVehicle("ardupilot") as sim, FaultProxy(sim.port) as proxy, Gcs(proxy.port) as g:
        g.hello()
        proxy.cut(1.5)
        assert g.command(176, 1, 5, timeout_s=0.5) is None and sim.mode_name != "LOITER"
        for _ in range(100):  # bounded: the cut ends after 1.5 s, each turn waits 0.1 s or more
            if not proxy.is_cut:
                break
            # judged by the proxy's own state: a heartbeat that came while it still cuts got through
            assert g.recv("HEARTBEAT", 0.1) is None or not proxy.is_cut
        assert g.recv("HEARTBEAT", 2.5) is not None
        assert g.command(176, 1, 5) == 0
        assert proxy.stats["cut"] > 0


def test_delay_is_applied() -> None:
    with SimVehicle("px4") as sim, FaultProxy(sim.port, delay_s=0.3, direction="up") as proxy, \
            Gcs(proxy.port) as g:
        g.hello(timeout_s=5)
        t0 = time.monotonic()
        assert g.command(176, 1, 4, 3) == 0
        assert time.monotonic() - t0 >= 0.29


# ---- independent clients ---------------------------------------------------------
def _mavproxy(port: int, cmd: str, tmp_path: Path, until, timeout_s: float) -> str:
    proc = subprocess.Popen(
        [PY, MAVPROXY, f"--master=udpout:127.0.0.1:{port}", "--non-interactive",
         "--default-modules=wp", "--target-system=1", "--target-component=1",
         f"--state-basedir={tmp_path}", f"--cmd={cmd}"],
        stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, cwd=tmp_path)
    try:
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline and not until():
            time.sleep(0.05)
    finally:
        proc.terminate()
        try:
            out = proc.communicate(timeout=5)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate(timeout=5)[0]
    return out


@pytest.mark.slow  # MAVProxy in its own process, end to end
@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_mavproxy_wp_load_and_list(flavour: str, tmp_path: Path) -> None:
    lines = ["QGC WPL 110"]
    for it in PLAN:
        lines.append("\t".join(str(v) for v in (
            it["seq"], it["current"], it["frame"], it["command"], it["param1"], it["param2"],
            it["param3"], it["param4"], f"{it['x'] / 1e7:.8f}", f"{it['y'] / 1e7:.8f}",
            f"{it['z']:.3f}", 1)))
    (tmp_path / "plan.txt").write_text("\n".join(lines) + "\n")
    with SimVehicle(flavour) as sim:
        out = _mavproxy(sim.port, f"wp load {tmp_path / 'plan.txt'}", tmp_path,
                        lambda: len(sim.stored_items()) == len(PLAN), 20.0)
        assert len(sim.stored_items()) == len(PLAN), out
        # the .waypoints text carries degrees: allow one degE7 unit (1.1 cm) of rounding
        for got, sent in zip(sim.stored_items()[1:], PLAN[1:], strict=True):
            assert abs(got["x"] - sent["x"]) <= 1 and abs(got["y"] - sent["y"]) <= 1
        way = tmp_path / "way.txt"
        out = _mavproxy(sim.port, "wp list", tmp_path, way.exists, 20.0)
        assert way.exists(), out
        rows = [r.split("\t") for r in way.read_text().splitlines()[1:]]
        assert len(rows) == len(PLAN)
        if flavour == "ardupilot":
            assert float(rows[0][8]) == pytest.approx(HOME[0]) and int(rows[2][2]) == 3
        else:
            assert int(rows[2][2]) == 6
        # mavwp writes 6 decimals (0.11 m): compare within 10 degE7 units
        assert all(abs(round(float(r[8]) * 1e7) - it["x"]) <= 10 for r, it in zip(rows[1:], PLAN[1:]))


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_mavsdk_mission_raw(flavour: str) -> None:
    from mavsdk import ComponentType, Configuration, Mavsdk
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw

    with SimVehicle(flavour) as sim:
        sdk = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
        try:
            assert int(sdk.add_any_connection(f"udpout://127.0.0.1:{sim.port}")) == 0
            system = sdk.first_autopilot(10.0)
            assert system is not None
            mission = MissionRaw(system)
            items = [MissionItem(seq=i, frame=6, command=it["command"], current=1 if i == 0 else 0,
                                 autocontinue=1, param1=0.0, param2=0.0, param3=0.0, param4=0.0,
                                 x=it["x"], y=it["y"], z=float(it["z"]), mission_type=0)
                     for i, it in enumerate(PLAN[1:])]
            mission.upload_mission(items)
            stored = sim.stored_items()
            back = mission.download_mission()
            if flavour == "px4":
                assert [it["x"] for it in stored] == [it.x for it in items]
                assert [(b.seq, b.x, b.y, b.command, b.frame) for b in back] == \
                    [(i.seq, i.x, i.y, i.command, i.frame) for i in items]
            else:  # MAVSDK's item 0 became home; the rest is read back with frame 3
                assert [it["x"] for it in stored[1:]] == [it.x for it in items[1:]]
                assert (back[0].x, back[0].frame) == (round(HOME[0] * 1e7), 0)
                assert [(b.x, b.frame) for b in back[1:]] == [(i.x, 3) for i in items[1:]]
        finally:
            sdk.destroy()


# ---- lifecycle -------------------------------------------------------------------
def test_stop_is_prompt_and_frees_the_port() -> None:
    sims = [SimVehicle(fl, speedup=20).start() for fl in ("ardupilot", "px4")]
    ports = [s.port for s in sims]
    for s in sims:
        s.stop()  # joins its thread with a timeout: not running afterwards means it was prompt
    assert not any(s.running for s in sims)
    for port in ports:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            s.bind(("127.0.0.1", port))  # free again
    sims[0].stop()  # idempotent


@pytest.mark.parametrize("entry", [["-m", "sitl_fixtures"], ["-m", "mbpf_uav", "sim"]])
def test_cli_runs_until_interrupted(entry: list[str]) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.Popen([PY, *entry, "--autopilot", "px4", "--port", str(port),
                             "--speedup", "5"], stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True, env=env)
    try:
        with Gcs(port) as g:
            assert g.hello(timeout_s=10).autopilot == 12
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=5) == 0
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(timeout=5)
    out = proc.stdout.read()
    proc.stdout.close()
    assert f"udpout:127.0.0.1:{port}" in out


def test_mbpf_uav_sim_subcommand_parses() -> None:
    import argparse

    from mbpf_uav.commands import sim as sim_cmd

    parser = argparse.ArgumentParser()
    sub = parser.add_subparsers()
    sim_cmd.add_parser(sub)
    args = parser.parse_args(["sim", "--autopilot", "px4", "--port", "14999", "--speedup", "3"])
    assert (args.autopilot, args.port, args.speedup, args.run) == ("px4", 14999, 3.0, sim_cmd.run)


@pytest.mark.parametrize("entry", [["-m", "sitl_fixtures"], ["-m", "mbpf_uav", "sim"]])
def test_cli_bad_value_is_one_line_and_exit_1(entry: list[str]) -> None:
    env = dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1]))
    proc = subprocess.run([PY, *entry, "--speedup", "nan"], capture_output=True, text=True, env=env, timeout=60)
    assert proc.returncode == 1, proc.stderr
    assert "--speedup" in proc.stderr and "Traceback" not in proc.stderr


_CTRL_C_IN_A_CALLBACK = """
import argparse, os, signal, threading, weakref
from sitl_fixtures import __main__ as entry
from sitl_fixtures.vehicle import SimVehicle

class Thing:
    pass

def callback(_ref):  # a finalizer the garbage collector runs on the main thread, struck by the Ctrl-C
    signal.raise_signal(signal.SIGINT)
    for _ in range(1000):  # the handler runs here, inside the callback
        pass

alive = SimVehicle.running.fget
struck = []

def running(self):  # the serve loop asks this on the main thread every 0.2 s
    if not struck:
        struck.append(True)
        thing = Thing()
        ref = weakref.ref(thing, callback)
        del thing
    return alive(self)

SimVehicle.running = property(running)
watchdog = threading.Timer(10.0, lambda: (print("lost", flush=True), os._exit(2)))  # bounded
watchdog.daemon = True
watchdog.start()
args = argparse.Namespace(autopilot="px4", port=0, speedup=1.0, home=None, arm_delay_s=0.0,
                          signing_key_hex=None, traffic=None)
code = entry.serve(args)
print("stopped", code, bool(struck), flush=True)
"""


def test_a_ctrl_c_that_strikes_a_finalizer_on_the_main_thread_still_stops_the_vehicle() -> None:
    """Python only prints an exception raised in a weakref callback or a ``__del__``: a Ctrl-C that the
    garbage collector's finalizer takes on the main thread would be lost, and the vehicle would run on
    until killed (a CI run: still running 5 s after the Ctrl-C). Ctrl-C only sets the stop event."""
    done = subprocess.run([PY, "-c", _CTRL_C_IN_A_CALLBACK], capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL, cwd=Path(__file__).resolve().parents[1],
                          env=dict(os.environ, PYTHONPATH=str(Path(__file__).resolve().parents[1])))
    assert done.stdout.splitlines()[-1:] == ["stopped 0 True"], (done.stdout, done.stderr)
    assert "Exception ignored" not in done.stderr and "Traceback" not in done.stderr, done.stderr
