"""Scoring: a reassembly against the ground truth, and a boundary point set against the truth.

The assembly metrics follow the learned-reassembly literature (Breaking Bad benchmark,
Sellán et al. 2022): per-fragment geodesic rotation error, translation error and point RMS
after the global rigid ambiguity is resolved, and part accuracy, the fraction of fragments
whose RMS is under 1 % of the object diameter.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass

import numpy as np
from scipy.spatial import cKDTree

from refit3d.errors import InputError

__all__ = ["PART_TOLERANCE", "Score", "boundary_prf", "score_assembly"]

#: A fragment is correct when its point RMS is under this fraction of the diameter.
PART_TOLERANCE = 0.01
#: A placed fragment is misplaced when its point RMS is over this fraction of the diameter
#: from where the best anchor of its own component puts it (the benchmarks' false-join bar).
MISPLACED_TOLERANCE = 0.05


@dataclass(frozen=True, eq=False)
class Score:
    """Scores of one reassembly (one entry per ground-truth piece, in ground-truth order).

    Attributes
    ----------
    names : tuple of str
    placed : ndarray of shape (n,), bool
    rotation_error_deg : ndarray of shape (n,), float64
        Geodesic angle (degrees) between the predicted and the true rotation, after the
        anchor transform; NaN for unplaced fragments.
    translation_error : ndarray of shape (n,), float64
        Distance (object units) between the predicted and the true position of the
        fragment's centroid (the mean of its sample points); NaN when unplaced.
    rms : ndarray of shape (n,), float64
        RMS distance of the sample points between prediction and truth; NaN when unplaced.
    correct : ndarray of shape (n,), bool
        ``rms < PART_TOLERANCE * diameter``; False when unplaced.
    part_accuracy : float
        ``correct.sum() / n``: unplaced fragments count as wrong.
    misplaced : ndarray of shape (n,), bool
        Placed fragments whose RMS exceeds ``MISPLACED_TOLERANCE * diameter`` when the best
        anchor of their own component (``component`` in `transforms`; all placed fragments
        are one component when it is absent) fixes the frame: a wrong placement inside a
        component, whatever the join or placement that made it. A component merely placed
        apart from the anchor's is not misplaced.
    median_rotation_error, rmse_rotation_error : float
        Over placed fragments (NaN when none is placed).
    median_translation_error, rmse_translation_error : float
        Over placed fragments (NaN when none is placed).
    n_placed : int
    anchor : str or None
        The fragment whose true pose fixes the global frame (None when none is placed).
    diameter : float
        Object diameter D of the ground truth.
    tolerance : float
        ``PART_TOLERANCE * D``.
    """

    names: tuple[str, ...]
    placed: np.ndarray
    rotation_error_deg: np.ndarray
    translation_error: np.ndarray
    rms: np.ndarray
    correct: np.ndarray
    part_accuracy: float
    misplaced: np.ndarray
    median_rotation_error: float
    rmse_rotation_error: float
    median_translation_error: float
    rmse_translation_error: float
    n_placed: int
    anchor: str | None
    diameter: float
    tolerance: float

    def to_dict(self) -> dict:
        """JSON-ready dict (NaN becomes None)."""

        def num(x: float) -> float | None:
            x = float(x)
            return x if math.isfinite(x) else None

        return {
            "part_accuracy": num(self.part_accuracy),
            "n_fragments": len(self.names),
            "n_placed": int(self.n_placed),
            "n_correct": int(self.correct.sum()),
            "n_misplaced": int(self.misplaced.sum()),
            "anchor": self.anchor,
            "diameter": num(self.diameter),
            "tolerance": num(self.tolerance),
            "median_rotation_error_deg": num(self.median_rotation_error),
            "rmse_rotation_error_deg": num(self.rmse_rotation_error),
            "median_translation_error": num(self.median_translation_error),
            "rmse_translation_error": num(self.rmse_translation_error),
            "fragments": [
                {"name": n, "placed": bool(p), "correct": bool(c), "rotation_error_deg": num(r),
                 "translation_error": num(t), "rms": num(e), "misplaced": bool(m)}
                for n, p, c, r, t, e, m in zip(self.names, self.placed, self.correct,
                                               self.rotation_error_deg, self.translation_error,
                                               self.rms, self.misplaced, strict=True)
            ],
        }

    def summary(self) -> str:
        """A short human-readable table."""
        lines = [
            f"part accuracy {self.part_accuracy:.3f} ({int(self.correct.sum())}/{len(self.names)}"
            f" correct, {self.n_placed} placed; RMS tolerance {self.tolerance:.4g} = 1% of D;"
            f" anchor {self.anchor}; {int(self.misplaced.sum())} misplaced within their"
            f" component, over {MISPLACED_TOLERANCE:.0%} of D)",
            f"rotation error (deg): median {self.median_rotation_error:.4g}, "
            f"RMSE {self.rmse_rotation_error:.4g}; translation error: median "
            f"{self.median_translation_error:.4g}, RMSE {self.rmse_translation_error:.4g}",
            f"{'fragment':<16} {'placed':>6} {'rot (deg)':>10} {'trans':>10} {'rms':>10} "
            f"{'correct':>7}",
        ]
        for n, p, c, r, t, e in zip(self.names, self.placed, self.correct,
                                    self.rotation_error_deg, self.translation_error, self.rms,
                                    strict=True):
            lines.append(f"{n:<16} {'yes' if p else 'no':>6} {r:10.4g} {t:10.4g} {e:10.4g} "
                         f"{'yes' if c else 'no':>7}")
        return "\n".join(lines)


def _matrix(x: object, shape: tuple[int, ...], what: str) -> np.ndarray:
    try:
        a = np.asarray(x, dtype=np.float64)
    except (TypeError, ValueError):
        raise InputError(f"{what}: expected a numeric array of shape {shape}") from None
    if a.shape != shape or not np.isfinite(a).all():
        raise InputError(f"{what}: expected a finite array of shape {shape}, got "
                         f"{'non-finite values' if a.shape == shape else a.shape}")
    return a


def _rotation_angle_deg(r: np.ndarray) -> np.ndarray:
    """Geodesic angle (degrees) of rotation matrices r (..., 3, 3)."""
    # atan2(sin, cos) of the angle: accurate near 0 and 180 degrees, unlike arccos alone
    c = (np.trace(r, axis1=-2, axis2=-1) - 1.0) / 2.0
    v = np.stack([r[..., 2, 1] - r[..., 1, 2], r[..., 0, 2] - r[..., 2, 0],
                  r[..., 1, 0] - r[..., 0, 1]], axis=-1)
    return np.degrees(np.arctan2(np.linalg.norm(v, axis=-1) / 2.0, c))


def _stats(x: np.ndarray) -> tuple[float, float]:
    x = x[np.isfinite(x)]
    if not x.size:
        return math.nan, math.nan
    return float(np.median(x)), float(np.sqrt(np.mean(x * x)))


def _best_anchor(rms_by_anchor: np.ndarray, members: np.ndarray, can_anchor: np.ndarray,
                 tol: float, diameter: float) -> int | None:
    """The anchor among `members` that puts the most of them within `tol` (ties: the
    smallest sum of their RMS, then the first); None when no member can anchor."""
    n = len(rms_by_anchor)
    rows = [(int(np.count_nonzero(rms_by_anchor[a, members] < tol)),
             float(np.nansum(rms_by_anchor[a, members])), int(a))
            for a in members if can_anchor[a]]
    if not rows:
        return None
    most = max(r[0] for r in rows)
    top = [r for r in rows if r[0] == most]
    least = min(r[1] for r in top)
    # totals within round-off (1e-9 D per fragment) tie: the first in ground-truth order
    return min((r for r in top if r[1] <= least + 1e-9 * diameter * n), key=lambda r: r[2])[2]


def score_assembly(ground_truth: dict, transforms: dict, *, source: str = "") -> Score:
    """Score predicted fragment poses against the ground truth.

    Parameters
    ----------
    ground_truth : dict
        A ``ground_truth.json`` of :mod:`refit3d.synth`: ``diameter`` and ``pieces``, each
        with ``name``, ``pose`` (4x4, file coordinates -> object frame) and
        ``sample_points`` (file coordinates).
    transforms : dict
        The ``transforms.json`` contract (DESIGN.md): ``fragments``, each with ``name``,
        ``transform`` (4x4, file coordinates -> assembled frame), ``placed`` and, optionally,
        ``component`` (an integer; absent or null: all placed fragments are one component).
        Fragments are matched to ground-truth pieces by name; extra fragments are ignored.
    source : str
        Name of the transforms file (or other origin), used in messages.

    Returns
    -------
    Score

    Raises
    ------
    InputError
        A ground-truth piece has no fragment of that name in `transforms`, a transform is
        not a finite 4x4 matrix, a component is not an integer, or either dict lacks a
        required key.

    Notes
    -----
    **Anchor rule.** The assembled frame is arbitrary, so every placed fragment ``a`` is
    tried as the anchor: ``S_a = G_a T_a^{-1}`` (``G`` the true pose) maps the assembled
    frame onto the object frame, and every placed fragment ``i`` is predicted at
    ``S_a T_i``. Fragment ``i`` is correct when the RMS over its sample points ``p`` of
    ``|S_a T_i p - G_i p|`` is below 1 % of the diameter. The anchor with the most correct
    fragments wins (ties: the smallest sum of RMS over the placed fragments, then the first
    in ground-truth order). One global anchor serves all fragments, also those the
    reassembly put in different components: a component placed inconsistently with the
    anchor's counts as wrong. Unplaced fragments are wrong and have NaN errors (left out of
    medians and RMSEs, counted in part accuracy).

    **Misplaced.** The same rule inside each component, with 5 % of the diameter as the bar
    (``MISPLACED_TOLERANCE``): a fragment the assembly put more than that off the rest of
    its own component is misplaced. This counts what a false join counts, also where a
    placement without a join (:mod:`refit3d.place`) made the error.
    """
    where = source or "transforms"
    try:
        diameter = float(ground_truth["diameter"])
        gt_pieces = list(ground_truth["pieces"])
    except (KeyError, TypeError, ValueError):
        raise InputError("ground truth: expected keys 'diameter' and 'pieces'") from None
    if not gt_pieces or not math.isfinite(diameter) or diameter <= 0:
        raise InputError("ground truth: no pieces or a non-positive diameter")
    frags = transforms.get("fragments") if isinstance(transforms, dict) else None
    if not isinstance(frags, list):
        raise InputError(f"{where}: expected a 'fragments' list")
    by_name: dict[str, dict] = {}
    for k, f in enumerate(frags):
        if not isinstance(f, dict) or "name" not in f:
            raise InputError(f"{where}: fragments[{k}] has no 'name'")
        by_name[str(f["name"])] = f

    names, poses_gt, samples, poses, placed, components = [], [], [], [], [], []
    for p in gt_pieces:
        try:
            name = str(p["name"])
            g = _matrix(p["pose"], (4, 4), f"ground truth: pose of {name}")
            s = np.asarray(p["sample_points"], dtype=np.float64).reshape(-1, 3)
        except (KeyError, TypeError, ValueError):
            raise InputError("ground truth: every piece needs 'name', 'pose' and "
                             "'sample_points'") from None
        if name not in by_name:
            have = ", ".join(sorted(by_name)[:5]) or "none"
            raise InputError(f"{where}: no fragment named {name!r} (fragments: {have})")
        f = by_name[name]
        ok = f.get("placed", True)
        if not isinstance(ok, bool):
            raise InputError(f"{where}: 'placed' of {name} must be true or false, got {ok!r}")
        t = _matrix(f.get("transform"), (4, 4), f"{where}: transform of {name}") if ok \
            else np.eye(4)
        comp = f.get("component")
        comp = 0 if comp is None else comp
        if isinstance(comp, bool) or not isinstance(comp, numbers.Integral):
            raise InputError(f"{where}: 'component' of {name} must be an integer, got {comp!r}")
        names.append(name)
        poses_gt.append(g)
        samples.append(s)
        poses.append(t)
        placed.append(ok)
        components.append(int(comp))
    n = len(names)
    component = np.array(components, dtype=np.int64)
    G, T = np.stack(poses_gt), np.stack(poses)
    placed_arr = np.array(placed, dtype=bool)
    tol = PART_TOLERANCE * diameter

    def apply(m: np.ndarray, pts: np.ndarray) -> np.ndarray:
        return pts @ m[:3, :3].T + m[:3, 3]

    truth = [apply(G[i], samples[i]) for i in range(n)]
    # rms[a, i]: fragment i's sample-point RMS with fragment a as the anchor (NaN: unplaced)
    rms_by_anchor = np.full((n, n), np.nan)
    can_anchor = np.zeros(n, dtype=bool)
    for a in np.flatnonzero(placed_arr):
        try:
            s_a = G[a] @ np.linalg.inv(T[a])
        except np.linalg.LinAlgError:
            continue
        can_anchor[a] = True
        for i in np.flatnonzero(placed_arr):
            d = apply(s_a @ T[i], samples[i]) - truth[i]
            rms_by_anchor[a, i] = math.sqrt(float(np.mean(np.sum(d * d, axis=1))))
    anchor = _best_anchor(rms_by_anchor, np.flatnonzero(placed_arr), can_anchor, tol, diameter)
    best_rms = None if anchor is None else rms_by_anchor[anchor].copy()
    misplaced = np.zeros(n, dtype=bool)
    bar = MISPLACED_TOLERANCE * diameter
    for c in np.unique(component[placed_arr]):
        members = np.flatnonzero(placed_arr & (component == c))
        a = _best_anchor(rms_by_anchor, members, can_anchor, bar, diameter)
        if a is not None:
            misplaced[members] = rms_by_anchor[a, members] >= bar  # NaN (no points): no

    rot = np.full(n, np.nan)
    trans = np.full(n, np.nan)
    rms = np.full(n, np.nan) if best_rms is None else best_rms
    if anchor is not None:
        s_a = G[anchor] @ np.linalg.inv(T[anchor])
        for i in np.flatnonzero(placed_arr):
            m = s_a @ T[i]
            rot[i] = _rotation_angle_deg(m[:3, :3] @ G[i][:3, :3].T)
            c = samples[i].mean(axis=0) if len(samples[i]) else np.zeros(3)
            trans[i] = float(np.linalg.norm(apply(m, c[None])[0] - apply(G[i], c[None])[0]))
    correct = placed_arr & (np.nan_to_num(rms, nan=np.inf) < tol)
    med_r, rmse_r = _stats(rot)
    med_t, rmse_t = _stats(trans)
    return Score(
        names=tuple(names), placed=placed_arr, rotation_error_deg=rot, translation_error=trans,
        rms=rms, correct=correct, part_accuracy=float(correct.sum() / n), misplaced=misplaced,
        median_rotation_error=med_r, rmse_rotation_error=rmse_r,
        median_translation_error=med_t, rmse_translation_error=rmse_t,
        n_placed=int(placed_arr.sum()), anchor=None if anchor is None else names[anchor],
        diameter=diameter, tolerance=tol,
    )


def boundary_prf(predicted_indices: object, true_indices: object, points: np.ndarray, *,
                 tol: float) -> tuple[float, float, float]:
    """Precision, recall and F1 of a predicted boundary point set, with a distance tolerance.

    A predicted point is a true positive when a true boundary point lies within `tol` of it;
    a true point is recalled when a predicted point lies within `tol` of it (kd-trees).

    Parameters
    ----------
    predicted_indices, true_indices : array_like of int
        Indices into `points` (duplicates ignored).
    points : ndarray of shape (N, 3), float64
        The fragment's points.
    tol : float
        Distance tolerance (> 0), typically the spacing ``h``.

    Returns
    -------
    precision, recall, f1 : float
        Precision is 0 when nothing is predicted, recall 0 when nothing is recalled; both 1
        when both sets are empty. F1 is their harmonic mean (0 when both are 0).

    Raises
    ------
    InputError
        An index out of range, non-integer indices, or `tol` not positive.
    """
    from refit3d._validate import as_points

    pts = as_points(points, name="points")
    if not (math.isfinite(tol) and tol > 0):
        raise InputError(f"tol: expected a positive distance, got {tol!r}")

    def idx(x: object, what: str) -> np.ndarray:
        a = np.asarray(x)
        if a.size == 0:
            return np.empty(0, dtype=np.int64)
        if a.ndim != 1 or not np.issubdtype(a.dtype, np.integer):
            raise InputError(f"{what}: expected a 1-D array of integer indices, got "
                             f"{a.dtype} of shape {a.shape}")
        if a.min() < 0 or a.max() >= len(pts):
            raise InputError(f"{what}: indices must lie in [0, {len(pts)}), got "
                             f"[{a.min()}, {a.max()}]")
        return np.unique(a)

    pi, ti = idx(predicted_indices, "predicted_indices"), idx(true_indices, "true_indices")
    if not len(pi) and not len(ti):
        return 1.0, 1.0, 1.0
    if not len(pi) or not len(ti):
        return 0.0, 0.0, 0.0
    bound = np.nextafter(tol, np.inf)  # the kd-tree bound is strict; tol itself counts
    d_pred = cKDTree(pts[ti]).query(pts[pi], distance_upper_bound=bound, workers=-1)[0]
    d_true = cKDTree(pts[pi]).query(pts[ti], distance_upper_bound=bound, workers=-1)[0]
    precision = float(np.mean(d_pred <= tol))
    recall = float(np.mean(d_true <= tol))
    f1 = 0.0 if precision + recall == 0 else 2 * precision * recall / (precision + recall)
    return precision, recall, float(f1)
