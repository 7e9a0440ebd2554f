"""verify(): field-by-field comparison with exactly the autopilots' allowances."""

from __future__ import annotations

import math
from dataclasses import replace

from hypothesis import given
from hypothesis import strategies as st

from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mavlink.verify import matching_prefix, verify


def wp(seq: int, **kw) -> MissionItemInt:
    base = dict(seq=seq, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT,
                param2=1.0, x=473977420 + seq, y=85455940 + seq, z=10.0 + seq * 0.123)
    base.update(kw)
    return MissionItemInt(**base)


def ardupilot_readback(item: MissionItemInt) -> MissionItemInt:
    strip = {5: 0, 6: 3, 11: 10}
    return replace(item, frame=strip.get(int(item.frame), int(item.frame)), autocontinue=1, current=0,
                   z=round(item.z * 100) / 100,
                   param1=float(round(item.param1)) if item.command == Cmd.NAV_WAYPOINT else item.param1)


def test_identical_lists_verify():
    items = [wp(i) for i in range(5)]
    assert verify(items, items, "px4") == []
    assert verify(items, items, "ardupilot") == []


@given(st.lists(st.tuples(st.floats(-50, 500), st.floats(0, 30), st.sampled_from([5, 6, 11])),
                min_size=2, max_size=20))
def test_ardupilot_rounding_is_not_a_mismatch(rows):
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
    moved = [replace(fence[0], x=fence[0].x + 100), fence[1]]
    assert [m.seq for m in verify(fence, moved, "ardupilot")] == [0]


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
