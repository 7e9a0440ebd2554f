"""What every format reader returns: a footprint in longitude/latitude and its tags."""

from __future__ import annotations

import os
import stat
from collections.abc import Mapping
from dataclasses import dataclass, field
from typing import Any

from mbpf_uav.errors import ScenarioError


@dataclass(frozen=True, kw_only=True)
class RawFeature:
    """One feature as read from a file, before any check of its geometry.

    ``geometry`` is a shapely geometry in WGS84 degrees (x longitude, y
    latitude; any z ignored), or None with ``problem`` saying why it could not
    be read (the feature is then skipped and counted under that reason).
    """

    geometry: Any = None
    tags: Mapping[str, Any] = field(default_factory=dict)
    kml_top_m: float | None = None  # an extruded KML polygon's top above home's ground
    problem: str | None = None
    closed_ring: bool = False  # the file left a ring open and the reader closed it (a repair)


def checked_file(source: str, most_bytes: int) -> os.stat_result:
    """``source``'s status if it is a regular file of at most ``most_bytes``; ScenarioError otherwise."""
    try:
        st = os.stat(source)
    except FileNotFoundError:
        raise ScenarioError(f"{source}: no such file") from None
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read ({exc.strerror or exc})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ScenarioError(f"{source}: is not a regular file")
    if st.st_size > most_bytes:
        raise ScenarioError(f"{source}: is {st.st_size} bytes; the mission file limit import_file_bytes is "
                            f"{most_bytes} bytes")
    return st


def read_bytes(source: str, most_bytes: int) -> bytes:
    """The bytes of a regular file of at most ``most_bytes``; ScenarioError naming it otherwise."""
    checked_file(source, most_bytes)
    try:
        with open(source, "rb") as fh:
            data = fh.read(most_bytes + 1)
    except OSError as exc:
        raise ScenarioError(f"{source}: cannot read ({exc.strerror or exc})") from None
    if len(data) > most_bytes:
        raise ScenarioError(f"{source}: is more than {most_bytes} bytes; the mission file limit import_file_bytes")
    return data
