"""Mission files for the upload tests: a shipped mission with a fence and rally points added."""

from __future__ import annotations

from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = sorted((ROOT / "missions").glob("*.yaml"))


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
