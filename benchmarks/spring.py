"""Spring-mesh speed: ms per 1/30-s frame for the default head's shell.

    .venv/bin/python benchmarks/spring.py [--frames 60]

physrig's integrator (the system matrix M/h'² + (k + c/h') L factored once, each
local/global iteration a back-substitution) against a baseline that solves the same
implicit step with a fresh sparse solve (scipy's spsolve) every iteration, on the same
head-shake sequence, in one run. Prints node, spring and tetrahedron counts, medians,
the ratio, the largest difference between the two results, and the core count.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

import numpy as np
from scipy.sparse.linalg import spsolve


class FreshSolve:
    """The baseline: no factorization kept, a new sparse solve each time."""

    def __init__(self, A):
        self.A = A.tocsc()

    def solve(self, B):
        return spsolve(self.A, B)


def head_shake(frames: int, fps: float) -> np.ndarray:
    t = np.arange(frames) / fps
    yaw = np.radians(15.0) * np.sin(2 * np.pi * 1.5 * t)
    P = np.tile(np.eye(4), (frames, 1, 1))
    P[:, 0, 0], P[:, 0, 2], P[:, 2, 0], P[:, 2, 2] = np.cos(yaw), np.sin(yaw), -np.sin(yaw), np.cos(yaw)
    return P


def run(sm, surface, poses, dt):
    sm.reset(surface, poses[0])
    times, out = [], None
    for P in poses[1:]:
        t = time.perf_counter()
        out = sm.advance(surface, P, dt)
        times.append(time.perf_counter() - t)
    return statistics.median(times) * 1000, out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    args = ap.parse_args()
    from pipeline import default_rig_path
    from rig import SecondaryMotion, SpringIntegrator, load_rig

    rig = load_rig(default_rig_path())
    skin = rig.vertices_of_part("skin")
    F = np.searchsorted(skin, rig.faces[rig.face_part == rig.part_names.index("skin")])
    V = rig.neutral[skin]
    sm = SecondaryMotion.for_surface(V, F)
    m = sm.model
    print(f"spring benchmark: default head shell, {len(m.X)} nodes ({int(m.free.sum())} free), "
          f"{len(m.springs)} springs, {len(sm.mesh.T)} tetrahedra; {sm.integrator.substeps} substep x "
          f"{sm.integrator.iterations} iterations a frame; {os.cpu_count()} cores")
    poses = head_shake(args.frames + 1, 30.0)
    ours, out_ours = run(sm, V, poses, 1 / 30)

    class Baseline(SpringIntegrator):
        factorize = FreshSolve

    base = SecondaryMotion(sm.mesh, m, Baseline(m, sm.integrator.substeps, sm.integrator.iterations))
    theirs, out_base = run(base, V, poses, 1 / 30)
    print(f"physrig (factored once): {ours:7.2f} ms/frame (median)")
    print(f"baseline (fresh solve):  {theirs:7.2f} ms/frame (median)")
    print(f"ratio baseline/physrig:  {theirs / ours:7.1f}x; results differ by at most {np.abs(out_ours - out_base).max():.1e} m")


if __name__ == "__main__":
    main()
