"""What the vehicle's own parameters mean for an upload: its RTL altitude and its fence switch.

* **RTL altitude.** A mission that ends in RTL is flown home by the
  autopilot, straight, at its own return altitude: ArduPilot's ``RTL_ALT``
  (centimetres), PX4's ``RTL_RETURN_ALT`` (metres). Before anything is sent
  the value is read from the vehicle and the return leg is checked with it
  (``mission_from_path`` refuses an unsafe leg); an unsafe one ends the
  upload with exit code 2 and nothing sent. Whatever the mission file says
  (``vehicle.rtl_alt_m``) the vehicle's value is the one used, and the report
  says which it was.
* **Fence on ArduPilot.** An uploaded fence is enforced only when
  ``FENCE_ENABLE`` is 1, ``FENCE_TYPE`` has the polygon bit (4: inclusion and
  exclusion polygons and circles) and ``FENCE_ACTION`` is not 0 (report
  only). After a fence upload these are read and the report says whether the
  fence will be enforced, with a clear warning when it will not.
* **Home.** A mission planned round another home (a wrong file, a wrong
  vehicle) would be flown where the vehicle is, far from the world it was
  proven against. Before anything is sent the vehicle's own home
  (HOME_POSITION) is compared with the mission's; farther apart than the
  limit, the upload is refused (exit 1) unless forced, and then warned
  about. A vehicle that reports no home yet (no GPS fix) is said in one
  warning, and the upload goes on.
"""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from mbpf_uav.autopilots import profile_for
from mbpf_uav.errors import FarHomeError, MissionBuildError, UnsafePathError
from mbpf_uav.items import Cmd
from mbpf_uav.mavlink.dialect import mavlink

FENCE_TYPE_POLYGON = mavlink.FENCE_TYPE_POLYGON  # ArduPilot FENCE_TYPE bit: polygon (and circle) fence items
FENCE_ACTION_NAMES = {0: "report only", 1: "RTL or land", 2: "always land", 3: "SmartRTL or RTL or land",
                      4: "brake or land", 5: "SmartRTL or land", 6: "guided", 7: "guided, throttle pass-through"}


def ends_in_rtl(mission) -> bool:
    return bool(mission) and int(mission[-1].command) == Cmd.NAV_RETURN_TO_LAUNCH


def vehicle_rtl_alt_m(session) -> tuple[float, str]:
    """The vehicle's return altitude above home (m) and the parameter it came from."""
    prof = profile_for(session.autopilot)
    if prof.rtl_alt_param is None:
        raise MissionBuildError(f"cannot tell the return altitude of a {session.autopilot} vehicle"
                                " (not ArduPilot or PX4): use end: land or end: loiter")
    raw = session.read_param(session.link, prof.rtl_alt_param)
    return raw * prof.rtl_alt_param_scale_m, prof.rtl_alt_param


def check_rtl(session, scenario, path) -> tuple[Any, dict[str, Any]]:
    """Build the mission of ``scenario`` with the vehicle's RTL altitude; refuse an unsafe return.

    Returns the plan and a report (``rtl_alt_m``, ``param``, ``file_rtl_alt_m``).

    Raises
    ------
    UnsafePathError
        The straight return at the vehicle's altitude is not clear of the obstacles.
    """
    from mbpf_uav.mission import mission_for_scenario

    value_m, param = vehicle_rtl_alt_m(session)
    report = {"rtl_alt_m": round(value_m, 3), "param": param, "file_rtl_alt_m": scenario.vehicle.rtl_alt_m,
              "source": "vehicle"}
    from mbpf_uav.flight import check_flight

    vehicle_opts = replace(scenario.vehicle, rtl_alt_m=value_m)
    if profile_for(session.autopilot).known:  # shaped (and its item limit) for the vehicle there
        vehicle_opts = replace(vehicle_opts, autopilot=session.autopilot)
    flight = check_flight(scenario.world, path, vehicle_opts, launch_xy=vehicle_opts.launch)
    if not flight.ok:
        raise UnsafePathError(f"the vehicle's {param} is {value_m:g} m above home: the flight is not safe:"
                              f" {flight.reason}; nothing was sent")
    plan = mission_for_scenario(replace(scenario, vehicle=vehicle_opts), path)
    return plan, report


def rtl_text(report: dict[str, Any]) -> str:
    said = report.get("file_rtl_alt_m")
    differs = f" (the mission file says {said:g} m)" if said is not None and abs(said - report["rtl_alt_m"]) > 1e-6 else ""
    checked = "" if report.get("checked", True) else "; not checked against a world (uploaded from a file)"
    return f"RTL at the vehicle's {report['param']} = {report['rtl_alt_m']:g} m above home{differs}{checked}"


def check_fence(session) -> dict[str, Any]:
    """Read ArduPilot's FENCE_ENABLE, FENCE_TYPE, FENCE_ACTION; say whether the fence is enforced."""
    from mbpf_uav.errors import LinkError

    out: dict[str, Any] = {}
    try:
        for name in ("FENCE_ENABLE", "FENCE_TYPE", "FENCE_ACTION"):
            out[name] = int(round(session.read_param(session.link, name)))
    except LinkError as exc:
        out.update(enforced=None, warning=f"could not read the fence parameters ({exc}): check that the"
                                          " fence is enabled before flying")
        return out
    problems = []
    if out["FENCE_ENABLE"] != 1:
        problems.append(f"FENCE_ENABLE is {out['FENCE_ENABLE']} (set it to 1)")
    if not out["FENCE_TYPE"] & FENCE_TYPE_POLYGON:
        problems.append(f"FENCE_TYPE {out['FENCE_TYPE']} lacks the polygon bit 4")
    if out["FENCE_ACTION"] == 0:
        problems.append("FENCE_ACTION is 0 (report only)")
    out["enforced"] = not problems
    out["action"] = FENCE_ACTION_NAMES.get(out["FENCE_ACTION"], f"action {out['FENCE_ACTION']}")
    out["warning"] = ("WARNING: the uploaded fence will NOT be enforced: " + "; ".join(problems)) if problems else ""
    return out


def fence_text(report: dict[str, Any]) -> str:
    if report.get("enforced"):
        return f"fence enforced (FENCE_ENABLE 1, FENCE_TYPE {report['FENCE_TYPE']}, on breach: {report['action']})"
    return report.get("warning", "")


HOME_TIMEOUT_S = 2.0  # how long a vehicle has to answer the HOME_POSITION request


def check_home(session, lat_deg: float, lon_deg: float, what: str, *, max_km: float, force: bool,
               timeout_s: float = HOME_TIMEOUT_S) -> dict[str, Any]:
    """Compare ``what`` (the mission's home, at ``lat_deg, lon_deg``) with the vehicle's own home.

    Returns the ``home_check`` report: ``vehicle_home`` ([lat, lon] or None),
    ``mission_home``, ``distance_km`` (None when the vehicle reports no home),
    ``max_km``, ``forced`` and ``warning`` (one line to show, or None).

    Raises
    ------
    FarHomeError
        Farther apart than ``max_km`` and not ``force`` (exit 1; nothing was sent).
    """
    from mbpf_uav.geo import distance_m
    from mbpf_uav.mavlink.session import vehicle_home

    report: dict[str, Any] = {"vehicle_home": None, "mission_home": [lat_deg, lon_deg], "distance_km": None,
                              "max_km": max_km, "forced": False, "warning": None}
    home = vehicle_home(session, timeout_s=timeout_s)
    if home is None:
        report["warning"] = (f"the vehicle reported no home (HOME_POSITION) within {timeout_s:g} s (no GPS fix"
                             f" yet?): {what} could not be compared with it")
        return report
    km = distance_m(lat_deg, lon_deg, home.lat_deg, home.lon_deg) / 1000.0
    report.update(vehicle_home=[home.lat_deg, home.lon_deg], distance_km=round(km, 3))
    if km <= max_km:
        return report
    text = (f"{what} is {km:.1f} km from the vehicle's home at {home.lat_deg:.6f},{home.lon_deg:.6f}"
            f" (more than --max-home-distance {max_km:g} km)")
    if not force:
        raise FarHomeError(f"{text}: a mission for another place or another vehicle? give --force to upload"
                           " anyway; nothing was sent")
    report.update(forced=True, warning=f"{text}; uploading anyway (--force)")
    return report
