"""``physrig animate``'s speed: each stage's ms per frame, how much they overlap, and the
real-time factor — the concurrent pipeline against the same stages run one after the
other in one thread (the sum), on the same clip, in one run.

    .venv/bin/python benchmarks/animate.py [--seconds 4] [--runs 3]

The clip is a synthetic 640x480, 30 fps performance (physrig synth); physics and the
side-by-side layout are on. Each run starts with an empty stage cache (so it tracks), and
runs alternate between the two modes. Prints medians over the runs: per stage, its busy
ms per frame (in the concurrent mode a stage's busy time includes waiting for a core the
others hold), the overlap (busy seconds of all stages / wall seconds; 1 is sequential,
2 fills two cores), wall time and the real-time factor (clip seconds / wall seconds,
set-up included), and the cores.
"""

from __future__ import annotations

import argparse
import os
import shutil
import statistics
import sys
import tempfile
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=4.0)
    ap.add_argument("--runs", type=int, default=3)
    args = ap.parse_args()
    from physrig._paths import cache_home
    from pipeline._animate import AnimateConfig, run_animate
    from pipeline._synth import SynthConfig, run_synth

    work = Path(tempfile.mkdtemp())
    clip = run_synth(SynthConfig(output=work / "clip", seconds=args.seconds, neutral_seconds=1.0, seed=5)) / "video.mp4"
    cache = cache_home() / "animate"
    results = {"sequential": [], "concurrent": []}
    for run in range(args.runs):
        for mode in ("sequential", "concurrent"):
            for entry in cache.glob("track-*"):
                entry.unlink()
            for entry in cache.glob("solve-*"):
                entry.unlink()
            report = run_animate(AnimateConfig(video=clip, output=work / f"{mode}.mp4"), sequential=mode == "sequential")
            results[mode].append(report)
            print(f"run {run + 1} {mode:10s}: wall {report['wall_s']:.2f} s, real-time factor {report['realtime_factor']:.2f}",
                  flush=True)
    stages = list(results["sequential"][0]["stages"])
    print(f"\n{os.cpu_count()} cores; {args.seconds:.1f} s clip, 640x480 at 30 fps; medians of {args.runs} runs")
    print(f"{'stage':10s} {'sequential':>12s} {'concurrent':>12s}   (busy ms per frame)")
    for name in stages:
        s = statistics.median(r["stages"][name]["ms_per_frame"] for r in results["sequential"])
        c = statistics.median(r["stages"][name]["ms_per_frame"] for r in results["concurrent"])
        print(f"{name:10s} {s:12.1f} {c:12.1f}")
    for mode in ("sequential", "concurrent"):
        rs = results[mode]
        print(f"{mode:10s}: overlap {statistics.median(r['overlap'] for r in rs):.2f}, "
              f"pipeline {1000 * statistics.median(r['pipeline_s'] / r['frames'] for r in rs):.1f} ms/frame, "
              f"wall {statistics.median(r['wall_s'] for r in rs):.2f} s, "
              f"real-time factor {statistics.median(r['realtime_factor'] for r in rs):.2f}")
    seq = statistics.median(r["wall_s"] for r in results["sequential"])
    con = statistics.median(r["wall_s"] for r in results["concurrent"])
    print(f"concurrent / sequential wall time: {con / seq:.2f}")
    shutil.rmtree(work, ignore_errors=True)


if __name__ == "__main__":
    main()
