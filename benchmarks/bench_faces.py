"""One face of closed scans of thick sherds (``refit3d face``), and their reassembly.

``python -m benchmarks faces [--shapes ...] [--noise ...] [--thickness ...] [--pieces N]
[--seeds N] [--no-reassemble]``

A scanner turned round a thick sherd gives a closed surface: outer face, inner face and the
fracture faces between them (:func:`refit3d.synth.thick_sherds`: each generated piece
thickened inwards by ``thickness`` spacings h). Per setting, over the pieces: how many of
them gave two faces, how many of those had the right face taken for the outer one
(``right side``), the precision and recall of the outer face's points against the truth
(means, and the worst piece), the cue that told the sides apart, and the time per piece.
Then the outer faces are reassembled (``refit3d reassemble``'s pipeline) and scored
against the ground truth, beside the thin vessel itself (the same seed) as the baseline.
"""

from __future__ import annotations

import argparse
import itertools
import time

import numpy as np

from benchmarks._record import markdown_table, record
from benchmarks.bench_reassemble import false_joins
from refit3d import faces, metrics, pipeline, synth
from refit3d.errors import InputError
from refit3d.io import Fragment


def _reassembled(pieces: list, gt: dict) -> tuple[float, int]:
    """Part accuracy and false joins of `pieces` reassembled; a piece of `gt` missing
    from them (its face refused) counts as unplaced."""
    frags = [Fragment(name=n, file=f"{n}.ply", points=p) for n, p in pieces]
    res = pipeline.reassemble(frags, params=pipeline.Params(jobs=1))
    out = res.transforms_dict()
    have = {f["name"] for f in out["fragments"]}
    out["fragments"] += [{"name": g["name"], "transform": np.eye(4).tolist(), "placed": False,
                          "component": -1 - k} for k, g in enumerate(gt["pieces"])
                         if g["name"] not in have]
    sc = metrics.score_assembly(gt, out, source="benchmark")
    return float(sc.part_accuracy), false_joins(res, gt)


def run_one(shape: str, noise: float, thickness: float, pieces: int, seed: int,
            reassemble: bool) -> dict:
    v = synth.make_broken_vessel(shape=shape, pieces=pieces, noise=noise, seed=seed)
    tv = synth.thick_sherds(v, thickness * v.ground_truth["h"], seed=seed)
    prec, rec, right, cues, two, secs, kept = [], [], 0, [], 0, [], []
    for (name, pts), g in zip(tv.pieces, tv.ground_truth["pieces"], strict=True):
        truth = np.zeros(len(pts), dtype=bool)
        truth[g["outer_indices"]] = True
        t0 = time.perf_counter()
        try:
            f = faces.sherd_face(pts)
        except InputError:
            secs.append(time.perf_counter() - t0)
            continue
        secs.append(time.perf_counter() - t0)
        got = np.zeros(len(pts), dtype=bool)
        got[f.indices] = True
        if f.faces == 2:
            two += 1
            cues.append(f.cue)
            tp = float((got & truth).sum())
            right += int(tp > 0.5 * got.sum())
        prec.append(float((got & truth).sum()) / max(1, got.sum()))
        rec.append(float((got & truth).sum()) / truth.sum())
        kept.append((name, pts[f.indices]))
    out = dict(two=two, right=right, prec=prec, rec=rec, cues=cues, time=float(np.mean(secs)),
               n=len(tv.pieces))
    if reassemble:
        # a piece whose face was refused is left out, as a user would have to
        acc, false = _reassembled(kept, tv.ground_truth) if len(kept) > 1 else (0.0, 0)
        base, _ = _reassembled(v.pieces, v.ground_truth)
        out.update(acc=acc, false=false, base=base)
    return out


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks faces")
    ap.add_argument("--shapes", nargs="+", default=list(synth.SHAPES))
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.0005, 0.001, 0.002])
    ap.add_argument("--thickness", nargs="+", type=float, default=[3.0],
                    help="wall thickness in point spacings h")
    ap.add_argument("--pieces", type=int, default=6)
    ap.add_argument("--seeds", type=int, default=1)
    ap.add_argument("--no-reassemble", action="store_true")
    a = ap.parse_args(argv)
    rows, accs, bases, falses = [], [], [], 0
    for shape, noise, thick in itertools.product(a.shapes, a.noise, a.thickness):
        runs = [run_one(shape, noise, thick, a.pieces, s, not a.no_reassemble)
                for s in range(a.seeds)]
        n = sum(r["n"] for r in runs)
        two = sum(r["two"] for r in runs)
        prec = [p for r in runs for p in r["prec"]]
        rec = [x for r in runs for x in r["rec"]]
        cues = [c for r in runs for c in r["cues"]]
        row = [shape, noise, thick, f"{two}/{n}", f"{sum(r['right'] for r in runs)}/{two}",
               float(np.mean(prec)) if prec else 0.0, float(np.min(prec)) if prec else 0.0,
               float(np.mean(rec)) if rec else 0.0, float(np.min(rec)) if rec else 0.0,
               f"{cues.count('axis')}/{len(cues)}", float(np.mean([r["time"] for r in runs]))]
        if not a.no_reassemble:
            acc = float(np.mean([r["acc"] for r in runs]))
            base = float(np.mean([r["base"] for r in runs]))
            falses += sum(r["false"] for r in runs)
            accs.append(acc)
            bases.append(base)
            row += [acc, sum(r["false"] for r in runs), base]
        rows.append(row)
        print(row, flush=True)
    header = ["shape", "noise (x D)", "thickness (h)", "two faces", "right side",
              "precision", "worst", "recall", "worst", "axis cue", "s / piece"]
    if not a.no_reassemble:
        header += ["part acc (faces)", "false joins", "part acc (thin vessel)"]
    notes = (f"{a.pieces} pieces of 30,000-point vessels, seeds 0..{a.seeds - 1}; precision and "
             "recall of the outer face's points over the pieces that gave a face (means and "
             "the worst piece); 'right side': the outer face taken for the outer one.")
    if accs:
        notes += (f" Mean part accuracy of the reassembled outer faces {np.mean(accs):.3f} "
                  f"({falses} false joins), of the thin vessels {np.mean(bases):.3f}.")
    record("One face of closed scans of thick sherds (refit3d face)",
           markdown_table(header, rows), notes=notes)
