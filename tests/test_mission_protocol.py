"""Upload, download, clear against the simulated vehicle over real UDP, both flavours.

Invariant everywhere: after a successful upload the vehicle holds exactly what
was sent (verify() finds nothing); after a failure the error is clear, arrives
within its budget, and a read-back tells what the vehicle holds.
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import replace

import pytest

from mbpf_uav.errors import ConnectError, MissionCancelled, MissionRejected, MissionTimeout
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mavlink import mission_protocol as mp
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.verify import matching_prefix, verify

sitl = pytest.importorskip("sitl_fixtures")
SimVehicle, FaultProxy = sitl.SimVehicle, sitl.FaultProxy

FLAVOURS = ("ardupilot", "px4")
LAT0, LON0 = -353632610, 1491652300


def mission(n: int, autopilot: str) -> list[MissionItemInt]:
    """n items: (home,) takeoff, waypoints, RTL; seq 0..n-1."""
    body: list[MissionItemInt] = []
    if autopilot == "ardupilot":
        body.append(MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT,
                                   x=LAT0, y=LON0, z=584.0))
    body.append(MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF,
                               x=LAT0, y=LON0, z=10.0, param4=math.nan))
    while len(body) < max(n - 1, 1):
        k = len(body)
        body.append(MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT,
                                   x=LAT0 + 37 * k, y=LON0 + 53 * k, z=10.0 + 0.137 * (k % 50),
                                   param1=float(k % 3), param2=1.5))
    if len(body) < n:
        body.append(MissionItemInt(seq=0, frame=Frame.MISSION, command=Cmd.NAV_RETURN_TO_LAUNCH))
    return [replace(it, seq=i, current=int(i == 0)) for i, it in enumerate(body[:n])]


def fence() -> list[MissionItemInt]:
    pts = [(0, 0), (0, 3000), (3000, 3000), (3000, 0)]
    poly = [MissionItemInt(seq=i, frame=Frame.GLOBAL_INT, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                           param1=4.0, x=LAT0 + a, y=LON0 + b, mission_type=MissionType.FENCE)
            for i, (a, b) in enumerate(pts)]
    circle = MissionItemInt(seq=4, frame=Frame.GLOBAL_INT, command=Cmd.NAV_FENCE_CIRCLE_EXCLUSION,
                            param1=5.0, x=LAT0 + 1500, y=LON0 + 1500, mission_type=MissionType.FENCE)
    return [*poly, circle]


def rally() -> list[MissionItemInt]:
    return [MissionItemInt(seq=i, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_RALLY_POINT,
                           x=LAT0 + 500 * i, y=LON0 - 300 * i, z=15.0, mission_type=MissionType.RALLY)
            for i in range(3)]


def url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def roundtrip(link, items, autopilot):
    report = mp.upload(link, items)
    held = mp.download(link, int(items[0].mission_type))
    assert verify(items, held, autopilot) == [], "the vehicle must hold exactly what was sent"
    return report, held


@pytest.mark.parametrize("autopilot", FLAVOURS)
@pytest.mark.parametrize("n", [1, 100, 700])
def test_upload_download_verify(autopilot, n):
    with SimVehicle(autopilot=autopilot, port=0, max_items=1000) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        assert link.autopilot == autopilot
        items = mission(n, autopilot)
        report, held = roundtrip(link, items, autopilot)
        assert report.ack_received and report.count == n
        assert len(sim.stored_items(mission_type=0)) == n


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_fence_and_rally(autopilot):
    with SimVehicle(autopilot=autopilot, port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        for items in (mission(10, autopilot), fence(), rally()):
            roundtrip(link, items, autopilot)
        assert len(sim.stored_items(mission_type=1)) == 5
        assert len(sim.stored_items(mission_type=2)) == 3
        mp.clear(link, MissionType.FENCE)
        assert mp.download(link, MissionType.FENCE) == []
        assert len(mp.download(link, MissionType.RALLY)) == 3  # clearing one type keeps the others


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_clear_and_empty_upload(autopilot):
    with SimVehicle(autopilot=autopilot, port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        roundtrip(link, mission(20, autopilot), autopilot)
        mp.clear(link, MissionType.MISSION)
        held = mp.download(link, MissionType.MISSION)
        assert len(held) == (1 if autopilot == "ardupilot" else 0)  # ArduPilot keeps home
        assert mp.upload(link, [], MissionType.MISSION).ack_received


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_rejection_at_item_k_names_result_and_item(autopilot):
    k = 12
    with SimVehicle(autopilot=autopilot, port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        old = mission(30, autopilot)
        roundtrip(link, old, autopilot)
        new = [replace(it, z=it.z + 1.0) if it.command == Cmd.NAV_WAYPOINT else it
               for it in mission(40, autopilot)]
        if autopilot == "ardupilot":
            new[k] = replace(new[k], z=math.inf)  # ArduPilot: INVALID_PARAM7
            expected = "MAV_MISSION_INVALID_PARAM7 at item 12 (NAV_WAYPOINT)"
        else:
            new[k] = replace(new[k], frame=Frame.LOCAL_NED)  # PX4: UNSUPPORTED_FRAME
            expected = "MAV_MISSION_UNSUPPORTED_FRAME at item 12 (NAV_WAYPOINT)"
        # the vehicle's answer (a timeout would raise MissionTimeout), named with its item
        with pytest.raises(MissionRejected, match=expected.replace("(", r"\(").replace(")", r"\)")):
            mp.upload(link, new)
        held = mp.download(link, MissionType.MISSION)
        if autopilot == "ardupilot":  # not atomic: a mix of the new prefix (and nothing old here)
            assert matching_prefix(new, held, autopilot) == k
        else:  # PX4 keeps the old plan
            assert verify(old, held, autopilot) == []


def test_no_space_is_reported():
    with (SimVehicle(autopilot="px4", port=0, max_items=50) as sim,
          connect(url(sim.port), heartbeat_timeout_s=5) as link,
          pytest.raises(MissionRejected, match="MAV_MISSION_NO_SPACE")):
        mp.upload(link, mission(51, "px4"))


def test_silent_endpoint_fails_fast_naming_it():
    import socket

    s = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    s.bind(("127.0.0.1", 0))  # a port where nobody speaks MAVLink
    port = s.getsockname()[1]
    t0 = time.monotonic()
    with pytest.raises(ConnectError, match=f"127.0.0.1:{port}"):
        connect(url(port), heartbeat_timeout_s=1.0)
    assert time.monotonic() - t0 >= 1.0  # it waited out the heartbeat timeout it was given
    s.close()


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_vehicle_going_silent_mid_upload_times_out(autopilot):
    tuning = mp.TransferTuning(stall_timeout_s=2.0, max_retries=8)
    with SimVehicle(autopilot=autopilot, port=0) as sim, \
            FaultProxy(target_port=sim.port, loss=0.0, seed=3) as proxy, \
            connect(url(proxy.port), heartbeat_timeout_s=5) as link:
        cut = threading.Event()

        def progress(done, total):
            if done >= 30 and not cut.is_set():
                cut.set()
                proxy.cut(30.0)

        with pytest.raises(MissionTimeout, match="stopped answering"):
            mp.upload(link, mission(100, autopilot), progress=progress, tuning=tuning)
        assert proxy.stats["cut"] > 0  # the cut, not a refusal, ended it


@pytest.mark.slow
@pytest.mark.parametrize("autopilot", FLAVOURS)
@pytest.mark.parametrize(("loss", "dup", "reorder", "seed"), [(0.1, 0.05, 0.05, 11), (0.3, 0.05, 0.05, 12)])
def test_lossy_link_upload_succeeds_and_verifies(autopilot, loss, dup, reorder, seed):
    # What the README claims: at 10 % and at 30 % loss each way the upload completes and reads
    # back exactly. The proxy's faults are a function of the seed and each message (not of the
    # timing), so these seeds lose the same messages on every run.
    with SimVehicle(autopilot=autopilot, port=0) as sim, \
            FaultProxy(target_port=sim.port, loss=loss, duplicate=dup, reorder=reorder, seed=seed) as proxy, \
            connect(url(proxy.port), heartbeat_timeout_s=10) as link:
        items = mission(100, autopilot)
        report = mp.upload(link, items)
        held = mp.download(link, MissionType.MISSION)
        assert verify(items, held, autopilot) == []
        assert report.items_sent > report.count  # items were lost and sent again
        assert proxy.stats["dropped"] > 0


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_second_ground_station(autopilot):
    """Another GCS on the same vehicle: its traffic is ignored; its transfer makes us 'busy'."""
    with SimVehicle(autopilot=autopilot, port=0) as sim, \
            connect(url(sim.port), sysid=255, heartbeat_timeout_s=5) as a, \
            connect(url(sim.port), sysid=254, heartbeat_timeout_s=5) as b:
        roundtrip(a, mission(50, autopilot), autopilot)  # b is heartbeating meanwhile
        assert len(mp.download(b, MissionType.MISSION)) == 50
        # b starts a transfer and walks away; a is told the vehicle is busy
        b.send("mission_count", b.target_system, b.target_component, 10, 0)
        t0 = time.monotonic()
        with pytest.raises(MissionRejected, match="busy"):
            mp.upload(a, mission(5, autopilot), tuning=mp.TransferTuning(busy_wait_s=0.5, busy_backoff_s=0.3))
        assert time.monotonic() - t0 >= 0.5  # it retried for the busy wait it was given


def test_signing_refuses_unsigned_and_accepts_signed(tmp_path):
    from mbpf_uav.mavlink.signing import SigningConfig

    key = bytes(range(1, 33))
    with SimVehicle(autopilot="ardupilot", port=0, signing_key=key) as sim:
        with pytest.raises(ConnectError, match="signs its messages .* we have no key"):
            connect(url(sim.port), heartbeat_timeout_s=5)  # named at once, not a timeout later
        assert sim.rejected_unsigned > 0
        cfg = SigningConfig(key=key, link_id=1, state_dir=tmp_path)
        with connect(url(sim.port), signing=cfg, heartbeat_timeout_s=5) as signed:
            roundtrip(signed, mission(20, "ardupilot"), "ardupilot")
        first = (tmp_path / next(p.name for p in tmp_path.iterdir())).read_text()
        with connect(url(sim.port), signing=cfg, heartbeat_timeout_s=5) as again:
            roundtrip(again, mission(5, "ardupilot"), "ardupilot")
        assert int((tmp_path / next(p.name for p in tmp_path.iterdir())).read_text()) > int(first)
        wrong = SigningConfig(key=bytes(32), state_dir=tmp_path)
        with pytest.raises(ConnectError, match="another key than ours"):
            connect(url(sim.port), signing=wrong, heartbeat_timeout_s=1.0)


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_ctrl_c_mid_upload_cancels_cleanly(autopilot):
    # protocol_speedup=8: ArduPilot's 8 s upload timeout, which the read-back waits out, is 1 wall s
    with SimVehicle(autopilot=autopilot, port=0, protocol_speedup=8) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        old = mission(20, autopilot)
        roundtrip(link, old, autopilot)

        def progress(done, total):
            if done == 40:
                raise KeyboardInterrupt

        with pytest.raises(MissionCancelled, match="cancelled"):
            mp.upload(link, mission(100, autopilot), progress=progress)
        held = mp.download(link, MissionType.MISSION)
        if autopilot == "px4":  # atomic: the old plan stays
            assert verify(old, held, autopilot) == []
        else:  # ArduPilot truncated and wrote what arrived: the new prefix
            assert matching_prefix(mission(100, autopilot), held, autopilot) >= 40
        # ArduPilot ignores the cancel and serves no read-back until its own upload timeout
        # ended the interrupted transfer (8 s on its clock); PX4 ends it on the cancel
        timeouts = [fired - since for name, fired, since in sim.timer_events if name == "mission_upload_timeout"]
        if autopilot == "ardupilot":
            assert len(timeouts) == 1 and timeouts[0] >= 8.0
        else:
            assert timeouts == []
        # and a new upload goes through
        roundtrip(link, mission(10, autopilot), autopilot)


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_mavsdk_backend_same_records_same_verification(autopilot):
    from mbpf_uav.mavlink import mavsdk_backend as mb

    with SimVehicle(autopilot=autopilot, port=0) as sim, \
            mb.connect(url(sim.port), heartbeat_timeout_s=10) as link:
        assert link.autopilot == autopilot
        for items in (mission(100, autopilot), fence(), rally()):
            mb.upload(link, items)
            held = mb.download(link, int(items[0].mission_type))
            assert verify(items, held, autopilot) == []
        ours = sim.stored_items(mission_type=0)
        assert len(ours) == 100


MISSION_ACK_ID = 47


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_lost_final_ack_still_ends_in_a_verified_upload(autopilot):
    # The vehicle took every item but its ACCEPTED never arrives: we resend the last item,
    # which ArduPilot (no upload open any more) answers with ERROR and PX4 ignores.
    with SimVehicle(autopilot=autopilot, port=0) as sim, \
            FaultProxy(target_port=sim.port, seed=5) as proxy, \
            connect(url(proxy.port), heartbeat_timeout_s=5) as link:
        items = mission(30, autopilot)
        proxy.drop_next("down", MISSION_ACK_ID)
        report = mp.upload(link, items)
        assert not report.ack_received and proxy.stats["dropped"] == 1
        assert verify(items, mp.download(link, MissionType.MISSION), autopilot) == []


def test_stale_refusal_during_a_download_is_not_the_downloads_end():
    # A stray item (a late duplicate of an upload that is over) makes ArduPilot answer ERROR;
    # arriving in the middle of a download, that ERROR is about nothing the download asked.
    with SimVehicle(autopilot="ardupilot", port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        items = mission(60, "ardupilot")
        roundtrip(link, items, "ardupilot")
        stray = items[5]

        def progress(done, total):
            if done == 10:
                link.send("mission_item_int", link.target_system, link.target_component, stray.seq,
                          int(stray.frame), int(stray.command), 0, 1, stray.param1, stray.param2,
                          stray.param3, stray.param4, stray.x, stray.y, stray.z, 0)

        assert verify(items, mp.download(link, MissionType.MISSION, progress=progress), "ardupilot") == []


def test_mavsdk_backend_honours_target_system():
    from mbpf_uav.mavlink import mavsdk_backend as mb
    from sitl_fixtures.config import SimConfig

    with SimVehicle(config=SimConfig(autopilot="px4", port=0, system_id=3)) as sim:
        with mb.connect(url(sim.port), heartbeat_timeout_s=10, target_system=3) as link:
            assert link.target_system == 3
        with pytest.raises(ConnectError, match=r"no heartbeat from system 7 .*heard system 3"):
            mb.connect(url(sim.port), heartbeat_timeout_s=1.5, target_system=7)


# ---- a stale ACK never fails a download; what the vehicle holds after a failed upload ----


def _vehicle_ack(link, code: int, mission_type: int = 0) -> bytes:
    """A MISSION_ACK as the vehicle (its system/component ids) would send it to us."""
    from pymavlink.dialects.v20 import common

    mav = common.MAVLink(None, srcSystem=link.target_system, srcComponent=link.target_component)
    return mav.mission_ack_encode(link.sysid, link.compid, code, mission_type).pack(mav)


@contextmanager
def _ack_before_first(link, request: str, code: int, *, lose_request: bool = False) -> Iterator[list[str]]:
    """A vehicle MISSION_ACK with ``code`` reaches us just before our first ``request`` goes out
    (and that request is lost on the way when ``lose_request``). Yields the list of requests it met."""
    import socket

    ours = link._conn.port.getsockname()  # noqa: SLF001  (where the vehicle's answers come to)
    raw = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    real_send = link.send
    met: list[str] = []

    def send(name, *fields):
        if name == request and not met:
            raw.sendto(_vehicle_ack(link, code), ours)  # on the wire before our request
            met.append(name)
            if lose_request:
                return
        real_send(name, *fields)

    link.send = send
    try:
        yield met
    finally:
        link.send = real_send
        raw.close()


@pytest.mark.parametrize("autopilot", FLAVOURS)
@pytest.mark.parametrize("code", [mp.MAV_MISSION_OPERATION_CANCELLED, 4])  # and NO_SPACE
def test_stale_ack_reaching_the_download_request_never_fails_it(autopilot, code):
    # ArduPilot's 8 s upload timeout fires after we gave up and sends OPERATION_CANCELLED;
    # a NO_SPACE answers a MISSION_COUNT. Injected so that it is the first thing the
    # download's MISSION_REQUEST_LIST meets, it is stale: the download goes on.
    with SimVehicle(autopilot=autopilot, port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        items = mission(30, autopilot)
        mp.upload(link, items)
        with _ack_before_first(link, "mission_request_list", code) as injected:
            held = mp.download(link, MissionType.MISSION)
        assert injected and verify(items, held, autopilot) == []


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_a_stale_accepted_never_makes_a_clear_look_done(autopilot):
    # A late ACCEPTED of the transfer before (PX4 answers a resent last item with its final ACK
    # again) is met by the clear; the clear itself is lost on the way. Taking that ACK as the
    # answer would report an empty vehicle that still holds the mission (seen on the real PX4).
    with SimVehicle(autopilot=autopilot, port=0) as sim, connect(url(sim.port), heartbeat_timeout_s=5) as link:
        items = mission(12, autopilot)
        mp.upload(link, items)
        # the stale ACK arrives, and the clear it meets never reaches the vehicle
        with _ack_before_first(link, "mission_clear_all", mp.MAV_MISSION_ACCEPTED, lose_request=True) as dropped:
            mp.clear(link, MissionType.MISSION)
        keeps = 1 if autopilot == "ardupilot" else 0  # ArduPilot's home at seq 0
        assert dropped and len(sim.stored_items(mission_type=0)) <= keeps


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_a_refusal_that_answers_the_fresh_request_too_still_fails_the_download(autopilot):
    # The filter must not swallow real refusals: a mission type the vehicle does not hold
    # (3) is refused UNSUPPORTED in answer to every request.
    with (SimVehicle(autopilot=autopilot, port=0) as sim,
          connect(url(sim.port), heartbeat_timeout_s=5) as link,
          pytest.raises(MissionRejected, match="MAV_MISSION_UNSUPPORTED to the 3 download")):
        mp.download(link, 3)


def _session(link, upload=mp.upload):
    from mbpf_uav.mavlink.session import Session

    return Session(link=link, backend="pymavlink", upload=upload, download=mp.download, clear=mp.clear)


def _interrupting_upload(at: int):
    def upload(link, items, mtype, progress=None):
        def stop(done, total):
            if done >= at:
                raise KeyboardInterrupt

        return mp.upload(link, items, mtype, progress=stop)

    return upload


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_ctrl_c_report_says_what_a_download_shows(autopilot):
    from mbpf_uav.items import MissionLists
    from mbpf_uav.mavlink.session import deliver

    # protocol_speedup=8: ArduPilot's 8 s upload timeout, which the read-back waits out, is 1 wall s
    with SimVehicle(autopilot=autopilot, port=0, max_items=1000, protocol_speedup=8) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        old = mission(20, autopilot)
        roundtrip(link, old, autopilot)
        new = mission(600, autopilot)
        with pytest.raises(MissionCancelled) as info:
            deliver(_session(link, _interrupting_upload(140)), MissionLists(mission=tuple(new), autopilot=autopilot))
        text = str(info.value)
        held = mp.download(link, MissionType.MISSION)
        if autopilot == "px4":  # atomic: the previous plan stays
            assert verify(old, held, autopilot) == []
            assert "still holds its previous mission (20 items) unchanged" in text, text
        else:  # every item present (after home) is the new mission's, in order
            body = len(held) - 1
            assert body >= 139 and matching_prefix(new, held, autopilot) == len(held)
            assert (f"holds {body} mission items (plus its home at seq 0): all {body} are the first {body}"
                    f" of the new mission and the other {599 - body} of its 599 are missing") in text, text
            assert "mix" not in text and "the rest are not" not in text


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_no_space_report_says_the_previous_mission_is_unchanged(autopilot):
    from mbpf_uav.items import MissionLists
    from mbpf_uav.mavlink.session import deliver

    with SimVehicle(autopilot=autopilot, port=0, max_items=50) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        old = mission(20, autopilot)
        roundtrip(link, old, autopilot)
        with pytest.raises(MissionRejected, match="NO_SPACE") as info:
            deliver(_session(link), MissionLists(mission=tuple(mission(60, autopilot)), autopilot=autopilot))
        n = 19 if autopilot == "ardupilot" else 20
        assert verify(old, mp.download(link, MissionType.MISSION), autopilot) == []
        assert f"still holds its previous mission ({n} items" in str(info.value)
        assert "mix" not in str(info.value) and "download" in str(info.value)


def _items(n, autopilot, dz=0.0):
    return [replace(it, z=it.z + dz) if it.command == Cmd.NAV_WAYPOINT and it.seq else it
            for it in mission(n, autopilot)]


@pytest.mark.parametrize(
    ("held_n", "before_n", "dz_tail", "expected"),
    [
        (1, 20, None, "holds no mission items (plus its home at seq 0): it has no mission now"),
        (20, 20, None, "still holds its previous mission (19 items (plus its home at seq 0)) unchanged"),
        (30, 20, None, "the new mission complete (29 items"),
        (12, 20, None, "holds 11 mission items (plus its home at seq 0): all 11 are the first 11 of the new"
                       " mission and the other 18 of its 29 are missing"),
    ],
)
def test_holdings_report_cases(held_n, before_n, dz_tail, expected):
    new = _items(30, "ardupilot")
    before = _items(before_n, "ardupilot", dz=5.0)
    held = before if held_n == before_n else new[:held_n]
    text = mp.holdings_report(new, held, "ardupilot", before=before)
    assert expected in text, text


def test_holdings_report_names_a_mix_of_new_and_old_items():
    # ArduPilot truncates to the new count and writes items as they arrive: 5 new, then old.
    new, old = _items(30, "ardupilot"), _items(40, "ardupilot", dz=5.0)
    held = new[:6] + old[6:30]
    text = mp.holdings_report(new, held, "ardupilot", before=old)
    assert "holds 29 mission items (plus its home at seq 0): items 1-5 are the first 5 of the new mission;" \
           " items 6-29 are the same items of the previous mission's 39, left in place" in text, text
    unknown = mp.holdings_report(new, held, "ardupilot")
    assert "items 6-29 are not the new mission's" in unknown, unknown
