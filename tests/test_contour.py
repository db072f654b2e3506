"""Tests of refit3d.contour (paper 2.1.2: ordering boundary points into contours)."""

from __future__ import annotations

import numpy as np
import pytest

from refit3d.boundary import detect_boundary
from refit3d.contour import Contour, order_contours
from refit3d.errors import InputError

H = 0.02  # point spacing of the synthetic bands below


def band(radius: float, *, width: int = 3, rng=None, centre=(0.0, 0.0),
         arc=(0.0, 2 * np.pi)) -> np.ndarray:
    """Points of a band `width` rows wide along a circle (or an arc), spacing about H/1.5."""
    rng = np.random.default_rng(rng)
    step = H / 1.5
    n = int(radius * (arc[1] - arc[0]) / step)
    out = []
    for row in range(width):
        t = arc[0] + (np.arange(n) + rng.uniform(-0.3, 0.3, n) + 0.5 * row) * step / radius
        r = radius - row * step * 0.8 + rng.normal(0, 0.1 * step, n)
        out.append(np.column_stack([centre[0] + r * np.cos(t), centre[1] + r * np.sin(t),
                                    np.zeros(n)]))
    return np.concatenate(out)


def angles(p: np.ndarray, centre=(0.0, 0.0)) -> np.ndarray:
    return np.unwrap(np.arctan2(p[:, 1] - centre[1], p[:, 0] - centre[0]))


def assert_monotone_loop(p: np.ndarray, centre=(0.0, 0.0)):
    """Ordered points go once around the centre, never stepping back."""
    a = angles(p, centre)
    d = np.diff(np.r_[a, a[0] + np.sign(a[-1] - a[0]) * 2 * np.pi])
    assert np.all(np.sign(d) == np.sign(d.sum())), np.sort(d)[:5]
    assert abs(d.sum()) == pytest.approx(2 * np.pi, abs=1e-6)


def test_band_of_a_circle_is_one_closed_monotone_loop():
    pts = band(1.0, rng=0)
    cs = order_contours(pts, np.arange(len(pts)), h=H)
    assert len(cs) == 1
    c = cs[0]
    assert isinstance(c, Contour) and c.closed and c.indices.dtype == np.int64
    assert len(set(c.indices.tolist())) == len(c)
    q = pts[c.indices]
    assert_monotone_loop(q)
    # Thinned to one point per step of about h along the curve, on the band's middle.
    step = np.linalg.norm(np.diff(q, axis=0), axis=1)
    assert step.max() < 2.5 * H
    assert len(c) == pytest.approx(2 * np.pi / H, rel=0.4)
    r = np.linalg.norm(q[:, :2], axis=1)
    # On the band's centre line: the middle row, not zigzagging from side to side.
    lateral = np.abs(r - (1.0 - H / 1.5 * 0.8))
    assert lateral.max() < 0.8 * H and np.median(lateral) < 0.2 * H
    assert c.length(pts) == pytest.approx(2 * np.pi * (1 - H / 1.5 * 0.8), rel=0.1)


def test_outer_loop_and_hole_apart_longest_first():
    pts = np.concatenate([band(1.0, rng=1), band(0.4, rng=2)])
    cs = order_contours(pts, np.arange(len(pts)), h=H)
    assert [c.closed for c in cs] == [True, True]
    r0 = np.linalg.norm(pts[cs[0].indices, :2], axis=1)
    r1 = np.linalg.norm(pts[cs[1].indices, :2], axis=1)
    assert r0.min() > 0.9 and r1.max() < 0.5
    assert_monotone_loop(pts[cs[0].indices])
    assert_monotone_loop(pts[cs[1].indices])


def test_stray_points_are_dropped():
    rng = np.random.default_rng(3)
    ring = band(1.0, rng=4)
    strays = rng.uniform(-0.6, 0.6, (15, 3)) * [1, 1, 0]
    pts = np.concatenate([ring, strays])
    cs = order_contours(pts, np.arange(len(pts)), h=H)
    assert len(cs) == 1 and cs[0].closed
    assert np.all(cs[0].indices < len(ring))


def test_small_gap_bridged_large_gap_left_open():
    small = band(1.0, arc=(0.0, 2 * np.pi - 2.0 * H), rng=5)
    c = order_contours(small, np.arange(len(small)), h=H)
    assert len(c) == 1 and c[0].closed
    # A gap of 1 rad (50 h) on a loop: an open curve whose ends are the ends of the arc.
    big = band(1.0, arc=(0.0, 2 * np.pi - 1.0), rng=6)
    c = order_contours(big, np.arange(len(big)), h=H)
    assert len(c) == 1 and not c[0].closed
    a = np.arctan2(big[c[0].indices, 1], big[c[0].indices, 0]) % (2 * np.pi)
    assert {round(a[0], 1), round(a[-1], 1)} <= {0.0, round(2 * np.pi - 1.0, 1), 0.1,
                                                 round(2 * np.pi - 1.1, 1)}
    d = np.diff(np.unwrap(a))
    assert np.all(np.sign(d) == np.sign(d[0]))


def test_spur_off_a_loop_is_cut():
    ring = band(1.0, rng=7)
    spur = np.column_stack([np.linspace(0.97, 0.75, 12), np.zeros(12), np.zeros(12)])
    pts = np.concatenate([ring, spur])
    cs = order_contours(pts, np.arange(len(pts)), h=H)
    assert cs[0].closed
    assert np.linalg.norm(pts[cs[0].indices, :2], axis=1).min() > 0.9
    assert_monotone_loop(pts[cs[0].indices])


def test_point_order_and_index_subset_invariance():
    rng = np.random.default_rng(8)
    ring = np.concatenate([band(1.0, rng=9), band(0.4, rng=10)])
    interior = rng.uniform(-0.5, 0.5, (500, 3)) * [1, 1, 0] + [0, 0, 1]
    pts = np.concatenate([ring, interior])
    bidx = np.arange(len(ring))
    ref = order_contours(pts, bidx, h=H)
    perm = rng.permutation(len(pts))
    inv = np.empty_like(perm)
    inv[perm] = np.arange(len(perm))
    got = order_contours(pts[perm], rng.permutation(inv[bidx]), h=H)
    assert len(got) == len(ref)
    for a, b in zip(ref, got, strict=True):
        assert a.closed == b.closed
        np.testing.assert_array_equal(pts[a.indices], pts[perm][b.indices])
    # Repeated indices are ignored.
    again = order_contours(pts, np.r_[bidx, bidx[:100]], h=H)
    np.testing.assert_array_equal(again[0].indices, ref[0].indices)


def test_rotation_moves_the_contour_with_the_cloud():
    ring = band(1.0, rng=11)
    q, _ = np.linalg.qr(np.random.default_rng(12).normal(size=(3, 3)))
    ref = order_contours(ring, np.arange(len(ring)), h=H)[0]
    got = order_contours(ring @ q.T, np.arange(len(ring)), h=H)[0]
    assert got.closed and len(got) == pytest.approx(len(ref), rel=0.05)
    assert_monotone_loop((ring @ q.T @ q)[got.indices])


def test_with_detected_boundary_of_a_disc_with_a_hole():
    n = 8000
    i = np.arange(n) + 0.5
    r = np.sqrt(0.16 + 0.84 * i / n)
    t = i * np.pi * (3 - np.sqrt(5))
    pts = np.column_stack([r * np.cos(t), r * np.sin(t), np.zeros(n)])
    b = detect_boundary(pts)
    cs = order_contours(pts, b.indices, h=b.h)
    assert len(cs) == 2 and cs[0].closed and cs[1].closed
    assert_monotone_loop(pts[cs[0].indices])
    assert_monotone_loop(pts[cs[1].indices])


def test_synthetic_fragments_have_one_closed_outer_loop():
    synth = pytest.importorskip("refit3d.synth")
    from scipy.spatial import cKDTree

    v = synth.make_broken_vessel(shape="lobed", pieces=3, noise=0.001, points=9000, seed=4)
    h = v.ground_truth["h"]
    for (_, pts), rec in zip(v.pieces, v.ground_truth["pieces"], strict=True):
        b = detect_boundary(pts)
        cs = order_contours(pts, b.indices, h=b.h)
        assert cs[0].closed
        true = pts[rec["boundary_indices"]]
        covered = cKDTree(pts[cs[0].indices]).query(true)[0] <= 3 * h
        assert covered.mean() >= 0.9


# ------------------------------------------------------------------ bad input


def test_empty_and_too_few_boundary_points_give_no_contour():
    pts = band(1.0, rng=13)
    assert order_contours(pts, np.array([], dtype=np.int64), h=H) == []
    assert order_contours(pts, np.arange(5), h=H) == []  # fewer than min_points
    assert len(order_contours(pts, np.arange(5), h=H, min_points=3)) == 1


def test_bad_arguments():
    pts = band(1.0, rng=14)
    with pytest.raises(InputError, match=r"boundary_indices: values must lie in \[0, "):
        order_contours(pts, np.array([0, len(pts)]), h=H)
    with pytest.raises(InputError, match="boundary_indices: expected a 1-D integer array"):
        order_contours(pts, np.array([0.0, 1.0]), h=H)
    with pytest.raises(InputError, match="h: expected a positive point spacing"):
        order_contours(pts, np.arange(10), h=0.0)
    with pytest.raises(InputError, match="max_gap: expected a positive distance"):
        order_contours(pts, np.arange(10), h=H, max_gap=-1.0)
    with pytest.raises(InputError, match=r"expected an array of shape \(N, 3\)"):
        order_contours(pts[:, :2], np.arange(10), h=H)


def test_duplicates_and_collinear_points():
    pts = band(1.0, rng=15)
    doubled = np.concatenate([pts, pts])
    cs = order_contours(doubled, np.arange(len(doubled)), h=H)
    assert len(cs) == 1 and cs[0].closed
    assert np.all(cs[0].indices < len(pts))  # of two equal points the smaller index is kept
    line = np.column_stack([np.linspace(0, 1, 100), np.zeros(100), np.zeros(100)])
    cs = order_contours(line, np.arange(100), h=0.01)
    assert len(cs) == 1 and not cs[0].closed
    x = line[cs[0].indices, 0]
    assert np.all(np.diff(x) > 0) and x[0] < 0.02 and x[-1] > 0.98
