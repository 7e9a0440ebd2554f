"""Live flights against ADS-B traffic in the simulated vehicle: replanning keeps the separation.

The simulator flies scripted intruders and reports them as ADSB_VEHICLE; the
streamer's TrafficGuard listens on the same link. Separation is judged on the
simulator's truth: the vehicle's track against each intruder's true position
at the same sim time, as the cylinder the mission's ``traffic:`` section
keeps round it. Everything runs ``SPEEDUP`` times faster than wall time; every
wait is bounded by the streamer's own timeouts.
"""

from __future__ import annotations

import copy
import math
from dataclasses import replace
from unittest import mock

import numpy as np
import pytest

from mbpf_uav.flight import airborne_points
from mbpf_uav.mavlink import offboard
from mbpf_uav.mavlink.link import connect
from mbpf_uav.mavlink.offboard import OffboardOptions, Outcome, fly_offboard
from mbpf_uav.mavlink.traffic import TrafficGuard
from mbpf_uav.motion import CYLINDER, MovingObstacle
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import scenario_from_mapping
from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path
from mbpf_uav.world import Bounds, World
from sitl_fixtures import SimVehicle
from sitl_fixtures.traffic import Intruder, TrafficScript

SPEEDUP = 6.0  # the simulated vehicle x wall time: 10 lost the path on a loaded 2-core machine (lag > 3 m)
HOME = {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0}
MISSION = {
    "name": "traffic", "home": HOME, "start": [0, 0, 10], "goal": [160, 0, 10],
    "bounds": {"min": [-20, -150, 0], "max": [180, 150, 60]}, "clearance_m": 2.0,
    "obstacles": [{"type": "box", "min": [60, 20, 0], "max": [70, 30, 30]}],
    "vehicle": {"cruise_speed_m_s": 5.0, "max_accel_m_s2": 2.0},
    "traffic": {"radius_m": 8, "half_height_m": 5, "timeout_s": 3, "horizon_s": 20},
}


@pytest.fixture(scope="module")
def planned():
    scenario = scenario_from_mapping(copy.deepcopy(MISSION), source="traffic.yaml")
    result = plan_scenario(scenario)
    assert result.ok
    flown = airborne_points(result.final.points, scenario.vehicle, launch_xy=scenario.vehicle.launch)
    traj = trajectory_from_path(flown, limits_from_vehicle(scenario.vehicle), world=scenario.world,
                                options=offboard_options())
    return scenario, traj


def crossing(icao: int, x_m: float, t_cross_s: float, speed_m_s: float, sign: float, **kw) -> Intruder:
    """An intruder crossing the path (the x axis) at ``x_m``, at traffic time ``t_cross_s``, at 10 m."""
    y0 = -sign * speed_m_s * t_cross_s
    ob = MovingObstacle(kind=CYLINDER, radius_m=1.0, half_height_m=0.5, start_m=np.array([x_m, y0, 10.0]),
                        velocity_m_s=np.array([0.0, sign * speed_m_s, 0.0]))
    return Intruder(icao=icao, obstacle=ob, rate_hz=2.0, callsign=f"X{icao:X}"[:8], **kw)


class _Recording:
    """The link, recording every SET_POSITION_TARGET_LOCAL_NED it sends (the bytes still go out), each
    with the vehicle-clock time the streamer sampled its trajectory at (``clock_s``; the stream runs on
    the vehicle's clock, so on a loaded machine wall time between two setpoints is not trajectory time)."""

    def __init__(self, link) -> None:
        self.link, self.setpoints = link, []
        self.clock_s = float("nan")

    def __getattr__(self, name):
        return getattr(self.link, name)

    def send(self, name, *args):
        if name == "set_position_target_local_ned":
            self.setpoints.append((self.clock_s, args))
            self.clock_s = float("nan")  # a hold sends without reading the clock
        return self.link.send(name, *args)

    def sampled(self, at):
        """Wrap a trajectory source's ``at`` so that the clock it reads is noted for the next send."""
        def wrapped(source, wall_s):
            self.clock_s = source.clock.now(wall_s)
            return at(source, wall_s)

        return wrapped


def _fly(scenario, traj, script, *, guard=True):
    # the decision may splice 1 s (wall) ahead and a detour search use most of that: the defaults (0.3 s,
    # 70 ms) are the latency target's, measured by the benchmark; on the test machine, loaded by two other
    # workers, a 0.25 s search ran out and the vehicle held where it should have gone round (and a late
    # splice tripped the tracking limit). What these tests check is the flight, not the latency.
    tg = (TrafficGuard(scenario.traffic, scenario.origin, scenario.world.clearance_m, switch_margin_s=1.0,
                       budget_s=0.9) if guard else None)
    events: list[str] = []
    opts = OffboardOptions(time_scale=SPEEDUP, max_tracking_error_m=3.0, hold_timeout_s=10.0, end="loiter")
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP, traffic=script) as sim, \
            connect(f"udpout:127.0.0.1:{sim.port}") as link:
        rec = _Recording(link)
        with mock.patch.object(offboard._Timed, "at", rec.sampled(offboard._Timed.at)):
            report = fly_offboard(rec, traj, opts, world=scenario.world, on_event=events.append, traffic=tg)
        track = np.array(sim.track)
    _fly.setpoints = rec.setpoints
    return report, track, events, tg


def _separation(scenario, track: np.ndarray, script: TrafficScript) -> dict[int, float]:
    """Per intruder, the least distance (m) from the flown track to the cylinder kept round its truth."""
    r, hh = scenario.traffic.radius_m, scenario.traffic.half_height_m
    by_t = {round(t, 6): (n, e, d) for t, n, e, d in track}
    out = {}
    for it in script.intruders:
        tr = script.truth_of(it.icao)
        best = math.inf
        for t, e, n, u in tr:
            v = by_t.get(round(t, 6))
            if v is None or -v[2] < 1.0:  # not airborne yet
                continue
            dr = math.hypot(v[1] - e, v[0] - n) - r
            dz = abs(-v[2] - u) - hh
            best = min(best, math.hypot(max(dr, 0), max(dz, 0)) if (dr > 0 or dz > 0) else max(dr, dz))
        out[it.icao] = best
    return out


def test_two_intruders_one_appearing_mid_flight_are_kept_clear_by_replanning(planned):
    scenario, traj = planned
    # the vehicle leaves the start ~6 s after lifting off and would pass x = 60 at ~19 s, x = 110 at ~29 s
    script = TrafficScript(intruders=(crossing(0xABC001, 60.0, 19.0, 3.0, 1.0),
                                      crossing(0xABC002, 110.0, 29.0, 3.0, -1.0, appear_s=14.0)),
                           origin=tuple(HOME.values()))
    report, track, events, _ = _fly(scenario, traj, script)
    assert report.outcome is Outcome.COMPLETED, report.summary()
    sep = _separation(scenario, track, script)
    assert min(sep.values()) > scenario.world.clearance_m, (sep, [e for e in events if "traffic" in e])
    assert report.replans, events
    assert any("new track ABC002" in text for _, text in report.traffic_events)
    first_heard = min(t for t, k in script.sent if k == 0xABC002)
    assert first_heard - script.t0_sim_s == pytest.approx(14.0, abs=0.1)
    assert all(ev.latency_ms >= 0 and ev.length_m > 0 for ev in report.replans)
    # the streamed setpoints (position + velocity + acceleration targets) have no jump across a replan:
    # between two, the position moves as the mean velocity says, the velocity within the acceleration limit
    timed = [(c, a) for c, a in _fly.setpoints if a[4] == 0x800 and math.isfinite(c)]  # the trajectories'
    clock = np.array([c for c, a in timed])
    pos = np.array([a[5:8] for c, a in timed])
    vel = np.array([a[8:11] for c, a in timed])
    dtau = np.diff(clock)  # trajectory seconds between two setpoints (the vehicle's clock)
    assert len(timed) > 20 and np.all(dtau >= 0), "the vehicle's clock, as the stream reads it, never goes back"
    moved = dtau > 0  # it may stand still for a tick, waiting for a vehicle slower than its speed-up
    assert np.allclose(np.diff(pos, axis=0)[~moved], 0.0, atol=1e-6), "the same vehicle time, the same setpoint"
    keep = np.concatenate([[True], moved])
    pos, vel, dtau = pos[keep], vel[keep], dtau[moved]
    step = np.linalg.norm(np.diff(pos, axis=0) - 0.5 * (vel[1:] + vel[:-1]) * dtau[:, None], axis=1)
    assert step.max() < 0.3, step.max()
    assert np.max(np.linalg.norm(np.diff(vel, axis=0), axis=1) / dtau) < 1.5 * traj.limits.accel_m_s2


def test_without_the_guard_the_same_traffic_loses_separation(planned):
    """The control: the encounter above is a real one."""
    scenario, traj = planned
    script = TrafficScript(intruders=(crossing(0xABC001, 60.0, 19.0, 3.0, 1.0),
                                      crossing(0xABC002, 110.0, 29.0, 3.0, -1.0, appear_s=14.0)),
                           origin=tuple(HOME.values()))
    report, track, _, _ = _fly(scenario, traj, script, guard=False)
    assert report.outcome is Outcome.COMPLETED, report.summary()
    assert min(_separation(scenario, track, script).values()) <= scenario.world.clearance_m


def test_a_track_whose_messages_stop_expires_after_the_timeout(planned):
    scenario, traj = planned
    # far off the path (never a conflict), heard for 5 s of traffic time, then silent
    far = MovingObstacle(kind=CYLINDER, radius_m=1.0, half_height_m=0.5, start_m=np.array([80.0, 120.0, 30.0]),
                         velocity_m_s=np.array([1.0, 0.0, 0.0]))
    script = TrafficScript(intruders=(Intruder(icao=0xABC003, obstacle=far, silent_after_s=5.0),),
                           origin=tuple(HOME.values()))
    report, _, _, tg = _fly(scenario, traj, script)
    assert report.outcome is Outcome.COMPLETED, report.summary()
    assert not report.replans
    texts = [text for _, text in report.traffic_events]
    assert any(t.startswith("new track ABC003") for t in texts), texts
    expired = [(t, text) for t, text in report.traffic_events if "ABC003 expired" in text]
    assert expired, texts
    last_heard = max(t for t, k in script.sent if k == 0xABC003)
    heard_t = next(t for t, text in report.traffic_events if text.startswith("new track ABC003"))
    # expiry is judged on the trajectory clock (the vehicle's sim time): after timeout_s of silence,
    # noticed within the guard's 0.2 s wall look interval (2 s of sim time at this speed-up) plus a report
    silent_for = expired[0][0] - heard_t - (last_heard - min(t for t, k in script.sent if k == 0xABC003))
    assert scenario.traffic.timeout_s < silent_for <= scenario.traffic.timeout_s + 0.2 * SPEEDUP + 1.0
    assert not tg.picture.tracks


def _parked(*, leaves: bool = True):
    # hovers on the path at x = 100 until traffic time 25 s, then (``leaves``) goes sideways at 6 m/s
    end = [100.0, 60.0, 10.0] if leaves else [100.0, 0.0, 10.0]
    parked = MovingObstacle(kind=CYLINDER, radius_m=1.0, half_height_m=0.5, start_m=np.array([100.0, 0.0, 10.0]),
                            track_t_s=np.array([0.0, 25.0, 35.0]),
                            track_m=np.array([[100.0, 0.0, 10.0], [100.0, 0.0, 10.0], end]))
    return TrafficScript(intruders=(Intruder(icao=0xABC004, obstacle=parked, rate_hz=4.0),),
                         origin=tuple(HOME.values()))


def test_an_aircraft_parked_on_the_path_is_passed_beside(planned):
    """It stays (one that sets off toward the side the vehicle passes on cannot be foreseen: it is held against)."""
    scenario, traj = planned
    script = _parked(leaves=False)
    report, track, events, _ = _fly(scenario, traj, script)
    assert report.outcome is Outcome.COMPLETED, report.summary()
    assert [ev.action for ev in report.replans][:1] == ["detour"], report.replans
    assert any("replanned: detour" in e for e in events), events
    assert min(_separation(scenario, track, script).values()) > scenario.world.clearance_m
    # it left the path (north 0, up 10) sideways or vertically, round the cylinder kept round the aircraft
    off = np.hypot(track[:, 1], -track[:, 3] - 10.0)
    assert off.max() > scenario.traffic.half_height_m + scenario.world.clearance_m


def test_an_aircraft_parked_in_a_corridor_makes_it_brake_and_hold_then_go_on_when_it_leaves(planned):
    """No room beside, above or below (the corridor's bounds): only holding is left."""
    scenario, traj = planned
    corridor = World(obstacles=scenario.world.obstacles, clearance_m=scenario.world.clearance_m,
                     bounds=Bounds(min_m=(-20.0, -5.0, 4.0), max_m=(180.0, 5.0, 16.0)))
    script = _parked()
    report, track, events, _ = _fly(replace(scenario, world=corridor), traj, script)
    assert report.outcome is Outcome.COMPLETED, report.summary()
    actions = [ev.action for ev in report.replans]
    assert "hold" in actions and actions[-1] in ("go on", "retimed"), report.replans
    assert any("no safe trajectory: braking to hold" in e for e in events), events
    assert min(_separation(scenario, track, script).values()) > scenario.world.clearance_m
    hold_t = next(ev.t_s for ev in report.replans if ev.action == "hold")
    go_t = report.replans[-1].t_s
    assert go_t > hold_t
