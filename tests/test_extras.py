"""The optional extras (mavsdk, plot): without them the core works and the options that need them
say, on one line with exit 1, which extra to install. Each case runs the CLI in a fresh interpreter
whose ``sys.meta_path`` refuses the extra's module, as on a machine that never installed it."""

from __future__ import annotations

import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
MISSION = ROOT / "tests" / "fixtures" / "straight.yaml"
DEAD_PORT = "udpout:127.0.0.1:9"  # never reached: the check comes before any connection

_RUN = """
import sys

class _Block:  # a finder that says the module does not exist, before any real finder looks
    def __init__(self, names):
        self.names = names

    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in self.names:
            raise ModuleNotFoundError(f"No module named {name!r}", name=name)
        return None

sys.meta_path.insert(0, _Block(set(filter(None, sys.argv[1].split(",")))))
from mbpf_uav.cli import main
raise SystemExit(main(sys.argv[2:]))
"""


def _cli(blocked: str, *args: str, cwd: Path = ROOT) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-c", _RUN, blocked, *args], cwd=cwd, capture_output=True, text=True,
                          timeout=60, stdin=subprocess.DEVNULL)


def _one_line_naming(proc: subprocess.CompletedProcess, extra: str, what: str) -> None:
    assert proc.returncode == 1, (proc.stdout, proc.stderr)
    err = proc.stderr.strip().splitlines()
    assert len(err) == 1, proc.stderr
    assert "Traceback" not in proc.stderr
    assert what in err[0] and f"pip install 'mbpf-uav[{extra}]'" in err[0], err[0]


def test_the_blocker_refuses_the_module_and_nothing_else() -> None:
    code = _RUN.split("from mbpf_uav.cli")[0] + (
        "import importlib\n"
        "for name in ('mavsdk', 'matplotlib.figure'):\n"
        "    try:\n"
        "        importlib.import_module(name)\n"
        "    except ModuleNotFoundError:\n"
        "        print('blocked', name)\n"
        "import numpy, pymavlink\n")
    proc = subprocess.run([sys.executable, "-c", code, "mavsdk,matplotlib"], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert proc.stdout.split("\n")[:2] == ["blocked mavsdk", "blocked matplotlib.figure"]


def test_plan_and_export_need_neither_extra(tmp_path: Path) -> None:
    assert _cli("mavsdk,matplotlib", "plan", str(MISSION)).returncode == 0
    proc = _cli("mavsdk,matplotlib", "export", str(MISSION), "--format", "all", "-o", str(tmp_path / "out"))
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.suffix for p in (tmp_path / "out").iterdir()) == [".csv", ".geojson", ".plan", ".waypoints"]


def test_plot_without_matplotlib_names_the_plot_extra_and_writes_nothing(tmp_path: Path) -> None:
    png = tmp_path / "x.png"
    proc = _cli("matplotlib", "plan", str(MISSION), "--plot", str(png))
    _one_line_naming(proc, "plot", "--plot")
    assert not png.exists()


def test_plot_with_matplotlib_draws(tmp_path: Path) -> None:
    # the same command with only mavsdk refused: the picture is written
    png = tmp_path / "x.png"
    proc = _cli("mavsdk", "plan", str(MISSION), "--plot", str(png))
    assert proc.returncode == 0, proc.stderr
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


@pytest.mark.parametrize("command", [
    ["upload", str(MISSION)],
    ["download", "-o", "held.plan"],
    ["clear"],
    ["offboard", str(MISSION)],
])
def test_backend_mavsdk_without_mavsdk_names_the_mavsdk_extra(command: list[str], tmp_path: Path) -> None:
    proc = _cli("mavsdk", *command, "--connect", DEAD_PORT, "--backend", "mavsdk", cwd=tmp_path)
    _one_line_naming(proc, "mavsdk", "--backend mavsdk")
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_demo_without_matplotlib_names_the_plot_extra(tmp_path: Path) -> None:
    proc = _cli("matplotlib", "demo", "--out", str(tmp_path / "out"))
    _one_line_naming(proc, "plot", "the demo")
    assert not (tmp_path / "out").exists()
