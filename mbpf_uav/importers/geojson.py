"""GeoJSON (RFC 7946) footprints: a FeatureCollection (or one Feature) of Polygons and MultiPolygons.

Coordinates are WGS84 longitude, latitude (RFC 7946 section 4); a legacy
``crs`` member naming anything else is refused. Each feature's
``properties`` are its tags (``height``, ``building:levels``, ...).
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from typing import Any

from mbpf_uav.checks import kind_name
from mbpf_uav.errors import ScenarioError
from mbpf_uav.importers.raw import RawFeature, read_bytes

_WGS84 = ("urn:ogc:def:crs:OGC:1.3:CRS84", "urn:ogc:def:crs:OGC::CRS84", "EPSG:4326", "urn:ogc:def:crs:EPSG::4326")


def _ring_open(ring: Any) -> bool:
    return isinstance(ring, list) and len(ring) >= 2 and ring[0] != ring[-1]


def _close(rings: list) -> tuple[list, bool]:
    fixed = [r + [r[0]] if _ring_open(r) else r for r in rings]
    return fixed, any(_ring_open(r) for r in rings)


def _feature(feat: Any) -> RawFeature:
    import shapely.errors
    from shapely.geometry import MultiPolygon, Polygon

    if not isinstance(feat, Mapping) or feat.get("type") != "Feature":
        return RawFeature(problem="not a GeoJSON Feature")
    props = feat.get("properties") or {}
    tags = dict(props) if isinstance(props, Mapping) else {}
    geom = feat.get("geometry")
    if not isinstance(geom, Mapping):
        return RawFeature(tags=tags, problem="no geometry")
    kind = geom.get("type")
    coords: Any = geom.get("coordinates")
    try:
        if kind == "Polygon":
            rings, closed = _close(list(coords))
            shape = Polygon(rings[0], rings[1:])
        elif kind == "MultiPolygon":
            polys, closed = [], False
            for poly in coords:
                rings, c = _close(list(poly))
                closed |= c
                polys.append(Polygon(rings[0], rings[1:]))
            shape = MultiPolygon(polys)
        else:
            return RawFeature(tags=tags, problem=f"not a polygon ({kind_name(kind) if not isinstance(kind, str) else kind})")
    except (TypeError, ValueError, IndexError, AttributeError, shapely.errors.ShapelyError):
        return RawFeature(tags=tags, problem="unreadable geometry")
    return RawFeature(geometry=shape, tags=tags, closed_ring=closed)


def read_geojson(source: str, *, most_bytes: int) -> list[RawFeature]:
    """Every feature of a GeoJSON file; ScenarioError naming the file when it is not GeoJSON at all."""
    data = read_bytes(source, most_bytes)
    try:
        doc = json.loads(data.decode("utf-8"))
    except UnicodeDecodeError as exc:
        raise ScenarioError(f"{source}: cannot read GeoJSON (not UTF-8 text: byte {exc.start})") from None
    except json.JSONDecodeError as exc:
        raise ScenarioError(f"{source}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
    except RecursionError:
        raise ScenarioError(f"{source}: nested too deeply to be GeoJSON") from None
    if not isinstance(doc, Mapping) or doc.get("type") not in ("FeatureCollection", "Feature"):
        got = doc.get("type") if isinstance(doc, Mapping) else kind_name(doc)
        raise ScenarioError(f"{source}: not a GeoJSON FeatureCollection (type {got!r})")
    crs = doc.get("crs")
    if crs is not None:
        name = crs.get("properties", {}).get("name") if isinstance(crs, Mapping) else None
        if name not in _WGS84:
            raise ScenarioError(f"{source}: crs {name!r}: only WGS84 longitude/latitude (RFC 7946) is read")
    feats = [doc] if doc["type"] == "Feature" else doc.get("features")
    if not isinstance(feats, list):
        raise ScenarioError(f"{source}: features must be a list (got {kind_name(feats)})")
    return [_feature(f) for f in feats]
