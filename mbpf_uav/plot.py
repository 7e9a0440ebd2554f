"""Pictures of a plan: the world, every stage's path and the mission's waypoints, in 3D and from above.

Drawn with matplotlib's object API on an Agg canvas (``Figure`` +
``FigureCanvasAgg``): no pyplot, no global backend switch, nothing imported
until :func:`plot_plan` is called.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from mbpf_uav import mapscene
from mbpf_uav.files import write_file
from mbpf_uav.world import Box, Cylinder, Prism, Sphere, YawedBox

_STAGE_COLOURS = ("#9e9e9e", "#ff9800", "#2196f3", "#9c27b0", "#009688", "#795548")


def _circle_xy(cx: float, cy: float, r: float, n: int = 48) -> np.ndarray:
    t = np.linspace(0.0, 2.0 * math.pi, n)
    return np.column_stack([cx + r * np.cos(t), cy + r * np.sin(t)])


def _footprint(ob) -> tuple[np.ndarray, float, float]:
    """(closed footprint (V, 2), z_min, z_max) of an obstacle."""
    if isinstance(ob, Sphere):
        return _circle_xy(ob.center_m[0], ob.center_m[1], ob.radius_m), ob.center_m[2] - ob.radius_m, \
            ob.center_m[2] + ob.radius_m
    if isinstance(ob, Cylinder):
        return _circle_xy(ob.center_m[0], ob.center_m[1], ob.radius_m), ob.z_min_m, ob.z_max_m
    if isinstance(ob, (Box, YawedBox, Prism)):
        fp = np.asarray(ob.footprint(), dtype=float)
        z0, z1 = ob.z_range_m
        return np.vstack([fp, fp[:1]]), z0, z1
    raise TypeError(f"unknown obstacle {ob!r}")  # pragma: no cover


def _draw_obstacle_3d(ax, ob, colour: str) -> None:
    if isinstance(ob, Sphere):
        u, v = np.meshgrid(np.linspace(0, 2 * math.pi, 24), np.linspace(0, math.pi, 12))
        c, r = ob.center_m, ob.radius_m
        ax.plot_wireframe(c[0] + r * np.cos(u) * np.sin(v), c[1] + r * np.sin(u) * np.sin(v),
                          c[2] + r * np.cos(v), color=colour, linewidth=0.4, alpha=0.6)
        return
    fp, z0, z1 = _footprint(ob)
    for z in (z0, z1):
        ax.plot(fp[:, 0], fp[:, 1], np.full(len(fp), z), color=colour, linewidth=0.8)
    step = max(1, len(fp) // 8) if isinstance(ob, Cylinder) else 1
    for x, y in fp[:-1:step]:
        ax.plot([x, x], [y, y], [z0, z1], color=colour, linewidth=0.8)


def _labels(waypoints) -> dict:
    """Waypoint numbers by place (rounded to 1 m): items at one place share a label, e.g. ``7,8``."""
    out: dict = {}
    for w in waypoints:
        out.setdefault((round(w.enu_m[0]), round(w.enu_m[1])), []).append(w.number)
    return out


def plot_plan(scenario, result, mission_plan, out_path, *, force: bool = False) -> Path:
    """Draw ``scenario``'s world, every stage of ``result`` and ``mission_plan``'s waypoints to ``out_path``.

    Parameters
    ----------
    scenario : Scenario
    result : PlanResult
        Its ``stages`` are drawn (also when planning failed; the title says so).
    mission_plan : MissionPlan or None
        Its kept waypoints are drawn as markers.
    out_path : path
        PNG (or any format matplotlib writes from its suffix); written
        atomically, and over an existing file only with ``force``.
    """
    out = Path(out_path)
    return write_file(out, figure_bytes(plan_figure(scenario, result, mission_plan), out), force=force)


def plan_figure(scenario, result, mission_plan):
    """The matplotlib ``Figure`` (Agg canvas) that :func:`plot_plan` writes."""
    from mbpf_uav.extras import require

    require("plot", "a picture")
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D
    from matplotlib.patches import Polygon as MplPolygon

    world = scenario.world
    fig = Figure(figsize=(15, 7), dpi=110)
    FigureCanvasAgg(fig)
    ax3 = fig.add_subplot(1, 2, 1, projection="3d")
    ax2 = fig.add_subplot(1, 2, 2)
    lo, hi = np.asarray(world.bounds.min_m, float), np.asarray(world.bounds.max_m, float)

    handles = []
    for ob in world.obstacles:
        colour = "#d32f2f" if ob.no_fly else "#616161"
        _draw_obstacle_3d(ax3, ob, colour)
        fp, z0, z1 = _footprint(ob)
        ax2.add_patch(MplPolygon(fp[:, :2], closed=True, facecolor=colour, alpha=0.35, edgecolor=colour,
                                 hatch="//" if ob.no_fly else None))
        c = fp[:-1].mean(axis=0)
        ax2.annotate(f"{z1 - z0:.0f} m", c, ha="center", va="center", fontsize=7, color="black")
    handles.append(Line2D([], [], color="#616161", linewidth=6, alpha=0.5, label="obstacle (label: height)"))
    if any(ob.no_fly for ob in world.obstacles):
        handles.append(Line2D([], [], color="#d32f2f", linewidth=6, alpha=0.5, label="no-fly obstacle"))

    # bounds
    rect = np.array([[lo[0], lo[1]], [hi[0], lo[1]], [hi[0], hi[1]], [lo[0], hi[1]], [lo[0], lo[1]]])
    ax2.plot(rect[:, 0], rect[:, 1], "k--", linewidth=1)
    for z in (lo[2], hi[2]):
        ax3.plot(rect[:, 0], rect[:, 1], np.full(5, z), "k--", linewidth=0.6, alpha=0.5)
    handles.append(Line2D([], [], color="k", linestyle="--", label="bounds"))

    stages = list(getattr(result, "stages", ()) or ())
    for k, stage in enumerate(stages):
        pts = np.asarray(stage.points, dtype=float)
        last = k == len(stages) - 1
        colour = "#1b5e20" if last and result.ok else _STAGE_COLOURS[k % len(_STAGE_COLOURS)]
        width = 2.4 if last else 1.1
        label = f"{stage.stage}: {stage.length_m:.1f} m, {len(pts)} pts" + ("" if stage.collision_free else " (collides)")
        ax3.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=colour, linewidth=width)
        ax2.plot(pts[:, 0], pts[:, 1], color=colour, linewidth=width)
        handles.append(Line2D([], [], color=colour, linewidth=width, label=label))

    if mission_plan is not None:
        wp = np.asarray(mission_plan.waypoints_enu, dtype=float)
        ax3.scatter(wp[:, 0], wp[:, 1], wp[:, 2], color="#e65100", s=30, depthshade=False, zorder=5)
        ax2.scatter(wp[:, 0], wp[:, 1], color="#e65100", s=30, zorder=5)
        for (x, y), numbers in _labels(mapscene.waypoints(mission_plan)).items():
            ax2.annotate(",".join(map(str, numbers)), (x, y), xytext=(4, 4), textcoords="offset points", fontsize=7,
                         color="#bf360c", fontweight="bold")
        handles.append(Line2D([], [], color="#e65100", marker="o", linestyle="", label=f"mission waypoints ({len(wp)}, "
                              f"{len(mission_plan.mission)} items, {mission_plan.autopilot}; QGC item numbers)"))
    fence = mapscene.fence_shapes(mission_plan)
    for f in fence:
        colour, style = ("#1565c0", "--") if f.inclusion else ("#b71c1c", ":")
        if f.polygon_m:
            ring = np.vstack([f.polygon_m, f.polygon_m[:1]])
        else:
            assert f.center_m is not None  # a fence shape is a polygon or a circle
            ring = _circle_xy(f.center_m[0], f.center_m[1], f.radius_m)
        ax2.plot(ring[:, 0], ring[:, 1], color=colour, linestyle=style, linewidth=1.6)
    if fence:
        handles.append(Line2D([], [], color="#1565c0", linestyle="--", label="fence: inclusion"))
        if any(not f.inclusion for f in fence):
            handles.append(Line2D([], [], color="#b71c1c", linestyle=":", label="fence: exclusion"))
    rally = mapscene.rally_points(scenario, mission_plan)
    if len(rally):
        ax3.scatter(rally[:, 0], rally[:, 1], rally[:, 2], marker="^", color="#6a1b9a", s=50, depthshade=False)
        ax2.scatter(rally[:, 0], rally[:, 1], marker="^", color="#6a1b9a", s=50, zorder=6)
        for i, p in enumerate(rally, start=1):
            ax2.annotate(f"R{i}", p[:2], xytext=(5, -9), textcoords="offset points", fontsize=7, color="#6a1b9a")
        handles.append(Line2D([], [], color="#6a1b9a", marker="^", linestyle="", label=f"rally points ({len(rally)})"))

    s, g = np.asarray(scenario.start_m, float), np.asarray(scenario.goal_m, float)
    for p, marker, colour, name in ((s, "^", "#2e7d32", "start"), (g, "*", "#c62828", "goal")):
        ax3.scatter([p[0]], [p[1]], [p[2]], marker=marker, color=colour, s=90, depthshade=False)
        ax2.scatter([p[0]], [p[1]], marker=marker, color=colour, s=90, zorder=6)
        handles.append(Line2D([], [], color=colour, marker=marker, linestyle="", markersize=9,
                              label=f"{name} {np.round(p, 1).tolist()}"))

    ax3.set_xlim(lo[0], hi[0])
    ax3.set_ylim(lo[1], hi[1])
    ax3.set_zlim(lo[2], hi[2])
    try:
        ax3.set_box_aspect(hi - lo)
    except (AttributeError, ValueError):  # pragma: no cover - very old matplotlib
        pass
    ax3.set_xlabel("east (m)")
    ax3.set_ylabel("north (m)")
    ax3.set_zlabel("up (m)")
    ax3.set_title("3D")
    ax2.set_xlim(lo[0], hi[0])
    ax2.set_ylim(lo[1], hi[1])
    ax2.set_aspect("equal")
    ax2.set_xlabel("east (m)")
    ax2.set_ylabel("north (m)")
    ax2.set_title("from above")
    ax2.grid(True, linewidth=0.3)
    ax2.legend(handles=handles, loc="upper left", bbox_to_anchor=(1.02, 1.0), fontsize=8, borderaxespad=0)
    status = "ok" if result.ok else f"FAILED: {result.status.value}"
    fig.suptitle(f"{scenario.name}: {status} (clearance {world.clearance_m:g} m)")
    fig.subplots_adjust(left=0.02, right=0.80, wspace=0.32)  # room for the 3D panel's up label
    return fig


def figure_bytes(fig, out: Path) -> bytes:
    """The picture, rendered in memory in the format of ``out``'s suffix (PNG by default)."""
    import io

    buf = io.BytesIO()
    fig.savefig(buf, format=out.suffix[1:].lower() or "png")
    return buf.getvalue()
