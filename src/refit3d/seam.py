"""Seam hypotheses: rigid motions from the Darboux frames of feature-matched station pairs.

The paper (2.2) matches contour segments by the LCS of their (kappa, tau) strings and then
"stitches" the fragments. On scanned fracture contours the curvature and torsion of the two
mating contours agree only loosely (each contour lies half a spacing inside its own fragment,
and torsion is a third derivative of noisy data), so a chain of feature matches alone often
pairs the wrong stretches. Here every station pair that the feature test of eq 14 calls "the
same character" proposes the rigid motion that puts the two stations and their local frames
on top of each other, and the proposals are ranked by how closely the two contours then
follow each other near the proposing station (:func:`rank_motions`, a geometric LCS along the
seam). The best proposals are polished (:func:`polish_join`, an ICP of the edges and the
surfaces) and verified (:mod:`refit3d.align`).

The local frame at a contour station is the Darboux frame of the contour on its surface:
the curve tangent ``t``, the in-surface direction ``w`` pointing into the fragment, and
``n = t x w``. It needs no oriented normals: ``w`` is fixed by where the fragment lies. At a
true seam, the mate's ``w`` points the other way (its interior is across the seam), and its
tangent is parallel or antiparallel depending on the contours' directions, so each station
pair proposes two motions.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.linalg import eigh, expm
from scipy.spatial import cKDTree

from refit3d.align import small_motion

__all__ = [
    "SeamSide",
    "circle_deviation",
    "cross_slides",
    "fit_circles",
    "edge_stations",
    "frame_motions",
    "geodesic_curvature",
    "polish_join",
    "polish_sides",
    "rank_motions",
    "seam_rows",
    "seam_side",
    "seam_support",
    "section_departure",
    "self_slides",
    "smooth_stations",
    "station_frames",
]


def station_frames(
    stations: np.ndarray,
    tangents: np.ndarray,
    points: np.ndarray,
    normals: np.ndarray,
    *,
    radius: float,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Darboux frames ``(t, w, n)`` of a contour on its fragment's surface.

    Parameters
    ----------
    stations : ndarray of shape (M, 3)
        Curve points at the arc-length stations.
    tangents : ndarray of shape (M, 3)
        Unit tangents there.
    points, normals : ndarray of shape (N, 3)
        The fragment's points and unit (unoriented) normals.
    radius : float
        Neighbourhood radius (coordinate units, a few h) over which the normal is averaged
        and the side of the fragment is found.
    tree : cKDTree, optional
        Tree on `points`.

    Returns
    -------
    frames : ndarray of shape (M, 3, 3)
        Rows ``t``, ``w`` (in the tangent plane, into the fragment), ``n = t x w``.
    """
    tree = cKDTree(points) if tree is None else tree
    k = int(min(24, len(points)))
    _, idx = tree.query(stations, k=k)
    nb = points[idx]  # (M, k, 3)
    nn = normals[idx]
    # Align the unoriented normals of each neighbourhood with its first before averaging.
    sgn = np.sign(np.einsum("mkj,mj->mk", nn, nn[:, 0]))
    sgn[sgn == 0] = 1.0
    n = (nn * sgn[..., None]).sum(axis=1)
    t = tangents / np.linalg.norm(tangents, axis=1, keepdims=True)
    n -= np.einsum("mj,mj->m", n, t)[:, None] * t
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    w = np.cross(n, t)
    side = np.einsum("mkj,mj->m", nb - stations[:, None, :], w)
    w *= np.where(side < 0, -1.0, 1.0)[:, None]
    n = np.cross(t, w)
    return np.stack([t, w, n], axis=1)


def geodesic_curvature(kappa: np.ndarray, normal: np.ndarray, frames: np.ndarray) -> np.ndarray:
    """Signed geodesic curvature of a contour on its fragment, positive turning inwards.

    ``kappa_g = kappa N . w``: the part of the curvature vector in the tangent plane, along
    the Darboux frame's inward direction ``w`` (:func:`station_frames`). It needs no oriented
    normals and does not depend on the direction of traversal; across a true seam the two
    contours are one curve with opposite insides, so ``kappa_g`` of one is minus that of the
    other, while the normal curvature ``kappa N . n`` is shared up to sign.

    Parameters
    ----------
    kappa : ndarray of shape (M,)
        Curvature at the stations.
    normal : ndarray of shape (M, 3)
        Unit principal normals N (Frenet).
    frames : ndarray of shape (M, 3, 3)
        Darboux frames (rows t, w, n).

    Returns
    -------
    kappa_g : ndarray of shape (M,)
    """
    return np.asarray(kappa) * np.einsum("mj,mj->m", np.asarray(normal), frames[:, 1])


def frame_motions(
    frames_a: np.ndarray,
    stations_a: np.ndarray,
    frames_b: np.ndarray,
    stations_b: np.ndarray,
    pairs: np.ndarray,
) -> np.ndarray:
    """The rigid motions (b into a) that put station ``j`` of b onto station ``i`` of a.

    For each pair ``(i, j)`` two motions: b's tangent onto ``+t_a`` and onto ``-t_a``; b's
    inward direction always onto ``-w_a`` (the mate lies across the seam).

    Parameters
    ----------
    frames_a, frames_b : ndarray of shape (Ma, 3, 3), (Mb, 3, 3)
        From :func:`station_frames`.
    stations_a, stations_b : ndarray of shape (Ma, 3), (Mb, 3)
    pairs : ndarray of shape (K, 2), int
        Station indices ``(i, j)``.

    Returns
    -------
    motions : ndarray of shape (2K, 4, 4)
        Maps b's coordinates into a's: ``p_a = T @ [p_b, 1]``.
    """
    i, j = pairs[:, 0], pairs[:, 1]
    fa, fb = frames_a[i], frames_b[j]  # rows t, w, n
    out = []
    for s in (1.0, -1.0):
        # target frame for b's rows: (s t_a, -w_a, (s t_a) x (-w_a) = -s n_a)
        tgt = np.stack([s * fa[:, 0], -fa[:, 1], -s * fa[:, 2]], axis=1)
        R = np.einsum("kri,krj->kij", tgt, fb)  # R = tgt^T fb, maps fb rows onto tgt rows
        T = np.zeros((len(pairs), 4, 4))
        T[:, :3, :3] = R
        T[:, :3, 3] = stations_a[i] - np.einsum("kij,kj->ki", R, stations_b[j])
        T[:, 3, 3] = 1.0
        out.append(T)
    return np.concatenate(out)


def rank_motions(
    motions: np.ndarray,
    stations_a: np.ndarray,
    stations_b: np.ndarray,
    anchors: np.ndarray,
    *,
    scale: float,
    half_window: int,
    closed_b: bool,
    top: int,
    min_separation: float,
    tree_a: cKDTree | None = None,
    capped: np.ndarray | None = None,
    cap: int = 0,
) -> tuple[np.ndarray, np.ndarray, int]:
    """The `top` motions under which b's contour lies best along a's near their anchors
    (more with `capped`).

    Each motion was proposed by one station pair; its *local soft support* is
    ``sum exp(-(d_k / scale)^2)`` over the stations ``k`` of b within `half_window`
    stations of the proposing (anchor) station, ``d_k`` the distance of moved station ``k``
    to a's contour. Local, because a motion proposed from one frame is accurate near its
    anchor and drifts with the distance from it (the tangent's noise tilts it), and because
    a fracture contour mates with its neighbour only along part of its length; soft, so that
    a slightly tilted true motion still outranks a wrong one that grazes a's contour here
    and there. On the 12-piece synthetic vessels this put a motion within 3 % of the
    diameter of the truth among the ten best for 16 of 20 true pairs of a bowl (the global
    count of stations within a hard tolerance: 7).

    Parameters
    ----------
    motions : ndarray of shape (K, 4, 4)
        Candidate motions b -> a.
    stations_a, stations_b : ndarray of shape (Ma, 3), (Mb, 3)
        Stations of the two contours, uniform arc-length step.
    anchors : ndarray of shape (K,), int
        The station of b that proposed each motion.
    scale : float
        Width of the Gaussian kernel, coordinate units (about one spacing ``h``).
    half_window : int
        Stations of b on each side of the anchor that count (wrapping when `closed_b`).
    closed_b : bool
    top : int
        How many to return.
    min_separation : float
        Two motions are the same when they move b's stations by less than this, on average.
    tree_a : cKDTree, optional
        Tree on `stations_a`.
    capped : ndarray of shape (K,), bool, optional
        Motions of which at most `cap` count among the `top` (:func:`distinct_motions`);
        the plain list's own (without a cap) follow those, so that nothing it held is
        lost: up to ``2 top`` motions in all.
    cap : int

    Returns
    -------
    order : ndarray of shape (<= top,) (<= 2 top with `capped`), int64
        Indices into `motions`, best first (ties: lower index); with `capped`, the capped
        list best first, then the plain list's others best first.
    support : ndarray of the same shape, float64
        Local soft support of each.
    first : int
        How many of `order` make the capped list (all of them without `capped`); the
        others are the plain list's.
    """
    tree_a = cKDTree(stations_a) if tree_a is None else tree_a
    K, mb = len(motions), len(stations_b)
    anchors = np.asarray(anchors, dtype=np.int64)
    w = int(min(half_window, (mb - 1) // 2))
    off = anchors[:, None] + np.arange(-w, w + 1)[None, :]
    if closed_b:
        off %= mb
    else:
        off = np.clip(off, 0, mb - 1)
    support = np.empty(K, dtype=np.float64)
    batch = max(1, 400_000 // (2 * w + 1))
    for s in range(0, K, batch):
        T = motions[s:s + batch]
        moved = np.einsum("kij,kmj->kmi", T[:, :3, :3], stations_b[off[s:s + batch]])
        moved += T[:, None, :3, 3]
        d, _ = tree_a.query(moved.reshape(-1, 3), k=1, distance_upper_bound=3 * scale)
        support[s:s + batch] = np.exp(-(d.reshape(len(T), -1) / scale) ** 2).sum(axis=1)
    order = np.lexsort((np.arange(K), -support))
    order = order[support[order] > 0]
    probe = stations_b[:: max(1, mb // 100)]
    keep_arr = distinct_motions(motions, order, probe, min_separation=min_separation,
                                top=top, capped=capped, cap=cap)
    first = len(keep_arr)
    if capped is not None and capped[keep_arr].sum() >= cap:
        # the cap may have passed motions over (below it the plain list is the same one)
        plain = distinct_motions(motions, order, probe, min_separation=min_separation, top=top)
        keep_arr = np.concatenate([keep_arr, plain[~np.isin(plain, keep_arr)]])
    return keep_arr, support[keep_arr], first


def distinct_motions(motions: np.ndarray, order: np.ndarray, probe: np.ndarray, *,
                     min_separation: float, top: int, capped: np.ndarray | None = None,
                     cap: int = 0) -> np.ndarray:
    """The first `top` motions of `order` that are not near duplicates of one taken before.

    Greedy: a motion is kept unless it moves the `probe` points ``(P, 3)`` within
    `min_separation` (mean displacement, coordinate units) of where a motion kept before it
    moves them. Each kept motion strikes out its near duplicates among a chunk at once.
    Once `cap` motions flagged by `capped` are kept, the other flagged ones are passed
    over (and strike out nothing): a family of near-equal proposals, such as the slides of
    one smooth stretch along another, cannot fill the list.

    Parameters
    ----------
    motions : ndarray of shape (K, 4, 4)
    order : ndarray of shape (<= K,), int
        Indices into `motions`, best first.
    probe : ndarray of shape (P, 3)
        Points of the moving fragment, in its own frame.
    min_separation : float
    top : int
    capped : ndarray of shape (K,), bool, optional
        Flags motions of which at most `cap` are kept (none flagged when omitted).
    cap : int

    Returns
    -------
    ndarray of shape (<= top,), int64
        Indices into `motions`, in the order of `order`.
    """
    keep: list[int] = []
    kept_pos: list[np.ndarray] = []
    n_capped = 0
    for s in range(0, len(order), 128):
        if len(keep) >= top:
            break
        chunk = order[s:s + 128]
        if capped is not None and n_capped >= cap:
            chunk = chunk[~capped[chunk]]
        pos = np.einsum("kij,pj->kpi", motions[chunk, :3, :3], probe)
        pos += motions[chunk, None, :3, 3]
        alive = np.arange(len(chunk))
        for q in kept_pos:
            alive = alive[np.linalg.norm(pos[alive] - q, axis=2).mean(axis=1) >= min_separation]
        while len(keep) < top and len(alive):
            c, alive = alive[0], alive[1:]
            if capped is not None and capped[chunk[c]]:
                if n_capped >= cap:
                    continue
                n_capped += 1
            keep.append(int(chunk[c]))
            kept_pos.append(pos[c])
            alive = alive[np.linalg.norm(pos[alive] - pos[c], axis=2).mean(axis=1)
                          >= min_separation]
    return np.asarray(keep, dtype=np.int64)


def _plane_circles(p: np.ndarray) -> tuple:
    """Least-squares plane and circle in it (algebraic fit of Kasa) of each set in a batch.

    `p` (B, M, 3). Returns ``(mean (B, 3), basis (B, 3, 3) rows u, v, axis, uv (B, M, 2),
    offset from the plane (B, M), centre in plane coordinates (B, 2), squared radius (B,))``;
    a squared radius <= 0 means the set is straight.
    """
    mean = p.mean(axis=1)
    c = p - mean[:, None, :]
    _, _, vt = np.linalg.svd(c, full_matrices=False)  # (B, 3, 3)
    off = np.einsum("bmj,bj->bm", c, vt[:, 2])
    uv = np.einsum("bmj,bkj->bmk", c, vt[:, :2])
    A = np.concatenate([uv, np.ones(uv.shape[:2] + (1,))], axis=2)
    rhs = -(uv**2).sum(axis=2)
    AtA = np.einsum("bmi,bmj->bij", A, A) + 1e-12 * np.eye(3)
    sol = np.linalg.solve(AtA, np.einsum("bmi,bm->bi", A, rhs)[..., None])[..., 0]
    centre = -0.5 * sol[:, :2]
    r2 = (centre**2).sum(axis=1) - sol[:, 2]
    return mean, vt, uv, off, centre, r2


def _in_plane_residuals(uv: np.ndarray, centre: np.ndarray, r2: np.ndarray) -> tuple:
    """Distances (B, M) of plane points `uv` from their circle and from their principal line."""
    radius = np.sqrt(np.maximum(r2, 0.0))
    radial = np.abs(np.linalg.norm(uv - centre[:, None, :], axis=2) - radius[:, None])
    return radial, np.abs(uv[..., 1])


def fit_circles(points: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Best-fitting circle of each 3-D point set in a batch.

    Parameters
    ----------
    points : ndarray of shape (B, M, 3)
        Sets of equal size, M >= 3.

    Returns
    -------
    centre : ndarray of shape (B, 3)
    axis : ndarray of shape (B, 3)
        Unit normal of the circle's plane (the least-squares plane of the set).
    radius : ndarray of shape (B,)
        Coordinate units; ``inf`` for a set that its principal line fits at least as well
        (then `centre` is the set's mean).
    """
    p = np.asarray(points, dtype=np.float64)
    mean, vt, uv, _, centre, r2 = _plane_circles(p)
    radial, line = _in_plane_residuals(uv, centre, r2)
    straight = (r2 <= 0) | (np.mean(line**2, axis=1) <= np.mean(radial**2, axis=1))
    centre3 = mean + np.einsum("bk,bkj->bj", centre, vt[:, :2])
    radius = np.where(straight, np.inf, np.sqrt(np.maximum(r2, 0.0)))
    return np.where(straight[:, None], mean, centre3), vt[:, 2], radius


def circle_deviation(points: np.ndarray) -> np.ndarray | float:
    """RMS distance of 3-D points from their best-fitting circle, batched.

    A seam along a smooth, circular stretch of outline (the vessel's own rim, a straight
    edge) is ambiguous: the two contours fit equally well slid along it. Fracture lines are
    jagged at several scales and deviate from any circle.

    Parameters
    ----------
    points : ndarray of shape (M, 3) or (B, M, 3)
        One point set, or a batch of sets of equal size. M >= 4.

    Returns
    -------
    rms : float or ndarray of shape (B,)
        Coordinate units. The circle is fitted in the least-squares plane (algebraic fit of
        Kasa); a nearly straight set is measured against its line.
    """
    p = np.asarray(points, dtype=np.float64)
    single = p.ndim == 2
    p = p[None] if single else p
    if p.shape[1] < 4:
        out = np.zeros(len(p))
        return float(out[0]) if single else out
    _, _, uv, off, centre, r2 = _plane_circles(p)
    radial, line = _in_plane_residuals(uv, centre, r2)
    radial = np.where((r2 <= 0)[:, None], line, np.minimum(radial, line))
    out = np.sqrt(np.mean(radial**2 + off**2, axis=1))
    return float(out[0]) if single else out


def edge_stations(
    stations: np.ndarray,
    frames: np.ndarray,
    points: np.ndarray,
    *,
    spacing: float,
    radius: float,
    tree: cKDTree | None = None,
) -> np.ndarray:
    """Move contour stations out onto the fragment's edge.

    A contour through boundary points runs inside the fragment: its outermost points are
    about half a spacing inside the true fracture line, and the contour runs through the
    middle of the band of boundary points. Two mating contours therefore lie about a spacing
    apart, and aligning them directly would push one fragment into the other. Each station
    is moved along ``w`` to the outermost point of its neighbourhood, plus half the point
    spacing: where the surface would end. Where the smoothed contour overshoots the points
    (it cuts across a bend of the edge), the station moves inwards. On 44 true joins of a
    12-piece bowl and jar (seed 1), polished from their true poses with the polish of the
    time, the median drift fell from 0.79 % to 0.61 % of the diameter and the mean drift
    across the seam from 0.32 h to 0.11 h (a one-off A/B recorded in BENCHMARKS.md, third
    session's design measurements; ``python -m benchmarks polish`` measures the drift of
    the current code).

    Parameters
    ----------
    stations : ndarray of shape (M, 3)
    frames : ndarray of shape (M, 3, 3)
        Darboux frames from :func:`station_frames` (rows t, w, n).
    points : ndarray of shape (N, 3)
        The fragment's points.
    spacing : float
        Typical distance between neighbouring points (median nearest-neighbour distance).
    radius : float
        Neighbourhood radius (a few spacings): points within ``radius`` of the station and
        within ``radius / 2`` along the tangent are considered.
    tree : cKDTree, optional
        Tree on `points`.

    Returns
    -------
    edge : ndarray of shape (M, 3)
    """
    tree = cKDTree(points) if tree is None else tree
    k = int(min(32, len(points)))
    dist, idx = tree.query(stations, k=k)
    rel = points[idx] - stations[:, None, :]
    u = np.einsum("mkj,mj->mk", rel, frames[:, 0])
    w = np.einsum("mkj,mj->mk", rel, frames[:, 1])
    ok = (dist <= radius) & (np.abs(u) <= 0.5 * radius)
    # How far the outermost point lies outside the station: negative where the spline
    # overshoots the points (it then moves inwards).
    out = np.where(ok, -w, -np.inf).max(axis=1)
    out[~np.isfinite(out)] = 0.0
    return stations - (out + 0.5 * spacing)[:, None] * frames[:, 1]




def polish_join(
    points_a: np.ndarray,
    normals_a: np.ndarray,
    edge_a: np.ndarray,
    points_b: np.ndarray,
    normals_b: np.ndarray,
    edge_b: np.ndarray,
    transform: np.ndarray,
    *,
    h: float,
    iterations: int = 15,
    surface_radius: float = 5.0,
    surface_weight: float = 3.0,
    plane_radius: float = 1.5,
    symmetric: bool = False,
    robust: bool = False,
) -> np.ndarray:
    """Refine a join so that the edges meet and each surface continues the other.

    A seam that is nearly straight leaves the hinge angle about itself free; only the
    surfaces fix it. Each Gauss-Newton step (small-angle linearisation) minimises

    * the distances of b's edge stations to the nearest of a's (within ``1.5 h``), and
    * ``surface_weight`` times (in total, relative to the seam) the distances of the points
      of each fragment within ``surface_radius * h`` of the other's edge to the other's
      nearest tangent plane (within ``plane_radius * h``): the two thin shells continue
      each other. A tangent plane extrapolated a distance d departs from a curved surface
      by ``kappa d^2 / 2``, so only points just across the gap count. ``python -m
      benchmarks polish`` compares radii: polished from their true poses (12-piece bowl
      and jar, noise 0.05 % of the diameter), joins drift 0.54 % of the diameter (median)
      and 1.10 degrees about the seam with planes up to 3 h away, 0.45 % and 0.95 degrees
      with 1.5 h (seed 0; on seed 1, 0.61 % and 1.11 degrees against 0.49 % and 0.61).

    Parameters
    ----------
    points_a, normals_a, points_b, normals_b : ndarray of shape (N, 3)
        Points and unit normals of each fragment, own frames.
    edge_a, edge_b : ndarray of shape (M, 3)
        Edge stations (:func:`edge_stations`) of the two contours.
    transform : ndarray of shape (4, 4)
        Starting motion, b into a.
    h : float
        Point spacing.
    iterations : int
        Most Gauss-Newton steps.
    surface_radius, plane_radius : float
        In h: see above.
    surface_weight : float
        Weight of the surface term relative to the edge term.
    symmetric : bool
        Count a point pair along the sum of the two normals instead of along the other's
        tangent plane (:func:`seam_rows`): no hinge bias on a surface of constant
        curvature, whatever `plane_radius`. The joint polish
        (:func:`refit3d.joins.polish_assembly`) uses it.
    robust : bool
        Down-weight surface pairs whose normals disagree or that lie far off the other's
        plane (:func:`seam_rows`): a crease or chipped rim near the seam then turns the
        hinge less. Off in the pipeline (``refit3d.joins.ASSEMBLY_ROBUST`` says why).

    Returns
    -------
    transform : ndarray of shape (4, 4)
        The refined motion, b into a.
    """
    sa = seam_side(points_a, normals_a, edge_a, h=h, surface_radius=surface_radius)
    sb = seam_side(points_b, normals_b, edge_b, h=h, surface_radius=surface_radius)
    return polish_sides(sa, sb, transform, h=h, iterations=iterations,
                        surface_radius=surface_radius, surface_weight=surface_weight,
                        plane_radius=plane_radius, symmetric=symmetric, robust=robust)


def polish_sides(a: SeamSide, b: SeamSide, transform: np.ndarray, *, h: float,
                 iterations: int = 15, surface_radius: float = 5.0,
                 surface_weight: float = 3.0, plane_radius: float = 1.5,
                 symmetric: bool = False, robust: bool = False) -> np.ndarray:
    """:func:`polish_join` on prebuilt seam sides (:func:`seam_side`, built with the same
    `surface_radius`): the sides of one contour serve every proposal that involves it.

    Returns the refined motion b -> a, ``(4, 4)``; the other parameters are those of
    :func:`polish_join`.
    """
    T = np.asarray(transform, dtype=np.float64).copy()
    for _ in range(iterations):
        rows = seam_rows(a, b, T, h=h, surface_radius=surface_radius,
                         surface_weight=surface_weight, plane_radius=plane_radius,
                         symmetric=symmetric, robust=robust)
        if rows is None:
            break
        step, *_ = np.linalg.lstsq(rows[0], rows[1], rcond=None)
        T = small_motion(step) @ T
        if np.linalg.norm(step[:3]) < 1e-6 and np.linalg.norm(step[3:]) < 1e-5 * h:
            break
    return T


def slide_motions(seam_points: np.ndarray, slide: float) -> np.ndarray:
    """The two rigid motions that slide a seam along itself by `slide`, one either way.

    A seam that lies on a circle maps onto itself under a rotation about the circle's axis
    (through its centre); a straight one, under a translation along its line. These are
    the motions a smooth seam cannot tell from the join itself by the contours alone.

    Parameters
    ----------
    seam_points : ndarray of shape (M, 3)
        Points along the seam (M >= 3), in the frame the motions act in.
    slide : float
        Arc length of the slide, coordinate units.

    Returns
    -------
    motions : ndarray of shape (2, 4, 4)
        Rotations by ``+-slide / r`` about the best-fitting circle's axis (:func:`fit_circles`),
        or translations by ``+-slide`` along the principal line of a straight seam.
    """
    p = np.asarray(seam_points, dtype=np.float64)
    centre, axis, radius = (x[0] for x in fit_circles(p[None]))
    line = None if np.isfinite(radius) else \
        np.linalg.svd(p - p.mean(axis=0), full_matrices=False)[2][0]
    out = np.tile(np.eye(4), (2, 1, 1))
    for k, sign in enumerate((1.0, -1.0)):
        if line is None:
            R = small_motion(np.concatenate([axis * (sign * slide / radius), np.zeros(3)]))[:3, :3]
            out[k, :3, :3] = R
            out[k, :3, 3] = centre - R @ centre
        else:
            out[k, :3, 3] = sign * slide * line
    return out


def self_slides(seam_points: np.ndarray, points: np.ndarray, normals: np.ndarray,
                slide: float, *, seam_scale: float, surface_scale: float) -> np.ndarray:
    """The two rigid motions, one either way, that best slide a seam along itself while
    keeping the surface beside it on itself.

    :func:`slide_motions` guesses the slide from the seam alone, as a rotation about its
    best-fitting circle's axis. A short, smooth arc fixes that axis poorly, and on a surface
    with motions of its own (a plane, a sphere, a cylinder: the primitives of machined
    parts) the true ambiguity of a clean break is a motion of the surface, which the guessed
    axis misses: the surface then seems to depart when slid. Here the slide is the
    infinitesimal rigid motion ``v(x) = w × x + c`` (a screw) that best keeps the velocity
    of the surface points within their tangent planes (``n · v = 0``) and that of the seam
    stations along the seam's tangent, in least squares, each kind of point weighted by
    ``1 / scale^2`` and averaged over its kind, at unit mean-square speed along the seam's
    tangent (a generalised eigenproblem of the 6 x 6 normal matrices). It is integrated
    exactly (the exponential of the twist) over `slide`, which is so the RMS displacement
    of the seam stations along their tangents.

    The surface rows are the kinematic fit of Pottmann and Randrup's rotational and helical
    surface approximation (there normalised by ``|w| = 1``); the seam rows and the
    normalisation by the seam's speed are this function's own, as in a slippage analysis
    (Gelfand and Guibas) restricted to motions along the seam.

    Parameters
    ----------
    seam_points : ndarray of shape (M, 3)
        The seam's stations in order along it (M >= 3); stations that repeat their
        neighbours carry no tangent and are left out.
    points, normals : ndarray of shape (P, 3)
        The surface beside the seam and its unit normals (P >= 1).
    slide : float
        Length of each slide, coordinate units.
    seam_scale, surface_scale : float
        How far the seam may leave itself and the surface itself (coordinate units, > 0):
        the seam's departure from a circle and the surface's scatter.

    Returns
    -------
    motions : ndarray of shape (2, 4, 4) or (0, 4, 4)
        Inverse motions of each other, in the frame of the inputs (which comes first is
        arbitrary); none when no motion moves the seam along itself (fewer than 3 stations
        with a tangent, or a best motion that stands still along the seam).

    References
    ----------
    H. Pottmann, T. Randrup, "Rotational and helical surface approximation for reverse
    engineering", Computing 60 (1998) 307-322. N. Gelfand, L. J. Guibas, "Shape
    segmentation using local slippage analysis", SGP 2004.
    """
    e = np.asarray(seam_points, dtype=np.float64)
    t = np.gradient(e, axis=0) if len(e) >= 2 else np.zeros_like(e)
    length = np.linalg.norm(t, axis=1)
    keep = length > 1e-9 * (np.ptp(e, axis=0).max() if len(e) else 0.0)
    if keep.sum() < 3:
        return np.empty((0, 4, 4))
    e, t = e[keep], t[keep] / length[keep, None]
    frame, s, y = _kinematic_frame(e, points)
    size = frame[0, 0]
    other = np.where(np.abs(t[:, :1]) < 0.9, [[1.0, 0.0, 0.0]], [[0.0, 1.0, 0.0]])
    e1 = np.cross(t, other)
    e1 /= np.linalg.norm(e1, axis=1, keepdims=True)
    e2 = np.cross(t, e1)
    across = np.vstack([_velocity_rows(s, u) for u in (e1, e2)])
    on_surface = _gram(_velocity_rows(y, np.asarray(normals, dtype=np.float64)))
    A = _gram(across) * (size / seam_scale) ** 2 + on_surface * (size / surface_scale) ** 2
    x = _least_twist(A, _gram(_velocity_rows(s, t)))
    if x is None:
        return np.empty((0, 4, 4))  # the best motion stands still along the seam
    return _screw_motions(x, frame, slide)


def cross_slides(seam_points: np.ndarray, tangents: np.ndarray, points: np.ndarray,
                 normals: np.ndarray, slide: float, *, surface_scale: float
                 ) -> tuple[float, np.ndarray]:
    """The rigid motion that best keeps a surface on itself while it moves a seam across
    itself, and how square to the seam it moves it.

    A surface with a motion of its own (an extrusion, a surface of revolution) has
    cross-sections: curves that the motion moves square across themselves (the profile of
    an extrusion, the meridian of a vessel), all of one shape. A seam along such a section
    has the surface's shape, not the break's: it matches every other section of the same
    surface, the part's own end profiles among them, with the surfaces continuing across.
    This is the counterpart of :func:`self_slides`, which moves the seam along itself: the
    screw ``v(x) = w × x + c`` here keeps the surface points' velocities within their
    tangent planes (``n · v = 0``, weighted by ``1 / surface_scale^2``) and the seam
    stations' velocities off their tangents (``t · v = 0``, weighted by ``1 / slide^2``),
    in least squares, each kind of row averaged over its kind, at unit mean-square speed of
    the seam stations (a generalised eigenproblem of the 6 x 6 normal matrices, the
    kinematic fit of Pottmann and Randrup). It is integrated exactly (the exponential of
    the twist) over `slide`, which is so, to first order, the RMS displacement of the seam
    stations.

    Parameters
    ----------
    seam_points, tangents : ndarray of shape (M, 3)
        The seam's stations (M >= 3, in any order) and their tangents along the contour
        (the Darboux frames' ``t``, :func:`station_frames`), normalised here; stations
        whose tangent is zero or not finite are left out.
    points, normals : ndarray of shape (P, 3)
        The surface beside the seam and its unit normals (P >= 1).
    slide : float
        RMS displacement of the seam stations, coordinate units (> 0).
    surface_scale : float
        How far the surface may leave itself (its scatter), coordinate units (> 0).

    Returns
    -------
    alignment : float
        Median over the stations of ``cos^2`` of the angle between the tangent and the
        velocity (0: the motion moves the seam square across itself everywhere, as a
        section; about 0.5 for a seam at random angles to it within the tangent plane);
        NaN for fewer than 3 stations with a tangent, or when the best motion stands still
        at the seam.
    motions : ndarray of shape (2, 4, 4) or (0, 4, 4)
        The motion either way, in the frame of the inputs; none when the alignment is NaN.

    References
    ----------
    H. Pottmann, T. Randrup, "Rotational and helical surface approximation for reverse
    engineering", Computing 60 (1998) 307-322.
    """
    e = np.asarray(seam_points, dtype=np.float64)
    t = np.asarray(tangents, dtype=np.float64)
    length = np.linalg.norm(t, axis=1) if len(t) else np.zeros(0)
    keep = np.isfinite(length) & (length > 1e-12) & np.isfinite(e).all(axis=1)
    if keep.sum() < 3:
        return float("nan"), np.empty((0, 4, 4))
    e, t = e[keep], t[keep] / length[keep, None]
    frame, s, y = _kinematic_frame(e, points)
    size = frame[0, 0]
    eye = np.eye(3)
    speed = sum(_gram(_velocity_rows(s, np.broadcast_to(eye[k], s.shape))) for k in range(3))
    on_surface = _gram(_velocity_rows(y, np.asarray(normals, dtype=np.float64)))
    A = on_surface * (size / surface_scale) ** 2 + _gram(_velocity_rows(s, t)) * (size / slide) ** 2
    x = _least_twist(A, speed)
    if x is None:
        return float("nan"), np.empty((0, 4, 4))
    v = np.cross(x[:3], s) + x[3:]
    cos2 = np.sum(v * t, axis=1) ** 2 / np.maximum(np.sum(v * v, axis=1), 1e-300)
    return float(np.median(cos2)), _screw_motions(x, frame, slide)


def _kinematic_frame(seam: np.ndarray, points: np.ndarray) -> tuple:
    """``(frame, s, y)``: the similarity ``frame`` (4, 4) that takes coordinates centred on the
    seam's mean and divided by the surface's RMS distance from it back to the inputs, and the
    seam stations `s` and surface `points` `y` in those coordinates (a well-conditioned fit)."""
    c0 = seam.mean(axis=0)
    band = np.asarray(points, dtype=np.float64) - c0
    size = float(np.sqrt(np.mean(np.sum(band * band, axis=1)))) or 1.0
    frame = np.eye(4)
    frame[:3, :3] *= size
    frame[:3, 3] = c0
    return frame, (seam - c0) / size, band / size


def _velocity_rows(x: np.ndarray, u: np.ndarray) -> np.ndarray:
    """Rows ``(x × u, u)`` (K, 6): each times a twist ``(w, c)`` is ``u · (w × x + c)``, the
    component along `u` of the velocity at `x`."""
    return np.hstack([np.cross(x, u), u])


def _gram(rows: np.ndarray) -> np.ndarray:
    return rows.T @ rows / len(rows)


def _least_twist(A: np.ndarray, B: np.ndarray) -> np.ndarray | None:
    """The twist (6,) that minimises ``x A x / x B x``, scaled to ``x B x = 1``; None when
    the best one has no `B`-norm (it stands still where `B` measures)."""
    ridge = B + 1e-9 * np.trace(B) * np.eye(6)
    _, vec = eigh(A, ridge)
    norm = float(vec[:, 0] @ B @ vec[:, 0])
    if not norm > 1e-6 * float(vec[:, 0] @ ridge @ vec[:, 0]):
        return None
    return vec[:, 0] / np.sqrt(norm)


def _screw_motions(x: np.ndarray, frame: np.ndarray, slide: float) -> np.ndarray:
    """The motions ``exp(+-slide / size * twist)`` (2, 4, 4) of twist `x` given in the
    normalised coordinates of `frame` (:func:`_kinematic_frame`), in the inputs' frame."""
    twist = np.zeros((4, 4))
    twist[:3, :3] = [[0.0, -x[2], x[1]], [x[2], 0.0, -x[0]], [-x[1], x[0], 0.0]]
    twist[:3, 3] = x[3:]
    back = np.linalg.inv(frame)
    return np.array([frame @ expm(sign * slide / frame[0, 0] * twist) @ back
                     for sign in (1.0, -1.0)])


def slide_return(a: SeamSide, b: SeamSide, transform: np.ndarray, seam_b: np.ndarray, *,
                 h: float, slide: float, iterations: int = 15) -> float:
    """How far the polish pulls a join back after it is slid along its own seam.

    A smooth seam (near a circle or a line) fits itself slid along it, so the tests of
    its shape cannot tell whether anything fixes the join along it. The polish
    (:func:`polish_sides`) can: it pulls a slid join back when what it fits (the seam's
    departure from its circle, the contours where they part at the seam's ends, the
    surfaces beside it) changes along the slide. A vessel's rim on a surface of
    revolution, slid about the vessel's axis, still fits everywhere (the ambiguity is
    real) and stays where it is put; a seam that departs from its circle by a fraction of
    a spacing, or whose outlines part sharply at its ends, comes back. A plane section of
    a smooth surface often does not: to the polish it is as ambiguous as a rim. Each of
    the two slides of :func:`slide_motions` is polished for `iterations` steps; the
    result is the smaller of the two fractions
    ``1 - d_back / d_slid`` (mean displacement of b's seam points from where `transform`
    puts them): 1 when both slides come all the way back, 0 or less when the polish leaves
    them where they were.

    Parameters
    ----------
    a, b : SeamSide
        The seam sides of the join (:func:`seam_side`).
    transform : ndarray of shape (4, 4)
        The polished join, b into a.
    seam_b : ndarray of shape (M, 3)
        b's seam points (M >= 3) in b's frame.
    h : float
        Point spacing, coordinate units.
    slide : float
        Arc length of each slide, coordinate units.
    iterations : int
        Polish steps after each slide.

    Returns
    -------
    fraction : float
        Dimensionless, at most 1.
    """
    T = np.asarray(transform, dtype=np.float64)
    here = seam_b @ T[:3, :3].T + T[:3, 3]

    def gap(X: np.ndarray) -> float:
        return float(np.mean(np.linalg.norm(seam_b @ X[:3, :3].T + X[:3, 3] - here, axis=1)))

    worst = np.inf
    for M in slide_motions(here, slide):
        slid = M @ T
        back = polish_sides(a, b, slid, h=h, iterations=iterations)
        d0 = gap(slid)
        worst = min(worst, 1.0 - gap(back) / d0 if d0 > 0 else 1.0)
    return float(worst)


def slide_departure(points: np.ndarray, normals: np.ndarray, seam_points: np.ndarray, *,
                    h: float, slide: float, radius: float, floor: float = 0.0) -> float:
    """How far a fragment's surface beside a seam leaves itself when slid along the seam.

    The slides are those of :func:`slide_motions` (either way along the seam's circle or
    line) and of :func:`self_slides` (the screw that best keeps both the seam and this
    surface on themselves). A vessel's rim on a surface of revolution, slid about the
    vessel's axis, stays on its own surface, and so does the surface beside it: a join
    along it is truly ambiguous. A plane section of a generic surface (a clean break across
    a scanned part) is as smooth a seam, but the surface beside it, slid along it, leaves
    itself: the surfaces, not the contours, fix the join along such a seam. A plane section
    of a sphere, a cylinder or a plane (a clean break of a machined part) slides with the
    surface's own motions, which a short arc's circle often misses: on a sphere cap cut by
    planes, noise-free (``python -m benchmarks heldout``), wrong joins departed 5.5-6.4
    along their circles and 0.01-0.02 along the fitted screws, those of a cup 2.8-8.1 and
    0.07-0.56, where true joins of the bunny range scan bun045.ply cut by planes stayed at
    3.4-8.4 (3.8-8.4 along their circles; twenty-eighth session's design measurements,
    BENCHMARKS.md). The departure of the
    fragment's points within `radius` of the seam is the median distance of each slid
    point to the tangent plane of its nearest point (slid points that leave the
    fragment, farther than ``2 h`` from any point, are not counted), divided by the same
    median for each point and its nearest other point, unslid, or by `floor` if that is
    more (a noise-free sample lies on its own tangent planes to rounding): about 1 for a
    surface that the slide maps onto itself (the sampling and the noise in both), more for
    one it does not. The result is the smallest of the slides' departures (a screw that
    leaves the fragment is not counted; the seam's own slides must stay on it).

    Parameters
    ----------
    points, normals : ndarray of shape (P, 3)
        The fragment's points and unit normals.
    seam_points : ndarray of shape (M, 3)
        Points along the seam (M >= 3), in the fragment's frame.
    h : float
        Point spacing, coordinate units.
    slide : float
        Arc length of each slide, coordinate units.
    radius : float
        How far from the seam the surface is compared, coordinate units.
    floor : float
        Least scatter the departure is measured against, coordinate units.

    Returns
    -------
    departure : float
        Dimensionless; NaN when fewer than 10 points lie within `radius` of the seam, or
        stay on the fragment after a slide along the seam's circle or line (a screw slide
        after which too few stay is not counted).
    """
    seam_p = np.asarray(seam_points, dtype=np.float64)
    surface = _Band.of(points, normals, seam_p, h=h, radius=radius, floor=floor)
    if surface is None:
        return float("nan")
    # the seam is known no better than the points' scatter
    kinematic = self_slides(seam_p, surface.points, surface.normals, slide,
                            surface_scale=surface.scatter,
                            seam_scale=max(circle_deviation(seam_p), surface.scatter))
    worst = np.inf
    for i, M in enumerate(np.concatenate([slide_motions(seam_p, slide), kinematic])):
        d = surface.departure(M)
        if np.isfinite(d):
            worst = min(worst, d)
        elif i < 2:
            return float("nan")  # the seam's own slide leaves the fragment
    return float(worst)


def section_departure(points: np.ndarray, normals: np.ndarray, seam_points: np.ndarray,
                      tangents: np.ndarray, *, h: float, slide: float, radius: float,
                      floor: float = 0.0) -> tuple[float, float]:
    """How nearly a seam is a cross-section of a surface that continues itself.

    The surface beside the seam (the fragment's points within `radius` of it) is moved by
    :func:`cross_slides`, the motion that best keeps it on itself while moving the seam
    across itself, and its departure is measured as in :func:`slide_departure`. A seam
    moved square across itself (a small alignment) by a motion that keeps the surface on
    itself (a departure of about 1) is a section of that surface, and its shape is the
    surface's: the profile of a bent sheet at the part's own edge, or a vessel cut through
    its axis.

    Parameters
    ----------
    points, normals : ndarray of shape (P, 3)
        The fragment's points and unit normals.
    seam_points, tangents : ndarray of shape (M, 3)
        The seam's stations in the fragment's frame and their unit tangents along the
        contour.
    h, radius, floor : float
        As for :func:`slide_departure` (coordinate units).
    slide : float
        RMS displacement of the seam stations by the motion, coordinate units.

    Returns
    -------
    alignment, departure : float
        The motion's alignment (:func:`cross_slides`: the median ``cos^2`` of its angle to
        the seam) and the surface's departure (dimensionless, as :func:`slide_departure`,
        the smaller either way); both NaN when fewer than 10 points lie within `radius` or
        fewer than 3 stations are given, the departure NaN when the motion moves the surface
        off the fragment either way.
    """
    seam_p = np.asarray(seam_points, dtype=np.float64)
    surface = _Band.of(points, normals, seam_p, h=h, radius=radius, floor=floor)
    if surface is None or len(seam_p) < 3:
        return float("nan"), float("nan")
    alignment, motions = cross_slides(seam_p, tangents, surface.points, surface.normals, slide,
                                      surface_scale=surface.scatter)
    d = [surface.departure(M) for M in motions]
    d = [x for x in d if np.isfinite(x)]
    return alignment, float(min(d)) if d else float("nan")


@dataclass(frozen=True, eq=False)
class _Band:
    """A fragment's surface beside a seam, to measure how far a motion moves it off itself."""

    all_points: np.ndarray  # (P, 3) the fragment's points
    all_normals: np.ndarray  # (P, 3)
    tree: cKDTree  # on all_points
    near: np.ndarray  # (P,) bool: within the radius of the seam
    scatter: float  # median distance of a point to its nearest neighbour's tangent plane
    h: float

    @property
    def points(self) -> np.ndarray:
        return self.all_points[self.near]

    @property
    def normals(self) -> np.ndarray:
        return self.all_normals[self.near]

    @classmethod
    def of(cls, points: np.ndarray, normals: np.ndarray, seam_points: np.ndarray, *, h: float,
           radius: float, floor: float) -> _Band | None:
        """The points within `radius` of `seam_points`, with a scatter of at least `floor`
        (a noise-free sample lies on its own tangent planes to rounding); None for fewer
        than 10."""
        p = np.asarray(points, dtype=np.float64)
        n = np.asarray(normals, dtype=np.float64)
        tree = cKDTree(p)
        near = np.isfinite(cKDTree(seam_points).query(p, distance_upper_bound=radius)[0])
        if near.sum() < 10:
            return None
        _, k2 = tree.query(p[near], k=2)
        scatter = max(_plane_offset(p[near], p, n, k2[:, 1]), floor, 1e-12 * h)
        return cls(p, n, tree, near, scatter, h)

    def departure(self, M: np.ndarray) -> float:
        """The median distance of the band's points moved by `M` (4, 4) to the tangent plane
        of their nearest point, over the scatter; points that leave the fragment (farther
        than ``2 h`` from any point) are not counted, and NaN when fewer than 10 stay."""
        q = self.points @ M[:3, :3].T + M[:3, 3]
        d, k = self.tree.query(q)
        on = d < 2.0 * self.h
        if on.sum() < 10:
            return float("nan")
        return _plane_offset(q[on], self.all_points, self.all_normals, k[on]) / self.scatter


def _plane_offset(q: np.ndarray, points: np.ndarray, normals: np.ndarray, k: np.ndarray) -> float:
    """The median distance of points `q` (K, 3) to the tangent planes of ``points[k]``."""
    return float(np.median(np.abs(np.sum((q - points[k]) * normals[k], axis=1))))


def seam_support(a: SeamSide, b: SeamSide, transform: np.ndarray, *, h: float,
                 tol: float = 1.5) -> float:
    """How well b's edge lies along a's under `transform` (b -> a, ``(4, 4)``).

    ``n exp(-(rms / h)^2)``: ``n`` of b's edge stations lie within ``tol h`` of a's, at RMS
    distance ``rms`` (coordinate units, like `h`). The gate is that of the edge term of
    :func:`seam_rows`, so this is the seam a polish step sees. Dimensionless; 0 when no
    station is that close.
    """
    R, t = transform[:3, :3], transform[:3, 3]
    d, _ = a.edge_tree.query(b.edge @ R.T + t, distance_upper_bound=tol * h)
    d = d[np.isfinite(d)]
    if not len(d):
        return 0.0
    return float(len(d) * np.exp(-np.mean(d**2) / h**2))


@dataclass(frozen=True, eq=False)
class SeamSide:
    """One fragment's side of a seam, in its own frame: the edge stations of one contour
    and the points (with normals) within ``surface_radius + 3`` h of them, with kd-trees.

    Only points near their own edge can come near the other's edge at a seam; the trees
    are built once and serve every step of :func:`polish_join` and
    :func:`refit3d.joins.polish_assembly`.
    """

    edge: np.ndarray
    edge_tree: cKDTree
    points: np.ndarray
    normals: np.ndarray
    tree: cKDTree


def seam_side(points: np.ndarray, normals: np.ndarray, edge: np.ndarray, *, h: float,
              surface_radius: float = 5.0) -> SeamSide:
    """The :class:`SeamSide` of a fragment (points, normals (N, 3)) along `edge` (M, 3)."""
    edge_tree = cKDTree(edge)
    pts, nrm = _near(points, normals, edge_tree, (surface_radius + 3.0) * h)
    return SeamSide(edge, edge_tree, pts, nrm, cKDTree(pts))


def seam_rows(a: SeamSide, b: SeamSide, T: np.ndarray, *, h: float,
              surface_radius: float = 5.0, surface_weight: float = 3.0,
              plane_radius: float = 1.5, symmetric: bool = False,
              robust: bool = False) -> tuple[np.ndarray, np.ndarray] | None:
    """Linearised residuals of a seam (the objective of :func:`polish_join`), in a's frame.

    Returns ``(J, r)``, ``J`` of shape (K, 6) and ``r`` of shape (K,): a small motion
    ``x`` of b (rotation vector, translation; in a's frame, applied after `T`) reduces the
    residuals to about ``r - J x``, so ``lstsq(J, r)`` is one Gauss-Newton step. None when
    fewer than three of b's edge stations lie within ``1.5 h`` of a's.

    With `symmetric`, a point pair (x of b, q of a) counts along ``n_a + n_b`` (normalised)
    rather than along the tangent plane's normal at q: the symmetric point-to-plane
    objective (Rusinkiewicz 2019, "A Symmetric Objective Function for ICP"). Two points of
    one circular arc span a chord perpendicular to the sum of their normals, so a surface
    of constant curvature across the seam leaves no residual at the true pose, however far
    apart the pair; the tangent plane at q departs from it by ``kappa d^2 / 2`` and turns
    the hinge by up to about ``kappa d / 2`` (pairs up to d apart). b's normal turns with
    b, which adds its term to ``J`` (``-(n_b / |n_a + n_b|) x (q - x)`` in the rotation;
    the turn of the normalisation, a term in the residual itself, is left out, as
    Gauss-Newton may: it vanishes at the optimum of a surface the objective fits exactly).

    With `robust`, each surface pair is weighted (iteratively reweighted least squares,
    the weights fixed within a step) by two Cauchy weights ``1 / (1 + (e / (c s))^2)``
    (:data:`CAUCHY_C`, 95 % efficiency on Gaussian errors): one on the angle between the
    pair's two normals (Godin, Rioux and Baribeau 1994, "compatible" point pairs;
    Rusinkiewicz and Levoy 2001, 3.4), scale ``s`` the larger of 1.4826 times their median
    and :data:`ROBUST_ANGLE_FLOOR` degrees, and then one on the residual so weighted, scale
    the larger of 1.4826 times the median absolute residual and :data:`ROBUST_RESIDUAL_FLOOR`
    h. A surface that creases near the seam (a rim, a carination, a chip) pairs normals that
    disagree by the crease angle, and without the weights its far side turns the hinge: a
    flat side against one creased by 20 degrees 1-2 h from the seam (points and normals
    exact, symmetric pairs up to 3 h, from a 1-degree hinge, 3 seeds) ends 0.9-5.6 degrees
    off about the seam, 0.08-0.14 with them (a one-off sweep, BENCHMARKS.md, thirty-second
    session's design measurements; ``tests/test_seam.py`` holds 1.5 and 2 h). They help
    less in noise (position noise 0.1 h: 1.1-5.7 against 1.5-3.1 degrees) and not at all
    at 0.3 h, nor where the crease lies within 0.5 h of the seam and most pairs straddle it.
    """
    R, t = T[:3, :3], T[:3, 3]
    eb, pb, nb = b.edge @ R.T + t, b.points @ R.T + t, b.normals @ R.T
    d, i = a.edge_tree.query(eb, distance_upper_bound=1.5 * h)
    ok = np.isfinite(d)
    src, dst = eb[ok], a.edge[i[ok]]
    if len(src) < 3:
        return None
    rows = [np.zeros((len(src), 6)) for _ in range(3)]
    for k in range(3):
        rows[k][:, :3] = _cross(src, np.eye(3)[k])
        rows[k][:, 3 + k] = 1.0
    rhs = [dst[:, k] - src[:, k] for k in range(3)]
    xb, ia = _plane_pairs(a, pb, plane_radius * h, surface_radius * h)
    # a's points in b's frame: the trees on b's own edge and points serve every step
    xa, ib = _plane_pairs(b, (a.points - t) @ R, plane_radius * h, surface_radius * h)
    planes = [(pb[xb], a.points[ia], a.normals[ia]), (pb[ib], a.points[xa], nb[ib])]
    n_plane = sum(len(p[0]) for p in planes)
    ws = surface_weight * np.sqrt(len(src) / max(1, n_plane))
    # per pair a's normal at q and b's at x, for the two kinds of pairs in turn
    pair_normals = ([(a.normals[ia], nb[xb]), (a.normals[xa], nb[ib])]
                    if symmetric or robust else [])
    turning = [np.zeros((0, 3)), np.zeros((0, 3))]
    if symmetric:
        sym = [_symmetric_normals(na, nbx) for na, nbx in pair_normals]
        planes = [(x, q, m) for (x, q, _), (m, _) in zip(planes, sym, strict=True)]
        turning = [nt for _, nt in sym]
    surf_J, surf_r = [], []
    for (x, q, n), nt in zip(planes, turning, strict=True):
        if len(x):
            J = np.column_stack([_cross(x, n), n])
            if len(nt):  # b's normal turns with b, and with it the normal n_a + n_b
                J[:, :3] -= _cross(nt, q - x)
            surf_J.append(J)
            surf_r.append(np.einsum("ij,ij->i", q - x, n))
    if surf_J:
        J, r = np.vstack(surf_J), np.concatenate(surf_r)
        if robust:
            cos = np.abs(np.concatenate([np.einsum("ij,ij->i", na, nbx)
                                         for na, nbx in pair_normals]))
            angle = np.degrees(np.arccos(np.clip(cos, 0.0, 1.0)))
            w = np.sqrt(_cauchy_weights(angle, ROBUST_ANGLE_FLOOR))
            J, r = J * w[:, None], r * w
            w = np.sqrt(_cauchy_weights(r, ROBUST_RESIDUAL_FLOOR * h))
            J, r = J * w[:, None], r * w
        rows.append(ws * J)
        rhs.append(ws * r)
    return np.vstack(rows), np.concatenate(rhs)


#: Tuning constant of the Cauchy weights of :func:`seam_rows` (95 % asymptotic efficiency
#: at Gaussian errors; Holland and Welsch 1977).
CAUCHY_C = 2.385
#: Least scale (degrees) of the normal-angle weights of :func:`seam_rows`: normals that
#: agree to within noise are never told apart.
ROBUST_ANGLE_FLOOR = 1.0
#: Least scale (in h) of the residual weights of :func:`seam_rows`: a seam fitted almost
#: exactly does not end up weighing only its closest pairs.
ROBUST_RESIDUAL_FLOOR = 0.02


def _cauchy_weights(e: np.ndarray, floor: float) -> np.ndarray:
    """Cauchy IRLS weights ``1 / (1 + (e / (c s))^2)`` of errors `e`, ``(K,)``; the scale
    ``s`` is the larger of 1.4826 times the median ``|e|`` and `floor`."""
    s = max(1.4826 * float(np.median(np.abs(e))), floor)
    return 1.0 / (1.0 + (e / (CAUCHY_C * s)) ** 2)


def _symmetric_normals(na: np.ndarray, nb: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """The normal of the symmetric point-to-plane objective (Rusinkiewicz 2019), to which
    the chord between two points of one circular arc is perpendicular: ``m = (n_a + n_b) /
    |n_a + n_b|`` row-wise, b's normals ``(K, 3)`` turned to a's side first; and b's share
    of it, ``n_b / |n_a + n_b|``, which turns with b."""
    nb = np.where((np.einsum("ij,ij->i", na, nb) < 0.0)[:, None], -nb, nb)
    m = na + nb
    s = np.maximum(np.linalg.norm(m, axis=1, keepdims=True), 1e-12)
    return m / s, nb / s


def _plane_pairs(side: SeamSide, x: np.ndarray, radius: float,
                 near: float) -> tuple[np.ndarray, np.ndarray]:
    """The points `x` (in `side`'s frame) within `radius` of one of `side`'s points and
    within `near` of its edge stations: their indices into `x`, ascending, and their
    nearest points' indices into ``side.points``. The nearest-point query comes first: it
    keeps fewer points than the edge query (`radius` < `near`), and the two tests commute."""
    d, i = side.tree.query(x, distance_upper_bound=radius)
    hit = np.flatnonzero(np.isfinite(d))
    hit = hit[np.isfinite(side.edge_tree.query(x[hit], distance_upper_bound=near)[0])]
    return hit, i[hit]


def _cross(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Row-wise cross product of (N, 3) arrays (or one of shape (3,)); ``np.cross`` without
    its overhead, which dominated the small products of each polish step."""
    return np.stack([a[..., 1] * b[..., 2] - a[..., 2] * b[..., 1],
                     a[..., 2] * b[..., 0] - a[..., 0] * b[..., 2],
                     a[..., 0] * b[..., 1] - a[..., 1] * b[..., 0]], axis=-1)


def _near(points: np.ndarray, normals: np.ndarray, edge_tree: cKDTree,
          radius: float) -> tuple[np.ndarray, np.ndarray]:
    """The points (and their normals) within `radius` of the edge stations (their tree)."""
    near = np.isfinite(edge_tree.query(points, distance_upper_bound=radius)[0])
    return points[near], normals[near]


def smooth_stations(stations: np.ndarray, *, closed: bool, half_window: int,
                    tol: float) -> np.ndarray:
    """Stations on a smooth circular (or straight) stretch of the curve.

    The stretch of ``2 half_window + 1`` stations around each station deviates from its
    best-fitting circle by less than `tol` (:func:`circle_deviation`). A vessel's own rim is
    such a stretch over its whole length; a fracture line only here and there.

    Parameters
    ----------
    stations : ndarray of shape (M, 3)
        Curve points at a uniform arc-length step.
    closed : bool
        Windows wrap around a closed curve, and are shifted inside an open one.
    half_window : int
    tol : float
        Coordinate units.

    Returns
    -------
    smooth : ndarray of shape (M,), bool
    """
    m = len(stations)
    w = int(max(2, min(half_window, (m - 1) // 2)))
    if m < 5:
        return np.zeros(m, dtype=bool)
    off = np.arange(-w, w + 1)
    centres = np.arange(m)
    if closed:
        idx = (centres[:, None] + off) % m
    else:
        start = np.clip(centres - w, 0, m - 2 * w - 1)
        idx = start[:, None] + (off + w)
    return np.asarray(circle_deviation(stations[idx])) < tol
