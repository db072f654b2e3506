"""Curve stage accuracy and speed: ``python -m benchmarks curve [--quick]``.

Analytic curves (circle, Viviani's curve, an open helix segment), evenly and unevenly sampled,
with isotropic Gaussian noise of 0, 0.1, 0.3 and 1 times the mean point spacing ``h``
(per-coordinate standard deviation). For each, median relative errors of curvature and torsion
at the stations of

* ``interp``: the paper's interpolating cubic B-spline (Hartley-Judd knots, eq 8-13),
  ``interpolate_bspline(pts)`` resampled by ``curve_from_spline``;
* ``default``: ``fit_curve(pts)`` with every default.

Also: which interpolation parametrization (Hartley-Judd, chord, centripetal) gives the most
accurate curvature on uneven clean samples, and the time to fit and resample a 10,000-point loop.
"""

from __future__ import annotations

import argparse
import time

import numpy as np
from scipy.spatial import cKDTree

from benchmarks._record import markdown_table, record
from refit3d.curve import curve_from_spline, fit_curve, interpolate_bspline

NOISE = (0.0, 0.1, 0.3, 1.0)


# ---- analytic curves: r(t), kappa(t), tau(t) ------------------------------------------------

def circle(t: np.ndarray, r: float = 1.0):
    p = np.column_stack([r * np.cos(t), r * np.sin(t), np.zeros_like(t)])
    return p, np.full_like(t, 1.0 / r), np.zeros_like(t)


def viviani(t: np.ndarray, a: float = 1.0):
    p = a * np.column_stack([1 + np.cos(t), np.sin(t), 2 * np.sin(t / 2)])
    kap = np.sqrt(13 + 3 * np.cos(t)) / (a * (3 + np.cos(t)) ** 1.5)
    tau = 6 * np.cos(t / 2) / (a * (13 + 3 * np.cos(t)))
    return p, kap, tau


def helix(t: np.ndarray, a: float = 1.0, b: float = 0.5):
    p = np.column_stack([a * np.cos(t), a * np.sin(t), b * t])
    c = a * a + b * b
    return p, np.full_like(t, a / c), np.full_like(t, b / c)


#: name -> (function, closed, parameter range end, number of samples)
CURVES = {
    "circle": (circle, True, 2 * np.pi, 200),
    "viviani": (viviani, True, 4 * np.pi, 400),
    "helix": (helix, False, 4 * np.pi, 300),
}


def sample(name: str, *, uneven: bool, noise: float, rng, n: int | None = None):
    """Points of curve `name` (in order), noise in units of the mean spacing; plus the truth."""
    fn, closed, t_end, n0 = CURVES[name]
    n = n or n0
    theta = np.linspace(0, t_end, n, endpoint=not closed)
    if uneven:
        # Spacing varying smoothly by a factor 3 along the curve, plus 20 % random jitter.
        w = 2 * np.pi / t_end
        theta = theta + 0.5 / w * np.sin(w * theta)
        d = t_end / n
        jit = rng.uniform(-0.2, 0.2, n) * d
        if not closed:
            jit[[0, -1]] = 0.0
        theta = np.sort(theta + jit)
    pts, _, _ = fn(theta)
    seg = np.linalg.norm(np.diff(pts, axis=0), axis=1)
    h = (seg.sum() + (np.linalg.norm(pts[0] - pts[-1]) if closed else 0.0)) / (
        n if closed else n - 1)
    pts = pts + rng.normal(scale=noise * h, size=pts.shape)
    tt = np.linspace(0, t_end, 200_000, endpoint=not closed)
    truth = fn(tt)
    return pts, closed, h, truth


def errors(c, truth, *, closed: bool, trim: float = 0.0) -> tuple[float, float]:
    """Median relative curvature error and median relative torsion error (see module doc)."""
    p, kap, tau = truth
    _, i = cKDTree(p).query(c.points)
    sel = np.ones(len(i), bool)
    if not closed and trim > 0:
        sel = (c.s > trim) & (c.s < c.length - trim)
    ek = np.abs(c.kappa - kap[i]) / kap[i]
    if np.all(tau == 0):
        et = np.abs(c.tau - tau[i]) / kap[i]  # relative to kappa when tau = 0 (circle)
    else:
        et = np.abs(c.tau - tau[i]) / np.abs(tau[i]).clip(1e-3 * np.abs(tau).max())
    return float(np.median(ek[sel])), float(np.median(et[sel]))


def accuracy_rows(reps: int, seed: int = 0) -> list[list[object]]:
    rows = []
    for name in CURVES:
        for uneven in (False, True):
            for nu in NOISE:
                acc = {"interp": [], "default": [], "lsq": []}
                sm = []
                for r in range(reps):
                    rng = np.random.default_rng([seed, r, int(uneven), int(nu * 10)])
                    pts, closed, h, truth = sample(name, uneven=uneven, noise=nu, rng=rng)
                    try:
                        # the paper's interpolation: Hartley-Judd knots (eq 8-13)
                        spl = interpolate_bspline(pts, closed=closed, param="hartley-judd")
                        ci = curve_from_spline(spl, u_start=0.0, step=h)
                        acc["interp"].append(errors(ci, truth, closed=closed, trim=0.1 * ci.length))
                    except Exception:  # noqa: BLE001 - a failed interpolation is a result
                        acc["interp"].append((np.nan, np.nan))
                    cd = fit_curve(pts, closed=closed)
                    acc["default"].append(errors(cd, truth, closed=closed,
                                                 trim=0.1 * cd.length))
                    cl = fit_curve(pts, closed=closed, method="lsq")
                    acc["lsq"].append(errors(cl, truth, closed=closed, trim=0.1 * cl.length))
                    sm.append((cd.smoothing / h, cd.torsion_smoothing / h))
                ei = np.nanmedian(np.array(acc["interp"]), axis=0)
                ed = np.median(np.array(acc["default"]), axis=0)
                el = np.median(np.array(acc["lsq"]), axis=0)
                sc = np.median(np.array(sm), axis=0)
                rows.append([name, "uneven" if uneven else "even", nu, f"{ei[0]:.3g}",
                             f"{ei[1]:.3g}", f"{ed[0]:.4f}", f"{ed[1]:.4f}",
                             f"{sc[0]:.1f} / {sc[1]:.1f}", f"{el[0]:.4f}", f"{el[1]:.4f}"])
    return rows


def start_shift_rows(seed: int = 0) -> list[list[object]]:
    """How much kappa and tau change when the same loop starts at another point."""
    rows = []
    for name in ("viviani", "circle"):
        rng = np.random.default_rng(seed)
        pts, closed, h, truth = sample(name, uneven=True, noise=0.3, rng=rng)
        row: list[object] = [name]
        for method in ("penalized", "lsq"):
            a = fit_curve(pts, method=method)
            dk, dt = [], []
            for j in (37, 101, 233):
                b = fit_curve(np.roll(pts, -j, axis=0), method=method)
                off = a.s[np.argmin(np.linalg.norm(a.points - b.points[0], axis=1))]
                x = np.mod(off + b.s, a.length)
                ka = np.interp(x, a.s, a.kappa, period=a.length)
                ta = np.interp(x, a.s, a.tau, period=a.length)
                dk.append(np.median(np.abs(b.kappa - ka)) / np.median(a.kappa))
                dt.append(np.median(np.abs(b.tau - ta)) / np.median(a.kappa))
            row += [f"{np.median(dk):.4f}", f"{np.median(dt):.4f}"]
        rows.append(row)
    return rows


def fragment_rows(seed: int = 1) -> list[list[object]]:
    """Defaults on real-looking contours: synthetic sherds, boundary and contour stages."""
    from refit3d import boundary, contour, synth

    rows = []
    for noise_h in (0.0, 0.4):
        base = synth.make_broken_vessel(shape="bowl", pieces=4, points=20000, seed=seed)
        gt = base.ground_truth
        bv = synth.make_broken_vessel(shape="bowl", pieces=4, points=20000, seed=seed,
                                      noise=noise_h * gt["h"] / gt["diameter"])
        for name, pts in bv.pieces:
            br = boundary.detect_boundary(pts)
            loops = contour.order_contours(pts, np.flatnonzero(br.mask), h=br.h)
            if not loops:
                continue
            c = loops[0]
            p = pts[c.indices]
            t0 = time.perf_counter()
            cv = fit_curve(p, closed=c.closed, h=br.h)
            dt = time.perf_counter() - t0
            hh = br.h
            rows.append([noise_h, name, len(p), f"{cv.length / hh:.0f}", f"{cv.noise / hh:.2f}",
                         f"{cv.smoothing / hh:.1f}", f"{cv.torsion_smoothing / hh:.1f}",
                         f"{np.median(cv.kappa) * hh:.4f}",
                         f"{np.median(np.abs(cv.tau)) * hh:.4f}", f"{dt:.2f}"])
    return rows


def seam_rows(noise_h: float = 0.4, seeds=(1, 2, 3)) -> list[list[object]]:
    """Agreement of kappa and tau between the two sides of true seams of synthetic sherds.

    Each sherd's outer contour (boundary + contour stages) is moved into the object frame with
    the ground-truth pose and fitted; stations of one side within 1.5 h of the other side's
    curve are paired with their nearest station there. Pooled Pearson and rank correlations
    over all seams, for the default and for variants of the smoothing choice.
    """
    import refit3d.curve as cmod
    from refit3d import boundary, contour, synth

    variants = ("default", "tau from noise-floor fit", "no kappa floor (Cp only)")
    pool: dict[str, list[list[np.ndarray]]] = {v: [[], [], [], []] for v in variants}
    for seed in seeds:
        base = synth.make_broken_vessel(shape="bowl", pieces=5, points=30000, seed=seed)
        gt0 = base.ground_truth
        bv = synth.make_broken_vessel(shape="bowl", pieces=5, points=30000, seed=seed,
                                      noise=noise_h * gt0["h"] / gt0["diameter"])
        gt = bv.ground_truth
        loops = {}
        for (name, pts), info in zip(bv.pieces, gt["pieces"], strict=True):
            br = boundary.detect_boundary(pts)
            lp = contour.order_contours(pts, np.flatnonzero(br.mask), h=br.h)
            if not lp:
                continue
            pose = np.array(info["pose"], dtype=float).reshape(4, 4)
            p = pts[lp[0].indices] @ pose[:3, :3].T + pose[:3, 3]
            loops[name] = (p, lp[0].closed, br.h)
        fits: dict[str, dict[str, object]] = {v: {} for v in variants}
        for name, (p, closed, hh) in loops.items():
            d = fit_curve(p, closed=closed, h=hh)
            fits["default"][name] = d
            tf = cmod.noise_floor(d.noise, d.length / len(p), float(np.median(d.kappa)), 3)
            fits["tau from noise-floor fit"][name] = fit_curve(
                p, closed=closed, h=hh, torsion_smoothing=max(tf, d.smoothing))
            old = cmod.NOISE_TARGET
            cmod.NOISE_TARGET = np.inf  # floors vanish
            try:
                fits["no kappa floor (Cp only)"][name] = fit_curve(p, closed=closed, h=hh)
            finally:
                cmod.NOISE_TARGET = old
        names = [q["name"] for q in gt["pieces"]]
        for i, j, seam in gt["adjacency"]:
            a_n, b_n = names[int(i)], names[int(j)]
            if seam < 20 * gt0["h"] or a_n not in loops or b_n not in loops:
                continue
            for v in variants:
                a, b = fits[v][a_n], fits[v][b_n]
                dist, k = cKDTree(b.points).query(a.points)
                sel = dist < 1.5 * loops[a_n][2]
                for q, x in zip(pool[v], (a.kappa[sel], b.kappa[k[sel]], a.tau[sel],
                                          b.tau[k[sel]]), strict=True):
                    q.append(x)

    def rank(x: np.ndarray) -> np.ndarray:
        return np.argsort(np.argsort(x))

    rows = []
    for v in variants:
        ka, kb, ta, tb = (np.concatenate(x) for x in pool[v])
        rows.append([v, len(ka), f"{np.corrcoef(ka, kb)[0, 1]:.2f}",
                     f"{np.corrcoef(rank(ka), rank(kb))[0, 1]:.2f}",
                     f"{np.corrcoef(ta, tb)[0, 1]:.2f}",
                     f"{np.corrcoef(rank(ta), rank(tb))[0, 1]:.2f}"])
    return rows


def parametrization_rows(seed: int = 0) -> list[list[object]]:
    rows = []
    for name in ("circle", "viviani"):
        rng = np.random.default_rng(seed)
        pts, closed, h, truth = sample(name, uneven=True, noise=0.0, rng=rng, n=60)
        row: list[object] = [name]
        for param in ("hartley-judd", "chord", "centripetal"):
            spl = interpolate_bspline(pts, closed=closed, param=param)
            c = curve_from_spline(spl, u_start=0.0, step=h / 4)
            row.append(f"{errors(c, truth, closed=closed)[0]:.2e}")
        rows.append(row)
    return rows


def timing(n: int = 10_000, seed: int = 0) -> tuple[float, float]:
    rng = np.random.default_rng(seed)
    t = np.sort(rng.uniform(0, 2 * np.pi, n))
    pts = np.column_stack([np.cos(t) * (1 + 0.2 * np.cos(5 * t)),
                           np.sin(t) * (1 + 0.2 * np.cos(5 * t)), 0.1 * np.sin(3 * t)])
    h = 2 * np.pi / n
    pts += rng.normal(scale=0.3 * h, size=pts.shape)
    fit_curve(pts[:500])  # warm-up
    best_d = best_i = np.inf
    for _ in range(3):
        t0 = time.perf_counter()
        fit_curve(pts)
        best_d = min(best_d, time.perf_counter() - t0)
        t0 = time.perf_counter()
        curve_from_spline(interpolate_bspline(pts), u_start=0.0, step=h)
        best_i = min(best_i, time.perf_counter() - t0)
    return best_d, best_i


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks curve")
    ap.add_argument("--reps", type=int, default=5, help="noise realisations per cell")
    ap.add_argument("--no-record", action="store_true", help="print only")
    a = ap.parse_args(argv)
    rows = accuracy_rows(a.reps)
    table = markdown_table(
        ["curve", "sampling", "noise/h", "interp kappa", "interp tau", "default kappa",
         "default tau", "default scale/h (kappa / tau)", "lsq kappa", "lsq tau"], rows)
    srows = start_shift_rows()
    stable = markdown_table(["curve (uneven, noise 0.3 h)", "default dkappa", "default dtau",
                             "lsq dkappa", "lsq dtau"], srows)
    frows = fragment_rows()
    ftable = markdown_table(["noise/h", "piece", "points", "length/h", "sigma est/h",
                             "scale/h", "tau scale/h", "median kappa*h", "median |tau|*h",
                             "fit s"], frows)
    seam = seam_rows()
    seam_table = markdown_table(["variant", "paired stations", "kappa r", "kappa rank r",
                                 "tau r", "tau rank r"], seam)
    prow = parametrization_rows()
    ptable = markdown_table(["curve (60 uneven pts)", "hartley-judd", "chord", "centripetal"],
                            prow)
    td, ti = timing()
    body = (table + "\n\nStart-point dependence: median |change| of kappa and tau (over the "
            "median kappa) when the same loop starts 37, 101, 233 points later\n\n" + stable
            + "\n\nDefaults on the outer contour of each synthetic sherd (bowl, 4 pieces, "
            "20,000 points; boundary + contour stages; h = cloud spacing)\n\n" + ftable
            + "\n\nAgreement across true seams (bowl, 5 pieces, 30,000 points, noise 0.4 h, "
            "seeds 1-3; outer contours in the object frame by the ground-truth poses; stations "
            "within 1.5 h of the mate's curve paired with its nearest station)\n\n" + seam_table
            + "\n\nInterpolation: median relative curvature error by parametrization "
            "(clean, uneven samples)\n\n" + ptable
            + f"\n\n10,000-point noisy loop: fit + resample {td:.3f} s (default smoothing), "
            f"{ti:.3f} s (Hartley-Judd interpolation); best of 3.")
    notes = (
        "Median relative errors over the stations (open helix: the first and last 10 % of the "
        "length excluded, both methods), median over "
        f"{a.reps} noise realisations. Noise: isotropic Gaussian, per-coordinate standard "
        "deviation = noise/h times the mean spacing h. Torsion error relative to |tau| "
        "(circle: |tau| / kappa since tau = 0; Viviani: |tau| floored at 0.1 % of its maximum). "
        "Uneven: spacing varies smoothly by 3x along the curve plus 20 % jitter. "
        "Circle R=1, 200 points; Viviani a=1, 400 points; helix a=1, b=0.5, two turns, 300 "
        "points. 'default scale/h' is the smoothing length the default chose for kappa and "
        "for tau. 'lsq': fit_curve(method='lsq'), least-squares quintic with Cp-chosen knot "
        "spacing."
    )
    if a.no_record:
        print(body + "\n\n" + notes)
    else:
        record("Curve fitting: curvature and torsion accuracy (issue 4)", body, notes=notes)
