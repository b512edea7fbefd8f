"""Expression cloning: time and exactness of motion-vector transfer (the method of
Dinghuang Ji's Physical based Rigging, with principal or the paper's surface frames) against deformation transfer, side by side.

    .venv/bin/python benchmarks/clone.py [--repeats 5]

Two targets made from the default head, where the exact answer is known:
``self`` (the head itself: the deltas must come back unchanged) and ``affine`` (the head
under a non-uniform scale, shear and rotation, remeshed by √3-subdivision so no vertex is
a source vertex: the deltas must be A·delta interpolated). Prints for each method the
median seconds for all 52 shapes (warp, dense correspondence and transfer), each step's
share, and the error (max |Δ| for self, relative RMS over all shapes for affine).
"""

from __future__ import annotations

import argparse
import os
import statistics
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    from pipeline import default_rig_path
    from pipeline import ensure_embedding
    from rig import CloneOptions, Rig, clone_rig, load_rig
    from tests.characters import remesh

    source = ensure_embedding(load_rig(default_rig_path()))
    ids = [33, 133, 362, 263, 1, 6, 168, 48, 278, 61, 291, 0, 17, 152, 10, 70, 105, 336, 334, 50, 280]
    P = source.embedding.points(source.neutral, source.faces)[ids]
    th = np.radians(20.0)
    R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
    A = R @ np.array([[1.15, 0.12, 0.0], [0.0, 0.9, 0.08], [0.05, 0.0, 1.05]])
    b = np.array([0.01, -0.02, 0.03])
    V2, F2, tri, bary, face_of = remesh(source.neutral, source.faces)
    affine = Rig(V2 @ A.T + b, np.zeros((0, len(V2), 3)), [], F2, source.face_part[face_of], source.part_names)
    truth = np.einsum("ij,kijl->kil", bary, source.deltas[:, source.faces[tri]]) @ A.T
    cases = {
        "self": (source, P, lambda d: f"max |error| {np.abs(d - source.deltas).max():.2e} m"),
        "affine": (affine, P @ A.T + b,
                   lambda d: f"relative RMS {np.sqrt(((d - truth) ** 2).sum() / (truth ** 2).sum()):.2e}"),
    }
    methods = {"mvt (principal frames)": CloneOptions(), "mvt (the paper's surface frames)": CloneOptions(frames="surface"),
               "dt (Sumner & Popović)": CloneOptions(method="dt")}
    print(f"{os.cpu_count()} cores; source {source.n_vertices} vertices, {len(source.names)} shapes; "
          f"affine target {len(V2)} vertices; median of {args.repeats}")
    for case, (target, Q, error) in cases.items():
        for label, options in methods.items():
            times, steps = [], []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                result = clone_rig(source, target, P, Q, options)
                times.append(time.perf_counter() - t0)
                steps.append(result.seconds)
            share = ", ".join(f"{k} {statistics.median(s[k] for s in steps):.2f}" for k in steps[0])
            print(f"{case:6s} {label:28s} {statistics.median(times):6.2f} s ({share}); {error(result.rig.deltas)}")


if __name__ == "__main__":
    main()
