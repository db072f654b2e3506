"""Speed of the fuzzy LCS over all segment pairs of two long contours (paper 2.2, eq 15).

``python -m benchmarks lcs [--n 5000] [--window W] [--stride S] [--ref-pairs K]``

Two closed feature strings of ``n`` stations (a smooth random (kappa, tau) signal plus noise,
sharing a reversed stretch of ``n / 4`` stations) are matched with
:func:`refit3d.match.match_features` (both directions, default segmentation).  The compiled
segment kernel is timed on all segment pairs; the plain python reference
(:func:`refit3d.match.lcs_fuzzy_reference` on each segment pair's match matrix) is timed on
``K`` segment pairs and extrapolated by the number of DP cells.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks._record import markdown_table, record
from refit3d import match


def _signal(n: int, rng: np.random.Generator, harmonics: int = 60) -> np.ndarray:
    t = np.arange(n) / n * 2 * np.pi
    k = np.arange(1, harmonics + 1)
    cols = []
    for _ in range(2):
        amp = rng.normal(size=(2, harmonics)) / k
        cols.append(amp[0] @ np.cos(np.outer(k, t)) + amp[1] @ np.sin(np.outer(k, t)))
    return np.column_stack(cols)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks lcs")
    ap.add_argument("--n", type=int, default=5000, help="stations per contour")
    ap.add_argument("--window", type=int, default=None)
    ap.add_argument("--stride", type=int, default=None)
    ap.add_argument("--fuzzy", type=int, default=match.DEFAULT_FUZZY)
    ap.add_argument("--ref-pairs", type=int, default=2, help="segment pairs run by the reference")
    args = ap.parse_args(argv)

    rng = np.random.default_rng(0)
    n = args.n
    fa, fb = _signal(n, rng), _signal(n, rng)
    q = n // 4
    fb[n // 3:n // 3 + q] = fa[n // 5:n // 5 + q][::-1]  # the mating stretch
    noise = 0.03 * np.std(fa, axis=0)
    fa = fa + rng.normal(size=fa.shape) * noise
    fb = fb + rng.normal(size=fb.shape) * noise
    scale = match.feature_scale([fa, fb])
    fa, fb = fa / scale, fb / scale
    eps, f = match.DEFAULT_EPS, args.fuzzy

    w = args.window if args.window is not None else max(8, n // 4)
    s = args.stride if args.stride is not None else max(1, w // 2)
    wa, wb = min(w, n), min(w + s, n)
    sa = np.arange(0, n, s, dtype=np.int64)
    sb = np.arange(0, n, s, dtype=np.int64)
    a2 = match._extend(fa, wa, True)
    b2 = match._extend(np.ascontiguousarray(fb[::-1]), wb, True)
    n_pairs = 2 * len(sa) * len(sb)  # both directions
    cells = n_pairs * wa * wb

    match._segment_scores(a2[:64], b2[:64], sa[:1], sb[:1], 8, 8, eps, f)  # compile / load
    match.match_features(fa[:100], fb[:100], eps=eps, fuzzy=f)
    t0 = time.perf_counter()
    for _ in range(2):
        match._segment_scores(a2, b2, sa, sb, wa, wb, eps, f)
    t_kernel = (time.perf_counter() - t0) / 2  # one direction
    t_kernel *= 2
    t0 = time.perf_counter()
    res = match.match_features(fa, fb, eps=eps, fuzzy=f, window=w, stride=s)
    t_full = time.perf_counter() - t0

    k = max(1, args.ref_pairs)
    t0 = time.perf_counter()
    ref = match._segment_scores_reference(a2, b2, sa[:1], sb[:k], wa, wb, eps, f)
    t_ref_sub = time.perf_counter() - t0
    fast_sub = match._segment_scores(a2, b2, sa[:1], sb[:k], wa, wb, eps, f)
    if not np.array_equal(ref, fast_sub):
        raise RuntimeError("compiled segment scores differ from the reference")
    t_ref = t_ref_sub / (k * wa * wb) * cells

    best = res[0] if res else None
    rows = [
        ["compiled kernel (numba, parallel), all segment pairs", f"{t_kernel:.3g} s",
         f"{cells / t_kernel / 1e6:.0f} Mcell/s", f"{t_ref / t_kernel:.0f}x"],
        ["match_features end to end (kernel + traceback + ranking)", f"{t_full:.3g} s",
         f"{cells / t_full / 1e6:.0f} Mcell/s", f"{t_ref / t_full:.0f}x"],
        [f"python reference (measured on {k} segment pairs, extrapolated)", f"{t_ref:.3g} s",
         f"{cells / t_ref / 1e6:.3f} Mcell/s", "1x"],
    ]
    body = (
        f"Two closed contours of {n} stations, fuzzy {f}, eps {eps}, window {wa} (a) / {wb} (b),"
        f" stride {s}: {len(sa)} x {len(sb)} segment pairs x 2 directions = {n_pairs} DP runs,"
        f" {cells / 1e6:.0f} M cells.\n\n"
        + markdown_table(["implementation", "time", "throughput", "speed-up"], rows)
        + (f"\n\nBest match: xi = {best.similarity:.3f} (L = {best.lcs_length}), "
           f"reversed = {best.reversed}, a from {best.start_a}, b from {best.start_b} "
           f"(planted: a {n // 5}..{n // 5 + q - 1} = b reversed from {n // 3 + q - 1})."
           if best else "")
    )
    record("Fuzzy LCS speed: all segment pairs of two contours", body,
           notes="The reference equals the kernel on the measured pairs (checked); its time "
                 "is extrapolated per DP cell, not measured on all pairs.")
