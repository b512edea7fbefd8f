"""``physrig studio``: a browser editor of a character's physics (the future work of
Dinghuang Ji's *Physical based Rigging*: "a GUI to edit the boundary, the springs'
attributes and β").

A Starlette app on uvicorn, bound to 127.0.0.1: the page (``pipeline/data/studio``, three.js
from the npm registry, installed into the cache) paints β and the boundary on the
character and sets the tissue; over a WebSocket the server runs the real simulation
(:class:`rig.PhysicsLayer`) on a test motion or on the first seconds of a video and streams
the surface, frame by frame; the page saves a physics file (:mod:`rig._physics_file`) that
``physrig animate --physics`` reads.

Safe by default: a random token in the printed URL (then a same-site cookie) is required on
every request and on the WebSocket; a request whose Host or Origin is not the app's own is
refused (DNS rebinding, cross-site requests); bodies are bounded; the app reads and writes
only the files named on its command line and its save folder.
"""

from __future__ import annotations

import functools
import re
import secrets
import shutil
import subprocess
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from physrig import AssetError, UsageError

THREE = "0.187.0"
#: The largest request body (a β map of 100,000 vertices as JSON is about 1 MB).
MAX_BODY = 8 << 20
MOTIONS = ("turn", "nod", "shake", "jaw", "video")
_NAME = re.compile(r"^[\w-]{1,64}$")


def ensure_three() -> Path:
    """The npm install of three.js in the cache (``tools/three-<version>``), made once."""
    from physrig.paths import cache_home

    prefix = cache_home() / "tools" / f"three-{THREE}"
    if (prefix / "node_modules" / "three" / "build" / "three.module.js").is_file():
        return prefix
    if shutil.which("npm") is None:
        raise AssetError("the studio's page needs three.js from the npm registry, and npm is missing; "
                         "install Node.js and npm (scripts/system-deps.sh does)")
    tmp = prefix.with_name(prefix.name + ".partial")
    shutil.rmtree(tmp, ignore_errors=True)
    tmp.mkdir(parents=True)
    done = subprocess.run(["npm", "install", "--prefix", str(tmp), "--no-audit", "--no-fund", f"three@{THREE}"],
                          capture_output=True, text=True, timeout=600)
    if done.returncode != 0:
        shutil.rmtree(tmp, ignore_errors=True)
        raise AssetError(f"npm could not install three@{THREE}: {done.stderr.strip()[-300:]}")
    tmp.rename(prefix)
    return prefix


@dataclass(frozen=True)
class StudioConfig:
    """Options of ``physrig studio``: the character (as ``animate --character``), a video
    for previews, a physics file to start from and save to, the save folder, the port (0:
    any free one) and whether to open a browser."""

    character: str | None = None
    video: Path | None = None
    physics: Path | None = None
    save_dir: Path = Path("out/studio")
    port: int = 8765
    open_browser: bool = True


def motion(kind: str, K: int, names: list[str], seconds: float, fps: float):
    """A test motion: per frame the weights (T, K) and the head's pose (T, 4, 4), rig to world."""
    from scipy.spatial.transform import Rotation

    T = max(2, int(round(seconds * fps)))
    t = np.arange(T) / fps
    ease = np.clip(t / 0.3, 0.0, 1.0)
    ease = ease * ease * (3 - 2 * ease)  # 0 to 1 in 0.3 s, then held
    yaw = pitch = np.zeros(T)
    W = np.zeros((T, K))
    if kind == "turn":
        yaw = 20.0 * ease
    elif kind == "nod":
        pitch = 15.0 * np.sin(np.pi * np.clip(t / 0.6, 0, 1))
    elif kind == "shake":
        yaw = 15.0 * np.sin(2 * np.pi * 2.0 * t) * (t < 1.0)
    elif kind == "jaw" and "jawOpen" in names:
        W[:, names.index("jawOpen")] = ease
    pose = np.repeat(np.eye(4)[None], T, axis=0)
    pose[:, :3, :3] = Rotation.from_euler("yx", np.stack([yaw, pitch], 1), degrees=True).as_matrix()
    return W, pose


def video_motion(path: Path, character, seconds: float):
    """The first ``seconds`` of a video, tracked and solved: (weights (T, K), poses (T, 4, 4), fps)."""
    from physrig.axes import CV_TO_GL
    from pipeline._embed import default_embedded_rig
    from rig import solve_track
    from tracking import VideoSource, track_video

    track = track_video(path, allow_empty=True, seconds=seconds)
    times = track.timestamps
    with VideoSource(path) as video:
        fps = video.fps
    source = default_embedded_rig()
    perf = solve_track(track, source)
    W = np.zeros((len(times), len(character.names)))
    for k, name in enumerate(character.names):
        if name in perf.names:
            W[:, k] = np.nan_to_num(perf.weights[:, perf.names.index(name)])
    pose = np.repeat(np.eye(4)[None], len(times), axis=0)
    ok = np.isfinite(perf.pose[:, 0, 0])
    pose[ok, :3, :3] = CV_TO_GL[:3, :3] @ perf.pose[ok, :3, :3]
    if ok.any():  # the head turned as it is seen, relative to its first fitted frame
        pose[ok, :3, :3] = pose[ok, :3, :3] @ pose[np.flatnonzero(ok)[0], :3, :3].T
    return W, pose, fps


class Studio:
    """The app's state: the character, its default settings, the token and the preview runs."""

    def __init__(self, config: StudioConfig):
        from physrig.paths import cache_home
        from pipeline._cache import StageCache
        from pipeline._character import load_character
        from pipeline._embed import default_embedded_rig
        from rig import PhysicsSettings, read_physics

        self.config = config
        self.three = ensure_three() / "node_modules" / "three"
        self.page = Path(__file__).parent / "data" / "studio"
        self.rig = load_character(config.character, default_embedded_rig(), StageCache(cache_home() / "animate"))
        n = self.rig.n_vertices
        if config.physics is not None and config.physics.exists():
            self.settings = read_physics(config.physics, n)
        else:
            self.settings = PhysicsSettings(n)
        self.token = secrets.token_urlsafe(18)
        self.port = config.port

    # ------------------------------------------------------------------ what the page gets

    @functools.cached_property
    def _geometry(self) -> dict:
        """What the page draws, built once: the mesh, its parts and regions, the default
        boundary (a skin vertex whose surface node it holds) and the shell's inner layer."""
        from rig import PhysicsLayer

        rig = self.rig
        layer = PhysicsLayer(rig, 1.0)
        sim = layer.sim
        boundary = np.zeros(rig.n_vertices, bool)
        if sim is not None:
            boundary[layer.skin] = sim.model.boundary[: sim.mesh.n_surface]
        inner = np.zeros((0, 3)) if sim is None else sim.mesh.X[sim.mesh.layer == sim.mesh.layer.max()]
        return {"vertices": np.round(rig.neutral, 6).ravel().tolist(), "faces": rig.faces.ravel().tolist(),
                "face_part": rig.face_part.tolist(), "parts": list(rig.part_names),
                "skin": rig.vertices_of_part(rig.skin_part).tolist(), "boundary": np.flatnonzero(boundary).tolist(),
                "inner": np.round(inner, 6).ravel().tolist(), "names": list(rig.names), "regions": self.regions()}

    def character_json(self) -> dict:
        """The page's start: :attr:`_geometry`, the settings, the motions and the saved files."""
        return {**self._geometry, "settings": self.settings.to_json(), "motions": self.motions(), "files": self.files()}

    #: Named regions of an ARKit rig: the vertices its shapes of that region move (each at
    #: more than a third of the most any of them moves a vertex).
    REGIONS = {"lips": ("mouthPucker", "mouthFunnel", "mouthRollUpper", "mouthRollLower"),
               "cheeks": ("cheekPuff", "cheekSquintLeft", "cheekSquintRight"),
               "brows": ("browInnerUp", "browOuterUpLeft", "browOuterUpRight", "browDownLeft", "browDownRight"),
               "eyelids": ("eyeBlinkLeft", "eyeBlinkRight"), "jaw and chin": ("jawOpen",),
               "nose": ("noseSneerLeft", "noseSneerRight")}

    def regions(self) -> dict[str, list[int]]:
        """The rig's parts, and the named regions its blendshapes have (:attr:`REGIONS`)."""
        rig = self.rig
        out = {part: rig.vertices_of_part(part).tolist() for part in rig.part_names}
        for name, shapes in self.REGIONS.items():
            ids = [rig.names.index(s) for s in shapes if s in rig.names]
            if ids:
                motion = np.linalg.norm(rig.deltas[ids], axis=2).max(axis=0)
                if motion.max() > 0:
                    out[name] = np.flatnonzero(motion > motion.max() / 3).tolist()
        return out

    def files(self) -> list[str]:
        folder = self.config.save_dir
        names = sorted(p.stem for p in folder.glob("*.json")) if folder.is_dir() else []
        return (["(command line)"] if self.config.physics is not None else []) + names

    def _path(self, name: str) -> Path:
        if name == "(command line)" and self.config.physics is not None:
            return self.config.physics
        if not _NAME.match(name or ""):
            raise UsageError("a physics file's name is 1 to 64 letters, digits, _ or -")
        return self.config.save_dir / f"{name}.json"

    def save(self, name: str, data) -> Path:
        from rig import settings_from_json, write_physics

        settings = settings_from_json(data)
        if settings.vertices != self.rig.n_vertices:
            raise UsageError(f"the settings are for {settings.vertices} vertices, the character has {self.rig.n_vertices}")
        path = self._path(name)
        write_physics(path, settings)
        return path

    def load(self, name: str) -> dict:
        from rig import read_physics

        return read_physics(self._path(name), self.rig.n_vertices).to_json()

    # ------------------------------------------------------------------ the preview

    def simulate(self, data: dict, send_frame, stop) -> int:
        """Run the simulation the page asked for, calling ``send_frame(positions float32 bytes)``
        a frame; stops early once ``stop`` (a ``threading.Event``: that page asked for a newer
        preview, or went away) is set. Returns the frames sent."""
        from rig import PhysicsLayer, settings_from_json

        s = settings_from_json(data.get("settings"))
        if s.vertices != self.rig.n_vertices:
            raise UsageError(f"the settings are for {s.vertices} vertices, the character has {self.rig.n_vertices}")
        kind = data.get("motion", "turn")
        if kind not in MOTIONS or (kind == "video" and self.config.video is None):
            raise UsageError(f"motion must be one of {', '.join(self.motions())}")
        seconds = data.get("seconds", 2.0)
        if isinstance(seconds, bool) or not isinstance(seconds, (int, float)) or not 0.2 <= seconds <= 10.0:
            raise UsageError("a preview lasts 0.2 to 10 seconds")
        fps = 30.0
        if kind == "video":
            W, pose, fps = video_motion(self.config.video, self.rig, seconds)
        else:
            W, pose = motion(kind, len(self.rig.names), list(self.rig.names), seconds, fps)
        layer = PhysicsLayer(self.rig, s.beta, s.stiffness, s.damping, s.density, s.thickness, True, s.frequency,
                             s.damping_ratio, fixed=s.fixed, free=s.free)
        sent = 0
        for k in range(len(W)):
            if stop.is_set():
                break
            M, _ = layer.step(W[k], pose[k], 1.0 / fps)
            send_frame((M @ pose[k][:3, :3].T).astype(np.float32).tobytes())
            sent += 1
        return sent

    def motions(self) -> list[str]:
        return [m for m in MOTIONS if m != "video" or self.config.video is not None]
