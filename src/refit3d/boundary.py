"""Boundary points of a scanned surface: the projected-neighbour force test of paper 2.1.1.

Every point gets a k-neighbourhood from a kd-tree, a least-squares tangent plane (eq 1-2),
the projection of its neighbours onto that plane (eq 3-4), and the normalized projected
vectors (eq 5). A point whose neighbours are spread evenly around it is interior; one whose
neighbours sit on one side is a boundary point. The paper measures that by the components
of the summed unit vectors in a local frame (eq 6-7) against a threshold sigma; this module
implements that test exactly (``method="paper"``) and rotation-invariant alternatives that
are measured against it in ``benchmarks/bench_boundary.py`` (see BENCHMARKS.md).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from refit3d._validate import as_points
from refit3d.errors import InputError
from refit3d.neighbors import point_spacing

__all__ = [
    "DEFAULT_K",
    "DEFAULT_METHOD",
    "DEFAULT_SIGMA",
    "DEPTH_FACTOR",
    "METHODS",
    "STRIP_FACTOR",
    "BoundaryResult",
    "detect_boundary",
    "local_statistics",
    "method_score",
]

#: The boundary tests this module offers (see :func:`detect_boundary`).
METHODS = ("paper", "magnitude", "gap", "magnitude-depth", "gap-depth")
#: Default test; chosen by the sweep in BENCHMARKS.md ("boundary: method sweep").
DEFAULT_METHOD = "gap"
#: Default neighbourhood size per method (the best of each method in the sweep).
DEFAULT_K = {"paper": 30, "magnitude": 30, "gap": 30, "magnitude-depth": 20, "gap-depth": 20}
#: Default threshold per method, in the unit of that method's score (chosen by the sweep).
DEFAULT_SIGMA = {"paper": 0.25, "magnitude": 0.3, "gap": 0.2, "magnitude-depth": 0.2,
                 "gap-depth": 0.2}
#: Half width of the strip ahead of a point in which its depth is measured, units of h.
STRIP_FACTOR = 1.0
#: Largest depth of a boundary point for the "-depth" methods, units of h.
DEPTH_FACTOR = 1.0
#: Fewest points :func:`detect_boundary` accepts (a tangent plane needs a neighbourhood).
MIN_POINTS = 8


@dataclass(frozen=True, eq=False)
class BoundaryResult:
    """The boundary points of one cloud and the quantities the test was made on.

    Attributes
    ----------
    mask : ndarray of shape (N,), bool
        True for boundary points.
    score : ndarray of shape (N,), float64
        The test statistic of `method`; ``mask == score > sigma``.
    normals : ndarray of shape (N, 3), float64
        Unit normals of the least-squares tangent planes (eq 1-2); sign arbitrary.
    h : float
        Point spacing (:func:`refit3d.neighbors.point_spacing`), coordinate units.
    k : int
        Neighbours per point actually used.
    sigma : float
        Threshold actually used.
    method : str
        One of :data:`METHODS`.
    reason : str
        Empty, or why no boundary could be found (e.g. a flat line of points).
    """

    mask: np.ndarray
    score: np.ndarray
    normals: np.ndarray
    h: float
    k: int
    sigma: float
    method: str
    reason: str = ""

    @property
    def indices(self) -> np.ndarray:
        """Ascending int64 indices of the boundary points."""
        return np.flatnonzero(self.mask).astype(np.int64)


@dataclass(frozen=True, eq=False)
class LocalStatistics:
    """Per-point quantities of the projected k-neighbourhood (paper 2.1.1).

    Attributes
    ----------
    normals : (N, 3) float64
        Unit tangent-plane normals (eq 1-2).
    paper : (N,) float64
        ``max(|sum X_j|, |sum Y_j|) / K`` in the frame whose x axis points to the farthest
        projected neighbour (eq 6-7).
    magnitude : (N,) float64
        ``|sum_j u_j| / K`` for the unit projected vectors ``u_j`` (eq 5): the length of the
        mean force, independent of any frame.
    gap : (N,) float64
        Largest angle between consecutive projected neighbours around the point, divided by
        2 pi (0 .. 1; a half-plane neighbourhood gives about 0.5).
    depth : (N,) float64
        How far the surface continues beyond the point, coordinate units: with ``o`` the
        outward direction (minus the mean unit vector) and ``t`` its in-plane normal, the
        largest ``v_j . o`` over the projected neighbours with ``|v_j . t| < strip``
        (0 when none lies ahead). About 0 on the boundary, about the distance to the edge
        just inside it, and large in the interior.
    planarity : (N,) float64
        ``lambda_min / (lambda_0 + lambda_1 + lambda_2)`` of the neighbourhood's scatter
        matrix (0 for a plane, 1/3 for an isotropic blob).
    """

    normals: np.ndarray
    paper: np.ndarray
    magnitude: np.ndarray
    gap: np.ndarray
    depth: np.ndarray
    planarity: np.ndarray


def _frames(normals: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors completing each normal to a right-handed orthonormal frame."""
    a = np.zeros_like(normals)
    # Pick the coordinate axis least aligned with n, so the cross product is well conditioned.
    a[np.arange(len(normals)), np.argmin(np.abs(normals), axis=1)] = 1.0
    e1 = np.cross(normals, a)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normals, e1)
    return e1, e2


def _chunk_statistics(
    pts: np.ndarray, nb_idx: np.ndarray, rows: np.ndarray, strip: float
) -> tuple:
    """Statistics for the points ``rows`` whose neighbourhoods (self included) are `nb_idx`."""
    p = pts[rows]  # (c, 3)
    q = pts[nb_idx]  # (c, k+1, 3), the point itself among them
    # eq 1-2: the least-squares plane through the k+1 points. The smallest right singular
    # vector of A = [x y z 1] is, after eliminating a_4, the eigenvector of the smallest
    # eigenvalue of the centred scatter matrix.
    centred = q - q.mean(axis=1, keepdims=True)
    scatter = np.einsum("cki,ckj->cij", centred, centred)
    evals, evecs = np.linalg.eigh(scatter)
    n = evecs[:, :, 0]  # (c, 3) unit normals
    tot = evals.sum(axis=1)
    planarity = np.divide(evals[:, 0], tot, out=np.zeros(len(rows)), where=tot > 0)
    # eq 3-4: project the neighbours and the point onto the plane; the vectors P'_i M'_j are
    # the projections of M_j - P_i (the projection is linear).
    v = q - p[:, None, :]
    v -= np.einsum("cki,ci->ck", v, n)[:, :, None] * n[:, None, :]
    e1, e2 = _frames(n)
    x = np.einsum("cki,ci->ck", v, e1)
    y = np.einsum("cki,ci->ck", v, e2)
    r = np.hypot(x, y)
    scale = np.maximum(r.max(axis=1, keepdims=True), np.finfo(float).tiny)
    valid = r > 1e-9 * scale  # drops the point itself and exact duplicates
    cnt = np.maximum(valid.sum(axis=1), 1)
    rs = np.where(valid, r, 1.0)
    ux = np.where(valid, x / rs, 0.0)  # eq 5: unit projected vectors
    uy = np.where(valid, y / rs, 0.0)
    sx, sy = ux.sum(axis=1), uy.sum(axis=1)
    magnitude = np.hypot(sx, sy) / cnt
    # The paper's frame: x axis towards the farthest projected neighbour (eq 6-7).
    far = np.argmax(np.where(valid, r, -1.0), axis=1)
    fx = np.take_along_axis(ux, far[:, None], axis=1)[:, 0]
    fy = np.take_along_axis(uy, far[:, None], axis=1)[:, 0]
    px = sx * fx + sy * fy
    py = -sx * fy + sy * fx
    paper = np.maximum(np.abs(px), np.abs(py)) / cnt
    # Depth ahead: the outward direction o is opposite to the summed force.
    norm = np.maximum(np.hypot(sx, sy), np.finfo(float).tiny)
    ox, oy = -sx / norm, -sy / norm
    along = x * ox[:, None] + y * oy[:, None]
    lateral = np.abs(y * ox[:, None] - x * oy[:, None])
    ahead = valid & (lateral < strip)
    depth = np.maximum(np.where(ahead, along, 0.0).max(axis=1), 0.0)
    depth[np.hypot(sx, sy) <= 1e-9 * cnt] = np.inf  # balanced: no outward direction at all
    # Largest angular gap between consecutive projected neighbours.
    ang = np.where(valid, np.arctan2(uy, ux), np.inf)
    ang.sort(axis=1)
    nval = valid.sum(axis=1)
    first = ang[:, 0]
    last = np.take_along_axis(ang, np.maximum(nval - 1, 0)[:, None], axis=1)[:, 0]
    with np.errstate(invalid="ignore"):  # inf - inf past the valid neighbours
        d = np.diff(ang, axis=1)
    d[~np.isfinite(d)] = 0.0
    wrap = first + 2 * np.pi - last
    gap = np.maximum(d.max(axis=1, initial=0.0), wrap) / (2 * np.pi)
    gap[nval < 2] = 1.0
    return n, paper, magnitude, gap, depth, planarity


def local_statistics(
    points: np.ndarray,
    *,
    k: int,
    strip: float | None = None,
    chunk: int = 32768,
    tree: cKDTree | None = None,
) -> LocalStatistics:
    """Per-point normals and boundary statistics of the projected k-neighbourhoods.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    k : int
        Neighbours per point (the point itself excluded); clipped to N - 1.
    strip : float, optional
        Half width of the strip ahead of the point in which `depth` is measured; default
        ``STRIP_FACTOR * h``.
    chunk : int
        Points processed at once; memory is about ``chunk * (k + 1) * 100`` bytes.
    tree : cKDTree, optional
        A tree already built on `points`.

    Returns
    -------
    LocalStatistics

    References
    ----------
    Paper section 2.1.1, eq 1-7.
    """
    pts = as_points(points, name="points", min_points=3)
    n_pts = len(pts)
    k = int(min(k, n_pts - 1))
    if strip is None:
        strip = STRIP_FACTOR * point_spacing(pts)
    tree = cKDTree(pts) if tree is None else tree
    out_n = np.empty((n_pts, 3))
    outs = [np.empty(n_pts) for _ in range(5)]
    for start in range(0, n_pts, chunk):
        rows = np.arange(start, min(start + chunk, n_pts))
        _, nb = tree.query(pts[rows], k=k + 1, workers=-1)
        res = _chunk_statistics(pts, nb, rows, strip)
        out_n[rows] = res[0]
        for o, r in zip(outs, res[1:], strict=True):
            o[rows] = r
    return LocalStatistics(out_n, *outs)


def method_score(stats: LocalStatistics, method: str, h: float) -> np.ndarray:
    """The score of `method` from the local statistics (see :func:`detect_boundary`)."""
    base = {"paper": stats.paper, "magnitude": stats.magnitude, "gap": stats.gap,
            "magnitude-depth": stats.magnitude, "gap-depth": stats.gap}[method]
    if method.endswith("-depth"):
        # A point with surface continuing ahead of it is inside the band, not on the edge.
        return np.where(stats.depth < DEPTH_FACTOR * h, base, 0.0)
    return base


def detect_boundary(
    points: np.ndarray,
    *,
    k: int | None = None,
    sigma: float | None = None,
    method: str = DEFAULT_METHOD,
    chunk: int = 32768,
) -> BoundaryResult:
    """Boundary points of a surface point cloud (paper 2.1.1).

    Parameters
    ----------
    points : array_like of shape (N, 3)
        The cloud (any units). Not modified.
    k : int, optional
        Neighbours per point; default :data:`DEFAULT_K` of `method`.
    sigma : float, optional
        Threshold on the score; default :data:`DEFAULT_SIGMA` of `method`.
    method : {"paper", "magnitude", "gap", "magnitude-depth", "gap-depth"}
        ``"paper"``: the paper's test, ``max(|sum X_j|, |sum Y_j|) / K > sigma`` in the frame
        with the x axis towards the farthest projected neighbour (eq 6-7).
        ``"magnitude"``: ``|sum_j u_j| / K > sigma``, the length of the mean unit vector (the
        same force sum, rotation invariant). ``"gap"``: the largest angle between consecutive
        projected neighbours, as a fraction of the full turn, ``> sigma``. The ``"-depth"``
        variants also require that no neighbour lies ahead of the point (in the outward
        direction, minus the force sum) by :data:`DEPTH_FACTOR` ``* h`` or more within a
        strip of half width :data:`STRIP_FACTOR` ``* h``: that thins the band of points the
        force test finds to the outermost row. All are rotation invariant except "paper".
    chunk : int
        Points processed at once (bounds memory).

    Returns
    -------
    BoundaryResult

    Raises
    ------
    InputError
        Fewer than :data:`MIN_POINTS` points, non-finite values, an unknown `method`, or a
        non-positive `k` / `sigma`.

    References
    ----------
    Paper section 2.1.1, eq 1-7; the tests compared in BENCHMARKS.md.
    """
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    pts = as_points(points, name="points", min_points=MIN_POINTS)
    k = DEFAULT_K[method] if k is None else int(k)
    sigma = DEFAULT_SIGMA[method] if sigma is None else float(sigma)
    if k < 3:
        raise InputError(f"k: expected at least 3 neighbours, got {k}")
    if not sigma > 0:
        raise InputError(f"sigma: expected a positive threshold, got {sigma}")
    n_pts = len(pts)
    k = min(k, n_pts - 1)
    h = point_spacing(pts)
    extent = float(np.ptp(pts, axis=0).max())
    if h <= 0.0 or extent == 0.0:
        return BoundaryResult(
            np.zeros(n_pts, bool), np.zeros(n_pts), np.full((n_pts, 3), np.nan), 0.0, k,
            sigma, method, reason="all points coincide",
        )
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[1] <= 1e-9 * sv[0]:
        return BoundaryResult(
            np.zeros(n_pts, bool), np.zeros(n_pts), np.full((n_pts, 3), np.nan), h, k,
            sigma, method, reason="all points lie on a line: there is no surface",
        )
    stats = local_statistics(pts, k=k, strip=STRIP_FACTOR * h, chunk=chunk)
    score = method_score(stats, method, h)
    return BoundaryResult(score > sigma, score, stats.normals, h, k, sigma, method)
