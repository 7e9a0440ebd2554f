"""Each module's and class's name says its job and shadows nothing."""

from __future__ import annotations

import pkgutil
import re
from pathlib import Path

import mbpf_uav
import mbpf_uav.mavlink

ROOT = Path(__file__).resolve().parents[1]


def test_the_planned_path_class_does_not_shadow_pathlib():
    import mbpf_uav.path as planned

    assert not hasattr(planned, "Path")  # a module importing it can still use pathlib.Path
    assert mbpf_uav.Path is mbpf_uav.PlannedPath  # the old public name, kept
    assert {"Path", "PlannedPath"} <= set(mbpf_uav.__all__)


def test_no_module_renames_pathlib_to_dodge_a_clash():
    dodges = [p.relative_to(ROOT).as_posix() for p in (ROOT / "mbpf_uav").rglob("*.py")
              if re.search(r"from pathlib import Path as \w+", p.read_text())]
    assert dodges == []


def test_delivery_modules_are_not_named_like_the_cli_packages():
    cli_packages = {m.name for m in pkgutil.iter_modules(mbpf_uav.__path__) if m.ispkg}
    delivery = {m.name for m in pkgutil.iter_modules(mbpf_uav.mavlink.__path__)}
    assert "commands" in cli_packages and not delivery & cli_packages
    assert "vehicle" not in {m.name for m in pkgutil.iter_modules(mbpf_uav.__path__)}  # vehicle_options
