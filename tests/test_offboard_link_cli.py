"""``offboard`` takes upload's link options and uses them: signing, our ids, the target system, the
heartbeat wait, --quiet; on both backends (MAVSDK with our ids, and refusing to sign).

Whole flights of the real command against the simulated vehicle over UDP on 127.0.0.1, judged by
what the vehicle heard and where it flew.
"""

from __future__ import annotations

import select
import socket
import threading
from pathlib import Path

import pytest
import yaml

from mbpf_uav.cli import main
from sitl_fixtures import SimVehicle
from sitl_fixtures.config import SimConfig

pytestmark = pytest.mark.slow  # whole flights on the simulated vehicle: end to end

SPEEDUP = 10.0
KEY = bytes(range(40, 72))
SHORT = {
    "name": "short-hop", "home": {"lat_deg": -35.363261, "lon_deg": 149.16523, "alt_amsl_m": 584.0},
    "start": [0, 0, 10], "goal": [30, 0, 10], "bounds": {"min": [-20, -20, 0], "max": [50, 20, 30]},
    "clearance_m": 2.0, "obstacles": [],
    "vehicle": {"cruise_speed_m_s": 5.0, "max_accel_m_s2": 2.0, "end": "loiter"},
}


@pytest.fixture
def mission(tmp_path, monkeypatch) -> str:
    monkeypatch.setenv("MBPF_UAV_STATE_DIR", str(tmp_path / "state"))  # signing timestamps
    path = tmp_path / "short.yaml"
    path.write_text(yaml.safe_dump(SHORT))
    return str(path)


def _flew_east(sim: SimVehicle) -> float:
    """How far east (m) the vehicle got (its ground truth: NED track)."""
    return max(east for _t, _n, east, _d in sim.track)


def _offboard(mission: str, connect: str, *extra: str) -> int:
    return main(["offboard", mission, "--connect", connect, "--time-scale", str(SPEEDUP), "--ignore-traffic",
                 *extra])


def test_a_signed_flight_from_our_ids_prints_nothing_with_quiet(mission, capsys):
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP, signing_key=KEY) as sim:
        code = _offboard(mission, f"udpout:127.0.0.1:{sim.port}", "--signing-key", KEY.hex(),
                         "--signing-link-id", "3", "--sysid", "200", "--compid", "191", "--quiet")
        out = capsys.readouterr()
        assert code == 0, out.err
        assert out.out == "" and out.err == ""  # --quiet: nothing on success
        assert sim.rejected_unsigned == 0
        assert sim.heard_from == {(200, 191)}  # every message from our ids
        assert (3, 200, 191) in sim.signing_streams  # signed, on our link id
        assert _flew_east(sim) > 25.0


def test_without_the_key_a_signing_vehicle_is_named_at_once(mission, capsys):
    with SimVehicle(autopilot="ardupilot", speedup=SPEEDUP, signing_key=KEY) as sim:
        code = _offboard(mission, f"udpout:127.0.0.1:{sim.port}")
        err = capsys.readouterr().err
        assert code == 3, err
        assert "signs its messages" in err and "--signing-key" in err
        assert not sim.armed


def test_the_heartbeat_wait_and_the_target_system_are_ours(mission, capsys):
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim:
        code = _offboard(mission, f"udpout:127.0.0.1:{sim.port}", "--target-system", "9",
                         "--heartbeat-timeout", "0.5")
        err = capsys.readouterr().err
        assert code == 3, err
        assert "no heartbeat from system 9" in err and "within 0.5 s" in err
        assert not sim.armed


class Relay:
    """One UDP port in front of several vehicles: a ground station there hears them all."""

    def __init__(self, ports: list[int]) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.port = self.sock.getsockname()[1]
        self.vehicles = [("127.0.0.1", p) for p in ports]
        self._gcs: tuple[str, int] | None = None
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.sock], [], [], 0.05)
            if not ready:
                continue
            data, addr = self.sock.recvfrom(65535)
            if addr in self.vehicles:
                if self._gcs is not None:
                    self.sock.sendto(data, self._gcs)
            else:
                self._gcs = addr
                for vehicle in self.vehicles:
                    self.sock.sendto(data, vehicle)

    def __enter__(self) -> Relay:
        self._thread.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.sock.close()


def test_with_two_autopilots_heard_the_target_system_is_the_one_that_flies(mission, capsys):
    one = SimConfig(autopilot="ardupilot", speedup=SPEEDUP, system_id=1)
    two = SimConfig(autopilot="ardupilot", speedup=SPEEDUP, system_id=2)
    with SimVehicle(config=one) as a, SimVehicle(config=two) as b, Relay([a.port, b.port]) as relay:
        code = _offboard(mission, f"udpout:127.0.0.1:{relay.port}", "--target-system", "2", "--quiet")
        err = capsys.readouterr().err
        assert code == 0, err
        assert _flew_east(b) > 25.0
        assert not a.armed and _flew_east(a) < 0.5  # system 1 never left the ground


def test_mavsdk_flies_from_our_ids(mission, capsys):
    pytest.importorskip("mavsdk")
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim:
        code = _offboard(mission, f"udpout://127.0.0.1:{sim.port}", "--backend", "mavsdk", "--sysid", "42",
                         "--compid", "191", "--quiet")
        out = capsys.readouterr()
        assert code == 0, out.err
        assert out.out == "" and out.err == ""
        assert sim.heard_from == {(42, 191)}  # MAVSDK spoke only as us (not its 245/190)
        assert _flew_east(sim) > 25.0


def test_mavsdk_uploads_from_our_ids(capsys):
    pytest.importorskip("mavsdk")
    example = str(Path(__file__).resolve().parents[1] / "missions" / "example.yaml")
    with SimVehicle(autopilot="px4") as sim:
        code = main(["upload", example, "--connect", f"udpout://127.0.0.1:{sim.port}", "--backend", "mavsdk",
                     "--sysid", "43", "--compid", "192", "--quiet"])
        assert code == 0, capsys.readouterr().err
        assert sim.heard_from == {(43, 192)}
        assert len(sim.stored_items(mission_type=0)) > 2


def test_mavsdk_waits_for_the_target_system_as_long_as_asked(mission, capsys):
    pytest.importorskip("mavsdk")
    with SimVehicle(autopilot="px4", speedup=SPEEDUP) as sim:
        code = _offboard(mission, f"udpout://127.0.0.1:{sim.port}", "--backend", "mavsdk",
                         "--target-system", "9", "--heartbeat-timeout", "1")
        err = capsys.readouterr().err
        assert code == 3, err
        assert "no heartbeat from system 9" in err and "within 1 s" in err
        assert not sim.armed


def test_mavsdk_refuses_to_sign_before_planning(mission, capsys):
    code = main(["offboard", mission, "--connect", "udpout://127.0.0.1:9", "--backend", "mavsdk",
                 "--signing-key", KEY.hex()])
    out = capsys.readouterr()
    assert code == 1 and out.out == ""
    assert out.err.strip() == ("mbpf-uav offboard: error: --signing-key needs --backend pymavlink (MAVSDK does not"
                               " sign) (see mbpf-uav offboard --help)")
