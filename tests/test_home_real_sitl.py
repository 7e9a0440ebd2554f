"""The real ArduCopter and PX4 answer the HOME_POSITION request as the far-home check expects.

Each starts its own vehicle on instance :data:`INSTANCE` with a home 12 km from the shipped
missions' home; ``upload`` of a shipped mission is then refused (exit 1) with the vehicle's
mission untouched, and with ``--force`` goes through. Skipped without ``MBPF_SITL_TOOLS``.
"""

from __future__ import annotations

import time
from collections.abc import Iterator
from pathlib import Path

import pytest
import real_sitl

from mbpf_uav.cli import main
from mbpf_uav.geo import GeoOrigin

INSTANCE = 12  # our own vehicles: ArduCopter tcp 5880, PX4's API link udp 14552
EXAMPLE = str(Path(__file__).resolve().parents[1] / "missions" / "example.yaml")  # home: CMAC
FAR_HOME = (-35.253261, 149.165230, 584.0)  # 12.2 km north of CMAC
HOME_WAIT_S = 90.0  # a fresh SITL has no home until its GPS fix (and EKF origin)
BUSY_WAIT_S = 120.0  # another run's vehicle on our instance: wait for it to go, never stop it


def _start(kind: str, run_dir: Path) -> real_sitl.RealSitl:
    why = real_sitl.missing_reason(kind)
    if why:
        pytest.skip(why)
    deadline = time.monotonic() + BUSY_WAIT_S
    while True:  # bounded by the deadline
        busy = real_sitl.busy_port(kind, INSTANCE)
        if not busy:
            break
        if time.monotonic() > deadline:
            pytest.fail(f"{kind} instance {INSTANCE} stayed busy for {BUSY_WAIT_S:g} s: {busy}")
        time.sleep(2.0)  # someone else's vehicle: its ports are free once it stops
    if kind == "arducopter":
        return real_sitl.start_arducopter(run_dir, home=FAR_HOME, speedup=5, instance=INSTANCE)
    return real_sitl.start_px4(run_dir, home=FAR_HOME, instance=INSTANCE)


@pytest.fixture(params=[pytest.param("arducopter", marks=pytest.mark.ardupilot_sitl),
                        pytest.param("px4", marks=pytest.mark.px4_sitl)])
def vehicle(request, tmp_path) -> Iterator[tuple[str, list[str]]]:
    """The kind and the --connect (and, for PX4, --target-system) options that reach it."""
    sitl = _start(request.param, tmp_path / request.param)
    try:
        if request.param == "arducopter":
            yield request.param, ["--connect", sitl.connect]
        else:  # its API link, never the GCS link every PX4 sends to (14550); PX4's SITL is system I + 1
            yield request.param, ["--connect", sitl.api_connect, "--target-system", str(INSTANCE + 1)]
    finally:
        sitl.stop()


def _wait_home(link: list[str]) -> tuple[GeoOrigin, int]:
    """The vehicle's home once it has one, and how many requests went unanswered before."""
    from mbpf_uav.mavlink.session import connect, vehicle_home

    unanswered = 0
    deadline = time.monotonic() + HOME_WAIT_S
    target = int(link[3]) if len(link) > 2 else None
    with connect(link[1], target_system=target, heartbeat_timeout_s=60) as session:
        while time.monotonic() < deadline:  # each request waits at most 2 s
            home = vehicle_home(session)
            if home is not None:
                return home, unanswered
            unanswered += 1
    pytest.fail(f"no HOME_POSITION from {link[1]} within {HOME_WAIT_S:g} s")


def test_the_vehicle_reports_its_home_and_a_far_mission_is_refused(vehicle, capsys):
    kind, link = vehicle
    home, unanswered = _wait_home(link)
    with capsys.disabled():  # what the README quotes
        print(f"\n{kind}: HOME_POSITION {home} after {unanswered} unanswered request(s)")
    assert (home.lat_deg, home.lon_deg) == pytest.approx(FAR_HOME[:2], abs=1e-5)
    capsys.readouterr()
    code = main(["upload", EXAMPLE, *link, "--heartbeat-timeout", "30", "--quiet"])
    err = capsys.readouterr().err
    assert code == 1, err
    assert "the mission's home is 12.2 km from the vehicle's home at" in err and "nothing was sent" in err
    code = main(["upload", EXAMPLE, *link, "--heartbeat-timeout", "30", "--quiet", "--force"])
    err = capsys.readouterr().err
    assert code == 0, err
    assert "uploading anyway (--force)" in err
