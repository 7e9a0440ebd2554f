"""Map imports at city scale: central Helsinki (OpenStreetMap) and a synthetic 10,000-building city.

For each: the time to load the mission (read the file, repair, cut, build the
world), the time to plan in 3-D, whether the path is exactly clear, and the
process's peak memory (each case runs in a fresh interpreter, so its peak is
its own). Then the same world in 2-D at 20 m (``planner.mode: 2d``).

    python -m benchmarks.bench_maps [--quick]
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
HELSINKI = ROOT / "tests" / "fixtures" / "maps" / "helsinki.yaml"


def synthetic_city(directory: Path, n_side: int = 100, seed: int = 7) -> Path:
    """``n_side`` x ``n_side`` buildings on a 20 m grid (every 10th a courtyard block) and a mission across them."""
    from mbpf_uav.geo import GeoOrigin, enu_to_geodetic

    rng = np.random.default_rng(seed)
    origin = GeoOrigin(lat_deg=60.17, lon_deg=24.94, alt_amsl_m=10.0)
    pitch, size = 20.0, 12.0
    feats = []

    def ring(x0, y0, x1, y1):
        pts = np.array([[x0, y0, 0], [x1, y0, 0], [x1, y1, 0], [x0, y1, 0], [x0, y0, 0]], float)
        lat, lon, _ = enu_to_geodetic(origin, pts)
        return [[round(float(a), 8), round(float(b), 8)] for a, b in zip(lon, lat)]

    for i in range(n_side):
        for j in range(n_side):
            x, y = i * pitch, j * pitch
            rings = [ring(x, y, x + size, y + size)]
            if (i * n_side + j) % 10 == 0:
                rings.append(ring(x + 4, y + 4, x + 8, y + 8)[::-1])
            props = ({"height": f"{rng.uniform(6, 40):.1f} m"} if rng.random() < 0.3
                     else {"building:levels": str(int(rng.integers(2, 12)))} if rng.random() < 0.6 else {})
            feats.append({"type": "Feature", "properties": props, "geometry": {"type": "Polygon", "coordinates": rings}})
    (directory / "city.geojson").write_text(json.dumps({"type": "FeatureCollection", "features": feats}))
    far = (n_side - 1) * pitch + size
    (directory / "city.yaml").write_text(
        "name: synthetic-city\nhome: {lat_deg: 60.17, lon_deg: 24.94, alt_amsl_m: 10.0}\n"
        f"start: [-8, -8, 30]\ngoal: [{far + 4:.1f}, {far + 4:.1f}, 30]\nbounds_margin_m: 30\nmax_alt_m: 80\n"
        "clearance_m: 2.0\nimports:\n  - {file: city.geojson, kind: buildings, default_height_m: 12}\n")
    return directory / "city.yaml"


def _case(mission: str) -> dict:
    import resource
    from dataclasses import replace

    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario

    t0 = time.perf_counter()
    sc = load_scenario(mission)
    t1 = time.perf_counter()
    result = plan_scenario(sc)
    t2 = time.perf_counter()
    ok = bool(result.ok and sc.world.path_free(result.final.points))
    # the same world in 2-D at 20 m (start and goal taken at that height)
    flat = replace(sc, planner=replace(sc.planner, mode="2d", altitude_m=20.0))
    t3 = time.perf_counter()
    result2 = plan_scenario(flat)
    t4 = time.perf_counter()
    ok2 = bool(result2.ok and sc.world.path_free(result2.final.points))
    rep = sc.imports[0]
    return {"features": rep.loaded, "obstacles": len(sc.world.obstacles), "load_s": round(t1 - t0, 2),
            "plan_3d_s": round(t2 - t1, 2), "ok": ok, "length_m": round(result.final.length_m, 1) if ok else None,
            "plan_2d_s": round(t4 - t3, 2), "ok_2d": ok2,
            "length_2d_m": round(result2.final.length_m, 1) if ok2 else None,
            "peak_rss_mib": round(resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, 0)}


def _run_case(mission: Path) -> dict:
    proc = subprocess.run([sys.executable, "-m", "benchmarks.bench_maps", "--case", str(mission)], cwd=ROOT,
                          capture_output=True, text=True, timeout=1800)
    if proc.returncode:
        raise RuntimeError(proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else f"exit {proc.returncode}")
    return json.loads(proc.stdout.strip().splitlines()[-1])


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="a 30 x 30 synthetic city instead of 100 x 100")
    ap.add_argument("--case", help=argparse.SUPPRESS)  # one case, in this (fresh) process
    args = ap.parse_args(argv)
    if args.case:
        print(json.dumps(_case(args.case)))
        return 0
    print("## Map imports: load and plan at city scale\n")
    print("| map | features | obstacles | load s | plan 3-D s | 3-D clear, length m | plan 2-D at 20 m s | "
          "2-D clear, length m | peak RSS MiB |")
    print("| --- | ---: | ---: | ---: | ---: | --- | ---: | --- | ---: |")
    with tempfile.TemporaryDirectory() as tmp:
        cases = [("Helsinki (OSM)", HELSINKI),
                 ("synthetic city", synthetic_city(Path(tmp), n_side=30 if args.quick else 100))]
        rc = 0
        for name, mission in cases:
            try:
                r = _run_case(mission)
                print(f"| {name} | {r['features']} | {r['obstacles']} | {r['load_s']} | {r['plan_3d_s']} | "
                      f"{'yes' if r['ok'] else 'NO'}, {r['length_m']} | {r['plan_2d_s']} | "
                      f"{'yes' if r['ok_2d'] else 'NO'}, {r['length_2d_m']} | {r['peak_rss_mib']:.0f} |", flush=True)
                rc |= int(not (r["ok"] and r["ok_2d"]))
            except Exception as exc:  # noqa: BLE001 - a failing case is a result, not a crash
                print(f"| {name} | failed: {exc} | | | | | | | |", flush=True)
                rc = 1
    return rc


if __name__ == "__main__":
    raise SystemExit(main())
