"""Contour curves: closed cubic B-spline / NURBS interpolation with Hartley-Judd knots
(paper 2.1.2, eq 8-13), a noise-robust smoothing fit, and curvature / torsion / Frenet frames
at uniform arc-length stations.

Two ways to turn an ordered polyline into a smooth curve:

* :func:`interpolate_bspline` -- the paper's construction: a cubic B-spline through every
  point, knots by Hartley-Judd (eq 8-10), periodic control points ``d0 = dn, d1 = dn+1,
  d2 = dn+2`` for a closed loop (eq 11-12), rational form with weights (eq 13). Exact on clean
  data, useless for torsion on noisy data (a third derivative of noise).
* :func:`fit_curve` -- the default for scanned boundaries: a (periodic) quintic smoothing
  spline in arc length whose smoothing length comes from the data (point spacing, estimated
  noise, Mallows' Cp, a noise floor for the curvature), followed by arc-length
  resampling and ``kappa``, ``tau`` and the Frenet frame at every station. A least-squares
  spline with fewer control points is the alternative ``method="lsq"``; it was measured to
  depend on the start point (where its knots fall) and to give noisier torsion.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import cached_property, lru_cache

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla
from scipy.interpolate import BSpline

from refit3d._validate import as_points
from refit3d.errors import InputError

__all__ = [
    "Curve",
    "NurbsCurve",
    "curve_from_spline",
    "estimate_noise",
    "fit_curve",
    "hartley_judd_knots",
    "interpolate_bspline",
    "polyline_spacing",
    "derivative_noise",
    "noise_floor",
    "select_smoothing",
]

#: Parametrizations accepted by :func:`interpolate_bspline`.
PARAMETRIZATIONS = ("hartley-judd", "chord", "centripetal")


# --------------------------------------------------------------------------------------------
# Knots and the rational B-spline
# --------------------------------------------------------------------------------------------


def _sides(points: np.ndarray, closed: bool) -> np.ndarray:
    nxt = np.roll(points, -1, axis=0) if closed else points[1:]
    d = points if closed else points[:-1]
    return np.linalg.norm(nxt - d, axis=1)


def hartley_judd_knots(points: np.ndarray, *, closed: bool = True, degree: int = 3) -> np.ndarray:
    """Hartley-Judd knot vector of an interpolating B-spline (paper eq 8-10, ref [14]).

    The length of the knot interval of the span between data points ``P_m`` and ``P_m+1`` is
    the sum of the ``k = degree`` polygon sides around it (eq 9: ``u_i - u_i-1`` is the sum of
    the ``k`` sides ``l_i-k .. l_i-1`` over the sum of all such sums); the sides are those of
    the data polygon, as the paper uses them for interpolation. For even ``k`` the window is
    shifted by one side towards the end.

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Ordered points ``P_0 .. P_N-1``. For a closed loop the first point is not repeated
        (``P_N = P_0`` is implied).
    closed : bool
        Closed loop (periodic knots) or open curve (clamped knots, eq 8 and 10).
    degree : int
        Spline degree ``k`` (3 in the paper).

    Returns
    -------
    t : ndarray, float64
        Closed: ``N + 2k + 1`` knots, ``t[k] = 0`` at ``P_0``, ``t[k + i]`` the parameter of
        ``P_i`` and ``t[k + N] = 1`` at ``P_N = P_0``; the ``k`` knots at either end continue
        the interval pattern periodically (eq 8 and 10 clamp the ends, which would break the
        continuity of a closed loop at ``P_0``). Open: ``N + 2k`` knots ... see Notes.

    Notes
    -----
    Open curves (N points, N - 1 spans) get ``k + 1`` knots at 0 and at 1 (eq 8, 10) and the
    ``N - 2`` interior knots at the parameters of ``P_1 .. P_N-2``: ``N + k - 1`` control points,
    ``N + 2k`` knots.
    """
    pts = as_points(points, name="points", min_points=3 if closed else 2)
    k = int(degree)
    if k < 1:
        raise InputError(f"degree: expected an integer >= 1, got {degree!r}")
    lj = _sides(pts, closed)
    if np.any(lj <= 0):
        raise InputError("points: consecutive points coincide (zero-length polygon side)")
    lo = (k - 1) // 2  # sides before the span in the window of k sides
    if closed:
        n = len(lj)
        idx = (np.arange(n)[:, None] + np.arange(-lo, k - lo)[None, :]) % n
        du = lj[idx].sum(axis=1)  # eq 9 numerators, one per span
        du = du / du.sum()  # eq 9 denominator
        u = np.concatenate([[0.0], np.cumsum(du)])
        u[-1] = 1.0
        pre = u[n - k:n] - 1.0
        post = u[1:k + 1] + 1.0
        return np.concatenate([pre, u, post])
    n = len(lj)
    cs = np.concatenate([[0.0], np.cumsum(lj)])
    a = np.clip(np.arange(n) - lo, 0, n)
    b = np.clip(np.arange(n) - lo + k, 0, n)
    du = cs[b] - cs[a]
    du = du / du.sum()
    u = np.concatenate([[0.0], np.cumsum(du)])
    u[-1] = 1.0
    return np.concatenate([np.zeros(k), u, np.ones(k)])


def _parameters(pts: np.ndarray, closed: bool, param: str) -> np.ndarray:
    """Knots for interpolation by the chosen parametrization (see hartley_judd_knots)."""
    if param == "hartley-judd":
        return hartley_judd_knots(pts, closed=closed, degree=3)
    lj = _sides(pts, closed)
    if np.any(lj <= 0):
        raise InputError("points: consecutive points coincide (zero-length polygon side)")
    du = lj if param == "chord" else np.sqrt(lj)
    u = np.concatenate([[0.0], np.cumsum(du)]) / du.sum()
    u[-1] = 1.0
    k = 3
    if closed:
        n = len(lj)
        return np.concatenate([u[n - k:n] - 1.0, u, u[1:k + 1] + 1.0])
    return np.concatenate([np.zeros(k), u, np.ones(k)])


@dataclass(frozen=True, eq=False)
class NurbsCurve:
    """A (rational) B-spline curve ``P(u) = sum w_j N_j,k(u) d_j / sum w_j N_j,k(u)`` (eq 13).

    Attributes
    ----------
    t : ndarray of shape (m + k + 1,)
        Knot vector.
    c : ndarray of shape (m, 3)
        Control points ``d_j`` (for a closed curve the last ``k`` repeat the first ``k``).
    k : int
        Degree.
    weights : ndarray of shape (m,)
        Weights ``omega_j``; all ones makes it the plain B-spline.
    closed : bool
        Periodic in ``u`` over ``[t[k], t[m]]``.
    """

    t: np.ndarray
    c: np.ndarray
    k: int
    weights: np.ndarray
    closed: bool

    @property
    def domain(self) -> tuple[float, float]:
        """Parameter interval ``(u_start, u_end)``."""
        m = len(self.c)
        return float(self.t[self.k]), float(self.t[m])

    @cached_property
    def _splines(self) -> tuple[BSpline, BSpline | None]:
        ext = "periodic" if self.closed else True
        if np.all(self.weights == 1.0):
            return BSpline(self.t, self.c, self.k, extrapolate=ext), None
        hom = BSpline(self.t, self.c * self.weights[:, None], self.k, extrapolate=ext)
        wsp = BSpline(self.t, self.weights, self.k, extrapolate=ext)
        return hom, wsp

    def derivatives(self, u: np.ndarray, order: int = 3) -> list[np.ndarray]:
        """``[P(u), P'(u), ..., P^(order)(u)]``, each of shape (len(u), 3) (quotient rule)."""
        u = np.asarray(u, dtype=np.float64)
        hom, wsp = self._splines
        if wsp is None:  # unit weights: the plain B-spline
            return [hom(u, nu=i) if i <= self.k else np.zeros((len(u), 3))
                    for i in range(order + 1)]
        a = [hom(u, nu=i) if i <= self.k else np.zeros((len(u), 3)) for i in range(order + 1)]
        w = [wsp(u, nu=i) if i <= self.k else np.zeros(len(u)) for i in range(order + 1)]
        out: list[np.ndarray] = []
        from math import comb

        for i in range(order + 1):
            acc = a[i].copy()
            for j in range(1, i + 1):
                acc -= comb(i, j) * w[j][:, None] * out[i - j]
            out.append(acc / w[0][:, None])
        return out

    def __call__(self, u: np.ndarray, nu: int = 0) -> np.ndarray:
        """Point (``nu = 0``) or ``nu``-th derivative at parameters `u`; shape (len(u), 3)."""
        u = np.atleast_1d(np.asarray(u, dtype=np.float64))
        return self.derivatives(u, nu)[nu]


def _fold_periodic(a: sp.csr_matrix, n_ctrl: int, k: int) -> sp.csr_matrix:
    """Columns ``n_ctrl + j`` (j < k) added onto column ``j``: ``d_n+j = d_j`` (eq 11-12)."""
    coo = a.tocoo()
    col = coo.col % n_ctrl
    return sp.csr_matrix((coo.data, (coo.row, col)), shape=(a.shape[0], n_ctrl))


def _periodic_design(u: np.ndarray, t: np.ndarray, k: int, n_ctrl: int) -> sp.csr_matrix:
    lo, hi = t[k], t[n_ctrl + k]
    uu = lo + np.mod(u - lo, hi - lo)
    dm = BSpline.design_matrix(uu, t, k, extrapolate=False)
    return _fold_periodic(dm.tocsr(), n_ctrl, k)


def interpolate_bspline(
    points: np.ndarray,
    *,
    closed: bool = True,
    param: str = "hartley-judd",
    weights: np.ndarray | None = None,
) -> NurbsCurve:
    """Cubic B-spline / NURBS through every point (paper 2.1.2, eq 8-13).

    Closed: the knots ``u_3 .. u_n+3`` sit at ``P_0 .. P_n`` (``P_n = P_0``), the control points
    are periodic, ``d_0 = d_n, d_1 = d_n+1, d_2 = d_n+2`` (eq 11-12), which leaves ``n`` unknown
    control points for the ``n`` equations ``P(u_i+3) = P_i`` (eq 12); the cyclic sparse system
    is solved directly. Open: ``n + 1`` points, ``n + 3`` control points, natural end conditions
    (``P'' = 0`` at both ends) close the system.

    The control points are solved for the plain B-spline; `weights` then give the rational form
    of eq 13 on those control points (with unit weights -- the default -- it *is* the cubic
    B-spline and interpolates; non-unit weights change the curve, as in the paper).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Ordered points; a closed loop without repeating the first point.
    closed : bool
    param : {"hartley-judd", "chord", "centripetal"}
        Knot placement: Hartley-Judd (eq 8-10), chord length, or centripetal (square root).
    weights : ndarray of shape (n_ctrl,), optional
        NURBS weights ``omega_j`` (> 0) per distinct control point: ``N`` for a closed loop,
        ``N + 2`` for an open curve. Default all ones.

    Returns
    -------
    NurbsCurve
        Parameter domain ``[0, 1]``, periodic if closed.

    Raises
    ------
    InputError
        Too few points, repeated consecutive points, unknown `param`, bad `weights`.
    """
    pts = as_points(points, name="points", min_points=3 if closed else 2)
    if param not in PARAMETRIZATIONS:
        raise InputError(f"param: expected one of {PARAMETRIZATIONS}, got {param!r}")
    k = 3
    t = _parameters(pts, closed, param)
    if closed:
        n = len(pts)
        u = t[k:k + n]
        a = _periodic_design(u, t, k, n)
        d = _solve(a.tocsc(), pts)
        c = np.vstack([d, d[:k]])
        n_w = n
    else:
        n = len(pts)
        u = t[k:k + n]
        m = n + k - 1
        a = BSpline.design_matrix(u, t, k).tocsr()
        # Natural ends: second derivative 0 at u = 0 and u = 1 (only k + 1 basis functions
        # are non-zero at either end of a clamped knot vector).
        rows = np.zeros((2, m))
        first = np.zeros((m, k + 1))
        first[np.arange(k + 1), np.arange(k + 1)] = 1.0
        rows[0, :k + 1] = BSpline(t, first, k)(0.0, nu=2)
        rows[1, m - k - 1:] = BSpline(t, first[::-1, ::-1], k)(1.0, nu=2)
        full = sp.vstack([a, sp.csr_matrix(rows)]).tocsc()
        rhs = np.vstack([pts, np.zeros((2, 3))])
        c = _solve(full, rhs)
        n_w = m
    if weights is None:
        w = np.ones(n_w)
    else:
        w = np.asarray(weights, dtype=np.float64).ravel()
        if w.shape != (n_w,) or not np.all(np.isfinite(w)) or np.any(w <= 0):
            raise InputError(
                f"weights: expected {n_w} finite positive values, got shape {np.shape(weights)}"
            )
    if closed:
        w = np.concatenate([w, w[:k]])
    return NurbsCurve(t=t, c=c, k=k, weights=w, closed=closed)


def _solve(a: sp.csc_matrix, rhs: np.ndarray) -> np.ndarray:
    lu = spla.splu(a)
    return np.column_stack([lu.solve(rhs[:, i]) for i in range(rhs.shape[1])])


# --------------------------------------------------------------------------------------------
# Smoothing fits: penalized (smoothing-spline) and least-squares B-splines in arc length
# --------------------------------------------------------------------------------------------

#: Smoothing methods of :func:`fit_curve`.
METHODS = ("penalized", "lsq")
#: Gram matrix of uniform quadratic B-splines (unit knot spacing): entries at offsets 0, 1, 2.
_GRAM2 = (11.0 / 20.0, 13.0 / 60.0, 1.0 / 120.0)


def _uniform_knots(length: float, n_spans: int, k: int, clamped: bool) -> np.ndarray:
    du = length / n_spans
    if not clamped:
        return du * np.arange(-k, n_spans + k + 1, dtype=np.float64)
    inner = du * np.arange(n_spans + 1, dtype=np.float64)
    inner[-1] = length
    return np.concatenate([np.zeros(k), inner, np.full(k, length)])


def _point_weights(u: np.ndarray, length: float, closed: bool) -> np.ndarray:
    """Arc length each point stands for, over the mean: makes the fit density-independent."""
    if closed:
        gap = np.mod(np.diff(np.concatenate([u, u[:1] + length])), length)
        w = 0.5 * (gap + np.roll(gap, 1))
    else:
        ext = np.concatenate([[u[0]], u, [u[-1]]])
        w = 0.5 * (ext[2:] - ext[:-2])
        w[[0, -1]] *= 2.0
    w = np.clip(w, 1e-3 * np.mean(w), 10.0 * np.median(w))
    return w / w.mean()


#: Order q of the derivative penalised by the smoothing spline: 3 for closed curves (quintic
#: smoothing spline), 4 for open ones -- a natural smoothing spline has ``r^(j) = 0`` at its
#: ends for ``q <= j <= 2q - 2``, so with ``q = 3`` torsion would be forced to 0 at the ends.
PENALTY_ORDER = {True: 3, False: 4}
#: Gram matrices of uniform B-splines of degree 2 and 1 (unit spacing), offsets 0, 1, 2.
_GRAM = {2: _GRAM2, 1: (2.0 / 3.0, 1.0 / 6.0, 0.0), 0: (1.0, 0.0, 0.0)}


@lru_cache(maxsize=32)
def _difference_penalty(m: int, closed: bool, q: int, k: int = 5) -> sp.csc_matrix:
    """``P`` with ``c^T P c / delta^(2q-1) = integral |r^(q)(s)|^2 ds``, knots ``delta`` apart.

    For uniform knots the q-th derivative of a degree-k spline is the degree-(k-q) spline with
    coefficients ``Delta^q c / delta^q``; its squared integral is ``(Delta^q c)^T G (Delta^q c)
    / delta^(2q-1)`` with ``G`` the Gram matrix of the unit-spacing B-splines of degree k - q.
    Closed curves: circular differences, exact. Open curves: the integral runs over the
    support of that basis, slightly beyond the ends.
    """
    coef = np.array([1.0])
    for _ in range(q):
        coef = np.convolve(coef, [-1.0, 1.0])
    offs = np.arange(q + 1)
    gram = _GRAM[k - q]
    goffs = (0, 1, -1, 2, -2)
    if closed:
        rows = np.repeat(np.arange(m), q + 1)
        cols = (np.arange(m)[:, None] + offs[None, :]).ravel() % m
        dq = sp.csr_matrix((np.tile(coef, m), (rows, cols)), shape=(m, m))
        gi = np.concatenate([np.arange(m)] * 5)
        gj = np.concatenate([(np.arange(m) + o) % m for o in goffs])
        gv = np.concatenate([np.full(m, gram[abs(o)]) for o in goffs])
        g = sp.csr_matrix((gv, (gi, gj)), shape=(m, m))
    else:
        r = m - q
        rows = np.repeat(np.arange(r), q + 1)
        cols = (np.arange(r)[:, None] + offs[None, :]).ravel()
        dq = sp.csr_matrix((np.tile(coef, r), (rows, cols)), shape=(r, m))
        g = sp.diags([np.full(r - abs(o), gram[abs(o)]) for o in (-2, -1, 0, 1, 2)],
                     [-2, -1, 0, 1, 2], shape=(r, r), format="csr")
    return (dq.T @ g @ dq).tocsc()


def _design(u: np.ndarray, t: np.ndarray, k: int, m: int, closed: bool) -> sp.csr_matrix:
    if closed:
        return _periodic_design(u, t, k, m)
    lo, hi = t[k], t[m]
    return BSpline.design_matrix(np.clip(u, lo, hi), t, k).tocsr()


#: Apply twicing in the penalized fit (see _spline_penalized).
TWICING = True


def _effective_dof(n: int, length: float, lam: float, closed: bool, q: int) -> float:
    """Trace of the smoother per coordinate, from its Fourier response ``1 / (1 + lam w^2q)``.

    Exact for a periodic smoothing spline on evenly spaced data; an approximation otherwise
    (used only to choose the smoothing and to estimate the noise).
    """
    if closed:
        j = np.arange(-(n // 2), (n + 1) // 2, dtype=np.float64)
        w = 2.0 * np.pi * j / length
    else:
        w = np.pi * np.arange(n, dtype=np.float64) / length
    resp = 1.0 / (1.0 + lam * w ** (2 * q))
    if TWICING:
        resp = 1.0 - (1.0 - resp) ** 2
    return float(np.sum(resp))


def _spline_penalized(u, pts, length, scale, k, closed, h):
    """Quintic smoothing spline: min sum w_i |p_i - r(u_i)|^2 + (scale^2q / h) int |r^(q)|^2 ds.

    ``q = PENALTY_ORDER[closed]``. ``scale`` (coordinate units) is the smoothing length: the
    fit passes a wave of length ``lambda`` with gain ``1 / (1 + (2 pi scale / lambda)^2q)``
    (before twicing), so features shorter than about ``2 pi scale`` are smoothed out and
    longer ones kept. Knots every ``max(h, scale / 6)``.
    """
    n = len(pts)
    n_max = n if closed else max(n - 1, 1)
    n_spans = int(np.clip(round(length / max(h, scale / 6.0)), k + 1 if closed else 1, n_max))
    delta = length / n_spans
    t = _uniform_knots(length, n_spans, k, clamped=False)
    m = n_spans if closed else n_spans + k
    a = _design(u, t, k, m, closed)
    w = _point_weights(u, length, closed)
    aw = a.multiply(w[:, None]).tocsr()
    q = min(PENALTY_ORDER[closed], k)  # a cubic has no 4th derivative: q = 3 then
    lam = scale ** (2 * q)
    pen = _difference_penalty(m, closed, q, k)
    lhs = (a.T @ aw).tocsc() + (lam / (h * delta ** (2 * q - 1))) * pen
    lhs = lhs + sp.identity(m, format="csc") * (1e-12 * float(lhs.diagonal().max()))
    lu = spla.splu(lhs.tocsc(), permc_spec="NATURAL")  # banded (+ periodic corners)
    d = _lu_solve(lu, np.asarray(aw.T @ pts))
    if TWICING:
        # Twicing (Tukey): smooth the residual once more and add it back. The response
        # becomes 1 - (1 - H)^2: the shrinkage bias of long waves (a circle's radius) is
        # squared, the cutoff sharper, at the same cost (one more solve, same factor).
        d = d + _lu_solve(lu, np.asarray(aw.T @ (pts - a @ d)))
    c = np.vstack([d, d[:k]]) if closed else d
    crv = NurbsCurve(t=t, c=c, k=k, weights=np.ones(len(c)), closed=closed)
    return crv, min(_effective_dof(n, length, lam, closed, q), float(m)), n_spans


def _lu_solve(lu, rhs: np.ndarray) -> np.ndarray:
    return np.column_stack([lu.solve(np.ascontiguousarray(rhs[:, i])) for i in range(rhs.shape[1])])


def _spline_lsq(u, pts, length, scale, k, closed, h):
    """Least-squares B-spline with uniform knots ``scale`` apart (fewer control points)."""
    del h
    n = len(pts)
    if closed:
        n_spans = int(np.clip(round(length / scale), k + 1, max(k + 1, n // 2)))
    else:
        n_spans = int(np.clip(round(length / scale), 1, max(1, n - k - 1)))
    t = _uniform_knots(length, n_spans, k, clamped=not closed)
    m = n_spans if closed else n_spans + k
    a = _design(u, t, k, m, closed)
    ata = (a.T @ a).tocsc()
    # A tiny ridge keeps spans without data (gaps) solvable; relative to the diagonal scale.
    ata = ata + sp.identity(m, format="csc") * (1e-10 * float(ata.diagonal().max()) + 1e-300)
    d = _solve(ata, np.asarray(a.T @ pts))
    c = np.vstack([d, d[:k]]) if closed else d
    crv = NurbsCurve(t=t, c=c, k=k, weights=np.ones(len(c)), closed=closed)
    return crv, float(m), n_spans


def _arc_table(crv: NurbsCurve, n_sub: int) -> tuple[np.ndarray, np.ndarray]:
    """Cumulative arc length at `n_sub` + 1 uniform parameters (5-point Gauss per cell)."""
    lo, hi = crv.domain
    ub = np.linspace(lo, hi, n_sub + 1)
    xg, wg = np.polynomial.legendre.leggauss(5)
    mid = 0.5 * (ub[:-1] + ub[1:])
    half = 0.5 * (ub[1:] - ub[:-1])
    uq = (mid[:, None] + half[:, None] * xg[None, :]).ravel()
    speed = np.linalg.norm(crv(uq, nu=1), axis=1).reshape(-1, 5)
    seg = (speed * wg[None, :]).sum(axis=1) * half
    return ub, np.concatenate([[0.0], np.cumsum(seg)])


def _project(crv: NurbsCurve, pts: np.ndarray, u: np.ndarray, *, iters: int = 4,
             max_step: float) -> np.ndarray:
    """Foot-point parameters by Newton's method on (r(u) - p) . r'(u) = 0, from `u`."""
    lo, hi = crv.domain
    for _ in range(iters):
        r, r1, r2 = crv.derivatives(u, 2)
        e = r - pts
        g = np.einsum("ij,ij->i", e, r1)
        sq = np.einsum("ij,ij->i", r1, r1)
        hess = sq + np.einsum("ij,ij->i", e, r2)
        hess = np.where(hess > 0.1 * sq, hess, sq)  # Gauss-Newton where Newton is not convex
        du = np.clip(-g / hess, -max_step, max_step)
        u = u + du
        u = lo + np.mod(u - lo, hi - lo) if crv.closed else np.clip(u, lo, hi)
    return u


def polyline_spacing(points: np.ndarray, *, closed: bool = True) -> float:
    """Median distance between consecutive points of an ordered polyline (coordinate units)."""
    pts = as_points(points, name="points", min_points=2)
    lj = _sides(pts, closed)
    lj = lj[lj > 0]
    return float(np.median(lj)) if lj.size else 0.0


def _moving_average(pts: np.ndarray, w: int, closed: bool) -> np.ndarray:
    if w <= 0:
        return pts.copy()
    n = len(pts)
    offs = np.arange(-w, w + 1)
    if closed:
        idx = (np.arange(n)[:, None] + offs[None, :]) % n
        return pts[idx].mean(axis=1)
    cs = np.vstack([np.zeros((1, 3)), np.cumsum(pts, axis=0)])
    i = np.arange(n)
    half = np.minimum(np.minimum(i, n - 1 - i), w)  # symmetric window shrinks at the ends
    a, b = i - half, i + half + 1
    return (cs[b] - cs[a]) / (b - a)[:, None]


@dataclass(frozen=True)
class _Fit:
    spline: NurbsCurve
    u: np.ndarray  # arc length of the input points' foot points along the spline
    param: np.ndarray  # spline parameters of the foot points
    length: float
    rss: float  # sum of squared distances from the points to their foot points
    dof: float  # effective number of parameters per coordinate


def _fit_once(pts: np.ndarray, u: np.ndarray, length: float, scale: float, k: int,
              closed: bool, method: str, h: float, *, reparam: bool = True) -> _Fit:
    """One smoothing fit, then foot points and arc-length re-parametrization of the points
    (without `reparam` only the residual is wanted: u and length are passed through)."""
    make = _spline_penalized if method == "penalized" else _spline_lsq
    crv, dof, n_spans = make(u, pts, length, scale, k, closed, h)
    u = _project(crv, pts, u, iters=4 if reparam else 2, max_step=0.5 * length / n_spans)
    if not reparam:
        resid = crv(u) - pts
        return _Fit(spline=crv, u=u, param=u, length=length,
                    rss=float(np.einsum("ij,ij->", resid, resid)), dof=dof)
    # Arc-length re-parametrization: the spline parameter is only approximately arc length.
    ub, sb = _arc_table(crv, 4 * n_spans)
    s_pts = np.interp(u, ub, sb)
    resid = crv(u) - pts
    rss = float(np.einsum("ij,ij->", resid, resid))
    return _Fit(spline=crv, u=s_pts, param=u, length=float(sb[-1]), rss=rss, dof=dof)


#: A refit that lengthens the curve by more than this fraction is not taken: the arc-length
#: re-parametrization is feeding the fit's own wiggles back into it. Converging refits
#: change the length by well under 1 %; on a 190-point contour of a range-scan piece
#: successive refits gave 0.89, 0.94, then 1.45 times the points' polyline.
MAX_REFIT_GROWTH = 0.2


def _refits(pts: np.ndarray, fit: _Fit, scale: float, k: int, closed: bool, method: str,
            h: float, n: int) -> _Fit:
    """Up to `n` refits, each from the last one's foot points, stopping before one that grows
    the curve by more than ``MAX_REFIT_GROWTH``."""
    for _ in range(n):
        nxt = _fit_once(pts, fit.u, fit.length, scale, k, closed, method, h)
        if nxt.length > (1.0 + MAX_REFIT_GROWTH) * fit.length:
            break
        fit = nxt
    return fit


def _sigma_from_fit(fit: _Fit, n: int) -> float:
    # Residuals are normal to the curve: two noise components per point; the fit's normal
    # displacement takes ``2 dof`` of them (its tangential freedom only re-parametrizes).
    return float(np.sqrt(fit.rss / max(2.0 * (n - fit.dof), 0.25 * n)))


#: Smoothing length of the pilot fit used for the noise estimate, in multiples of h.
PILOT_SCALE = 2.0


def _pilot(pts: np.ndarray, closed: bool, h: float, k: int) -> _Fit:
    """A first fit: chord-length parameters of a lightly averaged polyline, light smoothing."""
    avg = _moving_average(pts, 2, closed)
    lj = _sides(avg, closed)
    u = np.concatenate([[0.0], np.cumsum(lj)])
    length = float(u[-1])
    u = u[:-1] if closed else u
    # Few points on a tight loop: keep the pilot's scale well below the loop's radius.
    cap = 1.0 / (8.0 * np.pi)
    fit = _fit_once(pts, u, length, min(PILOT_SCALE * h, cap * length), k, closed,
                    "penalized", h)
    h = fit.length / (len(pts) if closed else len(pts) - 1)
    return _fit_once(pts, fit.u, fit.length, min(PILOT_SCALE * h, cap * fit.length), k,
                     closed, "penalized", h)


def estimate_noise(points: np.ndarray, *, closed: bool = True) -> float:
    """Noise level of an ordered polyline: per-coordinate standard deviation, coordinate units.

    A lightly smoothing quintic spline (smoothing length PILOT_SCALE times the spacing) is
    fitted; its residuals normal to the curve carry two of the three noise components, so
    ``sigma^2 = RSS / (2 (N - dof))`` with ``dof`` the smoother's effective number of parameters
    per coordinate (see ``_effective_dof``).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Ordered points, N >= 6.
    closed : bool

    Returns
    -------
    sigma : float
    """
    pts = _clean(as_points(points, name="points", min_points=6), closed)[0]
    if len(pts) < 6:
        raise InputError(f"points: {len(pts)} distinct points, at least 6 are needed")
    h = polyline_spacing(pts, closed=closed)
    return _sigma_from_fit(_pilot(pts, closed, h, 5), len(pts))


def _clean(pts: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Drop points that repeat their predecessor; returns (points, kept indices). Keeps 0."""
    d = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    keep = np.concatenate([[True], d > 0])
    if closed and keep.sum() > 1:
        last = np.flatnonzero(keep)[-1]
        if np.array_equal(pts[last], pts[0]) and last != 0:
            keep[last] = False
    idx = np.flatnonzero(keep)
    return pts[idx], idx


#: Factor from the position-optimal (Cp) smoothing scale to the one used, per method. The
#: asymptotic ratio of the MSE-optimal scales of the j-th derivative and of the position for a
#: sixth-order smoother is about (2 j + 1)^(1/13): 1.13 for curvature, 1.16 for torsion; the
#: torsion-optimal scale measured on a circle, Viviani's curve and a helix at noise 0.1-1 h is
#: 1.2-1.5 times Cp's (benchmarks/bench_curve.py). 1.3 for the penalized fit; the lsq knot
#: spacing chosen by Cp was measured to be torsion-optimal already.
DERIVATIVE_SCALE = {"penalized": 1.3, "lsq": 1.0}
#: Ratio between successive smoothing scales tried by :func:`select_smoothing`.
SCALE_GRID_RATIO = 1.3
#: Smallest smoothing scale tried, in multiples of the spacing h (per method).
MIN_SCALE = {"penalized": 0.5, "lsq": 2.0}


def select_smoothing(pts: np.ndarray, pilot: _Fit, sigma: float, *, k: int, closed: bool,
                     h: float, method: str = "penalized") -> float:
    """Smoothing scale by Mallows' Cp on a geometric grid, refined by a parabola in log scale.

    For scale ``l`` with ``dof`` effective parameters per coordinate the expected residual is
    ``E RSS = bias^2(l) + 2 sigma^2 (N - dof)`` (two normal noise components per point), so
    ``Cp(l) = RSS(l) + 4 dof sigma^2`` estimates the mean squared position error up to a
    constant. Its minimiser balances bias against noise: large where the curve is simple (a
    circle gets the largest scale tried), small where it bends quickly. The curvature- and
    torsion-optimal scales of a quintic smoother grow with ``sigma`` at the same rate
    (``sigma^(2/13)``) as the position-optimal one, larger by a constant factor:
    DERIVATIVE_SCALE.

    The grid runs from ``MIN_SCALE h`` by factors SCALE_GRID_RATIO up to the length over
    ``4 pi`` (penalized; over 6 for lsq knot spacings) closed, or twice that open; it stops
    early once Cp has risen for four steps past its smallest value.
    """
    if sigma <= 0:
        return MIN_SCALE[method] * h
    top = pilot.length / (4 * np.pi if method == "penalized" else 6.0)
    top = top if closed else 2 * top
    grid = [MIN_SCALE[method] * h]
    while grid[-1] * SCALE_GRID_RATIO <= top:
        grid.append(grid[-1] * SCALE_GRID_RATIO)
    cps: list[float] = []
    for d in grid:
        f = _fit_once(pts, pilot.u, pilot.length, d, k, closed, method, h, reparam=False)
        cps.append(f.rss + 4.0 * f.dof * sigma**2)
        if len(cps) - 1 - int(np.argmin(cps)) >= 4:  # rising for 4 steps: past the minimum
            break
    cps_a = np.array(cps)
    i = int(np.argmin(cps_a))
    if method == "penalized" and 0 < i < len(grid) - 1:
        y0, y1, y2 = cps_a[i - 1:i + 2]
        den = y0 - 2 * y1 + y2
        if den > 0:  # vertex of the parabola through the three points around the minimum
            off = 0.5 * (y0 - y2) / den
            return float(DERIVATIVE_SCALE[method] * grid[i]
                         * SCALE_GRID_RATIO ** np.clip(off, -0.5, 0.5))
    return float(DERIVATIVE_SCALE[method] * grid[i])


# --------------------------------------------------------------------------------------------
# Arc-length stations, curvature, torsion, Frenet frame
# --------------------------------------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Curve:
    """A fitted contour curve sampled at uniform arc-length stations.

    Attributes
    ----------
    s : ndarray of shape (M,), float64
        Arc length of each station; ``s = 0`` at (the foot point of) the first input point,
        growing in input order. Closed: stations cover ``[0, length)``; open: ``[0, length]``.
    points : ndarray of shape (M, 3)
        Curve points at the stations.
    kappa : ndarray of shape (M,)
        Curvature ``|r' x r''| / |r'|^3`` (1 / coordinate unit), >= 0.
    tau : ndarray of shape (M,)
        Torsion ``(r' x r'') . r''' / |r' x r''|^2`` (1 / coordinate unit); 0 where ``kappa``
        is below a floor (straight pieces have no osculating plane): for the default fit,
        KAPPA_GUARD times the predicted curvature noise (:func:`derivative_noise`).
    tangent, normal, binormal : ndarray of shape (M, 3)
        Unit Frenet frame ``T = r'/|r'|``, ``B = r' x r'' / |r' x r''|``, ``N = B x T``. Where
        ``kappa`` is below the floor ``N`` is a unit vector normal to ``T``, carried over from
        the nearest station that has one.
    length : float
        Curve length.
    closed : bool
    step : float
        Station spacing (closed: ``length / M`` exactly).
    smoothing : float
        The smoothing scale used, coordinate units: smoothing length (penalized), knot
        spacing (lsq), 0 for interpolation.
    spacing : float
        Point spacing ``h`` used for the defaults.
    noise : float
        Noise level used (per-coordinate standard deviation; estimated unless given).
    degree : int
        Spline degree.
    spline : NurbsCurve
        The fitted curve, parametrized (approximately) by arc length.
    torsion_smoothing : float
        Smoothing length of the fit `tau` was taken from (`smoothing` unless asked otherwise).
    """

    s: np.ndarray
    points: np.ndarray
    kappa: np.ndarray
    tau: np.ndarray
    tangent: np.ndarray
    normal: np.ndarray
    binormal: np.ndarray
    length: float
    closed: bool
    step: float
    smoothing: float
    spacing: float = 0.0
    noise: float = 0.0
    degree: int = 3
    spline: NurbsCurve | None = None
    torsion_smoothing: float = 0.0


def frenet(d1: np.ndarray, d2: np.ndarray, d3: np.ndarray, *, kappa_floor: float) -> tuple:
    """kappa, tau, T, N, B from the first three derivatives (any regular parametrization)."""
    sp1 = np.linalg.norm(d1, axis=1)
    cr = np.cross(d1, d2)
    crn = np.linalg.norm(cr, axis=1)
    kappa = crn / sp1**3
    ok = kappa > kappa_floor
    tau = np.zeros_like(kappa)
    tau[ok] = np.einsum("ij,ij->i", cr[ok], d3[ok]) / crn[ok] ** 2
    tangent = d1 / sp1[:, None]
    binormal = np.zeros_like(d1)
    binormal[ok] = cr[ok] / crn[ok, None]
    if not ok.all():
        m = len(kappa)
        if ok.any():
            good = np.flatnonzero(ok)
            pos = np.searchsorted(good, np.arange(m)).clip(0, len(good) - 1)
            prev = good[(pos - 1).clip(0)]
            near = np.where(np.abs(good[pos] - np.arange(m)) <= np.abs(prev - np.arange(m)),
                            good[pos], prev)
            ref = binormal[near]
        else:
            ref = np.zeros_like(d1)
            ref[:, np.argmin(np.abs(tangent).sum(axis=0))] = 1.0
        bad = ~ok
        b = ref[bad] - np.einsum("ij,ij->i", ref[bad], tangent[bad])[:, None] * tangent[bad]
        nb = np.linalg.norm(b, axis=1)
        fix = nb < 1e-12
        if fix.any():
            alt = np.zeros((int(fix.sum()), 3))
            alt[np.arange(len(alt)), np.argmin(np.abs(tangent[bad][fix]), axis=1)] = 1.0
            b[fix] = np.cross(tangent[bad][fix], alt)
            nb[fix] = np.linalg.norm(b[fix], axis=1)
        binormal[bad] = b / nb[:, None]
    normal = np.cross(binormal, tangent)
    return kappa, tau, tangent, normal, binormal


def _newton_arc(spline: NurbsCurve, ub: np.ndarray, sb: np.ndarray, u: np.ndarray,
                s_want: np.ndarray) -> np.ndarray:
    """One Newton step on ``S(u) = s_want``, ``S`` by Gauss quadrature from the table node."""
    j = np.clip(np.searchsorted(ub, u, side="right") - 1, 0, len(ub) - 2)
    xg, wg = np.polynomial.legendre.leggauss(5)
    half = 0.5 * (u - ub[j])
    uq = (ub[j] + half)[:, None] + half[:, None] * xg[None, :]
    speed = np.linalg.norm(spline(uq.ravel(), nu=1), axis=1).reshape(uq.shape)
    s_u = sb[j] + (speed * wg[None, :]).sum(axis=1) * half
    sp1 = np.linalg.norm(spline(u, nu=1), axis=1)
    return u - (s_u - s_want) / sp1


def curve_from_spline(
    spline: NurbsCurve,
    *,
    u_start: float | None = None,
    u_end: float | None = None,
    step: float,
    smoothing: float = 0.0,
    spacing: float = 0.0,
    noise: float = 0.0,
) -> Curve:
    """Resample a spline at uniform arc-length stations and compute kappa, tau, Frenet frames.

    Parameters
    ----------
    spline : NurbsCurve
    u_start : float, optional
        Parameter of station 0 (``s = 0``); default the start of the domain.
    u_end : float, optional
        Open curves: parameter of the last station; default the end of the domain.
    step : float
        Wanted station spacing (coordinate units); closed curves round it so that it divides
        the length exactly, open curves so that it divides ``[0, length]``.

    Returns
    -------
    Curve
    """
    s, s_abs, u, st, length = _stations(spline, u_start, u_end, step)
    d = spline.derivatives(u, 3)
    kappa, tau, tng, nrm, bnm = frenet(d[1], d[2], d[3], kappa_floor=1e-9 / max(st, 1e-300))
    return Curve(
        s=s, points=d[0], kappa=kappa, tau=tau, tangent=tng, normal=nrm, binormal=bnm,
        length=float(length), closed=bool(spline.closed), step=float(st),
        smoothing=float(smoothing), spacing=float(spacing), noise=float(noise),
        degree=int(spline.k), spline=spline, torsion_smoothing=float(smoothing),
    )


def _stations(spline: NurbsCurve, u_start: float | None, u_end: float | None, step: float):
    """Uniform arc-length stations: (s, arc length from the domain start, parameters, step,
    length)."""
    lo, hi = spline.domain
    n_sub = max(64, 8 * (len(spline.t) - 2 * spline.k))
    ub, sb = _arc_table(spline, n_sub)
    u0 = lo if u_start is None else float(u_start)
    if spline.closed:
        u0 = lo + np.mod(u0 - lo, hi - lo)
        total = float(sb[-1])
        s0 = float(np.interp(u0, ub, sb))
        m = max(4, int(round(total / step)))
        st = total / m
        s = st * np.arange(m)
        s_abs = np.mod(s0 + s, total)
        length = total
    else:
        u1 = hi if u_end is None else float(u_end)
        s0, s1 = np.interp([u0, u1], ub, sb)
        length = float(s1 - s0)
        m = max(2, int(round(length / step)) + 1)
        st = length / (m - 1)
        s = st * np.arange(m)
        s_abs = s0 + s
    # Invert s(u) on the table, then one Newton step on the exact arc length.
    u = np.interp(s_abs, sb, ub)
    u = _newton_arc(spline, ub, sb, u, s_abs)
    return s, s_abs, u, st, length


def _torsion_at_stations(main: _Fit, tors: _Fit, s_abs: np.ndarray, points: np.ndarray,
                         closed: bool) -> np.ndarray:
    """Torsion of the (smoother) torsion fit at the foot points of the stations on it.

    Stations map to the torsion spline through the input points, whose arc lengths on the main
    fit and parameters on the torsion fit are both known; Newton's method then projects each
    station point onto the torsion spline.
    """
    a, b = main.u, tors.param
    if closed:
        lo, hi = tors.spline.domain
        ap = np.mod(a - a[0], main.length)
        bp = np.mod(b - b[0], hi - lo)
        order = np.argsort(ap, kind="stable")
        ap, bp = ap[order], bp[order]
        x = np.mod(s_abs - a[0], main.length)
        ap = np.concatenate([ap, [main.length]])
        bp = np.concatenate([bp, [hi - lo]])
        u0 = lo + np.mod(b[0] - lo + np.interp(x, ap, bp), hi - lo)
    else:
        order = np.argsort(a, kind="stable")
        u0 = np.interp(s_abs, a[order], b[order])
    n_spans = len(tors.spline.t) - 2 * tors.spline.k - 1
    lo, hi = tors.spline.domain
    u = _project(tors.spline, points, u0, max_step=0.5 * (hi - lo) / max(n_spans, 1))
    d = tors.spline.derivatives(u, 3)
    cr = np.cross(d[1], d[2])
    crn2 = np.einsum("ij,ij->i", cr, cr)
    kap = np.sqrt(crn2) / np.linalg.norm(d[1], axis=1) ** 3
    tau = np.zeros(len(u))
    ok = kap > 1e-9 * len(u) / max(main.length, 1e-300)
    tau[ok] = np.einsum("ij,ij->i", cr[ok], d[3][ok]) / crn2[ok]
    return tau


#: Target of the noise floors of the smoothing scale: predicted noise of the curvature at most
#: NOISE_TARGET times the curve's median curvature, of the torsion at most NOISE_TARGET times
#: the median curvature (torsion is compared on the curvature's scale: it can be 0).
NOISE_TARGET = 0.1
#: (1/pi) int_0^inf x^(2j) H(x)^2 dx for the twiced response of penalty order q,
#: H(x) = 1 - (x^2q / (1 + x^2q))^2, j = 0..3 (numerical quadrature), q = 3 and 4.
_NOISE_INTEGRALS = {
    3: (0.3330761316872428, 0.1354166666667248, 0.11599794238683127, 0.14377572016459164),
    4: (0.328235666713329, 0.12353963711833389, 0.09103616040057076, 0.0877209021828622),
}


#: Torsion is set to 0 (and the normal carried over) where kappa is below KAPPA_GUARD times its
#: predicted noise (derivative_noise of order 2): there the osculating plane is noise.
KAPPA_GUARD = 2.0


def derivative_noise(sigma: float, h: float, scale: float, order: int, *,
                     closed: bool = True) -> float:
    """Predicted standard deviation of one normal component of ``r^(order)`` from noise.

    For the (twiced) quintic smoothing spline of smoothing length ``scale`` on points
    ``h`` apart with white noise ``sigma`` per coordinate, the equivalent-kernel variance is
    ``sigma^2 h scale^-(2 order + 1) (1/pi) int x^(2 order) H(x)^2 dx``.
    """
    ii = _NOISE_INTEGRALS[PENALTY_ORDER[closed]][order]
    return float(sigma * np.sqrt(h * ii) * scale ** -(order + 0.5))


def noise_floor(sigma: float, h: float, kappa_typ: float, order: int,
                target: float | None = None, *, closed: bool = True) -> float:
    """Smallest smoothing length whose predicted curvature (order 2) or torsion (order 3)
    noise is at most `target` times `kappa_typ` (see :func:`derivative_noise`)."""
    target = NOISE_TARGET if target is None else target
    if sigma <= 0 or kappa_typ <= 0:
        return 0.0
    bound = target * kappa_typ ** (order - 1)  # sd of r^(2) / kappa, of r^(3) / kappa^2
    ii = _NOISE_INTEGRALS[PENALTY_ORDER[closed]][order]
    return float((sigma * np.sqrt(h * ii) / bound) ** (1.0 / (order + 0.5)))


def _median_kappa(fit: _Fit) -> float:
    d = fit.spline.derivatives(fit.param, 2)
    kap = np.linalg.norm(np.cross(d[1], d[2]), axis=1) / np.linalg.norm(d[1], axis=1) ** 3
    return float(np.median(kap))


#: A smoothing fit is shorter than the polyline through the noisy points it smooths (a chord
#: polyline of a clean curve is shorter by only ``(kappa h)^2 / 24``); a fit longer than
#: this many times the polyline oscillates between too few points. An open contour of 8
#: points (about 12 h) on a piece of a range scan gave a curve 34,000 times as long: each
#: arc-length re-parametrization fed the next refit's wiggles.
MAX_LENGTH_RATIO = 1.5


def fit_curve(
    points: np.ndarray,
    *,
    closed: bool = True,
    step: float | None = None,
    smoothing: float | None = None,
    h: float | None = None,
    noise: float | None = None,
    degree: int | None = None,
    method: str = "penalized",
    torsion_smoothing: float | None = None,
) -> Curve:
    """Smooth curve through noisy ordered points, sampled by arc length (paper 2.1.2).

    The default is a quintic smoothing spline in arc length (penalty on the squared third
    derivative for closed curves, the fourth for open ones; the third derivative and so the
    torsion are continuous), weighted by the arc length each point stands for, with the
    smoothing length chosen from the data; ``smoothing = 0`` interpolates every point with
    the cubic B-spline of :func:`interpolate_bspline` instead, with chord-length knots (more
    accurate than the paper's Hartley-Judd knots on uneven spacing; measured in
    ``benchmarks/bench_curve.py``). Steps:

    1. pilot fit (smoothing length ``2 h``, at most ``length / 8 pi``) on chord-length
       parameters of a lightly averaged polyline; the noise ``sigma`` from its residual
       (:func:`estimate_noise`) and the spacing ``h`` from its length per point;
    2. the smoothing length by Mallows' Cp times DERIVATIVE_SCALE (:func:`select_smoothing`),
       raised to the curvature noise floor (:func:`noise_floor`, order 2) if below it; up to
       three refits (a refit that grows the curve by more than ``MAX_REFIT_GROWTH`` is not
       taken) with the points re-projected onto the curve (foot points) and re-parametrized
       by its arc length;
    3. stations every `step` from the foot point of the first input point, in input order;
       ``kappa``, ``tau`` and the Frenet frame at each; ``tau = 0`` where ``kappa`` is within
       noise of 0 (KAPPA_GUARD). With `torsion_smoothing` larger than the smoothing length,
       ``tau`` comes from a second, smoother fit (stations projected onto it).

    Parameters
    ----------
    points : ndarray of shape (N, 3)
        Ordered points (a closed loop without repeating the first point). N >= 6.
    closed : bool
    step : float, optional
        Station spacing; default ``h``.
    smoothing : float, optional
        Smoothing length (``method="penalized"``) or knot spacing (``"lsq"``), coordinate
        units; 0 interpolates every point. Default from the data (see above).
    h : float, optional
        Spacing that sets the default `step` and is reported as ``Curve.spacing``: pass the
        cloud's ``h`` so that the curves of all fragments are sampled alike. Default: the
        pilot fit's length per point (raw segment lengths are inflated by noise). The
        smoothing itself always uses the spacing measured along the pilot fit.
    noise : float, optional
        Per-coordinate noise standard deviation; default estimated.
    degree : int, optional
        3 or 5; default 5 for the smoothing fit, 3 for interpolation. A cubic smoothing fit has
        a piecewise constant third derivative: torsion jumps at the knots.
    method : {"penalized", "lsq"}
        ``"penalized"``: smoothing spline, `smoothing` is its smoothing length (features
        shorter than about ``2 pi smoothing`` are smoothed out). ``"lsq"``: least-squares
        spline with fewer control points, `smoothing` is the knot spacing (its result depends
        on where the knots fall relative to the features, i.e. on the start point).
    torsion_smoothing : float, optional
        Smoothing length of the fit torsion is taken from; default the smoothing length.
        ``noise_floor(sigma, h, kappa, 3)`` gives the length at which white noise alone
        would leave a torsion error of NOISE_TARGET times ``kappa``.

    Returns
    -------
    Curve

    Raises
    ------
    InputError
        Fewer than 6 distinct points, non-finite values, or bad options; or a smoothing fit
        more than ``MAX_LENGTH_RATIO`` times as long as the points' polyline (too few
        points for it: it oscillates between them).

    Notes
    -----
    Open curves are fitted with a fourth-derivative penalty (PENALTY_ORDER), whose natural
    end conditions leave ``r'''`` free; still, within about one smoothing length of either end
    fewer points carry the fit and ``kappa`` and ``tau`` are noisier there.
    """
    pts0 = as_points(points, name="points", min_points=6)
    pts, _ = _clean(pts0, closed)
    if len(pts) < 6:
        raise InputError(f"points: {len(pts)} distinct points, at least 6 are needed")
    for name, val in (("step", step), ("h", h), ("noise", noise), ("smoothing", smoothing),
                      ("torsion_smoothing", torsion_smoothing)):
        if val is not None and (not np.isfinite(val) or val < 0 or (val == 0 and name in
                                                                      ("step", "h"))):
            raise InputError(f"{name}: expected a finite positive number, got {val!r}")
    if method not in METHODS:
        raise InputError(f"method: expected one of {METHODS}, got {method!r}")
    if degree is not None and degree not in (3, 5):
        raise InputError(f"degree: expected 3 or 5, got {degree!r}")

    if smoothing == 0:
        k = 3 if degree is None else int(degree)
        if k != 3:
            raise InputError("degree: interpolation (smoothing=0) is cubic, got degree=5")
        # Chord-length knots: on unevenly spaced points they give far more accurate curvature
        # than Hartley-Judd's (BENCHMARKS.md, "Interpolation ... by parametrization").
        spl = interpolate_bspline(pts, closed=closed, param="chord")
        hh = float(h) if h is not None else polyline_spacing(pts, closed=closed)
        # Re-parametrize is not needed: kappa and tau are invariant; s comes from the table.
        return curve_from_spline(spl, u_start=0.0, step=float(step) if step else hh,
                                 smoothing=0.0, spacing=hh, noise=float(noise or 0.0))

    k = 5 if degree is None else int(degree)
    h_poly = polyline_spacing(pts, closed=closed)
    pilot = _pilot(pts, closed, h_poly, 5)
    n_seg = len(pts) if closed else len(pts) - 1
    h_fit = pilot.length / n_seg  # spacing along the smooth curve, unbiased by noise
    hh = float(h) if h is not None else h_fit
    sigma = float(noise) if noise is not None else _sigma_from_fit(pilot, len(pts))
    top = pilot.length / (4 * np.pi) * (1.0 if closed else 2.0)
    if smoothing is None:
        scale = select_smoothing(pts, pilot, sigma, k=k, closed=closed, h=h_fit, method=method)
    else:
        scale = float(smoothing)
    fit = _fit_once(pts, pilot.u, pilot.length, scale, k, closed, method, h_fit)
    fit = _refits(pts, fit, scale, k, closed, method, h_fit, 2)
    kap_typ = _median_kappa(fit)
    if smoothing is None and method == "penalized":
        floor = min(noise_floor(sigma, h_fit, kap_typ, 2, closed=closed), top)
        if floor > scale:
            refit = _refits(pts, fit, floor, k, closed, method, h_fit, 2)
            if refit is not fit:  # at least one refit at the floor was taken
                fit, scale = refit, floor
                kap_typ = _median_kappa(fit)
    poly = float(_sides(pts, closed).sum())
    if fit.length > MAX_LENGTH_RATIO * poly:
        raise InputError(
            f"points: the smoothing fit is unstable on these {len(pts)} points (a curve "
            f"{fit.length:.4g} long through a polyline {poly:.4g} long): too few points")
    # Torsion from the same fit by default: a separate, smoother torsion fit (the torsion noise
    # floor, noise_floor(order=3)) agreed *less* between the two sides of true seams of
    # synthetic sherds (it mixes in the geometry beyond the seam's corners), see the report.
    t_scale = scale if torsion_smoothing is None else float(torsion_smoothing)
    st_want = float(step) if step else hh
    s_st, s_abs, u_st, st, length = _stations(
        fit.spline, fit.param[0], None if closed else fit.param[-1], st_want)
    d = fit.spline.derivatives(u_st, 3)
    # Where kappa is within noise of 0 the osculating plane, so tau and N, is undetermined.
    k_floor = 1e-9 / max(st, 1e-300)
    if method == "penalized":
        k_floor = max(k_floor,
                      KAPPA_GUARD * derivative_noise(sigma, h_fit, scale, 2, closed=closed))
    kappa, tau, tng, nrm, bnm = frenet(d[1], d[2], d[3], kappa_floor=k_floor)
    if t_scale > scale * (1 + 1e-9):
        tfit = _refits(pts, fit, t_scale, k, closed, method, h_fit, 2)
        if tfit is fit:
            t_scale = scale  # no refit at the torsion scale was taken: tau of the fit itself
        tau = _torsion_at_stations(fit, tfit, s_abs, d[0], closed)
        tau[kappa <= k_floor] = 0.0
    return Curve(
        s=s_st, points=d[0], kappa=kappa, tau=tau, tangent=tng, normal=nrm, binormal=bnm,
        length=float(length), closed=bool(closed), step=float(st), smoothing=float(scale),
        spacing=hh, noise=sigma, degree=k, spline=fit.spline, torsion_smoothing=float(t_scale),
    )
