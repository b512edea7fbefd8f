"""Where physrig keeps what it builds: the cache directory and the assets in it."""

from __future__ import annotations

import functools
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


#: physrig's own packages: what :func:`code_fingerprint` reads.
PACKAGES = ("physrig", "pipeline", "rig", "render", "tracking", "export")


@functools.lru_cache(maxsize=None)
def code_fingerprint(roots: tuple | None = None) -> str:
    """A SHA-256 of physrig's own code and data (the files under its packages' folders, or
    under the folders ``roots``, compiled caches aside), for keys of finished outputs: a
    change that bumps no revision still changes what a command makes from the same input.
    Read once per process."""
    import hashlib
    from importlib.util import find_spec

    if roots is None:
        roots = [Path(find_spec(name).origin).parent for name in PACKAGES]
    h = hashlib.sha256()
    for root in map(Path, roots):
        for path in sorted(p for p in root.rglob("*") if p.is_file() and "__pycache__" not in p.parts):
            h.update(f"{root.name}/{path.relative_to(root).as_posix()}\0".encode())
            h.update(path.read_bytes())
    return h.hexdigest()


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
