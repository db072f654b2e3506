"""One face of a thick sherd: a closed scan split into its smooth faces at the creases.

The paper's method matches the *boundary* of a scanned sheet (2.1.1). A scanner turned
round a thick sherd gives a closed surface instead: the outer face, the inner face and the
fracture faces (and the rim's lip) between them, with no boundary at all. Mating sherds
meet along the edges of their outer faces (and of their inner ones), so one face of each,
the same one for every sherd, is a sheet the method can reassemble.

A point of the outer or inner face sees the other face across the wall, along its normal
and parallel to it; a point of a fracture face, or on a crease (where its tangent plane
turns half way between two faces, and its neighbourhood spreads off that plane), does
not. The faces are the regions of such points over which the tangent plane turns
smoothly: two neighbouring points belong to one face when their normals differ by less
than ``CREASE_DEG`` and each lies on the other's tangent plane (within the noise). Each
region lies on the side of the wall opposite to the one it sees; the two sides' regions
together are the outer and the inner face. The outer one lies farther from the axis of
revolution that the sherd's normals fit (every normal of a surface of revolution meets
its axis); with no axis (a flat sherd), it is the face that bends away from the other
(its normals, pointing away from the other face, diverge). The face kept then grows into
the crease bands along its edge, so that its boundary is the fracture line.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from refit3d._validate import as_points
from refit3d.errors import InputError
from refit3d.neighbors import _local_planes, _plane_fits, knn, point_spacing, surface_noise

__all__ = ["CREASE_DEG", "FACE_GRAPH_K", "MIN_FACE_PART", "SIDES", "Face", "meridian_deviation",
           "revolution_axis", "sherd_face", "split_faces"]

#: Largest angle (degrees) between the normals of two neighbouring points of one face.
#: The faces of a sherd meet at 60-120 degrees; a vessel's wall turns by well under a
#: degree per point spacing.
CREASE_DEG = 30.0
#: Neighbours per point in the graph whose connected components are the faces (about one
#: ring, radius ~1.3 h): a sherd thicker than about 2 h keeps its two faces apart.
FACE_GRAPH_K = 8
#: Least share of the points of each of the two largest faces for a closed shell: below
#: it the scan is one open sheet (or a shape with no two dominant faces).
MIN_FACE_PART = 0.15
#: A point looks along its normal for the sherd's other face in steps of h / 2, or this
#: share of the depth reached, whichever is longer (walls of any thickness, in few steps).
RAY_STEP = 0.1
#: A face sees the other across the wall no farther than this times the wall's thickness
#: (the median depth at which points see a parallel surface), plus 2 h: real walls vary.
WALL_SPREAD = 1.5
#: Least share of boundary points of a scan that is one open sheet: a closed surface
#: without two faces (a ball) has none but the noise's strays.
MIN_SHEET_BOUNDARY = 0.005
#: Largest median sine of the normals' angle with the meridian planes of an axis of
#: revolution (:func:`revolution_axis`): 0.26 is 15 degrees.
MAX_MERIDIAN_DEVIATION = 0.26
#: Passes of the growth of a face into its crease bands (each reaches 2 h further), and
#: its tolerance off the face's plane, away from the other side and towards it: this many
#: noise deviations, plus 0.1 h. A fracture face's rows lie towards the other side, the
#: first a spacing or so below the face: it stays out while the noise is well under h.
GROW_PASSES, GROW_TOL_NOISE, GROW_TOL_IN_NOISE = 3, 2.0, 1.0
#: A face that sees no sided face joins the side it comes within this many h of (and the
#: face it sees the other side), if the normals of one of the two turn from those of its
#: side by less than this many degrees: a vessel's shoulder bends its outer face by
#: less, a fracture face meets both faces at about 90.
NEAR_SIDE_H, SIDE_TURN_DEG = 4.0, 60.0
#: A point is on a crease when its neighbourhood spreads off its plane by more than this
#: many times the noise variance (:func:`refit3d.neighbors.surface_noise`), floored at
#: ``(SPREAD_FLOOR_H h)^2`` so that a noise-free face's own curvature is no crease.
CREASE_SPREAD, SPREAD_FLOOR_H = 2.5, 0.1
#: Tangent-plane tolerance of the face graph: this many noise deviations, plus 0.1 h.
PLANE_TOL_NOISE, PLANE_TOL_H = 3.0, 0.1
#: Faces :func:`sherd_face` can return.
SIDES = ("outer", "inner")


@dataclass(frozen=True)
class Face:
    """One face of a scanned sherd (:func:`sherd_face`).

    Attributes
    ----------
    indices : ndarray of shape (M,), int64
        The face's points, ascending indices into the input points.
    side : str
        ``"outer"`` or ``"inner"``; ``"sheet"`` when the scan was one open sheet already
        (all of it is returned).
    cue : str
        What told outer from inner: ``"axis"`` (the outer face lies farther from the
        axis of revolution the sherd fits, :func:`revolution_axis`), ``"curvature"``
        (no axis: the outer face has the larger mean curvature), or ``""`` for a sheet.
    margin : float
        How clearly, in h: the difference of the two faces' mean distances to the axis
        (about the wall's thickness), or the bulge (sagitta) that half the difference of
        their mean curvatures makes over the sherd's RMS radius. Near zero for a flat
        sherd, whose sides cannot be told from its shape.
    """

    indices: np.ndarray
    side: str
    cue: str
    margin: float

    @property
    def faces(self) -> int:
        """Sides found with at least ``MIN_FACE_PART`` of the points: 1 for a sheet, else
        2."""
        return 1 if self.side == "sheet" else 2


def split_faces(points: np.ndarray, *, h: float | None = None,
                crease_deg: float = CREASE_DEG) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Label the smooth faces of a scanned surface, split at its creases.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    h : float, optional
        Point spacing (:func:`refit3d.neighbors.point_spacing` by default).
    crease_deg : float
        Largest normal turn (degrees) between neighbouring points of one face.

    Returns
    -------
    labels : ndarray of shape (N,), int64
        Face of each point, 0 the largest; -1 for a point in no face of at least 10 points
        (fracture faces, crease bands, stray points).
    normals : ndarray of shape (N, 3), float64
        Unit normals of the points' tangent planes (eq 1-2; sign arbitrary).
    opposite : ndarray of shape (N,), int64
        The point of the wall's other face each point sees along its normal; -1 if none.
    """
    pts = as_points(points, name="points")
    n = len(pts)
    h = point_spacing(pts) if h is None else float(h)
    tree = cKDTree(pts)
    sigma = surface_noise(pts, tree=tree)
    normals, spread = _face_planes(pts, tree, sigma, h)
    opposite = _opposite_points(pts, normals, tree, h, sigma)
    face_like = (opposite >= 0) & (spread <= CREASE_SPREAD * (sigma**2 + (SPREAD_FLOOR_H * h) ** 2))
    _, nbr = knn(pts, FACE_GRAPH_K, tree=tree)
    i = np.repeat(np.arange(n), nbr.shape[1])
    j = nbr.ravel()
    keep = face_like[i] & face_like[j]
    i, j = i[keep], j[keep]
    d = pts[j] - pts[i]
    tol = PLANE_TOL_NOISE * sigma + PLANE_TOL_H * h
    same = ((np.abs(np.einsum("ij,ij->i", normals[i], normals[j]))
             >= np.cos(np.radians(crease_deg)))
            & (np.abs(np.einsum("ij,ij->i", normals[i], d)) <= tol)
            & (np.abs(np.einsum("ij,ij->i", normals[j], d)) <= tol))
    graph = coo_matrix((np.ones(int(same.sum())), (i[same], j[same])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    comp[~face_like] = -1
    labels = np.full(n, -1, dtype=np.int64)
    on = comp >= 0
    size = np.bincount(comp[on])
    # faces by size, largest first; ties by their least point index
    first = np.full(len(size), n)
    np.minimum.at(first, comp[on], np.flatnonzero(on))
    order = np.lexsort((first, -size))
    rank = np.empty(len(size), dtype=np.int64)
    rank[order] = np.arange(len(size))
    labels[on] = np.where(size[comp[on]] >= 10, rank[comp[on]], -1)
    return labels, normals, opposite


def sherd_face(points: np.ndarray, *, side: str = "outer", h: float | None = None) -> Face:
    """The outer (or inner) face of a closed scan of a thick sherd.

    The scan is split into faces (:func:`split_faces`). The largest is one side of the
    wall; every face that sees it across the wall is on the other side, every face that
    sees one of those on the first (face by face, by most of its points). Each side must
    hold at least ``MIN_FACE_PART`` of the points. The outer side is the one farther
    from the axis of revolution that the two sides' normals fit
    (:func:`revolution_axis`); without an axis (a flat sherd, or a shape far from one of
    revolution), the one with the larger mean curvature, its normals pointing away from
    the other side (the curvature from the normals' divergence between neighbours). The
    chosen side then grows into its crease bands (:func:`_grown`). A scan that is one
    open sheet already (one side, most points see no other face, and it has a boundary)
    is returned whole.

    Parameters
    ----------
    points : ndarray of shape (N, 3), float64
    side : {"outer", "inner"}
    h : float, optional
        Point spacing (measured by default).

    Returns
    -------
    Face

    Raises
    ------
    InputError
        `side` unknown; or a closed scan whose two faces cannot be told apart (the wall too
        thin, or the scan too noisy, for its point spacing); or no face holds
        ``MIN_FACE_PART`` of the points.
    """
    if side not in SIDES:
        raise InputError(f"side: expected one of {', '.join(SIDES)}, got {side!r}")
    pts = as_points(points, name="points")
    h = point_spacing(pts) if h is None else float(h)
    if not np.isfinite(h) or h <= 0:
        raise InputError(f"h: expected a positive point spacing, got {h!r}")
    labels, normals, opposite = split_faces(pts, h=h)
    sides = _sides(pts, normals, labels, opposite, h)
    a, b = np.flatnonzero(sides == 0), np.flatnonzero(sides == 1)
    if min(len(a), len(b)) < MIN_FACE_PART * len(pts):
        if np.mean(opposite >= 0) >= 0.5:
            raise InputError("a closed surface whose two faces could not be told apart (the "
                             "wall is too thin, or the scan too noisy, for its point "
                             "spacing)")
        if _boundary_share(pts) < MIN_SHEET_BOUNDARY:
            raise InputError("a closed surface with no two faces across a wall (not a "
                             "sherd's scan)")
        return Face(np.arange(len(pts), dtype=np.int64), "sheet", "", 0.0)
    both = np.concatenate([a, b])
    axis = revolution_axis(pts[both], normals[both])
    if axis is not None:
        centre, direction = axis
        far_a, far_b = (float(np.mean(np.linalg.norm(np.cross(pts[x] - centre, direction),
                                                     axis=1))) for x in (a, b))
        cue, a_outer, margin = "axis", far_a >= far_b, abs(far_a - far_b) / h
    else:
        bend_a = _mean_curvature(pts, normals, a, b)
        bend_b = _mean_curvature(pts, normals, b, a)
        # the bulge (sagitta) that the difference bends over the sherd's RMS radius
        rho2 = float(np.mean(np.sum((pts[both] - pts[both].mean(axis=0)) ** 2, axis=1)))
        margin = 0.25 * abs(bend_a - bend_b) * rho2 / h
        cue, a_outer = "curvature", bend_a >= bend_b
    outer, inner = (a, b) if a_outer else (b, a)
    face, other = (outer, inner) if side == "outer" else (inner, outer)
    grown = _grown(pts, normals, labels, face, other, h)
    return Face(grown, side, cue, float(margin))


def revolution_axis(points: np.ndarray, normals: np.ndarray, *, min_spread: float = 0.05,
                    max_deviation: float = MAX_MERIDIAN_DEVIATION
                    ) -> tuple[np.ndarray, np.ndarray] | None:
    """The axis of the surface of revolution that the points and normals best fit.

    Every normal line of a surface of revolution meets its axis. With Pluecker
    coordinates ``(n, p x n)`` for the normal lines, the linear complex ``(c, c_bar)``
    minimising ``sum (c . (p x n) + c_bar . n)^2`` with ``|c| = 1`` (Pottmann and
    Randrup's method for the axes of surfaces of revolution; ``c_bar`` eliminated, the
    least eigenvector of a 3 x 3 matrix) has the axis as its own axis: direction ``c``,
    through ``c x c_bar``. (A cylinder's normals also all meet the axis at right angles,
    which leaves the complex's pitch free; its axis is the same.) Least squares weighs a
    normal's miss by its distance to the line, so with noisy normals a line near the
    points (through the centres of a neck's profile curvature) can beat the far axis:
    each of the three eigenvectors' axes is judged by the angle the normals make with
    its meridian planes instead (:func:`meridian_deviation`), and the best kept.

    Parameters
    ----------
    points, normals : ndarray of shape (N, 3), float64
        Normals of any sign.
    min_spread : float
        Least spread of the normal directions (the two smaller eigenvalues of their
        scatter, as a fraction of the largest, summed): nearly parallel normals (a flat
        sherd) fix no axis.
    max_deviation : float
        Largest :func:`meridian_deviation` of an axis (a shape far from one of
        revolution has none).

    Returns
    -------
    (centre, direction) : two ndarrays of shape (3,), or None
        A point of the axis and its unit direction; None when no axis is fixed.
    """
    p = as_points(points, name="points")
    n = as_points(normals, name="normals")
    if n.shape != p.shape:
        raise InputError(f"normals: expected shape {p.shape}, got {n.shape}")
    c0 = p.mean(axis=0)
    scale = float(np.sqrt(np.mean(np.sum((p - c0) ** 2, axis=1)))) or 1.0
    m = np.cross((p - c0) / scale, n)
    nn, nm, mm = n.T @ n, n.T @ m, m.T @ m
    w = np.linalg.eigvalsh(nn)
    if (w[0] + w[1]) / max(w[2], 1e-300) < min_spread:
        return None
    # an exact cylinder's normals span a plane only: the least-norm c_bar (pinv) is its
    # complex of pitch zero
    nn_inv = np.linalg.pinv(nn, rcond=1e-10)
    _, vec = np.linalg.eigh(mm - nm.T @ nn_inv @ nm)
    best, out = np.inf, None
    for c in vec.T:  # least squares favours lines near the points: judge each by angle
        c_bar = -nn_inv @ (nm @ c)
        centre = c0 + scale * np.cross(c, c_bar)
        dev = meridian_deviation(p, n, centre, c)
        if dev < best:
            best, out = dev, (centre, c)
    return out if best <= max_deviation else None


def meridian_deviation(points: np.ndarray, normals: np.ndarray, centre: np.ndarray,
                       direction: np.ndarray) -> float:
    """How far normals are from those of a surface of revolution about an axis.

    Parameters
    ----------
    points, normals : ndarray of shape (N, 3), float64
        Unit normals, any sign.
    centre, direction : ndarray of shape (3,)
        A point of the axis and its unit direction.

    Returns
    -------
    deviation : float
        The median sine of the angle between each normal and the plane through its point
        and the axis (its meridian plane); 0 for a surface of revolution about the axis,
        ``inf`` if every point lies on the axis.
    """
    around = np.cross(direction, points - centre)
    size = np.linalg.norm(around, axis=1)
    ok = size > 1e-12 * max(float(size.max()), 1e-300)
    if not ok.any():
        return np.inf
    return float(np.median(np.abs(np.einsum("ij,ij->i", normals[ok], around[ok]))
                           / size[ok]))


def _sides(pts: np.ndarray, normals: np.ndarray, labels: np.ndarray, opposite: np.ndarray,
           h: float) -> np.ndarray:
    """Side of the wall (0 or 1) of each point of a face, -1 elsewhere.

    Face 0 is side 0, the face it sees most (by points) side 1; then, faces by size, a
    face goes to the side opposite to the one it sees or is seen by most, until no face
    is added; then a face left over and the face it sees join the two sides they come
    nearest, if their normals agree with those sides' there (:func:`_side_gaps`), and
    faces are added again (a face that sees no sided face
    and lies near none, such as a fracture face seeing another across a notch, stays
    -1).
    """
    out = np.full(len(labels), -1, dtype=np.int64)
    if not (labels >= 0).any():
        return out
    n_faces = int(labels.max()) + 1
    sees = np.flatnonzero(opposite >= 0)
    src, dst = labels[sees], labels[opposite[sees]]
    ok = (src >= 0) & (dst >= 0) & (src != dst)
    votes = np.zeros((n_faces, n_faces))
    np.add.at(votes, (src[ok], dst[ok]), 1.0)
    votes = votes + votes.T
    side_of = np.full(n_faces, -1, dtype=np.int64)
    side_of[0] = 0
    if votes[0].any():
        side_of[int(np.argmax(votes[0]))] = 1
    while True:
        _propagate(side_of, votes)
        # a face split from its side by a crease of the face itself (a vessel's shoulder)
        # sees only its own counterpart: the two join the sides they lie next to, the
        # way round whose two gaps sum the least, if the planes of one of them continue
        # its side's (two fracture faces that see each other across a small sherd meet
        # both sides at about 90 degrees)
        loose = np.flatnonzero(side_of < 0)
        if len(loose) == 0 or not (side_of == 1).any():
            break
        placed = False
        for f in loose:
            g = int(np.argmax(votes[f])) if votes[f].any() else -1
            if g >= 0 and side_of[g] >= 0:
                continue  # placed by the next propagation
            gap_f, turn_f = _side_gaps(pts, normals, labels, side_of, f)
            gap_g, turn_g = (_side_gaps(pts, normals, labels, side_of, g) if g >= 0
                             else (np.zeros(2), np.ones(2)))
            ways = (gap_f[0] + gap_g[1], gap_f[1] + gap_g[0])
            way = int(np.argmin(ways))
            if (max(gap_f[way], gap_g[1 - way]) <= NEAR_SIDE_H * h and ways[0] != ways[1]
                    and max(turn_f[way], turn_g[1 - way]) >= np.cos(np.radians(SIDE_TURN_DEG))):
                side_of[f] = way
                placed = True
                break
        if not placed:
            break
    on = labels >= 0
    out[on] = side_of[labels[on]]
    return out


def _propagate(side_of: np.ndarray, votes: np.ndarray) -> None:
    """Give every face that sees (or is seen by) a sided face the opposite side, in
    place, until no face is added."""
    changed = True
    while changed:
        changed = False
        for f in np.flatnonzero(side_of < 0):
            v0, v1 = votes[f, side_of == 0].sum(), votes[f, side_of == 1].sum()
            if v0 + v1 > 0:
                side_of[f] = 1 if v0 > v1 else 0
                changed = True


def _side_gaps(pts: np.ndarray, normals: np.ndarray, labels: np.ndarray,
               side_of: np.ndarray, f: int) -> tuple[np.ndarray, np.ndarray]:
    """How near face `f` comes to the faces of side 0 and of side 1 (the 5th percentile of
    its points' distances to each), and how well its normals agree with theirs there (the
    median ``|n . n'|`` over its points nearest to each side, the nearest tenth); both of
    shape (2,)."""
    mine = np.flatnonzero(labels == f)
    gap, turn = np.empty(2), np.empty(2)
    for side in (0, 1):
        theirs = np.flatnonzero(np.isin(labels, np.flatnonzero(side_of == side)))
        d, j = cKDTree(pts[theirs]).query(pts[mine])
        gap[side] = np.percentile(d, 5)
        close = d <= np.percentile(d, 10)
        turn[side] = np.median(np.abs(np.einsum("ij,ij->i", normals[mine[close]],
                                                normals[theirs[j[close]]])))
    return gap, turn


def _face_planes(pts: np.ndarray, tree: cKDTree, sigma: float,
                 h: float) -> tuple[np.ndarray, np.ndarray]:
    """Tangent-plane normals from neighbourhoods grown with the noise
    (:func:`refit3d.joins.normal_neighbours`, at least 10 points), and the mean square
    distance of each neighbourhood to its plane (corrected for the fit's 3 degrees of
    freedom, as :func:`refit3d.neighbors.surface_noise`), squared coordinate units."""
    from refit3d.joins import normal_neighbours

    k = min(max(10, normal_neighbours(sigma, h)), len(pts))
    val, vec = _plane_fits(pts, pts, k, tree)
    spread = np.maximum(val[:, 0], 0.0) / max(k - 3, 1)
    return np.ascontiguousarray(vec[:, :, 0]), spread


def _opposite_points(pts: np.ndarray, normals: np.ndarray, tree: cKDTree, h: float,
                     sigma: float) -> np.ndarray:
    """The first point met along each point's normal (either way, from 1.5 h out to half
    the cloud's extent, in steps of h / 2 or ``RAY_STEP`` of the depth, whichever is
    longer) if its normal is within ``CREASE_DEG`` of the point's (the nearer of the two
    ways), and no farther than ``WALL_SPREAD`` times the median such depth (the wall's
    thickness) plus 2 h; -1 otherwise."""
    cos = np.cos(np.radians(CREASE_DEG))
    best = np.full(len(pts), np.inf)
    opposite = np.full(len(pts), -1, dtype=np.int64)
    reach = 0.5 * float(np.linalg.norm(np.ptp(pts, axis=0)))
    depths = [1.5 * h]
    while depths[-1] < reach:
        depths.append(depths[-1] + max(0.5 * h, RAY_STEP * depths[-1]))
    for sign in (1.0, -1.0):
        open_ = np.ones(len(pts), dtype=bool)  # nothing met yet along this way
        for depth, step in zip(depths, np.diff(depths, prepend=depths[0] - 0.5 * h),
                               strict=True):
            at = np.flatnonzero(open_)
            if len(at) == 0:
                break
            hit_r = 0.75 * h + 2.0 * sigma + 0.5 * (step - 0.5 * h)  # the gap between steps
            d, j = tree.query(pts[at] + sign * depth * normals[at], distance_upper_bound=hit_r)
            met = np.isfinite(d)
            hit, j = at[met], j[met]
            parallel = np.abs(np.einsum("ij,ij->i", normals[hit], normals[j])) >= cos
            take = parallel & (depth < best[hit])
            best[hit[take]], opposite[hit[take]] = depth, j[take]
            open_[hit] = False
    # most points lie on the two faces and see each other across the wall: the median
    # depth is its thickness; what is seen much farther (a fracture face across the
    # sherd, a crease across it) is no other face
    seen = np.isfinite(best)
    if seen.any():
        wall = float(np.median(best[seen]))
        opposite[best > WALL_SPREAD * wall + 2.0 * h] = -1
    return opposite


def _boundary_share(pts: np.ndarray) -> float:
    """Share of the points that are boundary points (paper 2.1.1,
    :func:`refit3d.boundary.detect_boundary`)."""
    from refit3d.boundary import detect_boundary

    return float(np.mean(detect_boundary(pts).mask))


def _mean_curvature(pts: np.ndarray, normals: np.ndarray, face: np.ndarray,
                    other: np.ndarray) -> float:
    """Mean curvature of `face` (indices), normals turned away from the `other` face:
    the mean over neighbouring pairs of ``(n_j - n_i) . (p_j - p_i) / |p_j - p_i|^2``,
    positive where the face is convex seen from outside."""
    p = pts[face]
    away = p - pts[other][cKDTree(pts[other]).query(p)[1]]
    n = normals[face] * np.sign(np.einsum("ij,ij->i", normals[face], away))[:, None]
    _, nbr = knn(p, FACE_GRAPH_K)
    dp = p[nbr] - p[:, None, :]
    dn = n[nbr] - n[:, None, :]
    d2 = np.einsum("ikj,ikj->ik", dp, dp)
    ok = d2 > 0
    return float(np.mean(np.einsum("ikj,ikj->ik", dn, dp)[ok] / d2[ok]))


def _grown(pts: np.ndarray, normals: np.ndarray, labels: np.ndarray, face: np.ndarray,
           other: np.ndarray, h: float) -> np.ndarray:
    """`face` grown into the points of no face (the crease bands), ``GROW_PASSES`` times:
    each pass takes those within 2 h of it, nearer to it than to `other`, and within
    ``GROW_TOL_NOISE`` noise deviations of the plane (``GROW_TOL_IN_NOISE`` towards the
    other side) of the face's own 10 points nearest to each (one-sided at the
    edge, but of the face alone: the tangent planes of points near a crease lean
    towards the fracture face)."""
    sigma = surface_noise(pts[face])
    tol_out = GROW_TOL_NOISE * sigma + PLANE_TOL_H * h
    tol_in = GROW_TOL_IN_NOISE * sigma + PLANE_TOL_H * h
    other_tree = cKDTree(pts[other])
    loose = np.flatnonzero(labels < 0)
    face = np.sort(face)
    for _ in range(GROW_PASSES):
        if len(loose) == 0 or len(face) < 3:
            break
        tree = cKDTree(pts[face])
        d, _ = tree.query(pts[loose], distance_upper_bound=2.0 * h)
        near = np.isfinite(d)
        cand, d = loose[near], d[near]
        centre, _, vec = _local_planes(pts[face], pts[cand], 10, tree)
        d_other, j = other_tree.query(pts[cand])
        # the offset off the face's plane, positive away from the other side: a fracture
        # face's rows lie towards the other side
        n = vec[:, :, 0]
        n *= np.sign(np.einsum("ij,ij->i", n, centre - pts[other][j]))[:, None]
        off = np.einsum("ij,ij->i", n, pts[cand] - centre)
        take = cand[(off <= tol_out) & (off >= -tol_in) & (d < d_other)]
        if len(take) == 0:
            break
        face = np.sort(np.concatenate([face, take]))
        loose = np.setdiff1d(loose, take)
    return face
