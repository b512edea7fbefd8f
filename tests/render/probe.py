"""Render the default head under one OpenGL platform and print measurements as JSON.

Run as ``python -m tests.render.probe --platform osmesa``: the platform is fixed per
process, so tests of each platform run this in a subprocess of their own. The numbers
it prints are compared against independent expectations by ``test_renderer.py``.
"""

from __future__ import annotations

import argparse
import json
import os
import sys


def rss_mb() -> float:
    with open("/proc/self/status") as fh:
        for line in fh:
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) / 1024.0
    raise RuntimeError("no VmRSS")


def rasterize(uv, faces, width, height):
    """Coverage mask of projected triangles by OpenCV's scan converter (1/8-pixel precision)."""
    import cv2
    import numpy as np

    mask = np.zeros((height, width), np.uint8)
    # OpenCV puts pixel centres at integers; physrig's projection at integers + 0.5.
    pts = np.round((uv[faces] - 0.5) * 8).astype(np.int32)
    for tri in pts:  # one at a time: fillPoly on many contours would cancel overlaps
        cv2.fillConvexPoly(mask, tri, 1, lineType=cv2.LINE_8, shift=3)
    return mask.astype(bool)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--platform", required=True)
    ap.add_argument("--frames", type=int, default=0, help="frames for the memory measurement")
    ap.add_argument("--size", default="640x480")
    args = ap.parse_args()
    os.environ["PHYSRIG_GL"] = args.platform

    import numpy as np

    from pipeline import default_rig_path, head_turn
    from render import FaceRenderer, RenderOptions
    from rig import load_rig

    rig = load_rig(default_rig_path())
    w, h = (int(v) for v in args.size.split("x"))
    out = {}
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(w, h)) as r:
        out["platform"] = r.platform
        cam = r.camera
        checks = {"neutral": (np.zeros(52), np.eye(4)), "jaw_open_turned": (None, head_turn(30, 30.0, 20.0)[7])}
        checks["jaw_open_turned"] = (np.eye(52)[rig.index("jawOpen")], checks["jaw_open_turned"][1])
        for name, (weights, pose) in checks.items():
            V = rig.evaluate(weights)
            res = r.render(V, pose)
            world = V @ pose[:3, :3].T + pose[:3, 3]
            uv, _ = cam.project(world)
            gl_mask = res.depth > 0
            cv_mask = rasterize(uv, rig.faces, w, h)
            ys, xs = np.nonzero(gl_mask)
            rest_mask = rasterize(cam.project(rig.neutral @ pose[:3, :3].T + pose[:3, 3])[0], rig.faces, w, h)
            entry = {
                "iou": float((gl_mask & cv_mask).sum() / (gl_mask | cv_mask).sum()),
                # Where the deformation changed the silhouette, which shape did GL draw?
                "changed_pixels": int((cv_mask != rest_mask).sum()),
                "agreement_where_changed": float((gl_mask == cv_mask)[cv_mask != rest_mask].mean())
                if (cv_mask != rest_mask).any() else 1.0,
                "area_fraction": float(gl_mask.mean()),
                "centre_offset": [float(xs.mean() / w - 0.5), float(ys.mean() / h - 0.5)],
            }
            if name == "neutral":
                lum = res.color.astype(float) @ [0.299, 0.587, 0.114]
                skin = rig.vertices_of_part("skin")
                eyes = []
                for part in ("eye_left", "eye_right"):
                    ids = rig.vertices_of_part(part)
                    pupil = ids[np.argmax(V[ids, 2])]
                    x, y = uv[pupil].astype(int)
                    eyes.append(float(lum[y - 1:y + 2, x - 1:x + 2].mean()))
                # Skin on the forehead: the front-most midline vertex 4 cm above the eyes.
                eye_y = V[rig.vertices_of_part("eye_left"), 1].mean()
                band = skin[(np.abs(V[skin, 0]) < 0.005) & (np.abs(V[skin, 1] - eye_y - 0.04) < 0.005)]
                fx, fy = uv[band[np.argmax(V[band, 2])]].astype(int)
                entry["eye_luminance"] = eyes
                entry["skin_luminance"] = float(lum[fy - 1:fy + 2, fx - 1:fx + 2].mean())
                # The same frame with the fast shading: the same pixels covered, a similar
                # picture (eyes, forehead, the face's mean luminance).
                with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names,
                                  RenderOptions(w, h, shading="fast"), cam) as fast_r:
                    fast = fast_r.render(V, pose)
                flum = fast.color.astype(float) @ [0.299, 0.587, 0.114]
                out["fast_shading"] = {
                    "coverage_agreement": float(((fast.depth > 0) == gl_mask).mean()),
                    "face_luminance": [float(lum[gl_mask].mean()), float(flum[gl_mask].mean())],
                    "eye_luminance": [float(flum[uv[pupil][1].astype(int) - 1:uv[pupil][1].astype(int) + 2,
                                                 uv[pupil][0].astype(int) - 1:uv[pupil][0].astype(int) + 2].mean())],
                    "skin_luminance": float(flum[fy - 1:fy + 2, fx - 1:fx + 2].mean()),
                }
            out[name] = entry
    # animate's render: the neck cut straight (the clipped mesh is what GL draws), lips and
    # brows painted from the landmark embedding.
    from pipeline import ensure_embedding
    from render._trim import clip_below, neck_cut
    from rig import face_paint

    paint = face_paint(ensure_embedding(rig))
    pose = head_turn(30, 30.0, 20.0)[7]
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names,
                      RenderOptions(w, h, shading="fast", trim_neck=True), paint=paint) as r:
        res = r.render(rig.neutral, pose)
        cam = r.camera
    a, b, t, local = clip_below(rig.neutral, rig.faces, neck_cut(rig.neutral, rig.faces))
    P = rig.neutral[a] + t[:, None] * (rig.neutral[b] - rig.neutral[a])
    gl_mask = res.depth > 0
    cv_mask = rasterize(cam.project(P @ pose[:3, :3].T + pose[:3, 3])[0], local, w, h)
    whole = rasterize(cam.project(rig.neutral @ pose[:3, :3].T + pose[:3, 3])[0], rig.faces, w, h)

    def colour_at(ids):
        uv, depth = cam.project(rig.neutral[ids] @ pose[:3, :3].T + pose[:3, 3])
        x, y = uv.astype(int).T
        seen = np.abs(res.depth[y, x] - depth) < 0.002  # not hidden behind another surface
        return res.color[y[seen], x[seen]].astype(float).mean(axis=0)

    skin = rig.vertices_of_part("skin")
    cheek = skin[(np.abs(np.abs(rig.neutral[skin, 0]) - 0.04) < 0.006) & (np.abs(rig.neutral[skin, 1] + 0.02) < 0.006)]
    lips = np.nonzero(paint[:, 0] - paint[:, 1] > 0.15)[0]
    brows = np.nonzero(paint.max(axis=1) < 0.3)[0]
    out["trimmed"] = {"iou": float((gl_mask & cv_mask).sum() / (gl_mask | cv_mask).sum()),
                      "removed_pixels": int((whole & ~gl_mask).sum()),
                      "lowest_drawn_y": float(P[:, 1].min()), "cut": float(neck_cut(rig.neutral, rig.faces)),
                      "skin": colour_at(cheek).tolist(), "lips": colour_at(lips).tolist(),
                      "brows": colour_at(brows).tolist()}
    # Anti-aliasing: pixels drawn with background depth but not background colour are
    # partial coverage, which only multisampling produces.
    out["aa_blended"] = {}
    for samples in (0, 4):
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names,
                          RenderOptions(320, 240, samples=samples)) as r:
            res = r.render(rig.neutral)
        bg = res.color[0, 0].astype(int)
        blended = (res.depth == 0) & (np.abs(res.color.astype(int) - bg).sum(axis=2) > 6)
        out["aa_blended"][str(samples)] = int(blended.sum())
    # Repeatability: the same frames from three renderers of one process, one after the other
    # (the landmark embedding renders with a renderer of its own each time it is built).
    import hashlib

    from pipeline._poses import view_pose

    views = [view_pose(yaw, pitch) for yaw in (-20.0, 0.0, 20.0) for pitch in (-8.0, 0.0, 8.0)]
    smile = rig.evaluate(np.eye(52)[rig.index("mouthSmileLeft")])
    out["repeat_digests"] = []
    for _ in range(3):
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(w, h)) as r:
            digest = hashlib.sha256()
            for pose in views:
                for V in (rig.neutral, smile):
                    digest.update(r.render(V, pose).color.tobytes())
        out["repeat_digests"].append(digest.hexdigest())
    # Uniforms set only when changed, against every uniform set every frame (pyrender's way):
    # the same 18 frames, with either shading (the fast one switches programs between parts).
    out["uniform_cache_digests"] = {}
    for shading in ("pbr", "fast"):
        digests = []
        for skip in (True, False):
            with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names,
                              RenderOptions(w, h, shading=shading)) as r:
                r.render(rig.neutral)  # the programs exist after a first frame
                for program in r._renderer._renderer._program_cache._program_cache.values():
                    program.skip_unchanged = skip
                digest = hashlib.sha256()
                for pose in views:
                    for V in (rig.neutral, smile):
                        digest.update(r.render(V, pose).color.tobytes())
                digests.append(digest.hexdigest())
        out["uniform_cache_digests"][shading] = digests
    # The fast shading lit per vertex where the highlight is broad (skin, tongue), against
    # every part lit per pixel: a smile at three views.
    lit = {}
    for per_vertex in (True, False):
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names,
                          RenderOptions(w, h, shading="fast")) as r:
            if not per_vertex:
                r._renderer._renderer.PER_VERTEX_ROUGHNESS = float("inf")
            lit[per_vertex] = [r.render(smile, view_pose(yaw, 5.0)).color.astype(np.int64) for yaw in (-25.0, 0.0, 25.0)]
    diff = np.abs(np.stack(lit[True]) - np.stack(lit[False])).max(axis=-1)
    eye_boxes = []
    for yaw, image in zip((-25.0, 0.0, 25.0), lit[False]):
        pose = view_pose(yaw, 5.0)
        for part in ("eye_left", "eye_right"):
            uv, _ = cam.project(smile[rig.vertices_of_part(part)] @ pose[:3, :3].T + pose[:3, 3])
            (x0, y0), (x1, y1) = uv.min(axis=0).astype(int), uv.max(axis=0).astype(int) + 1
            eye_boxes.append((yaw, y0, y1, x0, x1))
    glints = []
    for yaw, y0, y1, x0, x1 in eye_boxes:
        i = (-25.0, 0.0, 25.0).index(yaw)
        glints.append([int(lit[v][i][y0:y1, x0:x1].sum(axis=-1).max()) for v in (True, False)])
    # What the MP4's own coding (animate's settings: CRF 20, ultrafast) changes in the same
    # per-pixel frames: the yardstick for a difference no one can see in the output.
    import tempfile
    from pathlib import Path

    import av

    from render import Mp4Writer

    with tempfile.TemporaryDirectory() as tmp:
        clip = Path(tmp) / "lit.mp4"
        with Mp4Writer(clip, 30.0, w, h, crf=20, preset="ultrafast") as writer:
            for image in lit[False]:
                writer.write(image.astype(np.uint8))
        with av.open(str(clip)) as container:
            coded = [f.to_ndarray(format="rgb24").astype(np.int64) for f in container.decode(video=0)]
    coding = np.abs(np.stack(coded) - np.stack(lit[False])).max(axis=-1)
    out["per_vertex_lighting"] = {"mean_abs": float(diff.mean()), "p999": float(np.percentile(diff, 99.9)),
                                  "coding_mean_abs": float(coding.mean()),
                                  "coding_p999": float(np.percentile(coding, 99.9)), "eye_glints": glints}
    if args.frames:  # memory over many frames of a deforming, turning head
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(w, h)) as r:
            poses = head_turn(args.frames, 30.0, 10.0)
            k = rig.index("jawOpen")
            for i in range(args.frames):
                a = np.zeros(52)
                a[k] = 0.5 + 0.5 * np.sin(i / 7.0)
                r.render(rig.evaluate(a), poses[i])
                if i == 19:
                    out["rss_after_20_mb"] = rss_mb()
            out["rss_after_all_mb"] = rss_mb()
    # pyrender imports trimesh, whose __init__ render._gl puts off: nothing drawn above ran it,
    # and a use of the package after it gets the whole of it.
    out["trimesh_ran_for_drawing"] = "trimesh.base" in sys.modules
    import trimesh

    out["trimesh_area_after"] = float(trimesh.Trimesh([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 1, 2]]).area)
    # Nor its on-screen viewer (pyglet): pyrender.Viewer runs it when called, and the call
    # reaches pyrender's own class (which, given no scene, fails on it).
    out["viewer_ran_for_drawing"] = "pyglet" in sys.modules
    import pyrender

    try:
        pyrender.Viewer(None)
    except AttributeError as exc:
        out["viewer_call"] = str(exc)
    out["viewer_class_after"] = [c.__name__ for c in sys.modules["pyrender.viewer"].Viewer.__mro__]
    print(json.dumps(out))


if __name__ == "__main__":
    main()
