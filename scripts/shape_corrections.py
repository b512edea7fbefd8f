"""Find the default head's shape corrections (rig/data/shape_corrections.json; rig/_corrections.py).

    .venv/bin/python scripts/shape_corrections.py [--shapes mouthPressLeft ...] [--out FILE]

For each shape: render the default head with the shape alone at weight 1 (as ``physrig
animate`` renders it, frontal, 640x480), track it with physrig's tracker and read it with
MediaPipe's blendshape network (physrig's converted copy). Then look for a correction: a
motion in the image plane, a sum of Gaussians (σ 6 mm, along the skin) on up to 40
control vertices near the landmarks the shape moves, that brings the score to 0.7 while no
other channel rises further than the plain shape makes it (or 0.15 over the neutral's
reading), the smallest such. The landmarks are assumed to follow the skin (the
projection's Jacobian), so each solve is checked on a new render and solved again from
what the tracker saw, four times; the best checked one is the shape's.

Then the sides are made alike: of a Left/Right pair, the correction of one side and its
mirror image (the head is symmetric about x = 0) serve both, whichever pair of the two
reads better on its weaker side; a shape of neither side gets the mean of its correction
and its mirror image. A correction is kept where the shape then reads at least 0.15 more
than without it and turns no more triangles over.

Shapes are corrected from the head without its current corrections, so a run replaces
the entries of the shapes it is given and keeps the others. It takes under a minute a
shape on 2 cores. The default list is the shapes kept (eyeSquint too: the network read
the right side's at 0.20 and the left's at 0.44, and the character's squint followed
the performers' the less for it); of the face units the network
scores under 0.3, these were also tried and left out: browDown (its correction pulled
the brow over the upper lid, turning 27 triangles over; a correction that turns more
triangles over than its shape does is no longer kept), mouthLowerDown, eyeWide,
eyeLookUp, eyeLookDown and mouthRollUpper (no correction found raised them by 0.15: the
tracker does not follow the lids' and the lower lip's corrections as the skin moves),
mouthRollLower (only with other channels rising), and mouthDimple, mouthFrown and
mouthFunnel (raised to 0.28-0.47, but by twisting the lips into shapes no face makes).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

REPO = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(REPO))

DEFAULT_SHAPES = ["mouthPressLeft", "mouthPressRight", "mouthStretchLeft", "mouthStretchRight",
                  "mouthShrugLower", "mouthShrugUpper", "eyeSquintLeft", "eyeSquintRight"]
#: Corrections kept at a fraction of what the solve found: mouthPress's full correction,
#: cloned onto a finer mesh of the head (tests/rig/test_cloning.py), turns a triangle at
#: the mouth's corner over that the unfolding cannot smooth; at 0.85 it turns none.
#: eyeSquint's full correction all but shuts the eyes at weight 1 (a squint reads as a
#: blink to the eye); at 0.7 the lower lids rise to narrow them and still read 0.53/0.78.
SCALES = {"mouthPressLeft": 0.85, "mouthPressRight": 0.85, "eyeSquintLeft": 0.7, "eyeSquintRight": 0.7}
SIGMA = 0.006
TARGET = 0.7
MIN_GAIN = 0.15
CROSSTALK = 0.15


class Reader:
    """The head rendered as animate renders it, tracked, and read by the network."""

    def __init__(self, rig, renderer):
        from physrig.paths import face_model_dir
        from tracking import BlendshapeModel, FaceDetector, LandmarkModel

        models = face_model_dir()
        self.detector = FaceDetector(models / "face_detector.onnx")
        self.landmarks = LandmarkModel(models / "face_landmarks_detector.onnx")
        self.network = BlendshapeModel(models / "face_blendshapes.onnx")
        self.rig, self.renderer = rig, renderer

    def track(self, V):
        image = self.renderer.render(V).color
        faces = self.detector.detect(image)
        result = self.landmarks.refined(image, max(faces, key=lambda d: d.area).roi())
        return result.points[:, :2].astype(np.float64)

    def scores(self, points):
        from tracking import scores_for

        return scores_for(self.rig.names, self.network.run(points)).astype(np.float64)

    def read(self, V):
        return self.scores(self.track(V))


def logit(s):
    s = np.clip(s, 1e-8, 1 - 1e-6)
    return np.log(s / (1 - s))


def solve(reader, graph, J, name: str, s0) -> dict:
    """The best checked correction of one shape (see the module's text)."""
    from scipy.optimize import minimize

    from rig._corrections import correction_weights
    from tracking._blendshapes import SUBSET

    rig = reader.rig
    emb, names, n = rig.embedding, rig.names, len(rig.neutral)
    S = emb.points(rig.neutral, rig.faces)
    corners = rig.faces[emb.triangle]
    k = names.index(name)
    D = rig.deltas[k]
    size = np.linalg.norm(D, axis=1)
    moving = rig.neutral[size > 0.2 * size.max()]
    near = np.array([i for i in SUBSET if i < 468 and emb.mask[i] and np.linalg.norm(moving - S[i], axis=1).min() < 0.02])
    control = [near[0]]
    gap = np.linalg.norm(S[near] - S[near[0]], axis=1)
    while len(control) < min(40, len(near)):  # farthest-point sampling
        control.append(near[np.argmax(gap)])
        gap = np.minimum(gap, np.linalg.norm(S[near] - S[control[-1]], axis=1))
    vertices = [int(corners[i][np.argmax(emb.bary[i])]) for i in control]
    Wv = correction_weights(graph, vertices, SIGMA)
    Wl = np.einsum("lj,ljc->lc", emb.bary, Wv[corners])
    partner = name.replace("Left", "Right") if "Left" in name else name.replace("Right", "Left")
    others = [j for j in range(len(names)) if j != k and names[j] != partner and np.isfinite(s0[j])]

    def field(a):
        f = np.zeros((n, 3))
        f[:, :2] = Wv @ a
        return f

    a = np.zeros((len(vertices), 2))
    plain = reader.read(rig.neutral + D)
    allow = np.maximum(s0[others] + CROSSTALK, plain[others])
    best, history = (plain[k], a), [plain[k]]
    for _ in range(4):
        points, at = reader.track(rig.neutral + D + field(a)), a.copy()

        def cost(x, points=points, at=at):
            s = reader.scores(points + np.einsum("lij,lj->li", J, Wl @ (x.reshape(-1, 2) - at)))
            return (min(logit(s[k]) - logit(TARGET), 0.0) ** 2 + 10 * np.sum(np.maximum(s[others] - allow, 0) ** 2)
                    + 0.02 * np.mean((x * 1000) ** 2))

        a = minimize(cost, a.ravel(), method="L-BFGS-B", bounds=[(-0.006, 0.006)] * a.size,
                     options=dict(maxiter=40, eps=2e-5)).x.reshape(-1, 2)
        realised = reader.read(rig.neutral + D + field(a))
        history.append(realised[k])
        if np.all(realised[others] <= allow + 0.05) and realised[k] > best[0]:
            best = (realised[k], a.copy())
    print(f"{name}: reads {plain[k]:.2f}, solves {' '.join(f'{h:.2f}' for h in history[1:])}", flush=True)
    return {"vertices": vertices, "offsets_mm": (best[1] * 1000).tolist(), "sigma_m": SIGMA}


def mirrored(entry: dict, mirror: np.ndarray) -> dict:
    return dict(entry, vertices=[int(mirror[v]) for v in entry["vertices"]],
                offsets_mm=[[-x, y] for x, y in entry["offsets_mm"]])


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--shapes", nargs="+", default=DEFAULT_SHAPES)
    ap.add_argument("--out", type=Path, default=REPO / "rig" / "data" / "shape_corrections.json")
    args = ap.parse_args()
    from scipy.spatial import cKDTree

    from pipeline._look import render_options
    from pipeline._embed import _projection_jacobian, default_embedded_rig
    from render import FaceRenderer
    from rig import face_paint
    from rig._corrections import correction_field, uncorrected_deltas
    from rig._falloff import edge_graph
    from rig._unfold import turned_over

    start = time.time()
    rig = default_embedded_rig()
    skin = rig.faces_of_part(rig.skin_part)
    rig = replace(rig, deltas=uncorrected_deltas(rig))
    graph = edge_graph(rig.neutral, skin)
    on_skin = np.unique(skin)
    mirror = np.arange(len(rig.neutral))
    mirror[on_skin] = on_skin[cKDTree(rig.neutral[on_skin]).query(rig.neutral[on_skin] * [-1, 1, 1])[1]]
    table = json.loads(args.out.read_text()) if args.out.is_file() else {}
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, list(rig.part_names), render_options(640, 480),
                      depth=False, paint=face_paint(rig)) as renderer:
        reader = Reader(rig, renderer)
        S = rig.embedding.points(rig.neutral, rig.faces)
        J = _projection_jacobian(renderer.camera, np.eye(4), S)[:, :, :2]  # pixels per metre of x, y
        s0 = reader.read(rig.neutral)
        solved = {name: solve(reader, graph, J, name, s0) for name in args.shapes}

        def reads(name, entry):
            k = rig.names.index(name)
            return reader.read(rig.neutral + rig.deltas[k] + correction_field(graph, len(rig.neutral), entry))[k]

        final = {}
        for name in args.shapes:
            if name in final:
                continue
            if "Left" not in name and "Right" not in name:
                e = solved[name]
                m = mirrored(e, mirror)
                final[name] = dict(e, vertices=e["vertices"] + m["vertices"],
                                   offsets_mm=[[x / 2, y / 2] for x, y in e["offsets_mm"] + m["offsets_mm"]])
                continue
            left, right = name.replace("Right", "Left"), name.replace("Left", "Right")
            options = []
            for side, other in ((left, right), (right, left)):
                if side in solved:
                    pair = {side: solved[side], other: mirrored(solved[side], mirror)}
                    options.append((min(reads(s, e) for s, e in pair.items()), pair))
            final.update(max(options, key=lambda o: o[0])[1])
        for name, entry in final.items():
            entry["offsets_mm"] = (np.asarray(entry["offsets_mm"]) * SCALES.get(name, 1.0)).tolist()
            k = rig.names.index(name)
            before, after = reader.read(rig.neutral + rig.deltas[k])[k], reads(name, entry)
            folds = [turned_over(rig.neutral, rig.faces, d).sum() for d in
                     (rig.deltas[k], rig.deltas[k] + correction_field(graph, len(rig.neutral), entry))]
            keep = after >= before + MIN_GAIN and folds[1] <= folds[0]
            print(f"{name}: reads {before:.2f} -> {after:.2f}, triangles turned over {folds[0]} -> {folds[1]} "
                  f"({'kept' if keep else 'left out'})", flush=True)
            table.pop(name, None)
            if keep:
                table[name] = dict(entry, offsets_mm=np.round(entry["offsets_mm"], 4).tolist(),
                                   reads=round(float(after), 3), reads_before=round(float(before), 3))
    args.out.write_text(json.dumps({k: table[k] for k in sorted(table)}, indent=1) + "\n")
    print(f"wrote {args.out} ({time.time() - start:.0f} s)")


if __name__ == "__main__":
    main()
