"""Batch throughput: takes per hour for the same takes run one after another, on physrig
batch's local pool and on a local Ray instance, in one run.

    .venv/bin/python benchmarks/batch.py [--takes 6] [--seconds 3]

The takes are synthetic performances physrig renders itself (320×240, a still neutral start
then expressions and head motion). "sequential" runs each take in this process in turn
(``pipeline.run_take``); "pool" is ``physrig batch``'s local pool at its default size
(a process per two cores) and at two processes; "ray" is ``--ray`` on a Ray instance started
here with every core. Prints each one's wall time, takes per hour and ratio to sequential,
and the takes' peak memory per worker (the take's process and its render process, from
their reports), with the core count.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import tempfile
import time
from pathlib import Path


def make_takes(folder: Path, count: int, seconds: float) -> None:
    from pipeline import SynthConfig, run_synth

    for i in range(count):
        out = folder / f"synth{i}"
        run_synth(SynthConfig(out, seconds=seconds, width=320, height=240, seed=i + 1, neutral_seconds=0.7))
        (out / "video.mp4").rename(folder / f"take{i + 1}.mp4")


def peaks(outdir: Path) -> list[float]:
    """Each take's peak memory (MB): its process's and its render process's together."""
    out = []
    for report in outdir.glob("*/*.report.json"):
        processes = json.loads(report.read_text())["processes"]
        out.append(sum(p["peak_mb"] for p in processes.values()))
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--takes", type=int, default=6, help="how many takes (default: 6)")
    ap.add_argument("--seconds", type=float, default=3.0, help="each take's length (default: 3)")
    args = ap.parse_args()
    from pipeline import BatchConfig, collect_takes, run_batch, run_take

    cores = os.cpu_count() or 1
    with tempfile.TemporaryDirectory() as tmp:
        tmp = Path(tmp)
        inputs = tmp / "takes"
        inputs.mkdir()
        make_takes(inputs, args.takes, args.seconds)
        takes = collect_takes([inputs], {"cache": False})
        results = {}

        t = time.perf_counter()
        for take in takes:
            run_take(take, tmp / "sequential")
        results["sequential"] = (time.perf_counter() - t, peaks(tmp / "sequential"))

        default = BatchConfig((inputs,), tmp / "pool", {"cache": False}).pool_size
        for workers in sorted({default, 2}):
            name = f"pool, {workers} process{'es' if workers > 1 else ''}"
            t = time.perf_counter()
            run_batch(BatchConfig((inputs,), tmp / f"pool{workers}", {"cache": False}, workers=workers))
            results[name] = (time.perf_counter() - t, peaks(tmp / f"pool{workers}"))

        import ray

        t = time.perf_counter()
        ray.init(num_cpus=cores, include_dashboard=False, log_to_driver=False)
        run_batch(BatchConfig((inputs,), tmp / "ray", {"cache": False}, ray="local"))
        ray.shutdown()
        results["ray (its start included)"] = (time.perf_counter() - t, peaks(tmp / "ray"))

    print(f"batch benchmark: {args.takes} synthetic takes of {args.seconds:g} s (320x240), no stage cache; {cores} cores")
    base = results["sequential"][0]
    for name, (wall, mb) in results.items():
        print(f"{name:26s} {wall:7.1f} s  {3600 * args.takes / wall:7.0f} takes/hour  x{base / wall:4.2f}  "
              f"peak memory per worker: median {statistics.median(mb):.0f} MB")


if __name__ == "__main__":
    main()
