"""OpenStreetMap footprints (``.osm.pbf``, ``.osm``) through pyosmium: every area tagged ``building``.

pyosmium's area assembler turns closed ways and multipolygon relations into
areas (outer and inner rings resolved, courtyards included); a relation
whose members are missing from the extract cannot be assembled and is left
out by it. ``building=no`` is not a building. The area's tags are the
feature's tags.
"""

from __future__ import annotations

from mbpf_uav.errors import ScenarioError
from mbpf_uav.importers.raw import RawFeature, checked_file


def read_osm(source: str, *, most_bytes: int) -> list[RawFeature]:
    """Every building area in an OSM file; ScenarioError naming the file when it cannot be read."""
    import osmium
    from shapely import wkb

    checked_file(source, most_bytes)
    factory = osmium.geom.WKBFactory()
    out: list[RawFeature] = []
    try:
        processor = osmium.FileProcessor(source).with_areas(osmium.filter.KeyFilter("building"))
        for obj in processor:
            if not isinstance(obj, osmium.osm.Area):  # with_areas also yields the nodes, ways, relations
                continue
            if not obj.is_area() or "building" not in obj.tags or obj.tags.get("building") == "no":
                continue
            tags = {t.k: t.v for t in obj.tags}
            try:
                geom = wkb.loads(factory.create_multipolygon(obj), hex=True)
            except (RuntimeError, ValueError):  # osmium: an area it could not build
                out.append(RawFeature(tags=tags, problem="unreadable geometry"))
                continue
            out.append(RawFeature(geometry=geom, tags=tags))
    except (RuntimeError, ValueError, OSError) as exc:  # libosmium: not an OSM file, truncated, a bad header
        reason = str(exc).splitlines()[0] if str(exc) else "unreadable"
        raise ScenarioError(f"{source}: cannot read OpenStreetMap data ({reason})") from None
    return out
