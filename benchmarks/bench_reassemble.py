"""Reassembly accuracy over the synthetic generator (issue 6).

``python -m benchmarks reassemble [--shapes ...] [--noise ...] [--pieces ...] [--seeds N]
[--points P] [--jobs J]``

For every setting: part accuracy (fraction of fragments within 1% of the diameter after the
best-anchor alignment, unplaced counted wrong), median and RMSE of the rotation error
(degrees) and translation error of the placed fragments, the joins used and how many of them
are false (a wrong placement: under the join's transform the moving fragment's points land
more than 5% of the diameter, RMS, from where the truth puts them; a correct pairing that is
merely imprecise is not counted), the fragments misplaced (more than 5% of the diameter,
RMS, off the rest of their own component: :attr:`refit3d.metrics.Score.misplaced`, which
also counts placements made without a join), and the wall time.

``--scan`` makes the pieces less ideal, as separate real scans are: ``density`` keeps a
random 40-100 % of each piece's points (each scanned at its own density), ``debris`` adds
1 % stray points scattered over each piece's bounding box; ``clean`` (the default) leaves
them as generated.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks._record import markdown_table, record
from refit3d import metrics, pipeline, synth
from refit3d.io import Fragment


def false_joins(result: pipeline.Reassembly, gt: dict) -> int:
    """Used joins that misplace the moving fragment by more than 5% of D (RMS)."""
    pose = {p["name"]: np.asarray(p["pose"], dtype=float) for p in gt["pieces"]}
    pts = {p["name"]: np.asarray(p["sample_points"], dtype=float) for p in gt["pieces"]}
    bad = 0
    for j in result.joins:
        na, nb = result.names[j.a], result.names[j.b]
        true = np.linalg.inv(pose[na]) @ pose[nb]
        p = pts[nb]
        d = np.linalg.norm(p @ (j.transform[:3, :3] - true[:3, :3]).T
                           + (j.transform[:3, 3] - true[:3, 3]), axis=1)
        if np.sqrt(np.mean(d**2)) > 0.05 * gt["diameter"]:
            bad += 1
    return bad


SCANS = ("clean", "density", "debris")


def scanned(points: np.ndarray, scan: str, rng: np.random.Generator) -> np.ndarray:
    """A piece's points as a ``scan`` of it (see the module docstring)."""
    if scan == "density":
        return points[rng.random(len(points)) < rng.uniform(0.4, 1.0)]
    if scan == "debris":
        lo, hi = points.min(axis=0), points.max(axis=0)
        return np.vstack([points, rng.uniform(lo, hi, (max(1, len(points) // 100), 3))])
    return points


def run_one(shape: str, pieces: int, noise: float, points: int, seed: int, jobs: int,
            scan: str = "clean") -> dict:
    v = synth.make_broken_vessel(shape=shape, pieces=pieces, noise=noise, points=points,
                                 seed=seed)
    rng = np.random.default_rng(1000 + seed)
    frags = [Fragment(name=n, file=f"{n}.ply", points=scanned(p, scan, rng))
             for n, p in v.pieces]
    t0 = time.perf_counter()
    res = pipeline.reassemble(frags, params=pipeline.Params(jobs=jobs))
    dt = time.perf_counter() - t0
    sc = metrics.score_assembly(v.ground_truth, res.transforms_dict(), source="benchmark")
    rot = sc.rotation_error_deg[np.isfinite(sc.rotation_error_deg)]
    tr = sc.translation_error[np.isfinite(sc.translation_error)]
    return dict(part_accuracy=sc.part_accuracy, placed=int(res.placed.sum()),
                rot_med=float(np.median(rot)) if len(rot) else float("nan"),
                rot_rmse=float(np.sqrt(np.mean(rot**2))) if len(rot) else float("nan"),
                tr_med=float(np.median(tr)) if len(tr) else float("nan"),
                tr_rmse=float(np.sqrt(np.mean(tr**2))) if len(tr) else float("nan"),
                joins=len(res.joins), false=false_joins(res, v.ground_truth),
                misplaced=int(sc.misplaced.sum()), time=dt)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks reassemble")
    ap.add_argument("--shapes", nargs="+", default=list(synth.SHAPES))
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.0005, 0.001, 0.002])
    ap.add_argument("--pieces", nargs="+", type=int, default=[6, 12, 24])
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--first-seed", type=int, default=0,
                    help="seeds are first-seed .. first-seed + seeds - 1 (to split a run)")
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--jobs", type=int, default=0)
    ap.add_argument("--scan", choices=SCANS, default="clean")
    a = ap.parse_args(argv)
    rows, per = [], []
    for shape in a.shapes:
        for pieces in a.pieces:
            for noise in a.noise:
                runs = [run_one(shape, pieces, noise, a.points, s, a.jobs, a.scan)
                        for s in range(a.first_seed, a.first_seed + a.seeds)]
                per += runs
                m = {k: float(np.nanmean([r[k] for r in runs])) for k in runs[0]}
                rows.append([shape, pieces, noise, a.seeds, m["part_accuracy"],
                             f"{m['placed']:.1f}", m["rot_med"], m["rot_rmse"], m["tr_med"],
                             m["tr_rmse"], f"{m['joins']:.1f}",
                             int(sum(r["false"] for r in runs)),
                             int(sum(r["misplaced"] for r in runs)), m["time"]])
                print(rows[-1], flush=True)
    header = ["shape", "pieces", "noise (x D)", "seeds", "part acc", "placed",
              "rot med (deg)", "rot RMSE", "trans med", "trans RMSE", "joins", "false joins",
              "misplaced", "time (s)"]
    overall = float(np.mean([r["part_accuracy"] for r in per]))
    title = "Reassembly accuracy (synthetic vessels)"
    if a.scan != "clean":
        title += f", pieces scanned with {a.scan} (--scan {a.scan})"
    record(title, markdown_table(header, rows),
           notes=f"Mean part accuracy over all {len(per)} runs: {overall:.3f}; false joins "
                 f"in total: {sum(r['false'] for r in per)}; misplaced fragments in total: "
                 f"{sum(r['misplaced'] for r in per)}. Means over seeds "
                 f"{a.first_seed}..{a.first_seed + a.seeds - 1}; "
                 f"{a.points} points per vessel; errors over placed fragments.")
