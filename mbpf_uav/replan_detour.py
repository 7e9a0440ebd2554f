"""In-flight detours: when no re-timing of the current curve is clear, step aside and rejoin.

Called by :func:`mbpf_uav.replan.replan` after every re-timing failed. From
the switch (where the new trajectory still equals the one being flown) the
curve ahead is offset left, right, up or down (``dodge.py``: a smooth bump
whose ends have the curve's own tangent and curvature) far enough to clear
every intruder where the current flight conflicts with it, held past the
last conflict, and brought back onto the curve, which is then followed to
the goal unchanged. The new timing keeps the current one up to the switch
and goes on from the current speed (so position and velocity are
continuous), under the current trajectory's own speed at each point of the
curve, the acceleration limit along the curve and across it (the bump's
turns), and the climb and descent limits.

Each candidate is proved twice: against the static world exactly
(``World.path_free`` on the bump's polyline, which is what the setpoints
follow: every segment at the clearance, inside the bounds) and against the
predicted traffic and the mission's own moving obstacles with the same
bounded check as every re-timing (``replan._first_bad``: a proved lower
bound between samples 0.1 s apart), over the horizon and the whole rest of
the flight. Of those that pass, the earliest arrival wins. The candidate set
is bounded (4 directions x 2 ramp lengths x 2 rejoin points = 16; about
1-2 ms each to build, less to check) and so is the time: nothing is built or
checked past the decision's deadline (``replan.DECISION_BUDGET_S`` after it
started), so the latency stays within the replan budget.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass

import numpy as np

from mbpf_uav.dodge import Offset, bump, offsets, ramp_for, smoothstep
from mbpf_uav.path import arc_lengths
from mbpf_uav.replan import ARC_STEP_M, CHECK_STEP_S, ArcTimed, _Ahead, _first_bad, speed_profile

DETOUR_STEP_M = 0.5  # the bump's polyline is sampled this finely (what the setpoints follow)
PROFILE_STEP_M = 0.1  # grid of the detour's speed profile along its curve
RAMP_FACTORS = (1.0, 0.5)  # the ramp that turns at cruise speed within the limit, and a sharper one (slower)
REJOIN_FACTORS = (1.0, 2.5)  # hold the offset this many (intruder radius + clearance + margin) past the conflict


@dataclass(frozen=True, kw_only=True)
class Detour:
    traj: ArcTimed
    offset: Offset
    ramp_m: float
    rejoin_m: float  # arc along the old curve (from the switch's tau0) where it is back on it
    candidates: int  # built and checked

    def describe(self) -> str:
        return f"detour {self.offset.describe()}, back on the curve {self.rejoin_m:.0f} m on"


def detour(traj, ah: _Ahead, switch_s: float, movers, world, *, clearance_m: float, horizon_s: float,
           accel_m_s2: float, deadline_s: float = math.inf, whole_flight: bool = False) -> Detour | None:
    """The earliest-arriving clear detour from ``switch_s`` (time since ``ah``'s start), or None.

    ``deadline_s`` (``time.perf_counter``): no candidate is built or checked
    after it (the decision's latency budget); None then if none passed yet.
    The conflicts it steps aside from are those within ``horizon_s``, or
    (``whole_flight``: the vehicle is holding) on the whole flight to the
    goal: a hold rests through the horizon, and an aircraft parked on the
    path ahead is met only after it (without this, a hold behind it never
    ended).
    """
    if not movers or world is None or ah.s[-1] < 1.0:
        return None
    h = CHECK_STEP_S
    n_h = int(math.ceil((max(horizon_s, float(ah.t[-1])) if whole_flight else horizon_s) / h)) + 1
    grid_h = np.arange(n_h) * h
    cur = np.column_stack([np.interp(grid_h, ah.t, ah.p[:, i]) for i in range(3)])
    mover_h = np.stack([m.positions_at(grid_h) for m in movers])
    _, dist = _first_bad(movers, mover_h, cur, h, clearance_m=clearance_m, accel_m_s2=2.0 * accel_m_s2)
    bad_j, bad_k = np.nonzero(dist <= clearance_m + 0.5)
    if len(bad_k) == 0:
        return None
    if grid_h[int(np.min(bad_k))] < switch_s + h:
        return None  # too close before the switch already: every candidate flies that part unchanged
    bad_k = np.minimum(bad_k + 1, n_h - 1)  # the interval's far end is as close (and later)
    s_at = np.interp(grid_h[bad_k], ah.t, ah.s)
    s_sw = float(np.interp(switch_s, ah.t, ah.s))
    u_sw = float(np.interp(switch_s, ah.t, ah.u))
    first = int(np.argmin(bad_k))
    g_conf = ah.g[min(int(np.searchsorted(ah.t, grid_h[bad_k[first]])), len(ah.g) - 1)]
    kinds = [movers[j].kind for j in bad_j]
    radius = np.array([movers[j].radius_m for j in bad_j])
    half = np.array([movers[j].half_height_m for j in bad_j])
    ways = offsets(cur[bad_k], g_conf, mover_h[bad_j, bad_k], kinds=kinds, radius_m=radius,
                   half_height_m=half, clearance_m=clearance_m)
    reach = float(np.max(radius)) + clearance_m + 1.0
    limits = traj.limits
    speed = float(np.max(ah.u)) if len(ah.u) else float(limits.speed_m_s)
    built: list[tuple[float, ArcTimed, Offset, float, float, np.ndarray]] = []
    for way in ways:
        for rf in RAMP_FACTORS:
            ramp = ramp_for(way.size_m, max(speed, 0.5), accel_m_s2) * rf
            for jf in REJOIN_FACTORS:
                if time.perf_counter() > deadline_s:
                    break
                end = float(np.max(s_at)) + jf * reach + ramp
                made = _build(traj, ah, switch_s, s_sw, u_sw, way, ramp, end, accel_m_s2)
                if made is not None:
                    built.append((made[0].duration_s, made[0], way, ramp, end, made[1]))
    built.sort(key=lambda b: b[0])
    longest = max([horizon_s] + [b[0] for b in built])
    grid = np.arange(int(math.ceil(longest / h)) + 1) * h
    mover_pos = np.stack([m.positions_at(grid) for m in movers])
    for count, (dur, cand, way, ramp, end, poly) in enumerate(built, start=1):
        if time.perf_counter() > deadline_s:
            return None
        n = int(math.ceil(max(horizon_s, dur) / h)) + 1
        pos = cand.positions_enu(grid[:n])
        stages = sorted({min(n, 40), min(n, n_h), n})
        if any(_first_bad(movers, mover_pos, pos[:k], h, clearance_m=clearance_m,
                          accel_m_s2=2.0 * accel_m_s2)[0] >= 0 for k in stages):
            continue
        if not world.path_free(poly):
            continue
        return Detour(traj=cand, offset=way, ramp_m=ramp, rejoin_m=end, candidates=count)
    return None


def _build(traj, ah: _Ahead, switch_s: float, s_sw: float, u_sw: float, way: Offset, ramp: float, end: float,
           accel: float):
    """The detour trajectory and the polyline to prove against the world; None when it cannot be flown."""
    made = bump(ah.curve_p, ah.curve_s, start_m=s_sw, end_m=end, ramp_m=ramp, offset_m=way.vector_m,
                step_m=DETOUR_STEP_M, keep_vertices=False)  # the curve ahead is sampled finely already
    if made is None:
        return None
    pts, arc = made
    sig = arc_lengths(pts)
    inside = (arc >= s_sw - 1e-9) & (arc <= end + 1e-9)
    # tangent: the old curve's, plus the bump's slope w'(s) d on the detour (exact: no differencing)
    g = np.column_stack([np.interp(arc, ah.curve_s, ah.curve_g[:, i]) for i in range(3)])
    g[inside] += _slope(arc[inside], s_sw, end, ramp)[:, None] * way.vector_m[None]
    g /= np.maximum(np.linalg.norm(g, axis=1, keepdims=True), 1e-12)
    # speed ceiling: the old trajectory's own speed at that point of the curve, and on the detour the
    # turning (u^2 kappa <= accel) and the climb and descent limits
    idx = np.flatnonzero(inside)
    geo = np.full(len(pts), np.inf)
    if len(idx) > 2:
        dg = np.linalg.norm(np.diff(g[idx], axis=0), axis=1)
        ds = np.maximum(np.diff(sig[idx]), 1e-9)
        kappa = np.maximum(np.concatenate([[0.0], dg / ds]), np.concatenate([dg / ds, [0.0]]))
        turn = np.sqrt(accel / np.maximum(kappa, 1e-12))
        climb = traj.limits.climb_m_s or traj.limits.speed_m_s
        descent = traj.limits.descent_m_s or traj.limits.speed_m_s
        gz = g[idx, 2]
        vert = np.where(gz > 1e-9, climb / np.maximum(gz, 1e-9),
                        np.where(gz < -1e-9, descent / np.maximum(-gz, 1e-9), np.inf))
        geo[idx] = np.minimum(turn, vert)
    s_sig_sw = float(np.interp(s_sw, arc, sig))
    stops = ah.cap_s[(ah.cap < 1e-9) & (ah.cap_s > s_sw + ARC_STEP_M) & (ah.cap_s < ah.cap_s[-1] - 1e-9)]
    stops_sig = np.interp(stops, arc, sig)
    grid = np.unique(np.concatenate([np.arange(s_sig_sw, sig[-1], PROFILE_STEP_M), stops_sig, [sig[-1]]]))
    lim = np.interp(np.interp(grid, sig, arc), ah.cap_s, ah.cap)
    lim = np.minimum(lim, np.interp(grid, sig, np.minimum(geo, 1e6)))
    if len(stops_sig):
        lim[np.clip(np.searchsorted(grid, stops_sig), 0, len(grid) - 1)] = 0.0
    prof = _profile_from(grid, lim, u_sw, accel)
    if prof is None:
        return None
    tp, sp, vp, ap = prof
    k = int(np.searchsorted(ah.t, switch_s, side="right"))
    t = np.concatenate([ah.t[:k], switch_s + tp])
    s = np.concatenate([np.interp(ah.s[:k], arc, sig), sp])
    u = np.concatenate([ah.u[:k], vp])
    a = np.concatenate([ah.a[:k], ap])
    keep = np.concatenate([[True], np.diff(t) > 1e-9])
    cand = ArcTimed(curve_s_m=sig, curve_m=pts, tangent=g, t_s=t[keep], s_m=s[keep], u_m_s=u[keep],
                    a_m_s2=a[keep], limits=traj.limits, yaw=getattr(traj, "yaw", "path"),
                    rounded_corners=getattr(traj, "rounded_corners", 0),
                    stop_corners=getattr(traj, "stop_corners", 0),
                    max_deviation_m=getattr(traj, "max_deviation_m", 0.0))
    lo, hi = max(int(idx[0]) - 1, 0), min(int(idx[-1]) + 2, len(pts))
    return cand, pts[lo:hi]


def _slope(s: np.ndarray, start: float, end: float, ramp: float) -> np.ndarray:
    """d/ds of the bump's weight w(s) = S((s - start)/L) S((end - s)/L) (S the quintic smoothstep)."""
    x1 = np.clip((s - start) / ramp, 0.0, 1.0)
    x2 = np.clip((end - s) / ramp, 0.0, 1.0)
    s1, s2 = smoothstep(x1), smoothstep(x2)
    d1 = 30 * x1**2 * (1 - x1) ** 2 / ramp
    d2 = 30 * x2**2 * (1 - x2) ** 2 / ramp
    return d1 * s2 - s1 * d2


def _profile_from(s: np.ndarray, lim: np.ndarray, u0: float, accel: float):
    """From speed ``u0`` at ``s[0]`` to rest at the end under the ceiling ``lim``; None if it cannot brake in time."""
    lim = lim.copy()
    lim[0] = max(lim[0], u0)
    lim[-1] = 0.0
    return speed_profile(s, lim, u0, accel)
