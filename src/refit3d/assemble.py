"""Multi-fragment assembly: verified pairwise joins -> one pose per fragment (DESIGN.md).

Greedy, best join first, over clusters of fragments (a Kruskal-like spanning forest, as in
Huang et al. 2006 [1]_): a join between two clusters merges them unless the merged pieces
collide; a join inside a cluster is a loop closure, kept when it agrees with the poses
already found. The poses of each component are then refined jointly over all kept joins so
that loops close (iterative pose averaging), with the component's anchor held fixed.

References
----------
.. [1] Q.-X. Huang, S. Floery, N. Gelfand, M. Hofer, H. Pottmann, "Reassembling fractured
   objects by geometric matching", ACM SIGGRAPH 2006 (section 6, multi-piece matching).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from refit3d._validate import as_points
from refit3d.align import apply_transform
from refit3d.errors import InputError
from refit3d.neighbors import point_spacing

__all__ = ["Assembly", "AssemblyThresholds", "Clouds", "assemble", "pose_disagreement"]


@dataclass(frozen=True)
class AssemblyThresholds:
    """Thresholds of :func:`assemble`; lengths in multiples of ``h``.

    Attributes
    ----------
    contact_radius : float
        Radius (in h) of the ball in which a point's neighbours are counted (2).
    collision_density : float
        A point of one fragment *collides* with another fragment when that fragment has at
        least this fraction of its own typical ball count within ``contact_radius h`` (0.75):
        a point lying on top of a surface sees a full disc of it; a point across a seam sees
        at most about half a disc, so seams never count as collisions.
    max_collision : float
        Largest fraction of the smaller fragment's points that may collide (0.05). Measured
        on uniform samples: true neighbours (also 0.6 deg / 0.5 h off) <= 0.02; about 80 % of
        the points of the smaller piece that lie on the other's interior count, so a piece
        slid 10 % of its width over its neighbour is at about 0.05-0.08.
    loop_tol : float
        Loop closure: largest RMS displacement, in h, of a fragment's points between the
        pose the loop's join predicts and the pose already assigned (6: errors add up
        along a chain of joins, each good to about one h).
    loop_angle : float
        Loop closure without clouds: largest rotation difference, degrees (5).
    refine_iterations : int
        Sweeps of pose averaging (50).
    """

    contact_radius: float = 2.0
    collision_density: float = 0.75
    max_collision: float = 0.05
    loop_tol: float = 6.0
    loop_angle: float = 5.0
    refine_iterations: int = 50


@dataclass(frozen=True, eq=False)
class Assembly:
    """Result of :func:`assemble`.

    Attributes
    ----------
    poses : ndarray of shape (F, 4, 4), float64
        Maps each fragment's own coordinates into its component's frame; the component's
        anchor (its largest fragment, lowest index on ties) has the identity. Identity for
        unplaced fragments.
    placed : ndarray of shape (F,), bool
        False for a fragment that joins nothing (a component of one).
    component : ndarray of shape (F,), int64
        Component label, numbered 0, 1, ... by each component's lowest fragment index.
    used : list of int
        Indices into `edges` of the joins kept (tree joins and consistent loop closures),
        best first.
    rejected : list of (int, str)
        Indices into `edges` of the joins not kept, with the reason.
    loops : list of int
        The subset of `used` that closed loops.
    evidence : dict
        Per-edge numbers: ``{edge index: {"collision": ..., "loop_rms_h": ...}}``.
    """

    poses: np.ndarray
    placed: np.ndarray
    component: np.ndarray
    used: list
    rejected: list
    loops: list = field(default_factory=list)
    evidence: dict = field(default_factory=dict)

    @property
    def n_components(self) -> int:
        """Number of components with at least two fragments."""
        return int(len(np.unique(self.component[self.placed]))) if self.placed.any() else 0


# ---------------------------------------------------------------------------- inputs


def _edge_fields(e: object, k: int, n: int) -> tuple[int, int, np.ndarray, float]:
    if hasattr(e, "a") and hasattr(e, "b") and hasattr(e, "transform"):
        i, j, T, s = e.a, e.b, e.transform, getattr(e, "score", 0.0)
    else:
        try:
            i, j, T, s = e  # type: ignore[misc]
        except (TypeError, ValueError):
            raise InputError(f"edges[{k}]: expected (i, j, T_ij, score) or a Join") from None
    try:
        i, j, s = int(i), int(j), float(s)
    except (TypeError, ValueError):
        raise InputError(
            f"edges[{k}]: fragment indices must be integers and score a number") from None
    if not (0 <= i < n and 0 <= j < n):
        raise InputError(f"edges[{k}]: fragment indices ({i}, {j}) outside 0..{n - 1}")
    if i == j:
        raise InputError(f"edges[{k}]: joins fragment {i} to itself")
    if not np.isfinite(s):
        raise InputError(f"edges[{k}]: score must be finite, got {s}")
    T = np.array(T, dtype=np.float64, copy=True)
    if T.shape != (4, 4) or not np.isfinite(T).all():
        raise InputError(f"edges[{k}]: transform must be a finite (4, 4) matrix, got {T.shape}")
    R = T[:3, :3]
    if abs(np.linalg.det(R) - 1) > 1e-6 or not np.allclose(R.T @ R, np.eye(3), atol=1e-6):
        raise InputError(f"edges[{k}]: transform is not a rigid motion")
    return i, j, T, s


def _inv(T: np.ndarray) -> np.ndarray:
    Ti = np.eye(4)
    Ti[:3, :3] = T[:3, :3].T
    Ti[:3, 3] = -T[:3, :3].T @ T[:3, 3]
    return Ti


# ---------------------------------------------------------------------------- collisions


class Clouds:
    """The fragments' points, for collision checks: per fragment its kd-tree, centroid,
    radius and typical ball count, built once.

    Parameters
    ----------
    clouds : list of ndarray of shape (N_f, 3)
        Per-fragment points (subsampled is fine), each in its own frame: finite, at least
        3 per fragment (:func:`assemble` checks raw clouds; whoever builds a Clouds passes
        checked ones). Kept, not copied, and never to be changed afterwards (the collisions
        are remembered): pass copies, as :func:`refit3d._validate.as_points` makes.
    h : ndarray of shape (F,)
        Point spacing per fragment, positive.
    th : AssemblyThresholds
        ``contact_radius``, ``collision_density``.

    Notes
    -----
    Build one per set of fragments and pass it to every :func:`assemble` of them: the
    pipeline assembles the same fragments hundreds of times (trial merges, pruning), and
    each collision test, a pure function of the two fragments and their relative pose, is
    remembered. The kd-tree queries run on one thread: the clouds are small (hundreds to a
    few thousand points), and starting threads for each query cost more than the query
    (on a 24-piece vessel, threads took most of the assembly's time).
    """

    def __init__(self, clouds: list[np.ndarray], h: np.ndarray, th: AssemblyThresholds):
        self.pts = clouds
        self.h = h
        self.th = th
        self.tree = [cKDTree(p) for p in clouds]
        self.centroid = np.array([p.mean(axis=0) for p in clouds])
        self.radius = np.array([np.linalg.norm(p - c, axis=1).max()
                                for p, c in zip(clouds, self.centroid, strict=True)])
        self.ball = np.array([
            float(np.median(t.query_ball_point(p, r=th.contact_radius * hh,
                                               return_length=True)))
            for t, p, hh in zip(self.tree, clouds, h, strict=True)])
        self._seen: dict[tuple[int, int, bytes], float] = {}

    def collision(self, m: int, k: int, T_mk: np.ndarray) -> float:
        """Fraction of the smaller of fragments m, k lying on the other (k mapped by T_mk)."""
        T_mk = np.asarray(T_mk, dtype=np.float64)
        key = (m, k, T_mk.tobytes())
        if key not in self._seen:
            self._seen[key] = self._collision(m, k, T_mk)
        return self._seen[key]

    def _collision(self, m: int, k: int, T_mk: np.ndarray) -> float:
        r = self.th.contact_radius * max(self.h[m], self.h[k])
        ck = apply_transform(T_mk, self.centroid[k][None])[0]
        if np.linalg.norm(ck - self.centroid[m]) > self.radius[m] + self.radius[k] + r:
            return 0.0
        pk = apply_transform(T_mk, self.pts[k])
        pm = apply_transform(_inv(T_mk), self.pts[m])
        # points of k on m, and of m on k
        cnt_k = self.tree[m].query_ball_point(pk, r=r, return_length=True)
        cnt_m = self.tree[k].query_ball_point(pm, r=r, return_length=True)
        fk = float(np.mean(cnt_k >= self.th.collision_density * self.ball[m]))
        fm = float(np.mean(cnt_m >= self.th.collision_density * self.ball[k]))
        if len(pk) == len(pm):
            return max(fk, fm)
        return fk if len(pk) < len(pm) else fm

    def worst_collision(self, poses: np.ndarray, members: Sequence[int], k: int,
                        pose_k: np.ndarray) -> tuple[float, int]:
        """The largest :meth:`collision` of fragment k, placed by `pose_k` (4, 4), with the
        fragments `members` placed by `poses` (F, 4, 4), all in one frame; and that member
        (-1 when none collides at all)."""
        worst, who = 0.0, -1
        for m in members:
            c = self.collision(int(m), k, _inv(poses[m]) @ pose_k)
            if c > worst:
                worst, who = c, int(m)
        return worst, who


# ---------------------------------------------------------------------------- assembly


def assemble(
    n_fragments: int,
    edges: list,
    *,
    clouds: list[np.ndarray] | Clouds | None = None,
    h: float | np.ndarray | None = None,
    thresholds: AssemblyThresholds | None = None,
) -> Assembly:
    """Grow an assembly from verified pairwise joins, best first, and refine its poses.

    Edges are taken by decreasing score (ties: by ``(i, j)``, then by the transform's
    entries, so the result does not depend on the order of `edges`). An edge between two
    clusters merges them (the smaller-indexed anchor's frame is kept) unless, with `clouds`,
    some pair of fragments of the merged cluster collides (see
    :class:`AssemblyThresholds`); an edge inside a cluster is a loop closure, kept when the
    pose it predicts for fragment j agrees with the current one. Then, in each component,
    the poses are refined by Gauss-Seidel pose averaging over all kept joins: each fragment
    in turn gets the chordal L2 mean rotation (:meth:`scipy.spatial.transform.Rotation.mean`)
    and the mean centroid position of the poses its joins predict; the anchor (largest
    cloud, lowest index on ties) stays fixed. On a tree the greedy poses are a fixed point;
    with loops the discrepancy is spread over the loop.

    Complexity: ``O(E log E)`` for sorting plus, with clouds, one collision check per pair
    of fragments across each merge (bounding spheres first), ``O(F^2)`` checks overall.

    Parameters
    ----------
    n_fragments : int
        Number of fragments F.
    edges : list of (i, j, T_ij, score) or of objects with ``a, b, transform, score``
        Verified joins: ``T_ij`` (4, 4) maps fragment j's coordinates into fragment i's;
        higher score is better.
    clouds : list of ndarray of shape (N_f, 3), or Clouds, optional
        Per-fragment points (subsampled is fine) in their own frames, for the collision
        checks and the loop-closure displacement. Without them no collision check is made.
        A :class:`Clouds` built once serves many assemblies of the same fragments (its
        `h`, contact radius and collision density are the ones it was built with, and `h`
        must be None; `thresholds` defaults to its thresholds).
    h : float or array_like of shape (F,), optional
        Point spacing (per fragment or shared); from the clouds when omitted.
    thresholds : AssemblyThresholds, optional

    Returns
    -------
    Assembly

    Raises
    ------
    InputError
        Malformed edges, clouds or h.

    References
    ----------
    Huang et al. 2006 [1]_; paper section 2.2 (stitching).
    """
    if thresholds is not None:
        th = thresholds
    else:
        th = clouds.th if isinstance(clouds, Clouds) else AssemblyThresholds()
    try:
        F = int(n_fragments)
    except (TypeError, ValueError):
        raise InputError(f"n_fragments: expected an integer, got {n_fragments!r}") from None
    if F < 0:
        raise InputError(f"n_fragments: expected >= 0, got {F}")
    E = [_edge_fields(e, k, F) for k, e in enumerate(edges)]

    cl: Clouds | None = None
    centroid = np.zeros((F, 3))
    if isinstance(clouds, Clouds):
        if len(clouds.pts) != F:
            raise InputError(f"clouds: expected Clouds of {F} fragments, got {len(clouds.pts)}")
        if h is not None:
            raise InputError("h: not taken with a prebuilt Clouds (it holds its spacings)")
        if (th.contact_radius, th.collision_density) != (clouds.th.contact_radius,
                                                         clouds.th.collision_density):
            raise InputError("thresholds: contact_radius and collision_density differ from "
                             "those the Clouds was built with")
        cl = clouds
        centroid = cl.centroid
        size = np.array([len(p) for p in cl.pts])
    elif clouds is not None:
        if len(clouds) != F:
            raise InputError(f"clouds: expected {F} point clouds, got {len(clouds)}")
        pts = [as_points(c, name=f"clouds[{f}]", min_points=3) for f, c in enumerate(clouds)]
        if h is None:
            hh = np.array([point_spacing(p) for p in pts])
        else:
            hh = np.broadcast_to(np.asarray(h, dtype=np.float64), (F,)).copy()
        if not (np.isfinite(hh).all() and (hh > 0).all()):
            raise InputError("h: expected positive finite spacing(s)")
        cl = Clouds(pts, hh, th)
        centroid = cl.centroid
        size = np.array([len(p) for p in pts])
    else:
        size = np.zeros(F, dtype=np.int64)

    # Processing order: best score first, deterministic tie-breaks.
    order = sorted(range(len(E)), key=lambda k: (-E[k][3], E[k][0], E[k][1],
                                                 tuple(np.round(E[k][2].ravel(), 12))))

    root = list(range(F))              # cluster id of every fragment (the cluster's anchor)
    members = {f: [f] for f in range(F)}
    pose = np.tile(np.eye(4), (F, 1, 1))  # fragment -> its cluster's frame
    used: list[int] = []
    loops: list[int] = []
    rejected: list[tuple[int, str]] = []
    evidence: dict = {}

    for k in order:
        i, j, T_ij, _ = E[k]
        ri, rj = root[i], root[j]
        if ri == rj:
            # loop closure: predicted pose of j from i's pose and the join
            pred = pose[i] @ T_ij
            msg, ok, ev = _loop_check(pred, pose[j], j, cl, th)
            evidence[k] = ev
            if ok:
                used.append(k)
                loops.append(k)
            else:
                rejected.append((k, msg))
            continue
        # merge cluster rj into ri (or ri into rj; keep the lower anchor index)
        keep, drop = (ri, rj) if ri < rj else (rj, ri)
        if keep == ri:
            M = pose[i] @ T_ij @ _inv(pose[j])   # rj frame -> ri frame
        else:
            M = pose[j] @ _inv(T_ij) @ _inv(pose[i])  # ri frame -> rj frame
        new_pose = {m: M @ pose[m] for m in members[drop]}
        worst, pair = 0.0, None
        if cl is not None:
            for q in members[drop]:
                c, m = cl.worst_collision(pose, members[keep], q, new_pose[q])
                if c > worst:
                    worst, pair = c, (m, q)
        evidence[k] = {"collision": worst}
        if worst > th.max_collision:
            rejected.append((k, f"collision: {100 * worst:.1f}% of a fragment lies on "
                                f"another (fragments {pair[0]} and {pair[1]})"))
            continue
        for m, P in new_pose.items():
            pose[m] = P
            root[m] = keep
        members[keep] = sorted(members[keep] + members.pop(drop))
        used.append(k)

    # Components, anchors, refinement.
    comp_roots = sorted(members, key=lambda r: min(members[r]))
    component = np.zeros(F, dtype=np.int64)
    placed = np.zeros(F, dtype=bool)
    for c, r in enumerate(comp_roots):
        mem = members[r]
        component[mem] = c
        if len(mem) < 2:
            pose[mem[0]] = np.eye(4)
            continue
        placed[mem] = True
        anchor = min(mem, key=lambda f: (-size[f], f))
        A_inv = _inv(pose[anchor])
        for m in mem:
            pose[m] = A_inv @ pose[m]
        comp_edges = [E[k] for k in used if root[E[k][0]] == r]
        if any(root[E[k][0]] == r for k in loops):
            _refine(pose, mem, anchor, comp_edges, centroid, th.refine_iterations)
        pose[anchor] = np.eye(4)
    return Assembly(poses=pose, placed=placed, component=component, used=used,
                    rejected=rejected, loops=loops, evidence=evidence)


def pose_disagreement(pose_1: np.ndarray, pose_2: np.ndarray, points: np.ndarray) -> float:
    """RMS distance between a fragment's points placed by two poses.

    Parameters
    ----------
    pose_1, pose_2 : ndarray of shape (4, 4)
        Rigid transforms of the fragment.
    points : ndarray of shape (N, 3)
        Its points (or a subsample), in its own coordinates.

    Returns
    -------
    float
        Coordinate units; what the loop-closure test compares with ``loop_tol`` h
        (:class:`AssemblyThresholds`).
    """
    d = apply_transform(pose_1, points) - apply_transform(pose_2, points)
    return float(np.sqrt(np.mean(np.sum(d**2, axis=1))))


def _loop_check(pred: np.ndarray, cur: np.ndarray, j: int, cl: Clouds | None,
                th: AssemblyThresholds) -> tuple[str, bool, dict]:
    dR = pred[:3, :3] @ cur[:3, :3].T
    ang = float(np.degrees(Rotation.from_matrix(dR).magnitude()))
    if cl is not None:
        rms_h = pose_disagreement(pred, cur, cl.pts[j]) / cl.h[j]
        ok = rms_h <= th.loop_tol
        msg = (f"loop closure disagrees: fragment {j} moves {rms_h:.1f}h (rms), "
               f"{ang:.1f} deg")
        return msg, ok, {"loop_rms_h": rms_h, "loop_angle_deg": ang}
    ok = ang <= th.loop_angle
    return (f"loop closure disagrees: {ang:.1f} deg for fragment {j}", ok,
            {"loop_angle_deg": ang})


def _refine(pose: np.ndarray, mem: list[int], anchor: int, edges: list, centroid: np.ndarray,
            iterations: int) -> None:
    """Gauss-Seidel pose averaging over the kept joins of one component (in place).

    For each non-anchor fragment f, every join (i, j, T_ij) touching it predicts a pose:
    ``pose_i @ T_ij`` for f = j, ``pose_j @ inv(T_ij)`` for f = i. The new pose has the
    chordal mean rotation of the predictions and puts f's centroid at the mean of the
    predicted centroid positions (translation averaging at the centroid, so the result does
    not depend on where each fragment's origin is).
    """
    inc: dict[int, list[tuple[int, np.ndarray]]] = {f: [] for f in mem}
    for i, j, T, _ in edges:
        inc[j].append((i, T))          # pose_j = pose_i @ T
        inc[i].append((j, _inv(T)))    # pose_i = pose_j @ inv(T)
    free = [f for f in sorted(mem) if f != anchor]
    for _ in range(int(iterations)):
        change = 0.0
        for f in free:
            preds = np.array([pose[o] @ T for o, T in inc[f]])
            if len(preds) == 0:
                continue
            R = Rotation.from_matrix(preds[:, :3, :3]).mean().as_matrix()
            c = (preds[:, :3, :3] @ centroid[f] + preds[:, :3, 3]).mean(axis=0)
            new = np.eye(4)
            new[:3, :3] = R
            new[:3, 3] = c - R @ centroid[f]
            change = max(change, float(np.abs(new - pose[f]).max()))
            pose[f] = new
        if change < 1e-12:
            break
