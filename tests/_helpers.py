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


def noisy_sheet(height, sigma: float = 0.02, seed: int = 0, side: int = 1):
    """Points of the sheet ``z = height(x, y)`` on the side ``side * y > 0`` of the x axis,
    on a jittered 0.5 grid with noise `sigma` along z; analytic normals; and its edge row
    at ``y = 0.25 side`` (the seam), x in [-12, 12]."""
    rng = np.random.default_rng(seed)
    x, y = np.meshgrid(np.arange(-15.0, 15.0 + 1e-9, 0.5), np.arange(0.25, 10.0, 0.5))
    x = x.ravel() + rng.uniform(-0.1, 0.1, x.size)
    y = side * (y.ravel() + rng.uniform(-0.1, 0.1, y.size))
    eps = 1e-4
    zx = (height(x + eps, y) - height(x - eps, y)) / (2 * eps)
    zy = (height(x, y + eps) - height(x, y - eps)) / (2 * eps)
    n = np.column_stack([-zx, -zy, np.ones_like(x)])
    pts = np.column_stack([x, y, height(x, y) + rng.normal(0.0, sigma, x.size)])
    g = np.arange(-12.0, 12.0 + 1e-9, 0.5)
    row = np.full_like(g, 0.25 * side)
    edge = np.column_stack([g, row, height(g, row)])
    return pts, n / np.linalg.norm(n, axis=1, keepdims=True), edge


def make_join(a: int, b: int, T: np.ndarray, score: float, check: str = "accepted",
              seam: tuple = (), *, curves: tuple = (0, 0)):
    """A :class:`refit3d.joins.Join` of fragments a and b (curves `curves`) with motion `T`
    (b -> a), `score`, `check` (accepted when ``"accepted"``) and `seam` (the stations of
    the two curves on it, when given); no LCS, no seam length."""
    from refit3d.joins import Join

    extra = {"seam": seam} if seam else {}
    return Join(a=a, b=b, curve_a=curves[0], curve_b=curves[1], transform=T, score=score,
                lcs_length=0, similarity=0.0, m=0, n=0, pairs=np.empty((0, 2), dtype=np.int64),
                rms=0.0, seam_length=0.0, accepted=check == "accepted", reason=check,
                check=check, **extra)
