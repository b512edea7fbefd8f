"""The physical-rigging energy: the simulated face, kept natural by the blendshape subspace.

    E(M, a) = ||M - (M0 + sum_i a_i B_i)||^2 + beta ||M - M_spring||^2      (Dinghuang Ji, *Physical based Rigging*)

Per frame, with the simulated surface ``M_spring``: ``a* = argmin_a ||B(a) - M_spring||^2``
over ``0 <= a <= 1`` (a bounded least-squares, its Gram matrix factored once), then
``M = (B(a*) + beta M_spring) / (1 + beta)`` — for each vertex, with ``beta`` a global
number or a per-vertex map. ``beta = 0`` keeps only what the subspace can express; a large
``beta`` lets the simulation through.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

from physrig import RigFormatError
from physrig.files import DATA_ERRORS, check_input, interpret, read_json
from rig._fit import bounded_qp
from rig._rig import Rig


def beta_map(rig: Rig, spec: float | str | Path | np.ndarray) -> np.ndarray:
    """A per-vertex ``beta`` (n,) from a number, an array (n,), a ``.npy`` file, or a JSON file
    ``{"default": b, "regions": [{"part": "eye_left", "beta": 0}, {"centre": [x, y, z],
    "radius": r, "beta": 4}]}`` (later regions override earlier ones; rig space, metres).

    Raises
    ------
    RigFormatError
        If the map has the wrong length, a negative value, or the file cannot be read.
    """
    n = rig.n_vertices
    if isinstance(spec, (int, float, np.floating)):
        beta = np.full(n, float(spec))
    elif isinstance(spec, np.ndarray):
        beta = np.asarray(spec, dtype=np.float64)
    else:
        path = Path(spec)
        form = ('{"default": 1.0, "regions": [{"part": "skin", "beta": 2.0}, {"centre": [x, y, z], "radius": r, '
                '"beta": 4.0}]}')
        if path.suffix.lower() == ".npy":
            beta = _read_npy(path, n)
        else:
            spec = read_json(path, RigFormatError, "beta map", form)
            beta = interpret(RigFormatError, f"cannot read the beta map {path}", form, lambda: _beta_regions(rig, spec))
    if beta.shape != (n,):
        raise RigFormatError(f"the beta map has {beta.size} values, the rig {n} vertices")
    if not np.isfinite(beta).all() or (beta < 0).any():
        raise RigFormatError("beta must be finite and >= 0 everywhere")
    return beta


def _read_npy(path: Path, n: int) -> np.ndarray:
    """A ``.npy`` β map of ``n`` numbers, its header checked before its data is read."""
    what = f"the beta map {path}"
    check_input(path, "beta map")
    try:
        with open(path, "rb") as fh:
            version = np.lib.format.read_magic(fh)
            header = (np.lib.format.read_array_header_1_0 if version == (1, 0) else np.lib.format.read_array_header_2_0)
            shape, fortran, dtype = header(fh)
            if dtype.kind not in "biuf" or shape != (n,):
                raise RigFormatError(f"{what} holds {dtype} of shape {shape}; expected {n} numbers, one a vertex")
            return np.fromfile(fh, dtype=dtype, count=n).astype(np.float64)
    except (OSError, *DATA_ERRORS) as exc:
        raise RigFormatError(f"cannot read {what}: not a .npy array or damaged ({exc}); save it with numpy.save") from None


def _beta_regions(rig: Rig, spec: dict) -> np.ndarray:
    if not isinstance(spec, dict):
        raise TypeError(f"the map is a JSON {type(spec).__name__}, not an object")
    beta = np.full(rig.n_vertices, _number(spec.get("default", 1.0), "default"))
    regions = spec.get("regions", [])
    if not isinstance(regions, list):
        raise TypeError("'regions' is not a list")
    for i, region in enumerate(regions):
        if not isinstance(region, dict) or "beta" not in region:
            raise TypeError(f"region {i} is not an object with a 'beta'")
        value = _number(region["beta"], f"region {i}'s beta")
        if "part" in region:
            if region["part"] not in rig.part_names:
                raise RigFormatError(f"the beta map's region {i} names part {region['part']!r}; the rig has "
                                     f"{', '.join(rig.part_names)}")
            beta[rig.vertices_of_part(region["part"])] = value
        else:
            if "centre" not in region or "radius" not in region:
                raise TypeError(f"region {i} needs a 'part', or a 'centre' [x, y, z] and a 'radius'")
            centre = np.asarray(region["centre"], dtype=np.float64)
            if centre.shape != (3,) or not (np.abs(centre) < 1e6).all():
                raise TypeError(f"region {i}'s centre is not [x, y, z] (finite, in metres)")
            inside = np.linalg.norm(rig.neutral - centre, axis=1) <= _number(region["radius"], f"region {i}'s radius")
            beta[inside] = value
    return beta


def _number(value, what: str) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise TypeError(f"{what} is {value!r}, not a number")
    return float(value)


class PhysicalRigging:
    """Minimizes the physical-rigging energy frame by frame for one rig.

    Parameters
    ----------
    rig : Rig
        ``M0`` and the blendshapes ``B_i``.
    beta : float or ndarray (n,)
        The weight of the physical term, global or per vertex (see :func:`beta_map`).
    """

    def __init__(self, rig: Rig, beta: float | np.ndarray = 1.0) -> None:
        self.rig = rig
        self.beta = beta_map(rig, beta)
        K = len(rig.names)
        B = rig.deltas.reshape(K, -1)  # (K, 3n): B^T
        G = B @ B.T
        ridge = 1e-12 * max(float(np.trace(G)) / max(K, 1), 1e-30)
        self._G = G + ridge * np.eye(K)  # shapes that do not move (a zero delta) stay at 0
        self._weights = np.zeros(K)

    def project(self, M_spring: np.ndarray) -> np.ndarray:
        """``a* = argmin_{0<=a<=1} ||B(a) - M_spring||^2`` (K,), warm-started from the last frame."""
        g = self.rig.sparse_deltas @ (np.asarray(M_spring, dtype=np.float64) - self.rig.neutral).reshape(-1)
        self._weights = bounded_qp(self._G, g, self._weights)
        return self._weights.copy()

    def combine(self, M_spring: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """The energy's minimizer for one frame.

        Parameters
        ----------
        M_spring : ndarray, float64, (n, 3)
            The simulated surface, rig space, metres.

        Returns
        -------
        M : ndarray, float64, (n, 3)
            ``(B(a*) + beta M_spring) / (1 + beta)``.
        weights : ndarray, float64, (K,)
            ``a*``.
        """
        a = self.project(M_spring)
        subspace = self.rig.evaluate(a)
        b = self.beta[:, None]
        return (subspace + b * M_spring) / (1.0 + b), a
