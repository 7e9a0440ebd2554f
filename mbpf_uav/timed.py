"""A flight made of rest-to-rest trajectories with hovers between them.

Each leg is a ``trajectory.Trajectory`` (from rest to rest, under the speed
and acceleration limits); the vehicle hovers at a leg's end until the next
leg starts. Position and velocity are continuous (every leg starts and ends
at rest), and the acceleration stays within the limits, so the flight
respects what each leg respects. It answers the same questions as a
``Trajectory`` (``states_enu``, ``sample_arrays``, ``samples_at``,
``state_at``, ``duration_s``), so the offboard streamer and the CSV writer
take either.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace

import numpy as np

from mbpf_uav.trajectory import Limits, TimedCurve, Trajectory


@dataclass(frozen=True, kw_only=True, eq=False)
class HeldTrajectory(TimedCurve):
    """Legs flown one after another, leg k starting at ``starts_s[k]`` (hovering before it)."""

    legs: tuple[Trajectory, ...]
    starts_s: tuple[float, ...]
    yaw: str | float = "path"  # "path" (each leg's tangent) or a fixed NED yaw (rad)

    def __post_init__(self) -> None:
        if not self.legs or len(self.legs) != len(self.starts_s):
            raise ValueError("HeldTrajectory needs one start time per leg, at least one leg")
        for k in range(1, len(self.legs)):
            if self.starts_s[k] < self.starts_s[k - 1] + self.legs[k - 1].duration_s - 1e-9:
                raise ValueError(f"leg {k} starts before leg {k - 1} ends")

    @property
    def duration_s(self) -> float:  # type: ignore[override]  # TimedCurve declares it; here it is derived
        return float(self.starts_s[-1] + self.legs[-1].duration_s)

    @property
    def limits(self) -> Limits:
        return self.legs[0].limits

    @property
    def holds(self) -> list[tuple[float, float, np.ndarray]]:
        """Every hover longer than 1 ms: (start time s, duration s, ENU point)."""
        out = []
        end, at = 0.0, self.legs[0].states_enu(np.array([0.0]))[0][0]
        for leg, t0 in zip(self.legs, self.starts_s, strict=True):
            if t0 - end > 1e-3:
                out.append((end, t0 - end, at))
            end = t0 + leg.duration_s
            at = leg.states_enu(np.array([leg.duration_s]))[0][0]
        return out

    @property
    def rounded_corners(self) -> int:
        return sum(leg.rounded_corners for leg in self.legs)

    @property
    def stop_corners(self) -> int:
        return sum(leg.stop_corners for leg in self.legs) + len(self.legs) - 1

    @property
    def max_deviation_m(self) -> float:
        return max(leg.max_deviation_m for leg in self.legs)

    @property
    def window_s(self) -> float:
        return max(leg.window_s for leg in self.legs)

    def with_yaw(self, yaw: str | float) -> HeldTrajectory:
        return replace(self, yaw=yaw)

    def states_enu(self, t_s: np.ndarray):
        """Position, velocity, acceleration (ENU) and tangent at times ``t_s``."""
        t = np.atleast_1d(np.asarray(t_s, dtype=float))
        starts = np.asarray(self.starts_s)
        k = np.clip(np.searchsorted(starts, t, side="right") - 1, 0, len(self.legs) - 1)
        out = [np.zeros((len(t), 3)) for _ in range(4)]
        for j in np.unique(k):
            sel = k == j
            leg = self.legs[j]
            local = np.clip(t[sel] - starts[j], 0.0, leg.duration_s)
            for o, v in zip(out, leg.states_enu(local), strict=True):
                o[sel] = v
        return tuple(out)

    def positions_enu(self, t_s: np.ndarray) -> np.ndarray:
        return self.states_enu(t_s)[0]

    def points_enu(self, step_s: float) -> np.ndarray:
        n = max(int(math.ceil(self.duration_s / step_s)), 1)
        return self.states_enu(np.linspace(0.0, self.duration_s, n + 1))[0]
