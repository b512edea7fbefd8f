"""The landmark embedding: where each of the tracker's 478 landmarks lies on a rig.

Found automatically (docs/design.md, "The landmark embedding"): the rig's neutral is rendered from
several views with physrig's renderer, the tracker runs on each render, every landmark
is back-projected through the depth buffer into rig space, the views are combined by
their median, and each combined point is snapped to the closest point of the surface.
"""

from __future__ import annotations

import json
import warnings
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from physrig import NoFaceError, PhysrigError, RigFormatError
from physrig.files import interpret, read_json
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


#: The camera directions (yaw, pitch in degrees, rig space) on which the tracker's sliding
#: is measured: the synthetic performances' range (±30°, ±20°) and a margin.
GRID_YAW = (-40.0, -20.0, 0.0, 20.0, 40.0)
GRID_PITCH = (-30.0, -15.0, 0.0, 15.0, 30.0)


def build_embedding(rig, views=VIEWS, model_dir: Path | None = None, size=(640, 480), responses: bool = True):
    """The landmark embedding of ``rig`` (a :class:`rig.LandmarkEmbedding`) and a report.

    ``responses``: also measure how the tracker's landmarks slide with the view (renders
    of the neutral from the GRID_YAW x GRID_PITCH directions) and move with each
    blendshape (renders of each at weight 1 from the MOTION_VIEWS, triangulated): the
    embedding's ``view_offsets`` and ``motion``; and how the blendshape network reads the
    neutral from each direction (``view_scores``) and each shape (the frontal renders):
    ``score_response``. For the offsets, each tracked landmark is lifted onto its camera
    ray at the depth of its surface point; they are the lifted points less the surface
    points, rig space.

    Raises
    ------
    NoFaceError
        If the tracker finds the face in fewer than two of the views (the rig does not
        look enough like a face, or faces away from +Z).
    """
    from physrig.paths import face_model_dir
    from render import FaceRenderer, RenderOptions
    from rig import LandmarkEmbedding, inner_lips_on_their_lips
    from tracking import FaceDetector, LandmarkModel
    from tracking import BlendshapeModel

    model_dir = Path(model_dir or face_model_dir())
    detector = FaceDetector(model_dir / "face_detector.onnx")
    model = LandmarkModel(model_dir / "face_landmarks_detector.onnx")
    network = BlendshapeModel(model_dir / "face_blendshapes.onnx") if responses else None

    def track(frame):
        faces = detector.detect(frame.color)
        if not faces:
            return None
        result = model.refined(frame.color, max(faces, key=lambda d: d.area).roi())
        return result.points if result.presence >= 0.5 else None

    estimates = []
    with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, RenderOptions(*size)) as renderer:
        for yaw, pitch in views:
            pose = view_pose(yaw, pitch)
            frame = renderer.render(rig.neutral, pose)
            points = track(frame)
            if points is None:
                continue
            px = np.clip(np.round(points - 0.5).astype(int), 0, [size[0] - 1, size[1] - 1])
            d = frame.depth[px[:, 1], px[:, 0]].astype(np.float64)
            world = renderer.camera.unproject(points, np.where(d > 0, d, np.nan))
            inv = np.linalg.inv(pose)
            estimates.append(world @ inv[:3, :3].T + inv[:3, 3])
        if len(estimates) < 2:
            raise NoFaceError(
                f"the tracker found the rig's face in {len(estimates)} of {len(views)} renders; an embedding needs a "
                "rig that looks like a face and faces +Z (Y up); give the landmarks in a JSON file instead"
            )
        stack = np.stack(estimates)  # (views, 478, 3), NaN where the landmark fell off the surface
        with warnings.catch_warnings():
            # A landmark in an eye or mouth hole is NaN in every view: it is marked missing below.
            warnings.simplefilter("ignore", RuntimeWarning)
            combined = np.nanmedian(stack, axis=0)
            spread = np.nanmedian(np.linalg.norm(stack - combined, axis=2), axis=0)
        missing = ~np.isfinite(combined).all(axis=1)
        tri, bary = _snap(rig, np.where(missing[:, None], 0.0, combined))
        mask = ~missing
        contour = np.zeros(len(mask), dtype=bool)
        contour[face_oval()] = True
        # The inner lips' landmarks lie where closed lips touch, so the nearest surface may be
        # the other lip's: a lower rim's landmark on the upper lip stays there under jawOpen.
        embedding = inner_lips_on_their_lips(rig.neutral, rig.faces, rig.face_indices_of_part(rig.skin_part),
                                             LandmarkEmbedding(tri, bary, mask, contour))
    if responses:
        # Measured on the character as animate draws it (its shading, framing and paint,
        # which the snapped landmarks place): the look the tracker and the network read
        # in the output, where the learned prior's reading of each shape has to hold.
        from pipeline._look import render_options
        from rig import face_paint

        paint = face_paint(replace(rig, embedding=embedding))
        with FaceRenderer(rig.neutral, rig.faces, rig.face_part, rig.part_names, render_options(*size),
                          depth=False, paint=paint) as renderer:
            embedding = _measure_responses(embedding, rig, renderer, track, network)
    return embedding, EmbeddingReport(len(estimates), spread)


#: The tracker's face-mesh landmarks come first; the irises' (their centres and rims) after.
MESH_LANDMARKS = 468


def _snap(rig, points: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The closest surface point (triangle, barycentrics) to each landmark estimate: the
    face mesh's on the skin part, the irises' on the eye parts where the rig has them. Left
    free, an upper lid's landmarks snap to the eyeball they sit in front of, where eyeBlink
    does not move them."""
    from rig import closest_points, part_role

    eyes = [k for k, name in enumerate(rig.part_names) if part_role(name) == "eye"]
    groups = ((np.arange(min(MESH_LANDMARKS, len(points))), [rig.part_names.index(rig.skin_part)]),
              (np.arange(MESH_LANDMARKS, len(points)), eyes or list(range(len(rig.part_names)))))
    tri, bary = np.zeros(len(points), dtype=np.int64), np.zeros((len(points), 3))
    for ids, parts in groups:
        if len(ids):
            faces = np.flatnonzero(np.isin(rig.face_part, parts))
            t, bary[ids] = closest_points(rig.neutral, rig.faces[faces], points[ids])
            tri[ids] = faces[t]
    return tri, bary


def _lift(renderer, pose: np.ndarray, surface: np.ndarray, tracked: np.ndarray) -> np.ndarray:
    """Rig-space points of the ``tracked`` pixels (L, 2), each on its camera ray at the
    depth of its ``surface`` point (L, 3, rig space), for a render at world-from-rig ``pose``."""
    camera = renderer.camera
    _, depth = camera.project(surface @ pose[:3, :3].T + pose[:3, 3])
    world = camera.unproject(tracked, depth)
    return (world - pose[:3, 3]) @ pose[:3, :3]


def _measure_responses(embedding, rig, renderer, track, network=None):
    """``embedding`` with the tracker's view offsets and motion measured on renders (see
    :func:`build_embedding`), and (given the blendshape ``network``) its reading of the
    neutral and of each shape at weight 1; whatever the tracker misses is left to the surface."""
    from tracking import scores_for

    base = embedding.points(rig.neutral, rig.faces)
    keep = embedding.mask[:, None]
    K = len(rig.deltas)

    def read(points, k=slice(None)):
        if network is None or points is None:
            return np.nan
        return scores_for(rig.names, network.run(points))[k]

    table = np.full((len(GRID_YAW), len(GRID_PITCH)) + base.shape, np.nan)
    view_scores = np.full((len(GRID_YAW), len(GRID_PITCH), K), np.nan)
    resting = {}  # the tracked neutral (L, 2) from each of MOTION_VIEWS
    for i, yaw in enumerate(GRID_YAW):
        for j, pitch in enumerate(GRID_PITCH):
            pose = view_pose(-yaw, pitch)  # turns the rig so that the camera sees it from (yaw, pitch)
            points = track(renderer.render(rig.neutral, pose))
            if points is not None:
                table[i, j] = np.where(keep, _lift(renderer, pose, base, points) - base, 0.0)
                view_scores[i, j] = read(points)
                if (yaw, pitch) in MOTION_VIEWS:
                    resting[yaw, pitch] = points
    seen = np.isfinite(table[:, :, 0, 0])
    front = GRID_YAW.index(0.0), GRID_PITCH.index(0.0)
    if not seen[front]:
        return embedding  # not even frontal: nothing to measure against
    cells = np.argwhere(seen)
    for i, j in np.argwhere(~seen):  # directions the tracker missed take the nearest measured one
        ni, nj = cells[np.argmin(np.abs(cells - (i, j)).sum(axis=1))]
        table[i, j], view_scores[i, j] = table[ni, nj], view_scores[ni, nj]
    motion = embedding.surface_motion(rig.deltas, rig.faces)
    response = np.full((2, K), np.nan)  # the network's score of each shape: at rest, at weight 1
    response[0] = view_scores[front]
    views = [(view, view_pose(-view[0], view[1])) for view in MOTION_VIEWS if view in resting]
    # Each landmark's pixels per metre of rig-space motion, in each view (L, 2, 3).
    jacobians = [_projection_jacobian(renderer.camera, pose, base) for _, pose in views]
    for k in range(K):
        V = rig.evaluate(np.eye(K)[k])
        tracked = []
        for (view, pose), J in zip(views, jacobians):
            points = track(renderer.render(V, pose))
            if view == (0.0, 0.0):
                response[1, k] = read(points, k)
            if points is not None:
                tracked.append((J, points - resting[view]))
        if tracked:
            motion[:, :, k] = np.where(keep, _triangulate(tracked, motion[:, :, k]), motion[:, :, k])
    return replace(embedding, view_yaw=np.array(GRID_YAW), view_pitch=np.array(GRID_PITCH),
                   view_offsets=table, motion=motion, score_response=None if network is None else response,
                   view_scores=None if network is None else view_scores)


#: The views (yaw, pitch in degrees, of GRID_YAW x GRID_PITCH) from which the tracker's
#: motion under each shape is measured: the frontal one gives it across the image, the
#: turned ones its depth.
MOTION_VIEWS = ((0.0, 0.0), (20.0, 0.0), (-20.0, 0.0), (0.0, 15.0), (0.0, -15.0))


def _projection_jacobian(camera, pose: np.ndarray, points: np.ndarray, step: float = 1e-4) -> np.ndarray:
    """d(pixel)/d(rig point) (L, 2, 3) of rig ``points`` (L, 3) seen by ``camera`` (a
    :class:`render.Camera`) with the rig at world-from-rig ``pose``."""
    def pixels(P):
        return camera.project(P @ pose[:3, :3].T + pose[:3, 3])[0]

    u = pixels(points)
    return np.stack([(pixels(points + step * e) - u) / step for e in np.eye(3)], axis=2)


def _triangulate(views, surface: np.ndarray) -> np.ndarray:
    """The rig-space motion (L, 3) that best explains the tracked pixel motions: ``views`` a
    list of (jacobian (L, 2, 3), pixel motion (L, 2)), one per view. Held lightly to the
    ``surface``'s motion (L, 3) along what the views leave undetermined (from one view,
    mostly the depth)."""
    A = sum(np.einsum("lij,lik->ljk", J, J) for J, _ in views)
    b = sum(np.einsum("lij,li->lj", J, du) for J, du in views)
    hold = 1e-4 * np.trace(A, axis1=1, axis2=2)[:, None, None] * np.eye(3)
    return np.linalg.solve(A + hold, (b + (hold @ surface[:, :, None])[:, :, 0])[:, :, None])[:, :, 0]


#: Bumped when build_embedding's recipe changes, so cached embeddings are rebuilt.
EMBEDDING_RECIPE = 10


def cached_embedding(rig, directory: Path):
    """``build_embedding(rig)``'s embedding, kept in ``directory`` as
    ``embedding-<key>.npz``; the key hashes the rig's mesh and blendshapes, the face
    models' manifest and the recipe, so a changed rig or model is embedded anew. A damaged entry is
    rebuilt; an entry is written whole or not at all."""
    import hashlib
    import zipfile

    from physrig.io import atomic_output
    from physrig.paths import face_models_fingerprint
    from rig import LandmarkEmbedding

    models = face_models_fingerprint()
    if not models:  # (without the models, build_embedding says what is missing)
        return build_embedding(rig)[0]
    h = hashlib.sha256(f"embedding {EMBEDDING_RECIPE}".encode())
    for array in (rig.neutral, rig.faces, rig.deltas, rig.face_part):
        h.update(np.ascontiguousarray(array).tobytes())
    h.update(json.dumps([list(rig.names), list(rig.part_names), models]).encode())
    path = Path(directory) / f"embedding-{h.hexdigest()[:24]}.npz"
    if path.is_file():
        try:
            with np.load(path, allow_pickle=False) as z:
                hit = LandmarkEmbedding.from_arrays(z)  # checks its arrays' shapes
            if hit is not None:
                return hit
        except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile):
            pass  # damaged: built again below
    embedding = build_embedding(rig)[0]
    try:
        with atomic_output(path, "embedding cache") as tmp, open(tmp, "wb") as fh:
            np.savez_compressed(fh, **embedding.arrays())
    except (OSError, PhysrigError) as exc:  # a cache: the run goes on without keeping it
        warnings.warn(f"the landmark embedding could not be kept in {directory} ({exc}); it is built again next time",
                      stacklevel=2)
    return embedding


def apply_overrides(embedding, rig, path: Path):
    """Entries of a JSON file ``{"landmarks": {"id": {"vertex": v} | {"triangle": t, "bary": [..]}}}``
    replace the automatic ones (each then follows its surface point: what the tracker was
    measured to do holds for the automatic point only)."""
    form = '{"landmarks": {"id": {"vertex": v} or {"triangle": t, "bary": [a, b, c]}, ...}}'
    data = read_json(path, RigFormatError, "landmark overrides", form)
    tri, bary, mask = embedding.triangle.copy(), embedding.bary.copy(), embedding.mask.copy()

    def read():
        spec = data["landmarks"]
        for key, entry in spec.items():
            i = int(key)
            if not 0 <= i < len(tri):
                raise RigFormatError(f"{path}: landmark {i} out of range [0, {len(tri)})")
            if "vertex" in entry:
                v = int(entry["vertex"])
                on = np.flatnonzero((rig.faces == v).any(axis=1))
                if not len(on):
                    raise RigFormatError(f"{path}: landmark {i}'s vertex {v} is on no triangle of the rig")
                tri[i], bary[i] = int(on[0]), (rig.faces[on[0]] == v).astype(float)
            else:
                t, b = int(entry["triangle"]), np.asarray(entry["bary"], dtype=float)
                if not 0 <= t < len(rig.faces) or b.shape != (3,) or not np.isfinite(b).all():
                    raise RigFormatError(f"{path}: landmark {i} needs a triangle in [0, {len(rig.faces)}) and 3 "
                                         "finite barycentric coordinates")
                tri[i], bary[i] = t, b
            mask[i] = True
        return spec

    spec = interpret(RigFormatError, f"cannot read landmark overrides {path}", form, read)
    placed = [int(k) for k in spec]
    return replace(embedding, triangle=tri, bary=bary, mask=mask).follow_surface(placed, rig)


def ensure_embedding(rig):
    """``rig`` with a landmark embedding: its own, or one built from renders and tracking
    (a few seconds) and kept by content in ``$PHYSRIG_HOME/embeddings``."""
    if rig.embedding is not None:
        return rig
    from physrig.paths import cache_home

    return replace(rig, embedding=cached_embedding(rig, cache_home() / "embeddings"))


def default_embedded_rig():
    """The default head with its landmark embedding (built once and kept, as
    :func:`ensure_embedding` keeps it)."""
    from pipeline._assets import default_rig_path
    from rig import load_rig

    return ensure_embedding(load_rig(default_rig_path()))


@dataclass(frozen=True)
class EmbedConfig:
    """Options of ``physrig embed``.

    Attributes
    ----------
    output : Path
        The rig file to write (.npz keeps everything measured; .glb the surface points only).
    rig : Path or None
        The rig to embed; None: the default head.
    override : Path or None
        A JSON file of landmarks placed by hand (:func:`apply_overrides`).
    """

    output: Path = Path("out/rig_embedded.npz")
    rig: Path | None = None
    override: Path | None = None


def run_embed(config: EmbedConfig):
    """Build the embedding of the rig and write the rig with it; returns the rig (with its
    embedding) and the :class:`EmbeddingReport`."""
    from pipeline._assets import default_rig_path
    from rig import check_rig_output, load_rig, save_rig

    check_rig_output(config.output)
    rig = load_rig(config.rig if config.rig is not None else default_rig_path())
    embedding, report = build_embedding(rig)
    if config.override is not None:
        embedding = apply_overrides(embedding, rig, config.override)
    rig = replace(rig, embedding=embedding)
    save_rig(config.output, rig)
    return rig, report
