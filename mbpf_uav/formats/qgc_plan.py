"""QGroundControl ``.plan`` files (JSON): mission, geofence and rally points.

Layout (QGC's "Plan File Format"): ``fileType`` "Plan", ``version`` 1,
``groundStation``; ``mission`` {``version`` 2, ``firmwareType`` (MAV_AUTOPILOT:
3 ArduPilot, 12 PX4, 0 generic), ``vehicleType`` (2 quadrotor),
``cruiseSpeed``, ``hoverSpeed``, ``plannedHomePosition`` [lat, lon, alt AMSL],
``items`` [SimpleItem...]}; ``geoFence`` {``version`` 2, ``polygons``
[{``inclusion``, ``polygon`` [[lat, lon]...], ``version`` 1}], ``circles``
[{``circle`` {``center`` [lat, lon], ``radius``}, ``inclusion``, ``version`` 1}]};
``rallyPoints`` {``version`` 2, ``points`` [[lat, lon, alt]...]}.

A SimpleItem: ``type``, ``command``, ``frame``, ``params`` (7 numbers, ``null``
for NaN), ``autoContinue``, ``doJumpId`` (1-based), and for items with a
position ``Altitude``, ``AltitudeMode`` (1 relative, 2 AMSL, 4 terrain frame)
and ``AMSLAltAboveTerrain`` (null). The home item is not an item in a
``.plan``: ArduPilot's seq 0 is ``plannedHomePosition``. Fence polygons come
before circles in a ``.plan``, so our fence lists keep that order.
"""

from __future__ import annotations

import json
import math
from collections.abc import Sequence
from typing import Any

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import FormatError
from mbpf_uav.formats import (
    atomic_write_text,
    check_command,
    check_params,
    check_position,
    file_frame,
    file_params_5_6,
    has_position,
    item_xy,
    read_text,
    record_frame,
)
from mbpf_uav.geo import GeoOrigin, deg_to_e7
from mbpf_uav.items import Cmd, Frame, MissionItemInt, MissionLists, MissionType

_FIRMWARE = {"ardupilot": 3, "px4": 12}
_AUTOPILOT = {3: "ardupilot", 12: "px4"}
_VEHICLE_QUADROTOR = 2
_ALTITUDE_MODE = {3: 1, 0: 2, 10: 4}  # file frame -> QGC AltitudeMode (relative, AMSL, terrain frame)
_RALLY_VERSIONS = (2, 3)  # QGroundControl writes 2 (3 in newer builds); same layout
_OLD_VERSION = 1  # geofence / rally version 1: QGroundControl ignores it, and so do we (with a warning)


def _whole(v: float) -> int | float:
    """``5`` for 5.0: Mission Planner's Json.NET reads ``cruiseSpeed``/``hoverSpeed`` as integers."""
    v = float(v)
    return int(v) if v.is_integer() else v


def _param(v: float) -> float | None:
    return None if math.isnan(v) else float(v)


def _simple_item(it: MissionItemInt, jump_id: int) -> dict[str, Any]:
    frame = file_frame(it.frame)
    out: dict[str, Any] = {}
    if has_position(it.command):
        out["AMSLAltAboveTerrain"] = None
        out["Altitude"] = float(it.z)
        out["AltitudeMode"] = _ALTITUDE_MODE.get(frame, 1)
    out.update({
        "autoContinue": bool(it.autocontinue),
        "command": int(it.command),
        "doJumpId": jump_id,
        "frame": frame,
        "params": [_param(it.param1), _param(it.param2), _param(it.param3), _param(it.param4),
                   *file_params_5_6(it.command, it.x, it.y), float(it.z)],
        "type": "SimpleItem",
    })
    return out


def _jump_to_id(it: MissionItemInt, home_in_list: bool) -> MissionItemInt:
    """A DO_JUMP as a ``.plan`` holds it: param1 is its target's ``doJumpId`` (item index + 1), not a seq.

    QGroundControl numbers items from 1 after the planned home (``doJumpId``)
    and turns a DO_JUMP's param1 into the vehicle's seq on upload (one less
    for PX4, which has no home item). ArduPilot's seq already counts its home.
    """
    if int(it.command) != Cmd.DO_JUMP or home_in_list:
        return it
    from dataclasses import replace

    return replace(it, param1=float(int(it.param1) + 1))


def _fence_json(fence: Sequence[MissionItemInt]) -> dict[str, Any]:
    polygons, circles = [], []
    k = 0
    while k < len(fence):
        it = fence[k]
        if it.command in (Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION, Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION):
            n = int(it.param1)
            group = fence[k : k + n]
            if n < 3 or len(group) < n or any(g.command != it.command for g in group):
                raise FormatError(f"fence item {k}: polygon of {n} vertices is incomplete")
            polygons.append({"inclusion": it.command == Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION,
                             "polygon": [[g.x / 1e7, g.y / 1e7] for g in group], "version": 1})
            k += n
        elif it.command in (Cmd.NAV_FENCE_CIRCLE_INCLUSION, Cmd.NAV_FENCE_CIRCLE_EXCLUSION):
            circles.append({"circle": {"center": [it.x / 1e7, it.y / 1e7], "radius": float(it.param1)},
                            "inclusion": it.command == Cmd.NAV_FENCE_CIRCLE_INCLUSION, "version": 1})
            k += 1
        else:
            raise FormatError(f"fence item {k}: command {it.command} is not a fence command")
    return {"circles": circles, "polygons": polygons, "version": 2}


def plan_text(*, mission: Sequence[MissionItemInt], fence: Sequence[MissionItemInt] = (),
              rally: Sequence[MissionItemInt] = (), autopilot: str | None, home: GeoOrigin | None = None,
              cruise_speed_m_s: float | None = None) -> str:
    """The ``.plan`` JSON for records shaped for ``autopilot`` (ArduPilot: home at seq 0)."""
    body = list(mission)
    planned_home = None
    home_in_list = profile_for(autopilot).home_at_seq0
    if home_in_list and body:
        h = body.pop(0)
        planned_home = [h.x / 1e7, h.y / 1e7, float(h.z)]
    elif home is not None:
        planned_home = [home.lat_deg, home.lon_deg, float(home.alt_amsl_m)]
    if planned_home is None:  # QGC needs one; the first position of the mission is the best guess
        first = next((it for it in body if has_position(it.command) and (it.x or it.y)), None)
        planned_home = [first.x / 1e7, first.y / 1e7, 0.0] if first else [0.0, 0.0, 0.0]
    speed = cruise_speed_m_s
    if speed is None:
        speed = next((it.param2 for it in body if it.command == Cmd.DO_CHANGE_SPEED), 5.0)
    doc = {
        "fileType": "Plan",
        "geoFence": _fence_json(fence),
        "groundStation": "mbpf-uav",
        "mission": {
            "cruiseSpeed": _whole(speed),
            "firmwareType": _FIRMWARE.get(autopilot or "", 0),
            "globalPlanAltitudeMode": 1,
            "hoverSpeed": _whole(speed),
            "items": [_simple_item(_jump_to_id(it, home_in_list), i + 1) for i, it in enumerate(body)],
            "plannedHomePosition": planned_home,
            "vehicleType": _VEHICLE_QUADROTOR,
            "version": 2,
        },
        "rallyPoints": {"points": [[r.x / 1e7, r.y / 1e7, float(r.z)] for r in rally], "version": 2},
        "version": 1,
    }
    return json.dumps(doc, indent=4, allow_nan=False) + "\n"


def mission_plan_text(plan) -> str:
    """The ``.plan`` JSON of a MissionPlan."""
    return plan_text(mission=plan.mission, fence=plan.fence, rally=plan.rally, autopilot=plan.autopilot,
                     home=plan.origin, cruise_speed_m_s=plan.options.cruise_speed_m_s)


def write_plan(plan, path, *, force: bool = False):
    """Write a MissionPlan as ``.plan`` (atomically)."""
    return atomic_write_text(path, mission_plan_text(plan), force=force)


def write_plan_items(path, *, mission, fence=(), rally=(), autopilot=None, home=None, force: bool = False):
    """Write records (e.g. read back from a vehicle) as ``.plan``."""
    ap = autopilot if autopilot in _FIRMWARE else None
    return atomic_write_text(path, plan_text(mission=mission, fence=fence, rally=rally, autopilot=ap, home=home),
                             force=force)


# --------------------------------------------------------------------------- reading


class _R:
    def __init__(self, source: str) -> None:
        self.source = source
        self.warnings: list[str] = []

    def warn(self, where: str, msg: str) -> None:
        self.warnings.append(f"{self.source}: {where}: {msg}")

    def fail(self, where: str, msg: str) -> FormatError:
        return FormatError(f"{self.source}: {where}: {msg}")

    def get(self, obj: Any, key: str, where: str, kind, *, required: bool = True, default: Any = None):
        if not isinstance(obj, dict):
            raise self.fail(where, f"must be an object (got {type(obj).__name__})")
        if key not in obj:
            if required:
                raise self.fail(f"{where}.{key}" if where else key, "is required")
            return default
        v = obj[key]
        ok = isinstance(v, kind) and not (kind in (int, float, (int, float)) and isinstance(v, bool))
        if not ok:
            raise self.fail(f"{where}.{key}" if where else key, f"has the wrong type ({type(v).__name__})")
        return v

    def number(self, v: Any, where: str, *, null_ok: bool = False) -> float:
        if v is None and null_ok:
            return math.nan
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            raise self.fail(where, f"must be a number (got {json.dumps(v)})")
        return float(v)

    def latlon(self, v: Any, where: str, n: int) -> list[float]:
        if not isinstance(v, list) or len(v) != n:
            raise self.fail(where, f"must be a list of {n} numbers (got {json.dumps(v)})")
        vals = [self.number(x, f"{where}[{i}]") for i, x in enumerate(v)]
        check_position(vals[0], vals[1], vals[2] if n > 2 else 0.0, f"{self.source}: {where}")
        return vals


def read_plan(path) -> MissionLists:
    """Read a QGroundControl ``.plan``; FormatError names the file and the item."""
    source, text = read_text(path)
    r = _R(source)
    try:
        doc = json.loads(text)
    except json.JSONDecodeError as exc:
        raise FormatError(f"{source}: line {exc.lineno}: invalid JSON ({exc.msg})") from None
    if not isinstance(doc, dict) or doc.get("fileType") != "Plan":
        got = doc.get("fileType") if isinstance(doc, dict) else type(doc).__name__
        raise FormatError(f"{source}: fileType: expected \"Plan\" (got {json.dumps(got)})")
    if r.get(doc, "version", "", int) != 1:
        raise r.fail("version", f"expected 1 (got {doc['version']})")
    m = r.get(doc, "mission", "", dict)
    if r.get(m, "version", "mission", int) != 2:
        raise r.fail("mission.version", f"expected 2 (got {m['version']})")
    firmware = r.get(m, "firmwareType", "mission", int, required=False, default=0)
    autopilot = _AUTOPILOT.get(firmware)
    hp = r.latlon(r.get(m, "plannedHomePosition", "mission", list), "mission.plannedHomePosition", 3)
    home = GeoOrigin(lat_deg=hp[0], lon_deg=hp[1], alt_amsl_m=hp[2])
    raw_items = r.get(m, "items", "mission", list)

    body: list[MissionItemInt] = []
    for i, raw in enumerate(raw_items):
        body.append(_read_item(r, raw, f"mission.items[{i}]", seq=len(body)))
    home_in_list = profile_for(autopilot).home_at_seq0
    body = _jump_targets(r, raw_items, body, first_seq=1 if home_in_list else 0)
    if home_in_list:
        from mbpf_uav.mission import home_item

        mission = tuple([home_item(home)] + [MissionItemInt(**{**_fields(it), "seq": it.seq + 1}) for it in body])
    else:
        mission = tuple(body)

    fence = _read_fence(r, doc.get("geoFence"))
    rally = _read_rally(r, doc.get("rallyPoints"))
    return MissionLists(mission=mission, fence=fence, rally=rally, autopilot=autopilot, home=home, source=source,
                         warnings=tuple(r.warnings))


def _jump_targets(r: _R, raw_items: list, body: list[MissionItemInt], *, first_seq: int) -> list[MissionItemInt]:
    """Each DO_JUMP's param1 (the target's ``doJumpId`` in a ``.plan``) as the target's seq in the list.

    As QGroundControl loads a plan: the target is the item whose ``doJumpId``
    matches (an item without one has its index + 1), and a DO_JUMP naming
    no item is an error. ``first_seq``: the seq of the first item (1 when the
    list holds ArduPilot's home at seq 0).
    """
    if not any(int(it.command) == Cmd.DO_JUMP for it in body):
        return body
    from dataclasses import replace

    ids: dict[int, int] = {}
    for i, raw in enumerate(raw_items):
        jump_id = raw.get("doJumpId", i + 1) if isinstance(raw, dict) else i + 1
        if isinstance(jump_id, bool) or not isinstance(jump_id, int):
            raise r.fail(f"mission.items[{i}].doJumpId", f"must be a whole number (got {json.dumps(jump_id)})")
        ids.setdefault(jump_id, i)
    out = []
    for i, it in enumerate(body):
        if int(it.command) == Cmd.DO_JUMP:
            wanted = it.param1
            if not float(wanted).is_integer() or int(wanted) not in ids:
                raise r.fail(f"mission.items[{i}].params[0]", f"DO_JUMP to doJumpId {wanted:g}: no item has it")
            it = replace(it, param1=float(ids[int(wanted)] + first_seq))
        out.append(it)
    return out


def _item_params(r: _R, raw: dict[str, Any], where: str) -> list[Any]:
    """The 7 params of an item in any of QGroundControl's item forms (as ``MissionItem::load``).

    Form 1: ``param1``..``param4`` keys (type ``missionItem``) and ``coordinate``;
    form 2: ``params`` of 4 and ``coordinate`` [lat, lon, alt]; form 3: ``params`` of 7.
    """
    if "params" in raw:
        params = list(r.get(raw, "params", where, list))
    else:
        params = [r.get(raw, f"param{k}", where, (int, float)) for k in range(1, 5)]
    if "coordinate" in raw:
        coord = r.get(raw, "coordinate", where, list)
        if len(coord) != 3:
            raise r.fail(f"{where}.coordinate", f"must be [lat, lon, alt] (got {json.dumps(coord)})")
        params = params + coord
    if len(params) != 7:
        raise r.fail(f"{where}.params", f"expected 7 params, got {len(params)}")
    return params


def _read_item(r: _R, raw: Any, where: str, *, seq: int) -> MissionItemInt:
    kind = r.get(raw, "type", where, str)
    if kind == "ComplexItem":
        what = raw.get("complexItemType", "complex item")
        raise r.fail(f"{where}.type", f"a ComplexItem ({what}) is not supported: in QGroundControl, convert it"
                                      " to waypoints first (\"Convert to simple waypoints\"), then save the plan")
    if kind not in ("SimpleItem", "missionItem"):
        raise r.fail(f"{where}.type", f"{kind!r} is not supported (only SimpleItem)")
    full = f"{r.source}: {where}"
    command = check_command(r.get(raw, "command", where, int), full)
    frame = record_frame(r.get(raw, "frame", where, int), full)
    params_raw = _item_params(r, raw, where)
    if has_position(command) and any(p is None for p in params_raw[4:]):
        mode = raw.get("AltitudeMode")
        why = " (AltitudeMode 3: the altitude above terrain was never calculated)" if mode == 3 else ""
        raise r.fail(f"{where}.params", f"latitude, longitude or altitude is null{why}; set it in"
                                        " QGroundControl and save the plan again")
    params = [r.number(p, f"{where}.params[{k}]", null_ok=True) for k, p in enumerate(params_raw)]
    if not has_position(command):  # plain numbers: QGC writes null for unused ones
        params[4:] = [0.0 if math.isnan(p) else p for p in params[4:]]
    check_params(command, params[:4], full)
    if has_position(command):
        check_position(params[4], params[5], params[6], full)
    elif not math.isfinite(params[6]):
        raise FormatError(f"{full}: param7 is not finite ({params[6]})")
    x, y = item_xy(command, params[4], params[5], full)
    auto = r.get(raw, "autoContinue", where, bool, required=False, default=True)
    return MissionItemInt(seq=seq, frame=frame, command=command, current=int(seq == 0), autocontinue=int(auto),
                          param1=params[0], param2=params[1], param3=params[2], param4=params[3],
                          x=x, y=y, z=params[6])


def _fields(it: MissionItemInt) -> dict[str, Any]:
    return {k: getattr(it, k) for k in it.__dataclass_fields__}


def _fence_item(seq: int, command: int, lat: float, lon: float, param1: float) -> MissionItemInt:
    return MissionItemInt(seq=seq, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=command, current=int(seq == 0),
                          autocontinue=1, param1=param1, x=deg_to_e7(lat), y=deg_to_e7(lon), z=0.0,
                          mission_type=MissionType.FENCE)


def _read_fence(r: _R, gf: Any) -> tuple[MissionItemInt, ...]:
    if gf is None:
        return ()
    if not isinstance(gf, dict):
        raise r.fail("geoFence", "must be an object")
    version = r.get(gf, "version", "geoFence", int)
    if version == _OLD_VERSION:
        r.warn("geoFence", "version 1 (QGroundControl 3) is ignored, as QGroundControl does: no fence is loaded")
        return ()
    if version != 2:
        raise r.fail("geoFence.version", f"expected 2 (got {version})")
    items: list[MissionItemInt] = []
    for i, poly in enumerate(r.get(gf, "polygons", "geoFence", list, required=False, default=[])):
        where = f"geoFence.polygons[{i}]"
        inclusion = r.get(poly, "inclusion", where, bool, required=False, default=True)
        verts = r.get(poly, "polygon", where, list)
        if len(verts) < 3:
            raise r.fail(f"{where}.polygon", f"needs at least 3 vertices (got {len(verts)})")
        cmd = Cmd.NAV_FENCE_POLYGON_VERTEX_INCLUSION if inclusion else Cmd.NAV_FENCE_POLYGON_VERTEX_EXCLUSION
        for k, v in enumerate(verts):
            lat, lon = r.latlon(v, f"{where}.polygon[{k}]", 2)
            items.append(_fence_item(len(items), int(cmd), lat, lon, float(len(verts))))
    for i, circ in enumerate(r.get(gf, "circles", "geoFence", list, required=False, default=[])):
        where = f"geoFence.circles[{i}]"
        inclusion = r.get(circ, "inclusion", where, bool, required=False, default=True)
        c = r.get(circ, "circle", where, dict)
        lat, lon = r.latlon(r.get(c, "center", f"{where}.circle", list), f"{where}.circle.center", 2)
        radius = r.number(r.get(c, "radius", f"{where}.circle", (int, float)), f"{where}.circle.radius")
        if not math.isfinite(radius) or radius <= 0:
            raise r.fail(f"{where}.circle.radius", f"must be > 0 (got {radius})")
        cmd = Cmd.NAV_FENCE_CIRCLE_INCLUSION if inclusion else Cmd.NAV_FENCE_CIRCLE_EXCLUSION
        items.append(_fence_item(len(items), int(cmd), lat, lon, radius))
    return tuple(items)


def _read_rally(r: _R, rp: Any) -> tuple[MissionItemInt, ...]:
    if rp is None:
        return ()
    if not isinstance(rp, dict):
        raise r.fail("rallyPoints", "must be an object")
    version = r.get(rp, "version", "rallyPoints", int)
    if version == _OLD_VERSION:
        r.warn("rallyPoints", "version 1 is ignored, as QGroundControl does: no rally points are loaded")
        return ()
    if version not in _RALLY_VERSIONS:
        raise r.fail("rallyPoints.version", f"expected 2 or 3 (got {version})")
    items = []
    for i, p in enumerate(r.get(rp, "points", "rallyPoints", list, required=False, default=[])):
        lat, lon, alt = r.latlon(p, f"rallyPoints.points[{i}]", 3)
        items.append(MissionItemInt(seq=i, frame=Frame.GLOBAL_RELATIVE_ALT_INT, command=Cmd.NAV_RALLY_POINT,
                                    current=int(i == 0), autocontinue=1, x=deg_to_e7(lat), y=deg_to_e7(lon), z=alt,
                                    mission_type=MissionType.RALLY))
    return tuple(items)

