"""A spring mesh's natural frequencies, and the stiffness and damping that give the ones an
animator asks for.

The free nodes' small oscillations about rest solve ``K v = ω² M v``: ``K = k K₁`` (``K₁``
the stiffness of springs of unit ``k``: ``L ⊗ I₃`` for ``vector`` springs, ``Σ u uᵀ`` along
each spring for ``length`` ones), so every mode's ``ω² = k λ`` with ``λ`` an eigenvalue of
``K₁ v = λ M v`` (scipy's ``eigsh``, shift-invert, for the lowest).

A face shell's spectrum is dense (each column of tissue between skin and skull rings on its
own, a little higher where the shell is thinner), and what a head's motion sets ringing is
not the lowest mode alone but the shape the tissue takes when the skull accelerates under
it: the static deflection ``u`` of ``K₁ u = M 1``. Its Rayleigh quotient ``λ_R = uᵀK₁u /
uᵀMu`` is the frequency that shape rings at (Rayleigh's method: the modes mixed as an
acceleration mixes them), and it is what :func:`tune` sets: ``k = (2π f)² / λ_R``. The
dashpots' damping matrix is ``(c / k) K`` (stiffness proportional), so a mode's damping ratio
is ``c ω / 2k``: ``c = 2 ζ k / ω_R`` gives the response the ratio ``ζ``.

Both are kept by content in ``$PHYSRIG_HOME/modes`` (a rig's shell is the same every run).
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import replace

import numpy as np
import scipy.sparse as sp

from physrig import UsageError
from physrig.io import atomic_output
from physrig.paths import cache_home
from rig._spring import SpringModel

#: Bumped when the eigenvalues' recipe changes.
MODES_RECIPE = 2


def _unit_stiffness(model: SpringModel) -> tuple[sp.csr_matrix, np.ndarray]:
    """The free nodes' stiffness for springs of unit ``k`` at rest, and the matching masses
    (a scalar problem per coordinate for ``vector`` springs, 3 coordinates a node for ``length``)."""
    free = np.flatnonzero(model.free)
    G = model.incidence
    if model.kind == "vector":
        L = (G.T @ sp.diags(model.weights) @ G).tocsr()
        return L[free][:, free], model.mass[free]
    e = G @ model.X
    u = e / np.linalg.norm(e, axis=1, keepdims=True)
    i, j = model.springs.T
    rows, cols, vals = [], [], []
    for a in range(3):
        for b in range(3):
            w = model.weights * u[:, a] * u[:, b]
            rows += [3 * i + a, 3 * j + a, 3 * i + a, 3 * j + a]
            cols += [3 * i + b, 3 * j + b, 3 * j + b, 3 * i + b]
            vals += [w, w, -w, -w]
    N = len(model.X)
    K = sp.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))), shape=(3 * N, 3 * N))
    dofs = (3 * free[:, None] + np.arange(3)).ravel()
    return K[dofs][:, dofs], np.repeat(model.mass[free], 3)


def _key(model: SpringModel, count: int) -> str:
    h = hashlib.sha256(f"modes {MODES_RECIPE} {model.kind} {count}".encode())
    for array in (model.X, model.springs, model.mass, model.boundary, model.weights):
        h.update(np.ascontiguousarray(array).tobytes())
    return h.hexdigest()[:24]


def _spectrum(model: SpringModel, count: int) -> dict:
    """The lowest ``count`` eigenvalues and the response's ``λ_R`` (the module's notes), cached."""
    path = cache_home() / "modes" / f"modes-{_key(model, count)}.json"
    try:
        found = json.loads(path.read_text())
        return {"eigenvalues": np.asarray(found["eigenvalues"], dtype=np.float64), "response": float(found["response"])}
    except (OSError, ValueError, KeyError, TypeError):
        pass
    from scipy.sparse.linalg import eigsh, splu

    K, m = _unit_stiffness(model)
    if K.shape[0] <= count + 1:  # too small for eigsh: all of them, densely
        w = np.linalg.eigvalsh(np.diag(1 / np.sqrt(m)) @ K.toarray() @ np.diag(1 / np.sqrt(m)))
        lam = np.sort(w)[:count]
    else:
        lam = np.sort(eigsh(K.tocsc(), k=count, M=sp.diags(m).tocsc(), sigma=0, which="LM",
                            return_eigenvectors=False))
    # The static deflection under a unit acceleration along each axis (one for vector springs).
    loads = np.ones((K.shape[0], 1)) if model.kind == "vector" else np.kron(np.ones((len(m) // 3, 1)), np.eye(3))
    u = splu(K.tocsc()).solve(m[:, None] * loads)
    response = float(np.einsum("ij,i,ij->", loads, m, u) / np.einsum("ij,i,ij->", u, m, u))
    try:
        with atomic_output(path, "modes cache") as tmp:
            tmp.write_text(json.dumps({"eigenvalues": [float(v) for v in lam], "response": response}))
    except OSError:  # a cache that cannot be written costs the next run the same second
        pass
    return {"eigenvalues": lam, "response": response}


def unit_eigenvalues(model: SpringModel, count: int = 3) -> np.ndarray:
    """The lowest ``count`` eigenvalues λ (s⁻² per N/m), ascending, of ``K₁ v = λ M v`` for the
    model's free nodes (a ``vector`` model's each stand for three modes, one per axis)."""
    return _spectrum(model, count)["eigenvalues"]


def unit_response(model: SpringModel) -> float:
    """``λ_R`` (s⁻² per N/m): the Rayleigh quotient of the tissue's deflection under a uniform
    acceleration, ``ω_R² = k λ_R`` (the module's notes)."""
    return _spectrum(model, 3)["response"]


def tune(model: SpringModel, frequency: float | None = None, damping_ratio: float | None = None) -> SpringModel:
    """``model`` with its stiffness set so that the tissue rings at ``frequency`` (Hz) after a
    head motion, and its damping so that that ringing has ``damping_ratio`` (the module's
    notes); None keeps the model's value.

    Raises
    ------
    UsageError
        For a frequency or ratio out of range.
    """
    if frequency is None and damping_ratio is None:
        return model
    lam = unit_response(model)
    k = model.stiffness
    if frequency is not None:
        if not 0 < frequency <= 1000:
            raise UsageError(f"--frequency must be above 0 and at most 1000 Hz, found {frequency}")
        k = (2 * math.pi * frequency) ** 2 / lam
    c = model.damping
    if damping_ratio is not None:
        if not 0 <= damping_ratio <= 10:
            raise UsageError(f"--damping-ratio must lie in [0, 10], found {damping_ratio}")
        c = 2 * damping_ratio * k / math.sqrt(k * lam)
    return replace(model, stiffness=float(k), damping=float(c))


def natural(model: SpringModel) -> tuple[float, float]:
    """The frequency (Hz) the tissue of ``model`` rings at after a head motion, and that
    ringing's damping ratio (the module's notes)."""
    lam = unit_response(model)
    omega = math.sqrt(model.stiffness * lam)
    return omega / (2 * math.pi), model.damping * omega / (2 * model.stiffness)
