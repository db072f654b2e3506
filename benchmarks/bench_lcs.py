"""Speed of the fuzzy LCS over all segment pairs of two long contours (paper 2.2, eq 15).

``python -m benchmarks lcs [--n 5000] [--window W] [--stride S] [--ref-pairs K]``
``python -m benchmarks lcs --sweep [--sets 4]``: the defaults sweep (see :func:`sweep`).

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
    ap.add_argument("--sweep", action="store_true",
                    help="instead: sweep eps / fuzzy / window / segmentation on planted seams")
    args, rest = ap.parse_known_args(argv)
    if args.sweep:
        sweep(rest)
        return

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


# ------------------------------------------------------------------------------------ sweep


def _smooth(length: int, rng: np.random.Generator, corr: float) -> np.ndarray:
    """(length, 2) smooth random signal with correlation length `corr` stations, unit std."""
    k = np.arange(1, max(2, int(length / corr)) + 1)
    t = np.arange(length)[:, None] / length * 2 * np.pi
    out = []
    for _ in range(2):
        amp = rng.normal(size=(2, len(k))) / np.sqrt(len(k))
        out.append(np.cos(t * k) @ amp[0] + np.sin(t * k) @ amp[1])
    g = np.column_stack(out)
    return g / g.std(axis=0)


def planted_set(rng: np.random.Generator, *, fragments: int = 6, noise: float = 0.1,
                corr: float = 12.0) -> tuple[list[np.ndarray], dict]:
    """Closed feature strings sharing reversed seams along a ring of fragments.

    Fragment k shares one seam with k + 1 (mod F): a stretch of 15-30 % of its length of a
    common smooth signal, reversed in the mate, resampled at a random sub-station phase,
    plus independent noise (`noise` x the feature spread) on every station.  Returns the
    strings and ``{(i, j): offset}`` with ``a_i + b_j = offset`` on the seam (mod len b).
    """
    n = rng.integers(120, 260, size=fragments)
    fs = [_smooth(int(m), rng, corr) for m in n]
    truth = {}
    for i in range(fragments):
        j = (i + 1) % fragments
        q = int(rng.uniform(0.15, 0.3) * min(n[i], n[j]))
        fine = _smooth(8 * (q + 2), rng, 8 * corr)  # the seam signal, 8 samples per station
        ph_a, ph_b = rng.integers(0, 8, size=2)
        seam_a = fine[ph_a::8][:q]
        seam_b = fine[ph_b::8][:q][::-1]
        ia = int(rng.integers(0, n[i]))
        jb = int(rng.integers(0, n[j]))
        fs[i][(ia + np.arange(q)) % n[i]] = seam_a
        fs[j][(jb + np.arange(q)) % n[j]] = seam_b
        # station ia + t of i  <->  station jb + q - 1 - t of j
        truth[(i, j)] = ia + jb + q - 1
        truth[(j, i)] = ia + jb + q - 1
    fs = [f + noise * rng.normal(size=f.shape) for f in fs]
    return fs, truth


def _sweep_eval(sets, *, wfrac: float | None = None, **kw) -> dict:
    top1, xt, xf = [], [], []
    for fs, truth in sets:
        sc = match.feature_scale(fs)
        fs = [f / sc for f in fs]
        F = len(fs)
        for i in range(F):
            best = (-1.0, None, False)
            for j in range(F):
                if j == i:
                    continue
                w = None if wfrac is None else max(8, int(wfrac * min(len(fs[i]), len(fs[j]))))
                r = match.match_features(fs[i], fs[j], top=1, window=w, **kw)
                xi = r[0].similarity if r else 0.0
                ok = False
                if r and (i, j) in truth:
                    nb = len(fs[j])
                    off = truth[(i, j)] if i < j else truth[(j, i)]
                    d = (r[0].pairs[:, 0] + r[0].pairs[:, 1] - off) % nb
                    ok = r[0].reversed and np.median(np.minimum(d, nb - d)) <= 2
                (xt if (i, j) in truth else xf).append(xi)
                if xi > best[0]:
                    best = (xi, j, ok)
            top1.append(best[2])
    return dict(top1=float(np.mean(top1)), xt=float(np.median(xt)),
                xt10=float(np.percentile(xt, 10)), xf90=float(np.percentile(xf, 90)),
                xfmax=float(np.max(xf)))


def sweep(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks lcs --sweep")
    ap.add_argument("--sets", type=int, default=4, help="fragment sets per noise level")
    args = ap.parse_args(argv)
    noises = (0.05, 0.15, 0.3)
    rng = np.random.default_rng(1)
    sets = {nz: [planted_set(rng, noise=nz) for _ in range(args.sets)] for nz in noises}
    base = dict(eps=match.DEFAULT_EPS, fuzzy=match.DEFAULT_FUZZY, wfrac=None,
                segmentation="windows")
    grid = [dict(base)]
    grid += [dict(base, eps=e) for e in (0.15, 0.4, 0.6)]
    grid += [dict(base, fuzzy=f) for f in (0, 1, 3)]
    grid += [dict(base, wfrac=w) for w in (1 / 8, 1 / 6, 1 / 3)]
    grid += [dict(base, eps=0.4, wfrac=w) for w in (1 / 8, 1 / 6)]
    grid += [dict(base, segmentation="features")]
    rows = []
    for g in grid:
        row = [g["eps"], g["fuzzy"], f"min(m,n) x {g['wfrac'] or 0.25:.3g}", g["segmentation"]]
        for nz in noises:
            r = _sweep_eval(sets[nz], **g)
            row += [f"{r['top1']:.2f}", f"{r['xt']:.2f} / {r['xt10']:.2f}",
                    f"{r['xf90']:.2f} / {r['xfmax']:.2f}"]
        rows.append(row)
        print(*row, flush=True)
    header = ["eps", "fuzzy", "window", "segments"]
    for nz in noises:
        header += [f"top1 @{nz}", f"xi mate med/p10 @{nz}", f"xi other p90/max @{nz}"]
    body = (
        f"Planted seams (`benchmarks/bench_lcs.py:planted_set`): {args.sets} sets of 6 closed "
        "feature strings (120-260 stations, unit-spread smooth (kappa, tau), correlation "
        "length 12 stations) per noise level; each string shares one reversed seam (15-30 % "
        "of it) with the next, sampled at an independent sub-station phase, plus i.i.d. "
        "noise of 0.05 / 0.15 / 0.3 x the spread. top1: fraction of strings whose highest-xi "
        "partner is the mate *and* the reversed match lies on the true offset (+-2 stations)."
        "\n\n" + markdown_table(header, rows)
    )
    record("Fuzzy LCS defaults: eps, fuzzy, window, segmentation on planted seams", body)
