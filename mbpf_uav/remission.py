"""The operator's own mission, made safe: each blocked leg planned round the world, every other item kept.

Method. A mission from QGroundControl or Mission Planner is a list of items;
the vehicle flies straight from one position item to the next. The list is
walked as the autopilot flies it (:func:`flight_legs`): the climb at the launch
point for NAV_TAKEOFF, one leg per pair of consecutive position items
(NAV_WAYPOINT, NAV_LOITER_*), the approach and descent of NAV_LAND, the climb,
straight return and descent of RTL, and the jump leg of every DO_JUMP back (or
forward) to its target. Each leg is judged exactly at the world's clearance
(``World.segments_free``, no sampling). A leg that is free is kept as it is; a
blocked leg between two position items is planned with the MBPF pipeline
(``planner.plan``), decimated safely (``mission.decimate``), and the planned
intermediate vertices become NAV_WAYPOINT items inserted just before the
leg's end item, after every non-position item that follows the leg's start
(so a DO_SET_CAM_TRIGG_DIST after a waypoint still runs at that waypoint).
Nothing else changes: every other item keeps its place, its order and its
fields; seqs are renumbered and each DO_JUMP's target (param1) is moved to the
new seq of the same item. The new list is then walked again and every leg of
it must pass the same exact test: that is the gate (:func:`make_safe`).

Frames. The ENU frame is the world file's home. A position in a relative frame
(3, 6) is at its altitude above the ground (the world is level, the ground is
z = 0, and the vehicle's home is where it stands); an AMSL frame (0, 5) is
converted with the world home's AMSL altitude; a terrain frame (10, 11) is
refused (the ground's height at each point is not known here). Inserted
waypoints use the frame of the leg's end item.

What cannot be known is refused, never guessed: a NAV command whose flight we
do not model (spline waypoints, whose curve depends on the autopilot; NAV_FOLLOW,
NAV_GUIDED_ENABLE, VTOL items...), DO_SET_HOME (it moves where RTL returns), a
jump whose leg is blocked (there is no place to insert waypoints on it), a
jump to before the takeoff. Commands without a flight meaning (cameras,
gimbal, ROI, yaw, speed, servos, delays) pass through unchanged.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, replace

import numpy as np

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import FormatError, MissionBuildError, ScenarioError, UnsafePathError
from mbpf_uav.geo import GeoOrigin, deg_to_e7, enu_to_geodetic, geodetic_to_enu
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionLists
from mbpf_uav.world import World

NAV_FIRST, NAV_LAST = 16, 95  # MAV_CMD_NAV_*: the commands that move the vehicle (or may)
FLOWN = frozenset({Cmd.NAV_WAYPOINT, Cmd.NAV_LOITER_UNLIM, Cmd.NAV_LOITER_TURNS, Cmd.NAV_LOITER_TIME})
NAV_ROI, NAV_DELAY = 80, 93  # NAV commands that do not move the vehicle
CONDITION_DISTANCE = 114  # waits until the vehicle is this close to the next NAV point
DO_SET_HOME = 179
JUMP_TAG, DO_JUMP_TAG = 600, 601  # MAV_CMD_JUMP_TAG (a marker), MAV_CMD_DO_JUMP_TAG (jump to it)
RELATIVE_FRAMES = frozenset({Frame.GLOBAL_RELATIVE_ALT, Frame.GLOBAL_RELATIVE_ALT_INT})
AMSL_FRAMES = frozenset({Frame.GLOBAL, Frame.GLOBAL_INT})
TERRAIN_FRAMES = frozenset({Frame.GLOBAL_TERRAIN_ALT, Frame.GLOBAL_TERRAIN_ALT_INT})
HOME_ALT_WARN_M = 1.0  # say so when the mission's home and the world's differ by more than this in altitude
_SAME_POINT_M = 1e-6
_WHY_NOT = {
    Cmd.NAV_SPLINE_WAYPOINT: "the autopilot flies a curve through it whose shape depends on its neighbours and "
                             "its own parameters, so its legs cannot be proven here: make it a NAV_WAYPOINT",
    DO_SET_HOME: "it moves home, and with it where RTL returns: set home before the flight instead",
}


@dataclass(frozen=True, kw_only=True)
class Leg:
    """One straight piece of the flight, as the autopilot flies it.

    ``end`` is the index (in the mission body) of the item the leg flies to,
    when waypoints may be inserted before that item to replace the leg
    (``plannable``); ``include_end``: the leg ends above a NAV_LAND's point,
    which is then inserted too. ``extra_m`` is added to the clearance (a loiter
    circle's radius).
    """

    a: np.ndarray
    b: np.ndarray
    what: str
    end: int = -1
    start: int = -1  # the body index of the item the leg starts at (-1: the top of a climb)
    plannable: bool = False
    include_end: bool = False
    extra_m: float = 0.0


@dataclass(frozen=True, kw_only=True)
class LegReport:
    """One leg between two position items, and what was done to it."""

    from_seq: int | None  # the input seq of the item the leg starts at (None: the top of the climb)
    to_seq: int  # the input seq of the item it flies to
    inserted: int  # waypoints inserted before ``to_seq`` (0: kept as it was)
    length_m: float  # the straight leg
    new_length_m: float  # through the inserted waypoints


@dataclass(frozen=True, kw_only=True)
class SafeMission:
    """The operator's mission made safe.

    Attributes
    ----------
    lists : MissionLists
        The new mission (shaped for ``lists.autopilot``), the input's fence and rally unchanged.
    legs : tuple of LegReport
        Every leg between position items of the input, in order.
    new_seq : dict
        Input seq -> seq in ``lists.mission`` of the same item.
    min_clearance_m : float
        The whole new flight's smallest distance to an obstacle (inf: none within reach).
    warnings : tuple of str
    """

    lists: MissionLists
    legs: tuple[LegReport, ...]
    new_seq: dict[int, int]
    min_clearance_m: float
    launch_xy: tuple[float, float]
    rtl_alt_m: float
    warnings: tuple[str, ...] = ()

    @property
    def replanned(self) -> tuple[LegReport, ...]:
        return tuple(g for g in self.legs if g.inserted)

    @property
    def waypoints_added(self) -> int:
        return sum(g.inserted for g in self.legs)

    @property
    def length_added_m(self) -> float:
        return float(sum(g.new_length_m - g.length_m for g in self.legs))


# --------------------------------------------------------------------------- the flight of a list


def flight_legs(body: Sequence[MissionItemInt], *, origin: GeoOrigin, launch_xy: tuple[float, float],
                rtl_alt_m: float, autopilot: str | None, label: Callable[[int], str]) -> list[Leg]:
    """The legs the vehicle flies for ``body`` (the mission without ArduPilot's home item).

    ``label(k)`` names ``body[k]`` in messages. Raises FormatError for an item
    whose flight cannot be modelled (see the module docstring).
    """
    pts = _points(body, origin, label)
    by_seq = {int(it.seq): k for k, it in enumerate(body)}
    tags: dict[int, int] = {}
    for k, it in enumerate(body):
        if int(it.command) == JUMP_TAG:
            tags.setdefault(int(it.param1), k)
    ground = np.array([launch_xy[0], launch_xy[1], 0.0])
    launch = ground.copy()
    pos: np.ndarray | None = None  # None: on the ground at `ground`
    at = -1  # the body index of the item the vehicle is at (-1: none)
    legs: list[Leg] = []
    jumps: list[tuple[int, int, np.ndarray | None, int]] = []  # (jump k, target k, where it is, at)
    for k, it in enumerate(body):
        c = int(it.command)
        if c in (Cmd.DO_JUMP, DO_JUMP_TAG):
            if it.param2 != 0:  # 0 repeats: never jumps (ArduPilot and PX4 alike)
                jumps.append((k, _jump_target(body, k, by_seq, tags, label), pos, at))
            continue
        if c in _WHY_NOT:
            raise FormatError(f"{label(k)}: not supported: {_WHY_NOT[c]}")
        if not NAV_FIRST <= c <= NAV_LAST or c in (NAV_ROI, NAV_DELAY):
            continue  # no flight meaning: cameras, gimbal, ROI, yaw, speed, servos, delays...
        if c == Cmd.NAV_TAKEOFF:
            alt = float(pts[k][2])
            if pos is None:
                top = np.array([ground[0], ground[1], alt])
                legs.append(Leg(a=ground, b=top, what=f"the climb of {label(k)} at ({_num(ground[0])}, "
                                                       f"{_num(ground[1])}) to {_num(alt)} m"))
                pos = top
                xy = pts[k][:2]
                if _flies_to_takeoff_xy(autopilot) and np.all(np.isfinite(xy)) and np.linalg.norm(xy - top[:2]) > 1e-3:
                    dest = np.array([xy[0], xy[1], alt])
                    legs.append(Leg(a=top, b=dest, what=f"the leg of {label(k)} from the top of the climb to its "
                                                         "position (PX4 flies there)"))
                    pos = dest
            elif alt > pos[2]:
                top = np.array([pos[0], pos[1], alt])
                legs.append(Leg(a=pos, b=top, what=f"the climb of {label(k)} to {_num(alt)} m"))
                pos = top
            at = k
        elif c in FLOWN:
            p = _here(pts[k], pos if pos is not None else ground)
            if pos is None:
                top = np.array([ground[0], ground[1], p[2]])
                legs.append(Leg(a=ground, b=top, what=f"the climb at the launch point to {label(k)}'s altitude "
                                                      f"{_num(p[2])} m (no NAV_TAKEOFF before it)"))
                pos = top
            # a leg to an item without latitude/longitude ("here") keeps its meaning only unchanged
            _add(legs, pos, p, f"the leg {_from(label, at)} -> {label(k)}", end=k, start=at,
                 plannable=bool(np.all(np.isfinite(pts[k][:2]))), extra_m=max(_radius(body, at), _radius(body, k)))
            pos, at = p, k
        elif c == Cmd.NAV_LAND:
            if pos is None:
                continue  # on the ground already
            p = _here(pts[k], pos)
            above = np.array([p[0], p[1], pos[2]])
            _add(legs, pos, above, f"the leg {_from(label, at)} -> above the landing point of {label(k)}", end=k,
                 start=at, plannable=True, include_end=True, extra_m=_radius(body, at))
            touch = np.array([p[0], p[1], 0.0])
            _add(legs, above, touch, f"the descent of {label(k)} at ({_num(p[0])}, {_num(p[1])})")
            pos, at, ground = None, -1, touch
        elif c == Cmd.NAV_RETURN_TO_LAUNCH:
            if pos is None:
                continue
            z = max(float(pos[2]), float(rtl_alt_m))
            up = np.array([pos[0], pos[1], z])
            over = np.array([launch[0], launch[1], z])
            _add(legs, pos, up, f"the climb of {label(k)} to {_num(z)} m (max of the altitude and the RTL altitude)")
            _add(legs, up, over, f"the straight return home of {label(k)} at {_num(z)} m to the launch point "
                                 f"({_num(launch[0])}, {_num(launch[1])})")
            _add(legs, over, launch, f"the descent of {label(k)} at the launch point")
            pos, at, ground = None, -1, launch.copy()
        else:
            raise FormatError(f"{label(k)}: not supported: where the vehicle flies for this command is not known "
                              "here (only takeoff, waypoints, loiters, land and RTL move it)")
    for k, target, where, came_from in jumps:
        legs.append(_jump_leg(body, pts, k, target, where, came_from, label))
    return legs


def _add(legs: list[Leg], a: np.ndarray, b: np.ndarray, what: str, **kw) -> None:
    if np.linalg.norm(b - a) >= _SAME_POINT_M:
        legs.append(Leg(a=a, b=b, what=what, **kw))


def _flies_to_takeoff_xy(autopilot: str | None) -> bool:
    """PX4 flies to NAV_TAKEOFF's latitude/longitude after the climb; ArduCopter climbs where it stands."""
    return not profile_for(autopilot).home_at_seq0  # ArduPilot is the one with home at seq 0; others: assume PX4


def _jump_target(body, k: int, by_seq: dict[int, int], tags: dict[int, int], label) -> int:
    it = body[k]
    if int(it.command) == DO_JUMP_TAG:
        tag = int(it.param1)
        if tag not in tags:
            raise FormatError(f"{label(k)}: jumps to tag {tag}, and no JUMP_TAG item has it")
        return tags[tag]
    seq = it.param1
    if not float(seq).is_integer() or int(seq) not in by_seq:
        raise FormatError(f"{label(k)}: jumps to seq {seq:g}, and no item has that seq")
    return by_seq[int(seq)]


def _jump_leg(body, pts, k: int, target: int, where, came_from: int, label) -> Leg:
    """The leg a jump flies: from where the vehicle is at the jump to the first item at or after the target
    that moves it, which must be a waypoint or a loiter with a position."""
    if where is None:
        raise FormatError(f"{label(k)}: jumps while the vehicle is on the ground (before any takeoff or after a "
                          "landing): not supported")
    j = target
    while j < len(body) and not _moves(int(body[j].command)):
        j += 1
    if j >= len(body):
        raise FormatError(f"{label(k)}: jumps to {label(target)}, after which nothing moves the vehicle: "
                          "not supported")
    if int(body[j].command) not in FLOWN or not np.all(np.isfinite(pts[j][:2])):
        raise FormatError(f"{label(k)}: jumps to {label(target)}, where the vehicle's next move is "
                          f"{label(j)}: only jumps to a waypoint or loiter with a position are supported")
    return Leg(a=where, b=pts[j], what=f"the jump of {label(k)} from {_from(label, came_from)} to {label(j)}",
               extra_m=max(_radius(body, came_from), _radius(body, j)))


def _moves(c: int) -> bool:
    return NAV_FIRST <= c <= NAV_LAST and c not in (NAV_ROI, NAV_DELAY)


def _from(label, k: int) -> str:
    return "the top of the climb" if k < 0 else label(k)


def _radius(body, k: int) -> float:
    """The circle a NAV_LOITER_TURNS flies round its point (|param3| m); other items hold at their point."""
    if k < 0 or int(body[k].command) != Cmd.NAV_LOITER_TURNS:
        return 0.0
    r = abs(float(body[k].param3))
    return r if math.isfinite(r) else 0.0


def _here(p: np.ndarray, pos: np.ndarray) -> np.ndarray:
    """An item's point; latitude and longitude 0 mean "where the vehicle is" (at the item's altitude)."""
    if np.all(np.isfinite(p[:2])):
        return p
    return np.array([pos[0], pos[1], p[2]])


def _points(body, origin: GeoOrigin, label) -> list[np.ndarray]:
    """ENU metres of every item that moves the vehicle (x, y NaN for latitude/longitude 0: "here")."""
    out = [np.full(3, np.nan) for _ in body]
    ks, lat, lon, z = [], [], [], []
    for k, it in enumerate(body):
        if not _moves(int(it.command)) or int(it.command) == Cmd.NAV_RETURN_TO_LAUNCH:
            continue
        frame = int(it.frame)
        if frame in TERRAIN_FRAMES:
            raise FormatError(f"{label(k)}: frame {frame} is an altitude above terrain, and the terrain's height is "
                              "not known here: set it relative to home (or AMSL) in the ground station")
        if frame in RELATIVE_FRAMES:
            h = float(it.z)
        elif frame in AMSL_FRAMES:
            h = float(it.z) - float(origin.alt_amsl_m)
        else:
            raise FormatError(f"{label(k)}: frame {frame} is not a global frame (a position item needs 0, 3, 5 or 6)")
        if not math.isfinite(h):
            raise FormatError(f"{label(k)}: altitude {it.z} is not finite")
        if it.x == 0 and it.y == 0:
            out[k] = np.array([np.nan, np.nan, h])
            continue
        ks.append(k)
        lat.append(it.x / 1e7)
        lon.append(it.y / 1e7)
        z.append(h)
    if ks:
        enu = geodetic_to_enu(origin, np.array(lat), np.array(lon), np.array(z))
        for k, p in zip(ks, enu, strict=True):
            out[k] = p
    return out


# --------------------------------------------------------------------------- making it safe


def mission_latlon(loaded: MissionLists) -> list[tuple[float, float]]:
    """(lat_deg, lon_deg) of the mission's home and of every item that moves the vehicle to a position:
    what a world's bounds must cover (``scenario.load_world``'s ``span_latlon``)."""
    out = [(loaded.home.lat_deg, loaded.home.lon_deg)] if loaded.home is not None else []
    body = profile_for(loaded.autopilot).body(loaded.mission)
    out += [(it.x / 1e7, it.y / 1e7) for it in body
            if _moves(int(it.command)) and (it.x or it.y) and int(it.frame) not in (Frame.MISSION,)]
    return out


def make_safe(loaded: MissionLists, world_file, *, autopilot: str | None = None,
              rtl_alt_m: float | None = None) -> SafeMission:
    """Plan every blocked leg of ``loaded``'s mission round ``world_file``'s obstacles; prove the whole flight.

    Parameters
    ----------
    loaded : MissionLists
        The operator's mission (``formats.read_mission_file``).
    world_file : scenario.WorldFile
        Obstacles, bounds, clearance, planner and vehicle sections; its home is the ENU origin.
    autopilot : str, optional
        The flavour of the result; default the world file's ``vehicle.autopilot`` when it names one,
        else the input's.
    rtl_alt_m : float, optional
        The vehicle's RTL altitude above home; default ``vehicle.rtl_alt_m``, else the autopilot's default.

    Raises
    ------
    UnsafePathError
        (exit 2) A position item within the clearance of an obstacle or outside the bounds, a leg that
        cannot be planned, a leg that cannot be replaced (climb, descent, RTL, jump) that is not clear,
        or a new flight that fails the gate. Every one is named by its seq; nothing is returned.
    FormatError, ScenarioError, MissionBuildError
        (exit 1) An item whose flight is not known (terrain frame, spline...), a world with moving
        obstacles, more items than the vehicle holds.
    """
    from mbpf_uav.mission import decimate, shape_for

    world: World = world_file.world
    origin: GeoOrigin = world_file.origin
    if world_file.moving:
        raise ScenarioError(f"{world_file.source}: obstacles[{world_file.moving[0].index}] moves, and a mission "
                            "has no timing: give a world of static obstacles")
    flavour = autopilot or (world_file.vehicle.autopilot if world_file.autopilot_given else loaded.autopilot)
    in_prof = profile_for(loaded.autopilot)
    has_home = in_prof.home_at_seq0 and bool(loaded.mission)
    body = list(in_prof.body(loaded.mission))
    if not body:
        raise FormatError(f"{loaded.source}: no mission items to make safe")
    warnings = [f"{world_file.source}: {key}: not used with --from (the mission file's own fence and rally are "
                "kept as they are)" for key, v in (("fence", world_file.fence), ("rally", world_file.rally)) if v]
    if loaded.home is not None and abs(loaded.home.alt_amsl_m - origin.alt_amsl_m) > HOME_ALT_WARN_M:
        warnings.append(f"{loaded.source}: its home is at {loaded.home.alt_amsl_m:g} m AMSL and the world's at "
                        f"{origin.alt_amsl_m:g} m: altitudes relative to home are taken as heights above the "
                        "world's ground")
    vehicle = world_file.vehicle
    launch_xy = _launch_xy(vehicle.launch, loaded.home, origin)
    if rtl_alt_m is None:  # a file of no known autopilot: ArduPilot's default (upload uses the vehicle's own)
        rtl_alt_m = (vehicle.rtl_alt_m if vehicle.rtl_alt_m is not None else
                     profile_for(flavour).default_rtl_alt_m or profile_for("ardupilot").default_rtl_alt_m)
    rtl = float(rtl_alt_m or 0.0)
    first_seq = 1 if has_home else 0

    def label(k: int) -> str:
        return _item_label(body[k], has_home)

    legs = flight_legs(body, origin=origin, launch_xy=launch_xy, rtl_alt_m=rtl, autopilot=flavour, label=label)
    _check_points(world_file, body, legs, label)

    blocked = _blocked(world, legs)
    inserts: dict[int, np.ndarray] = {}
    failures: list[str] = []
    zones = _fence_zones(loaded, origin)
    for g, bad in zip(legs, blocked, strict=True):
        if not bad:
            continue
        if not g.plannable:  # a climb, a descent, RTL's legs, a jump: nowhere to insert waypoints
            failures.append(_many(world_file, [g], "cannot be replaced by planned waypoints and is not clear"))
            continue
        pts = _plan_leg(world_file, g, decimate, failures)
        if pts is None:
            continue
        crossing = _fence_breach(g, pts, zones)
        if crossing:
            failures.append(f"{g.what}: the planned detour {crossing}")
            continue
        inserts[g.end] = pts
    if failures:
        shown = "; ".join(failures[:5]) + (f"; and {len(failures) - 5} more" if len(failures) > 5 else "")
        raise UnsafePathError(f"{len(failures)} leg(s) of {loaded.source} cannot be made safe in "
                              f"{world_file.source}: {shown}; nothing was written or sent")
    for g in legs:
        if g.end in inserts and _conditions_distance(body, g.end):
            warnings.append(f"{label(g.end)}: a CONDITION_DISTANCE before it now measures to the first inserted "
                            "waypoint, not to it")

    new_body, new_seq, origin_of = _rebuilt(body, inserts, vehicle, origin, first_seq)
    head = [loaded.mission[0]] if has_home else []
    home = loaded.home or origin
    shaped = shape_for(head + new_body, flavour, home, has_home=has_home) if flavour else tuple(head + new_body)
    limit = vehicle.max_items if vehicle.max_items is not None else profile_for(flavour).max_items
    if limit is not None and len(shaped) > limit:
        raise MissionBuildError(f"the made-safe mission needs {len(shaped)} items ({sum(len(p) for p in inserts.values())} "
                                f"waypoints inserted) but {flavour or 'the vehicle'} holds {limit} "
                                "(vehicle.max_items): raise vehicle.decimation_tolerance_m or simplify the world")
    out_home = flavour is not None and profile_for(flavour).home_at_seq0
    shift = (1 if out_home else 0) - first_seq
    final_seq = {old: new + shift for old, new in new_seq.items()}
    out = replace(loaded, mission=tuple(shaped), autopilot=flavour, home=home, warnings=())
    clearance = gate(out, world_file, launch_xy=launch_xy, rtl_alt_m=rtl,
                     origin_of=origin_of, input_has_home=has_home)
    reports = _reports(body, legs, inserts)
    return SafeMission(lists=out, legs=reports, new_seq=final_seq, min_clearance_m=clearance, launch_xy=launch_xy,
                       rtl_alt_m=rtl, warnings=tuple(warnings))


def gate(lists: MissionLists, world_file, *, launch_xy: tuple[float, float], rtl_alt_m: float,
         origin_of: Sequence[int] | None = None, input_has_home: bool = False) -> float:
    """The exact gate on a whole mission: every leg of its flight clear of the world. Returns its clearance.

    ``origin_of[k]``: for the k-th body item, its input seq (>= 0) or ``-1 - s`` for a waypoint inserted
    before input seq s (for messages). Raises UnsafePathError naming every leg that fails.
    """
    prof = profile_for(lists.autopilot)
    body = list(prof.body(lists.mission))

    def label(k: int) -> str:
        if origin_of is not None:
            s = origin_of[k]
            if s < 0:
                return f"the waypoint inserted before seq {-1 - s}"
            return _item_label(replace(body[k], seq=s), input_has_home)
        return _item_label(body[k], prof.home_at_seq0)

    legs = flight_legs(body, origin=world_file.origin, launch_xy=launch_xy, rtl_alt_m=rtl_alt_m,
                       autopilot=lists.autopilot, label=label)
    bad = [g for g, b in zip(legs, _blocked(world_file.world, legs), strict=True) if b]
    if bad:
        raise UnsafePathError(_many(world_file, bad, "is not clear") + "; nothing was written or sent")
    return _min_clearance(world_file.world, legs)


def _item_label(it: MissionItemInt, has_home: bool) -> str:
    """``seq 12 (NAV_WAYPOINT, QGroundControl item 12)``: the seq as the file numbers it, and QGC's number."""
    qgc = int(it.seq) + (0 if has_home else 1)
    from mbpf_uav.formats import (
        command_name,  # the dialect's name (pymavlink's table, read when first asked)
    )

    return f"seq {int(it.seq)} ({command_name(int(it.command))}, QGroundControl item {qgc})"


def _launch_xy(launch, home: GeoOrigin | None, origin: GeoOrigin) -> tuple[float, float]:
    """Where the vehicle stands: ``vehicle.launch``, else the mission's home, else the world's home."""
    if launch is not None:
        return float(launch[0]), float(launch[1])
    if home is None:
        return 0.0, 0.0
    p = geodetic_to_enu(origin, [home.lat_deg], [home.lon_deg], [0.0])[0]
    return float(p[0]), float(p[1])


def _check_points(world_file, body, legs: list[Leg], label) -> None:
    """Every point the flight visits: inside the bounds and more than the clearance (+ loiter radius) away."""
    world = world_file.world
    ends: dict[int, tuple[np.ndarray, float]] = {}
    for g in legs:
        if g.end >= 0:
            ends.setdefault(g.end, (g.b, g.extra_m))
    problems = []
    for k, (p, extra) in sorted(ends.items()):
        c = world.clearance_m + extra
        if not world.bounds.contains(p[None])[0]:
            lo = [round(float(x), 2) for x in world.bounds.min_m]
            hi = [round(float(x), 2) for x in world.bounds.max_m]
            problems.append(f"{label(k)} at {_fmt(p)} is outside the bounds {lo}..{hi} (widen them)")
            continue
        if not world.obstacles:
            continue
        d, _, owner = world.nearest(p[None], c + 1.0)
        if d[0] <= c:
            i = int(owner[0])
            what = "inside" if d[0] < 0 else f"{max(0.0, float(d[0])):.2f} m from"
            kind = type(world.obstacles[i]).__name__.lower()
            problems.append(f"{label(k)} at {_fmt(p)} is {what} obstacles[{world_file.file_index(i)}] ({kind}; "
                            f"the clearance is {c:g} m)")
    if problems:
        shown = "; ".join(problems[:5]) + (f"; and {len(problems) - 5} more" if len(problems) > 5 else "")
        raise UnsafePathError(f"{len(problems)} position item(s) cannot be reached safely: {shown}; move them in "
                              "the ground station; nothing was written or sent")


def _blocked(world: World, legs: list[Leg]) -> list[bool]:
    """Per leg: not clear by the exact test at the clearance plus its extra."""
    out = [False] * len(legs)
    for extra in sorted({g.extra_m for g in legs}):
        idx = [i for i, g in enumerate(legs) if g.extra_m == extra]
        a = np.vstack([legs[i].a for i in idx])
        b = np.vstack([legs[i].b for i in idx])
        free = world.segments_free(a, b, world.clearance_m + extra)
        for i, f in zip(idx, free, strict=True):
            out[i] = not bool(f)
    return out


def _many(world_file, legs: list[Leg], verdict: str) -> str:
    reasons = [f"{g.what} {verdict}: {_why(world_file, g)}" for g in legs[:5]]
    more = f"; and {len(legs) - 5} more" if len(legs) > 5 else ""
    return "; ".join(reasons) + more


def _why(world_file, g: Leg) -> str:
    world = world_file.world
    c = world.clearance_m + g.extra_m
    if not (world.bounds.contains(g.a[None])[0] and world.bounds.contains(g.b[None])[0]):
        return "it leaves the bounds"
    d, owner = world.segment_nearest(g.a[None], g.b[None], c + 1.0)
    dist = max(0.0, float(d[0]))
    i = int(owner[0])
    return (f"within {math.floor(dist * 100) / 100:.2f} m of obstacles[{world_file.file_index(i)}] "
            f"(clearance {c:g} m)")


def _plan_leg(world_file, g: Leg, decimate, failures: list[str]) -> np.ndarray | None:
    """The waypoints to insert for a blocked leg (kept planned vertices; the end too for a landing)."""
    from mbpf_uav.planner import plan

    world = world_file.world
    if g.extra_m > 0:
        world = World(obstacles=world.obstacles, bounds=world.bounds, clearance_m=world.clearance_m + g.extra_m)
    cfg = world_file.planner
    if cfg.planar:  # 2-D mode: each leg at its own height (a leg that changes height cannot be planned so)
        cfg = replace(cfg, altitude_m=None)
    result = plan(world, g.a, g.b, cfg)
    if not result.ok:
        failures.append(f"{g.what}: no safe path ({result.reason or result.status.value}: {result.message})")
        return None
    kept = decimate(result.final.points, world, world_file.vehicle.decimation_tolerance_m)
    return kept[1:] if g.include_end else kept[1:-1]


def _fence_zones(loaded: MissionLists, origin: GeoOrigin) -> list:
    """The mission file's own fence as shapes in the world's ENU metres (what a detour must respect)."""
    from mbpf_uav.geofence import FenceZone

    zones = []
    fence = list(loaded.fence)
    k = 0
    while k < len(fence):
        it = fence[k]
        c = int(it.command)
        if c in (Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = max(int(it.param1), 1)
            group = fence[k:k + n]
            enu = geodetic_to_enu(origin, [g.x / 1e7 for g in group], [g.y / 1e7 for g in group],
                                  [0.0] * len(group))
            zones.append(FenceZone(inclusion=c == Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, polygon_m=enu[:, :2],
                                   source=f"its fence item {k}"))
            k += n
            continue
        if c in (Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION):
            p = geodetic_to_enu(origin, [it.x / 1e7], [it.y / 1e7], [0.0])[0]
            zones.append(FenceZone(inclusion=c == Cmd.NAV_FENCE_CIRCLE_INCLUSION, center_m=(float(p[0]), float(p[1])),
                                   radius_m=float(it.param1), source=f"its fence item {k}"))
        k += 1
    return zones


def _fence_breach(g: Leg, pts: np.ndarray, zones) -> str:
    """How the detour through ``pts`` breaches the mission's own fence ("" when it does not)."""
    if not zones:
        return ""
    from mbpf_uav.geofence import fence_crossings

    poly = np.vstack([g.a, pts, g.b])
    crossings = fence_crossings(poly, zones)
    if not crossings:
        return ""
    _, zone = crossings[0]
    return f"{'leaves the inclusion' if zone.inclusion else 'enters the exclusion'} fence of {zone.source}"


def _conditions_distance(body, end: int) -> bool:
    k = end - 1
    while k >= 0 and not _moves(int(body[k].command)):
        if int(body[k].command) == CONDITION_DISTANCE:
            return True
        k -= 1
    return False


def _rebuilt(body, inserts: dict[int, np.ndarray], vehicle, origin: GeoOrigin, first_seq: int):
    """The new body: inserted waypoints before their leg's end item, seqs renumbered, DO_JUMP targets moved.

    Returns (items, input seq -> new seq, per new item its input seq or -1 - s when inserted before seq s).
    """
    out: list[MissionItemInt] = []
    origin_of: list[int] = []
    new_seq: dict[int, int] = {}
    for k, it in enumerate(body):
        if k in inserts:
            for wp in _waypoints(inserts[k], it, vehicle, origin):
                out.append(wp)
                origin_of.append(-1 - int(it.seq))
        new_seq[int(it.seq)] = first_seq + len(out)
        out.append(it)
        origin_of.append(int(it.seq))
    if first_seq:
        new_seq[0] = 0  # ArduPilot's home item
    renumbered = []
    for s, it in enumerate(out):
        it = replace(it, seq=first_seq + s)
        if int(it.command) == Cmd.DO_JUMP and int(it.param1) in new_seq:
            it = replace(it, param1=float(new_seq[int(it.param1)]))
        renumbered.append(it)
    return renumbered, new_seq, origin_of


def _waypoints(points: np.ndarray, end: MissionItemInt, vehicle, origin: GeoOrigin) -> list[MissionItemInt]:
    """NAV_WAYPOINT records at ``points`` (ENU), in the frame of the leg's end item."""
    if len(points) == 0:
        return []
    lat, lon, rel = enu_to_geodetic(origin, points)
    frame = int(end.frame)
    dz = float(origin.alt_amsl_m) if frame in AMSL_FRAMES else 0.0
    yaw = float(end.param4) if int(end.command) == Cmd.NAV_WAYPOINT and math.isfinite(end.param4) else 0.0
    return [MissionItemInt(seq=0, frame=frame, command=Cmd.NAV_WAYPOINT, param1=float(vehicle.hold_s),
                           param2=float(vehicle.acceptance_radius_m), param4=yaw, x=deg_to_e7(a), y=deg_to_e7(b),
                           z=float(round(z + dz, 4)))
            for a, b, z in zip(lat, lon, rel, strict=True)]


def _reports(body, legs: list[Leg], inserts: dict[int, np.ndarray]) -> tuple[LegReport, ...]:
    out = []
    for g in legs:
        if not g.plannable:
            continue
        straight = float(np.linalg.norm(g.b - g.a))
        start = int(body[g.start].seq) if g.start >= 0 else None
        pts = inserts.get(g.end)
        if pts is None:
            out.append(LegReport(from_seq=start, to_seq=int(body[g.end].seq), inserted=0, length_m=straight,
                                 new_length_m=straight))
            continue
        poly = np.vstack([g.a, pts, g.b])
        new = float(np.sum(np.linalg.norm(np.diff(poly, axis=0), axis=1)))
        out.append(LegReport(from_seq=start, to_seq=int(body[g.end].seq), inserted=len(pts), length_m=straight,
                             new_length_m=new))
    return tuple(out)


def _min_clearance(world: World, legs: list[Leg]) -> float:
    if not world.obstacles or not legs:
        return math.inf
    a = np.vstack([g.a for g in legs])
    b = np.vstack([g.b for g in legs])
    d, _ = world.segment_nearest(a, b, max(50.0, 4.0 * world.clearance_m))
    return float(np.min(d))


def _num(v: float) -> str:
    return f"{round(float(v), 2):g}"


def _fmt(p: np.ndarray) -> str:
    return "[" + ", ".join(f"{v:.2f}" for v in p) + "]"
