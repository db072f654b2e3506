"""Placing a left-out fragment against an assembled component's free outline (paper 2.2).

A fragment whose seams with its neighbours are each short (a small piece, or one whose
outline meets several neighbours between triple junctions) finds none of them among its
pairwise candidates: each seam alone is outscored by chance alignments of longer stretches,
above all rim on rim, and the frames its few stations propose are tilted by the contour
turning at the junctions. Once its neighbours are assembled, the hole they leave is one
outline, and the fragment's outline runs along all of it. The component's *free outline*
(the edge stations of its fragments that no other fragment's edge covers) is then matched
as the edge of one virtual fragment: frame proposals (:func:`refit3d.seam.frame_motions`)
from every shaped (not smooth) station pair, ranked by how much of the fragment's shaped
outline lies along the free outline; the best distinct ones polished against the
component's surfaces (:func:`refit3d.seam.polish_sides`) and verified against the union of
its fragments (:func:`refit3d.align.verify_join`: one seam, no overlap with any of them,
jigsaw fill, continuity). A placement stands only when it scores as much as a join that
needs no corroboration and no distinct placement nearly as good remains: none scoring 90 %
of it, nor coming within the evidence any join needs (``MIN_SCORE``) of it.

The same search audits a fragment that one join holds in a component where it meets
nothing else (:func:`elsewhere`): placed against the rest of its component, does it fit
better away from where the join put it?
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from scipy.spatial import cKDTree

from refit3d import joins
from refit3d.align import Verification, apply_transform

__all__ = ["Outline", "Placement", "Target", "elsewhere", "free_outline", "outline_support",
           "parameters", "place", "place_left_out", "stands", "target"]

#: Proposals from every 3rd shaped station of the outline against every 2nd of the fragment
#: (stations are about h apart; the pairwise matching takes the same steps).
PROPOSAL_STEP_OUTLINE = 3
PROPOSAL_STEP_FRAGMENT = 2
#: Distinct proposals polished and verified per fragment and component.
PLACEMENTS_VERIFIED = 10
#: A placement stands at this score: as much as a pairwise join that needs no
#: corroboration (:data:`refit3d.pipeline.MIN_UNCORROBORATED_SCORE`).
MIN_PLACE_SCORE = 20.0
#: ... and when no distinct verified placement scores this fraction of it,
PLACE_AMBIGUITY = 0.9
#: ... nor comes within this much of it: the lead over the best distinct rival must itself be
#: as much evidence as any join needs (:data:`refit3d.joins.MIN_SCORE`; the scores add up
#: evidence along the seam, so a lead is a difference). Of the 5 false joins placed against
#: free outlines in the replays of the 56 held-out plane-cut runs (``python -m benchmarks
#: heldout --fracture straight``), 3 led their rivals by 6.3-9.2 (scores 20.8-29.1, rivals
#: 15-103 h away). The true placements of those replays and of 31 generator vessels led by
#: 10.3 or more but for one, 22.0 against a rival 63 h away at 17.6 (the generator's bowl,
#: 12 pieces at 0.2 %, seed 0; BENCHMARKS.md, thirty-first session's design measurements).
PLACE_MARGIN = joins.MIN_SCORE
#: Moved stations per kd-tree query of :func:`outline_support` (bounds its memory).
SUPPORT_CHUNK = 200_000


@dataclass(frozen=True, eq=False)
class Outline:
    """A component's free outline, in the component's frame.

    Attributes
    ----------
    stations : ndarray of shape (M, 3)
        Edge stations of the members that lie farther than the seam tolerance from every
        other member's edge stations.
    frames : ndarray of shape (M, 3, 3)
        Their Darboux frames (rows t, w, n; :func:`refit3d.seam.station_frames`), rotated.
    shaped : ndarray of shape (M,), bool
        Not on a smooth circular stretch (:func:`refit3d.seam.smooth_stations`).
    off_rim : ndarray of shape (M,), bool
        Not on the vessel's rim (:func:`refit3d.joins.with_rims`).
    owner : ndarray of shape (M,), int64
        The member each station belongs to.
    points, normals : ndarray of shape (N, 3)
        The members' check points and unit normals (:class:`refit3d.joins.MatchData`).
    check_scale : float
        The largest of the members' ``check_scale``.
    step : float
        Median distance between consecutive edge stations of the members' curves,
        coordinate units.
    crowding : float
        The mean of the members' ``crowding`` (:func:`refit3d.joins.seam_crowding`).
    """

    stations: np.ndarray
    frames: np.ndarray
    shaped: np.ndarray
    off_rim: np.ndarray
    owner: np.ndarray
    points: np.ndarray
    normals: np.ndarray
    check_scale: float = 1.0
    step: float = 1.0
    crowding: float = 1.0


@dataclass(frozen=True, eq=False)
class Target:
    """An outline prepared for placing fragments against it (:func:`target`): its seam
    side (:func:`refit3d.seam.seam_side`) and kd-trees, built once for every fragment."""

    outline: Outline
    side: object
    tree: cKDTree
    shaped_tree: cKDTree | None


@dataclass(frozen=True, eq=False)
class Placement:
    """The best placement of a fragment against an outline.

    Attributes
    ----------
    transform : ndarray of shape (4, 4)
        Maps the fragment's coordinates into the component's frame.
    score : float
        :func:`refit3d.joins.verified_score` of its verification.
    verification : Verification
        Of the fragment against the union of the members (:func:`refit3d.align.verify_join`).
    runner_up : float
        Score of the best placement distinct from it that also counts (verified, with a
        seam that cannot slide: :func:`place`); 0 when none.
    evidence : dict
        The measures of its seam's slide tests (:func:`_slides`), under the keys of a
        pairwise join's evidence.
    """

    transform: np.ndarray
    score: float
    verification: Verification
    runner_up: float
    evidence: dict = field(default_factory=dict)


def parameters() -> dict:
    """The constants of placement, ``{name: value}``, for the report's parameters."""
    return {"place_min_score": MIN_PLACE_SCORE, "place_ambiguity": PLACE_AMBIGUITY,
            "place_margin": PLACE_MARGIN,
            "place_verified": PLACEMENTS_VERIFIED,
            "place_proposal_steps": [PROPOSAL_STEP_OUTLINE, PROPOSAL_STEP_FRAGMENT]}


def _on_rim(d) -> list[np.ndarray]:
    """Per curve of `d` (:class:`refit3d.joins.MatchData`), its stations on the vessel's
    rim (:func:`refit3d.joins.with_rims`; none when unknown), ``(M,)`` bool."""
    if not d.rim:
        return [np.zeros(len(s), dtype=bool) for s in d.smooth]
    return [np.asarray(r, dtype=bool) for r in d.rim]


def free_outline(poses: np.ndarray, members: Sequence[int], data: Sequence, *,
                 tol: float) -> Outline:
    """The free outline of a component: its members' edge stations that no other member's
    edge covers.

    Parameters
    ----------
    poses : ndarray of shape (F, 4, 4)
        Fragment -> component frame.
    members : sequence of int
        The component's fragments; their stations are stacked in this order (callers pass
        them in content-key order, so that the outline does not depend on file order).
    data : sequence of MatchData
        Per fragment (:func:`refit3d.joins.match_data`, :func:`refit3d.joins.with_rims`).
    tol : float
        A station is covered when another member's edge station lies within `tol`
        (coordinate units; the seam tolerance).

    Returns
    -------
    Outline
        In the component's frame.
    """
    st, fr, sm, rim, own, pts, nrm = [], [], [], [], [], [], []
    for i in members:
        R = poses[i][:3, :3]
        for e, f, s, r in zip(data[i].edges, data[i].frames, data[i].smooth, _on_rim(data[i]),
                              strict=True):
            st.append(apply_transform(poses[i], e))
            fr.append(f @ R.T)
            sm.append(np.asarray(s, dtype=bool))
            rim.append(r)
            own.append(np.full(len(e), i, dtype=np.int64))
        pts.append(apply_transform(poses[i], data[i].points))
        nrm.append(data[i].normals @ R.T)
    stations, owner = np.vstack(st), np.concatenate(own)
    steps = np.concatenate([np.linalg.norm(np.diff(e, axis=0), axis=1)
                            for i in members for e in data[i].edges])
    free = np.ones(len(stations), dtype=bool)
    for i in members:
        mine = owner == i
        if mine.all():
            continue
        d, _ = cKDTree(stations[mine]).query(stations[~mine], distance_upper_bound=tol)
        free[np.flatnonzero(~mine)[np.isfinite(d)]] = False
    return Outline(stations=stations[free], frames=np.concatenate(fr)[free],
                   shaped=~np.concatenate(sm)[free], off_rim=~np.concatenate(rim)[free],
                   owner=owner[free],
                   points=np.vstack(pts), normals=np.vstack(nrm),
                   check_scale=max(float(data[i].check_scale) for i in members),
                   crowding=float(np.mean([data[i].crowding for i in members])),
                   step=float(np.median(steps)) if len(steps) else 1.0)


def outline_support(motions: np.ndarray, stations: np.ndarray, tree: cKDTree,
                    h: float) -> np.ndarray:
    """How much of a fragment's outline runs along a component's under each motion.

    Parameters
    ----------
    motions : ndarray of shape (K, 4, 4)
        Fragment -> component frame.
    stations : ndarray of shape (M, 3)
        The fragment's stations that count, in its own frame.
    tree : cKDTree
        On the outline stations that count, in the component's frame.
    h : float
        Point spacing, coordinate units: the kernel's width.

    Returns
    -------
    ndarray of shape (K,)
        ``sum_k exp(-(d_k / h)^2)``, ``d_k`` the distance of moved station ``k`` to the
        outline (cut at 3 h). Computed ``SUPPORT_CHUNK`` points at a time.
    """
    out = np.zeros(len(motions))
    step = max(1, SUPPORT_CHUNK // max(1, len(stations)))
    for lo in range(0, len(motions), step):
        m = motions[lo:lo + step]
        moved = np.einsum("kij,mj->kmi", m[:, :3, :3], stations) + m[:, None, :3, 3]
        d, _ = tree.query(moved.reshape(-1, 3), distance_upper_bound=3.0 * h)
        w = np.exp(-(np.where(np.isfinite(d), d, np.inf) / h) ** 2)
        out[lo:lo + step] = w.reshape(len(m), -1).sum(axis=1)
    return out


def target(outline: Outline, *, h: float) -> Target:
    """`outline` prepared for :func:`place` (its seam side and trees); `h` is the spacing,
    coordinate units."""
    from refit3d import seam

    shaped = outline.stations[outline.shaped]
    return Target(outline=outline,
                  side=seam.seam_side(outline.points, outline.normals, outline.stations, h=h),
                  tree=cKDTree(outline.points),
                  shaped_tree=cKDTree(shaped) if len(shaped) else None)


def place(tgt: Target, db, *, h: float, separation: float) -> Placement | None:
    """The best verified placement of a fragment against a component's free outline.

    Proposals: every ``PROPOSAL_STEP_OUTLINE``-th shaped free station against every
    ``PROPOSAL_STEP_FRAGMENT``-th shaped station of the fragment (two motions each,
    :func:`refit3d.seam.frame_motions`), ranked by :func:`outline_support` of the
    fragment's shaped stations along the outline's shaped stations (smooth stretches, the
    rim above all, fit any other smooth stretch and do not count). The
    ``PLACEMENTS_VERIFIED`` best that differ by more than `separation` are polished
    (:func:`refit3d.seam.polish_sides`, the whole outline against all the fragment's
    edges) and verified (:func:`refit3d.align.verify_join` with
    :data:`refit3d.joins.VERIFY_THRESHOLDS`); a verified one counts only if at least
    ``MIN_SHAPED_SEAM_H`` spacings of its seam lie off smooth stretches and off the rim on
    both sides (:func:`_locking_seam`: a seam that cannot slide along itself) and its seam
    is no cross-section of its surfaces (:func:`_section`).

    Parameters
    ----------
    tgt : Target
        The component's outline (:func:`target`).
    db : MatchData or _Group
        The fragment (:class:`refit3d.joins.MatchData`), or a component seen as one
        (its free outline as a single curve), in its own frame.
    h : float
        Point spacing, coordinate units.
    separation : float
        Two placements are the same when they move the fragment's edge stations by less
        than this on average (coordinate units).

    Returns
    -------
    Placement or None
        The best that counts, with the best distinct one that also counts as runner-up;
        None when none counts.
    """
    from refit3d import seam

    outline = tgt.outline
    if tgt.shaped_tree is None or len(outline.stations) < 3:
        return None
    eb = np.vstack(db.edges)
    fb = np.concatenate(db.frames)
    shaped_b = ~np.concatenate([np.asarray(s, dtype=bool) for s in db.smooth])
    locking_b = shaped_b & ~np.concatenate(_on_rim(db))
    ia = np.flatnonzero(outline.shaped)[::PROPOSAL_STEP_OUTLINE]
    jb = np.flatnonzero(shaped_b)[::PROPOSAL_STEP_FRAGMENT]
    if not len(ia) or not len(jb) or not locking_b.any():
        return None
    pairs = np.stack(np.meshgrid(ia, jb, indexing="ij"), axis=-1).reshape(-1, 2)
    motions = seam.frame_motions(outline.frames, outline.stations, fb, eb, pairs)
    support = outline_support(motions, eb[shaped_b], tgt.shaped_tree, h)
    order = np.lexsort((np.arange(len(motions)), -support))
    top = seam.distinct_motions(motions, order, eb, min_separation=separation,
                                top=PLACEMENTS_VERIFIED)
    side_b = seam.seam_side(db.points, db.normals, eb, h=h)
    trees = (tgt.tree, cKDTree(db.points))
    locking = cKDTree(eb[locking_b])
    need = joins.MIN_SHAPED_SEAM_H * h / min(outline.step, h)
    found = []
    for k in top:
        T = seam.polish_sides(tgt.side, side_b, motions[k], h=h, iterations=joins.POLISH_STEPS)
        v = _verify(outline, db, eb, T, h, trees)
        if not v.accepted or _locking_seam(outline, locking, T, h) < need:
            continue
        on_a, on_b, _ = joins.seam_stations(outline.stations, eb, T, joins.SEAM_TOL_H * h)
        score = joins.verified_score(v, h)
        if _section(outline, db, eb, fb, on_a, on_b, h):
            continue
        slides, ev = _slides(tgt, side_b, db, eb, on_a, on_b, T, h, score)
        if not slides:
            found.append((score, T, v, ev))
    if not found:
        return None
    found.sort(key=lambda f: -f[0])
    best = found[0]
    rivals = [s for s, T, _, _ in found[1:] if _edge_motion(T, best[1], eb) > separation]
    return Placement(transform=best[1], score=float(best[0]), verification=best[2],
                     runner_up=float(max(rivals, default=0.0)), evidence=best[3])


def _edge_motion(T1: np.ndarray, T2: np.ndarray, edge: np.ndarray) -> float:
    """How far apart two poses ``(4, 4)`` put a fragment's edge stations `edge` ``(M, 3)``:
    their mean distance, coordinate units."""
    return float(np.mean(np.linalg.norm(apply_transform(T1, edge) - apply_transform(T2, edge),
                                        axis=1)))


def _locking_seam(outline: Outline, locking_b: cKDTree, T: np.ndarray, h: float) -> int:
    """How many of the outline's shaped stations off the rim the fragment's (`locking_b`,
    a tree on them), moved by `T`, pass within the seam tolerance of: the part of the seam
    that cannot slide along itself."""
    inv = np.linalg.inv(T)
    d, _ = locking_b.query(apply_transform(inv, outline.stations[outline.shaped & outline.off_rim]),
                          distance_upper_bound=joins.SEAM_TOL_H * h)
    return int(np.isfinite(d).sum())


def _section(outline: Outline, db, eb: np.ndarray, fb: np.ndarray, on_a: np.ndarray,
             on_b: np.ndarray, h: float) -> bool:
    """Whether the seam of a placement is a cross-section of the surfaces on both its sides
    (:func:`refit3d.joins.section_seam`): the outline's stations `on_a` within the seam
    tolerance of the fragment's edge stations `eb` (frames `fb`) as placed, and those
    stations of the fragment, `on_b` (:func:`refit3d.joins.seam_stations`)."""
    return joins.section_seam([(outline.points, outline.normals, outline.stations[on_a],
                                outline.frames[on_a, 0]),
                               (db.points, db.normals, eb[on_b], fb[on_b, 0])], h=h)[0]


def _slides(tgt: Target, side_b, db, eb: np.ndarray, on_a: np.ndarray, on_b: np.ndarray,
            T: np.ndarray, h: float, score: float) -> tuple[bool, dict]:
    """Whether a placement's seam may slide along itself, by the pairwise joins' rule
    (:func:`refit3d.joins._ambiguity`): its outline stations `on_a` deviate from a circle
    by less than ``MIN_SEAM_DEVIATION_H`` h (:func:`refit3d.joins.seam_deviation`) and,
    slid ``SLIDE_H`` spacings along it, neither do the surfaces beside it depart nor (from
    ``MIN_LOCKED_SCORE``) does the polish pull it back (:func:`refit3d.joins.slide_test`).
    `side_b`, `db` and `eb` are the fragment's seam side, match data and edge stations,
    `on_b` those on the seam, `T` the placement. Returns the verdict and its measures
    (evidence keys as a pairwise join's).

    A plane cut across a smooth surface leaves a seam of little shape (with points drawn
    at random its edge stations wobble about half a spacing about a line or an ellipse),
    and a fragment's straight or gently curved edge then fits a free outline in more than
    one place. In replays of the held-out plane cuts that had false joins (``python -m
    benchmarks heldout --fracture straight``, 8 runs), a wrong placement of the flask (12
    pieces at 0.1 %, seed 1: 0.41 D off, score 20.1 without a rival) deviated 0.43 h and,
    slid, came back -0.21 and departed 1.45 times its scatter; the true ones deviated
    1.1-1.4 h (BENCHMARKS.md, thirty-third session's design measurements).
    """
    o = tgt.outline
    dev = joins.seam_deviation(o.stations[on_a], h)
    ev: dict = {"seam_circle_deviation_h": dev}
    if dev >= joins.MIN_SEAM_DEVIATION_H:
        return False, ev
    if len(on_a) < 3 or len(on_b) < 3:
        return True, ev
    held, _, _ = joins.slide_test((tgt.side, side_b), T, o, o.stations[on_a], db, eb[on_b], h,
                                  score, ev)
    return not held, ev


def _verify(outline: Outline, db, eb: np.ndarray, T: np.ndarray, h: float,
            trees: tuple) -> Verification:
    from refit3d import align, joins

    scale, crowding = joins.fill_terms(outline, db)
    return align.verify_join(outline.points, outline.normals, outline.stations, db.points,
                             db.normals, eb, T, h=h, thresholds=joins.VERIFY_THRESHOLDS,
                             trees=trees, fill_scale=scale, fill_crowding=crowding)


def stands(p: Placement | None) -> bool:
    """Whether placement `p` (:func:`place`) is strong and unambiguous enough to place the
    fragment: a score of at least ``MIN_PLACE_SCORE`` (as much as a pairwise join that
    needs no corroboration), its runner-up under ``PLACE_AMBIGUITY`` of it and at least
    ``PLACE_MARGIN`` under it. False for None."""
    return p is not None and p.score >= MIN_PLACE_SCORE and \
        p.runner_up < PLACE_AMBIGUITY * p.score and p.score - p.runner_up >= PLACE_MARGIN


def elsewhere(poses: np.ndarray, members: Sequence[int], x: int, data: Sequence, *,
              h: float) -> Placement | None:
    """A placement of fragment `x` against the rest of its component that stands
    (:func:`stands`) away from where the component put it, or None.

    `x` is placed (:func:`place`) against the free outline of `members` (the component's
    other fragments, at least two, largest content key first as :func:`place_left_out`
    takes them) as if it had been left out; the placement counts when it moves `x`'s edge
    stations by more than ``MOTION_SEPARATION_H`` h on average
    (:data:`refit3d.joins.MOTION_SEPARATION_H`, the distinct-placement test of
    :func:`place`) from where ``poses[x]`` puts them.

    Parameters
    ----------
    poses : ndarray of shape (F, 4, 4)
        Fragment -> component frame; ``poses[x]`` is where the component put `x`.
    members : sequence of int
        The fragments `x` is placed against.
    x : int
        The fragment to place.
    data : sequence of MatchData
        Per fragment (:func:`refit3d.joins.match_data`, :func:`refit3d.joins.with_rims`).
    h : float
        Typical point spacing, coordinate units.

    Returns
    -------
    Placement or None
        Its transform maps `x`'s frame into the component's.
    """
    tol, sep = _tolerances(h)
    p = place(target(free_outline(poses, members, data, tol=tol), h=h), data[x], h=h,
              separation=sep)
    if not stands(p) or _edge_motion(p.transform, poses[x], np.vstack(data[x].edges)) <= sep:
        return None
    return p


def _tolerances(h: float) -> tuple[float, float]:
    """The seam tolerance (a station is covered by another's edge within it) and the
    separation of two distinct placements, coordinate units, at spacing `h`."""
    return joins.SEAM_TOL_H * h, joins.MOTION_SEPARATION_H * h


@dataclass(frozen=True, eq=False)
class _Group:
    """An assembled component seen as one fragment to place: its free outline as a single
    curve, in its own frame (the fields of :class:`refit3d.joins.MatchData` that
    :func:`place` reads)."""

    edges: list
    frames: list
    smooth: list
    rim: list
    points: np.ndarray
    normals: np.ndarray
    check_scale: float
    crowding: float


def _group(outline: Outline) -> _Group:
    return _Group(edges=[outline.stations], frames=[outline.frames], smooth=[~outline.shaped],
                  rim=[~outline.off_rim], points=outline.points,
                  normals=outline.normals, check_scale=outline.check_scale,
                  crowding=outline.crowding)


def place_left_out(poses: np.ndarray, placed: np.ndarray, component: np.ndarray,
                   data: Sequence, keys: Sequence, *, h: float
                   ) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                              list[tuple[list[int], list[int], Placement]]]:
    """Place what an assembly left apart against its components, one placement at a time.

    Every component (a fragment left out is one of its own) is placed (:func:`place`)
    against every larger component of at least two fragments (of equal size: against the
    one with the larger content key of its largest fragment), a component of several
    fragments as one fragment whose outline is its free outline. The placement that
    stands (:func:`stands`) with the highest score is taken (ties: the order of the
    components by content key), the two components become one, and the search repeats
    until no placement stands.

    Parameters
    ----------
    poses : ndarray of shape (F, 4, 4)
        Fragment -> component frame (:class:`refit3d.assemble.Assembly`).
    placed : ndarray of shape (F,), bool
    component : ndarray of shape (F,), int64
    data : sequence of MatchData
        Per fragment, in the frame `poses` start from (:func:`refit3d.joins.match_data`).
    keys : sequence
        Per fragment, its content key (:func:`refit3d.joins.content_key`): orders and
        breaks ties.
    h : float
        Typical point spacing, coordinate units.

    Returns
    -------
    poses, placed, component
        Updated copies; components numbered 0, 1, ... by their lowest fragment index.
    placements : list of (list of int, list of int, Placement)
        Per placement taken, in order: the fragments it moved, those of the component
        they were placed against, and the placement (its transform maps the moved
        component's frame into the other's).
    """
    poses = np.array(poses, dtype=np.float64, copy=True)
    placed = np.array(placed, dtype=bool, copy=True)
    component = np.array(component, dtype=np.int64, copy=True)
    component[~placed] = component.max(initial=-1) + 1 + np.arange(int((~placed).sum()))
    tol, sep = _tolerances(h)
    cache: dict[tuple, Placement | None] = {}
    outlines: dict[tuple, Outline] = {}
    targets: dict[tuple, Target] = {}
    done: list[tuple[list[int], list[int], Placement]] = []

    def outline_of(members: tuple) -> Outline:
        if members not in outlines:
            outlines[members] = free_outline(poses, members, data, tol=tol)
        return outlines[members]

    def target_of(members: tuple) -> Target:
        if members not in targets:
            targets[members] = target(outline_of(members), h=h)
        return targets[members]

    while True:
        # each component's fragments in content-key order, largest first
        groups = [tuple(sorted(np.flatnonzero(component == c).tolist(), key=keys.__getitem__,
                               reverse=True)) for c in np.unique(component)]
        rank = {g: (len(g), max(keys[i] for i in g)) for g in groups}
        groups.sort(key=rank.__getitem__, reverse=True)
        best = None
        for x, dest in enumerate(groups):
            if len(dest) < 2:
                break
            for mover in groups[x + 1:]:
                if (dest, mover) not in cache:
                    db = data[mover[0]] if len(mover) == 1 else _group(outline_of(mover))
                    cache[(dest, mover)] = place(target_of(dest), db, h=h, separation=sep)
                p = cache[(dest, mover)]
                if stands(p) and (best is None or p.score > best[2].score):
                    best = (dest, mover, p)
        if best is None:
            # components numbered 0, 1, ... by their lowest fragment index again
            first = {int(c): i for i, c in reversed(list(enumerate(component)))}
            label = {c: k for k, c in enumerate(sorted(first, key=first.__getitem__))}
            return poses, placed, np.array([label[int(c)] for c in component]), done
        dest, mover, p = best
        for i in mover:
            # a fragment left out has the identity pose: the transform maps its own frame
            poses[i] = p.transform if len(mover) == 1 else p.transform @ poses[i]
            component[i] = component[dest[0]]
            placed[i] = True
        done.append((list(mover), list(dest), p))
