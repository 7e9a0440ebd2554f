"""Typed senders: one function per message the ground station sends, fields by name.

:meth:`Link.send <mbpf_uav.mavlink.link.Link.send>` takes a pymavlink message
name and its fields in the generated order; only this module spells that
order, so a caller says ``mission_count(link, count=n, mission_type=t)`` and
cannot swap two of fifteen positional fields. Every sender fills in the
link's target system and component. ``tests/test_mavlink_dialect.py`` checks
each sender's fields against the generated message.
"""

from __future__ import annotations

from collections.abc import Iterable, Sequence
from typing import Any

from mbpf_uav.items import MissionItemInt


def mission_count(link: Any, *, count: int, mission_type: int) -> None:
    link.send("mission_count", link.target_system, link.target_component, int(count), int(mission_type))


def mission_item_int(link: Any, item: MissionItemInt, *, mission_type: int | None = None) -> None:
    """``item`` as MISSION_ITEM_INT (``mission_type`` overrides the item's own)."""
    mtype = int(item.mission_type if mission_type is None else mission_type)
    link.send(
        "mission_item_int", link.target_system, link.target_component,
        int(item.seq), int(item.frame), int(item.command), int(item.current), int(item.autocontinue),
        float(item.param1), float(item.param2), float(item.param3), float(item.param4),
        int(item.x), int(item.y), float(item.z), mtype,
    )  # fmt: skip


def mission_request_int(link: Any, *, seq: int, mission_type: int) -> None:
    link.send("mission_request_int", link.target_system, link.target_component, int(seq), int(mission_type))


def mission_request_list(link: Any, *, mission_type: int) -> None:
    link.send("mission_request_list", link.target_system, link.target_component, int(mission_type))


def mission_clear_all(link: Any, *, mission_type: int) -> None:
    link.send("mission_clear_all", link.target_system, link.target_component, int(mission_type))


def mission_ack(link: Any, *, result: int, mission_type: int) -> None:
    link.send("mission_ack", link.target_system, link.target_component, int(result), int(mission_type))


def command_long(link: Any, *, command: int, params: Sequence[float] = (), confirmation: int = 0) -> None:
    """COMMAND_LONG ``command`` with up to seven params (the rest 0)."""
    p = [float(v) for v in params]
    if len(p) > 7:
        raise ValueError(f"COMMAND_LONG has 7 params, got {len(p)}")
    p += [0.0] * (7 - len(p))
    link.send("command_long", link.target_system, link.target_component, int(command), int(confirmation), *p)


def param_request_read(link: Any, *, name: bytes | str) -> None:
    """PARAM_REQUEST_READ by name (param_index -1)."""
    wanted = name.encode() if isinstance(name, str) else name
    link.send("param_request_read", link.target_system, link.target_component, wanted, -1)


def set_position_target_local_ned(
    link: Any,
    *,
    time_boot_ms: int,
    frame: int,
    type_mask: int,
    pos_ned_m: Iterable[float],
    vel_ned_m_s: Iterable[float],
    acc_ned_m_s2: Iterable[float],
    yaw_rad: float,
    yaw_rate_rad_s: float = 0.0,
) -> None:
    link.send(
        "set_position_target_local_ned", int(time_boot_ms), link.target_system, link.target_component,
        int(frame), int(type_mask), *(float(v) for v in pos_ned_m), *(float(v) for v in vel_ned_m_s),
        *(float(v) for v in acc_ned_m_s2), float(yaw_rad), float(yaw_rate_rad_s),
    )  # fmt: skip
