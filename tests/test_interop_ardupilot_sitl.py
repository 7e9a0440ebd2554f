"""A real ArduCopter takes every command a survey's .waypoints carries, and the read-back verifies it."""

from __future__ import annotations

import json
import sys
from collections.abc import Iterator
from pathlib import Path

import pytest
import real_sitl

from mbpf_uav.cli import main
from mbpf_uav.formats import waypoints_text

sys.path.insert(0, str(Path(__file__).parent))
from test_formats_interop import _pass_through_items  # noqa: E402

pytestmark = pytest.mark.ardupilot_sitl
INSTANCE = 5  # our own vehicle: tcp 127.0.0.1:5810 (instance 0 is the session fixtures')


@pytest.fixture(scope="module")
def copter(tmp_path_factory: pytest.TempPathFactory) -> Iterator[real_sitl.RealSitl]:
    with real_sitl.arducopter_or_skip(tmp_path_factory.mktemp("copter_interop"), speedup=5, instance=INSTANCE) as sitl:
        yield sitl


def _wait_mission_storage(sitl, timeout_s: float = 60.0) -> None:
    """Until ArduCopter's mission holds its home (before that it refuses uploads: "Only 0 items")."""
    import time

    from mbpf_uav.mavlink import mission_protocol as mp
    from mbpf_uav.mavlink.link import connect

    deadline = time.monotonic() + timeout_s
    with connect(sitl.connect, heartbeat_timeout_s=30) as link:
        while time.monotonic() < deadline:
            if len(mp.download(link)) >= 1:
                return
            link.recv(0.5)  # the vehicle's own pace: its next message, or half a second
    pytest.fail(f"ArduCopter's mission storage not ready within {timeout_s:g} s")


def test_every_command_uploads_and_verifies_on_arducopter(copter, tmp_path, capsys):
    _wait_mission_storage(copter)
    p = tmp_path / "all.waypoints"
    items = _pass_through_items()
    p.write_text(waypoints_text(items, autopilot="ardupilot"))
    code = main(["upload", "--from", str(p), "--connect", copter.connect, "--json",
                 "--heartbeat-timeout", "30"])
    out = capsys.readouterr()
    payload = json.loads(out.out.strip().splitlines()[-1])
    assert code == 0, payload["error"]
    (mission,) = payload["transfers"]
    assert mission["verified"] and mission["count"] == len(items) and mission["mismatches"] == []
