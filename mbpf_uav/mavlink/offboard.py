"""Fly a :class:`~mbpf_uav.trajectory.Trajectory` in PX4 OFFBOARD or ArduPilot GUIDED.

``fly_offboard(link, trajectory, options, world=...)`` does the whole flight
and returns an :class:`OffboardReport`; it raises only for what stops a
flight while the vehicle is still on the ground
(:class:`~mbpf_uav.errors.CommandError`, :class:`~mbpf_uav.errors.OffboardError`).
Once airborne (more than :data:`AIRBORNE_M` above home), every way out (the
end, Ctrl-C, a lost heartbeat, an obstacle too close, a tracking error, a
timeout, the vehicle leaving the mode) is an outcome in the report, with the
phase it happened in (climb, path, settle) and where the vehicle was.

The flight has three parts (the protocol facts are in docs/autopilots.md). *Prepare* (per autopilot): wait for a position
estimate; ArduPilot: GUIDED, arm (retried: only an attempt tells readiness),
NAV_TAKEOFF to the path's first altitude; PX4: stream a hold setpoint first,
then OFFBOARD (PX4 refuses it without a stream), arm (retried), and climb
along :func:`~mbpf_uav.trajectory.climb_trajectory`. *Follow*: stream the
path, then hold its last point until the vehicle is there. *Finish*: the
end action (LAND, RTL or hold), or on an abort a hold (or RTL).

A hold holds: ArduPilot's LOITER descends without RC throttle, so on
ArduPilot a hold is GUIDED with a position-only target at the point to
hold (the vehicle keeps it after the stream stops); on PX4 it is Hold
(AUTO.LOITER), which holds position and altitude. When the vehicle left
the mode by itself (a failsafe or the pilot), nothing is commanded.

Safety bound. With a ``world``, every position report is checked with the
world's exact distance: closer to an obstacle than
``min_obstacle_distance_m`` (default half the clearance) aborts the flight.
``max_tracking_error_m`` (distance from the planned curve) is a backstop.

Setpoints. SET_POSITION_TARGET_LOCAL_NED, position + velocity + acceleration
feed-forward (type_mask 0x800: yaw used, yaw rate ignored; both ArduCopter
GUIDED and PX4 OFFBOARD accept it), or position + velocity (0x9C0), or
velocity only with our own position loop (0x9C7); the hold that ends a
flight on ArduPilot is position + yaw only (0x9F8).

Timing. A dedicated thread sends on an absolute schedule ``t0 + k / rate_hz``
of the monotonic clock (no drift; ticks more than one period late are
skipped and counted). The trajectory runs on the *vehicle's* clock
(``clock="vehicle"``: the ``time_boot_ms`` of LOCAL_POSITION_NED, extrapolated
by ``time_scale`` between reports), so a SITL run faster than wall time, or
one that cannot keep its speed-up, still gets the trajectory at its own
pace; ``clock="wall"`` uses the monotonic clock times ``time_scale``. The
same thread is the heartbeat watchdog: on its own clock, independent of any
receive, it switches the stream to a hold at the last known position as soon
as no heartbeat came for ``heartbeat_timeout_s``.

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

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import CommandError, OffboardError
from mbpf_uav.geo import ned_to_enu
from mbpf_uav.mavlink import control as C
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.dialect import mavlink
from mbpf_uav.trajectory import Limits, Trajectory, climb_trajectory

FRAME_LOCAL_NED = mavlink.MAV_FRAME_LOCAL_NED
# type_mask bits mean "ignore": x 1, y 2, z 4, vx 8, vy 16, vz 32, ax 64, ay 128, az 256,
# (512: the acceleration is a force; never set), yaw 1024, yaw rate 2048.
_IGNORE_POS = (mavlink.POSITION_TARGET_TYPEMASK_X_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_Y_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_Z_IGNORE)
_IGNORE_VEL = (mavlink.POSITION_TARGET_TYPEMASK_VX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_VY_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_VZ_IGNORE)
_IGNORE_ACC = (mavlink.POSITION_TARGET_TYPEMASK_AX_IGNORE | mavlink.POSITION_TARGET_TYPEMASK_AY_IGNORE
               | mavlink.POSITION_TARGET_TYPEMASK_AZ_IGNORE)
_IGNORE_YAW_RATE = mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE
MASK_POS_YAW = _IGNORE_VEL | _IGNORE_ACC | _IGNORE_YAW_RATE  # 0x9F8: a position to hold
MASK_POS_VEL_YAW = _IGNORE_ACC | _IGNORE_YAW_RATE  # 0x9C0: ignore accel and yaw rate
MASK_POS_VEL_ACC_YAW = _IGNORE_YAW_RATE  # 0x800: ignore yaw rate
MASK_VEL_YAW = _IGNORE_POS | _IGNORE_ACC | _IGNORE_YAW_RATE  # 0x9C7: ignore position, accel and yaw rate
AIRBORNE_M = 0.5  # above home by more than this: airborne (the one definition)
END_ACTIONS = ("land", "rtl", "loiter", "hold")
_MODE_OF_ACTION = {"land": "LAND", "rtl": "RTL"}


class Outcome(Enum):
    COMPLETED = "completed"  # flew the whole trajectory and started the end action
    INTERRUPTED = "interrupted"  # Ctrl-C or the caller's cancel event
    LINK_LOST = "link_lost"  # no heartbeat for heartbeat_timeout_s
    TOO_CLOSE = "too_close"  # the vehicle came closer to an obstacle than min_obstacle_distance_m
    TRACKING_ERROR = "tracking_error"  # the vehicle strayed beyond max_tracking_error_m
    TIMED_OUT = "timed_out"  # a step (climb, path, settle) did not finish in its time
    MODE_CHANGED = "mode_changed"  # the vehicle left OFFBOARD/GUIDED by itself (failsafe, pilot)


@dataclass(frozen=True, kw_only=True)
class OffboardOptions:
    """Tunables of one offboard flight (wall-clock seconds unless said otherwise)."""

    rate_hz: float = 20.0  # setpoint stream rate
    time_scale: float = 1.0  # trajectory seconds per wall second (a simulator's speedup)
    clock: str = "vehicle"  # vehicle: the trajectory runs on the vehicle's time_boot_ms | wall
    setpoint: str = "position"  # position: pos+vel(+acc) targets | velocity: our own position loop
    feed_forward_accel: bool = True  # also send the acceleration (position mode)
    velocity_gain_1_s: float = 1.0  # velocity mode: position error -> correction
    heartbeat_timeout_s: float = 3.0  # no heartbeat for this long: the link is lost
    max_tracking_error_m: float = 5.0  # distance from the planned curve that aborts the flight (backstop)
    min_obstacle_distance_m: float | None = None  # closer to an obstacle aborts; None: half the clearance
    lag_window_s: float = 5.0  # trajectory seconds behind the setpoint searched for the curve's nearest point
    on_abort: str = "hold"  # hold | rtl
    end: str = "loiter"  # land | rtl | loiter | hold (the mission's vehicle.end); loiter = hold
    ready_timeout_s: float = 60.0  # position estimate
    arm_timeout_s: float = 60.0  # arming retries (ArduCopter SITL needs 25-40 s at speed-up 1)
    takeoff_timeout_s: float = 60.0
    pre_stream_s: float = 1.0  # PX4: stream this long before asking for OFFBOARD
    mode_timeout_s: float = 10.0  # PX4: keep asking for OFFBOARD this long
    start_tolerance_m: float = 3.0  # vehicle must be this close (horizontally) to the path start
    settle_timeout_s: float = 10.0  # at the end, wait this long to reach the last setpoint
    settle_tolerance_m: float = 1.0
    hold_timeout_s: float = 15.0  # after an abort, keep asking for hold/RTL this long
    lost_link_hold_s: float = 2.0  # after a lost heartbeat, ask for hold/RTL only this long
    climb_limits: Limits | None = None  # PX4 climb; None: the trajectory's limits

    def __post_init__(self) -> None:
        if not (self.rate_hz > 0 and self.time_scale > 0):
            raise ValueError("rate_hz and time_scale must be > 0")
        if self.setpoint not in ("position", "velocity"):
            raise ValueError(f"setpoint must be 'position' or 'velocity' (got {self.setpoint!r})")
        if self.clock not in ("vehicle", "wall"):
            raise ValueError(f"clock must be 'vehicle' or 'wall' (got {self.clock!r})")
        if self.on_abort not in ("hold", "rtl"):
            raise ValueError(f"on_abort must be 'hold' or 'rtl' (got {self.on_abort!r})")
        if self.end not in END_ACTIONS:
            raise ValueError(f"end must be one of {sorted(END_ACTIONS)} (got {self.end!r})")
        if self.min_obstacle_distance_m is not None and not self.min_obstacle_distance_m >= 0:
            raise ValueError(f"min_obstacle_distance_m must be >= 0 (got {self.min_obstacle_distance_m!r})")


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
    phase: str  # where the flight ended: climb | path | settle (completed: settle)
    flight_time_s: float  # the trajectory's duration (trajectory seconds)
    wall_time_s: float  # from the first setpoint to the end or the abort
    trajectory_time_s: float  # how far along the trajectory the stream got
    timing: StreamTiming
    max_tracking_error_m: float  # distance from the planned curve (cross-track) while following the path
    rms_tracking_error_m: float
    max_setpoint_error_m: float  # |measured - current setpoint|: cross-track plus along-track lag
    min_obstacle_distance_m: float | None  # closest the vehicle came to an obstacle while airborne (None: no world)
    position_ned_m: tuple[float, float, float] | None  # last reported, relative to home
    mode: str  # the vehicle's mode at the end
    action: str  # the end or abort action commanded, and whether the vehicle took it
    arm_attempts: int
    home_offset_ned_m: tuple[float, float, float]  # HOME_POSITION in the local frame (0 if unknown)
    track_ned_m: np.ndarray = field(repr=False)  # (M, 4): wall s since start, north, east, down (rel. home)
    link_lost_after_s: float | None = None  # heartbeat age when the watchdog switched to a hold
    replans: tuple = ()  # mavlink.traffic.ReplanEvent per replan against ADS-B traffic
    traffic_events: tuple = ()  # (trajectory s, "new track ..." / "track ... expired")

    @property
    def ok(self) -> bool:
        return self.outcome is Outcome.COMPLETED

    def summary(self) -> str:
        where = "unknown" if self.position_ned_m is None else (
            f"N {self.position_ned_m[0]:.1f} E {self.position_ned_m[1]:.1f} alt {-self.position_ned_m[2]:.1f} m")  # fmt: skip
        near = "" if self.min_obstacle_distance_m is None else (
            f"closest obstacle {self.min_obstacle_distance_m:.2f} m; ")
        return (
            f"{self.outcome.value} ({self.phase}): {self.message}; vehicle at {where} in {self.mode}; "
            f"{self.action}; {near}off-path max {self.max_tracking_error_m:.2f} m "
            f"rms {self.rms_tracking_error_m:.2f} m (setpoint lag max {self.max_setpoint_error_m:.2f} m); "
            f"{self.timing.sent} setpoints at {self.timing.mean_rate_hz:.2f} Hz "
            f"(p99 jitter {self.timing.p99_jitter_ms:.2f} ms)"
            + (f"; {len(self.replans)} replan(s) for traffic" if self.replans else "")
        )


# --------------------------------------------------------------------------- clocks and sources


class _Clock:
    """Trajectory seconds at a monotonic wall time: the vehicle's clock, or the wall clock scaled."""

    def __init__(self, tel: C.Telemetry, opts: OffboardOptions) -> None:
        p = tel.position
        self.tel, self.scale = tel, opts.time_scale
        self.vehicle = opts.clock == "vehicle" and p is not None and p.boot_s is not None
        self._latest = -math.inf
        self._lock = threading.Lock()

    def now(self, wall_s: float) -> float:
        """Never earlier than a time it gave before: between two position reports the vehicle's
        clock is extrapolated at ``time_scale``, and a vehicle that runs slower (a loaded SITL) would
        otherwise make the next report step the trajectory back, and the setpoint with it."""
        p = self.tel.position
        if not (self.vehicle and p is not None and p.boot_s is not None):
            return wall_s * self.scale
        t = p.boot_s + (wall_s - p.received_s) * self.scale
        with self._lock:
            if t < self._latest:
                return self._latest
            self._latest = t
        return t

    def of_sample(self, p: C.PositionSample) -> float:
        """The trajectory-clock time at which the vehicle was at ``p``."""
        if self.vehicle and p.boot_s is not None:
            return p.boot_s
        return p.received_s * self.scale


class _Source:
    """What to send at a wall time: position, velocity, acceleration (NED, local frame), yaw."""

    position_only = False

    def at(self, wall_s: float) -> tuple[np.ndarray, np.ndarray, np.ndarray, float]:
        raise NotImplementedError


class _Hold(_Source):
    def __init__(self, pos_local: np.ndarray, yaw_rad: float, *, position_only: bool = False) -> None:
        self.pos, self.yaw = np.asarray(pos_local, float), float(yaw_rad)
        self.position_only = position_only

    def at(self, wall_s: float):
        z = np.zeros(3)
        return self.pos, z, z, self.yaw


class _Timed(_Source):
    """A trajectory started now on ``clock``, offset into the local frame."""

    def __init__(self, traj: Trajectory, clock: _Clock, offset: np.ndarray) -> None:
        self.traj, self.clock, self.offset = traj, clock, np.asarray(offset, float)
        self.t0 = clock.now(time.monotonic())
        self._curve: np.ndarray | None = None
        self._curve_t = np.zeros(0)

    def _tau(self, clock_s: float) -> float:
        return min(max(clock_s - self.t0, 0.0), self.traj.duration_s)

    def traj_time(self, wall_s: float) -> float:
        return self._tau(self.clock.now(wall_s))

    def sample_time(self, p: C.PositionSample) -> float:
        return self._tau(self.clock.of_sample(p))

    def at(self, wall_s: float):
        return self.at_traj_full(self.traj_time(wall_s))

    def at_traj_full(self, tau_s: float):
        s = self.traj.samples_at(np.array([tau_s]))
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
        lag = float(np.linalg.norm(pos_local - self.at_traj_full(tau_s)[0]))
        return min(cross, lag), lag

    def done(self, wall_s: float) -> bool:
        return self.clock.now(wall_s) - self.t0 >= self.traj.duration_s


# --------------------------------------------------------------------------- the stream


class SetpointStreamer:
    """Sends the current source's setpoint at ``rate_hz`` from its own thread; also the watchdog.

    ``switch(source)`` changes what is sent from the next tick on. In
    velocity mode, ``feedback()`` gives the latest measured position
    (local NED) and velocity for the correction. With ``heartbeat_age``
    given, every tick checks it: beyond ``heartbeat_timeout_s`` the stream
    switches to a hold at the last measured position (or the current
    setpoint) and :attr:`lost` is set, whatever the rest of the program is
    doing.
    """

    def __init__(self, link: Any, options: OffboardOptions,
                 feedback: Callable[[], tuple[np.ndarray, np.ndarray, float] | None] | None = None,
                 heartbeat_age: Callable[[], float] | None = None) -> None:
        self.link, self.opts, self.feedback = link, options, feedback
        self.heartbeat_age = heartbeat_age
        self._source: _Source | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.send_times: list[float] = []
        self.skipped = 0
        self.error: BaseException | None = None
        self.t_start = 0.0
        self.lost = threading.Event()
        self.lost_after_s: float | None = None
        self.lost_at_s: float | None = None

    def start(self, source: _Source) -> None:
        self._source = source
        self.t_start = time.monotonic()
        self._thread = threading.Thread(target=self._run, name="mbpf-offboard-stream", daemon=True)
        self._thread.start()

    def switch(self, source: _Source) -> None:
        if not self.lost.is_set():  # after a lost link the watchdog's hold stays
            self._source = source

    @property
    def source(self) -> _Source | None:
        return self._source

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
                self._watch(due)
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

    def _watch(self, due_s: float) -> None:
        if self.heartbeat_age is None or self.lost.is_set():
            return
        age = self.heartbeat_age()
        if age <= self.opts.heartbeat_timeout_s:
            return
        src = self._source
        fb = self.feedback() if self.feedback is not None else None
        if fb is not None:
            here = fb[0]
        elif src is not None:
            here = src.at(due_s)[0]
        else:
            return
        yaw = src.at(due_s)[3] if src is not None else 0.0
        self._source = _Hold(here, yaw, position_only=True)
        self.lost_after_s, self.lost_at_s = age, time.monotonic()
        self.lost.set()

    def _send(self, due_s: float) -> None:
        src = self._source
        if src is None:
            return
        pos, vel, acc, yaw = src.at(due_s)
        if src.position_only:
            mask = MASK_POS_YAW
        elif self.opts.setpoint == "velocity":
            mask = MASK_VEL_YAW
            fb = self.feedback() if self.feedback is not None else None
            if fb is not None:
                p_meas, v_meas, stamp = fb
                p_now = p_meas + v_meas * (time.monotonic() - stamp) * self.opts.time_scale
                vel = vel + self.opts.velocity_gain_1_s * (pos - p_now)
        else:
            mask = MASK_POS_VEL_ACC_YAW if self.opts.feed_forward_accel else MASK_POS_VEL_YAW
        ms = int((due_s - self.t_start) * 1000) & 0xFFFFFFFF
        send.set_position_target_local_ned(
            self.link, time_boot_ms=ms, frame=FRAME_LOCAL_NED, type_mask=mask,
            pos_ned_m=pos[:3], vel_ned_m_s=vel[:3], acc_ned_m_s2=acc[:3], yaw_rad=yaw,
        )


# --------------------------------------------------------------------------- the flight


class _Abort(Exception):
    def __init__(self, outcome: Outcome, message: str) -> None:
        super().__init__(message)
        self.outcome, self.message = outcome, message


class _Flight:
    """One flight: prepare (per autopilot), follow, finish. Internal; see :func:`fly_offboard`."""

    def __init__(self, link: Any, traj: Trajectory, opts: OffboardOptions, world: Any,
                 cancel: threading.Event | None, say: Callable[[str], None], traffic: Any = None) -> None:
        self.link, self.traj, self.opts, self.world, self.cancel, self.say = link, traj, opts, world, cancel, say
        self.traffic = traffic  # mavlink.traffic.TrafficGuard: may switch self.path while it is flown
        self.path: _Timed | None = None
        self.deadline_extra_s = 0.0  # wall seconds a replan added to the flight
        self.autopilot = getattr(link, "autopilot", "generic")
        self.profile = profile_for(self.autopilot)
        if self.profile.offboard_mode is None:
            raise OffboardError(f"offboard flight needs ArduPilot or PX4 (the vehicle is {self.autopilot})")
        self.guided = self.profile.offboard_mode
        self.tel = C.Telemetry(link)
        self.tel.last_heartbeat_s = time.monotonic()  # connect() has just seen one
        self.home = np.zeros(3)
        self.errors: list[float] = []
        self.lags: list[float] = []
        self.min_dist = math.inf
        self.progress_s = 0.0
        self.phase = "climb"
        self.wanted_mode = ""
        self.arm_attempts = 0
        self.t_begin = 0.0
        self.yaw = float(traj.state_at(0.0).yaw_rad)
        if world is None:
            self.min_allowed = None
        elif opts.min_obstacle_distance_m is not None:
            self.min_allowed = float(opts.min_obstacle_distance_m)
        else:
            self.min_allowed = float(world.clearance_m) / 2.0
        self.streamer = SetpointStreamer(link, opts, self._feedback, self.tel.heartbeat_age_s)
        self.clock: _Clock | None = None

    # ---- helpers

    def local(self, p: C.PositionSample) -> np.ndarray:
        return np.array([p.north_m, p.east_m, p.down_m])

    def here(self) -> np.ndarray:
        assert self.tel.position is not None
        return self.local(self.tel.position)

    def height_m(self) -> float:
        p = self.tel.position
        return -math.inf if p is None else float(self.home[2] - p.down_m)

    def airborne(self) -> bool:
        return self.tel.armed and self.height_m() > AIRBORNE_M

    def _feedback(self):
        p = self.tel.position
        if p is None:
            return None
        return self.local(p), np.array([p.vn_m_s, p.ve_m_s, p.vd_m_s]), p.received_s

    def watch(self, source: _Source | None, until: Callable[[], bool], timeout_s: float, *,
              track: bool, what: str) -> None:
        """Pump telemetry until ``until()``; raise _Abort on any reason to stop."""
        tel, opts = self.tel, self.opts
        deadline = time.monotonic() + timeout_s
        last_checked: C.PositionSample | None = None
        for _ in range(10_000_000):  # bounded: the deadline ends it long before
            if until():
                return
            if time.monotonic() > deadline + self.deadline_extra_s:
                raise _Abort(Outcome.TIMED_OUT, f"{what} did not finish within {timeout_s:.1f} s")
            if self.cancel is not None and self.cancel.is_set():
                raise _Abort(Outcome.INTERRUPTED, "cancelled")
            if self.streamer.lost.is_set():
                raise _Abort(Outcome.LINK_LOST, f"no heartbeat for {self.streamer.lost_after_s:.1f} s")
            msg = tel.pump(0.02)
            if self.traffic is not None:
                source = self.traffic.step(self, msg, source)
            if tel.heartbeat_age_s() > opts.heartbeat_timeout_s:
                raise _Abort(Outcome.LINK_LOST, f"no heartbeat for {tel.heartbeat_age_s():.1f} s")
            if self.wanted_mode and tel.custom_mode is not None and tel.mode_name != self.wanted_mode:
                # its last words give the reason of a failsafe ("Failsafe activated: ...", a sensor lost)
                raise _Abort(Outcome.MODE_CHANGED,
                             f"the vehicle left {self.wanted_mode} (now {tel.mode_name}){C._said(tel, last=3)}")  # noqa: SLF001
            pos = tel.position
            if pos is None or pos is last_checked:
                continue
            last_checked = pos
            self._check_obstacles(pos)
            if isinstance(source, _Timed):
                tau = source.sample_time(pos)
                err, lag = source.errors(self.local(pos), tau, opts.lag_window_s)
                if track:
                    self.errors.append(err)
                    self.lags.append(lag)
                    self.progress_s = tau
                if err > opts.max_tracking_error_m:
                    raise _Abort(Outcome.TRACKING_ERROR,
                                 f"{err:.2f} m off the planned path (limit {opts.max_tracking_error_m:g} m)")

    def _check_obstacles(self, pos: C.PositionSample) -> None:
        if self.world is None or not self.airborne():
            return
        enu = ned_to_enu(self.local(pos) - self.home)
        reach = (self.min_allowed or 0.0) + 20.0
        d = float(self.world.signed_distance(enu[None, :], reach)[0])
        self.min_dist = min(self.min_dist, d)
        if self.min_allowed is not None and d < self.min_allowed:
            raise _Abort(Outcome.TOO_CLOSE, f"{d:.2f} m from an obstacle (limit {self.min_allowed:.2f} m, "
                                            "half the clearance)" if self.opts.min_obstacle_distance_m is None
                         else f"{d:.2f} m from an obstacle (limit {self.min_allowed:.2f} m)")

    # ---- prepare

    def prepare(self) -> None:
        """Everything that may fail on the ground: raises CommandError / OffboardError."""
        opts, tel = self.opts, self.tel
        C.wait_ready(tel, timeout_s=opts.ready_timeout_s)
        self.home = np.array(tel.home_ned_m) if tel.home_ned_m is not None else np.zeros(3)
        first = self.traj.state_at(0.0)
        self.start_local = np.array([first.north_m, first.east_m, first.down_m]) + self.home
        off = float(np.hypot(*(self.here() - self.start_local)[:2]))
        if off > opts.start_tolerance_m:
            raise OffboardError(
                f"the vehicle is {off:.1f} m from the path start (limit {opts.start_tolerance_m:g} m):"
                " fly it there first, or plan from where it is"
            )
        self.clock = _Clock(tel, opts)
        tel.recording = True
        self.t_begin = time.monotonic()

    def arm(self) -> None:
        if self.tel.armed:
            return
        self.arm_attempts = C.arm(self.tel, timeout_s=self.opts.arm_timeout_s, progress=self.say)
        self.say(f"armed after {self.arm_attempts} attempt(s)")

    def start(self) -> None:
        """Get into the offboard mode, armed, the way this autopilot needs (its profile's ``offboard_start``)."""
        if self.profile.offboard_start == "takeoff_first":
            self.take_off_first()
            self.wanted_mode = self.guided  # also when it was airborne already (no takeoff then)
        else:
            self.stream_first()

    def take_off_first(self) -> None:
        """GUIDED, arm, NAV_TAKEOFF to the path's first altitude (ArduPilot's own vertical climb)."""
        tel, opts = self.tel, self.opts
        C.set_mode(tel, self.guided)
        self.say(self.guided)
        alt = float(self.home[2] - self.start_local[2])
        if self.airborne():
            return
        self.arm()
        result = C.command_long(tel, C.MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, alt),
                                what="takeoff")  # fmt: skip
        if result != 0:
            raise CommandError(f"takeoff: vehicle answered {C.ACK_NAMES.get(result, result)}{C._said(tel)}")  # noqa: SLF001
        self.wanted_mode = self.guided
        self.watch(None, lambda: self.height_m() >= alt - 0.5, opts.takeoff_timeout_s, track=False,
                   what=f"the takeoff to {alt:.1f} m")
        self.say(f"took off to {alt:.1f} m")

    def stream_first(self) -> None:
        """Stream a hold first, then OFFBOARD, then arm (PX4 refuses OFFBOARD without a stream)."""
        tel, opts = self.tel, self.opts
        self.streamer.start(_Hold(self.here(), self.yaw))
        tel.pump_until(lambda: False, opts.pre_stream_s)
        if not C.try_set_mode(tel, self.guided, deadline_s=time.monotonic() + opts.mode_timeout_s):
            raise CommandError(f"{self.guided} refused for {opts.mode_timeout_s:g} s{C._said(tel)}")  # noqa: SLF001
        self.say(self.guided)
        self.wanted_mode = self.guided
        self.arm()

    def climb(self) -> None:
        """Fly :func:`climb_trajectory` from where the vehicle is to the path start, then settle there.

        The path starts only once the vehicle is at its start and nearly at rest
        (ArduPilot's NAV_TAKEOFF ends still climbing: starting the path then
        carries the overshoot into it).
        """
        here_enu = ned_to_enu(self.here() - self.home)
        start_enu = ned_to_enu(self.start_local - self.home)
        limit_s = self.opts.takeoff_timeout_s
        if np.linalg.norm(start_enu - here_enu) > 0.05:
            climb = climb_trajectory(here_enu, start_enu, self.opts.climb_limits or self.traj.limits, yaw=self.yaw)
            src: _Source = _Timed(climb, self._clock(), self.home)
            limit_s += climb.duration_s / self.opts.time_scale
        else:
            src = _Hold(self.start_local, self.yaw)
        self._stream(src)
        done = src.done if isinstance(src, _Timed) else (lambda _now: True)
        self.watch(src, lambda: done(time.monotonic()) and self._near(self.start_local) and self._slow(),
                   limit_s, track=False, what="the climb to the path start")
        self.say(f"at the path start, {float(self.home[2] - self.start_local[2]):.1f} m up")

    def _clock(self) -> _Clock:
        """The trajectory clock, set once the vehicle's telemetry is in (before any trajectory starts)."""
        if self.clock is None:
            raise RuntimeError("offboard: a trajectory was started before the telemetry clock was set")
        return self.clock

    def _slow(self, speed_m_s: float = 0.3) -> bool:
        p = self.tel.position
        return p is not None and math.sqrt(p.vn_m_s**2 + p.ve_m_s**2 + p.vd_m_s**2) <= speed_m_s

    def _stream(self, src: _Source) -> None:
        if self.streamer.running:
            self.streamer.switch(src)
        else:
            self.streamer.start(src)

    def _near(self, pos_local: np.ndarray) -> bool:
        p = self.tel.position
        return p is not None and float(np.linalg.norm(self.local(p) - pos_local)) <= self.opts.settle_tolerance_m

    # ---- follow

    def follow(self) -> None:
        opts = self.opts
        path = _Timed(self.traj, self._clock(), self.home)
        self.path = path
        self._stream(path)
        self.phase = "path"
        self.say("following the path")
        self.watch(path, lambda: self.path is not None and self.path.done(time.monotonic()),
                   self.traj.duration_s / opts.time_scale + 60.0, track=True, what="the path")
        self.progress_s = self.traj.duration_s
        self.phase = "settle"
        path = self.path  # a replan may have switched it
        end_pos, _, _, yaw = path.at_traj_full(path.traj.duration_s)
        self.streamer.switch(_Hold(end_pos, yaw))
        self.watch(path, lambda: self._near(end_pos), opts.settle_timeout_s, track=False,
                   what="the stop at the path's end")

    # ---- finish

    def hold(self, pos_local: np.ndarray, deadline_s: float) -> str:
        """Hold at ``pos_local``: GUIDED + position target (ArduPilot), Hold mode (PX4)."""
        tel = self.tel
        self.streamer.switch(_Hold(pos_local, self._yaw_now(), position_only=True))
        if not self.streamer.running:
            self.streamer.start(_Hold(pos_local, self._yaw_now(), position_only=True))
        rel = pos_local - self.home
        at = f"N {rel[0]:.1f} E {rel[1]:.1f} alt {-rel[2]:.1f} m"
        if self.profile.hold == "position_target":
            C.try_set_mode(tel, self.guided, deadline_s=deadline_s)
            # let a few targets arrive (a position-only target stays after the stream stops), and
            # judge by a fresh heartbeat, not by the last one heard
            t_fresh = time.monotonic()
            tel.pump_until(lambda: (time.monotonic() - t_fresh >= max(5.0 / self.opts.rate_hz, 0.3)
                                    and tel.heartbeat_age_s() <= 1.5), max(deadline_s - time.monotonic(), 0.0))
            ok = tel.mode_name == "GUIDED" and tel.heartbeat_age_s() <= self.opts.heartbeat_timeout_s
            self.streamer.stop()
            return f"GUIDED hold at {at} {'taken' if ok else 'NOT confirmed (vehicle in ' + tel.mode_name + ')'}"
        ok = C.try_set_mode(tel, "LOITER", deadline_s=deadline_s)
        self.streamer.stop()
        return f"Hold (LOITER) at {at} {'taken' if ok else 'NOT confirmed (vehicle in ' + tel.mode_name + ')'}"

    def _yaw_now(self) -> float:
        src = self.streamer.source
        return src.at(time.monotonic())[3] if src is not None else self.yaw

    def act(self, what: str, deadline_s: float, at: np.ndarray) -> str:
        """The end or abort action ``what`` (land, rtl, loiter/hold), commanded while the stream holds."""
        if what in ("loiter", "hold"):
            return self.hold(at, deadline_s)
        mode = _MODE_OF_ACTION[what]
        try:
            ok = C.try_set_mode(self.tel, mode, deadline_s=deadline_s)
        finally:
            self.streamer.stop()
        return f"{mode} {'taken' if ok else 'NOT confirmed (vehicle may still be in ' + self.tel.mode_name + ')'}"

    def finish(self, outcome: Outcome, message: str) -> str:
        opts, tel = self.opts, self.tel
        now = time.monotonic()
        try:
            if outcome is Outcome.COMPLETED:
                assert self.path is not None  # set by follow(), which completed
                end_pos = self.path.at_traj_full(self.path.traj.duration_s)[0]
                return self.act(opts.end, now + opts.hold_timeout_s, end_pos)
            if outcome is Outcome.MODE_CHANGED:
                self.streamer.stop()
                return f"nothing commanded: the vehicle (or its pilot) chose {tel.mode_name}"
            here = self.here() if tel.position is not None else self.start_local
            if outcome is Outcome.LINK_LOST:
                src = self.streamer.source
                at = src.pos if isinstance(src, _Hold) else here
                done = self.act(opts.on_abort, now + opts.lost_link_hold_s, at)
                age = tel.heartbeat_age_s()
                if age > opts.heartbeat_timeout_s:  # nothing heard: whatever it says, it is unconfirmed
                    head = done.split(" taken")[0].split(" NOT confirmed")[0]
                    return f"{head} sent, NOT confirmed (link lost: no heartbeat for {age:.1f} s)"
                return f"{done} (after the link came back)"
            return self.act(opts.on_abort, now + opts.hold_timeout_s, here)
        except KeyboardInterrupt:
            self.streamer.stop()
            return "interrupted while commanding the end action"
        finally:
            self.streamer.stop()

    def report(self, outcome: Outcome, message: str, action: str, wall_s: float) -> OffboardReport:
        tel = self.tel
        tel.recording = False
        err = np.array(self.errors) if self.errors else np.zeros(1)
        lag = np.array(self.lags) if self.lags else np.zeros(1)
        p = tel.position
        return OffboardReport(
            outcome=outcome, message=message, autopilot=self.autopilot, phase=self.phase,
            flight_time_s=self.traj.duration_s, wall_time_s=wall_s, trajectory_time_s=self.progress_s,
            timing=self.streamer.timing(),
            max_tracking_error_m=float(err.max()), rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
            max_setpoint_error_m=float(lag.max()),
            min_obstacle_distance_m=None if self.world is None else float(self.min_dist),
            position_ned_m=None if p is None else _xyz(self.local(p) - self.home),
            mode=tel.mode_name, action=action, arm_attempts=self.arm_attempts,
            home_offset_ned_m=_xyz(self.home),
            track_ned_m=_track(tel.positions, self.t_begin, self.home),
            link_lost_after_s=self.streamer.lost_after_s,
            replans=() if self.traffic is None else tuple(self.traffic.replans),
            traffic_events=() if self.traffic is None else tuple(self.traffic.events),
        )  # fmt: skip


def fly_offboard(
    link: Any,
    trajectory: Trajectory,
    options: OffboardOptions | None = None,
    *,
    world: Any = None,
    cancel: threading.Event | None = None,
    on_event: Callable[[str], None] | None = None,
    traffic: Any = None,
) -> OffboardReport:
    """Take off, fly ``trajectory`` (NED relative to home) and finish with the end action.

    Parameters
    ----------
    link : mbpf_uav.mavlink.link.Link
        Connected; its ``autopilot`` is "ardupilot" or "px4".
    trajectory : Trajectory
    options : OffboardOptions
    world : World, optional
        The mission's world: every position report is checked against its
        exact distance (abort below ``min_obstacle_distance_m``).
    cancel : threading.Event, optional
        Set it to stop the flight as Ctrl-C would (the vehicle then holds).
    on_event : callable, optional
        Receives one line per step ("armed", "OFFBOARD", ...), for the CLI.
    traffic : mavlink.traffic.TrafficGuard, optional
        Listens for ADSB_VEHICLE on the link and re-times the path in flight
        to keep clear of other aircraft (see that module).

    Raises
    ------
    OffboardError
        Unknown autopilot, or the vehicle too far from the path start.
    CommandError
        Not ready, not armable, takeoff or mode refused (still on the ground).
    """
    opts = options or OffboardOptions()
    fl = _Flight(link, trajectory, opts, world, cancel, on_event or (lambda _msg: None), traffic)
    fl.prepare()
    outcome, message = Outcome.COMPLETED, "flew the whole path"
    try:
        try:
            fl.start()  # per autopilot, from its profile
            fl.climb()
            fl.follow()
        except (_Abort, CommandError, KeyboardInterrupt) as exc:
            if not fl.airborne():  # still on the ground: nothing flew; say why, leave it there
                fl.streamer.stop()
                if isinstance(exc, _Abort):
                    raise CommandError(f"before takeoff: {exc.message} (vehicle in {fl.tel.mode_name}, on the ground)") from None
                raise
            if isinstance(exc, _Abort):
                outcome, message = exc.outcome, exc.message
            elif isinstance(exc, KeyboardInterrupt):
                outcome, message = Outcome.INTERRUPTED, "interrupted (Ctrl-C)"
            else:
                outcome, message = Outcome.TIMED_OUT, str(exc)
    except BaseException:
        fl.streamer.stop()
        raise
    if fl.streamer.error is not None and outcome is Outcome.COMPLETED:
        outcome, message = Outcome.LINK_LOST, f"the setpoint stream failed: {fl.streamer.error}"
    if outcome is not Outcome.COMPLETED:
        fl.say(f"{outcome.value} ({fl.phase}): {message}")
    wall = time.monotonic() - fl.t_begin
    action = fl.finish(outcome, message)
    return fl.report(outcome, message, action, wall)


def _xyz(v: Any) -> tuple[float, float, float]:
    return float(v[0]), float(v[1]), float(v[2])


def _track(samples: list[C.PositionSample], t0: float, home: np.ndarray) -> np.ndarray:
    if not samples:
        return np.zeros((0, 4))
    a = np.array([[s.received_s - t0, s.north_m, s.east_m, s.down_m] for s in samples])
    a[:, 1:] -= home
    return a
