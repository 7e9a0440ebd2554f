"""The flight logic: modes, arming, commands, setpoints and AUTO missions.

Everything here is pure state: it is stepped by :class:`SimVehicle` with
two times, ``sim_t`` (flight, runs at ``speedup``) and ``proto_t``
(timers that judge the ground station's pace, see ``config.py``). It
sends nothing itself; it reports events through the ``text`` and
``reached`` callbacks and returns MAV_RESULT codes for commands.

Behaviour follows ArduCopter and PX4 where a planner could trip over it:
ArduPilot will not arm in AUTO/RTL/LAND, refuses AUTO on the ground
without a NAV_TAKEOFF first, ignores GUIDED targets until it has taken
off, and drops a velocity target after ``GUID_TIMEOUT`` (3 s); PX4 refuses
OFFBOARD unless setpoints already stream at >= 2 Hz, falls back to Hold 1 s
after the stream stops, and takes NAV_TAKEOFF's param7 as AMSL.
"""

from __future__ import annotations

import math
from collections import deque
from collections.abc import Callable
from dataclasses import dataclass

from sitl_fixtures import geo
from sitl_fixtures import item_rules as R
from sitl_fixtures import modes as M
from sitl_fixtures.config import TIMER_EVENTS_KEPT, SimConfig
from sitl_fixtures.dynamics import Limits, PointMass, goto_velocity, norm

# MAV_RESULT
ACCEPTED, TEMPORARILY_REJECTED, DENIED, UNSUPPORTED, FAILED = 0, 1, 2, 3, 4

# MAV_CMD
CMD_NAV_RETURN_TO_LAUNCH = 20
CMD_NAV_LAND = 21
CMD_NAV_TAKEOFF = 22
CMD_DO_SET_MODE = 176
CMD_MISSION_START = 300
CMD_COMPONENT_ARM_DISARM = 400
FORCE_MAGIC = 21196

# SET_POSITION_TARGET type_mask bits (set = ignore)
POS_IGNORE = 0b000000111
VEL_IGNORE = 0b000111000

# MAV_FRAME for setpoints
FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED = 1, 7, 8, 9

# PX4 wants the setpoint stream at >= 2 Hz before OFFBOARD: two within this window.
OFFBOARD_STREAM_WINDOW_S = 1.0

Vec = tuple[float, float, float]


@dataclass
class _Target:
    """A GUIDED/OFFBOARD setpoint."""

    kind: str  # "pos" or "vel"
    value: Vec
    start: Vec  # where the vehicle was when the target arrived (segment start)
    proto_t: float  # when it arrived (protocol time)


class Autopilot:
    """State machine of one simulated quadrotor."""

    def __init__(
        self,
        config: SimConfig,
        *,
        mission_items: Callable[[], list[dict]],
        text: Callable[[str, int], None],
        reached: Callable[[int], None],
    ) -> None:
        self.cfg = config
        self.ap = config.autopilot
        self.profile = config.profile
        self._items = mission_items
        self._text = text
        self._reached = reached
        self.body = PointMass(Limits(max_speed_m_s=config.max_speed_m_s,
                                     max_climb_m_s=config.max_climb_m_s,
                                     max_descent_m_s=config.max_descent_m_s,
                                     max_accel_m_s2=config.max_accel_m_s2))
        self.mode: M.Mode = M.initial(self.ap)
        self.armed = False
        self.took_off = False  # airborne at least once since arming
        self.armed_at_proto_t = 0.0
        self.hold_point: Vec = (0.0, 0.0, 0.0)
        self.target: _Target | None = None
        self.setpoint_times: list[float] = []  # protocol times of recent setpoints
        self.climb_to_m: float | None = None  # takeoff: target height above home
        self.failsafe = False
        # timer-driven events as (name, protocol time it fired, protocol time it counts from)
        self.timer_events: deque[tuple[str, float, float]] = deque(maxlen=TIMER_EVENTS_KEPT)
        # mission execution
        self.mission_seq = 1 if self.profile.home_at_seq0 else 0
        self.mission_speed_m_s: float | None = None
        self._leg_start: Vec | None = None
        self._hold_until: float | None = None
        self._mission_done = False
        self._rtl_phase: str | None = None
        self._rtl_alt = 0.0
        self.rtl_alt_m = self.profile.rtl_alt_m  # the vehicle's return-altitude parameter, in metres
        self._rtl_start: Vec = (0.0, 0.0, 0.0)
        self._prev_goal: Vec | None = None  # the last reached waypoint: start of the next leg
        self._jumps: dict[int, int] = {}  # DO_JUMP seq -> repeats left (-1: for ever)
        self._climb_first: Vec | None = None  # PX4: vertical climb before the first leg

    # ---- derived state ------------------------------------------------------
    @property
    def pos(self) -> Vec:
        return self.body.pos

    @property
    def airborne(self) -> bool:
        return self.body.pos[2] < -0.2

    @property
    def base_mode(self) -> int:
        return self.mode.base_flags | (M.SAFETY_ARMED if self.armed else 0)

    def mission_running(self) -> bool:
        return self.armed and self.mode.behaviour == M.Behaviour.MISSION

    # ---- commands -----------------------------------------------------------
    def command(self, cmd: int, p: list[float], sim_t: float, proto_t: float) -> int:
        """Run a COMMAND_LONG/COMMAND_INT; returns its MAV_RESULT."""
        if cmd == CMD_COMPONENT_ARM_DISARM:
            if p[0] == 1.0:
                return self._arm(sim_t, proto_t)
            if p[0] == 0.0:
                return self._disarm(force=int(p[1]) == FORCE_MAGIC)
            return FAILED
        if cmd == CMD_DO_SET_MODE:
            return self.set_mode(int(p[0]), int(p[1]), int(p[2]), proto_t)
        if cmd == CMD_NAV_TAKEOFF:
            return self._takeoff(p[6], proto_t)
        if cmd == CMD_MISSION_START:
            return self._mission_start(proto_t)
        if cmd == CMD_NAV_RETURN_TO_LAUNCH:
            return self._switch(M.by_name(self.ap, "RTL"), proto_t)
        if cmd == CMD_NAV_LAND:
            return self._switch(M.by_name(self.ap, "LAND"), proto_t)
        return UNSUPPORTED

    def _reject(self) -> int:
        return FAILED if self.ap == "ardupilot" else TEMPORARILY_REJECTED

    def _arm(self, sim_t: float, proto_t: float) -> int:
        if self.armed:
            return ACCEPTED
        if sim_t < self.cfg.arm_delay_s:
            self._text("PreArm: Need Position Estimate" if self.ap == "ardupilot"
                       else "Arming denied: Resolve system health failures first", 2)
            return self._reject()
        if not self.mode.armable:
            self._text("Arm: Mode not armable" if self.ap == "ardupilot"
                       else "Arming denied: not in an armable mode", 2)
            return self._reject()
        self.armed = True
        self.took_off = False
        self.armed_at_proto_t = proto_t
        self.hold_point = self.pos
        self._text("Arming motors" if self.ap == "ardupilot" else "Armed by external command", 6)
        return ACCEPTED

    def _disarm(self, *, force: bool) -> int:
        if not self.armed:
            return ACCEPTED
        if self.airborne and not force:
            self._text("Disarm: vehicle is flying" if self.ap == "ardupilot"
                       else "Disarming denied: not landed", 2)
            return self._reject()
        self._do_disarm("Disarming motors" if self.ap == "ardupilot" else "Disarmed by external command")
        return ACCEPTED

    def _do_disarm(self, why: str) -> None:
        self.armed = False
        self.climb_to_m = None
        self.body.pos = (self.body.pos[0], self.body.pos[1], 0.0)  # a forced disarm drops it
        self.body.settle()
        self._text(why, 6)

    def set_mode(self, base: int, custom: int, sub: int, proto_t: float) -> int:
        """DO_SET_MODE / SET_MODE."""
        if not base & M.CUSTOM_MODE_ENABLED:
            return UNSUPPORTED
        key = custom if self.ap == "ardupilot" else M.px4_custom_mode(custom, sub)
        if self.ap == "px4" and custom != M.PX4_MAIN_AUTO:
            key = M.px4_custom_mode(custom)
        mode = M.table(self.ap).get(key)
        if mode is None:
            return self._reject()
        return self._switch(mode, proto_t)

    def _switch(self, mode: M.Mode, proto_t: float) -> int:
        b = mode.behaviour
        if b == M.Behaviour.GUIDED and self.ap == "px4" and not self._stream_alive(proto_t):
            self._text("Switching to Offboard is currently not available", 2)
            return TEMPORARILY_REJECTED
        if b == M.Behaviour.MISSION:
            result = self._can_start_mission()
            if result != ACCEPTED:
                return result
        if mode == self.mode:
            return ACCEPTED
        self.mode = mode
        self.failsafe = False
        self.hold_point = self.pos
        if b == M.Behaviour.GUIDED and self.ap == "ardupilot":
            self.target = None  # ArduPilot GUIDED starts by holding where it is
        if b == M.Behaviour.MISSION:
            self._begin_mission()
        if b == M.Behaviour.RTL:
            self._rtl_phase = "climb"
        if b == M.Behaviour.TAKEOFF:
            self.climb_to_m = self.profile.takeoff_default_alt_m
        if b != M.Behaviour.TAKEOFF and not (b == M.Behaviour.GUIDED and self.climb_to_m):
            self.climb_to_m = None
        return ACCEPTED

    def _takeoff(self, alt: float, proto_t: float) -> int:
        if not self.armed:
            self._text("Rejecting takeoff: not armed" if self.ap == "ardupilot"
                       else "Takeoff denied: disarmed", 2)
            return self._reject()
        if self.ap == "ardupilot":
            if self.mode.name != "GUIDED":
                return FAILED
            if self.airborne:
                return FAILED  # already flying
            height = alt if math.isfinite(alt) and alt > 0 else self.profile.takeoff_default_alt_m
            self.climb_to_m = height
            self.took_off = True
            return ACCEPTED
        # PX4: param7 is AMSL; NaN means MIS_TAKEOFF_ALT above home.
        height = alt - self.cfg.home[2] if math.isfinite(alt) else self.profile.takeoff_default_alt_m
        result = self._switch(M.by_name(self.ap, "TAKEOFF"), proto_t)
        if result == ACCEPTED:
            self.climb_to_m = max(height, 1.0)
        return result

    def _can_start_mission(self) -> int:
        items = self._items()
        first = 1 if self.profile.home_at_seq0 else 0
        if len(items) <= first:
            self._text("Mission: no mission" if self.ap == "ardupilot" else "Mission rejected: no mission", 2)
            return self._reject()
        if self.ap == "ardupilot" and self.armed and not self.airborne:
            nav = [it for it in items[first:] if it["command"] in R.FLOWN or
                   it["command"] in (R.NAV_RETURN_TO_LAUNCH,)]
            if not nav or nav[0]["command"] != R.NAV_TAKEOFF:
                self._text("Auto: Missing Takeoff Cmd", 4)
                return FAILED
        return ACCEPTED

    def _mission_start(self, proto_t: float) -> int:
        mode = M.by_name(self.ap, "AUTO" if self.ap == "ardupilot" else "MISSION")
        result = self._switch(mode, proto_t)
        if result == ACCEPTED and self.mode == mode:
            self._begin_mission(restart=True)
        return result

    def set_current(self, seq: int) -> bool:
        items = self._items()
        if not 0 <= seq < len(items):
            return False
        self.mission_seq = seq
        self._leg_start = None
        self._hold_until = None
        self._mission_done = False
        return True

    def mission_changed(self) -> None:
        items = self._items()
        first = 1 if self.profile.home_at_seq0 else 0
        if self.mission_seq >= len(items):
            self.mission_seq = first

    # ---- setpoints ----------------------------------------------------------
    def _note_setpoint(self, proto_t: float) -> None:
        self.setpoint_times = [t for t in self.setpoint_times if proto_t - t <= OFFBOARD_STREAM_WINDOW_S]
        self.setpoint_times.append(proto_t)

    def _stream_alive(self, proto_t: float) -> bool:
        recent = [t for t in self.setpoint_times if proto_t - t <= OFFBOARD_STREAM_WINDOW_S]
        return len(recent) >= 2

    def position_target_local(self, frame: int, mask: int, pos: Vec, vel: Vec, proto_t: float) -> bool:
        """SET_POSITION_TARGET_LOCAL_NED; False when the autopilot ignores it."""
        allowed = ({FRAME_LOCAL_NED, FRAME_BODY_NED} if self.ap == "px4" else
                   {FRAME_LOCAL_NED, FRAME_LOCAL_OFFSET_NED, FRAME_BODY_NED, FRAME_BODY_OFFSET_NED})
        if frame not in allowed:
            return False
        use_pos = (mask & POS_IGNORE) != POS_IGNORE
        use_vel = (mask & VEL_IGNORE) != VEL_IGNORE
        if use_pos and frame != FRAME_LOCAL_NED:
            p = self.pos
            pos = (p[0] + pos[0], p[1] + pos[1], p[2] + pos[2])
        return self._accept_target(use_pos, use_vel, pos, vel, proto_t)

    def position_target_global(self, frame: int, mask: int, lat_e7: int, lon_e7: int, alt_m: float,
                               vel: Vec, proto_t: float) -> bool:
        """SET_POSITION_TARGET_GLOBAL_INT."""
        if frame not in R.GLOBAL_FRAMES_ALL:
            return False
        use_pos = (mask & POS_IGNORE) != POS_IGNORE
        use_vel = (mask & VEL_IGNORE) != VEL_IGNORE
        pos: Vec = (0.0, 0.0, 0.0)
        if use_pos:
            pos = self._global_to_ned(lat_e7, lon_e7, alt_m, frame)
        return self._accept_target(use_pos, use_vel, pos, vel, proto_t)

    def _accept_target(self, use_pos: bool, use_vel: bool, pos: Vec, vel: Vec, proto_t: float) -> bool:
        if not (use_pos or use_vel):
            return False
        self._note_setpoint(proto_t)
        if self.ap == "ardupilot" and self.mode.behaviour != M.Behaviour.GUIDED:
            return False  # ArduPilot takes targets only in GUIDED
        if use_pos:
            if any(not math.isfinite(v) for v in pos):
                return False
            same = self.target is not None and self.target.kind == "pos" and self.target.value == pos
            start = self.target.start if same else self.pos
            self.target = _Target(kind="pos", value=pos, start=start, proto_t=proto_t)
        else:
            if any(not math.isfinite(v) for v in vel):
                return False
            self.target = _Target(kind="vel", value=vel, start=self.pos, proto_t=proto_t)
        if self.ap == "ardupilot" and self.climb_to_m is not None:
            self.climb_to_m = None  # a new target replaces the takeoff climb
        return True

    def _global_to_ned(self, lat_e7: int, lon_e7: int, alt_m: float, frame: int) -> Vec:
        home = self.cfg.home
        if lat_e7 == 0 and lon_e7 == 0:
            n, e = self.pos[0], self.pos[1]
        else:
            n, e, _ = geo.global_to_ned(home, lat_e7 / 1e7, lon_e7 / 1e7, home[2])
        down = -(alt_m - home[2]) if frame in R.AMSL_FRAMES else -alt_m
        return (n, e, down)

    # ---- the loop -----------------------------------------------------------
    def step(self, dt: float, sim_t: float, proto_t: float) -> None:
        self._timers(proto_t)
        if not self.armed:
            self.body.settle()
            return
        desired = self._desired_velocity(sim_t, proto_t)
        grounded = not self.airborne and desired[2] >= -1e-3
        if grounded:
            self.body.settle()
        else:
            self.body.step(dt, desired)
        if self.airborne:
            self.took_off = True
        self._after_step()

    def _timers(self, proto_t: float) -> None:
        if not self.armed:
            return
        if (self.profile.preflight_disarm_s > 0 and not self.took_off
                and proto_t - self.armed_at_proto_t > self.profile.preflight_disarm_s):
            self.timer_events.append(("preflight_disarm", proto_t, self.armed_at_proto_t))
            self._do_disarm("Disarming: no takeoff" if self.ap == "ardupilot"
                            else "Disarmed: no takeoff (auto preflight disarm)")
            return
        if self.ap == "px4" and self.mode.behaviour == M.Behaviour.GUIDED:
            last = self.setpoint_times[-1] if self.setpoint_times else -1e9
            if proto_t - last > self.profile.offboard_loss_s:
                self.timer_events.append(("offboard_lost", proto_t, last))
                self._text("Failsafe: no offboard signal, holding", 3)
                self.mode = M.by_name(self.ap, "LOITER")
                self.hold_point = self.pos
                self.failsafe = True
        if (self.ap == "ardupilot" and self.target is not None and self.target.kind == "vel"
                and proto_t - self.target.proto_t > self.profile.guided_velocity_timeout_s):
            self.timer_events.append(("guided_velocity_timeout", proto_t, self.target.proto_t))
            self.target = None  # GUID_TIMEOUT: stop and hold here
            self.hold_point = self.pos

    def _desired_velocity(self, sim_t: float, proto_t: float) -> Vec:
        b = self.mode.behaviour
        if self.climb_to_m is not None and b in (M.Behaviour.GUIDED, M.Behaviour.TAKEOFF):
            goal = (self.hold_point[0], self.hold_point[1], -self.climb_to_m)
            if abs(self.pos[2] - goal[2]) < 0.3:
                self.climb_to_m = None
                self.hold_point = goal
                if b == M.Behaviour.TAKEOFF:
                    self.mode = M.by_name(self.ap, "LOITER")
            return goto_velocity(self.pos, self.hold_point, goal, self.body.limits)
        if b == M.Behaviour.GUIDED:
            return self._guided_velocity()
        if b == M.Behaviour.MISSION:
            return self._mission_velocity(sim_t)
        if b == M.Behaviour.RTL:
            return self._rtl_velocity()
        if b == M.Behaviour.LAND:
            return self._land_velocity(self.hold_point)
        if b == M.Behaviour.NO_THROTTLE:
            return self._land_velocity(self.hold_point, self.cfg.no_rc_descent_m_s)
        return self._hold_velocity(self.hold_point)

    def _hold_velocity(self, point: Vec) -> Vec:
        return goto_velocity(self.pos, point, point, self.body.limits)

    def _land_velocity(self, over: Vec, speed_m_s: float | None = None) -> Vec:
        p = self.pos
        horiz = goto_velocity(p, (over[0], over[1], p[2]), (over[0], over[1], p[2]), self.body.limits)
        return (horiz[0], horiz[1], self.cfg.land_speed_m_s if speed_m_s is None else speed_m_s)

    def _guided_velocity(self) -> Vec:
        if self.ap == "ardupilot" and not self.took_off:
            return (0.0, 0.0, 0.0)  # landed in GUIDED: it waits for NAV_TAKEOFF
        t = self.target
        if t is None:
            return self._hold_velocity(self.hold_point)
        if t.kind == "vel":
            return t.value
        return goto_velocity(self.pos, t.start, t.value, self.body.limits)

    def _rtl_velocity(self) -> Vec:
        p = self.pos
        alt = max(-p[2], self.rtl_alt_m)
        if self._rtl_phase == "climb":
            goal = (p[0], p[1], -alt)
            if -p[2] >= self.rtl_alt_m - 0.5 or not self.airborne:
                self._rtl_phase = "return"
                self._rtl_alt = max(-p[2], self.rtl_alt_m - 0.5)
                self._rtl_start = p
            else:
                return goto_velocity(p, self.hold_point, goal, self.body.limits)
        if self._rtl_phase == "return":
            goal = (0.0, 0.0, -self._rtl_alt)
            if math.hypot(p[0], p[1]) < 1.0:
                self._rtl_phase = "land"
            else:
                return goto_velocity(p, self._rtl_start, goal, self.body.limits)
        return self._land_velocity((0.0, 0.0, 0.0))

    def _after_step(self) -> None:
        b = self.mode.behaviour
        landing = (b in (M.Behaviour.LAND, M.Behaviour.RTL, M.Behaviour.NO_THROTTLE)
                   and (b != M.Behaviour.RTL or self._rtl_phase == "land"))
        if landing and self.took_off and not self.airborne:
            self._text("Land complete" if self.ap == "ardupilot" else "Landing detected", 6)
            self._do_disarm("Disarming motors" if self.ap == "ardupilot" else "Disarmed by landing")

    # ---- AUTO ------------------------------------------------------------------
    def _begin_mission(self, restart: bool = False) -> None:
        first = 1 if self.profile.home_at_seq0 else 0
        items = self._items()
        if restart or self._mission_done or self.mission_seq >= len(items) or self.mission_seq < first:
            self.mission_seq = first
        self._mission_done = False
        self._leg_start = None
        self._hold_until = None
        self._prev_goal = None
        self._jumps = {}
        self._climb_first = None
        self.mission_speed_m_s = None

    def _mission_velocity(self, sim_t: float) -> Vec:
        items = self._items()
        for _ in range(len(items) + 1):  # bounded: non-nav items advance at once
            if self._mission_done or self.mission_seq >= len(items):
                if not self._mission_done:
                    self._mission_done = True
                    self.hold_point = self.pos
                    self._text("Mission complete" if self.ap == "ardupilot" else "Mission finished, loitering", 6)
                return self._hold_velocity(self.hold_point)
            it = items[self.mission_seq]
            cmd = it["command"]
            if cmd == R.DO_JUMP:
                left = self._jumps.setdefault(self.mission_seq, int(it["param2"]))
                target = int(it["param1"])
                if left != 0 and 0 <= target < len(items):
                    if left > 0:
                        self._jumps[self.mission_seq] = left - 1
                    self.mission_seq = target
                    self._leg_start = None
                    self._hold_until = None
                else:
                    self._advance()
                continue
            if cmd == R.DO_CHANGE_SPEED:
                if it["param2"] > 0:
                    self.mission_speed_m_s = float(it["param2"])
                self._advance()
                continue
            if cmd in (R.NAV_DELAY, R.CONDITION_DELAY):
                if self._hold_until is None:
                    self._hold_until = sim_t + max(0.0, it["param1"])
                    self.hold_point = self.pos
                if sim_t >= self._hold_until:
                    self._advance()
                    continue
                return self._hold_velocity(self.hold_point)
            if cmd == R.NAV_RETURN_TO_LAUNCH:
                if self._leg_start is None:
                    self._leg_start = self.pos
                    self._rtl_phase = "climb"
                    self.hold_point = self.pos
                    self._text(f"Mission: {self.mission_seq} RTL", 6)
                if self._rtl_phase == "land" and self.took_off and not self.airborne:
                    self._reach(None)
                    self._do_disarm("Disarming motors" if self.ap == "ardupilot" else "Disarmed by landing")
                    return (0.0, 0.0, 0.0)
                return self._rtl_velocity()
            if cmd in R.FLOWN:
                return self._fly_item(it, sim_t)
            self._advance()  # DO_* commands take effect at once
        return self._hold_velocity(self.pos)

    def _item_target(self, it: dict) -> Vec:
        p = self.pos
        if it["x"] == 0 and it["y"] == 0:
            n, e = p[0], p[1]
        else:
            n, e, _ = geo.global_to_ned(self.cfg.home, it["x"] / 1e7, it["y"] / 1e7, self.cfg.home[2])
        down = -(it["z"] - self.cfg.home[2]) if it["frame"] in R.AMSL_FRAMES else -it["z"]
        return (n, e, down)

    def _fly_item(self, it: dict, sim_t: float) -> Vec:
        cmd = it["command"]
        if self._leg_start is None:
            self._leg_start = self._prev_goal if self._prev_goal is not None else self.pos
            self._text(f"Mission: {self.mission_seq} {_CMD_NAMES.get(cmd, cmd)}", 6)
        goal = self._item_target(it)
        if self.ap == "px4" and cmd not in (R.NAV_TAKEOFF, R.NAV_LAND):
            # PX4 starting a mission on the ground climbs straight up first
            # (to the item's altitude, at least MIS_TAKEOFF_ALT), then flies the leg.
            if self._climb_first is None and not self.airborne:
                depth = min(goal[2], -self.profile.takeoff_default_alt_m)
                self._climb_first = (self.pos[0], self.pos[1], depth)
            if self._climb_first is not None:
                if abs(self.pos[2] - self._climb_first[2]) > 0.5:
                    return goto_velocity(self.pos, (self._climb_first[0], self._climb_first[1], 0.0),
                                         self._climb_first, self.body.limits)
                self._leg_start = self._climb_first
                self._climb_first = None
        if cmd == R.NAV_TAKEOFF:
            self._leg_start = (self.pos[0], self.pos[1], self._leg_start[2]) if not self.took_off else self._leg_start
            goal = (self._leg_start[0], self._leg_start[1], min(goal[2], self._leg_start[2]))
            if abs(self.pos[2] - goal[2]) < 0.5:
                self._reach(goal)
                return self._hold_velocity(goal)
            return goto_velocity(self.pos, self._leg_start, goal, self.body.limits)
        if cmd == R.NAV_LAND:
            over = (goal[0], goal[1], self.pos[2])
            if math.hypot(self.pos[0] - goal[0], self.pos[1] - goal[1]) > 1.0 and self._hold_until is None:
                return goto_velocity(self.pos, (self._leg_start[0], self._leg_start[1], self.pos[2]), over,
                                     self.body.limits, self.mission_speed_m_s)
            self._hold_until = sim_t  # landing phase started
            if not self.airborne and self.took_off:
                self._reach(None)
                self._text("Land complete" if self.ap == "ardupilot" else "Landing detected", 6)
                self._do_disarm("Disarming motors" if self.ap == "ardupilot" else "Disarmed by landing")
                return (0.0, 0.0, 0.0)
            return self._land_velocity(over)
        radius = it["param2"] if cmd == R.NAV_WAYPOINT and it["param2"] > 0 else self.cfg.default_acceptance_m
        if self._hold_until is None:
            if norm((goal[0] - self.pos[0], goal[1] - self.pos[1], goal[2] - self.pos[2])) <= radius:
                hold = it["param1"] if cmd in (R.NAV_WAYPOINT, R.NAV_LOITER_TIME) else 0.0
                if cmd == R.NAV_LOITER_UNLIM:
                    hold = math.inf
                self._hold_until = sim_t + max(0.0, hold)
                self.hold_point = goal
            else:
                return goto_velocity(self.pos, self._leg_start, goal, self.body.limits, self.mission_speed_m_s)
        if sim_t >= self._hold_until:
            self._reach(goal)
            return self._mission_velocity(sim_t)
        return self._hold_velocity(self.hold_point)

    def _reach(self, goal: Vec | None) -> None:
        self._reached(self.mission_seq)
        self._prev_goal = goal
        self._advance()

    def _advance(self) -> None:
        self.mission_seq += 1
        self._leg_start = None
        self._hold_until = None


_CMD_NAMES = {R.NAV_WAYPOINT: "WP", R.NAV_TAKEOFF: "Takeoff", R.NAV_LAND: "Land",
              R.NAV_LOITER_UNLIM: "LoitUnlim", R.NAV_LOITER_TIME: "LoitTime",
              R.NAV_LOITER_TURNS: "LoitTurns", R.NAV_SPLINE_WAYPOINT: "SplineWP"}
