"""Which per-station descriptor do mating contours share? (issue 5: descriptor and scale)

``python -m benchmarks descriptors [--shapes ...] [--noise 0 0.0005 0.001] [--seeds 1]
[--pieces 6] [--scales 1.5 2.5 4]``

The fuzzy LCS of paper eq 15 can only find a mating stretch if the two contours' feature
strings agree station by station there (eq 14 below ``eps``) far more often than the strings
of unrelated stations do. This benchmark measures exactly that, on generated vessels with
known poses: for every true neighbour pair, the contours are put in their true relative
pose, the stations of a whose nearest b station lies within 2 h on both sides for 6
stations (the seam's interior, its corners excluded) are paired with that station; the
*agreement* is the fraction of those pairs whose scaled feature distance is below ``eps``,
the *chance* rate the same for random station pairs of the same two contours. Features are
scaled by their robust spread over the vessel (as :func:`refit3d.match.feature_scale`).

Descriptors: the paper's (kappa, tau); kappa alone; the signed geodesic curvature
``kappa_g`` (:func:`refit3d.seam.geodesic_curvature`, mates have opposite signs, so b's is
negated); and (kappa_g, |kappa_n|). Each at the curve's data-chosen smoothing and at fixed
smoothing lengths (``--scales``, multiples of h).
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import cKDTree

from benchmarks._record import markdown_table, record
from refit3d import curve, match, pipeline, seam, synth
from refit3d.io import Fragment

EPS = (0.25, 0.5, 1.0)
INTERIOR = 6  # stations each side that must also be on the seam
DESCRIPTORS = ("kappa, tau (paper)", "kappa", "kappa_g", "kappa_g, |kappa_n|")


def _descriptors(c: curve.Curve, frames: np.ndarray) -> dict:
    kg = seam.geodesic_curvature(c.kappa, c.normal, frames)
    kn = np.abs(c.kappa * np.einsum("mj,mj->m", c.normal, frames[:, 2]))
    z = np.zeros_like(kg)
    return {"kappa, tau (paper)": (np.c_[c.kappa, c.tau], np.c_[c.kappa, c.tau]),
            "kappa": (np.c_[c.kappa, z], np.c_[c.kappa, z]),
            "kappa_g": (np.c_[kg, z], np.c_[-kg, z]),
            "kappa_g, |kappa_n|": (np.c_[kg, kn], np.c_[-kg, kn])}


def run_vessel(shape: str, noise: float, seed: int, pieces: int, scales: list,
               rng: np.random.Generator) -> dict:
    """Agreement and chance counts per (scale, descriptor, eps) on one vessel."""
    v = synth.make_broken_vessel(shape=shape, pieces=pieces, noise=noise, seed=seed)
    frags = [Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces]
    feats = [pipeline.fragment_features(f, pipeline.Params()) for f in frags]
    h = float(np.median([f.h for f in feats]))
    pose = [np.asarray(p["pose"], dtype=float) for p in v.ground_truth["pieces"]]
    out: dict = {}
    for sc in [None, *scales]:
        per = []
        for fr, ft in zip(frags, feats, strict=True):
            c = ft.curves[0] if sc is None else curve.fit_curve(
                fr.points[ft.contours[0].indices], closed=ft.contours[0].closed, h=ft.h,
                smoothing=sc * h)
            fm = seam.station_frames(c.points, c.tangent, fr.points, ft.normals,
                                     radius=4 * ft.h)
            per.append((c, _descriptors(c, fm)))
        for name in DESCRIPTORS:
            allf = np.concatenate([d[name][0] for _, d in per])
            spread = np.array([match.robust_spread(col) for col in allf.T])
            spread[spread == 0] = 1.0
            true_d, rand_d = [], []
            for a, b, _ in v.ground_truth["adjacency"]:
                ca, cb = per[a][0], per[b][0]
                T = np.linalg.inv(pose[a]) @ pose[b]
                d, j = cKDTree(cb.points @ T[:3, :3].T + T[:3, 3]).query(ca.points)
                on = d < 2 * h
                inner = on.copy()
                for s in range(-INTERIOR, INTERIOR + 1):
                    inner &= np.roll(on, s)
                i = np.flatnonzero(inner)
                if len(i) < 5:
                    continue
                fa, fb = per[a][1][name][0] / spread, per[b][1][name][1] / spread
                true_d.append(np.linalg.norm(fa[i] - fb[j[i]], axis=1))
                ra, rb = rng.integers(len(fa), size=4 * len(i)), rng.integers(len(fb),
                                                                               size=4 * len(i))
                rand_d.append(np.linalg.norm(fa[ra] - fb[rb], axis=1))
            key = ("data" if sc is None else f"{sc:g} h", name)
            td = np.concatenate(true_d) if true_d else np.empty(0)
            rd = np.concatenate(rand_d) if rand_d else np.empty(0)
            acc = out.setdefault(key, {"n": 0, "true": np.zeros(len(EPS)),
                                       "chance": np.zeros(len(EPS)), "m": 0})
            acc["n"] += len(td)
            acc["m"] += len(rd)
            acc["true"] += np.array([(td < e).sum() for e in EPS])
            acc["chance"] += np.array([(rd < e).sum() for e in EPS])
    return out


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks descriptors")
    ap.add_argument("--shapes", nargs="+", default=list(synth.SHAPES))
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.0005, 0.001])
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--pieces", type=int, default=6)
    ap.add_argument("--scales", nargs="+", type=float, default=[1.5, 2.5, 4.0])
    a = ap.parse_args(argv)
    rng = np.random.default_rng(0)
    total: dict = {}
    for shape in a.shapes:
        for noise in a.noise:
            for seed in range(a.seeds):
                for key, acc in run_vessel(shape, noise, seed, a.pieces, a.scales,
                                           rng).items():
                    t = total.setdefault(key, {"n": 0, "m": 0, "true": 0, "chance": 0})
                    for f in ("n", "m", "true", "chance"):
                        t[f] = t[f] + acc[f]
                print(f"{shape} noise {noise} seed {seed} done", flush=True)
    rows = []
    for (scale, name), t in total.items():
        tr, ch = t["true"] / max(1, t["n"]), t["chance"] / max(1, t["m"])
        rows.append([scale, name, t["n"]] + [f"{x:.2f} / {y:.2f}" for x, y in zip(tr, ch,
                                                                               strict=True)])
    header = ["smoothing", "descriptor", "seam pairs"] + [f"eps {e}: mates / chance"
                                                          for e in EPS]
    table = markdown_table(header, rows)
    print(table)
    record("Per-station descriptor agreement across true seams (issue 5)", table, notes=(
        f"Shapes {a.shapes}, noise {a.noise} x D, {a.seeds} seed(s), {a.pieces} pieces. "
        "'mates': fraction of station pairs on the interior of true seams (true pose) whose "
        "scaled feature distance (eq 14) is below eps; 'chance': the same for random station "
        "pairs of the same contours. A fuzzy LCS with fuzzy factor 2 lets a chain continue "
        "through any of 9 cells, so chance rates above about 0.1 chain unrelated strings "
        "almost as well as mates."))
