"""The same upload, download and clear through MAVSDK's ``mission_raw`` plugin.

Pinned to ``mavsdk`` >= 4, < 5: the native (ctypes) binding with
``Mavsdk(Configuration)``, ``first_autopilot`` and ``MissionRaw``; the older
gRPC ``System()`` API is a different package. The records are the very
:class:`MissionItemInt` values the pymavlink backend sends, converted field
for field; results are verified by the same :func:`verify.verify`.

MAVSDK checks before sending that exactly one item has ``current=1``: item 0
gets it. MAVSDK does not sign. Calls run through the ``*_async`` variants
and are awaited in short slices, so that Ctrl-C can cancel the transfer.
"""

from __future__ import annotations

import threading
import time
from collections.abc import Sequence
from dataclasses import replace
from typing import Any

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import (
    ConnectError,
    MissionCancelled,
    MissionRejected,
    MissionTimeout,
    MissionTransferError,
)
from mbpf_uav.items import MissionItemInt, MissionType
from mbpf_uav.mavlink.link import Endpoint, check_endpoint, parse_endpoint
from mbpf_uav.mavlink.mission_protocol import TYPE_NAMES, Progress, UploadReport


def release_mavsdk(owner: Any) -> None:
    """Destroy ``owner._sdk`` and ``owner._config`` (native MAVSDK objects) once, in that order."""
    sdk, owner._sdk = getattr(owner, "_sdk", None), None
    if sdk is not None:
        sdk.destroy()
    cfg, owner._config = getattr(owner, "_config", None), None
    if cfg is not None:
        cfg.destroy()

_UPLOAD = {0: "upload_mission_async", 1: "upload_geofence_async", 2: "upload_rally_points_async"}
_DOWNLOAD = {0: "download_mission_async", 1: "download_geofence_async", 2: "download_rallypoints_async"}


def mavsdk_module() -> Any:
    """The ``mavsdk`` module: the extra installed (else MissingExtraError) and the 4.x native binding."""
    from mbpf_uav.extras import require

    require("mavsdk", "the MAVSDK backend")
    import mavsdk  # imported lazily: only the MAVSDK backend pays for the native library

    major = int(str(getattr(mavsdk, "__version__", "0")).split(".")[0] or 0)
    if major != 4:
        raise ConnectError(
            f"--backend mavsdk needs the native binding mavsdk>=4,<5 (found {mavsdk.__version__})"
        )
    return mavsdk


def open_autopilot(owner: Any, endpoint: Endpoint, *, sysid: int, compid: int, heartbeat_timeout_s: float,
                   target_system: int | None) -> Any:
    """Start MAVSDK as ground station ``sysid``/``compid`` on ``endpoint``; the autopilot's ``System``.

    The ids go to ``Configuration.create_manual(sysid, compid, True)``: MAVSDK
    then sends its heartbeat, and everything else, from exactly those ids.
    The native objects are kept on ``owner`` (``_config``, ``_sdk``) for
    :func:`release_mavsdk`, which runs here too when this fails.

    Raises
    ------
    ConnectError
        The endpoint does not open, no autopilot heartbeat (from ``target_system``
        when given) within ``heartbeat_timeout_s``.
    """
    mavsdk = mavsdk_module()
    owner._config = mavsdk.Configuration.create_manual(int(sysid), int(compid), True)
    owner._sdk = sdk = mavsdk.Mavsdk(owner._config)
    try:
        result = sdk.add_any_connection(endpoint.mavsdk_url)
        if int(result) != 0:
            raise ConnectError(f"MAVSDK cannot open {endpoint.mavsdk_url}: {result!r}")
        system = sdk.first_autopilot(heartbeat_timeout_s)
        if system is None:
            raise ConnectError(
                f"no heartbeat from any autopilot at {endpoint} within {heartbeat_timeout_s:g} s"
                " (MAVSDK backend)"
            )
        if target_system is not None:
            system = _system_with_id(sdk, system, target_system, heartbeat_timeout_s, endpoint)
    except BaseException:
        release_mavsdk(owner)
        raise
    return system


def _system_with_id(sdk: Any, first: Any, sysid: int, timeout_s: float, endpoint: Endpoint) -> Any:
    """The system whose id is ``sysid`` (``--target-system``), heard within ``timeout_s``."""
    deadline = time.monotonic() + timeout_s
    while True:
        systems = [first, *sdk.get_systems()]
        for system in systems:
            if int(system.get_system_id()) == sysid:
                return system
        if time.monotonic() >= deadline:
            heard = sorted({int(x.get_system_id()) for x in systems})
            raise ConnectError(f"no heartbeat from system {sysid} at {endpoint} within"
                               f" {timeout_s:g} s (heard system {', '.join(map(str, heard))}; MAVSDK backend)")
        time.sleep(0.1)


class MavsdkLink:
    """One MAVSDK instance connected to one autopilot (use :func:`connect`)."""

    def __init__(self, *, endpoint: Endpoint, sysid: int, compid: int, heartbeat_timeout_s: float,
                 target_system: int | None = None) -> None:
        mavsdk = mavsdk_module()
        from mavsdk.plugins.mission_raw.mission_raw import MissionRaw

        mavsdk.log_subscribe(self._log)  # keep MAVSDK's console chatter off our stdout
        self.endpoint = endpoint
        self.sysid, self.compid = int(sysid), int(compid)
        self.log: list[str] = []
        system = open_autopilot(self, endpoint, sysid=sysid, compid=compid,
                                heartbeat_timeout_s=heartbeat_timeout_s, target_system=target_system)
        self._system = system
        self.target_system = int(system.get_system_id())
        kind = system.autopilot_type().name.lower()
        self.autopilot = profile_for(kind).name  # ardupilot, px4 or generic
        self.raw = MissionRaw(system)

    def _log(self, level: Any, message: str, file: Any, line: int) -> bool:
        self.log.append(f"{getattr(level, 'name', level)}: {message}")
        del self.log[:-50]
        return True

    def close(self) -> None:
        release_mavsdk(self)

    def __enter__(self) -> MavsdkLink:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()


def connect(
    url: str | Endpoint, *, sysid: int = 255, compid: int = 190, heartbeat_timeout_s: float = 10.0,
    target_system: int | None = None,
) -> MavsdkLink:
    """Open ``url`` with MAVSDK and wait for the first autopilot (or the one ``target_system``)."""
    endpoint = check_endpoint(url if isinstance(url, Endpoint) else parse_endpoint(url))
    return MavsdkLink(endpoint=endpoint, sysid=sysid, compid=compid, heartbeat_timeout_s=heartbeat_timeout_s,
                      target_system=target_system)


def _to_raw(item: MissionItemInt) -> Any:
    from mavsdk.plugins.mission_raw.mission_raw import MissionItem

    return MissionItem(
        seq=item.seq, frame=int(item.frame), command=int(item.command), current=int(item.current),
        autocontinue=int(item.autocontinue), param1=float(item.param1), param2=float(item.param2),
        param3=float(item.param3), param4=float(item.param4), x=int(item.x), y=int(item.y),
        z=float(item.z), mission_type=int(item.mission_type),
    )


def _from_raw(raw: Any, mission_type: int) -> MissionItemInt:
    return MissionItemInt(
        seq=int(raw.seq), frame=int(raw.frame), command=int(raw.command), current=int(raw.current),
        autocontinue=int(raw.autocontinue), param1=float(raw.param1), param2=float(raw.param2),
        param3=float(raw.param3), param4=float(raw.param4), x=int(raw.x), y=int(raw.y),
        z=float(raw.z), mission_type=mission_type,
    )


def _wait(link: MavsdkLink, done: threading.Event, timeout_s: float, what: str, cancel: Any) -> None:
    deadline = time.monotonic() + timeout_s
    try:
        while not done.wait(0.05):
            if time.monotonic() > deadline:
                cancel()
                raise MissionTimeout(f"{what}: MAVSDK gave no result within {timeout_s:g} s")
    except KeyboardInterrupt:
        cancel()
        raise MissionCancelled(f"{what} cancelled (Ctrl-C)") from None


def _raise_for(result: Any, what: str, link: MavsdkLink, mission_type: int) -> None:
    name = getattr(result, "name", str(result))
    if name == "SUCCESS":
        return
    hint = f"; MAVSDK said: {link.log[-1]}" if link.log else ""
    if name == "TIMEOUT":
        raise MissionTimeout(f"{what}: vehicle stopped answering (MAVSDK TIMEOUT){hint}")
    if name == "TRANSFER_CANCELLED":
        raise MissionCancelled(f"{what}: transfer cancelled{hint}")
    code = _MAVSDK_RESULTS.get(name)
    if name in ("BUSY", "DENIED"):
        raise MissionRejected(f"{what}: vehicle is busy (MAVSDK {name}){hint}", result=code,
                              mission_type=mission_type, busy=True)
    raise MissionRejected(f"{what}: MAVSDK answered {name}{hint}", result=code, mission_type=mission_type)


# MAVSDK MissionRaw results that stand for exactly one MAV_MISSION_RESULT (the others,
# e.g. ERROR or INVALID_ARGUMENT, stand for several or for none: MissionRejected.result is None).
_MAVSDK_RESULTS = {"TOO_MANY_MISSION_ITEMS": 4, "UNSUPPORTED": 3, "INVALID_SEQUENCE": 13, "DENIED": 14}


def upload(
    link: MavsdkLink,
    items: Sequence[MissionItemInt],
    mission_type: int | None = None,
    *,
    progress: Progress | None = None,
    timeout_s: float = 120.0,
) -> UploadReport:
    """Upload ``items`` through mission_raw; same errors as the pymavlink backend."""
    mtype = int(items[0].mission_type if mission_type is None and items else mission_type or 0)
    if any(int(it.mission_type) != mtype for it in items):
        raise MissionTransferError("all items of one upload must share a mission_type")
    sendable = [replace(it, current=1 if i == 0 else 0) for i, it in enumerate(items)]
    raws = [_to_raw(it) for it in sendable]
    what = f"{TYPE_NAMES.get(mtype, mtype)} upload"
    done = threading.Event()
    out: dict[str, Any] = {}

    def finished(result: Any, *_: Any) -> None:
        out["result"] = result
        done.set()

    start = time.monotonic()
    getattr(link.raw, _UPLOAD[mtype])(raws, finished)
    _wait(link, done, timeout_s, what, _cancel_upload(link))
    _raise_for(out["result"], what, link, mtype)
    if progress is not None:
        progress(len(items), len(items))
    return UploadReport(
        mission_type=mtype, count=len(items), elapsed_s=time.monotonic() - start,
        items_sent=len(items), proactive_resends=0, count_sends=1, ack_received=True,
    )


def _cancel_upload(link: MavsdkLink) -> Any:
    def cancel() -> None:
        try:
            link.raw.cancel_mission_upload()
        except Exception:  # noqa: BLE001  (nothing to cancel any more)
            pass

    return cancel


def download(
    link: MavsdkLink,
    mission_type: int = MissionType.MISSION,
    *,
    progress: Progress | None = None,
    timeout_s: float = 120.0,
) -> list[MissionItemInt]:
    """Read ``mission_type`` back through mission_raw."""
    mtype = int(mission_type)
    what = f"{TYPE_NAMES.get(mtype, mtype)} download"
    done = threading.Event()
    out: dict[str, Any] = {}

    def finished(result: Any, data: Any, *_: Any) -> None:
        out["result"], out["items"] = result, data
        done.set()

    def cancel() -> None:
        try:
            link.raw.cancel_mission_download()
        except Exception:  # noqa: BLE001
            pass

    getattr(link.raw, _DOWNLOAD[mtype])(finished)
    _wait(link, done, timeout_s, what, cancel)
    if getattr(out["result"], "name", "") == "NO_MISSION_AVAILABLE":
        return []
    _raise_for(out["result"], what, link, mtype)
    items = [_from_raw(r, mtype) for r in out["items"]]
    if progress is not None:
        progress(len(items), len(items))
    return items


def clear(link: MavsdkLink, mission_type: int = MissionType.MISSION, *, timeout_s: float = 30.0) -> None:
    """Clear one mission type on the vehicle.

    The mission goes through mission_raw's ``clear_mission``. MAVSDK has no
    clear for fence and rally in mission_raw, and refuses to upload an empty
    list (NO_MISSION_AVAILABLE), so those get the protocol's own
    MISSION_CLEAR_ALL with their mission_type through the mavlink_direct
    plugin, resent until the vehicle's MISSION_ACK for that type arrives.
    """
    mtype = int(mission_type)
    what = f"{TYPE_NAMES.get(mtype, mtype)} clear"
    if mtype != MissionType.MISSION:
        _clear_all_direct(link, mtype, what, timeout_s)
        return
    done = threading.Event()
    out: dict[str, Any] = {}

    def finished(result: Any, *_: Any) -> None:
        out["result"] = result
        done.set()

    link.raw.clear_mission_async(finished)
    _wait(link, done, timeout_s, what, lambda: None)
    _raise_for(out["result"], what, link, mtype)


_CLEAR_RESEND_S = 0.3  # MISSION_CLEAR_ALL resend period until its ACK arrives


def _clear_all_direct(link: MavsdkLink, mtype: int, what: str, timeout_s: float) -> None:
    import json

    from mavsdk.plugins.mavlink_direct.mavlink_direct import MavlinkDirect, MavlinkMessage

    direct = MavlinkDirect(link._system)  # noqa: SLF001  (the link's own system)
    acks: list[int] = []
    got = threading.Event()

    def on_ack(msg: Any, *_: Any) -> None:
        fields = json.loads(msg.fields_json or "{}")
        if int(fields.get("mission_type", 0)) == mtype and int(msg.system_id) == link.target_system:
            acks.append(int(fields.get("type", 1)))
            got.set()

    handle = direct.subscribe_message("MISSION_ACK", on_ack)
    request = MavlinkMessage(
        message_name="MISSION_CLEAR_ALL", system_id=link.sysid, component_id=link.compid,
        target_system_id=link.target_system, target_component_id=1,
        fields_json=json.dumps({"target_system": link.target_system, "target_component": 1,
                                "mission_type": mtype}))
    deadline = time.monotonic() + timeout_s
    try:
        while not got.is_set():
            if time.monotonic() > deadline:
                raise MissionTimeout(f"{what}: no MISSION_ACK within {timeout_s:g} s (MAVSDK mavlink_direct)")
            direct.send_message(request)
            got.wait(_CLEAR_RESEND_S)
    except KeyboardInterrupt:
        raise MissionCancelled(f"{what} cancelled (Ctrl-C)") from None
    finally:
        direct.unsubscribe_message(handle)
        direct.destroy()
    if acks[0] != 0:
        from mbpf_uav.mavlink.mission_protocol import result_name

        raise MissionRejected(f"vehicle answered {result_name(acks[0])} to the {what}", result=acks[0],
                              mission_type=mtype)


def read_param(link: MavsdkLink, name: str) -> float:
    """A parameter's value through MAVSDK's param plugin (float first, then integer)."""
    from mavsdk.plugins.param.param import Param
    from mavsdk.plugins.param.param import ParamError as MavsdkParamError

    from mbpf_uav.mavlink.params import ParamError

    plugin = Param(link._system)  # noqa: SLF001  (the link's own system)
    try:
        try:
            return float(plugin.get_param_float(name))
        except MavsdkParamError as exc:
            if getattr(exc.result, "name", "") != "WRONG_TYPE":
                raise ParamError(f"the vehicle did not tell {name} (MAVSDK {exc.result.name})") from None
        try:
            return float(plugin.get_param_int(name))
        except MavsdkParamError as exc:
            raise ParamError(f"the vehicle did not tell {name} (MAVSDK {exc.result.name})") from None
    finally:
        plugin.destroy()


def read_home(link: MavsdkLink, timeout_s: float) -> Any:
    """The vehicle's home through MAVSDK's telemetry plugin (a GeoOrigin), or None within ``timeout_s``.

    MAVSDK keeps the last HOME_POSITION it heard (NaN before any); polled every 50 ms.
    """
    import math

    from mavsdk.plugins.telemetry.telemetry import Telemetry

    from mbpf_uav.geo import GeoOrigin

    plugin = Telemetry(link._system)  # noqa: SLF001  (the link's own system)
    try:
        deadline = time.monotonic() + timeout_s
        while True:
            home = plugin.home()
            lat, lon = float(home.latitude_deg), float(home.longitude_deg)
            if math.isfinite(lat) and math.isfinite(lon) and (lat or lon):
                alt = float(home.absolute_altitude_m)
                return GeoOrigin(lat_deg=lat, lon_deg=lon, alt_amsl_m=alt if math.isfinite(alt) else 0.0)
            if time.monotonic() >= deadline:
                return None
            time.sleep(0.05)
    finally:
        plugin.destroy()
