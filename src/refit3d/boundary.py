"""Boundary points of a scanned surface: the projected-neighbour test of paper 2.1.1.

Every point gets a k-neighbourhood from a kd-tree, a least-squares tangent plane (eq 1-2),
the projection of its neighbours onto that plane (eq 3-4), and the normalized projected
vectors (eq 5). A point whose neighbours are spread evenly around it is interior; one whose
neighbours sit on one side is a boundary point. The paper measures that by the components
of the summed unit vectors in a local frame (eq 6-7) against a threshold sigma; this module
implements that test exactly (``method="paper"``) and rotation-invariant alternatives:

- ``"magnitude"``: the length of the summed unit vector (no frame);
- ``"gap"`` (default): the largest angle between angularly consecutive projected
  neighbours, as a fraction of the full turn;
- ``"magnitude-depth"``, ``"gap-depth"``: the same, keeping only points with no surface
  ahead of them (the outermost row of the band).

All but "paper" ignore neighbours farther than ``RADIUS_FACTOR * h`` (3 h): a gap wider
than that counts as open, which is what finds the slits and depth jumps of real range
scans. The default was chosen by the sweeps in ``benchmarks/bench_boundary.py`` (methods x k x
radius x sigma over 5 shapes x 4 noise levels and the two bunny scans, BENCHMARKS.md):
``gap``, radius 3 h, sigma = 0.1875 (a gap wider than 67.5 degrees) had the best worst-case
F1: 0.992 / 0.992 / 0.990 / 0.978 at noise 0 / 0.05 / 0.1 / 0.2 % of the diameter and 0.914
on the bunny, against 0.920 / 0.917 / 0.915 / 0.904 and 0.779 for the paper's test with
k = 60, sigma = 0.4. k = 40 and k = 60 tie there; k = 60 keeps the tangent planes stable
on dense clouds whose noise is large relative to the spacing (the 10^6-point comparison
with Open3D).

Everything is vectorized over chunks of points (batched 3x3 eigen-decompositions, matmul
projections), processed in the kd-tree's leaf order for memory locality, on all cores.
"""

from __future__ import annotations

import os
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from refit3d._validate import as_points
from refit3d.errors import InputError
from refit3d.neighbors import SPACING_K, point_spacing

__all__ = [
    "DEFAULT_K",
    "DEFAULT_METHOD",
    "DEFAULT_SIGMA",
    "DEPTH_FACTOR",
    "METHODS",
    "RADIUS_FACTOR",
    "STRIP_FACTOR",
    "BoundaryResult",
    "detect_boundary",
    "local_statistics",
    "method_score",
    "neighbourhoods",
    "spacing_from_neighbourhoods",
]

#: The boundary tests this module offers (see :func:`detect_boundary`).
METHODS = ("paper", "magnitude", "gap", "magnitude-depth", "gap-depth")
#: Default test; chosen by the sweep in BENCHMARKS.md ("boundary: method sweep").
DEFAULT_METHOD = "gap"
#: Default neighbourhood size per method (the best of each method in the sweep).
DEFAULT_K = {"paper": 30, "magnitude": 60, "gap": 60, "magnitude-depth": 60, "gap-depth": 60}
#: Default threshold per method, in the unit of that method's score (chosen by the sweep).
DEFAULT_SIGMA = {"paper": 0.25, "magnitude": 0.3, "gap": 0.1875, "magnitude-depth": 0.2,
                 "gap-depth": 0.15}
#: Neighbours farther than this (units of h) do not count for the tests other than "paper".
RADIUS_FACTOR = 3.0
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

    Fields not asked for (``need``) are None.

    Attributes
    ----------
    normals : (N, 3) float64
        Unit tangent-plane normals (eq 1-2), from all k neighbours.
    paper : (N,) float64
        ``max(|sum X_j|, |sum Y_j|) / K`` in the frame whose x axis points to the farthest
        projected neighbour (eq 6-7), over all k neighbours (the paper's test).
    magnitude : (N,) float64
        ``|sum_j u_j| / K`` for the unit projected vectors ``u_j`` (eq 5) of the neighbours
        within `radius`: the length of the mean force, independent of any frame.
    gap : (N,) float64
        Largest angle between consecutive projected neighbours within `radius` around the
        point, divided by 2 pi (0 .. 1; a half-plane neighbourhood gives about 0.5).
    depth : (N,) float64
        How far the surface continues beyond the point, coordinate units: with ``o`` the
        outward direction (minus the mean unit vector) and ``t`` its in-plane normal, the
        largest ``v_j . o`` over the projected neighbours with ``|v_j . t| < strip``
        (0 when none lies ahead, inf when the neighbours balance exactly).
    """

    normals: np.ndarray
    paper: np.ndarray | None
    magnitude: np.ndarray | None
    gap: np.ndarray | None
    depth: np.ndarray | None


def _frames(normals: np.ndarray) -> np.ndarray:
    """(c, 3, 2): two unit vectors completing each normal to an orthonormal frame."""
    a = np.zeros_like(normals)
    # Pick the coordinate axis least aligned with n, so the cross product is well conditioned.
    a[np.arange(len(normals)), np.argmin(np.abs(normals), axis=1)] = 1.0
    e1 = np.cross(normals, a)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(normals, e1)
    return np.stack([e1, e2], axis=2)


def _max_gap(ux: np.ndarray, uy: np.ndarray, use: np.ndarray) -> np.ndarray:
    """Largest angle between angularly consecutive unit vectors (rows), over ``use``."""
    ang = np.where(use, np.arctan2(uy, ux), np.inf)
    ang.sort(axis=1)
    cnt = use.sum(axis=1)
    last = np.take_along_axis(ang, np.maximum(cnt - 1, 0)[:, None], axis=1)[:, 0]
    with np.errstate(invalid="ignore"):  # inf - inf past the used neighbours
        d = np.diff(ang, axis=1)
        wrap = ang[:, 0] + 2 * np.pi - last
    d[~np.isfinite(d)] = 0.0
    gap = np.maximum(d.max(axis=1, initial=0.0), np.nan_to_num(wrap)) / (2 * np.pi)
    gap[cnt < 2] = 1.0  # nothing (or one point) around: as open as it gets
    return gap


def _chunk_statistics(
    pts: np.ndarray, nb: np.ndarray, dist: np.ndarray, rows: np.ndarray, *, radius: float,
    strip: float, need: frozenset,
) -> dict:
    """Statistics of the points ``rows`` with neighbourhoods `nb` (self included) at `dist`."""
    p = pts[rows]  # (c, 3)
    q = pts[nb]  # (c, k+1, 3), the point itself among them
    # eq 1-2: the least-squares plane through the k+1 points. Centring eliminates a_4 from
    # A a = 0; the smallest right singular vector of the centred A, i.e. the eigenvector of
    # the smallest eigenvalue of A^T A (the scatter matrix), is the normal.
    centred = q - q.mean(axis=1, keepdims=True)
    scatter = np.matmul(centred.transpose(0, 2, 1), centred)
    _, evecs = np.linalg.eigh(scatter)
    n = np.ascontiguousarray(evecs[:, :, 0])  # (c, 3) unit normals
    # eq 3-4: project onto the plane. In-plane coordinates of M_j - P_i in an orthonormal
    # frame (e1, e2) of the plane are those of the projected vector P'_i M'_j.
    xy = np.matmul(q - p[:, None, :], _frames(n))  # (c, k+1, 2)
    x, y = xy[..., 0], xy[..., 1]
    r = np.hypot(x, y)
    scale = np.maximum(r.max(axis=1, keepdims=True), np.finfo(float).tiny)
    valid = r > 1e-9 * scale  # drops the point itself and exact duplicates
    rs = np.where(valid, r, 1.0)
    ux = np.where(valid, x / rs, 0.0)  # eq 5: unit projected vectors
    uy = np.where(valid, y / rs, 0.0)
    out: dict = {"normals": n}
    if "paper" in need:
        cnt = np.maximum(valid.sum(axis=1), 1)
        sx, sy = ux.sum(axis=1), uy.sum(axis=1)  # eq 6-7 in the (e1, e2) frame
        # The paper's frame: x axis towards the farthest projected neighbour.
        far = np.argmax(np.where(valid, r, -1.0), axis=1)[:, None]
        fx = np.take_along_axis(ux, far, axis=1)[:, 0]
        fy = np.take_along_axis(uy, far, axis=1)[:, 0]
        out["paper"] = np.maximum(np.abs(sx * fx + sy * fy), np.abs(sy * fx - sx * fy)) / cnt
    use = valid & (dist <= radius) if np.isfinite(radius) else valid
    if "gap" in need:
        out["gap"] = _max_gap(ux, uy, use)
    if "magnitude" in need or "depth" in need:
        cnt = np.maximum(use.sum(axis=1), 1)
        sx = np.where(use, ux, 0.0).sum(axis=1)
        sy = np.where(use, uy, 0.0).sum(axis=1)
        norm = np.hypot(sx, sy)
        out["magnitude"] = norm / cnt
        if "depth" in need:
            # The outward direction o is opposite to the summed force.
            safe = np.maximum(norm, np.finfo(float).tiny)
            ox, oy = (-sx / safe)[:, None], (-sy / safe)[:, None]
            ahead = use & (np.abs(y * ox - x * oy) < strip)
            depth = np.maximum(np.where(ahead, x * ox + y * oy, 0.0).max(axis=1), 0.0)
            depth[norm <= 1e-9 * cnt] = np.inf  # balanced: no outward direction at all
            out["depth"] = depth
    return out


def neighbourhoods(
    points: np.ndarray, k: int, *, chunk: int = 65536, tree: cKDTree | None = None
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The k nearest neighbours of every point with the point itself: ``(dist, idx, order)``.

    Column 0 is the point itself (or an exact duplicate of it, at distance 0), so
    ``dist[:, 1:]`` are the distances of :func:`refit3d.neighbors.knn`. Rows are in input
    order; `order` is a spatially coherent permutation of the rows (the kd-tree's leaf
    order): querying and processing in that order keeps memory access local, about three
    times faster on shuffled clouds than input order. Queried in chunks on all cores; `idx`
    is int32 when N allows it (memory: ``N (k + 1) 12`` bytes).
    """
    pts = np.asarray(points, dtype=np.float64)
    n_pts = len(pts)
    k = int(min(k, n_pts - 1))
    tree = cKDTree(pts) if tree is None else tree
    order = np.asarray(tree.indices, dtype=np.int64)
    dist = np.empty((n_pts, k + 1))
    idx = np.empty((n_pts, k + 1), dtype=np.int32 if n_pts < 2**31 else np.int64)
    for start in range(0, n_pts, chunk):
        rows = order[start : start + chunk]
        dist[rows], idx[rows] = tree.query(pts[rows], k=k + 1, workers=-1)
    return dist, idx, order


def spacing_from_neighbourhoods(dist: np.ndarray) -> float:
    """:func:`refit3d.neighbors.point_spacing` from the distances of :func:`neighbourhoods`.

    The same number (median distance to the ``SPACING_K``-th neighbour, the same fallback
    when most points are duplicated) without another kd-tree query.
    """
    d = dist[:, 1 : SPACING_K + 1]
    h = float(np.median(d[:, -1]))
    if h <= 0.0:
        nz = d[d > 0]
        h = float(np.median(nz)) if nz.size else 0.0
    return h


def local_statistics(
    points: np.ndarray,
    *,
    k: int,
    radius: float = np.inf,
    strip: float | None = None,
    need: tuple[str, ...] = ("paper", "magnitude", "gap", "depth"),
    chunk: int = 16384,
    neighbours: tuple[np.ndarray, np.ndarray, np.ndarray] | None = None,
    workers: int = -1,
) -> LocalStatistics:
    """Per-point normals and boundary statistics of the projected k-neighbourhoods.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    k : int
        Neighbours per point (the point itself excluded); clipped to N - 1.
    radius : float
        Neighbours farther than this (3-D distance) are ignored by `gap`, `magnitude` and
        `depth` (a gap wider than the radius counts as open); the tangent plane and `paper`
        use all k.
    strip : float, optional
        Half width of the strip ahead of the point in which `depth` is measured; default
        ``STRIP_FACTOR * h``.
    need : tuple of str
        Which of "paper", "magnitude", "gap", "depth" to compute.
    chunk : int
        Points processed at once by one thread; memory about ``chunk * (k + 1) * 150``
        bytes per thread.
    neighbours : (dist, idx, order), optional
        The result of :func:`neighbourhoods` for these points and k.
    workers : int
        Threads for the per-point statistics (-1: all cores). The result does not depend
        on it.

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
    need_set = frozenset(need)
    dist, idx, order = neighbourhoods(pts, k) if neighbours is None else neighbours
    if strip is None and "depth" in need_set:
        strip = STRIP_FACTOR * point_spacing(pts)
    out: dict = {"normals": np.empty((n_pts, 3))}
    out.update({key: np.empty(n_pts) for key in need_set})

    def run(start: int) -> None:
        rows = order[start : start + chunk]  # spatially coherent rows: local memory access
        res = _chunk_statistics(pts, idx[rows], dist[rows], rows, radius=radius,
                                strip=strip or 0.0, need=need_set)
        for key in out:
            out[key][rows] = res[key]

    starts = range(0, n_pts, chunk)
    n_threads = (os.cpu_count() or 1) if workers < 0 else max(1, int(workers))
    if n_threads == 1 or len(starts) == 1:
        for st in starts:
            run(st)
    else:  # numpy releases the GIL in the heavy kernels; rows of chunks are disjoint
        with ThreadPoolExecutor(max_workers=n_threads) as ex:
            list(ex.map(run, starts))
    return LocalStatistics(out["normals"], out.get("paper"), out.get("magnitude"),
                           out.get("gap"), out.get("depth"))


#: Statistics each method needs.
_NEEDS = {"paper": ("paper",), "magnitude": ("magnitude",), "gap": ("gap",),
          "magnitude-depth": ("magnitude", "depth"), "gap-depth": ("gap", "depth")}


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
    radius: float | None = None,
    chunk: int = 16384,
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
    radius : float, optional
        All but "paper": neighbours farther than this are ignored by the test (a gap wider
        than `radius` counts as open, so slits and depth jumps of a range scan show even
        when k reaches across them); default ``RADIUS_FACTOR * h``; ``np.inf``: plain kNN.
        "paper" always uses its k nearest neighbours, as the paper does.
    chunk : int
        Points processed at once by one thread (bounds the working memory; the
        neighbourhood table itself takes ``N (k + 1) 12`` bytes).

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
    empty = np.zeros(n_pts, bool), np.zeros(n_pts), np.full((n_pts, 3), np.nan)
    centred = pts - pts.mean(axis=0)
    sv = np.linalg.svd(centred, compute_uv=False)
    if sv[0] == 0.0:
        return BoundaryResult(*empty, 0.0, k, sigma, method, reason="all points coincide")
    if sv[1] <= 1e-9 * sv[0]:
        return BoundaryResult(*empty, point_spacing(pts), k, sigma, method,
                              reason="all points lie on a line: there is no surface")
    nbh = neighbourhoods(pts, max(k, SPACING_K))
    h = spacing_from_neighbourhoods(nbh[0])
    if k < SPACING_K:
        nbh = nbh[0][:, : k + 1], nbh[1][:, : k + 1], nbh[2]
    if method == "paper":
        radius = np.inf
    elif radius is None:
        radius = RADIUS_FACTOR * h
    elif not float(radius) > 0:
        raise InputError(f"radius: expected a positive distance, got {radius}")
    stats = local_statistics(pts, k=k, radius=float(radius), strip=STRIP_FACTOR * h,
                             need=_NEEDS[method], chunk=chunk, neighbours=nbh)
    score = method_score(stats, method, h)
    return BoundaryResult(score > sigma, score, stats.normals, h, k, sigma, method)
