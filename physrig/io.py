"""Atomic output files: written to a temporary name beside the target, renamed when whole."""

from __future__ import annotations

import contextlib
import os
from pathlib import Path
from typing import Iterator

from physrig._errors import OutputPathError


def check_writable(path: str | Path, what: str = "output") -> Path:
    """Raise :class:`OutputPathError` unless a file can be created at ``path`` (its folder is made)."""
    path = Path(path)
    if path.is_dir():
        raise OutputPathError(f"{what} path {path} is a directory; give a file name")
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise OutputPathError(
            f"cannot create the directory for {what} {path}: {exc.strerror}; choose another path"
        ) from None
    if not os.access(path.parent, os.W_OK):
        raise OutputPathError(f"cannot write {what} {path}: permission denied; choose another path")
    return path


@contextlib.contextmanager
def atomic_output(path: str | Path, what: str = "output") -> Iterator[Path]:
    """Yield a temporary path beside ``path``; rename it to ``path`` if the block succeeds.

    The temporary file is ``.<name>.<pid>.partial`` in the same directory (so the
    rename is atomic); if the block raises, or the process is interrupted, it is
    removed and ``path`` is left as it was. A ``path`` whose directory cannot be
    created or written raises :class:`OutputPathError` before any work is done.
    """
    path = check_writable(path, what)
    tmp = path.with_name(f".{path.name}.{os.getpid()}.partial")
    try:
        tmp.touch()
    except OSError as exc:
        raise OutputPathError(f"cannot write {what} {path}: {exc.strerror}; choose another path") from None
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
