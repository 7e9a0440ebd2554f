"""STATUSTEXT chunks, as PX4 sends its longer texts, come back as one sentence."""

from __future__ import annotations

from mbpf_uav.mavlink.dialect import mavlink
from mbpf_uav.mavlink.statustext import StatusTexts, chunks, vehicle_said

LONG = "Failsafe activated: Autopilot disengaged, switching to Altitude mode"


def _wire(text: str, ident: int = 0, seq: int = 0):
    """One STATUSTEXT through real MAVLink 2 bytes: packed, then parsed as a link would."""
    mav = mavlink.MAVLink(None, srcSystem=1, srcComponent=1)
    mav.robust_parsing = True
    data = mavlink.MAVLink_statustext_message(4, text.encode(), ident, seq).pack(mav)
    (msg,) = mavlink.MAVLink(None).parse_buffer(data)
    return msg


def test_one_message_texts_pass_at_once():
    reader = StatusTexts()
    assert reader.add(_wire("PreArm: Need Position Estimate")) == "PreArm: Need Position Estimate"


def test_a_long_text_in_chunks_is_one_text_when_its_last_chunk_comes():
    reader = StatusTexts()
    parts = chunks(LONG)
    assert [len(p) for p in parts] == [50, len(LONG) - 50]
    assert reader.add(_wire(parts[0], ident=7, seq=0)) is None
    assert reader.add(_wire("Takeoff detected")) == "Takeoff detected"  # another text between the chunks
    assert reader.add(_wire(parts[1], ident=7, seq=1)) == LONG


def test_a_lost_chunk_is_marked_and_stale_texts_are_bounded():
    reader = StatusTexts()
    a, b, c = chunks("x" * 100 + "end")
    assert reader.add(_wire(a, ident=3, seq=0)) is None
    assert reader.add(_wire(c, ident=3, seq=2)) == "x" * 50 + "…end"
    for ident in range(10, 30):  # first chunks whose last chunk never comes
        assert reader.add(_wire("y" * 50, ident=ident, seq=0)) is None
    assert len(reader._pending) <= 8  # noqa: SLF001


def test_px4s_short_texts_with_an_id_and_a_tab_come_out_whole_and_clean():
    """As the real PX4 v1.16 sends them: a non-zero id, chunk 0, a tab at the end."""
    reader = StatusTexts()
    assert reader.add(_wire("Switching to Offboard is currently not available\t", ident=1)) == (
        "Switching to Offboard is currently not available")
    assert reader.add(_wire("Armed by external command\t", ident=2)) == "Armed by external command"


def test_what_the_vehicle_said_ends_a_message_quoted_latest_last():
    assert vehicle_said([]) == ""
    assert vehicle_said(["PreArm: Need Position Estimate"]) == " (vehicle said: 'PreArm: Need Position Estimate')"
    texts = ["a", "b", "Mission upload timeout", "Failsafe activated"]
    assert vehicle_said(texts, 3) == " (vehicle said: 'b'; 'Mission upload timeout'; 'Failsafe activated')"
    assert vehicle_said(texts, 1) == " (vehicle said: 'Failsafe activated')"
    assert vehicle_said(iter(texts), 0) == ""
