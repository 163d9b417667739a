"""Atomic file output: write to a temporary file beside the target, then rename."""

from __future__ import annotations

import os
import tempfile
from pathlib import Path

from ._errors import ShadingRigError


def write_bytes_atomic(path: str | os.PathLike[str], data: bytes) -> Path:
    """Write ``data`` to ``path`` so that readers see the old file or the new one, never half.

    The bytes go to a temporary file in the same folder, are flushed and
    fsync'd, and the file is renamed over ``path`` (``os.replace`` is atomic on
    POSIX and Windows within one file system). Parent folders are created.
    """
    target = Path(path)
    target.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{target.name}.", suffix=".tmp", dir=target.parent)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
            fh.flush()
            os.fsync(fh.fileno())
        os.chmod(tmp, 0o644)
        os.replace(tmp, target)
    except BaseException:
        try:
            os.unlink(tmp)
        except FileNotFoundError:
            pass
        raise
    return target


def write_text_atomic(path: str | os.PathLike[str], text: str) -> Path:
    """``write_bytes_atomic`` for UTF-8 text."""
    return write_bytes_atomic(path, text.encode("utf-8"))


def _first_existing(path: Path) -> Path:
    p = path
    while not p.exists() and p != p.parent:
        p = p.parent
    return p


def _writable_folder(folder: Path, what: str, shown: Path) -> None:
    base = _first_existing(folder)
    if not base.is_dir():
        raise ShadingRigError(f"{what} {shown}: cannot be written, {base} is a file: choose a place that is not under a file")
    if not os.access(base, os.W_OK | os.X_OK):
        raise ShadingRigError(f"{what} {shown}: {base} is not writable: choose an output place you can write to")


def check_output_file(path: str | os.PathLike[str], what: str = "-o") -> Path:
    """Refuse, before any work, an output file that cannot be written: a folder there, a file where its
    folder would be, a folder that is not writable. ``what`` names the option in the message."""
    p = Path(path)
    if p.is_dir():
        raise ShadingRigError(f"{what} {p} is a folder: give the file to write, e.g. {p / 'out.png'}")
    _writable_folder(p.parent, what, p)
    return p


def check_output_folder(path: str | os.PathLike[str], what: str = "-o") -> Path:
    """Refuse, before any work, an output folder that cannot be made or written: a file there, under a
    file, not writable."""
    p = Path(path)
    if p.exists() and not p.is_dir():
        raise ShadingRigError(f"{what} {p} is a file: give a folder (it is created if missing)")
    _writable_folder(p, what, p)
    return p
