"""Fly a :class:`~mbpf_uav.trajectory.Trajectory` in PX4 OFFBOARD or ArduPilot GUIDED.

``fly_offboard(link, trajectory, options)`` does the whole flight and returns
an :class:`OffboardReport`; it raises only for what stops a flight before
the vehicle leaves the ground (:class:`~mbpf_uav.errors.CommandError`,
:class:`~mbpf_uav.errors.OffboardError`). Once airborne, every way out (the
end, Ctrl-C, a lost heartbeat, a tracking error, the vehicle leaving the
mode) is an outcome in the report, with where the vehicle was.

Sequence (docs/autopilots.md): wait for a position estimate; ArduPilot: GUIDED,
arm (retried), NAV_TAKEOFF to the path's first altitude, then stream; PX4:
stream a hold setpoint first, then OFFBOARD (PX4 refuses it without a
stream), arm, climb along a vertical trajectory, then the path. At the end
the mission's end action (LAND, RTL or LOITER). On an abort: hold (LOITER)
or RTL, retried until the heartbeat shows it or ``hold_timeout_s`` passes.

Timing. A dedicated thread sends SET_POSITION_TARGET_LOCAL_NED on an
absolute schedule ``t0 + k / rate_hz`` of the monotonic clock (no drift: a
late tick is not carried into the next; ticks more than one period late are
skipped and counted). ``time_scale`` is trajectory seconds per wall second:
1.0 for a real vehicle; a simulator running ``speedup`` times faster than
wall time flies the same trajectory consistently with ``time_scale =
speedup`` (the stream rate, heartbeat and offboard-loss timers stay in wall
time, as the simulator judges them). Velocities are sent in trajectory
units (m per trajectory second), which is the simulator's sim time.

Setpoints are relative to home; the vehicle's LOCAL_NED origin is the EKF
origin, so the HOME_POSITION's local x/y/z is added when the vehicle
reports it (else home is taken as the origin, and the report says so).
"""

from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable
from dataclasses import dataclass, field
from enum import Enum
from typing import Any

import numpy as np

from mbpf_uav.errors import CommandError, OffboardError
from mbpf_uav.mavlink import commands as C
from mbpf_uav.trajectory import Limits, Trajectory, trajectory_from_path

FRAME_LOCAL_NED = 1
MASK_POS_VEL_YAW = 0x1C0 | 0x800  # ignore accel and yaw rate
MASK_POS_VEL_ACC_YAW = 0x800  # ignore yaw rate
MASK_VEL_YAW = 0x007 | 0x1C0 | 0x800  # ignore position, accel and yaw rate
END_MODES = {"land": "LAND", "rtl": "RTL", "loiter": "LOITER", "hold": "LOITER"}


class Outcome(Enum):
    COMPLETED = "completed"  # flew the whole trajectory and started the end action
    INTERRUPTED = "interrupted"  # Ctrl-C or the caller's cancel event
    LINK_LOST = "link_lost"  # no heartbeat for heartbeat_timeout_s
    TRACKING_ERROR = "tracking_error"  # the vehicle strayed beyond max_tracking_error_m
    MODE_CHANGED = "mode_changed"  # the vehicle left OFFBOARD/GUIDED by itself (failsafe, pilot)


@dataclass(frozen=True, kw_only=True)
class OffboardOptions:
    """Tunables of one offboard flight (wall-clock seconds unless said otherwise)."""

    rate_hz: float = 20.0  # setpoint stream rate
    time_scale: float = 1.0  # trajectory seconds per wall second (a simulator's speedup)
    setpoint: str = "position"  # position: pos+vel(+acc) targets | velocity: our own position loop
    feed_forward_accel: bool = False  # also send the acceleration (position mode)
    velocity_gain_1_s: float = 1.0  # velocity mode: position error -> correction
    heartbeat_timeout_s: float = 3.0  # no heartbeat for this long: the link is lost
    max_tracking_error_m: float = 5.0  # distance from the planned curve that aborts the flight
    lag_window_s: float = 5.0  # trajectory seconds behind the setpoint searched for the curve's nearest point
    on_abort: str = "hold"  # hold | rtl
    end: str = "loiter"  # land | rtl | loiter (the mission's vehicle.end)
    ready_timeout_s: float = 60.0  # position estimate
    arm_timeout_s: float = 60.0  # arming retries (ArduPilot SITL needs ~25 s)
    takeoff_timeout_s: float = 60.0
    pre_stream_s: float = 1.0  # PX4: stream this long before asking for OFFBOARD
    mode_timeout_s: float = 10.0  # PX4: keep asking for OFFBOARD this long
    start_tolerance_m: float = 3.0  # vehicle must be this close (horizontally) to the path start
    settle_timeout_s: float = 10.0  # at the end, wait this long to reach the last setpoint
    settle_tolerance_m: float = 1.0
    hold_timeout_s: float = 15.0  # after an abort, keep asking for hold/RTL this long
    climb_limits: Limits | None = None  # PX4 climb; None: the trajectory's limits

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and self.time_scale > 0):
            raise ValueError("rate_hz and time_scale must be > 0")
        if self.setpoint not in ("position", "velocity"):
            raise ValueError(f"setpoint must be 'position' or 'velocity' (got {self.setpoint!r})")
        if self.on_abort not in ("hold", "rtl"):
            raise ValueError(f"on_abort must be 'hold' or 'rtl' (got {self.on_abort!r})")
        if self.end not in END_MODES:
            raise ValueError(f"end must be one of {sorted(END_MODES)} (got {self.end!r})")


@dataclass(frozen=True, kw_only=True)
class StreamTiming:
    """How steadily the setpoints went out (wall clock)."""

    target_rate_hz: float
    sent: int
    mean_rate_hz: float
    rate_error_pct: float  # |mean - target| / target
    p99_jitter_ms: float  # 99th percentile of |interval - 1/rate|
    max_interval_ms: float
    skipped_ticks: int  # ticks more than one period late, not sent

    @classmethod
    def from_times(cls, times_s: np.ndarray, rate_hz: float, skipped: int = 0) -> StreamTiming:
        t = np.asarray(times_s, dtype=float)
        if len(t) < 2:
            return cls(target_rate_hz=rate_hz, sent=len(t), mean_rate_hz=0.0, rate_error_pct=100.0,
                       p99_jitter_ms=math.inf, max_interval_ms=math.inf, skipped_ticks=skipped)  # fmt: skip
        dt = np.diff(t)
        mean = (len(t) - 1) / (t[-1] - t[0])
        return cls(
            target_rate_hz=rate_hz, sent=len(t), mean_rate_hz=float(mean),
            rate_error_pct=float(abs(mean - rate_hz) / rate_hz * 100.0),
            p99_jitter_ms=float(np.percentile(np.abs(dt - 1.0 / rate_hz), 99) * 1e3),
            max_interval_ms=float(dt.max() * 1e3), skipped_ticks=skipped,
        )  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class OffboardReport:
    """What happened, how well it tracked, and where the vehicle is."""

    outcome: Outcome
    message: str
    autopilot: str
    flight_time_s: float  # the trajectory's duration (trajectory seconds)
    wall_time_s: float  # from the first setpoint to the end or the abort
    trajectory_time_s: float  # how far along the trajectory the stream got
    timing: StreamTiming
    max_tracking_error_m: float  # distance from the planned curve (cross-track) while following the path
    rms_tracking_error_m: float
    max_setpoint_error_m: float  # |measured - current setpoint|: cross-track plus along-track lag
    position_ned_m: tuple[float, float, float] | None  # last reported, relative to home
    mode: str  # the vehicle's mode at the end
    action: str  # the end or abort action commanded, and whether the vehicle took it
    arm_attempts: int
    home_offset_ned_m: tuple[float, float, float]  # HOME_POSITION in the local frame (0 if unknown)
    track_ned_m: np.ndarray = field(repr=False)  # (M, 4): wall s since start, north, east, down (rel. home)

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.COMPLETED

    def summary(self) -> str:
        where = "unknown" if self.position_ned_m is None else (
            "N {:.1f} E {:.1f} alt {:.1f} m".format(self.position_ned_m[0], self.position_ned_m[1],
                                                    -self.position_ned_m[2]))  # fmt: skip
        return (
            f"{self.outcome.value}: {self.message}; vehicle at {where} in {self.mode}; {self.action}; "
            f"off-path max {self.max_tracking_error_m:.2f} m rms {self.rms_tracking_error_m:.2f} m "
            f"(setpoint lag max {self.max_setpoint_error_m:.2f} m); "
            f"{self.timing.sent} setpoints at {self.timing.mean_rate_hz:.2f} Hz "
            f"(p99 jitter {self.timing.p99_jitter_ms:.2f} ms)"
        )


# --------------------------------------------------------------------------- sources


class _Source:
    """What to send at a wall time: position, velocity, acceleration (NED, local frame), yaw."""

    def at(self, wall_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        raise NotImplementedError


class _Hold(_Source):
    def __init__(self, pos_local: np.ndarray, yaw_rad: float) -> None:
        self.pos, self.yaw = np.asarray(pos_local, float), float(yaw_rad)

    def at(self, wall_s: float):
        z = np.zeros(3)
        return self.pos, z, z, self.yaw


class _Timed(_Source):
    """A trajectory started at wall time ``t0_s``, offset into the local frame."""

    def __init__(self, traj: Trajectory, t0_s: float, time_scale: float, offset: np.ndarray) -> None:
        self.traj, self.t0, self.scale, self.offset = traj, t0_s, time_scale, np.asarray(offset, float)
        self._curve: np.ndarray | None = None
        self._curve_t = np.zeros(0)

    def traj_time(self, wall_s: float) -> float:
        return min(max((wall_s - self.t0) * self.scale, 0.0), self.traj.duration_s)

    def at(self, wall_s: float):
        s = self.traj.samples_at(np.array([self.traj_time(wall_s)]))
        return s.pos_ned_m[0] + self.offset, s.vel_ned_m_s[0], s.acc_ned_m_s2[0], float(s.yaw_rad[0])

    def errors(self, pos_local: np.ndarray, tau_s: float, window_s: float) -> tuple[float, float]:
        """Distance to the curve near ``tau_s`` (from ``tau_s - window_s`` on) and to the setpoint."""
        if self._curve is None:
            step = 0.02
            n = max(int(math.ceil(self.traj.duration_s / step)), 1)
            self._curve_t = np.linspace(0.0, self.traj.duration_s, n + 1)
            self._curve = self.traj.samples_at(self._curve_t).pos_ned_m + self.offset
        lo, hi = np.searchsorted(self._curve_t, [tau_s - window_s, tau_s + 0.5])
        seg = self._curve[max(lo - 1, 0): hi + 1]
        cross = float(np.min(np.linalg.norm(seg - pos_local, axis=1)))
        lag = float(np.linalg.norm(pos_local - self.at_traj(tau_s)))
        return min(cross, lag), lag

    def at_traj(self, tau_s: float) -> np.ndarray:
        return self.traj.samples_at(np.array([tau_s])).pos_ned_m[0] + self.offset

    def done(self, wall_s: float) -> bool:
        return (wall_s - self.t0) * self.scale >= self.traj.duration_s


# --------------------------------------------------------------------------- the stream


class SetpointStreamer:
    """Sends the current source's setpoint at ``rate_hz`` from its own thread.

    ``switch(source)`` changes what is sent from the next tick on. In
    velocity mode, ``feedback()`` gives the latest measured position
    (local NED) and velocity for the correction.
    """

    def __init__(self, link: Any, options: OffboardOptions,
                 feedback: Callable[[], tuple[np.ndarray, np.ndarray, float] | None] | None = None) -> None:
        self.link, self.opts, self.feedback = link, options, feedback
        self._source: _Source | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.send_times: list[float] = []
        self.skipped = 0
        self.error: BaseException | None = None
        self.t_start = 0.0

    def start(self, source: _Source) -> None:
        self._source = source
        self.t_start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="mbpf-offboard-stream", daemon=True)
        self._thread.start()

    def switch(self, source: _Source) -> None:
        self._source = source

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)

    def timing(self) -> StreamTiming:
        return StreamTiming.from_times(np.array(self.send_times), self.opts.rate_hz, self.skipped)

    def _run(self) -> None:
        period = 1.0 / self.opts.rate_hz
        k = 0
        try:
            while True:
                due = self.t_start + k * period
                remaining = due - time.monotonic()
                if remaining > 0 and self._stop.wait(remaining):
                    return
                if self._stop.is_set():
                    return
                self._send(due)
                self.send_times.append(time.monotonic())
                k += 1
                late = time.monotonic() - (self.t_start + k * period)
                if late > period:  # fell behind (a stall): skip, never burst
                    skip = int(late / period)
                    self.skipped += skip
                    k += skip
        except BaseException as exc:  # noqa: BLE001 - reported by fly_offboard
            self.error = exc

    def _send(self, due_s: float) -> None:
        src = self._source
        if src is None:
            return
        pos, vel, acc, yaw = src.at(due_s)
        mask = MASK_POS_VEL_ACC_YAW if self.opts.feed_forward_accel else MASK_POS_VEL_YAW
        if self.opts.setpoint == "velocity":
            mask = MASK_VEL_YAW
            fb = self.feedback() if self.feedback is not None else None
            if fb is not None:
                p_meas, v_meas, stamp = fb
                p_now = p_meas + v_meas * (time.monotonic() - stamp) * self.opts.time_scale
                vel = vel + self.opts.velocity_gain_1_s * (pos - p_now)
        ms = int((due_s - self.t_start) * 1000) & 0xFFFFFFFF
        link = self.link
        link.send(
            "set_position_target_local_ned", ms, link.target_system, link.target_component,
            FRAME_LOCAL_NED, mask, float(pos[0]), float(pos[1]), float(pos[2]),
            float(vel[0]), float(vel[1]), float(vel[2]), float(acc[0]), float(acc[1]), float(acc[2]),
            float(yaw), 0.0,
        )  # fmt: skip


# --------------------------------------------------------------------------- the flight


class _Abort(Exception):
    def __init__(self, outcome: Outcome, message: str) -> None:
        super().__init__(message)
        self.outcome, self.message = outcome, message


@dataclass
class _Flight:
    """Mutable bookkeeping of one flight (internal)."""

    tel: C.Telemetry
    opts: OffboardOptions
    traj: Trajectory
    offset: np.ndarray
    cancel: threading.Event | None
    errors: list[float] = field(default_factory=list)
    lags: list[float] = field(default_factory=list)
    path_source: _Timed | None = None
    progress_s: float = 0.0
    wanted_mode: str = ""

    def local(self, sample: C.PositionSample) -> np.ndarray:
        return np.array([sample.north_m, sample.east_m, sample.down_m])

    def watch(self, source: _Source, until: Callable[[], bool], timeout_s: float, *, track: bool) -> None:
        """Pump telemetry until ``until()``; raise _Abort on any reason to stop."""
        tel, opts = self.tel, self.opts
        deadline = time.monotonic() + timeout_s
        last_checked: C.PositionSample | None = None
        while not until():
            now = time.monotonic()
            if now > deadline:
                raise _Abort(Outcome.MODE_CHANGED, f"timed out after {timeout_s:g} s")
            if self.cancel is not None and self.cancel.is_set():
                raise _Abort(Outcome.INTERRUPTED, "cancelled")
            tel.pump(0.02)
            if tel.heartbeat_age_s() > opts.heartbeat_timeout_s:
                raise _Abort(Outcome.LINK_LOST, f"no heartbeat for {tel.heartbeat_age_s():.1f} s")
            if self.wanted_mode and tel.mode_name != self.wanted_mode:
                raise _Abort(Outcome.MODE_CHANGED, f"the vehicle left {self.wanted_mode} (now {tel.mode_name})")
            pos = tel.position
            if pos is not None and pos is not last_checked and isinstance(source, _Timed):
                last_checked = pos
                tau = source.traj_time(pos.received_s)
                err, lag = source.errors(self.local(pos), tau, opts.lag_window_s)
                if track:
                    self.errors.append(err)
                    self.lags.append(lag)
                    self.progress_s = tau
                if err > opts.max_tracking_error_m:
                    raise _Abort(Outcome.TRACKING_ERROR,
                                 f"{err:.2f} m off the planned path (limit {opts.max_tracking_error_m:g} m)")


def fly_offboard(
    link: Any,
    trajectory: Trajectory,
    options: OffboardOptions | None = None,
    *,
    cancel: threading.Event | None = None,
    on_event: Callable[[str], None] | None = None,
) -> OffboardReport:
    """Take off, fly ``trajectory`` (NED relative to home) and finish with the end action.

    Parameters
    ----------
    link : mbpf_uav.mavlink.link.Link
        Connected; its ``autopilot`` is "ardupilot" or "px4".
    trajectory : Trajectory
    options : OffboardOptions
    cancel : threading.Event, optional
        Set it to stop the flight as Ctrl-C would (the vehicle then holds).
    on_event : callable, optional
        Receives one line per step ("armed", "OFFBOARD", ...), for the CLI.

    Raises
    ------
    OffboardError
        Unknown autopilot, or the vehicle too far from the path start.
    CommandError
        Not ready, not armable, takeoff or mode refused (still on the ground).
    """
    opts = options or OffboardOptions()
    say = on_event or (lambda _msg: None)
    autopilot = getattr(link, "autopilot", "generic")
    if autopilot not in ("ardupilot", "px4"):
        raise OffboardError(f"offboard flight needs ArduPilot or PX4 (the vehicle is {autopilot})")
    tel = C.Telemetry(link)
    tel.last_heartbeat_s = time.monotonic()  # connect() has just seen one
    C.wait_ready(tel, timeout_s=opts.ready_timeout_s)
    home = np.array(tel.home_ned_m) if tel.home_ned_m is not None else np.zeros(3)
    first = trajectory.state_at(0.0)
    start_local = np.array([first.north_m, first.east_m, first.down_m]) + home
    here = np.array([tel.position.north_m, tel.position.east_m, tel.position.down_m])
    off = float(np.hypot(*(here - start_local)[:2]))
    if off > opts.start_tolerance_m:
        raise OffboardError(
            f"the vehicle is {off:.1f} m from the path start (limit {opts.start_tolerance_m:g} m):"
            " fly it there first, or plan from where it is"
        )
    fl = _Flight(tel=tel, opts=opts, traj=trajectory, offset=home, cancel=cancel)

    def feedback():
        p = tel.position
        if p is None:
            return None
        return (np.array([p.north_m, p.east_m, p.down_m]), np.array([p.vn_m_s, p.ve_m_s, p.vd_m_s]),
                p.received_s)  # fmt: skip

    streamer = SetpointStreamer(link, opts, feedback)
    tel.recording = True
    t_begin = time.monotonic()
    arm_attempts = 0
    airborne = tel.armed and (home[2] - here[2]) > 1.0
    guided = "OFFBOARD" if autopilot == "px4" else "GUIDED"
    try:
        if autopilot == "ardupilot":
            C.set_mode(tel, "GUIDED")
            say("GUIDED")
            if not airborne:
                arm_attempts = C.arm(tel, timeout_s=opts.arm_timeout_s)
                say(f"armed after {arm_attempts} attempt(s)")
                C.takeoff(tel, -first.down_m, timeout_s=opts.takeoff_timeout_s)
                say(f"took off to {-first.down_m:.1f} m")
            fl.wanted_mode = guided
            path = _Timed(trajectory, time.monotonic(), opts.time_scale, home)
            streamer.start(path)
        else:
            streamer.start(_Hold(here, first.yaw_rad))
            tel.pump_until(lambda: False, opts.pre_stream_s)
            if not C.try_set_mode(tel, "OFFBOARD", deadline_s=time.monotonic() + opts.mode_timeout_s):
                raise CommandError(f"OFFBOARD refused for {opts.mode_timeout_s:g} s{C._said(tel)}")  # noqa: SLF001
            say("OFFBOARD")
            fl.wanted_mode = guided
            if not tel.armed:
                arm_attempts = C.arm(tel, timeout_s=opts.arm_timeout_s)
                say(f"armed after {arm_attempts} attempt(s)")
            here_enu = _ned_to_enu(np.array([tel.position.north_m, tel.position.east_m,
                                             tel.position.down_m]) - home)  # fmt: skip
            start_enu = _ned_to_enu(start_local - home)
            if np.linalg.norm(start_enu - here_enu) > 0.05:
                climb = trajectory_from_path(np.vstack([here_enu, start_enu]),
                                             opts.climb_limits or trajectory.limits, yaw=first.yaw_rad)
                src = _Timed(climb, time.monotonic(), opts.time_scale, home)
                streamer.switch(src)
                fl.watch(src, lambda: src.done(time.monotonic()) and _near(tel, start_local, opts.settle_tolerance_m),
                         climb.duration_s / opts.time_scale + opts.takeoff_timeout_s, track=False)
                say(f"climbed to {-first.down_m:.1f} m")
            path = _Timed(trajectory, time.monotonic(), opts.time_scale, home)
            streamer.switch(path)
    except KeyboardInterrupt:
        streamer.stop()
        _hold_after(tel, opts, "hold")
        raise
    except _Abort as stop:
        streamer.stop()
        _hold_after(tel, opts, opts.on_abort)
        raise OffboardError(f"before the path: {stop.message}; commanded {END_MODES[opts.on_abort]}"
                            f" (vehicle in {tel.mode_name})") from None
    except BaseException:
        streamer.stop()
        if tel.armed and tel.position is not None and (home[2] - tel.position.down_m) > 0.5:
            _hold_after(tel, opts, opts.on_abort)
        raise
    say("following the path")
    fl.path_source = path
    outcome, message = Outcome.COMPLETED, "flew the whole path"
    try:
        fl.watch(path, lambda: path.done(time.monotonic()),
                 trajectory.duration_s / opts.time_scale + 60.0, track=True)
        fl.progress_s = trajectory.duration_s
        end_pos = path.at(time.monotonic())[0]
        streamer.switch(_Hold(end_pos, path.at(time.monotonic())[3]))
        fl.watch(path, lambda: _near(tel, end_pos, opts.settle_tolerance_m), opts.settle_timeout_s,
                 track=False)  # fmt: skip
    except _Abort as stop:
        outcome, message = stop.outcome, stop.message
    except KeyboardInterrupt:
        outcome, message = Outcome.INTERRUPTED, "interrupted (Ctrl-C)"
    if streamer.error is not None and outcome is Outcome.COMPLETED:
        outcome, message = Outcome.LINK_LOST, f"the setpoint stream failed: {streamer.error}"
    wall = time.monotonic() - t_begin
    if outcome is Outcome.COMPLETED:
        action = _finish(tel, streamer, opts.end, opts)
    else:
        if tel.position is not None:
            streamer.switch(_Hold(fl.local(tel.position), path.at(time.monotonic())[3]))
        action = _finish(tel, streamer, opts.on_abort, opts)
    tel.recording = False
    timing = streamer.timing()
    err = np.array(fl.errors) if fl.errors else np.zeros(1)
    lag = np.array(fl.lags) if fl.lags else np.zeros(1)
    p = tel.position
    return OffboardReport(
        outcome=outcome, message=message, autopilot=autopilot, flight_time_s=trajectory.duration_s,
        wall_time_s=wall, trajectory_time_s=fl.progress_s, timing=timing,
        max_tracking_error_m=float(err.max()), rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
        max_setpoint_error_m=float(lag.max()),
        position_ned_m=None if p is None else tuple(float(x) for x in (fl.local(p) - home)),
        mode=tel.mode_name, action=action, arm_attempts=arm_attempts,
        home_offset_ned_m=tuple(float(x) for x in home),
        track_ned_m=_track(tel.positions, t_begin, home),
    )  # fmt: skip


def _finish(tel: C.Telemetry, streamer: SetpointStreamer, end: str, opts: OffboardOptions) -> str:
    """Command the end/abort mode while the stream still holds, then stop the stream."""
    mode = END_MODES[end]
    try:
        ok = C.try_set_mode(tel, mode, deadline_s=time.monotonic() + opts.hold_timeout_s)
    except KeyboardInterrupt:
        ok = False
    finally:
        streamer.stop()
    return f"{mode} {'taken' if ok else 'NOT confirmed (vehicle may still be in ' + tel.mode_name + ')'}"


def _hold_after(tel: C.Telemetry, opts: OffboardOptions, what: str) -> None:
    C.try_set_mode(tel, END_MODES[what], deadline_s=time.monotonic() + opts.hold_timeout_s)


def _near(tel: C.Telemetry, pos_local: np.ndarray, tol_m: float) -> bool:
    p = tel.position
    return p is not None and float(np.linalg.norm(np.array([p.north_m, p.east_m, p.down_m]) - pos_local)) <= tol_m


def _ned_to_enu(x: np.ndarray) -> np.ndarray:
    return np.array([x[1], x[0], -x[2]])


def _track(samples: list[C.PositionSample], t0: float, home: np.ndarray) -> np.ndarray:
    if not samples:
        return np.zeros((0, 4))
    a = np.array([[s.received_s - t0, s.north_m, s.east_m, s.down_m] for s in samples])
    a[:, 1:] -= home
    return a
