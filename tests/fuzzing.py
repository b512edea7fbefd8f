"""A seeded fuzzer of physrig's loaders: GLB, OBJ, the three ``.npz`` files (rig, track,
performance) and the JSON side files (β map, boundary, correspondences, landmark
overrides, batch manifest, its physics options, the studio's physics file).

Each mutated file is made from a valid one (written by physrig, or by its tracker and
solver) by byte flips, truncation, inserted or deleted runs, swaps of the structure (a
value of another type, a key dropped, an array of another dtype or shape) and huge
counts; then loaded. A load may succeed or raise a :class:`physrig.PhysrigError`; anything
else (another exception: what the command line would have shown as a traceback), a load
over 5 s (a hang) or a memory peak over 1 GB is a failure.

    python -m tests.fuzzing glb --minutes 10      # the long run, quoted in a closing note
"""

from __future__ import annotations

import argparse
import io
import json
import os
import resource
import signal
import struct
import tempfile
import time
import warnings
import zipfile
from pathlib import Path

import numpy as np

from physrig import PhysrigError

FORMATS = ("glb", "obj", "rig", "track", "performance", "json")
#: The longest one load may take.
LOAD_LIMIT_S = 5.0
OBJ_SEED = ("# a tetrahedron and a quad, with groups, normals, texture coordinates, negative indices\n"
            "o body\nv 0 0 0\nv 0.1 0 0\nv 0 0.1 0\nv 0 0 0.1\nvt 0 0\nvn 0 0 1\ng skin\n"
            "f 1/1/1 3/1/1 2/1/1\nf 1//1 2//1 4//1\nf -4 -1 -2\ng eye_left\nf 2 3 4\n"
            "v 0.2 0 0\nv 0.3 0 0\nv 0.3 0.1 0\nv 0.2 0.1 0\nf 5 6 7 8\n")


class _Timeout(Exception):
    pass


def _alarm(signum, frame):
    raise _Timeout()


def tiny_rig():
    """The test rig (a tetrahedron, two shapes, two parts) with a landmark embedding."""
    from rig import LandmarkEmbedding
    from tests.rig.test_rig_io import tetra_rig
    from dataclasses import replace

    rig = tetra_rig()
    emb = LandmarkEmbedding(np.array([0, 1, 3]), np.full((3, 3), 1 / 3), np.array([True, True, False]))
    return replace(rig, embedding=emb)


def seeds(root: Path, track: Path, performance: Path) -> dict[str, list[tuple[str, bytes]]]:
    """Valid files of each format, as (suffix, bytes)."""
    from rig import save_rig, write_glb

    rig = tiny_rig()
    save_rig(root / "seed.npz", rig)
    write_glb(root / "seed.glb", rig)
    jsons = [
        {"default": 1.0, "regions": [{"part": "skin", "beta": 2.0}, {"centre": [0, 0, 0], "radius": 0.05, "beta": 4.0}]},
        {"vertices": [0, 1], "nodes": [4]},
        {"pairs": [{"source": 0, "target": 1}, {"source": [0, 0, 0], "target": [0.1, 0, 0]}]},
        {"landmarks": {"1": {"vertex": 2}, "2": {"triangle": 1, "bary": [0.2, 0.3, 0.5]}}},
        [{"take": "a", "video": "a.mp4", "beta": "2", "start": "0.5"}, {"video": "b.mp4", "physics": "p.json"}],
        {"frequency": 6.0, "damping_ratio": 0.4, "beta": 2, "physics": True},
        {"physrig": "physics", "version": 1, "vertices": 4, "frequency": 8.0, "damping_ratio": 0.5, "stiffness": None,
         "damping": None, "density": 1050.0, "thickness": 0.01, "beta": [1.0, 2.0, 0.0, 8.0], "fixed": [0], "free": [3]},
    ]
    return {
        "glb": [(".glb", (root / "seed.glb").read_bytes())],
        "obj": [(".obj", OBJ_SEED.encode())],
        "rig": [(".npz", (root / "seed.npz").read_bytes())],
        "track": [(".npz", track.read_bytes())],
        "performance": [(".npz", performance.read_bytes())],
        "json": [(".json", json.dumps(j).encode()) for j in jsons],
    }


def load(kind: str, path: Path, index: int):
    """Load ``path`` as ``kind`` (for JSON, with the loader of seed ``index``)."""
    if kind in ("glb", "obj", "rig"):
        from rig import load_rig

        return load_rig(path)
    if kind == "track":
        from tracking import load_track

        return load_track(path)
    if kind == "performance":
        from rig import load_performance

        return load_performance(path)
    from pipeline._batch import _manifest_rows, _physics_options
    from pipeline._clone import read_correspondences
    from pipeline._embed import apply_overrides
    from pipeline._jiggle import read_boundary
    from rig import beta_map, read_physics

    rig = tiny_rig()
    return [lambda: beta_map(rig, path), lambda: read_boundary(path, 4, 5),
            lambda: read_correspondences(path, rig, rig), lambda: apply_overrides(rig.embedding, rig, path),
            lambda: _manifest_rows(path), lambda: _physics_options(path), lambda: read_physics(path, 4)][index]()


# ---------------------------------------------------------------- mutations


def _random_value(rng):
    return [None, True, -1, 0, 2 ** 63, 10 ** 12, -(10 ** 12), 1e308, -0.5, "x" * int(rng.integers(0, 40)), [], {},
            [1, 2, 3], {"a": [None]}, [[0.1] * 3] * 2, "NaN"][int(rng.integers(0, 16))]


def _mutate_json_value(value, rng, depth=0):
    """``value`` with one node somewhere inside it replaced, dropped or duplicated."""
    if isinstance(value, dict) and value and depth < 8 and rng.random() < 0.75:
        key = list(value)[int(rng.integers(0, len(value)))]
        r = rng.random()
        if r < 0.15:
            value.pop(key)
        elif r < 0.25:
            value[str(_random_value(rng))[:20]] = value[key]
        else:
            value[key] = _mutate_json_value(value[key], rng, depth + 1)
        return value
    if isinstance(value, list) and value and depth < 8 and rng.random() < 0.75:
        i = int(rng.integers(0, len(value)))
        r = rng.random()
        if r < 0.15:
            value.pop(i)
        elif r < 0.25:
            value.extend([value[i]] * int(rng.integers(1, 50)))
        else:
            value[i] = _mutate_json_value(value[i], rng, depth + 1)
        return value
    return _random_value(rng)


def _bytes_mutation(data: bytes, rng) -> bytes:
    b = bytearray(data)
    r = rng.random()
    if r < 0.35 and b:  # byte flips
        for _ in range(int(rng.integers(1, 12))):
            b[int(rng.integers(0, len(b)))] = int(rng.integers(0, 256))
    elif r < 0.6:  # truncation
        b = b[:int(rng.integers(0, max(len(b), 1)))]
    elif r < 0.8 and b:  # a run deleted
        i = int(rng.integers(0, len(b)))
        del b[i:i + int(rng.integers(1, 64))]
    else:  # a run inserted (sometimes of a number's digits: huge counts)
        i = int(rng.integers(0, len(b) + 1))
        b[i:i] = (b"9" * int(rng.integers(1, 20))) if rng.random() < 0.5 else rng.bytes(int(rng.integers(1, 64)))
    return bytes(b)


def _glb_parts(data: bytes):
    (jlen,) = struct.unpack_from("<I", data, 12)
    return json.loads(data[20:20 + jlen]), data[20 + jlen:]


def _glb_bytes(gltf, rest: bytes) -> bytes:
    js = json.dumps(gltf).encode()
    js += b" " * ((-len(js)) % 4)
    return struct.pack("<III", 0x46546C67, 2, 20 + len(js) + len(rest)) + struct.pack("<II", len(js), 0x4E4F534A) + js + rest


def _huge_count(gltf, rng):
    for section in ("accessors", "bufferViews"):
        for entry in gltf.get(section, []):
            if rng.random() < 0.3:
                key = "count" if section == "accessors" else "byteLength"
                entry[key] = int(rng.choice([2 ** 31, 2 ** 40, 10 ** 12, -1, 0, 2 ** 64]))
    return gltf


def _npz_arrays(data: bytes) -> dict:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _mutate_arrays(arrays: dict, rng) -> dict:
    keys = list(arrays)
    key = keys[int(rng.integers(0, len(keys)))]
    a = arrays[key]
    r = rng.random()
    if r < 0.12:
        arrays.pop(key)
    elif r < 0.24 and a.size and a.dtype.kind == "f":
        flat = a.astype(np.float64).ravel().copy()
        flat[int(rng.integers(0, flat.size))] = [np.nan, np.inf, -np.inf, 1e300][int(rng.integers(0, 4))]
        arrays[key] = flat.reshape(a.shape)
    elif r < 0.36:
        arrays[key] = a.astype([np.float32, np.int8, np.uint64, np.bool_, "U3", np.complex64][int(rng.integers(0, 6))])
    elif r < 0.48:
        arrays[key] = a.reshape(-1) if a.ndim else np.atleast_1d(a)
    elif r < 0.58 and a.ndim and len(a):
        arrays[key] = a[:int(rng.integers(0, len(a)))]
    elif r < 0.66:
        arrays[key] = np.array(_random_value(rng), dtype=object) if rng.random() < 0.5 else np.zeros((0,) * 3)
    elif r < 0.76 and a.size and a.dtype.kind in "iu":
        flat = a.astype(np.int64).ravel().copy()
        flat[int(rng.integers(0, flat.size))] = int(rng.choice([-1, 2 ** 31, 10 ** 9]))
        arrays[key] = flat.reshape(a.shape)
    elif r < 0.86:
        other = keys[int(rng.integers(0, len(keys)))]
        arrays[key], arrays[other] = arrays[other], a
    else:
        arrays[key] = np.repeat(a.reshape(-1), int(rng.integers(2, 5))) if a.size else a
    return arrays


def _npz_bytes(arrays: dict, huge: bool, rng) -> bytes:
    buf = io.BytesIO()
    np.savez(buf, **{k: v for k, v in arrays.items()}) if not any(v.dtype.hasobject for v in arrays.values()) else \
        _savez_objects(buf, arrays)
    data = buf.getvalue()
    if huge:  # a member's header claims a huge shape (the zip's sizes and CRC left as they were)
        i = data.find(b"'shape': (")
        if i >= 0:
            j = data.find(b")", i)
            count = int(rng.choice([2 ** 40, 10 ** 12, 2 ** 31]))
            data = data[:i] + b"'shape': (" + str(count).encode() + b"," + data[j:]
    return data


def _savez_objects(buf, arrays):
    with zipfile.ZipFile(buf, "w") as zf:
        for k, v in arrays.items():
            member = io.BytesIO()
            np.save(member, v, allow_pickle=True)
            zf.writestr(k + ".npy", member.getvalue())


def mutate(kind: str, data: bytes, rng) -> bytes:
    """One mutated file of ``kind`` made from the valid ``data``."""
    with warnings.catch_warnings(), np.errstate(all="ignore"):  # the casts that damage the arrays
        warnings.simplefilter("ignore")
        return _mutate(kind, data, rng)


def _mutate(kind: str, data: bytes, rng) -> bytes:
    r = rng.random()
    try:
        if kind == "glb" and r < 0.6:
            gltf, rest = _glb_parts(data)
            gltf = _huge_count(gltf, rng) if r < 0.2 else _mutate_json_value(gltf, rng)
            return _glb_bytes(gltf, rest)
        if kind == "json" and r < 0.6:
            return json.dumps(_mutate_json_value(json.loads(data), rng)).encode()
        if kind in ("rig", "track", "performance") and r < 0.65:
            arrays = _mutate_arrays(_npz_arrays(data), rng)
            for _ in range(int(rng.integers(0, 3))):
                if arrays:
                    arrays = _mutate_arrays(arrays, rng)
            return _npz_bytes(arrays, huge=rng.random() < 0.15, rng=rng)
        if kind == "obj" and r < 0.5:
            lines = data.decode().splitlines()
            i = int(rng.integers(0, len(lines)))
            lines[i] = rng.choice(["f 1 2 99999999999", "v nan 0 0", "f 0 0 0", "v 1e999 1 1", "f -100 1 2", "v 1 2",
                                   "f 1", "f a b c", "v " + " ".join(["1"] * 50), "g", "f " + " ".join(["1"] * 200)])
            return "\n".join(lines).encode()
    except (ValueError, KeyError, IndexError, struct.error, TypeError, OverflowError):
        pass
    return _bytes_mutation(data, rng)


# ---------------------------------------------------------------- the run


def fuzz(kind: str, seed_files: list[tuple[str, bytes]], count: int | None = None, seconds: float | None = None,
         seed: int = 0, workdir: Path | None = None) -> dict:
    """Load ``count`` mutated files (or as many as ``seconds`` allow) of ``kind``; returns the
    tally: loads, ok, refused (PhysrigError), failures (other exceptions, with examples),
    hangs, the slowest load and the process's peak memory growth."""
    rng = np.random.default_rng(seed)
    workdir = Path(workdir or tempfile.mkdtemp(prefix=f"fuzz_{kind}_"))
    workdir.mkdir(parents=True, exist_ok=True)
    stats = {"kind": kind, "loads": 0, "ok": 0, "refused": 0, "failures": 0, "hangs": 0, "slowest_s": 0.0,
             "examples": []}
    start_rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    previous = signal.signal(signal.SIGALRM, _alarm)
    clock = time.perf_counter()
    try:
        while (count is None or stats["loads"] < count) and (seconds is None or time.perf_counter() - clock < seconds):
            index = int(rng.integers(0, len(seed_files)))
            suffix, data = seed_files[index]
            path = workdir / f"case{suffix}"
            path.write_bytes(mutate(kind, data, rng))
            t0 = time.perf_counter()
            signal.setitimer(signal.ITIMER_REAL, LOAD_LIMIT_S)
            try:
                with warnings.catch_warnings():  # a warning would be a second line at the command line
                    warnings.simplefilter("error")
                    load(kind, path, index)
                stats["ok"] += 1
            except PhysrigError:
                stats["refused"] += 1
            except _Timeout:
                stats["hangs"] += 1
                path.rename(workdir / f"hang{stats['hangs']}{suffix}")
            except Exception as exc:  # noqa: BLE001 - what the fuzzer looks for
                stats["failures"] += 1
                if len(stats["examples"]) < 5:
                    keep = workdir / f"failure{stats['failures']}{suffix}"
                    path.rename(keep)
                    stats["examples"].append(f"{type(exc).__name__}: {str(exc)[:160]} ({keep})")
            finally:
                signal.setitimer(signal.ITIMER_REAL, 0)
            stats["slowest_s"] = max(stats["slowest_s"], time.perf_counter() - t0)
            stats["loads"] += 1
    finally:
        signal.signal(signal.SIGALRM, previous)
    stats["peak_growth_mb"] = (resource.getrusage(resource.RUSAGE_SELF).ru_maxrss - start_rss) / 1024
    stats["seconds"] = time.perf_counter() - clock
    return stats


def _real_inputs(root: Path) -> tuple[Path, Path]:
    """A real track and performance: physrig synth, track and solve on a 1.5-s clip."""
    from pipeline.cli import main

    if not (root / "performance.npz").is_file():
        assert main(["synth", "-o", str(root / "synth"), "--seconds", "1.5", "--fps", "15", "--size", "320x240"]) == 0
        assert main(["track", str(root / "synth" / "video.mp4"), "-o", str(root / "track.npz")]) == 0
        assert main(["solve", str(root / "track.npz"), "-o", str(root / "performance.npz")]) == 0
    return root / "track.npz", root / "performance.npz"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    p.add_argument("kinds", nargs="*", choices=(*FORMATS, []), default=[], help="formats (default: all)")
    p.add_argument("--minutes", type=float, default=10.0, help="per format")
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--work", type=Path, default=Path(tempfile.gettempdir()) / "physrig_fuzz")
    args = p.parse_args()
    args.work.mkdir(parents=True, exist_ok=True)
    track, perf = _real_inputs(args.work)
    files = seeds(args.work, track, perf)
    for kind in args.kinds or FORMATS:
        stats = fuzz(kind, files[kind], seconds=args.minutes * 60, seed=args.seed, workdir=args.work / kind)
        print(json.dumps(stats), flush=True)


if __name__ == "__main__":
    os.environ.setdefault("PYTHONWARNINGS", "ignore")
    main()
