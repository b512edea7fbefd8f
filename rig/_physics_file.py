"""The physics file: a character's tissue and its painted maps, as ``physrig studio`` saves
them and ``physrig animate --physics`` / ``physrig jiggle --physics`` read them (JSON).

    {"physrig": "physics", "version": 1, "vertices": 8622,
     "frequency": 8.0, "damping_ratio": 0.5, "stiffness": null, "damping": null,
     "density": 1050.0, "thickness": null,
     "beta": 1.0 or [one number >= 0 a vertex],
     "fixed": [vertex, ...], "free": [vertex, ...]}

``fixed`` vertices are held to the animation through the shell's thickness (a bony spot:
the nose bridge, the forehead); ``free`` ones are let move where the default boundary
would hold them (the neck's edge, thinned lips), all but the innermost layer, which rests
on the skull. ``stiffness``/``damping`` set k and c directly (null: from the frequency and
damping ratio); ``thickness`` null: the default's.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from physrig import RigFormatError
from physrig.files import interpret, read_json
from physrig.io import atomic_output

VERSION = 1
FORM = ('{"physrig": "physics", "version": 1, "vertices": n, "frequency": 8, "damping_ratio": 0.5, "density": 1050, '
        '"beta": 1.0 or [n numbers], "fixed": [vertex ids], "free": [vertex ids]}')
#: Each setting: (the smallest value, the largest, may it be null).
RANGES = {"frequency": (0.1, 100.0, False), "damping_ratio": (0.0, 10.0, False), "stiffness": (1e-6, 1e6, True),
          "damping": (0.0, 1e4, True), "density": (1.0, 1e5, False), "thickness": (1e-4, 0.1, True)}


@dataclass(frozen=True)
class PhysicsSettings:
    """What a physics file holds (see the module's notes); maps over ``vertices`` vertices."""

    vertices: int
    frequency: float = 8.0
    damping_ratio: float = 0.5
    stiffness: float | None = None
    damping: float | None = None
    density: float = 1050.0
    thickness: float | None = None
    beta: float | np.ndarray = 1.0
    fixed: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))
    free: np.ndarray = field(default_factory=lambda: np.zeros(0, np.int64))

    def to_json(self) -> dict:
        beta = self.beta if np.isscalar(self.beta) else [round(float(b), 6) for b in self.beta]
        return {"physrig": "physics", "version": VERSION, "vertices": self.vertices,
                **{k: getattr(self, k) for k in RANGES}, "beta": beta,
                "fixed": [int(v) for v in self.fixed], "free": [int(v) for v in self.free]}


def _number(data: dict, key: str, default, where: str):
    low, high, nullable = RANGES[key]
    value = data.get(key, default)
    if value is None and nullable:
        return None
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not low <= value <= high:
        raise RigFormatError(f"{where}: {key} must be a number from {low:g} to {high:g}"
                             f"{' or null' if nullable else ''}, found {value!r}")
    return float(value)


def _vertices(data: dict, key: str, n: int, where: str) -> np.ndarray:
    ids = data.get(key, [])
    if not isinstance(ids, list) or not all(isinstance(v, int) and not isinstance(v, bool) and 0 <= v < n for v in ids):
        raise RigFormatError(f"{where}: {key} must be a list of vertex indices from 0 to {n - 1}")
    return np.unique(np.asarray(ids, dtype=np.int64))


def settings_from_json(data, where: str = "the physics settings") -> PhysicsSettings:
    """Checked :class:`PhysicsSettings` from the file's JSON value.

    Raises
    ------
    RigFormatError
        Naming the first setting out of its range or of the wrong type.
    """
    def read():
        if not isinstance(data, dict) or data.get("physrig") != "physics":
            raise RigFormatError(f"{where}: not a physrig physics file (no \"physrig\": \"physics\"); expected {FORM}")
        if data.get("version") != VERSION:
            raise RigFormatError(f"{where}: version {data.get('version')!r}, this physrig reads {VERSION}")
        n = data.get("vertices")
        if isinstance(n, bool) or not isinstance(n, int) or not 0 < n <= 10_000_000:
            raise RigFormatError(f"{where}: vertices must be the character's vertex count, found {n!r}")
        beta = data.get("beta", 1.0)
        if isinstance(beta, list):
            if len(beta) != n or not all(isinstance(b, (int, float)) and not isinstance(b, bool) for b in beta):
                raise RigFormatError(f"{where}: beta must be a number or {n} numbers, one a vertex")
            beta = np.asarray(beta, dtype=np.float64)
            bad = not (np.isfinite(beta) & (beta >= 0) & (beta <= 1e6)).all()
        else:
            bad = isinstance(beta, bool) or not isinstance(beta, (int, float)) or not 0 <= beta <= 1e6
        if bad:
            raise RigFormatError(f"{where}: beta must lie in [0, 10^6] everywhere")
        fixed, free = _vertices(data, "fixed", n, where), _vertices(data, "free", n, where)
        if np.intersect1d(fixed, free).size:
            raise RigFormatError(f"{where}: vertex {int(np.intersect1d(fixed, free)[0])} is both fixed and free")
        return PhysicsSettings(n, *(_number(data, k, getattr(PhysicsSettings, k, None), where) for k in RANGES),
                               beta=beta if isinstance(beta, np.ndarray) else float(beta), fixed=fixed, free=free)

    return interpret(RigFormatError, where, FORM, read)


def read_physics(path: str | Path, vertices: int | None = None) -> PhysicsSettings:
    """Read a physics file; ``vertices``: the character's count, which its maps must match.

    Raises
    ------
    InputNotFoundError, RigFormatError
    """
    where = f"physics file {path}"
    settings = settings_from_json(read_json(path, RigFormatError, "physics file", FORM), where)
    if vertices is not None and settings.vertices != vertices:
        raise RigFormatError(f"{where} was painted on a character of {settings.vertices} vertices, this one has "
                             f"{vertices}; paint it on this character (physrig studio --character ...)")
    return settings


def write_physics(path: str | Path, settings: PhysicsSettings) -> None:
    """Write ``settings`` as a physics file (atomically)."""
    import json

    with atomic_output(path, "physics file") as tmp:
        tmp.write_text(json.dumps(settings.to_json()))
