"""Mission files for the tests: a shipped mission with a fence and rally points added (the upload
tests), and one small box world with a chosen ``planner:`` section (the planner key tests)."""

from __future__ import annotations

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "missions").glob("*.yaml"))
HOME = {"lat_deg": -35.363261, "lon_deg": 149.165230, "alt_amsl_m": 584.0}


def box_mission(planner: dict) -> dict:
    """One box between start and goal, with ``planner`` as the mission's planner section."""
    return {
        "name": "m", "home": dict(HOME), "start": [0, 0, 10], "goal": [60, 0, 10],
        "bounds": {"min": [-10, -30, 0], "max": [70, 30, 40]}, "clearance_m": 2.0,
        "obstacles": [{"type": "box", "min": [20, -8, 0], "max": [30, 8, 30]}],
        "planner": planner,
    }


def assert_planner_refused(planner: dict, key: str) -> None:
    """:func:`box_mission` with ``planner`` is refused in one line that names ``key`` in m.yaml."""
    import pytest

    from mbpf_uav.errors import ScenarioError
    from mbpf_uav.scenario import scenario_from_mapping

    with pytest.raises(ScenarioError) as exc:
        scenario_from_mapping(box_mission(planner), source="m.yaml")
    msg = str(exc.value)
    assert msg.startswith(f"m.yaml: {key}:"), msg
    assert "\n" not in msg


def with_fence_and_rally(src: Path, dst_dir: Path, *, autopilot: str, end: str | None = None,
                         rtl_alt_m: float | None = None) -> Path:
    """A copy of ``src`` for ``autopilot`` with an inclusion fence from its bounds and two rally points.

    ``end`` replaces the end action; ``rtl_alt_m`` the file's RTL altitude (None: keep the file's).
    """
    data = yaml.safe_load(src.read_text())
    vehicle = dict(data.get("vehicle") or {})
    vehicle["autopilot"] = autopilot
    if end is not None:
        vehicle["end"] = end
    if rtl_alt_m is not None:
        vehicle["rtl_alt_m"] = rtl_alt_m
    data["vehicle"] = vehicle
    lo, hi = data["bounds"]["min"], data["bounds"]["max"]
    z = min(hi[2] - 1.0, lo[2] + 20.3)  # 20.3: ArduPilot keeps rally altitudes in whole metres
    data["fence"] = {"inclusion": True, "no_fly": False}
    data["rally"] = [[0.0, 0.0, z], [(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, z]]
    out = dst_dir / f"{src.stem}-{autopilot}{'-' + end if end else ''}.yaml"
    out.write_text(yaml.safe_dump(data, sort_keys=False))
    return out
