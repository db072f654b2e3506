"""Tangent planes and noise estimates on exact and noisy planes."""

from __future__ import annotations

import numpy as np
import pytest

from _helpers import debris
from refit3d import neighbors
from refit3d.joins import NORMAL_K_MAX, NORMAL_K_MIN, normal_neighbours


def _plane(sigma: float, n: int = 6000, seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Points of the plane with unit normal (1, 2, 2) / 3, noise sigma along the normal."""
    rng = np.random.default_rng(seed)
    normal = np.array([1.0, 2.0, 2.0]) / 3.0
    u = np.cross(normal, [0.0, 0.0, 1.0])
    u /= np.linalg.norm(u)
    v = np.cross(normal, u)
    st = rng.uniform(-30, 30, (n, 2))
    pts = st[:, :1] * u + st[:, 1:] * v + rng.normal(0, sigma, (n, 1)) * normal
    return pts, normal


def test_plane_normals_of_an_exact_plane():
    pts, normal = _plane(0.0)
    n = neighbors.plane_normals(pts, pts[:50], 6)
    np.testing.assert_allclose(np.abs(n @ normal), 1.0, atol=1e-9)


@pytest.mark.parametrize("sigma", [0.02, 0.1])
def test_surface_noise_recovers_the_noise_of_a_plane(sigma):
    pts, _ = _plane(sigma)
    assert neighbors.surface_noise(pts) == pytest.approx(sigma, rel=0.12)


def test_surface_noise_of_exact_points_is_zero():
    pts, _ = _plane(0.0)
    assert neighbors.surface_noise(pts) < 1e-9


def test_normal_neighbours_grow_with_the_noise_as_its_two_thirds_power():
    h = 1.0
    assert normal_neighbours(0.0, h) == NORMAL_K_MIN
    assert normal_neighbours(0.05, h) == NORMAL_K_MIN
    assert normal_neighbours(0.4, h) == round(NORMAL_K_MIN * 8 ** (2 / 3))  # 24
    assert normal_neighbours(100.0, h) == NORMAL_K_MAX
    # scale free: the same ratio sigma / h gives the same k
    assert normal_neighbours(2.0, 10.0) == normal_neighbours(0.2, 1.0)


@pytest.mark.parametrize("sigma", [0.0, 0.1])
def test_outlier_mask_drops_debris_and_keeps_the_surface_and_its_edge(sigma):
    pts, _ = _plane(sigma)  # a square patch: its edge points have half a disc of neighbours
    h = neighbors.point_spacing(pts)
    junk = debris(pts, 40, clearance=8 * h)
    keep = neighbors.outlier_mask(np.vstack([pts, junk]))
    assert keep[: len(pts)].all()
    assert not keep[len(pts):].any()


def test_outlier_mask_keeps_a_sparsely_scanned_region():
    # one half of the patch sampled at a sixteenth of the density: every d_k there is four
    # times the median, yet its neighbours are as sparse
    pts, _ = _plane(0.0, n=16000)
    sparse = pts[:, 0] > 0
    rng = np.random.default_rng(1)
    pts = pts[~sparse | (rng.random(len(pts)) < 1 / 16)]
    assert neighbors.outlier_mask(pts).mean() > 0.999
