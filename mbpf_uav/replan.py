"""Replanning in flight against predicted traffic: the same curve, a new timing.

When the trajectory being flown comes within the clearance of a predicted
aircraft (``traffic.py``) over the next ``horizon_s``, :func:`replan` builds
a new trajectory that starts as the current one (so the switch is
continuous in position and velocity), and then

1. keeps the current timing for a while (``BRAKE_DELAYS_S``),
2. brakes along the curve to rest,
3. hovers there (``WAITS_S``), and
4. goes on along the rest of the curve to the goal, under the speed the
   original trajectory had at each point (so corners and stop corners are
   flown no faster than before) and the acceleration limit.

The geometry never changes: every candidate flies the curve that was planned
and proven clear of the static world (and of the mission's own moving
obstacles, which are checked again with the new timing). Of the candidates
that keep more than the clearance from every predicted aircraft over the
horizon and over the whole rest of the flight (``fast_clear``: a proved
lower bound between samples), the earliest arrival wins; when none does, the vehicle
brakes and holds for the horizon (and is re-planned before it would go on).

The profile is computed in closed form on an arc-length grid (forward and
backward passes with cumulative minima), so a replan with five aircraft
costs a few tens of milliseconds; the space-time planner's own mending
(``planner/spacetime.py``) re-plans the path and is kept for the ground.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from mbpf_uav.motion import Conflict, MovingObstacle, SpaceTimeCheck
from mbpf_uav.path import arc_lengths
from mbpf_uav.trajectory import Limits, TimedCurve

SAMPLE_S = 0.02  # the current trajectory is resampled this finely into the new one's curve
ARC_STEP_M = 0.05  # grid of the new speed profile along the curve
BRAKE_DELAYS_S = (0.0, 1.0, 2.0, 4.0, 6.0, 8.0, 12.0)  # keep the current timing this long, then brake
WAITS_S = (0.0, 0.5, 1.0, 2.0, 3.0, 4.0, 6.0, 8.0, 10.0, 13.0, 16.0, 20.0, 25.0, 30.0)
CHECK_STEP_S = 0.1  # sample step of the check (bound between samples: a_max h^2 / 8)
DECISION_BUDGET_S = 0.07  # wall time after which no more detour candidates are tried (then: hold)


@dataclass(frozen=True, kw_only=True, eq=False)
class ArcTimed(TimedCurve):
    """A trajectory along a fixed curve with its own timing ``s(t)``.

    Answers what ``trajectory.Trajectory`` answers (``states_enu``,
    ``samples_at``, ``sample_arrays``, ``state_at``, ``duration_s``,
    ``limits``), so the streamer and the CSV writer take it.
    """

    curve_s_m: np.ndarray  # (N,) arc length, non-decreasing
    curve_m: np.ndarray  # (N, 3) ENU points
    tangent: np.ndarray  # (N, 3) unit tangent
    t_s: np.ndarray  # (K,) increasing times
    s_m: np.ndarray  # (K,) arc length at those times
    u_m_s: np.ndarray  # (K,) speed along the curve
    a_m_s2: np.ndarray  # (K,) acceleration along the curve
    limits: Limits
    yaw: str | float = "path"
    rounded_corners: int = 0
    stop_corners: int = 0
    max_deviation_m: float = 0.0

    @property
    def duration_s(self) -> float:  # type: ignore[override]  # TimedCurve declares it; here it is derived
        return float(self.t_s[-1])

    @property
    def length_m(self) -> float:
        """Arc length flown, start to end."""
        return float(self.s_m[-1] - self.s_m[0])

    def with_yaw(self, yaw) -> ArcTimed:
        return replace(self, yaw=yaw)

    def _at_arc(self, s: np.ndarray):
        c = self.curve_s_m
        p = np.column_stack([np.interp(s, c, self.curve_m[:, i]) for i in range(3)])
        g = np.column_stack([np.interp(s, c, self.tangent[:, i]) for i in range(3)])
        g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
        return p, g

    def states_enu(self, t_s):
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.duration_s)
        s = np.interp(t, self.t_s, self.s_m)
        u = np.interp(t, self.t_s, self.u_m_s)
        a = np.interp(t, self.t_s, self.a_m_s2)
        p, g = self._at_arc(s)
        # curvature term: d(tangent)/ds u^2, from a short central difference along the curve
        h = 0.1
        _, g1 = self._at_arc(np.minimum(s + h, self.curve_s_m[-1]))
        _, g0 = self._at_arc(np.maximum(s - h, self.curve_s_m[0]))
        span = np.maximum(np.minimum(s + h, self.curve_s_m[-1]) - np.maximum(s - h, self.curve_s_m[0]), 1e-9)
        acc = g * a[:, None] + (g1 - g0) / span[:, None] * (u * u)[:, None]
        return p, g * u[:, None], acc, g

    def positions_enu(self, t_s) -> np.ndarray:
        t = np.clip(np.atleast_1d(np.asarray(t_s, dtype=float)), 0.0, self.duration_s)
        return self._at_arc(np.interp(t, self.t_s, self.s_m))[0]


@dataclass(frozen=True, kw_only=True, eq=False)
class _Ahead:
    """The current trajectory from ``tau0`` on, resampled: its curve and its own timing."""

    t: np.ndarray  # times since tau0
    s: np.ndarray  # arc length along the curve
    u: np.ndarray  # speed
    a: np.ndarray  # acceleration along the curve
    p: np.ndarray  # positions
    g: np.ndarray  # unit tangents
    cap_s: np.ndarray  # arc grid of the speed ceiling
    cap: np.ndarray  # speed ceiling on it (the current trajectory's own speed there)
    curve_s: np.ndarray  # the curve without repeated arcs (where the trajectory stood)
    curve_p: np.ndarray
    curve_g: np.ndarray


def _ahead(traj, tau0_s: float) -> _Ahead:
    rest = max(traj.duration_s - tau0_s, 0.0)
    n = max(int(math.ceil(rest / SAMPLE_S)), 1)
    t = np.linspace(0.0, rest, n + 1)
    p, v, _, g = traj.states_enu(tau0_s + t)
    u = np.linalg.norm(v, axis=1)
    gn = np.linalg.norm(g, axis=1, keepdims=True)
    g = np.where(gn > 1e-9, g / np.maximum(gn, 1e-12), np.array([1.0, 0.0, 0.0]))
    moving = u > 1e-9
    g[moving] = v[moving] / u[moving, None]
    s = arc_lengths(p)
    a = np.gradient(u, t) if len(t) > 1 else np.zeros(1)
    # the ceiling: the current trajectory's own speed there; where it stops (a stop corner) a grid
    # point of its own with speed zero, so the new timing stops there too
    stops = np.unique(s[u < 1e-3])
    if len(stops):  # one stop per place (a hover's end and the next start are one stop), none at the start
        stops = stops[np.concatenate([[True], np.diff(stops) > ARC_STEP_M])]
        stops = stops[stops > ARC_STEP_M]
    grid = np.unique(np.concatenate([np.arange(0.0, s[-1], ARC_STEP_M), stops, [s[-1]]]))
    cap = np.interp(grid, s, u)
    cap[np.isin(grid, stops)] = 0.0
    cs, first = np.unique(s, return_index=True)
    return _Ahead(t=t, s=s, u=u, a=a, p=p, g=g, cap_s=grid, cap=cap, curve_s=cs, curve_p=p[first], curve_g=g[first])


def _go_profile(ah: _Ahead, s_from: float, accel: float):
    """From rest at ``s_from`` to rest at the end: times, arcs, speeds, accelerations (closed form)."""
    sel = ah.cap_s > s_from + ARC_STEP_M / 2.0  # at rest here already: no stop just ahead
    s = np.concatenate([[s_from], ah.cap_s[sel]])
    lim = np.concatenate([[0.0], ah.cap[sel]])
    lim[-1] = 0.0
    inner = lim[1:-1]
    inner[inner < 1e-6] = 0.0  # a stop corner: pass it at rest, accelerate again after it
    out = speed_profile(s, lim, 0.0, accel)
    assert out is not None  # from rest it can always stop in time
    return out


def speed_profile(s: np.ndarray, lim: np.ndarray, u0: float, accel: float):
    """The fastest profile from speed ``u0`` at ``s[0]`` to rest at ``s[-1]`` under the ceiling ``lim``
    and the acceleration limit, in closed form (backward and forward passes with cumulative minima):
    times, arcs, speeds, accelerations; None when it cannot brake from ``u0`` in time."""
    two_a = 2.0 * accel
    back = np.minimum.accumulate((lim**2 + two_a * s)[::-1])[::-1] - two_a * s
    if back[0] < u0 * u0 - 1e-6:
        return None
    fwd = np.minimum.accumulate(lim**2 - two_a * s) + two_a * s
    v = np.sqrt(np.maximum(np.minimum(np.minimum(back, fwd), lim**2), 0.0))
    v[0] = u0
    ds = np.diff(s)
    both = v[:-1] + v[1:]
    dt = np.where(both > 1e-6, 2.0 * ds / np.maximum(both, 1e-6), np.sqrt(4.0 * ds / accel))  # from rest and back
    t = np.concatenate([[0.0], np.cumsum(dt)])
    acc = np.zeros(len(s))
    acc[:-1] = np.where(dt > 0, np.diff(v) / np.maximum(dt, 1e-12), 0.0)
    return t, s, v, acc


@dataclass(frozen=True, kw_only=True)
class Plan:
    """One candidate: keep the timing ``delay_s`` past the switch, brake, wait ``wait_s``, go on."""

    traj: ArcTimed
    delay_s: float
    wait_s: float
    check: SpaceTimeCheck | None = None


def build(traj, tau0_s: float, switch_s: float, delay_s: float, wait_s: float, *, accel_m_s2: float,
          ahead: _Ahead | None = None, cache: dict | None = None) -> ArcTimed | None:
    """The candidate trajectory (its t = 0 is ``tau0_s`` of ``traj``); None when it would brake past the end."""
    ah = ahead if ahead is not None else _ahead(traj, tau0_s)
    cache = {} if cache is None else cache
    key = round(switch_s + delay_s, 9)
    if key not in cache:
        cache[key] = _brake_and_go(ah, switch_s + delay_s, accel_m_s2)
    pieces = cache[key]
    if pieces is None:
        return None
    (tb, sb, ub, ab), t_rest, s_rest, (tg, sg, ug, ag) = pieces
    t_go = t_rest + wait_s
    t = np.concatenate([tb, [t_go] if wait_s > 0 else [], t_go + tg[1:]])
    s = np.concatenate([sb, [s_rest] if wait_s > 0 else [], sg[1:]])
    u = np.concatenate([ub, [0.0] if wait_s > 0 else [], ug[1:]])
    a = np.concatenate([ab, [0.0] if wait_s > 0 else [], ag[1:]])
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    return ArcTimed(curve_s_m=ah.curve_s, curve_m=ah.curve_p, tangent=ah.curve_g, t_s=t[keep], s_m=s[keep],
                    u_m_s=u[keep], a_m_s2=a[keep], limits=traj.limits, yaw=getattr(traj, "yaw", "path"),
                    rounded_corners=getattr(traj, "rounded_corners", 0),
                    stop_corners=getattr(traj, "stop_corners", 0),
                    max_deviation_m=getattr(traj, "max_deviation_m", 0.0))


def _brake_and_go(ah: _Ahead, t_brake: float, accel: float):
    """Keep the timing until ``t_brake``, brake along the curve to rest, and the profile on from there."""
    if t_brake >= ah.t[-1]:
        return None
    k = int(np.searchsorted(ah.t, t_brake, side="right"))
    s_b = float(np.interp(t_brake, ah.t, ah.s))
    u_b = float(np.interp(t_brake, ah.t, ah.u))
    stop_t = u_b / accel
    tb = np.linspace(0.0, stop_t, max(int(math.ceil(stop_t / SAMPLE_S)), 1) + 1)
    sb = s_b + u_b * tb - 0.5 * accel * tb * tb
    ub = np.maximum(u_b - accel * tb, 0.0)
    ab = np.full(len(tb), -accel if u_b > 0 else 0.0)
    ab[-1] = 0.0
    s_rest = float(sb[-1])
    if s_rest >= ah.s[-1] - 1e-6:
        return None  # it stops at the end anyway: that is the current trajectory
    t = np.concatenate([ah.t[:k], t_brake + tb])
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    head = tuple(x[keep] for x in (t, np.concatenate([ah.s[:k], sb]), np.concatenate([ah.u[:k], ub]),
                                   np.concatenate([ah.a[:k], ab])))
    return head, t_brake + stop_t, s_rest, _go_profile(ah, s_rest, accel)


def conflict(traj, tau0_s: float, movers: list[MovingObstacle], *, clearance_m: float, horizon_s: float,
             accel_m_s2: float) -> SpaceTimeCheck:
    """``traj`` from ``tau0_s`` (t = 0 there) over the horizon, hovering at its end, against ``movers``.

    The same proved lower bound as the candidates are judged by (``fast_clear``).
    """
    if not movers:
        return SpaceTimeCheck(ok=True, min_clearance_m=math.inf, conflict=None, sag_m=0.0)
    h = CHECK_STEP_S
    t = np.arange(int(math.ceil(horizon_s / h)) + 1) * h
    p = traj.states_enu(np.minimum(tau0_s + t, traj.duration_s))[0]
    first, dist = _first_bad(movers, np.stack([m.positions_at(t) for m in movers]), p, h,
                             clearance_m=clearance_m, accel_m_s2=accel_m_s2)
    sag = accel_m_s2 * h * h / 8.0
    if first < 0:
        return SpaceTimeCheck(ok=True, min_clearance_m=float(dist.min()), conflict=None, sag_m=sag)
    j = int(np.argmin(dist[:, first]))
    c = Conflict(t_s=float(t[first]), obstacle=j, point_m=(float(p[first][0]), float(p[first][1]), float(p[first][2])),
                 distance_m=float(dist[j, first]))
    return SpaceTimeCheck(ok=False, min_clearance_m=float(dist.min()), conflict=c, sag_m=sag)


@dataclass(frozen=True, kw_only=True)
class Decision:
    """What :func:`replan` chose: a passing plan, or (``safe`` False) the brake-and-hold."""

    traj: ArcTimed | None  # None: nothing to brake into (the current trajectory already ends here)
    safe: bool
    delay_s: float
    wait_s: float
    go_s: float  # when it sets off again after the hover (its own time); inf: nothing to brake into
    candidates: int  # checked
    elapsed_s: float  # wall time spent
    detour: str = ""  # a detour off the curve (replan_detour.py): what it does; "" for a re-timing


def replan(traj, tau0_s: float, switch_s: float, movers: list[MovingObstacle], *, clearance_m: float,
           horizon_s: float, hold_s: float | None = None, rest_only: bool = False, world=None,
           budget_s: float = DECISION_BUDGET_S) -> Decision:
    """The earliest-arriving retiming of ``traj`` (from ``tau0_s``; switched ``switch_s`` later) that is clear.

    ``movers`` have their t = 0 at ``tau0_s``. ``rest_only``: the vehicle is
    holding; only wait-then-go candidates (no delay) are considered. With
    the static ``world``, when no re-timing is clear, detours that step
    aside and rejoin the curve are tried next (``replan_detour.py``), none
    after ``budget_s`` of wall time since the call (the latency bound in
    flight; tests pass ``math.inf`` so that what they check does not depend
    on the machine's load).
    """
    t_start = time.perf_counter()
    accel = float(traj.limits.accel_m_s2)
    sag_accel = 2.0 * accel  # along the curve plus its turning: a bound for the chord sag
    ah = _ahead(traj, tau0_s)
    delays = (0.0,) if rest_only else BRAKE_DELAYS_S
    built: dict[float, ArcTimed] = {}
    cache: dict = {}
    for d in delays:
        cand = build(traj, tau0_s, switch_s, d, 0.0, accel_m_s2=accel, ahead=ah, cache=cache)
        if cand is not None:
            built[d] = cand
    order = sorted((built[d].duration_s + w, d, w) for d in built for w in WAITS_S)
    # every candidate on one time grid: a wait w (a multiple of the step) is the w = 0 candidate
    # shifted by w/h samples after its rest, so each delay's positions are computed once
    h = CHECK_STEP_S
    longest = max([horizon_s] + [c.duration_s + WAITS_S[-1] for c in built.values()])
    grid = np.arange(int(math.ceil(longest / h)) + 1) * h
    mover_pos = np.stack([m.positions_at(grid) for m in movers]) if movers else np.zeros((0, len(grid), 3))
    base = {d: (c.positions_enu(grid), cache[round(switch_s + d, 9)][1]) for d, c in built.items()}
    rest_at = {d: c.positions_enu([base[d][1]])[0] for d, c in built.items()}  # where each comes to rest
    checked = 0
    doomed: set[float] = set()
    for _, d, w in order:
        p0, t_rest = base[d]
        # checked over the whole flight to the goal (and the horizon): a wait that only moves the
        # conflict past the horizon is no way on
        n = int(math.ceil(max(horizon_s, built[d].duration_s + w) / h)) + 1
        shift = int(round(w / h))
        idx = np.arange(n)
        src = np.where(grid[:n] < t_rest, idx, np.where(grid[:n] < t_rest + w - 1e-9, -1, idx - shift))
        pos = p0[np.maximum(src, 0)]
        if shift:
            pos[src < 0] = rest_at[d]
        checked += 1
        if d in doomed:
            continue
        # most candidates fail soon: check a short prefix first, then the horizon, then the rest
        stages = sorted({min(n, 40), min(n, int(horizon_s / h) + 1), n})
        first = -1
        for k in stages:
            first = _first_bad(movers, mover_pos, pos[:k], h, clearance_m=clearance_m, accel_m_s2=sag_accel)[0]
            if first >= 0:
                break
        if first >= 0 and grid[first + 1] <= t_rest:
            doomed.add(d)  # too close before it comes to rest: no wait after that helps
        if first < 0:
            cand = built[d] if w == 0.0 else build(traj, tau0_s, switch_s, d, w, accel_m_s2=accel, ahead=ah,
                                                   cache=cache)
            return Decision(traj=cand, safe=True, delay_s=d, wait_s=w, go_s=t_rest + w, candidates=checked,
                            elapsed_s=time.perf_counter() - t_start)
    if world is not None:
        from mbpf_uav.replan_detour import detour

        way = detour(traj, ah, switch_s, movers, world, clearance_m=clearance_m, horizon_s=horizon_s,
                     accel_m_s2=accel, deadline_s=t_start + budget_s, whole_flight=rest_only)
        if way is not None:
            return Decision(traj=way.traj, safe=True, delay_s=0.0, wait_s=0.0, go_s=switch_s,
                            candidates=checked + way.candidates, elapsed_s=time.perf_counter() - t_start,
                            detour=way.describe())
    wait = hold_s if hold_s is not None else horizon_s
    hold = build(traj, tau0_s, switch_s, 0.0, wait, accel_m_s2=accel, ahead=ah, cache=cache)
    pieces = cache.get(round(switch_s, 9))
    go = math.inf if pieces is None else pieces[1] + wait
    return Decision(traj=hold, safe=False, delay_s=0.0, wait_s=wait, go_s=go, candidates=checked,
                    elapsed_s=time.perf_counter() - t_start)


def fast_clear(movers: list[MovingObstacle], positions, horizon_s: float, *, clearance_m: float,
               accel_m_s2: float, step_s: float = CHECK_STEP_S) -> bool:
    """True when a flight keeps more than ``clearance_m`` from every mover over [0, horizon_s] (proved bound).

    Between samples the vehicle relative to a mover moves along a segment
    (both move linearly; the vehicle's sag off its chord, ``a h^2 / 8``, is
    subtracted). For a cylinder the distance from that segment is bounded
    below by the larger of its horizontal distance from the axis minus the
    radius and its vertical distance from the mid-plane minus the half
    height (each minimised exactly over the segment); a sphere's is exact.
    Conservative, never optimistic, and cheap enough to try many candidates.
    """
    if not movers:
        return True
    n = max(int(math.ceil(horizon_s / step_s)), 1)
    t = np.linspace(0.0, horizon_s, n + 1)
    return _clear_on_grid(movers, np.stack([m.positions_at(t) for m in movers]), positions(t), horizon_s / n,
                          clearance_m=clearance_m, accel_m_s2=accel_m_s2)


def _first_bad(movers, mover_pos, p: np.ndarray, h: float, *, clearance_m: float, accel_m_s2: float):
    """``fast_clear`` on samples ``h`` apart: vehicle positions ``p`` (n, 3), the movers' ``mover_pos`` (M, >= n, 3)."""
    sag = accel_m_s2 * h * h / 8.0
    n = len(p)
    if not movers:
        return -1, np.full((0, max(n - 1, 0)), np.inf)
    mp = mover_pos[:, :n]  # (M, n, 3)
    cyl = np.array([m.kind != "sphere" for m in movers])
    radius = np.array([m.radius_m for m in movers])[:, None]
    half = np.array([m.half_height_m for m in movers])[:, None]
    rel = p[None] - mp
    flat = rel.copy()
    flat[cyl, :, 2] = 0.0  # a cylinder's horizontal distance from its axis; a sphere's is 3-D
    a, b = flat[:, :-1], flat[:, 1:]
    d = b - a
    dd = np.einsum("mij,mij->mi", d, d)
    u = np.clip(-np.einsum("mij,mij->mi", a, d) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    c = a + u[..., None] * d
    horiz = np.sqrt(np.einsum("mij,mij->mi", c, c)) - radius
    za, zb = rel[:, :-1, 2], rel[:, 1:, 2]
    vert = np.where(za * zb <= 0, 0.0, np.minimum(np.abs(za), np.abs(zb))) - half
    dist = np.where(cyl[:, None], np.maximum(horiz, vert), horiz) - sag
    bad = np.flatnonzero((dist <= clearance_m).any(axis=0))
    return (int(bad[0]) if len(bad) else -1), dist


def _clear_on_grid(movers, mover_pos, p: np.ndarray, h: float, *, clearance_m: float, accel_m_s2: float) -> bool:
    return _first_bad(movers, mover_pos, p, h, clearance_m=clearance_m, accel_m_s2=accel_m_s2)[0] < 0


def _seg_origin(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Exact distance from the origin to each segment a[i]-b[i]."""
    d = b - a
    dd = np.sum(d * d, axis=1)
    u = np.clip(-np.sum(a * d, axis=1) / np.where(dd > 0, dd, 1.0), 0.0, 1.0)
    return np.linalg.norm(a + u[:, None] * d, axis=1)


def shifted(m: MovingObstacle, dt_s: float) -> MovingObstacle:
    """``m`` with its clock moved so that its new t = 0 is its old t = ``dt_s``."""
    if m.velocity_m_s is not None:
        return replace(m, start_m=m.positions_at([dt_s])[0])
    if len(m.track_t_s) == 0:
        return m
    return replace(m, start_m=m.positions_at([dt_s])[0], track_t_s=m.track_t_s - dt_s)
