"""The same script against the simulated vehicle and the real autopilot: the read-backs must agree.

Every item kind the planner sends goes up and comes back down (``real_missions.round_trip``).
The simulated vehicle must hand back, field for field, what the real ArduCopter / PX4 does, and
both must verify with the client's profile. Without MBPF_SITL_TOOLS the real side is skipped; the
simulated side is still checked against the read-back recorded from the real ones.
"""

from __future__ import annotations

import json
from pathlib import Path

import pytest
from real_missions import commands_round_trip, comparable, round_trip

from mbpf_uav.mavlink.verify import verify

sitl = pytest.importorskip("sitl_fixtures")

# Recorded from the real SITLs (ArduCopter 4.7.0-dev 90700977c553, PX4 v1.16.0) with round_trip:
# (seq, frame, command, autocontinue, param1..4, x, y, z, mission_type) of what differs from the
# sent items is spelled out in test_mission_protocol_verify.HELD; here only the frames and z.
RECORDED = {
    "ardupilot": {0: ([3, 0, 3, 3, 3, 3, 0], [15.46, 0.0, 10.46, 20.69, 12.34, 0.0, 0.0]),
                  1: ([0] * 9, [0.0] * 9), 2: ([3, 3], [30.0, 25.0])},
    "px4": {0: ([6, 2, 6, 6, 6, 6, 2], [15.4684, 0.0, 10.4684, 20.6992, 12.3456, 0.0, 0.0]),
            1: ([5] * 9, [0.0] * 9), 2: ([6, 6], [30.1234, 25.7])},
}


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_simulated_read_back_matches_the_recorded_real_one(autopilot):
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim:
        ap, sent, held = round_trip(f"udpout:127.0.0.1:{sim.port}")
    assert ap == autopilot
    for mt, items in held.items():
        rows = comparable(items, autopilot)
        frames, zs = RECORDED[autopilot][mt]
        assert [r[1] for r in rows] == frames, mt
        assert [r[10] for r in rows] == pytest.approx(zs, abs=1e-4), mt
        assert verify(sent[mt], items, autopilot) == [], mt


def _real(request, autopilot: str):
    fixture = "arducopter_sitl" if autopilot == "ardupilot" else "px4_sitl"
    return request.getfixturevalue(fixture)


@pytest.mark.parametrize("autopilot", [pytest.param("ardupilot", marks=pytest.mark.ardupilot_sitl),
                                       pytest.param("px4", marks=pytest.mark.px4_sitl)])
def test_same_script_same_read_back_on_the_simulated_and_the_real_vehicle(autopilot, request):
    real = _real(request, autopilot)
    ap_real, sent_real, held_real = round_trip(real.connect, timeout_s=30.0)
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim:
        ap_sim, sent_sim, held_sim = round_trip(f"udpout:127.0.0.1:{sim.port}")
    assert ap_real == ap_sim == autopilot and sent_real == sent_sim
    for mt in held_real:
        assert verify(sent_real[mt], held_real[mt], autopilot) == [], mt
        assert comparable(held_sim[mt], autopilot) == comparable(held_real[mt], autopilot), mt


# What the real autopilots keep of every mission command a survey or inspection file may carry
# (real_missions.commands_round_trip against the real SITLs; each file says which build).
RECORDED_COMMANDS = Path(__file__).parent / "fixtures" / "readback"


def _recorded_commands(autopilot: str) -> dict:
    return json.loads((RECORDED_COMMANDS / f"{autopilot}.json").read_text())["commands"]


def _by_name(held: dict[int, list]) -> dict[str, list]:
    return {str(k): v for k, v in held.items()}


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_simulated_vehicle_keeps_of_every_command_what_the_real_one_keeps(autopilot):
    with sitl.SimVehicle(autopilot=autopilot, port=0) as sim:
        ap, held = commands_round_trip(f"udpout:127.0.0.1:{sim.port}")
    assert ap == autopilot
    recorded = _recorded_commands(autopilot)
    differ = {k: (v, recorded.get(k)) for k, v in _by_name(held).items() if v != recorded.get(k)}
    assert differ == {}, "command: (simulated, real)"


@pytest.mark.parametrize("autopilot", [pytest.param("ardupilot", marks=pytest.mark.ardupilot_sitl),
                                       pytest.param("px4", marks=pytest.mark.px4_sitl)])
def test_the_real_vehicle_still_keeps_what_was_recorded(autopilot, request):
    """The recording is the simulated vehicle's reference: the real SITL must still answer it."""
    real = _real(request, autopilot)
    ap, held = commands_round_trip(real.connect, timeout_s=30.0)
    assert ap == autopilot
    recorded = _recorded_commands(autopilot)
    assert {k: v for k, v in _by_name(held).items() if v != recorded.get(k)} == {}
