"""The made-safe survey on the real ArduCopter: uploaded with --world, read back and verified item by item."""

from __future__ import annotations

import json
from collections.abc import Iterator

import pytest
import real_sitl
import survey_missions as sv

from mbpf_uav.cli import main
from mbpf_uav.formats import read_mission_file
from mbpf_uav.remission import make_safe
from mbpf_uav.scenario import load_world

pytestmark = pytest.mark.ardupilot_sitl
INSTANCE = 11  # our own vehicle: tcp 127.0.0.1:5870 (the suite's fixtures use 0, 3, 4, 5, 7 and 9)


@pytest.fixture(scope="module")
def copter(tmp_path_factory: pytest.TempPathFactory) -> Iterator[real_sitl.RealSitl]:
    with real_sitl.arducopter_or_skip(tmp_path_factory.mktemp("copter_remission"), speedup=5, instance=INSTANCE) as sitl:
        yield sitl


def test_the_made_safe_survey_uploads_and_verifies_on_arducopter(copter, tmp_path, capsys) -> None:
    from test_interop_ardupilot_sitl import _wait_mission_storage

    _wait_mission_storage(copter)
    plan = sv.write_qgc_plan(tmp_path / "survey.plan", sv.survey_items())
    world = sv.write_world(tmp_path / "world.yaml")
    expected = make_safe(read_mission_file(plan), load_world(world)).lists.mission
    code = main(["upload", "--from", str(plan), "--world", str(world), "--connect", copter.connect, "--json",
                 "--heartbeat-timeout", "30"])
    out = capsys.readouterr()
    payload = json.loads(out.out.strip().splitlines()[-1])
    assert code == 0, payload["error"]
    (mission,) = payload["transfers"]
    assert mission["verified"] and mission["mismatches"] == []
    assert mission["count"] == len(expected) > 106  # 105 items and the inserted waypoints
    assert payload["rtl"]["param"] == "RTL_ALT" and payload["rtl"]["checked"]
