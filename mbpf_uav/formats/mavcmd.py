"""What the MAVLink common dialect says about a mission command: its name and whether it has a location.

Taken from pymavlink's generated ``common`` dialect (``enums['MAV_CMD']``),
not from a table kept here: a command the dialect defines is one a file may
hold and a vehicle may accept (the vehicle has the last word, and the upload
reports a refusal). ``has_location`` is the dialect's own flag: params 5-7
are latitude, longitude and altitude (NAV_WAYPOINT, NAV_LOITER_TIME,
DO_SET_ROI...), or they are plain numbers (DO_CHANGE_SPEED, DO_JUMP,
DO_SET_CAM_TRIGG_DIST, CONDITION_YAW...).
"""

from __future__ import annotations

from functools import lru_cache
from typing import Any

FENCE_COMMANDS = frozenset(range(5001, 5005))  # NAV_FENCE_POLYGON_VERTEX_*/CIRCLE_*
RALLY_COMMAND = 5100
_FENCE_RETURN_POINT = 5000


@lru_cache(maxsize=1)
def _commands() -> dict[int, Any]:
    from mbpf_uav.mavlink.dialect import common_enum

    return common_enum("MAV_CMD")


def is_known(command: int) -> bool:
    """The dialect defines ``command`` (its ``MAV_CMD_ENUM_END`` sentinel excluded)."""
    entry = _commands().get(int(command))
    return entry is not None and not entry.name.endswith("_ENUM_END")


def is_mission_command(command: int) -> bool:
    """A command a mission list may hold: defined, and not a fence, fence-return or rally item."""
    c = int(command)
    return is_known(c) and c not in FENCE_COMMANDS and c not in (RALLY_COMMAND, _FENCE_RETURN_POINT)


def has_location(command: int) -> bool:
    """Params 5-7 are latitude, longitude, altitude (the dialect's ``hasLocation``)."""
    entry = _commands().get(int(command))
    return bool(entry is not None and entry.has_location)


def name(command: int) -> str:
    """``NAV_WAYPOINT`` for 16; the number itself for a command the dialect does not define."""
    entry = _commands().get(int(command))
    if entry is None:
        return str(int(command))
    return entry.name.removeprefix("MAV_CMD_")
