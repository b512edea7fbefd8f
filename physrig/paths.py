"""Where physrig keeps what it builds: the cache directory and the assets in it."""

from __future__ import annotations

import os
from pathlib import Path


def cache_home() -> Path:
    """The cache directory: ``$PHYSRIG_HOME``, default ``~/.cache/physrig``."""
    env = os.environ.get("PHYSRIG_HOME")
    return Path(env).expanduser() if env else Path.home() / ".cache" / "physrig"


def face_model_dir() -> Path:
    """The folder of the face detector and landmark models (built by ``physrig assets``)."""
    return cache_home() / "face_landmarker"


def face_models_fingerprint() -> str:
    """The face models' manifest (their SHA-256s and recipe), for cache keys; "" if not built."""
    manifest = face_model_dir() / "manifest.json"
    return manifest.read_text() if manifest.is_file() else ""
