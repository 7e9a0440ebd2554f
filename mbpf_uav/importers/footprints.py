"""Imported footprints (shapely, ENU metres) -> simple, hole-free polygons the world can hold.

``world.Prism`` takes one simple polygon without holes. A footprint with
holes (a courtyard) is cut by a vertical line through each hole (a point
inside the hole, ``representative_point``): no piece then encloses a hole, so
every piece is a simple polygon, and the pieces' union is exactly the
footprint, holes open. A piece with more than ``max_vertices`` vertices is
first simplified (below) and otherwise cut in half across its longer side
until every piece fits.

Simplification never shrinks a footprint: the polygon is grown by
``SIMPLIFY_TOLERANCE_M`` (mitred corners) and then simplified
(Douglas-Peucker) by the same tolerance, and the result is used only if it
still covers the original; so a simplified footprint lies between the
original and the original grown by at most twice the tolerance (0.4 m).

Invalid footprints are repaired with shapely's ``make_valid`` (a bow-tie
becomes its two triangles, a ring that runs back on itself loses the spike);
what keeps no area after repair is skipped. Each outcome is returned so the
importer can count it.
"""

from __future__ import annotations

import numpy as np
import shapely
from shapely.geometry import LinearRing, MultiPolygon, Polygon, box
from shapely.validation import make_valid

SIMPLIFY_TOLERANCE_M = 0.2
MIN_AREA_M2 = 1e-3  # pieces smaller than this (slivers from cutting) are dropped
_MAX_SPLIT_DEPTH = 16


class Unusable(ValueError):
    """A footprint that cannot become an obstacle; the message is the reason counted."""


def polygons_of(geom) -> list[Polygon]:
    """The polygons of a (possibly repaired) geometry, ignoring lines and points."""
    if geom is None or geom.is_empty:
        return []
    if isinstance(geom, Polygon):
        return [geom]
    if isinstance(geom, MultiPolygon) or hasattr(geom, "geoms"):
        return [p for g in geom.geoms for p in polygons_of(g)]
    return []


def repaired(geom) -> tuple[list[Polygon], bool]:
    """The valid polygons of ``geom`` and whether repair was needed; Unusable when none has area."""
    was_valid = bool(geom.is_valid)
    fixed = geom if was_valid else make_valid(geom)
    polys = [p for p in polygons_of(fixed) if p.area > MIN_AREA_M2]
    if not polys:
        raise Unusable("zero area" if was_valid else "invalid geometry (no area after repair)")
    return polys, not was_valid


def _cut_holes(poly: Polygon) -> list[Polygon]:
    if not poly.interiors:
        return [poly]
    xs = sorted({float(Polygon(h).representative_point().x) for h in poly.interiors})
    x0, y0, x1, y1 = poly.bounds
    edges = [x0 - 1.0, *xs, x1 + 1.0]
    out: list[Polygon] = []
    for a, b in zip(edges[:-1], edges[1:]):
        out.extend(p for p in polygons_of(poly.intersection(box(a, y0 - 1.0, b, y1 + 1.0))) if p.area > MIN_AREA_M2)
    return out


def _n_vertices(poly: Polygon) -> int:
    return len(poly.exterior.coords) - 1


def _simplified(poly: Polygon) -> Polygon | None:
    grown = poly.buffer(SIMPLIFY_TOLERANCE_M, join_style="mitre", mitre_limit=2.0)
    simple = grown.simplify(SIMPLIFY_TOLERANCE_M, preserve_topology=True)
    if isinstance(simple, Polygon) and simple.is_valid and not simple.interiors and simple.covers(poly):
        return simple
    return None


def _halves(poly: Polygon) -> list[Polygon]:
    x0, y0, x1, y1 = poly.bounds
    if x1 - x0 >= y1 - y0:
        xm = (x0 + x1) / 2.0
        cuts = (box(x0 - 1, y0 - 1, xm, y1 + 1), box(xm, y0 - 1, x1 + 1, y1 + 1))
    else:
        ym = (y0 + y1) / 2.0
        cuts = (box(x0 - 1, y0 - 1, x1 + 1, ym), box(x0 - 1, ym, x1 + 1, y1 + 1))
    return [p for c in cuts for p in polygons_of(poly.intersection(c)) if p.area > MIN_AREA_M2]


def _fit(poly: Polygon, max_vertices: int, depth: int, counts: dict) -> list[Polygon]:
    if _n_vertices(poly) <= max_vertices:
        return [poly]
    if depth == 0:
        simple = _simplified(poly)
        if simple is not None and _n_vertices(simple) <= max_vertices:
            counts["simplified"] = counts.get("simplified", 0) + 1
            return [simple]
    if depth >= _MAX_SPLIT_DEPTH:
        raise Unusable("too many vertices to split")
    return [q for half in _halves(poly) for q in _fit(half, max_vertices, depth + 1, counts)]


def simple_parts(polys: list[Polygon], *, max_vertices: int) -> tuple[list[np.ndarray], dict]:
    """Hole-free simple (V, 2) vertex arrays whose union is the footprint; and counts of what was done.

    ``counts`` may hold ``simplified`` (pieces simplified) and ``cut`` (1
    when holes or size made the footprint several pieces).
    """
    counts: dict = {}
    parts: list[np.ndarray] = []
    for poly in polys:
        poly = shapely.remove_repeated_points(poly.simplify(0.0), 1e-6)
        for piece in _cut_holes(poly):
            for fitted in _fit(piece, max_vertices, 0, counts):
                verts = np.asarray(fitted.exterior.coords, dtype=float)[:-1]
                if len(verts) >= 3 and LinearRing(verts).is_simple:
                    parts.append(verts)
                else:  # a ring that touches itself (a hole that touched the outline): triangles
                    for tri in polygons_of(shapely.constrained_delaunay_triangles(fitted)):
                        parts.append(np.asarray(tri.exterior.coords, dtype=float)[:-1])
    if len(parts) > len(polys):
        counts["cut"] = 1
    if not parts:
        raise Unusable("zero area")
    return parts, counts
