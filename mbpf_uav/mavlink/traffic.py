"""ADSB_VEHICLE on the offboard link: live tracks, and the replanning hook of the streamer.

``report_from_adsb`` decodes one message (lat/lon degE7, altitude mm above
mean sea level, hor_velocity cm/s along heading cdeg (course over ground,
0 = north), ver_velocity cm/s positive up, tslc s since the receiver last
heard the aircraft), using only the fields its ``flags`` say are valid:
no VALID_COORDS: ignored; no VALID_ALTITUDE: the aircraft may be at any
height; no VALID_HEADING or VALID_VELOCITY: it is predicted to stay where
it was heard; no VERTICAL_VELOCITY_VALID: level flight.

:class:`TrafficGuard` is called by the flight's watch loop after every
receive. It keeps the :class:`~mbpf_uav.traffic.TrafficPicture`, and at most
every ``min_interval_s`` (wall) while the path is flown it checks the
trajectory being flown against the predictions over ``horizon_s``; when it
comes within the clearance it asks :func:`mbpf_uav.replan.replan` for a new
timing, or when no timing is clear for a detour off the curve that the
flight's static world proves clear (``replan_detour.py``), and switches the
stream to it (continuously: the new trajectory is the current one until
``switch_margin_s`` after the decision). Every replan is logged (time,
cause, action, new length) to ``on_event`` and :attr:`replans`.

An autopilot passes on what its ADS-B receiver hears only as a stream the
ground station asks for: ArduCopter sends no ADSB_VEHICLE on a link until
MAV_CMD_SET_MESSAGE_INTERVAL names it (seen with the real ArduCopter's
simulated receiver, ``SIM_ADSB_COUNT``), so the guard asks for it
(:data:`ADSB_INTERVAL_US`) on its first step.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

from mbpf_uav.geo import GeoOrigin, geodetic_to_enu
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.dialect import mavlink
from mbpf_uav.replan import DECISION_BUDGET_S, conflict, replan, shifted
from mbpf_uav.traffic import Report, TrafficOptions, TrafficPicture

VALID_COORDS = mavlink.ADSB_FLAGS_VALID_COORDS
VALID_ALTITUDE = mavlink.ADSB_FLAGS_VALID_ALTITUDE
VALID_HEADING = mavlink.ADSB_FLAGS_VALID_HEADING
VALID_VELOCITY = mavlink.ADSB_FLAGS_VALID_VELOCITY
VERTICAL_VELOCITY_VALID = mavlink.ADSB_FLAGS_VERTICAL_VELOCITY_VALID
MSG_ADSB_VEHICLE = mavlink.MAVLINK_MSG_ID_ADSB_VEHICLE
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
ADSB_INTERVAL_US = 100_000  # ask for ADSB_VEHICLE at 10 Hz: ArduPilot sends one aircraft of its list per message


def report_from_adsb(msg, origin: GeoOrigin, now_s: float) -> Report | None:
    """One ADSB_VEHICLE as a :class:`Report` (ENU relative to ``origin``); None without valid coordinates."""
    flags = int(msg.flags)
    if not flags & VALID_COORDS:
        return None
    alt = msg.altitude / 1000.0 - origin.alt_amsl_m if flags & VALID_ALTITUDE else math.nan
    e, n, _ = geodetic_to_enu(origin, msg.lat / 1e7, msg.lon / 1e7, 0.0 if math.isnan(alt) else alt)[0]
    ve = vn = vu = 0.0
    if flags & VALID_HEADING and flags & VALID_VELOCITY:
        speed, hdg = msg.hor_velocity / 100.0, math.radians(msg.heading / 100.0)
        ve, vn = speed * math.sin(hdg), speed * math.cos(hdg)
    if flags & VERTICAL_VELOCITY_VALID and not math.isnan(alt):
        vu = msg.ver_velocity / 100.0
    sign = msg.callsign
    sign = sign.decode(errors="replace") if isinstance(sign, bytes) else str(sign)
    return Report(icao=int(msg.ICAO_address), callsign=sign.strip("\0 "), position_m=(float(e), float(n), alt),
                  velocity_m_s=(ve, vn, vu), t_s=now_s - float(msg.tslc))


@dataclass(frozen=True, kw_only=True)
class ReplanEvent:
    """One replan (or hold, or going on) while the path was flown."""

    t_s: float  # trajectory seconds since the path started
    cause: str
    action: str  # "retimed" | "detour" | "hold" | "go on"
    length_m: float  # the new trajectory's length, from the switch to its end
    duration_s: float  # its duration from the switch
    latency_ms: float  # wall time the decision took


class TrafficGuard:
    """Tracks from ADSB_VEHICLE, and replanning of the flown trajectory against them."""

    def __init__(self, options: TrafficOptions, origin: GeoOrigin, clearance_m: float, *, movers=(),
                 min_interval_s: float = 0.2, switch_margin_s: float = 0.3,
                 budget_s: float = DECISION_BUDGET_S) -> None:
        self.options, self.origin, self.clearance_m = options, origin, float(clearance_m)
        self.picture = TrafficPicture(options=options)
        self.movers = tuple(movers)  # the mission's own moving obstacles (their t = 0: the path's start)
        self.min_interval_s, self.switch_margin_s = min_interval_s, switch_margin_s
        self.budget_s = budget_s  # wall s after which a decision tries no more detours (under switch_margin_s)
        self.replans: list[ReplanEvent] = []
        self.holding = False
        self.stale = 0  # decisions that took longer than the switch margin (dropped, retried)
        self._last_eval = -math.inf
        self._path_t0: float | None = None
        self._go_at_s = math.inf  # clock time the current hold would set off again
        self._events_said = 0
        self._asked = False  # for the ADSB_VEHICLE stream

    # ---- called by the flight

    def step(self, flight, msg, source):
        """After each receive: record traffic; maybe switch the stream. Returns the source now watched."""
        if not self._asked:
            self._asked = True
            send.command_long(flight.link, command=MAV_CMD_SET_MESSAGE_INTERVAL,
                              params=(MSG_ADSB_VEHICLE, ADSB_INTERVAL_US))
        clock = flight.clock
        if clock is None:
            return source
        now = time.monotonic()
        if msg is not None and msg.get_type() == "ADSB_VEHICLE":
            rep = report_from_adsb(msg, self.origin, clock.now(now))
            if rep is not None:
                self.picture.update(rep)
        if now - self._last_eval < self.min_interval_s:
            return source
        self._last_eval = now
        self.picture.expire(clock.now(now))
        self._say_events(flight)
        path = flight.path
        if flight.phase != "path" or path is None or source is not path:
            return source
        if self._path_t0 is None:
            self._path_t0 = path.t0
        return self._decide(flight, path, now)

    def _decide(self, flight, path, now: float):
        clock, opts = flight.clock, self.options
        t_clock = clock.now(now)
        tau0 = path.traj_time(now)
        aircraft = self.picture.movers(t_clock)
        movers = aircraft + [shifted(m, t_clock - self._path_t0) for m in self.movers]
        if not movers:
            return path
        scale = flight.opts.time_scale
        margin = self.switch_margin_s * scale
        t_start = time.perf_counter()
        world = getattr(flight, "world", None)
        if self.holding:
            dec = replan(path.traj, tau0, margin, movers, clearance_m=self.clearance_m, horizon_s=opts.horizon_s,
                         rest_only=True, world=world, budget_s=self.budget_s)
            if not dec.safe:
                if t_clock < self._go_at_s - opts.horizon_s / 2:
                    return path  # keep holding
                cause = "still no safe way on"  # the hold would end soon: hold again
            else:
                cause = "the way is clear"
        else:
            chk = conflict(path.traj, tau0, movers, clearance_m=self.clearance_m, horizon_s=opts.horizon_s,
                           accel_m_s2=2.0 * path.traj.limits.accel_m_s2)
            if chk.ok:
                return path
            c = chk.conflict
            assert c is not None  # a failed check names its conflict
            m = movers[c.obstacle]
            cause = (f"{f'aircraft {m.index:06X}' if c.obstacle < len(aircraft) else m.label} within {max(c.distance_m, 0):.1f} m "
                     f"in {c.t_s:.1f} s")
            dec = replan(path.traj, tau0, margin, movers, clearance_m=self.clearance_m, horizon_s=opts.horizon_s,
                         world=world, budget_s=self.budget_s)
        if dec.traj is None:
            return path
        if clock.now(time.monotonic()) - (path.t0 + tau0) >= margin:  # too late to splice continuously
            self.stale += 1
            self._last_eval = -math.inf  # try again at once
            return path
        new = type(path)(dec.traj, clock, path.offset)
        new.t0 = path.t0 + tau0
        flight.streamer.switch(new)
        flight.path = new
        flight.deadline_extra_s += max(dec.traj.duration_s - (path.traj.duration_s - tau0), 0.0) / scale
        action = "go on" if self.holding and dec.safe else ("detour" if dec.detour else "retimed" if dec.safe
                                                            else "hold")
        self.holding = not dec.safe
        self._go_at_s = new.t0 + dec.go_s
        ev = ReplanEvent(t_s=t_clock - self._path_t0, cause=cause, action=action,
                         length_m=dec.traj.length_m, duration_s=dec.traj.duration_s,
                         latency_ms=(time.perf_counter() - t_start) * 1e3)
        self.replans.append(ev)
        what = {"retimed": f"replanned: brake after {dec.delay_s:g} s, hover {dec.wait_s:g} s, go on",
                "detour": f"replanned: {dec.detour}",
                "hold": "no safe trajectory: braking to hold",
                "go on": f"going on ({dec.detour})" if dec.detour else "going on"}[action]
        flight.say(f"traffic at t = {ev.t_s:.1f} s: {cause}; {what} ({ev.length_m:.1f} m, {ev.duration_s:.1f} s "
                   f"left; decided in {ev.latency_ms:.0f} ms)")
        return new

    def _say_events(self, flight) -> None:
        for _t, text in self.picture.events[self._events_said:]:
            flight.say(f"traffic: {text}")
        self._events_said = len(self.picture.events)

    @property
    def events(self) -> list[tuple[float, str]]:
        return list(self.picture.events)

