"""Helpers shared by several test modules (imported as ``from _helpers import ...``)."""

from __future__ import annotations

import numpy as np
from scipy.spatial.transform import Rotation


def rigid(seed: int, scale: float = 1.0) -> np.ndarray:
    """A random rigid motion (4, 4): uniform rotation, Gaussian translation of `scale`."""
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = rng.normal(scale=scale, size=3)
    return T


def debris(points: np.ndarray, n: int, clearance: float, seed: int = 0) -> np.ndarray:
    """`n` points scattered over the bounding box of `points`, each `clearance` or more off
    them: stray scan points."""
    from scipy.spatial import cKDTree

    rng = np.random.default_rng(seed)
    lo, hi = points.min(axis=0) - clearance, points.max(axis=0) + clearance
    tree = cKDTree(points)
    out = np.empty((0, 3))
    while len(out) < n:
        q = rng.uniform(lo, hi, (4 * n, 3))
        out = np.vstack([out, q[tree.query(q)[0] >= clearance]])
    return out[:n]
