"""Tests of refit3d.boundary (paper 2.1.1, eq 1-7) on analytic clouds and real scans."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
from scipy.spatial import cKDTree

from refit3d.boundary import (
    DEFAULT_METHOD,
    METHODS,
    BoundaryResult,
    detect_boundary,
    local_statistics,
)
from refit3d.errors import InputError
from refit3d.neighbors import point_spacing

GOLDEN = np.pi * (3.0 - np.sqrt(5.0))


def sunflower_disc(n: int, *, r_in: float = 0.0, rng=None, jitter: float = 0.3) -> np.ndarray:
    """A near-uniform (Vogel spiral) sample of the annulus r_in <= r <= 1 in z = 0."""
    rng = np.random.default_rng(rng)
    i = np.arange(n) + 0.5
    r = np.sqrt(r_in**2 + (1 - r_in**2) * i / n)
    t = i * GOLDEN
    p = np.column_stack([r * np.cos(t), r * np.sin(t), np.zeros(n)])
    sp = np.sqrt(np.pi * (1 - r_in**2) / n)
    p[:, :2] += rng.uniform(-jitter, jitter, (n, 2)) * sp
    p[:, :2] *= np.minimum(1.0, 1.0 / np.linalg.norm(p[:, :2], axis=1))[:, None]
    return p


def hemisphere(n: int, rng=None) -> np.ndarray:
    """Near-uniform sample of the unit hemisphere z >= 0 (open at z = 0)."""
    i = np.arange(n) + 0.5
    z = i / n
    t = i * GOLDEN
    s = np.sqrt(1 - z**2)
    return np.column_stack([s * np.cos(t), s * np.sin(t), z])


def random_rotation(rng) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


def edge_prf(pred: np.ndarray, dist_to_edge: np.ndarray, h: float) -> tuple[float, float]:
    """Precision: predicted points within 1.5 h of the edge (the tolerance of the benchmark,
    h, around a true band about h/2 wide); recall: points of the outermost row predicted."""
    precision = float(np.mean(dist_to_edge[pred] <= 1.5 * h)) if pred.any() else 0.0
    row = dist_to_edge <= 0.25 * h
    recall = float(np.mean(pred[row]))
    return precision, recall


def test_result_fields_and_normals_of_a_plane():
    pts = sunflower_disc(4000, rng=0)
    res = detect_boundary(pts)
    assert isinstance(res, BoundaryResult)
    assert res.method == DEFAULT_METHOD and res.reason == ""
    assert res.mask.shape == (4000,) and res.mask.dtype == bool
    assert res.score.shape == (4000,) and res.score.dtype == np.float64
    np.testing.assert_array_equal(res.mask, res.score > res.sigma)
    assert res.h == pytest.approx(point_spacing(pts))
    np.testing.assert_allclose(np.linalg.norm(res.normals, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.abs(res.normals[:, 2]), 1.0, atol=1e-9)  # plane z = 0
    np.testing.assert_array_equal(res.indices, np.flatnonzero(res.mask))


@pytest.mark.parametrize("method", METHODS)
def test_planar_disc_boundary_is_the_circle(method):
    pts = sunflower_disc(6000, rng=1)
    res = detect_boundary(pts, method=method)
    d = 1.0 - np.linalg.norm(pts[:, :2], axis=1)
    p, r = edge_prf(res.mask, d, res.h)
    assert r >= 0.95 and p >= 0.99, (method, p, r)
    # No interior point far from the edge.
    assert d[res.mask].max() <= 2 * res.h


def test_disc_with_hole_finds_both_circles():
    pts = sunflower_disc(8000, r_in=0.4, rng=2)
    res = detect_boundary(pts)
    r = np.linalg.norm(pts[:, :2], axis=1)
    d = np.minimum(1.0 - r, r - 0.4)
    p, rec = edge_prf(res.mask, d, res.h)
    assert p >= 0.99 and rec >= 0.95
    inner = res.mask & (r < 0.7)
    outer = res.mask & (r >= 0.7)
    # Both loops are found with similar densities (inner circumference 0.4 of the outer).
    assert 0.25 < inner.sum() / outer.sum() < 0.6


def test_hemisphere_rim_only():
    pts = hemisphere(6000)
    res = detect_boundary(pts)
    d = pts[:, 2]  # distance (along the surface, nearly) to the rim z = 0
    p, rec = edge_prf(res.mask, d, res.h)
    assert p >= 0.99 and rec >= 0.95
    # Normals of a sphere are radial.
    np.testing.assert_allclose(np.abs(np.sum(res.normals * pts, axis=1)), 1.0, atol=0.02)


def test_noisy_patch():
    rng = np.random.default_rng(3)
    n = 70
    g = (np.stack(np.meshgrid(np.arange(n), np.arange(n)), -1).reshape(-1, 2) + 0.5) / n
    g += rng.uniform(-0.3, 0.3, g.shape) / n
    z = 0.1 * np.sin(3 * g[:, 0]) * np.cos(2 * g[:, 1]) + rng.normal(0, 0.002, len(g))
    pts = np.column_stack([g, z])
    res = detect_boundary(pts)
    d = np.minimum(g, 1 - g).min(axis=1)
    p, rec = edge_prf(res.mask, d, res.h)
    assert p >= 0.95 and rec >= 0.9


@pytest.mark.parametrize("method", METHODS)
def test_rotation_and_point_order_invariance(method):
    rng = np.random.default_rng(4)
    pts = sunflower_disc(3000, r_in=0.3, rng=5)
    pts[:, 2] = 0.2 * pts[:, 0] ** 2  # curved
    ref = detect_boundary(pts, method=method)
    rot = random_rotation(rng)
    moved = pts @ rot.T + rng.normal(size=3) * 10
    perm = rng.permutation(len(pts))
    res = detect_boundary(moved[perm], method=method)
    np.testing.assert_allclose(res.score, ref.score[perm], atol=1e-7)
    stable = np.abs(ref.score[perm] - ref.sigma) > 1e-6
    np.testing.assert_array_equal(res.mask[stable], ref.mask[perm][stable])
    np.testing.assert_allclose(np.abs(np.sum(res.normals * (ref.normals[perm] @ rot.T), 1)), 1,
                               atol=1e-7)


def test_chunking_does_not_change_the_result():
    pts = sunflower_disc(2000, rng=6)
    a = detect_boundary(pts, chunk=100000)
    b = detect_boundary(pts, chunk=37)
    np.testing.assert_array_equal(a.score, b.score)


def _reference_statistics(pts: np.ndarray, k: int, rows: np.ndarray,
                          radius: float = np.inf) -> dict:
    """Brute-force, one point at a time, straight from eq 1-7 (and the gap); `magnitude`
    and `gap` over the neighbours within `radius` only."""
    tree = cKDTree(pts)
    out = {"paper": [], "magnitude": [], "gap": [], "normal": []}
    for i in rows:
        _, nb = tree.query(pts[i], k=k + 1)
        q = pts[nb]
        # eq 1-2: least-squares plane through the k + 1 points (centred SVD).
        _, _, vt = np.linalg.svd(q - q.mean(axis=0))
        n = vt[2]
        # eq 3-4: project onto the plane.
        proj = q - np.outer((q - q.mean(axis=0)) @ n, n)
        p_proj = proj[list(nb).index(i)]
        vecs = [proj[j] - p_proj for j in range(len(nb)) if nb[j] != i]
        far = max(vecs, key=np.linalg.norm)
        ex = far / np.linalg.norm(far)
        ey = np.cross(n, ex)
        unit = [v / np.linalg.norm(v) for v in vecs]  # eq 5
        sx = sum(u @ ex for u in unit)  # eq 6
        sy = sum(u @ ey for u in unit)  # eq 7
        out["paper"].append(max(abs(sx), abs(sy)) / len(unit))
        near = [u for u, j in zip(unit, [j for j in nb if j != i], strict=True)
                if np.linalg.norm(pts[j] - pts[i]) <= radius]
        out["magnitude"].append(np.linalg.norm(np.sum(near, axis=0)) / len(near))
        ang = np.sort([np.arctan2(u @ ey, u @ ex) for u in near])
        gaps = np.r_[np.diff(ang), ang[0] + 2 * np.pi - ang[-1]]
        out["gap"].append(gaps.max() / (2 * np.pi))
        out["normal"].append(n)
    return {key: np.asarray(v) for key, v in out.items()}


def test_vectorized_statistics_match_brute_force():
    rng = np.random.default_rng(7)
    pts = sunflower_disc(1500, r_in=0.3, rng=8)
    pts[:, 2] = 0.3 * pts[:, 0] * pts[:, 1] + rng.normal(0, 0.002, len(pts))
    k = 25
    st = local_statistics(pts, k=k)
    rows = rng.choice(len(pts), 150, replace=False)
    ref = _reference_statistics(pts, k, rows)
    np.testing.assert_allclose(st.paper[rows], ref["paper"], atol=1e-9)
    np.testing.assert_allclose(st.magnitude[rows], ref["magnitude"], atol=1e-9)
    np.testing.assert_allclose(st.gap[rows], ref["gap"], atol=1e-9)
    np.testing.assert_allclose(np.abs(np.sum(st.normals[rows] * ref["normal"], 1)), 1, atol=1e-9)
    # Neighbours beyond a radius do not count for the gap and the magnitude.
    radius = 2.0 * point_spacing(pts)
    st = local_statistics(pts, k=k, radius=radius)
    ref = _reference_statistics(pts, k, rows, radius=radius)
    np.testing.assert_allclose(st.magnitude[rows], ref["magnitude"], atol=1e-9)
    np.testing.assert_allclose(st.gap[rows], ref["gap"], atol=1e-9)
    assert np.any(np.abs(st.gap[rows] - _reference_statistics(pts, k, rows)["gap"]) > 0.01)


def test_depth_is_distance_to_a_straight_edge():
    # A square grid; points of column c have c grid steps of surface beyond them towards x=0.
    g = np.stack(np.meshgrid(np.arange(40.0), np.arange(40.0)), -1).reshape(-1, 2)
    pts = np.column_stack([g, np.zeros(len(g))])
    st = local_statistics(pts, k=30, strip=0.5)
    mid = (g[:, 1] > 10) & (g[:, 1] < 30)
    assert np.all(st.depth[mid & (g[:, 0] == 0)] == 0.0)
    np.testing.assert_allclose(st.depth[mid & (g[:, 0] == 1)], 1.0, rtol=0.03)
    assert np.all(st.depth[mid & (g[:, 0] == 2)] >= 1.95)
    assert np.all(st.depth[mid & (g[:, 0] >= 3) & (g[:, 0] <= 20)] >= 2.2)


def test_user_k_and_sigma_are_used():
    pts = sunflower_disc(3000, rng=9)
    res = detect_boundary(pts, method="paper", k=60, sigma=0.4)
    assert (res.k, res.sigma, res.method) == (60, 0.4, "paper")
    loose = detect_boundary(pts, method="paper", k=60, sigma=0.2)
    assert loose.mask.sum() > res.mask.sum()


# ------------------------------------------------------------------ bad input


def test_too_few_points():
    with pytest.raises(InputError, match="points: has 5 points, at least 8 are needed"):
        detect_boundary(np.random.default_rng(0).normal(size=(5, 3)))


def test_bad_shape_and_nan():
    with pytest.raises(InputError, match=r"expected an array of shape \(N, 3\), got \(10, 2\)"):
        detect_boundary(np.zeros((10, 2)))
    pts = sunflower_disc(100)
    pts[3, 0] = np.nan
    with pytest.raises(InputError, match="NaN or infinite"):
        detect_boundary(pts)


def test_bad_options():
    pts = sunflower_disc(100)
    with pytest.raises(InputError, match="method: expected one of"):
        detect_boundary(pts, method="nope")
    with pytest.raises(InputError, match="k: expected at least 3"):
        detect_boundary(pts, k=2)
    with pytest.raises(InputError, match="sigma: expected a positive threshold"):
        detect_boundary(pts, sigma=0.0)
    with pytest.raises(InputError, match="radius: expected a positive distance"):
        detect_boundary(pts, radius=-1.0)


def test_points_on_a_line_give_an_empty_result_that_says_why():
    t = np.linspace(0, 1, 200)
    res = detect_boundary(np.column_stack([t, 2 * t, -t]))
    assert not res.mask.any()
    assert "line" in res.reason


def test_coincident_points_give_an_empty_result_that_says_why():
    res = detect_boundary(np.ones((50, 3)))
    assert not res.mask.any() and "coincide" in res.reason


def test_duplicated_points_are_harmless():
    pts = sunflower_disc(3000, rng=10)
    doubled = np.concatenate([pts, pts])
    res = detect_boundary(doubled)
    assert np.all(np.isfinite(res.score)) and np.all(np.isfinite(res.normals))
    d = 1.0 - np.linalg.norm(doubled[:, :2], axis=1)
    p, rec = edge_prf(res.mask, d, point_spacing(pts))
    assert p >= 0.95 and rec >= 0.9
    # Both copies of a point get the same answer.
    np.testing.assert_array_equal(res.mask[:3000], res.mask[3000:])


# ------------------------------------------------------------------ real and synthetic data


def test_synthetic_fragment_f1():
    synth = pytest.importorskip("refit3d.synth")
    from refit3d.metrics import boundary_prf

    v = synth.make_broken_vessel(shape="bowl", pieces=3, noise=0.001, points=9000, seed=2)
    h = v.ground_truth["h"]
    for (_, pts), rec in zip(v.pieces, v.ground_truth["pieces"], strict=True):
        res = detect_boundary(pts)
        f1 = boundary_prf(res.indices, rec["boundary_indices"], pts, tol=h)[2]
        assert f1 >= 0.93, f1


BUNNY_DIR = Path(__file__).resolve().parents[2] / "shared" / "data" / "bunny"


def load_range_scan(path: Path) -> tuple[np.ndarray, np.ndarray]:
    """Points and true boundary of a range scan: a vertex is a boundary point when one of
    its four grid neighbours is an empty pixel or a vertex farther than 4 median grid edges
    (the data folder's README)."""
    import plyfile

    ply = plyfile.PlyData.read(str(path))
    v = ply["vertex"]
    pts = np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64)
    info = dict(line.split()[:2] for line in ply.obj_info if len(line.split()) >= 2)
    ncol, nrow = int(info["num_cols"]), int(info["num_rows"])
    cells = ply["range_grid"].data["vertex_indices"]
    grid = np.array([c[0] if len(c) else -1 for c in cells], np.int64).reshape(nrow, ncol)
    pairs = [(grid[:, :-1], grid[:, 1:]), (grid[:-1, :], grid[1:, :])]
    edges = [np.linalg.norm(pts[a[(a >= 0) & (b >= 0)]] - pts[b[(a >= 0) & (b >= 0)]], axis=1)
             for a, b in pairs]
    med = np.median(np.concatenate(edges))
    g = np.pad(grid, 1, constant_values=-1)
    c = g[1:-1, 1:-1]
    bnd = np.zeros(len(pts), bool)
    for dr, dc in [(0, 1), (1, 0), (0, -1), (-1, 0)]:
        b = g[1 + dr: nrow + 1 + dr, 1 + dc: ncol + 1 + dc]
        bnd[c[(c >= 0) & (b < 0)]] = True
        both = (c >= 0) & (b >= 0)
        far = np.linalg.norm(pts[c[both]] - pts[b[both]], axis=1) > 4 * med
        bnd[c[both][far]] = True
    return pts, np.flatnonzero(bnd)


@pytest.mark.parametrize("name", ["bun000", "bun045"])
def test_bunny_range_scan_f1(name):
    f = BUNNY_DIR / f"{name}.ply"
    if not f.is_file():
        pytest.skip(f"real scans not found in {BUNNY_DIR}")
    from refit3d.metrics import boundary_prf

    pts, true_idx = load_range_scan(f)
    res = detect_boundary(pts)
    f1 = boundary_prf(res.indices, true_idx, pts, tol=res.h)[2]
    assert f1 >= 0.85, f1
