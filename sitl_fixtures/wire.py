"""MAVLink bytes: one pymavlink codec, plus the extension fields it lacks.

The pinned pymavlink predates the ``opaque_id`` extensions of
MISSION_COUNT / MISSION_ACK and the ``mission_id``/``fence_id``/
``rally_points_id`` of MISSION_CURRENT. Extension fields sit after the
base payload and do not change the CRC extra, so we append their bytes to
the payload pymavlink packs; readers with older definitions simply ignore
them. ``read_u32_extension`` reads them back from a received message.
"""

from __future__ import annotations

import os
import struct

os.environ.setdefault("MAVLINK20", "1")

from pymavlink.dialects.v20 import common as mavlink  # noqa: E402

MAVLink = mavlink.MAVLink
MAVLinkMessage = mavlink.MAVLink_message

# Byte offset of each extension field we add, within the wire payload.
MISSION_COUNT_OPAQUE_OFFSET = 5  # count u16, target_system, target_component, mission_type
MISSION_ACK_OPAQUE_OFFSET = 4  # target_system, target_component, type, mission_type
MISSION_CURRENT_MISSION_ID_OFFSET = 6  # seq u16, total u16, mission_state, mission_mode


def new_codec(system_id: int = 0, component_id: int = 0) -> mavlink.MAVLink:
    mav = mavlink.MAVLink(None, srcSystem=system_id, srcComponent=component_id)
    mav.robust_parsing = True
    return mav


def pack(mav: mavlink.MAVLink, msg: mavlink.MAVLink_message, *, mavlink1: bool = False,
         extension: bytes = b"") -> bytes:
    """Bytes of ``msg``, with ``extension`` bytes appended to its payload (MAVLink 2 only)."""
    if mavlink1 or not extension:
        return bytes(msg.pack(mav, force_mavlink1=mavlink1))
    base = _base_payload(msg)
    return bytes(msg._pack(mav, msg.crc_extra, base + extension))  # noqa: SLF001


def _base_payload(msg: mavlink.MAVLink_message) -> bytes:
    flat: list = []
    for name in msg.ordered_fieldnames:
        value = getattr(msg, name)
        if isinstance(value, (list, tuple)):
            flat.extend(value)
        else:
            flat.append(value)
    return bytes(msg.unpacker.pack(*flat))


def read_u32_extension(msg: mavlink.MAVLink_message, offset: int) -> int:
    """A u32 extension field at ``offset`` of the received payload (0 when absent)."""
    buf = bytes(getattr(msg, "_msgbuf", b"") or b"")
    if len(buf) < 3:
        return 0
    header_len = 10 if buf[0] == mavlink.PROTOCOL_MARKER_V2 else 6
    payload = buf[header_len : header_len + buf[1]]
    # MAVLink 2 strips trailing zero bytes of the payload; pad them back.
    chunk = (payload[offset : offset + 4] + b"\x00\x00\x00\x00")[:4]
    return struct.unpack("<I", chunk)[0]


def is_mavlink1(msg: mavlink.MAVLink_message) -> bool:
    buf = getattr(msg, "_msgbuf", None)
    return bool(buf) and buf[0] == mavlink.PROTOCOL_MARKER_V1
