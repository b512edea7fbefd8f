"""Spring-mesh speed: ms per 1/30-s frame for the default head's shell, as physrig animate
builds it (vector springs with finite-element weights, tuned to its default frequency and
damping ratio; each step one back-substitution of the factored system).

    .venv/bin/python benchmarks/spring.py [--frames 200] [--plot out.png]

physrig's integrator (the system matrix M/h'² + (k + c/h') L factored once) against a
baseline that solves the same implicit step with a fresh sparse solve (scipy's spsolve)
every time, on the same head-shake sequence, in one run, 25 frames at a time in turn. Prints node, spring and
tetrahedron counts, medians, the ratio, the largest difference between the two results,
the iterations and residuals, and the core count. ``--plot`` also draws the cheeks' mean
offset along a 20° head turn stopped in 0.3 s against time, through the physics physrig
animate runs, at the default stiffness and at a quarter and four times it (damping ratio
0.5 each; OpenCV's drawing, no plotting library).
"""

from __future__ import annotations

import argparse
import os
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


def head_turn(frames: int, fps: float, degrees: float = 20.0, seconds: float = 0.3) -> np.ndarray:
    """A minimum-jerk turn of ``degrees`` about the head's up axis in ``seconds``, then still."""
    s = np.clip(np.arange(frames) / fps / seconds, 0, 1)
    yaw = np.radians(degrees) * (10 * s ** 3 - 15 * s ** 4 + 6 * s ** 5)
    P = np.tile(np.eye(4), (frames, 1, 1))
    P[:, 0, 0], P[:, 0, 2], P[:, 2, 0], P[:, 2, 2] = np.cos(yaw), np.sin(yaw), -np.sin(yaw), np.cos(yaw)
    return P


def run(sims, surface, poses, dt, block=25):
    """The frames stepped by each simulation in turn, ``block`` frames at a time (so that the
    machine's slow moments fall on both alike, each on warm caches); returns each one's
    per-frame times (ms) and last output."""
    for sm in sims:
        sm.reset(surface, poses[0])
    times, outs = [[] for _ in sims], [None] * len(sims)
    for start in range(1, len(poses), block):
        for i, sm in enumerate(sims):
            for P in poses[start:start + block]:
                t = time.perf_counter()
                outs[i] = sm.advance(surface, P, dt)
                times[i].append(1000 * (time.perf_counter() - t))
    return [np.array(t) for t in times], outs


def cheek_trail(rig, poses, fps, **physics):
    """The cheeks' mean offset along the turn (mm; negative: behind the head) each frame,
    through the physics ``physrig animate`` runs (``rig.PhysicsLayer``)."""
    from rig import PhysicsLayer

    layer = PhysicsLayer(rig, beta=1e6, **physics)  # the simulation itself, through the energy
    X = rig.neutral
    free = layer.skin[~layer.sim.model.boundary[: len(layer.skin)]]
    cheeks = free[(np.abs(X[free, 0]) > 0.03) & (X[free, 2] > 0.03) & (X[free, 1] < 0.0) & (X[free, 1] > -0.07)]
    along = np.stack([X[cheeks, 2], np.zeros(len(cheeks)), -X[cheeks, 0]], axis=1)  # d(R(yaw) x)/d yaw
    along /= np.linalg.norm(along, axis=1, keepdims=True)
    w = np.zeros(len(rig.names))
    trail = [1e3 * np.mean(np.einsum("ij,ij->i", layer.step(w, P, 1 / fps)[0][cheeks] - X[cheeks], along))
             for P in poses]
    return np.array(trail), layer.sim.model.stiffness


def plot(path, rig):
    """The cheeks' offset along a 20° head turn stopped in 0.3 s against time, for the
    default stiffness and a quarter and four times it (damping ratio 0.5 each), to ``path``."""
    import cv2

    fps, frames = 30.0, 60
    poses = head_turn(frames, fps)
    _, k = cheek_trail(rig, poses[:1], fps)
    curves = {factor: cheek_trail(rig, poses, fps, stiffness=k * factor)[0] for factor in (0.25, 1.0, 4.0)}
    W, H, pad = 900, 500, 60
    img = np.full((H, W, 3), 255, np.uint8)
    top = max(np.abs(c).max() for c in curves.values()) * 1.1
    to_px = lambda i, v: (int(pad + (W - 2 * pad) * i / (frames - 1)), int(H / 2 - (H / 2 - pad) * v / top))  # noqa: E731
    cv2.line(img, (pad, H // 2), (W - pad, H // 2), (0, 0, 0), 1)
    cv2.line(img, (pad, pad), (pad, H - pad), (0, 0, 0), 1)
    for sec in np.arange(0, frames / fps + 1e-9, 0.5):
        x, _ = to_px(sec * fps, 0)
        cv2.putText(img, f"{sec:.1f} s", (x - 15, H - pad + 20), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    for v in np.linspace(-top, top, 5):
        _, y = to_px(0, v)
        cv2.putText(img, f"{v:+.2f}", (2, y + 4), cv2.FONT_HERSHEY_SIMPLEX, 0.45, (0, 0, 0), 1, cv2.LINE_AA)
    colours = {0.25: (200, 60, 40), 1.0: (40, 140, 40), 4.0: (40, 60, 200)}
    for i, (factor, curve) in enumerate(curves.items()):
        pts = np.array([to_px(j, v) for j, v in enumerate(curve)], np.int32)
        cv2.polylines(img, [pts], False, colours[factor], 2, cv2.LINE_AA)
        label = f"k x {factor:g} = {k * factor:.3g} N/m: peak {np.abs(curve).max():.2f} mm"
        cv2.putText(img, label, (W - 400, pad + 22 * i), cv2.FONT_HERSHEY_SIMPLEX, 0.5, colours[factor], 1, cv2.LINE_AA)
    x_stop, _ = to_px(0.3 * fps, 0)
    cv2.line(img, (x_stop, pad), (x_stop, H - pad), (160, 160, 160), 1)
    cv2.putText(img, "cheeks' mean offset along a 20 deg turn stopped at 0.3 s (mm, - behind the head)", (pad, 30),
                cv2.FONT_HERSHEY_SIMPLEX, 0.55, (0, 0, 0), 1, cv2.LINE_AA)
    cv2.imwrite(str(path), img)
    return {f: float(np.abs(c).max()) for f, c in curves.items()}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=200, help="frames of the head shake (default: 200)")
    ap.add_argument("--plot", default=None, metavar="PNG")
    args = ap.parse_args()
    from pipeline import default_rig_path
    from rig import PhysicsLayer, SecondaryMotion, SpringIntegrator, load_rig

    rig = load_rig(default_rig_path())
    layer = PhysicsLayer(rig)  # the shell physrig animate builds, at its defaults
    sm, V = layer.sim, rig.neutral[layer.skin]
    m = sm.model
    print(f"spring benchmark: default head shell, {len(m.X)} nodes ({int(m.free.sum())} free), "
          f"{len(m.springs)} springs, {len(sm.mesh.T)} tetrahedra; {m.kind} springs, k {m.stiffness:.4g} N/m, "
          f"c {m.damping:.4g} N s/m ({PhysicsLayer.FREQUENCY:g} Hz, damping ratio {PhysicsLayer.DAMPING_RATIO:g}); "
          f"{os.cpu_count()} cores")
    poses = head_shake(args.frames + 1, 30.0)

    class Baseline(SpringIntegrator):
        factorize = FreshSolve

    base = SecondaryMotion(sm.mesh, m, Baseline(m, sm.integrator.substeps))
    (ours, theirs), (out_ours, out_base) = run([sm, base], V, poses, 1 / 30)
    stats = np.array(sm.integrator.stats)
    print(f"physrig (factored once): {np.median(ours):7.2f} ms/frame (median)")
    print(f"baseline (fresh solve):  {np.median(theirs):7.2f} ms/frame (median)")
    print(f"ratio baseline/physrig:  {np.median(theirs) / np.median(ours):7.1f}x; "
          f"results differ by at most {np.abs(out_ours - out_base).max():.1e} m")
    print(f"iterations a step: median {np.median(stats[:, 0]):g}, max {stats[:, 0].max():g}; relative residual: "
          f"median {np.median(stats[:, 1]):.1e}, max {stats[:, 1].max():.1e}")
    if args.plot:
        peaks = plot(args.plot, rig)
        print(f"wrote {args.plot}: cheeks' peak mean offset " + ", ".join(f"k x {f:g}: {p:.3f} mm" for f, p in peaks.items()))


if __name__ == "__main__":
    main()
