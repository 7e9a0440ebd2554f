"""The delivery session: one connect for both backends, one deliver for every caller.

End to end over real UDP against the simulated vehicle: a delivery reports
each list verified; a refusal carries, as data, what the vehicle holds for
every mission type afterwards.
"""

from __future__ import annotations

import ast
from pathlib import Path

import pytest

from mbpf_uav.errors import LinkError, MissionRejected
from mbpf_uav.items import MissionLists
from mbpf_uav.mavlink import mission_protocol as mp
from mbpf_uav.mavlink.session import DeliveryReport, connect, deliver
from mbpf_uav.mavlink.verify import verify

sitl = pytest.importorskip("sitl_fixtures")
from test_mission_protocol import FLAVOURS, fence, mission, rally, url  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_deliver_uploads_and_verifies_every_list(autopilot):
    lists = MissionLists(mission=tuple(mission(25, autopilot)), fence=tuple(fence()), rally=tuple(rally()),
                         autopilot=autopilot)
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as session:
        report = deliver(session, lists)
        held = session.download(session.link, 0)
    assert isinstance(report, DeliveryReport) and report.autopilot == autopilot and report.holdings is None
    assert [(t.mission_type, t.count, t.verified, t.mismatches) for t in report.transfers] == [
        (0, 25, True, ()), (1, len(fence()), True, ()), (2, len(rally()), True, ())]
    assert verify(list(lists.mission), held, autopilot) == []


@pytest.mark.parametrize("autopilot", FLAVOURS)
def test_deliver_shapes_the_mission_for_the_vehicle_it_finds(autopilot):
    other = "px4" if autopilot == "ardupilot" else "ardupilot"
    from mbpf_uav.geo import GeoOrigin

    home = GeoOrigin(lat_deg=-35.363261, lon_deg=149.16523, alt_amsl_m=584.0)
    lists = MissionLists(mission=tuple(mission(12, other)), autopilot=other, home=home)
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as session:
        report = deliver(session, lists)
        held = session.download(session.link, 0)
    n = 12 if other == "px4" else 11  # ArduPilot's home item added for ArduPilot, dropped for PX4
    want = n + 1 if autopilot == "ardupilot" else n
    assert report.transfers[0].count == want == len(held) and report.transfers[0].verified


def test_a_refusal_carries_the_delivery_and_what_the_vehicle_holds():
    with sitl.SimVehicle(autopilot="px4", port=0, max_items=30) as sim, \
            connect(url(sim.port), heartbeat_timeout_s=5) as session:
        old = mission(10, "px4")
        mp.upload(session.link, old)
        with pytest.raises(MissionRejected) as info:
            deliver(session, MissionLists(mission=tuple(mission(40, "px4")), rally=tuple(rally()), autopilot="px4"))
    exc = info.value
    assert exc.result == mp.MAV_MISSION_NO_SPACE  # the data survived the note added to the message
    assert "still holds its previous mission (10 items) unchanged" in str(exc)
    rep = exc.delivery
    assert [(t.mission_type, t.verified) for t in rep.transfers] == [(0, False)]
    assert rep.holdings["mission"]["state"] == "failed" and "previous mission (10 items)" in rep.holdings["mission"]["note"]
    assert rep.holdings["fence"]["state"] == "none"
    assert rep.holdings["rally"] == {"state": "none", "count": 0,
                                     "note": "the vehicle holds no rally (the new rally was not sent)"}
    assert any(line.startswith("mission: ") for line in rep.lines())


def test_mavsdk_refuses_a_signing_key_before_connecting():
    with pytest.raises(LinkError, match="MAVSDK does not sign"):
        with connect("udpin:127.0.0.1:1", backend="mavsdk", signing_key="00" * 32):
            pass
    with pytest.raises(LinkError, match="unknown backend 'dronekit'"):
        with connect("udpin:127.0.0.1:1", backend="dronekit"):
            pass


@pytest.mark.parametrize("command", ["upload", "download", "clear"])
def test_the_mission_commands_hold_no_backend_or_protocol_code(command):
    """commands/ parses, calls mavlink.session and prints: it never picks a backend or speaks the protocol."""
    tree = ast.parse((ROOT / "mbpf_uav" / "commands" / f"{command}.py").read_text())
    imported = {node.module for node in ast.walk(tree) if isinstance(node, ast.ImportFrom) and node.module}
    imported |= {f"{node.module}.{a.name}" for node in ast.walk(tree) if isinstance(node, ast.ImportFrom)
                 and node.module for a in node.names}
    banned = {"mbpf_uav.mavlink.mission_protocol", "mbpf_uav.mavlink.mavsdk_backend", "mbpf_uav.mavlink.link",
              "mbpf_uav.mavlink.params", "mbpf_uav.mavlink.verify"}
    assert not any(m in banned or m.startswith(tuple(b + "." for b in banned)) for m in imported), imported
