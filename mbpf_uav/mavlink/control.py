"""Vehicle commands over a :class:`~mbpf_uav.mavlink.link.Link`: telemetry, mode, arm, takeoff.

``Telemetry`` is the one reader of the link while commands run: every wait
pumps it, so heartbeats, positions and acknowledgements are recorded
whatever the caller waits for. Every wait has a timeout; every retry loop
is bounded. Mode numbers follow docs/autopilots.md: ArduCopter's custom mode
is a plain number (GUIDED 4, LOITER 5, RTL 6, LAND 9); PX4 packs a main
mode in bits 16-23 and an AUTO sub-mode in bits 24-31, and DO_SET_MODE takes
them as param2 and param3 (the numbers: :mod:`mbpf_uav.autopilots`).
"""

from __future__ import annotations

import math
import time
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import CommandError
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.dialect import mavlink
from mbpf_uav.mavlink.statustext import StatusTexts, vehicle_said

MAV_CMD_NAV_TAKEOFF = mavlink.MAV_CMD_NAV_TAKEOFF
MAV_CMD_DO_SET_MODE = mavlink.MAV_CMD_DO_SET_MODE
MAV_CMD_COMPONENT_ARM_DISARM = mavlink.MAV_CMD_COMPONENT_ARM_DISARM
MAV_CMD_SET_MESSAGE_INTERVAL = mavlink.MAV_CMD_SET_MESSAGE_INTERVAL
MAV_CMD_REQUEST_MESSAGE = mavlink.MAV_CMD_REQUEST_MESSAGE
MAV_CMD_MISSION_START = mavlink.MAV_CMD_MISSION_START
MAV_MODE_FLAG_CUSTOM_MODE_ENABLED = mavlink.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED
MAV_MODE_FLAG_SAFETY_ARMED = mavlink.MAV_MODE_FLAG_SAFETY_ARMED
MSG_LOCAL_POSITION_NED = mavlink.MAVLINK_MSG_ID_LOCAL_POSITION_NED
MSG_HOME_POSITION = mavlink.MAVLINK_MSG_ID_HOME_POSITION
MSG_HEARTBEAT = mavlink.MAVLINK_MSG_ID_HEARTBEAT

ACK_NAMES = {
    0: "ACCEPTED", 1: "TEMPORARILY_REJECTED", 2: "DENIED", 3: "UNSUPPORTED", 4: "FAILED",
    5: "IN_PROGRESS", 6: "CANCELLED",
}  # fmt: skip

def custom_mode_of(autopilot: str, name: str) -> int:
    """The HEARTBEAT ``custom_mode`` that means mode ``name`` (the autopilot's profile)."""
    return profile_for(autopilot).custom_mode(name)


def mode_name_of(autopilot: str, custom_mode: int) -> str:
    prof = profile_for(autopilot)
    name = prof.mode_name(custom_mode)
    if name is not None:
        return name
    name = prof.other_mode_name(custom_mode)  # a pilot's or a failsafe's choice
    if name is not None:
        return name
    if len(prof.mode_shifts) > 1:  # packed numbers (PX4: main, sub)
        return f"{prof.name.upper()}({','.join(str(custom_mode >> s & 0xFF) for s in prof.mode_shifts)})"
    return f"MODE{custom_mode}"


@dataclass(frozen=True, kw_only=True)
class PositionSample:
    """One LOCAL_POSITION_NED, stamped with our monotonic clock on receipt."""

    received_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    boot_s: float | None = None  # the vehicle's own clock (time_boot_ms), None if it sent 0


class Telemetry:
    """What the vehicle last said: heartbeat, mode, armed, position, acks, status texts."""

    def __init__(self, link: Any) -> None:
        self.link = link
        self.last_heartbeat_s: float | None = None
        self.custom_mode: int | None = None
        self.armed = False
        self.position: PositionSample | None = None
        self.home_ned_m: tuple[float, float, float] | None = None
        self.acks: dict[int, tuple[int, float]] = {}  # command -> (result, received_s)
        self.texts: list[str] = []
        self._statustext = StatusTexts()
        self.positions: list[PositionSample] = []  # recorded while ``recording``
        self.recording = False

    @property
    def autopilot(self) -> str:
        return getattr(self.link, "autopilot", "generic")

    @property
    def mode_name(self) -> str:
        return "?" if self.custom_mode is None else mode_name_of(self.autopilot, self.custom_mode)

    def heartbeat_age_s(self, now_s: float | None = None) -> float:
        if self.last_heartbeat_s is None:
            return math.inf
        return (time.monotonic() if now_s is None else now_s) - self.last_heartbeat_s

    def pump(self, timeout_s: float) -> Any | None:
        """Read at most one message (waiting up to ``timeout_s``) and record it."""
        msg = self.link.recv(max(timeout_s, 0.0))
        if msg is None:
            return None
        now = time.monotonic()
        kind = msg.get_type()
        if kind == "HEARTBEAT":
            self.last_heartbeat_s = now
            self.custom_mode = int(msg.custom_mode)
            self.armed = bool(msg.base_mode & MAV_MODE_FLAG_SAFETY_ARMED)
        elif kind == "LOCAL_POSITION_NED":
            self.position = PositionSample(
                received_s=now, north_m=msg.x, east_m=msg.y, down_m=msg.z,
                vn_m_s=msg.vx, ve_m_s=msg.vy, vd_m_s=msg.vz,
                boot_s=msg.time_boot_ms / 1000.0 if msg.time_boot_ms else None,
            )  # fmt: skip
            if self.recording:
                self.positions.append(self.position)
        elif kind == "COMMAND_ACK":
            self.acks[int(msg.command)] = (int(msg.result), now)
        elif kind == "HOME_POSITION":
            self.home_ned_m = (float(msg.x), float(msg.y), float(msg.z))
        elif kind == "STATUSTEXT":
            text = self._statustext.add(msg)
            if text is not None:
                self.texts.append(text)
                del self.texts[:-20]
        return msg

    def pump_until(self, predicate, timeout_s: float) -> bool:
        """Pump until ``predicate()`` holds (True) or ``timeout_s`` passes (False)."""
        deadline = time.monotonic() + timeout_s
        while not predicate():
            remaining = deadline - time.monotonic()
            if remaining <= 0:
                return False
            self.pump(min(remaining, 0.1))
        return True


def command_long(
    tel: Telemetry,
    command: int,
    params: tuple[float, ...] = (),
    *,
    timeout_s: float = 1.5,
    attempts: int = 3,
    what: str | None = None,
) -> int:
    """Send COMMAND_LONG, resending (with a growing ``confirmation``) until acknowledged.

    Returns the MAV_RESULT. Raises CommandError when no ack arrives after
    ``attempts`` sends of ``timeout_s`` each.
    """
    p = tuple(float(x) for x in params)[:7]
    link = tel.link
    label = what or f"command {command}"
    for confirmation in range(max(attempts, 1)):
        sent = time.monotonic()
        send.command_long(link, command=command, params=p, confirmation=confirmation)
        got = tel.pump_until(lambda: tel.acks.get(command, (0, -1.0))[1] >= sent, timeout_s)  # noqa: B023 - called here
        if got:
            result = tel.acks[command][0]
            if result != 5:  # IN_PROGRESS: keep waiting for the final answer
                return result
            if tel.pump_until(lambda: tel.acks[command][0] != 5, timeout_s):
                return tel.acks[command][0]
    raise CommandError(f"{label}: no COMMAND_ACK from the vehicle after {attempts} tries of {timeout_s:g} s")


def set_mode(tel: Telemetry, name: str, *, timeout_s: float = 5.0, ack_timeout_s: float = 1.5,
             attempts: int = 3) -> None:
    """Switch to mode ``name`` and wait until the heartbeat shows it."""
    prof = profile_for(tel.autopilot)
    params = (MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, *prof.modes[name])
    want = prof.custom_mode(name)
    result = command_long(tel, MAV_CMD_DO_SET_MODE, params, what=f"switch to {name}",
                          timeout_s=ack_timeout_s, attempts=attempts)
    if result != 0:
        raise CommandError(f"switch to {name}: vehicle answered {ACK_NAMES.get(result, result)}{_said(tel)}")
    request_heartbeat(tel)
    if not tel.pump_until(lambda: tel.custom_mode == want, timeout_s):
        raise CommandError(f"switch to {name}: accepted, but the heartbeat still shows {tel.mode_name}")


def try_set_mode(tel: Telemetry, name: str, *, deadline_s: float) -> bool:
    """Keep asking for mode ``name`` until the heartbeat shows it or the deadline passes."""
    want = custom_mode_of(tel.autopilot, name)
    for _ in range(100):  # bounded: each try takes at least ~0.5 s unless it succeeds
        if tel.custom_mode == want:
            return True
        if time.monotonic() >= deadline_s:
            return False
        left = max(deadline_s - time.monotonic(), 0.1)
        try:  # one send per try, every wait inside the deadline
            set_mode(tel, name, timeout_s=min(2.0, left), ack_timeout_s=min(1.5, left), attempts=1)
            return True
        except CommandError:
            tel.pump_until(lambda: False, min(0.5, max(deadline_s - time.monotonic(), 0.0)))
    return tel.custom_mode == want


def arm(tel: Telemetry, *, timeout_s: float = 60.0, retry_s: float = 1.0,
        progress: Callable[[str], None] | None = None, progress_every_s: float = 5.0) -> int:
    """Arm, retrying once every ``retry_s`` until armed or ``timeout_s``.

    Only an arm attempt tells readiness: PX4 refuses for about 4 s after
    start ("Resolve system health failures first") without showing it in
    SYS_STATUS, and ArduCopter SITL needs 25-40 s (EKF, GPS origin). While
    refused, ``progress`` gets one line every ``progress_every_s`` naming the
    refusal and the time left. Returns the number of attempts. Raises
    CommandError naming the last refusal.
    """
    t0 = time.monotonic()
    deadline = t0 + timeout_s
    last = "no answer"
    next_note = t0 + progress_every_s
    for attempt in range(1, int(timeout_s / max(retry_s, 0.05)) + 2):
        start = time.monotonic()
        try:
            result = command_long(tel, MAV_CMD_COMPONENT_ARM_DISARM, (1,), timeout_s=1.0, attempts=1,
                                  what="arm")  # fmt: skip
        except CommandError:
            result = -1
        if result == 0:
            request_heartbeat(tel)
        if result == 0 and tel.pump_until(lambda: tel.armed, 3.0):
            return attempt
        last = ACK_NAMES.get(result, "no answer") + _said(tel)
        now = time.monotonic()
        if now >= deadline:
            break
        if progress is not None and now >= next_note:
            next_note = now + progress_every_s
            progress(f"not armable yet after {now - t0:.0f} s ({last}); retrying for up to "
                     f"{deadline - now:.0f} s more")
        tel.pump_until(lambda: False, max(retry_s - (time.monotonic() - start), 0.0))
    raise CommandError(f"arm: refused for {timeout_s:g} s, {attempt} attempts (last answer: {last}); "
                       "the vehicle is not ready (position estimate, pre-arm checks)")


def takeoff(tel: Telemetry, alt_m: float, *, timeout_s: float = 60.0, tolerance_m: float = 0.5) -> None:
    """NAV_TAKEOFF to ``alt_m`` above home, then wait until the vehicle is there."""
    result = command_long(tel, MAV_CMD_NAV_TAKEOFF, (0, 0, 0, math.nan, math.nan, math.nan, alt_m),
                          what="takeoff")  # fmt: skip
    if result != 0:
        raise CommandError(f"takeoff: vehicle answered {ACK_NAMES.get(result, result)}{_said(tel)}")
    home_d = tel.home_ned_m[2] if tel.home_ned_m else 0.0

    def high_enough() -> bool:
        return tel.position is not None and -(tel.position.down_m - home_d) >= alt_m - tolerance_m

    if not tel.pump_until(high_enough, timeout_s):
        raise CommandError(f"takeoff: not at {alt_m:g} m within {timeout_s:g} s")


def request_heartbeat(tel: Telemetry) -> None:
    """Ask for a HEARTBEAT now, so a mode or arming change shows before the next 1 Hz one (best effort)."""
    send.command_long(tel.link, command=MAV_CMD_REQUEST_MESSAGE, params=(MSG_HEARTBEAT,))


def request_streams(tel: Telemetry, *, position_hz: float = 20.0) -> None:
    """Ask for LOCAL_POSITION_NED at ``position_hz``, HOME_POSITION and a HEARTBEAT (best effort)."""
    link = tel.link
    for command, params in (
        (MAV_CMD_SET_MESSAGE_INTERVAL, (MSG_LOCAL_POSITION_NED, 1e6 / position_hz)),
        (MAV_CMD_REQUEST_MESSAGE, (MSG_HOME_POSITION,)),
        (MAV_CMD_REQUEST_MESSAGE, (MSG_HEARTBEAT,)),
    ):
        send.command_long(link, command=command, params=params)


def wait_ready(tel: Telemetry, *, timeout_s: float = 60.0, home_timeout_s: float = 3.0) -> None:
    """Wait for a heartbeat and a local position estimate; then (briefly) for the home position."""
    request_streams(tel)
    if not tel.pump_until(lambda: tel.position is not None and tel.custom_mode is not None, timeout_s):
        raise CommandError(f"vehicle not ready: no local position estimate within {timeout_s:g} s{_said(tel)}")
    tel.pump_until(lambda: tel.home_ned_m is not None, home_timeout_s)


def _said(tel: Telemetry, last: int = 1) -> str:
    """What the vehicle said last (its STATUSTEXT), to end a message with: often the reason."""
    return vehicle_said(tel.texts, last)
