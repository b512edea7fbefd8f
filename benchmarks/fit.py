"""Subspace fit speed and accuracy: physrig's fitter against scipy's least_squares on the
full nonlinear problem, per frame, on the same synthetic landmarks, in one run.

    .venv/bin/python benchmarks/fit.py [--seconds 3]

The landmarks are a synthetic performance's exact 2-D landmarks (physrig synth) with
0.5 px noise; both methods minimize the same objective (reprojection in face sizes, L2
and temporal priors, 0 <= a <= 1), warm-started from the previous frame. Prints ms per
frame (medians), the ratio, each method's weight MAE and rotation error, and the cores.
The baseline, with finite-difference Jacobians of 58 unknowns, takes seconds a frame, so
it fits only the first --baseline-frames frames.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import cv2
import numpy as np
from scipy.optimize import least_squares


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--baseline-frames", type=int, default=12, help="frames the (slow) baseline fits (at least 1)")
    args = ap.parse_args()
    from pipeline import default_rig_path
    from rig import observable_shapes
    from pipeline import ensure_embedding
    from pipeline import SynthConfig, run_synth
    from rig import FitOptions, SubspaceFitter, load_rig

    out = run_synth(SynthConfig(output=Path(tempfile.mkdtemp()), seconds=args.seconds, seed=1))
    truth = np.load(out / "truth.npz")
    full = ensure_embedding(load_rig(default_rig_path()))
    # The truth's landmarks are surface points: fitted with the surface model, exact for them.
    rig = replace(full, embedding=full.embedding.surface_only())
    rng = np.random.default_rng(0)
    L = truth["landmarks"] + rng.normal(0, 0.5, truth["landmarks"].shape)
    opts = FitOptions()
    fitter = SubspaceFitter(rig, truth["K"], opts)
    obs = observable_shapes(rig)

    def rot_err(R, k):
        Rt = truth["pose_camera"][k][:3, :3]
        return float(np.degrees(np.arccos(np.clip((np.trace(R @ Rt.T) - 1) / 2, -1, 1))))

    ours_t, ours_w, ours_r = [], [], []
    for k, l in enumerate(L):
        t0 = time.perf_counter()
        r = fitter.fit(l)
        ours_t.append(time.perf_counter() - t0)
        ours_w.append(r.weights)
        ours_r.append(rot_err(r.R, k))

    # The model that tracked landmarks are fitted with adds the tracker's sliding with the
    # view (a spline over a grid of directions, and its derivative, each step): timed alone.
    tracker_model = SubspaceFitter(full, truth["K"], opts)
    full_t = []
    for l in L:
        t0 = time.perf_counter()
        tracker_model.fit(l)
        full_t.append(time.perf_counter() - t0)

    # The baseline: the same objective, all 6 + K unknowns at once, by scipy (trust-region reflective).
    sel = fitter.mask
    base, B = fitter.base[sel], fitter.basis[sel]
    K = truth["K"]
    sw = np.sqrt(np.repeat(fitter.point_weight[sel], 2))
    theirs_t, theirs_w, theirs_r = [], [], []
    x = None
    n_base = max(1, min(args.baseline_frames, len(L)))
    for k, l in enumerate(L[:n_base]):
        prev_a = None if x is None else x[6:].copy()
        if x is None:
            R0, t0_ = fitter.initial_pose(l, sel)
            x = np.r_[cv2.Rodrigues(R0)[0].ravel(), t0_, np.zeros(B.shape[2])]
        scale = max(float(np.ptp(l[sel][:, 0])), 1.0)

        def residual(p, l=l, scale=scale, prev_a=prev_a):
            R = cv2.Rodrigues(p[:3])[0]
            X = (base + B @ p[6:]) @ R.T + p[3:6]
            u = X[:, :2] / X[:, 2:] * (K[0, 0], K[1, 1]) + K[:2, 2]
            parts = [sw * ((u - l[sel]) / scale).ravel(), np.sqrt(opts.l2) * p[6:]]
            if prev_a is not None:
                parts.append(np.sqrt(opts.temporal) * (p[6:] - prev_a))
            return np.concatenate(parts)

        lo = np.r_[np.full(6, -np.inf), np.zeros(B.shape[2])]
        hi = np.r_[np.full(6, np.inf), np.ones(B.shape[2])]
        t1 = time.perf_counter()
        x = least_squares(residual, np.clip(x, lo + 1e-9, hi - 1e-9), bounds=(lo, hi), method="trf").x
        theirs_t.append(time.perf_counter() - t1)
        theirs_w.append(x[6:])
        theirs_r.append(rot_err(cv2.Rodrigues(x[:3])[0], k))

    W = truth["weights"]
    mae = lambda est: float(np.abs(np.asarray(est) - W[: len(est)])[:, obs].mean())  # noqa: E731
    # (the first frame of each is left out: it starts from EPnP / a cold cache)
    a, b = statistics.median(ours_t[1:]) * 1000, statistics.median(theirs_t[1:] or theirs_t) * 1000
    print(f"fit benchmark: {len(L)} frames, {len(rig.names)} shapes, {int(sel.sum())} landmarks, {os.cpu_count()} cores")
    print(f"physrig SubspaceFitter: {a:8.3f} ms/frame, weights MAE {mae(ours_w):.4f} (first {n_base} frames: "
          f"{mae(ours_w[:n_base]):.4f}), rotation error max {max(ours_r):.3f} deg")
    print(f"  with the tracker model (as for tracked landmarks): {statistics.median(full_t[1:]) * 1000:8.3f} ms/frame")
    print(f"scipy least_squares:    {b:8.3f} ms/frame, weights MAE {mae(theirs_w):.4f} (its {n_base} frames), "
          f"rotation error max {max(theirs_r):.3f} deg")
    print(f"ratio scipy/physrig: {b / a:.1f}x")


if __name__ == "__main__":
    main()
