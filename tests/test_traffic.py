"""Traffic: the mission's traffic: section, ADSB_VEHICLE decoding, track expiry, and the in-flight retiming."""

from __future__ import annotations

import copy

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink2

from mbpf_uav.errors import ScenarioError
from mbpf_uav.geo import GeoOrigin, enu_to_geodetic
from mbpf_uav.mavlink.traffic import report_from_adsb
from mbpf_uav.motion import CYLINDER, MovingObstacle, clearance_along
from mbpf_uav.replan import build, fast_clear, replan
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.traffic import Report, TrafficOptions, TrafficPicture
from mbpf_uav.trajectory import Limits, offboard_options, trajectory_from_path

ORIGIN = GeoOrigin(lat_deg=-35.363261, lon_deg=149.16523, alt_amsl_m=584.0)
BASE = {
    "name": "t", "home": {"lat_deg": ORIGIN.lat_deg, "lon_deg": ORIGIN.lon_deg, "alt_amsl_m": ORIGIN.alt_amsl_m},
    "start": [0, 0, 10], "goal": [100, 0, 10], "bounds": {"min": [-10, -50, 0], "max": [110, 50, 40]},
    "obstacles": [],
}
LIMITS = Limits(speed_m_s=5.0, accel_m_s2=2.0)


def _scn(**top):
    d = copy.deepcopy(BASE)
    d.update(top)
    return scenario_from_mapping(d, source="t.yaml")


# ---------------------------------------------------------------- the mission file

def test_traffic_defaults_and_overrides():
    assert _scn().traffic == TrafficOptions(radius_m=30.0, half_height_m=15.0, timeout_s=5.0, horizon_s=20.0)
    t = _scn(traffic={"radius_m": 12, "horizon_s": 30}).traffic
    assert (t.radius_m, t.half_height_m, t.timeout_s, t.horizon_s) == (12.0, 15.0, 5.0, 30.0)


@pytest.mark.parametrize(("value", "says"), [
    ({"radius": 3}, "t.yaml: traffic.radius: unknown key"),
    ({"timeout_s": 0}, "t.yaml: traffic.timeout_s: must be > 0"),
    ({"horizon_s": "long"}, "t.yaml: traffic.horizon_s: must be a number"),
    ([1, 2], "t.yaml: traffic: must be a mapping"),
])
def test_bad_traffic_section_names_the_key(value, says):
    with pytest.raises(ScenarioError) as exc:
        _scn(traffic=value)
    assert str(exc.value).startswith(says), str(exc.value)


# ---------------------------------------------------------------- ADSB_VEHICLE

def _adsb(e, n, up, *, speed=0.0, heading_deg=0.0, vz=0.0, flags=1 | 2 | 4 | 8 | 128, tslc=0, icao=0xABCDEF):
    lat, lon, _ = enu_to_geodetic(ORIGIN, np.array([[e, n, up]]))
    mav = mavlink2.MAVLink(None)
    return mav.adsb_vehicle_encode(icao, int(round(lat[0] * 1e7)), int(round(lon[0] * 1e7)), 1,
                                   int(round((ORIGIN.alt_amsl_m + up) * 1000)), int(round(heading_deg * 100)),
                                   int(round(speed * 100)), int(round(vz * 100)), b"TEST\0\0\0\0\0", 14, tslc,
                                   flags, 0)


def test_adsb_fields_decode_to_enu_position_and_velocity():
    rep = report_from_adsb(_adsb(40.0, -25.0, 30.0, speed=10.0, heading_deg=90.0, vz=-1.5, tslc=2), ORIGIN, 100.0)
    assert rep.icao == 0xABCDEF and rep.callsign == "TEST"
    assert rep.position_m == pytest.approx((40.0, -25.0, 30.0), abs=0.05)
    assert rep.velocity_m_s == pytest.approx((10.0, 0.0, -1.5), abs=1e-6)  # heading 90 deg: due east
    assert rep.t_s == 98.0  # heard tslc seconds before it was received


def test_adsb_flags_decide_which_fields_count():
    assert report_from_adsb(_adsb(1, 2, 3, flags=2 | 4 | 8), ORIGIN, 0.0) is None  # no valid coordinates
    rep = report_from_adsb(_adsb(1, 2, 3, speed=8.0, flags=1 | 2), ORIGIN, 0.0)  # no heading/velocity
    assert rep.velocity_m_s == (0.0, 0.0, 0.0)
    rep = report_from_adsb(_adsb(1, 2, 3, vz=2.0, flags=1 | 2 | 4 | 8), ORIGIN, 0.0)  # no vertical velocity
    assert rep.velocity_m_s[2] == 0.0
    rep = report_from_adsb(_adsb(1, 2, 3, flags=1), ORIGIN, 0.0)  # no altitude: any height
    picture = TrafficPicture()
    picture.update(rep)
    (m,) = picture.movers(0.0)
    assert m.half_height_m >= 1e4


def test_tracks_are_predicted_at_constant_velocity_and_expire_after_the_timeout():
    pic = TrafficPicture(options=TrafficOptions(timeout_s=5.0))
    pic.update(Report(icao=1, callsign="", position_m=(0.0, 0.0, 10.0), velocity_m_s=(2.0, 0.0, 0.0), t_s=10.0))
    (m,) = pic.movers(13.0)  # its t = 0 is 13 s: 3 s after it was heard
    assert m.kind == CYLINDER and m.radius_m == 30.0 and m.half_height_m == 15.0
    assert m.positions_at([0.0, 1.0]).tolist() == [[6.0, 0.0, 10.0], [8.0, 0.0, 10.0]]
    assert pic.expire(15.0) == [] and 1 in pic.tracks
    assert pic.expire(15.01) == [1] and not pic.tracks
    assert [text for _, text in pic.events] == ["new track 000001", "track 000001 expired (5.0 s silent)"]


# ---------------------------------------------------------------- the retiming

@pytest.fixture(scope="module")
def corner_traj():
    pts = np.array([[0, 0, 10], [60, 0, 10], [60, 50, 10], [100, 50, 10.0]])
    return trajectory_from_path(pts, LIMITS, options=offboard_options())


def _cyl(p, v, r=8.0):
    return MovingObstacle(kind=CYLINDER, radius_m=r, half_height_m=5.0, start_m=np.array(p, float),
                          velocity_m_s=np.array(v, float))


@pytest.mark.parametrize(("delay", "wait"), [(0.0, 0.0), (2.0, 3.0), (0.0, 20.0)])
def test_a_retimed_trajectory_starts_as_the_current_one_and_is_continuous(corner_traj, delay, wait):
    tau0, switch = 8.0, 1.0
    new = build(corner_traj, tau0, switch, delay, wait, accel_m_s2=LIMITS.accel_m_s2)
    t = np.linspace(0.0, switch, 21)
    old, mine = corner_traj.samples_at(tau0 + t), new.samples_at(t)
    assert np.abs(old.pos_ned_m - mine.pos_ned_m).max() < 1e-6  # identical up to the switch ...
    assert np.abs(old.vel_ned_m_s - mine.vel_ned_m_s).max() < 1e-6
    s = new.sample_arrays(100.0)  # ... and continuous after it, within the limits, ending at the goal
    assert np.linalg.norm(np.diff(s.vel_ned_m_s, axis=0), axis=1).max() < 2.0 * LIMITS.accel_m_s2 / 100.0 + 1e-3
    assert np.linalg.norm(s.vel_ned_m_s, axis=1).max() <= LIMITS.speed_m_s + 1e-6
    assert s.pos_ned_m[-1] == pytest.approx(corner_traj.samples_at([corner_traj.duration_s]).pos_ned_m[0], abs=1e-6)
    assert np.linalg.norm(s.vel_ned_m_s[-1]) < 1e-6
    # the curve is the one that was proven: every new position lies on the old curve
    curve = corner_traj.samples_at(np.arange(0.0, corner_traj.duration_s, 0.005)).pos_ned_m
    far = max(float(np.min(np.linalg.norm(curve - p, axis=1))) for p in s.pos_ned_m[::10])
    assert far < 0.05
    held = (np.linalg.norm(s.vel_ned_m_s, axis=1) < 1e-9).sum() / 100.0
    assert held >= wait - 0.05


def test_replan_waits_for_a_crossing_aircraft_and_keeps_clear_by_the_exact_check(corner_traj):
    tau0 = 2.0
    # crossing the first leg at x = 40 just when the vehicle gets there
    movers = [_cyl([40.0, -40.0, 10.0], [0.0, 4.0, 0.0])]
    cur = clearance_along(movers, lambda t: corner_traj.states_enu(np.minimum(tau0 + t, corner_traj.duration_s))[0],
                          20.0, clearance_m=2.0, accel_m_s2=4.0)
    assert not cur.ok
    dec = replan(corner_traj, tau0, 1.0, movers, clearance_m=2.0, horizon_s=20.0)
    assert dec.safe and dec.traj is not None
    exact = clearance_along(movers, dec.traj.positions_enu, 20.0, clearance_m=2.0, accel_m_s2=4.0, step_s=0.02)
    assert exact.ok and exact.min_clearance_m > 2.0


def test_no_safe_retiming_brakes_and_holds(corner_traj):
    # an aircraft parked on the path ahead: no timing passes it
    movers = [_cyl([40.0, 0.0, 10.0], [0.0, 0.0, 0.0])]
    dec = replan(corner_traj, 2.0, 1.0, movers, clearance_m=2.0, horizon_s=20.0)
    assert not dec.safe
    s = dec.traj.sample_arrays(20.0)
    rest = np.linalg.norm(s.vel_ned_m_s, axis=1) < 1e-9
    first_rest = int(np.argmax(rest))
    assert rest[first_rest: first_rest + 20 * 19].all()  # holds for the horizon
    assert s.pos_ned_m[first_rest, 1] < 40.0 - 8.0 - 2.0  # short of the aircraft


def test_fast_check_never_claims_more_than_the_exact_one():
    rng = np.random.default_rng(3)
    for _ in range(40):
        p0, v = rng.uniform(-30, 30, 3), rng.uniform(-5, 5, 3)
        m = _cyl(rng.uniform(-20, 20, 3), rng.uniform(-4, 4, 3), r=rng.uniform(1, 10))

        def at(t, p0=p0, v=v):
            return p0 + np.asarray(t)[:, None] * v

        c = float(rng.uniform(0, 5))
        exact = clearance_along([m], at, 10.0, clearance_m=c, accel_m_s2=0.0, step_s=0.1)
        if fast_clear([m], at, 10.0, clearance_m=c, accel_m_s2=0.0):
            assert exact.ok
