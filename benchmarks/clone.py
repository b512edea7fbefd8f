"""Expression cloning: what a user of ``physrig clone`` sees on test characters, and the
time, with deformation transfer beside motion-vector transfer (the method of Dinghuang Ji's
Physical based Rigging, with principal or the paper's surface frames).

    .venv/bin/python benchmarks/clone.py [--repeats 3] [--targets self,affine,...]

Test characters, all made from real meshes (tests/characters.py):

- ``self``: the default head itself; the deltas must come back (surface parts exactly).
- ``affine``: the head under a non-uniform scale, shear and rotation, remeshed by
  √3-subdivision so no vertex is a source vertex: the deltas must be A·δ.
- ``smooth``: the head remeshed and carried by a known smooth, non-affine deformation φ
  (a wider jaw, a fuller nose, a twist): the right answer is φ(x + δ) − φ(x).
- ``chin``: a double chin 3 cm out, beyond the source's reach: the motion must fade.
- ``multipart``: a production-style character (skin remeshed and reshaped, spherical
  eyeballs, two-piece teeth, tongue, lash strips; 13k vertices).
- ``canonical``: MediaPipe's canonical face (468 vertices, eye and mouth holes), through
  the command's own automatic correspondences.

For every target and method it prints: the median seconds of ``clone_rig`` (correspondences
given); the shape flipping most triangles of the surface parts (skin, tongue; by their share
of those parts' area, so that meshes of other resolutions compare) against the source's own
for it (the goal: no more than 110%; where the right answer is known, against its own flips
on the same mesh, since a finer mesh folds more small triangles in the same crease), the
shapes over the source's own count by more than 10%, and those over by both count and area;
the largest motion of a vertex joined to a still one (goal ≤ 1 mm), and beside one moving under 0.1 mm; and, where the right
answer is known, the median cosine and norm ratio over the vertices moving more than a
fifth of the shape's largest motion (the worst shape's). For ``multipart`` also the eyes'
turn against the source's and the teeth's jawOpen; for every target (the default method)
the triangles of a fused mouth cut open, the holes at the mouth, the least gap between the
lip rims in jawOpen (negative where they cross), the least height of the upper inner lip
over the lower at seven landmark pairs (any mouth) and the triangles jawOpen tears (corners moved
apart by more than half its largest motion), and how far each blink's upper lid landmarks
travel towards the lower ones (a fraction of the opening, against the source's); last, the whole command (automatic
correspondences, writing the GLB) on the ``multipart`` OBJ.
"""

from __future__ import annotations

import argparse
import os
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

#: Stable landmarks used as given correspondences (eye and mouth corners, nose, brows, chin, cheeks).
IDS = [33, 133, 362, 263, 1, 6, 168, 48, 278, 61, 291, 0, 17, 152, 10, 70, 105, 336, 334, 50, 280]


def edges(F: np.ndarray) -> np.ndarray:
    return np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)


def flips(V: np.ndarray, F: np.ndarray, deltas: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Per shape (K,): the triangles of ``F`` whose normal turns more than 90 degrees at
    weight 1, and their share of ``F``'s area in parts per million (comparable across
    resolutions)."""
    def normals(X):
        return np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])

    n0 = normals(V)
    area = np.linalg.norm(n0, axis=1)
    flipped = np.array([(normals(V + d) * n0).sum(axis=1) < 0 for d in deltas])
    return flipped.sum(axis=1), 1e6 * (flipped * area).sum(axis=1) / area.sum()


def surface_faces(rig) -> np.ndarray:
    """The triangles of ``rig``'s surface parts (skin, tongue): the ones that can fold."""
    from rig import part_role
    from rig._parts import SURFACE_ROLES

    return rig.faces[np.isin(rig.face_part, [k for k, p in enumerate(rig.part_names) if part_role(p) in SURFACE_ROLES])]


def still_step(F: np.ndarray, deltas: np.ndarray, still: float = 0.0) -> tuple[float, int]:
    """The largest motion of a vertex joined by an edge to a still one (moving no more than
    ``still`` metres), and its shape."""
    e = edges(F)
    n = np.linalg.norm(deltas, axis=2)
    z = n <= still
    m = np.where(z[:, e[:, 0]] ^ z[:, e[:, 1]], np.maximum(n[:, e[:, 0]], n[:, e[:, 1]]), 0.0)
    per_shape = m.max(axis=1)
    return float(per_shape.max()), int(per_shape.argmax())


def against_truth(deltas: np.ndarray, truth: np.ndarray, rows: np.ndarray):
    """Per shape: median cosine and norm ratio over the rows moving > 20% of the truth's largest."""
    cos, ratio = [], []
    for d, t in zip(deltas[:, rows], truth[:, rows]):
        nt = np.linalg.norm(t, axis=1)
        if nt.max() == 0:
            cos.append(np.nan)
            ratio.append(np.nan)
            continue
        m = nt > 0.2 * nt.max()
        nd = np.linalg.norm(d[m], axis=1)
        cos.append(float(np.median((d[m] * t[m]).sum(axis=1) / np.maximum(nd * nt[m], 1e-30))))
        ratio.append(float(np.linalg.norm(d[m]) / np.linalg.norm(t[m])))
    return np.array(cos), np.array(ratio)


def mouth_figures(rig, source_names) -> str:
    """jawOpen's mouth: the holes near it and the least gap between the lip rims (negative:
    the lips cross), at weight 1."""
    from rig import boundary_loops

    if rig.embedding is None:
        return "no embedding"
    L = rig.embedding.points(rig.neutral, rig.faces)
    centre = (L[13] + L[14]) / 2
    width = np.linalg.norm(L[61] - L[291])
    jaw = rig.deltas[source_names.index("jawOpen")]
    skin = rig.faces[rig.face_part == rig.part_names.index(rig.skin_part)]
    holes = [loop for loop in boundary_loops(skin)
             if np.linalg.norm((rig.neutral[loop].mean(axis=0) - centre)[:2]) < 0.6 * width]
    lips = inner_lip_gap(rig, source_names)
    if len(holes) != 1:
        return f"{len(holes)} holes at the mouth; {lips}"
    rim = np.asarray(holes[0])
    X = (rig.neutral + jaw)[rim]
    motion = np.linalg.norm(jaw[rim], axis=1)
    lower = motion > 0.5 * motion.max()
    upper = ~lower
    order = np.argsort(X[upper, 0])
    xs, ys = X[upper, 0][order], X[upper, 1][order]
    inside = (X[lower, 0] > xs[0]) & (X[lower, 0] < xs[-1])
    gap = np.interp(X[lower, 0][inside], xs, ys) - X[lower, 1][inside]
    return (f"1 hole at the mouth ({len(rim)} rim vertices); least gap between the lips in jawOpen "
            f"{1000 * gap.min():.1f} mm; {lips}")


#: Upper and lower inner-lip landmarks facing each other, from the middle out to both corners.
INNER_LIPS = ((13, 14), (82, 87), (312, 317), (81, 178), (311, 402), (80, 88), (310, 318))


def inner_lip_gap(rig, source_names) -> str:
    """The least height of the upper inner lip over the lower at the INNER_LIPS landmark
    pairs in jawOpen at weights ½ and 1 (negative: the lips cross); meaningful on any mouth,
    one whose lips run on into a mouth bag included."""
    k = source_names.index("jawOpen")
    gaps = []
    for w in (0.5, 1.0):
        P = rig.embedding.points(rig.neutral + w * rig.deltas[k], rig.faces)
        gaps += [P[u, 1] - P[lo, 1] for u, lo in INNER_LIPS]
    return f"least height of the upper inner lip over the lower in jawOpen {1000 * min(gaps):.2f} mm"


def torn(rig, names) -> int:
    """Skin triangles whose corners jawOpen moves apart by more than half its largest motion
    (the lips torn where one lip's vertices took the other's motion)."""
    F = rig.faces[rig.face_part == rig.part_names.index(rig.skin_part)]
    d = rig.deltas[names.index("jawOpen")]
    m = d[F]
    spread = np.max([np.linalg.norm(m[:, i] - m[:, j], axis=1) for i, j in ((0, 1), (1, 2), (2, 0))], axis=0)
    return int((spread > 0.5 * np.linalg.norm(d, axis=1).max()).sum())


#: Upper and lower lid landmark pairs per eye, for the blink's closure.
LID_PAIRS = {"eyeBlinkLeft": ((386, 374), (385, 380), (387, 373)), "eyeBlinkRight": ((159, 145), (158, 153), (160, 144))}


def lid_closure(rig, names) -> str:
    """Per blink: how far the upper lid's landmarks travel towards the lower lid's, as a
    fraction of the opening at rest (1: they meet; above 1 the upper lid passes the lower)."""
    if rig.embedding is None:
        return "no embedding"
    L0 = rig.embedding.points(rig.neutral, rig.faces)
    out = []
    for shape, pairs in LID_PAIRS.items():
        L1 = rig.embedding.points(rig.neutral + rig.deltas[names.index(shape)], rig.faces)
        closure = [1 - (L1[u] - L1[low])[1] / (L0[u] - L0[low])[1] for u, low in pairs]
        out.append(f"{shape} " + "/".join(f"{c:.2f}" for c in closure))
    return "; ".join(out)


def angle(R: np.ndarray) -> np.ndarray:
    return np.degrees(np.arccos(np.clip((np.trace(R, axis1=1, axis2=2) - 1) / 2, -1, 1)))


def targets(source, names):
    """name -> (target rig, source points, target points, truth or None, surface rows)."""
    from rig import Rig
    from rig._mesh import vertex_normals
    from tests.characters import deformed_target, multipart_head, smooth_deformation

    P = source.embedding.points(source.neutral, source.faces)[IDS]
    surface = lambda rig: np.unique(rig.faces[np.isin(rig.face_part, [  # noqa: E731
        k for k, p in enumerate(rig.part_names) if p in ("skin", "tongue", "Head", "Tongue")])])
    out = {}
    if "self" in names:
        out["self"] = (source, P, P, source.deltas, surface(source))
    if "affine" in names:
        th = np.radians(20.0)
        R = np.array([[np.cos(th), 0, np.sin(th)], [0, 1, 0], [-np.sin(th), 0, np.cos(th)]])
        A = R @ np.array([[1.15, 0.12, 0.0], [0.0, 0.9, 0.08], [0.05, 0.0, 1.05]])
        b = np.array([0.01, -0.02, 0.03])
        target, truth = deformed_target(source, lambda X: X @ A.T + b)
        out["affine"] = (target, P, P @ A.T + b, truth, surface(target))
    if "smooth" in names:
        target, truth = deformed_target(source)
        out["smooth"] = (target, P, smooth_deformation(P), truth, surface(target))
    if "chin" in names:
        V = source.neutral.copy()
        N, _ = vertex_normals(V, source.faces)
        skin = source.vertices_of_part("skin")
        V[skin] += 0.03 * np.exp(-np.sum((V[skin] - [0, -0.115, 0.04]) ** 2, axis=1) / (2 * 0.025 ** 2))[:, None] * N[skin]
        out["chin"] = (Rig(V, np.zeros((0, len(V), 3)), [], source.faces, source.face_part, source.part_names),
                       P, P, None, None)
    if "multipart" in names:
        V, F, part, pnames = multipart_head(source)
        out["multipart"] = (Rig(V, np.zeros((0, len(V), 3)), [], F, part, pnames), P, smooth_deformation(P), None, None)
    return out


def canonical_case(source):
    """MediaPipe's canonical face with the command's automatic correspondences (and the
    tracker's landmarks on it, which close its blinks as the command closes them)."""
    from physrig.paths import face_model_dir
    from pipeline._clone import auto_correspondences
    from rig import Rig
    from tracking import canonical_face

    V, F = canonical_face(face_model_dir())
    target = Rig(V * 0.01, np.zeros((0, len(V), 3)), [], F)
    src, tgt, _, landmarks = auto_correspondences(source, target)
    return target, src, tgt, None, None, landmarks


def multipart_figures(source, result) -> str:
    from rig._parts import rigid_motions

    rig = result.rig
    turns = []
    for shape, s_part, t_part in (("eyeLookUpLeft", "eye_left", "Eyeball_L"), ("eyeLookOutRight", "eye_right", "Eyeball_R")):
        k = source.names.index(shape)
        sv, tv = source.vertices_of_part(s_part), rig.vertices_of_part(t_part)
        a = angle(rigid_motions(source.neutral[sv], source.deltas[[k]][:, sv])[0])[0]
        b = angle(rigid_motions(rig.neutral[tv], rig.deltas[[k]][:, tv])[0])[0]
        turns.append(f"{shape} {b:.2f} deg (source {a:.2f})")
    k = source.names.index("jawOpen")
    teeth = np.linalg.norm(rig.deltas[k, rig.vertices_of_part("Teeth")], axis=1)
    moving = teeth > 0
    return (f"           eyes: {'; '.join(turns)}; teeth in jawOpen: {moving.sum()} of {len(teeth)} vertices move "
            f"(up to {1000 * teeth.max():.1f} mm), {(~moving).sum()} stay; roles {result.plan.role}")


def command_run(source) -> str:
    """The whole ``physrig clone`` on the multipart OBJ in centimetres (median of 1: it is long)."""
    from tests.characters import multipart_head, write_obj

    with tempfile.TemporaryDirectory() as tmp:
        V, F, part, names = multipart_head(source)
        obj = Path(tmp) / "head.obj"
        write_obj(obj, V, F, part, names, scale=100.0, as_quads=True)
        t0 = time.perf_counter()
        proc = subprocess.run([str(ROOT / ".venv/bin/physrig"), "clone", "--target", str(obj), "--scale", "0.01",
                               "-o", str(Path(tmp) / "head.glb")], capture_output=True, text=True)
        seconds = time.perf_counter() - t0
    if proc.returncode != 0:
        return f"command failed: {proc.stderr.strip()}"
    warned = [ln for ln in proc.stderr.splitlines() if "Warning" in ln]
    return (f"physrig clone on the multipart OBJ ({len(V)} vertices, quad-dominant, automatic correspondences, GLB written): "
            f"{seconds:.1f} s; library warnings: {len(warned)}")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--targets", default="self,affine,smooth,chin,multipart,canonical")
    args = ap.parse_args()
    from pipeline import default_rig_path, ensure_embedding
    from rig import CloneOptions, clone_rig, load_rig

    names = args.targets.split(",")
    source = ensure_embedding(load_rig(default_rig_path()))
    own_flips, own_area = flips(source.neutral, surface_faces(source), source.deltas)
    own_step, own_shape = still_step(source.faces, source.deltas)
    cases = targets(source, names)
    if "canonical" in names:
        cases["canonical"] = canonical_case(source)
    methods = {"mvt": CloneOptions(), "mvt-surface": CloneOptions(frames="surface"), "dt": CloneOptions(method="dt")}
    print(f"{os.cpu_count()} cores; source {source.n_vertices} vertices, {len(source.names)} shapes; median of "
          f"{args.repeats}; the source's own largest step beside a still vertex {1000 * own_step:.2f} mm "
          f"({source.names[own_shape]})")
    for case, (target, Q_src, Q_tgt, truth, rows, *tracked) in cases.items():
        landmarks = tracked[0] if tracked else None
        print(f"{case}: {target.n_vertices} vertices, {len(target.faces)} triangles, parts {target.part_names}")
        for label, options in methods.items():
            times = []
            for _ in range(args.repeats):
                t0 = time.perf_counter()
                result = clone_rig(source, target, Q_src, Q_tgt, options, landmarks)
                times.append(time.perf_counter() - t0)
            d = result.rig.deltas
            f, fa = flips(target.neutral, surface_faces(result.rig), d)
            worst = int(np.argmax(fa - 1.1 * own_area))
            jaw = source.names.index("jawOpen")
            step, step_shape = still_step(result.rig.faces, d)
            near, near_shape = still_step(result.rig.faces, d, 1e-4)
            counted = np.flatnonzero(f > 1.1 * own_flips)
            both = np.flatnonzero((f > 1.1 * own_flips) & (fa > 1.1 * own_area + 1e-9))
            line = (f"  {label:12s} {statistics.median(times):5.2f} s; flipped triangles (area ppm): worst "
                    f"{source.names[worst]} {f[worst]} ({fa[worst]:.0f}; source {own_flips[worst]}, {own_area[worst]:.0f}), "
                    f"jawOpen {f[jaw]} ({fa[jaw]:.0f}; source {own_flips[jaw]}, {own_area[jaw]:.0f}), "
                    f"{int((fa > 1.1 * own_area + 1e-9).sum())} shapes over 110% of the source's area;\n"
                    f"               by count {len(counted)} shapes over 110% of the source's "
                    f"({', '.join(f'{source.names[k]} {f[k]}/{own_flips[k]}' for k in counted) or 'none'}); "
                    f"by count and by area {len(both)};\n"
                    f"               still-vertex step {1000 * step:.2f} mm ({source.names[step_shape]}), beside a vertex "
                    f"moving < 0.1 mm {1000 * near:.2f} mm ({source.names[near_shape]}); uncovered {len(result.uncovered)}")
            if truth is not None:
                tf, tfa = flips(target.neutral, surface_faces(result.rig), truth)
                over = fa > 1.1 * tfa + 1e-9
                line += (f"\n               flips of the right answer itself on this mesh: jawOpen {tf[jaw]} ({tfa[jaw]:.0f}), "
                         f"{int((tf > 1.1 * own_flips).sum())} shapes over 110% of the source's count; "
                         f"{int(over.sum())} shapes flip more than 110% of its area"
                         + (f" (worst {source.names[int(np.argmax(fa - tfa))]} {fa.max() - tfa[int(np.argmax(fa - tfa))]:.0f} "
                            f"ppm over)" if over.any() else ""))
                cos, norm = against_truth(d, truth, rows)
                ok = np.isfinite(cos)
                kc, kr = np.nanargmin(cos), np.nanargmax(np.abs(np.log(norm)))
                line += (f"\n               against the truth: cosine median {np.median(cos[ok]):.3f}, worst "
                         f"{source.names[kc]} {cos[kc]:.3f}; norm ratio {np.nanmin(norm):.3f}-{np.nanmax(norm):.3f} "
                         f"(worst {source.names[kr]} {norm[kr]:.3f})")
            print(line)
            if label == "mvt":
                print(f"           mouth: {len(result.curtain)} triangles of a fused mouth cut; {mouth_figures(result.rig, source.names)}; "
                      f"torn in jawOpen {torn(result.rig, source.names)} triangles")
                print(f"           lids: closure in the blink {lid_closure(result.rig, source.names)} "
                      f"(the source's own: {lid_closure(source, source.names)})")
            if case == "multipart" and label == "mvt":
                print(multipart_figures(source, result))
    if "multipart" in names:
        print(command_run(source))


if __name__ == "__main__":
    main()
