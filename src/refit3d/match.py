"""Contour matching by the fuzzy LCS of curvature-torsion feature strings (paper 2.2, eq 14-15).

Everything here is pure on feature arrays: a *feature string* is an ``(M, 2)`` float64 array
of ``(kappa, tau)`` at the uniform arc-length stations of one curve, already divided by a
common scale (:func:`feature_scale`) so that one threshold ``eps`` serves both columns.

The fuzzy LCS, defined precisely
--------------------------------
Let ``E`` be the ``(m, n)`` boolean *match matrix*: ``E[i, j]`` is true when the similar
distance of eq 14 between station ``i`` of string ``a`` and station ``j`` of string ``b`` is
below ``eps`` (the two stations are "the same character").  For a fuzzy factor ``f >= 0``
a *fuzzy chain* is a sequence of matched cells ``(i_1, j_1), ..., (i_L, j_L)`` with

    1 <= i_{t+1} - i_t <= f + 1   and   1 <= j_{t+1} - j_t <= f + 1,

i.e. at most ``f`` stations are skipped on either string between two consecutive matches.
The fuzzy LCS length ``L`` is the length of the longest fuzzy chain, and the similarity is
``xi = L / min(m, n)`` (paper 2.2).  It is computed by the dynamic programme

    C[i, j] = 0                                                  if not E[i, j]
    C[i, j] = 1 + max{C[i - di, j - dj] : 1 <= di, dj <= f + 1}  if E[i, j]

(the max over cells outside the matrix is 0), ``L = max C``; ``O(m n (f + 1)^2)`` time.
With ``f = 0`` a chain is a run along one diagonal: ``L`` is the length of the longest common
substring.  As ``f -> infinity`` the chain only needs strictly increasing indices and ``L`` is
the classic longest common subsequence of eq 15.  Bounding the gaps is what the paper's fuzzy
factor does (it uses ``f = 2``); it keeps accidental matches of unrelated strings from
chaining over long distances.

Tie-breaking (both implementations, so their pairs are identical): among the chains of
maximal length the one with the smallest total cost (in :func:`match_features` the sum of the
similar distances of its cells) is returned.  Each cell keeps the predecessor with the largest
``C``, ties going to the smaller total cost, then to the first in the scan ``di = 1..f+1``
(outer), ``dj = 1..f+1`` (inner); the chain ends at the cell with the largest ``C``, ties to
the smaller total cost, then to the first in row-major order.  Without the cost, a smooth
signal would match equally well along several neighbouring diagonals and the chain would
follow whichever the scan meets first, shifting the correspondence by a few stations.

What the paper leaves implicit (and :func:`match_features` handles)
-------------------------------------------------------------------
- Mating contours run in opposite directions: ``b`` is matched reversed (and, unless told
  otherwise, also forward).  Curvature (unsigned) and torsion do not depend on the direction
  of traversal, so the reversed string is just ``b[::-1]``.
- Closed contours start anywhere: windows on a closed string wrap around (cyclic shift).
- Only part of a contour has a mate: both strings are cut into segments, and every segment
  pair is compared.  Segments of ``a`` are sliding windows of ``window`` stations every
  ``stride`` stations; segments of ``b`` are ``window + stride`` long at the same stride, so
  that whatever the offset of the true correspondence, some ``b`` segment contains the whole
  counterpart of an ``a`` segment (no loss of ``xi`` to the stride grid).
  ``segmentation="features"`` instead starts the segments at curvature maxima
  (the paper's feature points) and compares them to the sliding windows of ``b``.
  The roles are asymmetric (``b`` segments are longer): ``match_features(a, b)`` and
  ``match_features(b, a)`` can differ slightly; callers should fix an order (e.g. by name).

Defaults (``python -m benchmarks lcs --sweep``, BENCHMARKS.md): ``eps = 0.25`` spreads,
``fuzzy = 2``, ``window = min(m, n) / 4``, ``stride = window / 2``, sliding windows.  A mating
stretch shorter than the window caps ``xi`` at (stretch / window).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numba
import numpy as np

from refit3d.errors import InputError

__all__ = [
    "DEFAULT_EPS",
    "DEFAULT_FUZZY",
    "FeatureMatch",
    "feature_points",
    "feature_scale",
    "feature_string",
    "lcs_fuzzy",
    "lcs_fuzzy_reference",
    "match_features",
    "match_matrix",
    "robust_spread",
    "similar_distance",
    "similarity",
]

#: Fuzzy factor of the paper (2.2): at most two stations skipped between consecutive matches.
DEFAULT_FUZZY = 2

#: Threshold on the similar distance of *scaled* feature strings (see :func:`feature_scale`):
#: a quarter of the robust spread of the features across the fragment set.
DEFAULT_EPS = 0.25

# MAD -> standard deviation of a normal distribution; IQR -> standard deviation.
_MAD_TO_SIGMA = 1.482602218505602
_IQR_TO_SIGMA = 1.0 / 1.3489795003921634


# --------------------------------------------------------------------------------------------
# Feature strings, eq 14
# --------------------------------------------------------------------------------------------


def _as_features(x: object, *, name: str) -> np.ndarray:
    try:
        a = np.array(x, dtype=np.float64, copy=True)
    except (TypeError, ValueError) as exc:
        raise InputError(f"{name}: expected a numeric feature string, got "
                         f"{type(x).__name__} ({exc})") from exc
    if a.ndim != 2 or a.shape[1] != 2:
        raise InputError(f"{name}: expected a feature string of shape (M, 2), got {a.shape}")
    if not np.isfinite(a).all():
        raise InputError(f"{name}: contains NaN or infinite features")
    return a


def robust_spread(x: np.ndarray) -> float:
    """Robust standard deviation of a sample: 1.4826 MAD; IQR / 1.349 when the MAD
    vanishes; the standard deviation after that; 0 if constant. Non-finite values ignored.

    Parameters
    ----------
    x : ndarray of shape (N,)

    Returns
    -------
    spread : float
    """
    x = x[np.isfinite(x)]
    if x.size == 0:
        return 0.0
    med = np.median(x)
    spread = _MAD_TO_SIGMA * float(np.median(np.abs(x - med)))
    if spread <= 0.0:
        q75, q25 = np.percentile(x, [75.0, 25.0])
        spread = _IQR_TO_SIGMA * float(q75 - q25)
    if spread <= 0.0:
        spread = float(np.std(x))
    return spread


def feature_scale(feature_arrays: Sequence[np.ndarray]) -> np.ndarray:
    """Robust spread of curvature and torsion across a fragment set, to scale feature strings.

    Each column (kappa, tau) is pooled over all `feature_arrays` and its spread is estimated
    by ``1.4826 * median(|x - median(x)|)`` (the MAD, equal to the standard deviation for
    normal data, insensitive to the heavy tails of curvature at corners and of noisy torsion).
    When the MAD vanishes (e.g. torsion of planar curves) the IQR / 1.349 is used, then the
    standard deviation.  A column whose spread is still zero, or below ``1e-12`` of the other
    column's, gets the other column's scale (a constant feature then never separates
    stations); if both vanish the scale is 1.  Dividing by the scale makes the similar distance
    of eq 14 a distance in units of "typical variation", so one threshold ``eps``
    (:data:`DEFAULT_EPS` = 0.25) serves both features.

    Parameters
    ----------
    feature_arrays : sequence of ndarray of shape (M_k, 2)
        Unscaled ``(kappa, tau)`` strings (kappa in 1/length, tau in 1/length), typically
        every curve of every fragment of one object.

    Returns
    -------
    scale : ndarray of shape (2,), float64
        Positive scale of kappa and of tau, in 1/length.

    Raises
    ------
    InputError
        If no array is given or one is not of shape (M, 2).
    """
    arrays = [_as_features(f, name=f"feature_arrays[{k}]") for k, f in enumerate(feature_arrays)]
    if not arrays:
        raise InputError("feature_arrays: need at least one feature string")
    pooled = np.concatenate(arrays, axis=0)
    s = np.array([robust_spread(pooled[:, 0]), robust_spread(pooled[:, 1])])
    if s.max() <= 0.0:
        return np.ones(2)
    tiny = 1e-12 * s.max()
    s[s <= tiny] = s.max()
    return s


def feature_string(kappa: np.ndarray, tau: np.ndarray, scale: np.ndarray) -> np.ndarray:
    """The feature string ``(kappa / scale[0], tau / scale[1])`` of one curve (paper 2.2).

    Parameters
    ----------
    kappa, tau : ndarray of shape (M,), float64
        Curvature and torsion at the uniform arc-length stations of one curve, 1/length.
    scale : ndarray of shape (2,)
        Positive scales from :func:`feature_scale`.

    Returns
    -------
    features : ndarray of shape (M, 2), float64
    """
    k = np.asarray(kappa, dtype=np.float64).reshape(-1)
    t = np.asarray(tau, dtype=np.float64).reshape(-1)
    sc = np.asarray(scale, dtype=np.float64).reshape(-1)
    if k.shape != t.shape:
        raise InputError(f"kappa and tau: expected the same length, got {k.shape} and {t.shape}")
    if sc.shape != (2,) or not np.all(np.isfinite(sc)) or np.any(sc <= 0):
        raise InputError(f"scale: expected two positive finite numbers, got {scale!r}")
    return _as_features(np.column_stack([k / sc[0], t / sc[1]]), name="kappa/tau")


def similar_distance(fa: np.ndarray, fb: np.ndarray) -> np.ndarray:
    """Similar distance of every station pair, eq 14: ``sqrt(dkappa^2 + dtau^2)``.

    Parameters
    ----------
    fa : ndarray of shape (m, 2)
    fb : ndarray of shape (n, 2)
        Scaled feature strings.

    Returns
    -------
    d : ndarray of shape (m, n), float64
    """
    a = _as_features(fa, name="fa")
    b = _as_features(fb, name="fb")
    d0 = a[:, None, 0] - b[None, :, 0]
    d1 = a[:, None, 1] - b[None, :, 1]
    return np.sqrt(d0 * d0 + d1 * d1)  # eq 14 (same formula as the compiled kernel)


def match_matrix(fa: np.ndarray, fb: np.ndarray, *, eps: float) -> np.ndarray:
    """``E[i, j] = similar_distance(fa, fb)[i, j] < eps``: stations that are the same character.

    Returns
    -------
    E : ndarray of shape (m, n), bool
    """
    return similar_distance(fa, fb) < _check_eps(eps)


def similarity(lcs_length: int, m: int, n: int) -> float:
    """``xi = L / min(m, n)`` (paper 2.2); 0 for an empty string."""
    k = min(int(m), int(n))
    return float(lcs_length) / k if k > 0 else 0.0


def _check_eps(eps: float) -> float:
    e = float(eps)
    if not np.isfinite(e) or e <= 0:
        raise InputError(f"eps: expected a positive finite threshold, got {eps!r}")
    return e


def _check_fuzzy(fuzzy: int) -> int:
    if isinstance(fuzzy, bool) or int(fuzzy) != fuzzy or fuzzy < 0:
        raise InputError(f"fuzzy: expected a non-negative integer, got {fuzzy!r}")
    return int(fuzzy)


def _as_match(matches: object) -> np.ndarray:
    e = np.asarray(matches)
    if e.ndim != 2:
        raise InputError(f"matches: expected a boolean matrix of shape (m, n), got {e.shape}")
    return np.ascontiguousarray(e, dtype=bool)


# --------------------------------------------------------------------------------------------
# Fuzzy LCS: plain reference and compiled kernels
# --------------------------------------------------------------------------------------------


def _as_cost(cost: object, shape: tuple[int, int]) -> np.ndarray:
    if cost is None:
        return np.zeros(shape)
    c = np.asarray(cost, dtype=np.float64)
    if c.shape != shape:
        raise InputError(f"cost: expected shape {shape} like matches, got {c.shape}")
    return np.ascontiguousarray(c)


def lcs_fuzzy_reference(
    matches: np.ndarray, *, fuzzy: int = DEFAULT_FUZZY, cost: np.ndarray | None = None
) -> np.ndarray:
    """Longest fuzzy chain of a match matrix: the plain reference (python loops).

    See the module docstring for the definition and the recursion.  Among the chains of
    maximal length the one with the smallest total `cost` is returned (ties: first in scan
    order), so with ``cost = similar_distance(fa, fb)`` the chain follows the best-matching
    stations instead of drifting to a neighbouring diagonal where a smooth signal is still
    within ``eps``.  ``O(m n (f + 1)^2)`` time, ``O(m n)`` memory; :func:`lcs_fuzzy` is the
    compiled equivalent.

    Parameters
    ----------
    matches : ndarray of shape (m, n), bool
        Match matrix (:func:`match_matrix`).
    fuzzy : int
        Fuzzy factor f >= 0: most stations skipped on either string between two matches.
    cost : ndarray of shape (m, n), float64, optional
        Tie-break cost of each cell (default 0: the first maximal chain in scan order).

    Returns
    -------
    pairs : ndarray of shape (L, 2), int64
        The chain ``(i_t, j_t)``, increasing; ``L = len(pairs)`` is the fuzzy LCS length.
    """
    e = _as_match(matches)
    f = _check_fuzzy(fuzzy)
    w = _as_cost(cost, e.shape)
    m, n = e.shape
    c = [[0] * n for _ in range(m)]  # C[i][j]: longest chain ending at (i, j)
    d = [[0.0] * n for _ in range(m)]  # its total cost
    back = {}  # (i, j) -> predecessor cell
    best, best_d, end = 0, 0.0, None
    for i in range(m):
        for j in range(n):
            if not e[i, j]:
                continue
            prev, prev_d, pred = 0, 0.0, None
            for di in range(1, f + 2):  # C[i, j] = 1 + max over the (f+1)x(f+1) block
                for dj in range(1, f + 2):
                    if i - di < 0 or j - dj < 0:
                        continue
                    v, vd = c[i - di][j - dj], d[i - di][j - dj]
                    if v > prev or (v == prev and v > 0 and vd < prev_d):
                        prev, prev_d, pred = v, vd, (i - di, j - dj)
            c[i][j] = prev + 1
            d[i][j] = prev_d + w[i, j]
            back[(i, j)] = pred
            if c[i][j] > best or (c[i][j] == best and d[i][j] < best_d):
                best, best_d, end = c[i][j], d[i][j], (i, j)
    pairs = []
    while end is not None:
        pairs.append(end)
        end = back[end]
    return np.array(pairs[::-1], dtype=np.int64).reshape(-1, 2)


@numba.njit(cache=True, nogil=True)
def _lcs_fuzzy_kernel(e, w, f):  # pragma: no cover - compiled
    m, n = e.shape
    p = f + 1
    c = np.zeros((m + p, n + p), dtype=np.int32)  # padded: C[i, j] lives at c[i + p, j + p]
    d = np.zeros((m + p, n + p), dtype=np.float64)
    back = np.zeros((m, n), dtype=np.int32)  # predecessor code di * (p + 1) + dj; 0: none
    best = 0
    best_d = 0.0
    bi = -1
    bj = -1
    for i in range(m):
        for j in range(n):
            if e[i, j]:
                prev = 0
                prev_d = 0.0
                code = 0
                for di in range(1, p + 1):
                    for dj in range(1, p + 1):
                        v = c[i + p - di, j + p - dj]
                        vd = d[i + p - di, j + p - dj]
                        if v > prev or (v == prev and v > 0 and vd < prev_d):
                            prev = v
                            prev_d = vd
                            code = di * (p + 1) + dj
                c[i + p, j + p] = prev + 1
                d[i + p, j + p] = prev_d + w[i, j]
                back[i, j] = code
                if prev + 1 > best or (prev + 1 == best and d[i + p, j + p] < best_d):
                    best = prev + 1
                    best_d = d[i + p, j + p]
                    bi = i
                    bj = j
    pairs = np.empty((best, 2), dtype=np.int64)
    i = bi
    j = bj
    for k in range(best - 1, -1, -1):
        pairs[k, 0] = i
        pairs[k, 1] = j
        code = back[i, j]
        i -= code // (p + 1)
        j -= code % (p + 1)
    return pairs


def lcs_fuzzy(
    matches: np.ndarray, *, fuzzy: int = DEFAULT_FUZZY, cost: np.ndarray | None = None
) -> np.ndarray:
    """Longest fuzzy chain of a match matrix; compiled (numba), same pairs as the reference.

    Same definition, recursion and tie-breaking as :func:`lcs_fuzzy_reference`.

    Parameters
    ----------
    matches : ndarray of shape (m, n), bool
    fuzzy : int
    cost : ndarray of shape (m, n), float64, optional

    Returns
    -------
    pairs : ndarray of shape (L, 2), int64
    """
    e = _as_match(matches)
    f = _check_fuzzy(fuzzy)
    w = _as_cost(cost, e.shape)
    if e.size == 0:
        return np.empty((0, 2), dtype=np.int64)
    return _lcs_fuzzy_kernel(e, w, f)

@numba.njit(cache=True, nogil=True, inline="always")
def _ring_best(buf, i, j, p, r):  # pragma: no cover - compiled
    """Largest chain length among the ``p x p`` predecessors of cell (i, j) in the ring buffer.

    ``buf`` holds the last ``r`` DP rows, offset by ``p`` columns; row ``i - di`` lives at
    ``(i - di) % r``. The fuzzy recursion: ``C[i, j] = 1 + max C[i - di, j - dj]``,
    ``1 <= di, dj <= p`` (``p = fuzzy + 1``).
    """
    prev = 0
    for di in range(1, min(p, i) + 1):
        row = (i - di) % r
        for dj in range(1, p + 1):
            v = buf[row, j + p - dj]
            if v > prev:
                prev = v
    return prev


@numba.njit(cache=True, nogil=True)
def _segment_lcs(fa, fb, sa, sb, wa, wb, eps, f, buf):  # pragma: no cover - compiled
    """L of the fuzzy LCS of fa[sa:sa+wa] vs fb[sb:sb+wb], distances on the fly.

    `buf` is a (f + 2, wb + f + 1) int32 work array: a ring of the last f + 2 rows of C.
    """
    p = f + 1
    r = f + 2
    for q in range(r):
        for j in range(buf.shape[1]):
            buf[q, j] = 0
    best = 0
    for i in range(wa):
        a0 = fa[sa + i, 0]
        a1 = fa[sa + i, 1]
        cur = i % r
        for j in range(wb):
            d0 = a0 - fb[sb + j, 0]
            d1 = a1 - fb[sb + j, 1]
            if np.sqrt(d0 * d0 + d1 * d1) < eps:  # eq 14 below the threshold
                prev = _ring_best(buf, i, j, p, r)
                buf[cur, j + p] = prev + 1
                if prev + 1 > best:
                    best = prev + 1
            else:
                buf[cur, j + p] = 0
    return best


@numba.njit(cache=True, parallel=True)
def _segment_scores_dense(fa, fb, starts_a, starts_b, wa, wb, eps, f):  # pragma: no cover
    na = starts_a.shape[0]
    nb = starts_b.shape[0]
    out = np.zeros((na, nb), dtype=np.int64)
    for q in numba.prange(na):
        buf = np.zeros((f + 2, wb + f + 1), dtype=np.int32)
        for k in range(nb):
            out[q, k] = _segment_lcs(fa, fb, starts_a[q], starts_b[k], wa, wb, eps, f, buf)
    return out


@numba.njit(cache=True, parallel=True)
def _match_counts(fa, fb, eps):  # pragma: no cover - compiled
    counts = np.zeros(fa.shape[0], dtype=np.int64)
    for i in numba.prange(fa.shape[0]):
        a0 = fa[i, 0]
        a1 = fa[i, 1]
        c = 0
        for j in range(fb.shape[0]):
            d0 = a0 - fb[j, 0]
            d1 = a1 - fb[j, 1]
            if np.sqrt(d0 * d0 + d1 * d1) < eps:  # eq 14 below the threshold
                c += 1
        counts[i] = c
    return counts


@numba.njit(cache=True, parallel=True)
def _match_columns(fa, fb, eps, indptr):  # pragma: no cover - compiled
    cols = np.empty(indptr[-1], dtype=np.int32)
    dists = np.empty(indptr[-1], dtype=np.float64)
    for i in numba.prange(fa.shape[0]):
        a0 = fa[i, 0]
        a1 = fa[i, 1]
        c = indptr[i]
        for j in range(fb.shape[0]):
            d0 = a0 - fb[j, 0]
            d1 = a1 - fb[j, 1]
            d = np.sqrt(d0 * d0 + d1 * d1)
            if d < eps:
                cols[c] = j
                dists[c] = d
                c += 1
    return cols, dists


@numba.njit(cache=True, nogil=True, inline="always")
def _row_span(indptr, cols, row, sb, wb):  # pragma: no cover - compiled
    """CSR entries ``k0:k1`` of `row` whose columns fall in the segment ``[sb, sb + wb)``."""
    seg = cols[indptr[row]:indptr[row + 1]]
    return indptr[row] + np.searchsorted(seg, sb), indptr[row] + np.searchsorted(seg, sb + wb)


@numba.njit(cache=True, nogil=True)
def _segment_chain_sparse(indptr, cols, dists, sa, sb, wa, wb, f):  # pragma: no cover
    """The chain of :func:`lcs_fuzzy` (cost = similar distance) of one segment pair, sparse.

    Same recursion, scan order and tie-breaking as the dense kernel, visiting only the matched
    cells of rows sa..sa+wa-1, columns sb..sb+wb-1.  Returns local (i, j) pairs.
    """
    p = f + 1
    r = f + 2
    bc = np.zeros((r, wb + p), dtype=np.int32)  # ring of C
    bd = np.zeros((r, wb + p), dtype=np.float64)  # ring of the chain costs
    bk = np.full((r, wb + p), -1, dtype=np.int64)  # ring of CSR cell ids
    lo = np.zeros(r, dtype=np.int64)
    hi = np.zeros(r, dtype=np.int64)
    back = np.empty(cols.shape[0], dtype=np.int64)
    row_of = np.empty(cols.shape[0], dtype=np.int32)
    best = 0
    best_d = 0.0
    best_k = -1
    for i in range(wa):
        row = sa + i
        cur = i % r
        if i >= r:
            for k in range(lo[cur], hi[cur]):
                bc[cur, cols[k] - sb + p] = 0
        k0, k1 = _row_span(indptr, cols, row, sb, wb)
        lo[cur] = k0
        hi[cur] = k1
        for k in range(k0, k1):
            j = cols[k] - sb
            prev = 0
            prev_d = 0.0
            pk = -1
            for di in range(1, min(p, i) + 1):
                rr = (i - di) % r
                for dj in range(1, p + 1):
                    v = bc[rr, j + p - dj]
                    if v > 0:
                        vd = bd[rr, j + p - dj]
                        if v > prev or (v == prev and vd < prev_d):
                            prev = v
                            prev_d = vd
                            pk = bk[rr, j + p - dj]
            c = prev + 1
            dd = prev_d + dists[k]
            bc[cur, j + p] = c
            bd[cur, j + p] = dd
            bk[cur, j + p] = k
            back[k] = pk
            row_of[k] = i
            if c > best or (c == best and dd < best_d):
                best = c
                best_d = dd
                best_k = k
    pairs = np.empty((best, 2), dtype=np.int64)
    k = best_k
    for t in range(best - 1, -1, -1):
        pairs[t, 0] = row_of[k]
        pairs[t, 1] = cols[k] - sb
        k = back[k]
    return pairs


@numba.njit(cache=True, nogil=True)
def _segment_lcs_sparse(indptr, cols, sa, sb, wa, wb, f, buf, lo, hi):  # pragma: no cover
    """L of the fuzzy LCS of rows sa..sa+wa-1 x columns sb..sb+wb-1 of a sparse match matrix.

    Only matched cells are visited: ``O(wa log + K (f + 1)^2)`` for K matched cells.
    `buf` is a clean (f + 2, wb + f + 1) int32 ring of the last rows of C; it is left clean.
    """
    p = f + 1
    r = f + 2
    best = 0
    for i in range(wa):
        row = sa + i
        cur = i % r
        if i >= r:  # reuse the ring slot of row i - r: clear what it holds
            for k in range(lo[cur], hi[cur]):
                buf[cur, cols[k] - sb + p] = 0
        k0, k1 = _row_span(indptr, cols, row, sb, wb)
        lo[cur] = k0
        hi[cur] = k1
        for k in range(k0, k1):
            j = cols[k] - sb
            prev = _ring_best(buf, i, j, p, r)
            buf[cur, j + p] = prev + 1
            if prev + 1 > best:
                best = prev + 1
    for i in range(max(0, wa - r), wa):  # leave the ring clean for the next pair
        cur = i % r
        for k in range(lo[cur], hi[cur]):
            buf[cur, cols[k] - sb + p] = 0
    return best


@numba.njit(cache=True, parallel=True)
def _segment_scores_sparse(indptr, cols, starts_a, starts_b, wa, wb, f):  # pragma: no cover
    na = starts_a.shape[0]
    nb = starts_b.shape[0]
    out = np.zeros((na, nb), dtype=np.int64)
    for q in numba.prange(na):
        buf = np.zeros((f + 2, wb + f + 1), dtype=np.int32)
        lo = np.zeros(f + 2, dtype=np.int64)
        hi = np.zeros(f + 2, dtype=np.int64)
        for k in range(nb):
            out[q, k] = _segment_lcs_sparse(indptr, cols, starts_a[q], starts_b[k], wa, wb, f,
                                            buf, lo, hi)
    return out


#: Above this fraction of matched cells the dense kernel is used (the sparse one pays for
#: its index lists without skipping much).
_DENSE_ABOVE = 0.25


def _sparse_matches(fa, fb, eps):
    """The match matrix of eq 14 < eps as sparse rows ``(indptr, cols, dists)``; None if dense.

    Rows sorted by column; ``dists`` are the similar distances of the matched cells.
    """
    fa = np.ascontiguousarray(fa)
    fb = np.ascontiguousarray(fb)
    counts = _match_counts(fa, fb, eps)
    if counts.sum() > _DENSE_ABOVE * fa.shape[0] * fb.shape[0]:
        return None
    indptr = np.zeros(fa.shape[0] + 1, dtype=np.int64)
    np.cumsum(counts, out=indptr[1:])
    cols, dists = _match_columns(fa, fb, eps, indptr)
    return indptr, cols, dists


def _segment_scores(fa, fb, starts_a, starts_b, wa, wb, eps, f, csr=None) -> np.ndarray:
    """Fuzzy LCS length of every segment pair ``fa[s:s+wa]`` x ``fb[t:t+wb]``, compiled.

    The match matrix of the rows and columns the segments cover is built once as sparse
    rows (CSR, or pass `csr` from :func:`_sparse_matches`); the DP then visits only matched
    cells.  The dense kernel runs when most cells match.
    """
    starts_a = np.ascontiguousarray(starts_a, dtype=np.int64)
    starts_b = np.ascontiguousarray(starts_b, dtype=np.int64)
    if len(starts_a) == 0 or len(starts_b) == 0:
        return np.zeros((len(starts_a), len(starts_b)), dtype=np.int64)
    if csr is None:
        csr = _sparse_matches(fa[:int(starts_a.max()) + wa], fb[:int(starts_b.max()) + wb], eps)
    if csr is None:
        return _segment_scores_dense(np.ascontiguousarray(fa), np.ascontiguousarray(fb),
                                     starts_a, starts_b, wa, wb, eps, f)
    indptr, cols, _ = csr
    return _segment_scores_sparse(indptr, cols, starts_a, starts_b, wa, wb, f)


def _segment_chain(fa, fb, s_a, s_b, wa, wb, eps, f, csr) -> np.ndarray:
    """Chain (local pairs) of one segment pair: sparse kernel, or dense :func:`lcs_fuzzy`."""
    if csr is None:
        dist = similar_distance(fa[s_a:s_a + wa], fb[s_b:s_b + wb])
        return lcs_fuzzy(dist < eps, fuzzy=f, cost=dist)
    indptr, cols, dists = csr
    return _segment_chain_sparse(indptr, cols, dists, s_a, s_b, wa, wb, f)


def _segment_scores_reference(fa, fb, starts_a, starts_b, wa, wb, eps, f) -> np.ndarray:
    """Plain counterpart of :func:`_segment_scores` (tests and benchmark)."""
    out = np.zeros((len(starts_a), len(starts_b)), dtype=np.int64)
    for q, s in enumerate(starts_a):
        for k, t in enumerate(starts_b):
            e = match_matrix(fa[s:s + wa], fb[t:t + wb], eps=eps)
            out[q, k] = len(lcs_fuzzy_reference(e, fuzzy=f))
    return out


# --------------------------------------------------------------------------------------------
# Segmentation, orientation, cyclic shift: match_features
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class FeatureMatch:
    """One candidate correspondence between segments of two feature strings (paper 2.2).

    Attributes
    ----------
    pairs : ndarray of shape (L, 2), int64
        Matched stations: column 0 indexes string ``a``, column 1 string ``b``, both in their
        original indexing (modulo the length for closed strings), in chain order: ``a``
        increases (cyclically), ``b`` decreases when `reversed`.
    lcs_length : int
        L, the fuzzy LCS length (module docstring).
    similarity : float
        xi = L / min(m, n).
    m, n : int
        Lengths (stations) of the two segments compared.
    start_a, start_b : int
        First station of each segment in original indexing.  The ``a`` segment is
        ``start_a, start_a + 1, ...``; the ``b`` segment is ``start_b, start_b - 1, ...`` when
        `reversed`, else ``start_b, start_b + 1, ...`` (modulo the length when closed).
    reversed : bool
        True when ``b`` was matched reversed (the usual case for mating fragments, whose
        contours run in opposite directions).
    """

    pairs: np.ndarray
    lcs_length: int
    similarity: float
    m: int
    n: int
    start_a: int
    start_b: int
    reversed: bool


def feature_points(features: np.ndarray, *, closed: bool = True,
                   min_separation: int = 1) -> np.ndarray:
    """Feature points of a string: local maxima of the (scaled) curvature (paper 2.2).

    A station is a feature point when its kappa is the largest within ``min_separation``
    stations on each side (cyclically when `closed`) and above the string's median kappa.
    Ties are broken towards the lower index, so plateaus give one point.

    Parameters
    ----------
    features : ndarray of shape (M, 2)
    closed : bool
    min_separation : int
        Half-width of the neighbourhood, stations (>= 1).

    Returns
    -------
    idx : ndarray of shape (K,), int64, ascending
    """
    f = _as_features(features, name="features")
    k = f[:, 0]
    m = len(k)
    w = max(1, int(min_separation))
    if m == 0:
        return np.empty(0, dtype=np.int64)
    idx = np.arange(m)
    keep = k > np.median(k)
    for d in range(1, w + 1):
        for sgn in (-1, 1):
            nb = idx + sgn * d
            if closed:
                nb = nb % m
                valid = np.ones(m, dtype=bool)
            else:
                valid = (nb >= 0) & (nb < m)
                nb = np.clip(nb, 0, m - 1)
            valid &= nb != idx
            kn = k[nb]
            # strictly above earlier neighbours, at least as high as later ones (plateaus)
            ok = (k > kn) if sgn < 0 else (k >= kn)
            keep &= ok | ~valid
    return np.flatnonzero(keep).astype(np.int64)


def _starts(length: int, w: int, stride: int, closed: bool) -> np.ndarray:
    """Segment starts: every `stride` stations; closed strings wrap, open ones end flush."""
    if closed:
        return np.arange(0, length, stride, dtype=np.int64)
    if w >= length:
        return np.zeros(1, dtype=np.int64)
    s = np.arange(0, length - w + 1, stride, dtype=np.int64)
    if s[-1] != length - w:
        s = np.append(s, length - w)
    return s


def _extend(f: np.ndarray, w: int, closed: bool) -> np.ndarray:
    """Append the first w - 1 stations of a closed string so that windows can wrap."""
    if closed and w > 1:
        return np.ascontiguousarray(np.concatenate([f, f[: w - 1]], axis=0))
    return np.ascontiguousarray(f)


def _span_mask(idx: np.ndarray, length: int, closed: bool, step: int) -> np.ndarray:
    """Stations covered from the first to the last matched station along the traversal."""
    mask = np.zeros(length, dtype=bool)
    if len(idx) == 0:
        return mask
    first, last = int(idx[0]), int(idx[-1])
    span = ((last - first) * step) % length if closed else (last - first) * step
    mask[(first + step * np.arange(span + 1)) % length] = True
    return mask


def _same_offset(o1: float, o2: float, ma: int, mb: int, closed_a: bool, closed_b: bool,
                 tol: float) -> bool:
    """Whether two diagonal offsets are the same correspondence (within `tol` stations)."""
    for k in ((-1, 0, 1) if closed_a else (0,)):
        d = o1 - o2 + k * ma
        if closed_b:
            d = (d + mb / 2.0) % mb - mb / 2.0
        if abs(d) <= tol:
            return True
    return False


def match_features(
    fa: np.ndarray,
    fb: np.ndarray,
    *,
    closed_a: bool = True,
    closed_b: bool = True,
    eps: float = DEFAULT_EPS,
    fuzzy: int = DEFAULT_FUZZY,
    window: int | None = None,
    stride: int | None = None,
    top: int = 10,
    reverse: bool | None = None,
    segmentation: str = "windows",
) -> list[FeatureMatch]:
    """Best-matching segment pairs of two feature strings, best first (paper 2.2, eq 14-15).

    Segments of ``a`` (``window`` stations, every ``stride`` stations, or starting at the
    feature points of ``a`` when ``segmentation="features"``) are compared with segments of
    ``b`` of ``window + stride`` stations every ``stride`` stations, for ``b`` reversed and/or
    forward; closed strings wrap around.  Every segment pair gets its fuzzy LCS length L
    (compiled, parallel over segments); candidates are ranked by ``xi = L / min(m, n)``, then
    L, then reversed-before-forward, then ``start_a``, ``start_b``.  A candidate is a near
    duplicate of one already accepted in the same direction, and is dropped, when their
    matched stretches overlap on both strings, or when their diagonal offsets (median of
    ``j - i`` in traversal coordinates, cyclic) differ by at most ``max(2, window / 4)``
    stations: the same correspondence seen through another window.  Deterministic.

    Cost: the match matrix (eq 14 < eps) is built once per direction as sparse rows over the
    doubled strings, ``O(M_a M_b)``; each segment pair's DP visits only its matched cells,
    ``O(window + K (fuzzy + 1)^2)`` for K matched cells (dense kernel when more than a quarter
    of the cells match); ``(M_a / stride) (M_b / stride)`` segment pairs per direction, in
    parallel (numba threads).

    Parameters
    ----------
    fa : ndarray of shape (M_a, 2)
    fb : ndarray of shape (M_b, 2)
        Scaled feature strings (:func:`feature_string`) of the two curves, stations at the
        same arc-length step.
    closed_a, closed_b : bool
        Whether each curve is a closed loop (windows then wrap around the start).
    eps : float
        Threshold on the similar distance of eq 14 (scaled units; :data:`DEFAULT_EPS`).
    fuzzy : int
        Fuzzy factor f (module docstring); the paper uses 2.
    window : int, optional
        Segment length of ``a`` in stations.  Default: a quarter of the shorter string
        (at least 8 stations, at most the string): a sherd's outline is shared with a few
        neighbours and the rim, so a mating stretch is typically a quarter to a half of it.
    stride : int, optional
        Step between segment starts, stations.  Default ``max(1, window // 2)``.
    top : int
        Most candidates returned.
    reverse : bool, optional
        True: match ``b`` reversed only; False: forward only; None (default): both.
    segmentation : {"windows", "features"}
        How the segments of ``a`` start: every `stride` stations, or at the curvature maxima
        of ``a`` (:func:`feature_points` with ``min_separation = stride // 2``).

    Returns
    -------
    matches : list of FeatureMatch
        At most `top`, best first; empty when nothing matches.

    Raises
    ------
    InputError
        On malformed strings or parameters.
    """
    a = _as_features(fa, name="fa")
    b = _as_features(fb, name="fb")
    e = _check_eps(eps)
    f = _check_fuzzy(fuzzy)
    ma, mb = len(a), len(b)
    if ma == 0 or mb == 0:
        return []
    if segmentation not in ("windows", "features"):
        raise InputError(f"segmentation: expected 'windows' or 'features', got {segmentation!r}")
    if window is None:
        w = max(8, min(ma, mb) // 4)
    else:
        if int(window) != window or window < 1:
            raise InputError(f"window: expected a positive integer, got {window!r}")
        w = int(window)
    if stride is None:
        s = max(1, w // 2)
    else:
        if int(stride) != stride or stride < 1:
            raise InputError(f"stride: expected a positive integer, got {stride!r}")
        s = int(stride)
    if int(top) != top or top < 1:
        raise InputError(f"top: expected a positive integer, got {top!r}")
    wa = min(w, ma)
    wb = min(wa + s, mb)

    if segmentation == "features" and wa < ma:
        sa = feature_points(a, closed=closed_a, min_separation=max(1, s // 2))
        if not closed_a:
            sa = np.unique(np.clip(sa, 0, ma - wa))
        if len(sa) == 0:
            sa = _starts(ma, wa, s, closed_a)
    else:
        sa = _starts(ma, wa, s, closed_a)
    sb = _starts(mb, wb, s, closed_b)
    if wa >= ma and closed_a and closed_b:
        sa = np.zeros(1, dtype=np.int64)  # whole closed a: the rotations of b cover the shift
    a2 = _extend(a, wa, closed_a)

    directions = [True, False] if reverse is None else [bool(reverse)]
    cands = []  # (xi, L, direction, start_a, start_b)
    b2s, csrs = {}, {}
    for rev in directions:
        bs = np.ascontiguousarray(b[::-1]) if rev else b
        b2s[rev] = _extend(bs, wb, closed_b)
        csrs[rev] = _sparse_matches(a2[:int(sa.max()) + wa], b2s[rev][:int(sb.max()) + wb], e)
        scores = _segment_scores(a2, b2s[rev], sa, sb, wa, wb, e, f, csr=csrs[rev])
        for q, k in zip(*np.nonzero(scores), strict=True):
            cands.append((similarity(int(scores[q, k]), wa, wb), int(scores[q, k]), rev,
                          int(sa[q]), int(sb[k])))
    cands.sort(key=lambda c: (-c[0], -c[1], not c[2], c[3], c[4]))

    out: list[FeatureMatch] = []
    spans: list[tuple[bool, np.ndarray, np.ndarray, float]] = []
    tol = max(2.0, wa / 4.0)  # offsets closer than this are the same correspondence
    for xi, L, rev, s_a, s_b in cands:
        if len(out) >= top:
            break
        loc = _segment_chain(a2, b2s[rev], s_a, s_b, wa, wb, e, f, csrs[rev])
        ia = (loc[:, 0] + s_a) % ma
        jb = (loc[:, 1] + s_b) % mb
        if rev:
            jb = mb - 1 - jb
        mask_a = _span_mask(ia, ma, closed_a, 1)
        mask_b = _span_mask(jb, mb, closed_b, -1 if rev else 1)
        # diagonal offset in (a, b-as-traversed) station coordinates, a unwrapped
        off = float(np.median((loc[:, 1] + s_b) - (loc[:, 0] + s_a))) if len(loc) else 0.0
        if any(r == rev and (((ma_ & mask_a).any() and (mb_ & mask_b).any())
                             or _same_offset(off, o, ma, mb, closed_a, closed_b, tol))
               for r, ma_, mb_, o in spans):
            continue
        spans.append((rev, mask_a, mask_b, off))
        start_b = (mb - 1 - s_b) if rev else s_b
        out.append(FeatureMatch(
            pairs=np.column_stack([ia, jb]).astype(np.int64).reshape(-1, 2),
            lcs_length=int(L), similarity=float(xi), m=int(wa), n=int(wb),
            start_a=int(s_a), start_b=int(start_b), reversed=bool(rev),
        ))
    return out
