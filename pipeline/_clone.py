"""``physrig clone``: give a character mesh the default rig's 52 expressions.

The target is brought into the rig's conventions (metres, +Y up, facing +Z) with
``--scale``/``--up``/``--forward``, checked for size and orientation, matched to the source
by correspondences (a JSON file, or automatically: the tracker's stable landmarks found
on renders of both neutrals), and cloned (:func:`rig.clone_rig`).
"""

from __future__ import annotations

import json
from dataclasses import dataclass, replace
from importlib import resources
from pathlib import Path

import numpy as np

from physrig import CorrespondenceError, InputNotFoundError, MeshFormatError, NoFaceError
from physrig.files import interpret, read_json

AXES = ("+x", "-x", "+y", "-y", "+z", "-z")

#: A head or face in metres is this tall/wide, give or take.
_HEAD_SIZE = (0.06, 0.8)


@dataclass(frozen=True)
class CloneConfig:
    """Options of ``physrig clone``.

    Attributes
    ----------
    target : Path
        The character: ``.obj``, ``.glb`` or a rig ``.npz``.
    output : Path
        The cloned rig: ``.glb`` (morph targets, for any tool) or ``.npz``.
    rig : Path or None
        The source rig (default: the built-in head).
    correspondences : Path or None
        JSON point pairs; None finds them automatically.
    preview : Path or None
        An MP4 of source and clone side by side through the expressions.
    method, frames, kernel : str
        See :class:`rig.CloneOptions`.
    scale : float
        Multiplies the target's coordinates (0.01 for a model in centimetres).
    up, forward : str
        The target's up axis and the direction its face looks, in its own file's axes.
    max_distance : float
        Target vertices farther than this from the warped source (metres) get no motion of their own.
    fade : float
        The distance along the surface over which motion fades to zero into them (metres).
    open_mouth : bool
        Cut a fused mouth open along its lips (see :class:`rig.CloneOptions`).
    """

    target: Path
    output: Path
    rig: Path | None = None
    correspondences: Path | None = None
    preview: Path | None = None
    method: str = "mvt"
    frames: str = "principal"
    kernel: str = "thin_plate_spline"
    scale: float = 1.0
    up: str = "+y"
    forward: str = "+z"
    max_distance: float = 0.015
    fade: float = 0.03
    open_mouth: bool = True


def stable_landmarks() -> np.ndarray:
    """Indices of the tracker landmarks used as automatic correspondences."""
    text = resources.files("pipeline").joinpath("data/stable_landmarks.json").read_text()
    return np.asarray(json.loads(text)["landmarks"], dtype=np.int64)


def axis_rotation(up: str, forward: str) -> np.ndarray:
    """The rotation (3, 3) taking a file's ``up`` axis to +Y and ``forward`` axis to +Z."""
    for name, value in (("--up", up), ("--forward", forward)):
        if value not in AXES:
            raise MeshFormatError(f"{name} must be one of {', '.join(AXES)}, found {value!r}")
    vec = {a: np.eye(3)[ord(a[1]) - ord("x")] * (1 if a[0] == "+" else -1) for a in AXES}
    u, f = vec[up], vec[forward]
    if abs(u @ f) > 0:
        raise MeshFormatError(f"--up {up} and --forward {forward} must be different axes")
    return np.stack([np.cross(u, f), u, f])  # rows: the file axes that become x, y, z


def load_target(path: Path, scale: float = 1.0, up: str = "+y", forward: str = "+z"):
    """The character as a :class:`rig.Rig` (its own shapes, if any, are kept until replaced),
    in metres, +Y up, facing +Z."""
    from rig import load_rig

    if not scale > 0:
        raise MeshFormatError(f"--scale must be positive, found {scale}")
    target = load_rig(path)
    R = axis_rotation(up, forward)
    return replace(target, neutral=target.neutral @ R.T * scale, deltas=target.deltas @ R.T * scale,
                   embedding=None)


def check_target(target, path: Path) -> None:
    """Refuse a target whose size or facing direction says it is in other units or axes."""
    used = np.unique(target.faces)
    extent = float(np.ptp(target.neutral[used], axis=0).max())
    lo, hi = _HEAD_SIZE
    if not lo <= extent <= hi:
        suggestion = 10.0 ** np.round(np.log10(0.25 / extent)) if extent > 0 else 1.0
        raise MeshFormatError(
            f"{path} is {extent:.4g} units across; a head in metres is {lo}-{hi} m. If it is in other units, "
            f"pass --scale (for example --scale {suggestion:g})"
        )
    # An open surface (a face mask) faces where its area-weighted normal points.
    cross = np.cross(*(target.neutral[target.faces[:, k]] - target.neutral[target.faces[:, 0]] for k in (1, 2)))
    total = np.linalg.norm(cross, axis=1).sum()
    mean = cross.sum(axis=0)
    if total > 0 and np.linalg.norm(mean) > 0.3 * total:
        direction = mean / np.linalg.norm(mean)
        if direction[2] < np.cos(np.radians(60)):
            axis = AXES[2 * int(np.argmax(np.abs(direction))) + (direction[np.argmax(np.abs(direction))] < 0)]
            raise MeshFormatError(
                f"{path} faces {axis} (its surface's mean normal), not +Z; pass --forward={axis} "
                "(and --up= the axis that points to the top of the head)"
            )


def _point(entry, rig, side: str, index: int, transform) -> np.ndarray:
    if isinstance(entry, int) and not isinstance(entry, bool):
        if not 0 <= entry < rig.n_vertices:
            raise CorrespondenceError(f"pair {index}: {side} vertex {entry} out of range [0, {rig.n_vertices})")
        if not (rig.faces == entry).any():
            raise CorrespondenceError(f"pair {index}: {side} vertex {entry} is on no triangle (degenerate geometry)")
        return rig.neutral[entry]
    point = np.asarray(entry, dtype=np.float64)
    if point.shape != (3,) or not (np.abs(point) < 1e6).all():
        raise CorrespondenceError(f"pair {index}: {side} must be a vertex index or [x, y, z] (finite, under "
                                  f"10^6), found {entry!r}")
    return transform(point)


def read_correspondences(path: Path, source, target, scale: float = 1.0, up: str = "+y", forward: str = "+z"):
    """Point pairs from ``{"pairs": [{"source": vertex | [x, y, z], "target": vertex | [x, y, z]}, ...]}``.

    Target points given as coordinates are in the target file's units and axes (converted
    like the mesh); source points in the source rig's (metres).

    Returns
    -------
    source_points, target_points : ndarray, float64, (m, 3)
    """
    form = '{"pairs": [{"source": vertex or [x, y, z], "target": vertex or [x, y, z]}, ...]}'
    try:
        data = read_json(path, CorrespondenceError, "correspondence file", form)
    except InputNotFoundError:
        raise CorrespondenceError(f"correspondence file not found: {path}") from None

    def read():
        pairs = data["pairs"]
        if not isinstance(pairs, list):
            raise TypeError("'pairs' is not a list")
        R = axis_rotation(up, forward)
        S, T = [], []
        for i, pair in enumerate(pairs):
            if not isinstance(pair, dict) or "source" not in pair or "target" not in pair:
                raise CorrespondenceError(f"{path}: pair {i} needs a 'source' and a 'target'")
            S.append(_point(pair["source"], source, "source", i, lambda p: p))
            T.append(_point(pair["target"], target, "target", i, lambda p: R @ p * scale))
        return S, T

    S, T = interpret(CorrespondenceError, f"cannot read correspondences {path}", form, read)
    return np.asarray(S).reshape(-1, 3), np.asarray(T).reshape(-1, 3)


def auto_correspondences(source, target, max_spread: float = 0.004):
    """Correspondences from the tracker: the stable landmarks on the source's embedding and
    on the target's, found by rendering the target's neutral and tracking it.

    Returns
    -------
    source_points, target_points : ndarray, float64, (m, 3)
    ids : ndarray, int64, (m,)
        The landmarks used.
    landmarks : rig.LandmarkEmbedding
        The tracker's landmarks on the target (its surface points; what the blinks are
        closed by, :func:`rig.close_lids`).
    """
    from pipeline._embed import build_embedding
    from pipeline import ensure_embedding

    source = ensure_embedding(source)
    embedding, report = build_embedding(target, responses=False)  # the surface points are all it needs
    ids = stable_landmarks()
    good = source.embedding.mask[ids] & embedding.mask[ids] & (np.nan_to_num(report.spread[ids], nan=np.inf) <= max_spread)
    ids = ids[good]
    src = source.embedding.points(source.neutral, source.faces)[ids]
    tgt = embedding.points(target.neutral, target.faces)[ids]
    return src, tgt, ids, embedding


def check_alignment(result, path: Path) -> None:
    """Refuse a clone whose warp says the target was in other units or turned."""
    A = result.affine[:, :3]
    U, s, Vt = np.linalg.svd(A)
    scale = float(np.cbrt(np.prod(s)))
    if not 0.2 <= scale <= 5.0:
        raise MeshFormatError(
            f"the correspondences map the rig to {path} with a scale of {scale:.3g}: the target seems to be in "
            f"other units; pass --scale {10.0 ** np.round(np.log10(1.0 / scale)):g}"
        )
    R = U @ Vt
    if np.linalg.det(R) < 0:
        raise CorrespondenceError("the correspondences mirror the face (left and right swapped); check the pairs")
    angle = float(np.degrees(np.arccos(np.clip((np.trace(R) - 1) / 2, -1, 1))))
    if angle > 45:
        raise MeshFormatError(
            f"{path} is turned {angle:.0f} degrees from the rig (+Y up, facing +Z); pass --up and --forward "
            "with the target's axes (a Z-up export: --up=+z --forward=-y)"
        )


def run_clone(config: CloneConfig, say=lambda line: None):
    """Clone, write the rig (and the preview); returns the :class:`rig.CloneResult` and the
    number of correspondences used. ``say`` gets a line as each stage starts."""
    from physrig.io import check_writable
    from pipeline._assets import default_rig_path
    from pipeline import ensure_embedding
    from rig import CloneOptions, check_rig_output, clone_rig, load_rig, save_rig

    check_rig_output(config.output)
    if config.preview is not None:
        check_writable(config.preview, "preview")
    options = CloneOptions(method=config.method, frames=config.frames, kernel=config.kernel,
                           max_distance=config.max_distance, fade=config.fade, open_mouth=config.open_mouth)
    source = ensure_embedding(load_rig(config.rig if config.rig is not None else default_rig_path()))
    target = load_target(config.target, config.scale, config.up, config.forward)
    check_target(target, config.target)
    parts = ", ".join(target.part_names)
    say(f"{config.target}: {target.n_vertices} vertices in {len(target.part_names)} part(s) ({parts})")
    if config.correspondences is not None:
        src, tgt = read_correspondences(config.correspondences, source, target, config.scale, config.up, config.forward)
        landmarks = None
    else:
        say("correspondences: tracking the face on renders of the target")
        try:
            src, tgt, _, landmarks = auto_correspondences(source, target)
        except NoFaceError as exc:
            raise NoFaceError(
                f"{exc}. If {config.target} is a face, check its axes (--up, --forward) and units (--scale), "
                "or give correspondences (--correspondences)"
            ) from None
        if len(src) < 4:
            raise CorrespondenceError(
                f"only {len(src)} stable landmarks were found on {config.target}; give the pairs in a JSON file "
                "(--correspondences)"
            )
    say(f"cloning {len(source.names)} shapes by {config.method} from {len(src)} correspondences")
    result = clone_rig(source, target, src, tgt, options, landmarks)
    check_alignment(result, config.target)
    save_rig(config.output, result.rig)
    if config.preview is not None:
        say(f"rendering the preview {config.preview}")
        from pipeline._preview import PreviewConfig, run_preview

        run_preview(PreviewConfig(output=config.preview), rigs=[source, result.rig])
    return result, len(src)
