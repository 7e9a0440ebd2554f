"""Scripted intruders: other aircraft the simulated vehicle "hears" and reports as ADSB_VEHICLE.

An :class:`Intruder` flies a :class:`~mbpf_uav.motion.MovingObstacle`'s
motion (ENU metres relative to the script's origin) on the *traffic clock*:
sim seconds since the vehicle first left the ground (``clock="airborne"``,
the default, so a mission's "t = 0 when the vehicle leaves" roughly holds),
or since the simulator started (``clock="start"``). Between ``appear_s`` and
``silent_after_s`` it is reported at ``rate_hz`` (sim time, 1-5 Hz, as a
receiver passes them on) with the fields the real ArduCopter sends for its
own simulated traffic (``SIM_ADSB_COUNT``; read from a real SITL's
messages): every validity flag but ``SOURCE_UAT`` (511: coordinates,
altitude, heading, velocity, callsign, squawk, simulated, vertical
velocity, baro), ``altitude_type`` pressure QNH with the altitude above
mean sea level in mm, squawk 1200 (VFR), a callsign. Two differences are
kept on purpose: ``tslc`` is 0 (our positions are the intruder's at the
moment of the report; ArduPilot's simulator sends a constant 1 with
positions updated once a second), and the emitter type is UAV (ArduPilot's
simulator draws one at random), and the messages come unasked (ArduCopter
sends ADSB_VEHICLE on a link only once it is asked for with
MAV_CMD_SET_MESSAGE_INTERVAL, which the ground station's guard does). Its true position is recorded every physics
step (:attr:`TrafficScript.truth`) whether it is reported or not, so tests
judge separation against the truth, not against what was said.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from sitl_fixtures import geo

# coords, altitude, heading, velocity, callsign, squawk, simulated, vertical velocity, baro: what ArduCopter sends
ALL_VALID = 1 | 2 | 4 | 8 | 16 | 32 | 64 | 128 | 256
ALTITUDE_PRESSURE_QNH = 0  # as ArduCopter reports its simulated traffic (the altitude: metres AMSL, in mm)
EMITTER_UAV = 14
SQUAWK_VFR = 1200


@dataclass(frozen=True, kw_only=True)
class Intruder:
    icao: int  # 24-bit ICAO address
    obstacle: object  # mbpf_uav.motion.MovingObstacle: its positions_at(t) on the traffic clock
    rate_hz: float = 2.0
    appear_s: float = 0.0  # first report at this traffic time
    silent_after_s: float = math.inf  # no report from this traffic time on (it flies on, unheard)
    callsign: str = ""
    flags: int = ALL_VALID

    def __post_init__(self) -> None:
        if not 1.0 <= self.rate_hz <= 5.0:
            raise ValueError(f"rate_hz must be within 1..5 Hz, as ADS-B reports come (got {self.rate_hz!r})")
        if not 0 <= self.icao < 1 << 24:
            raise ValueError(f"icao must be a 24-bit address (got {self.icao!r})")


@dataclass
class TrafficScript:
    """The intruders of one simulated vehicle, their reports and their true positions."""

    intruders: tuple[Intruder, ...]
    origin: tuple[float, float, float]  # lat_deg, lon_deg, alt_amsl_m of the ENU frame the motions use
    clock: str = "airborne"  # "airborne" | "start"
    t0_sim_s: float | None = None  # sim time of the traffic clock's zero (set when it starts)
    truth: list[tuple[float, int, float, float, float]] = field(default_factory=list)  # (sim_t, icao, e, n, u)
    sent: list[tuple[float, int]] = field(default_factory=list)  # (sim_t, icao) of every report
    _next_s: dict[int, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.clock not in ("airborne", "start"):
            raise ValueError(f"clock must be 'airborne' or 'start' (got {self.clock!r})")
        if self.clock == "start":
            self.t0_sim_s = 0.0

    def traffic_time(self, sim_t: float) -> float | None:
        return None if self.t0_sim_s is None else sim_t - self.t0_sim_s

    def step(self, sim_t: float, airborne: bool) -> None:
        """After each physics step: start the clock, record every intruder's true position."""
        if self.t0_sim_s is None and airborne:
            self.t0_sim_s = sim_t
        t = self.traffic_time(sim_t)
        if t is None:
            return
        for it in self.intruders:
            e, n, u = it.obstacle.positions_at([t])[0]
            self.truth.append((sim_t, it.icao, float(e), float(n), float(u)))

    def due(self, sim_t: float, codec) -> list:
        """The ADSB_VEHICLE messages due now (encoded with ``codec``)."""
        t = self.traffic_time(sim_t)
        if t is None:
            return []
        out = []
        for it in self.intruders:
            if not it.appear_s <= t < it.silent_after_s:
                continue
            nxt = self._next_s.get(it.icao, it.appear_s)
            if t < nxt:
                continue
            self._next_s[it.icao] = max(nxt + 1.0 / it.rate_hz, t)
            out.append(self._message(it, t, codec))
            self.sent.append((sim_t, it.icao))
        return out

    def _message(self, it: Intruder, t: float, codec):
        p0, p1 = it.obstacle.positions_at([t, t + 0.01])
        v = (p1 - p0) / 0.01
        e, n, u = p0
        lat, lon, alt = geo.ned_to_global(self.origin, n, e, -u)
        speed = math.hypot(v[0], v[1])
        heading = int(round(math.degrees(math.atan2(v[0], v[1])) % 360.0 * 100)) % 36000
        sign = it.callsign.encode()[:8].ljust(9, b"\0")
        return codec.adsb_vehicle_encode(
            it.icao, geo.to_deg_e7(lat), geo.to_deg_e7(lon), ALTITUDE_PRESSURE_QNH, int(round(alt * 1000)), heading,
            min(int(round(speed * 100)), 65535), max(-32768, min(32767, int(round(v[2] * 100)))), sign,
            EMITTER_UAV, 0, it.flags, SQUAWK_VFR)

    def truth_of(self, icao: int) -> np.ndarray:
        """(M, 4): sim_t, east, north, up of one intruder's true positions."""
        rows = [(t, e, n, u) for t, k, e, n, u in self.truth if k == icao]
        return np.array(rows) if rows else np.zeros((0, 4))


def intruders_from_scenario(scenario, *, rate_hz: float = 2.0, first_icao: int = 0xA00000) -> tuple[Intruder, ...]:
    """Every moving obstacle of a mission file as an intruder (address ``first_icao`` + its file index)."""
    return tuple(Intruder(icao=first_icao + m.index, obstacle=m, rate_hz=rate_hz, callsign=f"OBS{m.index}")
                 for m in scenario.moving)
