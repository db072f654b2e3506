"""Benchmark of the broken-vessel generator: time and piece statistics per shape.

``python -m benchmarks synth [--points 30000] [--pieces 6] [--seeds 3]``
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

from benchmarks._record import markdown_table, record
from refit3d import pipeline, synth
from refit3d.io import Fragment


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks synth")
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--pieces", type=int, default=6)
    ap.add_argument("--seeds", type=int, default=3)
    a = ap.parse_args(argv)
    load0 = os.getloadavg()[0]
    rows = []
    for shape in synth.SHAPES:
        times, cpu, smallest, bfrac, seams, degree, diam, outline = ([] for _ in range(8))
        for seed in range(a.seeds):
            t0, c0 = time.perf_counter(), time.process_time()
            v = synth.make_broken_vessel(shape=shape, pieces=a.pieces, points=a.points,
                                         seed=seed)
            times.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
            gt = v.ground_truth
            n = np.array([p["n_points"] for p in gt["pieces"]])
            smallest.append(n.min() / n.mean())
            bfrac.append(sum(len(p["boundary_indices"]) for p in gt["pieces"]) / n.sum())
            seams.append(np.mean([s for *_, s in gt["adjacency"]]) / gt["h"])
            degree.append(2 * len(gt["adjacency"]) / a.pieces)
            diam.append(gt["diameter"])
            # the outline in spacings that coarse_scan_warning judges (not timed)
            outline.append(np.median([
                pipeline.fragment_features(Fragment(n, n, p), pipeline.Params()).outline_h
                for n, p in v.pieces]))
        rows.append([shape, float(np.median(times)), float(np.max(times)),
                     float(np.median(cpu)),
                     float(np.mean(diam)), float(np.min(smallest)), float(np.mean(bfrac)),
                     float(np.mean(seams)), float(np.mean(degree)), float(np.mean(outline))])
    body = markdown_table(
        ["shape", "median wall (s)", "max wall (s)", "median CPU (s)", "diameter",
         "min piece / mean", "boundary fraction", "mean seam / h", "mean degree",
         "median outline / h"], rows)
    record(f"synth: make_broken_vessel, {a.points} points, {a.pieces} pieces, "
           f"{a.seeds} seeds per shape", body,
           notes="Time of one `make_broken_vessel` call (sampling, fracture, ground truth); "
                 "CPU = process time of all threads. "
                 "Boundary fraction: true boundary points (fracture border + rim) / all "
                 "points. Mean degree: adjacent pieces per piece. Median outline / h: the "
                 "longest fitted contour of each piece in its spacings (FragmentFeatures."
                 "outline_h; the coarse-scan warning fires under 120), mean over seeds. "
                 "Load average (1 min) at "
                 f"start / end: {load0:.1f} / {os.getloadavg()[0]:.1f} (other jobs share the "
                 "machine).")
