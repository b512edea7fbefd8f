"""Head and body poses used across the pipeline's commands."""

from __future__ import annotations

import numpy as np


def view_pose(yaw_deg: float, pitch_deg: float) -> np.ndarray:
    """A rigid pose (4, 4): yaw about +Y, then pitch about +X, about the origin."""
    a, b = np.radians(yaw_deg), np.radians(pitch_deg)
    Ry = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    Rx = np.array([[1, 0, 0], [0, np.cos(b), -np.sin(b)], [0, np.sin(b), np.cos(b)]])
    P = np.eye(4)
    P[:3, :3] = Rx @ Ry
    return P
