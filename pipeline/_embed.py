"""The landmark embedding: where each of the tracker's 478 landmarks lies on a rig.

Found automatically (DESIGN.md, "Subspace fit"): the rig's neutral is rendered from
several views with physrig's renderer, the tracker runs on each render, every landmark
is back-projected through the depth buffer into rig space, the views are combined by
their median, and each combined point is snapped to the closest point of the surface.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np

from physrig import NoFaceError, RigFormatError
from pipeline._poses import view_pose

#: (yaw, pitch) of the views, degrees: near-frontal, where the landmark model is sharpest.
VIEWS = ((0.0, 0.0), (12.0, 0.0), (-12.0, 0.0), (0.0, 8.0), (0.0, -8.0), (20.0, 0.0), (-20.0, 0.0))


def face_oval() -> np.ndarray:
    """Indices of the tracker's face-contour landmarks (they slide along the silhouette)."""
    text = resources.files("rig").joinpath("data/face_oval.json").read_text()
    return np.asarray(json.loads(text)["landmarks"], dtype=np.int64)


@dataclass(frozen=True)
class EmbeddingReport:
    """How the embedding was found: views used, and the spread of each landmark's estimates (metres)."""

    views: int
    spread: np.ndarray


def build_embedding(rig, views=VIEWS, model_dir: Path | None = None, size=(640, 480)):
    """The landmark embedding of ``rig`` (a :class:`rig.LandmarkEmbedding`) and a report.

    Raises
    ------
    NoFaceError
        If the tracker finds the face in fewer than two of the views (the rig does not
        look enough like a face, or faces away from +Z).
    """
    from physrig._paths import face_model_dir
    from render import FaceRenderer, RenderOptions
    from rig import LandmarkEmbedding
    from rig._closest import closest_points
    from tracking import FaceDetector, LandmarkModel

    model_dir = Path(model_dir or face_model_dir())
    detector = FaceDetector(model_dir / "face_detector.onnx")
    landmarks = LandmarkModel(model_dir / "face_landmarks_detector.onnx")
    estimates = []
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(*size)) as renderer:
        for yaw, pitch in views:
            pose = view_pose(yaw, pitch)
            frame = renderer.render(rig.neutral, pose)
            faces = detector.detect(frame.color)
            if not faces:
                continue
            result = landmarks.run(frame.color, max(faces, key=lambda d: d.area).roi())
            for _ in range(2):  # refine from its own landmarks, as the tracker does
                result = landmarks.run(frame.color, result.next_roi())
            if result.presence < 0.5:
                continue
            px = np.clip(np.round(result.points - 0.5).astype(int), 0, [size[0] - 1, size[1] - 1])
            d = frame.depth[px[:, 1], px[:, 0]].astype(np.float64)
            world = renderer.camera.unproject(result.points, np.where(d > 0, d, np.nan))
            inv = np.linalg.inv(pose)
            estimates.append(world @ inv[:3, :3].T + inv[:3, 3])
    if len(estimates) < 2:
        raise NoFaceError(
            f"the tracker found the rig's face in {len(estimates)} of {len(views)} renders; an embedding needs a "
            "rig that looks like a face and faces +Z (Y up); give the landmarks in a JSON file instead"
        )
    stack = np.stack(estimates)  # (views, 478, 3), NaN where the landmark fell off the surface
    combined = np.nanmedian(stack, axis=0)
    missing = ~np.isfinite(combined).all(axis=1)
    spread = np.nanmedian(np.linalg.norm(stack - combined, axis=2), axis=0)
    tri, bary = closest_points(rig.neutral, rig.faces, np.where(missing[:, None], 0.0, combined))
    mask = ~missing
    contour = np.zeros(len(mask), dtype=bool)
    contour[face_oval()] = True
    return LandmarkEmbedding(tri, bary, mask, contour), EmbeddingReport(len(estimates), spread)


def apply_overrides(embedding, rig, path: Path):
    """Entries of a JSON file ``{"landmarks": {"id": {"vertex": v} | {"triangle": t, "bary": [..]}}}``
    replace the automatic ones."""
    from rig import LandmarkEmbedding

    try:
        spec = json.loads(Path(path).read_text())["landmarks"]
    except (OSError, ValueError, KeyError, TypeError) as exc:
        raise RigFormatError(f"cannot read landmark overrides {path}: {exc}; expected {{\"landmarks\": {{...}}}}") from None
    tri, bary, mask = embedding.triangle.copy(), embedding.bary.copy(), embedding.mask.copy()
    for key, entry in spec.items():
        i = int(key)
        if not 0 <= i < len(tri):
            raise RigFormatError(f"{path}: landmark {i} out of range [0, {len(tri)})")
        if "vertex" in entry:
            v = int(entry["vertex"])
            t = int(np.flatnonzero((rig.faces == v).any(axis=1))[0])
            tri[i], bary[i] = t, (rig.faces[t] == v).astype(float)
        else:
            tri[i], bary[i] = int(entry["triangle"]), np.asarray(entry["bary"], dtype=float)
        mask[i] = True
    return LandmarkEmbedding(tri, bary, mask, embedding.contour)
