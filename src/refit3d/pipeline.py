"""Orchestration: boundary -> contour -> curve -> match -> align -> assemble (DESIGN.md).

This is the one place that chains the stages; every stage is a module of pure functions.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

__all__ = ["FragmentFeatures", "Join", "Params", "Reassembly"]


@dataclass(frozen=True)
class Params:
    """Every parameter of a run. ``None`` means: derive it from the data (multiples of h)."""

    k: int | None = None
    sigma: float | None = None
    jobs: int = 0
    seed: int = 0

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
