"""The stage cache of ``physrig animate``: results kept by content hash under
``$PHYSRIG_HOME/animate``.

The track (video bytes, interval, tracker settings, models), the solve (track, rig, solve
settings) and the clone (character file, clone settings) are each an entry
``<kind>-<key>.npz``; a track's landmarks sit beside it in a raw file read a frame at a
time, so memory stays flat however long the video. An entry is written only when its run
succeeds, under a temporary name renamed into place: an interrupted run leaves nothing a
later run would trust, and a damaged entry is rebuilt.
"""

from __future__ import annotations

import hashlib
import json
import os
from pathlib import Path

import warnings

import numpy as np

from physrig import PhysrigError, RigFormatError
from physrig.files import read_npz
from physrig.io import atomic_output, clean_stale_partials, partial_path


def hash_file(path: Path) -> str:
    """SHA-256 of a file's bytes, or of an image folder's names and contents."""
    h = hashlib.sha256()
    if path.is_dir():
        for p in sorted(path.iterdir()):
            h.update(p.name.encode())
            if p.is_file():
                h.update(hash_file(p).encode())
        return h.hexdigest()
    with open(path, "rb") as fh:
        for block in iter(lambda: fh.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def cache_key(*parts) -> str:
    """A key for the JSON-representable ``parts`` (others by their ``str``)."""
    return hashlib.sha256(json.dumps(parts, sort_keys=True, default=str).encode()).hexdigest()[:24]


class StageCache:
    """Entries under ``directory``, or none at all when it is None (``--no-cache``).

    ``status`` says per kind what happened: ``hit``, ``miss``, ``off`` or why an entry was rebuilt.
    """

    def __init__(self, directory: Path | None):
        self.directory = directory
        self.status: dict[str, str] = {}
        if directory is None:
            return
        try:
            directory.mkdir(parents=True, exist_ok=True)
            usable = os.access(directory, os.W_OK | os.X_OK)
        except OSError:
            usable = False
        if not usable:
            warnings.warn(f"the stage cache {directory} cannot be written (not a folder you can write); "
                          "running without it", stacklevel=2)
            self.directory = None
            return
        clean_stale_partials(directory)  # what killed runs left, never trusted, removed

    def load(self, kind: str, key: str) -> dict | None:
        """The arrays of an entry, or None (missing, damaged, or the cache is off)."""
        if self.directory is None:
            self.status[kind] = "off"
            return None
        path = self.directory / f"{kind}-{key}.npz"
        if not path.is_file():
            self.status[kind] = "miss"
            return None
        try:
            data = read_npz(path, RigFormatError, "cache entry", "it is rebuilt")
        except PhysrigError:
            self.status[kind] = "damaged, rebuilt"
            return None
        self.status[kind] = "hit"
        return data

    def save(self, kind: str, key: str, **arrays) -> None:
        if self.directory is None:
            return
        try:
            with atomic_output(self.directory / f"{kind}-{key}.npz", "cache entry") as tmp, open(tmp, "wb") as fh:
                np.savez(fh, **arrays)
        except (OSError, PhysrigError) as exc:  # a cache: the run's own outputs matter, not this
            warnings.warn(f"the stage cache could not keep the {kind} ({exc}); it is computed again next time",
                          stacklevel=2)

    def landmarks(self, key: str):
        """A cached track's landmarks and blendshape scores, to be read a frame at a time: an
        open file, its frame count, landmarks and scores per frame; or None."""
        if self.directory is None:
            return None
        path = self.directory / f"track-{key}.f32"
        meta = self.load("track", key)
        if meta is None or not path.is_file():
            self.status["track"] = "miss"
            return None
        if not {"frames", "landmarks", "scores"} <= set(meta):
            self.status["track"] = "damaged (format), rebuilt"
            return None
        frames, L, S = int(meta["frames"]), int(meta["landmarks"]), int(meta["scores"])
        if path.stat().st_size != frames * (2 * L + S) * 4:
            self.status["track"] = "damaged (size), rebuilt"
            return None
        return open(path, "rb"), frames, L, S

    def landmark_writer(self, key: str):
        """A temporary raw file for a track's landmarks and scores (``<f4``, a frame's (L, 2)
        landmarks then its S scores), renamed into
        place by :meth:`commit_landmarks`; None when the cache is off."""
        if self.directory is None:
            return None
        self.directory.mkdir(parents=True, exist_ok=True)
        return open(partial_path(self.directory / f"track-{key}.f32"), "wb")

    def commit_landmarks(self, key: str, fh, frames: int, L: int, S: int) -> None:
        fh.close()
        os.replace(fh.name, self.directory / f"track-{key}.f32")
        self.save("track", key, frames=np.int64(frames), landmarks=np.int64(L), scores=np.int64(S))
