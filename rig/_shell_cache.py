"""Spring shells kept by content in ``$PHYSRIG_HOME/shells``.

Building a character's shell (extruding it, checking its tetrahedra in every blendshape for
its boundary, weighing its springs) takes a fifth of a second of CPU at every start of
``physrig animate``, beside the tracker that every later stage waits on; and it is the same
for the same character, parameters and code. An entry is the pickled build, keyed by all of
those: physrig's rig code by its fingerprint, numpy's and scipy's versions (whose objects it
holds), so that no entry is read by code other than what wrote it. An entry that does not
read back is rebuilt, the most recently used few are kept, and a write cut short leaves only
a temporary file, which the next write removes.
"""

from __future__ import annotations

import contextlib
import hashlib
import os
import pickle
from pathlib import Path

import numpy as np

from physrig.io import atomic_output, clean_stale_partials
from physrig.paths import cache_home, code_fingerprint

#: Bumped if what an entry holds changes in a way the code's fingerprint does not show.
SHELL_RECIPE = 1
#: Entries kept (a few MB each): the most recently used.
KEEP = 8


def shell_key(*parts) -> str:
    """A key for a shell built from ``parts`` (arrays, or values with an exact ``repr``)."""
    import scipy

    h = hashlib.sha256(f"shell {SHELL_RECIPE} numpy {np.__version__} scipy {scipy.__version__}\0".encode())
    h.update(code_fingerprint((Path(__file__).parent,)).encode())
    for part in parts:
        if isinstance(part, np.ndarray):
            h.update(f"{part.dtype.str}{part.shape}".encode())
            h.update(np.ascontiguousarray(part).tobytes())
        else:
            h.update(repr(part).encode())
        h.update(b"\0")
    return h.hexdigest()[:24]


def _path(key: str) -> Path:
    return cache_home() / "shells" / f"shell-{key}.pkl"


def load(key: str):
    """The entry under ``key``, or None (missing, or not readable as one)."""
    path = _path(key)
    try:
        with open(path, "rb") as fh:
            found = pickle.load(fh)
    except Exception:  # noqa: BLE001 - missing, cut short or damaged: whatever it is, it is rebuilt
        return None
    with contextlib.suppress(OSError):
        os.utime(path)  # used: kept the longer
    return found


def store(key: str, value) -> None:
    """Keep ``value`` under ``key`` (written whole or not at all), and only the newest
    :data:`KEEP` entries; a cache that cannot be written costs the next run the build again."""
    path = _path(key)
    clean_stale_partials(path.parent)  # what a run killed while writing left, never read
    try:
        with atomic_output(path, "spring shell cache") as tmp:
            tmp.write_bytes(pickle.dumps(value, protocol=pickle.HIGHEST_PROTOCOL))
        entries = sorted(path.parent.glob("shell-*.pkl"), key=lambda p: p.stat().st_mtime, reverse=True)
        for old in entries[KEEP:]:
            old.unlink(missing_ok=True)
    except OSError:
        pass
