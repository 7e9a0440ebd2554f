"""Buildings and no-fly zones from GeoJSON, OpenStreetMap and KML files -> ``world.Prism`` obstacles.

The ``imports:`` section of a mission file (see ``missions/README.md``) names
files; the format comes from the extension (``.geojson``/``.json``,
``.osm.pbf``/``.osm``, ``.kml``), one module per format returns
:class:`~mbpf_uav.importers.raw.RawFeature` s in longitude/latitude, and
:func:`load_imports` keeps those that reach into the bounds' footprint,
converts them to local ENU metres (``geo.geodetic_to_enu``), repairs or
skips invalid geometry, gives each its heights (``heights.py``) and cuts it
into simple, hole-free prisms (``footprints.py``). Nothing here raises for a
bad feature: it is skipped and counted in the :class:`ImportReport`; a file
that cannot be read at all is one ScenarioError naming it.
"""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from mbpf_uav.errors import ScenarioError
from mbpf_uav.geo import GeoOrigin, enu_to_geodetic, geodetic_to_enu
from mbpf_uav.limits import LIMITS, MissionLimits
from mbpf_uav.world import Prism

KINDS = ("buildings", "no_fly")
FORMATS = {".geojson": "geojson", ".json": "geojson", ".osm.pbf": "osm", ".osm": "osm", ".kml": "kml"}

__all__ = ["FORMATS", "ImportReport", "ImportSpec", "KINDS", "file_format", "load_imports"]


@dataclass(frozen=True, kw_only=True)
class ImportSpec:
    """One entry of ``imports:``, validated (``path`` resolved against the mission file's directory)."""

    path: str
    kind: str = "buildings"
    default_height_m: float = 10.0
    level_height_m: float = 3.0
    where: str = "imports[0]"


@dataclass(frozen=True, kw_only=True)
class ImportReport:
    """What one import brought: counts for the summary, and where its obstacles sit in ``world.obstacles``."""

    path: str
    kind: str
    features: int  # features in the file
    loaded: int  # features that became obstacles
    outside: int  # features wholly outside the bounds' footprint (not loaded)
    skipped: tuple[tuple[str, int], ...]  # (reason, count)
    repaired: int  # loaded features whose geometry was repaired (make_valid, an open ring closed)
    simplified: int  # loaded pieces simplified to fit the vertex limit
    cut: int  # loaded features cut into several prisms (holes, size)
    rules: tuple[tuple[str, int], ...]  # (height rule, count) over loaded features
    first_obstacle: int  # index of its first obstacle in world.obstacles
    obstacles: int  # prisms made

    def summary(self) -> str:
        """One line: ``buildings.geojson (buildings): 5 of 9 features loaded as 8 obstacles ...``."""
        name = Path(self.path).name
        parts = [f"{name} ({self.kind}): {self.loaded} of {self.features} features loaded as {self.obstacles} "
                 f"obstacles"]
        if self.obstacles:
            parts[0] += f" (obstacles[{self.first_obstacle}..{self.first_obstacle + self.obstacles - 1}])"
        skipped = sum(n for _, n in self.skipped)
        parts.append(f"{skipped} skipped" + (" (" + ", ".join(f"{n} {why}" for why, n in self.skipped) + ")"
                                              if skipped else ""))
        parts.append(f"{self.outside} outside the bounds")
        if self.repaired:
            parts.append(f"{self.repaired} repaired")
        if self.simplified:
            parts.append(f"{self.simplified} simplified")
        if self.rules:
            parts.append("heights: " + ", ".join(f"{rule} {n}" for rule, n in self.rules))
        return "; ".join(parts)

    def as_json(self) -> dict:
        return {"file": self.path, "kind": self.kind, "features": self.features, "loaded": self.loaded,
                "outside": self.outside, "skipped": dict(self.skipped), "repaired": self.repaired,
                "simplified": self.simplified, "cut": self.cut, "height_rules": dict(self.rules),
                "first_obstacle": self.first_obstacle, "obstacles": self.obstacles}


def file_format(path: str) -> str | None:
    """``geojson``, ``osm`` or ``kml`` from the file name's ending, or None."""
    low = path.lower()
    for suffix in sorted(FORMATS, key=len, reverse=True):
        if low.endswith(suffix):
            return FORMATS[suffix]
    return None


def _read(spec: ImportSpec, origin: GeoOrigin, limits: MissionLimits):
    fmt = file_format(spec.path)
    if fmt == "geojson":
        from mbpf_uav.importers.geojson import read_geojson

        return read_geojson(spec.path, most_bytes=limits.import_file_bytes)
    if fmt == "osm":
        from mbpf_uav.importers.osm import read_osm

        return read_osm(spec.path, most_bytes=limits.import_file_bytes)
    if fmt == "kml":
        from mbpf_uav.importers.kml import read_kml

        return read_kml(spec.path, most_bytes=limits.import_file_bytes, home_alt_amsl_m=origin.alt_amsl_m)
    raise ScenarioError(f"{spec.path}: unknown format (the file name must end in "
                        f"{', '.join(sorted(FORMATS))})")  # the scenario checks this first


def _lonlat_box(origin: GeoOrigin, box_xy: tuple[float, float, float, float]) -> tuple[float, float, float, float]:
    """A longitude/latitude box that holds the ENU footprint ``box_xy`` (padded; a coarse pre-filter)."""
    x0, y0, x1, y1 = box_xy
    pad = 0.02 * max(x1 - x0, y1 - y0) + 10.0
    corners = np.array([[x, y, 0.0] for x in (x0 - pad, x1 + pad) for y in (y0 - pad, y1 + pad)])
    lat, lon, _ = enu_to_geodetic(origin, corners)
    return float(lon.min()), float(lat.min()), float(lon.max()), float(lat.max())


def _to_enu(geoms: np.ndarray, origin: GeoOrigin) -> np.ndarray:
    """Every geometry's coordinates (longitude, latitude) -> ENU metres, in one batch."""
    import shapely

    flat = shapely.force_2d(geoms)
    coords = shapely.get_coordinates(flat)
    if len(coords) == 0:
        return flat
    enu = geodetic_to_enu(origin, coords[:, 1], coords[:, 0], np.zeros(len(coords)))[:, :2]
    return shapely.set_coordinates(flat.copy(), enu)


def load_imports(specs: list[ImportSpec], *, origin: GeoOrigin, box_xy: tuple[float, float, float, float],
                 z_range_m: tuple[float, float], first_index: int,
                 limits: MissionLimits = LIMITS) -> tuple[list[Prism], tuple[ImportReport, ...]]:
    """Read every import and make its features that reach into ``box_xy`` (ENU m) into prisms.

    Parameters
    ----------
    specs : list of ImportSpec
    origin : GeoOrigin
        Home: the ENU frame, and the altitude KML ``absolute`` heights are taken from.
    box_xy : (x0, y0, x1, y1)
        The bounds' footprint; a feature is loaded (whole) when it reaches into it.
    z_range_m : (ground, ceiling)
        The bounds' vertical range; ``no_fly`` prisms span it.
    first_index : int
        Index the first imported obstacle will have in ``world.obstacles``.

    Returns
    -------
    prisms, reports
        Raises ScenarioError (naming the file) when a file cannot be read or
        the loaded features pass ``limits.imported_features`` /
        ``limits.imported_vertices``.
    """
    import shapely
    from shapely.geometry import box

    from mbpf_uav.importers.footprints import Unusable, repaired, simple_parts
    from mbpf_uav.importers.heights import building_extent

    prisms: list[Prism] = []
    reports: list[ImportReport] = []
    lon_lat_box = _lonlat_box(origin, box_xy)
    enu_box = box(*box_xy)
    loaded_total, vertices_total = 0, 0
    for spec in specs:
        raw = _read(spec, origin, limits)
        skipped: Counter = Counter(f.problem for f in raw if f.geometry is None)
        readable = [f for f in raw if f.geometry is not None]
        geoms = np.array([f.geometry for f in readable], dtype=object)
        near = np.zeros(len(readable), dtype=bool)
        if len(readable):
            b = shapely.bounds(geoms)
            with np.errstate(invalid="ignore"):
                near = ~((b[:, 2] < lon_lat_box[0]) | (b[:, 0] > lon_lat_box[2]) | (b[:, 3] < lon_lat_box[1])
                         | (b[:, 1] > lon_lat_box[3]))
            near &= ~shapely.is_empty(geoms)
            skipped["empty geometry"] += int(np.sum(shapely.is_empty(geoms)))
        cand = [f for f, k in zip(readable, near) if k]
        enu: Any = _to_enu(np.array([f.geometry for f in cand], dtype=object), origin) if cand else []
        outside = int(np.sum(~near)) - skipped.get("empty geometry", 0)
        rules: Counter = Counter()
        n_repaired = n_simplified = n_cut = loaded = 0
        start = first_index + len(prisms)
        for feat, geom in zip(cand, enu):
            if not geom.intersects(enu_box):
                outside += 1
                continue
            try:
                polys, fixed = repaired(geom)
                parts, counts = simple_parts(polys, max_vertices=limits.polygon_vertices)
            except Unusable as exc:
                skipped[str(exc)] += 1
                continue
            if spec.kind == "no_fly":
                z0, z1, rule = float(z_range_m[0]), float(z_range_m[1]), "no_fly"
            else:
                ext = building_extent(feat.tags, kml_top_m=feat.kml_top_m, default_height_m=spec.default_height_m,
                                      level_height_m=spec.level_height_m)
                z0, z1, rule = ext.z_min_m, ext.z_max_m, ext.rule
            loaded += 1
            rules[rule] += 1
            n_repaired += int(fixed or feat.closed_ring)
            n_simplified += counts.get("simplified", 0)
            n_cut += counts.get("cut", 0)
            vertices_total += sum(len(p) for p in parts)
            prisms.extend(Prism(polygon_m=tuple(map(tuple, p.tolist())), z_min_m=z0, z_max_m=z1,
                                no_fly=spec.kind == "no_fly") for p in parts)
        loaded_total += loaded
        if loaded_total > limits.imported_features:
            raise ScenarioError(f"{spec.path}: brings the features within the bounds to {loaded_total}; the mission "
                                f"file limit imported_features is {limits.imported_features}")
        if vertices_total > limits.imported_vertices:
            raise ScenarioError(f"{spec.path}: brings the imported footprints' vertices to {vertices_total}; the "
                                f"mission file limit imported_vertices is {limits.imported_vertices}")
        reports.append(ImportReport(
            path=spec.path, kind=spec.kind, features=len(raw), loaded=loaded, outside=outside,
            skipped=tuple(sorted((k, v) for k, v in skipped.items() if v)), repaired=n_repaired,
            simplified=n_simplified, cut=n_cut, rules=tuple((r, rules[r]) for r in _rule_order() if rules[r]),
            first_obstacle=start, obstacles=first_index + len(prisms) - start))
    return prisms, tuple(reports)


def _rule_order() -> tuple[str, ...]:
    from mbpf_uav.importers.heights import RULES

    return RULES
