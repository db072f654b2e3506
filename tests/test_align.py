"""Tests of refit3d.align: Kabsch, trimmed ICP, join refinement and join verification."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from _helpers import rigid
from refit3d.align import (
    IcpResult,
    VerifyThresholds,
    apply_transform,
    icp,
    kabsch,
    refine_join,
    surface_step,
    verify_join,
)
from refit3d.errors import InputError
from refit3d.neighbors import point_spacing


def inv(T: np.ndarray) -> np.ndarray:
    return np.linalg.inv(T)


def rot_deg(T: np.ndarray, S: np.ndarray) -> float:
    return float(np.degrees(Rotation.from_matrix(T[:3, :3] @ S[:3, :3].T).magnitude()))


def about_axis(angle: float, axis: np.ndarray, point: np.ndarray) -> np.ndarray:
    """Rotation by `angle` (radians) about the line through `point` along `axis`."""
    axis = np.asarray(axis, float) / np.linalg.norm(axis)
    R = Rotation.from_rotvec(angle * axis).as_matrix()
    W = np.eye(4)
    W[:3, :3] = R
    W[:3, 3] = point - R @ point
    return W


# ---------------------------------------------------------------------------- kabsch


@pytest.mark.parametrize("seed", range(5))
def test_kabsch_recovers_rigid_motion_exactly(seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(50, 3))
    T = rigid(seed, scale=5.0)
    got = kabsch(src, apply_transform(T, src))
    np.testing.assert_allclose(got, T, atol=1e-10)
    np.testing.assert_allclose(apply_transform(got, src), apply_transform(T, src), atol=1e-10)


@pytest.mark.parametrize("seed", range(5))
def test_kabsch_with_noise_is_close(seed):
    rng = np.random.default_rng(100 + seed)
    src = rng.uniform(-1, 1, size=(300, 3))
    T = rigid(seed)
    dst = apply_transform(T, src) + rng.normal(scale=1e-3, size=src.shape)
    got = kabsch(src, dst)
    assert rot_deg(got, T) < 0.05
    assert np.linalg.norm(got[:3, 3] - T[:3, 3]) < 5e-4


@pytest.mark.parametrize("seed", range(5))
def test_kabsch_never_returns_a_reflection(seed):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(20, 3))
    mirrored = src * [-1.0, 1.0, 1.0]  # the best orthogonal map is a reflection
    for dst in (mirrored, rng.normal(size=(20, 3)), src[:, [1, 0, 2]]):
        R = kabsch(src, dst)[:3, :3]
        assert np.linalg.det(R) == pytest.approx(1.0, abs=1e-12)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)


def test_kabsch_planar_points_and_weights():
    rng = np.random.default_rng(7)
    src = np.c_[rng.normal(size=(30, 2)), np.zeros(30)]  # coplanar: det correction matters
    T = rigid(7)
    dst = apply_transform(T, src)
    np.testing.assert_allclose(kabsch(src, dst), T, atol=1e-10)
    # Zero-weight outliers are ignored.
    dst_bad = dst.copy()
    dst_bad[:5] += 10.0
    w = np.ones(30)
    w[:5] = 0
    np.testing.assert_allclose(kabsch(src, dst_bad, weights=w), T, atol=1e-10)
    assert not np.allclose(kabsch(src, dst_bad), T, atol=1e-3)


def test_kabsch_rejects_bad_input():
    with pytest.raises(InputError, match=r"src and dst: expected the same shape"):
        kabsch(np.zeros((4, 3)), np.zeros((5, 3)))
    with pytest.raises(InputError, match=r"weights: expected shape \(4,\)"):
        kabsch(np.zeros((4, 3)), np.zeros((4, 3)), weights=[1, 2])
    with pytest.raises(InputError, match=r"weights: expected finite non-negative"):
        kabsch(np.zeros((4, 3)), np.zeros((4, 3)), weights=[1, -1, 0, 0])
    with pytest.raises(InputError, match=r"src: expected an array of shape \(N, 3\)"):
        kabsch(np.zeros((4, 2)), np.zeros((4, 2)))


# ---------------------------------------------------------------------------- icp


def helix(t: np.ndarray) -> np.ndarray:
    """A generic space curve (a true helix would slide along itself)."""
    return np.c_[np.cos(t), np.sin(t) * (1 + 0.3 * np.cos(3 * t)), 0.2 * t + 0.1 * np.sin(2 * t)]


@pytest.mark.parametrize("seed", range(3))
def test_icp_curve_partial_overlap(seed):
    rng = np.random.default_rng(seed)
    dst = helix(np.sort(rng.uniform(0, 6, 600)))
    # the source shares only [3, 6] with the target; [6, 8] has no counterpart
    src_true = helix(np.sort(rng.uniform(3, 8, 500)))
    G = rigid(seed, scale=2.0)
    src = apply_transform(G, src_true)        # src in its own frame; inv(G) maps it back
    P = np.eye(4)
    P[:3, :3] = Rotation.from_rotvec(np.radians(4) * rng.normal(size=3) / np.sqrt(3)).as_matrix()
    P[:3, 3] = rng.normal(scale=0.03, size=3)
    init = P @ inv(G)
    res = icp(src, dst, init=init, max_dist=0.2, trim=0.55, iterations=100)
    assert isinstance(res, IcpResult)
    assert rot_deg(res.transform, inv(G)) < 0.5
    moved = apply_transform(res.transform, src)
    assert np.abs(moved - src_true).max() < 0.03
    assert res.rms < 0.02
    assert 0.4 < res.inlier_fraction <= 0.55 + 1e-9
    # Without trimming or gate, the unmatched part pulls the result away.
    bad = icp(src, dst, init=init, trim=1.0, iterations=100)
    assert np.abs(apply_transform(bad.transform, src) - src_true).max() > 0.1


def saddle(n: int, rng, x=(-1, 1), y=(-1, 1)) -> tuple[np.ndarray, np.ndarray]:
    u = rng.uniform(*x, n)
    v = rng.uniform(*y, n)
    p = np.c_[u, v, 0.4 * (u**2 - v**2)]
    nrm = np.c_[-0.8 * u, 0.8 * v, np.ones(n)]
    return p, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)


@pytest.mark.parametrize("plane", [False, True])
def test_icp_surface_partial_overlap(plane):
    rng = np.random.default_rng(3)
    dst, dst_n = saddle(4000, rng, x=(-1, 0.4))
    src_true, _ = saddle(3000, rng, x=(-0.4, 1))   # independent samples, 50% overlap
    h = point_spacing(dst)
    G = rigid(11)
    src = apply_transform(G, src_true)
    P = about_axis(np.radians(5), [1, 2, 3], np.zeros(3))
    P[:3, 3] += [0.03, -0.02, 0.02]
    res = icp(src, dst, init=P @ inv(G), max_dist=3 * h, trim=0.5, iterations=60,
              dst_normals=dst_n if plane else None)
    err = np.abs(apply_transform(res.transform, src) - src_true).max()
    assert err < h, err
    assert rot_deg(res.transform, inv(G)) < 1.0


def test_icp_identity_is_a_fixed_point_and_validates():
    rng = np.random.default_rng(0)
    p = rng.normal(size=(100, 3))
    res = icp(p, p, max_dist=1.0, trim=1.0)
    np.testing.assert_allclose(res.transform, np.eye(4), atol=1e-12)
    assert res.rms < 1e-12 and res.n_inliers == 100 and res.converged
    with pytest.raises(InputError, match="trim"):
        icp(p, p, trim=0.0)
    with pytest.raises(InputError, match="max_dist"):
        icp(p, p, max_dist=-1)
    with pytest.raises(InputError, match=r"init: expected shape \(4, 4\)"):
        icp(p, p, init=np.eye(3))


# ---------------------------------------------------------------------------- two halves

CAP_THETA = 0.9
AMP, FREQ = 0.06, 9.0


def cap_points(n: int, rng) -> tuple[np.ndarray, np.ndarray]:
    """About `n` near-uniform samples of a spherical cap of the unit sphere (polar angle <=
    CAP_THETA): a Fibonacci lattice, jittered by a fifth of its spacing, as a scanner's
    regular grid rather than independent random points."""
    area_frac = (1 - np.cos(CAP_THETA)) / 2
    m = int(n / area_frac)
    k = np.arange(m) + 0.5
    z = 1 - 2 * k / m
    phi = np.pi * (1 + 5**0.5) * k
    s = np.sqrt(1 - z**2)
    p = np.c_[s * np.cos(phi), s * np.sin(phi), z]
    p = p[z >= np.cos(CAP_THETA)]
    p += rng.normal(scale=0.2 * np.sqrt(4 * np.pi / m) / 2, size=p.shape)
    p /= np.linalg.norm(p, axis=1, keepdims=True)
    return p, p.copy()


def split_curve() -> np.ndarray:
    """The wiggly split curve x = AMP sin(FREQ y) on the sphere, inside the cap, densely."""
    y = np.linspace(-1, 1, 20001)
    x = AMP * np.sin(FREQ * y)
    z = np.sqrt(np.clip(1 - x**2 - y**2, 0, None))
    return np.c_[x, y, z][z > np.cos(CAP_THETA)]


def seam_stations(h: float, side: float) -> np.ndarray:
    """Stations of a fragment's contour along the split curve, like the pipeline's: evenly
    spaced (h / 2 apart) and 0.35 h inside the fragment (`side` -1 for A, x < f(y); +1
    for B), as a contour through the fragment's outermost points runs."""
    c = split_curve()
    step = np.r_[0, np.cumsum(np.linalg.norm(np.diff(c, axis=0), axis=1))]
    keep = np.searchsorted(step, np.arange(0, step[-1], h / 2))
    c = c[keep]
    fp = AMP * FREQ * np.cos(FREQ * c[:, 1])
    u = np.c_[np.ones(len(c)), -fp, np.zeros(len(c))]     # towards x > f(y), i.e. into B
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    p = c + side * 0.35 * h * u
    return p / np.linalg.norm(p, axis=1, keepdims=True)   # back onto the sphere


def make_halves() -> dict:
    rng = np.random.default_rng(0)
    p, n = cap_points(6000, rng)
    m = p[:, 0] < AMP * np.sin(FREQ * p[:, 1])
    h = point_spacing(p)
    A, NA, Bw, NBw = p[m], n[m], p[~m], n[~m]
    SA, SBw = seam_stations(h, -1.0), seam_stations(h, 1.0)
    G = rigid(5, scale=2.0)                      # B's own frame
    B, NB, SB = apply_transform(G, Bw), NBw @ G[:3, :3].T, apply_transform(G, SBw)
    return dict(A=A, NA=NA, SA=SA, B=B, NB=NB, SB=SB, T=inv(G), h=h)


@pytest.fixture(scope="module")
def halves() -> dict:
    """Two halves of a spherical cap split along a wiggly curve; B in its own frame."""
    return make_halves()


def run(hv, T, **kw):
    return verify_join(hv["A"], hv["NA"], hv["SA"], hv["B"], hv["NB"], hv["SB"], T,
                       h=hv["h"], **kw)


def test_verify_accepts_true_join(halves):
    v = run(halves, halves["T"])
    assert v.accepted, v.reason
    assert v.reason.startswith("accepted")
    h = halves["h"]
    assert v.rms < 1.0 * h
    assert v.overlap_fraction == 0.0
    assert v.normal_agreement > 0.99
    assert v.evidence["side_fraction"] > 0.95
    # seam length ~ the analytic length of the split curve inside the cap
    c = split_curve()
    true_len = np.linalg.norm(np.diff(c, axis=0), axis=1).sum()
    assert v.seam_length == pytest.approx(true_len, rel=0.1)
    # without normals (estimated by PCA) the verdict is the same
    v2 = verify_join(halves["A"], None, halves["SA"], halves["B"], None, halves["SB"],
                     halves["T"], h=h)
    assert v2.accepted, v2.reason


def test_the_pipelines_side_bar_keeps_a_true_join(halves):
    from refit3d import joins

    th = joins.VERIFY_THRESHOLDS
    assert th.min_side_fraction > VerifyThresholds().min_side_fraction
    v = run(halves, halves["T"], thresholds=th)
    assert v.accepted, v.reason
    assert v.evidence["side_fraction"] >= th.min_side_fraction


def test_verify_is_invariant_to_frame_and_point_order(halves):
    hv = halves
    v = run(hv, hv["T"])
    rng = np.random.default_rng(1)
    G = rigid(9, scale=3.0)                    # move A's frame
    pa, pb = rng.permutation(len(hv["A"])), rng.permutation(len(hv["B"]))
    v2 = verify_join(apply_transform(G, hv["A"])[pa], (hv["NA"] @ G[:3, :3].T)[pa],
                     apply_transform(G, hv["SA"]), hv["B"][pb], hv["NB"][pb], hv["SB"],
                     G @ hv["T"], h=hv["h"])
    assert v2.accepted == v.accepted
    for key in ("rms", "seam_length", "overlap_fraction", "normal_agreement", "side_fraction"):
        assert v2.evidence[key] == pytest.approx(v.evidence[key], rel=1e-6, abs=1e-9), key


def test_verify_with_prebuilt_trees_gives_the_same_verdict(halves):
    from scipy.spatial import cKDTree

    hv = halves
    trees = (cKDTree(hv["A"]), cKDTree(hv["B"]))
    S = np.eye(4)
    S[:3, 3] = [-0.3, 0.05, 0]
    for T in (hv["T"], S @ hv["T"]):
        v, v2 = run(hv, T), run(hv, T, trees=trees)
        assert (v2.accepted, v2.check) == (v.accepted, v.check)
        assert v2.evidence == pytest.approx(v.evidence)


def test_verify_rejects_shifted_pose(halves):
    h = halves["h"]
    S = np.eye(4)
    S[:3, 3] = [-0.3, 0.05, 0]                 # B slid over A
    v = run(halves, S @ halves["T"])
    assert not v.accepted
    S[:3, 3] = [3 * h, 0, 0]                   # B pulled 3h away from A
    v = run(halves, S @ halves["T"])
    assert not v.accepted


def test_verify_rejects_flipped_mate_realigned_on_its_contour(halves):
    """B turned 180 deg about the surface normal at the seam, then ICP'd onto A's contour:
    the contours still coincide along a stretch, but B now lies folded over A."""
    hv = halves
    c = hv["SA"].mean(axis=0)
    W = about_axis(np.pi, c, c)
    r = icp(hv["SB"], hv["SA"], init=W @ hv["T"], max_dist=5 * hv["h"], trim=0.7,
            iterations=50)
    v = run(hv, r.transform)
    assert not v.accepted
    assert "overlap" in v.reason
    assert v.overlap_fraction > 0.5


def test_verify_side_test_catches_folded_mate(halves):
    """With the overlap and fit tests disabled, a fold onto A is still caught by the side
    test."""
    hv = halves
    c = hv["SA"].mean(axis=0)
    W = about_axis(np.pi, c, c)
    r = icp(hv["SB"], hv["SA"], init=W @ hv["T"], max_dist=5 * hv["h"], trim=0.7,
            iterations=50)
    v = run(hv, r.transform, thresholds=VerifyThresholds(max_overlap=1.0, max_fill_error=9.0,
                                                         min_fill_ok=0.0))
    assert not v.accepted
    assert "same side" in v.reason


def plane_halves(seed=0):
    """A square split along x = 0, sampled on a jittered grid; contours: the points of each
    half nearest the split line."""
    rng = np.random.default_rng(seed)
    g = np.arange(-1, 1, 2 / 70) + 1 / 70
    xy = np.stack(np.meshgrid(g, g), -1).reshape(-1, 2)
    xy += rng.uniform(-0.3, 0.3, xy.shape) * (2 / 70)
    p = np.c_[xy, np.zeros(len(xy))]
    n = np.tile([0.0, 0, 1], (len(p), 1))
    h = point_spacing(p)
    m = p[:, 0] < 0
    A, B = p[m], p[~m]
    ys = np.arange(-1, 1, h / 2)
    SA = A[np.unique(cKDTree(A).query(np.c_[np.zeros_like(ys), ys, 0 * ys])[1])]
    SB = B[np.unique(cKDTree(B).query(np.c_[np.zeros_like(ys), ys, 0 * ys])[1])]
    return A, n[m], SA, B, n[~m], SB, h


@pytest.mark.parametrize("deg", [40, 90])
def test_verify_rejects_hinged_mate(deg):
    """A straight seam lets B hinge about it with the contours still coinciding: the
    normals must disagree."""
    A, NA, SA, B, NB, SB, h = plane_halves()
    v = verify_join(A, NA, SA, B, NB, SB, np.eye(4), h=h)
    assert v.accepted and v.check == "accepted"
    W = about_axis(np.radians(deg), [0, 1, 0], np.zeros(3))
    v = verify_join(A, NA, SA, B, NB, SB, W, h=h)
    assert not v.accepted
    assert "normals" in v.reason or "do not fit" in v.reason
    assert v.evidence["seam_fraction_a"] > 0.9
    # with the fit test off, the normals reject it
    v = verify_join(A, NA, SA, B, NB, SB, W, h=h,
                    thresholds=VerifyThresholds(max_fill_error=9.0, min_fill_ok=0.0))
    assert not v.accepted and "normals" in v.reason and v.check == "normals"
    assert v.evidence["normal_angle_deg"] > deg - 10
    assert v.evidence["bend_excess_deg"] > 25


def test_verify_measures_a_slight_kink_that_it_accepts():
    """B hinged 6 degrees about the straight seam: within ``max_normal_angle``, so the
    verdict stands, but the evidence holds the kink (the plane bends nowhere on its own) and
    the normals' tilt from the scatter (none on a noise-free plane), which the join's score
    weighs (:func:`refit3d.joins._score`)."""
    A, NA, SA, B, NB, SB, h = plane_halves()
    W = about_axis(np.radians(6.0), [0, 1, 0], np.zeros(3))
    v = verify_join(A, NA, SA, B, NB, SB, W, h=h)
    assert v.accepted, v.reason
    assert v.evidence["bend_excess_deg"] == pytest.approx(6.0, abs=0.3)
    assert v.evidence["normal_noise_deg"] < 1e-6
    flat = verify_join(A, NA, SA, B, NB, SB, np.eye(4), h=h)
    assert flat.evidence["bend_excess_deg"] == pytest.approx(0.0, abs=0.1)


def test_verify_records_the_normals_tilt_from_the_points_scatter():
    """Noise of 0.2 h along the normal: the scale of the tilt it gives the normals is
    ``atan(scatter / r)`` over the continuity discs of radius ``local_radius h``."""
    A, NA, SA, B, NB, SB, h = plane_halves()
    rng = np.random.default_rng(1)
    A, B = A.copy(), B.copy()
    A[:, 2] += rng.normal(0.0, 0.2 * h, len(A))
    B[:, 2] += rng.normal(0.0, 0.2 * h, len(B))
    v = verify_join(A, NA, SA, B, NB, SB, np.eye(4), h=h)
    assert v.accepted, v.reason
    scatter = v.evidence["surface_noise_h"] * h
    r = VerifyThresholds().local_radius * h
    assert v.evidence["normal_noise_deg"] == pytest.approx(np.degrees(np.arctan(scatter / r)))
    assert 1.0 < v.evidence["normal_noise_deg"] < 5.0


@pytest.mark.parametrize("offset", [0.0, 0.1, 0.3])
def test_surface_step_measures_the_offset_between_the_halves(offset):
    """B lifted `offset` h off A's plane (B in its own frame): the fitted step is the lift,
    and the points' scatter about the fitted surfaces is that of a plane, 0."""
    A, NA, SA, B, NB, SB, h = plane_halves()
    G = rigid(3, scale=2.0)                    # B's own frame
    lift = np.eye(4)
    lift[2, 3] = offset * h
    T = lift @ inv(G)                          # b -> a
    fits = surface_step(A, cKDTree(A), apply_transform(G, B), cKDTree(apply_transform(G, B)),
                        SA[::8], inv(T), radius=4 * h)
    assert len(fits) == len(SA[::8])
    assert np.median(fits[:, 0]) == pytest.approx(offset * h, rel=0.02, abs=1e-9)
    assert np.max(fits[:, 1]) < 1e-9


def test_surface_step_sees_one_surface_across_a_curved_seam(halves):
    """On the sphere cap (radius 1, about 40 h), where each half disc's mean normal is
    tilted by the curvature, the halves are one surface: the step is a small fraction of
    h, and lifting B by 0.3 h radially (a sphere of radius 1 + 0.3 h) shows as 0.3 h."""
    hv, h = halves, halves["h"]
    tree_b = cKDTree(hv["B"])
    fits = surface_step(hv["A"], cKDTree(hv["A"]), hv["B"], tree_b, hv["SA"][::6],
                        np.linalg.inv(hv["T"]), radius=4 * h)
    assert len(fits) >= 10
    assert np.median(fits[:, 0]) < 0.05 * h
    lifted = apply_transform(hv["T"], hv["B"]) * (1 + 0.3 * h)
    fits = surface_step(hv["A"], cKDTree(hv["A"]), lifted, cKDTree(lifted), hv["SA"][::6],
                        np.eye(4), radius=4 * h)
    assert np.median(fits[:, 0]) == pytest.approx(0.3 * h, rel=0.1)


def test_verify_records_the_step_of_a_mate_lifted_off_the_surface():
    """Contours within the gate, no overlap away from the seam, outlines filling the discs,
    normals parallel: the verdict stands, and only the step in the evidence tells that B
    lies 0.5 h above A's plane (the join's score weighs it)."""
    A, NA, SA, B, NB, SB, h = plane_halves()
    for lift in (0.5, 0.0):
        S = np.eye(4)
        S[2, 3] = lift * h
        v = verify_join(A, NA, SA, B, NB, SB, S, h=h)
        assert v.accepted, v.reason
        assert v.evidence["surface_step_h"] == pytest.approx(lift, rel=0.02, abs=1e-9)
        assert v.evidence["surface_noise_h"] < 1e-9
        assert v.evidence["step_stations"] >= 12


def test_verify_rejects_short_seam():
    A, NA, SA, B, NB, SB, h = plane_halves()
    short = SB[np.abs(SB[:, 1]) < 2 * h]     # b's contour touches a's over ~4h only
    v = verify_join(A, NA, SA, B, NB, short, np.eye(4), h=h)
    assert not v.accepted and "shorter" in v.reason


def test_verify_validates():
    A, NA, SA, B, NB, SB, h = plane_halves()
    with pytest.raises(InputError, match="h: expected a positive"):
        verify_join(A, NA, SA, B, NB, SB, np.eye(4), h=0)
    with pytest.raises(InputError, match="transform: expected a rigid motion"):
        verify_join(A, NA, SA, B, NB, SB, 2 * np.eye(4), h=h)
    with pytest.raises(InputError, match="normals_a: expected"):
        verify_join(A, NA[:-1], SA, B, NB, SB, np.eye(4), h=h)


# ---------------------------------------------------------------------------- refine


@pytest.mark.parametrize("seed", range(3))
def test_refine_join_improves_a_perturbed_pose(halves, seed):
    """From 5 deg and 2 h off, refinement comes back to within the inherent bias: the two
    contours are each about half a spacing inside their fragment, and closing that gap
    moves B by up to about one h."""
    hv = halves
    h = hv["h"]
    rng = np.random.default_rng(seed)
    P = about_axis(np.radians(5.0), rng.normal(size=3), hv["SA"].mean(axis=0))
    P[:3, 3] += rng.normal(size=3) * 2 * h / np.sqrt(3)
    T0 = P @ hv["T"]
    T1, rms = refine_join(hv["A"], hv["SA"], hv["B"], hv["SB"], T0, h=h, normals_a=hv["NA"])

    def err(T):
        return np.abs(apply_transform(T, hv["B"]) - apply_transform(hv["T"], hv["B"])).max()

    assert err(T0) > 2 * h
    assert err(T1) < 1.0 * h
    assert rot_deg(T1, hv["T"]) < 2.0
    assert rms < 1.0 * h
    v0, v1 = run(hv, T0), run(hv, T1)
    assert v1.accepted and v1.rms < v0.rms
    # without normals (estimated), the same
    T2, _ = refine_join(hv["A"], hv["SA"], hv["B"], hv["SB"], T0, h=h)
    assert err(T2) < 1.0 * h


@pytest.mark.parametrize("shift", [-1.5, 1.5])
def test_verify_rejects_gap_or_push_across_the_seam(shift):
    """Contours still within the gate, but a 1.5 h gap opens (or B is pushed 1.5 h into A):
    the outlines no longer fill the discs along the seam."""
    A, NA, SA, B, NB, SB, h = plane_halves()
    S = np.eye(4)
    S[0, 3] = shift * h
    v = verify_join(A, NA, SA, B, NB, SB, S, h=h)
    assert not v.accepted
    assert "do not fit" in v.reason or "residual" in v.reason
    assert v.evidence["seam_fraction_a"] > 0.5
    # with the residual test off, the fill rejects it
    v = verify_join(A, NA, SA, B, NB, SB, S, h=h, thresholds=VerifyThresholds(max_rms=9.0))
    assert not v.accepted and "do not fit" in v.reason and v.check == "fill"
    assert (v.evidence["fill_median"] < 0.8) if shift > 0 else (v.evidence["fill_median"] > 1.2)


# ---------------------------------------------------------------------------- generator

@pytest.fixture(scope="module")
def vessel():
    synth = pytest.importorskip("refit3d.synth")
    v = synth.make_broken_vessel(shape="bowl", pieces=6, noise=0.001, points=15000, seed=3)
    gt = v.ground_truth
    pts = [p for _, p in v.pieces]
    seams = [pts[k][np.setdiff1d(r["boundary_indices"], r["rim_indices"])]
             for k, r in enumerate(gt["pieces"])]
    poses = [np.array(r["pose"]) for r in gt["pieces"]]
    h = float(np.median([point_spacing(p) for p in pts]))
    return pts, seams, poses, gt, h


def test_verify_on_generated_vessel_true_poses(vessel):
    """With the true poses, adjacent pieces (seam >= 20 h) are accepted and non-adjacent
    ones rejected; the seams are the (unordered) ground-truth boundary points."""
    pts, seams, poses, gt, h = vessel
    adj = {(i, j): s for i, j, s in gt["adjacency"]}
    n = len(pts)
    n_checked = 0
    for i in range(n):
        for j in range(i + 1, n):
            T = np.linalg.inv(poses[i]) @ poses[j]
            v = verify_join(pts[i], None, seams[i], pts[j], None, seams[j], T, h=h)
            if (i, j) in adj and adj[(i, j)] >= 20 * h:
                assert v.accepted, (i, j, v.reason)
                assert v.rms < 1.25 * h
                n_checked += 1
            elif (i, j) not in adj:
                assert not v.accepted, (i, j, v.reason)
    assert n_checked >= 4


def test_verify_on_generated_vessel_rejects_displaced_mates(vessel):
    """A true neighbour turned 180 deg about A's seam normal and re-fitted on the contours,
    or slid 3 h along the seam, is rejected."""
    pts, seams, poses, gt, h = vessel
    i, j, _ = max(gt["adjacency"], key=lambda r: r[2])
    T = np.linalg.inv(poses[i]) @ poses[j]
    Sb = apply_transform(T, seams[j])
    on = seams[i][cKDTree(Sb).query(seams[i])[0] < 2 * h]
    c = on.mean(axis=0)
    nrm = np.linalg.svd(pts[i][cKDTree(pts[i]).query(c, k=30)[1]] - c)[2][-1]
    W = about_axis(np.pi, nrm, c)
    T1, _ = refine_join(pts[i], seams[i], pts[j], seams[j], W @ T, h=h)
    v = verify_join(pts[i], None, seams[i], pts[j], None, seams[j], T1, h=h)
    assert not v.accepted, v.reason
    tan = np.linalg.svd(on - on.mean(axis=0))[2][0]
    S = np.eye(4)
    S[:3, 3] = 3 * h * tan
    v = verify_join(pts[i], None, seams[i], pts[j], None, seams[j], S @ T, h=h)
    assert not v.accepted, v.reason


def test_seam_residual_does_not_grow_with_the_mate_contour_step(halves):
    # the residual is the distance to b's contour, not to its nearest station: sampling
    # b's contour three times more coarsely must not add the along-curve offset
    h = halves["h"]
    full = run(halves, halves["T"])
    coarse = verify_join(halves["A"], halves["NA"], halves["SA"], halves["B"], halves["NB"],
                         halves["SB"][::3], halves["T"], h=h)
    assert abs(coarse.rms - full.rms) < 0.05 * h


def test_polyline_distance_is_the_distance_to_the_segments():
    from refit3d.align import _polyline_distance

    P = np.column_stack([np.arange(5.0), np.zeros(5), np.zeros(5)])  # stations on the x axis
    q = np.array([[1.5, 0.3, 0.0], [2.0, 0.0, 0.4], [-1.0, 0.0, 0.0], [2.49, 0.0, 0.0]])
    near = np.array([1, 2, 0, 2])
    np.testing.assert_allclose(_polyline_distance(q, P, near), [0.3, 0.4, 1.0, 0.0],
                               atol=1e-12)
