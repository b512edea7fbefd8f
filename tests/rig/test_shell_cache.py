"""The spring shell kept between runs (rig._shell_cache): a shell read back moves exactly as
the one built, a damaged entry is rebuilt, other parameters get an entry of their own, and
only the newest few are kept."""

import numpy as np
import pytest

from rig import PhysicsLayer
from rig import _shell_cache


@pytest.fixture()
def home(tmp_path, monkeypatch):
    monkeypatch.setenv("PHYSRIG_HOME", str(tmp_path))
    return tmp_path


def _entries(home):
    return sorted((home / "shells").glob("shell-*.pkl"))


def _motion(layer, frames=12):
    """The surface over a quick head turn with a jaw opening: the springs at work."""
    out = []
    for i in range(frames):
        angle = 0.3 * np.sin(i / 3.0)
        pose = np.eye(4)
        pose[:3, :3] = [[np.cos(angle), 0, np.sin(angle)], [0, 1, 0], [-np.sin(angle), 0, np.cos(angle)]]
        weights = np.zeros(len(layer.rig.names))
        weights[layer.rig.index("jawOpen")] = 0.5 + 0.5 * np.sin(i / 2.0)
        out.append(layer.step(weights, pose, 1 / 30)[0])
    return np.stack(out)


def test_a_shell_read_back_moves_as_the_one_built(default_rig, home, monkeypatch):
    built = PhysicsLayer(default_rig)
    assert len(_entries(home)) == 1
    monkeypatch.setattr(PhysicsLayer, "_build", lambda *a: pytest.fail("built again, not read back"))
    read = PhysicsLayer(default_rig)
    monkeypatch.undo()
    fresh = PhysicsLayer(default_rig, cache=False)
    assert np.array_equal(read.skin, built.skin) and read.thickness == built.thickness
    first, again, plain = _motion(built), _motion(read), _motion(fresh)
    assert np.abs(first - default_rig.neutral).max() > 1e-4  # it moved
    assert np.array_equal(again, first) and np.array_equal(plain, first)


def test_a_damaged_entry_is_rebuilt(default_rig, home):
    PhysicsLayer(default_rig)
    (entry,) = _entries(home)
    entry.write_bytes(entry.read_bytes()[:1000])  # cut short, as a full disk would leave it
    layer = PhysicsLayer(default_rig)
    assert layer.sim is not None and entry.stat().st_size > 1_000_000
    assert np.array_equal(_motion(layer, 3), _motion(PhysicsLayer(default_rig, cache=False), 3))


def test_other_parameters_get_their_own_entry_and_the_newest_are_kept(default_rig, home, monkeypatch):
    monkeypatch.setattr(_shell_cache, "KEEP", 2)
    soft, stiff = PhysicsLayer(default_rig, frequency=4.0), PhysicsLayer(default_rig, frequency=12.0)
    assert soft.sim.model.stiffness < stiff.sim.model.stiffness
    assert len(_entries(home)) == 2
    PhysicsLayer(default_rig, frequency=4.0)  # read back: now the most recently used
    PhysicsLayer(default_rig, thickness=0.005)  # a third entry: the 12-Hz one, used longest ago, goes
    assert len(_entries(home)) == 2
    builds = []
    build = PhysicsLayer._build
    monkeypatch.setattr(PhysicsLayer, "_build", lambda self, *a: builds.append(a) or build(self, *a))
    again = PhysicsLayer(default_rig, frequency=4.0)
    assert builds == [] and again.sim.model.stiffness == soft.sim.model.stiffness
    PhysicsLayer(default_rig, frequency=12.0)
    assert len(builds) == 1


def test_what_a_killed_write_left_goes_with_the_next_write(default_rig, home):
    """A run killed while it wrote an entry leaves only its temporary file (never read as an
    entry); the next write removes it, while a live process's is left alone."""
    import os
    import subprocess
    import sys

    from physrig.io import partial_path

    dead = subprocess.run([sys.executable, "-c", "import os; print(os.getpid())"], capture_output=True, text=True)
    folder = home / "shells"
    folder.mkdir()
    mine = partial_path(folder / "shell-0.pkl")  # this live process's
    stale = mine.with_name(mine.name.replace(f".{os.getpid()}@", f".{int(dead.stdout)}@"))
    for path in (stale, mine):
        path.write_bytes(b"\0" * 1000)
    PhysicsLayer(default_rig)
    assert not stale.exists() and mine.exists()
    assert len(_entries(home)) == 1
