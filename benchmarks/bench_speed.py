"""Reassembly speed (issue 6): a 12-piece, 100,000-point vessel, jobs 1 vs all cores.

``python -m benchmarks speed [--shape S] [--pieces N] [--points P] [--noise F] [--seed K]``

Prints the wall time of every pipeline stage, the total, and the part accuracy (so that a
faster run that is wrong shows up), for ``--jobs 1`` and ``--jobs 0`` (all cores), and checks
that both give the same poses.
"""

from __future__ import annotations

import argparse
import time

import numpy as np

from benchmarks._record import markdown_table, record
from refit3d import metrics, pipeline, synth
from refit3d.io import Fragment


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks speed")
    ap.add_argument("--shape", default="vase")
    ap.add_argument("--pieces", type=int, default=12)
    ap.add_argument("--points", type=int, default=100_000)
    ap.add_argument("--noise", type=float, default=0.0005)
    ap.add_argument("--seed", type=int, default=0)
    a = ap.parse_args(argv)
    v = synth.make_broken_vessel(shape=a.shape, pieces=a.pieces, noise=a.noise, points=a.points,
                                 seed=a.seed)
    frags = [Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces]
    rows, poses = [], []
    for jobs in (1, 0):
        t0 = time.perf_counter()
        res = pipeline.reassemble(frags, params=pipeline.Params(jobs=jobs))
        total = time.perf_counter() - t0
        sc = metrics.score_assembly(v.ground_truth, res.transforms_dict(), source="benchmark")
        poses.append(res.poses)
        rows.append([jobs or "all", *[res.timings.get(k, float("nan")) for k in
                                      ("boundary, contour, curve", "match, align, verify",
                                       "assemble")], total, sc.part_accuracy])
    same = bool(np.allclose(poses[0], poses[1], atol=1e-9))
    header = ["jobs", "boundary+contour+curve (s)", "match+align+verify (s)", "assemble (s)",
              "total (s)", "part acc"]
    record(f"Reassembly speed ({a.shape}, {a.pieces} pieces, {a.points} points)",
           markdown_table(header, rows),
           notes=f"noise {a.noise} x D, seed {a.seed}; same poses with 1 and all jobs: {same}.")
