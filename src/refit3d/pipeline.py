"""Orchestration: boundary -> contour -> curve -> match -> align -> assemble (DESIGN.md).

This is the one place that chains the stages; every stage is a module of pure functions.
"""

from __future__ import annotations

import itertools
import os
import time
from collections.abc import Callable, Sequence
from concurrent.futures import ProcessPoolExecutor
from dataclasses import asdict, dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from refit3d._validate import as_points
from refit3d.colors import palette
from refit3d.errors import InputError
from refit3d.io import Fragment
from refit3d.joins import (
    MIN_SCORE,
    POLISH_ITERATIONS,
    POLISH_SETTLED_H,
    Join,
    candidate_joins,
    content_key,
    exclusive,
    feature_scale,
    match_data,
    polish_assembly,
    rim_seam,
    swap,
    with_rims,
    with_set_crowding,
)
from refit3d.joins import parameters as join_parameters
from refit3d.neighbors import OUTLIER_PART, OUTLIER_RATIO, outlier_mask
from refit3d.place import elsewhere, place_left_out
from refit3d.place import parameters as place_parameters
from refit3d.progress import progress

if TYPE_CHECKING:
    from refit3d.assemble import Assembly, Clouds
    from refit3d.curve import Curve

__all__ = [
    "FragmentFeatures",
    "Join",
    "Params",
    "Reassembly",
    "assemble_candidates",
    "assembly",
    "boundary_cloud",
    "centred",
    "coarse_scan_warning",
    "fragment_contours",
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

    @property
    def outline_h(self) -> float:
        """Length of the longest fitted curve in spacings h (0 without a curve)."""
        return max((float(c.length) for c in self.curves), default=0.0) / self.h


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
    warnings : list of str
        What the user should know about the input (:func:`coarse_scan_warning`).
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
    warnings: list = field(default_factory=list)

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
            "warnings": list(self.warnings),
        }


# ---------------------------------------------------------------------------- orchestration

#: Curves shorter than this many spacings h are too short to match (noise-sized loops).
MIN_CURVE_LENGTH_H = 15.0


def _workers(jobs: int, n_tasks: int) -> int:
    n = (os.cpu_count() or 1) if jobs <= 0 else jobs
    return max(1, min(n, n_tasks))


def _one_thread_worker(initializer: Callable | None, initargs: tuple) -> None:
    """A worker process's start: one thread for BLAS and OpenMP (:mod:`threadpoolctl`) and
    for numba's parallel loops, then `initializer(*initargs)`.

    The workers already fill the cores; a BLAS that also starts a thread per core in each
    of them oversubscribes the machine. On the 12-piece, 100,000-point vase of ``python -m
    benchmarks speed`` (2 cores) matching took 35.5 s with 2 workers against 43.5 s with one
    process; with one thread per worker, 25.2 s (BENCHMARKS.md, thirty-third session).
    """
    import numba
    from threadpoolctl import threadpool_limits

    numba.set_num_threads(1)  # first: it loads numba's threading layer (OpenMP) ...
    threadpool_limits(limits=1)  # ... which this then limits too
    if initializer is not None:
        initializer(*initargs)


def _pool_map(fn: Callable, items: Sequence, *, jobs: int, desc: str,
              initializer: Callable | None = None, initargs: tuple = ()) -> list:
    """``[fn(x) for x in items]``, in worker processes when ``jobs != 1``; order kept.

    `initializer(*initargs)` runs once per worker (or once here, when serial): it hands the
    workers data that every task needs without sending it with every task. Each worker
    runs its BLAS and numba loops on one thread (:func:`_one_thread_worker`).
    """
    workers = _workers(jobs, len(items))
    if workers == 1:
        if initializer is not None:
            initializer(*initargs)
        return [fn(x) for x in progress(items, desc=desc, total=len(items))]
    with ProcessPoolExecutor(max_workers=workers, initializer=_one_thread_worker,
                             initargs=(initializer, initargs)) as ex:
        return list(progress(ex.map(fn, items, chunksize=1), desc=desc, total=len(items)))


def surface_fragment(fragment: Fragment) -> tuple[Fragment, np.ndarray]:
    """The fragment without the points that float off its surface (scan debris).

    Every stage works on these points (:func:`refit3d.neighbors.outlier_mask`); poses apply
    to the fragment's points as read, and outputs keep every point.

    Returns
    -------
    fragment : Fragment
        The same fragment (the same object when nothing is dropped) with the points on its
        surface, their normals, and no faces.
    kept : ndarray of shape (M,), int64
        Indices of those points into ``fragment.points``.

    Raises
    ------
    InputError
        Points that are not an (N, 3) array of finite numbers; the message names the file.
    """
    try:
        keep = outlier_mask(as_points(fragment.points, name="points"))
    except InputError as exc:
        raise InputError(f"{fragment.file}: {exc}") from None
    kept = np.flatnonzero(keep).astype(np.int64)
    if keep.all():
        return fragment, kept
    normals = None if fragment.normals is None else fragment.normals[keep]
    return replace(fragment, points=fragment.points[keep], normals=normals, faces=None), kept


def fragment_face(fragment: Fragment, *, side: str = "outer") -> tuple[Fragment, str, float]:
    """One face of a closed scan of a thick sherd, as a fragment the pipeline can match.

    The points off the surface are dropped first (:func:`surface_fragment`), then the
    outer (or inner) face is found (:func:`refit3d.faces.sherd_face`). A scan that is one
    open sheet already comes back with all its surface points.

    Returns
    -------
    face : Fragment
        The same name and file, the face's points (and normals), in file order; no faces.
    how : str
        ``"outer"``, ``"inner"`` or ``"sheet"``, and the cue that told the sides apart
        (``"outer (axis)"``).
    margin : float
        :attr:`refit3d.faces.Face.margin`.

    Raises
    ------
    InputError
        Bad points, or no face found; the message names the file.
    """
    from refit3d.faces import sherd_face

    surface, kept = surface_fragment(fragment)
    try:
        face = sherd_face(surface.points, side=side)
    except InputError as exc:
        raise InputError(f"{fragment.file}: {exc}") from None
    idx = kept[face.indices]
    normals = None if fragment.normals is None else fragment.normals[idx]
    how = face.side if not face.cue else f"{face.side} ({face.cue})"
    return (replace(fragment, points=fragment.points[idx], normals=normals, faces=None), how,
            face.margin)


# --------------------------------------------------------------- the fragments' own frames

def centred(fragment: Fragment) -> tuple[Fragment, np.ndarray]:
    """The fragment moved so that the median of its points is the origin, and that median.

    Scans come in the scanner's coordinates, often far from the origin. The pose updates
    of the method (the Gauss-Newton steps of :func:`refit3d.seam.polish_sides`,
    :func:`refit3d.joins.polish_assembly`, :func:`refit3d.align.icp`) linearise a rotation
    about the origin of a frame (a fragment's, or the assembled frame, which is one
    fragment's), so a fragment far from it turns each small rotation into a large
    translation and the steps stop converging: a 4-piece bowl with each piece moved about
    12 diameters off the origin gave no join at all. The stages run on centred fragments;
    :func:`reassemble` and :func:`match_pair` give their results back in the fragments'
    own frames (:func:`_in_scan_frames`). The median of each coordinate does not depend on
    the order of the points.

    Parameters
    ----------
    fragment : Fragment

    Returns
    -------
    fragment : Fragment
        The same fragment with ``points - centre`` (normals and faces unchanged).
    centre : ndarray of shape (3,), float64
        The median of the points, per coordinate, in the fragment's own frame.
    """
    centre = np.median(fragment.points, axis=0)
    return replace(fragment, points=fragment.points - centre), centre


def _translation(offset: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = offset
    return T


def _join_in_scan_frames(j: Join, centres: Sequence[np.ndarray]) -> Join:
    """Join `j` found between centred fragments (:func:`centred`), its transform mapping
    b's own coordinates into a's."""
    return replace(j, transform=_translation(centres[j.a]) @ j.transform
                   @ _translation(-centres[j.b]))


def _curve_moved(curve: Curve, offset: np.ndarray) -> Curve:
    """A :class:`refit3d.curve.Curve` moved by `offset` (its stations and its spline)."""
    spline = curve.spline
    if spline is not None:
        spline = replace(spline, c=spline.c + offset)
    return replace(curve, points=curve.points + offset, spline=spline)


def _in_scan_frames(poses: np.ndarray, placed: np.ndarray, component: np.ndarray,
                    joins: list[Join], rejected: list[Join], feats: list,
                    centres: Sequence[np.ndarray], keys: list) -> tuple:
    """Poses, joins and features of a run on centred fragments (:func:`centred`), in the
    fragments' own frames.

    The assembled frame of a component is the own frame of its fragment with the largest
    content key (:func:`refit3d.joins.content_key`: the most points), whose pose is then
    the identity; unplaced fragments keep the identity.
    """
    out = np.array(poses, dtype=np.float64, copy=True)
    for c in np.unique(component[placed]):
        members = np.flatnonzero(placed & (component == c))
        ref = max(members, key=keys.__getitem__)
        base = _translation(centres[ref]) @ np.linalg.inv(poses[ref])
        for i in members:
            out[i] = base @ poses[i] @ _translation(-centres[i])
        out[ref] = np.eye(4)
    feats = [replace(f, curves=[_curve_moved(c, centres[i]) for c in f.curves])
             for i, f in enumerate(feats)]
    return (out, [_join_in_scan_frames(j, centres) for j in joins],
            [_join_in_scan_frames(j, centres) for j in rejected], feats)


def fragment_contours(fragment: Fragment, params: Params) -> tuple:
    """Boundary points and ordered contour loops of one fragment (paper 2.1.1, 2.1.2).

    Parameters
    ----------
    fragment : Fragment
    params : Params
        ``k`` and ``sigma`` of the boundary test; ``None`` takes the data-derived defaults.

    Returns
    -------
    boundary : refit3d.boundary.BoundaryResult
        The boundary mask, the normals and the spacing ``h``.
    loops : list of refit3d.contour.Contour
        Every loop found, longest first.

    Raises
    ------
    InputError
        Points the boundary test cannot use; the message names the fragment's file.
    """
    from refit3d import boundary, contour

    kw = {k: v for k, v in (("k", params.k), ("sigma", params.sigma)) if v is not None}
    try:
        br = boundary.detect_boundary(fragment.points, **kw)
    except InputError as exc:
        raise InputError(f"{fragment.file}: {exc}") from None
    bidx = np.flatnonzero(br.mask).astype(np.int64)
    loops = contour.order_contours(fragment.points, bidx, h=br.h) if len(bidx) else []
    return br, loops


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
        Curves shorter than ``MIN_CURVE_LENGTH_H * h`` are dropped (with their contours),
        as are contours too short for that and those too sparse for a stable fit
        (:data:`refit3d.curve.MAX_LENGTH_RATIO`).
    """
    from refit3d import curve

    br, loops = fragment_contours(fragment, params)
    pts = fragment.points
    contours, curves = [], []
    for c in loops:
        # a fit is at most MAX_LENGTH_RATIO times its polyline: too short ones are not fitted
        if (len(c.indices) < 8
                or curve.MAX_LENGTH_RATIO * c.length(pts) < MIN_CURVE_LENGTH_H * br.h):
            continue
        try:
            cv = curve.fit_curve(pts[c.indices], closed=c.closed, h=br.h)
        except InputError:
            continue  # too few (distinct) points for a stable fit (curve.MAX_LENGTH_RATIO)
        if cv.length < MIN_CURVE_LENGTH_H * br.h:
            continue
        contours.append(c)
        curves.append(cv)
    return FragmentFeatures(name=fragment.name, h=float(br.h), normals=br.normals,
                            boundary_indices=np.flatnonzero(br.mask).astype(np.int64),
                            contours=contours, curves=curves)


def boundary_cloud(fragment: Fragment, boundary_indices: np.ndarray,
                   loops: Sequence) -> tuple[np.ndarray, np.ndarray]:
    """Boundary points of a fragment coloured by contour loop (grey: on no loop).

    Returns
    -------
    points : ndarray of shape (B, 3)
    colors : ndarray of shape (B, 3), uint8
    """
    col = np.full((len(fragment.points), 3), 160, dtype=np.uint8)
    pal = palette(max(1, len(loops)))
    for i, c in enumerate(loops):
        col[c.indices] = pal[i]
    return fragment.points[boundary_indices], col[boundary_indices]


def match_pair(fragment_a: Fragment, fragment_b: Fragment, params: Params) -> list[Join]:
    """Candidate joins between two fragments, best first (``refit3d match``).

    Returns
    -------
    list of Join
        Accepted joins first, each group by descending score; ``transform`` maps b into a.
    """
    (fragment_a, ca), (fragment_b, cb) = (centred(surface_fragment(f)[0])
                                          for f in (fragment_a, fragment_b))
    fa, fb = fragment_features(fragment_a, params), fragment_features(fragment_b, params)
    for frag, f in ((fragment_a, fa), (fragment_b, fb)):
        if not f.curves:
            raise InputError(f"{frag.file}: no boundary contour long enough to match was found")
    scale = feature_scale([fa, fb])
    joins = candidate_joins(*with_set_crowding([match_data(fragment_a, fa),
                                                match_data(fragment_b, fb)]), 0, 1, scale)
    return [_join_in_scan_frames(j, (ca, cb)) for j in joins]


# Worker-process state for the pairwise stage (sent once per worker, not once per task).
_SHARED: dict = {}


def _init_shared(data: list, keys: list, scale: np.ndarray) -> None:
    _SHARED.update(data=data, keys=keys, scale=scale)


def _pair_task(pair: tuple[int, int]) -> list[Join]:
    """Match one fragment pair, always in the order of their content keys.

    Matching is not symmetric (stations are sampled on one side, ICP moves the other), so
    the pair is matched in an order fixed by the fragments' own points: file names, file order
    and point order cannot change the result.
    """
    a, b = pair
    d, keys = _SHARED["data"], _SHARED["keys"]
    if keys[b] < keys[a]:
        joins = candidate_joins(d[b], d[a], b, a, _SHARED["scale"])
        return [swap(j) for j in joins]
    return candidate_joins(d[a], d[b], a, b, _SHARED["scale"])


def _features_task(args: tuple[Fragment, Params]) -> FragmentFeatures:
    return fragment_features(*args)


#: Candidates rejected by these checks (``Join.check``) may still merge two components of
#: the assembly when a second seam corroborates them (:func:`_corroborated_merges`): too
#: little evidence, outlines that do not quite fill each other, and a rival about as good
#: on the same stretch (:func:`refit3d.joins.exclusive`). Adding the rivals, on cached
#: candidates of 12-piece vessels (5 shapes x 4 seeds), raised part accuracy from 0.783 to
#: 0.804 at noise 0.05 % of D and from 0.479 to 0.488 at 0.2 %, with the same 2 and 8
#: false joins; on 24 pieces (10 runs) 0.100 -> 0.104, 9 -> 10 false joins; on 6 pieces
#: (20 runs) no change (one-off replays, BENCHMARKS.md, fifth session's design measurements).
#: A candidate must still score at least ``MIN_SCORE`` (the evidence a join needs on its
#: own; so "too little evidence" is never overruled): corroboration overrules only the fill
#: and rival checks. Of the candidates that corroboration accepted on cached 12-piece
#: vessels (5 shapes; noise 0.05 and 0.2 %, seeds 0-3; 0.1 %, bowl, plate and lobed,
#: seeds 0-2), 3 of the 5 scoring under 10 were false, and none of the 27 above; the
#: replay went from 0.696 part accuracy with 4 false joins to 0.680 with 1 (one-off
#: replays, BENCHMARKS.md, eighth session's design measurements).
SOFT_CHECKS = ("fill", "rival")


def _rank(j: Join) -> float:
    """The assembly's order of joins: the margin over the best rival (:func:`exclusive`).

    A candidate that never passed verification has no rivals; its score stands in.
    """
    return float(j.evidence.get("margin", j.score))


#: Sides of a typical fragment: where three cracks meet at each corner of a fracture
#: network on a surface, its cells have six sides on average (Euler's formula). Seams are
#: about an outline over this long (:func:`coarse_scan_warning`).
MEAN_SIDES = 6


def coarse_scan_warning(feats: Sequence[FragmentFeatures]) -> str:
    """A warning when the fragments are scanned too coarsely for their seams to join alone.

    A seam between two fragments is about one side of a fragment's outline, and a typical
    fragment has ``MEAN_SIDES`` sides; a join that is the only link between two parts of
    the assembly and scores under ``MIN_UNCORROBORATED_SCORE`` (spacings of closely fitting
    seam) is kept only where a second seam corroborates it (:func:`_pruned_bridges`). When
    the median outline is shorter than the two together, most joins fall under that bar:
    fragments are likely to be left unplaced, and a denser scan (the outline in spacings
    grows as the square root of the points per fragment) is the remedy. On generated
    vessels of 30,000 points (noise 0.05 % of D) the median outline was 184-190 spacings
    for 6 pieces, 128-141 for 12 and 87-88 for 24 (part accuracy about 0.1 there; 177
    spacings at 100,000 points, 0.87).

    Parameters
    ----------
    feats : sequence of FragmentFeatures

    Returns
    -------
    str
        The warning, or ``""`` when the outlines are long enough.
    """
    L = np.array([f.outline_h for f in feats])
    need = MEAN_SIDES * MIN_UNCORROBORATED_SCORE
    med = float(np.median(L)) if len(L) else 0.0
    if med >= need:
        return ""
    more = (need / max(med, 1.0)) ** 2
    return (f"the fragments are scanned coarsely for their size: the median outline is "
            f"{med:.0f} point spacings long, so a typical seam (about 1/{MEAN_SIDES} of an "
            f"outline, {med / MEAN_SIDES:.0f} spacings) is shorter than the "
            f"{MIN_UNCORROBORATED_SCORE:.0f} spacings of closely fitting seam that a join "
            f"needs to stand on its own, and some fragments may be left unplaced; a scan with "
            f"about {more:.1f} times the points per fragment would give seams that long")


def _no_contour(fragment: Fragment, feats: FragmentFeatures) -> str:
    """Why a fragment has no curve to match (`feats.curves` is empty), for the user."""
    p = fragment.points
    s = np.linalg.svd(p - p.mean(axis=0), compute_uv=False) if len(p) > 1 else np.zeros(1)
    if len(s) < 2 or s[1] <= 1e-9 * max(s[0], 1e-300):
        return (f"its {len(p)} points coincide or lie on one line: not a surface, no "
                "boundary contour")
    if not len(feats.boundary_indices):
        return ("no boundary points were found (a closed surface: a join needs an open edge; "
                "for a closed scan of a thick sherd, `refit3d face` keeps one face)")
    return (f"no boundary contour long enough to match was found (every loop is shorter "
            f"than {MIN_CURVE_LENGTH_H:.0f} spacings h: too few points, or a closed "
            "surface? For a closed scan of a thick sherd, `refit3d face` keeps one face)")


def _clouds(data: list, h: float) -> Clouds:
    """The fragments' points for the assembly's collision tests, at spacing `h`: built once
    and shared by every assembly of these fragments (:class:`refit3d.assemble.Clouds`)."""
    from refit3d.assemble import AssemblyThresholds, Clouds

    pts = [as_points(d.points, name=f"fragment {i}", min_points=3) for i, d in enumerate(data)]
    return Clouds(pts, np.full(len(data), float(h)), AssemblyThresholds())


def _assemble(joins: list[Join], data: list, clouds: Clouds):
    """The assembly (:func:`refit3d.assemble.assemble`) of these joins, taken by :func:`_rank`."""
    from refit3d import assemble

    edges = [(j.a, j.b, j.transform, _rank(j)) for j in joins]
    return assemble.assemble(len(data), edges, clouds=clouds)


#: Gauss-Newton steps of :func:`refit3d.joins.polish_assembly` before a second seam is
#: sought: in a trial merge of :func:`_corroborated_merges`, and in the assembly that
#: :func:`_pruned_bridges` examines. Unpolished, the poses of a chain of joins drift
#: apart by more than the seams' tolerance; on replayed candidates of 12-piece vessels
#: (5 shapes x 4 seeds), polishing (3 and 4 steps) raised part accuracy from 0.821 to
#: 0.858 at noise 0.05 % (false joins 2 -> 1), 0.579 to 0.613 at 0.2 % (8 -> 7), and on
#: the held-out 0.1 % (2 seeds) from 0.733 to 0.742 (3 -> 4); one-off replays,
#: BENCHMARKS.md, sixth session's design measurements.
CORROBORATION_POLISH = 3
PRUNING_POLISH = 4


def _polished(asm, joins: list[Join], data: list, keys: list, iterations: int):
    """`asm` with its poses polished by `iterations` steps of
    :func:`refit3d.joins.polish_assembly` (:func:`_polished_poses`)."""
    return replace(asm, poses=_polished_poses(asm.poses, joins, data, keys, iterations))


def _polished_poses(poses: np.ndarray, joins: list[Join], data: list, keys: list,
                    iterations: int, settled_h: float = POLISH_SETTLED_H) -> np.ndarray:
    """`poses` polished by `iterations` steps of :func:`refit3d.joins.polish_assembly`
    (fragments taken in the order of their content; `settled_h` its stopping rule)."""
    order = sorted(range(len(data)), key=lambda i: keys[i])
    return polish_assembly(poses, joins, data, order, iterations=iterations,
                           settled_h=settled_h)


def _unused(j: Join, why: str) -> Join:
    """Join `j`, rejected because the assembly did not use it (`why`)."""
    return replace(j, accepted=False, check="unused", reason=f"not used by the assembly: {why}")


#: Verdicts on a second seam (:func:`_seam_verdict`, :func:`_second_seam`), best first.
SEAM_VERIFIES, SEAM_ALONG_RIM, SEAM_NONE = "verifies", "along the rim", "none"


def _second_seam(poses: np.ndarray, found: list, data: list, side_a: set, side_b: set,
                 verified: dict, need: float = 0.0) -> tuple[str, float]:
    """The best verdict (:func:`_seam_verdict`) on the contacts in `found` between a
    fragment of each side, and the total score of those that verify (second seams),
    summed until it reaches `need`.

    The verdict is ``SEAM_VERIFIES`` if a contact verifies as a join, else
    ``SEAM_ALONG_RIM`` if one would but runs along the rim, else ``SEAM_NONE``. The search
    stops once verified seams score `need` in all. `found` are the contacts of
    :func:`refit3d.joins.contacts`; `verified` caches :func:`_seam_verdict` per contact for
    these poses.
    """
    best, total = SEAM_NONE, 0.0
    for c in found:
        if (c[0] in side_a and c[1] in side_b) or (c[0] in side_b and c[1] in side_a):
            if c not in verified:
                verified[c] = _seam_verdict(poses, data, *c)
            verdict, score = verified[c]
            if verdict == SEAM_VERIFIES:
                best, total = SEAM_VERIFIES, total + score
                if total >= need:
                    break
            elif verdict == SEAM_ALONG_RIM and best == SEAM_NONE:
                best = SEAM_ALONG_RIM
    return best, total


def _support_needed(j: Join) -> float:
    """The total score of verified second seams (:func:`_second_seam`) needed to
    corroborate `j`: with its own score, ``MIN_UNCORROBORATED_SCORE``, what a join needs
    to stand alone.

    A weak join and the seams that corroborate it are taken as separate evidence of one
    placement, so their scores add up (they are lengths of closely fitting seam); a join
    that scores enough on its own but runs along the rim (:func:`_pruned_bridges`) needs
    one verified second seam. On the 24-piece vessels of 100,000 points that made false
    joins, two weak wrong joins (11.3 each, 0.20 and 0.52 D off) had been corroborated by
    single second seams of 7.8 and 5.7, closed by chance at the wrong poses; of the 10 weak
    true bridges kept in the same four assemblies, the weakest total was 24.1 (10.8 +
    13.3). Replayed, those two vessels went from 0.958 and 0.625 part accuracy (one false
    join each) to 1.000 and 1.000. It has a cost: of 31 replayed 12-piece vessels (5
    shapes, noise 0.05 / 0.1 / 0.2 % of D, seeds 0-1, and the plate at 0.2 % seed 2) 30
    came out the same, but in the plate at 0.2 % (seed 2) a true join of 11.5 with a
    second seam of 7.2 (18.7 together) was dropped, and three fragments with it (0.917 ->
    0.333, no false join either way). No bar on a join's score, its margin over its best
    rival (:func:`_rank`) and its second seams tells these apart: that true join's rival
    beat it (margin -1.4) where the wrong ones' had margins of 0.7 and -3.4 (BENCHMARKS.md,
    twenty-sixth session's design measurements). A wrong join is worse than a missing one.
    """
    return max(MIN_UNCORROBORATED_SCORE - j.score, 0.0)


#: Least score (:func:`refit3d.joins._score`) of a second seam that corroborates a join
#: (:func:`_seam_verdict`): half of what a join needs on its own. Of the second seams
#: that passed :func:`refit3d.align.verify_join` in replays of 19 cached vessels (10 of 12
#: pieces, 9 of 24), all 35 that a wrong pose had brought together scored under 6 (7 under
#: 2), 10 of the 166 true ones under 4; with this bar the 24-piece replays made no false
#: join instead of 7 (part accuracy 0.094 -> 0.063 on 8 of them), the 12-piece ones lost
#: 0.015 (two bowls, 0.917 -> 0.833 and 0.5 -> 0.417; 11 vessels), and 10 held-out
#: 12-piece vessels (seed 1, noise 0 and 0.1 %) came out the same (thirteenth session's
#: design measurements, BENCHMARKS.md). With the full MIN_SCORE the 12-piece replays lost
#: 0.09 (0.867 -> 0.775).
MIN_SECOND_SEAM_SCORE = 0.5 * MIN_SCORE


def _seam_verdict(poses: np.ndarray, data: list, i: int, k: int, ci: int, ck: int
                  ) -> tuple[str, float]:
    """Whether the edges ci of fragment i and ck of fragment k, as placed, form a join that
    scores at least ``MIN_SECOND_SEAM_SCORE`` (``SEAM_VERIFIES``), one that does but is a
    rim contact (``SEAM_ALONG_RIM``), or neither (``SEAM_NONE``); with that score
    (:func:`refit3d.joins.verified_score`; 0 for ``SEAM_NONE``).

    A contact along the rim or smooth stretches on both sides
    (:func:`refit3d.joins.rim_contact`) corroborates nothing: a rim sherd flipped onto
    another's rim lays its own rim along a third sherd's. On a 6-piece bowl scanned at its
    own densities (``python -m benchmarks reassemble --scan density``, seed 0) a join 0.71
    D off, along the rims of both fragments (score 12.7), was corroborated so by a seam of
    score 6.0 that ran along the rims of both (twenty-fourth session's design
    measurements, BENCHMARKS.md).
    """
    from refit3d.joins import rim_contact, verified_score, verify_edges

    h = 0.5 * (data[i].h + data[k].h)
    T = np.linalg.inv(poses[i]) @ poses[k]
    v = verify_edges(data[i], ci, data[k], ck, T, h=h)
    score = verified_score(v, h) if v.accepted else 0.0
    if score < MIN_SECOND_SEAM_SCORE:
        return SEAM_NONE, 0.0
    if rim_contact(data[i], ci, data[k], ck, T, v.seam_length):
        return SEAM_ALONG_RIM, score
    return SEAM_VERIFIES, score


def _corroborated_merges(asm, joins: list[Join], rejected: list[Join], data: list,
                         keys: list, clouds: Clouds, seen: dict | None = None,
                         rechecked: dict | None = None):
    """Merge components with weakly verified joins that a second seam corroborates.

    A join rejected only for outlines that do not quite fill each other or a rival about as
    good (``SOFT_CHECKS``), and scoring at least ``MIN_SCORE``, is tried, best score first,
    when it links two components: it is kept if the merged assembly does not collide
    (:func:`refit3d.assemble.assemble`) and it brings the edges of some *other* pair of
    fragments, one from each component, together (:func:`refit3d.joins.contacts`) along
    seams that pass :func:`refit3d.align.verify_join` on their own, are no rim on a rim
    (:func:`_seam_verdict`) and score, with the join, what a join needs to stand alone
    (:func:`_support_needed`). A wrong pose rarely closes a second verified seam by chance,
    and then a short one (with unverified contacts as corroboration, 12-piece vessels gained
    part accuracy but made 9 more false joins in 20 runs; BENCHMARKS.md). Of the
    tests of verification, corroboration overrules the fill only: the join must pass the
    tests that verification never reached once the fill failed (:func:`_still_soft`).
    Without that, a 24-piece bowl of 100,000 points (noise 0.1 % of D, seed 2) took a
    wrong join 0.48 D from the truth (along a smooth seam, 0.37 h from a circle; 69 % of
    its stations filled where 70 % must be) because a second seam closed by chance
    (BENCHMARKS.md, twenty-third session's design measurements). A join that claims the
    same stretch of a contour as a join the assembly uses (:func:`refit3d.joins.claimed_by`)
    is not tried: a fracture edge has one mate. On a sphere cap (``python -m benchmarks
    heldout``: the dome, 6 pieces, no noise, seed 1), whose surfaces continue each other
    in any pose that keeps them on the sphere, a join rejected as the rival of a used one
    (11 of its 37 stations on that one's stretch) was corroborated by a second seam of 7.6
    that its wrong pose (0.78 D off) had closed by chance; without it the replay went from
    0.500 part accuracy with that false join to 0.667 with none. No two true joins that
    the assembly used on 31 replayed 12-piece vessels shared that much of a stretch (at
    most 12 %), and those replays came out the same (twenty-eighth session's design
    measurements). Returns the new assembly,
    the joins used and the rejected joins (those that failed another test with that test).

    Only the merged component is polished and searched for the second seam; the verdict,
    a function of its joins, its two sides and its poses, is remembered in `seen`: the
    pruning (:func:`_assembly_of`) repeats most trial merges after each join it drops; the
    verdicts of :func:`_still_soft` are remembered in `rechecked`, by join.
    """
    from refit3d.joins import claimed_by, contacts

    seen = {} if seen is None else seen
    rechecked = {} if rechecked is None else rechecked

    soft = {}
    for j in rejected:  # a pair's best soft join on a stretch no used join claims
        if (j.check in SOFT_CHECKS and j.score >= MIN_SCORE
                and claimed_by(j, joins) is None):
            k = (min(j.a, j.b), max(j.a, j.b))
            if k not in soft or j.score > soft[k].score:
                soft[k] = j
    order = sorted(soft.values(), key=lambda j: (-j.score, keys[j.a], keys[j.b]))
    taken, refused = [], {}
    for j in order:
        comp = asm.component
        if comp[j.a] == comp[j.b] and asm.placed[j.a]:
            continue
        if claimed_by(j, taken) is not None:
            continue  # a join merged in this loop mates with that stretch
        trial = joins + [j]
        new = _assemble(trial, data, clouds)
        if len(new.used) != len(trial):
            continue  # it collides, or disagrees with a loop
        side_a = set(np.flatnonzero(comp == comp[j.a]).tolist()) if asm.placed[j.a] else {j.a}
        side_b = set(np.flatnonzero(comp == comp[j.b]).tolist()) if asm.placed[j.b] else {j.b}
        # only the merged component's poses bear on a seam between its two sides (polished
        # alone, they differ from a polish of the whole trial by its shared damping and
        # stopping test only: 1e-9 of a spacing after 3 steps on test tiles)
        merged = sorted(side_a | side_b)
        sub = [t for t in trial if t.a in side_a or t.a in side_b]
        key = (tuple(sorted(_identity(t) for t in sub)), tuple(sorted(side_a)),
               new.poses[merged].tobytes())
        if key not in seen:
            P = _polished(new, sub, data, keys, CORROBORATION_POLISH).poses
            need = _support_needed(j)
            verdict, support = _second_seam(P, contacts(P, sub, data), data, side_a,
                                            side_b, {}, need)
            seen[key] = verdict == SEAM_VERIFIES and support >= need
        if seen[key] and _still_soft(j, data, keys, rechecked, refused):
            asm, joins = new, trial
            taken.append(j)
    if refused:
        rejected = [refused.get(id(j), j) for j in rejected]
    if taken:
        ids = {id(j) for j in taken}
        rejected = [j for j in rejected if id(j) not in ids]
        joins = [j if id(j) not in ids else
                 replace(j, accepted=True, check="corroborated",
                         reason=f"accepted by corroboration: {j.reason}") for j in joins]
    return asm, joins, rejected


def _still_soft(j: Join, data: list, keys: list, rechecked: dict, refused: dict) -> bool:
    """Whether `j`, rejected by a soft check only, passes every other test of a join
    (:func:`refit3d.joins.recheck_soft`: the surfaces continue across its seam, which is
    not a smooth one that slides along itself), verified in the order it was matched in
    (:func:`_pair_task`). The verdict is remembered in `rechecked`; a join that fails is
    put in `refused` (by ``id``) with the test it fails. A join rejected for its fill keeps
    the score it was matched with, which lacks the kink's discount
    (:data:`refit3d.joins.BEND_FLOOR_DEG`: verification stopped before the kink was
    measured); the recheck measures the kink but uses it only in the slide test."""
    from refit3d.joins import recheck_soft

    if j.check != "fill":
        return True  # a rival's: verified in full, only the rival held it back
    key = _identity(j)
    if key not in rechecked:
        m = swap(j) if keys[j.b] < keys[j.a] else j
        rechecked[key] = recheck_soft(data[m.a], data[m.b], m, 0.5 * (data[m.a].h + data[m.b].h))
    check, why = rechecked[key]
    if check == "accepted":
        return True
    refused[id(j)] = replace(j, check=check, reason=f"{j.reason}; a second seam "
                             f"corroborates it, but it fails another test: {why}")
    return False


#: A join that is the only link between two parts of the assembly (a bridge of the join
#: graph) and that no second seam between the two parts corroborates must score at least
#: this (spacings of exactly fitting seam, :func:`refit3d.joins._score`) to stay
#: (:func:`_pruned_bridges`). On 12-piece vessels (5 shapes x noise 0.05 / 0.2 % x 4
#: seeds, candidates replayed), thresholds 13 / 14.5 / 16 / 20 gave part accuracy 0.644 /
#: 0.640 / 0.631 / 0.579 with 20 / 12 / 10 / 6 false joins; without the rule 0.654 with 24
#: (fourth session). Since the poses are polished before the second seam is sought
#: (``PRUNING_POLISH``), true bridges find it more often and 20 costs less: 16 -> 20 gave
#: 0.613 -> 0.600 (false joins 7 -> 3) at noise 0.2 %, 0.858 -> 0.842 (1 -> 1) at 0.05 %
#: (5 shapes x 4 seeds each), 0.750 -> 0.733 (5 -> 4) at noise 0, 0.742 -> 0.717 (4 -> 3)
#: at 0.1 % (2 seeds each), and on 24 pieces (10 runs) 0.108 -> 0.079 (11 -> 7): a wrong
#: join is worse than a missing one (one-off A/B runs, BENCHMARKS.md, fourth and sixth
#: sessions' design measurements; one verified second seam then corroborated any join,
#: where since the twenty-sixth session the second seams must score, with the join, this
#: much: :func:`_support_needed`).
MIN_UNCORROBORATED_SCORE = 20.0


def _bridge_sides(n: int, joins: list[Join], x: int) -> np.ndarray | None:
    """Component labels of the join graph without join x, or None if x closes a loop."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    ij = np.array([(j.a, j.b) for y, j in enumerate(joins) if y != x],
                  dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(n, n))
    _, label = connected_components(graph, directed=False)
    return None if label[joins[x].a] == label[joins[x].b] else label


def _pruned_bridges(asm, joins: list[Join], rejected: list[Join], data: list, keys: list,
                    clouds: Clouds):
    """Drop weak joins that nothing else in the assembly corroborates.

    In an assembly a correctly placed fragment usually meets more of its neighbours than
    the one it was joined to: a loop of joins closes through it, or its other edges run
    along those of fragments placed by other joins (:func:`refit3d.joins.contacts`) and
    that seam verifies as a join (:func:`_seam_verdict`). A wrong join rarely
    does either. So a join that is a bridge of the join graph, without verified seams
    between the two parts it links that score, with its own, ``MIN_UNCORROBORATED_SCORE``
    (:func:`_support_needed`), must score at least ``MIN_UNCORROBORATED_SCORE`` and
    its seam must not run along the vessel's rim (:func:`refit3d.joins.rim_seam`: a rim
    sherd fits the rim of another flipped over; on replayed candidates of 40 12-piece
    vessels this took false joins from 4 to 0, part accuracy 0.721 -> 0.717, BENCHMARKS.md,
    seventh session's design measurements). One such join is dropped (:func:`_drop_order`:
    the weakest of those suspected only for their rim seam, else the weakest) and the
    assembly rebuilt without it; :func:`_assembly_of` then assembles again, corroborated
    merges included, and prunes again, until no join is dropped. One join at a time: a
    weak join may have blocked a corroborated merge (it placed a fragment first), and
    the next bridge may find its second seam through that merge once the weak join is
    gone (dropping every weak bridge of an assembly in one pass lost such true joins;
    BENCHMARKS.md, twelfth session's design measurements). Each drop costs a whole
    assembly with its corroborated merges: on 24-piece vessels of 30,000 points, where
    most joins are weak, the assembly took 2-3 times as long (replays), and the
    benchmark's bowl without noise took 312 s against 42 s in the ninth session. Since
    the trial merges' verdicts are remembered across drops and one set of collision
    clouds serves them all, a replayed 24-piece bowl (26 drops) assembles in 16 s, not
    140 s, with the same result (thirteenth session's design measurements). On 12-piece
    synthetic vessels (40 runs), none of 24 wrong joins had such a second seam; 78 of 364
    true joins had none either, mostly joins that attach a single fragment, scoring 14-35
    (the wrong ones 8-26; a one-off measurement, BENCHMARKS.md, fourth session's design
    measurements). Returns the new assembly, the joins kept and the rejected ones.
    """
    from refit3d.joins import contacts

    weak, verdict, support, verified = [], {}, {}, {}
    asm = _polished(asm, joins, data, keys, PRUNING_POLISH)
    found = contacts(asm.poses, joins, data)
    for x, j in enumerate(joins):
        if j.score >= MIN_UNCORROBORATED_SCORE and not rim_seam(j, data):
            continue
        label = _bridge_sides(len(data), joins, x)
        if label is None:
            continue
        side_a = set(np.flatnonzero(label == label[j.a]).tolist())
        side_b = set(np.flatnonzero(label == label[j.b]).tolist())
        need = _support_needed(j)
        verdict[x], support[x] = _second_seam(asm.poses, found, data, side_a, side_b,
                                              verified, need)
        if verdict[x] != SEAM_VERIFIES or support[x] < need:
            weak.append(x)
    if not weak:
        return asm, joins, rejected
    x = min(weak, key=lambda y: _drop_order(joins[y], keys))
    j = joins[x]
    weak_why = ("its seam runs along the rim" if j.score >= MIN_UNCORROBORATED_SCORE
                else f"its score {j.score:.1f} < {MIN_UNCORROBORATED_SCORE:.0f}")
    seam_why = ("no second seam between them verifies" if verdict[x] == SEAM_NONE else
                "every second seam between them that verifies runs along the rim on both "
                "sides, which corroborates nothing" if verdict[x] == SEAM_ALONG_RIM else
                f"the second seams between them that verify score {support[x]:.1f} in all, "
                f"less than the {_support_needed(j):.1f} that its score needs")
    rejected = rejected + [replace(j, accepted=False, check="uncorroborated", reason=(
        f"uncorroborated: the only link between its two parts, {seam_why}, and "
        f"{weak_why}"))]
    joins = joins[:x] + joins[x + 1:]
    asm = _assemble(joins, data, clouds)
    rejected += [_unused(joins[e], why)
                 for e, why in asm.rejected]  # a subset of a consistent set: none expected
    return asm, [joins[e] for e in asm.used], rejected


def _drop_order(j: Join, keys: list) -> tuple:
    """Which weak bridge :func:`_pruned_bridges` drops first: the least of these keys.

    A join that scores at least ``MIN_UNCORROBORATED_SCORE`` is weak only for its seam
    along the rim (:func:`refit3d.joins.rim_seam`); these go first, the weakest of them
    first, then the others by score (ties by the fragments' `keys`). A drop is for good,
    and dropping a weak true join first can undo what the rim join then breaks: on a
    12-piece bowl (noise 0.2 % of D), dropping a true leaf join let a wrong rim join place
    its fragment in another's stead, which broke the second seam that corroborated a true
    join; by the time the rim join was dropped, that true join was gone too (3 fragments
    placed; rim joins first: 7). On candidates replayed from 32 cached 12-piece vessels
    (5 shapes, noise 0.05-0.2 % of D, seeds 0-1, bowls at 0.1-0.2 % seeds 0-2), two bowls
    gained (0.167 -> 0.500 and 0.667 -> 0.917), the other 30 came out the same, no false
    join either way (one-off replays, BENCHMARKS.md, nineteenth session's design
    measurements).
    """
    return (j.score < MIN_UNCORROBORATED_SCORE, j.score, keys[j.a], keys[j.b])


def assemble_candidates(cand: list[list[Join]], data: list, keys: list, names: list[str],
                        h: float) -> tuple[np.ndarray, Assembly, list[Join], list[Join]]:
    """The assembly of the candidate joins of every fragment pair (paper 2.2, stitching).

    The candidates are assembled once (:func:`_assembly_of`). Accepted candidates that
    this assembly contradicts (:func:`_refuted`: they would put a fragment of a component
    far from where the component's joins put it, or lay a fragment that the assembly left
    out over one of a component's) are then rejected, and the candidates
    assembled again: a wrong candidate no longer makes a true join it rivals ambiguous
    (:func:`refit3d.joins.exclusive`), nor competes for the assembly. On candidates
    replayed from 75 cached vessels (12 and 24 pieces, 5 shapes, noise 0-0.2 % of D), part
    accuracy went from 0.743 to 0.750 with 6 -> 5 false joins on 23 of them and from 0.700
    to 0.707 with 8 -> 7 on the other 52 (these with the first assembly fully polished; the
    pruning's poses, used here, gave the same on the 23; one-off replays, BENCHMARKS.md,
    eleventh session's design measurements). On the 12-piece benchmark (60 runs) part
    accuracy went from 0.803 to 0.814, with the same 2 false joins. Refuting also the
    candidates that would lay a left-out fragment over a component, with weak bridges
    dropped one at a time (:func:`_pruned_bridges`), took the replays from 0.793 to 0.833
    (3 false joins before and after; 23 12-piece vessels, candidates regenerated with the
    current matching) and from 0.743 to 0.787 (6 -> 9 false joins; 49 12-piece vessels),
    and the 12-piece benchmark from 0.814 to 0.861 with the same 2 false joins (twelfth
    session's design measurements).

    Parameters
    ----------
    cand : list of list of Join
        Per fragment pair, its candidates best first (:func:`refit3d.joins.candidate_joins`).
    data : list of MatchData
        Per fragment, what matching needs (:func:`refit3d.joins.match_data`).
    keys : list
        Per fragment, its content key (:func:`refit3d.joins.content_key`): breaks ties.
    names : list of str
        Fragment names, for the reasons of rejected joins.
    h : float
        Typical point spacing (coordinate units).

    Returns
    -------
    poses : ndarray of shape (F, 4, 4)
        Fragment -> assembled frame.
    asm : refit3d.assemble.Assembly
        Which fragments are placed, and their components.
    joins : list of Join
        The joins used.
    rejected : list of Join
        Every other candidate, with its reason, best score first.
    """
    clouds, seen, rechecked = _clouds(data, h), {}, {}
    first = _assembly_of(cand, data, keys, names, clouds, polish=False, seen=seen,
                         rechecked=rechecked)
    refuted = _refuted(cand, first[0], first[1], data, names, clouds)
    return _assembly_of([[refuted.get((r, c), j) for c, j in enumerate(row)]
                         for r, row in enumerate(cand)], data, keys, names, clouds, seen=seen,
                        rechecked=rechecked)


def _refuted(cand: list[list[Join]], poses: np.ndarray, asm, data: list,
             names: list[str], clouds: Clouds) -> dict:
    """The accepted candidates that contradict an assembly, rejected:
    ``{(pair, index): Join}``.

    A candidate contradicts an assembly (`poses`, the components of `asm`) when
    (:func:`_contradiction`):

    * the assembly places both its fragments in one component, and the candidate would move
      the second by more than ``loop_tol`` h (RMS over its points;
      :class:`refit3d.assemble.AssemblyThresholds`, the tolerance of a loop of joins) from
      where the assembly has it; or
    * the assembly places one of its fragments and not the other, and the candidate would
      lay the other on top of a fragment of that component (a collision of
      `clouds`, the test the assembly itself makes).
    """
    out = {}
    for r, row in enumerate(cand):
        for c, j in enumerate(row):
            why = _contradiction(j, poses, asm, data, names, clouds) if j.accepted else ""
            if why:
                out[(r, c)] = replace(j, accepted=False, check="refuted",
                                      reason=f"contradicts the assembly: {why}")
    return out


def _contradiction(j: Join, poses: np.ndarray, asm: Assembly, data: list, names: list[str],
                   clouds: Clouds) -> str:
    """Why the assembly contradicts candidate `j` (:func:`_refuted`); empty if it does not."""
    from refit3d.assemble import pose_disagreement

    th = clouds.th
    placed_a, placed_b = bool(asm.placed[j.a]), bool(asm.placed[j.b])
    if placed_a and placed_b and asm.component[j.a] == asm.component[j.b]:
        off = pose_disagreement(np.linalg.inv(poses[j.a]) @ poses[j.b], j.transform,
                                data[j.b].points)
        hh = 0.5 * (data[j.a].h + data[j.b].h)
        if off > th.loop_tol * hh:
            return (f"it would put {names[j.b]} {off / hh:.0f}h (RMS) from where the joins of "
                    f"{names[j.a]}'s component put it")
    elif placed_a != placed_b:
        fixed, free = (j.a, j.b) if placed_a else (j.b, j.a)
        pose = poses[j.a] @ j.transform if placed_a else poses[j.b] @ np.linalg.inv(j.transform)
        members = np.flatnonzero(asm.placed & (asm.component == asm.component[fixed]))
        worst, who = clouds.worst_collision(poses, members, free, pose)
        if worst > th.max_collision:
            return (f"it would lay {names[free]} over {names[who]} of {names[fixed]}'s "
                    f"component ({100 * worst:.0f}% of the smaller one)")
    return ""


def _assembly_of(cand: list[list[Join]], data: list, keys: list, names: list[str],
                 clouds: Clouds, *, polish: bool = True, seen: dict | None = None,
                 rechecked: dict | None = None
                 ) -> tuple[np.ndarray, Assembly, list[Join], list[Join]]:
    """One assembly of the candidates (:func:`assemble_candidates`, which see); without
    `polish`, its poses are those of the pruning (``PRUNING_POLISH`` steps), not the
    ``POLISH_ITERATIONS`` of the result. `seen` holds the verdicts of trial merges
    (:func:`_corroborated_merges`) across assemblies of these fragments, `rechecked` those
    of :func:`_still_soft`."""
    seen = {} if seen is None else seen
    rechecked = {} if rechecked is None else rechecked
    cand = exclusive(cand, names)
    # A join dropped as an uncorroborated bridge (one per pass, _pruned_bridges) may have
    # kept others out (they disagreed with the loop it closed, collided with what it
    # placed, or needed a merge it pre-empted, or it was its pair's best): the assembly is
    # rebuilt without it, corroborated merges included, until no join is dropped.
    # A pair's best edge that collides with what the assembly placed before it gives way
    # to the pair's next accepted candidate, if it has one (_collided).
    dropped: dict = {}
    collided: dict = {}
    for _ in progress(itertools.count(), desc="assembling (passes; joins dropped or retried)"):
        use, soft = _pair_edges(cand, dropped | collided, keys)
        asm = _assemble(use, data, clouds)
        more = _collided(asm, use, cand, dropped | collided, clouds)
        if more:
            collided.update(more)
            continue
        used = set(asm.used)
        reasons = dict(asm.rejected)
        joins = [j for e, j in enumerate(use) if e in used]
        asm, joins, kept_out = _corroborated_merges(asm, joins, soft, data, keys, clouds,
                                                    seen, rechecked)
        asm, joins, kept_out = _pruned_bridges(asm, joins, kept_out, data, keys, clouds)
        new = {_identity(j): j for j in kept_out if j.check == "uncorroborated"}
        if not new:
            break
        dropped.update(new)
    rejected = kept_out + list(dropped.values()) + list(collided.values())
    poses = _polished(asm, joins, data, keys, POLISH_ITERATIONS).poses if polish else asm.poses
    for e, j in enumerate(use):
        if e not in used:
            why = reasons.get(e, "redundant")
            rejected.append(_unused(j, why))
    rejected.sort(key=_best_first(keys))
    return poses, asm, joins, rejected


def _best_first(keys: list) -> Callable[[Join], tuple]:
    """The order of a list of rejected joins: best score first, ties by the fragments'
    content `keys`."""
    return lambda j: (-j.score, keys[j.a], keys[j.b])


def _pair_edges(cand: list[list[Join]], dropped: dict, keys: list
                ) -> tuple[list[Join], list[Join]]:
    """The edges of the pose graph, and the other candidates.

    Of each fragment pair, the best accepted candidate that is not in `dropped` (keyed by
    :func:`_identity`) is an edge; edges are taken most distinctive first (a join's margin
    over its best rival, :func:`refit3d.joins.exclusive`; ties by the fragments' `keys`).
    When a pair's best is dropped as an uncorroborated bridge, or its merge collides
    (:func:`_collided`), its next accepted candidate is an edge in the next pass: a wrong
    motion of two fragments can outscore their true one. Before, only a pair's first
    accepted candidate was ever an edge; on candidates replayed from 41 cached vessels (33
    of 12 pieces, 8 of 24; 5 shapes, noise 0-0.2 % of D), the dropped case took part
    accuracy from 0.654 to 0.668 with no false join either way (a 12-piece bowl from 0.33
    to 0.92, the others unchanged), the collision case changed none of them (one-off
    replays, BENCHMARKS.md, fifteenth session's design measurements). Returns ``(edges,
    others)``; the others, the skipped ones left out, are what a second seam may
    corroborate (:func:`_corroborated_merges`).
    """
    best: list[Join] = []
    rest: list[Join] = []
    for joins in cand:
        live = [j for j in joins if _identity(j) not in dropped]
        top = next((j for j in live if j.accepted), None)
        if top is not None:
            best.append(top)
        rest += [j for j in live if j is not top]
    best.sort(key=lambda j: (-_rank(j), keys[j.a], keys[j.b]))
    return best, rest


def _collided(asm: Assembly, use: list[Join], cand: list[list[Join]], skip: dict,
              clouds: Clouds) -> dict:
    """The edges `use` of the assembly `asm` that it rejected because they collide, of
    pairs with another accepted candidate not in `skip`: ``{identity: rejected Join}``
    (:func:`_identity`). A wrong motion of two fragments can outscore their true one."""
    out = {}
    for e, why in asm.rejected:
        j = use[e]
        if asm.evidence.get(e, {}).get("collision", 0.0) <= clouds.th.max_collision:
            continue
        row = next(r for r in cand if any(x is j for x in r))
        if any(x.accepted and x is not j and _identity(x) not in skip for x in row):
            out[_identity(j)] = _unused(j, why)
    return out


def _identity(j: Join) -> tuple:
    """What tells one candidate join from every other: its fragments, curves and motion."""
    return (j.a, j.b, j.curve_a, j.curve_b, np.asarray(j.transform).tobytes())


#: Most Gauss-Newton steps of the last joint polish of :func:`assembly`, over every seam of
#: the finished assembly (it stops sooner when a step no longer moves a fragment). The
#: polishes that the assembly's decisions rest on stop at ``POLISH_ITERATIONS`` (12); this
#: one decides nothing, it only lets the loops of joins close where the edges alone hold
#: them: a held-out dome in 6 jagged pieces (no noise, seed 1; a sphere, whose surfaces do
#: not hold a rotation about its centre) had every join true but two fragments 1.5 and
#: 3.0 % of D off after 12 steps, 0.2-0.3 % after 30 (part accuracy 0.667 -> 1.000;
#: replays of 48 cached runs: BENCHMARKS.md, thirty-fourth session's design measurements).
FINAL_POLISH_ITERATIONS = 30
#: The last polish stops sooner, once no fragment moves more than this many spacings h in
#: a step (nor turns more than a tenth of it in radians): on the 12-piece, 100,000-point
#: vase of ``python -m benchmarks speed`` its 30 steps took 3.8 s, where the loops a dome's
#: edges close move fragments tenths of h a step.
FINAL_POLISH_SETTLED_H = 1e-3


def assembly(cand: list[list[Join]], data: list, keys: list, names: list[str],
             scale: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray, np.ndarray,
                                                   list[Join], list[Join]]:
    """Stitch the fragments from their pairwise candidates (paper 2.2, stitching).

    The candidates are assembled (:func:`assemble_candidates`); the leaves that fit the
    rest of their component better elsewhere are taken out (:func:`_displaced_leaves`);
    what the assembly left apart is placed against the free outlines of its components
    (:func:`refit3d.place.place_left_out`, one join per placement,
    :func:`_placement_joins`); last, all seams are polished together once more (at most
    ``FINAL_POLISH_ITERATIONS`` steps of :func:`refit3d.joins.polish_assembly`, until no
    fragment moves ``FINAL_POLISH_SETTLED_H`` h in a step), so that the errors along chains
    of joins and placements even out (after the placements alone, replays of 11 12-piece
    vessels: 5 gained, none lost; BENCHMARKS.md, nineteenth session's design
    measurements). This polish decides nothing; the polishes that the decisions rest on
    stop at ``POLISH_ITERATIONS``.

    Parameters
    ----------
    cand : list of list of Join
        Per fragment pair, its candidates best first (:func:`refit3d.joins.candidate_joins`).
    data : list of MatchData
        Per fragment, centred (:func:`centred`), with rim labels.
    keys : list
        Per fragment, its content key: the order of the assembly.
    names : list of str
        Per fragment, for the rejected joins' reasons.
    scale : ndarray of shape (2,)
        The feature scale (:func:`refit3d.joins.feature_scale`).
    h : float
        Typical point spacing, coordinate units.

    Returns
    -------
    poses : ndarray of shape (F, 4, 4)
        Fragment -> assembled frame (the identity for an unplaced fragment).
    placed : ndarray of shape (F,), bool
    component : ndarray of shape (F,), int64
    joins : list of Join
        The joins used, the placements' last.
    rejected : list of Join
    """
    poses, asm, joins, rejected = assemble_candidates(cand, data, keys, names, h)
    poses, placed, joins, rejected = _displaced_leaves(poses, asm, joins, rejected, data, keys,
                                                       names, h)
    poses, placed, component, found = place_left_out(poses, placed, asm.component, data,
                                                     keys, h=h)
    joins = joins + _placement_joins(poses, found, data, keys, scale, h)
    poses = _polished_poses(poses, joins, data, keys, FINAL_POLISH_ITERATIONS,
                            settled_h=FINAL_POLISH_SETTLED_H)
    return poses, placed, component, joins, rejected


def _displaced_leaves(poses: np.ndarray, asm: Assembly, joins: list[Join],
                      rejected: list[Join], data: list, keys: list, names: list[str],
                      h: float) -> tuple[np.ndarray, np.ndarray, list[Join], list[Join]]:
    """Take out the leaves of the assembly that fit the rest of their component better
    elsewhere.

    A leaf is a fragment that one join holds in a component of three or more: that join
    alone put it there (an edge contact with another fragment of the component may be
    one that the join's pose made by chance). It is placed against the free outline of
    the rest of its component as if it had been left out (:func:`refit3d.place.elsewhere`);
    when a placement away from where the join put it stands and outscores the join, the
    join is rejected (``"displaced"``) and the fragment left out, to be placed again with
    the others (:func:`refit3d.place.place_left_out`). A wrong pose that closes one long
    seam by chance leaves the fragment's true neighbours apart from it, and their hole fits
    it along all its outline. Replayed on cached candidates, the lobed 24-piece vessel of
    100,000 points at noise 0.2 % of D (seed 1) went from 0.958 to 1.000 part accuracy,
    its false join gone (the leaf placed 58 h away with score 49.6 against the join's
    24.3, then placed there; BENCHMARKS.md, twenty-seventh session's design
    measurements). Leaves that touch another fragment of their component were left
    alone until the thirty-fourth session; a held-out dome in 6 jagged pieces (seed 0)
    had its leaf joined 34 % of D off with score 25.0, touching a third fragment along 22
    stations by chance, and placed against the rest it fits its true place with 30.9
    (0.667 -> 0.833 part accuracy, the false join gone; 47 other cached runs the same:
    BENCHMARKS.md, thirty-fourth session's design measurements). Leaves are taken in the
    order of their content keys; one already taken out is not part of the rest of the
    next one's component. Returns the poses (the identity for a leaf taken out), which
    fragments are still placed, the joins and the rejected joins.
    """
    poses = np.array(poses, dtype=np.float64, copy=True)
    placed = np.array(asm.placed, dtype=bool, copy=True)
    degree = np.zeros(len(poses), dtype=np.int64)
    for j in joins:
        degree[[j.a, j.b]] += 1
    leaves = sorted(((x, j) for j in joins for x in (j.a, j.b)
                     if degree[x] == 1), key=lambda t: keys[t[0]])
    out = set()
    for x, j in leaves:
        rest = [i for i in np.flatnonzero(placed & (asm.component == asm.component[x]))
                if i != x]
        if len(rest) < 2:
            continue
        p = elsewhere(poses, sorted(rest, key=keys.__getitem__, reverse=True), x, data, h=h)
        if p is None or p.score <= j.score:
            continue
        y = j.b if x == j.a else j.a
        out.add(id(j))
        placed[x] = False
        poses[x] = np.eye(4)
        rejected = rejected + [replace(j, accepted=False, check="displaced", reason=(
            f"displaced: only its join with {names[y]} holds {names[x]} in its component, "
            f"and placed against the rest of it, it fits elsewhere (score {p.score:.1f} > "
            f"{j.score:.1f})"))]
    if out:
        rejected = sorted(rejected, key=_best_first(keys))
    return poses, placed, [j for j in joins if id(j) not in out], rejected


def _placement_joins(poses: np.ndarray, found: list, data: list, keys: list,
                     scale: np.ndarray, h: float) -> list[Join]:
    """One join per placement of :func:`refit3d.place.place_left_out`, in order.

    The join links the moved fragment and the fragment it was placed against whose edges
    run together longest (:func:`refit3d.joins.edge_contact`; ties by content key), at
    their placed relative pose. Its ``seam``, ``pairs`` and the paper's L and xi are those
    along that pair's contact; its ``score``, ``rms``, ``seam_length`` and evidence are
    those of the placement, verified against the whole component (its seam may run along
    several fragments). `keys` are the content keys, `scale` the feature scale
    (:func:`refit3d.joins.feature_scale`), `h` the spacing.
    """
    from refit3d import match
    from refit3d.joins import SEAM_TOL_H, _seam_lcs, edge_contact

    tol = SEAM_TOL_H * h
    placed = {i: [e @ poses[i][:3, :3].T + poses[i][:3, 3] for e in data[i].edges]
              for i in range(len(poses))}
    out = []
    for moved, target, p in found:
        best = None
        for b in moved:
            for k in target:
                c = edge_contact(placed[k], placed[b], tol, min_stations=1)
                if c is not None and (best is None
                                      or (c[0], keys[k], keys[b]) > (best[0][0], *best[3])):
                    best = (c, int(k), int(b), (keys[k], keys[b]))
        if best is None:  # cannot happen: a placement's seam runs along the outline
            continue
        (_, ck, cb), k, b, _ = best
        T = np.linalg.inv(poses[k]) @ poses[b]
        ca, cc = data[k].curves[ck], data[b].curves[cb]
        fa = match.feature_string(ca.kappa, ca.tau, scale)
        fb = match.feature_string(cc.kappa, cc.tau, scale)
        pairs, L, xi, m, n, seam_a, seam_b = _seam_lcs(ca, cc, data[k].edges[ck],
                                                       data[b].edges[cb], fa, fb, T, tol)
        v = p.verification
        ev = dict(v.evidence, **p.evidence, runner_up_score=p.runner_up,
                  component_fragments=len(target),
                  fragments_moved=len(moved))
        out.append(Join(a=k, b=b, curve_a=ck, curve_b=cb, transform=T, score=p.score,
                        lcs_length=int(L), similarity=float(xi), m=int(m), n=int(n),
                        pairs=pairs, rms=float(v.rms), seam_length=float(v.seam_length),
                        accepted=True, check="placed",
                        reason=(f"{len(moved)} fragment(s) placed against the free outline "
                                f"of {len(target)} assembled ones: score {p.score:.1f}, "
                                + (f"best other placement {p.runner_up:.1f}" if p.runner_up
                                   else "no rival placement")
                                + f"; its seam runs {v.seam_length / h:.0f}h along the outline"),
                        evidence=ev, seam=(seam_a.astype(np.int64), seam_b.astype(np.int64))))
    return out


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

    frags = list(fragments)
    if len(frags) < 2:
        raise InputError(f"reassemble needs at least two fragments, got {len(frags)}")
    names = [f.name for f in frags]
    if len(set(names)) != len(names):
        raise InputError("fragment names must be unique")
    timings: dict[str, float] = {}
    n_points = [len(f.points) for f in frags]
    frags = [surface_fragment(f)[0] for f in frags]
    # content keys (the order of matching and of assembly) of the points as scanned
    keys = [content_key(f.points) for f in frags]
    frags, centres = zip(*[centred(f) for f in frags], strict=True)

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
    empty = [f"{f.file}: {_no_contour(f, ft)}" for f, ft in zip(frags, feats, strict=True)
             if not ft.curves]
    if empty:
        raise InputError("; ".join(empty))
    data = with_set_crowding(with_rims([match_data(f, ft)
                                        for f, ft in zip(frags, feats, strict=True)]))
    scale = feature_scale(feats)
    pairs = [(a, b) for a in range(len(frags)) for b in range(a + 1, len(frags))]
    cand = _pool_map(_pair_task, pairs, jobs=params.jobs, desc="matching pairs",
                     initializer=_init_shared, initargs=(data, keys, scale))
    _SHARED.clear()
    t = lap("match, align, verify", t)

    h = float(np.median([f.h for f in feats]))
    poses, placed, component, joins, rejected = assembly(cand, data, keys, names, scale, h)
    poses, joins, rejected, feats = _in_scan_frames(poses, placed, component, joins,
                                                    rejected, list(feats), centres, keys)
    t = lap("assemble", t)

    p = params.to_dict()
    p.update(h=[f.h for f in feats], h_median=h,
             outliers=[n - len(f.points) for n, f in zip(n_points, frags, strict=True)],
             outlier_ratio=OUTLIER_RATIO, outlier_part=OUTLIER_PART,
             feature_scale=scale.tolist(),
             seam_crowding=[round(float(d.crowding), 4) for d in data],
             min_curve_length_h=MIN_CURVE_LENGTH_H,
             min_uncorroborated_score=MIN_UNCORROBORATED_SCORE,
             final_polish_iterations=FINAL_POLISH_ITERATIONS,
             final_polish_settled_h=FINAL_POLISH_SETTLED_H,
             min_second_seam_score=MIN_SECOND_SEAM_SCORE,
             corroboration_polish=CORROBORATION_POLISH, pruning_polish=PRUNING_POLISH,
             **join_parameters(), **place_parameters())
    return Reassembly(names=names, files=[f.file for f in frags], poses=poses,
                      placed=placed, component=component, joins=joins,
                      rejected=rejected, features=list(feats), params=p, timings=timings,
                      warnings=[w for w in (coarse_scan_warning(feats),) if w])
