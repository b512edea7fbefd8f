"""The physical-rigging energy: the simulated face, kept natural by the blendshape subspace.

    E(M, a) = ||M - (M0 + sum_i a_i B_i)||^2 + beta ||M - M_spring||^2      (Dinghuang Ji, *Physical based Rigging*)

Per frame, with the simulated surface ``M_spring``: ``a* = argmin_a ||B(a) - M_spring||^2``
over ``0 <= a <= 1`` (a bounded least-squares, its Gram matrix factored once), then
``M = (B(a*) + beta M_spring) / (1 + beta)`` — for each vertex, with ``beta`` a global
number or a per-vertex map. ``beta = 0`` keeps only what the subspace can express; a large
``beta`` lets the simulation through.
"""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np

from physrig import RigFormatError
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
        try:
            if path.suffix.lower() == ".npy":
                beta = np.load(path, allow_pickle=False).astype(np.float64)
            else:
                beta = _beta_regions(rig, json.loads(path.read_text()))
        except (OSError, ValueError, KeyError, TypeError) as exc:
            raise RigFormatError(
                f"cannot read the beta map {path}: {exc}; expected a .npy array of {n} values or JSON "
                '{"default": 1.0, "regions": [{"part": "skin", "beta": 2.0}, {"centre": [x, y, z], "radius": r, "beta": 4.0}]}'
            ) from None
    if beta.shape != (n,):
        raise RigFormatError(f"the beta map has {beta.size} values, the rig {n} vertices")
    if not np.isfinite(beta).all() or (beta < 0).any():
        raise RigFormatError("beta must be finite and >= 0 everywhere")
    return beta


def _beta_regions(rig: Rig, spec: dict) -> np.ndarray:
    beta = np.full(rig.n_vertices, float(spec.get("default", 1.0)))
    for region in spec.get("regions", []):
        value = float(region["beta"])
        if "part" in region:
            if region["part"] not in rig.part_names:
                raise KeyError(f"no part {region['part']!r} (the rig has {', '.join(rig.part_names)})")
            beta[rig.vertices_of_part(region["part"])] = value
        else:
            centre = np.asarray(region["centre"], dtype=np.float64)
            inside = np.linalg.norm(rig.neutral - centre, axis=1) <= float(region["radius"])
            beta[inside] = value
    return beta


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
