"""The report after Ctrl-C mid-upload on the real ArduCopter says what a download shows.

A 600-item upload over an old 20-item mission is interrupted at item 140: the
message must say that every item present (after ArduPilot's home at seq 0) is
the new mission's, in order, and how many are missing; a download is the judge.
Runs against the real ArduCopter SITL (instance 4, speed-up 5 so that its 8 s
upload timeout passes quickly); skipped with a reason without MBPF_SITL_TOOLS.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from dataclasses import replace

import pytest
import real_sitl
from real_offboard import open_link

from mbpf_uav.errors import MissionCancelled
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionType
from mbpf_uav.mavlink import mission_protocol as mp
from mbpf_uav.mavlink.verify import verify

pytestmark = [pytest.mark.ardupilot_sitl, pytest.mark.slow]

HOME = (-35.363261, 149.165230, 584.0)
LAT0, LON0 = -353632610, 1491652300
INSTANCE = 4


@pytest.fixture(scope="module")
def copter(tmp_path_factory: pytest.TempPathFactory) -> Iterator[real_sitl.RealSitl]:
    why = real_sitl.missing_reason("arducopter")
    if why:
        pytest.skip(why)
    sitl = real_sitl.start_arducopter(tmp_path_factory.mktemp("copter_holdings"), home=HOME, speedup=5,
                                      instance=INSTANCE)
    try:
        yield sitl
    finally:
        sitl.stop()


def copter_mission(n: int) -> list[MissionItemInt]:
    """Home, takeoff, waypoints that Copter reads back as sent (param2/3 0, altitudes in cm)."""
    body = [MissionItemInt(seq=0, frame=Frame.GLOBAL_INT, command=Cmd.NAV_WAYPOINT, x=LAT0, y=LON0, z=584.0),
            MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_TAKEOFF,
                           x=LAT0, y=LON0, z=10.0, param4=math.nan)]
    while len(body) < n:
        k = len(body)
        body.append(MissionItemInt(seq=0, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_WAYPOINT,
                                   x=LAT0 + 37 * k, y=LON0 + 53 * k, z=10.0 + (k % 50) / 4))
    return [replace(it, seq=i, current=int(i == 0)) for i, it in enumerate(body[:n])]


def test_ctrl_c_report_on_the_real_arducopter(copter):
    from mbpf_uav.items import MissionLists
    from mbpf_uav.mavlink.session import Session, deliver

    def interrupted(link, items, mtype, progress=None):
        def stop(done, total):
            if done >= 140:
                raise KeyboardInterrupt

        return mp.upload(link, items, mtype, progress=stop)

    with open_link(copter.connect) as link:
        old = copter_mission(20)
        mp.upload(link, old)
        assert verify(old, mp.download(link, MissionType.MISSION), "ardupilot") == []
        new = copter_mission(600)
        session = Session(link=link, backend="pymavlink", upload=interrupted, download=mp.download,
                          clear=mp.clear)
        with pytest.raises(MissionCancelled) as info:
            deliver(session, MissionLists(mission=tuple(new), autopilot="ardupilot"))
        text = str(info.value)
        held = mp.download(link, MissionType.MISSION)
        body = len(held) - 1
        assert body >= 139 and verify(new[: len(held)], held, "ardupilot") == [], "a new prefix"
        assert (f"holds {body} mission items (plus its home at seq 0): all {body} are the first {body}"
                f" of the new mission and the other {599 - body} of its 599 are missing") in text, text
        mp.clear(link, MissionType.MISSION)
