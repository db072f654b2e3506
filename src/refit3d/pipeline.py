"""Orchestration: boundary -> contour -> curve -> match -> align -> assemble (DESIGN.md).

This is the one place that chains the stages; every stage is a module of pure functions.
"""

from __future__ import annotations

import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace

import numpy as np

from refit3d.align import VerifyThresholds
from refit3d.colors import palette
from refit3d.errors import InputError
from refit3d.io import Fragment
from refit3d.progress import progress

__all__ = [
    "FragmentFeatures",
    "Join",
    "Params",
    "Reassembly",
    "boundary_cloud",
    "fragment_features",
    "match_pair",
    "reassemble",
]


@dataclass(frozen=True)
class Params:
    """The user's parameters of a run. ``None`` means: derive it from the data.

    The pipeline has no random step, so a run needs no seed: the same fragments give the
    same result in any file, name or point order, and with any number of ``jobs``.

    Attributes
    ----------
    k : int, optional
        Neighbours of the boundary test (paper 2.1.1); default from :mod:`refit3d.boundary`.
    sigma : float, optional
        Threshold of the boundary test; default from :mod:`refit3d.boundary`.
    jobs : int
        Worker processes; 0 uses every core, 1 runs in this process.
    """

    k: int | None = None
    sigma: float | None = None
    jobs: int = 0

    def to_dict(self) -> dict:
        return asdict(self)


@dataclass(frozen=True, eq=False)
class FragmentFeatures:
    """What the per-fragment stages found on one fragment.

    Attributes
    ----------
    name : str
    h : float
        Point spacing (median distance to the 6th neighbour), coordinate units.
    normals : ndarray of shape (N, 3)
        Unit surface normals from the boundary stage's tangent planes.
    boundary_indices : ndarray of shape (B,), int64
        Boundary points, ascending indices into the fragment's points.
    contours : list of refit3d.contour.Contour
        Ordered loops, longest first.
    curves : list of refit3d.curve.Curve
        One fitted curve per contour (same order).
    """

    name: str
    h: float
    normals: np.ndarray
    boundary_indices: np.ndarray
    contours: list
    curves: list


@dataclass(frozen=True, eq=False)
class Join:
    """A candidate join of fragment `b` onto fragment `a` along one curve pair.

    Attributes
    ----------
    a, b : int
        Fragment indices.
    curve_a, curve_b : int
        Curve indices within each fragment's features.
    transform : ndarray of shape (4, 4)
        Maps b's coordinates into a's: ``p_a = T @ [p_b, 1]``.
    score : float
        Ranking score, comparable across fragment pairs, higher is better.
    lcs_length : int
        Length L of the (fuzzy) longest common subsequence (paper eq 15).
    similarity : float
        xi = L / min(m, n) (paper 2.2).
    m, n : int
        Feature points (stations) of the two segments compared.
    pairs : ndarray of shape (L, 2), int64
        Matched station indices (into curve a, curve b).
    rms : float
        Seam residual after alignment, coordinate units.
    seam_length : float
        Length of the seam along which the two contours coincide, coordinate units.
    accepted : bool
        Whether the join passed verification.
    reason : str
        Why it was accepted or rejected.
    evidence : dict
        The numbers the verdict was drawn from.
    seam : tuple of two ndarray of int64
        Stations of curve a and of curve b that lie on the aligned seam.
    """

    a: int
    b: int
    curve_a: int
    curve_b: int
    transform: np.ndarray
    score: float
    lcs_length: int
    similarity: float
    m: int
    n: int
    pairs: np.ndarray
    rms: float
    seam_length: float
    accepted: bool
    reason: str
    evidence: dict = field(default_factory=dict)
    seam: tuple = (np.empty(0, dtype=np.int64), np.empty(0, dtype=np.int64))

    def to_dict(self, names: list[str] | None = None) -> dict:
        d = {
            "a": names[self.a] if names else self.a,
            "b": names[self.b] if names else self.b,
            "curve_a": self.curve_a,
            "curve_b": self.curve_b,
            "score": float(self.score),
            "lcs_length": int(self.lcs_length),
            "similarity": float(self.similarity),
            "feature_points": [int(self.m), int(self.n)],
            "matched_pairs": int(len(self.pairs)),
            "rms": float(self.rms),
            "seam_length": float(self.seam_length),
            "accepted": bool(self.accepted),
            "reason": self.reason,
            "transform": np.asarray(self.transform, dtype=float).tolist(),
            "evidence": {k: (float(v) if isinstance(v, (np.floating, float)) else v)
                         for k, v in self.evidence.items()},
        }
        return d


@dataclass(frozen=True, eq=False)
class Reassembly:
    """The result of :func:`reassemble`.

    Attributes
    ----------
    names, files : list of str
        Fragment names (file stems) and file names, in input order.
    poses : ndarray of shape (F, 4, 4)
        Maps each fragment's own coordinates into the assembled frame (identity if unplaced).
    placed : ndarray of shape (F,), bool
    component : ndarray of shape (F,), int64
        Assembly component of each fragment (unplaced fragments get their own).
    joins : list of Join
        The accepted joins used in the assembly.
    rejected : list of Join
        Candidates that failed verification or were not needed, with their reasons.
    features : list of FragmentFeatures
    params : dict
        The parameters used, the derived defaults included.
    timings : dict
        Seconds per stage.
    """

    names: list
    files: list
    poses: np.ndarray
    placed: np.ndarray
    component: np.ndarray
    joins: list
    rejected: list
    features: list
    params: dict
    timings: dict

    @property
    def n_components(self) -> int:
        return int(len(np.unique(self.component[self.placed]))) if self.placed.any() else 0

    def transforms_dict(self) -> dict:
        """The ``transforms.json`` contract of DESIGN.md."""
        return {
            "fragments": [
                {"name": n, "file": f, "transform": np.asarray(T, dtype=float).tolist(),
                 "placed": bool(p), "component": int(c)}
                for n, f, T, p, c in zip(self.names, self.files, self.poses, self.placed,
                                         self.component, strict=True)
            ],
            "joins": [j.to_dict(self.names) for j in self.joins],
            "parameters": self.params,
        }


# ---------------------------------------------------------------------------- orchestration

#: Smoothing length of the contour curves in h (None: chosen by the curve fit from the data).
CURVE_SMOOTHING_H: float | None = None
#: Curves shorter than this many spacings h are too short to match (noise-sized loops).
MIN_CURVE_LENGTH_H = 15.0
#: Most points of a fragment used for the overlap and collision checks.
MAX_CHECK_POINTS = 6000


def _workers(jobs: int, n_tasks: int) -> int:
    n = (os.cpu_count() or 1) if jobs <= 0 else jobs
    return max(1, min(n, n_tasks))


def _pool_map(fn: Callable, items: Sequence, *, jobs: int, desc: str) -> list:
    """``[fn(x) for x in items]``, in worker processes when ``jobs != 1``; order kept."""
    workers = _workers(jobs, len(items))
    if workers == 1:
        return [fn(x) for x in progress(items, desc=desc, total=len(items))]
    with ProcessPoolExecutor(max_workers=workers) as ex:
        return list(progress(ex.map(fn, items, chunksize=1), desc=desc, total=len(items)))


def fragment_features(fragment: Fragment, params: Params) -> FragmentFeatures:
    """Boundary points, ordered contours and fitted curves of one fragment.

    Paper 2.1.1 (boundary, eq 1-7), 2.1.2 (sorting, B-spline fitting, eq 8-13).

    Parameters
    ----------
    fragment : Fragment
    params : Params
        ``k`` and ``sigma`` of the boundary test; ``None`` takes the data-derived defaults.

    Returns
    -------
    FragmentFeatures
        Curves shorter than ``MIN_CURVE_LENGTH_H * h`` are dropped (with their contours).
    """
    from refit3d import boundary, contour, curve

    pts = fragment.points
    kw = {k: v for k, v in (("k", params.k), ("sigma", params.sigma)) if v is not None}
    try:
        br = boundary.detect_boundary(pts, **kw)
    except InputError as exc:
        raise InputError(f"{fragment.file}: {exc}") from None
    bidx = np.flatnonzero(br.mask).astype(np.int64)
    loops = contour.order_contours(pts, bidx, h=br.h) if len(bidx) else []
    contours, curves = [], []
    for c in loops:
        if len(c.indices) < 8:
            continue
        sm = None if CURVE_SMOOTHING_H is None else CURVE_SMOOTHING_H * br.h
        cv = curve.fit_curve(pts[c.indices], closed=c.closed, h=br.h, smoothing=sm)
        if cv.length < MIN_CURVE_LENGTH_H * br.h:
            continue
        contours.append(c)
        curves.append(cv)
    return FragmentFeatures(name=fragment.name, h=float(br.h), normals=br.normals,
                            boundary_indices=bidx, contours=contours, curves=curves)


def boundary_cloud(fragment: Fragment, feats: FragmentFeatures) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points of a fragment coloured by contour (grey: on no contour).

    Returns
    -------
    points : ndarray of shape (B, 3)
    colors : ndarray of shape (B, 3), uint8
    """
    col = np.full((len(fragment.points), 3), 160, dtype=np.uint8)
    pal = palette(max(1, len(feats.contours)))
    for i, c in enumerate(feats.contours):
        col[c.indices] = pal[i]
    return fragment.points[feats.boundary_indices], col[feats.boundary_indices]


#: Station pairs are "the same character" below this similar distance (eq 14) of the
#: scaled (kappa, tau) strings (:func:`refit3d.match.feature_scale`: robust spread = 1).
#: Loose on purpose: on scanned contours the features of mating stations differ by about
#: one spread (median, measured on the synthetic vessels), so the test only prunes pairs
#: that are clearly different.
PAIR_EPS = 2.0
#: Most station pairs per curve pair that propose a motion (evenly thinned beyond).
MAX_STATION_PAIRS = 4000
#: Verification thresholds (:class:`refit3d.align.VerifyThresholds`), with the jigsaw-fill
#: tolerance widened to what true joins of the synthetic vessels show after alignment
#: (median fill error 0.05-0.10 at noise 0.05% of the diameter).
VERIFY_THRESHOLDS = VerifyThresholds(max_fill_error=0.12, min_fill_ok=0.7)
#: Frame motions per curve pair refined by contour ICP; the best distinct of them verified.
MOTIONS_PER_CURVE_PAIR = 40
#: After contour ICP, proposals rank by the number of stations that coincide within this
#: many h (tighter than the ICP gate: slid, wrong alignments coincide only loosely).
RANK_TOL_H = 1.0
#: Points of the moving fragment probed for overlap while ranking proposals; a proposal
#: with this fraction of its away-from-seam probes on the other surface ranks last.
PROBE_POINTS = 400
MAX_PROBE_OVERLAP = 0.1
#: Proposals closer than this many h (mean displacement of the moving contour) are one.
MOTION_SEPARATION_H = 10.0
VERIFIED_PER_CURVE_PAIR = 5
#: Two contours coincide where they pass within this many h (mating contours lie about
#: 1.2 h apart: each runs about half a spacing inside its own fragment).
SEAM_TOL_H = 2.0
#: A station is on a smooth stretch when the curve within ``SMOOTH_WINDOW_H * h`` of it on
#: either side deviates from a circle by less than ``SMOOTH_DEV_H * h`` (measured on the synthetic
#: vessels: about half of the rim stations, a tenth of the fracture stations); a seam with
#: more than ``MAX_SMOOTH_SEAM`` of its stations on smooth stretches is ambiguous.
SMOOTH_WINDOW_H = 15.0
SMOOTH_DEV_H = 0.3
MAX_SMOOTH_SEAM = 0.4
#: A seam whose stations deviate from a circle by less than this many h is ambiguous.
MIN_SEAM_DEVIATION_H = 0.5


@dataclass(frozen=True, eq=False)
class _MatchData:
    """What pairwise matching needs of one fragment: small enough to send to workers."""

    h: float
    curves: list
    frames: list  # per curve (M, 3, 3) Darboux frames (t, w, n), refit3d.seam
    edges: list  # per curve (M, 3) stations moved out onto the fragment's edge
    smooth: list  # per curve (M,) bool: station on a smooth circular stretch (a rim?)
    points: np.ndarray  # (P, 3) voxel-subsampled points for overlap / collision checks
    normals: np.ndarray  # (P, 3)


def _voxel_subsample(points: np.ndarray, size: float, max_points: int) -> np.ndarray:
    """Indices of one point per voxel (the one nearest the voxel centre): order independent.

    The voxel grows until at most `max_points` remain.
    """
    size = max(size, 1e-12)
    lo = points.min(axis=0)
    while True:
        cell = np.floor((points - lo) / size)
        off = np.linalg.norm(points - lo - (cell + 0.5) * size, axis=1)
        keys = np.ascontiguousarray(cell.astype(np.int64))
        order = np.lexsort((off, keys[:, 2], keys[:, 1], keys[:, 0]))
        k = keys[order]
        first = np.ones(len(order), dtype=bool)
        first[1:] = np.any(k[1:] != k[:-1], axis=1)
        idx = np.sort(order[first])
        if len(idx) <= max_points:
            return idx
        size *= 1.3


def _match_data(fragment: Fragment, feats: FragmentFeatures) -> _MatchData:
    from scipy.spatial import cKDTree

    from refit3d import seam

    tree = cKDTree(fragment.points)
    frames = [seam.station_frames(c.points, c.tangent, fragment.points, feats.normals,
                                  radius=4 * feats.h, tree=tree) for c in feats.curves]
    spacing = float(np.median(tree.query(fragment.points, k=2, workers=-1)[0][:, 1]))
    edges = [seam.edge_stations(c.points, f, fragment.points, spacing=spacing,
                                radius=2 * feats.h, tree=tree)
             for c, f in zip(feats.curves, frames, strict=True)]
    smooth = [seam.smooth_stations(c.points, closed=c.closed,
                                   half_window=int(round(SMOOTH_WINDOW_H * feats.h / c.step)),
                                   tol=SMOOTH_DEV_H * feats.h) for c in feats.curves]
    idx = _voxel_subsample(fragment.points, feats.h, MAX_CHECK_POINTS)
    return _MatchData(h=feats.h, curves=feats.curves, frames=frames, edges=edges,
                      smooth=smooth, points=fragment.points[idx], normals=feats.normals[idx])


def _score(similarity: float, seam_length: float, rms: float, h: float) -> float:
    """Ranking score of a join, comparable across fragment pairs (higher is better).

    ``(seam / h) * (1 + xi) / 2 / (1 + (rms / h)^2)``: the length of the aligned seam in
    spacings, weighted by the LCS similarity xi of the two contours' feature strings along it
    (paper 2.2) and by how tightly the contours coincide.
    """
    return float(seam_length / h * 0.5 * (1.0 + similarity) / (1.0 + (rms / h) ** 2))


def _cyclic_run(idx: np.ndarray, m: int, closed: bool) -> np.ndarray:
    """Sorted station indices in traversal order, starting after the largest cyclic gap."""
    idx = np.unique(idx)
    if not closed or len(idx) < 2:
        return idx
    gaps = np.diff(np.concatenate([idx, idx[:1] + m]))
    start = (int(np.argmax(gaps)) + 1) % len(idx)
    return np.roll(idx, -start)


def _seam_lcs(ca, cb, ea: np.ndarray, eb: np.ndarray, fa: np.ndarray, fb: np.ndarray,
              T: np.ndarray, tol: float):
    """The LCS of the two feature strings along the aligned seam (paper eq 14-15).

    Returns ``(pairs (L, 2), L, xi, m, n, seam stations of a, seam stations of b)``: the
    seam is the stretch of a's stations whose edge points `ea` b's moved edge points `eb`
    pass within `tol`; its counterpart on b is the stretch of b's stations within `tol` of
    it, in matching direction.
    """
    from scipy.spatial import cKDTree

    from refit3d import match

    moved = eb @ T[:3, :3].T + T[:3, 3]
    d_a, j_near = cKDTree(moved).query(ea)
    on_a = np.flatnonzero(d_a < tol)
    d_b, _ = cKDTree(ea).query(moved)
    on_b = np.flatnonzero(d_b < tol)
    if len(on_a) < 2 or len(on_b) < 2:
        return np.empty((0, 2), dtype=np.int64), 0, 0.0, len(on_a), len(on_b), on_a, on_b
    seg_a = _cyclic_run(on_a, len(ca.s), ca.closed)
    seg_b = _cyclic_run(on_b, len(cb.s), cb.closed)
    # Direction: does b run backwards while a runs forwards along the seam?
    rank_b = {int(j): r for r, j in enumerate(seg_b)}
    rb = np.array([rank_b.get(int(j_near[i]), -1) for i in seg_a])
    ok = rb >= 0
    if ok.sum() >= 2 and np.corrcoef(np.arange(len(seg_a))[ok], rb[ok])[0, 1] < 0:
        seg_b = seg_b[::-1]
    dist = match.similar_distance(fa[seg_a], fb[seg_b])
    chain = match.lcs_fuzzy(dist < match.DEFAULT_EPS, fuzzy=match.DEFAULT_FUZZY, cost=dist)
    pairs = np.column_stack([seg_a[chain[:, 0]], seg_b[chain[:, 1]]]) if len(chain) else \
        np.empty((0, 2), dtype=np.int64)
    m, n = len(seg_a), len(seg_b)
    return pairs.astype(np.int64), len(chain), len(chain) / max(1, min(m, n)), m, n, on_a, on_b


def _match_curves(da: _MatchData, db: _MatchData, a: int, b: int, scale: np.ndarray,
                  params: Params) -> list[Join]:
    """Candidate joins of fragment b onto a, aligned and verified.

    For each curve pair: the station pairs whose (kappa, tau) are "the same character"
    (eq 14 below ``PAIR_EPS``) each propose the motion that lays their Darboux frames on top
    of each other (:mod:`refit3d.seam`); the motions under which most stations coincide are
    refined by trimmed ICP of the two contours and ranked by the length over which they then
    coincide; the best go on to ICP with the surfaces (:func:`refit3d.align.refine_join`) and
    verification (:func:`refit3d.align.verify_join`). The LCS of the feature strings along
    the seam gives the paper's L and xi (eq 15) for the report.
    """
    from scipy.spatial import cKDTree

    from refit3d import align, match, seam

    h = 0.5 * (da.h + db.h)
    tol = SEAM_TOL_H * h
    joins: list[Join] = []
    surf_a = cKDTree(da.points)
    probe_b = db.points[:: max(1, len(db.points) // PROBE_POINTS)]
    for ia, ca in enumerate(da.curves):
        fa = match.feature_string(ca.kappa, ca.tau, scale)
        ea = da.edges[ia]
        tree_a = cKDTree(ea)
        sa = np.arange(0, len(ca.s), 3)
        for ib, cb in enumerate(db.curves):
            fb = match.feature_string(cb.kappa, cb.tau, scale)
            eb = db.edges[ib]
            sb = np.arange(0, len(cb.s), 2)
            pi, pj = np.nonzero(match.similar_distance(fa[sa], fb[sb]) < PAIR_EPS)
            if len(pi) > MAX_STATION_PAIRS:
                keep = np.linspace(0, len(pi) - 1, MAX_STATION_PAIRS).round().astype(int)
                pi, pj = pi[keep], pj[keep]
            if not len(pi):
                continue
            motions = seam.frame_motions(da.frames[ia], ea, db.frames[ib], eb,
                                         np.column_stack([sa[pi], sb[pj]]))
            order, _ = seam.rank_motions(motions, ea, eb[sb], tol=0.75 * tol,
                                         top=MOTIONS_PER_CURVE_PAIR,
                                         min_separation=MOTION_SEPARATION_H * h, tree_a=tree_a)
            # Contour ICP from each proposal; rank by how long the contours then coincide.
            # A seam along a smooth circular stretch (the rim) is ambiguous and ranks last.
            refined = []
            for o in order:
                r = align.icp(eb, ea, init=motions[o], max_dist=tol, iterations=20, trim=0.7)
                moved = eb @ r.transform[:3, :3].T + r.transform[:3, 3]
                d, _ = cKDTree(moved).query(ea)
                on = d < RANK_TOL_H * h
                dev = seam.circle_deviation(ea[on]) if on.sum() >= 4 else 0.0
                count = int(on.sum()) if dev >= MIN_SEAM_DEVIATION_H * h else 0
                if count:
                    # thin shells meet along the seam; B lying on top of A is no join
                    pb = probe_b @ r.transform[:3, :3].T + r.transform[:3, 3]
                    near_a, _ = surf_a.query(pb, distance_upper_bound=2 * tol)
                    near_seam, _ = tree_a.query(pb, distance_upper_bound=3 * tol)
                    away = ~np.isfinite(near_seam)
                    over = float(np.mean(near_a[away] < tol)) if away.any() else 1.0
                    count = int(round(count * max(0.0, 1.0 - over / MAX_PROBE_OVERLAP)))
                refined.append((count, int(o), r.transform))
            refined.sort(key=lambda x: (-x[0], x[1]))
            kept: list[np.ndarray] = []
            for _, _, T0 in refined:
                if len(kept) >= VERIFIED_PER_CURVE_PAIR:
                    break
                moved = eb @ T0[:3, :3].T + T0[:3, 3]
                if any(np.mean(np.linalg.norm(moved - q, axis=1)) < 3 * h for q in kept):
                    continue
                kept.append(moved)
                joins.append(_verified_join(da, db, a, b, ia, ib, fa, fb, T0, h, tol))
    joins.sort(key=lambda j: (not j.accepted, -j.score, j.curve_a, j.curve_b))
    return joins


def _verified_join(da: _MatchData, db: _MatchData, a: int, b: int, ia: int, ib: int,
                   fa: np.ndarray, fb: np.ndarray, T0: np.ndarray, h: float,
                   tol: float) -> Join:
    """Refine one motion with the surfaces, verify it, and describe it as a :class:`Join`."""
    from refit3d import align, seam

    ca, cb = da.curves[ia], db.curves[ib]
    ea, eb = da.edges[ia], db.edges[ib]
    T = seam.polish_join(da.points, da.normals, ea, db.points, db.normals, eb, T0, h=h)
    v = align.verify_join(da.points, da.normals, ea, db.points, db.normals, eb, T, h=h,
                          thresholds=VERIFY_THRESHOLDS)

    pairs, L, xi, m, n, seam_a, seam_b = _seam_lcs(ca, cb, ea, eb, fa, fb, T, tol)
    dev = seam.circle_deviation(ea[seam_a]) / h if len(seam_a) >= 4 else 0.0
    smooth = max(float(da.smooth[ia][seam_a].mean()) if len(seam_a) else 0.0,
                 float(db.smooth[ib][seam_b].mean()) if len(seam_b) else 0.0)
    accepted, reason = v.accepted, v.reason
    if accepted and dev < MIN_SEAM_DEVIATION_H:
        accepted = False
        reason = (f"ambiguous: the seam deviates only {dev:.2f}h from a circle "
                  "(a smooth stretch such as the rim slides along itself)")
    elif accepted and smooth > MAX_SMOOTH_SEAM:
        accepted = False
        reason = (f"ambiguous: {100 * smooth:.0f}% of the seam runs along smooth circular "
                  "stretches (a rim fits any other rim flipped over)")
    ev = dict(v.evidence)
    ev.update(seam_circle_deviation_h=float(dev), seam_smooth_fraction=smooth)
    return Join(a=a, b=b, curve_a=ia, curve_b=ib, transform=T,
                score=_score(xi, v.seam_length, v.rms, h), lcs_length=int(L),
                similarity=float(xi), m=int(m), n=int(n), pairs=pairs, rms=float(v.rms),
                seam_length=float(v.seam_length), accepted=bool(accepted), reason=reason,
                evidence=ev, seam=(seam_a.astype(np.int64), seam_b.astype(np.int64)))


def _feature_scale(features: Sequence[FragmentFeatures]) -> np.ndarray:
    from refit3d import match

    arrays = [np.column_stack([c.kappa, c.tau]) for f in features for c in f.curves]
    if not arrays:
        return np.ones(2)
    return np.asarray(match.feature_scale(arrays), dtype=np.float64)


def match_pair(fragment_a: Fragment, fragment_b: Fragment, params: Params) -> list[Join]:
    """Candidate joins between two fragments, best first (``refit3d match``).

    Returns
    -------
    list of Join
        Accepted joins first, each group by descending score; ``transform`` maps b into a.
    """
    fa, fb = fragment_features(fragment_a, params), fragment_features(fragment_b, params)
    for frag, f in ((fragment_a, fa), (fragment_b, fb)):
        if not f.curves:
            raise InputError(f"{frag.file}: no boundary contour long enough to match was found")
    scale = _feature_scale([fa, fb])
    return _match_curves(_match_data(fragment_a, fa), _match_data(fragment_b, fb), 0, 1,
                         scale, params)


# Worker-process state for the pairwise stage (sent once per worker, not once per task).
_SHARED: dict = {}


def _init_shared(data: list, keys: list, scale: np.ndarray, params: Params) -> None:
    _SHARED.update(data=data, keys=keys, scale=scale, params=params)


def _content_key(points: np.ndarray) -> tuple:
    """A key of a fragment that depends on its points only, not on their order or its name."""
    med = np.sort(points, axis=0)[len(points) // 2]
    return (len(points), *np.round(med, 9).tolist())


def _swap(j: Join) -> Join:
    """The same join seen from the other fragment."""
    return replace(j, a=j.b, b=j.a, curve_a=j.curve_b, curve_b=j.curve_a,
                   transform=np.linalg.inv(j.transform), pairs=j.pairs[:, ::-1].copy(),
                   m=j.n, n=j.m, seam=(j.seam[1], j.seam[0]))


def _pair_task(pair: tuple[int, int]) -> list[Join]:
    """Match one fragment pair, always in the order of their content keys.

    Matching is not symmetric (stations are sampled on one side, ICP moves the other), so
    the pair is matched in an order fixed by the fragments' own points: file names, file order
    and point order cannot change the result.
    """
    a, b = pair
    d, keys = _SHARED["data"], _SHARED["keys"]
    if keys[b] < keys[a]:
        joins = _match_curves(d[b], d[a], b, a, _SHARED["scale"], _SHARED["params"])
        return [_swap(j) for j in joins]
    return _match_curves(d[a], d[b], a, b, _SHARED["scale"], _SHARED["params"])


#: Two accepted joins claim the same stretch of a contour when they share this fraction of
#: the shorter claim's stations.
CLAIM_OVERLAP = 0.5
#: A claim is ambiguous when a rival claim on the same stretch, from another fragment, scores
#: at least this fraction of it.
AMBIGUITY_RATIO = 0.9


def _exclusive(cand: list[list[Join]], keys: list, names: list[str]) -> list[list[Join]]:
    """Each stretch of a contour mates with at most one other fragment.

    A fracture edge has one mate; a smooth stretch that several fragments fit about equally
    well (the vessel's rim, which every rim sherd continues when flipped over) is evidence of
    nothing. Accepted joins are taken by descending score; a join is rejected when a stretch
    of one of its contours is already claimed by a join with another fragment, and that
    claim is itself rejected as ambiguous when the rival scores at least
    ``AMBIGUITY_RATIO`` of it.
    """
    order = sorted(((g, k) for g, joins in enumerate(cand) for k, j in enumerate(joins)
                    if j.accepted),
                   key=lambda gk: (-cand[gk[0]][gk[1]].score, keys[cand[gk[0]][gk[1]].a],
                                   keys[cand[gk[0]][gk[1]].b]))
    claims: dict[tuple[int, int], list[tuple[set, int, tuple[int, int]]]] = {}
    verdict: dict[tuple[int, int], str] = {}
    for gk in order:
        j = cand[gk[0]][gk[1]]
        sides = ((j.a, j.curve_a, set(j.seam[0].tolist()), j.b),
                 (j.b, j.curve_b, set(j.seam[1].tolist()), j.a))
        for frag, ci, st, other in sides:
            for st2, other2, gk2 in claims.get((frag, ci), []):
                if other2 == other or not st or not st2:
                    continue
                if len(st & st2) >= CLAIM_OVERLAP * min(len(st), len(st2)):
                    rival = cand[gk2[0]][gk2[1]]
                    verdict[gk] = (f"that stretch of {names[frag]}'s contour already mates "
                                   f"with {names[other2]}")
                    if j.score >= AMBIGUITY_RATIO * rival.score and gk2 not in verdict:
                        verdict[gk2] = (f"ambiguous: {names[other]} fits the same stretch of "
                                        f"{names[frag]}'s contour almost as well (score "
                                        f"{j.score:.1f} vs {rival.score:.1f})")
                    break
            if gk in verdict:
                break
        if gk in verdict:
            continue
        for frag, ci, st, other in sides:
            claims.setdefault((frag, ci), []).append((st, other, gk))
    return [[replace(j, accepted=False, reason=verdict[(g, k)]) if (g, k) in verdict else j
             for k, j in enumerate(joins)] for g, joins in enumerate(cand)]


def _features_task(args: tuple[Fragment, Params]) -> FragmentFeatures:
    return fragment_features(*args)


def reassemble(fragments: Sequence[Fragment], *, params: Params = Params(),
               verbose: bool = False) -> Reassembly:
    """Reassemble fragments: the whole pipeline of DESIGN.md.

    Parameters
    ----------
    fragments : sequence of Fragment
        At least two; each in its own coordinate frame.
    params : Params
    verbose : bool
        Log the time of each stage to stderr.

    Returns
    -------
    Reassembly
        One pose per fragment (maps its coordinates into the assembled frame), the joins
        used and the candidates rejected with their reasons.

    Raises
    ------
    InputError
        Fewer than two fragments, duplicate names, or a fragment whose boundary cannot be
        found.
    """
    import sys

    from refit3d import assemble

    frags = list(fragments)
    if len(frags) < 2:
        raise InputError(f"reassemble needs at least two fragments, got {len(frags)}")
    names = [f.name for f in frags]
    if len(set(names)) != len(names):
        raise InputError("fragment names must be unique")
    timings: dict[str, float] = {}

    def lap(stage: str, t0: float) -> float:
        t = time.perf_counter()
        timings[stage] = round(t - t0, 3)
        if verbose:
            print(f"refit3d: {stage}: {t - t0:.2f} s", file=sys.stderr)
        return t

    t = time.perf_counter()
    feats = _pool_map(_features_task, [(f, params) for f in frags], jobs=params.jobs,
                      desc="boundaries and curves")
    t = lap("boundary, contour, curve", t)
    empty = [f.file for f, ft in zip(frags, feats, strict=True) if not ft.curves]
    if empty:
        raise InputError(f"{', '.join(empty)}: no boundary contour long enough to match was "
                         "found (a closed surface, or too few points?)")
    data = [_match_data(f, ft) for f, ft in zip(frags, feats, strict=True)]
    scale = _feature_scale(feats)
    pairs = [(a, b) for a in range(len(frags)) for b in range(a + 1, len(frags))]
    keys = [_content_key(f.points) for f in frags]
    workers = _workers(params.jobs, len(pairs))
    if workers == 1:
        _init_shared(data, keys, scale, params)
        cand = [_pair_task(p) for p in progress(pairs, desc="matching pairs", total=len(pairs))]
    else:
        with ProcessPoolExecutor(max_workers=workers, initializer=_init_shared,
                                 initargs=(data, keys, scale, params)) as ex:
            cand = list(progress(ex.map(_pair_task, pairs, chunksize=1),
                                 desc="matching pairs", total=len(pairs)))
    _SHARED.clear()
    t = lap("match, align, verify", t)

    cand = _exclusive(cand, keys, names)
    # The best accepted join of each fragment pair becomes an edge of the pose graph.
    best: list[Join] = []
    rejected: list[Join] = []
    for joins in cand:
        acc = [j for j in joins if j.accepted]
        if acc:
            best.append(acc[0])
        rejected += [j for j in joins if j is not (acc[0] if acc else None)]
    best.sort(key=lambda j: (-j.score, keys[j.a], keys[j.b]))
    edges = [(j.a, j.b, j.transform, j.score) for j in best]
    h = float(np.median([f.h for f in feats]))
    asm = assemble.assemble(len(frags), edges, clouds=[d.points for d in data], h=h)
    used = set(asm.used)
    reasons = dict(asm.rejected)
    joins = [j for e, j in enumerate(best) if e in used]
    for e, j in enumerate(best):
        if e not in used:
            why = reasons.get(e, "redundant")
            rejected.append(replace(j, accepted=False, reason=f"not used by the assembly: {why}"))
    rejected.sort(key=lambda j: (-j.score, j.a, j.b))
    t = lap("assemble", t)

    p = params.to_dict()
    p.update(h=[f.h for f in feats], h_median=h, feature_scale=scale.tolist(),
             min_curve_length_h=MIN_CURVE_LENGTH_H, pair_eps=PAIR_EPS,
             motions_per_curve_pair=MOTIONS_PER_CURVE_PAIR,
             verified_per_curve_pair=VERIFIED_PER_CURVE_PAIR, seam_tol_h=SEAM_TOL_H,
             min_seam_deviation_h=MIN_SEAM_DEVIATION_H, smooth_window_h=SMOOTH_WINDOW_H,
             smooth_dev_h=SMOOTH_DEV_H, max_smooth_seam=MAX_SMOOTH_SEAM)
    return Reassembly(names=names, files=[f.file for f in frags], poses=asm.poses,
                      placed=asm.placed, component=asm.component, joins=joins,
                      rejected=rejected, features=list(feats), params=p, timings=timings)
