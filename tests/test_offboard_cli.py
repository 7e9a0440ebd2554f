"""The ``offboard`` subcommand: --dry-run writes the timed setpoints; flags are validated."""

from __future__ import annotations

import csv

import numpy as np
import pytest

from mbpf_uav.cli import main
from mbpf_uav.commands.offboard import CSV_COLUMNS


def test_dry_run_writes_setpoints_at_the_rate_from_rest_to_rest(tmp_path, capsys):
    out = tmp_path / "sp.csv"
    assert main(["offboard", "missions/example.yaml", "--dry-run", str(out), "--rate", "10", "--speed", "4"]) == 0
    assert "flight time" in capsys.readouterr().out
    with open(out, newline="") as fh:
        rows = list(csv.reader(fh))
    assert tuple(rows[0]) == CSV_COLUMNS
    data = np.array(rows[1:], dtype=float)
    t, vel = data[:, 0], data[:, 4:7]
    assert np.allclose(np.diff(t)[:-1], 0.1, atol=1e-4)
    assert np.allclose(vel[[0, -1]], 0.0, atol=1e-4)
    assert np.linalg.norm(vel, axis=1).max() <= 4.0 + 1e-3
    assert data[0, 1:4] == pytest.approx([0.0, 0.0, -10.0], abs=1e-4)  # start (0, 0, 10) ENU in NED


def test_needs_connect_unless_dry_run_and_rejects_bad_flags(capsys):
    assert main(["offboard", "missions/example.yaml"]) == 1
    assert "--connect" in capsys.readouterr().err
    assert main(["offboard", "missions/example.yaml", "--dry-run", "x.csv", "--rate", "0"]) == 1
    assert main(["offboard", "missions/example.yaml", "--dry-run", "x.csv", "--yaw", "north"]) == 1
