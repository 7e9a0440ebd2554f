"""Planned path -> ``MissionPlan`` -> MAVLink MISSION_ITEM_INT records, built once.

Method. The planner's path is dense (hundreds of vertices); autopilots hold
about 700 (ArduPilot) or 500 (PX4) items. :func:`decimate` keeps a subset of
the vertices greedily (the "reach as far as possible" variant of polyline
simplification, cf. Douglas & Peucker 1973, but with a hard safety test
instead of a pure distance criterion): from the last kept vertex ``i`` it
jumps to the farthest vertex ``j`` such that the chord ``i -> j``

* is collision-free with the world's clearance and inside the bounds,
  decided exactly by ``World.segments_free`` (no sampling), and
* stays within ``tolerance_m`` of the planned path: every dropped vertex
  ``i < k < j`` lies within the tolerance of the chord. Because the path is
  continuous from ``i`` to ``j``, this bounds the distance both ways (every
  chord point has a path point within the tolerance, and vice versa).

Kept vertices are vertices of the planned path, so every waypoint lies on it.

Mission layout (one list for both autopilots; ArduPilot gets its home item
prepended at seq 0 and everything shifts by one):

====  =====================  ============================================
seq   command                fields
====  =====================  ============================================
(0)   NAV_WAYPOINT (home)    ArduPilot only; frame 5 GLOBAL_INT, home lat/lon, z = home AMSL
0     NAV_TAKEOFF (22)       lat/lon of the start, z = takeoff altitude above home, current = 1
1     DO_CHANGE_SPEED (178)  frame 2 MISSION; p1 = 1 (ground speed), p2 = cruise m/s, p3 = -1 (throttle unchanged)
2..   NAV_WAYPOINT (16)      p1 = hold s, p2 = acceptance radius m, one per kept vertex
last  end action             RTL (20, frame 2 MISSION), NAV_LAND (21) at the goal, or NAV_LOITER_UNLIM (17) at the goal
====  =====================  ============================================

Frames. Items with a position use frame 6 (GLOBAL_RELATIVE_ALT_INT). Items
without one (DO_CHANGE_SPEED, RTL) use frame 2 (MAV_FRAME_MISSION): PX4
answers MAV_MISSION_UNSUPPORTED to a command without a position in any
global frame (its mission manager takes global frames only for position
commands), and ArduPilot accepts frame 2 for them too (it reads them back
with frame 0 whatever was sent). This is the encoding QGroundControl uses,
and the one both real autopilots took in our tests.

The takeoff item carries the start's latitude/longitude for both autopilots:
PX4 uses it (docs/autopilots.md), ArduCopter takes off where it stands and ignores
it, so sending the start is harmless and keeps the two lists identical but
for the home item. The vehicle is expected to launch below the start. The
first NAV_WAYPOINT is the path's first vertex only if that differs from the
takeoff position ``(start x, start y, takeoff altitude)``; the climb from the
takeoff position to that vertex is checked like every other segment.

NaN. No item ever carries NaN or inf. ArduPilot rejects NaN in every param
except param4 of NAV_WAYPOINT/NAV_LAND/NAV_TAKEOFF (docs/autopilots.md), and
reads param4 of a waypoint back as stored; yaw param4 is therefore 0.0.
ArduCopter ignores param4 of NAV_WAYPOINT and NAV_TAKEOFF (its heading comes
from WP_YAW_BEHAVIOR, ArduCopter/autoyaw.cpp); the MAVLink spec gives NaN as
"use the system yaw mode" for PX4, so on PX4 a 0 may be read as "face north"
at each waypoint. That is a heading, never a position: it is the price of
one record list that both autopilots accept and read back unchanged
(``_YAW_PARAM4_DEG`` below is the one place to change it).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, replace

import numpy as np

from mbpf_uav.autopilots import KNOWN, profile_for
from mbpf_uav.errors import MissionBuildError
from mbpf_uav.flight import check_flight, takeoff_altitude_m
from mbpf_uav.geo import GeoOrigin, deg_to_e7, enu_to_geodetic
from mbpf_uav.geofence import (
    FenceOptions,
    fence_crossings,
    fence_items,
    fence_zones,
    point_inside,
    rally_items,
)
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionLists, MissionType, shift_jumps
from mbpf_uav.vehicle_options import VehicleOptions

_YAW_PARAM4_DEG = 0.0  # see the module docstring ("NaN")
_SPEED_TYPE_GROUND = 1.0  # DO_CHANGE_SPEED param1: 0 airspeed, 1 ground speed (MAVLink SPEED_TYPE)
_THROTTLE_UNCHANGED = -1.0  # DO_CHANGE_SPEED param3: -1 leaves the throttle alone
_DECIMATION_WINDOW = 512  # vertices looked ahead from one kept vertex (bounds memory to ~6 MB)
_SAME_POINT_M = 1e-6  # closer than this, the first vertex is the takeoff position


@dataclass(frozen=True, kw_only=True)
class MissionPlan:
    """A mission ready to export or upload.

    Attributes
    ----------
    autopilot : str
        ``ardupilot`` or ``px4``: the shape of ``mission``.
    origin : GeoOrigin
        Home.
    waypoints_enu : ndarray (K, 3)
        The kept path vertices (ENU metres), one NAV_WAYPOINT each, in order.
        (The first vertex is missing from the items when it is the takeoff position.)
    options : VehicleOptions
    mission, fence, rally : tuple of MissionItemInt
        mission_type 0, 1 and 2 records, each numbered from seq 0.
    """

    autopilot: str
    origin: GeoOrigin
    waypoints_enu: np.ndarray
    options: VehicleOptions
    mission: tuple[MissionItemInt, ...]
    fence: tuple[MissionItemInt, ...] = ()
    rally: tuple[MissionItemInt, ...] = ()

    @property
    def takeoff_alt_m(self) -> float:
        return float(next(it.z for it in self.mission if it.command == Cmd.NAV_TAKEOFF))

    @property
    def lists(self) -> MissionLists:
        """The three lists, as every exporter and ``deliver`` take them."""
        return MissionLists(mission=self.mission, fence=self.fence, rally=self.rally, autopilot=self.autopilot,
                            home=self.origin)


# --------------------------------------------------------------------------- decimation


def decimate(points, world, tolerance_m: float = 0.5) -> np.ndarray:
    """Keep the fewest vertices (greedily) such that the result is safe and close to ``points``.

    Parameters
    ----------
    points : array (N, 3)
        The planned path, ENU metres. Every one of its segments must be free.
    world : World
        Judges the chords exactly (``segments_free`` with the world's clearance).
    tolerance_m : float
        Largest distance of a dropped vertex from the chord that replaces it.

    Returns
    -------
    ndarray (K, 3)
        A subsequence of ``points`` with the first and last vertex, K >= 2 (or N when N < 2).

    Raises
    ------
    MissionBuildError
        When a segment of ``points`` itself is not collision-free.
    """
    pts = _check_points(points)
    n = len(pts)
    if n < 2:
        return pts.copy()
    free = world.segments_free(pts[:-1], pts[1:])
    if not np.all(free):
        k = int(np.argmin(free))
        raise MissionBuildError(
            f"path segment {k} ({_fmt(pts[k])} -> {_fmt(pts[k + 1])}) is not collision-free with the "
            f"clearance {world.clearance_m:g} m: refusing to turn an unsafe path into a mission"
        )
    keep = [0]
    i = 0
    while i < n - 1:
        hi = min(n - 1, i + _DECIMATION_WINDOW)
        span = pts[i : hi + 1]  # (M, 3), span[0] is the anchor
        js = np.arange(1, len(span))  # candidate ends, relative to i
        d = span[js] - span[0]  # (J, 3) chords
        l2 = np.maximum(np.sum(d * d, axis=1), 1e-18)
        rel = span - span[0]  # (M, 3)
        t = np.clip((rel @ d.T) / l2[None, :], 0.0, 1.0)  # (M, J)
        foot = t[:, :, None] * d[None, :, :]
        dist = np.linalg.norm(rel[:, None, :] - foot, axis=2)  # (M, J)
        dist[np.arange(len(span))[:, None] > js[None, :]] = 0.0  # only vertices up to the end count
        cand = js[dist.max(axis=0) <= tolerance_m]
        good = cand[world.segments_free(np.repeat(span[:1], len(cand), axis=0), span[cand])] if len(cand) else cand
        j = i + (int(good.max()) if len(good) else 1)  # the original segment is free (checked above)
        keep.append(j)
        i = j
    return pts[keep].copy()


# --------------------------------------------------------------------------- building


def mission_from_path(path, origin: GeoOrigin, options: VehicleOptions, *, world=None,
                      fence: FenceOptions | None = None, rally=(), launch_xy=None) -> MissionPlan:
    """Turn a planned path into a mission for ``options.autopilot``.

    Parameters
    ----------
    path : PlannedPath or array (N, 3)
        The planned path in ENU metres (start first, goal last).
    origin : GeoOrigin
        Home.
    options : VehicleOptions
        The mission file's ``vehicle:`` section.
    world : World, optional
        Needed to decimate safely (and to check the climb after takeoff);
        required whenever the path has more than two vertices.
    fence : FenceOptions, optional
        Build an inclusion/exclusion fence from ``world``; None: no fence.
    rally : sequence of (x, y, z)
        Rally points, ENU metres.
    launch_xy : (x, y), optional
        Where the vehicle stands before the climb; default ``options.launch``, else the path's start.

    Raises
    ------
    MissionBuildError
        Unsafe path, or a flight that is not safe as a whole (the climb from
        the launch point, the end action: :func:`mbpf_uav.flight.check_flight`),
        no world to decimate with, takeoff altitude not above home, a fence
        the path would breach, or more items than ``max_items``.
    """
    pts = _check_points(getattr(path, "points", path))
    if launch_xy is None:
        launch_xy = options.launch
    if len(pts) < 2:
        raise MissionBuildError(f"a mission needs a path of at least 2 vertices (got {len(pts)})")
    if world is None:
        if len(pts) > 2:
            raise MissionBuildError("a world is needed to decimate the path safely (got world=None)")
        kept = pts.copy()
    else:
        kept = decimate(pts, world, options.decimation_tolerance_m)

    takeoff_alt = takeoff_altitude_m(kept, options)
    if not takeoff_alt > 0.0:
        raise MissionBuildError(
            f"the takeoff altitude must be above home (got {takeoff_alt:g} m; set vehicle.takeoff_alt_m "
            "or start the path above the ground)"
        )
    takeoff = np.array([kept[0, 0], kept[0, 1], takeoff_alt])
    first_is_takeoff = bool(np.linalg.norm(kept[0] - takeoff) < _SAME_POINT_M)
    if world is not None:
        # the whole flight of the mission as flown: climb, the kept waypoints, the end action
        flight = check_flight(world, kept, options, launch_xy=launch_xy)
        if not flight.ok:
            raise MissionBuildError(f"refusing a mission whose flight is not safe: {flight.reason}; change "
                                    "vehicle.takeoff_alt_m, vehicle.launch, vehicle.end or vehicle.rtl_alt_m")
    flown = kept if first_is_takeoff else np.vstack([takeoff, kept])

    fence_recs: tuple[MissionItemInt, ...] = ()
    if fence is not None:
        if world is None:
            raise MissionBuildError("a world is needed to build a geofence (got world=None)")
        zones = fence_zones(world, fence)
        for zone in zones:
            if zone.inclusion and not point_inside(zone, (0.0, 0.0)):
                raise MissionBuildError(
                    "home (0, 0) lies outside the inclusion fence built from the bounds: ArduPilot would "
                    "refuse to arm; widen the bounds or set fence.inclusion_margin_m"
                )
        crossings = fence_crossings(flown, zones)
        if crossings:
            k, zone = crossings[0]
            what = "enters the exclusion fence of" if not zone.inclusion else "leaves the inclusion fence of"
            raise MissionBuildError(
                f"mission leg {k} ({_fmt(flown[k])} -> {_fmt(flown[k + 1])}) {what} {zone.source} "
                "(fences hold at every altitude, also above an obstacle)"
            )
        fence_recs = fence_items(zones, origin)
    rally_recs = rally_items(rally, origin)

    body = _body_items(origin, options, takeoff, kept[0 if not first_is_takeoff else 1 :], kept[-1])
    items = shape_for(body, options.autopilot, origin)
    limit = options.item_limit
    if limit is not None and len(items) > limit:
        raise MissionBuildError(
            f"the mission needs {len(items)} items ({len(kept)} waypoints after decimation with "
            f"tolerance {options.decimation_tolerance_m:g} m) but vehicle.max_items allows {limit} for "
            f"{options.autopilot}; raise vehicle.decimation_tolerance_m or simplify the world"
        )
    wp = kept.copy()
    wp.setflags(write=False)
    return MissionPlan(autopilot=options.autopilot, origin=origin, waypoints_enu=wp, options=options,
                       mission=items, fence=fence_recs, rally=rally_recs)


def mission_for_scenario(scenario, path) -> MissionPlan:
    """:func:`mission_from_path` with the scenario's vehicle, world, fence and rally points."""
    return mission_from_path(path, scenario.origin, scenario.vehicle, world=scenario.world, fence=scenario.fence,
                             rally=scenario.rally)


def to_mavlink_items(plan: MissionPlan, mission_type: int = MissionType.MISSION) -> list[MissionItemInt]:
    """The exact records to send (or write) for one mission type."""
    mt = MissionType(mission_type)
    return list({MissionType.MISSION: plan.mission, MissionType.FENCE: plan.fence,
                 MissionType.RALLY: plan.rally}[mt])


def home_item(origin: GeoOrigin) -> MissionItemInt:
    """ArduPilot's seq 0: home, AMSL (ArduPilot ignores what is sent there and reports its own)."""
    return MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, current=0, autocontinue=1,
                          x=deg_to_e7(origin.lat_deg), y=deg_to_e7(origin.lon_deg), z=float(origin.alt_amsl_m))


def shape_for(items: Sequence[MissionItemInt], autopilot: str, home: GeoOrigin | None,
              *, has_home: bool = False) -> tuple[MissionItemInt, ...]:
    """Shape a mission list for ``autopilot``: ArduPilot gets the home item at seq 0, PX4 none.

    ``items`` has a home item at index 0 when ``has_home``; it is kept for
    ArduPilot (or built from ``home``) and dropped for PX4. The result is
    numbered from 0 without gaps and has exactly one ``current = 1``: the
    first item after home, unless the input already marks exactly one.
    """
    body = list(items[1:] if has_home else items)
    prof = profile_for(autopilot)
    if not prof.known:
        raise MissionBuildError(f"unknown autopilot {autopilot!r} (known: {', '.join(KNOWN)})")
    if has_home != prof.home_at_seq0:  # every seq moves by one: so must each DO_JUMP's target
        body = shift_jumps(body, 1 if prof.home_at_seq0 else -1)
    if prof.home_at_seq0:
        if has_home:
            head = items[0]
        elif home is not None:
            head = home_item(home)
        else:
            raise MissionBuildError("an ArduPilot mission needs a home position for seq 0")
        out = [head, *body]
    else:
        out = body
    n_current = sum(1 for it in out if it.current == 1)
    first = min(1 if prof.home_at_seq0 else 0, len(out) - 1)
    renumbered = [
        replace(it, seq=seq, current=it.current if n_current == 1 else int(seq == first))
        for seq, it in enumerate(out)
    ]
    return tuple(renumbered)


def _body_items(origin: GeoOrigin, options: VehicleOptions, takeoff: np.ndarray, waypoints: np.ndarray,
                goal: np.ndarray) -> list[MissionItemInt]:
    pos = np.vstack([takeoff, waypoints, goal])
    lat, lon, alt = enu_to_geodetic(origin, pos)
    x = [deg_to_e7(v) for v in lat]
    y = [deg_to_e7(v) for v in lon]
    rel = Frame.GLOBAL_RELATIVE_ALT_INT
    out = [
        MissionItemInt(seq=0, frame=rel, command=Cmd.NAV_TAKEOFF, current=1, param4=_YAW_PARAM4_DEG,
                       x=x[0], y=y[0], z=float(alt[0])),
        MissionItemInt(seq=1, frame=Frame.MISSION, command=Cmd.DO_CHANGE_SPEED, param1=_SPEED_TYPE_GROUND,
                       param2=float(options.cruise_speed_m_s), param3=_THROTTLE_UNCHANGED),
    ]
    for k in range(len(waypoints)):
        out.append(MissionItemInt(seq=len(out), frame=rel, command=Cmd.NAV_WAYPOINT,
                                  param1=float(options.hold_s), param2=float(options.acceptance_radius_m),
                                  param4=_YAW_PARAM4_DEG, x=x[1 + k], y=y[1 + k], z=float(alt[1 + k])))
    g = len(pos) - 1
    if options.end == "rtl":
        out.append(MissionItemInt(seq=len(out), frame=Frame.MISSION, command=Cmd.NAV_RETURN_TO_LAUNCH))
    elif options.end == "land":
        out.append(MissionItemInt(seq=len(out), frame=rel, command=Cmd.NAV_LAND, param4=_YAW_PARAM4_DEG,
                                  x=x[g], y=y[g], z=0.0))
    elif options.end == "loiter":
        out.append(MissionItemInt(seq=len(out), frame=rel, command=Cmd.NAV_LOITER_UNLIM,
                                  x=x[g], y=y[g], z=float(alt[g])))
    else:
        raise MissionBuildError(f"unknown end action {options.end!r} (known: rtl, land, loiter)")
    return out


def _check_points(points) -> np.ndarray:
    pts = np.asarray(points, dtype=float)
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise MissionBuildError(f"a path is an (N, 3) array of ENU metres (got shape {pts.shape})")
    if not np.all(np.isfinite(pts)):
        k = int(np.argmin(np.all(np.isfinite(pts), axis=1)))
        raise MissionBuildError(f"path vertex {k} has a non-finite coordinate ({pts[k].tolist()})")
    return pts


def _fmt(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in p) + "]"
