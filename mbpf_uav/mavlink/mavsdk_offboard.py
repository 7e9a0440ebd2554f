"""The same timed setpoints through MAVSDK's offboard plugin (``--backend mavsdk``, PX4 only).

Pinned to ``mavsdk`` >= 4, < 5 (native binding). Our absolute monotonic
schedule calls ``Offboard.set_position_velocity_ned`` once per tick; note
that MAVSDK itself also resends the last setpoint at 20 Hz, so what the
vehicle receives is the union of both. Yaw goes to MAVSDK in degrees.
MAVSDK decides arming and mode switching itself (``Offboard.start`` sends
PX4's OFFBOARD switch), which is why ArduPilot is refused here: use the
pymavlink backend for GUIDED.
"""

from __future__ import annotations

import math
import time
from typing import Any

import numpy as np

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import OffboardError
from mbpf_uav.geo import ned_to_enu
from mbpf_uav.mavlink.link import Endpoint, check_endpoint, parse_endpoint
from mbpf_uav.mavlink.mavsdk_backend import mavsdk_module, open_autopilot, release_mavsdk
from mbpf_uav.mavlink.offboard import OffboardOptions, OffboardReport, Outcome, StreamTiming
from mbpf_uav.trajectory import Trajectory, climb_trajectory


class MavsdkSystem:
    """One MAVSDK instance and its first autopilot, with the offboard, action and telemetry plugins."""

    def __init__(self, url: str | Endpoint, *, sysid: int = 255, compid: int = 190,
                 heartbeat_timeout_s: float = 10.0, target_system: int | None = None):
        mavsdk = mavsdk_module()  # the extra installed, and the 4.x binding
        from mavsdk.plugins.action.action import Action
        from mavsdk.plugins.offboard.offboard import Offboard
        from mavsdk.plugins.telemetry.telemetry import Telemetry

        endpoint = check_endpoint(url if isinstance(url, Endpoint) else parse_endpoint(url))
        self.log: list[str] = []
        mavsdk.log_subscribe(self._log)
        system = open_autopilot(self, endpoint, sysid=sysid, compid=compid,
                                heartbeat_timeout_s=heartbeat_timeout_s, target_system=target_system)
        self.system = system
        kind = system.autopilot_type().name.lower()
        self.autopilot = profile_for(kind).name  # ardupilot, px4 or generic
        self.offboard, self.action, self.telemetry = Offboard(system), Action(system), Telemetry(system)

    def _log(self, level: Any, message: str, file: Any, line: int) -> bool:
        self.log.append(f"{getattr(level, 'name', level)}: {message}")
        del self.log[:-50]
        return True

    def send(self, pos_ned: np.ndarray, vel_ned: np.ndarray, yaw_rad: float) -> None:
        from mavsdk.plugins.offboard.offboard import PositionNedYaw, VelocityNedYaw

        yaw_deg = math.degrees(yaw_rad)
        self.offboard.set_position_velocity_ned(
            PositionNedYaw(north_m=float(pos_ned[0]), east_m=float(pos_ned[1]), down_m=float(pos_ned[2]),
                           yaw_deg=yaw_deg),
            VelocityNedYaw(north_m_s=float(vel_ned[0]), east_m_s=float(vel_ned[1]), down_m_s=float(vel_ned[2]),
                           yaw_deg=yaw_deg),
        )  # fmt: skip

    def position_ned(self) -> np.ndarray:
        pv = self.telemetry.position_velocity_ned()
        return np.array([pv.position.north_m, pv.position.east_m, pv.position.down_m])

    def wait_position(self, timeout_s: float) -> np.ndarray:
        """The first finite local position (polled every 50 ms); OffboardError after ``timeout_s``."""
        deadline = time.monotonic() + timeout_s
        while time.monotonic() < deadline:
            p = self.position_ned()
            if np.all(np.isfinite(p)):
                return p
            time.sleep(0.05)
        raise OffboardError(f"no local position estimate from the vehicle within {timeout_s:g} s (MAVSDK)")

    def close(self) -> None:
        release_mavsdk(self)


def stream(sys_: MavsdkSystem, traj: Trajectory, rate_hz: float, *, time_scale: float = 1.0,
           offset_ned: np.ndarray | None = None, tick=None) -> tuple[StreamTiming, list[float]]:
    """Call MAVSDK once per tick of the absolute schedule for the whole trajectory.

    ``tick(traj_time_s)`` runs after each send; it may raise to stop. Returns
    the timing of our calls and their monotonic times.
    """
    off = np.zeros(3) if offset_ned is None else np.asarray(offset_ned, float)
    period = 1.0 / rate_hz
    n = int(math.ceil(traj.duration_s / time_scale * rate_hz)) + 1
    t0 = time.monotonic()
    times: list[float] = []
    skipped = 0
    k = 0
    while k < n:  # bounded by the tick count
        due = t0 + k * period
        remaining = due - time.monotonic()
        if remaining > 0:
            time.sleep(remaining)
        tau = min((due - t0) * time_scale, traj.duration_s)
        s = traj.samples_at(np.array([tau]))
        sys_.send(s.pos_ned_m[0] + off, s.vel_ned_m_s[0], float(s.yaw_rad[0]))
        times.append(time.monotonic())
        if tick is not None:
            tick(tau)
        k += 1
        late = time.monotonic() - (t0 + k * period)
        if late > period:
            skip = int(late / period)
            skipped += skip
            k += skip
    return StreamTiming.from_times(np.array(times), rate_hz, skipped), times


def fly_mavsdk(url: str, trajectory: Trajectory, options: OffboardOptions | None = None, *,
               on_event=None, sysid: int = 255, compid: int = 190, heartbeat_timeout_s: float = 10.0,
               target_system: int | None = None) -> OffboardReport:
    """Arm, start offboard, climb and fly ``trajectory`` through MAVSDK (PX4), then the end action.

    ``sysid``/``compid`` are ours (MAVSDK sends from them); ``target_system``
    picks the autopilot when several are heard (None: the first).
    """
    opts = options or OffboardOptions()
    say = on_event or (lambda _m: None)
    sys_ = MavsdkSystem(url, sysid=sysid, compid=compid, heartbeat_timeout_s=heartbeat_timeout_s,
                        target_system=target_system)
    t_begin = time.monotonic()
    errors: list[float] = []
    progress = [0.0]
    outcome, message = Outcome.COMPLETED, "flew the whole path"
    try:
        if profile_for(sys_.autopilot).offboard_start != "stream_first":  # MAVSDK's Offboard is PX4's
            raise OffboardError("--backend mavsdk flies PX4 OFFBOARD only; use --backend pymavlink for ArduPilot")
        here = sys_.wait_position(opts.ready_timeout_s)
        first = trajectory.state_at(0.0)
        start = np.array([first.north_m, first.east_m, first.down_m])
        if float(np.hypot(*(here - start)[:2])) > opts.start_tolerance_m:
            raise OffboardError("the vehicle is too far from the path start; fly it there first")
        sys_.send(here, np.zeros(3), first.yaw_rad)
        time.sleep(opts.pre_stream_s)  # MAVSDK resends at 20 Hz meanwhile: PX4 needs the stream first
        sys_.offboard.start()
        say("OFFBOARD (MAVSDK)")
        sys_.action.arm()
        say("armed")
        climb = climb_trajectory(ned_to_enu(here), ned_to_enu(start),
                                 trajectory.limits, yaw=first.yaw_rad)  # fmt: skip
        stream(sys_, climb, opts.rate_hz, time_scale=opts.time_scale)
        say("following the path")

        def tick(tau: float) -> None:
            progress[0] = tau
            err = float(np.linalg.norm(sys_.position_ned() - _pos(trajectory, tau)))
            errors.append(err)

        timing, _ = stream(sys_, trajectory, opts.rate_hz, time_scale=opts.time_scale, tick=tick)
    except KeyboardInterrupt:
        outcome, message, timing = Outcome.INTERRUPTED, "interrupted (Ctrl-C)", StreamTiming.from_times(np.zeros(0), opts.rate_hz)
    except BaseException:
        sys_.close()  # release the native MAVSDK instance now, not in a later garbage collection
        raise
    try:
        action = {"land": "land", "rtl": "return_to_launch"}.get(opts.end if outcome is Outcome.COMPLETED else opts.on_abort, "hold")
        getattr(sys_.action, action)()
        action_text = f"{action} accepted"
    except Exception as exc:  # noqa: BLE001 - MAVSDK raises its own ActionError
        action_text = f"{action} failed: {exc}"
    pos = sys_.position_ned()
    sys_.close()
    err = np.array(errors) if errors else np.zeros(1)
    return OffboardReport(
        outcome=outcome, message=message, autopilot="px4", phase="settle" if outcome is Outcome.COMPLETED else "path",
        flight_time_s=trajectory.duration_s, min_obstacle_distance_m=None,
        wall_time_s=time.monotonic() - t_begin, trajectory_time_s=progress[0], timing=timing,
        max_tracking_error_m=float(err.max()), rms_tracking_error_m=float(np.sqrt(np.mean(err**2))),
        max_setpoint_error_m=float(err.max()), position_ned_m=(float(pos[0]), float(pos[1]), float(pos[2])),
        mode="?", action=action_text, arm_attempts=1, home_offset_ned_m=(0.0, 0.0, 0.0),
        track_ned_m=np.zeros((0, 4)),
    )  # fmt: skip


def _pos(traj: Trajectory, tau: float) -> np.ndarray:
    return traj.samples_at(np.array([tau])).pos_ned_m[0]
