"""Tests of refit3d.match: eq 14 distances, the fuzzy LCS of eq 15, segment matching."""

from __future__ import annotations

import numpy as np
import pytest

import refit3d.match as match_module
from refit3d.errors import InputError
from refit3d.match import (
    DEFAULT_EPS,
    _segment_chain,
    _segment_scores,
    _segment_scores_dense,
    _segment_scores_reference,
    _sparse_matches,
    feature_points,
    feature_scale,
    feature_string,
    lcs_fuzzy,
    lcs_fuzzy_reference,
    match_features,
    match_matrix,
    similar_distance,
    similarity,
)


def _smooth_signal(n: int, rng: np.random.Generator, harmonics: int = 8) -> np.ndarray:
    """A random smooth periodic (kappa, tau) string of n stations, scaled to unit spread."""
    t = np.arange(n) / n * 2 * np.pi
    cols = []
    for _ in range(2):
        k = np.arange(1, harmonics + 1)
        amp = rng.normal(size=(2, harmonics)) / k
        cols.append(amp[0] @ np.cos(np.outer(k, t)) + amp[1] @ np.sin(np.outer(k, t)))
    f = np.column_stack(cols)
    return f / feature_scale([f])


def _check_chain(pairs: np.ndarray, e: np.ndarray, fuzzy: int) -> None:
    assert pairs.dtype == np.int64 and pairs.ndim == 2 and pairs.shape[1] == 2
    if len(pairs):
        assert e[pairs[:, 0], pairs[:, 1]].all()
        steps = np.diff(pairs, axis=0)
        assert ((steps >= 1) & (steps <= fuzzy + 1)).all()


def _brute_longest_chain(e: np.ndarray, fuzzy: int) -> int:
    """Exhaustive search over all fuzzy chains (memoised DFS from every cell)."""
    m, n = e.shape
    memo: dict[tuple[int, int], int] = {}

    def longest_from(i: int, j: int) -> int:
        if (i, j) not in memo:
            best = 1
            for i2 in range(i + 1, min(m, i + fuzzy + 2)):
                for j2 in range(j + 1, min(n, j + fuzzy + 2)):
                    if e[i2, j2]:
                        best = max(best, 1 + longest_from(i2, j2))
            memo[(i, j)] = best
        return memo[(i, j)]

    return max([longest_from(i, j) for i, j in zip(*np.nonzero(e), strict=True)], default=0)


def _longest_common_substring(e: np.ndarray) -> int:
    m, n = e.shape
    best = 0
    for i in range(m):
        for j in range(n):
            k = 0
            while i + k < m and j + k < n and e[i + k, j + k]:
                k += 1
            best = max(best, k)
    return best


def _classic_lcs(e: np.ndarray) -> int:
    """Eq 15 as printed (Hirschberg's recursion)."""
    m, n = e.shape
    L = np.zeros((m + 1, n + 1), dtype=int)
    for i in range(1, m + 1):
        for j in range(1, n + 1):
            L[i, j] = L[i - 1, j - 1] + 1 if e[i - 1, j - 1] else max(L[i, j - 1], L[i - 1, j])
    return int(L[m, n])


# ------------------------------------------------------------------------------ eq 14, scale


def test_similar_distance_is_eq14():
    fa = np.array([[0.0, 0.0], [1.0, 2.0]])
    fb = np.array([[3.0, 4.0], [1.0, 2.0], [0.0, 1.0]])
    d = similar_distance(fa, fb)
    assert d.shape == (2, 3)
    np.testing.assert_allclose(d, [[5.0, np.sqrt(5.0), 1.0], [np.sqrt(8.0), 0.0, np.sqrt(2.0)]])
    assert (match_matrix(fa, fb, eps=1.5) == (d < 1.5)).all()


def test_feature_scale_is_robust_spread_and_equivariant():
    rng = np.random.default_rng(1)
    f = np.column_stack([rng.normal(0, 2.0, 20000), rng.normal(0, 0.05, 20000)])
    f[:200, 1] = 1e6  # gross outliers of torsion: 1% of stations
    s = feature_scale([f[:5000], f[5000:]])
    assert s.shape == (2,)
    np.testing.assert_allclose(s, [2.0, 0.05], rtol=0.05)
    np.testing.assert_allclose(feature_scale([f * [10.0, 3.0]]), s * [10.0, 3.0], rtol=1e-12)
    # planar curves: torsion identically zero gets kappa's scale, never a division by zero
    g = np.column_stack([rng.normal(1, 0.5, 100), np.zeros(100)])
    sg = feature_scale([g])
    assert sg[1] == sg[0] > 0
    assert np.isfinite(feature_string(g[:, 0], g[:, 1], sg)).all()
    np.testing.assert_allclose(feature_string(f[:, 0], f[:, 1], s), f / s)


def test_bad_input_raises_with_names():
    with pytest.raises(InputError, match=r"fa: expected a feature string of shape \(M, 2\)"):
        similar_distance(np.zeros((3, 3)), np.zeros((3, 2)))
    with pytest.raises(InputError, match="eps: expected a positive"):
        match_features(np.zeros((5, 2)), np.zeros((5, 2)), eps=0.0)
    with pytest.raises(InputError, match="fuzzy: expected a non-negative integer"):
        lcs_fuzzy(np.ones((2, 2), bool), fuzzy=-1)
    with pytest.raises(InputError, match="scale: expected two positive"):
        feature_string(np.ones(3), np.ones(3), [1.0, 0.0])
    with pytest.raises(InputError, match="feature_arrays: need at least one"):
        feature_scale([])
    with pytest.raises(InputError, match="window: expected a positive integer"):
        match_features(np.zeros((5, 2)), np.zeros((5, 2)), eps=0.1, window=0)


# ------------------------------------------------------------------------------ fuzzy LCS


def test_fast_equals_reference_on_random_matrices():
    rng = np.random.default_rng(2)
    for _ in range(300):
        m, n = rng.integers(1, 25, size=2)
        e = rng.random((m, n)) < rng.uniform(0.05, 0.9)
        f = int(rng.integers(0, 4))
        cost = rng.random((m, n)) if rng.random() < 0.7 else None
        ref = lcs_fuzzy_reference(e, fuzzy=f, cost=cost)
        fast = lcs_fuzzy(e, fuzzy=f, cost=cost)
        assert len(fast) == len(ref)
        np.testing.assert_array_equal(fast, ref)
        _check_chain(fast, e, f)


def test_lcs_length_equals_exhaustive_chain_search():
    rng = np.random.default_rng(3)
    for _ in range(150):
        m, n = rng.integers(1, 9, size=2)
        e = rng.random((m, n)) < rng.uniform(0.1, 0.8)
        f = int(rng.integers(0, 3))
        assert len(lcs_fuzzy(e, fuzzy=f)) == _brute_longest_chain(e, f)


def test_fuzzy_zero_is_longest_common_substring():
    rng = np.random.default_rng(4)
    for _ in range(200):
        m, n = rng.integers(1, 15, size=2)
        # strings over a small alphabet; characters equal iff same letter
        x, y = rng.integers(0, 3, m), rng.integers(0, 3, n)
        e = x[:, None] == y[None, :]
        pairs = lcs_fuzzy(e, fuzzy=0)
        assert len(pairs) == _longest_common_substring(e)
        if len(pairs):  # one contiguous run on both strings
            assert (np.diff(pairs, axis=0) == 1).all()


def test_unbounded_fuzzy_is_classic_lcs_eq15():
    rng = np.random.default_rng(5)
    for _ in range(100):
        m, n = rng.integers(1, 12, size=2)
        x, y = rng.integers(0, 3, m), rng.integers(0, 3, n)
        e = x[:, None] == y[None, :]
        assert len(lcs_fuzzy(e, fuzzy=max(m, n))) == _classic_lcs(e)
    # the paper's example (2.2): X = "1232432", Y = "243123": LCS 4, longest substring 3
    e = np.array(list("1232432"))[:, None] == np.array(list("243123"))[None, :]
    assert len(lcs_fuzzy(e, fuzzy=10)) == 4
    assert len(lcs_fuzzy(e, fuzzy=0)) == 3


def test_cost_breaks_ties_towards_best_diagonal():
    e = np.ones((10, 10), dtype=bool)  # everything matches: many maximal chains
    cost = np.ones((10, 10))
    cost[np.arange(10), np.arange(10)] = 0.0
    pairs = lcs_fuzzy(e, fuzzy=2, cost=cost)
    np.testing.assert_array_equal(pairs, np.column_stack([np.arange(10), np.arange(10)]))


def test_segment_kernels_equal_reference():
    rng = np.random.default_rng(6)
    for _ in range(12):
        fa = rng.normal(size=(60, 2))
        fb = rng.normal(size=(70, 2))
        sa = np.array([0, 7, 20, 35], dtype=np.int64)
        sb = np.array([0, 11, 40], dtype=np.int64)
        wa, wb, f = 25, 30, int(rng.integers(0, 3))
        eps = float(rng.uniform(0.3, 1.2))
        ref = _segment_scores_reference(fa, fb, sa, sb, wa, wb, eps, f)
        csr = _sparse_matches(fa, fb, eps)
        assert csr is not None
        np.testing.assert_array_equal(_segment_scores(fa, fb, sa, sb, wa, wb, eps, f), ref)
        np.testing.assert_array_equal(
            _segment_scores_dense(fa, fb, sa, sb, wa, wb, eps, f), ref)
        for s_a in sa:
            for s_b in sb:
                dist = similar_distance(fa[s_a:s_a + wa], fb[s_b:s_b + wb])
                want = lcs_fuzzy_reference(dist < eps, fuzzy=f, cost=dist)
                np.testing.assert_array_equal(
                    _segment_chain(fa, fb, s_a, s_b, wa, wb, eps, f, csr), want)
                np.testing.assert_array_equal(
                    _segment_chain(fa, fb, s_a, s_b, wa, wb, eps, f, None), want)


def test_dense_fallback_gives_the_same_matches(monkeypatch):
    rng = np.random.default_rng(14)
    fa = _smooth_signal(300, rng, harmonics=20)
    fb = np.roll(fa[::-1], 71, axis=0) + rng.normal(0, 0.05, fa.shape)
    kw = dict(eps=DEFAULT_EPS, window=80, stride=20)
    sparse = match_features(fa, fb, **kw)
    monkeypatch.setattr(match_module, "_DENSE_ABOVE", -1.0)
    dense = match_features(fa, fb, **kw)
    assert len(sparse) == len(dense) > 1
    for x, y in zip(sparse, dense, strict=True):
        np.testing.assert_array_equal(x.pairs, y.pairs)
        assert (x.similarity, x.start_a, x.start_b, x.reversed) == (
            y.similarity, y.start_a, y.start_b, y.reversed)


# ------------------------------------------------------------------------------ match_features


def test_identical_strings_give_xi_one():
    fa = _smooth_signal(300, np.random.default_rng(7))
    for window in (None, 300):
        best = match_features(fa, fa, eps=DEFAULT_EPS, reverse=False, window=window)[0]
        assert best.similarity == 1.0 and best.lcs_length == best.m
        assert not best.reversed
        np.testing.assert_array_equal(best.pairs[:, 0], best.pairs[:, 1])
    best = match_features(fa, fa, eps=DEFAULT_EPS, closed_a=False, closed_b=False,
                          window=300)[0]
    assert best.similarity == 1.0 and best.m == 300


@pytest.mark.parametrize("shift", [0, 137, 401])
def test_reversed_shifted_curve_found_with_right_offset(shift):
    n = 480
    fa = _smooth_signal(n, np.random.default_rng(8))
    # b runs the other way and starts elsewhere: b[j] = a[(n - 1 - j + shift) % n]
    fb = np.roll(fa[::-1], shift, axis=0)
    noisy = fb + np.random.default_rng(9).normal(0, 0.02, fb.shape)
    for b in (fb, noisy):
        res = match_features(fa, b, eps=DEFAULT_EPS, window=120, stride=40)
        best = res[0]
        assert best.reversed
        assert best.similarity > 0.95
        offset = (best.pairs[:, 0] + best.pairs[:, 1]) % n
        # exact copy: every pair on the true correspondence; noisy: within a station
        tol = 0 if b is fb else 1
        d = (offset - (n - 1 + shift)) % n
        assert np.all(np.minimum(d, n - d) <= tol)
        # the b segment really is traversed backwards from start_b
        back = (-np.diff(best.pairs[:, 1])) % n
        assert ((back >= 1) & (back <= 3)).all()
        assert ((best.start_b - best.pairs[:, 1]) % n < best.n).all()  # inside the b segment
        assert ((best.pairs[:, 0] - best.start_a) % n < best.m).all()
        # near duplicates (the same correspondence from other windows) are suppressed
        rev = [r for r in res if r.reversed and r.similarity > 0.95]
        assert len(rev) == 1


def test_partial_mate_is_found_in_longer_unrelated_contours():
    rng = np.random.default_rng(10)
    fa = _smooth_signal(600, rng, harmonics=30)
    fb = _smooth_signal(500, rng, harmonics=30)
    shared = fa[100:250][::-1] + rng.normal(0, 0.02, (150, 2))  # a's stations 100..249
    fb[300:450] = shared
    best = match_features(fa, fb, eps=DEFAULT_EPS, window=100, stride=25)[0]
    assert best.reversed and best.similarity > 0.9
    # b station 300 + k is a station 249 - k
    assert np.all(np.abs(best.pairs[:, 0] + best.pairs[:, 1] - 549) <= 1)


def test_unrelated_strings_give_low_xi():
    rng = np.random.default_rng(11)
    xis = []
    for _ in range(5):
        fa = _smooth_signal(400, rng, harmonics=40)
        fb = _smooth_signal(400, rng, harmonics=40)
        xis.append(match_features(fa, fb, eps=DEFAULT_EPS)[0].similarity)
        white = rng.normal(size=(400, 2))
        assert match_features(white, rng.normal(size=(400, 2)), eps=DEFAULT_EPS)[0].similarity < 0.2
    assert max(xis) < 0.6


def test_open_strings_stay_in_range_and_results_are_deterministic():
    rng = np.random.default_rng(12)
    fa, fb = rng.normal(size=(150, 2)), rng.normal(size=(130, 2))
    kw = dict(closed_a=False, closed_b=False, eps=0.8, window=40, stride=10, top=20)
    r1 = match_features(fa, fb, **kw)
    r2 = match_features(fa.copy(), fb.copy(), **kw)
    assert len(r1) == len(r2) > 1
    for x, y in zip(r1, r2, strict=True):
        np.testing.assert_array_equal(x.pairs, y.pairs)
        assert (x.similarity, x.start_a, x.start_b, x.reversed) == (
            y.similarity, y.start_a, y.start_b, y.reversed)
    xs = [r.similarity for r in r1]
    assert xs == sorted(xs, reverse=True)
    for r in r1:
        assert r.pairs[:, 0].min() >= 0 and r.pairs[:, 0].max() < 150
        assert r.pairs[:, 1].min() >= 0 and r.pairs[:, 1].max() < 130
        assert r.similarity == similarity(r.lcs_length, r.m, r.n) == len(r.pairs) / min(r.m, r.n)
        # no wrap-around on open strings: a increases, b monotone
        assert (np.diff(r.pairs[:, 0]) > 0).all()
        step = -1 if r.reversed else 1
        assert (np.diff(r.pairs[:, 1]) * step > 0).all()


def test_feature_points_are_curvature_maxima():
    k = np.array([0.0, 1.0, 3.0, 1.0, 0.0, 2.0, 2.0, 0.0, 0.0, 0.5])
    f = np.column_stack([k, np.zeros_like(k)])
    np.testing.assert_array_equal(feature_points(f, closed=True), [2, 5])
    # segmentation at feature points still finds the reversed, shifted copy
    fa = _smooth_signal(480, np.random.default_rng(13))
    fb = np.roll(fa[::-1], 55, axis=0)
    best = match_features(fa, fb, eps=DEFAULT_EPS, window=120, stride=40,
                          segmentation="features")[0]
    assert best.reversed and best.similarity == 1.0
    assert np.all((best.pairs.sum(axis=1) - (480 - 1 + 55)) % 480 == 0)


def _fourier_curve_features(n: int, phase: float) -> tuple[np.ndarray, np.ndarray]:
    """Analytic (kappa, tau) of a closed Fourier space curve at n uniform arc-length stations.

    ``r(t) = sum_k a_k cos kt + b_k sin kt`` (k = 1..4, fixed random coefficients, no
    symmetry); stations start at arc length ``phase * step``.  Returns features and t.
    """
    rng = np.random.default_rng(21)
    k = np.arange(1, 5)
    a = rng.normal(size=(4, 3)) / k[:, None] ** 1.5
    b = rng.normal(size=(4, 3)) / k[:, None] ** 1.5

    def deriv(t, order):  # d^order r / dt^order
        arg = np.outer(t, k) + order * np.pi / 2
        return (np.cos(arg) * k ** order) @ a + (np.sin(arg) * k ** order) @ b

    tt = np.linspace(0, 2 * np.pi, 200001)
    speed = np.linalg.norm(deriv(tt, 1), axis=1)
    s = np.concatenate([[0], np.cumsum(0.5 * (speed[1:] + speed[:-1]) * np.diff(tt))])
    step = s[-1] / n
    t = np.interp((np.arange(n) + phase) * step, s, tt)
    r1, r2, r3 = deriv(t, 1), deriv(t, 2), deriv(t, 3)
    c = np.cross(r1, r2)
    kappa = np.linalg.norm(c, axis=1) / np.linalg.norm(r1, axis=1) ** 3
    tau = np.einsum("ij,ij->i", c, r3) / np.einsum("ij,ij->i", c, c)
    return np.column_stack([kappa, tau]), t


def test_analytic_curve_reversed_shifted_half_station_out_of_phase():
    n = 600
    fa, ta = _fourier_curve_features(n, 0.0)
    fb0, tb0 = _fourier_curve_features(n, 0.5)  # same curve, stations half a step later
    shift = 213
    fb = np.roll(fb0[::-1], shift, axis=0)  # traversed backwards, starting elsewhere
    tb = np.roll(tb0[::-1], shift)
    sc = feature_scale([fa, fb])
    res = match_features(fa / sc, fb / sc, eps=DEFAULT_EPS, window=150, stride=50)
    best = res[0]
    assert best.reversed and best.similarity > 0.95
    # a station i sits at arc i, b's station j at arc n - 1 - (j - shift) + 1/2 (in steps):
    # the true correspondence i + j = n - 1 + shift + 1/2 lies half-way between two offsets
    offsets = (best.pairs[:, 0] + best.pairs[:, 1]) % n
    assert set(offsets.tolist()) <= {(n - 1 + shift) % n, (n + shift) % n}
    dt = np.angle(np.exp(1j * (ta[best.pairs[:, 0]] - tb[best.pairs[:, 1]])))
    assert np.abs(dt).max() < 2 * np.pi / n  # the same points of the curve, in parameter t
