"""How precisely does a join's polish keep the true pose? (issue 6: pairwise precision)

``python -m benchmarks polish [--shapes bowl jar] [--noise 0.0005 0.002] [--pieces 12]
[--seeds 1] [--plane-radius 1.5 3.0] [--objective one-sided symmetric robust]``

Part accuracy asks for every piece within 1 % of the diameter, so a chain of joins can only
pass if each join is good to a fraction of that. Here every true neighbour pair with a
shared border of at least 20 h is put in its true relative pose and polished
(:func:`refit3d.seam.polish_join`) on the contour pair that forms the seam, with the edges
and normals the pipeline uses (:func:`refit3d.joins.match_data`). A polish whose optimum is
the truth stays there; any drift is the bias of its objective. Reported: the median and mean
drift of b's points (RMS, fraction of the diameter), the fraction of joins under 0.5 % of D,
and the mean absolute rotation about the seam's chord (hinge), across it in the tangent
plane (tilt) and about the surface normal (yaw), in degrees, for each objective (the other's
tangent plane, the symmetric objective of :func:`refit3d.seam.seam_rows`, or that with its
robust weights) and ``plane_radius``.
"""

from __future__ import annotations

import argparse

import numpy as np
from scipy.spatial import cKDTree
from scipy.spatial.transform import Rotation

from benchmarks._record import markdown_table, record
from refit3d import joins, pipeline, seam, synth
from refit3d.io import Fragment

MIN_BORDER_H = 20.0


def _seam_pair(da: joins.MatchData, db: joins.MatchData, T: np.ndarray, h: float):
    """The curve pair whose edges run together under T, and a's seam stations."""
    best = (0, 0, 0, np.zeros(0, dtype=bool))
    for ia, ea in enumerate(da.edges):
        for ib, eb in enumerate(db.edges):
            d = cKDTree(eb @ T[:3, :3].T + T[:3, 3]).query(ea, distance_upper_bound=2 * h)[0]
            on = np.isfinite(d)
            if on.sum() > best[0]:
                best = (int(on.sum()), ia, ib, on)
    return best


def drifts(shape: str, noise: float, pieces: int, seed: int, radii: list) -> dict:
    """Per ``(plane radius, objective)`` of `radii`: rows (drift / D, hinge, tilt, yaw in
    degrees) over the true pairs."""
    v = synth.make_broken_vessel(shape=shape, pieces=pieces, noise=noise, seed=seed)
    frags = [Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces]
    feats = [pipeline.fragment_features(f, pipeline.Params()) for f in frags]
    data = [joins.match_data(f, ft) for f, ft in zip(frags, feats, strict=True)]
    gt = v.ground_truth
    pose = [np.asarray(p["pose"], dtype=float) for p in gt["pieces"]]
    D = float(gt["diameter"])
    out: dict = {r: [] for r in radii}
    for a, b, length in gt["adjacency"]:
        da, db = data[a], data[b]
        h = 0.5 * (da.h + db.h)
        if length < MIN_BORDER_H * h:
            continue
        Tt = np.linalg.inv(pose[a]) @ pose[b]
        n, ia, ib, on = _seam_pair(da, db, Tt, h)
        if n < 10:
            continue
        seg = da.edges[ia][on]
        centre = seg.mean(axis=0)
        chord = np.linalg.svd(seg - centre)[2][0]
        normal = da.frames[ia][on][:, 2].mean(axis=0)
        normal -= chord * (chord @ normal)
        normal /= np.linalg.norm(normal)
        across = np.cross(normal, chord)
        for r in radii:
            T = seam.polish_join(da.points, da.normals, da.edges[ia], db.points, db.normals,
                                 db.edges[ib], Tt, h=h, plane_radius=r[0],
                                 symmetric=r[1] != "one-sided", robust=r[1] == "robust")
            E = T @ np.linalg.inv(Tt)
            rv = np.degrees(Rotation.from_matrix(E[:3, :3]).as_rotvec())
            p = db.points
            d = (p @ T[:3, :3].T + T[:3, 3]) - (p @ Tt[:3, :3].T + Tt[:3, 3])
            rel = float(np.sqrt(np.mean(np.sum(d**2, axis=1)))) / D
            out[r].append((rel, abs(rv @ chord), abs(rv @ across), abs(rv @ normal)))
    return out


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks polish")
    ap.add_argument("--shapes", nargs="+", default=["bowl", "jar"])
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0005, 0.002])
    ap.add_argument("--pieces", type=int, default=12)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--plane-radius", nargs="+", type=float, default=[1.5, 3.0])
    ap.add_argument("--objective", nargs="+", choices=["one-sided", "symmetric", "robust"],
                    default=["one-sided", "symmetric", "robust"],
                    help="point-to-plane against the other's tangent plane, the symmetric "
                         "objective (seam.seam_rows), or that with robust weights")
    a = ap.parse_args(argv)
    variants = [(r, o) for o in a.objective for r in a.plane_radius]
    rows = []
    for noise in a.noise:
        acc: dict = {r: [] for r in variants}
        for shape in a.shapes:
            for seed in range(a.seeds):
                for r, vals in drifts(shape, noise, a.pieces, seed, variants).items():
                    acc[r] += vals
        for (r, objective), vals in acc.items():
            x = np.array(vals)
            rows.append([noise, objective, r, len(x),
                         f"{100 * np.median(x[:, 0]):.2f}",
                         f"{100 * np.mean(x[:, 0]):.2f}", f"{np.mean(x[:, 0] < 0.005):.2f}",
                         f"{np.mean(x[:, 1]):.2f}", f"{np.mean(x[:, 2]):.2f}",
                         f"{np.mean(x[:, 3]):.2f}"])
            print(rows[-1], flush=True)
    header = ["noise (x D)", "objective", "plane radius (h)", "joins", "median drift (% D)",
              "mean drift (% D)", "under 0.5 % D", "hinge (deg)", "tilt (deg)", "yaw (deg)"]
    record("Polish precision from the true pose", markdown_table(header, rows),
           notes=f"Shapes {', '.join(a.shapes)}, {a.pieces} pieces, seeds 0..{a.seeds - 1}; "
                 f"true neighbour pairs sharing at least {MIN_BORDER_H:.0f} h of border.")
