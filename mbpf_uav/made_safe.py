"""``--from MISSION.plan|.waypoints --world WORLD.yaml``: the glue ``plan``, ``export`` and ``upload`` share.

Reads both files (the mission with :func:`mbpf_uav.formats.read_mission_file`,
the world with :func:`mbpf_uav.scenario.load_world`), makes the mission safe
(:mod:`mbpf_uav.remission`, the core of it), and says what was done: a summary
for people and one JSON object. For ``upload`` it re-proves the result for the
vehicle found on the link (its autopilot and its own RTL altitude) before
anything is sent.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, replace
from pathlib import Path
from typing import Any

from mbpf_uav.errors import MbpfError

FROM_FORMATS = ("plan", "waypoints", "csv")  # what `export --from` writes (geojson and html need a planned path)


def check_usage(args: Any) -> str | None:
    """MISSION or ``--from FILE`` (not both, not neither), and ``--world`` only with ``--from``:
    what is wrong, checked when the command line is read (``cli``: one argparse-style line and
    exit 1, before any work); None when nothing is."""
    world = getattr(args, "world", None)
    source = getattr(args, "from_file", None)
    mission = getattr(args, "mission", None)
    if world and not source:
        return "--world WORLD needs --from MISSION.plan|MISSION.waypoints (the mission to make safe in that world)"
    if source and mission:
        return (f"give MISSION (a mission file to plan) or --from FILE (a ground station's mission), not both"
                f" (got {mission} and --from {source})")
    if not source and not mission:
        return "give MISSION (a mission file), or --from FILE.plan|FILE.waypoints [--world WORLD]"
    return None


@dataclass(frozen=True, kw_only=True)
class MadeSafe:
    """The files read and the mission made safe."""

    source: str
    world_path: str
    loaded: Any  # MissionLists: the operator's mission as read
    world: Any  # scenario.WorldFile
    safe: Any  # remission.SafeMission

    @property
    def lists(self):
        return self.safe.lists


def make_safe_files(from_file: str, world_path: str, *, autopilot: str | None = None) -> MadeSafe:
    """Read ``from_file`` and ``world_path`` and make the mission safe (errors name the file, key or seq)."""
    from mbpf_uav.formats import read_mission_file
    from mbpf_uav.remission import make_safe, mission_latlon
    from mbpf_uav.scenario import load_world

    loaded = read_mission_file(Path(from_file))
    world = load_world(world_path, span_latlon=mission_latlon(loaded))
    safe = make_safe(loaded, world, autopilot=autopilot)
    return MadeSafe(source=str(from_file), world_path=str(world_path), loaded=loaded, world=world, safe=safe)


def summary_lines(done: MadeSafe) -> list[str]:
    """What was kept, what was inserted, and the whole flight's verdict."""
    safe = done.safe
    n_in = len(done.loaded.mission)
    n_out = len(safe.lists.mission)
    kept = len(safe.legs) - len(safe.replanned)
    before = sum(g.length_m for g in safe.legs)
    lines = [f"{done.source} made safe in {done.world_path} ({safe.lists.autopilot or 'generic'}): "
             f"{n_in} items -> {n_out} items",
             f"legs: {kept} kept, {len(safe.replanned)} replanned (+{safe.waypoints_added} waypoints), "
             f"length {safe.length_added_m:+.1f} m ({before:.1f} m -> {before + safe.length_added_m:.1f} m)"]
    for g in safe.replanned:
        start = "the top of the climb" if g.from_seq is None else f"seq {g.from_seq}"
        lines.append(f"  {start} -> seq {g.to_seq}: {g.inserted} waypoint(s) inserted before seq {g.to_seq} "
                     f"(now seq {safe.new_seq[g.to_seq]}), {g.length_m:.1f} m -> {g.new_length_m:.1f} m")
    clear = safe.min_clearance_m
    how = f"exactly clear of every obstacle by {clear:.2f} m" if math.isfinite(clear) else "no obstacle near it"
    lines.append(f"status: ok - the whole flight (climb, legs, jumps, end action) {how} "
                 f"(clearance {done.world.world.clearance_m:g} m)")
    return lines


def summary_json(done: MadeSafe) -> dict[str, Any]:
    safe = done.safe
    clear = safe.min_clearance_m
    return {
        "status": "ok",
        "source": done.source,
        "world": done.world_path,
        "autopilot": safe.lists.autopilot,
        "items_in": len(done.loaded.mission),
        "items_out": len(safe.lists.mission),
        "legs_kept": len(safe.legs) - len(safe.replanned),
        "legs_replanned": len(safe.replanned),
        "waypoints_added": safe.waypoints_added,
        "length_added_m": round(safe.length_added_m, 3),
        "min_clearance_m": round(clear, 4) if math.isfinite(clear) else None,
        "legs": [{"from_seq": g.from_seq, "to_seq": g.to_seq, "new_to_seq": safe.new_seq[g.to_seq],
                  "inserted": g.inserted, "length_m": round(g.length_m, 3), "new_length_m": round(g.new_length_m, 3)}
                 for g in safe.legs],
        "warnings": list(done.loaded.warnings) + list(safe.warnings),
    }


def warn(done: MadeSafe) -> None:
    """Every warning (what a reader ignored, what the making safe assumed) on stderr."""
    import sys

    for w in (*done.loaded.warnings, *done.safe.warnings):
        print(f"mbpf-uav: warning: {w}", file=sys.stderr)


def export_texts(done: MadeSafe, formats: list[str]) -> dict[str, str]:
    """The files ``export --from --world`` writes, by format (``all``: plan, waypoints, csv)."""
    from mbpf_uav.formats import plan_text, waypoints_text
    from mbpf_uav.formats.csv import csv_text

    chosen = FROM_FORMATS if (not formats or "all" in formats) else tuple(formats)
    other = [f for f in chosen if f not in FROM_FORMATS]
    if other:
        raise MbpfError(f"export --from: -f {other[0]} needs a planned path (write it from a mission file); "
                        f"with --from: {', '.join(FROM_FORMATS)}")
    lists = done.safe.lists
    home = lists.home
    texts = {
        "plan": lambda: plan_text(mission=lists.mission, fence=lists.fence, rally=lists.rally,
                                  autopilot=lists.autopilot, home=home),
        "waypoints": lambda: waypoints_text(lists.mission, autopilot=lists.autopilot, home=home),
        "csv": lambda: csv_text(lists.mission, done.world.origin),
    }
    return {f: texts[f]() for f in chosen}


@dataclass(frozen=True, kw_only=True)
class PendingSafe:
    """A made-safe mission for ``upload``: proven again for the vehicle on the link before it is sent."""

    done: MadeSafe

    def for_vehicle(self, session: Any, payload: dict[str, Any], notes: list[str]):
        """The lists shaped for ``session``'s autopilot, their flight proven with its own RTL altitude.

        Raises UnsafePathError (exit 2, nothing sent) when that flight is not clear.
        """
        from mbpf_uav.autopilots import profile_for
        from mbpf_uav.mavlink import vehicle_checks as vc
        from mbpf_uav.remission import gate

        safe = self.done.safe
        lists = safe.lists
        autopilot = session.autopilot if profile_for(session.autopilot).known else lists.autopilot
        shaped = replace(lists, mission=lists.mission_for(autopilot), autopilot=autopilot) if autopilot else lists
        rtl_m = safe.rtl_alt_m
        if vc.ends_in_rtl(shaped.mission) or any(int(it.command) == 20 for it in shaped.mission):
            rtl_m, param = vc.vehicle_rtl_alt_m(session)
            payload["rtl"] = {"rtl_alt_m": round(rtl_m, 3), "param": param,
                              "file_rtl_alt_m": self.done.world.vehicle.rtl_alt_m, "source": "vehicle",
                              "checked": True}
            notes.append(vc.rtl_text(payload["rtl"]))
        try:
            gate(shaped, self.done.world, launch_xy=safe.launch_xy, rtl_alt_m=rtl_m)
        except MbpfError as exc:
            from mbpf_uav.errors import UnsafePathError

            raise UnsafePathError(f"for the {autopilot} vehicle on the link (RTL at {rtl_m:g} m): {exc}") from None
        return shaped
