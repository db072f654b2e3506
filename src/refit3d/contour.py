"""Order unordered boundary points into contour curves (paper 2.1.2, "sort boundary points").

The paper grows one chain from both ends, always appending the nearest remaining point. Real
boundary points are a band two or three points wide, with stray points, gaps and several
loops per fragment (the outer outline and holes), so this module generalizes that growth:

1. the band is thinned: boundary points are clustered greedily into disks of radius
   ``h`` (in a canonical, coordinate-sorted order) and each cluster is replaced by its
   centroid, which lies on the band's centre line;
2. centroids closer than `max_gap` are linked; each connected component is one curve
   candidate, components with fewer than `min_points` boundary points are dropped as strays;
3. a component is ordered along its minimum spanning tree's longest path (the two ends of a
   chain that grows from both sides until nothing is left within reach: the paper's
   two-ended growth with the nearest-point choice made globally, so it cannot zigzag
   across the band); spurs of the tree are side-steps across the band and are dropped;
4. the curve is closed when two of its nodes enclosing most of it are within `max_gap`
   of each other (or, for a long loop, within ``CLOSE_FACTOR * max_gap``: a gap of the
   detected boundary); the spurs beyond them are cut off;
5. the ordered centroids are smoothed into a centre line; every node contributes its
   boundary point nearest to that line, so the result indexes the input cloud; a point
   that would step back along the curve (its projection onto the centre line not past the
   previous one's) is dropped, so the order is monotone along the curve.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components, dijkstra, minimum_spanning_tree
from scipy.spatial import cKDTree

from refit3d._validate import as_points
from refit3d.errors import InputError

__all__ = [
    "CLOSE_FACTOR",
    "GAP_FACTOR",
    "MIN_POINTS",
    "MIN_STEP_FACTOR",
    "NODE_FACTOR",
    "Contour",
    "order_contours",
]

#: Radius of the thinning clusters, in units of h.
NODE_FACTOR = 1.0
#: Smallest advance along the curve between consecutive output points, in units of h.
MIN_STEP_FACTOR = 0.3
#: Default largest gap bridged inside one contour, in units of h.
GAP_FACTOR = 3.5
#: Largest gap closed between the two ends of a long loop, in units of `max_gap`.
CLOSE_FACTOR = 7.0
#: Default fewest boundary points a contour must gather (fewer: stray points).
MIN_POINTS = 10


@dataclass(frozen=True, eq=False)
class Contour:
    """One ordered boundary curve of a cloud.

    Attributes
    ----------
    indices : ndarray of shape (M,), int64
        Indices into the cloud, in curve order. A closed contour does not repeat its first
        point at the end.
    closed : bool
        Whether the last point connects back to the first.
    """

    indices: np.ndarray
    closed: bool

    def __len__(self) -> int:
        return len(self.indices)

    def length(self, points: np.ndarray) -> float:
        """Polyline length through ``points[indices]`` (closing segment included if closed)."""
        p = np.asarray(points, dtype=np.float64)[self.indices]
        if len(p) < 2:
            return 0.0
        seg = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
        if self.closed:
            seg += np.linalg.norm(p[-1] - p[0])
        return float(seg)


def _canonical_order(p: np.ndarray) -> np.ndarray:
    """A permutation sorting points by coordinates (x, then y, then z): order-independent."""
    return np.lexsort((p[:, 2], p[:, 1], p[:, 0]))


def _thin(p: np.ndarray, radius: float) -> tuple[np.ndarray, np.ndarray]:
    """Greedy disk clustering of canonically ordered points `p`.

    Returns the label of each point (0 .. m-1) and the (m, 3) cluster centroids. O(B) ball
    queries; the loop visits each point once.
    """
    tree = cKDTree(p)
    balls = tree.query_ball_point(p, radius, workers=-1)
    label = np.full(len(p), -1, dtype=np.int64)
    m = 0
    for i in range(len(p)):
        if label[i] >= 0:
            continue
        nb = np.asarray(balls[i], dtype=np.int64)
        nb = nb[label[nb] < 0]
        label[nb] = m
        m += 1
    counts = np.bincount(label, minlength=m)
    cent = np.stack([np.bincount(label, weights=p[:, d], minlength=m) for d in range(3)], 1)
    return label, cent / counts[:, None]


def _longest_path(cent: np.ndarray, nodes: np.ndarray, radius: float) -> np.ndarray:
    """Nodes (indices into `cent`) along the longest path of the component's spanning tree."""
    c = cent[nodes]
    pairs = cKDTree(c).query_pairs(radius, output_type="ndarray")
    if len(pairs) == 0:
        return nodes[:1]
    w = np.linalg.norm(c[pairs[:, 0]] - c[pairs[:, 1]], axis=1)
    w = np.maximum(w, 1e-12 * radius)  # csgraph treats 0 as "no edge"
    g = coo_matrix((w, (pairs[:, 0], pairs[:, 1])), shape=(len(c), len(c))).tocsr()
    tree = minimum_spanning_tree(g)
    tree = tree + tree.T
    # Double sweep: the farthest node from any node is one end of the tree's diameter.
    d0 = dijkstra(tree, indices=0)
    a = int(np.argmax(np.where(np.isfinite(d0), d0, -1)))
    da, pred = dijkstra(tree, indices=a, return_predecessors=True)
    b = int(np.argmax(np.where(np.isfinite(da), da, -1)))
    path = [b]
    while path[-1] != a:
        path.append(int(pred[path[-1]]))
    return nodes[np.asarray(path[::-1], dtype=np.int64)]


def _close_loop(
    cent: np.ndarray, path: np.ndarray, max_gap: float, close_gap: float
) -> tuple[np.ndarray, bool]:
    """Close `path` into a loop where its geometry says so; cut the spurs beyond the closure.

    A closed boundary loop becomes a path once its spanning tree drops one link, and a spur
    of the band hanging off the loop can lengthen that path beyond the loop. Candidate
    closures are pairs of path nodes ``i < j`` within `close_gap` of each other; a closure
    must enclose at least ``4 * max_gap`` of arc, leave at most a quarter of the path outside
    (the spurs that are cut off), and, when the two nodes are farther apart than `max_gap`
    (a gap in the detected boundary), enclose at least ``5 * close_gap`` of arc. Of the
    valid closures the one enclosing the longest arc wins.
    """
    c = cent[path]
    if len(c) < 4:
        return path, False
    s = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))]
    total = s[-1]
    pairs = cKDTree(c).query_pairs(close_gap, output_type="ndarray")
    if len(pairs) == 0:
        return path, False
    i, j = np.sort(pairs, axis=1).T
    arc = s[j] - s[i]
    dist = np.linalg.norm(c[i] - c[j], axis=1)
    ok = (arc >= 4.0 * max_gap) & (total - arc <= 0.25 * total)
    ok &= (dist <= max_gap) | (arc >= 5.0 * close_gap)
    if not ok.any():
        return path, False
    cand = np.flatnonzero(ok)
    best = cand[np.lexsort((dist[cand], -arc[cand]))[0]]
    return path[i[best] : j[best] + 1], True


def _smooth(c: np.ndarray, closed: bool, half: int = 2) -> np.ndarray:
    """Moving average of an ordered polyline over ``2 half + 1`` nodes (ends: shorter)."""
    m = len(c)
    if m <= 2 * half + 1:
        return c.copy()
    if closed:
        ext = np.concatenate([c[-half:], c, c[:half]])
        cs = np.cumsum(np.r_[np.zeros((1, 3)), ext], axis=0)
        return (cs[2 * half + 1:] - cs[: m]) / (2 * half + 1)
    lo = np.maximum(np.arange(m) - half, 0)
    hi = np.minimum(np.arange(m) + half + 1, m)
    cs = np.cumsum(np.r_[np.zeros((1, 3)), c], axis=0)
    return (cs[hi] - cs[lo]) / (hi - lo)[:, None]


def _project(
    r: np.ndarray, q: np.ndarray, node: np.ndarray, closed: bool, half: int
) -> tuple[np.ndarray, np.ndarray]:
    """Arc-length parameter and distance of points `q` on the polyline `r`.

    Point ``q[i]`` is projected onto the nearest of the ``2 half + 1`` segments around node
    ``node[i]``; on a closed polyline the parameter is unrolled to lie within half a turn
    of that node's own arc length.
    """
    m = len(r)
    nseg = m if closed else m - 1
    seg = np.roll(r, -1, axis=0)[:nseg] - r[:nseg]
    seglen = np.linalg.norm(seg, axis=1)
    s = np.r_[0.0, np.cumsum(seglen)]
    total = s[-1]
    best_t = np.zeros(len(q))
    best_d = np.full(len(q), np.inf)
    for off in range(-half, half + 1):
        k = node + off
        k = k % nseg if closed else np.clip(k, 0, nseg - 1)
        ln2 = np.maximum(seglen[k] ** 2, 1e-300)
        t = np.clip(np.einsum("ij,ij->i", q - r[k], seg[k]) / ln2, 0.0, 1.0)
        d = np.linalg.norm(q - (r[k] + t[:, None] * seg[k]), axis=1)
        better = d < best_d
        best_d[better], best_t[better] = d[better], (s[k] + t * seglen[k])[better]
    if closed and total > 0:
        own = s[node]
        best_t = own + (best_t - own + total / 2) % total - total / 2
    return best_t, best_d


def _centre_line_points(
    c: np.ndarray, members: list[np.ndarray], p: np.ndarray, closed: bool, min_step: float,
    half: int = 2,
) -> np.ndarray:
    """One point per node of the ordered path, on the band's centre line, in monotone order.

    The centroid path `c` is smoothed by a moving average over ``2 half + 1`` nodes, which
    irons out its side-steps across the band. Of each node's boundary points (`members`,
    indices into `p`), the one nearest to that centre line is taken; taken points whose
    arc-length parameter along the centre line does not advance at least `min_step` past the
    previous one would step back or crowd the curve, and are dropped.

    Returns indices into `p`, in curve order.
    """
    m = len(c)
    r = _smooth(c, closed, half) if m >= 3 else c
    node = np.repeat(np.arange(m), [len(x) for x in members])
    cand = np.concatenate(members)
    if m < 2:
        return cand[:1]
    param, dist = _project(r, p[cand], node, closed, half)
    # nearest to the centre line per node (ties: smaller index, i.e. canonical order)
    order = np.lexsort((cand, dist, node))
    first = np.r_[True, node[order][1:] != node[order][:-1]]
    pick = order[first]
    par = param[pick]
    keep = np.zeros(m, dtype=bool)
    last = -np.inf
    for i in range(m):
        if par[i] >= last + min_step:
            keep[i] = True
            last = par[i]
    if closed and keep.sum() > 2:  # the last kept ones must stay clear of the first
        seg = np.linalg.norm(np.roll(r, -1, axis=0) - r, axis=1)
        end = par[np.argmax(keep)] + seg.sum()
        for i in np.flatnonzero(keep)[::-1][:-2]:
            if par[i] > end - min_step:
                keep[i] = False
            else:
                break
    return cand[pick[keep]]


def _orient(order: np.ndarray, p: np.ndarray, closed: bool) -> np.ndarray:
    """Canonical start and direction, so the result does not depend on input point order."""
    if len(order) < 2:
        return order
    key = _canonical_order(p[order])
    if closed:
        s = int(key[0])
        order = np.roll(order, -s)
        # Direction: towards the neighbour of the start that sorts first.
        nxt, prv = p[order[1]], p[order[-1]]
        if tuple(prv) < tuple(nxt):
            order = np.concatenate([order[:1], order[1:][::-1]])
        return order
    if tuple(p[order[-1]]) < tuple(p[order[0]]):
        order = order[::-1]
    return order


def order_contours(
    points: np.ndarray,
    boundary_indices: np.ndarray,
    *,
    h: float,
    max_gap: float | None = None,
    min_points: int | None = None,
) -> list[Contour]:
    """Order boundary points into contours: outer outline and holes, strays dropped.

    Parameters
    ----------
    points : array_like of shape (N, 3)
        The whole cloud (not modified).
    boundary_indices : array_like of shape (B,), int
        Indices of its boundary points (any order; repeats ignored).
    h : float
        Point spacing of the cloud (:func:`refit3d.neighbors.point_spacing`).
    max_gap : float, optional
        Largest gap bridged within one contour and largest distance between the ends of a
        closed contour; default ``GAP_FACTOR * h``.
    min_points : int, optional
        Fewest boundary points a contour must gather; smaller groups are strays. Default
        :data:`MIN_POINTS`.

    Returns
    -------
    list of Contour
        Longest (by polyline length) first. The same points in the same order whatever the
        order of the input points (ties in coordinates aside).

    Raises
    ------
    InputError
        Bad `points`, indices out of range or not integers, or a non-positive `h` / `max_gap`.

    References
    ----------
    Paper section 2.1.2 (nearest-point two-ended growth), generalized as described in the
    module docstring.
    """
    pts = as_points(points, name="points")
    bi = np.asarray(boundary_indices)
    if bi.size == 0:
        return []
    if bi.ndim != 1 or not np.issubdtype(bi.dtype, np.integer):
        raise InputError(
            f"boundary_indices: expected a 1-D integer array, got {bi.dtype} of shape {bi.shape}"
        )
    if bi.min() < 0 or bi.max() >= len(pts):
        raise InputError(
            f"boundary_indices: values must lie in [0, {len(pts)}), got {bi.min()}..{bi.max()}"
        )
    if not (np.isfinite(h) and h > 0):
        raise InputError(f"h: expected a positive point spacing, got {h}")
    max_gap = GAP_FACTOR * h if max_gap is None else float(max_gap)
    if not max_gap > 0:
        raise InputError(f"max_gap: expected a positive distance, got {max_gap}")
    min_points = MIN_POINTS if min_points is None else int(min_points)

    bi = np.unique(bi.astype(np.int64))
    # Canonical order: by coordinates; exact duplicates keep the smallest index.
    p = pts[bi]
    order = _canonical_order(p)
    bi, p = bi[order], p[order]
    if len(p) > 1:
        dup = np.r_[False, np.all(p[1:] == p[:-1], axis=1)]
        bi, p = bi[~dup], p[~dup]
    if len(p) < max(min_points, 2):
        return []

    label, cent = _thin(p, NODE_FACTOR * h)
    m = len(cent)
    weight = np.bincount(label, minlength=m)  # boundary points per node
    pairs = cKDTree(cent).query_pairs(max_gap, output_type="ndarray")
    g = coo_matrix((np.ones(len(pairs)), (pairs[:, 0], pairs[:, 1])), shape=(m, m))
    ncomp, comp = connected_components(g, directed=False)
    # Boundary points of each node (ascending, i.e. canonical order).
    srt = np.argsort(label, kind="stable")
    by_node = np.split(srt, np.cumsum(np.bincount(label, minlength=m))[:-1])

    out: list[Contour] = []
    pending = [np.flatnonzero(comp == c) for c in range(ncomp)]
    while pending:
        nodes = pending.pop()
        if weight[nodes].sum() < min_points:
            continue
        path = _longest_path(cent, nodes, max_gap)
        # Nodes far from the path are another curve joined to this one: order them apart.
        rest = np.setdiff1d(nodes, path)
        if len(rest):
            d, _ = cKDTree(cent[path]).query(cent[rest])
            rest = rest[d > max_gap]
            if len(rest):
                sub = cKDTree(cent[rest]).query_pairs(max_gap, output_type="ndarray")
                gs = coo_matrix(
                    (np.ones(len(sub)), (sub[:, 0], sub[:, 1])), shape=(len(rest), len(rest))
                )
                nc, lab = connected_components(gs, directed=False)
                pending.extend(rest[lab == c] for c in range(nc))
        covered = weight[path].sum()
        if len(path) < 3 and covered < min_points:
            continue
        path, closed = _close_loop(cent, path, max_gap, CLOSE_FACTOR * max_gap)
        members = [by_node[i] for i in path]
        sel = _centre_line_points(cent[path], members, p, closed, MIN_STEP_FACTOR * h)
        idx = _orient(sel, p, closed)
        out.append(Contour(indices=bi[idx], closed=closed))
    out.sort(key=lambda c: (-c.length(pts), tuple(pts[c.indices[0]])))
    return out
