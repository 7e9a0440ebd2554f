"""KML footprints (Google Earth and friends): every Placemark's Polygons, also inside MultiGeometry.

The XML is parsed with ``defusedxml`` (no DTDs, no entities, so no entity
expansion bombs and no external fetches) and the element tree is read by
``fastkml``. Tags are the Placemark's ``ExtendedData`` values (so a
``height`` there counts like an OSM tag). The top of an extruded polygon is
its highest altitude: ``relativeToGround`` and ``relativeToSeaFloor`` as
written, ``absolute`` minus home's altitude above mean sea level;
``clampToGround`` (the default) gives none.
"""

from __future__ import annotations

from typing import Any

from mbpf_uav.errors import ScenarioError
from mbpf_uav.importers.raw import RawFeature, read_bytes


def _placemarks(node: Any):
    from fastkml import features

    for child in getattr(node, "features", None) or ():
        if isinstance(child, features.Placemark):
            yield child
        else:
            yield from _placemarks(child)


def _polygons(kml_geom: Any):
    from fastkml import geometry

    if isinstance(kml_geom, geometry.Polygon):
        yield kml_geom
    elif isinstance(kml_geom, geometry.MultiGeometry):
        for sub in kml_geom.kml_geometries or ():
            yield from _polygons(sub)


def _tags(placemark: Any) -> dict:
    tags: dict = {}
    ext = getattr(placemark, "extended_data", None)
    for el in getattr(ext, "elements", None) or ():
        name, value = getattr(el, "name", None), getattr(el, "value", None)
        if isinstance(name, str) and value is not None:
            tags[name] = value
    return tags


def _top_m(poly: Any, coords: list, home_alt_amsl_m: float) -> float | None:
    mode = str(getattr(getattr(poly, "altitude_mode", None), "value", "clampToGround") or "clampToGround")
    if not getattr(poly, "extrude", False) or mode == "clampToGround":
        return None
    alts = [c[2] for ring in coords for c in ring if len(c) > 2]
    if not alts:
        return None
    top = max(alts)
    return top - home_alt_amsl_m if mode == "absolute" else top


def _feature(poly: Any, tags: dict, home_alt_amsl_m: float) -> RawFeature:
    from shapely.geometry import Polygon

    try:
        gi = poly.geometry.__geo_interface__
        rings = [list(r) for r in gi["coordinates"]]
        shape = Polygon(rings[0], rings[1:])
    except (TypeError, ValueError, IndexError, KeyError, AttributeError):
        return RawFeature(tags=tags, problem="unreadable geometry")
    return RawFeature(geometry=shape, tags=tags, kml_top_m=_top_m(poly, rings, home_alt_amsl_m))


def read_kml(source: str, *, most_bytes: int, home_alt_amsl_m: float) -> list[RawFeature]:
    """One feature per KML Polygon; ScenarioError naming the file when it is not KML at all."""
    import defusedxml
    import defusedxml.ElementTree as SafeET
    from fastkml import config, kml

    data = read_bytes(source, most_bytes)
    try:
        root = SafeET.fromstring(data, forbid_dtd=True)
    except defusedxml.DefusedXmlException as exc:
        raise ScenarioError(f"{source}: refused: the XML holds a DTD or entities ({type(exc).__name__})") from None
    except SafeET.ParseError as exc:
        raise ScenarioError(f"{source}: cannot read KML (invalid XML: {exc})") from None
    if not isinstance(root.tag, str) or not root.tag.endswith("kml"):
        raise ScenarioError(f"{source}: cannot read KML (the root element is {root.tag!r}, not kml)")
    ns = root.tag[:-3]
    try:
        doc = kml.KML.class_from_element(ns=ns, name_spaces={**config.NAME_SPACES, "kml": ns}, strict=False,
                                         element=root)
        out: list[RawFeature] = []
        for pm in _placemarks(doc):
            tags = _tags(pm)
            polys = list(_polygons(pm.kml_geometry))
            if not polys:
                out.append(RawFeature(tags=tags, problem="not a polygon"))
            out.extend(_feature(p, tags, home_alt_amsl_m) for p in polys)
    except ScenarioError:
        raise
    except Exception as exc:  # noqa: BLE001 - fastkml raises many kinds on malformed KML: one line
        raise ScenarioError(f"{source}: cannot read KML ({type(exc).__name__}: {str(exc)[:80]})") from None
    return out
