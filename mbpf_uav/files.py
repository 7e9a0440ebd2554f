"""Writing the user's files: never over an existing one without ``force``, never half-written.

Every file mbpf-uav writes (``.plan``, ``.waypoints``, GeoJSON, CSV, PNG,
setpoint CSV, downloads, the demo's output) goes through this module:

* :func:`check_target` refuses, before any work, a target that exists
  (a dangling symlink counts) unless ``force``, a directory in the way, a
  missing directory or one we may not write into;
* :func:`write_file` writes the bytes to a temporary file in the target's
  directory, ``fsync``\\ s it and renames it into place. Without ``force`` the
  rename is a hard link, which fails if the name appeared meanwhile. On any
  failure (a full disk, a vanished directory) the temporary file is removed
  and the target is as it was;
* :func:`write_files` writes a set all or nothing: every target is checked,
  every temporary file written, and only then are they renamed into place.

Each failure is one :class:`~mbpf_uav.errors.FormatError` naming the file (exit 1).
"""

from __future__ import annotations

import errno
import os
import tempfile
from collections.abc import Iterable, Mapping
from os import write as _os_write  # the one low-level write (tests inject a full disk here)
from pathlib import Path
from typing import TypeVar

from mbpf_uav.errors import FormatError

_CHUNK = 1 << 16


def _reason(exc: OSError) -> str:
    return exc.strerror or str(exc)


def check_target(path: str | os.PathLike[str], *, force: bool) -> Path:
    """``path`` if a file may be written there; FormatError saying why not otherwise."""
    p = Path(path)
    if p.is_dir():
        raise FormatError(f"{p}: is a directory (give a file name)")
    if os.path.lexists(p) and not force:
        what = "a symbolic link" if p.is_symlink() and not p.exists() else "already exists"
        raise FormatError(f"{p}: {what} (use --force to replace it)")
    parent = p.parent
    if not parent.is_dir():
        raise FormatError(f"{p}: the directory {parent} does not exist")
    if not os.access(parent, os.W_OK | os.X_OK):
        raise FormatError(f"{p}: the directory {parent} is not writable")
    return p


_PathT = TypeVar("_PathT", bound="str | os.PathLike[str]")  # write_files takes any path key type


def check_targets(paths: Iterable[str | os.PathLike[str]], *, force: bool) -> list[Path]:
    """:func:`check_target` of each, and no name twice."""
    out = [check_target(p, force=force) for p in paths]
    seen: set[Path] = set()
    for p in out:
        if p in seen:
            raise FormatError(f"{p}: named twice")
        seen.add(p)
    return out


def _as_bytes(data: bytes | str) -> bytes:
    return data.encode("utf-8") if isinstance(data, str) else bytes(data)


def _write_temp(p: Path, data: bytes) -> str:
    """Write ``data`` to a new temporary file next to ``p``; its name. Removed again on failure."""
    try:
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=f".{p.name}.", suffix=".tmp")
    except OSError as exc:
        raise FormatError(f"{p}: cannot write ({_reason(exc)})") from None
    try:
        try:
            view = memoryview(data)
            while view:
                n = _os_write(fd, view[:_CHUNK])
                if n <= 0:
                    raise OSError(errno.EIO, "short write")
                view = view[n:]
            os.fsync(fd)
            os.fchmod(fd, 0o644)
        finally:
            os.close(fd)
    except OSError as exc:
        _unlink(tmp)
        raise FormatError(f"{p}: cannot write ({_reason(exc)}); nothing was written") from None
    except BaseException:
        _unlink(tmp)
        raise
    return tmp


def _unlink(path: str) -> None:
    try:
        os.unlink(path)
    except FileNotFoundError:
        pass


def _place(tmp: str, p: Path, *, force: bool) -> None:
    """Rename ``tmp`` to ``p``; without ``force`` never over a name that exists."""
    if force:
        os.replace(tmp, p)
        return
    try:
        os.link(tmp, p)  # fails if p appeared meanwhile: never clobber without force
    except FileExistsError:
        raise FormatError(f"{p}: already exists (use --force to replace it)") from None
    except OSError:  # a file system without hard links
        if os.path.lexists(p):
            raise FormatError(f"{p}: already exists (use --force to replace it)") from None
        os.replace(tmp, p)
    finally:
        _unlink(tmp)


def _sync_dir(directory: Path) -> None:
    try:
        fd = os.open(directory, os.O_RDONLY)
    except OSError:
        return
    try:
        os.fsync(fd)
    except OSError:
        pass
    finally:
        os.close(fd)


def write_file(path: str | os.PathLike[str], data: bytes | str, *, force: bool) -> Path:
    """Write ``data`` (text is UTF-8) to ``path`` atomically; FormatError naming it on failure."""
    return write_files({path: data}, force=force)[0]


def write_files(files: Mapping[_PathT, bytes | str], *, force: bool) -> list[Path]:
    """Write every file or none: check all targets, write all temporaries, then rename them all."""
    targets = check_targets(files, force=force)
    blobs = [_as_bytes(d) for d in files.values()]
    temps: list[str] = []
    try:
        for p, data in zip(targets, blobs, strict=True):
            temps.append(_write_temp(p, data))
    except BaseException:
        for tmp in temps:
            _unlink(tmp)
        raise
    placed: list[Path] = []
    try:
        for p, tmp in zip(targets, temps, strict=True):
            try:
                _place(tmp, p, force=force)
            except OSError as exc:
                raise FormatError(f"{p}: cannot write ({_reason(exc)}); nothing was written") from None
            placed.append(p)
    except BaseException:
        for tmp in temps:
            _unlink(tmp)
        if not force:  # the names were free: take back the ones already placed
            for p in placed:
                _unlink(str(p))
        raise
    for directory in {p.parent for p in targets}:
        _sync_dir(directory)
    return targets


_MAX_STEM_BYTES = 200  # leaves room for a suffix and the temporary file's decoration under 255


def file_stem(name: str, where: str) -> str:
    """``name`` if it can be a file name in the output directory; FormatError naming ``where``.

    A mission's ``name:`` (or ``--name``) decides a file name, never a
    directory: names that are empty, ``.`` or ``..``, hold a path separator
    (``/``, ``\\``), a NUL or another control character, or are too long are
    refused (not sanitised, so a file is never written under a name the user
    did not give).
    """
    if not isinstance(name, str) or not name.strip():
        raise FormatError(f"{where}: must be a non-empty file name (got {name!r})")
    if name in (".", ".."):
        raise FormatError(f"{where}: {name!r} is a directory, not a file name")
    bad = next((c for c in name if c in "/\\" or ord(c) < 32 or ord(c) == 127), None)
    if bad is not None:
        what = "a path separator" if bad in "/\\" else f"the control character {bad!r}"
        raise FormatError(f"{where}: {name!r} holds {what}: it names the output files, not a directory")
    if len(name.encode("utf-8", "surrogateescape")) > _MAX_STEM_BYTES:
        raise FormatError(f"{where}: longer than {_MAX_STEM_BYTES} bytes (a file name must fit)")
    return name
