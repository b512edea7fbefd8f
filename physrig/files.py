"""Reading what a user hands physrig, defensively: inputs that are regular files, ``.npz``
archives read member by member against their declared sizes (never unpickled), JSON with
a size bound, and the checks a loaded array must pass. Every failure is a
:class:`PhysrigError` subclass with a message that says what to do."""

from __future__ import annotations

import json
import math
import os
import stat
import tokenize
import zipfile
import zlib
from pathlib import Path
from typing import Any, Callable

import numpy as np

from physrig._errors import InputNotFoundError, PhysrigError, UsageError

#: The most bytes one input archive may unpack to (a rig with an embedding is ~100 MB).
NPZ_LIMIT = 1 << 30
#: The largest JSON file read (a per-vertex map of 100,000 entries is a few MB).
JSON_LIMIT = 64 << 20
#: Errors the standard library and numpy raise on malformed data (not on a bug of ours).
DATA_ERRORS = (ValueError, KeyError, TypeError, IndexError, AttributeError, OverflowError, EOFError, SyntaxError,
               tokenize.TokenError, zipfile.BadZipFile, zlib.error, NotImplementedError, UnicodeError, RecursionError)


def _kind(mode: int) -> str:
    for test, name in ((stat.S_ISDIR, "a folder"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return name
    return "not a regular file"


def check_input(path: str | Path, what: str, folder: bool = False) -> Path:
    """``path`` if it is a regular file (or, with ``folder``, a directory), else an error
    naming ``what``: missing (:class:`InputNotFoundError`), or a stream, device or folder,
    which physrig refuses before reading (it would block or never end)."""
    path = Path(path)
    try:
        mode = os.stat(path).st_mode
    except FileNotFoundError:
        raise InputNotFoundError(f"{what} not found: {path}") from None
    except OSError as exc:
        raise InputNotFoundError(f"cannot read {what} {path}: {exc.strerror}") from None
    if stat.S_ISREG(mode) or (folder and stat.S_ISDIR(mode)):
        return path
    wanted = "a regular file or a folder of images" if folder else "a regular file"
    raise UsageError(f"{what} {path} is {_kind(mode)}; give {wanted}")


def read_npz(path: str | Path, error: type[PhysrigError], what: str, hint: str,
             limit: int = NPZ_LIMIT) -> dict[str, np.ndarray]:
    """Every array of the ``.npz`` archive at ``path``, read without pickles.

    Each member's header is read first and its size (shape × item size) checked against the
    bytes the archive holds for it and against ``limit`` in all, before anything is
    allocated. A damaged, truncated or hostile file raises ``error`` with "cannot read
    ``what`` ``path``: <the problem>; ``hint``".
    """
    def fail(problem: str):
        return error(f"cannot read {what} {path}: {problem}; {hint}")

    arrays: dict[str, np.ndarray] = {}
    total = 0
    try:
        with zipfile.ZipFile(path) as zf:
            for info in zf.infolist():
                if not info.filename.endswith(".npy"):
                    continue
                if info.flag_bits & 0x1:
                    raise fail(f"array {info.filename!r} is encrypted")
                with zf.open(info) as fh:
                    version = np.lib.format.read_magic(fh)
                    if version == (1, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_1_0(fh)
                    elif version == (2, 0):
                        shape, fortran, dtype = np.lib.format.read_array_header_2_0(fh)
                    else:
                        raise fail(f"array {info.filename!r} is in .npy version {version}, not 1.0 or 2.0")
                    if dtype.hasobject or dtype.kind not in "biufcSU":
                        raise fail(f"array {info.filename!r} holds {'Python objects (pickled data, which physrig never loads)' if dtype.hasobject else f'{dtype} records'}")
                    nbytes = math.prod(shape) * dtype.itemsize
                    held = info.file_size - fh.tell()
                    if nbytes != held:
                        raise fail(f"array {info.filename!r} declares {nbytes} bytes, the archive holds {held}")
                    total += nbytes
                    if total > limit:
                        raise fail(f"its arrays unpack to more than {limit >> 20} MB")
                    data = bytearray(fh.read(nbytes))
                if len(data) != nbytes:
                    raise fail(f"array {info.filename!r} is cut short")
                array = np.frombuffer(data, dtype=dtype)
                arrays[info.filename[:-4]] = array.reshape(shape, order="F" if fortran else "C")
    except PhysrigError:
        raise
    except FileNotFoundError:
        raise InputNotFoundError(f"{what} not found: {path}") from None
    except zipfile.BadZipFile as exc:
        raise fail(f"not an .npz archive or damaged ({exc})") from None
    except (OSError, *DATA_ERRORS) as exc:
        raise fail(f"damaged ({type(exc).__name__}: {exc})") from None
    return arrays


def read_json(path: str | Path, error: type[PhysrigError], what: str, expected: str, limit: int = JSON_LIMIT) -> Any:
    """The JSON value in ``path`` (at most ``limit`` bytes); ``error`` naming ``what`` and
    the ``expected`` form when it cannot be read or parsed."""
    path = check_input(path, what)
    if path.stat().st_size > limit:
        raise error(f"{what} {path} is {path.stat().st_size >> 20} MB, more than the {limit >> 20} MB read; "
                    f"expected {expected}")
    try:
        return json.loads(path.read_bytes().decode("utf-8"), parse_constant=_no_constant)
    except OSError as exc:
        raise error(f"cannot read {what} {path}: {exc.strerror}") from None
    except (*DATA_ERRORS,) as exc:
        raise error(f"{what} {path} is not valid JSON ({exc}); expected {expected}") from None


def _no_constant(name: str):
    raise ValueError(f"{name} is not a number JSON allows")


def interpret(error: type[PhysrigError], what: str, expected: str, read: Callable[[], Any]) -> Any:
    """``read()``, with a malformed structure (a list where a dict was expected, a string for
    a number, a missing key) said as ``error``: "``what``: <the problem>; expected ..."."""
    try:
        return read()
    except PhysrigError:
        raise
    except KeyError as exc:
        raise error(f"{what}: missing {exc}; expected {expected}") from None
    except (*DATA_ERRORS,) as exc:
        raise error(f"{what}: {exc}; expected {expected}") from None


def require(arrays: dict[str, np.ndarray], key: str, error: type[PhysrigError], where: str, kinds: str = "f",
            ndim: int | None = None, finite: bool = False) -> np.ndarray:
    """``arrays[key]``, checked: present, of a dtype kind in ``kinds``, of ``ndim`` dimensions,
    and (``finite``) no NaN or infinity; else ``error`` naming ``where`` and the key."""
    if key not in arrays:
        raise error(f"{where}: no {key!r} array (found {', '.join(sorted(arrays)) or 'none'})")
    a = arrays[key]
    if a.dtype.kind not in kinds:
        raise error(f"{where}: {key!r} is {a.dtype}, expected {'numbers' if set(kinds) & set('fiu') else kinds}")
    if ndim is not None and a.ndim != ndim:
        raise error(f"{where}: {key!r} has shape {a.shape}, expected {ndim} dimensions")
    if finite and a.dtype.kind in "fc" and not np.isfinite(a).all():
        raise error(f"{where}: {key!r} holds NaN or infinite values")
    return a
