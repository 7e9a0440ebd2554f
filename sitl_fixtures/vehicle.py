"""``SimVehicle``: a simulated quadrotor autopilot on a UDP port of 127.0.0.1.

One thread owns the socket and all state. Each turn it drains the socket,
answers what arrived, steps the flight at a fixed sim-time ``dt`` until
sim time has caught up with ``speedup`` x wall time, runs the protocol
timers and sends whatever telemetry is due. Public accessors copy state
under a lock, so tests may read them at any time. ``stop()`` sets an
event the loop checks at least every 10 ms of wall time, joins the thread
(with a timeout) and closes the socket.

Clocks (see ``config.py``): flight dynamics, ``arm_delay_s``, hold times
and :attr:`track` are in *sim* time (``speedup``); mission re-request and
cancel timers, setpoint-stream timeouts, auto-disarm and telemetry rates
are in *protocol* time (``protocol_speedup``, 1.0 = wall time by default;
None = follow ``speedup``).
If the host is too slow to keep up with ``speedup``, sim time is dropped
rather than run in a burst: ``speedup`` is an upper bound.
"""

from __future__ import annotations

import logging
import struct
import threading
import time
from collections.abc import Callable
from dataclasses import replace

from sitl_fixtures import item_rules as R
from sitl_fixtures import modes as M
from sitl_fixtures import telemetry as T
from sitl_fixtures.autopilot import ACCEPTED, UNSUPPORTED, Autopilot
from sitl_fixtures.config import SimConfig
from sitl_fixtures.link import UdpLink
from sitl_fixtures.mission_server import MissionServer
from sitl_fixtures.traffic import TrafficScript

log = logging.getLogger(__name__)

LOOP_MAX_WAIT_S = 0.01  # the loop notices stop() and due work within this (wall)
MAX_STEPS_PER_TURN = 400  # physics steps per turn before sim time is dropped
MAX_TRACK = 2_000_000
MAX_TEXTS = 10_000

# COMMAND ids handled by the vehicle shell rather than the autopilot
CMD_SET_MESSAGE_INTERVAL = 511
CMD_REQUEST_MESSAGE = 512
CMD_REQUEST_AUTOPILOT_CAPABILITIES = 520
CMD_DO_SET_MISSION_CURRENT = 224
MSG_ID_SET_MODE = 11

_INT_PARAM_FORMATS = {1: "<B", 2: "<b", 3: "<H", 4: "<h", 5: "<I", 6: "<i"}  # MAV_PARAM_TYPE -> struct


class SimVehicle:
    """A simulated ArduPilot or PX4 quadrotor speaking MAVLink 2 over UDP."""

    def __init__(
        self,
        autopilot: str = "ardupilot",
        port: int = 0,
        *,
        speedup: float = 1.0,
        protocol_speedup: float | None = 1.0,
        home: tuple[float, float, float] = (-35.363261, 149.165230, 584.0),
        arm_delay_s: float = 0.0,
        max_items: int | None = None,
        signing_key: bytes | None = None,
        max_speed_m_s: float = 12.0,
        max_accel_m_s2: float = 4.0,
        seed: int = 0,
        config: SimConfig | None = None,
        traffic: TrafficScript | None = None,
    ) -> None:
        base = config or SimConfig()
        if config is None:
            base = replace(base, autopilot=autopilot, port=port, speedup=speedup,
                           protocol_speedup=protocol_speedup, home=tuple(home),
                           arm_delay_s=arm_delay_s, max_items=max_items,
                           signing_key=None if signing_key is None else bytes(signing_key),
                           max_speed_m_s=max_speed_m_s, max_accel_m_s2=max_accel_m_s2, seed=seed)
        self.config: SimConfig = base
        self.traffic = traffic  # scripted intruders reported as ADSB_VEHICLE (sitl_fixtures/traffic.py)
        self._lock = threading.RLock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._link: UdpLink | None = None
        self._track: list[tuple[float, float, float, float]] = []
        self._texts: list[str] = []
        self._text_id = 0  # the id of the last long (chunked) STATUSTEXT
        self._reached: list[int] = []
        self._sim_t = 0.0
        self._wall0 = 0.0
        self._sim_base = 0.0
        self._sim_wall_base = 0.0
        self._next_due: dict[str, float] = {}
        self.error: BaseException | None = None  # what killed the loop, if anything
        self.server = MissionServer(
            profile=base.profile, item_limit=base.item_limit, home=base.home,
            codec=_LateCodec(self), send=self._send, statustext=self._statustext,
            mission_running=lambda: self.autopilot.mission_running(),
            on_change=self._on_mission_change)
        self.autopilot = Autopilot(base, mission_items=lambda: self.server.items(R.MISSION),
                                   text=self._statustext, reached=self._on_reached)
        self._params: dict[str, float] = {name: v for name, (v, _) in base.profile.params.items()}
        for name, value in base.params:
            self.set_param(name, value)

    # ---- lifecycle ----------------------------------------------------------
    def start(self) -> SimVehicle:
        if self._thread is not None:
            raise RuntimeError("SimVehicle already started")
        cfg = self.config
        self._link = UdpLink(port=cfg.port, system_id=cfg.system_id, component_id=cfg.component_id,
                             signing_key=cfg.signing_key, clock_s=cfg.utc_clock_s)
        self._wall0 = self._sim_wall_base = time.monotonic()
        self._sim_base = 0.0
        self._track.append((0.0, *self.autopilot.pos))
        self._thread = threading.Thread(target=self._run, name=f"SimVehicle:{self.port}", daemon=True)
        self._thread.start()
        return self

    def stop(self, timeout_s: float = 2.0) -> None:
        """End the loop, join it (at most ``timeout_s``), close the socket. Idempotent."""
        self._stop.set()
        if self._thread is not None and self._thread is not threading.current_thread():
            self._thread.join(timeout_s)
        if self._link is not None:
            self._link.close()

    def __enter__(self) -> SimVehicle:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # ---- public state -------------------------------------------------------
    @property
    def port(self) -> int:
        if self._link is None:
            raise RuntimeError("start() the vehicle first")
        return self._link.port

    @property
    def autopilot_name(self) -> str:
        return self.config.autopilot

    @property
    def running(self) -> bool:
        return self._thread is not None and self._thread.is_alive()

    def param(self, name: str) -> float:
        """The value of one of the flavour's parameters (``config.FlavourProfile.params``)."""
        with self._lock:
            return self._params[name]

    def set_param(self, name: str, value: float) -> None:
        """Set a parameter as PARAM_SET would (the return altitude also changes the RTL flown)."""
        with self._lock:
            if name not in self._params:
                raise KeyError(f"{self.config.autopilot} has no parameter {name!r}")
            self._params[name] = float(value)
            prof = self.config.profile
            if name == prof.rtl_alt_param:
                self.autopilot.rtl_alt_m = float(value) * prof.rtl_alt_param_scale_m

    def fail_safe(self, mode: str, *texts: str) -> None:
        """A failsafe of the vehicle's own: say ``texts`` (STATUSTEXT, severity warning), then
        switch to ``mode`` and hold there, as PX4 does when its position estimate goes ("Failsafe
        activated: Autopilot disengaged, switching to Altitude mode")."""
        with self._lock:
            for text in texts:
                self._statustext(text, 4)
            self.autopilot.mode = M.by_name(self.config.autopilot, mode)
            self.autopilot.hold_point = self.autopilot.pos

    def stored_items(self, mission_type: int = 0) -> list[dict]:
        with self._lock:
            return self.server.items(mission_type)

    def opaque_id(self, mission_type: int = 0) -> int:
        with self._lock:
            return self.server.opaque_id(mission_type)

    @property
    def track(self) -> list[tuple[float, float, float, float]]:
        with self._lock:
            return list(self._track)

    @property
    def mode_name(self) -> str:
        with self._lock:
            return self.autopilot.mode.name

    @property
    def armed(self) -> bool:
        with self._lock:
            return self.autopilot.armed

    def position_ned(self) -> tuple[float, float, float]:
        with self._lock:
            return self.autopilot.pos

    def velocity_ned(self) -> tuple[float, float, float]:
        with self._lock:
            return self.autopilot.body.vel

    @property
    def sim_time_s(self) -> float:
        with self._lock:
            return self._sim_t

    @property
    def mission_seq(self) -> int:
        with self._lock:
            return self.autopilot.mission_seq

    @property
    def rejected_unsigned(self) -> int:
        with self._lock:
            return 0 if self._link is None else self._link.rejected_signature

    @property
    def signing_streams(self) -> dict[tuple[int, int, int], int]:
        """Last accepted signing timestamp per (link id, system, component); {} unsigned."""
        with self._lock:
            link = self._link
            return {} if link is None or link.signing is None else link.signing.stream_timestamps

    @property
    def heard_from(self) -> set[tuple[int, int]]:
        """(system id, component id) of every sender heard so far: which ids a ground station uses."""
        with self._lock:
            link = self._link
            return set() if link is None else {ids for peer in link.peers.values() for ids in peer.systems}

    @property
    def statustexts(self) -> list[str]:
        with self._lock:
            return list(self._texts)

    @property
    def timer_events(self) -> list[tuple[str, float, float]]:
        """Timer-driven events: (name, protocol time it fired, protocol time it counted from).

        ``offboard_lost`` counts from the last setpoint (PX4 ``COM_OF_LOSS_T``),
        ``guided_velocity_timeout`` from the velocity target (ArduPilot
        ``GUID_TIMEOUT``), ``preflight_disarm`` from arming,
        ``mission_rerequest`` from the previous request and
        ``mission_upload_timeout`` from the last item received. Tests judge the
        timers by these, not by a wall clock that a loaded machine stretches.
        """
        with self._lock:
            events = [*self.autopilot.timer_events, *self.server.timer_events]
        return sorted(events, key=lambda e: e[1])

    @property
    def reached(self) -> list[int]:
        with self._lock:
            return list(self._reached)

    def wait_until(self, predicate: Callable[[SimVehicle], bool], timeout_s: float) -> bool:
        """Poll ``predicate(self)`` until it is true or ``timeout_s`` wall seconds pass."""
        deadline = time.monotonic() + timeout_s
        while True:
            if predicate(self):
                return True
            if time.monotonic() >= deadline or (self._thread is not None and not self.running):
                return bool(predicate(self))
            time.sleep(0.005)

    # ---- clocks -------------------------------------------------------------
    def _proto_now(self) -> float:
        return (time.monotonic() - self._wall0) * self.config.protocol_rate

    def _sim_target(self) -> float:
        return self._sim_base + (time.monotonic() - self._sim_wall_base) * self.config.speedup

    # ---- the loop -------------------------------------------------------------
    def _run(self) -> None:
        try:
            while not self._stop.is_set():
                self._turn()
        except BaseException as exc:  # noqa: BLE001 - a dying loop must say why
            self.error = exc
            log.exception("SimVehicle loop died")

    def _turn(self) -> None:
        link = self._link
        dt = self.config.physics_dt_s
        wait = min(LOOP_MAX_WAIT_S, max(0.0, (self._sim_t + dt - self._sim_target()) / self.config.speedup))
        link.wait_readable(wait)
        with self._lock:
            proto = self._proto_now()
            for msg, _peer in link.receive(proto):
                self._dispatch(msg, proto)
            steps = 0
            while self._sim_t + dt <= self._sim_target():
                if steps >= MAX_STEPS_PER_TURN:  # too slow for this speedup: drop sim time
                    self._sim_base = self._sim_t
                    self._sim_wall_base = time.monotonic()
                    break
                self._sim_t += dt
                self.autopilot.step(dt, self._sim_t, self._proto_now())
                if len(self._track) < MAX_TRACK:
                    self._track.append((self._sim_t, *self.autopilot.pos))
                    if self.traffic is not None:
                        self.traffic.step(self._sim_t, self.autopilot.airborne)
                steps += 1
            if self.traffic is not None:
                for msg in self.traffic.due(self._sim_t, self._link.codec):
                    self._send(msg)
            proto = self._proto_now()
            self.server.tick(proto)
            self._stream(proto)

    def _due(self, name: str, hz: float, now: float) -> bool:
        nxt = self._next_due.get(name, 0.0)
        if now < nxt:
            return False
        self._next_due[name] = max(nxt + 1.0 / hz, now)
        return True

    def _stream(self, now: float) -> None:
        mav = self._link.codec
        ap = self.autopilot
        rates = T.Rates()
        if self._due("hb", rates.heartbeat_hz, now):
            self._send(T.heartbeat(mav, ap))
        if self._due("sys", rates.sys_status_hz, now):
            self._send(T.sys_status(mav))
            self._send(T.extended_state(mav, ap))
        if self._due("pos", rates.position_hz, now):
            self._send(T.global_position(mav, ap, self.config.home, self._sim_t))
            self._send(T.local_position(mav, ap, self._sim_t))
        if self.config.home_set and self._due("home", rates.home_hz, now):
            self._send(T.home_position(mav, self.config.home))
        if self._due("cur", rates.mission_current_hz, now):
            self._send_mission_current()

    def _send_mission_current(self) -> None:
        opaque = tuple(self.server.opaque_id(t) for t in (R.MISSION, R.FENCE, R.RALLY))
        msg, ext = T.mission_current(self._link.codec, self.autopilot, self.server.items(R.MISSION), opaque)
        self._send(msg, extension=ext)

    # ---- sending --------------------------------------------------------------
    def _send(self, msg: object, *, to: tuple[int, int] | None = None, extension: bytes = b"") -> None:
        if self._link is not None:
            self._link.send(msg, to=to, extension=extension)

    def _statustext(self, text: str, severity: int) -> None:
        if len(self._texts) < MAX_TEXTS:
            self._texts.append(text)
        if self._link is not None:
            raw = text.encode()
            if len(raw) < 50:
                self._send(self._link.codec.statustext_encode(severity, raw))
                return
            # a longer text in 50-byte chunks under one id, as PX4 sends them (the last chunk is short)
            self._text_id = self._text_id % 0xFFFF + 1
            for seq, k in enumerate(range(0, len(raw) + 1, 50)):
                self._send(self._link.codec.statustext_encode(severity, raw[k:k + 50], self._text_id, seq))

    def _on_reached(self, seq: int) -> None:
        self._reached.append(seq)
        if self._link is not None:
            self._send(self._link.codec.mission_item_reached_encode(seq))
            self._send_mission_current()

    def _on_mission_change(self, mission_type: int) -> None:
        if mission_type == R.MISSION:
            self.autopilot.mission_changed()

    # ---- receiving -------------------------------------------------------------
    def _for_me(self, msg: object) -> bool:
        target = getattr(msg, "target_system", 0)
        if target not in (0, self.config.system_id):
            return False
        comp = getattr(msg, "target_component", 0)
        return comp in (0, self.config.component_id) or msg.get_type().startswith("MISSION")

    def _dispatch(self, msg: object, proto: float) -> None:
        kind = msg.get_type()
        if kind == "HEARTBEAT" or not self._for_me(msg):
            return
        src = (msg.get_srcSystem(), msg.get_srcComponent())
        if self.server.handle(msg, proto):
            return
        ap = self.autopilot
        if kind == "COMMAND_LONG":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, msg.param5, msg.param6, msg.param7]
            self._command(msg.command, params, src)
        elif kind == "COMMAND_INT":
            params = [msg.param1, msg.param2, msg.param3, msg.param4, float(msg.x), float(msg.y), msg.z]
            self._command(msg.command, params, src)
        elif kind == "SET_MODE":
            custom = msg.custom_mode
            if self.config.autopilot == "px4":
                result = ap.set_mode(msg.base_mode, (custom >> 16) & 0xFF, (custom >> 24) & 0xFF, proto)
            else:
                result = ap.set_mode(msg.base_mode, custom, 0, proto)
                self._ack(MSG_ID_SET_MODE, result, src)
        elif kind == "SET_POSITION_TARGET_LOCAL_NED":
            ap.position_target_local(msg.coordinate_frame, msg.type_mask, (msg.x, msg.y, msg.z),
                                     (msg.vx, msg.vy, msg.vz), proto)
        elif kind == "SET_POSITION_TARGET_GLOBAL_INT":
            ap.position_target_global(msg.coordinate_frame, msg.type_mask, msg.lat_int, msg.lon_int,
                                      msg.alt, (msg.vx, msg.vy, msg.vz), proto)
        elif kind == "MISSION_SET_CURRENT":
            if ap.set_current(msg.seq):
                self._send_mission_current()
        elif kind == "PARAM_REQUEST_LIST":
            for name in self._params:
                self._param_value(name, src)
        elif kind == "PARAM_REQUEST_READ":
            names = list(self._params)
            name = msg.param_id if msg.param_index < 0 else (
                names[msg.param_index] if msg.param_index < len(names) else "")
            if name in self._params:  # the real ones stay silent about unknown names
                self._param_value(name, src)
        elif kind == "PARAM_SET":
            if msg.param_id in self._params:
                self.set_param(msg.param_id, self._decode_param(msg.param_id, msg.param_value))
                self._param_value(msg.param_id, src)
        elif kind == "TIMESYNC" and msg.tc1 == 0:
            mav = self._link.codec
            self._send(mav.timesync_encode(int(time.monotonic() * 1e9), msg.ts1), to=src)

    def _param_value(self, name: str, src: tuple[int, int]) -> None:
        """PARAM_VALUE: integers as a float of the value (ArduPilot) or as their bytes (PX4)."""
        mav = self._link.codec
        ptype = self.config.profile.params[name][1]
        value = self._params[name]
        fmt = _INT_PARAM_FORMATS.get(ptype)
        if fmt is not None and self.config.profile.params_bytewise:
            raw = struct.pack(fmt, int(value)).ljust(4, b"\0")
            value = struct.unpack("<f", raw)[0]
        names = list(self._params)
        self._send(mav.param_value_encode(name.encode(), value, ptype, len(names), names.index(name)), to=src)

    def _decode_param(self, name: str, value: float) -> float:
        fmt = _INT_PARAM_FORMATS.get(self.config.profile.params[name][1])
        if fmt is None or not self.config.profile.params_bytewise:
            return float(value)
        raw = struct.pack("<f", value)
        return float(struct.unpack(fmt, raw[: struct.calcsize(fmt)])[0])

    def _command(self, command: int, params: list[float], src: tuple[int, int]) -> None:
        mav = self._link.codec
        if command == CMD_SET_MESSAGE_INTERVAL:
            result = ACCEPTED
        elif command in (CMD_REQUEST_MESSAGE, CMD_REQUEST_AUTOPILOT_CAPABILITIES):
            wanted = 148 if command == CMD_REQUEST_AUTOPILOT_CAPABILITIES else int(params[0])
            builders = {148: lambda: T.autopilot_version(mav, self.autopilot),
                        242: lambda: T.home_position(mav, self.config.home),
                        0: lambda: T.heartbeat(mav, self.autopilot)}
            result = ACCEPTED if wanted in builders else UNSUPPORTED
            self._ack(command, result, src)
            if wanted == 242 and not self.config.home_set:
                return  # accepted, and nothing sent: a ground station can only wait out its timeout
            if wanted in builders:
                self._send(builders[wanted](), to=src)
            return
        elif command == CMD_DO_SET_MISSION_CURRENT:
            result = ACCEPTED if self.autopilot.set_current(int(params[0])) else 4
        else:
            result = self.autopilot.command(command, params, self._sim_t, self._proto_now())
        self._ack(command, result, src)

    def _ack(self, command: int, result: int, src: tuple[int, int]) -> None:
        mav = self._link.codec
        self._send(mav.command_ack_encode(command, result, 0, 0, src[0], src[1]), to=src)


class _LateCodec:
    """The link's codec, looked up when used (the link exists only after start())."""

    def __init__(self, vehicle: SimVehicle) -> None:
        self._vehicle = vehicle

    def __getattr__(self, name: str) -> object:
        return getattr(self._vehicle._link.codec, name)  # noqa: SLF001
