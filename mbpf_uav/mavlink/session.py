"""One delivery session: either backend behind one small protocol, and the one ``deliver``.

:func:`connect` opens pymavlink (the default, the only one that signs) or
MAVSDK's ``mission_raw`` and returns a :class:`Session`: the link plus the
backend's verbs (``upload``, ``download``, ``clear``, ``read_param``), each
taking the link first, so that every caller (``upload``, ``download``,
``clear``, the demo) drives both backends the same way.

:func:`deliver` is the only code that uploads lists: every list is checked
before the first is sent; before each upload the vehicle's list is downloaded
once (to tell later whether a failure left it unchanged); each upload is read
back and verified with the autopilot's read-back rules. After any failure
what the vehicle holds is read back and said: in the error's message, and for
every mission type in the :class:`DeliveryReport` the error carries as
``delivery``.
"""

from __future__ import annotations

import copy
import time
from collections.abc import Callable, Iterator, Mapping, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

from mbpf_uav.autopilots import AutopilotProfile, profile_for
from mbpf_uav.errors import (
    LinkError,
    MbpfError,
    MissionCancelled,
    MissionTransferError,
    VerifyError,
)
from mbpf_uav.items import MissionItemInt, MissionLists, MissionType

BACKENDS = ("pymavlink", "mavsdk")
TYPE_NAMES = {0: "mission", 1: "fence", 2: "rally"}

Progress = Callable[[int, int], None]  # (items done, total)
ProgressFor = Callable[[str], Progress | None]  # a progress callback for "upload mission", "verify fence"...


def _no_params(_link: Any, name: str) -> float:
    raise LinkError(f"this link cannot read the vehicle's parameters (wanted {name})")


def _no_home(_link: Any, _timeout_s: float) -> Any:
    return None


@dataclass(frozen=True, kw_only=True)
class Session:
    """One open link through either backend, with the backend's verbs.

    Attributes
    ----------
    link : Link or MavsdkLink
        Has ``autopilot`` (``ardupilot``, ``px4`` or ``generic``) and ``close()``.
    backend : str
        ``pymavlink`` or ``mavsdk``.
    upload : callable (link, items, mission_type, *, progress) -> UploadReport
    download : callable (link, mission_type, *, progress) -> list of MissionItemInt
    clear : callable (link, mission_type) -> None
    read_param : callable (link, name) -> float
    read_home : callable (link, timeout_s) -> GeoOrigin or None
        The vehicle's own home, None when it reports none within ``timeout_s``.
    """

    link: Any
    backend: str
    upload: Callable[..., Any]
    download: Callable[..., list[MissionItemInt]]
    clear: Callable[..., None]
    read_param: Callable[[Any, str], float] = field(default=_no_params)
    read_home: Callable[[Any, float], Any] = field(default=_no_home)

    @property
    def autopilot(self) -> str:
        return str(self.link.autopilot)

    @property
    def profile(self) -> AutopilotProfile:
        return profile_for(self.autopilot)

    def close(self) -> None:
        self.link.close()


def pymavlink_session(link: Any) -> Session:
    """A session over an open pymavlink :class:`~mbpf_uav.mavlink.link.Link` (not closed by it)."""
    from mbpf_uav.mavlink import mission_protocol as mp
    from mbpf_uav.mavlink.params import read_param

    return Session(link=link, backend="pymavlink", upload=mp.upload, download=mp.download, clear=mp.clear,
                   read_param=read_param, read_home=pymavlink_home)


@contextmanager
def connect(
    url: str,
    *,
    backend: str = "pymavlink",
    sysid: int = 255,
    compid: int = 190,
    target_system: int | None = None,
    heartbeat_timeout_s: float = 10.0,
    signing_key: str | None = None,
    signing_link_id: int = 0,
) -> Iterator[Session]:
    """Connect to ``url`` through ``backend``; the session's link is closed on the way out.

    Raises
    ------
    LinkError
        ``signing_key`` with MAVSDK (it does not sign), or an unknown backend.
    ConnectError
        No heartbeat, transport failure (see :func:`mbpf_uav.mavlink.link.connect`).
    """
    if backend not in BACKENDS:
        raise LinkError(f"unknown backend {backend!r} (known: {', '.join(BACKENDS)})")
    if backend == "mavsdk":
        if signing_key:
            raise LinkError("--signing-key needs --backend pymavlink (MAVSDK does not sign)")
        from mbpf_uav.extras import require

        require("mavsdk", "--backend mavsdk")
        from mbpf_uav.mavlink import mavsdk_backend as mb

        link: Any = mb.connect(url, sysid=sysid, compid=compid, heartbeat_timeout_s=heartbeat_timeout_s,
                          target_system=target_system)
        session = Session(link=link, backend="mavsdk", upload=mb.upload, download=mb.download, clear=mb.clear,
                          read_param=mb.read_param, read_home=mb.read_home)
    else:
        from mbpf_uav.mavlink.link import connect as connect_link
        from mbpf_uav.mavlink.signing import SigningConfig, load_key

        signing = None
        if signing_key:
            signing = SigningConfig(key=load_key(signing_key), link_id=signing_link_id)
        link = connect_link(url, sysid=sysid, compid=compid, target_system=target_system, signing=signing,
                            heartbeat_timeout_s=heartbeat_timeout_s)
        session = pymavlink_session(link)
    try:
        yield session
    finally:
        session.close()


def vehicle_home(session: Session, *, timeout_s: float = 2.0) -> Any:
    """The vehicle's own home (a GeoOrigin), or None when it reports none within ``timeout_s``.

    A vehicle has no home before its first GPS fix (ArduPilot and PX4 set it
    then, and again where they arm).
    """
    return session.read_home(session.link, timeout_s)


def pymavlink_home(link: Any, timeout_s: float) -> Any:
    """HOME_POSITION, asked for with MAV_CMD_REQUEST_MESSAGE; None when none comes within ``timeout_s``."""
    from mbpf_uav.geo import GeoOrigin
    from mbpf_uav.mavlink import messages as send
    from mbpf_uav.mavlink.control import MAV_CMD_REQUEST_MESSAGE, MSG_HOME_POSITION

    send.command_long(link, command=MAV_CMD_REQUEST_MESSAGE, params=(MSG_HOME_POSITION,))
    deadline = time.monotonic() + timeout_s
    while (remaining := deadline - time.monotonic()) > 0:
        msg = link.recv(min(remaining, 0.2))
        if msg is not None and msg.get_type() == "HOME_POSITION" and (msg.latitude or msg.longitude):
            return GeoOrigin(lat_deg=msg.latitude / 1e7, lon_deg=msg.longitude / 1e7,
                             alt_amsl_m=msg.altitude / 1000.0)
    return None


# ---- deliver -----------------------------------------------------------------------


@dataclass(frozen=True, kw_only=True)
class Transfer:
    """One list's upload: how many items, how long, whether the read-back matched."""

    mission_type: int
    count: int
    elapsed_s: float = 0.0
    verified: bool = False
    mismatches: tuple[str, ...] = ()
    note: str = ""
    changed: tuple[str, ...] = ()  # what the vehicle keeps differently, as its autopilot does (verify.vehicle_changes)

    def as_json(self) -> dict[str, Any]:
        return {"mission_type": TYPE_NAMES[self.mission_type], "count": self.count,
                "elapsed_s": round(self.elapsed_s, 3), "verified": self.verified,
                "mismatches": list(self.mismatches), "note": self.note, "vehicle_changed": list(self.changed)}


@dataclass(frozen=True, kw_only=True)
class DeliveryReport:
    """What :func:`deliver` did: one :class:`Transfer` per list it sent.

    ``holdings`` is set after a failure (not a Ctrl-C): for each mission type,
    ``state`` (``new``, ``failed``, ``previous``, ``none``, ``unknown``), and
    ``count`` / ``note`` as known.
    """

    autopilot: str
    transfers: tuple[Transfer, ...] = ()
    holdings: Mapping[str, Mapping[str, Any]] | None = None

    def lines(self) -> list[str]:
        """What the vehicle holds after a failure, one line per mission type (none after a success)."""
        out = []
        for name, h in (self.holdings or {}).items():
            if h["state"] == "new":
                out.append(f"{name}: the vehicle holds the new {name} ({h['count']} items), verified")
            elif h.get("note"):
                out.append(f"{name}: {h['note']}")
        return out


def with_note(err: MbpfError, note: str) -> MbpfError:
    """``err`` with ``; note`` added to its message, every attribute (result, seq...) kept."""
    out = copy.copy(err)
    out.args = (f"{err}; {note}",)
    return out


def shaped_mission(lists: MissionLists, autopilot: str) -> tuple[MissionItemInt, ...]:
    """The mission for the detected autopilot (home item at seq 0 on ArduPilot only)."""
    if autopilot == lists.autopilot or not profile_for(autopilot).known or not lists.mission:
        return lists.mission
    return lists.mission_for(autopilot)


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


def deliver(
    session: Session,
    lists: MissionLists,
    *,
    progress: ProgressFor | None = None,
    on_event: Callable[[str], None] | None = None,
    transfers: list[Transfer] | None = None,
) -> DeliveryReport:
    """Upload mission (+ fence, rally when present), read each back and verify.

    Parameters
    ----------
    progress : callable, optional
        Called with ``"upload mission"``, ``"verify fence"``... before each
        transfer; returns that transfer's progress callback (or None).
    on_event : callable, optional
        Told, in one line, when a failed upload is being read back (that can
        take a while: a vehicle still busy with the upload may not answer for
        up to 12 s).
    transfers : list, optional
        The caller's list, filled with each list's :class:`Transfer` as it
        is done. A Ctrl-C that strikes after every list was verified, as
        this function returns (before its report reaches the caller), is
        raised as it is; the caller can still tell from ``transfers`` what
        the vehicle holds. A Ctrl-C earlier is a MissionCancelled.

    Raises
    ------
    MissionTransferError, VerifyError, MissionBuildError
        The transfer's error (its message says what a download shows the
        vehicle now holds), or VerifyError naming each mismatched item. The
        error's ``delivery`` is the :class:`DeliveryReport` so far (with
        ``holdings`` for every mission type, except after Ctrl-C).
    """
    transfers = [] if transfers is None else transfers
    try:
        _deliver(session, lists, transfers, progress or (lambda _what: None), on_event or (lambda _msg: None))
    except MissionCancelled as exc:
        exc.delivery = DeliveryReport(autopilot=session.autopilot, transfers=tuple(transfers))
        raise
    except KeyboardInterrupt:  # between two transfers: each list either verified or not started
        cancelled = MissionCancelled(f"upload cancelled (Ctrl-C) between transfers; {_between(transfers)}")
        cancelled.delivery = DeliveryReport(autopilot=session.autopilot, transfers=tuple(transfers))
        raise cancelled from None
    except MbpfError as exc:
        exc.delivery = DeliveryReport(autopilot=session.autopilot, transfers=tuple(transfers),
                                      holdings=holdings(session, lists, transfers))
        raise
    return DeliveryReport(autopilot=session.autopilot, transfers=tuple(transfers))


def _deliver(session: Session, lists: MissionLists, transfers: list[Transfer], progress: ProgressFor,
             on_event: Callable[[str], None]) -> None:
    from mbpf_uav.mavlink.mission_protocol import check_items
    from mbpf_uav.mavlink.verify import vehicle_changes, verify

    todo = [(MissionType.MISSION, shaped_mission(lists, session.autopilot))]
    todo += [(MissionType.FENCE, lists.fence)] if lists.fence else []
    todo += [(MissionType.RALLY, lists.rally)] if lists.rally else []
    for mtype, items in todo:  # every list is checked before the first is sent
        check_items(items, int(mtype))
    for mtype, items in todo:
        name = TYPE_NAMES[int(mtype)]
        before = _snapshot(session, int(mtype))
        start = time.monotonic()
        note = ""
        report = None
        try:
            report = session.upload(session.link, items, int(mtype), progress=progress(f"upload {name}"))
            if not report.ack_received:
                note = "the vehicle's final MISSION_ACK never arrived: judged by the read-back"
            held = session.download(session.link, int(mtype), progress=progress(f"verify {name}"))
            bad = verify(items, held, session.autopilot)  # a Ctrl-C here is one mid-transfer too
            changed = () if bad else tuple(vehicle_changes(items, held, session.autopilot))
        except (MissionTransferError, KeyboardInterrupt) as exc:
            err = exc if isinstance(exc, MbpfError) else MissionCancelled(f"{name} upload cancelled (Ctrl-C)")
            if report is not None and isinstance(err, MissionCancelled):  # not "download cancelled"
                err = MissionCancelled(f"{name} upload cancelled (Ctrl-C) after the vehicle took it, while"
                                       " it was read back")
            on_event(f"{name} upload failed; reading back what the vehicle now holds"
                     " (a vehicle still busy with the upload may take up to 12 s to answer)...")
            note = describe_holdings(session, int(mtype), items, before)
            transfers.append(Transfer(mission_type=int(mtype), count=len(items),
                                      elapsed_s=time.monotonic() - start, note=note))
            raise with_note(err, note) from exc
        elapsed_s = time.monotonic() - start
        transfers.append(Transfer(mission_type=int(mtype), count=len(items), elapsed_s=elapsed_s,
                                  verified=not bad, mismatches=tuple(str(m) for m in bad), note=note,
                                  changed=changed))
        if bad:
            shown = "; ".join(str(m) for m in bad[:5])
            more = f" (+{len(bad) - 5} more)" if len(bad) > 5 else ""
            raise VerifyError(f"{name} read back differs from what was sent: {shown}{more}")


def _between(transfers: Sequence[Transfer]) -> str:
    """What the vehicle holds when a Ctrl-C falls between two transfers of :func:`_deliver`."""
    done = [f"the {TYPE_NAMES[t.mission_type]} ({t.count} items) was uploaded and "
            + ("verified" if t.verified else "its read-back differs from what was sent") for t in transfers]
    return "; ".join(done) + "; nothing else was sent" if done else "nothing was sent: the vehicle is as it was"


def holdings(session: Session, lists: MissionLists, transfers: Sequence[Transfer]) -> dict[str, Any]:
    """After a failed delivery: what the vehicle holds for every mission type, and whether it is new."""
    out: dict[str, Any] = {}
    attempted = {t.mission_type for t in transfers}
    for mtype, items in ((0, lists.mission), (1, lists.fence), (2, lists.rally)):
        name = TYPE_NAMES[mtype]
        if mtype in attempted and not any(t.mission_type == mtype and t.verified for t in transfers):
            note = next(t.note for t in transfers if t.mission_type == mtype)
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
