"""pymavlink's generated MAVLink 2 dialect: the one place that loads it and sets ``MAVLINK20``.

Every MAVLink number the delivery layer uses (commands, results, frames,
type masks, message ids) is read from here (``mavlink.MAV_MISSION_ACCEPTED``,
``mavlink.MAV_CMD_DO_SET_MODE``...), never declared again by hand. pymavlink
picks MAVLink 1 or 2 when it is first imported, from the ``MAVLINK20``
environment variable, so this module sets it before that import and every
other module imports pymavlink only through it.
"""

from __future__ import annotations

import os
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink's first import: MAVLink 2 framing

from pymavlink import mavutil  # noqa: E402

mavlink = mavutil.mavlink  # the generated dialect module (ardupilotmega, with common)


def enum_name(enum: str, value: int) -> str:
    """The dialect's name of ``value`` in ``enum`` (e.g. ``MAV_MISSION_NO_SPACE``), or ``"<enum> <value>"``."""
    entry = mavlink.enums.get(enum, {}).get(int(value))
    return entry.name if entry is not None else f"{enum} {int(value)}"


def common_enum(name: str) -> dict[int, Any]:
    """The common dialect's enum ``name`` (e.g. ``"MAV_CMD"``): value -> entry, for ``formats/mavcmd.py``.

    The file formats check commands against the common dialect (not ardupilotmega) and ask here,
    so that pymavlink stays inside ``mavlink/``.
    """
    from pymavlink.dialects.v20 import common

    return dict(common.enums[name])
