"""``physrig jiggle``: the shaking belly of Dinghuang Ji's *Physical based Rigging* — a filled
body whose boundary is shaken."""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physrig import RigFormatError
from physrig.files import read_json
from pipeline._poses import view_pose
from pipeline._progress import progress_bar


@dataclass(frozen=True)
class JiggleConfig:
    """Options of ``physrig jiggle``.

    Attributes
    ----------
    output : Path
        The MP4 to write.
    mesh : Path or None
        A closed mesh (.obj, .glb or a rig) to fill; None for the built-in belly. An
        open surface gets a shell instead.
    density, stiffness, damping : float
        ρ (kg/m³), k (N/m) and c (N·s/m) of the spring mesh.
    layers : int
        Shell layers (around the core of a closed body).
    thickness : float or None
        Shell thickness, metres; None for the default (closed: a fifth of the centre's
        distance to the surface; open: 1 cm).
    boundary : Path or None
        JSON ``{"vertices": [...]}`` (surface vertex indices: each fixes its whole
        column of nodes) or ``{"nodes": [...]}``; default: the back (the quarter of the
        body's depth furthest from the camera) of a closed body, the inner layer of a shell.
    seconds, fps : float
        Clip length and frame rate; the shaking lasts the first half.
    amplitude, frequency : float
        The boundary's vertical shake, metres and Hz.
    substeps, iterations : int
        Integrator steps per frame, and the most local/global iterations a step (length
        springs; vector springs take one exact solve).
    springs : {"vector", "length"}
        Vector springs weighted as the finite elements of a uniform material (which resist
        turning inside out), or the paper's equal rest-length springs.
    show_nodes : bool
        Draw boundary nodes red and free nodes blue, as in the paper's figure.
    physics_file : Path or None
        A physics file (``physrig studio``): its density, stiffness and damping (where set)
        replace those above; its fixed and free vertices edit the boundary.
    """

    output: Path
    mesh: Path | None = None
    density: float = 1050.0
    stiffness: float = 200.0
    damping: float = 0.02
    layers: int = 2
    thickness: float | None = None
    boundary: Path | None = None
    seconds: float = 4.0
    fps: float = 30.0
    width: int = 640
    height: int = 480
    amplitude: float = 0.03
    frequency: float = 2.0
    substeps: int = 2
    iterations: int = 8
    show_nodes: bool = False
    springs: str = "vector"
    physics_file: Path | None = None


def load_surface(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Vertices (n, 3) and triangles (m, 3) of a mesh file (OBJ, GLB or rig), unused vertices dropped."""
    from rig import load_rig

    rig = load_rig(path)
    used = np.unique(rig.faces)
    return rig.neutral[used], np.searchsorted(used, rig.faces)


def read_boundary(path: Path, n_surface: int, n_nodes: int) -> np.ndarray:
    """Boundary node mask from a JSON file (see :class:`JiggleConfig`)."""
    form = '{"vertices": [...]} or {"nodes": [...]} (lists of integer indices)'
    spec = read_json(path, RigFormatError, "boundary file", form)
    mask = np.zeros(n_nodes, dtype=bool)
    if not isinstance(spec, dict) or not ({"vertices", "nodes"} & set(spec)):
        raise RigFormatError(f"boundary file {path}: expected {form}")
    for key, limit in (("vertices", n_surface), ("nodes", n_nodes)):
        given = spec.get(key, [])
        if not isinstance(given, list) or not all(isinstance(v, int) and not isinstance(v, bool) for v in given):
            raise RigFormatError(f"boundary file {path}: {key!r} must be a list of integer indices")
        ids = np.asarray(given, dtype=np.int64).ravel() if all(abs(v) < 2 ** 62 for v in given) else np.array([-1])
        if len(ids) and (ids.min() < 0 or ids.max() >= limit):
            raise RigFormatError(
                f"boundary file {path}: {key} must lie in [0, {limit}), found [{ids.min()}, {ids.max()}]"
            )
        if key == "vertices":
            ids = np.flatnonzero(np.isin(np.arange(n_nodes) % n_surface, ids))
        mask[ids] = True
    return mask


def run_jiggle(config: JiggleConfig) -> tuple[int, int]:
    """Simulate and render the shaking body; returns the number of frames written and how
    many times a tetrahedron was inside out in them (summed over the frames)."""
    import warnings
    from dataclasses import replace

    from render import FaceRenderer, Mp4Writer, RenderOptions, draw_nodes
    from rig import (SpringIntegrator, SpringState, belly, build_spring_model, extrude_shell, fem_weights,
                     fill_closed, is_closed, paint_boundary, tet_volumes)

    V, F = belly() if config.mesh is None else load_surface(config.mesh)
    settings = None
    if config.physics_file is not None:
        from rig import read_physics

        settings = read_physics(config.physics_file, len(V))
        config = replace(config, density=settings.density, stiffness=settings.stiffness or config.stiffness,
                         damping=config.damping if settings.damping is None else settings.damping)
    closed = is_closed(F)
    if closed:
        mesh = fill_closed(V, F, config.layers, config.thickness)
    else:
        mesh = extrude_shell(V, F, config.thickness or 0.01, config.layers)
    if config.boundary is not None:
        mask = read_boundary(config.boundary, mesh.n_surface, len(mesh.X))
    elif closed:  # the back, where the belly rests on the body, and the core's hub
        z = mesh.X[:, 2]
        mask = (z < z.min() + 0.25 * (z.max() - z.min())) | (mesh.layer < 0)
    else:
        mask = mesh.layer == mesh.layer.max()  # the shell's inner layer
    if settings is not None:
        paint_boundary(mesh, mask, settings.fixed, settings.free)
    model = build_spring_model(mesh, config.density, config.stiffness, config.damping, mask, kind=config.springs)
    if config.springs == "vector":  # at rest, the body's own pose: it is shaken, not turned
        model = replace(model, weight=fem_weights(mesh, model.springs))
    sim = SpringIntegrator(model, config.substeps, config.iterations)
    inverted = 0
    state = SpringState.at_rest(model)
    T = max(1, round(config.seconds * config.fps))
    dt = 1.0 / config.fps
    rest_boundary = model.X[model.boundary]

    def shake(t: float) -> np.ndarray:
        if t > 0.5 * config.seconds:
            return np.zeros(3)
        s = math.sin(2 * math.pi * config.frequency * t)
        return np.array([0.25 * config.amplitude * s, config.amplitude * s, 0.0])

    # Seen from the side and a little above, so the boundary (the back) shows as well.
    view = view_pose(yaw_deg=110.0, pitch_deg=20.0)
    options = RenderOptions(width=config.width, height=config.height)
    with Mp4Writer(config.output, config.fps, options.width, options.height) as writer, \
            FaceRenderer(V @ view[:3, :3].T, F, np.zeros(len(F), dtype=np.int64), ["skin"], options) as renderer, \
            progress_bar("jiggle", T) as advance:
        for f in range(T):
            if f:
                sim.step(state, state, dt, targets=rest_boundary + shake(f * dt),
                         targets_from=rest_boundary + shake((f - 1) * dt))
            inverted += int((tet_volumes(state.x, mesh.T) < 0).sum())
            surface = state.x[: mesh.n_surface]
            frame = renderer.render(surface, view)
            color = frame.color
            if config.show_nodes:
                color = draw_nodes(color.copy(), frame.depth, renderer.camera, surface @ view[:3, :3].T,
                                   model.boundary[: mesh.n_surface])
            writer.write(color)
            advance()
    if inverted:
        warnings.warn(f"tetrahedra were inside out {inverted} times over the {T} frames"
                      + (" (length springs do not resist it: try --springs vector)" if config.springs == "length" else ""),
                      stacklevel=2)
    return T, inverted
