"""``physrig batch``: four short takes rendered by physrig itself and one corrupt file, on the
local pool and on a local Ray instance; skipping what is done, a killed Ray worker retried,
Ctrl-C keeping only whole takes, manifests and physics files."""

import csv
import json
import os
import signal
import subprocess
import sys
import threading
import time

import av
import pytest

from pipeline._batch import OUTPUTS, PARTIAL
from tests.conftest import assert_clean_failure

pytestmark = pytest.mark.slow

TAKES = ["take1", "take2", "take3", "take4"]


@pytest.fixture(scope="module")
def inputs(tmp_path_factory):
    """A folder of four 2-s synthetic takes (a still neutral start, then expressions) and a
    file that is no video."""
    from pipeline import SynthConfig, run_synth

    folder = tmp_path_factory.mktemp("takes")
    for i, name in enumerate(TAKES, 1):
        out = folder.parent / f"synth{i}"
        run_synth(SynthConfig(out, seconds=2.0, width=320, height=240, seed=i, neutral_seconds=0.7))
        (out / "video.mp4").rename(folder / f"{name}.mp4")
    (folder / "broken.mp4").write_bytes(b"this is not a video\n" * 50)
    return folder


def rows_of(outdir):
    with open(outdir / "summary.csv", newline="") as fh:
        return {r["take"]: r for r in csv.DictReader(fh)}


def assert_whole(outdir, take):
    """A take's folder has every output, its video has the frames its report says."""
    folder = outdir / take
    for f in OUTPUTS.values():
        assert (folder / f.format(take=take)).stat().st_size > 0, f
    report = json.loads((folder / f"{take}.report.json").read_text())
    with av.open(str(folder / f"{take}.mp4")) as c:
        assert sum(1 for _ in c.decode(video=0)) == report["frames"] == 60
    return json.loads((folder / "take.json").read_text())


def assert_batch(outdir, statuses):
    rows = rows_of(outdir)
    assert {k: r["status"] for k, r in rows.items()} == statuses
    assert "cannot open" in rows["broken"]["error"] and rows["broken"]["frames"] == ""
    for take in TAKES:
        assert_whole(outdir, take)
        assert float(rows[take]["realtime_factor"]) > 0 and int(rows[take]["frames"]) == 60
    summary = json.loads((outdir / "summary.json").read_text())
    assert summary["counts"]["failed"] == 1 and len(summary["takes"]) == 5
    index = (outdir / "index.html").read_text()
    assert all(f'src="{t}/thumbnail.jpg"' in index for t in TAKES) and "cannot open" in index
    assert not (outdir / PARTIAL).exists()


def test_local_pool_runs_every_take_records_the_corrupt_one_and_skips_them_after(physrig, inputs, tmp_path):
    out = tmp_path / "out"
    t = time.perf_counter()
    proc = physrig("batch", inputs, "-o", out, "--workers", "2")
    first = time.perf_counter() - t
    assert proc.returncode == 1, proc.stderr  # one take failed
    assert_batch(out, {**{t: "done" for t in TAKES}, "broken": "failed"})
    assert "broken: failed (decode stage: cannot open" in proc.stdout

    t = time.perf_counter()
    proc = physrig("batch", inputs, "-o", out, "--workers", "2")
    again = time.perf_counter() - t
    assert proc.returncode == 1
    assert_batch(out, {**{t: "skipped" for t in TAKES}, "broken": "failed"})
    assert again < 0.5 * first and again < 20, (first, again)

    # Another option is another take: run again, replacing the folder whole.
    proc = physrig("batch", inputs / "take1.mp4", "-o", out, "--beta", "2")
    assert proc.returncode == 0, proc.stderr
    assert rows_of(out)["take1"]["status"] == "done"
    assert json.loads((out / "take1" / "take.json").read_text())["options"]["beta"] == "2.0"


@pytest.fixture(scope="module")
def ray_instance():
    ray = pytest.importorskip("ray", reason="Ray is in the test extra: pip install -e '.[test]'")
    ray.init(num_cpus=2, include_dashboard=False, log_to_driver=False)
    yield ray
    ray.shutdown()


def test_ray_runs_every_take_and_records_the_corrupt_one(ray_instance, inputs, tmp_path):
    from pipeline import BatchConfig, run_batch

    out = tmp_path / "ray"
    rows = run_batch(BatchConfig((inputs,), out, ray="local"))
    assert [r["take"] for r in rows] == ["broken"] + TAKES
    assert_batch(out, {**{t: "done" for t in TAKES}, "broken": "failed"})


def test_ray_runs_a_take_again_when_its_worker_is_killed(ray_instance, inputs, tmp_path):
    from pipeline import BatchConfig, run_batch

    out = tmp_path / "killed"
    result = {}
    batch = threading.Thread(target=lambda: result.update(rows=run_batch(
        BatchConfig((inputs / "take2.mp4",), out, ray="local"))))
    batch.start()
    pid_file = out / PARTIAL / "take2" / "worker.pid"
    for _ in range(600):
        if pid_file.is_file() and pid_file.read_text():
            break
        time.sleep(0.05)
    killed = int(pid_file.read_text())
    time.sleep(1.0)  # mid-take: tracking and rendering
    os.kill(killed, signal.SIGKILL)
    batch.join(timeout=300)
    assert not batch.is_alive()
    assert result["rows"][0]["status"] == "done"
    assert assert_whole(out, "take2")["worker_pid"] != killed  # another worker finished it


def test_ctrl_c_stops_the_batch_keeping_only_whole_takes(inputs, tmp_path):
    out = tmp_path / "stopped"
    proc = subprocess.Popen([sys.executable, "-m", "pipeline", "batch", str(inputs), "-o", str(out), "--workers", "1"],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    for _ in range(1200):  # until the first take is done and the next under way
        if (out / "take1" / "take.json").is_file() and (out / PARTIAL / "take2").is_dir():
            break
        time.sleep(0.05)
    time.sleep(0.5)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "interrupted" in err
    assert not (out / PARTIAL).exists()
    folders = sorted(p.name for p in out.iterdir() if p.is_dir())
    assert "take1" in folders and len(folders) < 4
    for take in folders:
        assert_whole(out, take)
    rows = rows_of(out)
    assert rows["take1"]["status"] == "done" and rows["take4"]["status"] == "not run"


def test_a_manifest_gives_each_take_its_name_options_and_physics(physrig, inputs, tmp_path):
    (tmp_path / "soft.json").write_text(json.dumps({"frequency": 6.0, "damping_ratio": 0.3}))
    manifest = tmp_path / "shoot.csv"
    manifest.write_text("take,video,beta,physics,end\n"
                        f"scene 1/a,{inputs / 'take3.mp4'},2.5,soft.json,1.5\n")
    out = tmp_path / "manifest"
    proc = physrig("batch", manifest, "-o", out)
    assert proc.returncode == 0, proc.stderr
    report = json.loads((out / "scene_1_a" / "scene_1_a.report.json").read_text())
    assert report["physics"]["frequency_hz"] == pytest.approx(6.0) and report["physics"]["damping_ratio"] == pytest.approx(0.3)
    assert report["physics"]["beta"] == 2.5 and report["frames"] == 45  # 1.5 s

    manifest.write_text("take,video,colour\nx,a.mp4,red\n")
    assert_clean_failure(physrig("batch", manifest, "-o", out), r"take 1: unknown column 'colour' \(columns: take, video")
    assert_clean_failure(physrig("batch", tmp_path / "none.mp4", "-o", out), r"input not found: .*none\.mp4")
