"""The shape of the package: a core free of MAVLink and plotting, sorted public names, thin commands."""

from __future__ import annotations

import importlib
import json
import pkgutil
import subprocess
import sys
from pathlib import Path

import pytest

import mbpf_uav
import mbpf_uav.commands
import mbpf_uav.planner

ROOT = Path(__file__).resolve().parents[1]
FORBIDDEN = ("pymavlink", "mavsdk", "matplotlib")
CORE = ["mbpf_uav.world", "mbpf_uav.line_search", "mbpf_uav.checks", "mbpf_uav.field", "mbpf_uav.path", "mbpf_uav.trajectory", "mbpf_uav.mission",
        "mbpf_uav.geo", "mbpf_uav.scenario", "mbpf_uav.items", "mbpf_uav.vehicle_options", "mbpf_uav.geofence",
        "mbpf_uav.flight", "mbpf_uav.limits",
        "mbpf_uav.planner"] + sorted(
    f"mbpf_uav.planner.{m.name}" for m in pkgutil.iter_modules(mbpf_uav.planner.__path__))
COMMANDS = ("plan", "export", "upload", "download", "clear", "offboard", "sim", "demo")

# One interpreter imports the core modules one by one and attributes every forbidden module to
# the first core module whose import brought it in (a forbidden import is caught either way).
_PROBE = """
import importlib, json, sys
forbidden = set(sys.argv[1].split(','))
seen, out = set(), {}
def bad():
    return {m for m in sys.modules if m.split('.')[0] in forbidden}
for name in sys.argv[2:]:
    importlib.import_module(name)
    now = bad()
    out[name] = sorted(now - seen)
    seen |= now
print(json.dumps(out))
"""


def _probe(modules) -> dict:
    proc = subprocess.run([sys.executable, "-c", _PROBE, ",".join(FORBIDDEN), *modules], cwd=ROOT,
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    return json.loads(proc.stdout)


@pytest.fixture(scope="module")
def core_imports() -> dict:
    return _probe(CORE)


def test_core_list_covers_the_planner_package() -> None:
    assert {"mbpf_uav.planner.pipeline", "mbpf_uav.planner.mbpf", "mbpf_uav.planner.snake",
            "mbpf_uav.planner.shortcut"} <= set(CORE)


@pytest.mark.parametrize("module", CORE)
def test_core_module_imports_no_mavlink_and_no_plotting(module: str, core_imports: dict) -> None:
    assert core_imports[module] == [], f"importing {module} pulls in {core_imports[module]}"


def test_the_probe_itself_sees_forbidden_imports() -> None:
    # guard against a probe that cannot fail: a module known to use pymavlink must be reported
    got = _probe(["mbpf_uav.world", "mbpf_uav.mavlink.link"])
    assert got["mbpf_uav.world"] == []
    assert "pymavlink" in got["mbpf_uav.mavlink.link"]


def _packages():
    yield mbpf_uav
    for info in pkgutil.walk_packages(mbpf_uav.__path__, "mbpf_uav."):
        if info.ispkg:
            yield importlib.import_module(info.name)


def test_the_package_declares_its_public_api() -> None:
    assert "__all__" in vars(mbpf_uav) and "plan" in mbpf_uav.__all__


# Sub-packages that only group modules (mavlink, commands, planner's stages) need no __all__.
@pytest.mark.parametrize("pkg", [p for p in _packages() if hasattr(p, "__all__")], ids=lambda p: p.__name__)
def test_all_if_defined_is_sorted_unique_and_resolves(pkg) -> None:
    names = list(pkg.__all__)
    assert names == sorted(names), f"{pkg.__name__}.__all__ is not sorted"
    assert len(set(names)) == len(names), f"{pkg.__name__}.__all__ has duplicates"
    missing = [n for n in names if not hasattr(pkg, n)]
    assert missing == [], f"{pkg.__name__}.__all__ names what it does not define: {missing}"


def test_package_has_a_version() -> None:
    assert isinstance(mbpf_uav.__version__, str) and mbpf_uav.__version__.count(".") >= 1


@pytest.mark.parametrize("name", sorted(m.name for m in pkgutil.iter_modules(mbpf_uav.commands.__path__)))
def test_every_command_module_has_add_parser_and_run(name: str) -> None:
    module = importlib.import_module(f"mbpf_uav.commands.{name}")
    assert callable(getattr(module, "add_parser", None)), f"commands/{name}.py has no add_parser"
    assert callable(getattr(module, "run", None)), f"commands/{name}.py has no run"


def test_every_command_module_is_wired_into_the_cli() -> None:
    from mbpf_uav import cli

    on_disk = {m.name for m in pkgutil.iter_modules(mbpf_uav.commands.__path__)}
    assert on_disk == set(cli.COMMANDS)


def test_help_lists_every_command() -> None:
    proc = subprocess.run([sys.executable, "-m", "mbpf_uav", "--help"], cwd=ROOT, capture_output=True,
                          text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    listed = proc.stdout
    for name in COMMANDS:
        assert f"    {name} " in listed or f"    {name}\n" in listed, f"--help does not list {name}"
    # in the documented order
    positions = [listed.index(f"    {name}") for name in COMMANDS]
    assert positions == sorted(positions)


def test_planner_stages_do_not_import_each_other() -> None:
    import ast

    stages = {"mbpf", "shortcut", "snake"}
    for stage in stages:
        tree = ast.parse((ROOT / "mbpf_uav" / "planner" / f"{stage}.py").read_text())
        imported = {node.module.rsplit(".", 1)[-1] for node in ast.walk(tree)
                    if isinstance(node, ast.ImportFrom) and node.module and node.module.startswith("mbpf_uav.planner.")}
        assert not imported & (stages - {stage}), f"planner/{stage}.py imports {imported & stages}"
