"""Every ENU <-> NED swap goes through geo.enu_to_ned / geo.ned_to_enu: one place to get it right."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

from mbpf_uav.geo import enu_to_ned, ned_to_enu

ROOT = Path(__file__).resolve().parents[1]
_SWAP = re.compile(r"\w+\[(?:\.\.\.,\s*|:,\s*)?1\]\s*,\s*\w+\[(?:\.\.\.,\s*|:,\s*)?0\]\s*,\s*-\s*\w+\[(?:\.\.\.,\s*|:,\s*)?2\]"
                   r"|\[:,\s*\[1,\s*0,\s*2\]\]")


def test_no_module_swaps_axes_by_hand():
    found = [f"{p.relative_to(ROOT)}: {m.group(0)}" for p in sorted((ROOT / "mbpf_uav").rglob("*.py"))
             if p.name != "geo.py" for m in _SWAP.finditer(p.read_text())]
    assert found == []


def test_the_swap_pattern_sees_the_old_spellings():  # guard: the scan above can fail
    for text in ("np.array([x[1], x[0], -x[2]])", "np.column_stack([x[:, 1], x[:, 0], -x[:, 2]])",
                 "s.pos_ned_m[:, [1, 0, 2]] * [1.0, 1.0, -1.0]", "np.array([here[1], here[0], -here[2]])"):
        assert _SWAP.search(text), text


def test_the_swaps_are_inverse_for_points_and_arrays():
    p = np.array([1.0, 2.0, 3.0])
    assert enu_to_ned(p).tolist() == [2.0, 1.0, -3.0] and ned_to_enu(enu_to_ned(p)).tolist() == p.tolist()
    a = np.arange(12.0).reshape(4, 3)
    assert np.array_equal(ned_to_enu(enu_to_ned(a)), a) and enu_to_ned(a).shape == (4, 3)
