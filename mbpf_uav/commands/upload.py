"""``mbpf-uav upload``: plan (or load) a mission, upload mission/fence/rally, read back, verify.

Parse, call, print: the delivery itself (backends, read-back, what the vehicle
holds after a failure) is :mod:`mbpf_uav.mavlink.session`; the link options are
:mod:`mbpf_uav.link_options`. Also home of the progress bar and the
output helpers that ``download`` and ``clear`` share.
"""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING, Any

from mbpf_uav.argtypes import positive_float
from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import EXIT_INTERRUPTED, MbpfError, MissionCancelled
from mbpf_uav.items import MissionLists
from mbpf_uav.link_options import add_link_options, open_session

if TYPE_CHECKING:
    from mbpf_uav.mavlink.session import Transfer

TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}
FENCE_UNREAD = "the fence parameters were not read (Ctrl-C): check that the fence is enabled before flying"

EXIT_CODES_HELP = """exit codes:
  0    done (uploaded and verified / downloaded / cleared)
  1    bad input: mission file, exported file, connection string
  2    the planned path failed the safety gate (nothing was sent)
  3    link or transfer failed: no heartbeat, rejected, timed out, read-back differs
  130  cancelled with Ctrl-C (the vehicle was told; what it holds is reported)"""


class ProgressBar:
    """A tqdm bar on a terminal; nothing when quiet or not a TTY."""

    def __init__(self, *, enabled: bool) -> None:
        self.enabled = enabled and sys.stderr.isatty()
        self._bar: Any = None

    def callback(self, desc: str) -> Callable[[int, int], None] | None:
        if not self.enabled:
            return None
        from tqdm import tqdm

        self.close()
        state: dict[str, Any] = {}

        def update(done: int, total: int) -> None:
            if "bar" not in state:
                state["bar"] = self._bar = tqdm(total=total, desc=desc, unit="item", leave=False,
                                                file=sys.stderr)
            bar = state["bar"]
            bar.update(max(done - bar.n, 0))

        return update

    def close(self) -> None:
        if self._bar is not None:
            self._bar.close()
            self._bar = None


def notice(bar: ProgressBar) -> Callable[[str], None]:
    """Say a slow step on a terminal (the bar closed first); nothing when stderr is not one."""
    def say(message: str) -> None:
        bar.close()
        if sys.stderr.isatty():
            print(f"mbpf-uav: {message}", file=sys.stderr, flush=True)

    return say


@dataclass(frozen=True, kw_only=True)
class PendingRtl:
    """A planned mission ending in RTL: built once the vehicle's RTL altitude is known
    (:func:`mbpf_uav.mavlink.vehicle_checks.check_rtl`)."""

    scenario: Any
    path: Any


def load_lists(args: argparse.Namespace) -> MissionLists | PendingRtl | Any:
    """The lists to upload: an exported file (--from), made safe in --world, or the planned mission file."""

    if args.from_file and getattr(args, "world", None):  # proven again for the vehicle found (PendingSafe)
        from mbpf_uav.made_safe import PendingSafe, make_safe_files, warn

        done = make_safe_files(args.from_file, args.world)
        warn(done)
        return PendingSafe(done=done)
    if args.from_file:
        from mbpf_uav.formats import read_mission_file

        loaded = read_mission_file(Path(args.from_file))
        for warning in loaded.warnings:  # what the reader ignored, e.g. a QGC 3 geofence
            print(f"mbpf-uav: warning: {warning}", file=sys.stderr)
        body = profile_for(loaded.autopilot).body(loaded.mission)
        if not body:
            from mbpf_uav.errors import FormatError

            only = " (only its home)" if loaded.mission else ""
            raise FormatError(f"{args.from_file}: no mission items{only}: uploading it would wipe the"
                              " vehicle's mission; nothing was sent")
        return loaded
    if not args.mission:
        raise MbpfError("give a mission file, or --from FILE.plan|FILE.waypoints")
    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.planner.spacetime import plan_ignoring_moving
    from mbpf_uav.scenario import load_scenario

    scenario = load_scenario(Path(args.mission))
    planner = plan_scenario
    if scenario.moving:
        refuse_moving(scenario, args.mission, getattr(args, "ignore_moving", False), what="upload",
                      nothing="nothing was sent")
        planner = plan_ignoring_moving  # round the static obstacles; messages in the file's numbering
    if scenario.vehicle.end == "rtl":
        # The path does not depend on the end action; the RTL leg is proved once the vehicle's
        # own RTL altitude is known (mavlink.vehicle_checks.check_rtl), so plan it as if it ended in a hold.
        from dataclasses import replace

        held = replace(scenario, vehicle=replace(scenario.vehicle, end="loiter"))
        result = planner(held)
        plan = mission_for_scenario(held, result.final)  # UnsafePathError (exit 2) when not ok
        return PendingRtl(scenario=scenario, path=result.final)
    result = planner(scenario)
    plan = mission_for_scenario(scenario, result.final)  # UnsafePathError (exit 2) when not ok
    return plan.lists


def refuse_moving(scenario, mission: str, ignore: bool, *, what: str, nothing: str) -> None:
    """Unless ``ignore`` (``--ignore-moving``): a mission has no timing, so one with moving obstacles is refused."""
    if ignore:
        return
    from mbpf_uav.errors import ScenarioError

    raise ScenarioError(
        f"{mission}: obstacles[{scenario.moving[0].index}] moves, and a mission has no timing: the vehicle would "
        f"fly it whenever it gets there; fly it with `mbpf-uav offboard` (timed), or give --ignore-moving to "
        f"{what} the path planned round the static obstacles only; {nothing}")


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "upload", help="upload mission (+fence, rally), read back and verify",
        description="Plan MISSION (or take --from FILE), upload mission, fence and rally,"
                    " read everything back and verify it field by field.",
        epilog=EXIT_CODES_HELP)
    p.add_argument("mission", nargs="?", metavar="MISSION", help="scenario file to plan")
    p.add_argument("--from", dest="from_file", metavar="FILE",
                   help="upload an exported .plan or .waypoints instead of planning (unchanged, or made safe "
                        "with --world)")
    p.add_argument("--world", metavar="WORLD",
                   help="with --from: make the file's mission safe in this mission file's world first (blocked "
                        "legs planned round its obstacles, every other item kept)")
    p.add_argument("--ignore-moving", action="store_true",
                   help="with moving obstacles in MISSION: upload the path planned round the static ones only "
                        "(a mission has no timing, so it cannot keep clear of obstacles that move)")
    p.add_argument("--max-home-distance", type=positive_float, default=5.0, metavar="KM",
                   help="refuse to upload when the mission's home is farther than this from the vehicle's own"
                        " home (HOME_POSITION)")
    p.add_argument("--force", action="store_true",
                   help="upload even when the mission's home is farther than --max-home-distance from the"
                        " vehicle's (with a warning)")
    add_link_options(p)
    from mbpf_uav.made_safe import check_usage

    p.set_defaults(run=run, check_usage=check_usage)  # MISSION / --from / --world, when the line is read


def emit(args: argparse.Namespace, payload: dict[str, Any], human: str) -> None:
    if args.json:
        print(json.dumps(payload, sort_keys=True))
    elif not args.quiet and human:
        print(human)


def run(args: argparse.Namespace) -> int:
    from mbpf_uav.mavlink.session import DeliveryReport, deliver

    planned = load_lists(args)
    bar = ProgressBar(enabled=not (args.quiet or args.json))
    payload: dict[str, Any] = {"command": "upload", "connect": args.connect, "backend": args.backend}
    notes: list[str] = []
    report = None
    done: list[Transfer] = []  # each list's Transfer, as deliver finishes it
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            payload["home_check"] = _check_home(args, session, planned)
            lists = _with_vehicle_rtl(session, planned, payload, notes)
            report = deliver(session, lists, progress=bar.callback, on_event=notice(bar), transfers=done)
            fence_to_check = bool(lists.fence) and profile_for(session.autopilot).fence_needs_enable
            if fence_to_check:
                payload["fence_check"] = {"enforced": None, "warning": FENCE_UNREAD}  # until they are read
            bar.close()
            if fence_to_check:
                from mbpf_uav.mavlink.vehicle_checks import check_fence, fence_text

                payload["fence_check"] = check_fence(session)
                notes.append(fence_text(payload["fence_check"]))
        return _report_done(args, payload, report, notes)
    except KeyboardInterrupt:
        if report is None and done:  # as deliver returned, every list verified: its report did not reach us
            report = DeliveryReport(autopilot=str(payload.get("autopilot")), transfers=tuple(done))
        if report is None:  # before anything was sent (deliver turns its own Ctrl-C into MissionCancelled)
            raise
        bar.close()
        return _interrupted_after(args, payload, report)
    except MbpfError as exc:
        bar.close()
        delivery = getattr(exc, "delivery", None)
        if delivery is not None and delivery.holdings is not None:
            payload["vehicle_holds"] = dict(delivery.holdings)
        payload.update(ok=False, error=f"{type(exc).__name__}: {exc}",
                       transfers=[t.as_json() for t in (delivery.transfers if delivery else ())])
        for line in delivery.lines() if delivery else ():
            print(f"mbpf-uav: {line}", file=sys.stderr)
        if args.json:
            print(json.dumps(payload, sort_keys=True))
            args.json_printed = True
            print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
            return EXIT_INTERRUPTED if isinstance(exc, MissionCancelled) else exc.exit_code
        if isinstance(exc, MissionCancelled):
            print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
            return EXIT_INTERRUPTED
        raise


def _report_done(args: argparse.Namespace, payload: dict[str, Any], report: Any, notes: list[str]) -> int:
    """Every list uploaded and verified: say so (JSON, one line per list, the notes), exit 0."""
    payload.update(ok=True, error=None, transfers=[t.as_json() for t in report.transfers])
    lines = [f"{TYPE_NAMES[t.mission_type]}: {t.count} items uploaded and verified"
             f" in {t.elapsed_s:.2f} s" for t in report.transfers]
    for t in report.transfers:  # the autopilot's own way of holding some params: not a failure, but say it
        if t.changed:
            shown = "; ".join(t.changed[:6]) + (f" (+{len(t.changed) - 6} more)" if len(t.changed) > 6 else "")
            notes.append(f"note: the vehicle holds {len(t.changed)} {TYPE_NAMES[t.mission_type]} field(s) as its"
                         f" {payload.get('autopilot')} does, not as sent: {shown}")
    emit(args, payload, "\n".join([f"{args.connect} ({payload.get('autopilot')}): " + "; ".join(lines),
                                    *[n for n in notes if n]]))
    args.json_printed = args.reported = True  # from here a Ctrl-C changes nothing
    warning = payload.get("fence_check", {}).get("warning")
    if warning and (args.json or args.quiet):
        print(f"mbpf-uav: {warning}", file=sys.stderr)  # never silent, whatever the output mode
    return 0


def _interrupted_after(args: argparse.Namespace, payload: dict[str, Any], report: Any) -> int:
    """Ctrl-C once every list was uploaded and verified: exit 130, and say that the vehicle holds them.

    A Ctrl-C after the success was reported (``args.reported``) changes nothing: exit 0.
    """
    if getattr(args, "reported", False):
        return 0
    held = " and ".join(f"the new {TYPE_NAMES[t.mission_type]} ({t.count} items)" for t in report.transfers)
    unread = payload.get("fence_check", {}).get("warning") == FENCE_UNREAD
    error = (f"MissionCancelled: interrupted (Ctrl-C) after the upload was verified: the vehicle holds {held}"
             + (f"; {FENCE_UNREAD}" if unread else ""))
    payload.update(ok=False, error=error, transfers=[t.as_json() for t in report.transfers],
                   vehicle_holds={TYPE_NAMES[t.mission_type]: {"state": "new", "count": t.count}
                                  for t in report.transfers})
    if args.json:
        print(json.dumps(payload, sort_keys=True))
        args.json_printed = True
    print(f"mbpf-uav: {error}", file=sys.stderr)
    return EXIT_INTERRUPTED


def mission_home(planned: MissionLists | PendingRtl | Any) -> tuple[float, float, str] | None:
    """Where the mission starts, to compare with the vehicle's home: its home, else its first position."""
    from mbpf_uav.made_safe import PendingSafe

    if isinstance(planned, PendingSafe):  # proven in the world file's frame: that is where it belongs
        origin = planned.done.world.origin
        return origin.lat_deg, origin.lon_deg, "the world's home"
    if isinstance(planned, PendingRtl):
        origin = planned.scenario.origin
        return origin.lat_deg, origin.lon_deg, "the mission's home"
    if planned.home is not None:
        return planned.home.lat_deg, planned.home.lon_deg, "the mission's home"
    from mbpf_uav.formats import has_position

    first = next((it for it in planned.mission if has_position(it.command) and (it.x or it.y)), None)
    if first is None:
        return None
    return first.x / 1e7, first.y / 1e7, f"the mission's first position (item {first.seq})"


def _check_home(args: argparse.Namespace, session: Any, planned: MissionLists | PendingRtl | Any,
                ) -> dict[str, Any] | None:
    """The vehicle's home against the mission's (see mavlink.vehicle_checks.check_home); its warning said."""
    where = mission_home(planned)
    if where is None:  # no position anywhere in the mission: nothing to compare
        return None
    from mbpf_uav.mavlink.vehicle_checks import check_home

    report = check_home(session, where[0], where[1], where[2], max_km=args.max_home_distance, force=args.force)
    if report["warning"]:
        print(f"mbpf-uav: warning: {report['warning']}", file=sys.stderr)  # whatever the output mode
    return report


def _with_vehicle_rtl(session: Any, planned: MissionLists | PendingRtl | Any, payload: dict[str, Any],
                      notes: list[str]) -> MissionLists:
    """Lists whose RTL return leg was checked with the vehicle's own RTL altitude (see mavlink.vehicle_checks)."""
    from mbpf_uav.made_safe import PendingSafe
    from mbpf_uav.mavlink import vehicle_checks as vc

    if isinstance(planned, PendingSafe):
        return planned.for_vehicle(session, payload, notes)
    if isinstance(planned, PendingRtl):
        plan, report = vc.check_rtl(session, planned.scenario, planned.path)
        lists = plan.lists
    elif vc.ends_in_rtl(planned.mission):
        lists = planned
        value_m, param = vc.vehicle_rtl_alt_m(session)
        report = {"rtl_alt_m": round(value_m, 3), "param": param, "file_rtl_alt_m": None,
                  "source": "vehicle", "checked": False}
    else:
        return planned
    payload["rtl"] = report
    notes.append(vc.rtl_text(report))
    return lists
