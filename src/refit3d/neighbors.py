"""k-neighbourhoods on a kd-tree, and the point spacing ``h`` every default scales with."""

from __future__ import annotations

import numpy as np
from scipy.spatial import cKDTree

from refit3d._validate import as_points

__all__ = ["OUTLIER_PART", "OUTLIER_RATIO", "SPACING_K", "knn", "outlier_mask",
           "plane_normals", "point_spacing", "surface_noise"]

#: The neighbour rank whose median distance defines the spacing ``h`` (DESIGN.md,
#: "Units and scale"). Six neighbours make about one ring around a point on a surface.
SPACING_K = 6


def knn(
    points: np.ndarray, k: int, *, tree: cKDTree | None = None
) -> tuple[np.ndarray, np.ndarray]:
    """The `k` nearest neighbours of every point, the point itself excluded (paper 2.1.1).

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    k : int
        Neighbours per point; clipped to N - 1.
    tree : cKDTree, optional
        A tree already built on `points`.

    Returns
    -------
    dist : ndarray of shape (N, k), float64
        Distances, ascending along each row.
    idx : ndarray of shape (N, k), int64
        Neighbour indices into `points`.
    """
    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    k = int(min(k, n - 1))
    if k < 1:
        return np.empty((n, 0)), np.empty((n, 0), dtype=np.int64)
    tree = cKDTree(pts) if tree is None else tree
    dist, idx = tree.query(pts, k=k + 1, workers=-1)
    # Row i lists i itself first unless duplicates tie with it: drop i wherever it is.
    self_col = idx == np.arange(n)[:, None]
    has_self = self_col.any(axis=1)
    drop = np.where(has_self, np.argmax(self_col, axis=1), k)
    keep = np.ones_like(idx, dtype=bool)
    keep[np.arange(n), drop] = False
    return dist[keep].reshape(n, k), idx[keep].reshape(n, k).astype(np.int64)


def point_spacing(points: np.ndarray, *, k: int = SPACING_K) -> float:
    """The spacing ``h``: the median distance from a point to its `k`-th nearest neighbour.

    Every length default of refit3d is a multiple of ``h`` (DESIGN.md).

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    k : int
        Neighbour rank.

    Returns
    -------
    h : float
        Same unit as the coordinates; > 0 unless all points coincide.
    """
    pts = as_points(points, name="points", min_points=2)
    dist, _ = knn(pts, k)
    h = float(np.median(dist[:, -1]))
    if h <= 0.0:
        nz = dist[dist > 0]
        h = float(np.median(nz)) if nz.size else 0.0
    return h


#: A point is an outlier when its distance to its ``SPACING_K``-th neighbour exceeds this
#: multiple of the median of the same distance over those neighbours (:func:`outlier_mask`).
#: On the synthetic vessels the ratio stays below 2.1 at every point (noise up to 0.4 % of
#: the diameter, boundary points included); on the two Stanford bunny scans in
#: ``shared/data`` below 3.9, with 2 of 80,353 points above 3 (one-off measurements,
#: BENCHMARKS.md, tenth session's design measurements).
OUTLIER_RATIO = 4.0
#: A part of the cloud that links to the rest by no gap shorter than ``OUTLIER_RATIO``
#: spacings is debris when it holds less than this fraction of the points, or
#: ``SPACING_K`` points or fewer. The bunny scan ``bun000.ply`` has islands of 889, 388
#: and 106 points (real surface seen apart: kept) and of 11 and fewer (speckle; a one-off
#: look, BENCHMARKS.md, tenth session's design measurements).
OUTLIER_PART = 0.001


def outlier_mask(points: np.ndarray, *, k: int = SPACING_K,
                 ratio: float = OUTLIER_RATIO) -> np.ndarray:
    """Which points lie on the scanned surface, and which float off it (scan debris).

    Two tests on the `k` nearest neighbours, ``d_k`` the distance to the `k`-th:

    - *local density*: point i is an outlier when ``d_k(i) > ratio * median_j d_k(j)``
      over its neighbours j. A point more than ``ratio`` spacings off the surface, alone
      or in a clump of fewer than about ``k / 2``, fails it; a sparsely scanned region
      does not, since its neighbours are as sparse as it is (a threshold on ``d_k`` alone
      would cut it); a boundary point, with half a disc of neighbours, has a ratio of
      about 1.4;
    - *connection*: links to neighbours closer than ``ratio * h`` (h the median ``d_k``)
      split the cloud into parts; a part with less than ``OUTLIER_PART`` of the points
      (or `k` points or fewer) is debris: a field of stray points, each of whose neighbours
      is as stray as it is, passes the first test.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    k : int
        Neighbour rank (``SPACING_K``: the one that defines the spacing h).
    ratio : float
        Largest local ratio of a surface point, and longest link in spacings
        (``OUTLIER_RATIO``).

    Returns
    -------
    keep : ndarray of shape (N,), bool
        True on the surface; all True when there are `k` points or fewer.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pts = np.asarray(points, dtype=np.float64)
    n = len(pts)
    if n <= k:
        return np.ones(n, dtype=bool)
    dist, idx = knn(pts, k)
    dk = dist[:, -1]
    keep = dk <= ratio * np.median(dk[idx], axis=1)
    link = dist <= ratio * np.median(dk)
    rows = np.repeat(np.arange(n), k).reshape(n, k)[link]
    graph = coo_matrix((np.ones(len(rows)), (rows, idx[link])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    size = np.bincount(label)
    return keep & (size[label] >= min(max(OUTLIER_PART * n, k + 1), size.max()))


def plane_normals(points: np.ndarray, query: np.ndarray, k: int, *,
                  tree: cKDTree | None = None) -> np.ndarray:
    """Unit normals of the least-squares planes through the `k` points nearest each query.

    The tangent plane of paper eq 1-2 on a small neighbourhood. Near a boundary every
    neighbourhood is one-sided, and its plane is the tangent plane of a point further
    inside, tilted by the surface's curvature times that distance: a small `k` keeps the
    tilt small where a seam's surfaces must continue each other.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    query : ndarray of shape (Q, 3), float64
    k : int
        Points per plane (clipped to N; at least 3 are needed).
    tree : cKDTree, optional
        A tree already built on `points`.

    Returns
    -------
    normals : ndarray of shape (Q, 3), float64
        Sign arbitrary.
    """
    _, vec = _plane_fits(points, query, k, tree)
    return np.ascontiguousarray(vec[:, :, 0])


def _plane_fits(points: np.ndarray, query: np.ndarray, k: int,
                tree: cKDTree | None) -> tuple[np.ndarray, np.ndarray]:
    """Eigenvalues (ascending) and eigenvectors of the scatter of each query's k nearest."""
    return _local_planes(points, query, k, tree)[1:]


def _local_planes(points: np.ndarray, query: np.ndarray, k: int, tree: cKDTree | None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Centroid ``(Q, 3)``, and eigenvalues (ascending) and eigenvectors of the scatter, of
    each query's k nearest `points` (`tree` is built on `points`)."""
    pts = np.asarray(points, dtype=np.float64)
    q = np.asarray(query, dtype=np.float64).reshape(-1, 3)
    k = int(min(k, len(pts)))
    tree = cKDTree(pts) if tree is None else tree
    _, idx = tree.query(q, k=k, workers=-1)
    nb = pts[idx.reshape(len(q), k)]
    centre = nb.mean(axis=1)
    nb = nb - centre[:, None]
    return (centre, *np.linalg.eigh(np.einsum("qki,qkj->qij", nb, nb)))


def surface_noise(points: np.ndarray, *, k: int = 12, tree: cKDTree | None = None) -> float:
    """Robust estimate of the noise across a sampled surface, coordinate units.

    The median over the points of the RMS distance of each `k`-neighbourhood to its
    least-squares plane (eq 1-2), corrected for the three degrees of freedom of the fit.
    On a smooth surface sampled every ``h`` the curvature adds little at ``k = 12``: on the
    synthetic vessels the estimate is within 10 % of the true Gaussian noise from 0.05 h
    to 0.2 h.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    k : int
        Points per plane (> 3).
    tree : cKDTree, optional

    Returns
    -------
    sigma : float
        Standard deviation of the noise along the normal; 0 for exact samples.
    """
    pts = np.asarray(points, dtype=np.float64)
    k = int(min(k, len(pts)))
    if k <= 3:
        return 0.0
    lam, _ = _plane_fits(pts, pts, k, tree)
    return float(np.median(np.sqrt(np.maximum(lam[:, 0], 0.0) / (k - 3))))
