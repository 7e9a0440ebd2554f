"""``mbpf-uav --help`` loads only the CLI: no numpy-heavy core, no pymavlink, mavsdk or matplotlib.

Each probe runs in a fresh interpreter and reports ``sys.modules`` after the
command; it never times anything.
"""

from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

import pytest

import mbpf_uav
from mbpf_uav.cli import COMMANDS

ROOT = Path(__file__).resolve().parents[1]
HEAVY = ("numpy", "scipy", "pymavlink", "mavsdk", "matplotlib")
CORE = ("mbpf_uav.world", "mbpf_uav.field", "mbpf_uav.planner", "mbpf_uav.path",
        "mbpf_uav.trajectory", "mbpf_uav.mission", "mbpf_uav.scenario", "mbpf_uav.mavlink")

PROBE = """
import json, sys
code = 0
try:
    exec(sys.argv[1])
except SystemExit as exc:
    code = exc.code
print("\\nPROBE " + json.dumps({"code": code, "modules": sorted(sys.modules)}))
"""


def _probe(statement: str) -> tuple[int, list[str], str]:
    proc = subprocess.run([sys.executable, "-c", PROBE, statement], cwd=ROOT, capture_output=True,
                          text=True, timeout=60, env={"PYTHONPATH": str(ROOT), "PATH": ""})
    assert proc.returncode == 0, proc.stderr
    head, _, tail = proc.stdout.rpartition("\nPROBE ")
    report = json.loads(tail)
    return report["code"], report["modules"], head


def _loaded(modules: list[str]) -> list[str]:
    return sorted({m for m in modules if m.split(".")[0] in HEAVY}
                  | {m for m in modules if m.startswith(CORE)})


@pytest.mark.parametrize("argv", [["--help"]] + [[name, "--help"] for name in COMMANDS],
                         ids=lambda a: " ".join(a))
def test_help_loads_no_core_and_no_mavlink(argv: list[str]) -> None:
    code, modules, out = _probe(f"from mbpf_uav.cli import main; main({argv!r})")
    assert code == 0 and "usage: mbpf-uav" in out
    loaded = _loaded(modules)
    assert not loaded, f"mbpf-uav {' '.join(argv)} imported {loaded[:8]}"


def test_the_probe_sees_what_a_command_imports() -> None:
    # guard against a probe that cannot fail
    _, modules, _ = _probe("from mbpf_uav import plan")
    assert "numpy" in _loaded(modules) and "mbpf_uav.planner" in modules


def test_every_public_name_still_imports_from_the_package() -> None:
    for name in mbpf_uav.__all__:
        assert getattr(mbpf_uav, name) is not None
        assert name in dir(mbpf_uav)
    from mbpf_uav import Sphere, plan  # noqa: F401
    with pytest.raises(AttributeError, match="no attribute 'nonexistent'"):
        _ = mbpf_uav.nonexistent
