"""``physrig batch``: many takes in one command, each ``physrig animate`` into a folder of
its own, on a local pool of processes or on a Ray cluster.

A take's folder ``OUTDIR/<take>/`` holds its MP4, Live Link CSV, GLB, PC2, report, a
thumbnail and ``take.json`` (what it was made from, by hash, and its summary row). It is
built under ``OUTDIR/.partial/<take>/`` and renamed into place when complete, so a folder
that exists is whole; the partial folders an interrupted batch leaves are removed by the
next. A take whose ``take.json`` has the same hash as now is skipped.
"""

from __future__ import annotations

import csv
import json
import os
import re
import shutil
from dataclasses import dataclass, field
from pathlib import Path

from physrig import InputNotFoundError, PhysrigError, UsageError, __version__
from physrig.files import DATA_ERRORS, read_json

VIDEO_SUFFIXES = (".mp4", ".mov", ".m4v", ".mkv", ".avi", ".webm")
#: A manifest row's columns (``video`` required; paths relative to the manifest).
MANIFEST_FIELDS = ("take", "video", "character", "beta", "physics", "start", "end")
#: What a physics file (JSON) may set, as ``physrig animate``'s options.
PHYSICS_KEYS = ("frequency", "damping_ratio", "stiffness", "damping", "density", "thickness", "beta", "physics")
#: The files of a finished take, by what they are (``{take}`` its name).
OUTPUTS = {"video": "{take}.mp4", "csv": "{take}.csv", "glb": "{take}.glb", "pc2": "{take}.pc2",
           "report": "{take}.report.json", "thumbnail": "thumbnail.jpg"}
PARTIAL = ".partial"


@dataclass(frozen=True)
class TakeSpec:
    """One take: its name (its folder's), its video, and ``physrig animate``'s options for it
    (:class:`pipeline.AnimateConfig`'s fields other than the video and the outputs)."""

    name: str
    video: Path
    options: dict = field(default_factory=dict)
    physics_file: Path | None = None

    def key(self) -> str:
        """What the take's outputs are made from, hashed: the files' contents, the options,
        physrig's version and its code (:func:`physrig.paths.code_fingerprint`)."""
        from physrig.paths import code_fingerprint
        from pipeline._cache import cache_key, hash_file

        files = {"video": hash_file(self.video)}
        for name in ("character", "beta", "physics_file"):
            value = self.options.get(name)
            if isinstance(value, (str, Path)) and Path(value).is_file():
                files[name] = hash_file(Path(value))
        if self.physics_file is not None:
            files["physics"] = hash_file(self.physics_file)
        options = {k: str(v) for k, v in sorted(self.options.items()) if k != "cache"}  # the cache changes no output
        return cache_key("take", __version__, code_fingerprint(), files, options)


@dataclass(frozen=True)
class BatchConfig:
    """Options of ``physrig batch`` (see its ``--help``): the inputs (videos, folders of videos
    or images, manifests), the output folder, the options every take shares, the local pool's
    size (None: a process per two cores) or a Ray cluster (``ray``: ``"local"`` for a Ray
    instance on this machine, else the cluster's address; None: the local pool)."""

    inputs: tuple[Path, ...]
    output: Path = Path("out/batch")
    options: dict = field(default_factory=dict)
    workers: int | None = None
    ray: str | None = None

    def __post_init__(self) -> None:
        if not self.inputs:
            raise UsageError("give at least one input: a video, a folder of videos or a manifest (.csv, .json)")
        if self.workers is not None and self.workers < 1:
            raise UsageError(f"--workers must be at least 1, found {self.workers}")

    @property
    def pool_size(self) -> int:
        return self.workers if self.workers is not None else max(1, (os.cpu_count() or 2) // 2)


def _take_name(text: str) -> str:
    name = re.sub(r"[^A-Za-z0-9._-]+", "_", text).strip("._") or "take"
    return name[:80]


def _manifest_rows(path: Path) -> list[dict]:
    """The rows of a CSV (with a header) or JSON (a list of objects, or ``{"takes": [...]}``) manifest."""
    try:
        if path.suffix.lower() == ".csv":
            with open(path, newline="") as fh:
                rows = [{k.strip(): (v or "").strip() for k, v in row.items() if k} for row in csv.DictReader(fh)]
        else:
            data = read_json(path, UsageError, "manifest", "a list of takes (see physrig batch --help)")
            rows = data["takes"] if isinstance(data, dict) else data
    except (OSError, *DATA_ERRORS) as exc:
        raise UsageError(f"cannot read the manifest {path}: {exc}; see physrig batch --help for its columns") from None
    if not isinstance(rows, list) or not all(isinstance(r, dict) for r in rows):
        raise UsageError(f"the manifest {path} must be a list of takes (objects with a \"video\")")
    for i, row in enumerate(rows, 1):
        unknown = sorted(set(row) - set(MANIFEST_FIELDS))
        if unknown or not row.get("video"):
            raise UsageError(f"{path}, take {i}: " + (f"unknown column {unknown[0]!r}" if unknown else "no video")
                             + f" (columns: {', '.join(MANIFEST_FIELDS)})")
    return rows


def _physics_options(path: Path) -> dict:
    data = read_json(path, UsageError, "physics file", f"an object setting some of {', '.join(PHYSICS_KEYS)}")
    if isinstance(data, dict) and data.get("physrig") == "physics":  # saved by physrig studio: animate reads it
        return {"physics_file": str(path)}
    unknown = sorted(set(data) - set(PHYSICS_KEYS)) if isinstance(data, dict) else ["(not an object)"]
    if unknown:
        raise UsageError(f"the physics file {path} sets {unknown[0]!r}; it may set {', '.join(PHYSICS_KEYS)}")
    for key, value in data.items():
        wanted = bool if key == "physics" else (int, float, str) if key == "beta" else (int, float)
        if not isinstance(value, wanted) or (wanted != bool and isinstance(value, bool)):
            raise UsageError(f"the physics file {path} sets {key} to {value!r}; expected "
                             + ("true or false" if key == "physics" else "a number"))
    return dict(data)


def _row_take(row: dict, base: Path, defaults: dict) -> TakeSpec:
    options = dict(defaults)
    physics_file = None
    if row.get("physics"):
        physics_file = (base / str(row["physics"])).resolve()
        options.update(_physics_options(physics_file))
    for name in ("character", "beta"):
        value = row.get(name)
        if value not in (None, ""):
            if name == "beta" and not str(value).lower().endswith((".json", ".npy")):
                options[name] = float(value)
            else:
                local = base / str(value)
                options[name] = str(local.resolve()) if local.exists() else str(value)
    for name in ("start", "end"):
        if row.get(name) not in (None, ""):
            options[name] = float(row[name])
    video = (base / str(row["video"])).resolve()
    return TakeSpec(_take_name(str(row.get("take") or video.stem)), video, options, physics_file)


def collect_takes(inputs, defaults: dict) -> list[TakeSpec]:
    """The takes of the inputs, in order, named uniquely: a video is a take; a folder of videos
    a take per video; a folder of images one take; a manifest (``.csv``/``.json``) a take per row.

    Raises
    ------
    InputNotFoundError
        For an input that does not exist.
    UsageError
        For a manifest or physics file that cannot be read, or a folder with no video.
    """
    takes: list[TakeSpec] = []
    for given in inputs:
        path = Path(given)
        if not path.exists():
            raise InputNotFoundError(f"input not found: {path} (give videos, folders of videos or a manifest)")
        if path.is_file() and path.suffix.lower() in (".csv", ".json"):
            takes += [_row_take(row, path.parent, defaults) for row in _manifest_rows(path)]
        elif path.is_dir():
            videos = sorted(p for p in path.iterdir() if p.is_file() and p.suffix.lower() in VIDEO_SUFFIXES)
            if videos:
                takes += [TakeSpec(_take_name(v.stem), v.resolve(), dict(defaults)) for v in videos]
            elif any(p.suffix.lower() in (".png", ".jpg", ".jpeg") for p in path.iterdir()):
                takes.append(TakeSpec(_take_name(path.name), path.resolve(), dict(defaults)))
            else:
                raise UsageError(f"{path} holds no video ({', '.join(VIDEO_SUFFIXES)}) and no images")
        else:
            takes.append(TakeSpec(_take_name(path.stem), path.resolve(), dict(defaults)))
    seen: dict[str, int] = {}
    named = []
    for take in takes:  # two takes of one name: the second gets _2
        n = seen[take.name] = seen.get(take.name, 0) + 1
        named.append(take if n == 1 else TakeSpec(f"{take.name}_{n}", take.video, take.options, take.physics_file))
    return named


def finished_row(take: TakeSpec, outdir: Path, key: str) -> dict | None:
    """The summary row of the take's folder when it is complete and made from ``key``, else None."""
    folder = outdir / take.name
    try:
        done = json.loads((folder / "take.json").read_text())
    except (OSError, ValueError):
        return None
    if not isinstance(done, dict) or not isinstance(done.get("row"), dict) or done.get("key") != key or not all((folder / f.format(take=take.name)).is_file() for f in OUTPUTS.values()):
        return None
    return dict(done["row"], status="skipped")


def summary_row(take: TakeSpec, report: dict | None, status: str, error: str = "") -> dict:
    """A take's line of the batch's summary."""
    row = {"take": take.name, "video": str(take.video), "status": status, "frames": "", "seconds": "",
           "wall_s": "", "realtime_factor": "", "fit_residual_px": "", "no_face_frames": "", "error": error}
    if report is not None:
        row.update(frames=report["frames"], seconds=round(report["duration_s"], 3), wall_s=round(report["wall_s"], 2),
                   realtime_factor=round(report["realtime_factor"], 3),
                   fit_residual_px=round(report["fit"]["residual_px_median"], 3),
                   no_face_frames=sum(b - a + 1 for a, b in report["no_face_frames"]))
    return row


def _thumbnail(video: Path, path: Path) -> None:
    """The middle frame of the take's MP4 as a JPEG, 320 pixels wide."""
    import av
    import cv2

    with av.open(str(video)) as container:
        stream = container.streams.video[0]
        frames = [f.to_ndarray(format="bgr24") for f in container.decode(stream)]
    image = frames[len(frames) // 2]
    h, w = image.shape[:2]
    image = cv2.resize(image, (320, max(1, round(320 * h / w))), interpolation=cv2.INTER_AREA)
    ok, data = cv2.imencode(".jpg", image, [cv2.IMWRITE_JPEG_QUALITY, 85])
    path.write_bytes(data.tobytes())


def run_take(take: TakeSpec, outdir: Path, progress=None) -> dict:
    """Run one take into ``outdir/<take>/`` (built aside, renamed into place when whole);
    returns its summary row. Its failure (bad video, no face, ...) is the row's, not raised."""
    from pipeline._animate import AnimateConfig, run_animate

    outdir = Path(outdir)
    partial = outdir / PARTIAL / take.name
    shutil.rmtree(partial, ignore_errors=True)  # a run before this one stopped here
    partial.mkdir(parents=True)
    (partial / "worker.pid").write_text(str(os.getpid()))
    out = {k: partial / f.format(take=take.name) for k, f in OUTPUTS.items()}
    try:
        key = take.key()
        config = AnimateConfig(video=take.video, output=out["video"], csv=out["csv"], glb=out["glb"], pc2=out["pc2"],
                               report=out["report"], **take.options)
        report = run_animate(config, progress)
        _thumbnail(out["video"], out["thumbnail"])
    except (PhysrigError, OSError) as exc:
        shutil.rmtree(partial, ignore_errors=True)
        return summary_row(take, None, "failed", str(exc) or type(exc).__name__)
    except Exception as exc:  # a fault of physrig's own: this take's, and the rest go on
        shutil.rmtree(partial, ignore_errors=True)
        return summary_row(take, None, "failed", f"internal error ({type(exc).__name__}: {exc}); please report it")
    row = summary_row(take, report, "done")
    (partial / "take.json").write_text(json.dumps({"physrig": __version__, "key": key, "worker_pid": os.getpid(),
                                                   "options": {k: str(v) for k, v in take.options.items()},
                                                   "row": row}, indent=1))
    (partial / "worker.pid").unlink()
    final, old = outdir / take.name, outdir / PARTIAL / f"{take.name}.old"
    if final.exists():  # an older result of this take: out of the way, then gone
        shutil.rmtree(old, ignore_errors=True)
        final.rename(old)
    partial.rename(final)
    shutil.rmtree(old, ignore_errors=True)
    return row
