"""A refusal carries its MAV_MISSION_RESULT, mission type and seq as data, not only as text.

Callers (the CLI, a retry loop) branch on ``MissionRejected.result``; these
tests make real refusals happen on the simulated vehicle over UDP and read the
attributes, so a message reworded can never change what a caller decides.
"""

from __future__ import annotations

import math
from dataclasses import replace

import pytest

from mbpf_uav.errors import MissionRejected
from mbpf_uav.items import Frame, MissionType
from mbpf_uav.mavlink import mission_protocol as mp
from mbpf_uav.mavlink.link import connect

sitl = pytest.importorskip("sitl_fixtures")
from test_mission_protocol import FLAVOURS, mission, url  # noqa: E402

INVALID_PARAM7, UNSUPPORTED_FRAME, UNSUPPORTED, NO_SPACE, DENIED = 12, 2, 3, 4, 14


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_refusal_at_item_k_carries_result_type_and_seq(autopilot):
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        items = mission(20, autopilot)
        if autopilot == "ardupilot":
            items[7], want = replace(items[7], z=math.inf), INVALID_PARAM7
        else:
            items[7], want = replace(items[7], frame=Frame.LOCAL_NED), UNSUPPORTED_FRAME
        with pytest.raises(MissionRejected) as info:
            mp.upload(link, items)
    exc = info.value
    assert (exc.result, exc.mission_type, exc.seq, exc.busy) == (want, MissionType.MISSION, 7, False)


def test_no_space_carries_its_result_before_any_item():
    with sitl.SimVehicle(autopilot="px4", port=0, max_items=10) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        with pytest.raises(MissionRejected) as info:
            mp.upload(link, mission(11, "px4"))
    assert (info.value.result, info.value.seq, info.value.busy) == (NO_SPACE, None, False)


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_download_refusal_carries_result_and_type(autopilot):
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as link:
        with pytest.raises(MissionRejected) as info:
            mp.download(link, 3)  # a mission type no vehicle holds
    assert (info.value.result, info.value.mission_type) == (UNSUPPORTED, 3)


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_busy_vehicle_is_flagged_busy(autopilot):
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim, \
            connect(url(sim.port), sysid=255, heartbeat_timeout_s=5) as a, \
            connect(url(sim.port), sysid=254, heartbeat_timeout_s=5) as b:
        b.send("mission_count", b.target_system, b.target_component, 10, 0)  # b holds the vehicle
        with pytest.raises(MissionRejected) as info:
            mp.upload(a, mission(5, autopilot), tuning=mp.TransferTuning(busy_wait_s=0.5, busy_backoff_s=0.3))
    assert info.value.busy and info.value.result in (DENIED, 1) and info.value.seq is None


def test_a_note_added_keeps_the_data():
    from mbpf_uav.mavlink.session import with_note

    err = MissionRejected("vehicle answered MAV_MISSION_NO_SPACE", result=NO_SPACE, mission_type=1, seq=None)
    noted = with_note(err, "the vehicle still holds its previous fence")
    assert type(noted) is MissionRejected and str(noted).endswith("; the vehicle still holds its previous fence")
    assert (noted.result, noted.mission_type, noted.seq) == (NO_SPACE, 1, None)


@pytest.mark.parametrize(("name", "code", "busy"), [
    ("TOO_MANY_MISSION_ITEMS", NO_SPACE, False), ("DENIED", DENIED, True), ("BUSY", None, True),
    ("ERROR", None, False),
])
def test_mavsdk_results_map_to_mav_mission_results(name, code, busy):
    from types import SimpleNamespace

    from mbpf_uav.mavlink.mavsdk_backend import _raise_for

    with pytest.raises(MissionRejected) as info:
        _raise_for(SimpleNamespace(name=name), "fence upload", SimpleNamespace(log=[]), 1)
    assert (info.value.result, info.value.mission_type, info.value.busy) == (code, 1, busy)
