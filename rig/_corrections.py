"""Corrections that make the default head's face units read as the expressions they name.

Several of the ARKit face units the default head is built from move the skin so little, or
so unlike the expression, that MediaPipe's blendshape network (the reading physrig's fit
takes as its prior, and the only reference a user has for what "mouthPressLeft" looks
like) scores them as nothing, or as another shape: mouthPressLeft at weight 1 reads 0.05
(and as a smile). ``scripts/shape_corrections.py`` measures each such shape on renders of
the head and finds a small in-plane motion that, added to the shape, makes the network
read it (``rig/data/shape_corrections.json``); :func:`correct_shapes` adds it when the rig
is built. The motion is a sum of Gaussians in the distance along the skin from a few
control vertices, so it is smooth and does not leak across the mouth from one lip to the
other.
"""

from __future__ import annotations

import json
from importlib import resources

import numpy as np

from rig._falloff import edge_graph


def correction_table_bytes() -> bytes:
    """The shipped table's file, as stored (the rig's recipe carries its digest)."""
    return resources.files("rig").joinpath("data/shape_corrections.json").read_bytes()


def shape_corrections() -> dict:
    """The shipped corrections: shape name -> {"vertices", "offsets_mm", "sigma_m"}."""
    return {k: v for k, v in json.loads(correction_table_bytes()).items() if not k.startswith("_")}


def correction_weights(graph, vertices: np.ndarray, sigma: float) -> np.ndarray:
    """(n, C): each vertex's Gaussian weight exp(-g²/2σ²) in its distance g along the graph
    (:func:`rig._falloff.edge_graph`) from each control vertex (0 beyond 4σ or off the graph)."""
    from scipy.sparse.csgraph import dijkstra

    g = dijkstra(graph, indices=np.asarray(vertices), limit=4 * sigma)
    return np.exp(-np.where(np.isfinite(g), g, np.inf) ** 2 / (2 * sigma ** 2)).T


def correction_field(graph, n: int, entry: dict) -> np.ndarray:
    """(n, 3) metres: one shape's correction (in the image plane, x and y)."""
    W = correction_weights(graph, entry["vertices"], float(entry["sigma_m"]))
    field = np.zeros((n, 3))
    field[:, :2] = W @ (np.asarray(entry["offsets_mm"], dtype=np.float64) / 1000.0)
    return field


def correct_shapes(V: np.ndarray, F: np.ndarray, deltas: np.ndarray, names, corrections: dict,
                   sign: float = 1.0) -> np.ndarray:
    """``deltas`` (K, n, 3) with each shape of ``corrections`` given its correction over the
    skin triangles ``F`` (``sign`` -1 takes it away again)."""
    out = np.array(deltas, dtype=np.float64, copy=True)
    graph = edge_graph(V, F)
    for name, entry in corrections.items():
        out[list(names).index(name)] += sign * correction_field(graph, len(V), entry)
    return out


def uncorrected_deltas(rig) -> np.ndarray:
    """``rig``'s blendshapes (K, n, 3) with the shipped corrections taken away: the default
    head's face units as the build had them before :func:`correct_shapes`."""
    return correct_shapes(rig.neutral, rig.faces_of_part(rig.skin_part), rig.deltas, rig.names, shape_corrections(),
                          sign=-1.0)
