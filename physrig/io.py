"""Atomic output files: written to a temporary name beside the target, renamed when whole;
outputs checked against the inputs before any work; and a command's outputs taken back
when it fails."""

from __future__ import annotations

import contextlib
import os
import re
import socket
from pathlib import Path
from typing import Iterable, Iterator

from physrig._errors import OutputPathError, UsageError

#: A temporary file of ours: ``.<name>.<pid>@<host>.partial`` or ``.<name>.<pid>@<host>.<what>.partial``
#: (the process it belongs to, and its machine: a cache on storage that several machines share).
_PARTIAL = re.compile(r"\.(\d+)(?:@([\w.-]*))?(?:\.[a-z]+)?\.partial$")
_HOST = re.sub(r"[^\w.-]", "", socket.gethostname())[:40]


def partial_path(path: str | Path, what: str = "") -> Path:
    """The temporary name of ``path`` for this process: hidden, beside it (so that the rename
    is atomic), and telling which process on which machine it belongs to."""
    path = Path(path)
    return path.with_name(f".{path.name}.{os.getpid()}@{_HOST}{'.' + what if what else ''}.partial")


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

    The temporary file is :func:`partial_path`'s, in the same directory (so the
    rename is atomic); if the block raises, or the process is interrupted, it is
    removed and ``path`` is left as it was. A ``path`` whose directory cannot be
    created or written raises :class:`OutputPathError` before any work is done.
    """
    path = check_writable(path, what)
    tmp = partial_path(path)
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


def partial_target(name: str) -> str:
    """The file a temporary name of ours stands for (``.a.mp4.123.partial`` -> ``a.mp4``), so
    messages name what the user asked for; other names unchanged."""
    base = name
    while base.startswith(".") and (m := _PARTIAL.search(base)):
        base = base[1:m.start()]
    return base


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:  # another user's process
        return True
    return True


def clean_stale_partials(folder: str | Path) -> int:
    """Remove the temporary files of processes that died (killed before they could clean
    up) from ``folder``; returns how many. A live process's are left alone."""
    removed = 0
    try:
        entries = list(os.scandir(folder))
    except OSError:
        return 0
    for entry in entries:
        m = _PARTIAL.search(entry.name)
        if m and entry.name.startswith(".") and m.group(2) in (None, _HOST) and int(m.group(1)) != os.getpid() \
                and not _alive(int(m.group(1))):
            with contextlib.suppress(OSError):
                os.unlink(entry.path)
                removed += 1
    return removed


def _identity(path: Path):
    try:
        st = os.stat(path)
    except OSError:
        return None
    return st.st_dev, st.st_ino, st.st_mtime_ns, st.st_size


class OutputGuard:
    """A command's outputs, taken back if it fails: each output declared with
    :meth:`declare` that the failed run created or replaced is removed (a run that fails
    leaves no file that looks whole), and dead processes' temporary files beside them go."""

    def __init__(self) -> None:
        self._before: dict[Path, object] = {}

    def declare(self, paths: Iterable[Path]) -> None:
        for path in paths:
            path = Path(os.path.abspath(path))
            self._before.setdefault(path, _identity(path))
            clean_stale_partials(path.parent)

    def rollback(self) -> list[Path]:
        removed = []
        for path, before in self._before.items():
            now = _identity(path)
            if now is not None and now != before and path.is_file():
                with contextlib.suppress(OSError):
                    path.unlink()
                    removed.append(path)
            clean_stale_partials(path.parent)
        return removed


#: The guard of the command running in this process (set by the command line).
guard = OutputGuard()


def _same(a: Path, b: Path) -> bool:
    if os.path.realpath(a) == os.path.realpath(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:
        return False


def check_distinct(inputs: dict[str, Path | None], outputs: dict[str, Path | None]) -> None:
    """Refuse, before any work, an output that is one of the inputs (the same path, a hard
    link or a symlink to it: writing it would destroy the input) or that two outputs
    share. Keys are the flags as the user wrote them; None values are not given.
    The outputs are declared to :data:`guard`."""
    ins = [(flag, Path(p)) for flag, p in inputs.items() if p is not None]
    outs = [(flag, Path(p)) for flag, p in outputs.items() if p is not None]
    for flag, out in outs:
        for in_flag, src in ins:
            if _same(out, src):
                raise UsageError(f"{flag} {out} is the input {in_flag} {src}: writing it would destroy the input; "
                                 "choose another output path")
    for i, (flag, out) in enumerate(outs):
        for other, path in outs[:i]:
            if _same(out, path):
                raise UsageError(f"{other} and {flag} both name {out}; give each output its own path")
    guard.declare(p for _, p in outs)


def os_error(exc: BaseException, path: str | Path) -> OSError | None:
    """A library's I/O failure that carries an errno (FFmpeg's, zlib's) as the plain
    :class:`OSError` of ``path`` (the file the user named), or None if it carries none; the
    command line says those (disk full, read-only) in one line."""
    code = getattr(exc, "errno", None)
    if not isinstance(code, int) or code <= 0:
        return None
    return OSError(code, os.strerror(code), str(path))
