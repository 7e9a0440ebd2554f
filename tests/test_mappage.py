"""The map page (plan --html, export --format html) and the PNG's fence, rally and item numbers.

The page is checked twice: as data (what it embeds: obstacles, fence, rally
points, waypoints numbered as in the .plan file QGroundControl reads) and, when
Chromium is installed (``make test`` installs it), in a real headless browser:
the script runs without an error and draws the path where the data says.
"""

from __future__ import annotations

import json
import re
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from mbpf_uav import cli
from mbpf_uav.mappage import map_page, scene_data
from mbpf_uav.mission import mission_for_scenario
from mbpf_uav.planner import plan_scenario
from mbpf_uav.scenario import load_scenario

MISSION = Path(__file__).resolve().parent / "fixtures" / "maps" / "mission.yaml"


@pytest.fixture(scope="module")
def planned():
    sc = load_scenario(MISSION)
    result = plan_scenario(sc)
    assert result.ok, result.message
    return sc, result, mission_for_scenario(sc, result.final)


def _scene(page: str) -> dict:
    m = re.search(r'<script type="application/json" id="scene">(.*?)</script>', page, re.S)
    return json.loads(m.group(1))


def test_page_is_self_contained_and_embeds_the_scene(planned) -> None:
    sc, result, plan = planned
    page = map_page(sc, result, plan)
    assert not re.search(r"""(src|href)\s*=\s*["']?(https?:)?//""", page)  # nothing fetched: offline
    assert "<script src" not in page and "<link" not in page
    data = _scene(page)
    assert len(data["obstacles"]) == len(sc.world.obstacles)
    assert np.allclose(data["path"], result.final.points, atol=0.006)
    assert len(data["rally"]) == 2 and len(data["fence"]) == 1 and data["fence"][0]["inclusion"]
    assert data["imports"] == [sc.imports[0].summary()]


def test_waypoint_numbers_are_the_plan_files_item_numbers(planned, tmp_path: Path) -> None:
    sc, result, plan = planned
    from mbpf_uav.formats.qgc_plan import mission_plan_text

    items = json.loads(mission_plan_text(plan))["mission"]["items"]
    by_number = {it["doJumpId"]: it for it in items}
    wps = scene_data(sc, result, plan)["waypoints"]
    assert [w["n"] for w in wps] == [it["doJumpId"] for it in items if it["command"] != 178]
    for w in wps:
        it = by_number[w["n"]]
        assert (it["params"][4], it["params"][5]) == pytest.approx((w["lat"], w["lon"]), abs=1e-7)
    # ArduPilot: QGC's numbers are the seq (home is seq 0); PX4: seq + 1
    assert all(w["n"] == w["seq"] for w in wps)
    px4 = mission_for_scenario(sc.__class__(**{**sc.__dict__, "vehicle": sc.vehicle.__class__(autopilot="px4")}),
                               result.final)
    assert all(w["n"] == w["seq"] + 1 for w in scene_data(sc, result, px4)["waypoints"])


def test_plan_html_writes_through_files_and_refuses_to_overwrite(tmp_path: Path, capsys) -> None:
    out = tmp_path / "map.html"
    assert cli.main(["plan", str(MISSION), "--html", str(out)]) == 0
    assert "imports: buildings.geojson (buildings): 6 of 9 features loaded" in capsys.readouterr().out
    assert out.read_text(encoding="utf-8").startswith("<!DOCTYPE html>")
    before = out.read_bytes()
    assert cli.main(["plan", str(MISSION), "--html", str(out)]) == 1
    assert "already exists (use --force" in capsys.readouterr().err and out.read_bytes() == before
    assert cli.main(["plan", str(MISSION), "--html", str(tmp_path / "map.png")]) == 1
    assert "--html writes a map page" in capsys.readouterr().err


def test_plan_json_has_path_geo_and_imports(capsys) -> None:
    from mbpf_uav.geo import geodetic_to_enu

    assert cli.main(["plan", str(MISSION), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    geo = np.array(out["path_geo"])
    assert geo.shape == (len(out["path"]), 3)
    sc = load_scenario(MISSION)
    back = geodetic_to_enu(sc.origin, geo[:, 0], geo[:, 1], geo[:, 2])
    assert np.allclose(back, out["path"], atol=0.01)
    assert out["imports"][0]["loaded"] == 6 and out["imports"][0]["height_rules"] == {"height": 3, "levels": 1,
                                                                                      "default": 2}


def test_export_html_only_when_named(tmp_path: Path) -> None:
    assert cli.main(["export", str(MISSION), "-f", "html", "-o", str(tmp_path), "-q"]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["maps.html"]
    assert cli.main(["export", str(MISSION), "-o", str(tmp_path / "all"), "-q"]) == 0
    assert "maps.html" not in {p.name for p in (tmp_path / "all").iterdir()}


def test_png_labels_items_by_number_and_draws_fence_and_rally(planned) -> None:
    sc, result, plan = planned
    from mbpf_uav.plot import plan_figure

    ax2 = plan_figure(sc, result, plan).axes[1]
    from mbpf_uav.mapscene import waypoints

    texts = {t.get_text() for t in ax2.texts}
    wps = waypoints(plan)
    numbers = [w.number for w in wps]
    assert numbers[0] == 1 and 2 not in numbers  # 1 NAV_TAKEOFF; 2 is DO_CHANGE_SPEED, which has no position
    groups: dict = {}
    for w in wps:
        groups.setdefault((round(w.enu_m[0]), round(w.enu_m[1])), []).append(str(w.number))
    assert {",".join(g) for g in groups.values()} | {"R1", "R2"} <= texts
    assert any("," in ",".join(g) and len(g) > 1 for g in groups.values())  # the last waypoint and the loiter at the goal
    labels = {h.get_label().split(" (")[0].split(":")[0] for h in ax2.get_legend().legend_handles}
    assert {"fence", "rally points"} <= labels


def _chromium() -> str | None:
    return shutil.which("chromium") or shutil.which("chromium-browser") or shutil.which("google-chrome")


def _dump_dom(page: Path) -> str:
    proc = subprocess.run([_chromium(), "--headless", "--no-sandbox", "--disable-gpu", "--window-size=1000,800",
                           "--virtual-time-budget=5000", "--dump-dom", page.as_uri()],
                          capture_output=True, text=True, timeout=90, stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, proc.stderr[-2000:]
    return proc.stdout


needs_chromium = pytest.mark.skipif(_chromium() is None, reason="no Chromium on this machine (make test installs "
                                                                "Debian's chromium package when it can)")


@needs_chromium
def test_a_script_error_shows_in_the_dom(planned, tmp_path: Path) -> None:
    # the browser check can fail: a page whose scene does not parse reports its error and never says "ok"
    sc, result, plan = planned
    page = tmp_path / "broken.html"
    page.write_text(map_page(sc, result, plan).replace('id="scene">{', 'id="scene">{oops'), encoding="utf-8")
    html_tag = re.search(r"<html[^>]*>", _dump_dom(page)).group(0)
    assert "data-errors" in html_tag and 'data-rendered="ok"' not in html_tag


@pytest.mark.skipif(_chromium() is None, reason="no Chromium on this machine (make test installs Debian's "
                                                "chromium package when it can)")
def test_page_in_headless_chromium_draws_the_path_where_the_data_says(planned, tmp_path: Path) -> None:
    sc, result, plan = planned
    page = tmp_path / "map.html"
    page.write_text(map_page(sc, result, plan), encoding="utf-8")
    dom = _dump_dom(page)
    html_tag = re.search(r"<html[^>]*>", dom).group(0)
    assert 'data-rendered="ok"' in html_tag and "data-errors" not in html_tag, html_tag
    rep = json.loads(re.search(r'<pre id="render-report"[^>]*>(.*?)</pre>', dom, re.S).group(1))
    enu = result.final.points[:, :2]
    screen = np.array(rep["path"])
    (x0, y0, _), (x1, y1, _) = sc.world.bounds.min_m, sc.world.bounds.max_m
    corners = np.array([[x0, y0], [x1, y0], [x1, y1], [x0, y1]])
    assert rep["path_drawn"] == len(enu) and rep["obstacles"] == len(sc.world.obstacles)
    assert (rep["fence"], rep["rally"]) == (1, 2)
    # the drawing is the data under one map: uniform scale, north up, east right, no distortion
    both = np.vstack([enu, corners])
    design = np.column_stack([both, np.ones(len(both))])
    drawn = np.vstack([screen, rep["corners"]])
    fit, *_ = np.linalg.lstsq(design, drawn, rcond=None)
    assert np.abs(design @ fit - drawn).max() < 0.05  # px (the data is rounded to 1 cm, the report to 0.01 px)
    (sx_e, sy_e), (sx_n, sy_n) = fit[0], fit[1]
    assert sx_e > 0 and sy_n < 0 and abs(sy_e) < 0.01 * sx_e and abs(sx_n) < 0.01 * sx_e  # (1 cm rounding)
    assert sx_e == pytest.approx(-sy_n, rel=1e-3)
    assert rep["north_px"] == pytest.approx(sy_n, abs=0.02)
    assert rep["scale_px"] == pytest.approx(rep["scale_m"] * sx_e, rel=1e-3)
    assert screen[:, 0].min() >= 0 and screen[:, 0].max() <= 1000
    # the waypoints sit on the path's vertices, and the hover read-out inverts the map
    wp = {n: xy for n, xy in rep["waypoints"]}
    assert np.allclose(wp[1], screen[0], atol=0.05)
    assert rep["hover_sample"] == pytest.approx([60.1697, 24.9392], abs=1e-7)
