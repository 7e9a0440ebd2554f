"""Adversarial command lines: empty inputs never reach the vehicle, bad option values and
endpoints are refused at once with one line and exit 1."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from mbpf_uav.cli import main
from mbpf_uav.formats.qgc_plan import plan_text
from mbpf_uav.geo import GeoOrigin

sitl = pytest.importorskip("sitl_fixtures")
SimVehicle = sitl.SimVehicle

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = ROOT / "missions" / "example.yaml"


def url(port: int) -> str:
    return f"udpout:127.0.0.1:{port}"


def _empty_inputs(tmp_path: Path) -> list[Path]:
    header_only = tmp_path / "header.waypoints"
    header_only.write_text("QGC WPL 110\r\n")
    home_only = tmp_path / "home.waypoints"
    home_only.write_text("QGC WPL 110\r\n0\t1\t0\t16\t0\t0\t0\t0\t-35.3632610\t149.1652300\t584.0\t1\r\n")
    home = GeoOrigin(lat_deg=-35.363261, lon_deg=149.16523, alt_amsl_m=584.0)
    plans = []
    for ap in ("ardupilot", "px4"):
        p = tmp_path / f"empty_{ap}.plan"
        p.write_text(plan_text(mission=[], autopilot=ap, home=home))
        plans.append(p)
    return [header_only, home_only, *plans]


@pytest.mark.parametrize("autopilot", ["ardupilot", "px4"])
def test_upload_from_an_input_without_mission_items_sends_nothing(autopilot, tmp_path, capsys):
    with SimVehicle(autopilot=autopilot, port=0) as sim:
        assert main(["upload", str(EXAMPLE), "--connect", url(sim.port), "--quiet"]) == 0
        before = sim.stored_items(mission_type=0)
        assert len(before) > 2
        for path in _empty_inputs(tmp_path):
            code = main(["upload", "--from", str(path), "--connect", url(sim.port), "--quiet"])
            err = capsys.readouterr().err
            assert code == 1, (path.name, err)
            assert str(path) in err and "no mission items" in err and "nothing was sent" in err
            assert len(err.strip().splitlines()) == 1
            assert sim.stored_items(mission_type=0) == before, f"{path.name} changed the vehicle's mission"


def test_upload_from_an_empty_input_fails_before_connecting(tmp_path, capsys):
    # no vehicle at all: the input is refused first (exit 1), not after a heartbeat wait (exit 3)
    path = _empty_inputs(tmp_path)[0]
    assert main(["upload", "--from", str(path), "--connect", "udpout:127.0.0.1:9", "--json"]) == 1
    out = capsys.readouterr()
    assert "no mission items" in out.err and "heartbeat" not in out.err
    assert not out.out or json.loads(out.out)["ok"] is False


# ---- every option value is checked when the command line is read -------------------

LINK = ["--connect", "udpout:127.0.0.1:9"]
BAD_NUMBERS = ["nan", "inf", "-inf", "0", "-1", "ten", ""]


def _bad_option_cases():
    for value in BAD_NUMBERS:
        yield ["upload", str(EXAMPLE), *LINK, "--heartbeat-timeout", value]
        yield ["download", *LINK, "-o", "x.plan", "--heartbeat-timeout", value]
        yield ["clear", *LINK, "--heartbeat-timeout", value]
        for opt in ("--speed", "--rate", "--max-error", "--link-timeout", "--time-scale"):
            yield ["offboard", str(EXAMPLE), "--dry-run", "x.csv", opt, value]
        yield ["demo", "--speedup", value]
    for value in ("0", "256", "-3", "1.5"):
        for opt in ("--sysid", "--compid", "--target-system"):
            yield ["clear", *LINK, opt, value]
        yield ["offboard", str(EXAMPLE), "--dry-run", "x.csv", "--sysid", value]
    yield ["clear", *LINK, "--signing-link-id", "256"]
    yield ["clear", *LINK, "--no-such-option"]


@pytest.mark.parametrize("argv", list(_bad_option_cases()), ids=lambda a: " ".join(a[:1] + a[-2:]))
def test_a_bad_option_value_is_one_line_exit_1(argv, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, wherever it would go
    code = main(argv)
    err = capsys.readouterr().err
    assert code == 1, err  # argparse's own exit 2 would read as "no safe path"
    assert len(err.strip().splitlines()) == 1 and "error: " in err, err
    assert argv[-2] in err or argv[-1] in err, err
    assert list(tmp_path.iterdir()) == []


def test_help_still_exits_0(capsys):
    assert main(["upload", "--help"]) == 0
    assert "--heartbeat-timeout" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("command", "connect", "expected"),
    [
        (["clear"], "udpout:nohost.invalid:14550", "cannot resolve host nohost.invalid"),
        (["upload", str(EXAMPLE)], "tcp:nohost.invalid:5760", "cannot resolve host nohost.invalid"),
        (["download", "-o", "x.plan"], "/dev/ttyNoSuchDevice:57600", "serial device /dev/ttyNoSuchDevice does not exist"),
        (["offboard", str(EXAMPLE)], "serial:///dev/ttyNoSuchDevice:115200", "/dev/ttyNoSuchDevice does not exist"),
        (["clear"], "bogus:1:2", "unknown scheme 'bogus'"),
    ],
)
def test_an_endpoint_that_names_nothing_is_refused_at_once(command, connect, expected, capsys, tmp_path,
                                                           monkeypatch):
    # refused when the command line is read: no heartbeat wait, nothing planned or written
    monkeypatch.chdir(tmp_path)
    code = main([*command, "--connect", connect])
    err = capsys.readouterr().err
    assert code == 1 and expected in err and "heartbeat" not in err, err
    assert len(err.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []


def test_the_library_connect_refuses_an_unresolvable_host_before_waiting():
    from mbpf_uav.errors import EndpointError
    from mbpf_uav.mavlink.link import connect

    with pytest.raises(EndpointError, match="cannot resolve host nohost.invalid") as info:
        connect("udpout:nohost.invalid:14550", heartbeat_timeout_s=30.0)  # would wait 30 s
    assert info.value.exit_code == 1
