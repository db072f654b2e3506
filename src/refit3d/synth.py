"""Synthetic broken vessels with ground truth: the benchmark every stage is scored on.

A vessel is a thin-shell, one-sided surface (a single sheet, no wall thickness, as the
paper's method expects, Nie et al. section 2.1) sampled uniformly by area. It is broken
into connected pieces with jagged borders, every piece is moved by its own rigid motion,
noised and shuffled, and the ground truth (poses, true boundary points, adjacency) is kept
in a JSON-ready dict.

Geometry
    Every shape is a map ``surf(u, theta) -> (x, y, z)`` with ``u = 0`` the centre of the
    base and ``u = 1`` the rim, so the base is closed and the rim is the one open edge.
    Surfaces of revolution (``bowl``, ``jar``, ``vase``, ``plate``) turn a potter's profile
    ``(r(u), z(u))`` about the z axis; ``lobed`` modulates the radius with the angle
    (four lobes that twist with height), so it is *not* a surface of revolution. The map is
    triangulated on a fine grid and points are drawn on the triangles by area, stratified
    (one point per equal-area stratum, a jittered grid like a scanner's, without the holes
    of independent sampling); uniform over area up to the grid's chordal error (< 0.1 mm).
Fracture
    Seeds by geodesic farthest-point sampling on the kNN graph of the points; every point
    goes to the seed with the smallest *perturbed* geodesic distance
    ``d_k(x) + n_k(x)``, where ``n_k`` is a multi-octave smooth random field (a sum of
    random Fourier waves at wavelengths ``L/2 .. L/16`` but not under ``6h``, ``L`` the
    typical piece size, each octave with amplitude ``0.16`` times its wavelength),
    different for every seed. So the
    border between two pieces wiggles at several scales; it is neither a straight cut nor a
    plain Voronoi edge. Each label is then made connected on the kNN graph (its largest
    component is kept, the orphans join a neighbouring label). An attempt is redrawn (up
    to four times) when a piece is under 30 % of the average size or encloses part of the
    surface (an island, or a belt round a small bottom; a ring round a neck is allowed).
"""

from __future__ import annotations

import os
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from scipy.interpolate import PchipInterpolator
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra
from scipy.spatial import ConvexHull, QhullError, cKDTree
from scipy.spatial.distance import pdist, squareform

from refit3d.errors import InputError
from refit3d.neighbors import knn, plane_normals, point_spacing

__all__ = [
    "BOUNDARY_BAND",
    "SHAPES",
    "BrokenVessel",
    "make_broken_vessel",
    "random_rotation",
    "sample_vessel",
    "thick_sherds",
    "write_broken_vessel",
]

#: Shapes the generator knows. ``lobed`` is not a surface of revolution; ``plate`` is
#: nearly flat (torsion of its fracture borders almost zero).
SHAPES = ("bowl", "jar", "vase", "lobed", "plate")

#: Potter's profiles ``(r, z)`` in mm, from the centre of the base (r = 0) to the rim.
#: Interpolated with a monotone cubic (PCHIP) in chord length, so the flat base does not
#: overshoot below z = 0.
_PROFILES: dict[str, list[tuple[float, float]]] = {
    # shallow hemispherical bowl on a flat base, slightly in-turned rim
    "bowl": [(0, 0), (20, 0), (34, 0), (38, 1.5), (52, 9), (66, 22), (77, 38), (84, 54),
             (86, 64), (85.5, 68)],
    # round-bellied jar: shoulder, short neck, everted rim
    "jar": [(0, 0), (25, 0), (42, 0), (47, 3), (58, 22), (66, 50), (67, 78), (61, 104),
            (49, 122), (40, 132), (38, 140), (41, 148), (46, 152)],
    # baluster vase: foot, belly, long narrow neck, flaring lip
    "vase": [(0, 0), (20, 0), (33, 0), (35, 3), (33, 8), (42, 22), (58, 50), (66, 80),
             (62, 110), (45, 140), (27, 162), (21, 178), (20.5, 196), (24, 210), (33, 218),
             (38, 220)],
    # lobed jar (profile of the radius before the angular modulation)
    "lobed": [(0, 0), (25, 0), (40, 0), (45, 3), (57, 24), (63, 55), (60, 88), (50, 110),
              (44, 122), (46, 132)],
    # plate: flat well, gently rising rim; nearly flat everywhere
    "plate": [(0, 0), (40, 0), (70, 0), (85, 1.2), (97, 4.0), (106, 7.0), (112, 8.6)],
}

_N_U = 400  # profile stations of the coarse triangulation (area, rim)
_MAX_ROW = 0.8  # mm: widest row of the sampling triangulation
_N_THETA = 288  # angular stations
_LOBES, _LOBE_AMP, _LOBE_TWIST = 4, 0.12, 0.9  # lobed shape: count, relative depth, twist (rad)
_MIN_PIECE_FRACTION = 0.3  # smallest piece, as a fraction of the average piece
_OCTAVES = 4  # wavelengths L/2, L/4, L/8, L/16 of the border perturbation
_WAVES = 8  # random Fourier waves per octave
_WIGGLE = 0.16  # amplitude of an octave / its wavelength
_GRAPH_K = 8  # neighbours of the kNN graph used for geodesics and connectivity
#: Half-width of the true boundary band, in units of the spacing h: a point is a true
#: boundary point when it lies within this distance of its piece's fracture border (half
#: the distance to the nearest point of another piece) or of the rim.
BOUNDARY_BAND = 0.75
_SAMPLES_PER_PIECE = 200  # points per piece stored in the ground truth for scoring


@dataclass(frozen=True, eq=False)
class BrokenVessel:
    """A synthetic broken vessel and its ground truth.

    Attributes
    ----------
    pieces : list of (str, ndarray of shape (N_i, 3) float64)
        ``("piece_00", points)``: each piece already moved by its rigid motion, noised and
        shuffled (the "file" coordinates).
    ground_truth : dict
        JSON-ready ground truth (see :func:`make_broken_vessel`).
    object_points : ndarray of shape (N, 3), float64
        The noise-free samples in the object frame, before breaking.
    labels : ndarray of shape (N,), int64
        Piece of every object point.
    """

    pieces: list[tuple[str, np.ndarray]]
    ground_truth: dict
    object_points: np.ndarray = field(repr=False)
    labels: np.ndarray = field(repr=False)


# ---------------------------------------------------------------------------- geometry


def _profile_curve(shape: str, n: int) -> tuple[np.ndarray, np.ndarray]:
    """``(r, z)`` of the profile at `n` stations, equally spaced in arc length."""
    ctrl = np.asarray(_PROFILES[shape], dtype=np.float64)
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(ctrl, axis=0), axis=1))]
    f = PchipInterpolator(chord, ctrl, axis=0)
    fine = f(np.linspace(0.0, chord[-1], 20 * n))
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(fine, axis=0), axis=1))]
    t = np.interp(np.linspace(0.0, s[-1], n), s, np.linspace(0.0, chord[-1], 20 * n))
    rz = f(t)
    rz[0, 0] = 0.0
    return rz[:, 0], rz[:, 1]


def _surface(shape: str, r: np.ndarray, z: np.ndarray, theta: np.ndarray) -> np.ndarray:
    """Points (..., 3) of the surface for profile values ``(r, z)`` and angles (broadcast).

    ``lobed``: ``r (1 + a cos(m (theta - phi z / z_max)))`` with ``m`` lobes of relative
    depth ``a`` twisting by ``phi`` from base to rim, so no axis of revolution exists.
    """
    if shape == "lobed":
        zmax = _PROFILES["lobed"][-1][1]
        r = r * (1.0 + _LOBE_AMP * np.cos(_LOBES * (theta - _LOBE_TWIST * z / zmax)))
    return np.stack([r * np.cos(theta), r * np.sin(theta), z + 0.0 * theta], axis=-1)


def _mesh(shape: str, n_u: int = _N_U, n_theta: int = _N_THETA) -> tuple[np.ndarray, np.ndarray]:
    """Triangulated grid of the shape: vertices (V, 3) and faces (F, 3).

    Faces are ordered row by row (profile station, then angle, then the two triangles of
    a cell), so consecutive faces are neighbours on the surface (used by the stratified
    sampling of :func:`sample_vessel`).
    """
    r, z = _profile_curve(shape, n_u)
    theta = np.linspace(0.0, 2.0 * np.pi, n_theta, endpoint=False)
    verts = _surface(shape, r[:, None], z[:, None], theta[None, :]).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(n_u - 1), np.arange(n_theta), indexing="ij")
    j1 = (j + 1) % n_theta
    a, b = i * n_theta + j, i * n_theta + j1
    c, d = (i + 1) * n_theta + j, (i + 1) * n_theta + j1
    faces = np.stack([np.stack([a, b, d], -1), np.stack([a, d, c], -1)], axis=2)
    return verts, faces.reshape(-1, 3)


def _rim_curve(shape: str, n: int = 8192) -> np.ndarray:
    """Dense samples (n, 3) of the rim (the open edge, u = 1)."""
    r, z = _profile_curve(shape, _N_U)
    theta = np.linspace(0.0, 2.0 * np.pi, n, endpoint=False)
    return _surface(shape, np.full(n, r[-1]), np.full(n, z[-1]), theta)


def _triangle_areas(tri: np.ndarray) -> np.ndarray:
    """Areas (F,) of triangles (F, 3, 3)."""
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    cx = e1[:, 1] * e2[:, 2] - e1[:, 2] * e2[:, 1]
    cy = e1[:, 2] * e2[:, 0] - e1[:, 0] * e2[:, 2]
    cz = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]
    return 0.5 * np.sqrt(cx * cx + cy * cy + cz * cz)


def sample_vessel(shape: str, points: int, *,
                  rng: np.random.Generator | int | None = None) -> tuple[np.ndarray, float]:
    """Points uniform over the area of a vessel surface (stratified, like a scanner's).

    The surface is triangulated finely (cells under ``2s/3``, ``s = sqrt(area/points)``),
    the faces are grouped into bands about ``s`` wide across the profile and ordered
    along each band; this sequence is cut into `points` strata of equal area and one
    point is drawn uniformly (by area) in each stratum. Every point is uniform over the
    area; jointly they form a jittered grid without the clumps and holes of independent
    (Poisson) sampling, which a boundary detector would mistake for edges.

    Parameters
    ----------
    shape : str
        One of :data:`SHAPES`.
    points : int
        Number of samples.
    rng : None, int or numpy.random.Generator

    Returns
    -------
    samples : ndarray of shape (points, 3), float64
        Object frame, mm; the base at z = 0, the axis along z.
    area : float
        Surface area (mm^2) of the triangulation.

    Raises
    ------
    InputError
        Unknown shape, or `points` not a positive integer.
    """
    if shape not in SHAPES:
        raise InputError(f"shape: unknown shape {shape!r} (expected one of {', '.join(SHAPES)})")
    if not isinstance(points, (int, np.integer)) or points < 1:
        raise InputError(f"points: expected a positive integer, got {points!r}")
    rng = np.random.default_rng(rng)
    verts, faces = _mesh(shape)
    area0 = float(_triangle_areas(verts[faces]).sum())
    r, z = _profile_curve(shape, _N_U)
    length = float(np.hypot(np.diff(r), np.diff(z)).sum())
    spacing = np.sqrt(area0 / points)
    rmax = float(np.max(np.linalg.norm(verts[:, :2], axis=1)))
    # rows: under s/2 and under _MAX_ROW mm (chordal error at the sharpest profile bends)
    n_u = int(np.clip(np.ceil(max(2.0 / spacing, 1.0 / _MAX_ROW) * length) + 1, 50, 4000))
    n_theta = int(np.clip(np.ceil(3.0 * np.pi * rmax / spacing), _N_THETA, 8000))
    verts, faces = _mesh(shape, n_u, n_theta)
    # strata follow bands about one spacing wide: order the faces by (band, angle, row)
    row, col, half = np.unravel_index(np.arange(len(faces)), (n_u - 1, n_theta, 2))
    band = np.floor((row + 0.5) * (length / (n_u - 1)) / spacing).astype(np.int64)
    order = np.lexsort((half, row, col, band))
    faces = faces[order]
    cdf = np.cumsum(_triangle_areas(verts[faces]))
    area = float(cdf[-1])
    # one point per stratum [k, k+1) * area / points of the cumulative area
    x = (np.arange(points) + rng.random(points)) * (area / points)
    pick = np.minimum(np.searchsorted(cdf, x, side="right"), len(faces) - 1)
    u, v = rng.random(points), rng.random(points)
    flip = u + v > 1.0
    u[flip], v[flip] = 1.0 - u[flip], 1.0 - v[flip]
    t = verts[faces[pick]]
    pts = t[:, 0] + u[:, None] * (t[:, 1] - t[:, 0]) + v[:, None] * (t[:, 2] - t[:, 0])
    return pts, area


def _diameter(points: np.ndarray) -> float:
    """Largest distance between two points: exact on up to 2000 convex-hull vertices, then
    refined by alternating farthest-point steps over all hull vertices."""
    try:
        hull = ConvexHull(points)
    except QhullError:  # a flat (planar) cloud: joggle it
        hull = ConvexHull(points, qhull_options="QJ")
    hv = points[hull.vertices]
    sub = hv[np.linspace(0, len(hv) - 1, min(len(hv), 2000)).astype(np.int64)]
    d = squareform(pdist(sub))
    i, j = np.unravel_index(int(np.argmax(d)), d.shape)
    a, b = sub[i], sub[j]
    best = float(d[i, j])
    for _ in range(4):
        da = np.linalg.norm(hv - a, axis=1)
        k = int(np.argmax(da))
        if da[k] <= best:
            break
        best, b = float(da[k]), hv[k]
        a, b = b, a
    return best


def random_rotation(rng: np.random.Generator | int | None = None) -> np.ndarray:
    """A rotation matrix (3, 3) uniform on SO(3) (normalised Gaussian quaternion)."""
    rng = np.random.default_rng(rng)
    q = rng.normal(size=4)
    w, x, y, z = q / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
        [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
        [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
    ])


# ---------------------------------------------------------------------------- fracture


def _knn_graph(points: np.ndarray, k: int):
    """Symmetric sparse kNN graph with Euclidean edge lengths, and the kNN indices."""
    dist, idx = knn(points, k)
    n = len(points)
    rows = np.repeat(np.arange(n), idx.shape[1])
    g = coo_matrix((dist.ravel(), (rows, idx.ravel())), shape=(n, n)).tocsr()
    g = g.maximum(g.T)
    return g, idx


def _smooth_field(points: np.ndarray, wavelengths: np.ndarray, rng) -> np.ndarray:
    """A multi-octave smooth random field at `points`: sum over octaves of
    ``_WIGGLE * lambda_o * sqrt(2/J) * sum_j cos(w_j . x + phi_j)``, ``|w_j| ~ 2 pi/lambda_o``."""
    n_oct = len(wavelengths)
    dirs = rng.normal(size=(n_oct, _WAVES, 3))
    dirs /= np.linalg.norm(dirs, axis=-1, keepdims=True)
    freq = 2.0 * np.pi / wavelengths[:, None] * rng.uniform(0.8, 1.25, size=(n_oct, _WAVES))
    w = (dirs * freq[..., None]).reshape(-1, 3)
    phase = rng.uniform(0.0, 2.0 * np.pi, size=n_oct * _WAVES)
    amp = np.repeat(_WIGGLE * wavelengths * np.sqrt(2.0 / _WAVES), _WAVES)
    return np.cos(points @ w.T + phase) @ amp


def _connect_labels(labels: np.ndarray, nbr: np.ndarray, n_labels: int) -> np.ndarray:
    """Keep the largest kNN-connected component of every label; orphans join neighbours."""
    labels = labels.copy()
    n = len(labels)
    rows = np.repeat(np.arange(n), nbr.shape[1])
    cols = nbr.ravel()
    for _ in range(10):
        same = labels[rows] == labels[cols]
        g = coo_matrix((np.ones(same.sum()), (rows[same], cols[same])), shape=(n, n))
        _, comp = connected_components(g, directed=False)
        # largest component of each label
        key = labels.astype(np.int64) * n + comp
        uniq, counts = np.unique(key, return_counts=True)
        lab_of = uniq // n
        best = np.full(n_labels, -1, dtype=np.int64)
        best_count = np.zeros(n_labels, dtype=np.int64)
        for kk, lab, c in zip(uniq, lab_of, counts, strict=True):
            if c > best_count[lab]:
                best_count[lab], best[lab] = c, kk % n
        orphan = comp != best[labels]
        if not orphan.any():
            return labels
        # orphans take the most frequent non-orphan neighbour label, repeatedly
        for _ in range(n):
            if not orphan.any():
                break
            nl = np.where(orphan[nbr], -1, labels[nbr])  # (n, k)
            ok = orphan & (nl >= 0).any(axis=1)
            if not ok.any():
                break
            idx = np.flatnonzero(ok)
            votes = np.zeros((len(idx), n_labels), dtype=np.int64)
            for col in range(nbr.shape[1]):
                v = nl[idx, col]
                m = v >= 0
                np.add.at(votes, (np.flatnonzero(m), v[m]), 1)
            labels[idx] = np.argmax(votes, axis=1)
            orphan[idx] = False
    return labels


def _count_holes(labels: np.ndarray, nbr: np.ndarray, n_labels: int,
                 on_rim: np.ndarray) -> int:
    """Pieces that enclose part of the surface: a component of the rest of the surface
    that does not reach the rim and holds less than half of the points.

    On the vessel (topologically a disc whose edge is the rim) such a piece encloses an
    island, or is a belt round the vessel above a small bottom. A ring round a neck, with
    or without the rim, cuts off the larger body of the vessel and is allowed: necks do
    break off whole.
    """
    n = len(labels)
    rows = np.repeat(np.arange(n), nbr.shape[1])
    cols = nbr.ravel()
    bad = 0
    for k in range(n_labels):
        rest = labels != k
        e = rest[rows] & rest[cols]
        g = coo_matrix((np.ones(e.sum()), (rows[e], cols[e])), shape=(n, n))
        _, comp = connected_components(g, directed=False)
        reach = np.zeros(n, dtype=bool)
        reach[comp[rest & on_rim]] = True
        size = np.bincount(comp[rest], minlength=len(reach))
        island = rest & ~reach[comp] & (size[comp] < n / 2)
        if island.any():
            bad += 1
    return bad


def _fracture(points: np.ndarray, pieces: int, area: float, h: float, on_rim: np.ndarray,
              rng, straight: bool = False) -> tuple[np.ndarray, int]:
    """Labels (N,) of a jagged, connected partition into `pieces` pieces.

    With `straight`, the pieces are the cells of the seeds' plain Voronoi diagram in space
    (no perturbation): the borders are plane sections of the surface, as a saw cut or a
    clean break of a brittle sheet gives (except where a cell falls apart on a folded
    surface and its loose parts join a neighbour).

    Up to 4 attempts are drawn; the first whose pieces enclose nothing (no island, no
    belt round the vessel; see ``_count_holes``) and are at least ``_MIN_PIECE_FRACTION``
    of the average size is taken, else the best one (fewest enclosing pieces, then the
    largest smallest piece).
    Returns the labels and the number of attempts used.
    """
    graph, nbr = _knn_graph(points, _GRAPH_K)
    n = len(points)
    size = np.sqrt(area / pieces)
    wavelengths = size / 2.0 ** np.arange(1, _OCTAVES + 1)
    wavelengths = np.maximum(wavelengths, 6.0 * h)
    best_labels, best_key = None, None
    n_attempts = 0
    for attempt in range(1, 5):
        n_attempts = attempt
        # geodesic farthest-point seeds (randomised among the far points)
        seeds = [int(rng.integers(n))]
        dist = [dijkstra(graph, directed=False, indices=seeds[0])]
        mind = dist[0].copy()
        for _ in range(1, pieces):
            far = np.flatnonzero(mind >= 0.85 * mind.max())
            s = int(far[rng.integers(len(far))])
            seeds.append(s)
            d = dijkstra(graph, directed=False, indices=s)
            dist.append(d)
            mind = np.minimum(mind, d)
        cost = np.stack(dist, axis=1)  # (N, K) geodesic distances
        if straight:
            cost = np.linalg.norm(points[:, None, :] - points[seeds][None], axis=2)
        else:
            for k in range(pieces):
                cost[:, k] += _smooth_field(points, wavelengths, rng)
        labels = np.argmin(cost, axis=1).astype(np.int64)
        labels = _connect_labels(labels, nbr, pieces)
        smallest = int(np.bincount(labels, minlength=pieces).min())
        key = (-_count_holes(labels, nbr, pieces, on_rim), smallest)
        if best_key is None or key > best_key:
            best_key, best_labels = key, labels
        if key[0] == 0 and smallest >= _MIN_PIECE_FRACTION * n / pieces:
            break
    return best_labels, n_attempts


def _distance_to_labels(points: np.ndarray, labels: np.ndarray, n_labels: int,
                        bound: float) -> np.ndarray:
    """(N, K) distance from every point to the nearest point of every *other* label
    (inf beyond `bound` and for the point's own label)."""
    out = np.full((len(points), n_labels), np.inf)
    for k in range(n_labels):
        tree = cKDTree(points[labels == k])
        out[:, k] = tree.query(points, distance_upper_bound=bound, workers=-1)[0]
    out[np.arange(len(points)), labels] = np.inf
    return out


def _adjacency(labels: np.ndarray, to_label: np.ndarray, n_labels: int, h: float,
               area_per_point: float) -> list[list]:
    """``[i, j, seam_length]`` of the neighbouring pairs ``i < j``.

    The seam length is a band estimate (Steiner's tube formula): the points of either
    piece within distance ``w`` of the other cover an area ``2 w L - c`` for a seam of
    length ``L`` (``c`` from the gap between a point and the border, and the seam's ends),
    so ``L = (count(4h) - count(2h)) * area_per_point / (4 h)``, the difference cancelling
    ``c`` (within 3 % on a straight cut; tight bends make it a little short). A pair is
    adjacent when at least 3 of its points are within ``h`` of the other piece (they
    touch) and the seam is at least ``8h`` long (not a mere corner contact).
    """
    adjacency = []
    for i in range(n_labels):
        for j in range(i + 1, n_labels):
            a, b = labels == i, labels == j
            count = [np.count_nonzero(a & (to_label[:, j] <= w))
                     + np.count_nonzero(b & (to_label[:, i] <= w)) for w in (h, 2 * h, 4 * h)]
            seam = (count[2] - count[1]) * area_per_point / (4.0 * h)
            if count[0] >= 3 and seam >= 8.0 * h:
                adjacency.append([i, j, round(float(seam), 3)])
    return adjacency


# ---------------------------------------------------------------------------- the vessel


def _check(shape, pieces, noise, points, fmt=None) -> None:
    if shape not in SHAPES:
        raise InputError(f"shape: unknown shape {shape!r} (expected one of {', '.join(SHAPES)})")
    if not isinstance(points, (int, np.integer)) or points < 1000:
        raise InputError(f"points: expected an integer >= 1000, got {points!r}")
    if not isinstance(pieces, (int, np.integer)) or not 1 <= pieces <= points // 300:
        raise InputError(
            f"pieces: expected an integer from 1 to {points // 300} (points / 300), got {pieces!r}"
        )
    _check_noise(noise)
    if fmt is not None:
        _check_fmt(fmt)


def _check_noise(noise) -> None:
    if not isinstance(noise, (int, float, np.integer, np.floating)) or not 0.0 <= noise <= 0.05:
        raise InputError(f"noise: expected a fraction of the diameter in [0, 0.05], got {noise!r}")


def _check_seed(seed) -> None:
    if not isinstance(seed, (int, np.integer)) or seed < 0:
        raise InputError(f"seed: expected a non-negative integer, got {seed!r}")


def _check_fmt(fmt) -> None:
    if fmt not in ("ply", "npy", "xyz"):
        raise InputError(f"fmt: unknown format {fmt!r} (expected ply, npy or xyz)")


def _moved_pieces(obj: np.ndarray, labels: np.ndarray, pieces: int, h: float, area: float,
                  on_rim: np.ndarray, sigma: float, diameter: float, rng) -> tuple:
    """Each piece of a labelled surface moved by its own rigid motion, noised by `sigma`
    (coordinate units) and shuffled: the ground-truth records, the ``(name, points)``
    pieces and the adjacency (see :func:`make_broken_vessel`)."""
    to_label = _distance_to_labels(obj, labels, pieces, 4.0 * h)
    on_border = to_label.min(axis=1) <= 2.0 * BOUNDARY_BAND * h
    facing = np.argmin(to_label, axis=1)  # the other piece nearest to each point
    adjacency = _adjacency(labels, to_label, pieces, h, area / len(obj))

    recs, out_pieces = [], []
    for k in range(pieces):
        idx = np.flatnonzero(labels == k)
        rot = random_rotation(rng)
        trans = rng.uniform(-1.0, 1.0, size=3) * diameter
        moved = obj[idx] @ rot.T + trans
        moved = moved + rng.normal(scale=sigma, size=moved.shape)
        perm = rng.permutation(len(idx))
        pts = moved[perm]
        inv = np.empty_like(perm)
        inv[perm] = np.arange(len(perm))  # old position -> new position
        bnd = np.sort(inv[np.flatnonzero(on_border[idx] | on_rim[idx])])
        rim = np.sort(inv[np.flatnonzero(on_rim[idx])])
        seam_idx = {}
        for j in np.unique(facing[idx][on_border[idx]]):
            local = np.flatnonzero(on_border[idx] & (facing[idx] == j))
            seam_idx[f"piece_{int(j):02d}"] = np.sort(inv[local]).tolist()
        pose = np.eye(4)
        pose[:3, :3], pose[:3, 3] = rot.T, -rot.T @ trans
        name = f"piece_{k:02d}"
        recs.append({
            "name": name,
            "file": f"{name}.ply",
            "n_points": int(len(idx)),
            "pose": pose.tolist(),
            "rotation": rot.tolist(),
            "translation": trans.tolist(),
            "boundary_indices": bnd.tolist(),
            "rim_indices": rim.tolist(),
            "seam_indices": seam_idx,
            "sample_points": pts[:_SAMPLES_PER_PIECE].tolist(),
        })
        out_pieces.append((name, pts))
    return recs, out_pieces, adjacency


def make_broken_vessel(*, shape: str = "bowl", pieces: int = 6, noise: float = 0.0,
                       points: int = 30000, seed: int = 0) -> BrokenVessel:
    """Make a broken vessel with ground truth (pure, no I/O).

    Parameters
    ----------
    shape : str
        One of :data:`SHAPES`.
    pieces : int
        Number of pieces (1 .. points / 300).
    noise : float
        Standard deviation of the Gaussian noise per coordinate, as a fraction of the
        object diameter ``D`` (0 .. 0.05).
    points : int
        Total number of points over all pieces (>= 1000); the pieces' counts sum to it.
    seed : int
        Seed of every random draw: same seed, same vessel, bit for bit.

    Returns
    -------
    BrokenVessel
        ``ground_truth`` holds ``shape, seed, noise, points, diameter`` (``D``, mm),
        ``h`` (point spacing of the noise-free object, :func:`refit3d.neighbors.point_spacing`),
        ``area`` (mm^2), ``pieces`` (a list, one dict per piece: ``name``, ``file``,
        ``n_points``, ``pose`` (4x4 row-major, maps the piece's file coordinates into the
        object frame: ``p_obj = pose @ [p_file, 1]`` up to noise), ``rotation`` (3x3) and
        ``translation`` (3) of the applied motion ``p_file = R p_obj + t`` (+ noise),
        ``boundary_indices`` (sorted indices into the piece's point order of its true
        boundary points: within ``BOUNDARY_BAND * h`` = 0.75 h of the fracture border, i.e.
        a point of another piece closer than 1.5 h (the border runs midway), or within
        0.75 h of the rim), ``rim_indices`` (the subset on the rim), ``seam_indices``
        (``{"piece_03": [...], ...}``: the fracture-border points split by the piece they
        face; a point on a border and the rim appears in both), ``sample_points`` (up to
        200 of the piece's points, file coordinates, for scoring))
        and ``adjacency``: ``[i, j, seam_length]`` for every pair ``i < j`` of pieces that
        share a border, seam length in mm (band estimate, see ``_adjacency``; pairs that
        do not touch or only at a corner, seam under ``8h``, are left out).

    Raises
    ------
    InputError
        Unknown shape, or `pieces`, `noise`, `points` out of range.
    """
    _check(shape, pieces, noise, points)
    rng = np.random.default_rng(seed)
    obj, area = sample_vessel(shape, points, rng=rng)
    h = point_spacing(obj)
    diameter = _diameter(obj)
    rim_d = cKDTree(_rim_curve(shape)).query(obj, distance_upper_bound=2 * h, workers=-1)[0]
    on_rim = rim_d <= BOUNDARY_BAND * h
    if pieces > 1:
        labels, _ = _fracture(obj, pieces, area, h, rim_d <= 1.5 * h, rng)
    else:
        labels = np.zeros(points, dtype=np.int64)

    recs, out_pieces, adjacency = _moved_pieces(obj, labels, pieces, h, area, on_rim,
                                                noise * diameter, diameter, rng)
    gt = {
        "shape": shape, "seed": int(seed), "noise": float(noise), "points": int(points),
        "diameter": float(diameter), "h": float(h), "area": float(area),
        "pieces": recs, "adjacency": adjacency,
    }
    return BrokenVessel(pieces=out_pieces, ground_truth=gt, object_points=obj, labels=labels)


def _outward_normals(obj: np.ndarray) -> np.ndarray:
    """Unit normals of the object's surface (planes of 12 neighbours), turned outwards: the
    lowest point's down (every shape stands on its base at z = 0, the inside above), and
    every other's as its parent's along a minimum spanning tree of the 8-neighbour graph
    weighted by the normals' turn (Hoppe et al. 1992)."""
    from scipy.sparse.csgraph import breadth_first_order, minimum_spanning_tree

    n = plane_normals(obj, obj, 12)
    _, nbr = knn(obj, 8)
    i = np.repeat(np.arange(len(obj)), nbr.shape[1])
    w = 1.0 + 1e-9 - np.abs(np.einsum("ij,ij->i", n[i], n[nbr.ravel()]))
    graph = coo_matrix((w, (i, nbr.ravel())), shape=(len(obj), len(obj))).tocsr()
    tree = minimum_spanning_tree(graph + graph.T)
    root = int(np.argmin(obj[:, 2] + 1e-3 * np.linalg.norm(obj[:, :2], axis=1)))
    if n[root, 2] > 0:
        n[root] = -n[root]
    order, parent = breadth_first_order(tree, root, directed=False)
    for v in order[1:]:
        if n[v] @ n[parent[v]] < 0:
            n[v] = -n[v]
    return n


def thick_sherds(vessel: BrokenVessel, thickness: float, *, seed: int = 0) -> BrokenVessel:
    """The pieces of `vessel` as a scanner turned round thick sherds sees them: closed.

    Each piece's points are its outer face. The inner face is the same points moved
    `thickness` inwards along their normals (the tangent planes of their 12 nearest
    points, turned as the object's outward normals, :func:`_outward_normals`); the fracture
    faces (and the rim's lip) are points at depths ``thickness * j / m``, ``j = 1 .. m -
    1`` (``m`` about ``thickness / h``) below the piece's true boundary points. Inner and
    fracture faces get noise of the vessel's own deviation; all points are shuffled.

    Parameters
    ----------
    vessel : BrokenVessel
        From :func:`make_broken_vessel`.
    thickness : float
        Wall thickness, coordinate units (mm), > 0.
    seed : int
        Seed of the noise and the shuffle.

    Returns
    -------
    BrokenVessel
        The same vessel and ground truth, but each piece's points are its closed scan;
        each ground-truth piece gains ``outer_indices`` (its outer face, sorted indices
        into the new point order) and ``n_points``, ``boundary_indices``, ``rim_indices``
        and ``seam_indices`` are given in the new order (all on the outer face).
    """
    if not np.isfinite(thickness) or thickness <= 0:
        raise InputError(f"thickness: expected a positive number, got {thickness!r}")
    rng = np.random.default_rng(seed)
    gt = vessel.ground_truth
    sigma = gt["noise"] * gt["diameter"]
    h = gt["h"]
    obj = vessel.object_points
    outward = _outward_normals(obj)
    tree = cKDTree(obj)
    m = max(2, int(round(thickness / h)))
    pieces, recs = [], []
    for (name, pts), rec in zip(vessel.pieces, gt["pieces"], strict=True):
        pose = np.asarray(rec["pose"])
        nrm = plane_normals(pts, pts, 12)
        # turned as the object's outward normal at the nearest object point
        ref = outward[tree.query(pts @ pose[:3, :3].T + pose[:3, 3])[1]] @ pose[:3, :3]
        nrm = nrm * np.where(np.einsum("ij,ij->i", nrm, ref) < 0, -1.0, 1.0)[:, None]
        inner = pts - thickness * nrm + rng.normal(scale=sigma, size=pts.shape)
        b = np.asarray(rec["boundary_indices"], dtype=np.int64)
        depth = thickness * np.arange(1, m) / m
        wall = (pts[b][:, None, :] - depth[None, :, None] * nrm[b][:, None, :]).reshape(-1, 3)
        wall = wall + rng.normal(scale=sigma, size=wall.shape)
        closed = np.vstack([pts, inner, wall])
        perm = rng.permutation(len(closed))
        new_of = np.empty_like(perm)
        new_of[perm] = np.arange(len(perm))  # old position -> new position

        def moved(idx, new_of=new_of):
            return np.sort(new_of[np.asarray(idx, dtype=np.int64)]).tolist()

        r = dict(rec, n_points=int(len(closed)), outer_indices=moved(np.arange(len(pts))),
                 boundary_indices=moved(rec["boundary_indices"]),
                 rim_indices=moved(rec["rim_indices"]),
                 seam_indices={k: moved(v) for k, v in rec["seam_indices"].items()})
        pieces.append((name, closed[perm]))
        recs.append(r)
    return BrokenVessel(pieces=pieces, ground_truth=dict(gt, pieces=recs, thickness=thickness),
                        object_points=vessel.object_points, labels=vessel.labels)


FRACTURES = ("jagged", "straight")


def _check_scan_args(pieces, noise, seed, fracture) -> None:
    """The arguments of :func:`break_scan` other than the points."""
    if not isinstance(pieces, (int, np.integer)) or pieces < 2:
        raise InputError(f"pieces: expected an integer of at least 2, got {pieces!r}")
    _check_noise(noise)
    _check_seed(seed)
    if fracture not in FRACTURES:
        raise InputError(f"fracture: expected one of {', '.join(FRACTURES)}, got {fracture!r}")


def break_scan(points: np.ndarray, *, pieces: int = 4, noise: float = 0.0, seed: int = 0,
               fracture: str = "jagged") -> BrokenVessel:
    """Break a scanned surface, as :func:`make_broken_vessel` breaks a vessel (pure).

    A real scan (one open sheet of surface, such as a single-view range scan) is cut into
    `pieces` connected pieces by the vessels' fracture (jagged, see the module docstring;
    or straight, see `fracture`), each moved by its own rigid motion, noised and shuffled;
    patches cut off from the scan's largest part (on the graph of each point's 8 nearest
    neighbours) are left out. The pieces carry the scan's own sampling (scan lines, holes,
    density changes) and its own surface, which no generated vessel has. The typical piece
    size is taken from the cloud's area estimated as ``N h^2`` (``h`` the point spacing);
    the scan's own edge plays the rim's part, as found by
    :func:`refit3d.boundary.detect_boundary` (so ``rim_indices`` are the detector's, not a
    ground truth).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        The scan, finite, N >= 1000 and at least 300 points per piece. Not modified.
    pieces : int
        Number of pieces, 2 .. N / 300.
    noise : float
        Standard deviation of the added Gaussian noise per coordinate, as a fraction of
        the scan's diameter (0 .. 0.05), on top of the scan's own.
    seed : int
        Seed of every random draw.
    fracture : {"jagged", "straight"}
        The vessels' jagged borders, or straight ones: plane sections of the surface (the
        cells of the seeds' Voronoi diagram in space).

    Returns
    -------
    BrokenVessel
        As :func:`make_broken_vessel`; ``ground_truth["shape"]`` is ``"scan"``, and
        ``object_points`` is the scan's largest connected part, which the pieces cover.

    Raises
    ------
    InputError
        Points that are not a finite (N, 3) array, too few of them, or `pieces` or `noise`
        out of range.
    """
    from refit3d._validate import as_points
    from refit3d.boundary import detect_boundary

    _check_scan_args(pieces, noise, seed, fracture)
    obj = as_points(points, name="points").astype(np.float64, copy=True)
    if len(obj) >= 1000:
        _, comp = connected_components(_knn_graph(obj, _GRAPH_K)[0], directed=False)
        obj = obj[comp == np.argmax(np.bincount(comp))]
    if len(obj) < max(1000, 300 * pieces):
        raise InputError(f"the scan's largest connected part has {len(obj)} points; "
                         f"{pieces} pieces need at least {max(1000, 300 * pieces)}")
    rng = np.random.default_rng(seed)
    h = point_spacing(obj)
    diameter = _diameter(obj)
    area = len(obj) * h**2
    on_rim = detect_boundary(obj).mask
    labels, _ = _fracture(obj, pieces, area, h, on_rim, rng, straight=fracture == "straight")
    recs, out_pieces, adjacency = _moved_pieces(obj, labels, pieces, h, area, on_rim,
                                                noise * diameter, diameter, rng)
    gt = {
        "shape": "scan", "fracture": fracture, "seed": int(seed), "noise": float(noise),
        "points": len(obj),
        "diameter": float(diameter), "h": float(h), "area": float(area),
        "pieces": recs, "adjacency": adjacency,
    }
    return BrokenVessel(pieces=out_pieces, ground_truth=gt, object_points=obj, labels=labels)


def write_broken_vessel(out_dir: str | os.PathLike, *, shape: str = "bowl", pieces: int = 6,
                        noise: float = 0.0, points: int = 30000, seed: int = 0,
                        fmt: str = "ply", scan: str | os.PathLike | None = None,
                        fracture: str = "jagged") -> str:
    """Make a broken vessel and write one file per piece plus ``ground_truth.json``.

    Parameters
    ----------
    out_dir : path-like
        Created when missing. Files of a previous run with the same names are replaced;
        a folder holding other fragment files (which would be read with the pieces) is
        refused.
    shape, pieces, noise, points, seed
        As in :func:`make_broken_vessel`.
    fmt : {"ply", "npy", "xyz"}
        Binary PLY (float64), ``numpy.save`` arrays, or "x y z" text lines.
    scan : path-like, optional
        A fragment file (any format :func:`refit3d.io.read_fragment` reads) to break
        instead of a generated vessel (:func:`break_scan`); `shape` and `points` are then
        not used. The file is only read.
    fracture : {"jagged", "straight"}
        The borders of a broken scan (:func:`break_scan`); vessels are always jagged.

    Returns
    -------
    str
        A one-line summary.

    Raises
    ------
    InputError
        Bad arguments, `out_dir` is a file, or it holds other fragment files.
    """
    from refit3d import io

    if scan is None:
        _check(shape, pieces, noise, points, fmt)
        _check_seed(seed)
        if fracture != "jagged":
            raise InputError("fracture: only a scan (--from) can be broken with straight cuts")
    else:  # the pieces are checked against the scan's points once it is read
        _check_scan_args(pieces, noise, seed, fracture)
        _check_fmt(fmt)
    out = Path(out_dir)
    if scan is not None and Path(scan).resolve().parent == out.resolve():
        raise InputError(f"{scan}: the scan is in the output folder; choose another folder")
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    names = {f"piece_{k:02d}.{fmt}" for k in range(pieces)}
    if out.is_dir():
        stray = sorted(p.name for p in out.iterdir()
                       if p.suffix.lower() in io.FRAGMENT_EXTENSIONS and p.name not in names)
        if stray:
            raise InputError(f"{out}: already holds other fragment files ({', '.join(stray[:3])}"
                             f"{', ...' if len(stray) > 3 else ''}); choose an empty folder")
    if scan is not None:
        source = io.read_fragment(scan)
        try:
            vessel = break_scan(source.points, pieces=pieces, noise=noise, seed=seed,
                                fracture=fracture)
        except InputError as exc:
            raise InputError(f"{source.file}: {exc}") from None
        shape = f"{source.file} broken"
    else:
        vessel = make_broken_vessel(shape=shape, pieces=pieces, noise=noise, points=points,
                                    seed=seed)
    out.mkdir(parents=True, exist_ok=True)
    gt = vessel.ground_truth
    for rec, (name, pts) in zip(gt["pieces"], vessel.pieces, strict=True):
        fname = f"{name}.{fmt}"
        rec["file"] = fname
        path = out / fname
        if fmt == "ply":
            io.write_ply(path, pts)
        elif fmt == "npy":
            with io.atomic_output(path, "wb") as fh:
                np.save(fh, pts)
        else:
            with io.atomic_output(path, "w") as fh:
                np.savetxt(fh, pts, fmt="%.17g")
    io.write_json(out / "ground_truth.json", gt)
    n = [r["n_points"] for r in gt["pieces"]]
    return (f"{shape}: {pieces} piece(s), {sum(n)} points ({min(n)}-{max(n)} per piece), "
            f"diameter {gt['diameter']:.1f}, noise {noise:g} x D, {len(gt['adjacency'])} "
            f"adjacent pair(s) -> {out}/piece_*.{fmt} + ground_truth.json")
