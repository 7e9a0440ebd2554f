"""verify(): field-by-field comparison with exactly the autopilots' allowances."""

from __future__ import annotations

import math
from dataclasses import replace

import pytest
from hypothesis import given
from hypothesis import strategies as st

from mbpf_uav.autopilots import item_kind
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mavlink.verify import matching_prefix, verify


def wp(seq: int, **kw) -> MissionItemInt:
    base = dict(seq=seq, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT,
                param2=1.0, x=473977420 + seq, y=85455940 + seq, z=10.0 + seq * 0.123)
    base.update(kw)
    return MissionItemInt(**base)


def ardupilot_readback(item: MissionItemInt) -> MissionItemInt:
    """A waypoint as the real ArduCopter hands it back (observed on its SITL)."""
    strip = {5: 0, 6: 3, 11: 10}
    return replace(item, frame=strip.get(int(item.frame), int(item.frame)), autocontinue=1, current=0,
                   z=math.trunc(item.z * 100) / 100, param2=0.0, param3=0.0,
                   param1=float(round(item.param1)) if item.command == Cmd.NAV_WAYPOINT else item.param1)


def test_identical_lists_verify():
    items = [wp(i) for i in range(5)]
    assert verify(items, items, "px4") == []
    assert verify(items, items, "ardupilot") == []


@given(st.lists(st.tuples(st.floats(-50, 500), st.floats(0, 30), st.sampled_from([5, 6, 11])),
                min_size=2, max_size=20))
def test_ardupilot_truncation_is_not_a_mismatch(rows):
    sent = [wp(i, z=z, param1=hold, frame=frame) for i, (z, hold, frame) in enumerate(rows)]
    got = [ardupilot_readback(s) for s in sent]
    got[0] = replace(got[0], x=1, y=2, z=584.0)  # home replaces seq 0
    assert verify(sent, got, "ardupilot") == []


def test_home_at_seq0_is_skipped_only_on_ardupilot_missions():
    sent = [wp(0), wp(1)]
    got = [replace(wp(0), x=0, y=0, z=500.0), wp(1)]
    assert verify(sent, got, "ardupilot") == []
    assert {m.field for m in verify(sent, got, "px4")} == {"x", "y", "z"}
    fence = [replace(s, command=Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, mission_type=MissionType.FENCE,
                     frame=Frame.GLOBAL_INT) for s in sent]
    held = [replace(f, frame=Frame.GLOBAL, autocontinue=0) for f in fence]  # ArduPilot's fence read-back
    assert verify(fence, held, "ardupilot") == []
    moved = [replace(held[0], x=held[0].x + 100), held[1]]
    assert [(m.seq, m.field) for m in verify(fence, moved, "ardupilot")] == [(0, "x")]


def test_each_mismatch_names_item_and_field():
    sent = [wp(i) for i in range(4)]
    got = list(sent)
    got[2] = replace(sent[2], z=sent[2].z + 0.5, param2=3.0)
    got[3] = replace(sent[3], command=Cmd.NAV_LAND)
    bad = verify(sent, got, "px4")
    assert [(m.seq, m.field) for m in bad] == [(2, "param2"), (2, "z"), (3, "command")]
    assert "item 2: z sent" in str(bad[1])


def test_count_mismatch_and_prefix():
    sent = [wp(i) for i in range(6)]
    held = sent[:3] + [replace(sent[3], x=0)]
    bad = verify(sent, held, "px4")
    assert bad[0].seq is None and bad[0].field == "count"
    assert "holds 4 items, 6 were sent" in str(bad[0])
    assert matching_prefix(sent, held, "px4") == 3


def test_frames_read_back_without_int_only_on_ardupilot():
    sent = [wp(0), wp(1, frame=Frame.GLOBAL_INT)]
    got = [wp(0), wp(1, frame=Frame.GLOBAL)]
    assert verify(sent, got, "ardupilot") == []
    assert [m.field for m in verify(sent, got, "px4")] == ["frame"]


def test_nan_yaw_and_altitude_tolerance():
    sent = [wp(0), wp(1, param4=math.nan)]
    assert verify(sent, [wp(0), wp(1, param4=0.0)], "ardupilot") == []
    assert verify(sent, [wp(0), wp(1, param4=math.nan)], "px4") == []
    assert [m.field for m in verify(sent, [wp(0), wp(1, param4=0.0)], "px4")] == ["param4"]
    assert [m.field for m in verify(sent, [wp(0), wp(1, z=sent[1].z + 0.02, param4=math.nan)],
                                   "ardupilot")] == ["z"]


def test_autocontinue_is_compared_on_px4_only():
    sent = [wp(0), wp(1, autocontinue=0)]
    got = [wp(0), wp(1, autocontinue=1)]
    assert [m.field for m in verify(sent, got, "px4")] == ["autocontinue"]
    assert verify(sent, got, "ardupilot") == []


# --- every item kind, as each real autopilot reads it back (observed on both SITLs) ---------

R6, MISSION_FRAME = Frame.GLOBAL_RELATIVE_ALT_INT, Frame.MISSION


def _kinds() -> dict[str, MissionItemInt]:
    return {
        "takeoff": MissionItemInt(seq=1, frame=R6, command=Cmd.NAV_TAKEOFF, x=1, y=2, z=15.4684),
        "speed": MissionItemInt(seq=2, frame=MISSION_FRAME, command=Cmd.DO_CHANGE_SPEED, param1=1.0,
                                param2=5.0, param3=-1.0),
        "waypoint": MissionItemInt(seq=3, frame=R6, command=Cmd.NAV_WAYPOINT, param2=1.0, x=3, y=4,
                                   z=20.6992),
        "land": MissionItemInt(seq=4, frame=R6, command=Cmd.NAV_LAND, x=5, y=6, z=0.0),
        "rtl": MissionItemInt(seq=5, frame=MISSION_FRAME, command=Cmd.NAV_RETURN_TO_LAUNCH),
        "loiter": MissionItemInt(seq=6, frame=R6, command=Cmd.NAV_LOITER_UNLIM, x=7, y=8, z=12.3456),
        "fence": MissionItemInt(seq=0, frame=R6, command=Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION, param1=3.0,
                                x=9, y=10, mission_type=MissionType.FENCE),
        "circle": MissionItemInt(seq=1, frame=R6, command=Cmd.NAV_FENCE_CIRCLE_INCLUSION, param1=500.0,
                                 x=9, y=10, mission_type=MissionType.FENCE),
        "rally": MissionItemInt(seq=0, frame=R6, command=Cmd.NAV_RALLY_POINT, x=11, y=12, z=25.7,
                                mission_type=MissionType.RALLY),
    }


# What the real vehicles returned for each kind above (fields that differ from what was sent).
HELD = {
    "ardupilot": {"takeoff": dict(frame=3, z=15.46), "speed": dict(frame=0),
                  "waypoint": dict(frame=3, param2=0.0, z=20.69), "land": dict(frame=3, param4=1.0),
                  "rtl": dict(frame=0), "loiter": dict(frame=3, z=12.34),
                  "fence": dict(frame=0, autocontinue=0), "circle": dict(frame=0, autocontinue=0),
                  "rally": dict(frame=3, autocontinue=0, z=25.0)},
    "px4": {"takeoff": {}, "speed": {}, "waypoint": {}, "land": {}, "rtl": {}, "loiter": {},
            "fence": dict(frame=5, autocontinue=0), "circle": dict(frame=5, autocontinue=0), "rally": {}},
}


def test_every_kind_reads_back_within_the_autopilots_allowances():
    for autopilot, held in HELD.items():
        for name, sent in _kinds().items():
            got = replace(sent, **held[name])
            assert verify([sent], [got], autopilot) == [] or sent.seq == 0, (autopilot, name)
            assert compare(sent, got, autopilot) == [], (autopilot, name)


def compare(sent, got, autopilot):
    from mbpf_uav.mavlink.verify import compare_item

    return compare_item(sent, got, autopilot)


def test_allowances_belong_to_their_autopilot_only():
    """What ArduPilot does is a real difference on PX4 (and the other way round)."""
    for name, sent in _kinds().items():
        ardu = HELD["ardupilot"][name]
        if ardu and ardu != HELD["px4"][name]:
            assert compare(sent, replace(sent, **ardu), "px4"), name
        px4 = HELD["px4"][name]
        if px4 and px4 != ardu:
            assert compare(sent, replace(sent, **px4), "ardupilot"), name
    assert compare(_kinds()["speed"], replace(_kinds()["speed"], frame=0), "generic")


def test_real_differences_beyond_the_truncation_are_mismatches():
    k = _kinds()
    cut = dict(HELD["ardupilot"]["waypoint"])
    wp_sent = k["waypoint"]  # z 20.6992: ArduPilot holds 20.69
    cases = [
        (dict(cut, z=20.68), "z"),  # one cm more than the cut
        (dict(cut, z=20.70), "z"),  # rounded up, not cut
        (dict(cut, z=-20.69), "z"),  # sign
        (dict(cut, x=wp_sent.x + 2), "x"),  # 2.2 cm of latitude
        (dict(cut, y=wp_sent.y - 5), "y"),
        (dict(cut, frame=0), "frame"),  # AMSL instead of relative: 584 m off
        (dict(cut, param1=3.0), "param1"),  # a hold that was never sent
    ]
    for change, field_name in cases:
        assert [m.field for m in compare(wp_sent, replace(wp_sent, **change), "ardupilot")] == [field_name], change
    rally = k["rally"]
    assert [m.field for m in compare(rally, replace(rally, frame=3, autocontinue=0, z=24.0), "ardupilot")] == ["z"]
    assert [m.field for m in compare(rally, replace(rally, z=25.0), "px4")] == ["z"]  # PX4 keeps float32
    land = k["land"]
    # ArduCopter holds NAV_LAND's param4 as 1 whatever was sent (recorded: 0 -> 1, 4 -> 1), never 0
    assert [m.field for m in compare(replace(land, param4=2.0), replace(land, frame=3, param4=0.0),
                                     "ardupilot")] == ["param4"]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_every_command_the_real_vehicle_took_verifies_and_its_changes_are_named(autopilot):
    """Against the read-backs recorded from the real SITLs (tests/fixtures/readback): every command
    the vehicle took verifies with the client's profile, and what it keeps differently from what was
    sent (ArduCopter's dropped yaw, PX4's takeoff pitch...) is listed by vehicle_changes, nothing else."""
    import json
    from pathlib import Path

    from real_missions import _probe_items

    from mbpf_uav.mavlink.verify import vehicle_changes

    rows = json.loads((Path(__file__).parent / "fixtures" / "readback" / f"{autopilot}.json").read_text())
    taken = 0
    for command, row in rows["commands"].items():
        if isinstance(row[0], str):  # refused by the vehicle
            continue
        sent = _probe_items(autopilot, int(command))[-1]
        frame, p1, p2, p3, p4, x, y, z, auto = row
        held = replace(sent, frame=frame, param1=p1, param2=p2, param3=p3, param4=p4, x=x, y=y, z=z,
                       autocontinue=auto)
        assert compare(sent, held, autopilot) == [], command
        changed = vehicle_changes([sent], [held], autopilot)
        sent_values = (1.0, 2.0, 3.0, 4.0)
        expect = {f"param{k}" for k, (a, b) in enumerate(zip(sent_values, (p1, p2, p3, p4)), start=1) if a != b}
        if item_kind(sent) != "position" and z != sent.z:
            expect.add("param7")
        if int(command) == 16:
            expect.discard("param1")
        assert {c.split(": ")[1].split(" ")[0] for c in changed} == expect, (command, changed)
        taken += 1
    assert taken >= 20
