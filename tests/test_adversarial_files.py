"""Nothing the user owns is overwritten or left half-written; a mission's name is a file name.

Every command that writes (export, plan --plot, offboard --dry-run, demo --out,
download -o) refuses an existing target without --force, with one line and exit
1, leaving the file as it was; a full disk (injected at the one low-level write,
``mbpf_uav.files._os_write``) leaves neither a truncated file nor a temporary
one behind; export writes its whole set or nothing.
"""

from __future__ import annotations

import errno
import os
from pathlib import Path

import pytest

from mbpf_uav import files as F
from mbpf_uav.cli import main
from mbpf_uav.errors import FormatError

ROOT = Path(__file__).resolve().parents[1]
STRAIGHT = ROOT / "tests" / "fixtures" / "straight.yaml"
CASE2 = ROOT / "missions" / "case2.yaml"
MINE = b"the user's own bytes\n"


def one_line_exit_1(capsys, code: int, *needles: str) -> str:
    err = capsys.readouterr().err
    assert code == 1, err
    assert "Traceback" not in err and len(err.strip().splitlines()) == 1, err
    for n in needles:
        assert n in err, err
    return err


def listing(directory: Path) -> dict[str, bytes]:
    return {p.name: (p.read_bytes() if p.is_file() and not p.is_symlink() else b"<link/dir>")
            for p in sorted(directory.iterdir())}


@pytest.fixture
def full_disk(monkeypatch):
    """The disk fills after ``budget`` bytes of any file written through mbpf_uav.files."""
    state = {"left": 4096}

    def write(fd, data):
        if state["left"] <= 0:
            raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))
        n = os.write(fd, bytes(data[: state["left"]]))
        state["left"] -= n
        return n

    monkeypatch.setattr(F, "_os_write", write)
    return state


# ---- no command replaces an existing file without --force ------------------------


def test_offboard_dry_run_keeps_an_existing_csv(tmp_path, capsys):
    target = tmp_path / "setpoints.csv"
    target.write_bytes(MINE)
    code = main(["offboard", str(STRAIGHT), "--dry-run", str(target)])
    one_line_exit_1(capsys, code, str(target), "--force")
    assert target.read_bytes() == MINE
    assert main(["offboard", str(STRAIGHT), "--dry-run", str(target), "--force"]) == 0
    assert target.read_text().startswith("t_s,north_m")


def test_plan_plot_keeps_an_existing_png(tmp_path, capsys):
    target = tmp_path / "out.png"
    target.write_bytes(MINE)
    code = main(["plan", str(STRAIGHT), "--plot", str(target)])
    one_line_exit_1(capsys, code, str(target), "--force")
    assert target.read_bytes() == MINE
    assert main(["plan", str(STRAIGHT), "--plot", str(target), "--force"]) == 0
    assert target.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_demo_keeps_a_users_file_in_its_output_directory(tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    (out / "case2.plan").write_bytes(MINE)
    code = main(["demo", "--mission", str(CASE2), "--out", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "case2.plan" in err and "--force" in err, err
    assert listing(out) == {"case2.plan": MINE}, "nothing else may be written either"


def test_download_refuses_an_existing_file_before_connecting(tmp_path, capsys):
    target = tmp_path / "back.plan"
    target.write_bytes(MINE)
    # nobody listens on port 9: a refusal after connecting would be exit 3 "no heartbeat"
    code = main(["download", "--connect", "udpout:127.0.0.1:9", "--heartbeat-timeout", "1", "-o", str(target)])
    one_line_exit_1(capsys, code, str(target), "--force")
    assert target.read_bytes() == MINE


# ---- export: the whole set or nothing ----------------------------------------------


@pytest.mark.parametrize("obstacle", ["dangling_symlink", "directory", "existing_file"])
def test_export_writes_nothing_when_any_target_is_in_the_way(obstacle, tmp_path, capsys):
    out = tmp_path / "out"
    out.mkdir()
    last = out / "straight.csv"  # the last of the four targets
    if obstacle == "dangling_symlink":
        last.symlink_to(tmp_path / "nowhere")
    elif obstacle == "directory":
        last.mkdir()
    else:
        last.write_bytes(MINE)
    before = listing(out)
    code = main(["export", str(STRAIGHT), "-o", str(out)])
    one_line_exit_1(capsys, code, str(last))
    assert listing(out) == before, "no file of the set may be written"
    if obstacle == "dangling_symlink":
        assert last.is_symlink() and not last.exists()


def test_export_on_a_full_disk_leaves_the_directory_as_it_was(tmp_path, capsys, full_disk):
    out = tmp_path / "out"
    out.mkdir()
    (out / "unrelated.txt").write_bytes(MINE)
    full_disk["left"] = 10**9
    assert main(["export", str(STRAIGHT), "-o", str(tmp_path / "probe"), "--quiet"]) == 0
    sizes = [len((tmp_path / "probe" / f"straight{s}").read_bytes()) for s in (".plan", ".waypoints", ".geojson")]
    full_disk["left"] = sizes[0] + sizes[1] + sizes[2] // 2  # two files fit, the third does not
    code = main(["export", str(STRAIGHT), "-o", str(out)])
    one_line_exit_1(capsys, code, "No space left on device", "nothing was written")
    assert listing(out) == {"unrelated.txt": MINE}, "no file, no truncated file, no temporary file"


def test_export_with_force_on_a_full_disk_keeps_the_old_files(tmp_path, capsys, full_disk):
    out = tmp_path / "out"
    full_disk["left"] = 10**9
    assert main(["export", str(STRAIGHT), "-o", str(out), "--quiet"]) == 0
    before = listing(out)
    full_disk["left"] = 5_000
    code = main(["export", str(STRAIGHT), "-o", str(out), "--force"])
    one_line_exit_1(capsys, code, "No space left on device")
    assert listing(out) == before


# ---- every writer is atomic: a full disk leaves nothing behind ---------------------


def test_offboard_dry_run_on_a_full_disk_leaves_no_truncated_csv(tmp_path, capsys, full_disk):
    target = tmp_path / "setpoints.csv"
    full_disk["left"] = 32 * 1024
    code = main(["offboard", str(STRAIGHT), "--dry-run", str(target)])
    one_line_exit_1(capsys, code, str(target), "No space left on device")
    assert list(tmp_path.iterdir()) == []


def test_plan_plot_on_a_full_disk_leaves_no_truncated_png(tmp_path, capsys, full_disk):
    target = tmp_path / "out.png"
    code = main(["plan", str(STRAIGHT), "--plot", str(target)])
    err = capsys.readouterr().err
    assert code == 1 and str(target) in err and "Traceback" not in err, err
    assert list(tmp_path.iterdir()) == []


def test_a_full_disk_under_force_keeps_the_old_file(tmp_path, full_disk):
    target = tmp_path / "x.csv"
    target.write_bytes(MINE)
    full_disk["left"] = 3
    with pytest.raises(FormatError, match="No space left on device"):
        F.write_file(target, "a,b,c\n" * 100, force=True)
    assert listing(tmp_path) == {"x.csv": MINE}


def test_write_file_never_replaces_without_force_and_is_exact(tmp_path):
    target = tmp_path / "x.txt"
    F.write_file(target, "one\n", force=False)
    with pytest.raises(FormatError, match="already exists"):
        F.write_file(target, "two\n", force=False)
    assert target.read_text() == "one\n"
    F.write_file(target, b"\x00" * 200_000, force=True)  # several chunks
    assert target.read_bytes() == b"\x00" * 200_000 and listing(tmp_path).keys() == {"x.txt"}


# ---- a mission's name is a file name, never a directory ----------------------------


@pytest.mark.parametrize("name", ["../../escaped", "/abs/dir/x", "sub/x", "a\\b", "..", ".", "", "  ",
                                  "nul\x00byte", "tab\tname", "x" * 300])
def test_a_name_that_is_not_a_file_name_is_refused(name, tmp_path, capsys):
    mission = tmp_path / "m.yaml"
    text = STRAIGHT.read_text().replace("name: straight", f"name: {name!r}".replace("'", '"')
                                        if "\x00" in name or "\t" in name or "\\" in name
                                        else f"name: '{name}'")
    mission.write_text(text)
    out = tmp_path / "deep" / "out"
    code = main(["export", str(mission), "-o", str(out)])
    err = capsys.readouterr().err
    assert code == 1 and "Traceback" not in err, err
    assert f"{mission}: name" in err or "name:" in err, err
    assert sorted(p.name for p in tmp_path.rglob("*")) == ["m.yaml"], "nothing written anywhere"


def test_a_name_option_that_is_a_path_is_refused(tmp_path, capsys):
    code = main(["export", str(STRAIGHT), "-o", str(tmp_path / "out"), "--name", "../outside"])
    one_line_exit_1(capsys, code, "--name", "path separator")
    assert list(tmp_path.iterdir()) == []


def test_file_stem_accepts_ordinary_names():
    for ok in ("case2", "Case 2 (final)", "ünïcödé", "a.b", "..x"):
        assert F.file_stem(ok, "name") == ok
