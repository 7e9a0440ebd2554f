"""Mission protocol of the simulated vehicle, driven with plain pymavlink over UDP."""

from __future__ import annotations

import math
import time

import pytest

from sitl_fixtures import SimVehicle, geo
from sitl_fixtures.gcs import Gcs, waypoint
from sitl_fixtures.wire import (
    MISSION_ACK_OPAQUE_OFFSET,
    MISSION_COUNT_OPAQUE_OFFSET,
    MISSION_CURRENT_MISSION_ID_OFFSET,
    read_u32_extension,
)

HOME = (-35.363261, 149.165230, 584.0)
ACCEPTED, ERROR, UNSUPPORTED_FRAME, NO_SPACE = 0, 1, 2, 4
INVALID_PARAM1, INVALID_SEQUENCE, DENIED, CANCELLED = 6, 13, 14, 15


def wp(seq: int, n: float, e: float, alt: float, **kw) -> dict:
    lat, lon, _ = geo.ned_to_global(HOME, n, e, 0.0)
    return waypoint(seq, lat, lon, alt, **kw)


def plan(n_items: int = 4) -> list[dict]:
    items = [wp(0, 0, 0, 0), wp(1, 0, 0, 10, command=22)]
    items += [wp(i, 20.0 * i, 5.0 * i, 10 + i) for i in range(2, n_items)]
    return items


@pytest.fixture(params=["ardupilot", "px4"])
def flavour(request) -> str:
    return request.param


def _mine(g: Gcs):
    return lambda m: m.target_system == g.conn.source_system


def test_round_trip_matches_each_autopilot(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        hb = g.hello()
        assert hb.autopilot == (3 if flavour == "ardupilot" else 12) and hb.type == 2
        sent = plan(5)
        ack = g.upload(sent)
        assert ack is not None and ack.type == ACCEPTED
        back = g.download()
        assert back is not None and len(back) == len(sent) == len(sim.stored_items())
        for s, b in zip(sent[1:], back[1:], strict=True):
            assert (b["command"], b["x"], b["y"]) == (s["command"], s["x"], s["y"])
            assert b["z"] == pytest.approx(s["z"], abs=0.01)
        if flavour == "ardupilot":
            # seq 0 is home whatever was sent there; frames come back without _INT
            assert back[0]["frame"] == 0 and back[0]["current"] == 0
            assert (back[0]["x"], back[0]["y"]) == (round(HOME[0] * 1e7), round(HOME[1] * 1e7))
            assert back[0]["z"] == pytest.approx(HOME[2])
            assert {b["frame"] for b in back[1:]} == {3}
        else:
            assert {b["frame"] for b in back} == {6}
            assert back[0]["x"] == sent[0]["x"]
        # what the vehicle says it holds is exactly what a download returns
        assert sim.stored_items() == [
            {k: v for k, v in b.items() if k not in ("target_system", "target_component")}
            for b in back]


def test_request_message_and_opaque_id(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        g.mav.mission_count_send(1, 1, 2, 0)
        req = g.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT"], 2.0, cond=_mine(g))
        assert req is not None and req.seq == 0
        # both ask with MISSION_REQUEST first (seen on the real ones); PX4 then follows the
        # MISSION_ITEM_INT it was sent, ArduPilot keeps MISSION_REQUEST
        assert req.get_type() == "MISSION_REQUEST"
        items = plan(2)
        g.send_item(items[0])
        req = g.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT"], 2.0, cond=_mine(g))
        assert req.seq == 1
        assert req.get_type() == ("MISSION_REQUEST" if flavour == "ardupilot" else "MISSION_REQUEST_INT")
        g.send_item(items[1])
        ack = g.recv("MISSION_ACK", 2.0, cond=_mine(g))
        assert ack.type == ACCEPTED
        ack_id = read_u32_extension(ack, MISSION_ACK_OPAQUE_OFFSET)
        g.mav.mission_request_list_send(1, 1, 0)
        count = g.recv("MISSION_COUNT", 2.0, cond=_mine(g))
        count_id = read_u32_extension(count, MISSION_COUNT_OPAQUE_OFFSET)
        current = g.recv("MISSION_CURRENT", 2.0)
        current_id = read_u32_extension(current, MISSION_CURRENT_MISSION_ID_OFFSET)
        if flavour == "px4":
            assert ack_id != 0 and ack_id == count_id == current_id == sim.opaque_id(0)
        else:
            assert ack_id == count_id == current_id == 0


def test_ardupilot_truncates_on_count_and_keeps_a_mix() -> None:
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        old = plan(6)
        assert g.upload(old).type == ACCEPTED
        new = [wp(0, 0, 0, 0), wp(1, 0, 0, 30, command=22), wp(2, -40, -40, 33), wp(3, -50, 0, 34)]
        g.mav.mission_count_send(1, 1, len(new), 0)
        # truncated to 4 at once, before any item arrives
        assert sim.wait_until(lambda s: len(s.stored_items()) == 4, 2.0)
        for _ in range(2):  # answer seq 0 and 1, then walk away
            req = g.recv("MISSION_REQUEST", 2.0, cond=_mine(g))
            g.send_item(new[req.seq])
        assert sim.wait_until(lambda s: s.stored_items()[1]["z"] == 30, 2.0)
        held = sim.stored_items()
        assert [it["x"] for it in held[2:]] == [old[2]["x"], old[3]["x"]]  # old tail survives
        assert held[1]["x"] == new[1]["x"]


def test_px4_upload_is_atomic() -> None:
    with SimVehicle("px4") as sim, Gcs(sim.port) as g:
        g.hello()
        old = plan(5)
        assert g.upload(old).type == ACCEPTED
        before = sim.stored_items()
        bad = plan(4)
        bad[2] = dict(bad[2], frame=1)  # local frame: rejected mid-transfer
        ack = g.upload(bad)
        assert ack.type == UNSUPPORTED_FRAME
        assert sim.stored_items() == before


@pytest.mark.parametrize("frame", [1, 7, 8])
def test_local_frames_rejected(flavour: str, frame: int) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        items = plan(3)
        items[2] = dict(items[2], frame=frame)
        assert g.upload(items).type == UNSUPPORTED_FRAME


def test_nan_params(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        yaw_nan = plan(3)
        yaw_nan[2] = dict(yaw_nan[2], param4=math.nan)
        assert g.upload(yaw_nan).type == ACCEPTED  # yaw of a waypoint may be NaN everywhere
        hold_nan = plan(3)
        hold_nan[2] = dict(hold_nan[2], param1=math.nan)
        expected = INVALID_PARAM1 if flavour == "ardupilot" else ACCEPTED
        assert g.upload(hold_nan).type == expected


def test_item_limit_no_space(flavour: str) -> None:
    with SimVehicle(flavour, max_items=10) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(plan(11)).type == NO_SPACE
        assert g.upload(plan(10)).type == ACCEPTED
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        limit = 700 if flavour == "ardupilot" else 500
        g.mav.mission_count_send(1, 1, limit + 1, 0)
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == NO_SPACE


def _request_times(g: Gcs, duration_s: float) -> list[float]:
    times = []
    deadline = time.monotonic() + duration_s
    while time.monotonic() < deadline:
        m = g.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"],
                   deadline - time.monotonic(), cond=_mine(g))
        if m is None:
            break
        if m.get_type() == "MISSION_ACK":
            times.append(-time.monotonic())
            break
        times.append(time.monotonic())
    return times


@pytest.mark.parametrize(("flavour_", "retry_s"), [("ardupilot", 1.0), ("px4", 0.25)])
def test_rerequest_pace_is_wall_time_even_when_flight_is_fast(flavour_: str, retry_s: float) -> None:
    with SimVehicle(flavour_, speedup=20) as sim, Gcs(sim.port) as g:
        g.hello()
        g.mav.mission_count_send(1, 1, 3, 0)
        t = _request_times(g, 2.4 * retry_s + 0.3)
        assert len(t) >= 3
        # wall time: a loaded machine can only stretch the pace, never shrink it
        assert t[2] - t[0] > 2 * retry_s - 0.05, t
        # the pace itself, on the vehicle's own (protocol = wall) clock; a loaded machine can only
        # stretch it, so only the lower bound is judged
        rerequests = [e for e in sim.timer_events if e[0] == "mission_rerequest"][:2]
        assert len(rerequests) == 2
        assert all(fired - since >= retry_s for _, fired, since in rerequests), rerequests


def test_ardupilot_cancels_after_8_protocol_seconds() -> None:
    # protocol_speedup=8: the 8 s cancel takes 1 wall second here.
    with SimVehicle("ardupilot", protocol_speedup=8) as sim, Gcs(sim.port) as g:
        g.hello()
        start = time.monotonic()
        g.mav.mission_count_send(1, 1, 3, 0)
        ack = g.recv("MISSION_ACK", 3.0, cond=_mine(g))
        assert ack is not None and ack.type == CANCELLED
        assert time.monotonic() - start > 0.9  # 8 protocol s at 8x: about a wall second
        ((_, fired, since),) = [e for e in sim.timer_events if e[0] == "mission_upload_timeout"]
        assert fired - since > 8.0  # on the vehicle's clock (a loaded machine can only make it later)
        assert "Mission upload timeout" in sim.statustexts


def test_protocol_timers_can_follow_speedup() -> None:
    # protocol_speedup=None: the mission timers run at the sim's 5x. Judged without a wall-clock
    # bound: a re-request fires after the count left, so on a clock running 5x since the vehicle
    # started its protocol time is at least 5x the wall time to the count (at 1x: far less).
    with SimVehicle("px4", speedup=5, protocol_speedup=None) as sim, Gcs(sim.port) as g:
        started = time.monotonic()  # the vehicle's clocks started before this
        g.hello()
        assert sim.wait_until(lambda v: v.sim_time_s >= 2.0, 5.0)  # >= 0.4 wall s in
        sent = time.monotonic()
        g.mav.mission_count_send(1, 1, 3, 0)
        assert sim.wait_until(lambda v: sum(e[0] == "mission_rerequest" for e in v.timer_events) >= 3, 5.0)
        rerequests = [e for e in sim.timer_events if e[0] == "mission_rerequest"]
    assert all(fired - since >= 0.25 for _, fired, since in rerequests), rerequests  # PX4's 250 ms
    assert rerequests[0][1] >= 5.0 * (sent - started), (rerequests[0], sent - started)


def test_px4_gives_up_after_5_protocol_seconds() -> None:
    with SimVehicle("px4", protocol_speedup=5) as sim, Gcs(sim.port) as g:
        g.hello()
        g.mav.mission_count_send(1, 1, 3, 0)
        assert sim.wait_until(lambda s: "Operation timeout" in s.statustexts, 3.0)
        assert not sim.server.uploading
        assert g.recv("MISSION_ACK", 0.3, cond=_mine(g)) is None  # PX4 just stops


def test_second_gcs_mid_upload(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as a, Gcs(sim.port, system_id=254) as b:
        a.hello()
        b.hello()
        items = plan(4)
        a.mav.mission_count_send(1, 1, 4, 0)
        req = a.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT"], 2.0, cond=_mine(a))
        a.send_item(items[req.seq])
        b.mav.mission_count_send(1, 1, 2, 0)
        nack = b.recv("MISSION_ACK", 2.0, cond=_mine(b))
        assert nack.type == (DENIED if flavour == "ardupilot" else ERROR)
        # A's transfer goes on and completes
        deadline = time.monotonic() + 5
        ack = None
        while ack is None and time.monotonic() < deadline:
            m = a.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 2.0, cond=_mine(a))
            if m.get_type() == "MISSION_ACK":
                ack = m
            else:
                a.send_item(items[m.seq])
        assert ack.type == ACCEPTED and len(sim.stored_items()) == 4


def test_ardupilot_out_of_sequence_item_recovers() -> None:
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        items = plan(3)
        g.mav.mission_count_send(1, 1, 3, 0)
        g.recv("MISSION_REQUEST", 2.0, cond=_mine(g))
        g.send_item(items[2])  # wrong seq
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == INVALID_SEQUENCE
        ack = g.upload(items)  # same GCS restarts; or it could have just answered seq 0
        assert ack.type == ACCEPTED and len(sim.stored_items()) == 3


FENCE = [waypoint(i, HOME[0] + dlat, HOME[1] + dlon, 0.0, command=5001, frame=5, param1=4,
                  mission_type=1)
         for i, (dlat, dlon) in enumerate([(0.001, 0.001), (0.001, -0.001), (-0.001, -0.001),
                                           (-0.001, 0.001)])]
RALLY = [waypoint(0, HOME[0] + 0.0005, HOME[1], 20.0, command=5100, frame=6, mission_type=2)]


def test_fence_and_rally_over_mavlink2(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(FENCE, mission_type=1).type == ACCEPTED
        assert g.upload(RALLY, mission_type=2).type == ACCEPTED
        fence = g.download(mission_type=1)
        assert [f["x"] for f in fence] == [f["x"] for f in FENCE]
        assert {f["mission_type"] for f in fence} == {1}
        assert len(g.download(mission_type=2)) == 1
        assert len(sim.stored_items(0)) == (1 if flavour == "ardupilot" else 0)


def test_fence_over_mavlink1_lands_in_the_mission() -> None:
    # MAVLink 1 cannot carry mission_type (an extension): a fence upload becomes a mission one.
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        g.mav.send(g.mav.mission_count_encode(1, 1, 4, 1), force_mavlink1=True)
        req = g.recv("MISSION_REQUEST", 2.0, cond=_mine(g))
        assert req.mission_type == 0
        assert sim.stored_items(1) == []


def test_clear(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(plan(4)).type == ACCEPTED
        g.mav.mission_clear_all_send(1, 1, 0)
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == ACCEPTED
        assert len(sim.stored_items()) == (1 if flavour == "ardupilot" else 0)
        assert g.upload(plan(4)).type == ACCEPTED
        assert g.upload([]).type == ACCEPTED  # count 0 clears too
        assert len(g.download()) == (1 if flavour == "ardupilot" else 0)


def test_ardupilot_refuses_clear_while_mission_runs() -> None:
    with SimVehicle("ardupilot", speedup=5) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(plan(5)).type == ACCEPTED
        assert g.command(176, 1, 4) == 0 and g.command(400, 1) == 0
        assert g.command(300) == 0
        g.mav.mission_clear_all_send(1, 1, 0)
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == ERROR
        assert len(sim.stored_items()) == 5


def test_ardupilot_param_range_and_unknown_command_codes() -> None:
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        bad_lat = plan(3)
        bad_lat[2] = dict(bad_lat[2], x=95 * 10**7)
        assert g.upload(bad_lat).type == 10  # INVALID_PARAM5_X
        bad_lon = plan(3)
        bad_lon[2] = dict(bad_lon[2], y=-181 * 10**7)
        assert g.upload(bad_lon).type == 11  # INVALID_PARAM6_Y
        unknown = plan(3)
        unknown[2] = dict(unknown[2], command=31337)
        assert g.upload(unknown).type == 3  # UNSUPPORTED
        # what failed mid-way stays: home + item 1 of the last attempt
        assert len(sim.stored_items()) == 2


def test_float_mission_item_is_accepted_and_served_in_kind(flavour: str) -> None:
    with SimVehicle(flavour) as sim, Gcs(sim.port) as g:
        g.hello()
        sent = plan(4)
        assert g.upload(sent, use_int=False).type == ACCEPTED
        back = g.download(use_int=False)  # MISSION_REQUEST -> MISSION_ITEM (float degrees)
        assert back is not None and len(back) == 4
        # float32 degrees: up to ~1.7 m lost each way (why MISSION_ITEM is deprecated)
        for s, b in zip(sent[1:], back[1:], strict=True):
            assert abs(b["x"] * 1e7 - s["x"]) < 200 and abs(b["y"] * 1e7 - s["y"]) < 200


def test_px4_repeated_count_at_seq0_re_requests() -> None:
    with SimVehicle("px4") as sim, Gcs(sim.port) as g:
        g.hello()
        g.mav.mission_count_send(1, 1, 2, 0)
        assert g.recv("MISSION_REQUEST", 1.0, cond=_mine(g)).seq == 0
        g.mav.mission_count_send(1, 1, 2, 0)  # "my COUNT was lost?"
        assert g.recv("MISSION_REQUEST", 0.2, cond=_mine(g)).seq == 0
        items = plan(2)
        g.send_item(items[0])
        assert g.recv("MISSION_REQUEST_INT", 1.0, cond=_mine(g)).seq == 1
        g.mav.mission_count_send(1, 1, 2, 0)  # now mid-transfer: busy
        assert g.recv("MISSION_ACK", 1.0, cond=_mine(g)).type == ERROR


def test_px4_goes_idle_when_the_gcs_cancels_an_upload() -> None:
    """PX4 takes a non-zero MISSION_ACK from its upload partner as a cancel: the old plan
    stays and the next upload is served at once (no 'busy' until the 5 s timeout)."""
    with SimVehicle("px4") as sim, Gcs(sim.port) as g:
        g.hello()
        first = plan(4)[1:]
        assert g.upload([dict(it, seq=i) for i, it in enumerate(first)]).type == ACCEPTED
        g.conn.mav.mission_count_send(1, 1, 6, 0)
        assert g.recv("MISSION_REQUEST_INT", timeout_s=2.0, cond=_mine(g)) is not None
        g.conn.mav.mission_ack_send(1, 1, CANCELLED, 0)
        assert len(sim.stored_items()) == len(first)  # the old plan is kept
        second = plan(6)[1:]
        # within 3 s, i.e. before the vehicle's own 5 s transfer timeout could have freed it
        ack = g.upload([dict(it, seq=i) for i, it in enumerate(second)], timeout_s=3.0)
        assert ack is not None and ack.type == ACCEPTED
        assert len(sim.stored_items()) == len(second)


def _answer(g: Gcs, items: list[dict], timeout_s: float = 5.0):
    """Answer the vehicle's requests (no MISSION_COUNT sent here) until its final ACK."""
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        m = g.recv(["MISSION_REQUEST", "MISSION_REQUEST_INT", "MISSION_ACK"], 1.0, cond=_mine(g))
        if m is not None and m.get_type() == "MISSION_ACK" and m.type != INVALID_SEQUENCE:
            return m
        if m is not None and m.get_type() != "MISSION_ACK":
            g.send_item(items[m.seq])
    return None


def test_ardupilot_answers_an_item_outside_an_upload_with_error() -> None:
    """GCS_MAVLINK::handle_mission_item: `if (!prot->receiving)` -> MISSION_ACK ERROR. A GCS
    that resends its last item because the final ACK was lost hears ERROR, not silence."""
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        items = plan(3)
        assert g.upload(items).type == ACCEPTED
        g.send_item(items[2])  # as if our final ACK had been lost
        ack = g.recv("MISSION_ACK", 2.0, cond=_mine(g))
        assert ack is not None and ack.type == ERROR
        assert len(sim.stored_items()) == 3  # the mission itself is untouched
        g.send_item(dict(items[1], mission_type=1), mission_type=1)  # no fence upload either
        ack = g.recv("MISSION_ACK", 2.0, cond=_mine(g))
        assert ack is not None and (ack.type, ack.mission_type) == (ERROR, 1)


def test_ardupilot_checks_the_seq_before_the_sender() -> None:
    """MissionItemProtocol::handle_mission_item: `cmd.seq != request_i` -> INVALID_SEQUENCE
    first, then a foreign sysid -> DENIED; the owner's transfer goes on either way."""
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as a, Gcs(sim.port, system_id=254) as b:
        a.hello()
        b.hello()
        items = plan(3)
        a.mav.mission_count_send(1, 1, 3, 0)
        req = a.recv("MISSION_REQUEST", 2.0, cond=_mine(a))
        assert req is not None and req.seq == 0
        b.send_item(items[2])  # wrong seq and wrong sender
        assert b.recv("MISSION_ACK", 2.0, cond=_mine(b)).type == INVALID_SEQUENCE
        b.send_item(items[0])  # the awaited seq, wrong sender
        assert b.recv("MISSION_ACK", 2.0, cond=_mine(b)).type == DENIED
        a.send_item(items[0])
        ack = _answer(a, items)
        assert ack is not None and ack.type == ACCEPTED and len(sim.stored_items()) == 3


def test_ardupilot_read_past_the_end_recounts_then_errors() -> None:
    """MissionItemProtocol_Waypoints::get_item: a seq past the end gets MISSION_COUNT (to
    "educate the GCS on the actual size") and then MISSION_ACK ERROR."""
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(plan(3)).type == ACCEPTED
        g.mav.mission_request_int_send(1, 1, 7, 0)
        count = g.recv("MISSION_COUNT", 2.0, cond=_mine(g))
        assert count is not None and count.count == 3
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == ERROR


def test_ardupilot_refuses_clear_mid_upload_and_the_upload_goes_on() -> None:
    """MissionItemProtocol::handle_mission_clear_all: `success = success && !receiving`."""
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        items = plan(3)
        g.mav.mission_count_send(1, 1, 3, 0)
        assert g.recv("MISSION_REQUEST", 2.0, cond=_mine(g)).seq == 0
        g.mav.mission_clear_all_send(1, 1, 0)
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == ERROR
        assert sim.server.uploading
        g.send_item(items[0])
        ack = _answer(g, items)
        assert ack is not None and ack.type == ACCEPTED and len(sim.stored_items()) == 3


def test_ardupilot_last_item_unanswered_is_re_requested_then_cancelled() -> None:
    """What a GCS that stops answering after sending its last item once (MAVProxy) meets when
    that item is lost: ArduPilot re-requests it every second, cancels after 8 s without an
    item (ACK OPERATION_CANCELLED), and holds what arrived. protocol_speedup=8: ~1 wall s."""
    with SimVehicle("ardupilot", protocol_speedup=8) as sim, Gcs(sim.port) as g:
        g.hello()
        items = plan(3)
        g.mav.mission_count_send(1, 1, 3, 0)
        seen = []
        ack = None
        while ack is None:
            m = g.recv(["MISSION_REQUEST", "MISSION_ACK"], 3.0, cond=_mine(g))
            assert m is not None, seen
            if m.get_type() == "MISSION_ACK":
                ack = m
            else:
                seen.append(m.seq)
                if m.seq < 2:
                    g.send_item(items[m.seq])  # seq 2 "lost": never arrives
        assert ack.type == CANCELLED
        assert seen[:3] == [0, 1, 2] and set(seen[2:]) == {2} and len(seen) >= 4, seen
        rerequests = [e for e in sim.timer_events if e[0] == "mission_rerequest"]
        # on the vehicle's clock; a loaded machine can only stretch the pace
        assert rerequests and all(fired - since >= 1.0 for _, fired, since in rerequests)
        assert len(sim.stored_items()) == 2  # home + item 1: not what was sent


def test_ardupilot_denies_reading_a_list_while_it_is_uploaded() -> None:
    """MissionItemProtocol::handle_mission_request_list / _request_int: "someone is uploading a
    mission; reject fetching of points until done or timeout" -> DENIED, to the uploader too;
    another list type is served."""
    with SimVehicle("ardupilot") as sim, Gcs(sim.port) as g:
        g.hello()
        items = plan(3)
        g.mav.mission_count_send(1, 1, 3, 0)
        assert g.recv("MISSION_REQUEST", 2.0, cond=_mine(g)).seq == 0
        g.mav.mission_request_list_send(1, 1, 0)
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == DENIED
        g.mav.mission_request_int_send(1, 1, 0, 0)
        assert g.recv("MISSION_ACK", 2.0, cond=_mine(g)).type == DENIED
        g.mav.mission_request_list_send(1, 1, 1)  # the fence is not being uploaded
        fence_count = g.recv("MISSION_COUNT", 2.0, cond=_mine(g))
        assert fence_count is not None and fence_count.mission_type == 1
        g.send_item(items[0])
        assert _answer(g, items).type == ACCEPTED
        assert len(g.download()) == 3  # served again once the upload is done
