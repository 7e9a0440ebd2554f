"""MAVLink numbers come from pymavlink's generated dialect; senders fill fields by name.

The core keeps its small enums (``items.py`` must not import pymavlink): they
are checked here against the dialect, value for value. Each typed sender is
checked by building the generated message from exactly the fields it passes.
"""

from __future__ import annotations

import math
import re
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mavlink import messages as send
from mbpf_uav.mavlink.dialect import enum_name, mavlink

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize(("enum", "prefix"), [(Frame, "MAV_FRAME_"), (Cmd, "MAV_CMD_"),
                                              (MissionType, "MAV_MISSION_TYPE_")])
def test_the_cores_enums_are_the_dialects(enum, prefix):
    for member in enum:
        assert getattr(mavlink, prefix + member.name) == member.value, member


def test_mavlink2_is_chosen_in_one_place_and_in_force():
    assert mavlink.WIRE_PROTOCOL_VERSION == "2.0"
    setters = [p.relative_to(ROOT).as_posix() for p in (ROOT / "mbpf_uav").rglob("*.py")
               if "MAVLINK20" in p.read_text()]
    assert setters == ["mbpf_uav/mavlink/dialect.py"]


def _hand_declared(text: str) -> list[str]:
    """Module-level ``NAME = <int>`` whose name is a dialect constant's (or its tail) with that value."""
    numbers = {k: v for k, v in vars(mavlink).items() if k.isupper() and isinstance(v, int)}
    out = []
    for m in re.finditer(r"^(_?[A-Z][A-Z0-9_]*)\s*=\s*(0x[0-9A-Fa-f]+|\d+)\b", text, re.MULTILINE):
        name, value = m.group(1).lstrip("_"), int(m.group(2), 0)
        if any(v == value and (k == name or k.endswith("_" + name)) for k, v in numbers.items()):
            out.append(m.group(1))
    return out


def test_no_mavlink_number_is_declared_by_hand_in_the_delivery_layer():
    found = {p.name: _hand_declared(p.read_text()) for p in (ROOT / "mbpf_uav" / "mavlink").glob("*.py")}
    assert {k: v for k, v in found.items() if v} == {}


def test_the_hand_declared_scan_sees_one():  # guard: the scan above can fail
    assert _hand_declared("MAV_CMD_DO_SET_MODE = 176\nVALID_COORDS = 1\nTRIES = 6\n") == [
        "MAV_CMD_DO_SET_MODE", "VALID_COORDS"]


class _Recorder:
    target_system, target_component = 7, 9

    def __init__(self):
        self.sent = []

    def send(self, name, *fields):
        self.sent.append((name, fields))

    def message(self):
        """The last send, as the generated message pymavlink would put on the wire."""
        name, fields = self.sent[-1]
        return getattr(mavlink, f"MAVLink_{name}_message")(*fields)


def test_mission_item_int_sends_every_field_in_its_place():
    link = _Recorder()
    item = MissionItemInt(seq=3, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT, current=1,
                          autocontinue=0, param1=1.5, param2=2.5, param3=3.5, param4=4.5,
                          x=-353632610, y=1491652300, z=12.25, mission_type=MissionType.MISSION)
    send.mission_item_int(link, item, mission_type=MissionType.RALLY)
    m = link.message()
    assert (m.target_system, m.target_component) == (7, 9)
    for name in ("seq", "frame", "command", "current", "autocontinue", "param1", "param2", "param3", "param4",
                 "x", "y", "z"):
        assert getattr(m, name) == getattr(item, name), name
    assert m.mission_type == MissionType.RALLY


def test_the_mission_protocol_senders_name_their_fields():
    link = _Recorder()
    send.mission_count(link, count=42, mission_type=1)
    assert (link.message().count, link.message().mission_type) == (42, 1)
    send.mission_request_int(link, seq=5, mission_type=2)
    assert (link.message().seq, link.message().mission_type) == (5, 2)
    send.mission_ack(link, result=mavlink.MAV_MISSION_OPERATION_CANCELLED, mission_type=1)
    assert (link.message().type, link.message().mission_type) == (15, 1)
    for sender, name in ((send.mission_request_list, "mission_request_list"),
                         (send.mission_clear_all, "mission_clear_all")):
        sender(link, mission_type=2)
        assert link.sent[-1][0] == name and link.message().mission_type == 2
        assert (link.message().target_system, link.message().target_component) == (7, 9)


def test_command_long_pads_to_seven_params_and_refuses_eight():
    link = _Recorder()
    send.command_long(link, command=mavlink.MAV_CMD_DO_SET_MODE, params=(1, 4), confirmation=2)
    m = link.message()
    assert (m.command, m.confirmation, m.param1, m.param2, m.param3, m.param7) == (176, 2, 1.0, 4.0, 0.0, 0.0)
    with pytest.raises(ValueError, match="7 params"):
        send.command_long(link, command=1, params=(0,) * 8)


def test_param_request_read_and_setpoint_fields():
    link = _Recorder()
    send.param_request_read(link, name="RTL_ALT")
    assert link.message().param_id == "RTL_ALT" and link.message().param_index == -1
    send.set_position_target_local_ned(link, time_boot_ms=1234, frame=mavlink.MAV_FRAME_LOCAL_NED, type_mask=0x9C0,
                                       pos_ned_m=np.array([1.0, 2.0, -3.0]), vel_ned_m_s=(4.0, 5.0, 6.0),
                                       acc_ned_m_s2=(7.0, 8.0, 9.0), yaw_rad=math.pi / 2)
    m = link.message()
    assert (m.time_boot_ms, m.coordinate_frame, m.type_mask) == (1234, 1, 0x9C0)
    assert (m.x, m.y, m.z, m.vx, m.vy, m.vz, m.afx, m.afy, m.afz) == (1, 2, -3, 4, 5, 6, 7, 8, 9)
    assert (m.yaw, m.yaw_rate) == (math.pi / 2, 0.0)


def test_offboard_type_masks_are_the_documented_bits():
    from mbpf_uav.mavlink import offboard as ob

    assert (ob.MASK_POS_YAW, ob.MASK_POS_VEL_YAW, ob.MASK_POS_VEL_ACC_YAW, ob.MASK_VEL_YAW) == (
        0x9F8, 0x9C0, 0x800, 0x9C7)


def test_result_names_are_the_dialects():
    from mbpf_uav.mavlink.mission_protocol import result_name

    assert result_name(4) == "MAV_MISSION_NO_SPACE" == enum_name("MAV_MISSION_RESULT", 4)
    assert result_name(250) == "MAV_MISSION_RESULT 250"
