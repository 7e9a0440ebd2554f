"""Flight, commands and telemetry of the simulated vehicle over real MAVLink."""

from __future__ import annotations

import math
import time

import pytest

from sitl_fixtures import SimVehicle, geo
from sitl_fixtures.gcs import Gcs, waypoint

pytestmark = pytest.mark.slow  # whole flights on the simulated vehicle: end to end

HOME = (-35.363261, 149.165230, 584.0)
ACCEPTED, TEMP_REJECTED, FAILED = 0, 1, 4
ARM, SET_MODE, TAKEOFF, MISSION_START = 400, 176, 22, 300
POS_MASK, VEL_MASK = 0x0DF8, 0x0DC7


def wp(seq: int, n: float, e: float, alt: float, **kw) -> dict:
    lat, lon, _ = geo.ned_to_global(HOME, n, e, 0.0)
    return waypoint(seq, lat, lon, alt, **kw)


def _dist_to_polyline(p, pts) -> float:
    best = math.inf
    for a, b in zip(pts, pts[1:]):
        ab = [b[i] - a[i] for i in range(3)]
        ap = [p[i] - a[i] for i in range(3)]
        L2 = sum(c * c for c in ab) or 1e-12
        t = max(0.0, min(1.0, sum(ab[i] * ap[i] for i in range(3)) / L2))
        q = [a[i] + t * ab[i] for i in range(3)]
        best = min(best, math.dist(p, q))
    return best


@pytest.mark.parametrize("flavour", ["ardupilot", "px4"])
def test_auto_mission_flies_clear_of_obstacle(flavour: str) -> None:
    # A dog-leg around a 10 m-radius cylinder obstacle at (40, 40), 0..100 m tall.
    legs = [(0, 0, 10), (60, 0, 10), (60, 70, 15), (0, 70, 15)]
    obstacle, radius = (40.0, 40.0), 10.0
    items = [wp(0, 0, 0, 0), wp(1, 0, 0, 10, command=22)]
    items += [wp(i + 2, n, e, alt, param2=2.0) for i, (n, e, alt) in enumerate(legs[1:])]
    items += [wp(len(items), 0, 70, 0, command=21)]
    if flavour == "px4":
        items = [dict(it, seq=it["seq"] - 1) for it in items[1:]]
    with SimVehicle(flavour, speedup=20) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(items).type == 0
        if flavour == "ardupilot":
            assert g.command(SET_MODE, 1, 4) == ACCEPTED
            assert g.command(ARM, 1) == ACCEPTED
            assert g.command(MISSION_START) == ACCEPTED
            assert sim.mode_name == "AUTO"
        else:
            assert g.command(ARM, 1) == ACCEPTED
            assert g.command(SET_MODE, 1, 4, 4) == ACCEPTED
            assert sim.mode_name == "MISSION"
        reached = [g.recv("MISSION_ITEM_REACHED", 15.0) for _ in range(len(items) - (1 if flavour == "ardupilot" else 0))]
        assert all(r is not None for r in reached), sim.reached
        first = 1 if flavour == "ardupilot" else 0
        assert [r.seq for r in reached] == list(range(first, len(items))) == sim.reached
        assert sim.wait_until(lambda s: not s.armed, 10.0)
        track = sim.track
        dts = [b[0] - a[0] for a, b in zip(track, track[1:])]
        assert max(dts) <= 0.1 + 1e-9  # >= 10 Hz sim time
        ned_legs = [(n, e, -alt) for n, e, alt in legs] + [(0, 70, 0)]
        for _, n, e, d in track:
            assert math.hypot(n - obstacle[0], e - obstacle[1]) > radius + 2.0
            if -d > 1.0:
                # corners are cut or overshot by about the acceptance radius (2 m) + braking
                assert _dist_to_polyline((n, e, d), [(0, 0, 0)] + ned_legs) < 4.0
        speeds = [math.dist(a[1:], b[1:]) / (b[0] - a[0]) for a, b in zip(track, track[1:])]
        assert max(speeds) <= 12.0 + 1e-6
        assert "Mission: 2 WP" in sim.statustexts or flavour == "px4"


def test_arm_delay_and_result_codes() -> None:
    for flavour, refused in (("ardupilot", FAILED), ("px4", TEMP_REJECTED)):
        with SimVehicle(flavour, speedup=10, arm_delay_s=5.0) as sim, Gcs(sim.port) as g:
            g.hello()
            if flavour == "ardupilot":
                assert g.command(SET_MODE, 1, 4) == ACCEPTED
            assert g.command(ARM, 1) == refused
            assert any("PreArm" in t or "Arming denied" in t for t in sim.statustexts)
            assert sim.wait_until(lambda s: s.sim_time_s > 5.2, 3.0)
            assert g.command(ARM, 1) == ACCEPTED
            hb = g.recv("HEARTBEAT", 2.0, cond=lambda m: m.base_mode & 128)
            assert hb is not None and sim.armed
            assert g.command(ARM, 0) == ACCEPTED and not sim.armed


def test_ardupilot_modes_and_auto_rules() -> None:
    with SimVehicle("ardupilot", speedup=10) as sim, Gcs(sim.port) as g:
        g.hello()
        for number, name in ((4, "GUIDED"), (5, "LOITER"), (6, "RTL"), (9, "LAND"), (3, "AUTO")):
            if name == "AUTO":
                assert g.upload([wp(0, 0, 0, 0), wp(1, 10, 0, 10)]).type == 0
            assert g.command(SET_MODE, 1, number) == ACCEPTED, name
            hb = g.recv("HEARTBEAT", 2.0, cond=lambda m, n=number: m.custom_mode == n)
            assert hb is not None and sim.mode_name == name
        assert g.command(ARM, 1) == FAILED  # AUTO is not armable
        assert "Arm: Mode not armable" in sim.statustexts
        assert g.command(SET_MODE, 1, 99) == FAILED
        assert g.command(SET_MODE, 1, 4) == ACCEPTED and g.command(ARM, 1) == ACCEPTED
        # AUTO on the ground without a NAV_TAKEOFF first is refused
        assert g.command(MISSION_START) == FAILED
        assert "Auto: Missing Takeoff Cmd" in sim.statustexts
        assert g.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == ACCEPTED
        assert sim.wait_until(lambda s: s.position_ned()[2] < -9.5, 5.0)
        assert g.command(ARM, 0) == FAILED  # no disarm in flight
        assert g.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 10) == FAILED  # already flying


def _stream(g: Gcs, n: int, period_s: float, frame: int, mask: int, x=0.0, y=0.0, z=0.0,
            vx=0.0, vy=0.0, vz=0.0) -> None:
    for _ in range(n):
        g.mav.set_position_target_local_ned_send(0, 1, 1, frame, mask, x, y, z, vx, vy, vz,
                                                 0, 0, 0, 0, 0)
        time.sleep(period_s)


def test_ardupilot_guided_position_velocity_and_timeout() -> None:
    with SimVehicle("ardupilot", speedup=5) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.command(SET_MODE, 1, 4) == ACCEPTED and g.command(ARM, 1) == ACCEPTED
        _stream(g, 3, 0.05, 1, POS_MASK, 20.0, 10.0, -10.0)
        assert sim.wait_until(lambda s: s.sim_time_s > 3, 2.0)
        assert sim.position_ned() == pytest.approx((0, 0, 0), abs=0.01)  # not before takeoff
        assert g.command(TAKEOFF, 0, 0, 0, 0, 0, 0, 5) == ACCEPTED
        assert sim.wait_until(lambda s: s.position_ned()[2] < -4.7, 5.0)
        _stream(g, 1, 0.0, 1, POS_MASK, 20.0, 10.0, -10.0)
        assert sim.wait_until(lambda s: math.dist(s.position_ned(), (20, 10, -10)) < 1.0, 8.0)
        # velocity target, then silence: it stops within GUID_TIMEOUT (3 s wall) + braking
        _stream(g, 1, 0.0, 1, VEL_MASK, vx=2.0)
        assert sim.wait_until(lambda s: s.velocity_ned()[0] > 1.5, 2.0)
        assert sim.wait_until(lambda s: abs(s.velocity_ned()[0]) < 0.1, 6.0)
        ((name, fired, since),) = sim.timer_events
        assert name == "guided_velocity_timeout" and 3.0 < fired - since < 3.5  # GUID_TIMEOUT
        # global position target, relative altitude
        lat, lon, _ = geo.ned_to_global(HOME, -10.0, 5.0, 0.0)
        g.mav.set_position_target_global_int_send(0, 1, 1, 6, POS_MASK, round(lat * 1e7),
                                                  round(lon * 1e7), 12.0, 0, 0, 0, 0, 0, 0, 0, 0)
        assert sim.wait_until(lambda s: math.dist(s.position_ned(), (-10, 5, -12)) < 1.0, 10.0)


def test_px4_offboard_needs_stream_and_drops_out() -> None:
    with SimVehicle("px4", speedup=5) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.command(ARM, 1) == ACCEPTED
        assert g.command(SET_MODE, 1, 6) == TEMP_REJECTED  # no setpoints yet
        _stream(g, 6, 0.1, 1, POS_MASK, 0.0, 0.0, -5.0)
        assert g.command(SET_MODE, 1, 6) == ACCEPTED and sim.mode_name == "OFFBOARD"
        deadline = time.monotonic() + 6
        while time.monotonic() < deadline and sim.position_ned()[2] > -4.5:
            _stream(g, 1, 0.1, 1, POS_MASK, 0.0, 0.0, -5.0)
        assert sim.position_ned()[2] < -4.5
        assert sim.wait_until(lambda s: s.mode_name == "LOITER", 3.0)
        ((name, fired, since),) = sim.timer_events
        assert name == "offboard_lost" and 1.0 < fired - since < 1.5  # COM_OF_LOSS_T
        assert g.recv("HEARTBEAT", 2.0, cond=lambda m: (m.custom_mode >> 16) & 0xFF == 4) is not None


def test_px4_takeoff_param7_is_amsl_and_rtl_lands() -> None:
    with SimVehicle("px4", speedup=20) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.command(ARM, 1) == ACCEPTED
        assert g.command(TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 8.0) == ACCEPTED
        assert sim.wait_until(lambda s: s.mode_name == "LOITER" and s.position_ned()[2] < -7.5, 5.0)
        assert g.command(20) == ACCEPTED and sim.mode_name == "RTL"
        assert sim.wait_until(lambda s: not s.armed, 10.0)


def test_telemetry_rates_and_content() -> None:
    with SimVehicle("ardupilot", speedup=10) as sim, Gcs(sim.port) as g:
        g.hello()
        msgs = g.collect(["HEARTBEAT", "GLOBAL_POSITION_INT", "LOCAL_POSITION_NED", "SYS_STATUS",
                          "HOME_POSITION", "MISSION_CURRENT"], 2.2)
        kinds = [m.get_type() for m in msgs]
        assert 2 <= kinds.count("HEARTBEAT") <= 3  # 1 Hz wall, whatever the speedup
        assert kinds.count("GLOBAL_POSITION_INT") >= 8
        for k in ("SYS_STATUS", "HOME_POSITION", "MISSION_CURRENT", "LOCAL_POSITION_NED"):
            assert k in kinds
        home = next(m for m in msgs if m.get_type() == "HOME_POSITION")
        assert (home.latitude, home.longitude, home.altitude) == (-353632610, 1491652300, 584000)
        gp = next(m for m in msgs if m.get_type() == "GLOBAL_POSITION_INT")
        assert (gp.lat, gp.lon, gp.relative_alt) == (-353632610, 1491652300, 0)


def test_px4_offboard_global_velocity_target() -> None:
    with SimVehicle("px4", speedup=5) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.command(ARM, 1) == ACCEPTED
        assert g.command(TAKEOFF, 0, 0, 0, math.nan, math.nan, math.nan, HOME[2] + 5.0) == ACCEPTED
        assert sim.wait_until(lambda s: s.mode_name == "LOITER", 5.0)

        def send() -> None:
            g.mav.set_position_target_global_int_send(0, 1, 1, 6, VEL_MASK, 0, 0, 0,
                                                      0.0, 3.0, 0.0, 0, 0, 0, 0, 0)

        for _ in range(3):
            send()
            time.sleep(0.1)
        assert g.command(SET_MODE, 1, 6) == ACCEPTED
        deadline = time.monotonic() + 5
        while time.monotonic() < deadline and sim.velocity_ned()[1] < 2.9:
            send()
            time.sleep(0.1)
        vn, ve, vd = sim.velocity_ned()
        assert ve == pytest.approx(3.0, abs=0.1) and abs(vn) < 0.1 and abs(vd) < 0.1


def test_do_jump_repeats_and_auto_disarm_without_takeoff() -> None:
    items = [wp(0, 0, 0, 0), wp(1, 0, 0, 5, command=22), wp(2, 10, 0, 5), wp(3, 10, 10, 5),
             waypoint(4, 0, 0, 0, command=177, frame=2, param1=2, param2=1),  # jump to 2, once
             wp(5, 0, 0, 5, command=21)]
    with SimVehicle("ardupilot", speedup=20) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(items).type == 0
        assert g.command(SET_MODE, 1, 4) == ACCEPTED and g.command(ARM, 1) == ACCEPTED
        assert g.command(MISSION_START) == ACCEPTED
        assert sim.wait_until(lambda s: not s.armed, 15.0)
        assert sim.reached == [1, 2, 3, 2, 3, 5]
    # armed on the ground without taking off: disarmed after 10 protocol seconds
    for flavour in ("ardupilot", "px4"):
        with SimVehicle(flavour, protocol_speedup=10) as sim, Gcs(sim.port) as g:
            g.hello()
            if flavour == "ardupilot":
                assert g.command(SET_MODE, 1, 4) == ACCEPTED
            assert g.command(ARM, 1) == ACCEPTED
            assert sim.wait_until(lambda s: not s.armed, 4.0)
            ((name, fired, since),) = sim.timer_events
            assert name == "preflight_disarm" and 10.0 < fired - since < 12.0


def test_px4_mission_from_the_ground_climbs_vertically_first() -> None:
    items = [wp(0, 40, 0, 20), wp(1, 40, 30, 20)]
    with SimVehicle("px4", speedup=20) as sim, Gcs(sim.port) as g:
        g.hello()
        assert g.upload(items).type == 0
        assert g.command(ARM, 1) == ACCEPTED and g.command(SET_MODE, 1, 4, 4) == ACCEPTED
        assert sim.wait_until(lambda s: s.reached == [0, 1], 15.0)
        for _, n, e, d in sim.track:
            if -d < 19.0 and math.hypot(n, e) < 1.0:
                continue  # the climb over home
            assert -d > 18.5 or math.hypot(n - 40, e) < 3 or math.hypot(n - 40, e - 30) < 3
