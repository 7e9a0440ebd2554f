"""Mission file (YAML or JSON) -> typed ``Scenario``; every error names the file and the key.

The schema is documented in ``missions/README.md``. Coordinates are local ENU
metres relative to ``home`` (x east, y north, z up). Unknown keys anywhere
are errors, and so are wrong types, NaN or inf, negative sizes, degenerate
polygons, a start or goal outside the bounds or inside an inflated obstacle,
and a start equal to the goal.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass, fields, replace
from pathlib import Path as FsPath
from typing import Any

import numpy as np
import yaml

from mbpf_uav.checks import checked_number, kind_name
from mbpf_uav.errors import ScenarioError
from mbpf_uav.geo import GeoOrigin
from mbpf_uav.planner.config import DensifyConfig, PlannerConfig, SnakeConfig
from mbpf_uav.vehicle import VehicleOptions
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
    fence: Mapping[str, Any] | None = None  # raw `fence:` section, validated by the mission builder
    rally: tuple[tuple[float, float, float], ...] = ()  # rally points, ENU metres


_TOP_KEYS = {
    "name", "home", "start", "goal", "bounds", "clearance_m", "obstacles",
    "planner", "vehicle", "fence", "rally", "description",
}  # fmt: skip


class _Reader:
    """Typed access to a parsed mapping that raises ScenarioError naming file and key."""

    def __init__(self, source: str) -> None:
        self.source = source

    def fail(self, where: str, msg: str) -> ScenarioError:
        return ScenarioError(f"{self.source}: {where}: {msg}" if where else f"{self.source}: {msg}")

    def mapping(self, value: Any, where: str, allowed: set[str], required: set[str] = frozenset()):
        if not isinstance(value, Mapping):
            raise self.fail(where, f"must be a mapping (got {kind_name(value)})")
        for key in value:
            if key not in allowed:
                known = ", ".join(sorted(allowed))
                raise self.fail(_join(where, str(key)), f"unknown key (known: {known})")
        for key in sorted(required):
            if key not in value:
                raise self.fail(_join(where, key), "is required")
        return value

    def number(self, value: Any, where: str, *, positive: bool = False, nonneg: bool = False) -> float:
        try:
            return checked_number(value, positive=positive, nonneg=nonneg)
        except ValueError as exc:
            raise self.fail(where, str(exc)) from None

    def vector(self, value: Any, where: str, n: int) -> np.ndarray:
        if not isinstance(value, (list, tuple)) or len(value) != n:
            raise self.fail(where, f"must be a list of {n} numbers (got {value!r})")
        return np.array([self.number(v, f"{where}[{i}]") for i, v in enumerate(value)])

    def integer(self, value: Any, where: str, *, minimum: int) -> int:
        if isinstance(value, bool) or not isinstance(value, int):
            raise self.fail(where, f"must be a whole number (got {value!r})")
        if value < minimum:
            raise self.fail(where, f"must be >= {minimum} (got {value!r})")
        return value

    def boolean(self, value: Any, where: str) -> bool:
        if not isinstance(value, bool):
            raise self.fail(where, f"must be true or false (got {value!r})")
        return value


def _join(where: str, key: str) -> str:
    return f"{where}.{key}" if where else key


def read_mapping(path: str | FsPath) -> tuple[str, Any]:
    """Parse a YAML or JSON file; the error names the file and the line."""
    source = str(path)
    try:
        text = FsPath(path).read_text(encoding="utf-8")
    except FileNotFoundError:
        raise ScenarioError(f"{source}: no such file") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise ScenarioError(f"{source}: cannot read ({exc})") from None
    try:
        if source.lower().endswith(".json"):
            data = json.loads(text)
        else:
            data = yaml.safe_load(text)
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
    except yaml.YAMLError as exc:
        mark = getattr(exc, "problem_mark", None)
        line = f"line {mark.line + 1}: " if mark is not None else ""
        problem = getattr(exc, "problem", None) or str(exc).splitlines()[0]
        raise ScenarioError(f"{source}: {line}invalid YAML ({problem})") from None
    return source, data


def load_scenario(path: str | FsPath) -> Scenario:
    """Read and validate a mission file. Raises ScenarioError naming the file and key."""
    source, data = read_mapping(path)
    return scenario_from_mapping(data, source=source)


def scenario_from_mapping(data: Any, *, source: str = "<mission>") -> Scenario:
    r = _Reader(source)
    r.mapping(data, "", _TOP_KEYS, {"home", "start", "goal", "bounds", "obstacles"})
    name = data.get("name", FsPath(source).stem)
    if not isinstance(name, str) or not name:
        raise r.fail("name", f"must be non-empty text (got {name!r})")

    home = r.mapping(data["home"], "home", {"lat_deg", "lon_deg", "alt_amsl_m"},
                     {"lat_deg", "lon_deg", "alt_amsl_m"})
    lat = r.number(home["lat_deg"], "home.lat_deg")
    lon = r.number(home["lon_deg"], "home.lon_deg")
    if not -90.0 <= lat <= 90.0:
        raise r.fail("home.lat_deg", f"must be within [-90, 90] (got {lat})")
    if not -180.0 <= lon <= 180.0:
        raise r.fail("home.lon_deg", f"must be within [-180, 180] (got {lon})")
    origin = GeoOrigin(lat_deg=lat, lon_deg=lon, alt_amsl_m=r.number(home["alt_amsl_m"], "home.alt_amsl_m"))

    b = r.mapping(data["bounds"], "bounds", {"min", "max"}, {"min", "max"})
    bmin, bmax = r.vector(b["min"], "bounds.min", 3), r.vector(b["max"], "bounds.max", 3)
    for i, axis in enumerate("xyz"):
        if bmax[i] <= bmin[i]:
            raise r.fail("bounds", f"max {axis} ({bmax[i]}) must be greater than min {axis} ({bmin[i]})")
    bounds = Bounds(min_m=tuple(map(float, bmin)), max_m=tuple(map(float, bmax)))

    clearance = r.number(data.get("clearance_m", 2.0), "clearance_m", nonneg=True)
    obstacles_raw = data["obstacles"]
    if not isinstance(obstacles_raw, list):
        raise r.fail("obstacles", f"must be a list (got {kind_name(obstacles_raw)})")
    obstacles = [_obstacle(r, ob, f"obstacles[{i}]") for i, ob in enumerate(obstacles_raw)]
    world = World(obstacles=obstacles, bounds=bounds, clearance_m=clearance)

    start = r.vector(data["start"], "start", 3)
    goal = r.vector(data["goal"], "goal", 3)
    for label, p in (("start", start), ("goal", goal)):
        _check_endpoint(r, world, label, p)
    if np.linalg.norm(goal - start) < 1e-6:
        raise r.fail("goal", f"equals the start {start.tolist()}: nothing to plan")

    planner = _planner(r, data.get("planner"))
    vehicle = VehicleOptions.from_mapping(data.get("vehicle"), where=f"{source}: vehicle")
    fence = data.get("fence")
    if fence is not None and not isinstance(fence, Mapping):
        raise r.fail("fence", f"must be a mapping (got {kind_name(fence)})")
    rally = _rally(r, data.get("rally"), bounds)
    return Scenario(name=name, source=source, origin=origin, world=world, start_m=start, goal_m=goal,
                    planner=planner, vehicle=vehicle, fence=fence, rally=rally)


def _check_endpoint(r: _Reader, world: World, label: str, p: np.ndarray) -> None:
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
        raise r.fail(label, f"{p.tolist()} is {what} obstacles[{i}] ({type(world.obstacles[i]).__name__.lower()}, {d[0]:.2f} m from its surface)")


_OBSTACLE_KEYS = {
    "box": ({"type", "min", "max", "center", "size", "yaw_deg", "no_fly", "name"}, set()),
    "sphere": ({"type", "center", "radius_m", "no_fly", "name"}, {"center", "radius_m"}),
    "cylinder": ({"type", "center", "radius_m", "z_min_m", "z_max_m", "no_fly", "name"},
                 {"center", "radius_m", "z_min_m", "z_max_m"}),
    "prism": ({"type", "polygon", "z_min_m", "z_max_m", "no_fly", "name"}, {"polygon", "z_min_m", "z_max_m"}),
}


def _obstacle(r: _Reader, ob: Any, where: str):
    if not isinstance(ob, Mapping):
        raise r.fail(where, f"must be a mapping (got {kind_name(ob)})")
    kind = ob.get("type")
    if not isinstance(kind, str) or kind not in _OBSTACLE_KEYS:
        raise r.fail(f"{where}.type", f"must be one of box, sphere, cylinder, prism (got {kind!r})")
    allowed, required = _OBSTACLE_KEYS[kind]
    r.mapping(ob, where, allowed, required)
    no_fly = r.boolean(ob.get("no_fly", False), f"{where}.no_fly")
    if "name" in ob and not isinstance(ob["name"], str):
        raise r.fail(f"{where}.name", f"must be text (got {ob['name']!r})")
    if kind == "box":
        if "min" in ob or "max" in ob:
            extra = {"center", "size", "yaw_deg"} & set(ob)
            if extra:
                raise r.fail(where, f"give either min/max or center/size, not both ({sorted(extra)[0]})")
            mn, mx = r.vector(ob.get("min"), f"{where}.min", 3), r.vector(ob.get("max"), f"{where}.max", 3)
            for i, axis in enumerate("xyz"):
                if mx[i] <= mn[i]:
                    raise r.fail(f"{where}.max", f"{axis} ({mx[i]}) must be greater than min {axis} ({mn[i]})")
            return Box(min_m=tuple(mn), max_m=tuple(mx), no_fly=no_fly)
        if "center" not in ob or "size" not in ob:
            raise r.fail(where, "a box needs min and max, or center and size")
        c = r.vector(ob["center"], f"{where}.center", 3)
        s = r.vector(ob["size"], f"{where}.size", 3)
        for i, v in enumerate(s):
            if v <= 0:
                raise r.fail(f"{where}.size[{i}]", f"must be > 0 (got {v:g})")
        yaw = r.number(ob.get("yaw_deg", 0.0), f"{where}.yaw_deg")
        if yaw % 360.0 == 0.0:
            return Box(min_m=tuple(c - s / 2), max_m=tuple(c + s / 2), no_fly=no_fly)
        return YawedBox(center_m=tuple(c), size_m=tuple(s), yaw_deg=yaw, no_fly=no_fly)
    if kind == "sphere":
        c = r.vector(ob["center"], f"{where}.center", 3)
        return Sphere(center_m=tuple(c), radius_m=r.number(ob["radius_m"], f"{where}.radius_m", positive=True),
                      no_fly=no_fly)
    z0 = r.number(ob["z_min_m"], f"{where}.z_min_m")
    z1 = r.number(ob["z_max_m"], f"{where}.z_max_m")
    if z1 <= z0:
        raise r.fail(f"{where}.z_max_m", f"must be greater than z_min_m ({z0:g}) (got {z1:g})")
    if kind == "cylinder":
        c = r.vector(ob["center"], f"{where}.center", 2)
        return Cylinder(center_m=tuple(c), radius_m=r.number(ob["radius_m"], f"{where}.radius_m", positive=True),
                        z_min_m=z0, z_max_m=z1, no_fly=no_fly)
    poly_raw = ob["polygon"]
    if not isinstance(poly_raw, list):
        raise r.fail(f"{where}.polygon", f"must be a list of [x, y] vertices (got {kind_name(poly_raw)})")
    poly = np.array([r.vector(v, f"{where}.polygon[{i}]", 2) for i, v in enumerate(poly_raw)]).reshape(-1, 2)
    problem = polygon_problem(poly)
    if problem:
        raise r.fail(f"{where}.polygon", problem)
    return Prism(polygon_m=tuple(map(tuple, poly)), z_min_m=z0, z_max_m=z1, no_fly=no_fly)


def _planner(r: _Reader, raw: Any) -> PlannerConfig:
    cfg = PlannerConfig()
    if raw is None:
        return cfg
    keys = {f.name for f in fields(PlannerConfig)}
    r.mapping(raw, "planner", keys)
    out: dict[str, Any] = {}
    for key, value in raw.items():
        where = f"planner.{key}"
        if key == "points":
            out[key] = r.integer(value, where, minimum=2)
        elif key == "max_iterations":
            out[key] = r.integer(value, where, minimum=0)
        elif key == "safe_zone":
            v = r.number(value, where, positive=True)
            if v >= 0.5:
                raise r.fail(where, f"must be below 0.5, the field's value at the clearance (got {value!r})")
            out[key] = v
        elif key == "shortcut":
            out[key] = r.boolean(value, where)
        elif key == "densify":
            out[key] = _sub(r, value, where, DensifyConfig)
            if out[key] is not None and not 0 < out[key].sensitivity < 1:
                raise r.fail(f"{where}.sensitivity", f"must be between 0 and 1 (got {out[key].sensitivity})")
        elif key == "snake":
            out[key] = _sub(r, value, where, SnakeConfig)
            if out[key] is not None and not 0 < out[key].variation < 1:
                raise r.fail(f"{where}.variation", f"must be between 0 and 1 (got {out[key].variation})")
        elif key == "margin_m":
            out[key] = r.number(value, where, nonneg=True)
        else:
            out[key] = r.number(value, where, positive=True)
    return replace(cfg, **out)


def _sub(r: _Reader, value: Any, where: str, cls):
    """A stage's section: ``false`` turns it off, ``true`` or a mapping configures it."""
    if value is False or value is None:
        return None
    if value is True:
        return cls()
    keys = {f.name for f in fields(cls)}
    r.mapping(value, where, keys)
    out = {}
    for key, v in value.items():
        if isinstance(getattr(cls(), key), int) and not isinstance(getattr(cls(), key), bool):
            out[key] = r.integer(v, f"{where}.{key}", minimum=1)
        else:
            out[key] = r.number(v, f"{where}.{key}", positive=key != "beta" and key != "alpha",
                                nonneg=True)
    return cls(**out)


def _rally(r: _Reader, raw: Any, bounds: Bounds) -> tuple[tuple[float, float, float], ...]:
    if raw is None:
        return ()
    if not isinstance(raw, list):
        raise r.fail("rally", f"must be a list of [x, y, z] points (got {kind_name(raw)})")
    pts = []
    for i, p in enumerate(raw):
        v = r.vector(p, f"rally[{i}]", 3)
        if not bounds.contains(v[None])[0]:
            raise r.fail(f"rally[{i}]", f"{v.tolist()} is outside the bounds")
        pts.append(tuple(float(x) for x in v))
    return tuple(pts)
