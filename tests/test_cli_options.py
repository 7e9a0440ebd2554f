"""Every subcommand's options: defaults shown in --help, and bad values refused in argparse's style.

The help test walks the real parser, so an option added later without its
default shown fails here. The sweep gives each option of each subcommand
values it must refuse (nan, inf, negative, text for a number, an unknown
choice, options that cannot go together) and asserts exit 1 with one
argparse-style line on stderr, before the command runs at all.
"""

from __future__ import annotations

import argparse
import importlib
from pathlib import Path

import pytest

from mbpf_uav import cli
from mbpf_uav.argtypes import show_default

ROOT = Path(__file__).resolve().parents[1]
EXAMPLE = str(ROOT / "missions" / "example.yaml")
KEY = "11" * 32  # a well-formed signing key


def _subparsers() -> dict[str, argparse.ArgumentParser]:
    parser = cli.build_parser()
    action = next(a for a in parser._actions if isinstance(a, argparse._SubParsersAction))
    return dict(action.choices)


def _has_value_default(action: argparse.Action) -> bool:
    return action.default not in (None, False, argparse.SUPPRESS) and bool(action.option_strings)


def test_every_subcommand_is_walked():
    assert set(_subparsers()) == set(cli.COMMANDS)


@pytest.mark.parametrize("command", cli.COMMANDS)
def test_every_option_with_a_default_shows_it_once(command):
    sub = _subparsers()[command]
    formatter = sub._get_formatter()
    shown = 0
    for action in sub._actions:
        if action.help in (None, argparse.SUPPRESS):
            continue
        text = " ".join(formatter._expand_help(action).split())
        if _has_value_default(action):
            expected = show_default(action.default).replace("%%", "%")
            assert f"(default: {expected})" in text, (action.option_strings, text)
            assert text.count("default") == 1, (action.option_strings, text)  # never said twice
            shown += 1
        else:
            assert "(default: None)" not in text and "(default: False)" not in text, text
            assert text.count("(default") <= 1, (action.option_strings, text)
    page = " ".join(sub.format_help().split())
    assert "(default: None)" not in page and "(default: False)" not in page
    assert shown >= 1 or command == "plan", f"{command}: no option shows a default"


def test_the_defaults_are_the_documented_ones(capsys):
    assert cli.main(["offboard", "--help"]) == 0
    page = " ".join(capsys.readouterr().out.split())
    for text in ("--rate HZ setpoint rate (default: 20)", "our MAVLink system id (default: 255)",
                 "our MAVLink component id (default: 190)", "(default: 10)", "(default: pymavlink)"):
        assert text in page, text
    assert "exit codes:\n" in _subparsers()["offboard"].format_help()  # the epilog keeps its lines


# ---- the sweep ----------------------------------------------------------------------

LINK = ["--connect", "udpout:127.0.0.1:9"]
NOT_POSITIVE = ["nan", "inf", "-inf", "0", "-1", "ten", ""]
NOT_AN_ID = ["0", "256", "-3", "1.5", "nan", "one"]


def _link_cases(head: list[str]):
    for value in NOT_POSITIVE:
        yield [*head, *LINK, "--heartbeat-timeout", value]
    for opt in ("--sysid", "--compid", "--target-system"):
        for value in NOT_AN_ID:
            yield [*head, *LINK, opt, value]
    for value in ("256", "-1", "x"):
        yield [*head, *LINK, "--signing-link-id", value]
    yield [*head, *LINK, "--backend", "grpc"]
    yield [*head, *LINK, "--signing-key", "not-a-key-nor-a-file"]
    yield [*head, *LINK, "--signing-key", KEY, "--backend", "mavsdk"]  # MAVSDK does not sign
    yield [*head, "--connect", "bogus:1:2"]
    yield [*head, *LINK, "--no-such-option"]


def _cases():
    yield ["plan", EXAMPLE, "--no-such-option"]
    yield ["plan"]  # MISSION missing
    yield ["export", EXAMPLE, "--format", "kml"]
    yield ["export", EXAMPLE, "--no-such-option"]
    yield from _link_cases(["upload", EXAMPLE])
    for value in NOT_POSITIVE:
        yield ["upload", EXAMPLE, *LINK, "--max-home-distance", value]
    yield from _link_cases(["download", "-o", "x.plan"])
    yield from _link_cases(["clear"])
    yield ["clear", *LINK, "--only", "everything"]
    offboard = ["offboard", EXAMPLE, "--dry-run", "x.csv"]
    for opt in ("--speed", "--rate", "--max-error", "--min-distance", "--link-timeout", "--time-scale"):
        for value in NOT_POSITIVE:
            yield [*offboard, opt, value]
    for value in ("nan", "inf", "north", ""):
        yield [*offboard, "--yaw", value]
    for opt, value in (("--setpoint", "attitude"), ("--on-abort", "land"), ("--end", "hover")):
        yield [*offboard, opt, value]
    yield from _link_cases(["offboard", EXAMPLE])
    yield ["offboard", EXAMPLE]  # neither --connect nor --dry-run
    for value in ("-1", "65536", "ten", ""):
        yield ["sim", "--port", value]
    for value in NOT_POSITIVE:
        yield ["sim", "--speedup", value]
    for value in ("nan", "-inf", "ten"):
        yield ["sim", "--home", value, "149", "584"]
    yield ["sim", "--home", "91", "149", "584"]  # no place on Earth
    yield ["sim", "--home", "-35", "181", "584"]
    for value in ("-1", "nan", "inf", "ten"):
        yield ["sim", "--arm-delay", value]
    yield ["sim", "--autopilot", "inav"]
    yield ["sim", "--signing-key-hex", "zz"]
    for value in NOT_POSITIVE:
        yield ["demo", "--speedup", value]
    for value in ("-1", "100", "ten", "1.5"):
        yield ["demo", "--sitl-instance", value]
    yield ["demo", "--vehicle", "gazebo"]
    yield ["demo", "--autopilot", "inav"]


@pytest.fixture
def no_command_runs(monkeypatch):
    """Any case that reaches a command's run() is a failure (and never plans, flies or serves)."""
    def refuse(_args):
        raise AssertionError("the command ran: the bad option was not refused when the line was read")

    for name in cli.COMMANDS:
        monkeypatch.setattr(importlib.import_module(f"mbpf_uav.commands.{name}"), "run", refuse)


@pytest.mark.parametrize("argv", list(_cases()), ids=lambda a: " ".join(a[:1] + a[-2:]))
def test_a_bad_option_is_one_argparse_line_and_exit_1(argv, no_command_runs, capsys, tmp_path, monkeypatch):
    monkeypatch.chdir(tmp_path)  # nothing may be written, wherever it would go
    code = cli.main(argv)
    out = capsys.readouterr()
    assert code == 1, out.err
    lines = out.err.strip().splitlines()
    assert len(lines) == 1, out.err
    # argparse's style, our exit code (an unknown option is the top parser's to report)
    assert lines[0].startswith((f"mbpf-uav {argv[0]}: error: ", "mbpf-uav: error: unrecognized")), out.err
    assert "Traceback" not in out.err and out.out == ""
    assert list(tmp_path.iterdir()) == []


def test_signing_with_mavsdk_is_refused_before_planning(capsys):
    # the real run, not the monkeypatched one: refused at once, nothing planned (no stage table)
    code = cli.main(["upload", EXAMPLE, *LINK, "--signing-key", KEY, "--backend", "mavsdk", "--json"])
    out = capsys.readouterr()
    assert code == 1 and "--signing-key needs --backend pymavlink" in out.err
    assert len(out.err.strip().splitlines()) == 1
