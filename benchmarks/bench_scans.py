"""Reassembly of real scans broken by the generator's fracture (:func:`refit3d.synth.break_scan`).

``python -m benchmarks scans [SCAN ...] [--fracture ...] [--pieces ...] [--noise ...]
[--seeds N] [--jobs J]``

The synthetic vessels are surfaces of revolution (and one lobed shape) sampled on a
jittered grid. A real range scan has its own surface, scan lines, holes and density
changes. Each scan (default: the Stanford bunny range scans of ``../shared/data/bunny``) is
broken into pieces with jagged borders (as the vessels are) or straight ones (plane
sections, as a saw cut or a clean break of a brittle sheet gives), every piece moved by
its own rigid motion, and reassembled; the table gives part accuracy, the joins used and
how many are false and the fragments misplaced (as in ``python -m benchmarks reassemble``),
and the wall time.
"""

from __future__ import annotations

import argparse
import itertools
import time
from pathlib import Path

import numpy as np

from benchmarks._record import markdown_table, record
from benchmarks.bench_boundary import BUNNY_DIR as BUNNY
from benchmarks.bench_reassemble import false_joins
from refit3d import io, metrics, pipeline, synth
from refit3d.io import Fragment


def run_one(points: np.ndarray, pieces: int, noise: float, seed: int, jobs: int,
            fracture: str) -> dict:
    v = synth.break_scan(points, pieces=pieces, noise=noise, seed=seed, fracture=fracture)
    frags = [Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces]
    t0 = time.perf_counter()
    res = pipeline.reassemble(frags, params=pipeline.Params(jobs=jobs))
    dt = time.perf_counter() - t0
    sc = metrics.score_assembly(v.ground_truth, res.transforms_dict(), source="benchmark")
    return dict(part_accuracy=sc.part_accuracy, placed=int(res.placed.sum()),
                joins=len(res.joins), false=false_joins(res, v.ground_truth),
                misplaced=int(sc.misplaced.sum()), time=dt)


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks scans")
    ap.add_argument("scans", nargs="*", type=Path,
                    default=[BUNNY / "bun000.ply", BUNNY / "bun045.ply"])
    ap.add_argument("--pieces", nargs="+", type=int, default=[3, 5, 8])
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.0005])
    ap.add_argument("--fracture", nargs="+", choices=synth.FRACTURES,
                    default=list(synth.FRACTURES))
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=0)
    a = ap.parse_args(argv)
    rows, per = [], []
    for path in a.scans:
        if not path.exists():
            print(f"{path}: not found, skipped")
            continue
        points = io.read_fragment(path).points
        for fracture, pieces, noise in itertools.product(a.fracture, a.pieces, a.noise):
            runs = [run_one(points, pieces, noise, s, a.jobs, fracture)
                    for s in range(a.seeds)]
            per += runs
            m = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
            rows.append([path.name, fracture, pieces, noise, a.seeds, m["part_accuracy"],
                         f"{m['placed']:.1f}", f"{m['joins']:.1f}",
                         int(sum(r["false"] for r in runs)),
                         int(sum(r["misplaced"] for r in runs)), m["time"]])
            print(rows[-1], flush=True)
    if not per:
        return
    header = ["scan", "fracture", "pieces", "noise (x D)", "seeds", "part acc", "placed", "joins",
              "false joins", "misplaced", "time (s)"]
    overall = float(np.mean([r["part_accuracy"] for r in per]))
    record("Reassembly of real scans broken in pieces (synth.break_scan)",
           markdown_table(header, rows),
           notes=f"Mean part accuracy over all {len(per)} runs: {overall:.3f}; false joins "
                 f"in total: {sum(r['false'] for r in per)}; misplaced fragments in total: "
                 f"{sum(r['misplaced'] for r in per)}. Means over seeds 0..{a.seeds - 1}; "
                 "noise is added to the scan's own, as a fraction of its diameter.")
