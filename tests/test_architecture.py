"""The shape of the package: a core free of MAVLink and plotting, sorted public names, thin commands."""

from __future__ import annotations

import importlib
import inspect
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
        "mbpf_uav.flight", "mbpf_uav.limits", "mbpf_uav.remission",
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


# Names a package's namespace holds that are not its API: helpers of its own code.
_NOT_API = {"annotations", "TYPE_CHECKING", "Any"}
# The formats package also keeps helpers its format modules share; they are not for users.
_FORMAT_HELPERS = {"FILE_FRAME", "NAN_PARAM4_OK", "RECORD_FRAME", "check_command", "check_params",
                   "check_position", "command_name", "file_frame", "file_params_5_6", "has_position", "item_xy", "read_text",
                   "record_frame"}


def _public_names(module) -> set[str]:
    """What ``from module import *`` would offer without ``__all__``, modules and helpers left out."""
    return {n for n in dir(module) if not n.startswith("_") and n not in _NOT_API
            and not inspect.ismodule(getattr(module, n))}


def test_the_package_exports_every_public_name_it_holds() -> None:
    # as httpx checks its own: nothing public in the namespace is missing from __all__, and
    # nothing in __all__ is missing from the namespace (lazy names included)
    assert _public_names(mbpf_uav) == set(mbpf_uav.__all__)


def test_the_package_exports_the_whole_exception_tree() -> None:
    from mbpf_uav import errors

    tree = {n for n, v in vars(errors).items() if inspect.isclass(v) and issubclass(v, errors.MbpfError)}
    assert len(tree) > 10
    assert tree - set(mbpf_uav.__all__) == set()


def test_the_package_exports_the_planner_api() -> None:
    assert set(mbpf_uav.planner.__all__) - set(mbpf_uav.__all__) == set()


def test_type_checkers_see_the_names_imported_on_first_use() -> None:
    # the TYPE_CHECKING block and the lazy table must name the same things from the same modules
    import ast

    tree = ast.parse((ROOT / "mbpf_uav" / "__init__.py").read_text())
    block = next(node for node in tree.body if isinstance(node, ast.If)
                 and isinstance(node.test, ast.Name) and node.test.id == "TYPE_CHECKING")
    typed = {alias.asname or alias.name: node.module for node in block.body if isinstance(node, ast.ImportFrom)
             for alias in node.names}
    assert typed == mbpf_uav._LAZY


def _modules_with_all():
    for info in pkgutil.walk_packages(mbpf_uav.__path__, "mbpf_uav."):
        if info.name.endswith("__main__") or info.name.startswith(("mbpf_uav.mavlink", "mbpf_uav.commands")):
            continue  # runs the CLI; delivery and commands define no __all__ (and load pymavlink)
        module = importlib.import_module(info.name)
        if hasattr(module, "__all__"):
            yield module


@pytest.mark.parametrize("module", list(_modules_with_all()), ids=lambda m: m.__name__)
def test_every_public_class_and_function_a_module_defines_is_exported(module) -> None:
    # defined there or in its own submodules (a package re-exporting its parts)
    own = {n for n, v in vars(module).items() if not n.startswith("_")
           and (inspect.isclass(v) or inspect.isfunction(v))
           and getattr(v, "__module__", "").startswith(module.__name__)}
    helpers = _FORMAT_HELPERS if module.__name__ == "mbpf_uav.formats" else set()
    assert own - helpers - set(module.__all__) == set(), f"{module.__name__}.__all__ is incomplete"
    assert list(module.__all__) == sorted(module.__all__), f"{module.__name__}.__all__ is not sorted"
    missing = [n for n in module.__all__ if not hasattr(module, n)]
    assert missing == [], f"{module.__name__}.__all__ names what it does not define: {missing}"


def test_every_name_in_all_imports_in_a_fresh_interpreter() -> None:
    # hasattr above may see a name another test imported; `from x import name` in a new process may not
    code = ("import importlib, sys\n"
            "for mod in sys.argv[1:]:\n"
            "    m = importlib.import_module(mod)\n"
            "    for name in m.__all__:\n"
            "        exec(f'from {mod} import {name}')\n")
    mods = ["mbpf_uav"] + [m.__name__ for m in _modules_with_all()]
    proc = subprocess.run([sys.executable, "-c", code, *mods], cwd=ROOT, capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stderr


# pymavlink and mavsdk belong to the delivery package; the simulated vehicle (sitl_fixtures/)
# is its peer. Tests and benchmarks drive vehicles as that peer and may use pymavlink too.
_DELIVERY = ROOT / "mbpf_uav" / "mavlink"


def _mavlink_imports(path: Path) -> list[str]:
    import ast

    found = []
    for node in ast.walk(ast.parse(path.read_text(), filename=str(path))):
        names = ([a.name for a in node.names] if isinstance(node, ast.Import)
                 else [node.module or ""] if isinstance(node, ast.ImportFrom) and node.level == 0 else [])
        found += [n for n in names if n.split(".")[0] in ("pymavlink", "mavsdk")]
    return found


def test_only_the_delivery_package_imports_pymavlink_or_mavsdk() -> None:
    outside = {str(p.relative_to(ROOT)): _mavlink_imports(p) for p in sorted((ROOT / "mbpf_uav").rglob("*.py"))
               if _DELIVERY not in p.parents}
    assert len(outside) > 40
    assert {k: v for k, v in outside.items() if v} == {}


def test_the_mavlink_import_scan_sees_imports() -> None:
    # the scan above must be able to fail: the delivery package's own modules are caught by it
    assert "pymavlink" in " ".join(_mavlink_imports(_DELIVERY / "dialect.py"))
    assert any(n.startswith("mavsdk") for n in _mavlink_imports(_DELIVERY / "mavsdk_backend.py"))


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
