"""Ctrl-C at any moment is exit 130 and one line, never a traceback: while the command line is
read (a ``--connect`` string is parsed then, which loads pymavlink) as well as while a command runs."""

from __future__ import annotations

import json
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from mbpf_uav import cli

ROOT = Path(__file__).resolve().parents[1]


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


def _loaded(pid: int, library: str) -> bool:
    try:
        return library in Path(f"/proc/{pid}/maps").read_text()
    except OSError:
        return False


@pytest.mark.slow
@pytest.mark.skipif(not Path("/proc/self/maps").exists(), reason="needs Linux's /proc to see the libraries loaded")
def test_a_real_sigint_anywhere_in_a_run_is_130_or_the_finished_result():
    """A real SIGINT to a real ``python -m mbpf_uav plan``, at moments spread over its imports and
    its work: the outcome is always either the finished plan (exit 0) or exit 130 and one line.

    Two ways it went wrong: CPython may remember a Ctrl-C that struck while scipy was imported and
    end by killing itself with SIGINT (exit -2) although we caught it; and numpy's C code, struck
    while it loads, turns the Ctrl-C into an ImportError (a traceback). ``cli.run`` handles both.
    """
    outcomes: dict[int, int] = {}
    for k in range(16):
        proc = subprocess.Popen([sys.executable, "-m", "mbpf_uav", "plan", str(ROOT / "missions" / "case1.yaml")],
                                cwd=ROOT, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                stdin=subprocess.DEVNULL)
        try:
            deadline = time.monotonic() + 30.0
            # our code runs once numpy is being loaded (the package itself loads nothing heavy)
            while not _loaded(proc.pid, "numpy") and proc.poll() is None and time.monotonic() < deadline:
                time.sleep(0.005)
            time.sleep(0.04 * k)  # spread over the imports (scipy, matplotlib) and the planning
            proc.send_signal(signal.SIGINT)
            out, err = proc.communicate(timeout=60)
        finally:
            if proc.poll() is None:
                proc.kill()
        outcomes[proc.returncode] = outcomes.get(proc.returncode, 0) + 1
        assert "Traceback" not in err, err[-1500:]
        if proc.returncode == 0:
            assert "status: ok" in out, out[-500:]
        else:
            assert proc.returncode == 130 and err.strip().endswith("mbpf-uav: interrupted"), (proc.returncode, err)
    assert outcomes.get(130, 0) >= 4, outcomes  # most signals land while it works


def test_after_a_ctrl_c_a_library_error_it_caused_is_the_interrupt(monkeypatch, capsys, tmp_path):
    """numpy struck by a Ctrl-C while it loads raises ImportError; without a Ctrl-C it stays a bug."""
    mission = tmp_path / "m.yaml"
    mission.write_text("{}")
    parser = cli.build_parser()
    monkeypatch.setattr(cli, "build_parser", lambda: parser)
    args = parser.parse_args(["plan", str(mission), "--json"])

    def broken_import(_args):
        raise ImportError("PyCapsule_Import could not import module \"datetime\"")

    args.run = broken_import
    monkeypatch.setattr(parser, "parse_args", lambda argv=None: args)
    with pytest.raises(ImportError):
        cli.main(["plan", str(mission), "--json"])
    monkeypatch.setattr(cli, "_ctrl_c_seen", 1)
    assert cli.main(["plan", str(mission), "--json"]) == 130
    out, err = capsys.readouterr()
    assert err == "mbpf-uav: interrupted\n"
    assert json.loads(out)["error"] == "interrupted (Ctrl-C)"


_STRUCK_IN_A_CALLBACK = """
import signal, sys, weakref
from mbpf_uav import cli

class Thing:
    pass

def callback(_ref):  # like importlib's module-lock callback, struck by the Ctrl-C handler
    cli._on_ctrl_c(signal.SIGINT, None)

cli._catch_ctrl_c()
thing = Thing()
ref = weakref.ref(thing, callback)
try:
    del thing
    for _ in range(50_000_000):  # bounded: the re-raised signal arrives within a few bytecodes
        pass
    print("lost")
except KeyboardInterrupt:
    print("delivered")
"""

_OTHER_ERROR_IN_A_CALLBACK = """
import weakref
from mbpf_uav import cli

class Thing:
    pass

def callback(_ref):
    raise ValueError("a real bug in a callback")

cli._catch_ctrl_c()
thing = Thing()
ref = weakref.ref(thing, callback)
del thing
print("carried on")
"""


def _python(code: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, timeout=60,
                          stdin=subprocess.DEVNULL)


def test_a_ctrl_c_that_strikes_a_weakref_callback_reaches_the_main_code_without_a_traceback():
    """Python only prints ("Exception ignored in: ...") an exception raised in a weakref callback or a
    ``__del__``; a Ctrl-C that strikes there (importlib runs such a callback while modules load) would
    be lost, with a traceback on the operator's screen. It is raised again in the main code instead."""
    done = _python(_STRUCK_IN_A_CALLBACK)
    assert done.stdout.strip() == "delivered", (done.stdout, done.stderr)
    assert "Traceback" not in done.stderr and "Exception ignored" not in done.stderr, done.stderr


def test_any_other_error_in_a_weakref_callback_is_still_printed():
    done = _python(_OTHER_ERROR_IN_A_CALLBACK)
    assert done.stdout.strip() == "carried on"
    assert "Exception ignored in" in done.stderr and "a real bug in a callback" in done.stderr, done.stderr
