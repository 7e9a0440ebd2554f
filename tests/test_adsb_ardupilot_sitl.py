"""The real ArduCopter's simulated ADS-B traffic, heard and decoded by our listener.

ArduCopter's SITL simulates aircraft (``SIM_ADSB_COUNT`` of them, within
``SIM_ADSB_RADIUS`` of home at ``SIM_ADSB_ALT`` metres above mean sea level)
and feeds them to its own ADS-B receiver code (``ADSB_TYPE 1``); the
autopilot passes them on to a ground station as ADSB_VEHICLE, but only once
asked (MAV_CMD_SET_MESSAGE_INTERVAL). The vehicle here is our own (instance
13), started with those parameters as defaults of this start only.

What is checked is our decoding (``mavlink/traffic.py: report_from_adsb``):
the units (lat/lon degE7, altitude mm, speeds cm/s, heading cdeg) and the
flags, by the aircraft's own kinematics: over a run of reports at one
velocity, the straight line fitted to the positions moves as the reported
velocity says (horizontally and vertically), and every one is where the simulator keeps them (within the
radius of home). The simulator's own truth is not published on any link, so
its messages, read against each other, are the reference.
"""

from __future__ import annotations

import math
import time
from collections.abc import Iterator

import numpy as np
import pytest
import real_sitl

from mbpf_uav.geo import GeoOrigin
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.dialect import mavlink
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.traffic import (
    ADSB_INTERVAL_US,
    MAV_CMD_SET_MESSAGE_INTERVAL,
    MSG_ADSB_VEHICLE,
    VALID_ALTITUDE,
    VALID_COORDS,
    VALID_HEADING,
    VALID_VELOCITY,
    VERTICAL_VELOCITY_VALID,
    report_from_adsb,
)
from mbpf_uav.traffic import TrafficOptions, TrafficPicture

pytestmark = pytest.mark.ardupilot_sitl
INSTANCE = 13  # our own vehicle: tcp 127.0.0.1:5890
HOME = (-35.363261, 149.165230, 584.0)
RADIUS_M = 1500.0  # inside ArduCopter's own ADSB_LIST_RADIUS (2000 m), which drops what is farther
ALT_AMSL_M = 600.0
COUNT = 3
LISTEN_S = 40.0  # wall; the simulator starts 10 s after boot
MSG_SYSTEM_TIME = mavlink.MAVLINK_MSG_ID_SYSTEM_TIME  # carries the vehicle's clock, time_boot_ms


@pytest.fixture(scope="module")
def copter(tmp_path_factory: pytest.TempPathFactory) -> Iterator[real_sitl.RealSitl]:
    why = real_sitl.missing_reason("arducopter")
    if why:
        pytest.skip(why)
    deadline = time.monotonic() + 60.0
    while real_sitl.busy_port("arducopter", INSTANCE) and time.monotonic() < deadline:  # bounded wait
        time.sleep(1.0)
    sitl = real_sitl.start_arducopter(tmp_path_factory.mktemp("copter_adsb"), home=HOME, speedup=1,
                                      instance=INSTANCE,
                                      adsb={"SIM_ADSB_COUNT": COUNT, "SIM_ADSB_RADIUS": RADIUS_M,
                                            "SIM_ADSB_ALT": ALT_AMSL_M})
    try:
        yield sitl
    finally:
        sitl.stop()


def _listen(sitl) -> list[tuple[float, object]]:
    """(vehicle s, ADSB_VEHICLE) heard on the ground-station link after asking for the stream.

    The time is the vehicle's own clock (the latest ``time_boot_ms`` on the
    link): on a loaded machine the SITL runs slower than the wall clock, and
    its aircraft move on its clock.
    """
    got: list[tuple[float, object]] = []
    boot_s = math.nan
    with connect(sitl.connect, heartbeat_timeout_s=30) as link:
        send.command_long(link, command=MAV_CMD_SET_MESSAGE_INTERVAL, params=(MSG_ADSB_VEHICLE, ADSB_INTERVAL_US))
        send.command_long(link, command=MAV_CMD_SET_MESSAGE_INTERVAL, params=(MSG_SYSTEM_TIME, 100_000))
        deadline = time.monotonic() + LISTEN_S
        while time.monotonic() < deadline:  # bounded by the deadline
            msg = link.recv(0.5)
            if msg is None:
                continue
            if hasattr(msg, "time_boot_ms"):
                boot_s = msg.time_boot_ms / 1000.0
            if msg.get_type() == "ADSB_VEHICLE" and math.isfinite(boot_s):
                got.append((boot_s, msg))
    return got


def test_simulated_traffic_is_heard_and_decoded_with_the_right_units(copter):
    heard = _listen(copter)
    assert len(heard) >= 10, f"{len(heard)} ADSB_VEHICLE in {LISTEN_S:g} s"
    origin = GeoOrigin(lat_deg=HOME[0], lon_deg=HOME[1], alt_amsl_m=HOME[2])
    must = VALID_COORDS | VALID_ALTITUDE | VALID_HEADING | VALID_VELOCITY | VERTICAL_VELOCITY_VALID
    picture = TrafficPicture(options=TrafficOptions())
    by_icao: dict[int, list] = {}
    for t, msg in heard:
        assert msg.flags & must == must, msg
        rep = report_from_adsb(msg, origin, t)
        assert rep is not None and rep.icao == msg.ICAO_address
        e, n, up = rep.position_m
        speed = math.hypot(rep.velocity_m_s[0], rep.velocity_m_s[1])
        assert speed == pytest.approx(msg.hor_velocity / 100.0, abs=1e-6)
        # the simulator starts each aircraft within the radius and restarts it once it is beyond
        assert math.hypot(e, n) <= RADIUS_M + 2.0 * speed + 5.0, (rep, msg)
        assert math.isfinite(up) and up == pytest.approx(msg.altitude / 1000.0 - HOME[2], abs=1e-6)
        picture.update(rep)
        by_icao.setdefault(rep.icao, []).append(rep)
    # kinematics: the simulator moves its aircraft about once a second and the autopilot repeats its
    # list faster, so each position is taken when first heard (as TrafficPicture does). When a change
    # is first heard lags by a varying fraction of a second (the repeat period, a loaded machine), so
    # pairs of reports are noisy; a straight-line fit over a run of constant velocity is not: its
    # slope is the aircraft's velocity, whatever constant lag there is. A unit or heading error
    # (cm/s for m/s, cdeg for deg, north for east) is off by ten times the slack or more.
    runs, worst = 0, 0.0
    for reps in by_icao.values():
        fresh = [r for k, r in enumerate(reps) if k == 0 or r.position_m != reps[k - 1].position_m]
        for run in _constant_velocity_runs(fresh):
            t = np.array([r.t_s for r in run])
            if len(run) < 5 or t[-1] - t[0] < 8.0:
                continue
            v = np.array(run[0].velocity_m_s)
            fitted = np.polyfit(t - t[0], np.array([r.position_m for r in run]), 1)[0]  # slope per axis
            assert np.linalg.norm(fitted - v) <= 0.15 * np.linalg.norm(v) + 0.5, (fitted, v, len(run))
            runs, worst = runs + 1, max(worst, float(np.linalg.norm(fitted - v) / max(np.linalg.norm(v), 1e-9)))
    print(f"{runs} constant-velocity runs; worst fitted velocity off by {worst:.1%} of the reported one")
    assert runs >= 2, {k: len(v) for k, v in by_icao.items()}
    movers = picture.movers(heard[-1][0])
    assert len(movers) == len(picture.tracks) >= 1
    assert all(m.kind == "cylinder" and m.radius_m == 30.0 for m in movers)
    # a moving aircraft's track is dated when its position was first heard, not by the autopilot's repeats
    for icao, tr in picture.tracks.items():
        if not any(tr.report.velocity_m_s):
            continue  # one standing still (the simulator's point obstacles): a repeat is as good as new
        first = next(r for r in by_icao[icao] if r.position_m == tr.report.position_m)
        assert tr.report.t_s == first.t_s


def _constant_velocity_runs(reports: list) -> Iterator[list]:
    """Consecutive reports with one velocity: the simulator draws a new one when it restarts an aircraft."""
    run: list = []
    for r in reports:
        if run and np.linalg.norm(np.array(r.velocity_m_s) - np.array(run[0].velocity_m_s)) > 1e-3:
            yield run
            run = []
        run.append(r)
    if run:
        yield run
