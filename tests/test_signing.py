"""MAVLink 2 signing holds, in the simulated vehicle and in our ground station.

Real signed bytes over real loopback sockets. Where time matters, the
vehicle's UTC clock (``SimConfig.utc_clock_s``) and ours
(``SigningConfig.utc_clock_s``) are driven by the test, so nothing waits
for the 60 s window of the signing rules.
"""

from __future__ import annotations

import socket
import threading
import time

import pytest

from mbpf_uav.cli import main
from mbpf_uav.errors import ConnectError
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.signing import SigningConfig
from sitl_fixtures import SimVehicle, geo, signing, wire
from sitl_fixtures.config import SimConfig
from sitl_fixtures.gcs import Gcs, waypoint

KEY = bytes(range(32))
OTHER_KEY = bytes(range(1, 33))
HOME = (-35.363261, 149.165230, 584.0)
CMD_DO_SET_MODE = 176
GUIDED, LOITER = 4, 5


def wp(seq: int, n: float, e: float, alt: float, **kw) -> dict:
    lat, lon, _ = geo.ned_to_global(HOME, n, e, 0.0)
    return waypoint(seq, lat, lon, alt, **kw)


PLAN = [wp(0, 0, 0, 0), wp(1, 0, 0, 10, command=22)] + [wp(i, 15.0 * i, 3.0 * i, 12) for i in range(2, 10)]


class Clock:
    """UTC seconds = the real clock + an offset the test moves."""

    def __init__(self, offset_s: float = 0.0) -> None:
        self.offset_s = offset_s

    def __call__(self) -> float:
        return time.time() + self.offset_s


def signed_vehicle(clock: Clock | None = None, **kw) -> SimVehicle:
    cfg = SimConfig(signing_key=KEY, utc_clock_s=clock or time.time, **kw)
    return SimVehicle(config=cfg)


def codec(key: bytes = KEY, *, link_id: int = 0, timestamp: int | None = None,
          system_id: int = 255) -> wire.MAVLink:
    mav = wire.new_codec(system_id, 190)
    signing.enable_outgoing(mav, key, link_id=link_id)
    if timestamp is not None:
        mav.signing.timestamp = timestamp
    return mav


def set_mode(mav: wire.MAVLink, mode: int) -> bytes:
    return wire.pack(mav, mav.command_long_encode(1, 1, CMD_DO_SET_MODE, 0, 1, mode, 0, 0, 0, 0, 0))


def send_from_new_socket(packet: bytes, port: int) -> None:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.sendto(packet, ("127.0.0.1", port))


# ---- the vehicle: replays, old new streams, forgeries (issue 9 item 9) ---------
def test_a_signed_clear_replayed_from_a_new_socket_is_refused() -> None:
    with signed_vehicle() as sim, Gcs(sim.port, system_id=250, signing_key=KEY) as gcs:
        gcs.hello()
        assert gcs.upload(PLAN).type == 0 and len(sim.stored_items()) == len(PLAN)
        mav = codec()
        clear = wire.pack(mav, mav.mission_clear_all_encode(1, 1, 0))
        send_from_new_socket(clear, sim.port)
        assert sim.wait_until(lambda v: len(v.stored_items()) == 1, 2.0)  # home only
        assert gcs.upload(PLAN).type == 0 and len(sim.stored_items()) == len(PLAN)
        before = sim.rejected_unsigned
        send_from_new_socket(clear, sim.port)  # the captured bytes, from another socket
        assert sim.wait_until(lambda v: v.rejected_unsigned == before + 1, 2.0)
        assert len(sim.stored_items()) == len(PLAN)


def test_a_new_stream_more_than_a_minute_behind_the_vehicle_is_refused() -> None:
    clock = Clock()
    with signed_vehicle(clock) as sim:
        now = signing.ticks_at(clock())
        stale = codec(link_id=1, timestamp=now - signing.NEW_STREAM_WINDOW_TICKS - 100_000)
        send_from_new_socket(set_mode(stale, GUIDED), sim.port)
        assert sim.wait_until(lambda v: v.rejected_unsigned == 1, 2.0)
        assert sim.mode_name != "GUIDED" and (1, 255, 190) not in sim.signing_streams
        recent = codec(link_id=2, timestamp=now - signing.NEW_STREAM_WINDOW_TICKS + 100_000)
        send_from_new_socket(set_mode(recent, GUIDED), sim.port)
        assert sim.wait_until(lambda v: v.mode_name == "GUIDED", 2.0)
        assert sim.rejected_unsigned == 1 and (2, 255, 190) in sim.signing_streams


def test_a_forged_packet_cannot_silence_a_real_stream() -> None:
    with signed_vehicle() as sim, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        real = codec(link_id=3)
        s.sendto(set_mode(real, GUIDED), ("127.0.0.1", sim.port))
        assert sim.wait_until(lambda v: v.mode_name == "GUIDED", 2.0)
        hour = 3600 * signing.TICKS_PER_S
        forged = codec(OTHER_KEY, link_id=3, timestamp=real.signing.timestamp + hour)
        s.sendto(set_mode(forged, LOITER), ("127.0.0.1", sim.port))
        assert sim.wait_until(lambda v: v.rejected_unsigned == 1, 2.0)
        assert sim.signing_streams[(3, 255, 190)] < real.signing.timestamp
        s.sendto(set_mode(real, LOITER), ("127.0.0.1", sim.port))  # still accepted
        assert sim.wait_until(lambda v: v.mode_name == "LOITER", 2.0)
        assert sim.rejected_unsigned == 1


# ---- the vehicle's own timestamp follows the clock (issue 9 item 10) ----------
def _signed_timestamps(s: socket.socket, count: int, timeout_s: float = 15.0) -> list[int]:
    """Timestamps of the next ``count`` signed frames the vehicle sends us, in order. It returns once they are
    in: the bound is only for a vehicle gone silent (3 s once gave 39 of 40 frames under a loaded suite)."""
    out: list[int] = []
    deadline = time.monotonic() + timeout_s
    while len(out) < count and time.monotonic() < deadline:
        s.settimeout(max(0.01, deadline - time.monotonic()))
        try:
            data = s.recv(65535)
        except TimeoutError:
            break
        assert data[0] == 0xFD and data[2] & 0x01, "an unsigned frame from a signed vehicle"
        assert signing.signature_matches(KEY, data)
        out.append(signing.packet_timestamp(data))
    assert len(out) == count, f"only {len(out)} signed frames in {timeout_s} s"
    return out


def test_the_vehicle_timestamp_follows_the_clock_and_never_goes_back() -> None:
    clock = Clock(offset_s=-75.0)  # the vehicle has been up for 75 s
    with signed_vehicle(clock) as sim, socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        mav = codec(timestamp=signing.ticks_at(clock()))  # a receiver adopts a newer timestamp
        s.sendto(wire.pack(mav, mav.heartbeat_encode(6, 8, 0, 0, 0)), ("127.0.0.1", sim.port))
        first = _signed_timestamps(s, 5)
        assert abs(first[0] - signing.ticks_at(clock())) < 2 * signing.TICKS_PER_S
        clock.offset_s = 0.0  # 75 s pass
        moved_at = signing.ticks_at(clock())
        later = _signed_timestamps(s, 40)
        assert later[-1] >= moved_at, "the timestamp did not follow the clock"
        clock.offset_s = -3600.0  # the clock steps back an hour (NTP, no RTC)
        after_step = _signed_timestamps(s, 20)
        stamps = first + later + after_step
        assert all(b > a for a, b in zip(stamps, stamps[1:], strict=False)), "went back"


def test_the_right_key_connects_to_a_vehicle_up_for_75_s(tmp_path) -> None:
    clock = Clock(offset_s=-75.0)
    with signed_vehicle(clock) as sim:
        clock.offset_s = 0.0
        cfg = SigningConfig(key=KEY, state_dir=tmp_path)
        with connect(f"udpout:127.0.0.1:{sim.port}", signing=cfg, heartbeat_timeout_s=5.0) as link:
            assert link.target_system == 1
        assert sim.rejected_unsigned == 0


# ---- our ground station ---------------------------------------------------------
def test_our_timestamp_follows_our_clock_and_never_goes_back(tmp_path) -> None:
    ours = Clock()
    cfg = SigningConfig(key=KEY, link_id=9, state_dir=tmp_path, utc_clock_s=ours)
    with signed_vehicle() as sim, connect(f"udpout:127.0.0.1:{sim.port}", signing=cfg,
                                          heartbeat_timeout_s=5.0) as link:
        stream = (9, 255, 190)
        assert sim.wait_until(lambda v: stream in v.signing_streams, 2.0)
        ours.offset_s = 120.0
        ahead = signing.ticks_at(ours())
        link.send("heartbeat", 6, 8, 0, 0, 4)
        assert sim.wait_until(lambda v: v.signing_streams.get(stream, 0) >= ahead, 2.0)
        ours.offset_s = -3600.0
        last = sim.signing_streams[stream]
        link.send("command_long", 1, 1, CMD_DO_SET_MODE, 0, 1, GUIDED, 0, 0, 0, 0, 0)
        assert sim.wait_until(lambda v: v.mode_name == "GUIDED", 2.0)
        assert sim.signing_streams[stream] > last and sim.rejected_unsigned == 0


def test_we_ignore_a_forged_heartbeat_that_would_silence_the_vehicle(tmp_path) -> None:
    with signed_vehicle() as sim, connect(f"udpout:127.0.0.1:{sim.port}",
                                          signing=SigningConfig(key=KEY, state_dir=tmp_path),
                                          heartbeat_timeout_s=5.0) as link:
        # a forger on the link, posing as the vehicle with a timestamp an hour ahead
        forged = wire.new_codec(1, 1)
        signing.enable_outgoing(forged, OTHER_KEY, link_id=0)
        forged.signing.timestamp += 3600 * signing.TICKS_PER_S
        port = link._conn.port.getsockname()[1]  # noqa: SLF001  (where our link listens)
        send_from_new_socket(wire.pack(forged, forged.heartbeat_encode(2, 3, 0, 0, 4)), port)
        deadline = time.monotonic() + 3.0
        heartbeats = 0
        while heartbeats < 2 and time.monotonic() < deadline:
            msg = link.recv(0.5)
            heartbeats += msg is not None and msg.get_type() == "HEARTBEAT"
        assert heartbeats == 2, "the real vehicle's heartbeats stopped after a forgery"


# ---- a ground station that cannot verify the vehicle (issue 9 item 11) --------
@pytest.mark.parametrize("key, expected", [(None, "we have no key"),
                                           (OTHER_KEY, "another key than ours")])
def test_an_unverifiable_signed_vehicle_is_named_at_once(tmp_path, key, expected) -> None:
    cfg = None if key is None else SigningConfig(key=key, state_dir=tmp_path)
    with signed_vehicle() as sim:
        url = f"udpout:127.0.0.1:{sim.port}"
        t0 = time.monotonic()
        with pytest.raises(ConnectError) as err:
            connect(url, signing=cfg, heartbeat_timeout_s=30.0)
        # the first heartbeat settles it: the 30 s heartbeat timeout never runs out
        assert time.monotonic() - t0 < 29.0
    text = str(err.value)
    assert expected in text and "system 1" in text and url in text and "signs" in text


def test_a_vehicle_whose_signing_clock_lags_is_named(tmp_path) -> None:
    # A vehicle that streams to us before it hears us (we listen: udpin), with
    # its signing timestamp 5 minutes behind ours: MAVLink 2 refuses the stream.
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.bind(("127.0.0.1", 0))
        port = probe.getsockname()[1]
    vehicle = wire.new_codec(1, 1)
    signing.enable_outgoing(vehicle, KEY)
    vehicle.signing.timestamp -= 300 * signing.TICKS_PER_S
    stop = threading.Event()

    def stream() -> None:
        with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
            for _ in range(100):  # at most 10 s of heartbeats at 10 Hz
                s.sendto(wire.pack(vehicle, vehicle.heartbeat_encode(2, 3, 0, 0, 4)),
                         ("127.0.0.1", port))
                if stop.wait(0.1):
                    return

    sender = threading.Thread(target=stream, daemon=True)
    sender.start()
    try:
        with pytest.raises(ConnectError, match=r"system 1 at udpin:127.0.0.1:\d+ signs with our key"
                                               r" but its signing timestamp is 300 s behind ours"):
            connect(f"udpin:127.0.0.1:{port}", signing=SigningConfig(key=KEY, state_dir=tmp_path),
                    heartbeat_timeout_s=30.0)
    finally:
        stop.set()
        sender.join(5.0)


def test_the_cli_says_the_vehicle_signs_and_exits_3(capsys, monkeypatch, tmp_path) -> None:
    monkeypatch.setenv("MBPF_UAV_STATE_DIR", str(tmp_path))
    with signed_vehicle() as sim:
        url = f"udpout:127.0.0.1:{sim.port}"
        out = tmp_path / "got.plan"
        assert main(["download", "-o", str(out), "--connect", url, "--heartbeat-timeout", "30"]) == 3
        assert main(["download", "-o", str(out), "--connect", url, "--heartbeat-timeout", "30",
                     "--signing-key", OTHER_KEY.hex()]) == 3
        assert not out.exists()
    lines = [ln for ln in capsys.readouterr().err.splitlines() if ln.strip()]
    assert len(lines) == 2, lines
    assert "no key" in lines[0] and url in lines[0]
    assert "another key" in lines[1] and url in lines[1]
