"""A feature's vertical extent from its tags: the rules of the ``imports:`` section, in order.

Top (height above home's ground, metres):

1. ``height`` (OpenStreetMap / GeoJSON property), a number or text such as
   ``"12"``, ``"12 m"``, ``"12.5m"`` or ``"40 ft"``;
2. ``building:levels`` x ``level_height_m``;
3. the KML altitude of an extruded polygon (``<extrude>1</extrude>``):
   ``relativeToGround`` as written, ``absolute`` minus home's altitude;
4. else ``default_height_m`` above the floor.

Floor: ``min_height`` (same forms), else ``building:min_level`` x
``level_height_m``, else the ground; a floor at or above the top (tags that
contradict each other) is ignored, so the part is solid from the ground. A value that cannot be read (``"tall"``)
falls through to the next rule, and the rule that decided is what the
summary counts.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any

_LENGTH = re.compile(r"^\s*([-+]?(?:\d+(?:\.\d*)?|\.\d+))\s*(m|metres?|meters?|ft|feet|')?\s*$", re.IGNORECASE)
_FEET_M = 0.3048

RULES = ("height", "levels", "kml_altitude", "default", "no_fly")
"""Every rule name the summary may count, in the order they are tried (``no_fly``: ground to ceiling)."""


def length_m(value: Any) -> float | None:
    """``value`` as metres (a finite number, ``"12"``, ``"12 m"``, ``"40 ft"``), or None if unreadable."""
    if isinstance(value, bool):
        return None
    if isinstance(value, (int, float)):
        v = float(value)
    elif isinstance(value, str):
        m = _LENGTH.match(value)
        if not m:
            return None
        v = float(m.group(1)) * (_FEET_M if (m.group(2) or "").lower() in ("ft", "feet", "'") else 1.0)
    else:
        return None
    return v if math.isfinite(v) else None


def _levels(value: Any) -> float | None:
    """A level count: a number or plain numeric text (``"4"``), never a length with a unit."""
    if isinstance(value, str) and not re.fullmatch(r"\s*\d+(?:\.\d*)?\s*", value):
        return None
    v = length_m(value)
    return v if v is not None and v >= 0 else None


@dataclass(frozen=True, kw_only=True)
class Extent:
    """A feature's vertical extent (metres above home) and the rule that set its top."""

    z_min_m: float
    z_max_m: float
    rule: str


def building_extent(tags: Mapping[str, Any], *, kml_top_m: float | None, default_height_m: float,
                    level_height_m: float) -> Extent:
    """The vertical extent of a building by the rules above (the top may not exceed the floor: caller checks)."""
    top, rule = None, "default"
    h = length_m(tags.get("height")) if "height" in tags else None
    if h is not None and h > 0:
        top, rule = h, "height"
    if top is None and "building:levels" in tags:
        n = _levels(tags["building:levels"])
        if n is not None and n > 0:
            top, rule = n * level_height_m, "levels"
    if top is None and kml_top_m is not None and kml_top_m > 0:
        top, rule = kml_top_m, "kml_altitude"
    floor = None
    if "min_height" in tags:
        floor = length_m(tags["min_height"])
    if floor is None and "building:min_level" in tags:
        n = _levels(tags["building:min_level"])
        floor = None if n is None else n * level_height_m
    floor = max(0.0, floor or 0.0)
    if top is None:
        top = floor + default_height_m  # a part whose top is unknown: the default height above its floor
    if top <= floor:
        floor = 0.0  # tags that contradict each other: the safe reading, solid from the ground
    return Extent(z_min_m=floor, z_max_m=float(top), rule=rule)
