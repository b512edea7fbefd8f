"""Render speed: ms per frame of the default head, physrig against stock pyrender.

    .venv/bin/python benchmarks/render_speed.py [--frames 60]

(Not render.py: a script beside the others named like the `render` package would
shadow it for every benchmark run as a script.)

For each platform (EGL, OSMesa; each in a process of its own, since the platform is
fixed per process) and size (640x480, 1280x720) it times, on the same deforming
sequence:

- physrig: FaceRenderer, vertex buffers rewritten in place, no MSAA (and 4x MSAA on EGL);
- baseline: stock pyrender as one would use it to animate a mesh, a new pyrender.Mesh
  each frame (setting primitive.positions does nothing after upload) in its default
  OffscreenRenderer (4x MSAA on EGL; OSMesa's per-frame shader recompilation included).

It prints medians of per-frame times, the ratio baseline / physrig, and the core count.
"""

from __future__ import annotations

import argparse
import json
import os
import statistics
import subprocess
import sys
import time

SIZES = [(640, 480), (1280, 720)]


def worker(platform: str, frames: int) -> dict:
    os.environ["PHYSRIG_GL"] = platform
    import numpy as np

    from pipeline import default_rig_path, head_turn
    from render import FaceRenderer, RenderOptions, _gl
    from rig import load_rig, vertex_normals

    rig = load_rig(default_rig_path())
    k = rig.index("jawOpen")
    poses = head_turn(frames, 30.0, 10.0)
    shapes = [rig.evaluate(np.eye(len(rig.names))[k] * (0.5 + 0.5 * np.sin(i / 5))) for i in range(frames)]
    results = {}
    pr = _gl.load().pyrender
    for w, h in SIZES:
        variants = [("physrig", 0)] + ([("physrig", 4)] if platform == "egl" else [])
        for name, samples in variants:
            with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(w, h, samples=samples)) as r:
                r.render(shapes[0], poses[0])
                times = []
                for V, P in zip(shapes, poses):
                    t = time.perf_counter()
                    r.render(V, P)
                    times.append(time.perf_counter() - t)
            results[f"{name} msaa={samples} {w}x{h}"] = statistics.median(times) * 1000
        # Baseline: stock pyrender, a new mesh each frame.
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(w, h)) as r:
            camera_pose, yfov = r.camera.pose, r.camera.yfov
        scene = pr.Scene(bg_color=(0.16, 0.17, 0.2, 1.0), ambient_light=(0.12, 0.12, 0.12))
        scene.add(pr.PerspectiveCamera(yfov=yfov, aspectRatio=w / h), pose=camera_pose)
        scene.add(pr.DirectionalLight(intensity=3.0), pose=camera_pose)
        renderer = pr.OffscreenRenderer(w, h)
        material = pr.MetallicRoughnessMaterial(baseColorFactor=(0.78, 0.52, 0.42, 1.0), metallicFactor=0.0)
        node = None
        times = []
        for V, P in zip(shapes[: max(10, frames // 2)], poses):
            t = time.perf_counter()
            if node is not None:
                scene.remove_node(node)
            N, _ = vertex_normals(V, rig.faces)
            prim = pr.Primitive(positions=V.astype(np.float32), normals=N.astype(np.float32),
                                indices=rig.faces.astype(np.uint32), material=material)
            node = scene.add(pr.Mesh([prim]), pose=P)
            renderer.render(scene)
            times.append(time.perf_counter() - t)
        renderer.delete()
        results[f"baseline {w}x{h}"] = statistics.median(times[1:]) * 1000
    return results


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--frames", type=int, default=60)
    ap.add_argument("--worker", choices=["egl", "osmesa"], help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker:
        print(json.dumps(worker(args.worker, args.frames)))
        return
    print(f"render benchmark: default head ({args.frames} frames), {os.cpu_count()} cores, median ms/frame")
    for platform in ("egl", "osmesa"):
        proc = subprocess.run([sys.executable, __file__, "--worker", platform, "--frames", str(args.frames)],
                              capture_output=True, text=True)
        if proc.returncode != 0:
            print(f"{platform}: failed: {proc.stderr.strip().splitlines()[-1] if proc.stderr.strip() else proc.returncode}")
            continue
        res = json.loads(proc.stdout.strip().splitlines()[-1])
        for w, h in SIZES:
            base = res[f"baseline {w}x{h}"]
            line = f"{platform:7s} {w}x{h:<5d} physrig {res[f'physrig msaa=0 {w}x{h}']:6.1f} ms"
            if platform == "egl":
                line += f" (4x MSAA {res[f'physrig msaa=4 {w}x{h}']:6.1f} ms)"
            line += f" | baseline {base:6.1f} ms | ratio baseline/physrig {base / res[f'physrig msaa=0 {w}x{h}']:.2f}x"
            print(line)


if __name__ == "__main__":
    main()
