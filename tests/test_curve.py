"""Tests of refit3d.curve: knots, interpolation, smoothing fit, invariants, CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.interpolate import BSpline, make_interp_spline
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from refit3d.cli import main
from refit3d.curve import (
    KAPPA_GUARD,
    Curve,
    NurbsCurve,
    curve_from_spline,
    derivative_noise,
    estimate_noise,
    fit_curve,
    hartley_judd_knots,
    interpolate_bspline,
    noise_floor,
)
from refit3d.errors import InputError

# ---- analytic curves ------------------------------------------------------------------------


def circle(t, r=2.0):
    return np.column_stack([r * np.cos(t), r * np.sin(t), np.zeros_like(t)])


def viviani(t, a=1.0):
    return a * np.column_stack([1 + np.cos(t), np.sin(t), 2 * np.sin(t / 2)])


def viviani_kt(t, a=1.0):
    kap = np.sqrt(13 + 3 * np.cos(t)) / (a * (3 + np.cos(t)) ** 1.5)
    tau = 6 * np.cos(t / 2) / (a * (13 + 3 * np.cos(t)))
    return kap, tau


def helix(t, a=1.0, b=0.5):
    return np.column_stack([a * np.cos(t), a * np.sin(t), b * t])


def uneven(n, t_end, rng, closed=True):
    """Parameters whose spacing varies by a factor 3 along the curve, plus jitter."""
    th = np.linspace(0, t_end, n, endpoint=not closed)
    w = 2 * np.pi / t_end
    th = th + 0.5 / w * np.sin(w * th)
    jit = rng.uniform(-0.2, 0.2, n) * t_end / n
    if not closed:
        jit[[0, -1]] = 0
    return np.sort(th + jit)


def truth_at(points, fn, t_end, closed, kt):
    tt = np.linspace(0, t_end, 100_000, endpoint=not closed)
    _, i = cKDTree(fn(tt)).query(points)
    return kt(tt[i])


def mean_spacing(p, closed):
    seg = np.linalg.norm(np.diff(p, axis=0), axis=1).sum()
    if closed:
        seg += np.linalg.norm(p[0] - p[-1])
    return seg / (len(p) if closed else len(p) - 1)


# ---- Hartley-Judd knots (eq 8-10) ----------------------------------------------------------


def hj_bruteforce_closed(p):
    """eq 9 written out with explicit loops: interval of span m = l_{m-1} + l_m + l_{m+1}."""
    n = len(p)
    sides = [np.linalg.norm(p[(j + 1) % n] - p[j]) for j in range(n)]
    num = [sides[(m - 1) % n] + sides[m] + sides[(m + 1) % n] for m in range(n)]
    tot = sum(num)
    u = [0.0]
    for m in range(n):
        u.append(u[-1] + num[m] / tot)
    return np.array(u)


def test_hartley_judd_square_is_uniform():
    sq = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], float)
    t = hartley_judd_knots(sq, closed=True)
    np.testing.assert_allclose(t, np.arange(-3, 8) / 4.0)


def test_hartley_judd_matches_equation_9():
    rng = np.random.default_rng(1)
    p = rng.normal(size=(9, 3))
    t = hartley_judd_knots(p, closed=True)
    u = hj_bruteforce_closed(p)
    assert len(t) == len(p) + 7
    np.testing.assert_allclose(t[3:3 + len(p) + 1], u, atol=1e-14)
    # periodic continuation of the intervals at both ends
    np.testing.assert_allclose(np.diff(t[:4]), np.diff(u)[-3:], atol=1e-14)
    np.testing.assert_allclose(np.diff(t[-4:]), np.diff(u)[:3], atol=1e-14)


def test_hartley_judd_open_is_clamped():
    rng = np.random.default_rng(2)
    p = np.cumsum(rng.uniform(0.5, 2, size=(7, 3)), axis=0)
    t = hartley_judd_knots(p, closed=False)
    assert len(t) == len(p) + 6
    np.testing.assert_array_equal(t[:4], 0.0)  # eq 8
    np.testing.assert_array_equal(t[-4:], 1.0)  # eq 10
    assert np.all(np.diff(t) >= 0)
    # interval of span m: the (up to) three sides l_{m-1}, l_m, l_{m+1}
    sides = np.linalg.norm(np.diff(p, axis=0), axis=1)
    num = np.array([sides[max(m - 1, 0):m + 2].sum() for m in range(len(sides))])
    np.testing.assert_allclose(np.diff(t[3:-3]), num / num.sum())


# ---- interpolation (eq 11-13) -------------------------------------------------------------


@pytest.mark.parametrize("param", ["hartley-judd", "chord", "centripetal"])
def test_closed_interpolation_passes_through_points_and_is_c2(param):
    rng = np.random.default_rng(3)
    p = viviani(uneven(40, 4 * np.pi, rng))
    c = interpolate_bspline(p, closed=True, param=param)
    assert isinstance(c, NurbsCurve)
    n = len(p)
    np.testing.assert_allclose(c(c.t[3:3 + n]), p, atol=1e-10)
    np.testing.assert_allclose(c.c[-3:], c.c[:3])  # d0 = dn, d1 = dn+1, d2 = dn+2
    for nu in range(3):  # C2 across the seam u = 0 == u = 1
        np.testing.assert_allclose(c([1e-12], nu), c([1 - 1e-12], nu), atol=1e-6)


def test_closed_chord_interpolation_equals_scipy_periodic():
    rng = np.random.default_rng(4)
    p = circle(uneven(25, 2 * np.pi, rng)) + rng.normal(scale=0.01, size=(25, 3))
    ours = interpolate_bspline(p, closed=True, param="chord")
    u = ours.t[3:3 + 26]
    ref = make_interp_spline(u, np.vstack([p, p[:1]]), k=3, bc_type="periodic")
    x = np.linspace(0, 1, 301)
    np.testing.assert_allclose(ours(x), ref(x), atol=1e-10)
    np.testing.assert_allclose(ours(x, 3), ref(x, 3), atol=1e-6)


def test_open_interpolation_natural_ends():
    rng = np.random.default_rng(5)
    p = helix(uneven(30, 4 * np.pi, rng, closed=False))
    c = interpolate_bspline(p, closed=False)
    np.testing.assert_allclose(c(c.t[3:3 + len(p)]), p, atol=1e-10)
    np.testing.assert_allclose(c([0.0, 1.0], 2), 0.0, atol=1e-8)


def test_rational_form_equation_13_and_derivatives():
    rng = np.random.default_rng(6)
    p = viviani(np.linspace(0, 4 * np.pi, 20, endpoint=False))
    w = rng.uniform(0.5, 2.0, 20)
    c = interpolate_bspline(p, closed=True, weights=w)
    plain = interpolate_bspline(p, closed=True)
    np.testing.assert_allclose(c.c, plain.c)  # same control points, other weights
    x = np.sort(rng.uniform(0.01, 0.99, 57))
    x = x[np.abs(x[:, None] - c.t[None, :]).min(axis=1) > 1e-4]  # the 3rd derivative jumps there
    dm = BSpline.design_matrix(x, c.t, 3).toarray()
    ww = c.weights
    ref = (dm * ww) @ c.c / (dm @ ww)[:, None]  # eq 13 written out
    np.testing.assert_allclose(c(x), ref, atol=1e-12)
    eps = 1e-5
    for nu in (1, 2, 3):
        fd = (c(x + eps, nu - 1) - c(x - eps, nu - 1)) / (2 * eps)
        np.testing.assert_allclose(c(x, nu), fd, rtol=1e-4, atol=1e-4 * np.abs(fd).max())
    # unit weights: the plain cubic B-spline
    np.testing.assert_allclose(plain(x), BSpline(plain.t, plain.c, 3)(x), atol=1e-12)


def test_interpolation_curvature_of_circle():
    p = circle(np.linspace(0, 2 * np.pi, 60, endpoint=False), r=2.0)
    c = fit_curve(p, smoothing=0)
    np.testing.assert_allclose(c.kappa, 0.5, rtol=1e-3)
    np.testing.assert_allclose(c.tau, 0.0, atol=1e-8)
    assert c.length == pytest.approx(4 * np.pi, rel=1e-5)


# ---- smoothing fit: analytic references -----------------------------------------------------


def test_circle_clean_and_noisy():
    rng = np.random.default_rng(7)
    t = uneven(200, 2 * np.pi, rng)
    p = circle(t, r=2.0)
    h = mean_spacing(p, True)
    c = fit_curve(p)
    assert isinstance(c, Curve)
    np.testing.assert_allclose(c.kappa, 0.5, rtol=1e-3)
    np.testing.assert_allclose(c.tau, 0.0, atol=1e-3)
    assert c.length == pytest.approx(4 * np.pi, rel=1e-5)
    pn = p + rng.normal(scale=0.3 * h, size=p.shape)
    cn = fit_curve(pn)
    assert np.median(np.abs(cn.kappa - 0.5) / 0.5) < 0.03
    assert np.median(np.abs(cn.tau) / 0.5) < 0.10
    assert cn.noise == pytest.approx(0.3 * h, rel=0.2)


@pytest.mark.parametrize("noise, kap_tol, tau_tol", [(0.0, 1e-3, 5e-3), (0.3, 0.03, 0.2)])
def test_viviani(noise, kap_tol, tau_tol):
    rng = np.random.default_rng(8)
    p = viviani(uneven(400, 4 * np.pi, rng))
    h = mean_spacing(p, True)
    p = p + rng.normal(scale=noise * h, size=p.shape)
    c = fit_curve(p)
    kap, tau = truth_at(c.points, viviani, 4 * np.pi, True, viviani_kt)
    assert np.median(np.abs(c.kappa - kap) / kap) < kap_tol
    assert np.median(np.abs(c.tau - tau) / np.abs(tau).clip(1e-3)) < tau_tol


@pytest.mark.parametrize("noise, kap_tol, tau_tol", [(0.0, 1e-3, 1e-3), (0.3, 0.03, 0.1)])
def test_open_helix(noise, kap_tol, tau_tol):
    rng = np.random.default_rng(9)
    a, b = 1.0, 0.5
    p = helix(uneven(300, 4 * np.pi, rng, closed=False), a, b)
    h = mean_spacing(p, False)
    p = p + rng.normal(scale=noise * h, size=p.shape)
    c = fit_curve(p, closed=False)
    mid = (c.s > 0.1 * c.length) & (c.s < 0.9 * c.length)
    k0, t0 = a / (a * a + b * b), b / (a * a + b * b)
    assert np.median(np.abs(c.kappa[mid] - k0)) / k0 < kap_tol
    assert np.median(np.abs(c.tau[mid] - t0)) / t0 < tau_tol
    assert c.s[0] == 0.0 and c.s[-1] == pytest.approx(c.length)
    # Frenet frame: orthonormal, right-handed; the helix normal points at the axis
    f = np.stack([c.tangent, c.normal, c.binormal], axis=1)
    np.testing.assert_allclose(f @ f.transpose(0, 2, 1), np.broadcast_to(np.eye(3), f.shape),
                               atol=1e-9)
    np.testing.assert_allclose(np.linalg.det(f), 1.0, atol=1e-9)
    radial = -c.points[:, :2] / np.linalg.norm(c.points[:, :2], axis=1)[:, None]
    cosang = np.einsum("ij,ij->i", c.normal[mid, :2], radial[mid])
    assert np.median(cosang) > 0.99


def test_open_ends_keep_torsion():
    # a third-derivative penalty would force tau -> 0 at open ends; the default must not
    a, b = 1.0, 0.5
    p = helix(np.linspace(0, 4 * np.pi, 300), a, b)
    c = fit_curve(p, closed=False, smoothing=0.3)
    t0 = b / (a * a + b * b)
    d = np.minimum(c.s, c.length - c.s) / c.smoothing
    end, next_ = d < 1, (d >= 1) & (d < 2)
    assert end.sum() > 5 and next_.sum() > 5
    assert np.median(np.abs(c.tau[end] - t0)) / t0 < 0.3  # ~1 with a 3rd-derivative penalty
    assert np.median(np.abs(c.tau[next_] - t0)) / t0 < 0.05


def test_stations_and_start_point():
    rng = np.random.default_rng(10)
    p = viviani(uneven(300, 4 * np.pi, rng))
    c = fit_curve(p, step=0.05)
    assert c.s[0] == 0.0
    assert c.step * len(c.s) == pytest.approx(c.length)  # step divides the length exactly
    np.testing.assert_allclose(np.diff(c.s), c.step)
    assert abs(c.step - 0.05) < 0.05 * 0.05 + c.length / len(c.s) ** 2
    np.testing.assert_allclose(c.points[0], p[0], atol=1e-6)  # s = 0 at the first point
    # s grows in input order: the station nearest to p[10] lies ahead of the one of p[0]
    i10 = np.argmin(np.linalg.norm(c.points - p[10], axis=1))
    assert 0 < c.s[i10] < 0.5 * c.length
    # uniform arc length: chord between neighbouring stations ~ step
    chords = np.linalg.norm(np.diff(c.points, axis=0), axis=1)
    np.testing.assert_allclose(chords, c.step, rtol=2e-3)


def test_estimate_noise():
    rng = np.random.default_rng(11)
    p = viviani(uneven(500, 4 * np.pi, rng))
    h = mean_spacing(p, True)
    for nu in (0.1, 0.5):
        pn = p + rng.normal(scale=nu * h, size=p.shape)
        assert estimate_noise(pn) == pytest.approx(nu * h, rel=0.15)


def test_predicted_curvature_noise_matches_measured():
    # circle: kappa error ~ normal component of r'' noise (derivative_noise, order 2)
    rng = np.random.default_rng(21)
    n, r = 400, 1.0
    p0 = circle(np.linspace(0, 2 * np.pi, n, endpoint=False), r=r)
    h = 2 * np.pi * r / n
    sig, ell = 0.3 * h, 6 * h
    errs = []
    for _ in range(4):
        c = fit_curve(p0 + rng.normal(scale=sig, size=p0.shape), smoothing=ell, noise=sig)
        errs.append(c.kappa - 1.0 / r)
    measured = np.std(np.concatenate(errs))
    predicted = derivative_noise(sig, h, ell, 2)
    assert 0.6 < measured / predicted < 1.6


def test_separate_torsion_smoothing_on_wiggly_planar_outline():
    # fine real structure (15 lobes) makes Cp pick a small scale; a smoother torsion fit
    # (torsion_smoothing) removes more of the noise from tau (truly 0 here)
    rng = np.random.default_rng(22)
    n = 900
    t = np.linspace(0, 2 * np.pi, n, endpoint=False)
    p = circle(t, r=1.0) * (1 + 0.04 * np.cos(15 * t))[:, None]
    h = mean_spacing(p, True)
    p = p + rng.normal(scale=0.4 * h, size=p.shape)
    c = fit_curve(p)
    assert c.torsion_smoothing == c.smoothing  # default: one scale
    assert np.median(np.abs(c.tau)) < 0.25 * np.median(c.kappa)
    floor = noise_floor(c.noise, h, float(np.median(c.kappa)), 3)
    assert floor > c.smoothing
    t2 = fit_curve(p, torsion_smoothing=floor)
    assert t2.torsion_smoothing == floor
    np.testing.assert_array_equal(t2.kappa, c.kappa)  # kappa from the main fit
    assert np.median(np.abs(t2.tau)) < 0.85 * np.median(np.abs(c.tau))


# ---- invariance -----------------------------------------------------------------------------


def _noisy_viviani(n=300, noise=0.2, seed=12):
    rng = np.random.default_rng(seed)
    p = viviani(uneven(n, 4 * np.pi, rng))
    return p + rng.normal(scale=noise * mean_spacing(p, True), size=p.shape)


def test_rigid_motion_invariance():
    p = _noisy_viviani()
    c = fit_curve(p)
    rot = Rotation.random(random_state=13)
    q = rot.apply(p) + np.array([10.0, -3.0, 7.0])
    d = fit_curve(q)
    assert d.length == pytest.approx(c.length, rel=1e-9)
    np.testing.assert_allclose(d.kappa, c.kappa, rtol=1e-5)
    np.testing.assert_allclose(d.tau, c.tau, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(d.tangent, rot.apply(c.tangent), atol=1e-6)
    np.testing.assert_allclose(d.normal, rot.apply(c.normal), atol=1e-5)


def _at(c, s):
    """kappa and tau of curve c at arc lengths s (periodic linear interpolation)."""
    period = c.length if c.closed else None
    return (np.interp(s, c.s, c.kappa, period=period), np.interp(s, c.s, c.tau, period=period))


def test_reversed_direction_keeps_kappa_and_tau():
    p = _noisy_viviani()
    c = fit_curve(p)
    rev = p[np.r_[0, np.arange(len(p) - 1, 0, -1)]]  # same first point, opposite order
    d = fit_curve(rev)
    assert d.length == pytest.approx(c.length, rel=1e-6)
    k, t = _at(d, np.mod(d.length - c.s, d.length))
    np.testing.assert_allclose(k, c.kappa, rtol=1e-3, atol=1e-3)
    np.testing.assert_allclose(t, c.tau, atol=2e-3 * np.abs(c.tau).max())
    # the helix, open and reversed
    q = helix(np.linspace(0, 4 * np.pi, 200), 1.0, 0.5)
    o, r = fit_curve(q, closed=False), fit_curve(q[::-1], closed=False)
    np.testing.assert_allclose(r.kappa[::-1], o.kappa, rtol=1e-3)
    np.testing.assert_allclose(r.tau[::-1], o.tau, rtol=1e-3, atol=1e-3)


def test_cyclic_shift_of_start():
    p = _noisy_viviani()
    c = fit_curve(p)
    for j in (77, 201):
        q = np.roll(p, -j, axis=0)
        # same smoothing: only the start differs
        d = fit_curve(q, smoothing=c.smoothing)
        assert d.length == pytest.approx(c.length, rel=1e-4)
        off = c.s[np.argmin(np.linalg.norm(c.points - d.points[0], axis=1))]
        np.testing.assert_allclose(c.points[np.argmin(np.abs(c.s - off))], d.points[0],
                                   atol=c.step)
        k, t = _at(c, np.mod(off + d.s, c.length))
        assert np.median(np.abs(d.kappa - k)) < 0.01 * np.median(c.kappa)
        assert np.median(np.abs(d.tau - t)) < 0.02 * np.abs(c.tau).max()
        # default: the same smoothing is selected
        e = fit_curve(q)
        assert e.smoothing == pytest.approx(c.smoothing, rel=0.02)
        k, t = _at(c, np.mod(off + e.s, c.length))
        assert np.median(np.abs(e.kappa - k)) < 0.01 * np.median(c.kappa)
    # the least-squares option depends on where its knots fall: it is a weaker default
    a = fit_curve(p, method="lsq")
    b = fit_curve(np.roll(p, -77, axis=0), method="lsq", smoothing=a.smoothing)
    assert b.length == pytest.approx(a.length, rel=1e-3)


def test_denser_and_sparser_sampling():
    rng = np.random.default_rng(14)
    res = []
    for n in (150, 300, 900):
        p = viviani(uneven(n, 4 * np.pi, rng))
        res.append(fit_curve(p, step=0.05))
    for c in res[:2]:
        d = res[2]
        assert c.length == pytest.approx(d.length, rel=1e-4)
        assert len(c.s) == len(d.s)  # same step: sampled alike
        np.testing.assert_allclose(c.kappa, d.kappa, rtol=1e-2)
        np.testing.assert_allclose(c.tau, d.tau, atol=1e-2)


def test_point_order_not_hidden_state():
    p = _noisy_viviani()
    p_copy = p.copy()
    a, b = fit_curve(p), fit_curve(p)
    np.testing.assert_array_equal(p, p_copy)
    np.testing.assert_array_equal(a.kappa, b.kappa)


def test_quintic_option_and_cubic_option():
    p = _noisy_viviani(noise=0.0)
    c3, c5 = fit_curve(p, degree=3), fit_curve(p, degree=5)
    assert c3.degree == 3 and c5.degree == 5
    kap, _ = truth_at(c5.points, viviani, 4 * np.pi, True, viviani_kt)
    assert np.median(np.abs(c5.kappa - kap) / kap) < 1e-3


def test_curve_from_spline_open_range():
    c = interpolate_bspline(helix(np.linspace(0, 2 * np.pi, 40)), closed=False)
    cv = curve_from_spline(c, step=0.1)
    assert cv.s[-1] == pytest.approx(cv.length)
    assert cv.length == pytest.approx(2 * np.pi * np.sqrt(1.25), rel=1e-4)


@pytest.mark.parametrize("n", [6, 8, 12])
def test_few_points_on_a_tight_loop(n):
    p = circle(np.linspace(0, 2 * np.pi, n, endpoint=False), r=1.0)
    c = fit_curve(p)
    assert np.median(np.abs(c.kappa - 1.0)) < 0.02
    assert c.length == pytest.approx(2 * np.pi, rel=0.01)
    assert c.noise < 1e-3


def test_torsion_guard_on_noisy_straight_line():
    rng = np.random.default_rng(23)
    x = np.linspace(0, 10, 200)
    p = np.column_stack([x, 0 * x, 0 * x]) + rng.normal(scale=0.01, size=(200, 3))
    c = fit_curve(p, closed=False)
    assert np.all(np.isfinite(c.tau)) and np.all(np.isfinite(c.normal))
    # kappa within (white) noise of 0: no osculating plane, tau = 0 there
    guard = KAPPA_GUARD * derivative_noise(c.noise, c.length / 199, c.smoothing, 2,
                                           closed=False)
    low = c.kappa <= guard
    assert low.any()
    np.testing.assert_array_equal(c.tau[low], 0.0)
    np.testing.assert_allclose(np.linalg.norm(c.normal, axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(np.einsum("ij,ij->i", c.normal, c.tangent), 0.0, atol=1e-12)


# ---- bad input ------------------------------------------------------------------------------


def test_bad_input():
    with pytest.raises(InputError, match=r"points: expected an array of shape \(N, 3\)"):
        fit_curve(np.zeros((10, 2)))
    with pytest.raises(InputError, match="at least 6"):
        fit_curve(np.eye(3))
    with pytest.raises(InputError, match="NaN"):
        fit_curve(np.full((10, 3), np.nan))
    with pytest.raises(InputError, match="param: expected one of"):
        interpolate_bspline(circle(np.arange(8.0)), param="uniform")
    with pytest.raises(InputError, match="weights: expected 8 finite positive"):
        interpolate_bspline(circle(np.arange(8.0)), weights=np.ones(5))
    with pytest.raises(InputError, match="degree: expected 3 or 5"):
        fit_curve(circle(np.arange(20.0) / 3), degree=4)
    with pytest.raises(InputError, match="step: expected a finite positive"):
        fit_curve(circle(np.arange(20.0) / 3), step=-1.0)
    with pytest.raises(InputError, match="zero-length"):
        hartley_judd_knots(np.array([[0, 0, 0], [0, 0, 0], [1, 0, 0.0]]))


def test_unstable_fit_on_too_few_points_is_refused():
    # 8 noisy points on a half circle of radius 3: the smoothing fit oscillated between them
    # and each arc-length refit fed the next (old code: a curve about 19 times the polyline)
    rng = np.random.default_rng(3)
    t = np.linspace(0, np.pi, 8)
    p = 3 * np.column_stack([np.cos(t), np.sin(t), 0 * t]) + rng.normal(scale=0.25, size=(8, 3))
    with pytest.raises(InputError, match="unstable on these 8 points .* too few points"):
        fit_curve(p, closed=False)
    # the same half circle, sampled densely enough, fits
    t = np.linspace(0, np.pi, 60)
    q = 3 * np.column_stack([np.cos(t), np.sin(t), 0 * t]) + rng.normal(scale=0.02, size=(60, 3))
    c = fit_curve(q, closed=False)
    assert c.length == pytest.approx(3 * np.pi, rel=0.03)
    assert np.median(c.kappa) == pytest.approx(1 / 3, rel=0.1)


def test_refits_do_not_feed_their_own_wiggles():
    # An open contour of 79 points (a generated vase piece at 0.2 % noise): each arc-length
    # refit grew the curve (0.87, 0.90, 0.98, then 1.53 times the polyline) until it was
    # 6,000 times as long as the polyline; the refit that grows it by over 20 % is not taken.
    from refit3d import pipeline, synth
    from refit3d.io import Fragment

    v = synth.make_broken_vessel(shape="vase", pieces=12, noise=0.002, points=30000, seed=0)
    p = dict(v.pieces)["piece_09"]
    br, loops = pipeline.fragment_contours(Fragment(name="p", file="p", points=p),
                                           pipeline.Params())
    c, h = loops[0], br.h
    assert len(c) == 79 and not c.closed
    cv = fit_curve(p[c.indices], closed=c.closed, h=h)
    assert 0.8 < cv.length / c.length(p) < 1.0
    assert len(cv.s) < 1.2 * c.length(p) / h


def test_duplicate_points_are_dropped():
    p = circle(np.linspace(0, 2 * np.pi, 50, endpoint=False))
    q = np.insert(p, [5, 20, 20], p[[4, 19, 19]], axis=0)
    a, b = fit_curve(p, smoothing=0), fit_curve(q, smoothing=0)
    np.testing.assert_allclose(a.kappa, b.kappa, rtol=1e-9)


# ---- CLI ------------------------------------------------------------------------------------


def test_cli_curve_json(tmp_path, capsys):
    p = circle(np.linspace(0, 2 * np.pi, 120, endpoint=False), r=2.0)
    f = tmp_path / "loop.xyz"
    np.savetxt(f, p)
    assert main(["curve", str(f), "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert set(out) >= {"length", "s", "kappa", "tau"}
    assert out["length"] == pytest.approx(4 * np.pi, rel=1e-4)
    assert out["s"][0] == 0.0
    assert len(out["s"]) == len(out["kappa"]) == len(out["tau"])
    np.testing.assert_allclose(out["kappa"], 0.5, rtol=1e-3)
    q = tmp_path / "arc.xyz"
    np.savetxt(q, p[:60])
    assert main(["curve", str(q), "--open", "--json"]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["length"] == pytest.approx(2 * np.pi * 59 / 60, rel=1e-3)
    assert main(["curve", str(q), "--open"]) == 0
    assert "stations" in capsys.readouterr().out
    bad = tmp_path / "bad.xyz"
    bad.write_text("1 2 3\n")
    assert main(["curve", str(bad)]) == 2
