"""The offscreen face renderer: a deforming rig mesh on pyrender, lit and framed.

The scene is built once: one primitive per rig part (skin, eyes, teeth, tongue) with
its material, three-point lighting and a camera framed on the head. Each frame only
rewrites the vertex buffers (positions and smooth normals) and the head's pose.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from physrig import GLPlatformError, UsageError
from render import _gl
from render._trim import clip_below, neck_cut

@dataclass(frozen=True)
class RenderOptions:
    """How frames are rendered.

    Attributes
    ----------
    width, height : int
        Frame size in pixels.
    samples : int
        MSAA samples (EGL only; 0 = no anti-aliasing, the fastest).
    shading : {"pbr", "fast"}
        "pbr": pyrender's metallic-roughness shader (the look the landmark embedding's
        surface points and the clone's correspondences are found with); "fast":
        physrig's Lambert + Blinn-Phong approximation of it, lit per vertex on rough parts
        (skin, tongue) and per pixel on glossy ones (eyes, teeth): about a third of the time
        of a face frame on llvmpipe (``physrig animate``'s render, the synthetic videos'
        and the embedding's measured responses).
    yfov_deg : float
        Vertical field of view of the camera, degrees.
    margin : float
        How much larger than the head the framed view is (1 = touching the edges).
    background : tuple of float
        Background colour, RGB in [0, 1].
    trim_neck : bool
        Cut a head that ends in a ragged neck boundary along a straight line just above it
        (:mod:`render._trim`), for display; the camera frames the trimmed head.
    """

    width: int = 640
    height: int = 480
    samples: int = 0
    shading: str = "pbr"
    yfov_deg: float = 25.0
    margin: float = 1.25
    background: tuple[float, float, float] = (0.16, 0.17, 0.20)
    trim_neck: bool = False

    def __post_init__(self) -> None:
        if self.width < 16 or self.height < 16 or self.width > 8192 or self.height > 8192:
            raise UsageError(f"frame size must be between 16 and 8192 pixels a side, found {self.width}x{self.height}")
        if self.samples not in (0, 2, 4, 8):
            raise UsageError(f"samples must be 0, 2, 4 or 8, found {self.samples}")
        if self.shading not in ("pbr", "fast"):
            raise UsageError(f"shading must be 'pbr' or 'fast', found {self.shading!r}")


@dataclass(frozen=True)
class Camera:
    """A pinhole camera (OpenGL convention: it looks down its own -Z, +Y up).

    Attributes
    ----------
    yfov : float
        Vertical field of view, radians.
    width, height : int
        Image size, pixels.
    pose : ndarray, float64, (4, 4)
        Camera-to-world transform, world in metres.
    """

    yfov: float
    width: int
    height: int
    pose: np.ndarray = field(repr=False)

    @property
    def focal_px(self) -> float:
        """Focal length in pixels (square pixels, principal point at the centre)."""
        return 0.5 * self.height / math.tan(0.5 * self.yfov)

    def intrinsics(self) -> np.ndarray:
        """``K`` (3, 3) mapping camera-space (x right, y down, z forward) to pixels."""
        f = self.focal_px
        return np.array([[f, 0.0, 0.5 * self.width], [0.0, f, 0.5 * self.height], [0.0, 0.0, 1.0]])

    def project(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Project world points to pixels.

        Parameters
        ----------
        X : ndarray, (n, 3)
            World positions, metres.

        Returns
        -------
        uv : ndarray, float64, (n, 2)
            Pixel coordinates (x right, y down; pixel centres at integers + 0.5).
        depth : ndarray, float64, (n,)
            Distance in front of the camera along its axis, metres.
        """
        world_to_cam = np.linalg.inv(self.pose)
        Xc = X @ world_to_cam[:3, :3].T + world_to_cam[:3, 3]
        depth = -Xc[:, 2]
        f = self.focal_px
        uv = np.stack([0.5 * self.width + f * Xc[:, 0] / depth, 0.5 * self.height - f * Xc[:, 1] / depth], axis=1)
        return uv, depth

    def unproject(self, uv: np.ndarray, depth: np.ndarray) -> np.ndarray:
        """World points (n, 3) of pixels ``uv`` (n, 2) at distances ``depth`` (n,) along the
        camera axis, metres: the inverse of :meth:`project`."""
        f = self.focal_px
        x = (uv[:, 0] - 0.5 * self.width) / f * depth
        y = -(uv[:, 1] - 0.5 * self.height) / f * depth
        return np.stack([x, y, -depth], axis=1) @ self.pose[:3, :3].T + self.pose[:3, 3]


def frame_camera(V: np.ndarray, options: RenderOptions) -> Camera:
    """A camera on +Z looking at the centre of ``V``'s bounding box, fitting it with a margin."""
    lo, hi = V.min(axis=0), V.max(axis=0)
    centre = 0.5 * (lo + hi)
    half_h = 0.5 * (hi[1] - lo[1]) * options.margin
    half_w = 0.5 * (hi[0] - lo[0]) * options.margin
    yfov = math.radians(options.yfov_deg)
    tan_y = math.tan(0.5 * yfov)
    tan_x = tan_y * options.width / options.height
    distance = max(half_h / tan_y, half_w / tan_x) + 0.5 * (hi[2] - lo[2])
    pose = np.eye(4)
    pose[:3, 3] = centre + np.array([0.0, 0.0, distance])
    return Camera(yfov, options.width, options.height, pose)


@dataclass(frozen=True)
class RenderResult:
    """One rendered frame.

    Attributes
    ----------
    color : ndarray, uint8, (H, W, 3)
        RGB image.
    depth : ndarray, float32, (H, W), or None
        Distance from the camera along its axis, metres; 0 where nothing was drawn. None
        when the renderer was made with ``depth=False``.
    """

    color: np.ndarray
    depth: np.ndarray


class FaceRenderer:
    """Renders a deforming rig mesh offscreen. Use as a context manager.

    Parameters
    ----------
    rest : ndarray, float64, (n, 3)
        Rest vertex positions (metres); frame the camera and the eye UVs on them.
    faces : ndarray, int64, (m, 3)
    face_part : ndarray, int64, (m,)
    part_names : list of str
        Each part gets its material (:func:`rig.part_material`); eye parts (:func:`rig.part_role`) also
        the iris texture.
    options : RenderOptions
    camera : Camera, optional
        Defaults to :func:`frame_camera` on ``rest``.
    depth : bool
        Read the depth buffer back too (``RenderResult.depth``); False saves its readback
        where only the picture is wanted (under EGL; OSMesa always reads both).
    paint : ndarray, (n, 3), optional
        Per-vertex multipliers of the parts' base colours (lips and brows,
        :func:`rig.face_paint`).
    """

    def __init__(self, rest, faces, face_part, part_names, options: RenderOptions = RenderOptions(),
                 camera: Camera | None = None, depth: bool = True, paint: np.ndarray | None = None):
        from rig import VertexNormals, eye_texcoords, iris_texture, part_material, part_role

        ext = _gl.load()
        self.platform = _gl.choose_platform()
        pr = ext.pyrender
        self._ext = ext
        self.options = options
        self.faces = np.asarray(faces, dtype=np.int64)
        rest = np.asarray(rest, dtype=np.float64)
        cut = neck_cut(rest, self.faces) if options.trim_neck else None
        shown = rest if cut is None else rest[rest[:, 1] >= cut]
        self.camera = camera or frame_camera(shown, options)
        self._vertex_normals = VertexNormals(self.faces, len(rest))
        normals, _ = self._vertex_normals(rest)
        self._parts: list[tuple[_PartVertices, object]] = []
        primitives = []
        for k, part in enumerate(part_names):
            tris = self.faces[np.asarray(face_part) == k]
            if cut is not None and len(tris):
                a, b, t, local = clip_below(rest, tris, cut)
                where = _PartVertices(a, b, t)
            else:
                ids = np.unique(tris)
                local, where = np.searchsorted(ids, tris), _PartVertices(ids)
            if len(local) == 0:
                continue
            color, rough = part_material(part)
            texcoord, texture = None, None
            if part_role(part) == "eye":
                texcoord = eye_texcoords(where.of(rest))
                texture = pr.Texture(source=iris_texture(), source_channels="RGB")
            material = pr.MetallicRoughnessMaterial(
                baseColorFactor=(*color, 1.0), metallicFactor=0.0, roughnessFactor=rough,
                baseColorTexture=texture,
            )
            colors = None if paint is None else where.of(np.asarray(paint, dtype=np.float64))
            if colors is not None and np.allclose(colors, 1.0):
                colors = None
            prim = pr.Primitive(
                positions=where.of(rest).astype(np.float32), normals=where.of(normals).astype(np.float32),
                texcoord_0=None if texcoord is None else texcoord.astype(np.float32),
                color_0=None if colors is None else np.hstack([colors, np.ones((len(colors), 1))]).astype(np.float32),
                indices=local.astype(np.uint32), material=material, mode=4,
            )
            primitives.append(prim)
            self._parts.append((where, prim))
        self._scene = ext.Scene(bg_color=(*options.background, 1.0), ambient_light=(0.12, 0.12, 0.12))
        self._node = self._scene.add(pr.Mesh(primitives=primitives))
        cam = pr.PerspectiveCamera(yfov=self.camera.yfov, aspectRatio=options.width / options.height, znear=0.05, zfar=10.0)
        self._scene.add(cam, pose=self.camera.pose)
        target = self.camera.pose[:3, 3] - np.array([0.0, 0.0, 1.0])
        for direction, intensity in (((0.6, 0.5, 1.0), 3.2), ((-0.8, 0.1, 0.8), 1.3), ((0.0, 0.6, -1.0), 2.0)):
            self._scene.add(pr.DirectionalLight(color=np.ones(3), intensity=intensity), pose=_look_from(np.asarray(direction, float), target))
        try:
            self._renderer = ext.OffscreenRenderer(options.width, options.height, samples=options.samples,
                                                  fast_shading=options.shading == "fast")
            inner = getattr(self._renderer, "_renderer", None)
            if inner is not None and not depth:
                inner.color_only = True
            most = _max_samples() if options.samples else 0
        except Exception as exc:  # pyrender raises bare errors when the context cannot be made
            raise GLPlatformError(
                f"cannot create an offscreen OpenGL context on {self.platform} ({type(exc).__name__}: {exc}); "
                f"try PHYSRIG_GL={'osmesa' if self.platform == 'egl' else 'egl'}"
            ) from None
        if options.samples > most:
            self.close()
            raise GLPlatformError(f"{options.samples} MSAA samples asked, the OpenGL platform here ({self.platform}) "
                                  f"gives at most {most}; use --samples {max(s for s in (0, 2, 4, 8) if s <= most)}")
        self._uploaded = False

    def render(self, V: np.ndarray, head_pose: np.ndarray | None = None) -> RenderResult:
        """Render the mesh with vertex positions ``V``.

        Parameters
        ----------
        V : ndarray, float, (n, 3)
            Vertex positions in the rig's space, metres.
        head_pose : ndarray, (4, 4), optional
            Rigid transform of the head, rig space to world space.

        Returns
        -------
        RenderResult
        """
        if self._renderer is None:
            raise RuntimeError("the renderer is closed")
        V = np.asarray(V, dtype=np.float64)
        pose = np.eye(4) if head_pose is None else np.asarray(head_pose, dtype=np.float64)
        self._scene.set_pose(self._node, pose)
        normals, _ = self._vertex_normals(V)
        if self._uploaded:
            self._renderer.make_current()
            for where, prim in self._parts:
                self._ext.update_vertices(prim, where.of(V), where.of(normals))
        else:  # the first render uploads the buffers
            for where, prim in self._parts:
                prim.positions = where.of(V).astype(np.float32)
                prim.normals = where.of(normals).astype(np.float32)
        color, depth = self._renderer.render(self._scene)
        self._uploaded = True
        return RenderResult(np.ascontiguousarray(color[..., :3]), depth)

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.delete()
            self._renderer = None

    def __enter__(self) -> "FaceRenderer":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


class _PartVertices:
    """Where a part's drawn vertices come from: rig vertices ``a``, or points at fraction
    ``t`` along the edges from ``a`` to ``b`` where the neck was cut."""

    def __init__(self, a: np.ndarray, b: np.ndarray | None = None, t: np.ndarray | None = None):
        self.a = a
        clipped = b is not None and t is not None and bool((t > 0).any())
        self.b, self.t = (b, t[:, None]) if clipped else (None, None)

    def of(self, V: np.ndarray) -> np.ndarray:
        """The drawn vertices' values given the rig's per-vertex values ``V`` (n, 3)."""
        if self.b is None:
            return V[self.a]
        Va = V[self.a]
        return Va + self.t * (V[self.b] - Va)


def _look_from(direction: np.ndarray, target: np.ndarray) -> np.ndarray:
    """Pose of a light shining from ``direction`` (towards the head) onto ``target``."""
    z = direction / np.linalg.norm(direction)  # a light shines down its own -Z
    up = np.array([0.0, 1.0, 0.0]) if abs(z[1]) < 0.95 else np.array([1.0, 0.0, 0.0])
    x = np.cross(up, z)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    pose = np.eye(4)
    pose[:3, :3] = np.stack([x, y, z], axis=1)
    pose[:3, 3] = target + z
    return pose


def _max_samples() -> int:
    """The most MSAA samples the current context's renderbuffers take."""
    from OpenGL import GL

    return int(GL.glGetIntegerv(GL.GL_MAX_SAMPLES))
