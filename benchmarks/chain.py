"""The real chain's accuracy: synthetic video -> tracker -> fit, against the exact truth.

    .venv/bin/python benchmarks/chain.py [--seeds 3 5 6] [--seconds 3]

For each seed, ``physrig synth`` renders a performance (a neutral first second, head
turns within ±30° yaw and ±20° pitch), ``physrig track`` tracks it, and the fit runs on the
track with the truth's focal length and the neutral second, twice: with the embedding's
tracker model (the landmarks' measured sliding with the view and motion with each shape,
what physrig uses) and with the surface points alone (the model before it). Prints the
head rotation error (median, 90th percentile, max, degrees), the weights' MAE over the
observable shapes, the residual, the observable and unobservable shapes, and each shape's
MAE (tracker model, all seeds).
"""

from __future__ import annotations

import argparse
import subprocess
import sys
import tempfile
from dataclasses import replace
from pathlib import Path

import numpy as np


def rotation_error_deg(R: np.ndarray, R_true: np.ndarray) -> float:
    return float(np.degrees(np.arccos(np.clip((np.trace(R @ R_true.T) - 1) / 2, -1, 1))))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seeds", type=int, nargs="+", default=[3, 5, 6])
    ap.add_argument("--seconds", type=float, default=3.0)
    args = ap.parse_args()
    from pipeline import default_rig_path
    from rig import observable_shapes, solve_track
    from pipeline import ensure_embedding
    from rig import load_rig
    from tracking import load_track

    full = ensure_embedding(load_rig(default_rig_path()))
    models = {"tracker model": full, "surface points": replace(full, embedding=full.embedding.surface_only())}
    work = Path(tempfile.mkdtemp())
    clips = []
    for seed in args.seeds:
        d = work / f"seed{seed}"
        for cmd in (["synth", "-o", d, "--seconds", args.seconds, "--neutral-seconds", 1, "--random-state", seed],
                    ["track", d / "video.mp4", "-o", d / "track.npz"]):
            subprocess.run([sys.executable, "-m", "pipeline", *map(str, cmd)], check=True, capture_output=True)
        clips.append((seed, load_track(d / "track.npz"), dict(np.load(d / "truth.npz"))))

    errors = {}
    for name, rig in models.items():
        obs = observable_shapes(rig)
        rot, err, res = [], [], []
        for seed, track, truth in clips:
            perf = solve_track(track, rig, focal=float(truth["K"][0, 0]), neutral=(0.0, 0.9))
            r = [rotation_error_deg(perf.pose[k, :3, :3], truth["pose_camera"][k, :3, :3]) for k in range(len(track))]
            e = np.abs(perf.weights - truth["weights"])
            print(f"{name:15s} seed {seed}: rotation median {np.median(r):.2f} p90 {np.percentile(r, 90):.2f} "
                  f"max {max(r):.2f} deg; weights MAE {e[:, obs].mean():.4f}; residual median "
                  f"{np.nanmedian(perf.residual):.2f} px")
            rot += r
            err.append(e)
            res.append(perf.residual)
        err = np.concatenate(err)
        errors[name] = (err, obs)
        print(f"{name:15s} all:    rotation median {np.median(rot):.2f} p90 {np.percentile(rot, 90):.2f} "
              f"max {max(rot):.2f} deg; weights MAE {err[:, obs].mean():.4f}; residual median "
              f"{np.nanmedian(np.concatenate(res)):.2f} px ({len(rot)} frames)")
    err, obs = errors["tracker model"]
    names = full.names
    print(f"observable ({int(obs.sum())}): {', '.join(n for n, o in zip(names, obs) if o)}")
    print(f"not observable ({int((~obs).sum())}): {', '.join(n for n, o in zip(names, obs) if not o)}")
    print("per-shape MAE (tracker model): " + ", ".join(f"{n} {m:.3f}" for n, m in zip(names, err.mean(axis=0))))


if __name__ == "__main__":
    main()
