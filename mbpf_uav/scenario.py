"""Mission file (YAML or JSON) -> typed ``Scenario``; every error names the file and the key.

The schema is documented in ``missions/README.md``. Coordinates are local ENU
metres relative to ``home`` (x east, y north, z up); ``start``, ``goal`` and
rally points may be ``{lat_deg, lon_deg, alt_m}`` instead, and ``imports:``
adds buildings and no-fly zones from map files (``mbpf_uav.importers``, loaded
only then), with ``bounds`` optional. Unknown keys anywhere
are errors, and so are wrong types, NaN or inf, negative sizes, degenerate
polygons, a start or goal outside the bounds or inside an inflated obstacle,
and a start equal to the goal.
"""

from __future__ import annotations

import functools
import json
import os
import re
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field, fields, replace
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from mbpf_uav.checks import Reader, kind_name, short_repr
from mbpf_uav.errors import ScenarioError
from mbpf_uav.geo import GeoOrigin, geodetic_to_enu
from mbpf_uav.geofence import FenceOptions
from mbpf_uav.limits import LIMITS, MissionLimits
from mbpf_uav.motion import MovingObstacle, read_motion
from mbpf_uav.planner.config import (
    CHAINS,
    MODES,
    POST_STAGES,
    DensifyConfig,
    DetourConfig,
    PlannerConfig,
    SnakeConfig,
    TightenConfig,
)
from mbpf_uav.traffic import TrafficOptions
from mbpf_uav.vehicle_options import VehicleOptions
from mbpf_uav.world import Bounds, Box, Cylinder, Prism, Sphere, World, YawedBox, polygon_problem


@dataclass(frozen=True, kw_only=True)
class Scenario:
    """Everything a mission file says, validated."""

    name: str
    source: str  # the file it came from, for messages
    origin: GeoOrigin
    world: World
    start_m: np.ndarray  # (3,) ENU
    goal_m: np.ndarray  # (3,) ENU
    planner: PlannerConfig
    vehicle: VehicleOptions
    fence: FenceOptions | None = None  # the `fence:` section; None: no geofence
    rally: tuple[tuple[float, float, float], ...] = ()  # rally points, ENU metres
    imports: tuple = ()  # one importers.ImportReport per entry of `imports:`, in order
    moving: tuple[MovingObstacle, ...] = ()  # obstacles with velocity_m_s or track; not in `world`
    static_index: tuple[int, ...] = ()  # world.obstacles[i] is the file's obstacles[static_index[i]] (empty: same)
    traffic: TrafficOptions = field(default_factory=TrafficOptions)  # `traffic:`: how offboard treats ADS-B aircraft

    def file_index(self, i: int) -> int:
        """The mission file's index of ``world.obstacles[i]``."""
        return self.static_index[i] if self.static_index else i


_TOP_KEYS = {
    "name", "home", "start", "goal", "bounds", "clearance_m", "obstacles",
    "planner", "vehicle", "fence", "rally", "description", "imports", "bounds_margin_m", "max_alt_m",
    "traffic",
}  # fmt: skip
_IMPORT_KEYS = {"file", "kind", "default_height_m", "level_height_m"}
BOUNDS_MARGIN_M = 100.0  # default `bounds_margin_m`: the bounds around start and goal when imports give the map
MAX_ALT_M = 120.0  # default `max_alt_m`: their ceiling (above home)


def read_mapping(path: str | Path, *, limits: MissionLimits = LIMITS) -> tuple[str, Any]:
    """Parse a YAML or JSON mission file; the error names the file and the line.

    Only a regular file of at most ``limits.file_bytes`` is read (a FIFO or a
    device is refused before any read, so nothing blocks). Duplicate keys
    and YAML aliases (``*name``) are errors; YAML takes YAML 1.2 numbers
    (``1e6`` as well as ``1.0e+6``).
    """
    source = str(path)
    text = _read_text(source, limits.file_bytes)
    try:
        if source.lower().endswith(".json"):
            data = json.loads(text, object_pairs_hook=_json_object)
        else:
            data = yaml.load(text, Loader=_yaml_loader())  # noqa: S506 - a SafeLoader subclass
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
    except _DuplicateKey as exc:
        raise ScenarioError(f"{source}: {exc}") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{source}: {line}invalid YAML ({problem})") from None
    except RecursionError:
        raise ScenarioError(f"{source}: nested too deeply to be a mission file") from None
    return source, data


def _read_text(source: str, most_bytes: int) -> str:
    """The file's text, refusing anything but a regular file of at most ``most_bytes``."""
    try:
        fd = os.open(source, os.O_RDONLY | getattr(os, "O_NONBLOCK", 0))
    except FileNotFoundError:
        raise ScenarioError(f"{source}: no such file") from None
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read ({exc.strerror or exc})") from None
    try:
        st = os.fstat(fd)
        if not stat.S_ISREG(st.st_mode):
            kind = ("a directory" if stat.S_ISDIR(st.st_mode) else "a FIFO" if stat.S_ISFIFO(st.st_mode)
                    else "a device" if stat.S_ISCHR(st.st_mode) or stat.S_ISBLK(st.st_mode) else "not a file")
            raise ScenarioError(f"{source}: is {kind}, not a regular file")
        if st.st_size > most_bytes:
            raise ScenarioError(f"{source}: is {st.st_size} bytes; the mission file limit file_bytes is "
                                f"{most_bytes} bytes")
        chunks, total = [], 0
        while total <= most_bytes:
            chunk = os.read(fd, min(1 << 20, most_bytes + 1 - total))
            if not chunk:
                break
            chunks.append(chunk)
            total += len(chunk)
        if total > most_bytes:
            raise ScenarioError(f"{source}: is more than {most_bytes} bytes; the mission file limit file_bytes")
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read ({exc.strerror or exc})") from None
    finally:
        os.close(fd)
    try:
        return b"".join(chunks).decode("utf-8")
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: cannot read (not UTF-8 text: byte {exc.start})") from None


class _DuplicateKey(ValueError):
    pass


def _json_object(pairs: list[tuple[str, Any]]) -> dict:
    out: dict = {}
    for key, value in pairs:
        if key in out:
            raise _DuplicateKey(f"duplicate key {short_repr(key)} (each key may appear once)")
        out[key] = value
    return out


@functools.cache
def _yaml_loader() -> type:
    """PyYAML's safe loader (libyaml when present) that refuses duplicate keys and aliases."""
    base = getattr(yaml, "CSafeLoader", yaml.SafeLoader)

    class MissionLoader(base):  # type: ignore[misc, valid-type]
        def construct_object(self, node, deep=False):
            if node in self.constructed_objects or node in self.recursive_objects:
                raise yaml.constructor.ConstructorError(
                    None, None, "aliases (*name) are not allowed in mission files: write the value out",
                    node.start_mark)
            return super().construct_object(node, deep=deep)

        def construct_mapping(self, node, deep=False):
            seen: set = set()
            for key_node, _ in node.value:
                if key_node.tag == "tag:yaml.org,2002:merge":
                    raise yaml.constructor.ConstructorError(
                        None, None, "merge keys (<<) are not allowed in mission files", key_node.start_mark)
                key = self.construct_object(key_node, deep=True)
                try:
                    dup = key in seen
                except TypeError:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"a key must be text or a number (got {kind_name(key)})",
                        key_node.start_mark) from None
                if dup:
                    raise yaml.constructor.ConstructorError(
                        None, None, f"duplicate key {short_repr(key)} (each key may appear once)",
                        key_node.start_mark)
                seen.add(key)
            # keys were constructed above: build the mapping from them without constructing twice
            return {self.constructed_objects[k]: self.construct_object(v, deep=deep) for k, v in node.value}

    # YAML 1.2 numbers: 1e6, 1.5e3 and 2.0e-3 are floats (PyYAML reads YAML 1.1, where they are text).
    MissionLoader.add_implicit_resolver(
        "tag:yaml.org,2002:float",
        re.compile(r"^[-+]?(?:[0-9][0-9_]*)(?:\.[0-9_]*)?[eE][-+]?[0-9]+$"),
        list("-+0123456789"),
    )
    return MissionLoader


def load_scenario(path: str | Path) -> Scenario:
    """Read and validate a mission file, every section. Raises ScenarioError naming the file and key."""
    source, data = read_mapping(path)
    return scenario_from_mapping(data, source=source)


@dataclass(frozen=True, kw_only=True)
class WorldFile:
    """A mission file read as a world only: what is solid and how the vehicle flies, no start or goal.

    What ``plan --from MISSION --world WORLD`` takes from WORLD (``remission.py``):
    the same reader as a ``Scenario`` and the same rules for every section it
    has, but ``start`` and ``goal`` are optional (read, checked for their form,
    and not used), and with ``imports:`` and no ``bounds`` the bounds are the
    box around the operator's mission (``span_latlon``) plus ``bounds_margin_m``.
    """

    name: str
    source: str
    origin: GeoOrigin
    world: World
    planner: PlannerConfig
    vehicle: VehicleOptions
    autopilot_given: bool  # the file's vehicle section names an autopilot (else the mission's flavour is kept)
    fence: FenceOptions | None = None
    rally: tuple[tuple[float, float, float], ...] = ()
    imports: tuple = ()
    moving: tuple[MovingObstacle, ...] = ()
    static_index: tuple[int, ...] = ()

    def file_index(self, i: int) -> int:
        """The world file's index of ``world.obstacles[i]``."""
        return self.static_index[i] if self.static_index else i


def load_world(path: str | Path, *, span_latlon=()) -> WorldFile:
    """Read a mission file as a world (its start and goal optional and unused); errors name the file and key.

    ``span_latlon``: (lat_deg, lon_deg) pairs the bounds must cover when the
    file has ``imports:`` and no ``bounds`` (the operator's mission).
    """
    source, data = read_mapping(path)
    return world_from_mapping(data, source=source, span_latlon=span_latlon)


def world_from_mapping(data: Any, *, source: str = "<world>", limits: MissionLimits = LIMITS,
                       span_latlon=()) -> WorldFile:
    """Validate a parsed mission file as a world (every section it has; start and goal optional)."""
    parts = _read_sections(data, source, limits, world_only=True, span_latlon=span_latlon)
    vehicle_raw = data.get("vehicle")
    given = isinstance(vehicle_raw, dict) and "autopilot" in vehicle_raw
    return WorldFile(name=parts["name"], source=source, origin=parts["origin"], world=parts["world"],
                     planner=parts["planner"], vehicle=parts["vehicle"], autopilot_given=given,
                     fence=parts["fence"], rally=parts["rally"], imports=parts["imports"], moving=parts["moving"],
                     static_index=parts["static_index"])


def scenario_from_mapping(data: Any, *, source: str = "<mission>", limits: MissionLimits = LIMITS) -> Scenario:
    """Validate a parsed mission file (every section) into a ``Scenario``."""
    parts = _read_sections(data, source, limits, world_only=False)
    return Scenario(name=parts["name"], source=source, origin=parts["origin"], world=parts["world"],
                    start_m=parts["start"], goal_m=parts["goal"], planner=parts["planner"],
                    vehicle=parts["vehicle"], fence=parts["fence"], rally=parts["rally"], imports=parts["imports"],
                    moving=parts["moving"], static_index=parts["static_index"], traffic=parts["traffic"])


def _read_sections(data: Any, source: str, limits: MissionLimits, *, world_only: bool,
                   span_latlon=()) -> dict[str, Any]:
    """Every section of a mission file, in the order they are checked (one reader for both uses).

    ``world_only``: start and goal may be absent; when present they are read
    (their form is checked) but neither the endpoint rule nor 2-D mode applies
    to them, and they do not span the bounds (``span_latlon`` does).
    """
    r = Reader(source)
    r.mapping(data, "", _TOP_KEYS, {"home"} if world_only else {"home", "start", "goal"})
    has_imports = "imports" in data
    for key in ("bounds", "obstacles"):
        if key not in data and not has_imports:
            raise r.fail(key, "is required (or give imports: the map files to read obstacles from)")
    name = r.text(data["name"], "name") if "name" in data else Path(source).stem
    if "description" in data and not isinstance(data["description"], str):
        raise r.fail("description", f"must be text (got {kind_name(data['description'])})")

    home = r.mapping(data["home"], "home", {"lat_deg", "lon_deg", "alt_amsl_m"},
                     {"lat_deg", "lon_deg", "alt_amsl_m"})
    lat = r.number(home["lat_deg"], "home.lat_deg", minimum=-90.0, maximum=90.0)
    lon = r.number(home["lon_deg"], "home.lon_deg", minimum=-180.0, maximum=180.0)
    alt = r.number(home["alt_amsl_m"], "home.alt_amsl_m", minimum=-1000.0, maximum=10_000.0)
    origin = GeoOrigin(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt)

    start = _endpoint(r, data["start"], "start", origin, limits) if "start" in data else None
    goal = _endpoint(r, data["goal"], "goal", origin, limits) if "goal" in data else None
    if world_only:
        span = _span(r, span_latlon, origin, limits)
    else:
        assert start is not None and goal is not None  # required above
        span = np.vstack([start, goal])
    bounds = _bounds(r, data, span, limits)

    clearance = r.number(data.get("clearance_m", 2.0), "clearance_m", nonneg=True, maximum=limits.extent_m)
    obstacles_raw = r.items(data.get("obstacles", []), "obstacles", what="obstacles", most=limits.obstacles,
                            limit_name="obstacles")
    budget = [limits.total_vertices]
    parsed = [_obstacle(r, ob, f"obstacles[{i}]", limits, budget, i) for i, ob in enumerate(obstacles_raw)]
    moving = tuple(ob for ob in parsed if isinstance(ob, MovingObstacle))
    static_index = tuple(i for i, ob in enumerate(parsed) if not isinstance(ob, MovingObstacle)) if moving else ()
    obstacles = [ob for ob in parsed if not isinstance(ob, MovingObstacle)]
    reports: tuple = ()
    if has_imports:
        specs = _import_specs(r, data["imports"], source, limits)
        from mbpf_uav.importers import load_imports

        (x0, y0, z0), (x1, y1, z1) = bounds.min_m, bounds.max_m
        imported, reports = load_imports(specs, origin=origin, box_xy=(x0, y0, x1, y1), z_range_m=(z0, z1),
                                         first_index=len(parsed), limits=limits)
        obstacles.extend(imported)
        if static_index:  # imported obstacles are numbered after the file's own
            static_index += tuple(range(len(parsed), len(parsed) + len(imported)))
    world = World(obstacles=obstacles, bounds=bounds, clearance_m=clearance)

    if not world_only:
        assert start is not None and goal is not None
        for label, p in (("start", start), ("goal", goal)):
            _check_endpoint(r, world, label, p, static_index)
        if np.linalg.norm(goal - start) < 1e-6:
            raise r.fail("goal", f"equals the start {start.tolist()}: nothing to plan")

    planner = _planner(r, data.get("planner"), limits)
    if planner.planar and not world_only:
        assert planner.altitude_m is not None and start is not None and goal is not None
        start, goal = _at_height(r, world, start, goal, planner.altitude_m)
    vehicle = VehicleOptions.from_mapping(data.get("vehicle"), reader=r, origin=origin)
    if vehicle.launch is not None:
        lx, ly = vehicle.launch
        (x0, y0, _), (x1, y1, _) = bounds.min_m, bounds.max_m
        if not (x0 <= lx <= x1 and y0 <= ly <= y1):
            raise r.fail("vehicle.launch", f"({lx:.2f}, {ly:.2f}) is outside the bounds' footprint "
                                           f"[{x0:g}, {y0:g}]..[{x1:g}, {y1:g}]")
    fence = FenceOptions.from_mapping(data.get("fence"), reader=r)
    rally = _rally(r, data.get("rally"), bounds, origin, limits)
    traffic = TrafficOptions.from_mapping(data.get("traffic"), reader=r, extent_m=limits.extent_m)
    return {"name": name, "origin": origin, "world": world, "start": start, "goal": goal, "planner": planner,
            "vehicle": vehicle, "fence": fence, "rally": rally, "imports": reports, "moving": moving,
            "static_index": static_index, "traffic": traffic}


def _span(r: Reader, span_latlon, origin: GeoOrigin, limits: MissionLimits) -> np.ndarray | None:
    """The ENU points (z = 0) of ``span_latlon``: what bounds made from imports must cover; None: nothing."""
    pts = [(float(a), float(b)) for a, b in span_latlon]
    if not pts:
        return None
    arr = np.asarray(pts, dtype=float)
    enu = geodetic_to_enu(origin, arr[:, 0], arr[:, 1], np.zeros(len(arr)))
    far = float(np.max(np.hypot(enu[:, 0], enu[:, 1])))
    if not np.all(np.abs(enu) <= limits.extent_m):
        raise r.fail("home", f"the mission reaches {far:.0f} m from this home; the mission file limit extent_m is "
                             f"{limits.extent_m:g} m (is it the world of this mission?)")
    return enu


def _endpoint(r: Reader, value: Any, where: str, origin: GeoOrigin, limits: MissionLimits) -> np.ndarray:
    """``[x, y, z]`` ENU metres, or ``{lat_deg, lon_deg, alt_m}`` (``alt_m`` above home) -> ENU metres."""
    if not isinstance(value, Mapping):
        return _point(r, value, where, 3, limits)
    r.mapping(value, where, {"lat_deg", "lon_deg", "alt_m"}, {"lat_deg", "lon_deg", "alt_m"})
    lat = r.number(value["lat_deg"], f"{where}.lat_deg", minimum=-90.0, maximum=90.0)
    lon = r.number(value["lon_deg"], f"{where}.lon_deg", minimum=-180.0, maximum=180.0)
    alt = r.number(value["alt_m"], f"{where}.alt_m", minimum=-limits.extent_m, maximum=limits.extent_m)
    p = geodetic_to_enu(origin, lat, lon, alt)[0]
    far = float(np.hypot(p[0], p[1]))
    if not np.all(np.abs(p) <= limits.extent_m):
        raise r.fail(where, f"({lat:g}, {lon:g}) is {far:.0f} m from home; the mission file limit extent_m is "
                            f"{limits.extent_m:g} m")
    return p


def _bounds(r: Reader, data: Mapping, span: np.ndarray | None, limits: MissionLimits) -> Bounds:
    """``bounds:`` as written, or (with imports and no bounds) the box around ``span`` plus the margin.

    ``span``: the start and the goal of a mission file, or the operator's mission for a world file.
    """
    if "bounds" in data:
        for key in ("bounds_margin_m", "max_alt_m"):
            if key in data:
                raise r.fail(key, "sets the bounds that imports make when bounds is absent: give one or the other")
        b = r.mapping(data["bounds"], "bounds", {"min", "max"}, {"min", "max"})
        bmin, bmax = _point(r, b["min"], "bounds.min", 3, limits), _point(r, b["max"], "bounds.max", 3, limits)
    else:
        margin = r.number(data.get("bounds_margin_m", BOUNDS_MARGIN_M), "bounds_margin_m", nonneg=True,
                          maximum=limits.extent_m)
        ceiling = r.number(data.get("max_alt_m", MAX_ALT_M), "max_alt_m", positive=True, maximum=limits.extent_m)
        if span is None:
            raise r.fail("bounds", "is required here (with imports and no bounds, the bounds are made around "
                                   "the mission's points, and there are none)")
        lo, hi = span.min(axis=0), span.max(axis=0)
        bmin = np.array([lo[0] - margin, lo[1] - margin, 0.0])
        bmax = np.array([hi[0] + margin, hi[1] + margin, ceiling])
    for i, axis in enumerate("xyz"):
        if bmax[i] <= bmin[i]:
            raise r.fail("bounds", f"max {axis} ({bmax[i]}) must be greater than min {axis} ({bmin[i]})")
        if bmax[i] - bmin[i] > limits.extent_m:
            raise r.fail("bounds", f"are {bmax[i] - bmin[i]:g} m along {axis}; the mission file limit extent_m "
                                   f"is {limits.extent_m:g} m")
    return Bounds(min_m=(float(bmin[0]), float(bmin[1]), float(bmin[2])),
                  max_m=(float(bmax[0]), float(bmax[1]), float(bmax[2])))


def _import_specs(r: Reader, raw: Any, source: str, limits: MissionLimits) -> list:
    """``imports:`` entries, each checked (the file exists, its format is known) before any is read."""
    from mbpf_uav.importers import FORMATS, KINDS, ImportSpec, file_format

    items = r.items(raw, "imports", what="{file, kind} entries", most=limits.imports, limit_name="imports")
    base = Path(source).parent
    specs = []
    for i, item in enumerate(items):
        where = f"imports[{i}]"
        r.mapping(item, where, _IMPORT_KEYS, {"file"})
        name = r.text(item["file"], f"{where}.file", max_chars=4096)
        if file_format(name) is None:
            raise r.fail(f"{where}.file", f"{short_repr(name)}: unknown format (the name must end in "
                                          f"{', '.join(sorted(FORMATS))})")
        path = Path(name) if Path(name).is_absolute() else base / name
        if not path.exists():
            raise r.fail(f"{where}.file", f"{path}: no such file")
        kind = r.choice(item.get("kind", "buildings"), f"{where}.kind", KINDS)
        default_h = r.number(item.get("default_height_m", 10.0), f"{where}.default_height_m", positive=True,
                             maximum=limits.extent_m)
        level_h = r.number(item.get("level_height_m", 3.0), f"{where}.level_height_m", positive=True,
                           maximum=1000.0)
        specs.append(ImportSpec(path=str(path), kind=kind, default_height_m=default_h, level_height_m=level_h,
                                where=where))
    return specs


def _point(r: Reader, value: Any, where: str, n: int, limits: MissionLimits) -> np.ndarray:
    """A coordinate vector; every entry within the mission file's extent of home."""
    v = r.vector(value, where, n)
    for i, x in enumerate(v):
        if abs(x) > limits.extent_m:
            raise r.fail(f"{where}[{i}]", f"{x:g} m is farther from home than the mission file limit "
                                          f"extent_m ({limits.extent_m:g} m)")
    return v


def _size(r: Reader, value: Any, where: str, limits: MissionLimits) -> float:
    return r.number(value, where, positive=True, maximum=limits.extent_m)


MAX_MEND_ROUNDS = 10  # planner.mend_rounds
MAX_CROSS_SPANS = 1000  # planner.cross_spans
MAX_TIME_LIMIT_S = 3600.0  # planner.time_limit_s


def _at_height(r: Reader, world: World, start: np.ndarray, goal: np.ndarray, altitude_m: float):
    """2-D mode: the start and the goal at the planning height, checked like any endpoint."""
    z0, z1 = world.bounds.min_m[2], world.bounds.max_m[2]
    if not z0 < altitude_m < z1:
        raise r.fail("planner.altitude_m", f"{altitude_m:g} m is outside the bounds' heights ({z0:g} to {z1:g} m)")
    out = []
    for label, p in (("start", start), ("goal", goal)):
        q = np.array([p[0], p[1], altitude_m])
        try:
            _check_endpoint(r, world, label, q)
        except ScenarioError as exc:
            raise r.fail("planner.altitude_m", f"at {altitude_m:g} m: {str(exc).split(': ', 1)[1]}") from None
        out.append(q)
    return out[0], out[1]


def _check_endpoint(r: Reader, world: World, label: str, p: np.ndarray, static_index: tuple[int, ...] = ()) -> None:
    """The documented rule: inside the bounds, and more than ``clearance_m`` from every obstacle."""
    if not world.bounds.contains(p[None])[0]:
        lo = [float(x) for x in world.bounds.min_m]
        hi = [float(x) for x in world.bounds.max_m]
        raise r.fail(label, f"{p.tolist()} is outside the bounds {lo}..{hi}")
    if not world.obstacles:
        return
    d, _, owner = world.nearest(p[None], world.clearance_m + 1.0)
    if d[0] <= world.clearance_m:
        i = int(owner[0])
        what = "inside" if d[0] < 0 else f"within the clearance ({world.clearance_m} m) of"
        kind = type(world.obstacles[i]).__name__.lower()
        i = static_index[i] if static_index else i
        raise r.fail(label, f"{p.tolist()} is {what} obstacles[{i}] ({kind}, "
                            f"{d[0]:.2f} m from its surface; it must be more than clearance_m away)")


_OBSTACLE_KEYS = {
    "box": ({"type", "min", "max", "center", "size", "yaw_deg", "no_fly", "name"}, set()),
    "sphere": ({"type", "center", "radius_m", "no_fly", "name"}, {"center", "radius_m"}),
    "cylinder": ({"type", "center", "radius_m", "z_min_m", "z_max_m", "no_fly", "name"},
                 {"center", "radius_m", "z_min_m", "z_max_m"}),
    "prism": ({"type", "polygon", "z_min_m", "z_max_m", "no_fly", "name"}, {"polygon", "z_min_m", "z_max_m"}),
}


def _obstacle(r: Reader, ob: Any, where: str, limits: MissionLimits, budget: list[int], index: int = -1):
    """One entry of ``obstacles``: a static shape, or a MovingObstacle when it has a motion."""
    shape = _static_obstacle(r, ob, where, limits, budget)
    if isinstance(shape, (Sphere, Cylinder)):
        moving = read_motion(r, ob, where, shape, index, most_track_points=limits.track_points,
                             extent_m=limits.extent_m)
        if moving is not None:
            return moving
    return shape


def _static_obstacle(r: Reader, ob: Any, where: str, limits: MissionLimits, budget: list[int]):
    if not isinstance(ob, Mapping):
        raise r.fail(where, f"must be a mapping (got {kind_name(ob)})")
    kind = ob.get("type")
    if not isinstance(kind, str) or kind not in _OBSTACLE_KEYS:
        raise r.fail(f"{where}.type", f"must be one of box, sphere, cylinder, prism (got {short_repr(kind)})")
    allowed, required = _OBSTACLE_KEYS[kind]
    if kind in ("sphere", "cylinder"):  # these may move (mbpf_uav/motion.py)
        allowed = allowed | {"velocity_m_s", "track"}
    r.mapping(ob, where, allowed, required)
    no_fly = r.boolean(ob.get("no_fly", False), f"{where}.no_fly")
    if "name" in ob:
        r.text(ob["name"], f"{where}.name")
    if kind == "box":
        if "min" in ob or "max" in ob:
            extra = {"center", "size", "yaw_deg"} & set(ob)
            if extra:
                raise r.fail(where, f"give either min/max or center/size, not both ({sorted(extra)[0]})")
            mn = _point(r, ob.get("min"), f"{where}.min", 3, limits)
            mx = _point(r, ob.get("max"), f"{where}.max", 3, limits)
            for i, axis in enumerate("xyz"):
                if mx[i] <= mn[i]:
                    raise r.fail(f"{where}.max", f"{axis} ({mx[i]}) must be greater than min {axis} ({mn[i]})")
            return Box(min_m=tuple(mn), max_m=tuple(mx), no_fly=no_fly)
        if "center" not in ob or "size" not in ob:
            raise r.fail(where, "a box needs min and max, or center and size")
        c = _point(r, ob["center"], f"{where}.center", 3, limits)
        s = r.vector(ob["size"], f"{where}.size", 3)
        for i, v in enumerate(s):
            _size(r, v, f"{where}.size[{i}]", limits)
        yaw = r.number(ob.get("yaw_deg", 0.0), f"{where}.yaw_deg", minimum=-3600.0, maximum=3600.0)
        if yaw % 360.0 == 0.0:
            return Box(min_m=tuple(c - s / 2), max_m=tuple(c + s / 2), no_fly=no_fly)
        return YawedBox(center_m=tuple(c), size_m=tuple(s), yaw_deg=yaw, no_fly=no_fly)
    if kind == "sphere":
        c = _point(r, ob["center"], f"{where}.center", 3, limits)
        return Sphere(center_m=tuple(c), radius_m=_size(r, ob["radius_m"], f"{where}.radius_m", limits),
                      no_fly=no_fly)
    z0 = r.number(ob["z_min_m"], f"{where}.z_min_m", minimum=-limits.extent_m, maximum=limits.extent_m)
    z1 = r.number(ob["z_max_m"], f"{where}.z_max_m", minimum=-limits.extent_m, maximum=limits.extent_m)
    if z1 <= z0:
        raise r.fail(f"{where}.z_max_m", f"must be greater than z_min_m ({z0:g}) (got {z1:g})")
    if kind == "cylinder":
        c = _point(r, ob["center"], f"{where}.center", 2, limits)
        return Cylinder(center_m=tuple(c), radius_m=_size(r, ob["radius_m"], f"{where}.radius_m", limits),
                        z_min_m=z0, z_max_m=z1, no_fly=no_fly)
    poly_raw = r.items(ob["polygon"], f"{where}.polygon", what="[x, y] vertices", most=limits.polygon_vertices,
                       limit_name="polygon_vertices")
    budget[0] -= len(poly_raw)
    if budget[0] < 0:
        raise r.fail(f"{where}.polygon", f"brings the prisms' vertices past the mission file limit "
                                         f"total_vertices ({limits.total_vertices})")
    poly = np.array([_point(r, v, f"{where}.polygon[{i}]", 2, limits) for i, v in enumerate(poly_raw)]).reshape(-1, 2)
    problem = polygon_problem(poly)
    if problem:
        raise r.fail(f"{where}.polygon", problem)
    return Prism(polygon_m=tuple(map(tuple, poly)), z_min_m=z0, z_max_m=z1, no_fly=no_fly)


def _planner(r: Reader, raw: Any, limits: MissionLimits) -> PlannerConfig:
    cfg = PlannerConfig()
    if raw is None:
        return cfg
    keys = {f.name for f in fields(PlannerConfig)}
    r.mapping(raw, "planner", keys)
    out: dict[str, Any] = {}
    for key, value in raw.items():
        where = f"planner.{key}"
        if key == "points":
            out[key] = r.integer(value, where, minimum=2, maximum=limits.planner_points)
        elif key == "max_iterations":
            out[key] = r.integer(value, where, minimum=0, maximum=limits.max_iterations)
        elif key == "safe_zone":
            v = r.number(value, where, positive=True)
            if v >= 0.5:
                raise r.fail(where, f"must be below 0.5, the field's value at the clearance (got {value!r})")
            out[key] = v
        elif key == "shortcut":
            out[key] = r.boolean(value, where)
        elif key == "densify":
            out[key] = _sub(r, value, where, DensifyConfig, limits)
            if out[key] is not None and not 0 < out[key].sensitivity < 1:
                raise r.fail(f"{where}.sensitivity", f"must be between 0 and 1 (got {out[key].sensitivity})")
        elif key == "tighten":
            out[key] = _sub(r, value, where, TightenConfig, limits)
        elif key == "snake":
            out[key] = _sub(r, value, where, SnakeConfig, limits)
            if out[key] is not None and not 0 < out[key].variation < 1:
                raise r.fail(f"{where}.variation", f"must be between 0 and 1 (got {out[key].variation})")
        elif key == "margin_m":
            out[key] = r.number(value, where, nonneg=True, maximum=limits.extent_m)
        elif key == "mode":
            out[key] = r.choice(value, where, MODES)
        elif key == "altitude_m":
            out[key] = r.number(value, where, minimum=-limits.extent_m, maximum=limits.extent_m)
        elif key == "post":
            out[key] = _post(r, value, where)
        elif key == "exits":
            out[key] = r.boolean(value, where)
        elif key == "chains":
            out[key] = _chains(r, value, where)
        elif key == "mend_rounds":
            out[key] = r.integer(value, where, minimum=0, maximum=MAX_MEND_ROUNDS)
        elif key == "cross_spans":
            out[key] = r.integer(value, where, minimum=0, maximum=MAX_CROSS_SPANS)
        elif key == "window":
            out[key] = r.integer(value, where, minimum=1, maximum=limits.planner_points)
        elif key in ("chain_slack", "snake_gain_bound", "step_overshoot"):  # fractions
            out[key] = r.number(value, where, nonneg=True, maximum=1.0)
        elif key == "time_limit_s":
            out[key] = r.number(value, where, positive=True, maximum=MAX_TIME_LIMIT_S)
        elif key == "detour":
            out[key] = _detour(r, value, where, limits)
        else:
            out[key] = r.number(value, where, positive=True, maximum=limits.extent_m)
    cfg = replace(cfg, **out)
    if cfg.planar and cfg.altitude_m is None:
        raise r.fail("planner.altitude_m", "is required with mode: 2d (the height above home to plan at)")
    if not cfg.planar and cfg.altitude_m is not None:
        raise r.fail("planner.altitude_m", "is used only with mode: 2d")
    if not cfg.exits and "chains" in raw and set(cfg.chains) - {"plain"}:
        extra = ", ".join(c for c in cfg.chains if c != "plain")
        raise r.fail("planner.chains", f"lists {extra}, but planner.exits is false, which leaves the paper's plain "
                                       "chain alone (drop one of them)")
    if cfg.densify is not None:
        inserted = cfg.points * int(np.ceil(1.0 / cfg.densify.sensitivity))
        if inserted > limits.densified_points:
            raise r.fail("planner.densify.sensitivity",
                         f"{cfg.densify.sensitivity:g} with planner.points {cfg.points} may densify to {inserted} "
                         f"points; the mission file limit densified_points is {limits.densified_points} "
                         "(points x 1/sensitivity)")
    return cfg


def _post(r: Reader, value: Any, where: str) -> tuple[str, ...]:
    """``planner.post``: a list of distinct post-processing stages, in the order they run."""
    if not isinstance(value, list):
        raise r.fail(where, f"must be a list of stages from {', '.join(POST_STAGES)} (got {short_repr(value)})")
    names = tuple(r.choice(v, f"{where}[{i}]", POST_STAGES) for i, v in enumerate(value))
    if len(set(names)) != len(names):
        raise r.fail(where, f"lists a stage twice (got {short_repr(value)})")
    return names


def _chains(r: Reader, value: Any, where: str) -> tuple[str, ...]:
    """``planner.chains``: the MBPF chains to post-process (at least one, each once); the shortest result wins."""
    if not isinstance(value, list) or not value:
        raise r.fail(where, f"must be a non-empty list of chains from {', '.join(CHAINS)} (got {short_repr(value)})")
    names = tuple(r.choice(v, f"{where}[{i}]", CHAINS) for i, v in enumerate(value))
    if len(set(names)) != len(names):
        raise r.fail(where, f"lists a chain twice (got {short_repr(value)})")
    return names


def _detour(r: Reader, value: Any, where: str, limits: MissionLimits) -> DetourConfig:
    """``planner.detour``: the detour search's tunables (it cannot be switched off: it is the safety net)."""
    keys = {f.name for f in fields(DetourConfig)}
    r.mapping(value, where, keys)
    out: dict[str, Any] = {}
    for key, v in value.items():
        w = f"{where}.{key}"
        if key in ("neighbours", "targets"):
            out[key] = r.integer(v, w, minimum=1, maximum=limits.planner_points)
        elif key == "growth":
            out[key] = r.number(v, w, minimum=1.1, maximum=10.0)
        elif key == "offset_factor":
            out[key] = r.number(v, w, minimum=1.0, maximum=10.0)
        elif key == "offset_m":
            out[key] = r.number(v, w, nonneg=True, maximum=limits.extent_m)
        else:
            out[key] = r.number(v, w, positive=True, maximum=limits.extent_m)
    return DetourConfig(**out)


def _sub(r: Reader, value: Any, where: str, cls, limits: MissionLimits):
    """A stage's section: ``false`` turns it off, ``true`` or a mapping configures it."""
    if value is False or value is None:
        return None
    if value is True:
        return cls()
    keys = {f.name for f in fields(cls)}
    r.mapping(value, where, keys)
    out: dict[str, float] = {}
    minimum = {"spacing_m": limits.snake_spacing_min_m, "final_value": limits.snake_final_value_min_m}
    for key, v in value.items():
        if isinstance(getattr(cls(), key), int) and not isinstance(getattr(cls(), key), bool):
            out[key] = r.integer(v, f"{where}.{key}", minimum=1, maximum=limits.snake_sweeps)
        else:
            out[key] = r.number(v, f"{where}.{key}", positive=key not in ("alpha", "beta", "gamma", "extra_margin_m"),
                                nonneg=True, minimum=minimum.get(key), maximum=limits.extent_m)
    return cls(**out)


def _rally(r: Reader, raw: Any, bounds: Bounds, origin: GeoOrigin,
           limits: MissionLimits) -> tuple[tuple[float, float, float], ...]:
    if raw is None:
        return ()
    raw = r.items(raw, "rally", what="[x, y, z] or {lat_deg, lon_deg, alt_m} points", most=limits.rally_points,
                  limit_name="rally_points")
    pts = []
    for i, p in enumerate(raw):
        v = _endpoint(r, p, f"rally[{i}]", origin, limits)
        if not bounds.contains(v[None])[0]:
            raise r.fail(f"rally[{i}]", f"{v.tolist()} is outside the bounds")
        pts.append((float(v[0]), float(v[1]), float(v[2])))
    return tuple(pts)
