"""``mbpf-uav upload``: plan (or load) a mission, upload mission/fence/rally, read back, verify.

Also home of the link options and the session helpers that ``download`` and
``clear`` share: one place spells ``--connect``, ``--sysid``, ``--backend``...
"""

from __future__ import annotations

import argparse
import copy
import json
import sys
import time
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from mbpf_uav.argtypes import connection_string, int_in, mavlink_id, positive_float
from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import (
    LinkError,
    MbpfError,
    MissionCancelled,
    MissionTransferError,
    VerifyError,
)
from mbpf_uav.items import MissionItemInt, MissionType

TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}

EXIT_CODES_HELP = """exit codes:
  0    done (uploaded and verified / downloaded / cleared)
  1    bad input: mission file, exported file, connection string
  2    the planned path failed the safety gate (nothing was sent)
  3    link or transfer failed: no heartbeat, rejected, timed out, read-back differs
  130  cancelled with Ctrl-C (the vehicle was told; what it holds is reported)"""


# ---- shared options ----------------------------------------------------------------


def add_link_options(p: argparse.ArgumentParser) -> None:
    """--connect, ids, signing, backend, output flags (upload, download, clear)."""
    g = p.add_argument_group("link")
    g.add_argument("--connect", required=True, metavar="URL", type=connection_string,
                   help="udpin:HOST:PORT, udpout:HOST:PORT, tcp:HOST:PORT, /dev/ttyX[:baud],"
                        " or MAVSDK's udpin://, udpout://, tcp://, serial://")
    g.add_argument("--sysid", type=mavlink_id, default=255, help="our MAVLink system id (default 255)")
    g.add_argument("--compid", type=mavlink_id, default=190, help="our component id (default 190)")
    g.add_argument("--target-system", type=mavlink_id, default=None,
                   help="talk to this system id (default: the first autopilot heard)")
    g.add_argument("--heartbeat-timeout", type=positive_float, default=10.0, metavar="S",
                   help="seconds to wait for the autopilot's heartbeat (default 10)")
    g.add_argument("--backend", choices=("pymavlink", "mavsdk"), default="pymavlink",
                   help="pymavlink (default; the only one with signing) or MAVSDK mission_raw")
    g.add_argument("--signing-key", metavar="FILE|HEX", default=None,
                   help="MAVLink 2 signing key: 64 hex digits, or a file of 32 bytes / 64 hex digits")
    g.add_argument("--signing-link-id", type=int_in(0, 255), default=0, metavar="N",
                   help="signing link id 0..255 (default 0)")
    o = p.add_argument_group("output")
    o.add_argument("--quiet", action="store_true", help="no progress bar, no summary")
    o.add_argument("--json", action="store_true", help="print one JSON object on stdout")


@dataclass
class Session:
    """One open link through either backend, with the backend's three verbs."""

    link: Any
    backend: str
    upload: Callable[..., Any]
    download: Callable[..., list[MissionItemInt]]
    clear: Callable[..., None]
    read_param: Callable[[Any, str], float] = field(default=lambda link, name: _no_params(name))

    @property
    def autopilot(self) -> str:
        return str(self.link.autopilot)


def _no_params(name: str) -> float:
    raise LinkError(f"this link cannot read the vehicle's parameters (wanted {name})")


@contextmanager
def open_session(args: argparse.Namespace) -> Iterator[Session]:
    """Connect with the chosen backend; closes the link on exit."""
    if args.backend == "mavsdk":
        if args.signing_key:
            raise LinkError("--signing-key needs --backend pymavlink (MAVSDK does not sign)")
        from mbpf_uav.mavlink import mavsdk_backend as mb

        sysid = args.sysid
        link = mb.connect(args.connect, sysid=sysid, compid=args.compid,
                          heartbeat_timeout_s=args.heartbeat_timeout, target_system=args.target_system)
        try:
            yield Session(link=link, backend="mavsdk", upload=mb.upload, download=mb.download,
                          clear=mb.clear, read_param=mb.read_param)
        finally:
            link.close()
        return
    from mbpf_uav.mavlink import mission_protocol as mp
    from mbpf_uav.mavlink.link import connect
    from mbpf_uav.mavlink.params import read_param
    from mbpf_uav.mavlink.signing import SigningConfig, load_key

    signing = None
    if args.signing_key:
        signing = SigningConfig(key=load_key(args.signing_key), link_id=args.signing_link_id)
    link = connect(args.connect, sysid=args.sysid, compid=args.compid,
                   target_system=args.target_system, signing=signing,
                   heartbeat_timeout_s=args.heartbeat_timeout)
    try:
        yield Session(link=link, backend="pymavlink", upload=mp.upload, download=mp.download,
                      clear=mp.clear, read_param=read_param)
    finally:
        link.close()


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


def describe_holdings(session: Session, mission_type: int, sent: Sequence[MissionItemInt],
                      before: Sequence[MissionItemInt] | None = None) -> str:
    """Read back ``mission_type`` and say, in one sentence, what the download shows.

    ``before`` is what a download showed before the upload (None: not known).
    """
    from mbpf_uav.mavlink.mission_protocol import holdings_report

    name = TYPE_NAMES.get(mission_type, str(mission_type))
    try:
        held = session.download(session.link, mission_type)
    except (MbpfError, KeyboardInterrupt) as exc:
        return f"could not read back the {name} to tell what the vehicle holds ({exc})"
    return holdings_report(sent, held, session.autopilot, mission_type, before=before)


def _snapshot(session: Session, mission_type: int) -> list[MissionItemInt] | None:
    """What the vehicle holds before an upload, to tell later whether it is unchanged (None: unknown)."""
    try:
        return list(session.download(session.link, mission_type))
    except MissionCancelled:
        name = TYPE_NAMES.get(mission_type, str(mission_type))
        raise MissionCancelled(f"{name} upload cancelled (Ctrl-C) before any of it was sent: the"
                               f" vehicle's {name} is as it was") from None
    except MbpfError:
        return None  # e.g. MAVSDK refuses to download an empty list; the report says less


def vehicle_home(session: Session, *, timeout_s: float = 2.0) -> Any:
    """The vehicle's own home (HOME_POSITION, asked for with MAV_CMD_REQUEST_MESSAGE), or None.

    pymavlink backend only (None with MAVSDK); a vehicle that has no home yet
    (no GPS fix) does not answer within ``timeout_s``: None.
    """
    if session.backend != "pymavlink":
        return None
    from mbpf_uav.geo import GeoOrigin
    from mbpf_uav.mavlink import messages as send
    from mbpf_uav.mavlink.commands import MAV_CMD_REQUEST_MESSAGE, MSG_HOME_POSITION

    link = session.link
    send.command_long(link, command=MAV_CMD_REQUEST_MESSAGE, params=(MSG_HOME_POSITION,))
    deadline = time.monotonic() + timeout_s
    while (remaining := deadline - time.monotonic()) > 0:
        msg = link.recv(min(remaining, 0.2))
        if msg is not None and msg.get_type() == "HOME_POSITION" and (msg.latitude or msg.longitude):
            return GeoOrigin(lat_deg=msg.latitude / 1e7, lon_deg=msg.longitude / 1e7,
                             alt_amsl_m=msg.altitude / 1000.0)
    return None


# ---- upload ------------------------------------------------------------------------


@dataclass
class TransferResult:
    mission_type: int
    count: int
    elapsed_s: float = 0.0
    verified: bool = False
    mismatches: list[str] = field(default_factory=list)
    note: str = ""

    def as_json(self) -> dict[str, Any]:
        return {"mission_type": TYPE_NAMES[self.mission_type], "count": self.count,
                "elapsed_s": round(self.elapsed_s, 3), "verified": self.verified,
                "mismatches": self.mismatches, "note": self.note}


@dataclass(frozen=True, kw_only=True)
class Lists:
    """What to upload, and for which flavour it was shaped."""

    mission: tuple[MissionItemInt, ...]
    fence: tuple[MissionItemInt, ...] = ()
    rally: tuple[MissionItemInt, ...] = ()
    shaped_for: str = "ardupilot"
    home: Any = None  # GeoOrigin (lat_deg, lon_deg, alt_amsl_m) or None
    # A planned mission ending in RTL is built only once the vehicle's RTL altitude is known
    # (mavlink/vehicle_checks.py): until then ``mission`` is empty and these are set.
    scenario: Any = None
    path: Any = None


def deliver(
    session: Session,
    lists: Lists,
    *,
    bar: ProgressBar | None = None,
    results: list[TransferResult] | None = None,
) -> list[TransferResult]:
    """Upload mission (+ fence, rally when present), read each back and verify.

    Raises the transfer's error (after noting what the vehicle holds in the
    message), or VerifyError naming each mismatched item.
    """
    from mbpf_uav.mavlink.verify import verify

    from mbpf_uav.mavlink.mission_protocol import check_items

    out = results if results is not None else []
    mission = shaped_mission(lists, session.autopilot)
    todo = [(MissionType.MISSION, mission)]
    todo += [(MissionType.FENCE, lists.fence)] if lists.fence else []
    todo += [(MissionType.RALLY, lists.rally)] if lists.rally else []
    for mtype, items in todo:  # every list is checked before the first is sent
        check_items(items, int(mtype))
    for mtype, items in todo:
        name = TYPE_NAMES[int(mtype)]
        res = TransferResult(mission_type=int(mtype), count=len(items))
        out.append(res)
        before = _snapshot(session, int(mtype))
        start = time.monotonic()
        try:
            report = session.upload(session.link, items, int(mtype),
                                    progress=bar.callback(f"upload {name}") if bar else None)
            if not report.ack_received:
                res.note = "the vehicle's final MISSION_ACK never arrived: judged by the read-back"
            held = session.download(session.link, int(mtype),
                                    progress=bar.callback(f"verify {name}") if bar else None)
        except (MissionTransferError, KeyboardInterrupt) as exc:
            if bar:
                bar.close()
            err = exc if isinstance(exc, MbpfError) else MissionCancelled(f"{name} upload cancelled")
            if sys.stderr.isatty():  # the read-back may wait out the vehicle's own upload timeout
                print(f"mbpf-uav: {name} upload failed; reading back what the vehicle now holds"
                      " (a vehicle still busy with the upload may take up to 12 s to answer)...",
                      file=sys.stderr, flush=True)
            res.note = describe_holdings(session, int(mtype), items, before)
            raise with_note(err, res.note) from exc
        finally:
            res.elapsed_s = time.monotonic() - start
        if bar:
            bar.close()
        bad = verify(items, held, session.autopilot)
        res.mismatches = [str(m) for m in bad]
        res.verified = not bad
        if bad:
            shown = "; ".join(res.mismatches[:5])
            more = f" (+{len(bad) - 5} more)" if len(bad) > 5 else ""
            raise VerifyError(f"{name} read back differs from what was sent: {shown}{more}")
    return out


def with_note(err: MbpfError, note: str) -> MbpfError:
    """``err`` with ``; note`` added to its message, every attribute (result, seq...) kept."""
    out = copy.copy(err)
    out.args = (f"{err}; {note}",)
    return out


def shaped_mission(lists: Lists, autopilot: str) -> tuple[MissionItemInt, ...]:
    """The mission for the detected autopilot (home item at seq 0 on ArduPilot only)."""
    if autopilot == lists.shaped_for or not profile_for(autopilot).known or not lists.mission:
        return lists.mission
    from mbpf_uav.mission import shape_for

    return shape_for(lists.mission, autopilot, _origin(lists.home),
                     has_home=profile_for(lists.shaped_for).home_at_seq0)


def _origin(home: Any) -> Any:
    if home is None or hasattr(home, "lat_deg"):
        return home
    from mbpf_uav.geo import GeoOrigin

    h = tuple(home)
    return GeoOrigin(lat_deg=float(h[0]), lon_deg=float(h[1]), alt_amsl_m=float(h[2]) if len(h) > 2 else 0.0)


def load_lists(args: argparse.Namespace) -> Lists:
    """The lists to upload: an exported file (--from) or the planned mission file."""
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
        return Lists(mission=tuple(loaded.mission), fence=tuple(loaded.fence or ()),
                     rally=tuple(loaded.rally or ()), shaped_for=str(loaded.autopilot),
                     home=getattr(loaded, "home", None))
    if not args.mission:
        raise MbpfError("give a mission file, or --from FILE.plan|FILE.waypoints")
    from mbpf_uav.mission import mission_for_scenario
    from mbpf_uav.planner import plan_scenario
    from mbpf_uav.scenario import load_scenario

    scenario = load_scenario(Path(args.mission))
    if scenario.moving:
        if not getattr(args, "ignore_moving", False):
            from mbpf_uav.errors import ScenarioError

            raise ScenarioError(
                f"{args.mission}: obstacles[{scenario.moving[0].index}] moves, and a mission has no timing: the "
                f"vehicle would fly it whenever it gets there; fly it with `mbpf-uav offboard` (timed), or give "
                f"--ignore-moving to upload the path planned round the static obstacles only; nothing was sent")
        from dataclasses import replace

        scenario = replace(scenario, moving=())  # planned as if the movers were not there
    if scenario.vehicle.end == "rtl":
        # The path does not depend on the end action; the RTL leg is proved once the vehicle's
        # own RTL altitude is known (mavlink.vehicle_checks.check_rtl), so plan it as if it ended in a hold.
        from dataclasses import replace

        held = replace(scenario, vehicle=replace(scenario.vehicle, end="loiter"))
        result = plan_scenario(held)
        plan = mission_for_scenario(held, result.final)  # UnsafePathError (exit 2) when not ok
        return Lists(mission=(), shaped_for=scenario.vehicle.autopilot, home=scenario.origin,
                     scenario=scenario, path=result.final)
    result = plan_scenario(scenario)
    plan = mission_for_scenario(scenario, result.final)  # UnsafePathError (exit 2) when not ok
    return lists_of(plan)


def lists_of(plan: Any) -> Lists:
    return Lists(mission=tuple(plan.mission), fence=tuple(plan.fence), rally=tuple(plan.rally),
                 shaped_for=str(plan.autopilot), home=plan.origin)


def add_parser(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "upload", help="upload mission (+fence, rally), read back and verify",
        description="Plan MISSION (or take --from FILE), upload mission, fence and rally,"
                    " read everything back and verify it field by field.",
        epilog=EXIT_CODES_HELP, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("mission", nargs="?", metavar="MISSION", help="scenario file to plan")
    p.add_argument("--from", dest="from_file", metavar="FILE",
                   help="upload an exported .plan or .waypoints instead of planning")
    p.add_argument("--ignore-moving", action="store_true",
                   help="with moving obstacles in MISSION: upload the path planned round the static ones only "
                        "(a mission has no timing, so it cannot keep clear of obstacles that move)")
    add_link_options(p)
    p.set_defaults(run=run)


def emit(args: argparse.Namespace, payload: dict[str, Any], human: str) -> None:
    if args.json:
        print(json.dumps(payload, sort_keys=True))
    elif not args.quiet and human:
        print(human)


def run(args: argparse.Namespace) -> int:
    lists = load_lists(args)
    bar = ProgressBar(enabled=not (args.quiet or args.json))
    results: list[TransferResult] = []
    payload: dict[str, Any] = {"command": "upload", "connect": args.connect, "backend": args.backend}
    notes: list[str] = []
    try:
        with open_session(args) as session:
            payload["autopilot"] = session.autopilot
            lists = _with_vehicle_rtl(session, lists, payload, notes)
            try:
                deliver(session, lists, bar=bar, results=results)
            except MissionCancelled:
                raise
            except MbpfError:
                payload["vehicle_holds"] = _holdings(session, lists, results)
                raise
            if lists.fence and profile_for(session.autopilot).fence_needs_enable:
                from mbpf_uav.mavlink.vehicle_checks import check_fence, fence_text

                payload["fence_check"] = check_fence(session)
                notes.append(fence_text(payload["fence_check"]))
    except MbpfError as exc:
        bar.close()
        payload.update(ok=False, error=f"{type(exc).__name__}: {exc}",
                       transfers=[r.as_json() for r in results])
        for line in _holdings_text(payload.get("vehicle_holds")):
            print(f"mbpf-uav: {line}", file=sys.stderr)
        if args.json:
            print(json.dumps(payload, sort_keys=True))
            args.json_printed = True
            print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 130 if isinstance(exc, MissionCancelled) else exc.exit_code
        if isinstance(exc, MissionCancelled):
            print(f"mbpf-uav: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 130
        raise
    payload.update(ok=True, error=None, transfers=[r.as_json() for r in results])
    lines = [f"{TYPE_NAMES[r.mission_type]}: {r.count} items uploaded and verified"
             f" in {r.elapsed_s:.2f} s" for r in results]
    emit(args, payload, "\n".join([f"{args.connect} ({payload.get('autopilot')}): " + "; ".join(lines),
                                    *[n for n in notes if n]]))
    warning = payload.get("fence_check", {}).get("warning")
    if warning and (args.json or args.quiet):
        print(f"mbpf-uav: {warning}", file=sys.stderr)  # never silent, whatever the output mode
    return 0


def _with_vehicle_rtl(session: Session, lists: Lists, payload: dict[str, Any], notes: list[str]) -> Lists:
    """Lists whose RTL return leg was checked with the vehicle's own RTL altitude (see mavlink.vehicle_checks)."""
    from mbpf_uav.mavlink import vehicle_checks as vc

    if lists.scenario is not None:
        plan, report = vc.check_rtl(session, lists.scenario, lists.path)
        lists = lists_of(plan)
    elif vc.ends_in_rtl(lists.mission):
        value_m, param = vc.vehicle_rtl_alt_m(session)
        report = {"rtl_alt_m": round(value_m, 3), "param": param, "file_rtl_alt_m": None,
                  "source": "vehicle", "checked": False}
    else:
        return lists
    payload["rtl"] = report
    notes.append(vc.rtl_text(report))
    return lists


def _holdings(session: Session, lists: Lists, results: list[TransferResult]) -> dict[str, Any]:
    """After a failed upload: what the vehicle holds for every mission type, and whether it is new."""
    out: dict[str, Any] = {}
    attempted = {r.mission_type for r in results}
    for mtype, items in ((0, lists.mission), (1, lists.fence), (2, lists.rally)):
        name = TYPE_NAMES[mtype]
        if mtype in attempted and not any(r.mission_type == mtype and r.verified for r in results):
            note = next(r.note for r in results if r.mission_type == mtype)
            out[name] = {"state": "failed",
                         "note": note or f"the vehicle does not hold the new {name} as sent (see the error)"}
            continue
        if mtype in attempted:
            out[name] = {"state": "new", "count": len(items)}
            continue
        try:
            held = session.download(session.link, mtype)
        except MbpfError as exc:
            out[name] = {"state": "unknown", "note": f"could not read it back ({exc})"}
            continue
        out[name] = {"state": "previous" if held else "none", "count": len(held),
                     "note": (f"not replaced: the vehicle still holds its previous {name} ({len(held)} items)"
                              if held else f"the vehicle holds no {name}")
                     + (f" (the new {name} was not sent)" if items else "")}
    return out


def _holdings_text(holds: dict[str, Any] | None) -> list[str]:
    if not holds:
        return []
    out = []
    for name, h in holds.items():
        if h["state"] == "new":
            out.append(f"{name}: the vehicle holds the new {name} ({h['count']} items), verified")
        elif h.get("note"):
            out.append(f"{name}: {h['note']}")
    return out
