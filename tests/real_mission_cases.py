"""The real-autopilot mission tests, written once for both autopilots (see the two test modules)."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
from ctrl_c_claims import mission_items_claimed
from mission_files import SHIPPED, with_fence_and_rally
from pymavlink.dialects.v20 import common as mavlink
from real_missions import HOME, ROOT, cli, fly_auto, held_counts, set_param

from mbpf_uav.scenario import load_scenario


def upload_download_clear_shipped(url: str, autopilot: str, tmp: Path) -> None:
    """Every shipped mission, as a mission for ``autopilot`` with fence and rally: upload (verified),
    download to a .plan, clear. Missions ending in RTL need the vehicle's own RTL altitude."""
    for src in SHIPPED:
        mission = with_fence_and_rally(src, tmp, autopilot=autopilot)
        code, payload, err = cli("upload", str(mission), "--connect", url, "--json")
        if payload is not None and "rtl" in (payload.get("error") or "").lower() and code == 2:
            # the straight return at the vehicle's default RTL altitude is unsafe: nothing sent
            assert payload["transfers"] == [], src.name
            continue
        assert code == 0, (src.name, err, payload)
        assert [t["mission_type"] for t in payload["transfers"]] == ["mission", "fence", "rally"], src.name
        assert all(t["verified"] and t["mismatches"] == [] for t in payload["transfers"]), src.name
        counts = [t["count"] for t in payload["transfers"]]
        assert held_counts(url) == counts, src.name
        plan = tmp / f"{src.stem}-{autopilot}-back.plan"
        code, down, err = cli("download", "--connect", url, "-o", str(plan), "--json", "--force")
        assert code == 0 and plan.exists(), (src.name, err)
        code, cleared, err = cli("clear", "--connect", url, "--json")
        assert code == 0 and cleared["cleared"] == ["mission", "fence", "rally"], (src.name, err)
        left = held_counts(url)
        # ArduPilot keeps home at seq 0 after a clear, or (seen once the run is fresh) holds nothing
        assert left in ([0, 0, 0], [1, 0, 0]) if autopilot == "ardupilot" else left == [0, 0, 0], (src.name, left)


def _beyond_home(counts: list[int], autopilot: str) -> list[int]:
    """What the vehicle holds beyond ArduPilot's home item: a fresh ArduCopter may store its home at
    seq 0 between two downloads (the test then failed when it ran first on its SITL), and that is
    not something we sent."""
    return [max(0, counts[0] - 1), *counts[1:]] if autopilot == "ardupilot" else counts


def rtl_with_the_vehicles_altitude(url: str, autopilot: str, tmp: Path) -> None:
    """city ends in RTL (file: rtl_alt_m 80). At the vehicle's default altitude the straight return
    is unsafe: exit 2, nothing sent. With the vehicle's parameter at 80 m it uploads and says so."""
    name, per_m, ptype, default = (("RTL_ALT", 100.0, mavlink.MAV_PARAM_TYPE_INT32, 1500.0) if autopilot == "ardupilot"
                                   else ("RTL_RETURN_ALT", 1.0, mavlink.MAV_PARAM_TYPE_REAL32, 30.0))
    city = with_fence_and_rally(ROOT / "missions" / "city.yaml", tmp, autopilot=autopilot, end="rtl")
    before = _beyond_home(held_counts(url), autopilot)
    code, payload, err = cli("upload", str(city), "--connect", url, "--json")
    assert code == 2, err
    assert f"the vehicle's {name} is {default / per_m:g} m" in payload["error"] and payload["transfers"] == []
    assert _beyond_home(held_counts(url), autopilot) == before  # nothing was sent
    set_param(url, name, 80.0 * per_m, ptype)
    try:
        code, payload, err = cli("upload", str(city), "--connect", url, "--json")
        assert code == 0, err
        assert payload["rtl"]["param"] == name and payload["rtl"]["rtl_alt_m"] == 80.0
        if autopilot == "ardupilot":  # a fresh SITL has FENCE_ENABLE 0: the fence is not enforced
            assert payload["fence_check"]["FENCE_ENABLE"] == 0 and payload["fence_check"]["enforced"] is False
            assert "will NOT be enforced" in err
    finally:
        set_param(url, name, default, ptype)
        cli("clear", "--connect", url, "--quiet")


def long_waypoints_file(path: Path, autopilot: str, n: int) -> Path:
    """A .waypoints mission of ``n`` items (takeoff, waypoints on a 200 m square, land)."""
    rows = ["QGC WPL 110", f"0\t0\t0\t16\t0\t0\t0\t0\t{HOME.lat_deg:.7f}\t{HOME.lon_deg:.7f}\t{HOME.alt_amsl_m:g}\t1"]
    body = n - 1
    rows.append(f"1\t1\t3\t22\t0\t0\t0\t0\t{HOME.lat_deg:.7f}\t{HOME.lon_deg:.7f}\t10\t1")
    for k in range(2, body):
        lat = HOME.lat_deg + (k % 40) * 2e-5
        lon = HOME.lon_deg + (k // 40) * 2e-5
        rows.append(f"{k}\t0\t3\t16\t0\t0\t0\t0\t{lat:.7f}\t{lon:.7f}\t{10 + k % 7}\t1")
    rows.append(f"{body}\t0\t3\t21\t0\t0\t0\t0\t{HOME.lat_deg:.7f}\t{HOME.lon_deg:.7f}\t0\t1")
    path.write_text("\n".join(rows) + "\n")
    return path


def ctrl_c_mid_upload(url: str, autopilot: str, tmp: Path, n: int, *, after_s: float = 1.5) -> None:
    """SIGINT to the CLI ``after_s`` into a long upload: exit 130 (or 0 when the upload won) and what
    it says the vehicle holds (the item count in its JSON) is what a download shows."""
    wp = long_waypoints_file(tmp / "long.waypoints", autopilot, n)
    cli("clear", "--connect", url, "--quiet")  # each moment starts from the same, empty, mission
    before = held_counts(url)[0]
    env = dict(os.environ, PYTHONPATH=str(ROOT))
    proc = subprocess.Popen([sys.executable, "-m", "mbpf_uav", "upload", "--from", str(wp), "--connect", url,
                             "--json"], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, env=env,
                            cwd=ROOT, stdin=subprocess.DEVNULL)
    try:
        time.sleep(after_s)  # imports and heartbeat take about 1 s; then the upload, its read-back, the close
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    import json

    lines = out.strip().splitlines()
    held = held_counts(url)[0]
    if not lines:  # interrupted while connecting, before anything was sent
        assert proc.returncode == 130 and held == before, (proc.returncode, err[-800:], before, held)
        return
    payload = json.loads(lines[-1])
    print(f"ctrl-c: exit {proc.returncode}, vehicle holds {held} mission items")
    claimed = mission_items_claimed(proc.returncode, payload, before, autopilot)
    assert claimed == held, (proc.returncode, payload, before, held, err[-800:])


def auto_flight_keeps_half_the_clearance(url: str, autopilot: str, tmp: Path, *, timeout_s: float,
                                         clear_from: str | None = None) -> dict:
    """case2 as an AUTO / MISSION flight: the flown GLOBAL_POSITION_INT track must keep at least half
    of the world's clearance from every obstacle.

    ``clear_from`` (ArduPilot): a second link on which ``mbpf-uav clear --only mission`` runs while the
    mission flies (climbing through 3 m). ArduPilot refuses to clear a running mission: the clear must exit 3, say the mission was
    NOT cleared, and give what a download shows it still holds; the flight goes on to the goal."""
    case2 = with_fence_and_rally(ROOT / "missions" / "case2.yaml", tmp, autopilot=autopilot, end="land")
    code, payload, err = cli("upload", str(case2), "--connect", url, "--json")
    assert code == 0, err
    sent = payload["transfers"][0]["count"]
    refused: dict = {}

    def clear_mid_flight() -> None:
        refused["result"] = cli("clear", "--only", "mission", "--connect", clear_from, "--json")

    track = fly_auto(url, timeout_s=timeout_s, during=clear_mid_flight if clear_from else None)
    if clear_from:
        code, answer, err = refused["result"]
        assert code == 3 and answer["cleared"] == [] and list(answer["failed"]) == ["mission"], (code, answer, err)
        assert answer["holds"]["mission"] in (sent, sent - 1), (answer, sent)  # without its home at seq 0
        assert "mission NOT cleared: MissionRejected" in err and "still holds" in err, err
    world = load_scenario(case2).world
    airborne = track[track[:, 2] > 1.0]
    assert len(airborne) > 50
    dist = world.signed_distance(airborne)
    goal_xy = np.array([100.0, 0.0])
    assert np.linalg.norm(airborne[:, :2] - goal_xy, axis=1).min() < 3.0  # it got to the goal
    assert float(dist.min()) >= world.clearance_m / 2, float(dist.min())
    cli("clear", "--connect", url, "--quiet")
    print(f"flight: min distance {float(dist.min()):.2f} m over {len(airborne)} samples")
    return {"min_distance_m": float(dist.min()), "samples": len(airborne)}
