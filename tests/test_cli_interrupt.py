"""Ctrl-C at any moment is exit 130 and one line, never a traceback: while the command line is
read (a ``--connect`` string is parsed then, which loads pymavlink) as well as while a command runs."""

from __future__ import annotations

import json

import pytest

from mbpf_uav import cli


def _interrupt(*_args, **_kwargs):
    raise KeyboardInterrupt


def test_ctrl_c_while_the_command_line_is_read_is_130_and_one_line(monkeypatch, capsys):
    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    monkeypatch.setattr(parser, "parse_args", _interrupt)
    assert cli.main(["clear", "--connect", "udpout:127.0.0.1:9"]) == 130
    err = capsys.readouterr().err
    assert err == "mbpf-uav: interrupted\n"


@pytest.mark.parametrize("json_flag", [[], ["--json"]])
def test_ctrl_c_while_a_command_runs_is_130_and_json_says_so(monkeypatch, capsys, tmp_path, json_flag):
    mission = tmp_path / "m.yaml"
    mission.write_text("{}")
    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    args = parser.parse_args(["plan", str(mission), *json_flag])
    args.run = _interrupt
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: args)
    assert cli.main(["plan", str(mission), *json_flag]) == 130
    out, err = capsys.readouterr()
    assert "Traceback" not in err and err.startswith("mbpf-uav: interrupted")
    if json_flag:
        assert json.loads(out) == {"command": "plan", "error": "interrupted (Ctrl-C)", "status": "error"}
    else:
        assert out == ""
