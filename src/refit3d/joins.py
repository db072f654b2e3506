"""Candidate joins between two fragments: proposals, alignment, verification (paper 2.2).

For every pair of contour curves of two fragments, station pairs whose signed geodesic
curvatures are "the same character" (eq 14 on kappa_g, which mates share with opposite
signs) propose rigid motions from their Darboux frames (:mod:`refit3d.seam`); the proposals
best supported near their station are polished so that the edges meet and the surfaces
continue each other, and verified (:mod:`refit3d.align`). The fuzzy LCS of eq 15 of the two
(kappa, tau) feature strings along each aligned seam gives the paper's L and xi.
:func:`exclusive` then lets each stretch of a contour mate with one fragment only.

Every length is a multiple of the point spacing ``h``; every transform maps the second
fragment (b) into the frame of the first (a).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from refit3d.align import Verification, VerifyThresholds, add_ridge, small_motion
from refit3d.neighbors import plane_normals, surface_noise

if TYPE_CHECKING:
    from refit3d.io import Fragment
    from refit3d.pipeline import FragmentFeatures
    from refit3d.seam import SeamSide

__all__ = [
    "Join",
    "parameters",
    "MatchData",
    "candidate_joins",
    "check_points",
    "claimed_by",
    "crowding_at",
    "fill_terms",
    "seam_crowding",
    "seam_deviation",
    "slide_test",
    "with_set_crowding",
    "contacts",
    "content_key",
    "exclusive",
    "feature_scale",
    "match_data",
    "polish_assembly",
    "section_reason",
    "section_seam",
    "seam_stations",
    "swap",
    "verify_edges",
]

#: Most points of a fragment used for the overlap and collision checks.
MAX_CHECK_POINTS = 6000
#: Gauss-Newton steps of :func:`polish_assembly`, and steps between its contact searches.
POLISH_ITERATIONS = 12
POLISH_RECONTACT = 4
#: :func:`polish_assembly` stops once no fragment moves more than this many spacings h in a
#: step (nor turns more than a tenth of it in radians).
POLISH_SETTLED_H = 1e-5
#: :func:`polish_assembly` pairs each fragment's points with the other's within this many
#: spacings (``plane_radius`` of :func:`refit3d.seam.seam_rows`), in the symmetric
#: objective. Against the other's tangent plane (the pairwise polish), points up to d across
#: the seam of a surface curving by kappa turn the hinge by up to about ``kappa d / 2`` (a
#: cylinder of radius 40 h: 0.89 degrees with pairs up to 1.5 h, 2.78 with 5 h); the
#: symmetric objective is unbiased on it, so it can take points from farther across, and
#: they fix the hinge better. Replays of 31 generator vessels of 12 pieces (BENCHMARKS.md,
#: thirty-first session's design measurements): 0.933 -> 0.960 part accuracy, no false
#: join; the plates at 0.2 % (seeds 0, 1, 2) 0.417 / 0.917 / 0.333 -> 0.667 / 0.917 /
#: 0.917 with 3 h, the vase at 0.2 % (seed 1) 1.000 -> 0.917; with 5 h the vases at 0.2 %
#: fell to 0.833 (seeds 0 and 1).
ASSEMBLY_PLANE_RADIUS_H = 3.0
#: Whether :func:`polish_assembly` weighs its surface pairs robustly (``robust`` of
#: :func:`refit3d.seam.seam_rows`: pairs whose normals disagree, or that lie far off the
#: other's surface, count less). A crease within a few spacings of a seam turns the hinge
#: otherwise (a flat sheet against one creased by 20 degrees 1-2 h from the seam: 0.9-5.6
#: degrees, 0.08-0.14 with the weights), but on the benchmarks the weights did not pay
#: (BENCHMARKS.md, thirty-second session): 12 pieces at noise 0.2 % 0.906 -> 0.933 (the
#: vase 0.917 -> 1.000, the bowl 0.778 -> 0.861, the plate 0.833 -> 0.806), at 0.05 % 0.994
#: as before; 24 pieces of 100,000 points at 0.2 % the vase 0.583 -> 0.569 and the plate
#: 0.306 -> 0.250; held-out plane cuts 0.216 -> 0.217 with 5 -> 6 false joins (the bracket
#: 2 -> 4, the flask 2 -> 1), jagged fractures the same 28 results; so they stay off.
ASSEMBLY_ROBUST = False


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
    check : str
        The test that decided, for programs: ``"accepted"``, a test of
        :func:`refit3d.align.verify_join` (:class:`refit3d.align.Verification`), or
        ``"smooth"`` (the seam runs along a smooth stretch), ``"section"`` (the seam is a
        cross-section of its surfaces: :func:`section_seam`), ``"evidence"`` (score below
        ``MIN_SCORE``), ``"rival"`` (:func:`exclusive`); after assembly
        (:func:`refit3d.pipeline.reassemble`) also ``"corroborated"`` (a weak join accepted
        because a second seam corroborates it), ``"uncorroborated"``, ``"refuted"`` (it
        contradicts a first assembly of the candidates: it would move a fragment that
        assembly placed, or lay one it left out over a placed one), ``"displaced"`` (the
        only join of a fragment that meets nothing else there, which fits the rest of its
        component better elsewhere: :func:`refit3d.pipeline._displaced_leaves`),
        ``"unused"`` and ``"placed"`` (a fragment, or a component, that the assembly left
        apart, placed against a component's free outline:
        :func:`refit3d.place.place_left_out`);
        ``"rejected"`` for a rejected join built without a code.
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
    check: str = "accepted"

    def __post_init__(self) -> None:
        if not self.accepted and self.check == "accepted":  # rejected without a code
            object.__setattr__(self, "check", "rejected")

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
            "check": self.check,
            "transform": np.asarray(self.transform, dtype=float).tolist(),
            "evidence": {k: (float(v) if isinstance(v, (np.floating, float)) else v)
                         for k, v in self.evidence.items()},
        }
        return d


#: Station pairs propose motions where they are "the same character" (eq 14) in the signed
#: geodesic curvature kappa_g (:func:`refit3d.seam.geodesic_curvature`): across a seam
#: ``kappa_g`` of one contour is minus the other's, so a pair qualifies when
#: ``|kappa_g,a + kappa_g,b|`` is below this many robust spreads of kappa_g over the two
#: fragments' contours. Of the per-station descriptors measured (``python -m benchmarks
#: descriptors``), kappa_g agrees best across true seams: at 1 spread it keeps 91 % of the
#: mating station pairs and 44 % of random ones. Against the earlier filter (the paper's
#: (kappa, tau) at 2 spreads), on 12-piece vessels (25 runs), it raised part accuracy from
#: 0.46 to 0.49 and cut false joins from 40 to 31.
PAIR_EPS = 1.0
#: Most station pairs per curve pair that propose a motion (evenly thinned beyond).
MAX_STATION_PAIRS = 4000
#: Verification thresholds (:class:`refit3d.align.VerifyThresholds`), with the jigsaw-fill
#: tolerance widened to what true joins of the synthetic vessels show after alignment
#: (median fill error 0.05-0.10 at noise 0.05% of the diameter), and the two surfaces on
#: opposite sides of the seam along 85 % of it: of the accepted candidates in 51 cached runs
#: (generator vessels of 6-24 pieces at noise 0.05-0.2 % of D, held-out objects cut by
#: planes and by jagged fractures), 2 of 394 true ones lie under 0.85 (the lowest 0.74, the
#: 5th percentile 0.96), and 109 of 1,571 wrong ones, among them two arcs of one circle on
#: a spherical bowl laid together (0.84).
VERIFY_THRESHOLDS = VerifyThresholds(max_fill_error=0.12, min_fill_ok=0.7,
                                     min_side_fraction=0.85)
#: A proposal's local soft support (:func:`refit3d.seam.rank_motions`) weighs each of b's
#: stations by ``exp(-(d / (RANK_TOL_H h))^2)``, d its distance to a's contour.
RANK_TOL_H = 1.0
#: A proposal's support counts b's stations within this many stations (spacings) of the
#: station that proposed it (:func:`refit3d.seam.rank_motions`).
SUPPORT_WINDOW_H = 15
#: Proposals closer than this many h (mean displacement of the moving contour) are one.
MOTION_SEPARATION_H = 10.0
#: Proposals per curve pair, best support first, polished and verified. Each is polished
#: straight from its frame motion: contour ICP first (the earlier design) pulled good
#: proposals off as often as it improved them (12-piece bowl: a proposal within 3 % of the
#: diameter of the truth for 18 of 20 true pairs; after contour ICP and re-ranking, for 11).
VERIFIED_PER_CURVE_PAIR = 10
#: Of those, the ``RANKED_VERIFIED`` best-supported proposals are verified as they rank; the
#: others are the best, by :func:`refit3d.seam.seam_support` after ``SCREEN_STEPS``
#: polish steps, of the next ``PROPOSALS_PER_CURVE_PAIR - RANKED_VERIFIED`` ranked ones. A
#: true proposal often ranks below the tenth (flat plates: wrong placements lie along the
#: other contour as closely as the true one, until the surfaces pull them apart), and
#: polishing and verifying all 30 tripled the matching time. True pairs (12 pieces, 5
#: shapes, noise 0.05 and 0.2 %, seeds 0-1: 20 vessels, pairs sharing 20 h or more of seam)
#: with an accepted true join: the ten best-ranked 0.584, all thirty 0.619, this screen
#: 0.610. Replayed through the assembly (those shapes and noises, seeds 0-3: 40 vessels),
#: part accuracy 0.694 -> 0.712 with no false join; verifying 15 (8 as ranked) gave 0.719,
#: all 30 0.748 for three times the matching time (one-off runs, BENCHMARKS.md, eighth
#: session's design measurements).
PROPOSALS_PER_CURVE_PAIR = 30
RANKED_VERIFIED = 5
#: Of the ``PROPOSALS_PER_CURVE_PAIR``, at most this many proposed by two stations that both
#: lie on smooth stretches (``MatchData.smooth``). Two such stretches of one radius (a rim
#: on a rim, flipped over) fit each other at every slide along them: one ambiguity, which
#: the verification rejects, but one that yields a distinct proposal every
#: ``MOTION_SEPARATION_H`` spacings, so it takes more of the list the denser the scan. A
#: bowl broken in two at 80,000 points (seeds 0-2) found no join: its true proposal ranked
#: 55th behind the slides of the rims (local soft supports 29.5-30.3 against 26.4), all ten
#: verified were rim joins; at 30,000 points it joined. With the cap it joins at 80,000
#: and 150,000 points. The cap is the number verified, not zero: a bowl's true seams run
#: along smooth stretches too, and leaving such proposals out cost 6-piece bowls 0.889 ->
#: 0.722 at 0.2 % noise and a false join at 0.1 % (fourteenth session's design
#: measurements). The proposals that the cap passed over but the plain list held follow
#: the capped list (:func:`refit3d.seam.rank_motions`), so that the cap only adds: with it
#: alone a 12-piece plate at 100,000 points and 0.2 % noise lost a true join and a
#: component was placed 54 degrees off (part accuracy 1.00 -> 0.67). A cost: a bowl broken
#: in two at 1,000,000 points, which the cap alone joined, finds no join again (presumably
#: the plain list's slides take the screen's places; twenty-first session's design
#: measurements, BENCHMARKS.md).
SMOOTH_PROPOSALS = 10
#: Of the proposals appended from the plain list, this many (the best by seam support after
#: ``SCREEN_STEPS`` polish steps) are verified on top of ``VERIFIED_PER_CURVE_PAIR``. They
#: are the slides of smooth stretches that the cap passed over, and in the capped list's
#: screen they would take its places: a bowl broken in two at 1,000,000 points ranked its
#: true proposal 17th (of 50: 30 capped, 20 appended) and 8th in that screen, behind five
#: appended rim slides, and found no join.
APPENDED_VERIFIED = 2
SCREEN_STEPS = 2
#: Most Gauss-Newton steps of each proposal's polish (:func:`refit3d.seam.polish_sides`).
POLISH_STEPS = 15
#: Two contours coincide where they pass within this many h (mating contours lie about
#: 1.2 h apart: each runs about half a spacing inside its own fragment).
SEAM_TOL_H = 2.0
#: A station is on a smooth stretch when the curve within ``SMOOTH_WINDOW_H * h`` of it on
#: either side deviates from a circle by less than ``SMOOTH_DEV_H * h`` (measured on the
#: synthetic vessels: 24-43 % of the rim stations of 12-piece bowls, plates and jars, all of
#: a vase's, 3-8 % of the fracture stations); a seam with more than ``MAX_SMOOTH_SEAM`` of
#: its stations on smooth stretches is ambiguous, unless its shaped (not smooth) part alone
#: is at least ``MIN_SHAPED_SEAM_H`` spacings long: the shape locks the fit. A long, gently
#: wiggling fracture, such as that of a plate broken in three, has long smooth stretches
#: (the mixed-folder test's plate needs the clause). It costs: on 12 pieces (20 runs) false
#: joins rose from 25 to 28 with it, part accuracy 0.617 -> 0.608 (one-off A/B runs,
#: BENCHMARKS.md, third session's design measurements).
SMOOTH_WINDOW_H = 15.0
SMOOTH_DEV_H = 0.3
MAX_SMOOTH_SEAM = 0.4
MIN_SHAPED_SEAM_H = 25.0
#: A seam along the rim on one side only is no rim seam when under this fraction of the
#: other side's stations are smooth or rim (:func:`rim_seam`).
RIM_SHAPED_MATE = 0.1
#: A seam whose stations deviate from a circle by less than this many h is ambiguous.
MIN_SEAM_DEVIATION_H = 0.5
#: A smooth seam (either test above) is ambiguous only if the join can slide along it:
#: slid ``SLIDE_H`` spacings along itself either way (:func:`refit3d.seam.slide_return`),
#: the polish must pull it at least ``MIN_SLIDE_RETURN`` of the way back, both times, for
#: the join to stand (what pulls is mostly the seam's own departure from its circle and
#: the outlines where they part at its ends; the surfaces beside it pull little).
#: Only a join that scores at least ``MIN_LOCKED_SCORE`` is tried so (twice the least score
#: of a join, the bar a join uncorroborated by a second seam must clear in the assembly,
#: :data:`refit3d.pipeline.MIN_UNCORROBORATED_SCORE`): a wrong fit along a smooth stretch
#: is as locked in its own local optimum as a true one, and only strong evidence tells them
#: apart. On the 12-piece bowl and plate of seed 0 (noise 0.05 %), tried without the score
#: bar on every smooth-seam candidate (about 260, all wrong rim joins but two), every one
#: stayed slid (-0.22 to 0.05 back); true joins of
#: plane cuts across the bunny range scans came back 0.58-0.94, and the generated vessels'
#: benchmark did not change (BENCHMARKS.md, sixteenth session's design measurements).
SLIDE_H = 5.0
MIN_SLIDE_RETURN = 0.5
MIN_LOCKED_SCORE = 20.0
#: A smooth seam is also held, whatever its score (from ``MIN_SCORE``), by the surfaces
#: beside it: when, slid ``SLIDE_H`` spacings along it either way, the surface of each
#: fragment within ``DEPARTURE_RADIUS_H`` spacings of the seam leaves itself by at least
#: ``MIN_SLIDE_DEPARTURE`` times its own scatter (:func:`refit3d.seam.slide_departure`).
#: A rim on a surface of revolution slides onto itself; a plane cut across a generic
#: surface (a clean break of a scanned part) does not, and its join stands or falls by its
#: score and, in the assembly, by corroboration, as a join along a shaped seam does. On
#: the cached candidates of 36 12-piece vessels (5 shapes, noise 0 to 0.2 % of D) and of
#: the bunny scan bun045.ply cut in 8 by planes (3 seeds): of the smooth-seam candidates
#: that scored at least ``MIN_LOCKED_SCORE`` and slid, the vessels' 240 wrong ones (rim
#: joins) departed at most 1.33, their 9 true ones 0-4.63, the plane cuts' 8 true ones
#: 3.66-8.43 and 4 wrong ones (the true join slid 3-15 h along its cut) 3.4-7.8. Below
#: that score some wrong vessel joins along smooth stretches of fracture depart as far
#: as true ones; replayed through the assembly, the vessels came out as before (49
#: candidates let through, no false join) and bun045.ply from 0.292 to 0.583 (0.417 with
#: the test from ``MIN_LOCKED_SCORE`` only; twentieth session's design measurements,
#: BENCHMARKS.md).
MIN_SLIDE_DEPARTURE = 3.0
DEPARTURE_RADIUS_H = 10.0
#: A seam is a cross-section of its surfaces, and its shape theirs rather than the break's, when
#: on both sides a motion that keeps the surface within ``DEPARTURE_RADIUS_H`` spacings of the
#: seam on itself (departing less than ``MIN_SLIDE_DEPARTURE``) moves the seam square across
#: itself: the median ``cos^2`` of its angle to the seam's tangent under
#: ``MAX_SECTION_ALIGNMENT``, within about 4 degrees of square
#: (:func:`refit3d.seam.section_departure`). Such a seam (over at least half its stations)
#: matches every section of the same surface: a bent sheet's profile at one of the part's own
#: edges fits the profile at the other, and a vessel cut through its axis fits any other such
#: cut. On the verified candidates of 35 cached generator vessels (31 of 12 pieces at 30,000
#: points, 4 of 24 at 100,000; noise 0.05-0.2 % of D) the 552 true ones had at least 0.020; on
#: those of 19 cached held-out runs (``python -m benchmarks heldout``: the bent bracket 5, the
#: dome 5, the cup 3, the flask 2, the tube 2, and the bunny scans cut by planes 2), 2 of the 106
#: true ones were under 0.005 (0.0045 and 0.0030, plane cuts through the axis of the cup and of
#: the flask), the next 0.022. Under it: the bracket's 5 wrong joins of one edge profile onto the
#: other (scores 14.6-40, 0.53 D off) at 0.0002-0.0039, the tube's wrong bridge (17.4, 0.97 D
#: off) and 6 wrong joins of the dome (twenty-ninth session's design measurements,
#: BENCHMARKS.md). A seam whose square part is only half of it, the rest shaped (a notch in a
#: straight cut of a plate), may still count as a section: the median lets up to half of the
#: stations turn (a review's example; not seen in the runs).
MAX_SECTION_ALIGNMENT = 0.005
#: The seam residual that halves a join's score, in h (:func:`_score`).
RMS_SCALE_H = 0.5
#: A step between the two surfaces at the seam of ``STEP_FLOOR_H`` h plus ``STEP_SCATTER``
#: times the points' scatter about them halves a join's score (:func:`_score`). True joins
#: lie within a fraction of it: on the accepted candidates of 49 cached 12-piece synthetic
#: vessels (5 shapes; noise 0, 0.05 and 0.2 % of D; 600 true, 3705 wrong), 95 % of the
#: true joins' steps were within 0.43 / 0.32 / 0.26 of it by noise level, the wrong ones'
#: median 0.89 / 0.51 / 0.23. Replayed through the assembly (the step computed on the
#: cached candidates), part accuracy 0.690 -> 0.736 with no false join (noise 0: 0.593 ->
#: 0.778, 0.05 %: 0.858 -> 0.875, 0.2 %: 0.567 -> 0.579); ``STEP_SCATTER`` 1 gave 0.696
#: (0.2 %: 0.508, true joins' scores fall near the thresholds), 3 gave 0.704, a hard
#: rejection above 1 (scatter factor 1) 0.699 with one false join. In the 12-piece
#: benchmark false joins rose from 1 to 4 (bowls at 0.1 and 0.2 %, where the step is
#: within the noise; one-off replays and runs, BENCHMARKS.md, ninth session's design
#: measurements).
STEP_FLOOR_H = 0.05
STEP_SCATTER = 2.0
#: A kink between the two surfaces at the seam, the angle of their normals beyond 1.5 times the bend
#: the surfaces show on their own (``bend_excess_deg`` of :func:`refit3d.align.verify_join`), of
#: ``BEND_FLOOR_DEG`` plus ``BEND_SCATTER`` times ``normal_noise_deg`` (``atan(scatter / r)``, the
#: points' scatter about the surfaces over the radius ``r`` of the continuity discs: a scale of how
#: much the noise tilts the normals, not the statistical error of a disc's fitted normal) halves a
#: join's score (:func:`_score`). Verification refuses only kinks over 25 degrees
#: (``max_normal_angle``), yet true joins stay within a few: on the accepted candidates of 35 cached
#: generator vessels (31 of 12 pieces at 30,000 points, 4 of 24 at 100,000; noise 0.05-0.2 % of D)
#: the 99th percentile of the true ones' excess was 0.8 / 2.6 / 3.1 degrees at 0.05 / 0.1 / 0.2 %
#: noise, while a quarter of the wrong ones (461 of 3929) had more than 3; on the bent bracket cut
#: by planes (``python -m benchmarks heldout``, 0.1 %, seed 0) a half turn about the bend (33.3,
#: 0.24 D off) outscored the true join of the same pair (30.2) with a kink of 4.4 degrees against
#: -0.9. The factor (the discs' radius taken as 4 h) raised the AUC of the score (true against
#: wrong) from 0.896 to 0.904 on those candidates (4481; 2 true ones fell under ``MIN_SCORE``, and
#: 509 wrong ones) and from 0.850 to 0.866 on those of 75 cached held-out runs (831; 2 and 154);
#: floors of 1-3 degrees and factors of 1-3 gave 0.900-0.905 and 0.851-0.870. Replayed through the
#: assembly, the plane cuts of the held-out objects (56 runs) went from 17 false joins to 7 (the
#: bracket 12 to 5, part accuracy 0.199 -> 0.208), the 35 generator vessels kept none, two plates
#: lost part accuracy (1.000 -> 0.833, 0.667 -> 0.417: other true joins taken first, then a
#: component a little off or not placed) and a vase gained (0.917 -> 1.000; thirtieth session's
#: design measurements, BENCHMARKS.md). It costs true joins along a crease of the object (where a
#: jar's flat base meets its wall), where the normals part by more than either surface predicts on
#: its own, as they would at a hinge: the jar in 12 pieces at 0.2 % (seed 2) lost such a join (kink
#: 17.9 degrees, 23.7 -> under ``MIN_SCORE``) and four fragments with it (1.000 -> 0.583). Seams
#: along a crease are rare: of the 552 true joins surveyed, 2 had kinks over 5 degrees (one seam of
#: a vase, along a crease, at two noise levels).
BEND_FLOOR_DEG = 2.0
BEND_SCATTER = 2.0
#: Least score of an accepted join: the equivalent of 10 spacings of seam that fit
#: exactly (:func:`_score`). Below it a fit is too short to tell a join from a
#: coincidence. On the candidates of five 12-piece vessels that survive :func:`exclusive`,
#: it rejected 15 of 34 false joins and 1 of 59 true ones; in reassembly (12 pieces, 5
#: shapes x 2 noise levels x 2 seeds) false joins fell from 28 to 21, part accuracy
#: 0.608 -> 0.596 (one-off A/B runs, BENCHMARKS.md, third session's design measurements).
MIN_SCORE = 10.0


@dataclass(frozen=True, eq=False)
class MatchData:
    """What pairwise matching needs of one fragment: small enough to send to workers."""

    h: float
    curves: list
    frames: list  # per curve (M, 3, 3) Darboux frames (t, w, n), refit3d.seam
    edges: list  # per curve (M, 3) stations moved out onto the fragment's edge
    smooth: list  # per curve (M,) bool: station on a smooth circular stretch (a rim?)
    points: np.ndarray  # (P, 3) voxel-subsampled points for overlap / collision checks
    normals: np.ndarray  # (P, 3)
    rim: list = field(default_factory=list)  # per curve (M,) bool, by with_rims; [] = unknown
    # spacing of `points` relative to one per h voxel (check_points): above 1 for dense scans
    check_scale: float = 1.0
    # how much fuller the thinned points fill a disc at a seam than inside (seam_crowding)
    crowding: float = 1.0
    # whether `crowding` was measured on the fragment (seam_crowding), or is a stand-in
    crowding_measured: bool = True


def _voxel_subsample(points: np.ndarray, size: float) -> np.ndarray:
    """Indices of one point per voxel of `size` (the one nearest the voxel centre), sorted:
    independent of the order of the points."""
    size = max(size, 1e-12)
    lo = points.min(axis=0)
    cell = np.floor((points - lo) / size)
    off = np.linalg.norm(points - lo - (cell + 0.5) * size, axis=1)
    keys = np.ascontiguousarray(cell.astype(np.int64))
    order = np.lexsort((off, keys[:, 2], keys[:, 1], keys[:, 0]))
    k = keys[order]
    first = np.ones(len(order), dtype=bool)
    first[1:] = np.any(k[1:] != k[:-1], axis=1)
    return np.sort(order[first])


def _point_hash(points: np.ndarray) -> np.ndarray:
    """A pseudo-random uint64 per point from its coordinates' bits (splitmix64 of each)."""
    x = np.ascontiguousarray(points, dtype=np.float64).view(np.uint64)
    out = np.zeros(len(points), dtype=np.uint64)
    with np.errstate(over="ignore"):
        for c in range(x.shape[1]):
            z = x[:, c] + out + np.uint64(0x9E3779B97F4A7C15)
            z = (z ^ (z >> np.uint64(30))) * np.uint64(0xBF58476D1CE4E5B9)
            z = (z ^ (z >> np.uint64(27))) * np.uint64(0x94D049BB133111EB)
            out = z ^ (z >> np.uint64(31))
    return out


def check_points(points: np.ndarray, h: float, max_points: int) -> tuple[np.ndarray, float]:
    """The points that the overlap, collision and fill checks use: one per ``h`` voxel,
    thinned evenly to at most `max_points` for a dense scan.

    The thinning keeps the points of smallest :func:`_point_hash` (a function of the
    points, not of their order), so it keeps the same fraction everywhere, the fragment's
    edge included; growing the voxel instead (the earlier method) kept a point for every
    voxel the edge cuts, so the outlines of dense scans looked denser than the inside and
    true joins failed the jigsaw fit (a bowl broken in two, 160,000 points: fill 2.4 at the
    true pose, 1.1 at 30,000 points).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        A fragment's points (centred, :func:`refit3d.pipeline.centred`).
    h : float
        Its point spacing, coordinate units.
    max_points : int

    Returns
    -------
    indices : ndarray of shape (P,), int64
        Sorted indices into `points`.
    scale : float
        The spacing of those points relative to one per ``h`` voxel, >= 1:
        ``sqrt(voxels / P)``.
    """
    idx = _voxel_subsample(points, h)
    if len(idx) <= max_points:
        return idx, 1.0
    keep = np.argsort(_point_hash(points[idx]), kind="stable")[:max_points]
    return np.sort(idx[keep]), float(np.sqrt(len(idx) / max_points))


def seam_crowding(points: np.ndarray, edges: np.ndarray, h: float, max_points: int, *,
                  radius: float) -> float:
    """How much fuller two fragments' check points fill a disc at their seam than one's do
    inside, measured on the fragment itself.

    Each fragment is thinned on its own (:func:`check_points`, one point per voxel it
    occupies), so where two fragments meet, the voxels the seam cuts keep a point of each
    and the union is denser than either inside: at the true poses of the 18 true pairs of
    a 12-piece plate (30,000 points, noise 0.2 % of D) the discs at the seam held 1.16-1.30
    times a full disc (the jigsaw fit of :func:`refit3d.align.verify_join` expects 1), and
    15 of the 18 failed the fit there. The fragment's points are cut in two by the plane
    through their median across their longest axis, each half thinned on its own, and at
    the cut (stations on it, farther than ``radius + h`` from the fragment's edge
    stations) the discs of radius `radius` hold ``mean(count of the two halves) /
    mean(count of the whole thinned as one)`` times as many points: the factor returned,
    at least 1 (below is sampling noise). NaN when it cannot be measured: fewer than 20
    points, a half of fewer than 10, or fewer than 5 stations on the cut away from the
    edges (:func:`with_set_crowding` then gives the fragment the set's median). The
    crowding is an excess along the seam, so in a disc of another radius it scales
    inversely with the radius (:func:`crowding_at`).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        The fragment's points.
    edges : ndarray of shape (M, 3)
        Its edge stations (:func:`refit3d.seam.edge_stations`), all curves.
    h : float
        Point spacing, coordinate units.
    max_points : int
        As for :func:`check_points`.
    radius : float
        The jigsaw fit's disc radius, coordinate units.
    """
    from scipy.spatial import cKDTree

    if len(points) < 20:
        return float("nan")
    # sorted, and the axis signed, so that the cut does not depend on the points' order
    points = points[np.lexsort(np.asarray(points, dtype=np.float64).T[::-1])]
    centre = np.median(points, axis=0)
    axis = np.linalg.svd(points - centre, full_matrices=False)[2][0]
    axis = axis * np.sign(axis[np.argmax(np.abs(axis))])
    side = (points - centre) @ axis
    lo, hi = points[side < 0], points[side >= 0]
    if len(lo) < 10 or len(hi) < 10:
        return float("nan")
    whole = points[check_points(points, h, max_points)[0]]
    # each half thinned at the whole's rate (a dense scan's cap shared out by voxels)
    share = min(1.0, max_points / max(1, len(_voxel_subsample(points, h))))

    def thinned(x: np.ndarray) -> np.ndarray:
        return x[check_points(x, h, max(1, round(share * len(_voxel_subsample(x, h)))))[0]]

    halves = np.vstack([thinned(lo), thinned(hi)])
    cut = points[np.abs(side) <= 0.5 * h]
    if len(edges):
        cut = cut[cKDTree(edges).query(cut, k=1)[0] > radius + h]
    if len(cut) < 5:
        return float("nan")
    two = cKDTree(halves).query_ball_point(cut, r=radius, return_length=True)
    one = cKDTree(whole).query_ball_point(cut, r=radius, return_length=True)
    return max(1.0, float(max(np.mean(two), 1.0) / max(np.mean(one), 1.0)))


def crowding_at(d: MatchData, fill_scale: float) -> float:
    """The seam crowding of fragment `d` (:class:`MatchData`, or anything with its
    ``crowding`` and ``check_scale``, such as :class:`refit3d.place.Outline`;
    :func:`seam_crowding`, measured in discs of its own ``check_scale``) in the discs of a
    check at `fill_scale` (:func:`refit3d.align.verify_join`): the excess ``crowding - 1``
    times ``max(1, check_scale) / max(1, fill_scale)``."""
    return 1.0 + (float(d.crowding) - 1.0) * max(1.0, float(d.check_scale)) \
        / max(1.0, float(fill_scale))


def fill_terms(da: MatchData, db: MatchData) -> tuple[float, float]:
    """``(fill_scale, fill_crowding)`` of :func:`refit3d.align.verify_join` for two
    fragments (or components, :class:`refit3d.place.Outline`): the larger check scale,
    and the mean of their crowdings at it (:func:`crowding_at`)."""
    scale = max(float(da.check_scale), float(db.check_scale))
    return scale, 0.5 * (crowding_at(da, scale) + crowding_at(db, scale))


def with_set_crowding(data: Sequence[MatchData]) -> list[MatchData]:
    """The fragments' match data, those whose seam crowding could not be measured
    (``crowding_measured`` false: a small fragment, or one with no cut away from its
    edges; :func:`seam_crowding`) given the median of the others'.

    The crowding comes of the thinning at the set's spacing more than of one fragment's
    shape, so the others' stand for it better than 1 (no crowding), which would leave
    such a fragment's true seams overfull in the jigsaw fit. The median is of the excess
    ``crowding - 1`` in discs of check scale 1 (:func:`crowding_at`), rescaled to each
    fragment's own ``check_scale``. Unchanged when none, or all, were measured.

    Parameters
    ----------
    data : sequence of MatchData
        One per fragment (:func:`match_data`); not modified.

    Returns
    -------
    list of MatchData
        Same order; the unmeasured ones with ``crowding`` set (``crowding_measured`` stays
        false).
    """
    excess = [crowding_at(d, 1.0) - 1.0 for d in data if d.crowding_measured]
    if not excess or len(excess) == len(data):
        return list(data)
    median = float(np.median(excess))
    return [d if d.crowding_measured else
            replace(d, crowding=1.0 + median / max(1.0, float(d.check_scale)))
            for d in data]


def match_data(fragment: Fragment, feats: FragmentFeatures) -> MatchData:
    """What pairwise matching needs of one fragment: frames, edges, a subsampled cloud.

    Parameters
    ----------
    fragment : refit3d.io.Fragment
    feats : refit3d.pipeline.FragmentFeatures
        Its curves, normals and spacing ``h``.

    Returns
    -------
    MatchData
        Per curve: Darboux frames (:func:`refit3d.seam.station_frames`), edge stations
        (:func:`refit3d.seam.edge_stations`) and smooth-stretch flags; the fragment's points
        and normals thinned to one per ``h`` voxel, at most ``MAX_CHECK_POINTS``
        (:func:`check_points`; ``check_scale`` records how much sparser a dense scan's are), and
        how much two such thinnings crowd at a seam (``crowding``, :func:`seam_crowding`;
        1 and ``crowding_measured`` false where it cannot be measured, see
        :func:`with_set_crowding`).
    """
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
                                   half_window=_smooth_half_window(c, feats.h),
                                   tol=SMOOTH_DEV_H * feats.h) for c in feats.curves]
    idx, check_scale = check_points(fragment.points, feats.h, MAX_CHECK_POINTS)
    k = normal_neighbours(surface_noise(fragment.points, tree=tree), feats.h)
    normals = plane_normals(fragment.points, fragment.points[idx], k, tree=tree)
    crowding = seam_crowding(fragment.points, np.vstack(edges) if edges else np.zeros((0, 3)),
                             feats.h, MAX_CHECK_POINTS,
                             radius=VERIFY_THRESHOLDS.fill_radius * feats.h * check_scale)
    measured = bool(np.isfinite(crowding))
    return MatchData(h=feats.h, curves=feats.curves, frames=frames, edges=edges,
                      smooth=smooth, points=fragment.points[idx], normals=normals,
                      check_scale=check_scale, crowding=crowding if measured else 1.0,
                      crowding_measured=measured)


def _smooth_half_window(curve, h: float) -> int:
    """Stations on either side of a station that must lie on its circle to make it smooth."""
    return int(round(SMOOTH_WINDOW_H * h / curve.step))


def with_rims(data: Sequence[MatchData]) -> list[MatchData]:
    """The fragments' match data with the vessel's rim marked (``MatchData.rim``).

    :func:`refit3d.rim.rim_stations` finds the circular arcs that several fragments share.
    Mostly these are the rim, but a fracture that runs along a parallel of a surface of
    revolution (round a vase's neck, say) is such an arc too, on the fragments of both
    sides. So the rim only makes a weak join suspect (:func:`rim_seam`), it does not reject
    a candidate: used as smooth stations in the test of :func:`candidate_joins`, on cached
    candidates of 12-piece vessels (5 shapes x noise 0.05 / 0.2 % of D x 4 seeds) it took
    false joins from 4 to 0 and part accuracy from 0.721 to 0.708, but on the 12-piece,
    100,000-point vase of ``python -m benchmarks speed`` it rejected three true joins
    along a fracture round the neck (one-off replays, BENCHMARKS.md, seventh session's
    design measurements).

    Parameters
    ----------
    data : sequence of MatchData
        One per fragment (:func:`match_data`); not modified.

    Returns
    -------
    list of MatchData
        Same order, with ``rim`` set: per curve, (M,) bool.
    """
    from refit3d import rim

    curves = [[(c.points, sm, c.closed, _smooth_half_window(c, d.h))
               for c, sm in zip(d.curves, d.smooth, strict=True)] for d in data]
    on_rim = rim.rim_stations(curves, h=[d.h for d in data])
    return [replace(d, rim=rims) for d, rims in zip(data, on_rim, strict=True)]


def _smooth_fraction(flags_a: np.ndarray, seam_a: np.ndarray, flags_b: np.ndarray,
                     seam_b: np.ndarray) -> float:
    """The larger fraction of a seam's stations flagged, over its two sides (0 if empty)."""
    return max(_flag_fractions(flags_a, seam_a, flags_b, seam_b))


def _flag_fractions(flags_a: np.ndarray, seam_a: np.ndarray, flags_b: np.ndarray,
                    seam_b: np.ndarray) -> tuple[float, float]:
    """The fraction of a seam's stations flagged on each of its two sides (0 if empty)."""
    return (float(flags_a[seam_a].mean()) if len(seam_a) else 0.0,
            float(flags_b[seam_b].mean()) if len(seam_b) else 0.0)


def _smooth_seam(fraction: float, seam_length: float, h: float) -> bool:
    """Whether a seam with this `fraction` on smooth stretches is ambiguous: more than
    ``MAX_SMOOTH_SEAM``, and its shaped part shorter than ``MIN_SHAPED_SEAM_H`` spacings."""
    return fraction > MAX_SMOOTH_SEAM and (1.0 - fraction) * seam_length < MIN_SHAPED_SEAM_H * h


def rim_seam(j: Join, data: Sequence[MatchData]) -> bool:
    """Whether join `j`'s seam runs along the rim (:func:`with_rims`) or smooth stretches.

    The smooth-seam test of :func:`candidate_joins` (:func:`_smooth_seam`), with the rim
    counted as smooth, on either side of the seam; False without rim labels. Two
    exemptions, both for a seam along the rim on one side only:

    * the other side is shaped: under ``RIM_SHAPED_MATE`` of its stations are smooth or
      rim. A true seam never runs along the rim, and a jagged edge does not lie along a
      circle, so the "rim" there is a short circular stretch of fracture whose radius other
      fragments share by chance (on the 24-piece vase at 0.2 %, seed 1, six true
      candidates of 16.7-24.7 ran along such arcs, and the three of 20 or more were
      refused as rim bridges);
    * its slide test holds it (:func:`slide_locked`: the surfaces beside the seam leave
      themselves slid along it, or the polish pulls it back): its surfaces, or its seam's
      ends and shape, lock it, however smooth the seam (the "rim" of a real scan is often
      just where plane cuts of similar radius run).

    A seam along the rim on both sides stays suspect unless its surfaces lock it (they
    leave themselves by ``MIN_SLIDE_DEPARTURE`` times their scatter when it is slid); the
    polish pulling it back does not clear it. A sherd laid rim on rim, turned half a turn
    about the seam's normal, continues the wall as its mirror image, which near a rim that
    the wall meets square is the wall itself to second order, and a rim with shape (a
    lobed vessel's) pulls that fit back as it would a true one: the 24-piece lobed vessel
    at 0.2 %, seed 1, had such a false join (piece_01-piece_10, 24.3, pulled back 0.64 of
    the way, its surfaces departing 1.7 times their scatter). The departure still clears
    it: plane cuts across the bunny scans run along arcs of one radius on both sides,
    which the surfaces lock, and refusing those too cost the scans benchmark four of its
    settings. Of the accepted candidates of 55 cached benchmark runs (the best two per
    pair, score at least 12), 11 ran along the rim on both sides and were locked: 5
    pulled back, all wrong, and 6 held by the departure, 5 of them wrong. Of those of
    score 20 or more that the rule before took for rim seams, 14 ran along the rim on one
    side with a shaped other side, all true (BENCHMARKS.md, thirty-seventh session's
    design measurements).
    """
    da, db = data[j.a], data[j.b]
    flagged = _rim_fractions(da, j.curve_a, j.seam[0], db, j.curve_b, j.seam[1])
    if flagged is None:
        return False
    along = [_smooth_seam(f, j.seam_length, 0.5 * (da.h + db.h)) for f in flagged]
    if not any(along):
        return False
    if all(along):
        slide_locked(j, data)  # measures the departure if the candidate test did not
        return not j.evidence.get("slide_departure", np.nan) >= MIN_SLIDE_DEPARTURE
    return min(flagged) >= RIM_SHAPED_MATE and not slide_locked(j, data)


def rim_contact(da: MatchData, ia: int, db: MatchData, ib: int, T: np.ndarray,
                seam_length: float) -> bool:
    """Whether edge `ia` of `da` and edge `ib` of `db`, b placed by `T`, meet along the rim
    (or smooth stretches) on both sides.

    The station test of :func:`rim_seam`, for a contact that no join describes: the second
    seams that corroborate a weak join (:func:`refit3d.pipeline._seam_verdict`). Its seam
    stations are those of :func:`_seam_lcs`: each edge's stations within ``SEAM_TOL_H`` h
    of the other edge. Two differences from :func:`rim_seam`, both measured on a 6-piece
    bowl scanned at its own densities (``python -m benchmarks reassemble --scan density``;
    BENCHMARKS.md, twenty-fourth session's design measurements):

    * the slide test does not clear a contact: the one this test was written for (seed 0:
      a sherd wrongly joined along its rim to another's rim, its rim then lying along a
      third sherd's) was held by it;
    * the rim must run along both sides, where :func:`rim_seam` asks for either (but for
      its exemptions): in seed 2, two true second seams (scores 13.6 and 17.5) ran along
      stations marked rim on one side only (a fracture along an arc of the rim's radius).

    Parameters
    ----------
    da, db : MatchData
        The two fragments, with rim labels (:func:`with_rims`); none: never the rim.
    ia, ib : int
        Their curves.
    T : ndarray of shape (4, 4)
        Maps b's coordinates into a's.
    seam_length : float
        The verified seam length (:class:`refit3d.align.Verification`), coordinate units.

    Returns
    -------
    bool
        True when, on each side, more than ``MAX_SMOOTH_SEAM`` of the contact's stations
        are rim or smooth, and its shaped part is shorter than ``MIN_SHAPED_SEAM_H`` h
        (:func:`_smooth_seam`).
    """
    h = 0.5 * (da.h + db.h)
    seam_a, seam_b, _ = seam_stations(da.edges[ia], db.edges[ib], T, SEAM_TOL_H * h)
    return _along_rim(da, ia, seam_a, db, ib, seam_b, seam_length, both=True)


def _along_rim(da: MatchData, ia: int, seam_a: np.ndarray, db: MatchData, ib: int,
               seam_b: np.ndarray, seam_length: float, *, both: bool = False) -> bool:
    """The smooth-seam test (:func:`_smooth_seam`) of seam stations `seam_a` of curve `ia`
    and `seam_b` of curve `ib`, the rim counted as smooth, on either side of the seam (on
    both with `both`); False without rim labels."""
    fractions = _rim_fractions(da, ia, seam_a, db, ib, seam_b)
    if fractions is None:
        return False
    frac = min(fractions) if both else max(fractions)
    return _smooth_seam(frac, seam_length, 0.5 * (da.h + db.h))


def _rim_fractions(da: MatchData, ia: int, seam_a: np.ndarray, db: MatchData, ib: int,
                   seam_b: np.ndarray) -> tuple[float, float] | None:
    """The fraction of seam stations `seam_a` of curve `ia` and `seam_b` of curve `ib` that
    are smooth or rim, per side (:func:`_flag_fractions`); None without rim labels."""
    if not (da.rim and db.rim):
        return None
    return _flag_fractions(da.smooth[ia] | da.rim[ia], seam_a, db.smooth[ib] | db.rim[ib],
                           seam_b)


def slide_locked(j: Join, data: Sequence[MatchData]) -> bool:
    """Whether join `j`, slid ``SLIDE_H`` spacings along its seam either way, is held where
    it is: the surfaces beside the seam leave themselves by at least
    ``MIN_SLIDE_DEPARTURE`` times their scatter (:func:`refit3d.seam.slide_departure`),
    or the polish pulls it back at least ``MIN_SLIDE_RETURN`` of the way
    (:func:`refit3d.seam.slide_return`). ``evidence["slide_departure"]`` and
    ``evidence["slide_return"]`` hold them when the candidate test measured them already;
    `data` are the fragments `j` indexes, in the frames of `j.transform`. A measure taken
    here is recorded in ``j.evidence`` (the assembly asks again on every pass, and the
    report shows it).
    """
    from refit3d import seam

    ev = j.evidence
    departure = ev.get("slide_departure", np.nan)
    if "slide_return" not in ev and not departure >= MIN_SLIDE_DEPARTURE:
        da, db = data[j.a], data[j.b]
        if len(j.seam[0]) < 3 or len(j.seam[1]) < 3:
            return False
        h = 0.5 * (da.h + db.h)
        sides = (seam.seam_side(da.points, da.normals, da.edges[j.curve_a], h=h),
                 seam.seam_side(db.points, db.normals, db.edges[j.curve_b], h=h))
        back, departure = _slide_lock(sides, j.transform, da, da.edges[j.curve_a][j.seam[0]],
                                      db, db.edges[j.curve_b][j.seam[1]], h, pull=True)
        ev.update(slide_return=back, slide_departure=departure)
    return _locked(ev.get("slide_return", np.nan), departure)


def seam_deviation(stations: np.ndarray, h: float) -> float:
    """RMS distance of a seam's stations ``(M, 3)`` from their best-fitting circle
    (:func:`refit3d.seam.circle_deviation`), in spacings `h`; 0 for fewer than 4 stations
    (too few to show a shape). A seam under ``MIN_SEAM_DEVIATION_H`` is smooth: it may slide
    along itself (paper 2.2's curves carry no shape there to match)."""
    from refit3d import seam

    return seam.circle_deviation(stations) / h if len(stations) >= 4 else 0.0


def _locked(back: float, departure: float) -> bool:
    """Whether a join's slide test holds it: its surfaces depart, or it is pulled back
    (either NaN when not measured or not measurable, and then it does not hold it)."""
    return departure >= MIN_SLIDE_DEPARTURE or back >= MIN_SLIDE_RETURN


def slide_test(sides: tuple, T: np.ndarray, da, seam_a: np.ndarray, db, seam_b: np.ndarray,
               h: float, score: float, ev: dict) -> tuple[bool, float, float]:
    """The slide test of a smooth seam, as the candidate test and the placements take it:
    ``(held, return, departure)`` of :func:`_slide_lock` (the return measured only from
    ``MIN_LOCKED_SCORE``), whether they hold the join (:func:`_locked`), and both recorded in
    `ev` (``slide_departure``; ``slide_return`` when measured). `da` and `db` need only
    ``points`` and ``normals`` (a fragment's :class:`MatchData`, or a component's free
    outline); `seam_a`, `seam_b` are the seam's stations on each side, in its own frame."""
    back, departure = _slide_lock(sides, T, da, seam_a, db, seam_b, h,
                                  pull=score >= MIN_LOCKED_SCORE)
    ev["slide_departure"] = departure
    if np.isfinite(back):
        ev["slide_return"] = back
    return _locked(back, departure), back, departure


def _slide_lock(sides: tuple, T: np.ndarray, da: MatchData, seam_a: np.ndarray,
                db: MatchData, seam_b: np.ndarray, h: float, *, pull: bool
                ) -> tuple[float, float]:
    """``(return, departure)`` of a join slid along its seam.

    The departure is the smaller of the two fragments' :func:`refit3d.seam.slide_departure`
    (against a scatter of at least ``STEP_FLOOR_H`` h; NaN when either is not measurable):
    slid along a surface that maps onto itself, the other fragment still continues it, so
    both surfaces must depart to hold the join. Only when they do not, and with `pull`, is
    the return measured (:func:`refit3d.seam.slide_return` with this module's slide and
    polish; else NaN). `seam_a` and `seam_b` are each fragment's seam stations in its own
    frame.
    """
    from refit3d import seam

    dep = float(np.min([seam.slide_departure(d.points, d.normals, e, h=h, slide=SLIDE_H * h,
                                             radius=DEPARTURE_RADIUS_H * h,
                                             floor=STEP_FLOOR_H * h)
                        for d, e in ((da, seam_a), (db, seam_b))]))  # NaN if either is
    if dep >= MIN_SLIDE_DEPARTURE or not pull:
        return float("nan"), dep
    back = seam.slide_return(*sides, T, seam_b, h=h, slide=SLIDE_H * h,
                             iterations=POLISH_STEPS)
    return float(back), dep


#: Neighbours of the tangent planes that polish and verify a join (:func:`normal_neighbours`).
NORMAL_K_MIN, NORMAL_K_MAX = 6, 60
#: Noise (in h) up to which the smallest neighbourhood serves.
NORMAL_NOISE_H = 0.05


def normal_neighbours(sigma: float, h: float) -> int:
    """How many neighbours the tangent planes of a join's surfaces take, from the noise.

    Along a seam every neighbourhood is one-sided, so its plane is tilted by the surface's
    curvature times a distance that grows with the neighbourhood (``~ h sqrt(k)``); the
    noise's tilt shrinks as ``sigma / (h k)``. Balancing the two gives ``k ~ sigma^(2/3)``:
    ``k = NORMAL_K_MIN * (sigma / (NORMAL_NOISE_H h))^(2/3)``, clipped to
    [NORMAL_K_MIN, NORMAL_K_MAX]. Measured on five 12-piece synthetic vessels (part
    accuracy; BENCHMARKS.md, "Design measurements"): at noise 0.05 h, k = 6 / 9 / 14 / 60
    gave 0.67 / 0.62 / 0.57 / 0.37; at 0.2 h, k = 6 / 9 / 20 / 60 gave 0.08 / 0.32 / 0.38 /
    0.28.

    Parameters
    ----------
    sigma : float
        Surface noise (:func:`refit3d.neighbors.surface_noise`), coordinate units.
    h : float
        Point spacing.

    Returns
    -------
    k : int
    """
    ratio = max(1.0, float(sigma) / max(NORMAL_NOISE_H * float(h), 1e-300))
    return int(np.clip(round(NORMAL_K_MIN * ratio ** (2.0 / 3.0)), NORMAL_K_MIN, NORMAL_K_MAX))


def _score(seam_length: float, rms: float, h: float, fill_ok: float, step: float = 0.0,
           scatter: float = 0.0, bend: float = 0.0, bend_noise: float = 0.0) -> float:
    """Ranking score of a join, comparable across fragment pairs (higher is better).

    ``(seam / h) * fill_ok / (1 + (rms / (RMS_SCALE_H h))^2) / (1 + z^2) / (1 + y^2)``: the
    length of the aligned seam in spacings, times the fraction of it where the two outlines
    fill each other (:func:`refit3d.align.verify_join`), discounted by the seam residual, by
    the step between the two surfaces at the seam, ``z = step / (STEP_FLOOR_H h +
    STEP_SCATTER * scatter)`` (:func:`refit3d.align.surface_step`: B's median offset from
    A's surface and the points' scatter about the fitted surfaces; coordinate units, like
    `seam_length`, `rms` and `h`), and by the kink between them, ``y = max(bend, 0) /
    (BEND_FLOOR_DEG + BEND_SCATTER * bend_noise)`` (the normals' angle at the seam beyond 1.5
    times the surfaces' own bend, and the scale of the normals' tilt from the scatter,
    ``atan(scatter / r)``; degrees; see ``BEND_FLOOR_DEG``). On the verified candidates of
    two 12-piece vessels the length, fill and residual factors ranked true joins above
    false ones with an AUC of 0.88 and 0.98
    (the earlier ``seam * (1 + xi) / 2 / (1 + (rms / h)^2)``: 0.82 and 0.90; xi along the
    seam lowered the AUC, so it is reported but not scored). The step factor raised the AUC
    on the accepted candidates of 49 cached 12-piece vessels from 0.912 to 0.952 (noise 0:
    0.923 -> 0.974; 0.05 % of D: 0.933 -> 0.965; 0.2 %: 0.888 -> 0.911); see
    ``STEP_SCATTER``.
    """
    z = step / (STEP_FLOOR_H * h + STEP_SCATTER * scatter)
    y = max(bend, 0.0) / (BEND_FLOOR_DEG + BEND_SCATTER * bend_noise)
    return float(seam_length / h * fill_ok / (1.0 + (rms / (RMS_SCALE_H * h)) ** 2)
                 / (1.0 + z * z) / (1.0 + y * y))


def verified_score(v: Verification, h: float) -> float:
    """:func:`_score` of a verdict of :func:`refit3d.align.verify_join` drawn at point
    spacing `h` (coordinate units). A verdict that stopped before the surfaces' continuity
    was measured (its outlines do not fill each other) has no kink to discount."""
    ev = v.evidence
    return _score(v.seam_length, v.rms, h, float(ev.get("fill_ok_fraction", 0.0)),
                  h * float(ev.get("surface_step_h", 0.0)),
                  h * float(ev.get("surface_noise_h", 0.0)),
                  float(ev.get("bend_excess_deg", 0.0)), float(ev.get("normal_noise_deg", 0.0)))


def _cyclic_run(idx: np.ndarray, m: int, closed: bool) -> np.ndarray:
    """Sorted station indices in traversal order, starting after the largest cyclic gap."""
    idx = np.unique(idx)
    if not closed or len(idx) < 2:
        return idx
    gaps = np.diff(np.concatenate([idx, idx[:1] + m]))
    start = (int(np.argmax(gaps)) + 1) % len(idx)
    return np.roll(idx, -start)


def seam_stations(ea: np.ndarray, eb: np.ndarray, T: np.ndarray,
                   tol: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Where two edges ``(Ma, 3)`` and ``(Mb, 3)``, b moved by `T` ``(4, 4)`` (b -> a),
    pass within `tol` (coordinate units) of each other: the stations of a near b, the
    stations of b near a (int64 indices, ascending), and the nearest moved station of b to
    each of a's, ``(Ma,)`` int64."""
    from scipy.spatial import cKDTree

    moved = eb @ T[:3, :3].T + T[:3, 3]
    d_a, j_near = cKDTree(moved).query(ea)
    d_b, _ = cKDTree(ea).query(moved)
    return np.flatnonzero(d_a < tol), np.flatnonzero(d_b < tol), j_near


def _seam_lcs(ca, cb, ea: np.ndarray, eb: np.ndarray, fa: np.ndarray, fb: np.ndarray,
              T: np.ndarray, tol: float):
    """The LCS of the two feature strings along the aligned seam (paper eq 14-15).

    Returns ``(pairs (L, 2), L, xi, m, n, seam stations of a, seam stations of b)``: the
    seam is the stretch of a's stations whose edge points `ea` b's moved edge points `eb`
    pass within `tol`; its counterpart on b is the stretch of b's stations within `tol` of
    it, in matching direction.
    """
    from refit3d import match

    on_a, on_b, j_near = seam_stations(ea, eb, T, tol)
    if len(on_a) < 2 or len(on_b) < 2:
        return np.empty((0, 2), dtype=np.int64), 0, 0.0, len(on_a), len(on_b), on_a, on_b
    seg_a = _cyclic_run(on_a, len(ca.s), ca.closed)
    seg_b = _cyclic_run(on_b, len(cb.s), cb.closed)
    # Direction: does b run backwards while a runs forwards along the seam?
    rank_b = {int(j): r for r, j in enumerate(seg_b)}
    rb = np.array([rank_b.get(int(j_near[i]), -1) for i in seg_a])
    ok = rb >= 0
    if ok.sum() >= 2 and np.cov(np.arange(len(seg_a))[ok], rb[ok])[0, 1] < 0:
        seg_b = seg_b[::-1]
    dist = match.similar_distance(fa[seg_a], fb[seg_b])
    chain = match.lcs_fuzzy(dist < match.DEFAULT_EPS, fuzzy=match.DEFAULT_FUZZY, cost=dist)
    pairs = np.column_stack([seg_a[chain[:, 0]], seg_b[chain[:, 1]]]) if len(chain) else \
        np.empty((0, 2), dtype=np.int64)
    m, n = len(seg_a), len(seg_b)
    return pairs.astype(np.int64), len(chain), len(chain) / max(1, min(m, n)), m, n, on_a, on_b


def candidate_joins(da: MatchData, db: MatchData, a: int, b: int,
                    scale: np.ndarray) -> list[Join]:
    """Candidate joins of fragment b onto fragment a, aligned and verified, best first.

    For each pair of curves: the station pairs whose signed geodesic curvatures are "the
    same character" (eq 14 on ``kappa_g``, mates of opposite sign, ``PAIR_EPS``; the paper's
    (kappa, tau) agree less across true seams) each propose the motion that lays their
    Darboux frames on top of each other (:func:`refit3d.seam.frame_motions`). The
    ``PROPOSALS_PER_CURVE_PAIR`` distinct proposals with the best local soft support
    (:func:`refit3d.seam.rank_motions`: how closely b's contour follows a's near the
    proposing station; at most ``SMOOTH_PROPOSALS`` from two smooth stretches, then the
    others that the plain list would hold) are screened down to ``VERIFIED_PER_CURVE_PAIR``
    (the best ranked, and the best of the rest after a short polish), which are polished
    (:func:`refit3d.seam.polish_sides`: edges meet, surfaces continue) and verified
    (:func:`refit3d.align.verify_join`). The fuzzy LCS (eq 15) of
    the two feature strings along each aligned seam gives the paper's L and xi.

    Parameters
    ----------
    da, db : MatchData
        The two fragments (:func:`match_data`).
    a, b : int
        Their indices, recorded in the joins.
    scale : ndarray of shape (2,)
        Feature scale of (kappa, tau) over the fragment set
        (:func:`refit3d.match.feature_scale`), for the paper's L and xi along each seam.

    Returns
    -------
    list of Join
        Accepted joins first, each group by descending score; transforms map b into a.
    """
    from scipy.spatial import cKDTree

    from refit3d import match, seam

    h = 0.5 * (da.h + db.h)
    tol = SEAM_TOL_H * h
    joins: list[Join] = []
    strings_b = [match.feature_string(c.kappa, c.tau, scale) for c in db.curves]
    kg_b = [seam.geodesic_curvature(c.kappa, c.normal, f)
            for c, f in zip(db.curves, db.frames, strict=True)]
    sides_b: dict[int, SeamSide] = {}
    trees = (cKDTree(da.points), cKDTree(db.points))
    for ia, ca in enumerate(da.curves):
        fa = match.feature_string(ca.kappa, ca.tau, scale)
        kga = seam.geodesic_curvature(ca.kappa, ca.normal, da.frames[ia])
        ea = da.edges[ia]
        side_a = seam.seam_side(da.points, da.normals, ea, h=h)
        tree_a = side_a.edge_tree
        sa = np.arange(0, len(ca.s), 3)
        for ib, cb in enumerate(db.curves):
            fb, kgb = strings_b[ib], kg_b[ib]
            eb = db.edges[ib]
            sb = np.arange(0, len(cb.s), 2)
            both = np.concatenate([kga, kgb])
            spread = max(match.robust_spread(both), 1e-300)
            dk = np.abs(kga[sa][:, None] + kgb[sb][None, :]) / spread
            pi, pj = np.nonzero(dk < PAIR_EPS)
            if len(pi) > MAX_STATION_PAIRS:
                keep = np.linspace(0, len(pi) - 1, MAX_STATION_PAIRS).round().astype(int)
                pi, pj = pi[keep], pj[keep]
            if not len(pi):
                continue
            motions = seam.frame_motions(da.frames[ia], ea, db.frames[ib], eb,
                                         np.column_stack([sa[pi], sb[pj]]))
            smooth = np.tile(da.smooth[ia][sa[pi]] & db.smooth[ib][sb[pj]], 2)
            order, _, first = seam.rank_motions(
                motions, ea, eb, np.tile(sb[pj], 2), scale=RANK_TOL_H * h,
                half_window=SUPPORT_WINDOW_H, closed_b=cb.closed, top=PROPOSALS_PER_CURVE_PAIR,
                min_separation=MOTION_SEPARATION_H * h, tree_a=tree_a, capped=smooth,
                cap=SMOOTH_PROPOSALS)
            sides = (side_a, _side(db, ib, sides_b, h))
            for T0, done in _screened(motions[order], first, sides, h):
                joins.append(_verified_join(da, db, a, b, ia, ib, fa, fb, T0, h, tol,
                                            sides=sides, polished_steps=done, trees=trees))
    joins.sort(key=lambda j: (not j.accepted, -j.score, j.curve_a, j.curve_b))
    return joins


def _side(d: MatchData, c: int, cache: dict, h: float) -> SeamSide:
    """The seam side of curve `c` of `d` (:func:`refit3d.seam.seam_side`), built once."""
    from refit3d import seam

    if c not in cache:
        cache[c] = seam.seam_side(d.points, d.normals, d.edges[c], h=h)
    return cache[c]


def _screened(motions: np.ndarray, first: int, sides: tuple,
              h: float) -> list[tuple[np.ndarray, int]]:
    """The proposals to verify, ranked ones ``(K, 4, 4)`` in, of which the `first` make the
    capped list and the others were appended from the plain list
    (:func:`refit3d.seam.rank_motions`): ``(motion, polish steps already taken)`` for the
    ``RANKED_VERIFIED`` first, for the best of the rest of the capped list after
    ``SCREEN_STEPS`` steps (:func:`refit3d.seam.seam_support`; ties by rank), up to
    ``VERIFIED_PER_CURVE_PAIR`` in all, and for the ``APPENDED_VERIFIED`` best of the
    appended ones, screened among themselves."""
    out = [(T, 0) for T in motions[:min(RANKED_VERIFIED, first)]]
    out += _best_screened(motions[len(out):first], sides, h, VERIFIED_PER_CURVE_PAIR - len(out))
    return out + _best_screened(motions[first:], sides, h, APPENDED_VERIFIED)


def _best_screened(motions: np.ndarray, sides: tuple, h: float,
                   k: int) -> list[tuple[np.ndarray, int]]:
    """The `k` best of `motions` ``(K, 4, 4)`` by seam support after ``SCREEN_STEPS``
    polish steps (ties by rank), each with the steps taken."""
    from refit3d import seam

    if k <= 0 or not len(motions):
        return []
    polished = [seam.polish_sides(*sides, T, h=h, iterations=SCREEN_STEPS) for T in motions]
    support = np.array([seam.seam_support(*sides, T, h=h) for T in polished])
    return [(polished[i], SCREEN_STEPS)
            for i in np.lexsort((np.arange(len(polished)), -support))[:k]]


def verify_edges(da: MatchData, ia: int, db: MatchData, ib: int, T: np.ndarray, *,
                 h: float, trees: tuple | None = None,
                 thresholds: VerifyThresholds = VERIFY_THRESHOLDS) -> Verification:
    """:func:`refit3d.align.verify_join` of curve `ia` of `da` and curve `ib` of `db`, b
    moved into a's frame by `T` ``(4, 4)``: with `thresholds` (``VERIFY_THRESHOLDS``) and the
    jigsaw-fit scale of the two fragments' check points (:func:`check_points`); `h` is the
    pair's spacing, coordinate units."""
    from refit3d import align

    scale, crowding = fill_terms(da, db)
    return align.verify_join(da.points, da.normals, da.edges[ia], db.points, db.normals,
                             db.edges[ib], T, h=h, thresholds=thresholds, trees=trees,
                             fill_scale=scale, fill_crowding=crowding)


def _ambiguity(da: MatchData, ia: int, db: MatchData, ib: int, T: np.ndarray,
               seam_a: np.ndarray, seam_b: np.ndarray, seam_length: float, score: float,
               h: float, sides: tuple, ev: dict, *, judge: bool = True) -> tuple[str, str]:
    """``(check, reason)``: why a verified join is ambiguous, or ``("", "")`` when it is not.

    The seam (stations `seam_a` of curve `ia` of `da`, `seam_b` of curve `ib` of `db`, b moved
    by `T`) is smooth when its stations deviate from a circle by less than
    ``MIN_SEAM_DEVIATION_H`` h or it runs mostly along smooth stretches
    (:func:`_smooth_seam`); such a join stands only when the slide tests lock it
    (:func:`slide_test`; check ``"smooth"``). A seam that is not, or is
    locked, is still ambiguous when it is a cross-section of its surfaces
    (:func:`section_seam`; check ``"section"``). Records its measures in `ev`; without
    `judge` (a join that failed verification) only those are taken.
    """

    ea, eb = da.edges[ia], db.edges[ib]
    dev = seam_deviation(ea[seam_a], h)
    smooth = _smooth_fraction(da.smooth[ia], seam_a, db.smooth[ib], seam_b)
    ambiguous = ""
    if judge and dev < MIN_SEAM_DEVIATION_H:
        ambiguous = (f"ambiguous: the seam deviates only {dev:.2f}h from a circle "
                     "(a smooth stretch such as the rim slides along itself)")
    elif judge and _smooth_seam(smooth, seam_length, h):
        ambiguous = (f"ambiguous: {100 * smooth:.0f}% of the seam runs along smooth circular "
                     f"stretches and its shaped part is only "
                     f"{(1 - smooth) * seam_length / h:.0f}h long (a rim fits any other rim "
                     "flipped over)")
    ev.update(seam_circle_deviation_h=float(dev), seam_smooth_fraction=smooth)
    if ambiguous and score >= MIN_SCORE and len(seam_a) >= 3 and len(seam_b) >= 3:
        held, back, departure = slide_test(sides, T, da, ea[seam_a], db, eb[seam_b], h,
                                           score, ev)
        if not held:
            beside = (f"the surfaces beside it slide onto themselves ({departure:.1f} times "
                      "their scatter)" if np.isfinite(departure)
                      else "the surfaces beside it too short to tell")
            pulled = (f"slid {SLIDE_H:.0f}h along itself it stays ({back:.2f} back) and "
                      if np.isfinite(back) else "")
            return "smooth", ambiguous + f", and {pulled}{beside}"
    elif ambiguous:
        return "smooth", ambiguous
    if judge:
        section = section_seam([(da.points, da.normals, ea[seam_a], da.frames[ia][seam_a, 0]),
                                (db.points, db.normals, eb[seam_b], db.frames[ib][seam_b, 0])],
                               h=h)
        ev.update(section_alignment=section[1], section_departure=section[2])
        if section[0]:
            return "section", section_reason(*section[1:])
    return "", ""


def section_seam(sides: Sequence[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]], *,
                 h: float) -> tuple[bool, float, float]:
    """Whether a seam is a cross-section of the surfaces on both its sides.

    Parameters
    ----------
    sides : sequence of tuples
        Per side of the seam, in that side's own frame: ``(points (P, 3), normals (P, 3),
        seam stations (M, 3), their unit tangents (M, 3))``.
    h : float
        Point spacing, coordinate units.

    Returns
    -------
    section, alignment, departure : bool, float, float
        Whether every side is a section (:func:`refit3d.seam.section_departure` with
        ``SLIDE_H``, ``DEPARTURE_RADIUS_H`` and a scatter floor of ``STEP_FLOOR_H``: an
        alignment under ``MAX_SECTION_ALIGNMENT`` and a departure under
        ``MIN_SLIDE_DEPARTURE``), and the largest alignment and departure over the sides
        (NaN when a side cannot be measured; such a seam is no section).
    """
    from refit3d import seam

    measured = np.array([seam.section_departure(p, n, e, t, h=h, slide=SLIDE_H * h,
                                                radius=DEPARTURE_RADIUS_H * h,
                                                floor=STEP_FLOOR_H * h)
                         for p, n, e, t in sides], dtype=np.float64).reshape(-1, 2)
    alignment, departure = (float(np.max(x)) for x in measured.T)  # NaN if any is
    return (bool(alignment < MAX_SECTION_ALIGNMENT and departure < MIN_SLIDE_DEPARTURE),
            alignment, departure)


def section_reason(alignment: float, departure: float) -> str:
    """Why a join along a cross-section (:func:`section_seam`) is ambiguous."""
    return (f"ambiguous: the seam is a cross-section of its surfaces (their own motion "
            f"moves it square across itself, cos^2 {alignment:.4f}, and keeps them on "
            f"themselves, {departure:.1f} times their scatter): its shape is the surface's, "
            "as a profile at a part's own edge, not the break's")


def recheck_soft(da: MatchData, db: MatchData, j: Join, h: float) -> tuple[str, str]:
    """``(check, reason)`` of a join rejected for its fill, verified again without that test.

    :func:`verify_edges` stops at the first test that fails, and a join rejected for its
    jigsaw fill (``"fill"``) never had the surfaces' continuity tested, nor its seam's
    ambiguity (:func:`_ambiguity`). The assembly may still accept such a join when a second
    seam corroborates it (:func:`refit3d.pipeline._corroborated_merges`), which overrules
    the fill only: so the join is verified again without the fill test. Returns
    ``("accepted", reason)`` when it passes, else the test that fails and why.

    Parameters
    ----------
    da, db : MatchData
        Fragments ``j.a`` and ``j.b``.
    j : Join
        Its transform maps b into a; ``j.seam`` are its seam stations.
    h : float
        The pair's point spacing, coordinate units.

    Returns
    -------
    check, reason : str
        ``"accepted"`` or the failing test (as ``Join.check``), and why.
    """
    from refit3d import seam

    free = replace(VERIFY_THRESHOLDS, max_fill_error=np.inf, min_fill_ok=0.0)
    v = verify_edges(da, j.curve_a, db, j.curve_b, j.transform, h=h, thresholds=free)
    if not v.accepted:
        return v.check, v.reason
    sides = tuple(seam.seam_side(d.points, d.normals, d.edges[c], h=h)
                  for d, c in ((da, j.curve_a), (db, j.curve_b)))
    check, why = _ambiguity(da, j.curve_a, db, j.curve_b, j.transform, *j.seam, v.seam_length,
                            verified_score(v, h), h, sides, dict(v.evidence))
    return (check, why) if why else ("accepted", v.reason)


def _verified_join(da: MatchData, db: MatchData, a: int, b: int, ia: int, ib: int,
                   fa: np.ndarray, fb: np.ndarray, T0: np.ndarray, h: float,
                   tol: float, *, sides: tuple, polished_steps: int, trees: tuple) -> Join:
    """Refine one motion with the surfaces, verify it, and describe it as a :class:`Join`.

    `sides` are the two curves' seam sides (:func:`refit3d.seam.seam_side`);
    `polished_steps` of the ``POLISH_STEPS`` have already been taken from `T0`; `trees`
    index the two fragments' points (:func:`refit3d.align.verify_join`)."""
    from refit3d import seam

    ca, cb = da.curves[ia], db.curves[ib]
    ea, eb = da.edges[ia], db.edges[ib]
    T = seam.polish_sides(*sides, T0, h=h, iterations=POLISH_STEPS - polished_steps)
    v = verify_edges(da, ia, db, ib, T, h=h, trees=trees)

    pairs, L, xi, m, n, seam_a, seam_b = _seam_lcs(ca, cb, ea, eb, fa, fb, T, tol)
    accepted, reason, check = v.accepted, v.reason, v.check
    ev = dict(v.evidence)
    score = verified_score(v, h)
    ambiguity, ambiguous = _ambiguity(da, ia, db, ib, T, seam_a, seam_b, v.seam_length, score,
                                      h, sides, ev, judge=accepted)
    if ambiguous:
        accepted, check, reason = False, ambiguity, ambiguous
    if accepted and score < MIN_SCORE:
        accepted, check = False, "evidence"
        reason = (f"too little evidence: score {score:.1f} < {MIN_SCORE:.0f} (the seam fits "
                  f"over {v.seam_length / h:.0f}h at rms {v.rms / h:.2f}h)")
    return Join(a=a, b=b, curve_a=ia, curve_b=ib, transform=T,
                score=score,
                lcs_length=int(L),
                similarity=float(xi), m=int(m), n=int(n), pairs=pairs, rms=float(v.rms),
                seam_length=float(v.seam_length), accepted=bool(accepted), reason=reason,
                evidence=ev, seam=(seam_a.astype(np.int64), seam_b.astype(np.int64)),
                check=check)


def feature_scale(features: Sequence[FragmentFeatures]) -> np.ndarray:
    """The robust spread of (kappa, tau) over all curves of a fragment set, ``(2,)``.

    One scale for the whole set (:func:`refit3d.match.feature_scale`), so that the feature
    strings of all fragments are compared in the same units.
    """
    from refit3d import match

    arrays = [np.column_stack([c.kappa, c.tau]) for f in features for c in f.curves]
    if not arrays:
        return np.ones(2)
    return np.asarray(match.feature_scale(arrays), dtype=np.float64)


def content_key(points: np.ndarray) -> tuple:
    """A key of a fragment that depends on its points only, not on their order or its name."""
    med = np.sort(points, axis=0)[len(points) // 2]
    return (len(points), *np.round(med, 9).tolist())


def swap(j: Join) -> Join:
    """The same join seen from the other fragment."""
    return replace(j, a=j.b, b=j.a, curve_a=j.curve_b, curve_b=j.curve_a,
                   transform=np.linalg.inv(j.transform), pairs=j.pairs[:, ::-1].copy(),
                   m=j.n, n=j.m, seam=(j.seam[1], j.seam[0]))


#: Two accepted joins claim the same stretch of a contour when they share this fraction of
#: the shorter claim's stations.
CLAIM_OVERLAP = 0.2
#: A join is kept only when every join with a third fragment that claims one of its
#: stretches scores less than this fraction of it.
AMBIGUITY_RATIO = 0.95


def exclusive(cand: list[list[Join]], names: list[str]) -> list[list[Join]]:
    """Each stretch of a contour mates with one other fragment, and only unambiguously.

    A fracture edge has one mate; a stretch that several fragments fit about equally well
    (the vessel's rim, which every rim sherd continues when flipped over; a gentle arc) is
    evidence of nothing. An accepted join is compared with every accepted join of another
    fragment pair that claims at least ``CLAIM_OVERLAP`` of the same stations of one of its
    two contours (its *rivals*): it is rejected when the best rival scores at least
    ``AMBIGUITY_RATIO`` of its own score, whether or not that rival survives itself, as in
    a ratio test. Every accepted join records ``rival_score`` (0 without rivals) and
    ``margin``, its score minus the best rival's, in its evidence; the assembly takes joins
    by margin (:func:`refit3d.pipeline.reassemble`).

    On 12-piece vessels (5 shapes x noise 0.05 / 0.2 %) the earlier greedy claim order (a
    claim blocked only by a surviving one, half the stations shared, ties within 0.9
    ambiguous) with assembly by score gave part accuracy 0.633 with 21 false joins on seeds
    0-1, 0.629 with 22 on seeds 2-3; this test with assembly by margin 0.688 with 8 and
    0.621 with 16 (the ratio was chosen on seeds 0-1; on 24 pieces, 10 runs, false joins
    fell from 58 to 29; BENCHMARKS.md, fourth session's design measurements).

    Parameters
    ----------
    cand : list of list of Join
        Candidates per fragment pair (:func:`candidate_joins`).
    names : list of str
        Fragment names, for the reasons.

    Returns
    -------
    list of list of Join
        The same candidates; rejected ones with ``accepted=False`` and the reason, accepted
        ones with ``rival_score`` and ``margin`` in their evidence.
    """
    claims: dict[tuple[int, int], list[tuple[set, int, float]]] = {}
    for joins in cand:
        for j in joins:
            if j.accepted:
                for frag, ci, st, other in _sides(j):
                    claims.setdefault((frag, ci), []).append((st, other, j.score))
    out = []
    for joins in cand:
        row = []
        for j in joins:
            if not j.accepted:
                row.append(j)
                continue
            rivals = [(score2, names[other2], frag, other2)
                      for frag, ci, st, other in _sides(j)
                      for st2, other2, score2 in claims[(frag, ci)]
                      if other2 != other and _same_stretch(st, st2)]
            # The best rival; on a tie, the first by name (independent of input order).
            best, _, *where = min(rivals, key=lambda r: (-r[0], r[1]), default=(0.0, "", None))
            ev = dict(j.evidence, rival_score=best, margin=j.score - best)
            if rivals and best >= AMBIGUITY_RATIO * j.score:
                frag, other2 = where
                reason = (f"that stretch of {names[frag]}'s contour fits {names[other2]} "
                          f"better (score {best:.1f} vs {j.score:.1f})" if best > j.score else
                          f"ambiguous: {names[other2]} fits the same stretch of "
                          f"{names[frag]}'s contour almost as well (score {best:.1f} vs "
                          f"{j.score:.1f})")
                row.append(replace(j, accepted=False, reason=reason, evidence=ev,
                                   check="rival"))
            else:
                row.append(replace(j, evidence=ev))
        out.append(row)
    return out


def _sides(j: Join) -> tuple:
    """``(fragment, curve, seam stations, other fragment)`` of both sides of a join."""
    return ((j.a, j.curve_a, set(j.seam[0].tolist()), j.b),
            (j.b, j.curve_b, set(j.seam[1].tolist()), j.a))


def _same_stretch(st: set, st2: set) -> bool:
    """Whether two claims (station sets of one contour) share ``CLAIM_OVERLAP`` of the
    shorter one."""
    return bool(st) and bool(st2) and len(st & st2) >= CLAIM_OVERLAP * min(len(st), len(st2))


def claimed_by(j: Join, others: Sequence[Join]) -> Join | None:
    """The first of `others`, joins of other fragment pairs, that claims the same stretch
    of one of `j`'s two contours (``CLAIM_OVERLAP`` of the shorter claim's stations, as
    :func:`exclusive` compares rivals), or None.

    A fracture edge has one mate: of two joins that claim one stretch, at most one is true.
    """
    mine = {(frag, ci): (st, other) for frag, ci, st, other in _sides(j)}
    for k in others:
        for frag, ci, st2, other2 in _sides(k):
            if (frag, ci) not in mine:
                continue
            st, other = mine[(frag, ci)]
            if other2 != other and _same_stretch(st, st2):  # not j's own pair
                return k
    return None


def parameters() -> dict:
    """The fixed settings of this stage, for the record of a run (all lengths in h)."""
    from refit3d import rim

    return dict(pair_eps=PAIR_EPS, max_station_pairs=MAX_STATION_PAIRS,
                rank_tol_h=RANK_TOL_H, rms_scale_h=RMS_SCALE_H, min_score=MIN_SCORE,
                step_floor_h=STEP_FLOOR_H, step_scatter=STEP_SCATTER,
                min_contact_h=MIN_CONTACT_H,
                normal_k_min=NORMAL_K_MIN, normal_k_max=NORMAL_K_MAX,
                normal_noise_h=NORMAL_NOISE_H,
                support_window_h=SUPPORT_WINDOW_H,
                motion_separation_h=MOTION_SEPARATION_H,
                verified_per_curve_pair=VERIFIED_PER_CURVE_PAIR,
                proposals_per_curve_pair=PROPOSALS_PER_CURVE_PAIR,
                smooth_proposals=SMOOTH_PROPOSALS, appended_verified=APPENDED_VERIFIED,
                ranked_verified=RANKED_VERIFIED,
                screen_steps=SCREEN_STEPS,
                polish_steps=POLISH_STEPS, seam_tol_h=SEAM_TOL_H,
                smooth_window_h=SMOOTH_WINDOW_H, smooth_dev_h=SMOOTH_DEV_H,
                max_smooth_seam=MAX_SMOOTH_SEAM,
                min_shaped_seam_h=MIN_SHAPED_SEAM_H, min_seam_deviation_h=MIN_SEAM_DEVIATION_H,
                slide_h=SLIDE_H, min_slide_return=MIN_SLIDE_RETURN,
                min_locked_score=MIN_LOCKED_SCORE, min_slide_departure=MIN_SLIDE_DEPARTURE,
                departure_radius_h=DEPARTURE_RADIUS_H,
                max_section_alignment=MAX_SECTION_ALIGNMENT,
                claim_overlap=CLAIM_OVERLAP, ambiguity_ratio=AMBIGUITY_RATIO,
                polish_iterations=POLISH_ITERATIONS, polish_recontact=POLISH_RECONTACT,
                verify_max_fill_error=VERIFY_THRESHOLDS.max_fill_error,
                verify_min_fill_ok=VERIFY_THRESHOLDS.min_fill_ok,
                verify_min_side_fraction=VERIFY_THRESHOLDS.min_side_fraction,
                rim_radius_tol=rim.RIM_RADIUS_TOL, rim_min_fragments=rim.RIM_MIN_FRAGMENTS,
                rim_min_sagitta_h=rim.RIM_MIN_SAGITTA_H)


def _twist_adjoint(G: np.ndarray) -> np.ndarray:
    """``(6, 6)`` map of a small motion ``(w, v)`` (``x -> x + w x x + v``) into the frame
    that the rigid transform `G` maps onto: ``(R w, R v + t x R w)``."""
    R, t = G[:3, :3], G[:3, 3]
    tx = np.array([[0.0, -t[2], t[1]], [t[2], 0.0, -t[0]], [-t[1], t[0], 0.0]])
    A = np.zeros((6, 6))
    A[:3, :3] = R
    A[3:, :3] = tx @ R
    A[3:, 3:] = R
    return A


def polish_assembly(poses: np.ndarray, used: Sequence[Join], data: Sequence[MatchData],
                    order: Sequence[int], *, iterations: int = POLISH_ITERATIONS,
                    recontact: int = POLISH_RECONTACT,
                    settled_h: float = POLISH_SETTLED_H) -> np.ndarray:
    """Refine all poses of an assembly at once, so that every seam fits in the assembled frame.

    Pairwise joins each carry a small error (about a degree); along a chain of joins the
    errors add up. Here the objective of :func:`refit3d.seam.polish_join` (edges meet,
    surfaces continue; in its symmetric form, with points paired up to
    ``ASSEMBLY_PLANE_RADIUS_H`` spacings apart) summed over every seam of the assembly is
    minimised over all poses
    together, by Gauss-Newton steps: each step linearises every seam, both ways round
    (:func:`refit3d.seam.seam_rows`; its edge term is one-sided), in the small motions of
    both its fragments and solves one normal system for all of them, with the first
    fragment of each component (in `order`) held fixed. The seams are those of the joins
    and, found anew every `recontact` steps, those where the edges of two fragments of one
    component now run along each other for at least ``MIN_CONTACT_H`` spacings
    (:func:`contacts`): the loops of joins that the assembly closed. A joint step moves a
    whole chain at once, where polishing one fragment at a time against its placed mates
    (Gauss-Seidel, the earlier method) propagates a correction about one join per sweep: on
    ten 12-piece vessels at noise 0.2 % of D, 64 / 76 / 78 of 96 placed fragments were
    correct (1 % of D) after 3 / 16 / 32 such sweeps, 79 / 81 / 81 after 6 / 12 / 20 joint
    steps (one-off replays, BENCHMARKS.md, sixth session's design measurements).

    Parameters
    ----------
    poses : ndarray of shape (F, 4, 4)
        Fragment -> assembled frame, from :func:`refit3d.assemble.assemble`.
    used : sequence of Join
        The joins of the assembly.
    data : sequence of MatchData
    order : sequence of int
        The fragments in an order fixed by their content, not their index: the first of
        each component is held fixed.
    iterations : int
        Most Gauss-Newton steps.
    recontact : int
        Steps between searches for new contacts.
    settled_h : float
        The steps stop once no fragment moves more than this many spacings h (of the
        finest fragment) nor turns more than a tenth of it in radians.

    Returns
    -------
    poses : ndarray of shape (F, 4, 4)
        A new array; fragments without a join keep their pose.
    """
    from refit3d import seam

    out = np.array(poses, dtype=np.float64, copy=True)
    if not used:
        return out
    joined = sorted({(j.a, j.b, j.curve_a, j.curve_b) for j in used})
    rank = {i: r for r, i in enumerate(order)}
    sides: dict[tuple[int, int], seam.SeamSide] = {}

    def side(i: int, c: int) -> seam.SeamSide:
        if (i, c) not in sides:
            sides[(i, c)] = seam.seam_side(data[i].points, data[i].normals, data[i].edges[c],
                                           h=data[i].h)
        return sides[(i, c)]

    links: list = []
    for it in range(iterations):
        if it % max(1, recontact) == 0:
            # each seam seen from the fragment first in `order`, and summed in that order:
            # the result does not depend on the fragments' indices
            found = {c if rank[c[0]] < rank[c[1]] else (c[1], c[0], c[3], c[2])
                     for c in joined + contacts(out, used, data)}
            links = sorted(found, key=lambda c: (rank[c[0]], rank[c[1]], c[2], c[3]))
            members = sorted({x for c in links for x in c[:2]}, key=lambda i: rank[i])
            col = {i: 6 * x for x, i in enumerate(members)}
            fixed = _component_anchors(members, links)
        H = np.zeros((6 * len(members),) * 2)
        g = np.zeros(6 * len(members))
        for i0, k0, ci0, ck0 in links:
            h = 0.5 * (data[i0].h + data[k0].h)
            # both ways round: the edge term of seam_rows is one-sided
            for i, k, ci, ck in ((i0, k0, ci0, ck0), (k0, i0, ck0, ci0)):
                G = np.linalg.inv(out[i])
                rows = seam.seam_rows(side(i, ci), side(k, ck), G @ out[k], h=h,
                                      plane_radius=ASSEMBLY_PLANE_RADIUS_H, symmetric=True,
                                      robust=ASSEMBLY_ROBUST)
                if rows is None:
                    continue
                # k's motion in i's frame: the world motion of k less that of i, carried over
                J = rows[0] @ _twist_adjoint(G)
                JJ, Jr = J.T @ J, J.T @ rows[1]
                a, b = col[i], col[k]
                H[a:a + 6, a:a + 6] += JJ
                H[b:b + 6, b:b + 6] += JJ
                H[a:a + 6, b:b + 6] -= JJ
                H[b:b + 6, a:a + 6] -= JJ
                g[b:b + 6] += Jr
                g[a:a + 6] -= Jr
        free = np.ones(len(g), dtype=bool)
        for i in fixed:
            free[col[i]:col[i] + 6] = False
        Hf = H[np.ix_(free, free)]
        add_ridge(Hf)
        x = np.zeros(len(g))
        x[free] = np.linalg.solve(Hf, g[free])
        for i in members:
            out[i] = small_motion(x[col[i]:col[i] + 6]) @ out[i]
        step = x.reshape(-1, 6)
        h_min = min(data[i].h for i in members)
        if np.abs(step[:, :3]).max() < 0.1 * settled_h and \
                np.abs(step[:, 3:]).max() < settled_h * h_min:
            break
    return out


def _component_anchors(members: list[int], links: list) -> set[int]:
    """The first fragment (in `members`' order) of each connected component of `links`."""
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    pos = {i: x for x, i in enumerate(members)}
    ij = np.array([(pos[c[0]], pos[c[1]]) for c in links], dtype=np.int64).reshape(-1, 2)
    m = len(members)
    graph = coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(m, m))
    _, label = connected_components(graph, directed=False)
    _, first = np.unique(label, return_index=True)
    return {members[x] for x in first}


#: In the assembled frame, two fragments of one component that no join links are also in
#: contact where at least this many stations (spacings) of their edges lie within
#: ``SEAM_TOL_H * h`` of each other (:func:`polish_assembly`).
MIN_CONTACT_H = 10


def edge_contact(edges_i: Sequence[np.ndarray], edges_k: Sequence[np.ndarray],
                 tol: float, min_stations: int = MIN_CONTACT_H) -> tuple[int, int, int] | None:
    """The curve pair of two placed fragments whose edges run together longest.

    Parameters
    ----------
    edges_i, edges_k : sequence of ndarray of shape (M, 3)
        The two fragments' edge stations per curve, in one frame.
    tol : float
        A station of i is in contact when one of k's lies within `tol` (coordinate units).
    min_stations : int
        Fewest stations in contact that count.

    Returns
    -------
    (int, int, int) or None
        ``(stations of i in contact, curve of i, curve of k)`` of the pair with the most
        (ties: the first curve of k, then of i); None when no pair has `min_stations`.
    """
    from scipy.spatial import cKDTree

    best = None
    for ck, ek in enumerate(edges_k):
        tree = cKDTree(ek)
        for ci, ei in enumerate(edges_i):
            n = int(np.isfinite(tree.query(ei, distance_upper_bound=tol)[0]).sum())
            if n >= min_stations and (best is None or n > best[0]):
                best = (n, ci, ck)
    return best


def contacts(poses: np.ndarray, used: Sequence[Join], data: Sequence[MatchData]) -> list:
    """Edge contacts ``(i, k, curve_i, curve_k)`` between fragments of one component.

    Fragments a join links already touch; these are the further seams the assembly closed
    (the loops of a jigsaw), found where the placed edges run together.
    """
    from scipy.sparse import coo_matrix
    from scipy.sparse.csgraph import connected_components

    n = len(poses)
    linked = {(min(j.a, j.b), max(j.a, j.b)) for j in used}
    ij = np.array(sorted(linked), dtype=np.int64).reshape(-1, 2)
    graph = coo_matrix((np.ones(len(ij)), (ij[:, 0], ij[:, 1])), shape=(n, n))
    _, comp = connected_components(graph, directed=False)
    members = sorted({j.a for j in used} | {j.b for j in used})
    placed_edges = {i: [e @ poses[i][:3, :3].T + poses[i][:3, 3] for e in data[i].edges]
                    for i in members}
    out = []
    for x, i in enumerate(members):
        for k in members[x + 1:]:
            if comp[i] != comp[k] or (i, k) in linked:
                continue
            best = edge_contact(placed_edges[i], placed_edges[k],
                                SEAM_TOL_H * 0.5 * (data[i].h + data[k].h))
            if best is not None:
                out.append((i, k, best[1], best[2]))
    return out
