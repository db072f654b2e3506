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
