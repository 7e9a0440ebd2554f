"""The ``make demo`` run: plan, export, fly in AUTO and in offboard, report.

The vehicle (``DemoOptions.vehicle``) is the built-in simulator (``sim``),
or a real autopilot SITL started from ``MBPF_SITL_TOOLS``
(:mod:`sitl_fixtures.real`): ArduCopter (``sitl``) or PX4 (``px4-sitl``); for
those the mission is planned for that autopilot whatever the mission file
says, and the tracks judged are the vehicle's own position reports.

Steps, each timed and announced on one line through ``say``:

1. plan the mission file (nothing is written when the planner refuses);
2. export ``.plan``, ``.waypoints``, ``.geojson``, ``.csv`` and a ``.png``
   into the output directory, all or nothing; files of a previous demo run
   (recorded with their SHA-256 in ``.mbpf-uav-demo.json``) are replaced, any
   other existing file only with ``force``;
3. start a simulated vehicle (``sitl_fixtures.SimVehicle``) on a free port
   of 127.0.0.1, home at the scenario's home, faster than real time (or the
   real SITL, on its instance's ports; stopped again on the way out, also
   on failure and Ctrl-C);
4. connect, upload the mission (and fence, rally), read everything back and
   verify it field by field;
5. arm and fly the mission in AUTO (ArduPilot) / MISSION (PX4) until the
   goal's MISSION_ITEM_REACHED, then let the end action (RTL/LAND) finish;
6. on a second, fresh vehicle, fly the same path in GUIDED /
   OFFBOARD (``fly_offboard``);
7. judge both flown tracks (the simulator's ground truth or the real
   vehicle's position reports, from the ground
   to the goal; the end action's return flight is the autopilot's own and
   is not judged): the exact smallest clearance, the largest distance from
   the planned path, and ``World.path_free`` with half the clearance.

Any failing step raises :class:`DemoFailed` naming the step; nothing here
prints except through ``say``.
"""

from __future__ import annotations

import math
import os
import subprocess
import time
from collections.abc import Callable
from contextlib import contextmanager
from dataclasses import dataclass, field, replace
from pathlib import Path
from typing import Any

import numpy as np

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import MbpfError

WALL_BUDGET_S = 120.0  # the "under 2 minutes on 2 cores"
VEHICLES = ("sim", "sitl", "px4-sitl")  # the built-in simulator, real ArduCopter SITL, real PX4 SITL
AUTOPILOT_OF_VEHICLE = {"sitl": "ardupilot", "px4-sitl": "px4"}
SITL_KIND = {"sitl": "arducopter", "px4-sitl": "px4"}  # sitl_fixtures.real's names
DEFAULT_SPEEDUP = {"sim": 10.0, "sitl": 5.0, "px4-sitl": 1.0}  # ArduCopter: 5 is comfortable on 2 cores
REAL_ARM_TIMEOUT_S = 90.0  # wall; ArduCopter SITL is armable after 25-40 s of its own clock
REAL_READY_TIMEOUT_S = 60.0
REAL_CONNECT_TRIES, REAL_CONNECT_PAUSE_S = 5, 0.5  # ArduCopter's TCP port re-listens after a probe
REAL_LINK_CHECK_S = 3.0  # wall; a real SITL heartbeats at 1 Hz of its clock
REAL_HEARTBEAT_TIMEOUT_S = 30.0  # PX4 needs a few seconds from start to its first heartbeat


def _mode(mode: str | None, step: str) -> str:
    """A flight mode of the autopilot's profile; every autopilot the demo flies has one."""
    if mode is None:
        raise DemoFailed(step, "this autopilot has no mode for it (the demo flies ArduPilot and PX4)")
    return mode


class DemoFailed(MbpfError):
    """One step of the demo failed; ``step`` names it."""

    def __init__(self, step: str, message: str, *, exit_code: int = 3, report: Any = None) -> None:
        super().__init__(f"step '{step}' failed: {message}")
        self.step = step
        self.exit_code = exit_code
        self.report = report  # the DemoReport, when the flights happened but a check failed


@dataclass(frozen=True, kw_only=True)
class DemoOptions:
    mission: str = "missions/case2.yaml"
    out: str = "out"
    vehicle: str = "sim"  # sim (built-in) | sitl (real ArduCopter) | px4-sitl (real PX4), from MBPF_SITL_TOOLS
    autopilot: str | None = None  # None: the mission file's vehicle.autopilot (sitl/px4-sitl: theirs)
    speedup: float = 10.0  # vehicle seconds per wall second (real PX4: PX4_SIM_SPEED_FACTOR)
    sitl_instance: int = 0  # real SITL instance (its ports; see sitl_fixtures.real)
    force: bool = False  # replace files in ``out`` that the demo did not write
    heartbeat_timeout_s: float = 10.0
    flight_timeout_margin_s: float = 30.0  # wall seconds on top of the expected flight
    end_timeout_s: float = 30.0  # wall seconds for the end action (RTL/LAND) to land

    def __post_init__(self) -> None:
        if not (self.speedup > 0 and math.isfinite(self.speedup)):
            raise ValueError(f"speedup must be > 0 (got {self.speedup})")
        if self.autopilot is not None and not profile_for(self.autopilot).known:
            raise ValueError(f"autopilot must be 'ardupilot' or 'px4' (got {self.autopilot!r})")
        if self.vehicle not in VEHICLES:
            raise ValueError(f"vehicle must be one of {', '.join(VEHICLES)} (got {self.vehicle!r})")
        wanted = AUTOPILOT_OF_VEHICLE.get(self.vehicle)
        if wanted and self.autopilot not in (None, wanted):
            raise ValueError(f"--vehicle {self.vehicle} is {wanted}: --autopilot {self.autopilot} does not fit")
        if not 0 <= self.sitl_instance <= 99:
            raise ValueError(f"sitl_instance must be 0..99 (got {self.sitl_instance})")

    @property
    def real(self) -> bool:
        return self.vehicle != "sim"


@dataclass(frozen=True, kw_only=True)
class FlightResult:
    """One flown track, judged against the world and the planned path."""

    mode: str  # "AUTO" / "MISSION" / "GUIDED" / "OFFBOARD"
    wall_s: float  # wall time of the flight step
    flight_time_s: float  # sim seconds from liftoff to the goal
    max_tracking_error_m: float  # largest distance from the track to the planned path
    min_clearance_m: float  # exact smallest distance from the track to any obstacle
    free: bool  # World.path_free(track, clearance_m = clearance / 2)
    samples: int  # track points judged
    end: str  # what the end action did
    end_min_clearance_m: float | None = None  # the end action's own flight after the goal (not judged)
    track_enu_m: np.ndarray = field(repr=False)  # (N, 3) judged track


@dataclass(frozen=True, kw_only=True)
class DemoReport:
    scenario: str
    autopilot: str
    vehicle: str  # what flew: "SimVehicle x10", "real ArduCopter SITL x5", ...
    tracks: str  # where the judged tracks come from
    clearance_m: float
    path_length_m: float
    path_points: int
    mission_items: int
    items_uploaded: int
    items_verified: int
    upload_s: float  # upload + read back + verify of the mission (wall)
    files: dict[str, Path]
    auto: FlightResult
    offboard: FlightResult
    step_s: dict[str, float]
    total_s: float

    @property
    def ok(self) -> bool:
        return self.auto.free and self.offboard.free and self.items_uploaded == self.items_verified

    def table(self) -> str:
        half = self.clearance_m / 2
        rows = [
            ("scenario", f"{self.scenario} ({self.autopilot})"),
            ("vehicle", self.vehicle),
            ("path length", f"{self.path_length_m:.1f} m ({self.path_points} points)"),
            ("mission items", f"{self.mission_items} uploaded {self.items_uploaded}, verified {self.items_verified}"),
            ("upload + verify", f"{self.upload_s * 1e3:.0f} ms (mission: upload, read back, compare)"),
        ]
        for f in (self.auto, self.offboard):
            rows += [
                (f"{f.mode} flight", f"{f.flight_time_s:.1f} s vehicle time, {f.wall_s:.1f} s wall; end: {f.end}"),
                (f"{f.mode} max tracking error", f"{f.max_tracking_error_m:.2f} m"),
                (f"{f.mode} min clearance", f"{f.min_clearance_m:.2f} m "
                 f"({'PASS' if f.free else 'FAIL'}: >= {half:g} m, {f.samples} track points)"),
            ]
        rows.append(("tracks judged", self.tracks))
        for f in (self.auto, self.offboard):
            if f.end_min_clearance_m is not None and f.end_min_clearance_m <= half:
                rows.append(("WARNING", f"after the goal, the {f.mode} end action ({f.end.split(',')[0]}) flew "
                                        f"{f.end_min_clearance_m:.2f} m from an obstacle: the autopilot returns "
                                        "in a straight line; the end action is not planned"))
        rows.append(("total wall time", f"{self.total_s:.1f} s (budget {WALL_BUDGET_S:.0f} s)"))
        width = max(len(k) for k, _ in rows)
        return "\n".join(f"  {k:<{width}}  {v}" for k, v in rows)


# ------------------------------------------------------------------------------ geometry


def track_enu(track_ned: Any) -> tuple[np.ndarray, np.ndarray]:
    """``(t_s, ENU (N, 3))`` from a ``(t, north, east, down)`` track relative to home."""
    a = np.asarray(track_ned, dtype=float).reshape(-1, 4)
    return a[:, 0], np.column_stack([a[:, 2], a[:, 1], -a[:, 3]])


def cut_at_goal(t_s: np.ndarray, enu: np.ndarray, goal: np.ndarray, until_s: float) -> tuple[np.ndarray, np.ndarray]:
    """The track up to ``until_s``, ending where it came closest to ``goal``."""
    keep = t_s <= until_s
    t, p = t_s[keep], enu[keep]
    if len(p) == 0:
        return t, p
    k = int(np.argmin(np.linalg.norm(p - goal, axis=1)))
    return t[: k + 1], p[: k + 1]


def from_liftoff(t_s: np.ndarray, enu: np.ndarray, airborne_m: float = 0.5) -> tuple[np.ndarray, np.ndarray]:
    """The track from liftoff on: after its last report at or below home's height before it
    first climbs past ``airborne_m``.

    A real vehicle on its pad reports a few millimetres around home's height,
    sometimes below the world's floor; those reports are the pad, not a flight.
    """
    up = np.flatnonzero(enu[:, 2] > airborne_m)
    if len(up) == 0:
        return t_s[:0], enu[:0]
    low = np.flatnonzero(enu[: up[0], 2] <= 0.0)
    k = int(low[-1]) + 1 if len(low) else 0
    return t_s[k:], enu[k:]


def dedupe(points: np.ndarray) -> np.ndarray:
    """Drop consecutive repeated points (a vehicle sitting still)."""
    if len(points) < 2:
        return points
    step = np.linalg.norm(np.diff(points, axis=0), axis=1)
    return points[np.concatenate([[True], step > 1e-9])]


def distance_to_polyline(points: np.ndarray, poly: np.ndarray, chunk: int = 2048) -> np.ndarray:
    """Distance (m) from each of ``points`` (N, 3) to the polyline ``poly`` (M, 3)."""
    a, b = poly[:-1], poly[1:]
    ab = b - a
    l2 = np.maximum(np.einsum("ij,ij->i", ab, ab), 1e-18)
    out = np.empty(len(points))
    for s in range(0, len(points), chunk):  # bounded memory: chunk x segments
        p = points[s:s + chunk]
        ap = p[:, None, :] - a[None]
        u = np.clip(np.einsum("nij,ij->ni", ap, ab) / l2, 0.0, 1.0)
        d = np.linalg.norm(ap - u[..., None] * ab[None], axis=2)
        out[s:s + chunk] = d.min(axis=1)
    return out


def judge(mode: str, world, reference: np.ndarray, t_s: np.ndarray, enu: np.ndarray, *,
          wall_s: float, end: str) -> FlightResult:
    """Clearance, tracking error and the half-clearance check of one track."""
    pts = dedupe(enu)
    if len(pts) < 2:
        raise DemoFailed(mode.lower(), "the vehicle did not move (empty track)")
    moving = np.flatnonzero(enu[:, 2] > 0.2)
    liftoff = t_s[moving[0]] if len(moving) else t_s[0]
    return FlightResult(
        mode=mode, wall_s=wall_s, flight_time_s=float(t_s[-1] - liftoff),
        max_tracking_error_m=float(distance_to_polyline(pts, reference).max()),
        min_clearance_m=float(world.path_min_clearance(pts)),
        free=bool(world.path_free(pts, clearance_m=world.clearance_m / 2)),
        samples=len(pts), end=end, track_enu_m=pts,
    )  # fmt: skip


# ------------------------------------------------------------------------------ steps


class _Clock:
    def __init__(self, say: Callable[[str], None]) -> None:
        self.say = say
        self.t0 = time.monotonic()
        self.steps: dict[str, float] = {}

    def done(self, step: str, started: float, text: str) -> None:
        dt = time.monotonic() - started
        self.steps[step] = dt
        self.say(f"[{time.monotonic() - self.t0:6.1f} s] {step:<9} {text} ({dt:.2f} s)")


def _step(step: str, exit_code: int = 3):
    """Turn any MbpfError inside the step into DemoFailed naming it."""

    class _Guard:
        def __enter__(self):
            return self

        def __exit__(self, kind, exc, tb):
            if exc is None or isinstance(exc, DemoFailed) or not isinstance(exc, (MbpfError, OSError)):
                return False
            raise DemoFailed(step, f"{type(exc).__name__}: {exc}",
                             exit_code=getattr(exc, "exit_code", exit_code) if isinstance(exc, MbpfError)
                             else exit_code) from exc

    return _Guard()


DEMO_MANIFEST = ".mbpf-uav-demo.json"  # in OUT: the files the demo wrote there, with their SHA-256


def _sha256(path: Path) -> str | None:
    import hashlib

    try:
        return hashlib.sha256(path.read_bytes()).hexdigest()
    except OSError:
        return None


def _demo_owned(out_dir: Path) -> dict[str, str]:
    """name -> SHA-256 of each file a previous demo run wrote into ``out_dir``."""
    import json

    from mbpf_uav.errors import FormatError

    path = out_dir / DEMO_MANIFEST
    if not os.path.lexists(path):
        return {}
    try:
        data = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        data = None
    if not isinstance(data, dict) or path.is_symlink():
        raise FormatError(f"{path}: not a record the demo wrote; move it away (the demo keeps its"
                          " list of files there)")
    return {str(k): str(v) for k, v in data.items()}


def export_files(scenario, result, plan, out_dir: Path, *, force: bool = False) -> dict[str, Path]:
    """Write every format and the picture into ``out_dir``, all or nothing.

    A file that exists is replaced only with ``force``, or when it is one a
    previous demo run wrote there and nobody changed since (its SHA-256 is in
    ``out_dir/.mbpf-uav-demo.json``): a user's own ``case2.plan`` is never lost.
    """
    import hashlib
    import json

    from mbpf_uav.errors import FormatError
    from mbpf_uav.files import check_target, file_stem, write_file, write_files
    from mbpf_uav.formats.csv import csv_text
    from mbpf_uav.formats.geojson import geojson_text
    from mbpf_uav.formats.qgc_plan import mission_plan_text
    from mbpf_uav.formats.wpl import waypoints_text
    from mbpf_uav.plot import figure_bytes, plan_figure

    stem = file_stem(scenario.name, f"{scenario.source}: name")
    files = {k: out_dir / f"{stem}.{k}" for k in ("plan", "waypoints", "geojson", "csv", "png")}
    if out_dir.exists() and not out_dir.is_dir():
        raise FormatError(f"{out_dir}: not a directory")
    owned = _demo_owned(out_dir)
    for target in files.values() if out_dir.is_dir() else ():  # a new directory holds nothing yet
        mine = owned.get(target.name) is not None and owned.get(target.name) == _sha256(target)
        check_target(target, force=force or (mine and not target.is_symlink()))
    contents = {
        files["plan"]: mission_plan_text(plan).encode(),
        files["waypoints"]: waypoints_text(plan.mission, autopilot=plan.autopilot, home=plan.origin).encode(),
        files["geojson"]: geojson_text(plan, result.final.points, scenario.world).encode(),
        files["csv"]: csv_text(plan.mission, plan.origin).encode(),
        files["png"]: figure_bytes(plan_figure(scenario, result, plan), files["png"]),
    }
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise FormatError(f"{out_dir}: cannot create the directory ({exc.strerror or exc})") from None
    write_files(contents, force=True)  # every target was checked above
    owned.update({p.name: hashlib.sha256(data).hexdigest() for p, data in contents.items()})
    write_file(out_dir / DEMO_MANIFEST, json.dumps(owned, indent=1, sort_keys=True) + "\n", force=True)
    return files


def _sim(autopilot: str, origin, speedup: float):
    from sitl_fixtures import SimVehicle

    return SimVehicle(autopilot, port=0, speedup=speedup,
                      home=(origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)).start()


class _SimHandle:
    """The built-in simulated vehicle: its clock and its ground-truth track."""

    real = False
    tracks = "simulator ground truth, from the ground at home to the goal"

    def __init__(self, sim, autopilot: str, speedup: float) -> None:
        self.sim = sim
        self.url = f"udpout:127.0.0.1:{sim.port}"
        self.label = f"{autopilot} SimVehicle x{speedup:g} on 127.0.0.1:{sim.port}"

    def now_s(self, _tel) -> float:
        return self.sim.sim_time_s

    def track_ned(self, _tel) -> Any:
        return self.sim.track

    def stop(self) -> None:
        self.sim.stop()


class _RealHandle:
    """A real SITL we started: its own clock (time_boot_ms) and its position reports as the track."""

    real = True
    tracks = ("the vehicle's own position reports (LOCAL_POSITION_NED, relative to HOME_POSITION), "
              "from liftoff at home to the goal")

    def __init__(self, sitl) -> None:
        self.sitl = sitl
        self.url = sitl.connect if sitl.kind == "arducopter" else sitl.api_connect
        name = "ArduCopter" if sitl.kind == "arducopter" else "PX4"
        pace = f"x{sitl.speedup:g}" if sitl.speedup != 1.0 else "real time"
        self.label = f"real {name} SITL instance {sitl.instance} ({pace}) on {self.url}"

    def now_s(self, tel) -> float:
        p = tel.position
        if p is not None and p.boot_s is not None:
            return p.boot_s
        return time.monotonic() * self.sitl.speedup

    def track_ned(self, tel) -> np.ndarray:
        """``(t_s, north, east, down)`` relative to home, on the vehicle's clock."""
        home = np.array(tel.home_ned_m) if tel.home_ned_m is not None else np.zeros(3)
        rows = [(s.boot_s if s.boot_s is not None else s.received_s * self.sitl.speedup,
                 s.north_m - home[0], s.east_m - home[1], s.down_m - home[2]) for s in tel.positions]
        return np.array(rows, dtype=float).reshape(-1, 4)

    def stop(self) -> None:
        self.sitl.stop()


def _start_real(vehicle: str, origin, options, run_dir: Path):
    """Start the real SITL ``vehicle`` names; DemoFailed (exit 1) when it is not there."""
    from sitl_fixtures import real

    kind = SITL_KIND[vehicle]
    why = real.missing_reason(kind)
    if why:
        raise DemoFailed("sitl", f"{why} (--vehicle {vehicle} needs the real SITL)", exit_code=1)
    home = (origin.lat_deg, origin.lon_deg, origin.alt_amsl_m)
    try:
        if kind == "arducopter":
            sitl = real.start_arducopter(run_dir, home=home, speedup=options.speedup, instance=options.sitl_instance)
        else:
            sitl = real.start_px4(run_dir, home=home, instance=options.sitl_instance, speedup=options.speedup)
    except (real.SitlError, OSError, subprocess.SubprocessError) as exc:
        raise DemoFailed("sitl", f"{kind} instance {options.sitl_instance}: {exc}") from None
    return _RealHandle(sitl)


def _connect(handle, options):
    """Connect to the vehicle.

    A real ArduCopter's TCP port may reset the connection that follows its
    start-up probe (seen: "Connection reset by peer", sometimes only after the
    first heartbeat), so on a real SITL the link must also carry a second,
    fresh heartbeat within :data:`REAL_LINK_CHECK_S`; otherwise it is opened
    again (:data:`REAL_CONNECT_TRIES` tries, :data:`REAL_CONNECT_PAUSE_S` apart).
    """
    from mbpf_uav.errors import ConnectError
    from mbpf_uav.mavlink import control as C
    from mbpf_uav.mavlink.link import connect

    timeout_s = REAL_HEARTBEAT_TIMEOUT_S if handle.real else options.heartbeat_timeout_s
    tries = REAL_CONNECT_TRIES if handle.real else 1
    why = ""
    for attempt in range(tries):
        if attempt:
            time.sleep(REAL_CONNECT_PAUSE_S)  # bounded: tries x pause
        try:
            link = connect(handle.url, heartbeat_timeout_s=timeout_s)
        except (ConnectError, ConnectionError) as exc:
            why = str(exc)
            continue
        if not handle.real:
            return link
        tel = C.Telemetry(link)
        t0 = time.monotonic()
        try:
            if tel.pump_until(lambda: tel.last_heartbeat_s is not None and tel.last_heartbeat_s > t0,  # noqa: B023
                              REAL_LINK_CHECK_S):
                return link
        except (ConnectionError, OSError) as exc:
            why = f"the link dropped: {exc}"
        else:
            why = f"no heartbeat for {REAL_LINK_CHECK_S:g} s after connecting"
        link.close()
    raise DemoFailed("connect", f"{handle.url}: {why}")


@contextmanager
def _vehicle(autopilot: str, origin, options, say: Callable[[str], None] = lambda _line: None):
    """A fresh vehicle (simulated, or a real SITL we start) and a link to it.

    Both are closed on the way out, also on failure and Ctrl-C: a real SITL is
    stopped and its run directory (log, parameters) removed; when a step
    failed, the directory is kept and named.
    """
    import shutil
    import tempfile

    run_dir = None
    if options.real:
        run_dir = Path(tempfile.mkdtemp(prefix=f"mbpf-uav-demo-{options.vehicle}-"))
        handle = _start_real(options.vehicle, origin, options, run_dir)
    else:
        with _step("sim"):
            handle = _SimHandle(_sim(autopilot, origin, options.speedup), autopilot, options.speedup)
    ok = False
    try:
        with _step("connect"):
            link = _connect(handle, options)
        try:
            yield handle, link
            ok = True
        finally:
            link.close()
    finally:
        handle.stop()
        if run_dir is not None:
            if ok or not any(run_dir.iterdir()):
                shutil.rmtree(run_dir, ignore_errors=True)
            else:
                say(f"the SITL's log and files are kept in {run_dir}")


def _upload_verify(link, plan) -> tuple[int, int, float, list[str]]:
    """Upload mission (+fence, rally), read back, verify (:func:`~mbpf_uav.mavlink.session.deliver`).

    Returns (uploaded, verified, mission s, notes).
    """
    from mbpf_uav.mavlink.session import TYPE_NAMES, deliver, pymavlink_session

    report = deliver(pymavlink_session(link), plan.lists)  # a failure: DemoFailed("upload") by _step
    mission = report.transfers[0]
    notes = [f"{t.count} {TYPE_NAMES[t.mission_type]}" for t in report.transfers[1:]]
    return mission.count, mission.count, mission.elapsed_s, notes


def _fly_auto(link, vehicle, plan, timeout_s: float, end_timeout_s: float, *,
              ready_timeout_s: float = 30.0, arm_timeout_s: float = 30.0):
    """Arm, start the mission, wait for the goal.

    Returns (the vehicle's clock at the goal, end text, the Telemetry that
    recorded every position report of the flight).
    """
    from mbpf_uav.items import Cmd
    from mbpf_uav.mavlink import control as C

    items = plan.mission
    goal_seq = max(it.seq for it in items if it.command == Cmd.NAV_WAYPOINT)
    last = items[-1]
    tel = C.Telemetry(link)
    tel.last_heartbeat_s = time.monotonic()
    C.wait_ready(tel, timeout_s=ready_timeout_s)
    tel.recording = True
    reached: list[int] = []
    prof = profile_for(link.autopilot)
    if prof.mission_start == "command":
        C.set_mode(tel, _mode(prof.offboard_mode, "auto"))
        C.arm(tel, timeout_s=arm_timeout_s)
        C.request_streams(tel)  # ArduCopter sets home where it armed: ask HOME_POSITION again
        result = C.command_long(tel, C.MAV_CMD_MISSION_START, (0, 0), what="mission start")
        if result != 0:
            raise DemoFailed("auto", f"mission start refused ({C.ACK_NAMES.get(result, result)}){C._said(tel)}")  # noqa: SLF001
        want = prof.mission_mode
        C.request_heartbeat(tel)
        if not tel.pump_until(lambda: tel.mode_name == want, 5.0):
            raise DemoFailed("auto", f"mission started, but the vehicle is in {tel.mode_name}")
    else:
        # MISSION first, then arm, as a ground station's "start mission" does: armed first and
        # then switched, the real PX4 has climbed to the takeoff height and said "No valid
        # mission available, loitering" (seen once in three runs)
        want = _mode(prof.mission_mode, "auto")
        C.set_mode(tel, want)
        C.arm(tel, timeout_s=arm_timeout_s)
        C.request_streams(tel)
    deadline = time.monotonic() + timeout_s
    t_goal: float | None = None
    while time.monotonic() < deadline:  # bounded by the deadline; each pump waits <= 0.1 s
        msg = tel.pump(0.1)
        kind = msg.get_type() if msg is not None else ""
        seq = int(msg.seq) if msg is not None and kind in ("MISSION_ITEM_REACHED", "MISSION_CURRENT") else -1
        if kind == "MISSION_ITEM_REACHED":
            reached.append(seq)
        # the goal's REACHED, or (should that one datagram be lost) MISSION_CURRENT past the goal
        if (kind == "MISSION_ITEM_REACHED" and seq == goal_seq) or (
                kind == "MISSION_CURRENT" and seq > goal_seq):
            t_goal = vehicle.now_s(tel)
            break
        if tel.heartbeat_age_s() > 3.0:
            raise DemoFailed("auto", f"no heartbeat for {tel.heartbeat_age_s():.1f} s")
        if tel.mode_name not in (want, "?"):
            raise DemoFailed("auto", f"the vehicle left {want} (now {tel.mode_name}){C._said(tel)}")  # noqa: SLF001
    if t_goal is None:
        raise DemoFailed("auto", f"goal (item {goal_seq}) not reached within {timeout_s:.0f} s "
                                 f"(reached {reached[-5:]}){C._said(tel)}")  # noqa: SLF001
    end = "goal reached"
    if last.command in (Cmd.NAV_RETURN_TO_LAUNCH, Cmd.NAV_LAND):
        what = "RTL" if last.command == Cmd.NAV_RETURN_TO_LAUNCH else "LAND"
        t = time.monotonic()
        if tel.pump_until(lambda: not tel.armed, end_timeout_s):
            end = f"{what}, landed and disarmed {time.monotonic() - t:.1f} s later"
        else:
            raise DemoFailed("auto", f"{what} did not land within {end_timeout_s:g} s (mode {tel.mode_name})")
    return t_goal, end, tel


def run_demo(options: DemoOptions, say: Callable[[str], None] = lambda _line: None) -> DemoReport:
    """Run every step; returns the report or raises :class:`DemoFailed` naming the failed step."""
    from mbpf_uav.mavlink.offboard import OffboardOptions, fly_offboard
    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario
    from mbpf_uav.trajectory import limits_from_vehicle, offboard_options, trajectory_from_path

    clock = _Clock(say)
    if options.real:  # before anything is written
        from sitl_fixtures.real import missing_reason

        why = missing_reason(SITL_KIND[options.vehicle])
        if why:
            raise DemoFailed("sitl", f"{why} (--vehicle {options.vehicle} needs the real SITL)", exit_code=1)

    # 1. plan
    t = time.monotonic()
    with _step("plan", 1):
        scenario = load_scenario(options.mission)
        wanted = options.autopilot or AUTOPILOT_OF_VEHICLE.get(options.vehicle)  # a real SITL is what it is
        if wanted and wanted != scenario.vehicle.autopilot:
            scenario = replace(scenario, vehicle=replace(scenario.vehicle, autopilot=wanted))
        result = plan_scenario(scenario)
        if not result.ok:
            raise DemoFailed("plan", f"no safe path for {scenario.source} ({result.status.value}): "
                                     f"{result.message}; nothing written", exit_code=2)
        path = result.final
        plan = mission_for_scenario(scenario, path)
    world = scenario.world
    autopilot = plan.autopilot
    clock.done("plan", t, f"{scenario.source}: {path.length_m:.1f} m, {len(path.points)} points -> "
                          f"{len(plan.mission)} mission items ({autopilot})")

    # 2. export
    t = time.monotonic()
    with _step("export", 1):
        files = export_files(scenario, result, plan, Path(options.out), force=options.force)
    clock.done("export", t, f"{len(files)} files in {options.out}/: "
                            + ", ".join(p.suffix[1:] for p in files.values()))

    limits = limits_from_vehicle(scenario.vehicle)
    with _step("plan", 1):
        traj = trajectory_from_path(path.points, limits, world=world, yaw="path", options=offboard_options())
    goal = np.asarray(path.points[-1], dtype=float)
    reference = np.vstack([[0.0, 0.0, 0.0], path.points])  # from the ground at home
    expected_s = max(traj.duration_s, path.length_m / scenario.vehicle.cruise_speed_m_s)
    flight_timeout_s = 3.0 * expected_s / options.speedup + options.flight_timeout_margin_s
    real = options.real
    start_step = "sitl" if real else "sim"
    ready_s, arm_s = (REAL_READY_TIMEOUT_S, REAL_ARM_TIMEOUT_S) if real else (30.0, 30.0)
    # a real ArduCopter lands at 0.5 m/s on its own clock
    end_timeout_s = options.end_timeout_s + (120.0 / options.speedup if real else 0.0)
    # 3-5. a fresh vehicle, upload + verify, AUTO
    t = time.monotonic()
    with _vehicle(autopilot, scenario.origin, options, say) as (veh, link):
        clock.done(start_step, t, f"{veh.label}, connected")
        if link.autopilot != autopilot:
            raise DemoFailed("connect", f"the vehicle is {link.autopilot}, the mission is for {autopilot}")
        t = time.monotonic()
        with _step("upload"):
            uploaded, verified, upload_s, notes = _upload_verify(link, plan)
        extra = f" (+ {', '.join(notes)})" if notes else ""
        clock.done("upload", t, f"{uploaded} items uploaded, {verified} read back and verified{extra}")
        t = time.monotonic()
        with _step("auto"):
            t_goal, end, tel = _fly_auto(link, veh, plan, flight_timeout_s, end_timeout_s,
                                         ready_timeout_s=ready_s, arm_timeout_s=arm_s)
        t_all, enu_all = track_enu(veh.track_ned(tel))
        if real:
            t_all, enu_all = from_liftoff(t_all, enu_all)
        ts, enu = cut_at_goal(t_all, enu_all, goal, t_goal)
        after = dedupe(enu_all[len(ts) - 1:])
        end_clear = float(world.path_min_clearance(after)) if len(after) >= 2 else None
        mode = _mode(profile_for(autopilot).mission_mode, "auto")
        auto = replace(judge(mode, world, reference, ts, enu, wall_s=time.monotonic() - t, end=end),
                       end_min_clearance_m=end_clear)
        clock.done("auto", t, f"{mode}: goal after {auto.flight_time_s:.1f} s vehicle time; {end}")

    # 6. offboard on a fresh vehicle
    t = time.monotonic()
    with _vehicle(autopilot, scenario.origin, options, say) as (veh, link):
        if real:
            clock.done(start_step, t, f"{veh.label}, connected")
            t = time.monotonic()
            opts = OffboardOptions(time_scale=options.speedup, end=scenario.vehicle.end,
                                   ready_timeout_s=ready_s, arm_timeout_s=arm_s)
        else:
            opts = OffboardOptions(time_scale=options.speedup, end=scenario.vehicle.end)
        with _step("offboard"):
            rep = fly_offboard(link, traj, opts, world=world)
        if not rep.ok:
            raise DemoFailed("offboard", f"{rep.outcome.value}: {rep.message}; {rep.action}")
        if real:  # the report's track: wall seconds since the start, on the vehicle's pace
            track = np.array(rep.track_ned_m, dtype=float).reshape(-1, 4) * [options.speedup, 1, 1, 1]
            ts, enu = cut_at_goal(*from_liftoff(*track_enu(track)), goal, math.inf)
        else:
            ts, enu = cut_at_goal(*track_enu(veh.track_ned(None)), goal, veh.now_s(None))
        mode = _mode(profile_for(autopilot).offboard_mode, "offboard")
        off = judge(mode, world, reference, ts, enu, wall_s=time.monotonic() - t, end=rep.action)
        clock.done("offboard", t, f"{mode}: {traj.duration_s:.1f} s trajectory, goal after "
                                  f"{off.flight_time_s:.1f} s vehicle time; off-path max "
                                  f"{rep.max_tracking_error_m:.2f} m, setpoint lag max "
                                  f"{rep.max_setpoint_error_m:.2f} m; {rep.action}")
        vehicle_label = veh.label.split(" on ")[0]
        tracks = veh.tracks

    # 7. judge
    t = time.monotonic()
    report = DemoReport(
        scenario=scenario.name, autopilot=autopilot, vehicle=vehicle_label, tracks=tracks,
        clearance_m=world.clearance_m,
        path_length_m=float(path.length_m), path_points=len(path.points), mission_items=len(plan.mission),
        items_uploaded=uploaded, items_verified=verified, upload_s=upload_s, files=files,
        auto=auto, offboard=off, step_s=clock.steps, total_s=time.monotonic() - clock.t0,
    )  # fmt: skip
    verdict = ", ".join(f"{f.mode} {f.min_clearance_m:.2f} m {'PASS' if f.free else 'FAIL'}"
                        for f in (auto, off))
    clock.done("check", t, f"clearance >= {world.clearance_m / 2:g} m: {verdict}")
    report = replace(report, total_s=time.monotonic() - clock.t0)
    if uploaded != verified:
        raise DemoFailed("upload", f"{uploaded} items uploaded but {verified} read back", report=report)
    for f in (auto, off):
        if not f.free:
            out = f.track_enu_m[~world.bounds.contains(f.track_enu_m)]
            where = (f"leaves the bounds at E {out[0][0]:.2f} N {out[0][1]:.2f} up {out[0][2]:.2f} m"
                     if len(out) else "is not free")
            raise DemoFailed("check", f"the {f.mode} track comes within {f.min_clearance_m:.2f} m of an obstacle "
                                      f"(needs > {world.clearance_m / 2:g} m); it {where}", report=report)
    return report
