"""``physrig animate`` stopped from outside: SIGTERM or SIGKILL, 3 s and 10 s in, to the main
process or to the render process. Nothing is left in the output folder, the exit status
says what happened, and a killed run's cache partials are removed by the next run."""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from physrig.io import partial_path, partial_target
from tests.conftest import BUILT, cache_home_with_assets


def _children(pid: int) -> list[int]:
    out = []
    for task in Path(f"/proc/{pid}/task").iterdir():
        out += [int(c) for c in (task / "children").read_text().split()]
    return out


def _alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().split()[2] != "Z"
    except FileNotFoundError:
        return False


def _animate(video, out: Path, home: Path, *extra) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "pipeline", "animate", str(video), "-o", str(out / "a.mp4"),
                             "--csv", str(out / "a.csv"), "--glb", str(out / "a.glb"), "--pc2", str(out / "a.pc2"),
                             *extra], env={**os.environ, "PHYSRIG_HOME": str(home)}, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


@pytest.mark.slow
@pytest.mark.parametrize("target", ["main", "render"])
@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGKILL], ids=["SIGTERM", "SIGKILL"])
@pytest.mark.parametrize("after", [3.0, 10.0], ids=["3s", "10s"])
def test_stopped_animate_leaves_nothing(footage, tmp_path, target, sig, after):
    home, out = cache_home_with_assets(tmp_path / "home", BUILT, copy=True), tmp_path / "out"
    proc = _animate(footage / "d6.mp4", out, home)  # 34 s of real footage: still running at 10 s
    time.sleep(after)
    # On a loaded machine 3 s may still be the set-up: the stop is meant to land once the
    # frames flow (the render process started, the track's partial file open in the cache).
    deadline = time.time() + 60
    while not (_children(proc.pid) and list((home / "animate").glob("*.partial"))) and time.time() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.1)
    assert proc.poll() is None, proc.communicate()
    render = _children(proc.pid)
    assert render, "the render process has not started"
    victim = proc.pid if target == "main" else render[0]
    os.kill(victim, sig)
    _, err = proc.communicate(timeout=90)
    deadline = time.time() + 30  # a render process whose parent was killed notices within a second or two
    while any(_alive(p) for p in render) and time.time() < deadline:
        time.sleep(0.2)
    assert not any(_alive(p) for p in render), "the render process outlived the run"
    if target == "main":
        assert proc.returncode == (143 if sig == signal.SIGTERM else -signal.SIGKILL), err
    else:
        assert proc.returncode == 1, err
    if proc.returncode > 0:
        lines = [ln for ln in err.splitlines() if ln.strip()]
        assert len(lines) == 1 and "Traceback" not in err and ".partial" not in err, err
    left = sorted(p.name for p in out.iterdir()) if out.exists() else []
    assert left == [], f"left in the output folder: {left}"

    # What a killed main process leaves in the cache (its track's partial file) goes with the next run.
    stale = [p for p in (home / "animate").iterdir() if p.name.endswith(".partial")] if (home / "animate").is_dir() else []
    if sig == signal.SIGKILL and target == "main":
        assert stale and all(str(proc.pid) in p.name for p in stale), stale
    nxt = _animate(footage / "d0.mp4", tmp_path / "next", home, "--end", "0.5")
    _, err = nxt.communicate(timeout=120)
    assert nxt.returncode == 0, err
    assert not [p for p in (home / "animate").iterdir() if p.name.endswith(".partial")]


@pytest.mark.slow
@pytest.mark.parametrize("after", [0.3, 1.0])
def test_render_process_killed_while_it_starts_is_reported(footage, tmp_path, after):
    """Killed before it says it is ready (it may die mid-message), the render process is
    reported at once: a closed socket polls readable, so that alone must not look like a message."""
    home, out = cache_home_with_assets(tmp_path / "home", BUILT, copy=True), tmp_path / "out"
    proc = _animate(footage / "d6.mp4", out, home)
    deadline = time.time() + 60
    while not _children(proc.pid) and time.time() < deadline:
        assert proc.poll() is None, proc.communicate()
        time.sleep(0.02)
    time.sleep(after)
    os.kill(_children(proc.pid)[0], signal.SIGKILL)
    _, err = proc.communicate(timeout=30)
    assert proc.returncode == 1, err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in err, err
    assert "render process ended unexpectedly" in err or "could not start the render process" in err, err
    assert (sorted(p.name for p in out.iterdir()) if out.exists() else []) == []


def test_partial_names_map_back_to_the_outputs():
    """Messages name the file the user asked for, never our temporary name for it."""
    assert partial_target(".a.mp4.123.partial") == "a.mp4"
    assert partial_target("..a.mp4.123.video.partial.456.partial") == "a.mp4"
    assert partial_target("a.mp4") == "a.mp4"
    assert partial_target(partial_path(partial_path("/x/a.mp4", "video")).name) == "a.mp4"
    assert partial_path("/x/a.mp4").parent == Path("/x")


@pytest.mark.slow
def test_track_overlay_stopped_then_run_again(footage, tmp_path):
    """SIGTERM in ``track --overlay`` keeps nothing; what a SIGKILL leaves beside the outputs
    (it cannot clean up) goes with the next run that writes there."""
    out = tmp_path / "out"
    cmd = [sys.executable, "-m", "pipeline", "track", str(footage / "d6.mp4"), "-o", str(out / "t.npz"),
           "--overlay", str(out / "o.mp4")]
    for sig, code in ((signal.SIGTERM, 143), (signal.SIGKILL, -signal.SIGKILL)):
        proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        time.sleep(3.0)
        assert proc.poll() is None
        proc.send_signal(sig)
        _, err = proc.communicate(timeout=60)
        assert proc.returncode == code, err
        left = sorted(p.name for p in out.iterdir()) if out.exists() else []
        if sig == signal.SIGTERM:
            assert left == [] and "Traceback" not in err, (left, err)
        else:
            assert left and all(f".{proc.pid}@" in n and n.endswith(".partial") for n in left), left
    done = subprocess.run([sys.executable, "-m", "pipeline", "track", str(footage / "d0.mp4"), "-o", str(out / "t.npz")],
                          capture_output=True, text=True, timeout=300)
    assert done.returncode == 0, done.stderr
    assert sorted(p.name for p in out.iterdir()) == ["t.npz"]


_ORPHAN = """
import multiprocessing, os, subprocess, sys
ours, theirs = multiprocessing.Pipe(duplex=True)
panels = os.memfd_create("physrig-panels")
child = subprocess.Popen([sys.executable, "-m", "pipeline._present", str(theirs.fileno()), str(panels),
                          str(os.getpid())], pass_fds=(theirs.fileno(), panels), start_new_session=True,
                         stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
# Another process keeps our end of the pipe open: the render process sees no end of file.
keeper = subprocess.Popen([sys.executable, "-c", "import time; time.sleep(60)"], pass_fds=(ours.fileno(),),
                          start_new_session=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
print(child.pid, keeper.pid, flush=True)
os._exit(0)  # gone before sending the spec
"""


def test_a_render_process_whose_parent_dies_before_the_spec_ends(tmp_path):
    """The render process still starting (no spec yet, its pipe held open elsewhere) when its
    parent dies ends within a few seconds of its own, not after the pipe closes."""
    from tests.conftest import REPO

    done = subprocess.run([sys.executable, "-c", _ORPHAN], capture_output=True, text=True, cwd=REPO, timeout=60,
                          env={**os.environ, "PYTHONPATH": str(REPO)})
    pid, keeper = (int(v) for v in done.stdout.split())
    try:
        deadline = time.time() + 10
        while _alive(pid) and time.time() < deadline:
            time.sleep(0.2)
        assert not _alive(pid), "the render process outlived its parent"
    finally:
        for p in (pid, keeper):
            with contextlib.suppress(ProcessLookupError):
                os.kill(p, signal.SIGKILL)


def test_render_process_that_dies_says_why(footage, tmp_path):
    """A render process that ends on its own (here: before its imports, with a line on its
    stderr and status 3) is reported with its status and that line, in one line."""
    site = tmp_path / "site"
    site.mkdir()
    (site / "sitecustomize.py").write_text(
        "import os, sys\n"
        "if 'pipeline._present' in sys.orig_argv:\n"
        "    print('warming up', file=sys.stderr)\n"
        "    print('libfoo: cannot open display', file=sys.stderr, flush=True)\n"
        "    os._exit(3)\n")
    home, out = cache_home_with_assets(tmp_path / "home", BUILT, copy=True), tmp_path / "out"
    path = os.pathsep.join([str(site)] + ([os.environ["PYTHONPATH"]] if os.environ.get("PYTHONPATH") else []))
    proc = subprocess.run([sys.executable, "-m", "pipeline", "animate", str(footage / "d0.mp4"), "--end", "0.5",
                           "-o", str(out / "a.mp4")], env={**os.environ, "PHYSRIG_HOME": str(home), "PYTHONPATH": path},
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 1, proc.stderr
    lines = [ln for ln in proc.stderr.splitlines() if ln.strip()]
    assert len(lines) == 1 and "Traceback" not in proc.stderr, proc.stderr
    assert "render process ended unexpectedly (exit code 3): libfoo: cannot open display" in lines[0], lines[0]
    assert (sorted(p.name for p in out.iterdir()) if out.exists() else []) == []
