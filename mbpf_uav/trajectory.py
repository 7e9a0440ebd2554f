"""Time parameterisation of a planned path under speed, acceleration and jerk limits.

Method. The polyline keeps its geometry except at corners, where a circular
arc tangent to both legs may replace the vertex (the arc's cut distance is at
most half of each leg and its deviation from the vertex at most
``corner_deviation_m``). Every arc is flown at one constant speed
``v = min(cruise, sqrt(a_max * R))`` with no tangential acceleration, so the
total acceleration on it is the centripetal ``v^2 / R <= a_max``. A corner that
cannot be rounded safely (or turns by more than ``max_round_turn_deg``) is a
*stop*: the vehicle arrives at rest, so the polyline itself is flown. The
speeds at corners go through the classic forward/backward passes of the
acceleration limit (``v_next^2 <= v^2 + 2 a L``), and each straight piece gets a
trapezoidal profile; the result is a path of line pieces with constant
tangential acceleration and constant-speed arcs, with ``|v| <= v_max`` and
``|a| <= a_max`` exactly.

Jerk (optional) is limited by a moving average over a window ``T = 2 a_max / j_max``
applied to the whole trajectory (the box filter of Biagiotti & Melchiorri,
*Trajectory Planning for Automatic Machines and Robots*, sec. 4.6, used here on
a 3D curve): the filtered velocity and acceleration are averages, so they keep
the bounds, and the filtered jerk ``(a(t) - a(t - T)) / T`` is at most
``2 a_max / T = j_max``. The filtered point is an average of positions inside
the window, so it never leaves the convex bounds, it starts and ends at rest
with zero acceleration, and the flight gets ``T`` longer. Stop corners dwell for
``T`` so that no window mixes two legs: there the filtered curve is exactly
the polyline.

Safety. Where corners are rounded the flown curve differs from the planned
polyline, so it is checked exactly: each arc as a fine chord polyline, tested
with ``World.segment_distances`` against the clearance plus the chord's sag
``R (1 - cos(dphi / 2))``; then the whole curve, sampled every ``check_step_s``,
against the clearance plus ``a_max * h^2 / 8`` (a curve whose acceleration is
bounded by ``a_max`` stays within that of its chords). A corner whose arc or
neighbourhood fails is made a stop corner and the trajectory is rebuilt; the
stop corners reproduce the polyline, which the planner's gate verified. With
no ``World`` to check against, corners are never rounded.

Frames: input local ENU metres relative to home; output setpoints in local
NED (north = y, east = x, down = -z), yaw in radians clockwise from north.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from mbpf_uav.geo import enu_to_ned

# --------------------------------------------------------------------------- value types


@dataclass(frozen=True, kw_only=True)
class Limits:
    """What the trajectory may ask of the vehicle."""

    speed_m_s: float  # cruise speed, never exceeded
    accel_m_s2: float  # bound on |acceleration| (3D norm)
    jerk_m_s3: float | None = None  # bound on |jerk|; None: unlimited
    climb_m_s: float | None = None  # bound on the upward speed; None: only speed_m_s
    descent_m_s: float | None = None  # bound on the downward speed; None: only speed_m_s

    def __post_init__(self) -> None:
        for name in ("speed_m_s", "accel_m_s2", "jerk_m_s3", "climb_m_s", "descent_m_s"):
            value = getattr(self, name)
            if value is None and name in ("jerk_m_s3", "climb_m_s", "descent_m_s"):
                continue
            if isinstance(value, bool) or not isinstance(value, (int, float)):
                raise ValueError(f"Limits.{name}: must be a number (got {value!r})")
            if not math.isfinite(value) or value <= 0:
                raise ValueError(f"Limits.{name}: must be finite and > 0 (got {value!r})")


def limits_from_vehicle(vehicle, *, speed_m_s: float | None = None) -> Limits:
    """Limits from a ``VehicleOptions``; ``speed_m_s`` (e.g. ``--speed``) overrides the cruise speed."""
    return Limits(
        speed_m_s=float(speed_m_s if speed_m_s is not None else vehicle.cruise_speed_m_s),
        accel_m_s2=float(vehicle.max_accel_m_s2),
        jerk_m_s3=None if vehicle.max_jerk_m_s3 is None else float(vehicle.max_jerk_m_s3),
        climb_m_s=float(vehicle.max_climb_m_s),
        descent_m_s=float(vehicle.max_descent_m_s),
    )


def leg_speed_caps(u: np.ndarray, limits: Limits) -> np.ndarray:
    """The fastest each leg (unit direction ``u``, ENU) may be flown: the cruise speed, and no
    faster than the climb or descent bound allows along its vertical component.

    Autopilots limit vertical speed well below the horizontal one (PX4 MPC_Z_VEL_MAX_UP 3 m/s,
    MPC_Z_VEL_MAX_DN 1.5 m/s; ArduCopter WPNAV_SPEED_UP 2.5 m/s, WPNAV_SPEED_DN 1.5 m/s): a
    setpoint that descends faster runs away from the vehicle (seen on the real PX4: 5 m behind on
    case 2's last descent at 5 m/s).
    """
    cap = np.full(len(u), float(limits.speed_m_s))
    uz = u[:, 2] if len(u) else np.zeros(0)
    for bound, sel in ((limits.climb_m_s, uz > 1e-9), (limits.descent_m_s, uz < -1e-9)):
        if bound is not None:
            cap[sel] = np.minimum(cap[sel], float(bound) / np.abs(uz[sel]))
    return cap


@dataclass(frozen=True, kw_only=True)
class Setpoint:
    """One timed setpoint in local NED metres relative to home."""

    t_s: float
    north_m: float
    east_m: float
    down_m: float
    vn_m_s: float
    ve_m_s: float
    vd_m_s: float
    yaw_rad: float  # clockwise from north
    an_m_s2: float = 0.0  # acceleration feed-forward
    ae_m_s2: float = 0.0
    ad_m_s2: float = 0.0


@dataclass(frozen=True, kw_only=True, eq=False)
class SampledTrajectory:
    """A trajectory sampled at a rate, as arrays (NED)."""

    t_s: np.ndarray  # (N,)
    pos_ned_m: np.ndarray  # (N, 3)
    vel_ned_m_s: np.ndarray  # (N, 3)
    acc_ned_m_s2: np.ndarray  # (N, 3)
    yaw_rad: np.ndarray  # (N,)

    def __len__(self) -> int:
        return len(self.t_s)

    def setpoints(self) -> list[Setpoint]:
        p, v, a = self.pos_ned_m, self.vel_ned_m_s, self.acc_ned_m_s2
        return [
            Setpoint(
                t_s=float(self.t_s[i]), north_m=float(p[i, 0]), east_m=float(p[i, 1]),
                down_m=float(p[i, 2]), vn_m_s=float(v[i, 0]), ve_m_s=float(v[i, 1]),
                vd_m_s=float(v[i, 2]), yaw_rad=float(self.yaw_rad[i]), an_m_s2=float(a[i, 0]),
                ae_m_s2=float(a[i, 1]), ad_m_s2=float(a[i, 2]),
            )
            for i in range(len(self.t_s))
        ]  # fmt: skip


@dataclass(frozen=True, kw_only=True)
class TrajectoryOptions:
    """Tunables of the corner rounding and of its safety check."""

    corners: str = "auto"  # auto (round when a World is given) | round | sharp
    corner_deviation_m: float = 0.5  # largest distance of an arc from the vertex it replaces
    max_round_turn_deg: float = 170.0  # sharper corners are stop corners
    arc_sag_m: float = 1e-3  # chord sag of the arc polylines used in the exact check
    check_step_s: float = 0.02  # sampling step of the whole-curve check
    max_repairs: int = 8  # rebuilds before every corner is made a stop corner
    arc_shrink_steps: int = 3  # times an arc's cut distance is halved before it becomes a stop
    tracking_lag_s: float = 0.5  # the vehicle's response time: a corner's speed change times this is its swing
    margin_share: float = 0.5  # share of the clearance left at a corner that the swing may use
    min_corner_speed_m_s: float = 0.5  # corner speeds from the clearance are never set below this
    end_decel_share: float = 1.0  # the stop at the goal brakes at this share of a_max (offboard: 0.5)

    def __post_init__(self) -> None:
        if self.corners not in ("auto", "round", "sharp"):
            raise ValueError(f"TrajectoryOptions.corners: 'auto', 'round' or 'sharp' (got {self.corners!r})")
        if not 0.0 < self.end_decel_share <= 1.0:
            raise ValueError(f"TrajectoryOptions.end_decel_share: must be in (0, 1] (got {self.end_decel_share!r})")
        for name in ("tracking_lag_s", "margin_share", "min_corner_speed_m_s"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
                raise ValueError(f"TrajectoryOptions.{name}: must be finite and >= 0 (got {value!r})")


# --------------------------------------------------------------------------- the trajectory

_LINE, _ARC = 0, 1


@dataclass(frozen=True, kw_only=True, eq=False)
class _Pieces:
    """The unfiltered trajectory: line pieces (constant tangential accel) and constant-speed arcs.

    All arrays have one row per piece; positions are ENU metres.
    """

    t0: np.ndarray  # (K,) start time
    dur: np.ndarray  # (K,) duration
    kind: np.ndarray  # (K,) _LINE or _ARC
    p0: np.ndarray  # (K, 3) start point
    u: np.ndarray  # (K, 3) line direction, or the arc's start tangent
    n: np.ndarray  # (K, 3) arc: unit vector from the start point towards the centre
    v0: np.ndarray  # (K,) start speed (arcs: the constant speed)
    acc: np.ndarray  # (K,) tangential acceleration (lines)
    radius: np.ndarray  # (K,) arc radius (lines: 0)
    integral0: np.ndarray  # (K, 3) integral of position over [0, t0]
    corner: np.ndarray  # (K,) the corner an arc rounds (else -1)
    duration_s: float
    start: np.ndarray  # (3,)
    end: np.ndarray  # (3,)
    end_integral: np.ndarray  # (3,) integral of position over [0, duration]

    def evaluate(self, t: np.ndarray):
        """Position, velocity, acceleration, tangent and position integral at times ``t`` (M,).

        Before 0 and after the duration the vehicle rests at the start or end.
        """
        t = np.asarray(t, dtype=float)
        m = len(t)
        pos, vel, acc = np.zeros((m, 3)), np.zeros((m, 3)), np.zeros((m, 3))
        tan, integ = np.zeros((m, 3)), np.zeros((m, 3))
        before, after = t <= 0.0, t >= self.duration_s
        pos[before], integ[before] = self.start, self.start * t[before, None]
        pos[after] = self.end
        integ[after] = self.end_integral + self.end * (t[after, None] - self.duration_s)
        if len(self.t0):
            tan[before] = self.u[0]
            tan[after] = self.u[-1] if self.kind[-1] == _LINE else _arc_tangent_end(self, -1)
        inside = ~(before | after)
        if len(self.t0) and np.any(inside):
            ti = t[inside]
            k = np.clip(np.searchsorted(self.t0, ti, side="right") - 1, 0, len(self.t0) - 1)
            tau = np.clip(ti - self.t0[k], 0.0, self.dur[k])
            p, v, a, g, q = _eval_pieces(self, k, tau)
            pos[inside], vel[inside], acc[inside], tan[inside] = p, v, a, g
            integ[inside] = self.integral0[k] + q
        return pos, vel, acc, tan, integ


def _arc_tangent_end(pc: _Pieces, k: int) -> np.ndarray:
    phi = pc.v0[k] * pc.dur[k] / pc.radius[k]
    return pc.u[k] * math.cos(phi) + pc.n[k] * math.sin(phi)


def _phi_minus_sin(phi: np.ndarray) -> np.ndarray:
    """phi - sin(phi) without cancellation for small phi."""
    small = np.abs(phi) < 1e-2
    p2 = phi * phi
    series = phi * p2 / 6.0 * (1.0 - p2 / 20.0 * (1.0 - p2 / 42.0))
    return np.where(small, series, phi - np.sin(phi))


def _eval_pieces(pc: _Pieces, k: np.ndarray, tau: np.ndarray):
    kind = pc.kind[k]
    p0, u, n = pc.p0[k], pc.u[k], pc.n[k]
    v0, a0, r = pc.v0[k], pc.acc[k], pc.radius[k]
    # lines: s = v0 t + a t^2 / 2
    s = v0 * tau + 0.5 * a0 * tau * tau
    pos = p0 + u * s[:, None]
    vel = u * (v0 + a0 * tau)[:, None]
    acc = u * a0[:, None]
    tan = u.copy()
    integ = p0 * tau[:, None] + u * (0.5 * v0 * tau**2 + a0 * tau**3 / 6.0)[:, None]
    arc = kind == _ARC
    if np.any(arc):
        ra, va, ta = r[arc], v0[arc], tau[arc]
        ua, na, pa = u[arc], n[arc], p0[arc]
        phi = va * ta / ra
        sin, cos, half = np.sin(phi), np.cos(phi), np.sin(phi / 2.0)
        pos[arc] = pa + ua * (ra * sin)[:, None] + na * (2.0 * ra * half * half)[:, None]
        tan[arc] = ua * cos[:, None] + na * sin[:, None]
        vel[arc] = tan[arc] * va[:, None]
        acc[arc] = (ua * (-sin)[:, None] + na * cos[:, None]) * (va * va / ra)[:, None]
        r_over_w = ra * ra / va
        integ[arc] = (
            pa * ta[:, None]
            + ua * (r_over_w * 2.0 * half * half)[:, None]
            + na * (r_over_w * _phi_minus_sin(phi))[:, None]
        )
    return pos, vel, acc, tan, integ


class TimedCurve:
    """Sampling shared by every timed flight (:class:`Trajectory`, a trajectory with holds, a
    re-timed one): a subclass gives ``duration_s``, ``yaw`` ("path" or a fixed NED yaw, rad) and
    ``states_enu(t) -> (position, velocity, acceleration, unit tangent)`` in ENU."""

    duration_s: float
    yaw: str | float

    def states_enu(self, t_s: np.ndarray):  # pragma: no cover - every subclass defines it
        raise NotImplementedError

    def _sampled(self, t: np.ndarray) -> SampledTrajectory:
        p, v, a, g = self.states_enu(t)
        if isinstance(self.yaw, str):
            yaw = np.arctan2(g[:, 0], g[:, 1])  # ENU tangent -> NED yaw (east over north)
        else:
            yaw = np.full(len(t), float(self.yaw))
        return SampledTrajectory(
            t_s=t, pos_ned_m=enu_to_ned(p), vel_ned_m_s=enu_to_ned(v),
            acc_ned_m_s2=enu_to_ned(a), yaw_rad=yaw,
        )  # fmt: skip

    def sample_arrays(self, rate_hz: float, *, t0_s: float = 0.0) -> SampledTrajectory:
        """Samples every ``1 / rate_hz`` s from ``t0_s``, the last one at exactly the end."""
        if not (rate_hz > 0 and math.isfinite(rate_hz)):
            raise ValueError(f"rate_hz must be > 0 (got {rate_hz!r})")
        n = int(math.floor((self.duration_s - t0_s) * rate_hz + 1e-9)) + 1
        t = t0_s + np.arange(max(n, 1)) / rate_hz
        if t[-1] < self.duration_s - 1e-9:
            t = np.append(t, self.duration_s)
        return self._sampled(t)

    def samples_at(self, t_s: np.ndarray) -> SampledTrajectory:
        """Setpoints at arbitrary times ``t_s`` (M,) (clamped to rest outside the flight)."""
        return self._sampled(np.atleast_1d(np.asarray(t_s, dtype=float)))

    def sample(self, rate_hz: float) -> list[Setpoint]:
        """Setpoints at the stream rate, from rest at t = 0 to rest at ``duration_s``."""
        return self.sample_arrays(rate_hz).setpoints()

    def state_at(self, t_s: float) -> Setpoint:
        """The setpoint at time ``t_s`` (clamped to the flight)."""
        t = min(max(float(t_s), 0.0), self.duration_s)
        return self._sampled(np.array([t])).setpoints()[0]


@dataclass(frozen=True, eq=False)
class Trajectory(TimedCurve):
    """A timed flight along a path, from rest to rest.

    ``duration_s`` is the flight time. ``state_at(t)`` and ``sample(rate_hz)``
    give setpoints in local NED (see the module docstring); the figures
    below describe how the path was turned into the curve.
    """

    duration_s: float
    limits: Limits
    yaw: str | float  # "path" or a fixed NED yaw in radians
    rounded_corners: int  # corners flown as arcs
    stop_corners: int  # corners where the vehicle stops
    max_deviation_m: float  # bound on the distance of the flown curve from the polyline
    checked_clearance_m: float | None  # clearance the curve was checked against (None: no World)
    _pieces: _Pieces = field(repr=False)
    _window_s: float = field(repr=False, default=0.0)  # jerk filter window (0: none)

    @property
    def window_s(self) -> float:
        """Length of the jerk-limiting moving average (0 without a jerk limit)."""
        return self._window_s

    def states_enu(self, t_s: np.ndarray):
        """Position, velocity, acceleration (ENU, (M, 3) each) and tangent at times ``t_s``."""
        t = np.asarray(t_s, dtype=float)
        w = self._window_s
        if w <= 0.0:
            p, v, a, g, _ = self._pieces.evaluate(t)
            return p, v, a, g
        # causal moving average over [t - w, t] of the unfiltered curve
        p1, v1, a1, _, i1 = self._pieces.evaluate(t)
        p0, v0, a0, _, i0 = self._pieces.evaluate(t - w)
        _, _, _, g, _ = self._pieces.evaluate(t - w / 2.0)
        return (i1 - i0) / w, (p1 - p0) / w, (v1 - v0) / w, g

    def points_enu(self, step_s: float) -> np.ndarray:
        """The flown curve sampled every ``step_s`` (ENU (M, 3)), for plots and checks."""
        n = max(int(math.ceil(self.duration_s / step_s)), 1)
        return self.states_enu(np.linspace(0.0, self.duration_s, n + 1))[0]


# --------------------------------------------------------------------------- construction


@dataclass(frozen=True, kw_only=True, eq=False)
class _Corners:
    """Per interior vertex: cut distance (0: none), radius, whether it is a stop."""

    cut_m: np.ndarray  # (M-2,)
    radius_m: np.ndarray  # (M-2,)
    stop: np.ndarray  # (M-2,) bool


def _clean(points: np.ndarray) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) == 0:
        raise ValueError(f"points_enu must be (N, 3) with N >= 1 (got shape {pts.shape})")
    if not np.all(np.isfinite(pts)):
        raise ValueError("points_enu has a non-finite coordinate")
    keep = np.ones(len(pts), dtype=bool)
    keep[1:] = np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9
    return pts[keep]


def _legs(pts: np.ndarray):
    d = np.diff(pts, axis=0)
    length = np.linalg.norm(d, axis=1)
    return length, d / length[:, None]


def _turns(u: np.ndarray) -> np.ndarray:
    cos = np.clip(np.sum(u[:-1] * u[1:], axis=1), -1.0, 1.0)
    sin = np.linalg.norm(np.cross(u[:-1], u[1:]), axis=1)
    return np.arctan2(sin, cos)


def _initial_corners(pts, length, u, limits: Limits, opts: TrajectoryOptions, round_ok: bool):
    theta = _turns(u)
    n = len(theta)
    cut, radius = np.zeros(n), np.zeros(n)
    stop = np.zeros(n, dtype=bool)
    if n == 0:
        return _Corners(cut_m=cut, radius_m=radius, stop=stop)
    straight = theta < 1e-9
    roundable = ~straight & (theta <= math.radians(opts.max_round_turn_deg)) & round_ok
    stop[:] = ~straight & ~roundable
    half_leg = 0.5 * np.minimum(length[:-1], length[1:])
    with np.errstate(divide="ignore"):
        by_dev = opts.corner_deviation_m / np.tan(theta / 4.0)
    cut = np.where(roundable, np.minimum(half_leg, by_dev), 0.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        radius = np.where(roundable, cut / np.tan(theta / 2.0), 0.0)
    return _Corners(cut_m=cut, radius_m=radius, stop=stop)


def _arc_geometry(pts, u, corners: _Corners, j: int):
    """Tangent points, unit normal towards the centre and turn angle of corner j (vertex j+1)."""
    v = pts[j + 1]
    u1, u2 = u[j], u[j + 1]
    d = corners.cut_m[j]
    perp = u2 - np.dot(u2, u1) * u1
    nrm = perp / np.linalg.norm(perp)
    theta = math.atan2(float(np.linalg.norm(np.cross(u1, u2))), float(np.clip(np.dot(u1, u2), -1, 1)))
    return v - u1 * d, v + u2 * d, nrm, theta


def _arc_chords(pts, u, corners: _Corners, js: np.ndarray, sag_m: float):
    """Chord polylines of the arcs of corners ``js``: (a, b, sag, corner index) per chord."""
    a_all, b_all, sag_all, owner = [], [], [], []
    for j in js:
        t1, _, nrm, theta = _arc_geometry(pts, u, corners, int(j))
        r = corners.radius_m[j]
        dphi_max = 2.0 * math.acos(max(1.0 - sag_m / r, -1.0)) if r > sag_m else math.pi / 2
        m = int(min(max(math.ceil(theta / max(dphi_max, 1e-6)), 2), 256))
        phi = np.linspace(0.0, theta, m + 1)
        p = t1 + np.outer(r * np.sin(phi), u[j]) + np.outer(2 * r * np.sin(phi / 2) ** 2, nrm)
        a_all.append(p[:-1])
        b_all.append(p[1:])
        sag_all.append(np.full(m, r * (1.0 - math.cos(theta / m / 2.0))))
        owner.append(np.full(m, j))
    if not a_all:
        z = np.zeros((0, 3))
        return z, z, np.zeros(0), np.zeros(0, dtype=int)
    return np.vstack(a_all), np.vstack(b_all), np.concatenate(sag_all), np.concatenate(owner)


def _check_arcs(pts, u, corners: _Corners, world, opts: TrajectoryOptions) -> _Corners:
    """Shrink, then stop, every arc that is not exactly clear of the world."""
    cut, radius, stop = corners.cut_m.copy(), corners.radius_m.copy(), corners.stop.copy()
    clearance = world.clearance_m
    for attempt in range(opts.arc_shrink_steps + 1):
        cur = _Corners(cut_m=cut, radius_m=radius, stop=stop)
        js = np.flatnonzero(cut > 0)
        if len(js) == 0:
            break
        a, b, sag, owner = _arc_chords(pts, u, cur, js, opts.arc_sag_m)
        dist = world.segment_distances(a, b, clearance + float(sag.max()) + 1e-3)
        bad_chord = ~(dist > clearance + sag + 1e-6)
        bad = np.unique(owner[bad_chord])
        if len(bad) == 0:
            break
        if attempt == opts.arc_shrink_steps:
            cut[bad], radius[bad], stop[bad] = 0.0, 0.0, True
        else:
            cut[bad] *= 0.5
            radius[bad] *= 0.5
    return _Corners(cut_m=cut, radius_m=radius, stop=stop)


def _end_decels(free_len: np.ndarray, limits: Limits, share: float) -> np.ndarray:
    """Per-leg deceleration: ``share * a_max`` on the legs within braking distance of the goal."""
    amax = limits.accel_m_s2
    dec = np.full(len(free_len), amax)
    if not 0.0 < share < 1.0 or len(free_len) == 0:
        return dec
    a_end = share * amax
    brake_m = limits.speed_m_s**2 / (2.0 * a_end)
    to_goal_from_leg_end = np.concatenate([np.cumsum(free_len[::-1])[::-1][1:], [0.0]])
    dec[to_goal_from_leg_end < brake_m] = a_end
    return dec


def _node_speeds(length, u, corners: _Corners, limits: Limits, corner_cap: np.ndarray | None = None,
                 end_share: float = 1.0):
    """Speeds at the M nodes (start, corners, end) after the forward/backward passes."""
    vmax, amax = limits.speed_m_s, limits.accel_m_s2
    legs = leg_speed_caps(u, limits)
    cap = np.full(len(length) + 1, float(vmax))  # float: integer limits must not truncate speeds
    cap[0] = cap[-1] = 0.0
    inner = cap[1:-1]
    rounded = corners.cut_m > 0
    inner[rounded] = np.minimum(vmax, np.sqrt(amax * corners.radius_m[rounded]))
    inner[:] = np.minimum(inner, np.minimum(legs[:-1], legs[1:]))  # a node is no faster than its legs
    if corner_cap is not None:
        inner[:] = np.minimum(inner, corner_cap)
    inner[corners.stop] = 0.0
    free_len = length - np.concatenate([[0.0], corners.cut_m]) - np.concatenate([corners.cut_m, [0.0]])
    free_len = np.maximum(free_len, 0.0)
    v = cap.copy()
    for i in range(len(free_len)):  # forward: accelerate at most a_max
        v[i + 1] = min(v[i + 1], math.sqrt(v[i] ** 2 + 2.0 * amax * free_len[i]))
    dec = _end_decels(free_len, limits, end_share)
    for i in range(len(free_len) - 1, -1, -1):  # backward: decelerate at most a_max (gentler near the goal)
        v[i] = min(v[i], math.sqrt(v[i + 1] ** 2 + 2.0 * dec[i] * free_len[i]))
    return v, free_len, dec


class _Builder:
    def __init__(self) -> None:
        self.rows: list[tuple] = []
        self.t = 0.0

    def line(self, p0, u, v0, acc, dur):
        if dur > 0.0:
            self.rows.append((self.t, dur, _LINE, p0, u, np.zeros(3), v0, acc, 0.0, -1))
            self.t += dur

    def arc(self, p0, u, nrm, speed, radius, theta, corner):
        dur = radius * theta / speed
        if dur > 0.0:
            self.rows.append((self.t, dur, _ARC, p0, u, nrm, speed, 0.0, radius, corner))
            self.t += dur

    def finish(self, start, end) -> _Pieces:
        if not self.rows:
            self.rows.append((0.0, 0.0, _LINE, start, np.array([1.0, 0.0, 0.0]), np.zeros(3), 0.0, 0.0, 0.0, -1))
        cols = list(zip(*self.rows, strict=True))
        t0, dur = np.array(cols[0]), np.array(cols[1])
        pc = _Pieces(
            t0=t0, dur=dur, kind=np.array(cols[2], dtype=int), p0=np.array(cols[3]),
            u=np.array(cols[4]), n=np.array(cols[5]), v0=np.array(cols[6], dtype=float),
            acc=np.array(cols[7], dtype=float), radius=np.array(cols[8], dtype=float),
            integral0=np.zeros((len(t0), 3)), corner=np.array(cols[9], dtype=int),
            duration_s=float(self.t), start=np.asarray(start, float), end=np.asarray(end, float),
            end_integral=np.zeros(3),
        )  # fmt: skip
        _, _, _, _, q = _eval_pieces(pc, np.arange(len(t0)), dur)
        integral0 = np.vstack([np.zeros(3), np.cumsum(q, axis=0)[:-1]])
        object.__setattr__(pc, "integral0", integral0)
        object.__setattr__(pc, "end_integral", integral0[-1] + q[-1])
        return pc


def _build(pts, length, u, corners: _Corners, limits: Limits, dwell_s: float, cap=None,
           end_share: float = 1.0) -> _Pieces:
    """Lines with trapezoidal speed profiles between the corner nodes."""
    amax = limits.accel_m_s2
    v, free_len, decs = _node_speeds(length, u, corners, limits, cap, end_share)
    legs = leg_speed_caps(u, limits)
    cut_in = np.concatenate([[0.0], corners.cut_m])  # at the start of each leg
    b = _Builder()
    for i, ell in enumerate(free_len):
        start = pts[i] + u[i] * cut_in[i]
        va, vb = v[i], v[i + 1]
        if ell > 0.0:
            dec = float(decs[i])
            peak2 = (2.0 * amax * dec * ell + dec * va * va + amax * vb * vb) / (amax + dec)
            vp = min(float(legs[i]), math.sqrt(max(peak2, 0.0)))
            vp = max(vp, va, vb)
            s_acc = (vp * vp - va * va) / (2.0 * amax)
            s_dec = (vp * vp - vb * vb) / (2.0 * dec)
            s_cru = max(ell - s_acc - s_dec, 0.0)
            b.line(start, u[i], va, amax, (vp - va) / amax)
            b.line(start + u[i] * s_acc, u[i], vp, 0.0, s_cru / vp if vp > 0 else 0.0)
            b.line(start + u[i] * (s_acc + s_cru), u[i], vp, -dec, (vp - vb) / dec)
        j = i  # corner after leg i
        if j < len(corners.cut_m):
            if corners.cut_m[j] > 0:
                t1, _, nrm, theta = _arc_geometry(pts, u, corners, j)
                b.arc(t1, u[j], nrm, v[j + 1], corners.radius_m[j], theta, j)
            elif corners.stop[j]:
                b.line(pts[j + 1], u[j + 1], 0.0, 0.0, dwell_s)
    return b.finish(pts[0], pts[-1])


def _bad_corners(traj: Trajectory, world, opts: TrajectoryOptions) -> np.ndarray:
    """Rounded corners whose neighbourhood of the flown curve is not exactly clear."""
    pc = traj._pieces
    arcs = np.flatnonzero(pc.kind == _ARC)
    if len(arcs) == 0:
        return np.zeros(0, dtype=int)
    h = opts.check_step_s
    n = max(int(math.ceil(traj.duration_s / h)), 1)
    t = np.linspace(0.0, traj.duration_s, n + 1)
    h = traj.duration_s / n
    p = traj.states_enu(t)[0]
    sag = traj.limits.accel_m_s2 * h * h / 8.0
    ok = world.segments_free(p[:-1], p[1:], clearance_m=world.clearance_m + sag)
    if np.all(ok):
        return np.zeros(0, dtype=int)
    bad_lo, bad_hi = t[:-1][~ok], t[1:][~ok]
    # an arc over base times [ta, tb] moves the filtered curve over [ta, tb + window]
    ta = pc.t0[arcs] - h
    tb = pc.t0[arcs] + pc.dur[arcs] + traj.window_s + h
    hit = (bad_lo[None, :] <= tb[:, None]) & (bad_hi[None, :] >= ta[:, None])
    # failures touching no arc lie on the polyline, which is flown exactly there
    return np.unique(pc.corner[arcs[np.any(hit, axis=1)]])


def trajectory_from_path(
    points_enu: np.ndarray,
    limits: Limits,
    *,
    world=None,
    yaw: str | float = "path",
    options: TrajectoryOptions | None = None,
) -> Trajectory:
    """Time-parameterise a polyline from rest to rest under ``limits``.

    Parameters
    ----------
    points_enu : ndarray (N, 3)
        The planned path, local ENU metres relative to home.
    limits : Limits
        Cruise speed, acceleration and (optional) jerk bounds.
    world : World, optional
        When given, corners may be rounded; the rounded curve is checked
        exactly against ``world.clearance_m`` and corners that fail become
        stop corners. Without a world the polyline is flown exactly.
    yaw : "path" or float
        "path": heading along the path's tangent; a float: a fixed NED yaw (rad).
    options : TrajectoryOptions, optional

    Returns
    -------
    Trajectory
        ``duration_s`` is the flight time.
    """
    opts = options or TrajectoryOptions()
    if not (yaw == "path" or (isinstance(yaw, (int, float)) and math.isfinite(yaw))):
        raise ValueError(f"yaw must be 'path' or a finite angle in radians (got {yaw!r})")
    if opts.corners == "round" and world is None:
        raise ValueError("rounded corners need a World to check them against")
    pts = _clean(points_enu)
    window = 0.0 if limits.jerk_m_s3 is None else 2.0 * limits.accel_m_s2 / limits.jerk_m_s3
    yaw_value: str | float = "path" if yaw == "path" else float(yaw)
    if len(pts) < 2:
        pc = _Builder().finish(pts[0], pts[0])
        return Trajectory(
            duration_s=0.0, limits=limits, yaw=yaw_value, rounded_corners=0, stop_corners=0,
            max_deviation_m=0.0, checked_clearance_m=None, _pieces=pc, _window_s=0.0,
        )  # fmt: skip
    length, u = _legs(pts)
    round_ok = opts.corners == "round" or (opts.corners == "auto" and world is not None)
    corners = _initial_corners(pts, length, u, limits, opts, round_ok)
    if world is not None and np.any(corners.cut_m > 0):
        corners = _check_arcs(pts, u, corners, world, opts)
    cap = None if world is None else corner_speed_caps(pts, u, world, opts)
    traj = _make(pts, length, u, corners, limits, window, yaw_value, world, cap,
                 opts.end_decel_share)
    for attempt in range(opts.max_repairs + 1):
        if world is None or traj.rounded_corners == 0:
            break
        bad = _bad_corners(traj, world, opts)
        if len(bad) == 0:
            break
        cut, radius, stop = corners.cut_m.copy(), corners.radius_m.copy(), corners.stop.copy()
        if attempt == opts.max_repairs:
            bad = np.flatnonzero(cut > 0)
        cut[bad], radius[bad], stop[bad] = 0.0, 0.0, True
        corners = _Corners(cut_m=cut, radius_m=radius, stop=stop)
        traj = _make(pts, length, u, corners, limits, window, yaw_value, world, cap, opts.end_decel_share)
    return traj


def corner_speed_caps(pts: np.ndarray, u: np.ndarray, world, opts: TrajectoryOptions) -> np.ndarray:
    """Speed cap (m/s) at each interior vertex from its turn and the clearance left there.

    A vehicle that answers a change of velocity ``dv`` within about
    ``tracking_lag_s`` swings about ``tracking_lag_s * dv`` off the curve; at a
    corner turning by ``theta`` at speed ``v``, ``dv = 2 v sin(theta / 2)``. The
    flown track must keep half the clearance, so the swing may use
    ``margin_share`` of what the vertex has beyond that:
    ``v <= margin_share * (d - clearance / 2) / (tracking_lag_s * 2 sin(theta / 2))``,
    ``d`` the exact distance from the vertex to the nearest obstacle less the
    corner's allowed rounding deviation. Straight-through vertices and
    worlds without obstacles get no cap (inf).
    """
    theta = _turns(u)
    n = len(theta)
    cap = np.full(n, np.inf)
    if n == 0 or opts.tracking_lag_s <= 0 or not len(getattr(world, "obstacles", ())):
        return cap
    d = np.asarray(world.signed_distance(pts[1:-1]), dtype=float) - opts.corner_deviation_m
    left = np.maximum(d - world.clearance_m / 2.0, 0.0)
    swing = opts.tracking_lag_s * 2.0 * np.sin(theta / 2.0)
    with np.errstate(divide="ignore", invalid="ignore"):
        raw = np.where(swing > 1e-9, opts.margin_share * left / swing, np.inf)
    return np.maximum(raw, opts.min_corner_speed_m_s)


def offboard_options() -> TrajectoryOptions:
    """The options an offboard flight uses: the stop at the goal brakes at half the acceleration,
    so a vehicle that lags its setpoint a little still stops there without overshoot."""
    return TrajectoryOptions(end_decel_share=0.5)


def climb_trajectory(from_enu: np.ndarray, to_enu: np.ndarray, limits: Limits, *,
                     yaw: str | float = "path") -> Trajectory:
    """The climb from where the vehicle is (on the ground or hovering) to the path's start.

    One straight line from rest to rest under ``limits``; the offboard flight
    flies exactly this, and the whole-flight check checks exactly this.
    """
    pts = np.vstack([np.asarray(from_enu, float), np.asarray(to_enu, float)])
    return trajectory_from_path(pts, limits, yaw=yaw)


def _make(pts, length, u, corners: _Corners, limits, window, yaw, world, cap=None,
          end_share: float = 1.0) -> Trajectory:
    pc = _build(pts, length, u, corners, limits, window, cap, end_share)
    rounded = corners.cut_m > 0
    theta = _turns(u)
    arc_dev = float(np.max(corners.cut_m[rounded] * np.tan(theta[rounded] / 4.0), initial=0.0))
    filt_dev = limits.accel_m_s2 * window * window / 24.0  # |avg(p) - p(t)| for |a| <= a_max
    return Trajectory(
        duration_s=pc.duration_s + window,
        limits=limits,
        yaw=yaw,
        rounded_corners=int(rounded.sum()),
        stop_corners=int(corners.stop.sum()),
        max_deviation_m=arc_dev + (filt_dev if np.any(rounded) else 0.0),
        checked_clearance_m=None if world is None else float(world.clearance_m),
        _pieces=pc,
        _window_s=window,
    )
