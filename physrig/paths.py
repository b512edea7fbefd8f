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


def check_home() -> Path:
    """The cache directory, made if missing, refused up front when it cannot be one (a
    file, or a place no folder can be made in); a folder that exists but cannot be written
    is allowed (what is built there is read; the stage cache is then skipped)."""
    from physrig._errors import UsageError

    home = cache_home()
    where = "PHYSRIG_HOME" if os.environ.get("PHYSRIG_HOME") else "the cache directory"
    if home.exists() and not home.is_dir():
        raise UsageError(f"{where} {home} is a file, not a folder; point PHYSRIG_HOME at a folder (or unset it)")
    try:
        home.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"{where} {home} cannot be created ({exc.strerror}); point PHYSRIG_HOME at a folder you "
                         "can write") from None
    return home
