"""Shared fixtures: the default head rig (built by `physrig assets`) and a CLI runner."""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import pytest


@pytest.fixture(scope="session")
def default_rig():
    from pipeline import default_rig_path
    from rig import load_rig

    return load_rig(default_rig_path())


@pytest.fixture(scope="session")
def default_rig_path():
    from pipeline import default_rig_path

    return default_rig_path()


def run_physrig(*args: str, env: dict | None = None, timeout: float = 600) -> subprocess.CompletedProcess:
    """Run the ``physrig`` command (this interpreter's) and capture its output."""
    full_env = dict(os.environ)
    full_env.update(env or {})
    return subprocess.run([sys.executable, "-m", "pipeline", *map(str, args)], capture_output=True, text=True,
                          env=full_env, timeout=timeout)


@pytest.fixture
def physrig():
    return run_physrig


def assert_clean_failure(proc: subprocess.CompletedProcess, match: str) -> None:
    """A bad-input failure: non-zero exit, one line on stderr naming the problem, no traceback."""
    import re

    assert proc.returncode != 0, proc.stdout + proc.stderr
    assert "Traceback" not in proc.stderr, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1, proc.stderr
    assert re.search(match, lines[0]), lines[0]


#: Everything `physrig assets` and the first runs build into the cache but the stage cache.
BUILT = ("face_landmarker", "rig", "embeddings", "modes")


def cache_home_with_assets(home: Path, names=("rig", "face_landmarker"), copy: bool = False) -> Path:
    """A fresh cache home holding the built assets ``names`` (its stage cache starts empty):
    links to this machine's, or copies (``copy``) a test may damage or mount read-only."""
    import shutil

    from physrig.paths import cache_home

    home.mkdir(parents=True, exist_ok=True)
    for name in names:
        source = cache_home() / name
        if source.is_dir() and not (home / name).exists():
            shutil.copytree(source, home / name) if copy else os.symlink(source, home / name)
    return home


REPO = Path(__file__).resolve().parents[1]
#: Real facial performances (../shared/footage, beside the repository here and in CI).
FOOTAGE = REPO.parent / "shared" / "footage"


@pytest.fixture(scope="session")
def footage():
    """The folder of the shared real clips (its README lists them)."""
    if not (FOOTAGE / "d0.mp4").is_file():
        pytest.fail(f"the real footage is missing: expected {FOOTAGE} (the shared folder beside the repository)")
    return FOOTAGE


@pytest.fixture(scope="session")
def astronaut():
    """A real face photo shipped with scikit-image (512x512 RGB)."""
    from skimage import data

    return data.astronaut()
