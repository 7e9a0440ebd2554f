"""Other aircraft (ADS-B traffic): the ``traffic:`` section and the live picture of tracks.

Each aircraft heard (by its ICAO address) is a vertical cylinder of
``radius_m`` and ``half_height_m`` round its reported position, predicted at
the constant velocity it reported; a track that has not been heard from for
``timeout_s`` is dropped. Times are trajectory-clock seconds (the vehicle's
clock in flight; equal to wall seconds on a real vehicle).

This module is the core: it knows nothing of MAVLink. ``mavlink/traffic.py``
decodes ADSB_VEHICLE into :class:`Report` and feeds :class:`TrafficPicture`.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mbpf_uav.motion import CYLINDER, MovingObstacle

UNKNOWN_HALF_HEIGHT_M = 1.0e4  # no valid altitude: the cylinder is treated as reaching everywhere vertically


@dataclass(frozen=True, kw_only=True)
class TrafficOptions:
    """The mission file's ``traffic:`` section (every key optional)."""

    radius_m: float = 30.0  # horizontal size kept round another aircraft's reported position
    half_height_m: float = 15.0  # vertical: above and below it
    timeout_s: float = 5.0  # a track not heard from for this long is dropped
    horizon_s: float = 20.0  # how far ahead predictions are trusted and checked

    @classmethod
    def from_mapping(cls, raw, *, reader, extent_m: float) -> TrafficOptions:
        """Validate ``traffic:`` with the mission file's ``checks.Reader`` (errors name the key)."""
        if raw is None:
            return cls()
        keys = ("radius_m", "half_height_m", "timeout_s", "horizon_s")
        reader.mapping(raw, "traffic", set(keys))
        values = {k: reader.number(raw[k], f"traffic.{k}", positive=True, maximum=extent_m)
                  for k in keys if k in raw}
        return cls(**values)


@dataclass(frozen=True, kw_only=True)
class Report:
    """One decoded position report of another aircraft (ENU metres relative to home)."""

    icao: int
    callsign: str
    position_m: tuple[float, float, float]  # z: height above home (nan when the altitude is not valid)
    velocity_m_s: tuple[float, float, float]  # (0, 0, 0) where the report's velocity is not valid
    t_s: float  # trajectory-clock time it was received


@dataclass
class Track:
    report: Report
    first_s: float
    messages: int = 1


@dataclass
class TrafficPicture:
    """The tracks heard so far; ``update`` with each report, ``expire`` on every look."""

    options: TrafficOptions = field(default_factory=TrafficOptions)
    tracks: dict[int, Track] = field(default_factory=dict)
    events: list[tuple[float, str]] = field(default_factory=list)  # (t_s, "new ..." / "lost ...")

    def update(self, rep: Report) -> None:
        """Record a report. A moving aircraft's report that repeats the last position is not news.

        An autopilot passes on its list of aircraft faster than the receiver
        updates it, and keeps repeating the last one heard of an aircraft
        that has gone quiet until its own timeout, with the same ``tslc``
        (the real ArduCopter does both): taken as new, such a repeat would
        date an old position now and put the prediction behind the aircraft,
        and keep a lost track alive. So the track keeps the time the
        position was first heard, and expires ``timeout_s`` after that.
        """
        old = self.tracks.get(rep.icao)
        if old is None:
            self.tracks[rep.icao] = Track(report=rep, first_s=rep.t_s)
            self.events.append((rep.t_s, f"new track {rep.icao:06X} {rep.callsign}".rstrip()))
            return
        old.messages += 1
        prev = old.report
        moving = any(v != 0.0 for v in rep.velocity_m_s)
        if moving and np.allclose(prev.position_m, rep.position_m, rtol=0.0, atol=1e-3, equal_nan=True) \
                and np.allclose(prev.velocity_m_s, rep.velocity_m_s, rtol=0.0, atol=1e-3):
            return  # the same position again: keep when it was first heard
        old.report = rep

    def expire(self, now_s: float) -> list[int]:
        """Drop the tracks silent for more than ``timeout_s``; returns their addresses."""
        gone = [k for k, tr in self.tracks.items() if now_s - tr.report.t_s > self.options.timeout_s]
        for k in gone:
            tr = self.tracks.pop(k)
            self.events.append((now_s, f"track {k:06X} expired ({now_s - tr.report.t_s:.1f} s silent)"))
        return gone

    def movers(self, t0_s: float) -> list[MovingObstacle]:
        """Every live track as a moving cylinder whose t = 0 is ``t0_s`` (constant velocity from its report)."""
        out = []
        opts = self.options
        for k, tr in sorted(self.tracks.items()):
            rep = tr.report
            p = np.array(rep.position_m, dtype=float)
            v = np.array(rep.velocity_m_s, dtype=float)
            hh = opts.half_height_m
            if not math.isfinite(p[2]):
                p[2], v[2], hh = 0.0, 0.0, UNKNOWN_HALF_HEIGHT_M
            start = p + v * (t0_s - rep.t_s)
            out.append(MovingObstacle(kind=CYLINDER, radius_m=opts.radius_m, half_height_m=hh, start_m=start,
                                      velocity_m_s=v, index=k))
        return out
