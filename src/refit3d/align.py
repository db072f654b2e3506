"""Rigid alignment of two fragments along a seam, and verification of the join (paper 2.2).

The paper ends its pipeline with "complete the point cloud fragments of stitching" once two
contour curves match (section 2.2, eq 14-15). Here that step is made explicit:

* :func:`kabsch` — the least-squares rigid motion between matched points (Kabsch / Umeyama
  without scale [2]_, [3]_);
* :func:`icp` — trimmed iterative closest point (Besl & McKay [1]_, the paper's reference
  [1]) with an optional point-to-plane term, robust to partial overlap;
* :func:`refine_join` — ICP on the two seam contours, then jointly with the surfaces near the
  seam (point-to-plane, so that the surfaces are not pulled on top of each other);
* :func:`verify_join` — a high LCS similarity xi is a hypothesis; a join is accepted only when
  the contours coincide over a long enough seam, the thin shells do not overlap away from it,
  and the surface continues across it (DESIGN.md, "What makes it hard").

Every length threshold is a multiple of the point spacing ``h``
(:func:`refit3d.neighbors.point_spacing`); every transform maps the *second* (moving) point set
into the frame of the *first* (fixed) one.

References
----------
.. [1] P. J. Besl, N. D. McKay, "A method for registration of 3-D shapes", IEEE TPAMI 14(2),
   239-256, 1992.
.. [2] W. Kabsch, "A solution for the best rotation to relate two sets of vectors",
   Acta Cryst. A32, 922-923, 1976.
.. [3] S. Umeyama, "Least-squares estimation of transformation parameters between two point
   patterns", IEEE TPAMI 13(4), 376-380, 1991.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from scipy.sparse.csgraph import minimum_spanning_tree
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from refit3d._validate import as_points
from refit3d.errors import InputError

__all__ = [
    "IcpResult",
    "Verification",
    "VerifyThresholds",
    "add_ridge",
    "apply_transform",
    "icp",
    "kabsch",
    "refine_join",
    "small_motion",
    "verify_join",
]


# ---------------------------------------------------------------------------- helpers


def apply_transform(transform: np.ndarray, points: np.ndarray) -> np.ndarray:
    """``p' = R p + t`` for every row of `points`.

    Parameters
    ----------
    transform : ndarray of shape (4, 4)
        Homogeneous rigid transform.
    points : ndarray of shape (N, 3)

    Returns
    -------
    ndarray of shape (N, 3), float64
    """
    T = np.asarray(transform, dtype=np.float64)
    return np.asarray(points, dtype=np.float64) @ T[:3, :3].T + T[:3, 3]


def _as_transform(x: object, *, name: str) -> np.ndarray:
    try:
        T = np.array(x, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a (4, 4) numeric matrix ({exc})") from None
    if T.shape != (4, 4):
        raise InputError(f"{name}: expected shape (4, 4), got {T.shape}")
    if not np.isfinite(T).all():
        raise InputError(f"{name}: contains NaN or infinite values")
    return T


def _as_normals(x: object, n: int, *, name: str) -> np.ndarray | None:
    if x is None:
        return None
    nrm = as_points(x, name=name)
    if len(nrm) != n:
        raise InputError(f"{name}: expected {n} normals (one per point), got {len(nrm)}")
    length = np.linalg.norm(nrm, axis=1)
    return nrm / np.where(length > 0, length, 1.0)[:, None]


def _positive(x: float, *, name: str) -> float:
    v = float(x)
    if not np.isfinite(v) or v <= 0:
        raise InputError(f"{name}: expected a positive finite number, got {x!r}")
    return v


def _pca_normals(points: np.ndarray, *, k: int = 12, tree: cKDTree | None = None) -> np.ndarray:
    """Unoriented unit normals: the least-variance direction of each k-neighbourhood."""
    n = len(points)
    k = int(min(k, n))
    if k < 3:
        return np.tile([0.0, 0.0, 1.0], (n, 1))
    tree = cKDTree(points) if tree is None else tree
    _, idx = tree.query(points, k=k)
    nb = points[idx] - points[idx].mean(axis=1, keepdims=True)
    cov = np.einsum("nki,nkj->nij", nb, nb)
    _, vec = np.linalg.eigh(cov)
    return vec[:, :, 0]


def _extent(points: np.ndarray) -> float:
    """Rotation-invariant size: the diagonal of the box spanned along the principal axes."""
    if len(points) < 2:
        return 0.0
    c = points - points.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    proj = c @ vt.T
    return float(np.linalg.norm(proj.max(axis=0) - proj.min(axis=0)))


def _curve_length(stations: np.ndarray, *, h: float, max_gap: float) -> float:
    """Length of the curve(s) sampled by `stations`, independent of their order.

    The stations are thinned to one per ``h`` (greedy, in lexicographic order, so the result
    does not depend on the input order) and the length of the minimum spanning tree with edges
    no longer than `max_gap` is returned: about the polyline length for a curve sampled
    densely, and robust to stations given unordered or as a band a few points wide.
    """
    if len(stations) < 2:
        return 0.0
    # Greedy order: by distance from the centroid (ties by coordinates), which neither the
    # input order nor a rigid motion of the stations changes.
    c = stations.mean(axis=0)
    r = np.round(np.linalg.norm(stations - c, axis=1) / h, 9)
    order = np.lexsort((*stations.T[::-1], r))
    pts = stations[order]
    tree = cKDTree(pts)
    keep = np.ones(len(pts), dtype=bool)
    nbrs = tree.query_ball_point(pts, r=h * (1 - 1e-9))
    for i in range(len(pts)):
        if keep[i]:
            for j in nbrs[i]:
                if j > i:
                    keep[j] = False
    sub = pts[keep]
    if len(sub) < 2:
        return 0.0
    g = cKDTree(sub).sparse_distance_matrix(cKDTree(sub), max_gap, output_type="coo_matrix")
    mst = minimum_spanning_tree(g.tocsr())
    return float(mst.sum())


# ---------------------------------------------------------------------------- kabsch


def kabsch(src: np.ndarray, dst: np.ndarray, *, weights: np.ndarray | None = None) -> np.ndarray:
    """The rigid transform that maps `src` onto `dst` in the least-squares sense.

    Solves ``min_{R in SO(3), t} sum_i w_i ||R src_i + t - dst_i||^2`` with the SVD of the
    weighted cross-covariance (Kabsch [2]_, Umeyama [3]_ without scale). The sign correction
    ``diag(1, 1, det(V U^T))`` guarantees ``det R = +1``: a reflection is never returned.

    Parameters
    ----------
    src, dst : ndarray of shape (N, 3)
        Corresponding points, N >= 1 (N >= 3 non-collinear for a unique rotation).
    weights : ndarray of shape (N,), optional
        Non-negative weights; uniform by default.

    Returns
    -------
    transform : ndarray of shape (4, 4), float64
        Sends `src` to `dst`: ``dst_i ~ T @ [src_i, 1]``.

    Raises
    ------
    InputError
        Mismatched shapes, non-finite values, negative weights or zero total weight.

    Examples
    --------
    >>> import numpy as np
    >>> a = np.array([[0., 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]])
    >>> T = kabsch(a, a + [1., 2, 3])
    >>> np.allclose(T[:3, 3], [1, 2, 3]) and np.allclose(T[:3, :3], np.eye(3))
    True
    """
    P = as_points(src, name="src")
    Q = as_points(dst, name="dst")
    if P.shape != Q.shape:
        raise InputError(f"src and dst: expected the same shape, got {P.shape} and {Q.shape}")
    if weights is None:
        w = np.full(len(P), 1.0 / len(P))
    else:
        w = np.array(weights, dtype=np.float64, copy=True).reshape(-1)
        if w.shape != (len(P),):
            raise InputError(f"weights: expected shape ({len(P)},), got {w.shape}")
        if not np.isfinite(w).all() or (w < 0).any() or w.sum() <= 0:
            raise InputError("weights: expected finite non-negative values with a positive sum")
        w = w / w.sum()
    cp = w @ P
    cq = w @ Q
    H = (P - cp).T @ ((Q - cq) * w[:, None])  # weighted cross-covariance, Umeyama eq (38)
    U, _, Vt = np.linalg.svd(H)
    d = np.sign(np.linalg.det(Vt.T @ U.T))
    D = np.diag([1.0, 1.0, d if d != 0 else 1.0])  # Umeyama eq (39): no reflection
    R = Vt.T @ D @ U.T
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = cq - R @ cp
    return T


# ---------------------------------------------------------------------------- ICP


@dataclass(frozen=True, eq=False)
class IcpResult:
    """Result of :func:`icp`.

    Attributes
    ----------
    transform : ndarray of shape (4, 4)
        Maps `src` into `dst`'s frame.
    rms : float
        Root-mean-square closest-point distance over the inliers at the final pose (point to
        point, whatever the metric minimised), coordinate units; ``inf`` if no inlier.
    n_inliers : int
        Source points kept at the final pose (within `max_dist`, then trimmed).
    inlier_fraction : float
        ``n_inliers / len(src)``.
    iterations : int
        Iterations run.
    converged : bool
        Whether the increment fell below `tol` before `iterations` ran out.
    """

    transform: np.ndarray
    rms: float
    n_inliers: int
    inlier_fraction: float
    iterations: int = 0
    converged: bool = False


def _matches(src_cur: np.ndarray, tree: cKDTree, *, max_dist: float,
             trim: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Closest points within `max_dist`, keeping the `trim` fraction of the closest.

    Returns (source indices, target indices, distances), the source indices ascending.
    """
    ub = max_dist if np.isfinite(max_dist) else np.inf
    dist, idx = tree.query(src_cur, k=1, distance_upper_bound=ub)
    ok = np.flatnonzero(np.isfinite(dist))
    if ok.size == 0:
        return ok, ok, np.empty(0)
    n_keep = max(1, int(np.ceil(trim * len(src_cur))))
    if ok.size > n_keep:
        # Stable ordering by (distance, index): deterministic under ties.
        order = np.lexsort((ok, dist[ok]))[:n_keep]
        ok = np.sort(ok[order])
    return ok, idx[ok], dist[ok]


def icp(
    src: np.ndarray,
    dst: np.ndarray,
    *,
    init: np.ndarray | None = None,
    max_dist: float | None = None,
    iterations: int = 30,
    trim: float = 0.8,
    tol: float = 1e-7,
    dst_normals: np.ndarray | None = None,
    point_weight: float = 0.1,
) -> IcpResult:
    """Trimmed iterative closest point: refine the rigid transform sending `src` onto `dst`.

    Each iteration pairs every transformed source point with its nearest target point (a
    cKDTree on `dst`), drops pairs farther than `max_dist`, keeps the `trim` fraction of the
    closest remaining pairs (trimmed ICP: the unmatched parts of a partial overlap do not
    pull), and solves for the rigid motion — point to point with :func:`kabsch` (Besl & McKay
    [1]_), or, when `dst_normals` are given, point to plane plus ``point_weight`` times point
    to point (linearised, so that in-plane sliding stays determined).

    Parameters
    ----------
    src : ndarray of shape (N, 3)
        Moving points.
    dst : ndarray of shape (M, 3)
        Fixed points.
    init : ndarray of shape (4, 4), optional
        Starting transform (src -> dst); identity by default.
    max_dist : float, optional
        Pairs farther apart than this are ignored (coordinate units). ``None``: no distance
        gate, trimming only. Callers pass a multiple of ``h`` (e.g. ``3 h``).
    iterations : int
        Largest number of iterations.
    trim : float in (0, 1]
        Fraction of the source points (closest pairs) that may count as inliers.
    tol : float
        Stop when the increment moves no point of `src` by more than ``tol * extent(src)``.
    dst_normals : ndarray of shape (M, 3), optional
        Unit normals of `dst` (sign irrelevant): switches to the point-to-plane metric.
    point_weight : float
        Weight of the point-to-point rows when `dst_normals` are given.

    Returns
    -------
    IcpResult

    Raises
    ------
    InputError
        Bad arrays, `trim` outside (0, 1], non-positive `max_dist` or `iterations` < 0.

    References
    ----------
    Besl & McKay 1992 [1]_ (paper reference [1]); Chetverikov et al., "The trimmed iterative
    closest point algorithm", ICPR 2002 (trimming).
    """
    P = as_points(src, name="src")
    Q = as_points(dst, name="dst")
    N = _as_normals(dst_normals, len(Q), name="dst_normals")
    T = np.eye(4) if init is None else _as_transform(init, name="init")
    md = np.inf if max_dist is None else _positive(max_dist, name="max_dist")
    if not (0 < float(trim) <= 1):
        raise InputError(f"trim: expected a fraction in (0, 1], got {trim!r}")
    if int(iterations) < 0:
        raise InputError(f"iterations: expected >= 0, got {iterations!r}")
    tree = cKDTree(Q)
    scale = max(_extent(P), 1e-300)
    it = 0
    converged = False
    for it in range(1, int(iterations) + 1):  # noqa: B007 - it is read after the loop
        cur = apply_transform(T, P)
        si, ti, _ = _matches(cur, tree, max_dist=md, trim=float(trim))
        if si.size < 3:
            break
        if N is None:
            dT = kabsch(cur[si], Q[ti])
        else:
            m = si.size
            dT = _weighted_increment(cur[si], Q[ti], N[ti], np.full(m, float(point_weight)),
                                     np.ones(m))
        T = dT @ T
        # Largest displacement of a source point under the increment.
        moved = np.abs(apply_transform(dT, cur) - cur).max()
        if moved <= tol * scale:
            converged = True
            break
    cur = apply_transform(T, P)
    si, _, d = _matches(cur, tree, max_dist=md, trim=float(trim))
    rms = float(np.sqrt(np.mean(d**2))) if si.size else float("inf")
    return IcpResult(transform=T, rms=rms, n_inliers=int(si.size),
                     inlier_fraction=float(si.size / len(P)), iterations=it,
                     converged=converged)


# ---------------------------------------------------------------------------- refinement


def _tangents(stations: np.ndarray, *, k: int = 7) -> np.ndarray:
    """Unit tangent of a curve at each station: principal direction of its k nearest."""
    k = int(min(k, len(stations)))
    _, idx = cKDTree(stations).query(stations, k=k)
    nb = stations[idx] - stations[idx].mean(axis=1, keepdims=True)
    _, vec = np.linalg.eigh(np.einsum("mki,mkj->mij", nb, nb))
    return vec[:, :, -1]


def _line_normals(t: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Two unit vectors orthogonal to each unit tangent `t` (and to each other)."""
    ref = np.where(np.abs(t[:, [0]]) < 0.9, [[1.0, 0, 0]], [[0.0, 1, 0]])
    n1 = np.cross(t, ref)
    n1 /= np.linalg.norm(n1, axis=1, keepdims=True)
    return n1, np.cross(t, n1)


def refine_join(
    points_a: np.ndarray,
    seam_a: np.ndarray,
    points_b: np.ndarray,
    seam_b: np.ndarray,
    transform: np.ndarray,
    *,
    h: float,
    normals_a: np.ndarray | None = None,
    iterations: int = 30,
    trim: float = 0.7,
) -> tuple[np.ndarray, float]:
    """Refine a join transform (b -> a) on the seam contours, then with the surfaces.

    Stage 1: trimmed ICP of `seam_b`'s stations onto `seam_a` (gate ``3 h``, the `trim`
    fraction of closest pairs), point to *line* — the distance to the tangent line of a's
    contour at the matched station, plus 0.05 times point to point — so that neither the
    station spacing along the curves nor the unmatched part of each outline (a rim, another
    seam) pulls. Stage 2: the same seam pairs (gate ``2 h``) plus point-to-plane pairs from
    B's points near the seam (within ``4 h``) to A's tangent planes, with twice the seam's
    total weight: this fixes the tilt about the seam, which a nearly straight seam leaves
    free, without pulling B on top of A (a point-to-point surface term would). The stage-2
    result is kept only if the seam residual does not grow by more than 10 % (and 0.1 h):
    "if it helps".
    Stage 3: the contours run about half a spacing inside their own fragments, so making
    them coincide pushes B into A; stage 2 is solved again with b's stations held a gap
    ``g`` outside a's contour (along A's outward direction at each station), for
    ``g = 0.2 h .. 1.2 h``, and the ``g`` at which A and B best fill the discs along the
    seam (the "jigsaw fit" of :func:`verify_join`) is kept. If the start fits better than
    the result, the start is returned.

    Parameters
    ----------
    points_a, points_b : ndarray of shape (Na, 3), (Nb, 3)
        Surface points of each fragment in its own frame.
    seam_a, seam_b : ndarray of shape (Ma, 3), (Mb, 3)
        Contour stations (ordered or not) in their own fragment's frame.
    transform : ndarray of shape (4, 4)
        Initial transform mapping b's coordinates into a's.
    h : float
        Point spacing (coordinate units).
    normals_a : ndarray of shape (Na, 3), optional
        Normals of A; estimated from 12-neighbourhoods (PCA) if omitted.
    iterations : int
        ICP iterations per stage.
    trim : float
        Fraction of seam stations kept as inliers.

    Returns
    -------
    transform : ndarray of shape (4, 4)
        Refined, b -> a.
    rms : float
        Seam residual: RMS point-to-point distance of the inlier stations of b to a's.

    References
    ----------
    Besl & McKay 1992 [1]_; Chen & Medioni 1992 (point to plane).
    """
    A = as_points(points_a, name="points_a")
    B = as_points(points_b, name="points_b")
    SA = as_points(seam_a, name="seam_a", min_points=3)
    SB = as_points(seam_b, name="seam_b", min_points=3)
    T0 = _as_transform(transform, name="transform")
    h = _positive(h, name="h")
    NA = _as_normals(normals_a, len(A), name="normals_a")
    gate = 3.0 * h       # stage 1: catch a start a few h off
    fine_gate = 2.0 * h  # stages 2-3: only the seam itself, not stations next to it
    tree_sa = cKDTree(SA)
    tree_a = cKDTree(A)
    NA = _pca_normals(A, tree=tree_a) if NA is None else NA
    # At each station of a: the surface normal n and the outward direction u in the tangent
    # plane (away from A's points nearby); point-to-line rows use n and u.
    n2, cen, cnt = _local_frames(SA, A, NA, tree_a, 3.0 * h)
    u = SA - cen
    u -= np.einsum("ij,ij->i", u, n2)[:, None] * n2
    lu = np.linalg.norm(u, axis=1)
    t1, _ = _line_normals(_tangents(SA))
    n1 = np.where((lu > 1e-9 * h)[:, None] & (cnt >= 3)[:, None],
                  u / np.where(lu > 0, lu, 1.0)[:, None], t1)
    scale = max(_extent(SB), 1e-300)

    def seam_rms(T: np.ndarray) -> tuple[float, int]:
        si, _, d = _matches(apply_transform(T, SB), tree_sa, max_dist=gate, trim=trim)
        return (float(np.sqrt(np.mean(d**2))) if si.size else float("inf")), int(si.size)

    def solve(T: np.ndarray, surf: tuple | None, gap: float = 0.0,
              iters: int = int(iterations), gate_s: float = gate) -> np.ndarray:
        for _ in range(iters):
            cs = apply_transform(T, SB)
            si, ti, _ = _matches(cs, tree_sa, max_dist=gate_s, trim=trim)
            if si.size < 3:
                break
            p = [cs[si], cs[si], cs[si]]
            q = [SA[ti], SA[ti], SA[ti]]
            nrm = [np.zeros((si.size, 3)), n1[ti], n2[ti]]
            w_pt = [np.full(si.size, 0.05), np.zeros(si.size), np.zeros(si.size)]
            w_pl = [np.zeros(si.size), np.ones(si.size), np.ones(si.size)]
            off = [np.zeros(si.size), np.full(si.size, gap), np.zeros(si.size)]
            if surf is not None:
                Bn, An, NAn, tree_an = surf
                cb = apply_transform(T, Bn)
                bi, ai, _ = _matches(cb, tree_an, max_dist=gate, trim=trim)
                if bi.size >= 3:
                    p.append(cb[bi])
                    q.append(An[ai])
                    nrm.append(NAn[ai])
                    w_pt.append(np.zeros(bi.size))
                    w_pl.append(np.full(bi.size, 2.0 * si.size / bi.size))
                    off.append(np.zeros(bi.size))
            w_pl_all = np.concatenate(w_pl)
            dT = _weighted_increment(np.vstack(p), np.vstack(q), np.vstack(nrm),
                                     np.concatenate(w_pt), w_pl_all,
                                     offset=np.concatenate(off))
            T = dT @ T
            if np.abs(apply_transform(dT, cs) - cs).max() <= 1e-7 * scale:
                break
        return T

    rms0, n0 = seam_rms(T0)
    if n0 < 3:
        return T0, rms0
    T1 = solve(T0, None)
    rms1, n1_in = seam_rms(T1)
    if n1_in < 3:
        return T0, rms0

    # Stage 2: add point-to-plane pairs of B's near-seam points on A's near-seam surface.
    near_a = np.isfinite(tree_sa.query(A, k=1, distance_upper_bound=4 * h)[0])
    near_b = np.isfinite(cKDTree(SB).query(B, k=1, distance_upper_bound=4 * h)[0])
    if near_a.sum() < 10 or near_b.sum() < 10:
        return T1, rms1
    An = A[near_a]
    NAn = NA[near_a]
    surf = (B[near_b], An, NAn, cKDTree(An))
    T2 = solve(T1, surf, gate_s=fine_gate)
    rms2, n2_in = seam_rms(T2)
    if not (n2_in >= 3 and rms2 <= max(1.1 * rms1, rms1 + 0.1 * h)):
        return T1, rms1

    # Stage 3: the gap between the contours. Each runs about half a spacing inside its own
    # fragment, so making them coincide pushes B into A. Solve again with b's stations held
    # at a distance g outside a's contour (along u), g = 0 .. 1.2 h, and keep the g at which
    # A and B best fill the discs along the seam (the jigsaw fit of verify_join).
    filler = _SeamFill(A, tree_a, SA, B, cKDTree(B), SB, h=h, r=2.0 * h)
    best_T, best_err = T2, _fill_error(filler, T2, SA, SB, h=h)
    for g in np.arange(1, 7) * 0.2 * h:
        Tg = solve(T2, surf, gap=float(g), iters=15, gate_s=fine_gate)
        err = _fill_error(filler, Tg, SA, SB, h=h)
        if err < best_err - 1e-12:
            best_T, best_err = Tg, err
    # Never return something that fits worse than the start (a short seam can let ICP
    # slide along it).
    if _fill_error(filler, T0, SA, SB, h=h) < best_err - 1e-12 and n0 >= 3:
        return T0, rms0
    return best_T, seam_rms(best_T)[0]


def _fill_error(filler: _SeamFill, T: np.ndarray, SA: np.ndarray, SB: np.ndarray, *,
                h: float, seam_tol: float = 2.5, window: float = 3.0) -> float:
    """Median ``|fill - 1|`` over a's seam stations, the fill averaged along the seam over
    ``window h`` (see :func:`verify_join`); 1 when there is no seam."""
    q, _ = _seam_fill_profile(filler, T, SA, SB, h=h, seam_tol=seam_tol, window=window)
    return float(np.median(np.abs(q - 1.0))) if q.size else 1.0


def _seam_fill_profile(filler: _SeamFill, T: np.ndarray, SA: np.ndarray, SB: np.ndarray, *,
                       h: float, seam_tol: float, window: float
                       ) -> tuple[np.ndarray, np.ndarray]:
    """Fill at a's seam stations (within ``seam_tol h`` of b's), averaged over the seam
    stations within ``window h`` (sampling noise of single discs averages out; a gap or
    overlap a few h long does not), without the seam's ends. Returns (fill, indices of the
    seam stations kept)."""
    on = np.flatnonzero(cKDTree(apply_transform(T, SB)).query(SA, k=1)[0]
                        <= seam_tol * h)
    if on.size == 0:
        return np.zeros(0), on
    q = filler(T, on)
    lists = cKDTree(SA[on]).query_ball_point(SA[on], r=window * h)
    cnt = np.array([len(x) for x in lists])
    flat = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    sm = np.bincount(np.repeat(np.arange(on.size), cnt), weights=q[flat],
                     minlength=on.size) / cnt
    # The seam's ends (a third piece comes in there) have a half-empty window: leave out
    # stations whose window holds fewer than 60 % of the typical number of stations.
    inner = cnt >= 0.6 * np.median(cnt)
    return sm[inner], on[inner]


def _weighted_increment(p: np.ndarray, q: np.ndarray, n: np.ndarray, w_point: np.ndarray,
                        w_plane: np.ndarray, offset: np.ndarray | None = None) -> np.ndarray:
    """Linearised least-squares step for ``R p + t ~ q`` (small angles), as a (4, 4).

    Unknowns ``x = (omega, t)`` with ``R ~ I + [omega]x``. Per pair, point-to-point rows
    ``-[p]x omega + t = q - p`` with weight `w_point`, and one point-to-plane row
    ``(p x n) . omega + n . t = (q - p) . n`` with weight `w_plane` (Chen & Medioni's
    metric; a zero normal gives an empty row), whose target is ``(R p + t - q) . n =
    offset`` when `offset` is given. The rotation of the step is
    ``exp([omega]x)``, so the result is exactly rigid.
    """
    d = q - p
    m = len(p)
    A = np.zeros((m, 3, 6))
    # -[p]x omega, written out (omega x p)
    A[:, 0, 1], A[:, 0, 2] = p[:, 2], -p[:, 1]
    A[:, 1, 0], A[:, 1, 2] = -p[:, 2], p[:, 0]
    A[:, 2, 0], A[:, 2, 1] = p[:, 1], -p[:, 0]
    A[:, :, 3:] = np.eye(3)
    sw = np.sqrt(w_point)
    A1 = (A * sw[:, None, None]).reshape(-1, 6)
    b1 = (d * sw[:, None]).reshape(-1)
    sp = np.sqrt(w_plane)
    A2 = np.hstack([np.cross(p, n), n]) * sp[:, None]
    b2 = np.einsum("ij,ij->i", d, n)
    if offset is not None:
        b2 = b2 + offset
    b2 = b2 * sp
    M = np.vstack([A1, A2])
    b = np.concatenate([b1, b2])
    AtA = M.T @ M
    add_ridge(AtA)  # degenerate geometry
    x = np.linalg.solve(AtA, M.T @ b)
    return small_motion(x)


def add_ridge(H: np.ndarray, *, ratio: float = 1e-9) -> None:
    """Add a tiny ridge to the normal matrix of rigid-motion unknowns, in place.

    It keeps a degenerate geometry (a straight seam, whose hinge only the surfaces fix)
    solvable. The ridge is `ratio` times the mean diagonal of each kind of unknown
    (rotation entries grow with the squared lengths, translation entries do not), so that
    it does not depend on the unit of the coordinates.

    Parameters
    ----------
    H : ndarray of shape (6K, 6K), float64
        Normal matrix ``J^T J`` of K motions, each ``(rotation vector, translation)``.
    ratio : float
        Ridge relative to the mean diagonal of each kind.
    """
    d = np.diag(H)
    rot = np.arange(len(d)) % 6 < 3
    ridge = np.where(rot, d[rot].mean() if rot.any() else 0.0,
                     d[~rot].mean() if (~rot).any() else 0.0)
    H[np.diag_indices_from(H)] += np.maximum(ratio * ridge, np.finfo(float).tiny)


def small_motion(x: np.ndarray) -> np.ndarray:
    """The rigid motion (4, 4) of a rotation vector ``x[:3]`` (radians) and a translation
    ``x[3:]``: the update of one Gauss-Newton step of a small-angle linearisation."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(x[:3]).as_matrix()
    T[:3, 3] = x[3:]
    return T


# ---------------------------------------------------------------------------- verification


@dataclass(frozen=True)
class VerifyThresholds:
    """Thresholds of :func:`verify_join`, lengths in multiples of ``h``.

    Attributes
    ----------
    seam_tol : float
        A station of a's contour is on the seam when b's contour passes within
        ``seam_tol * h`` (2.5: each fragment's boundary lies about half a spacing inside
        the fracture line, so two true contours are about one spacing, ~0.7 h, apart,
        plus noise and the station step).
    max_rms : float
        Largest RMS residual over the seam stations, in h (1.25: measured 0.5-0.85 h on true
        joins of noise-free halves with stations taken from the points themselves).
    rms_quantile : float
        The residual is the RMS over this fraction of the seam stations, the closest (0.8).
    min_seam : float
        Shortest seam in h (8: shorter coincidences happen by chance between any outlines).
    min_seam_fraction : float
        Shortest seam as a fraction of the smaller fragment's extent (0.15: two real
        neighbours share a good part of an edge; a chance touch is short).
    away : float
        Points farther than ``away * h`` from the seam are "away from the seam" (4).
    overlap_dist : float
        A point away from the seam overlaps when the other surface is within
        ``overlap_dist * h`` (2: thin shells that continue each other are never that close
        away from the seam; stacked shells always are).
    max_overlap : float
        Largest fraction of away-from-seam points of either fragment that overlap (0.03).
    local_radius : float
        Radius in h of the neighbourhoods at each seam station for normals and sides (4).
    max_normal_angle : float
        Largest median angle, degrees, between A's and B's (unoriented) mean normals in the
        discs at the seam stations, beyond ``bend_allowance`` times the bend the surfaces
        show on their own side over the same distance (25).
    bend_allowance : float
        Factor on that expected bend (1.5): a crease of the object (the foot ring of a vase,
        a carination) bends the surface within a few h; a hinged wrong join on a smooth
        surface does not.
    fill_radius : float
        Radius, in h, of the discs at the seam stations in which A's and B's points are
        counted, each in units of its own full-disc count (2).
    fill_window : float
        The fill is averaged over the seam stations within ``fill_window h`` (3): the
        sampling noise of single discs averages out, a gap or overlap a few h long does
        not.
    fill_tol : float
        A station fits when its fill is within ``1 +- (fill_tol + noise)`` (0.15), where
        ``noise`` is the sampling noise of single-disc counts measured on the fragments'
        own interiors (median ``|count / typical - 1|``: 0.04-0.07 for the generator's
        stratified samples, 0.17 for independent uniform samples).
    max_fill_error : float
        Largest median ``|fill - 1|`` over the seam stations, plus ``noise / 2`` (0.03).
    min_fill_ok : float
        Smallest fraction of seam stations that fit (0.8), the seam's ends left out (see
        below). Measured on the synthetic vessels
        (5 shapes, noise 0.2 % of D, 6 pieces, ground-truth boundary points as contours,
        3 h window, 450 random starts refined by :func:`refine_join`): true joins at the
        true pose have median error 0.03 (95th percentile 0.045) and 101 / 108 pass all
        tests; refined from the true pose 99 / 108 pass; of the wrong poses refined from
        random starts (rotation >= 5 deg or a point >= 5 h off the truth), 14 / 450 pass
        all tests (``max_fill_error`` 0.04: 104, 101 and 25; 0.03 with ``noise / 4``: 92,
        92 and 6).
    min_side_fraction : float
        Smallest fraction of seam stations where A's and B's local surfaces lie on opposite
        sides of the station (in-plane offsets with a negative cosine) (0.7). True joins:
        cosines near -1 except near the seam's ends, where a third piece comes in; a mate
        folded onto A's side: near +1.
    """

    seam_tol: float = 2.5
    max_rms: float = 1.25
    rms_quantile: float = 0.8
    min_seam: float = 8.0
    min_seam_fraction: float = 0.15
    away: float = 4.0
    overlap_dist: float = 2.0
    max_overlap: float = 0.03
    local_radius: float = 4.0
    max_normal_angle: float = 25.0
    fill_radius: float = 2.0
    fill_window: float = 3.0
    fill_tol: float = 0.15
    max_fill_error: float = 0.03
    min_fill_ok: float = 0.8
    bend_allowance: float = 1.5
    min_side_fraction: float = 0.7


@dataclass(frozen=True, eq=False)
class Verification:
    """Verdict of :func:`verify_join`.

    Attributes
    ----------
    accepted : bool
    reason : str
        Human-readable: the first failed test, or a summary of an accepted join.
    rms : float
        RMS distance of a's seam stations to b's contour (the polyline through its
        stations), over the closest ``rms_quantile`` of the seam stations, with the
        ``h^2 / 12`` that a contour sampled every h adds (coordinate units). The distance
        to b's nearest station would add the along-curve offset, ``step^2 / 12`` in the
        mean: it grew with the step of b's stations, which is b's own spacing, so a piece
        scanned more sparsely fitted worse. The constant keeps the thresholds, set when
        the residual was measured to the nearest station at step h, where they were.
    seam_length : float
        Length of the stretch of a's contour along which b's contour lies within
        ``seam_tol * h`` (coordinate units).
    overlap_fraction : float
        Largest fraction, over the two fragments, of away-from-seam points that lie within
        ``overlap_dist * h`` of the other surface; 0 when an earlier test failed.
    normal_agreement : float
        Median ``|n_a . n_b|`` over the seam stations (1 = tangent planes agree); 0 when
        an earlier test failed.
    evidence : dict
        Every number the verdict was drawn from (str -> float/int).
    check : str
        The test that decided, for programs: ``"accepted"``, or the failed test, one of
        ``"seam"`` (no or too short a seam), ``"residual"``, ``"overlap"``, ``"fill"``,
        ``"continuity"`` (no surface points at the seam), ``"normals"``, ``"sides"``.
    """

    accepted: bool
    reason: str
    rms: float
    seam_length: float
    overlap_fraction: float
    normal_agreement: float
    evidence: dict = field(default_factory=dict)
    check: str = "accepted"


def _local_frames(centers: np.ndarray, pts: np.ndarray, nrm: np.ndarray, tree: cKDTree,
                  r: float, to_tree: np.ndarray | None = None
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per center: principal direction of `nrm` within `r` (unoriented mean normal), the
    centroid of those points, and their count. `tree` indexes `pts` in the frame that the
    motion `to_tree` (``(4, 4)``; identity if None) takes the centers to."""
    q = centers if to_tree is None else apply_transform(to_tree, centers)
    lists = tree.query_ball_point(q, r=r)
    cnt = np.array([len(x) for x in lists], dtype=np.int64)
    m = len(centers)
    cen = np.zeros((m, 3))
    if cnt.sum() == 0:
        return np.zeros((m, 3)), cen, cnt
    flat = np.concatenate([np.asarray(x, dtype=np.int64) for x in lists])
    owner = np.repeat(np.arange(m), cnt)
    outer = np.einsum("ni,nj->nij", nrm[flat], nrm[flat]).reshape(-1, 9)
    S = np.column_stack([np.bincount(owner, weights=outer[:, k], minlength=m)
                         for k in range(9)]).reshape(m, 3, 3)
    cen = np.column_stack([np.bincount(owner, weights=pts[flat, k], minlength=m)
                           for k in range(3)])
    cen /= np.maximum(cnt, 1)[:, None]
    _, vec = np.linalg.eigh(S)
    return vec[:, :, -1], cen, cnt


#: About how many seam stations :func:`verify_join` fits the surface across the seam at.
STEP_STATIONS = 12

_DISC_CACHE: dict = {}
_DISC_CACHE_SIZE = 64


def _full_disc_count(pts: np.ndarray, tree: cKDTree, stations: np.ndarray, *, h: float,
                     r: float) -> tuple[float, float]:
    """:func:`_full_disc_count_uncached`, remembered for the last few (points, stations).

    The count is a property of one fragment and one of its contours; every candidate join
    along that contour asks for it again. Keyed by a digest of the arrays' bytes.
    """
    import hashlib

    dig = hashlib.blake2b(digest_size=16)
    for arr in (pts, stations):
        dig.update(np.ascontiguousarray(arr).tobytes())
        dig.update(str(arr.shape).encode())
    key = (dig.digest(), float(h), float(r))
    hit = _DISC_CACHE.get(key)
    if hit is not None:
        return hit
    out = _full_disc_count_uncached(pts, tree, stations, h=h, r=r)
    if len(_DISC_CACHE) >= _DISC_CACHE_SIZE:
        _DISC_CACHE.pop(next(iter(_DISC_CACHE)))
    _DISC_CACHE[key] = out
    return out


def _full_disc_count_uncached(pts: np.ndarray, tree: cKDTree, stations: np.ndarray, *,
                              h: float, r: float) -> tuple[float, float]:
    """Typical number of a fragment's points in a ball of radius `r` around one of its
    points inside the surface (a whole disc), and the sampling noise of that count: the
    median of ``|count / typical - 1|``.

    "Inside": farther than ``r + 2 h`` from the given contour stations and farther than
    `r` from any *edge* point, a point whose 12 nearest neighbours have their centroid
    more than 0.3 times the 12th neighbour's distance away (at an edge, a rim the stations
    do not cover, the half disc's centroid is about 0.42 of its radius away; inside, about
    0.1).
    """
    k = int(min(13, len(pts)))
    dist, idx = tree.query(pts, k=k)
    off = np.linalg.norm(pts[idx[:, 1:]].mean(axis=1) - pts, axis=1)
    edge = off > 0.3 * np.maximum(dist[:, -1], 1e-300)
    keep = cKDTree(stations).query(pts, k=1)[0] > r + 2 * h
    if edge.any():
        keep &= cKDTree(pts[edge]).query(pts, k=1)[0] > r
    sel = keep if keep.sum() >= 20 else ~edge if (~edge).sum() >= 20 else np.ones(len(pts), bool)
    use = tree.query_ball_point(pts[sel], r=r, return_length=True)
    c = max(float(np.median(use)), 1.0)
    return c, float(np.median(np.abs(use / c - 1.0)))


class _SeamFill:
    """Fill of the discs at a's contour stations by A and B (B moved by a transform).

    ``fill = count_A / full_A + count_B / full_B`` within ``r`` of a station: about 1
    where the two outlines fit like jigsaw pieces; below 1 where a gap opens between them,
    above 1 where they overlap. `noise` is the sampling noise of one fragment's disc counts
    (the larger of A's and B's), which the tolerances add to.
    """

    def __init__(self, A: np.ndarray, tree_a: cKDTree, SA: np.ndarray, B0: np.ndarray,
                 tree_b0: cKDTree, SB0: np.ndarray, *, h: float, r: float):
        self.SA, self.tree_b0, self.r = SA, tree_b0, r
        self.ea, na = _full_disc_count(A, tree_a, SA, h=h, r=r)
        self.eb, nb = _full_disc_count(B0, tree_b0, SB0, h=h, r=r)
        self.noise = max(na, nb)
        self.ca = tree_a.query_ball_point(SA, r=r, return_length=True) / self.ea

    def __call__(self, T: np.ndarray, sel: np.ndarray) -> np.ndarray:
        """Fill at the stations `sel` (indices into SA), B moved into A's frame by `T`."""
        if len(sel) == 0:
            return np.zeros(0)
        st_b = apply_transform(np.linalg.inv(T), self.SA[sel])  # stations in B's frame
        cb = self.tree_b0.query_ball_point(st_b, r=self.r, return_length=True)
        return self.ca[sel] + cb / self.eb


def _polyline_distance(q: np.ndarray, P: np.ndarray, near: np.ndarray) -> np.ndarray:
    """Distance of each point of `q` (K, 3) to the polyline through the stations `P` (M, 3),
    over the two segments at its nearest station ``P[near]``: free of the along-curve
    offset (up to half a station step) that the distance to the nearest station adds."""
    best = np.linalg.norm(q - P[near], axis=1)
    for other in (near - 1, near + 1):
        ok = (other >= 0) & (other < len(P))
        o = np.clip(other, 0, len(P) - 1)
        p0, seg = P[near], P[o] - P[near]
        L2 = np.einsum("ij,ij->i", seg, seg)
        t = np.clip(np.einsum("ij,ij->i", q - p0, seg) / np.where(L2 > 0, L2, 1.0), 0.0, 1.0)
        d = np.linalg.norm(q - (p0 + t[:, None] * seg), axis=1)
        best = np.where(ok & (L2 > 0), np.minimum(best, d), best)
    return best


def _within(tree: cKDTree, q: np.ndarray, r: float) -> np.ndarray:
    """Whether each point of `q` (K, 3) has a point of `tree` within distance `r`
    (inclusive), ``(K,)`` bool; the bound prunes the search for the many that do not."""
    if not len(q):
        return np.zeros(0, dtype=bool)
    d, _ = tree.query(q, k=1, distance_upper_bound=np.nextafter(r, np.inf))
    return np.isfinite(d)


def _angle(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Angle in degrees between unoriented unit directions, row by row (0..90)."""
    return np.degrees(np.arccos(np.clip(np.abs(np.einsum("ij,ij->i", u, v)), 0.0, 1.0)))


def surface_step(points_a: np.ndarray, tree_a: cKDTree, points_b: np.ndarray,
                 tree_b: cKDTree, stations: np.ndarray, to_b: np.ndarray, *, radius: float,
                 min_points: int = 8) -> np.ndarray:
    """Step between two surfaces across a seam: one smooth surface fitted to both sides.

    At each station, A's points and B's points within `radius` are fitted together, in
    the principal frame ``(u, v, w)`` of their union centred on the station, by
    ``w = q(u, v) + s (alpha + beta_u u + beta_v v)``: a shared quadric ``q`` (6
    coefficients) and, with ``s = -1/2`` on A and ``+1/2`` on B, B's offset ``alpha`` and
    tilt ``beta`` from A's surface. Where a thin shell broke, the two sides are one
    surface and ``alpha`` is within the points' scatter; a wrong join that only lays the
    outlines side by side puts B a little above or below A. The shared curvature is what
    the tangent planes of :func:`verify_join`'s normal test lack: each half disc's mean
    normal is tilted by the surface's curvature over the half disc's offset, a few degrees
    on a curved vessel, more than the step of a wrong join.

    Parameters
    ----------
    points_a : ndarray of shape (Na, 3)
        A's points, A's frame (indexed by `tree_a`).
    points_b : ndarray of shape (Nb, 3)
        B's points in B's own frame (indexed by `tree_b`).
    stations : ndarray of shape (M, 3)
        Seam stations, A's frame.
    to_b : ndarray of shape (4, 4)
        A's frame -> B's frame (the inverse of the join's transform).
    radius : float
        Neighbourhood radius, coordinate units.
    min_points : int
        Fewest points of each side for a fit.

    Returns
    -------
    fits : ndarray of shape (K, 2)
        Per station with enough points on both sides: ``|alpha|`` and the RMS residual of
        the fit (the points' scatter about the surfaces, with 9 degrees of freedom taken
        off), coordinate units.
    """
    to_a = np.linalg.inv(to_b)
    near_a = tree_a.query_ball_point(stations, r=radius)
    near_b = tree_b.query_ball_point(apply_transform(to_b, stations), r=radius)
    out = []
    for st, ia, ib in zip(stations, near_a, near_b, strict=True):
        if len(ia) < min_points or len(ib) < min_points:
            continue
        x = np.vstack([points_a[ia], apply_transform(to_a, points_b[ib])]) - st
        side = np.r_[np.full(len(ia), -0.5), np.full(len(ib), 0.5)]
        _, _, frame = np.linalg.svd(x - x.mean(axis=0), full_matrices=False)
        u, v, w = (x @ frame.T).T
        design = np.column_stack([u * u, u * v, v * v, u, v, np.ones_like(u),
                                  side, side * u, side * v])
        coef, _, rank, _ = np.linalg.lstsq(design, w, rcond=None)
        if rank < design.shape[1]:
            continue
        res = w - design @ coef
        out.append((abs(coef[6]), np.sqrt(res @ res / max(1, len(w) - design.shape[1]))))
    return np.asarray(out, dtype=np.float64).reshape(-1, 2)


def verify_join(
    points_a: np.ndarray,
    normals_a: np.ndarray | None,
    seam_a: np.ndarray,
    points_b: np.ndarray,
    normals_b: np.ndarray | None,
    seam_b: np.ndarray,
    transform: np.ndarray,
    *,
    h: float,
    thresholds: VerifyThresholds | None = None,
    trees: tuple[cKDTree, cKDTree] | None = None,
    fill_scale: float = 1.0,
    fill_crowding: float = 1.0,
) -> Verification:
    """Decide whether fragment B, moved by `transform`, joins fragment A along a seam.

    Fragments are thin shells (one-sided surface clouds). After B is moved into A's frame, a
    correct join has, with the thresholds of :class:`VerifyThresholds`:

    1. *Coinciding contours*: the stations of a's contour within ``seam_tol h`` of b's
       contour form the seam; their RMS distance is at most ``max_rms h`` and its length
       (order-free, see below) at least ``max(min_seam h, min_seam_fraction * extent)``,
       ``extent`` being the smaller fragment's principal-box diagonal.
    2. *No overlap*: of the points of each fragment farther than ``away h`` from the seam,
       at most ``max_overlap`` lie within ``overlap_dist h`` of the other fragment's points.
    3. *Continuity*: at each seam station, the principal directions of A's and B's normals
       within ``local_radius h max(1, fill_scale)`` agree: their median angle, less
       ``bend_allowance`` times the bend each surface shows on its own side over the same
       distance, is at most ``max_normal_angle`` degrees (``normal_agreement`` reports the
       median cosine); and
       the centroids of A's and B's local points lie on opposite sides of the station
       (their offsets from it, projected on A's tangent plane, have a negative cosine) at a
       fraction ``>= min_side_fraction`` of the stations.
    4. *Jigsaw fit*: at each seam station, A's and B's points within ``fill_radius h``,
       each counted in units of its own full-disc count and averaged along the seam over
       ``fill_window h``, add up to about 1 (no gap opens between the outlines and they do
       not overlap): median ``|fill - 1| <= max_fill_error + noise / 2`` and a fraction
       ``>= min_fill_ok`` of the stations within ``fill_tol + noise``. This is what
       separates a true fracture seam, whose two outlines follow each other's jags, from
       a wrong pose that ICP made coincide with a stretch of A's outline only to within a
       couple of h.

    Past test 2, `evidence` also holds the step between the two surfaces at the seam
    (:func:`surface_step`, at every ``(n // STEP_STATIONS)``-th of the ``n`` seam
    stations): ``surface_step_h``, the median offset of B from A's surface, and
    ``surface_noise_h``, the median scatter of the points about the fitted surfaces, both
    in h (0 when no station has enough points of both), with ``step_stations`` fits. It
    is not a test: the join's score weighs it (:func:`refit3d.joins._score`). So it weighs
    the kink that test 3 measures, ``bend_excess_deg`` (the normals' median angle beyond
    ``bend_allowance`` times the surfaces' own bend), against ``normal_noise_deg``,
    ``atan(scatter / r)`` over the continuity discs' radius ``r`` (0 without a step fit).

    The tests are applied in the order 1 (seam length, then residual), 2, 4, 3; the first
    that fails gives `reason`, and the tests after it are not run (their numbers are absent
    from `evidence`). Fill assumes each fragment is sampled about uniformly.

    Parameters
    ----------
    points_a, points_b : ndarray of shape (Na, 3), (Nb, 3)
        Surface points, each in its own fragment's frame.
    normals_a, normals_b : ndarray of shape (Na, 3), (Nb, 3), or None
        Unit normals (sign irrelevant); estimated from 12-neighbourhoods (PCA) if None.
    seam_a, seam_b : ndarray of shape (Ma, 3), (Mb, 3)
        Contour stations in their own fragment's frame. Ordered curve stations are expected,
        but no test depends on the order (the seam length is the length of a minimum
        spanning tree over the seam stations thinned to one per h).
    transform : ndarray of shape (4, 4)
        Maps b's coordinates into a's: ``p_a = T @ [p_b, 1]``.
    h : float
        Point spacing, coordinate units.
    thresholds : VerifyThresholds, optional
    trees : (cKDTree, cKDTree), optional
        kd-trees on `points_a` and `points_b`, each in its own frame, for a caller that
        verifies many motions of the same two fragments; built here if None.
    fill_scale : float
        The jigsaw fit's discs have radius ``fill_radius h fill_scale`` and are averaged
        over ``fill_window h fill_scale``: points thinned to ``fill_scale`` times the
        spacing of one per ``h`` voxel (a dense scan, :func:`refit3d.joins.check_points`)
        then hold as many points per disc, and as many discs per window, as points one per
        ``h`` voxel do at 1 (a bowl broken in two, 400,000 points: fill median 1.01 at the
        true pose, 70 % of the stations within tolerance with the window unscaled, 83 %
        scaled). Below 1 counts as 1. The continuity test's and the surface step's discs
        (``local_radius h``) grow by the same factor: unscaled, the discs of a bowl broken
        in two at 1,000,000 points (check points 6.6 times one per ``h`` voxel) held fewer
        than 3 points each and its true join, 0.2 % of D from the true pose, was rejected
        for want of any.
    fill_crowding : float
        How much fuller the two fragments' points fill a disc at a seam than one's inside,
        from thinning each on its own (:func:`refit3d.joins.seam_crowding`); the fill is
        divided by it. 1 for points that were not thinned.

    Returns
    -------
    Verification

    Raises
    ------
    InputError
        Bad arrays, a non-positive `h` or a malformed `transform`.

    References
    ----------
    Paper section 2.2 ("complete the point cloud fragments of stitching"); DESIGN.md, "A good
    LCS score is a hypothesis, not a join".
    """
    th = VerifyThresholds() if thresholds is None else thresholds
    A = as_points(points_a, name="points_a", min_points=3)
    B0 = as_points(points_b, name="points_b", min_points=3)
    SA = as_points(seam_a, name="seam_a", min_points=2)
    SB0 = as_points(seam_b, name="seam_b", min_points=2)
    T = _as_transform(transform, name="transform")
    h = _positive(h, name="h")
    NA = _as_normals(normals_a, len(A), name="normals_a")
    NB0 = _as_normals(normals_b, len(B0), name="normals_b")
    R = T[:3, :3]
    if abs(np.linalg.det(R) - 1.0) > 1e-6 or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        raise InputError("transform: expected a rigid motion (orthonormal rotation, det +1)")

    B = apply_transform(T, B0)
    SB = apply_transform(T, SB0)
    # B's tree stays in B's own frame: points of A are moved there to query it.
    tree_a, tree_b0 = (cKDTree(A), cKDTree(B0)) if trees is None else trees
    to_b = np.linalg.inv(T)
    NA = _pca_normals(A, tree=tree_a) if NA is None else NA
    NB = (_pca_normals(B0, tree=tree_b0) if NB0 is None else NB0) @ R.T

    ev: dict = {"h": h, "n_points_a": len(A), "n_points_b": len(B0),
                "n_stations_a": len(SA), "n_stations_b": len(SB)}

    # (i) coinciding contours ---------------------------------------------------------------
    d_ab, near_b = cKDTree(SB).query(SA, k=1)
    on_a = d_ab <= th.seam_tol * h
    d_ba, _ = cKDTree(SA).query(SB, k=1)
    on_b = d_ba <= th.seam_tol * h
    n_seam = int(on_a.sum())
    # Residual over the closest `rms_quantile` of the seam stations: where b's contour
    # leaves a's, the last stations within the gate add distances up to seam_tol h.
    if n_seam:
        d_seg = _polyline_distance(SA[on_a], SB, near_b[on_a])
        d_on = np.sort(d_seg)[: max(1, int(np.ceil(th.rms_quantile * n_seam)))]
        rms = float(np.sqrt(np.mean(d_on**2) + h**2 / 12.0))
    else:
        rms = float("inf")
    seam_length = _curve_length(SA[on_a], h=h, max_gap=max(3.0 * h, th.seam_tol * h))
    extent = min(_extent(A), _extent(B0))
    min_len = max(th.min_seam * h, th.min_seam_fraction * extent)
    ev.update({"seam_stations": n_seam, "seam_fraction_a": float(on_a.mean()),
               "seam_fraction_b": float(on_b.mean()), "rms": rms, "rms_h": rms / h,
               "seam_length": seam_length, "seam_length_h": seam_length / h,
               "min_seam_length": min_len, "extent": extent})

    overlap, normal_agreement = 0.0, 0.0

    def verdict(check: str, reason: str) -> Verification:
        return Verification(accepted=check == "accepted", reason=reason, rms=rms,
                            seam_length=seam_length, overlap_fraction=overlap,
                            normal_agreement=normal_agreement, evidence=ev, check=check)

    # The tests run in the order of the verdict, each only if all before it passed: most
    # candidates fail early, and the later tests cost most.
    if n_seam == 0:
        return verdict("seam", f"contours never within {th.seam_tol:g}h of each other")
    if seam_length < min_len:
        return verdict("seam", f"seam {seam_length / h:.1f}h shorter than {min_len / h:.1f}h")
    if rms > th.max_rms * h:
        return verdict("residual", f"seam residual {rms / h:.2f}h > {th.max_rms:g}h")

    # (ii) overlap away from the seam -------------------------------------------------------
    seam_pts = np.vstack([SA[on_a], SB[on_b]])
    tree_s = cKDTree(seam_pts)
    far_a = ~_within(tree_s, A, th.away * h)
    far_b = ~_within(tree_s, B, th.away * h)
    ov_b = _within(tree_a, B[far_b], th.overlap_dist * h)
    ov_a = _within(tree_b0, apply_transform(to_b, A[far_a]), th.overlap_dist * h)
    frac_b = float(ov_b.mean()) if ov_b.size else 0.0
    frac_a = float(ov_a.mean()) if ov_a.size else 0.0
    overlap = max(frac_a, frac_b)
    ev.update({"overlap_fraction": overlap, "overlap_fraction_a": frac_a,
               "overlap_fraction_b": frac_b, "far_points_a": int(far_a.sum()),
               "far_points_b": int(far_b.sum())})

    if overlap > th.max_overlap:
        who = "B within" if frac_b >= frac_a else "A within"
        other = "A" if frac_b >= frac_a else "B"
        return verdict("overlap", f"overlap {100 * overlap:.1f}% of {who} {th.overlap_dist:g}h of "
                       f"{other} away from the seam")

    # (v) one surface across the seam: the step between A and B, for the join's score
    # the continuity discs, grown with the check points' spacing as the fill discs are
    local_r = th.local_radius * h * max(1.0, fill_scale)
    on = SA[on_a]
    fits = surface_step(A, tree_a, B0, tree_b0, on[:: max(1, len(on) // STEP_STATIONS)],
                        to_b, radius=local_r)
    step, scatter = np.median(fits, axis=0) if len(fits) else (0.0, 0.0)
    ev.update({"surface_step_h": float(step / h), "surface_noise_h": float(scatter / h),
               "step_stations": len(fits)})

    # (iv) fit along the seam: A and B together fill the disc around each seam station
    filler = _SeamFill(A, tree_a, SA, B0, tree_b0, SB0, h=h,
                       r=th.fill_radius * h * max(1.0, fill_scale))
    fit_q, _ = _seam_fill_profile(filler, T, SA, SB0, h=h, seam_tol=th.seam_tol,
                                  window=th.fill_window * max(1.0, fill_scale))
    fit_q = fit_q / max(float(fill_crowding), 1e-12)
    fill_noise = filler.noise
    fill_tol = th.fill_tol + fill_noise
    max_fill_error = th.max_fill_error + 0.5 * fill_noise
    if fit_q.size:
        ev.update({"fill_median": float(np.median(fit_q)),
                   "fill_error": float(np.median(np.abs(fit_q - 1.0))),
                   "fill_ok_fraction": float(np.mean(np.abs(fit_q - 1.0) <= fill_tol))})
    else:
        ev.update({"fill_median": 0.0, "fill_error": 1.0, "fill_ok_fraction": 0.0})
    ev.update({"fill_noise": fill_noise, "max_fill_error": max_fill_error})

    if ev["fill_error"] > max_fill_error or ev["fill_ok_fraction"] < th.min_fill_ok:
        return verdict(
            "fill", f"outlines do not fit along the seam: A and B fill the discs at the seam to "
            f"{ev['fill_median']:.2f} (median error {ev['fill_error']:.2f} > "
            f"{max_fill_error:.2f}, or {100 * ev['fill_ok_fraction']:.0f}% < "
            f"{100 * th.min_fill_ok:.0f}% of the stations within {fill_tol:.2f})")

    # (iii) continuity across the seam ------------------------------------------------------
    sel = np.flatnonzero(on_a)
    normal_agreement = 0.0
    side_fraction = 0.0
    bend = {"normal_angle_deg": 90.0, "expected_bend_deg": 0.0, "bend_excess_deg": 90.0,
            "normal_noise_deg": 0.0}
    n_valid = 0
    if sel.size:
        r = local_r
        st = SA[sel]
        na, ca, cnta = _local_frames(st, A, NA, tree_a, r)
        nb, cb, cntb = _local_frames(st, B, NB, tree_b0, r, to_b)
        valid = (cnta >= 3) & (cntb >= 3)
        n_valid = int(valid.sum())
        if n_valid:
            st = st[valid]
            na, nb, ca, cb = na[valid], nb[valid], ca[valid], cb[valid]
            ang = _angle(na, nb)
            normal_agreement = float(np.median(np.cos(np.radians(ang))))
            # How fast each surface bends on its own side: the same disc moved one offset
            # further in. The bend expected across the seam is that rate times the distance
            # between the two discs (a crease of the object is not a wrong join).
            oa, ob = ca - st, cb - st
            na2, ca2, c2a = _local_frames(st + 2 * oa, A, NA, tree_a, r)
            nb2, cb2, c2b = _local_frames(st + 2 * ob, B, NB, tree_b0, r, to_b)
            da = np.linalg.norm(ca2 - ca, axis=1)
            db = np.linalg.norm(cb2 - cb, axis=1)
            ok2 = (c2a >= 3) & (c2b >= 3) & (da > 0) & (db > 0)
            rate = np.zeros(n_valid)
            rate[ok2] = 0.5 * (_angle(na, na2)[ok2] / da[ok2] + _angle(nb, nb2)[ok2] / db[ok2])
            expected = rate * np.linalg.norm(ca - cb, axis=1)
            excess = ang - th.bend_allowance * expected
            # a scale of how far the points' scatter about the surfaces tilts a disc's normal
            bend = {"normal_angle_deg": float(np.median(ang)),
                    "expected_bend_deg": float(np.median(expected)),
                    "bend_excess_deg": float(np.median(excess)),
                    "normal_noise_deg": float(np.degrees(np.arctan2(scatter, r)))}
            # Sides: the offsets of the two disc centroids from the station, in A's tangent
            # plane. Together A's and B's parts of a disc make a whole disc centred on the
            # station, so for a true join the offsets point opposite ways however the seam
            # wiggles; a mate folded onto A's side gives offsets pointing the same way.
            oa -= np.einsum("ij,ij->i", oa, na)[:, None] * na
            ob -= np.einsum("ij,ij->i", ob, na)[:, None] * na
            den = np.linalg.norm(oa, axis=1) * np.linalg.norm(ob, axis=1)
            cos = np.einsum("ij,ij->i", oa, ob) / np.where(den > 0, den, 1.0)
            side_fraction = float(np.mean((cos < 0.0) & (den > 0)))
    ev["continuity_stations"] = n_valid
    ev.update({"normal_agreement": normal_agreement, "side_fraction": side_fraction, **bend})

    if ev["continuity_stations"] == 0:
        return verdict("continuity", "no surface points near the seam to check continuity")
    if bend["bend_excess_deg"] > th.max_normal_angle:
        return verdict("normals", f"surfaces do not continue: normals differ by "
                                  f"{bend['normal_angle_deg']:.0f} deg at the seam (the "
                                  f"surfaces' own bend accounts for "
                                  f"{bend['expected_bend_deg']:.0f})")
    if side_fraction < th.min_side_fraction:
        return verdict("sides", f"B on the same side of the seam as A at "
                                f"{100 * (1 - side_fraction):.0f}% of the seam")
    return verdict("accepted", f"accepted: seam {seam_length / h:.1f}h at rms {rms / h:.2f}h, "
                               f"overlap {100 * overlap:.1f}%, normals {normal_agreement:.3f}, "
                               f"opposite sides {100 * side_fraction:.0f}%, step between "
                               f"the surfaces {ev['surface_step_h']:.2f}h")
