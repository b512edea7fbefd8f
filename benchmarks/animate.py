"""``physrig animate``'s speed as a user meets it: the whole command (a fresh process, its
imports and set-up included) on a synthetic 640x480, 30 fps clip, with physics and the
side-by-side layout on, in its concurrent form against the same stages run one after the
other in one thread (``--sequential``, the sum), in one run.

    .venv/bin/python benchmarks/animate.py [--seconds 4 10] [--runs 3]
    .venv/bin/python benchmarks/animate.py --seconds 120 --runs 1   # a long clip
    .venv/bin/python benchmarks/animate.py --clips ../shared/footage/*.mp4 [--layout render]

``--clips`` times real videos instead of the synthetic clip (their own size and rate).

Each run starts with the track and solve caches emptied (so it tracks and fits), and the
two modes alternate. Prints medians over the runs for each clip length: per stage, its
busy ms per frame (in the concurrent mode the render and encode stages run in their own
process, where the render's busy time also counts its waits for the next frame; a stage's
busy time includes waiting for a core or the GIL), the overlap (busy
seconds of all stages / seconds the stages ran; 1 is sequential, 2 fills two cores), the
command's wall time and real-time factor (clip seconds / wall seconds), the cores, and the
CPU time both processes spent: spread evenly over the cores it is the least wall time the
command could take on this machine.
"""

from __future__ import annotations

import argparse
import json
import os
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))


def run_command(clip: Path, out: Path, sequential: bool, layout: str) -> tuple[float, dict]:
    from physrig.paths import cache_home

    cache = cache_home() / "animate"
    for entry in list(cache.glob("track-*")) + list(cache.glob("solve-*")):
        entry.unlink()
    cmd = [sys.executable, "-m", "pipeline", "animate", str(clip), "-o", str(out), "--layout", layout] + \
        (["--sequential"] if sequential else [])
    t0 = time.perf_counter()
    proc = subprocess.run(cmd, cwd=REPO, capture_output=True, text=True)
    wall = time.perf_counter() - t0
    if proc.returncode != 0:
        raise SystemExit(f"physrig animate failed: {proc.stderr.strip()}")
    return wall, json.loads(out.with_suffix(".report.json").read_text())


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, nargs="+", default=[4.0, 10.0], help="clip lengths")
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--clips", type=Path, nargs="+", help="real videos to time instead of the synthetic clip")
    ap.add_argument("--layout", choices=["side-by-side", "render"], default="side-by-side",
                    help="animate's layout (default: its own default, side-by-side)")
    args = ap.parse_args()
    from pipeline import SynthConfig, run_synth

    work = Path(tempfile.mkdtemp())
    what = "the given videos" if args.clips else "640x480 at 30 fps"
    print(f"{os.cpu_count()} cores; {what}, physics on, layout {args.layout}; medians of {args.runs} runs")
    clips = [(p.name, p) for p in args.clips] if args.clips else \
        [(f"{s:g} s clip", run_synth(SynthConfig(output=work / f"clip{s:g}", seconds=s, neutral_seconds=1.0,
                                                 seed=5)) / "video.mp4") for s in args.seconds]
    for name, clip in clips:
        results = {"sequential": [], "concurrent": []}
        for run in range(args.runs):
            for mode in ("sequential", "concurrent"):
                wall, report = run_command(clip, work / f"{mode}.mp4", mode == "sequential", args.layout)
                results[mode].append((wall, report))
                print(f"  {name}, run {run + 1} {mode:10s}: wall {wall:.2f} s, "
                      f"real-time factor {report['duration_s'] / wall:.2f}", flush=True)
        stages = list(results["sequential"][0][1]["stages"])
        seconds = results["sequential"][0][1]["duration_s"]
        print(f"\n{name} ({results['sequential'][0][1]['frames']} frames, {seconds:.2f} s)")
        print(f"{'stage':10s} {'sequential':>12s} {'concurrent':>12s}   (busy ms per frame)")
        for name in stages:
            s = statistics.median(r["stages"][name]["ms_per_frame"] for _, r in results["sequential"])
            c = statistics.median(r["stages"][name]["ms_per_frame"] for _, r in results["concurrent"])
            print(f"{name:10s} {s:12.1f} {c:12.1f}")
        for mode in ("sequential", "concurrent"):
            rs = results[mode]
            print(f"{mode:10s}: overlap {statistics.median(r['overlap'] for _, r in rs):.2f}, "
                  f"stages {1000 * statistics.median(r['pipeline_s'] / r['frames'] for _, r in rs):.1f} ms/frame, "
                  f"command wall {statistics.median(w for w, _ in rs):.2f} s "
                  f"(outside the stages: set-up, exports {statistics.median(r['wall_s'] - r['pipeline_s'] for _, r in rs):.2f} s), "
                  f"real-time factor {statistics.median(r['duration_s'] / w for w, r in rs):.2f}")
        seq = statistics.median(w for w, _ in results["sequential"])
        con = statistics.median(w for w, _ in results["concurrent"])
        print(f"concurrent / sequential wall time: {con / seq:.2f}")
        # What bounds the factor: the CPU time both processes spent (from the reports), which
        # the cores can at best share out evenly over the wall time.
        cores = os.cpu_count() or 1
        cpu = {p: statistics.median(r["processes"][p]["cpu_s"] for _, r in results["concurrent"]) for p in ("main", "render")}
        total = sum(cpu.values())
        print(f"CPU (concurrent): main process {cpu['main']:.2f} s + render process {cpu['render']:.2f} s = {total:.2f} s "
              f"({1000 * total / results['concurrent'][0][1]['frames']:.1f} ms a frame, set-up included), "
              f"{total / con:.2f} of the {cores} cores over the wall time; on {cores} cores the wall cannot be under "
              f"{total / cores:.2f} s: real-time factor <= {seconds / (total / cores):.2f}\n", flush=True)
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
