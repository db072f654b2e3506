"""The command line: a thin layer, each subcommand calls one library function.

Exit status: 0 success, 2 bad input (the message names the file and the problem), 1 a bug.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

from refit3d.errors import InputError

__all__ = ["main"]


def _add_common(p: argparse.ArgumentParser) -> None:
    p.add_argument("--quiet", action="store_true", help="no progress bars")
    p.add_argument("--verbose", action="store_true", help="log timings per stage")


def _parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(
        prog="refit3d",
        description="Reassemble broken objects from 3-D scans of their fragments.",
    )
    ap.add_argument("--version", action="version", version=_version())
    sub = ap.add_subparsers(dest="command", required=True, metavar="COMMAND")

    p = sub.add_parser("reassemble", help="reassemble every fragment file of a folder")
    p.add_argument("in_dir", metavar="IN_DIR")
    p.add_argument("-o", "--out", required=True, metavar="OUT_DIR")
    p.add_argument("--jobs", type=int, default=0, help="worker processes (0: all cores)")
    p.add_argument("--k", type=int, default=None, help="neighbours of the boundary test")
    p.add_argument("--sigma", type=float, default=None, help="boundary threshold")
    p.add_argument("--ground-truth", default=None, metavar="JSON",
                   help="score the result against a ground_truth.json")
    _add_common(p)

    p = sub.add_parser("demo", help="break a synthetic vessel, reassemble it, score it")
    p.add_argument("--shape", default="vase", help="bowl, jar, vase, lobed or plate")
    p.add_argument("--pieces", type=int, default=6)
    p.add_argument("--noise", type=float, default=0.0005)
    p.add_argument("--points", type=int, default=30000)
    p.add_argument("--seed", type=int, default=1)
    p.add_argument("--jobs", type=int, default=0)
    p.add_argument("-o", "--out", default="refit3d-demo", metavar="DIR")
    _add_common(p)

    p = sub.add_parser("face", help="keep one face of each closed (watertight) sherd scan")
    p.add_argument("input", metavar="IN", help="a fragment file or a folder of them")
    p.add_argument("-o", "--out", required=True, metavar="OUT_DIR")
    p.add_argument("--side", choices=("outer", "inner"), default="outer")
    p.add_argument("--json", action="store_true")
    _add_common(p)

    p = sub.add_parser("boundary", help="boundary points and contour loops of one fragment")
    p.add_argument("file", metavar="FILE")
    p.add_argument("--json", action="store_true")
    p.add_argument("-o", "--out", default=None, metavar="OUT.ply",
                   help="write the boundary points coloured by contour")
    p.add_argument("--k", type=int, default=None)
    p.add_argument("--sigma", type=float, default=None)
    _add_common(p)

    p = sub.add_parser("curve", help="curvature and torsion along an ordered polyline")
    p.add_argument("file", metavar="POINTS_FILE")
    p.add_argument("--json", action="store_true")
    p.add_argument("--open", action="store_true", help="the polyline is not closed")
    _add_common(p)

    p = sub.add_parser("match", help="candidate joins between two fragments")
    p.add_argument("file_a", metavar="FILE_A")
    p.add_argument("file_b", metavar="FILE_B")
    p.add_argument("--json", action="store_true")
    p.add_argument("--top", type=int, default=10, help="joins to list")
    _add_common(p)

    p = sub.add_parser("synth", help="write a synthetic broken vessel with ground truth")
    p.add_argument("out_dir", metavar="OUT_DIR")
    p.add_argument("--shape", default="bowl")
    p.add_argument("--pieces", type=int, default=6)
    p.add_argument("--noise", type=float, default=0.0)
    p.add_argument("--points", type=int, default=30000)
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--format", default="ply", choices=["ply", "xyz", "npy"])
    p.add_argument("--from", dest="scan", metavar="SCAN",
                   help="break this scan (one open sheet of surface, such as a range scan) "
                        "instead of a generated vessel; --shape and --points are not used")
    p.add_argument("--fracture", default="jagged", choices=["jagged", "straight"],
                   help="with --from: jagged borders, or straight ones (plane cuts)")
    _add_common(p)

    p = sub.add_parser("score", help="score a transforms.json against a ground_truth.json")
    p.add_argument("ground_truth", metavar="GROUND_TRUTH")
    p.add_argument("transforms", metavar="TRANSFORMS")
    p.add_argument("--json", action="store_true")
    _add_common(p)
    return ap


def _version() -> str:
    from refit3d import __version__

    return f"refit3d {__version__}"


def _read_json(path: str) -> dict:
    p = Path(path)
    if not p.exists():
        raise InputError(f"{p}: no such file")
    try:
        obj = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise InputError(f"{p}: not valid JSON ({exc})") from None
    if not isinstance(obj, dict):
        raise InputError(f"{p}: expected a JSON object at the top level")
    return obj


def _dump(obj: object) -> None:
    json.dump(obj, sys.stdout, indent=1)
    sys.stdout.write("\n")


# ---------------------------------------------------------------------------- commands


def _cmd_boundary(a: argparse.Namespace) -> int:
    from refit3d import io, pipeline

    frag = io.read_fragment(a.file)
    surface, kept = pipeline.surface_fragment(frag)
    br, loops = pipeline.fragment_contours(surface, pipeline.Params(k=a.k, sigma=a.sigma))
    bidx = np.flatnonzero(br.mask)
    if not len(bidx):
        why = f" ({br.reason})" if br.reason else ""
        raise InputError(f"{a.file}: no boundary points found (a closed surface?){why}")
    if a.out:
        pts, cols = pipeline.boundary_cloud(surface, bidx, loops)
        io.write_ply(a.out, pts, colors=cols)
    out = {  # indices into the file's points
        "n_points": int(len(frag.points)),
        "outliers": int(len(frag.points) - len(kept)),
        "boundary_indices": [int(i) for i in kept[bidx]],
        "loops": [[int(i) for i in kept[c.indices]] for c in loops],
        "closed": [bool(c.closed) for c in loops],
        "h": float(br.h),
    }
    if a.json:
        _dump(out)
    else:
        print(f"{frag.file}: {out['n_points']} points ({out['outliers']} off the surface), "
              f"h = {br.h:.4g}, "
              f"{len(out['boundary_indices'])} boundary points, {len(out['loops'])} loop(s)")
        for i, c in enumerate(loops):
            print(f"  loop {i}: {len(c.indices)} points, {'closed' if c.closed else 'open'}")
    return 0


#: Below this margin (h) the sides of a sherd are hard to tell apart (refit3d.faces).
_FACE_MARGIN_WARN = 0.5


def _cmd_face(a: argparse.Namespace) -> int:
    from refit3d import io, pipeline
    from refit3d.progress import progress

    src, out_dir = Path(a.input).resolve(), Path(a.out).resolve()
    if out_dir == src or (src.is_file() and out_dir == src.parent):
        raise InputError(f"{a.out}: the output folder must not hold the input files")
    if out_dir.exists() and not out_dir.is_dir():
        raise InputError(f"{a.out}: exists and is not a folder")
    frags = io.read_folder(src) if src.is_dir() else [io.read_fragment(src)]
    out_dir.mkdir(parents=True, exist_ok=True)
    rows, failed = [], []
    for frag in progress(frags, desc="faces"):
        try:
            face, how, margin = pipeline.fragment_face(frag, side=a.side)
        except InputError as exc:
            failed.append({"file": frag.file, "error": str(exc)})
            continue
        io.write_ply(out_dir / f"{frag.name}.ply", face.points)
        rows.append({"file": frag.file, "out": f"{frag.name}.ply", "face": how,
                     "n_points": int(len(frag.points)), "n_face": int(len(face.points)),
                     "margin": round(margin, 3)})
        if how != "sheet" and margin < _FACE_MARGIN_WARN:
            print(f"refit3d face: warning: {frag.file}: the sides are hard to tell apart "
                  f"(margin {margin:.2f} h < {_FACE_MARGIN_WARN}): check its face, or "
                  "choose with --side", file=sys.stderr)
        if not a.json:
            kept = ("one open sheet already, kept whole" if how == "sheet" else
                    f"{how} face, margin {margin:.2f} h")
            print(f"{frag.file}: {kept}: {len(face.points)} of {len(frag.points)} points")
    if a.json:
        _dump({"side": a.side, "fragments": rows, "failed": failed})
    if failed:
        raise InputError("; ".join(f["error"] for f in failed))
    if not a.json:
        print(f"{len(rows)} face(s) in {out_dir}")
    return 0


def _cmd_curve(a: argparse.Namespace) -> int:
    from refit3d import curve, io

    pts = io.read_polyline(a.file)
    c = curve.fit_curve(pts, closed=not a.open)
    out = {"length": float(c.length), "s": c.s.tolist(), "kappa": c.kappa.tolist(),
           "tau": c.tau.tolist()}
    if a.json:
        _dump(out)
    else:
        print(f"{a.file}: {len(pts)} points, {'open' if a.open else 'closed'}, "
              f"length {c.length:.6g}, {len(c.s)} stations (step {c.step:.4g})")
        print(f"{'s':>12} {'kappa':>12} {'tau':>12}")
        stride = max(1, len(c.s) // 20)
        for s, k, t in zip(c.s[::stride], c.kappa[::stride], c.tau[::stride], strict=True):
            print(f"{s:12.5g} {k:12.5g} {t:12.5g}")
    return 0


def _cmd_match(a: argparse.Namespace) -> int:
    from refit3d import io, pipeline

    fa, fb = io.read_fragment(a.file_a), io.read_fragment(a.file_b)
    joins = pipeline.match_pair(fa, fb, pipeline.Params())[: a.top]
    out = {"a": fa.name, "b": fb.name, "joins": [j.to_dict() for j in joins]}
    if a.json:
        _dump(out)
    else:
        print(f"{fa.file} x {fb.file}: {len(joins)} candidate join(s)")
        print(f"{'#':>3} {'score':>8} {'LCS':>5} {'xi':>6} {'rms':>10} {'verdict':<10} reason")
        for i, j in enumerate(joins):
            print(f"{i:3d} {j.score:8.4f} {j.lcs_length:5d} {j.similarity:6.3f} {j.rms:10.4g} "
                  f"{'accepted' if j.accepted else 'rejected':<10} {j.reason}")
    return 0


def _cmd_synth(a: argparse.Namespace) -> int:
    from refit3d import synth

    summary = synth.write_broken_vessel(
        a.out_dir, shape=a.shape, pieces=a.pieces, noise=a.noise, points=a.points,
        seed=a.seed, fmt=a.format, scan=a.scan, fracture=a.fracture,
    )
    print(summary)
    return 0


def _cmd_score(a: argparse.Namespace) -> int:
    from refit3d import metrics

    gt, tr = _read_json(a.ground_truth), _read_json(a.transforms)
    sc = metrics.score_assembly(gt, tr, source=a.transforms)
    if a.json:
        _dump(sc.to_dict())
    else:
        print(sc.summary())
    return 0


def _warn(a: argparse.Namespace, result) -> None:
    """The reassembly's warnings on stderr, with or without --quiet (which silences progress
    only); they are also in transforms.json and at the top of the report."""
    for w in result.warnings:
        print(f"refit3d {a.command}: warning: {w}.", file=sys.stderr)


def _cmd_reassemble(a: argparse.Namespace) -> int:
    from refit3d import io, metrics, pipeline, report

    in_dir, out_dir = Path(a.in_dir).resolve(), Path(a.out).resolve()
    if out_dir == in_dir:
        raise InputError(f"{a.out}: the output folder must not be the input folder")
    frags = io.read_folder(in_dir, min_fragments=2)
    params = pipeline.Params(k=a.k, sigma=a.sigma, jobs=a.jobs)
    t0 = time.perf_counter()
    result = pipeline.reassemble(frags, params=params, verbose=a.verbose)
    score = None
    if a.ground_truth:
        gt = _read_json(a.ground_truth)
        score = metrics.score_assembly(gt, result.transforms_dict(), source=a.ground_truth)
    report.write_outputs(out_dir, frags, result, score=score)
    _warn(a, result)
    placed = int(result.placed.sum())
    print(f"{len(frags)} fragments, {placed} placed in {result.n_components} component(s), "
          f"{len(result.joins)} join(s), {time.perf_counter() - t0:.1f} s")
    if score is not None:
        print(score.summary())
    print(f"outputs in {out_dir}: transforms.json, assembled.ply, report.html")
    return 0


def _cmd_demo(a: argparse.Namespace) -> int:
    import tempfile

    from refit3d import io, metrics, pipeline, report, synth

    out_dir = Path(a.out).resolve()
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory(prefix="refit3d-demo-") as tmp:
        synth.write_broken_vessel(tmp, shape=a.shape, pieces=a.pieces, noise=a.noise,
                                  points=a.points, seed=a.seed)
        gt = _read_json(str(Path(tmp) / "ground_truth.json"))
        frags = io.read_folder(tmp, min_fragments=2)
    result = pipeline.reassemble(frags, params=pipeline.Params(jobs=a.jobs),
                                 verbose=a.verbose)
    score = metrics.score_assembly(gt, result.transforms_dict(), source="demo")
    report.write_outputs(out_dir, frags, result, score=score, ground_truth=gt)
    _warn(a, result)
    dt = time.perf_counter() - t0
    print(f"refit3d demo: a {a.shape} broken into {len(frags)} pieces, "
          f"noise {a.noise:g} x diameter")
    print(f"{'pieces':>8} {'placed':>8} {'part acc':>9} {'rot err (deg)':>14} {'time (s)':>9}")
    print(f"{len(frags):8d} {int(result.placed.sum()):8d} {score.part_accuracy:9.3f} "
          f"{score.median_rotation_error:14.3f} {dt:9.1f}")
    print(f"report: {out_dir / 'report.html'}")
    return 0


_COMMANDS = {
    "reassemble": _cmd_reassemble,
    "demo": _cmd_demo,
    "boundary": _cmd_boundary,
    "face": _cmd_face,
    "curve": _cmd_curve,
    "match": _cmd_match,
    "synth": _cmd_synth,
    "score": _cmd_score,
}


def main(argv: list[str] | None = None) -> int:
    """Run the command line; returns the exit status (0 ok, 2 bad input, 1 a bug)."""
    ap = _parser()
    try:
        a = ap.parse_args(argv)
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2)
        return int(exc.code or 0)
    from refit3d.progress import set_quiet

    set_quiet(a.quiet)
    try:
        return _COMMANDS[a.command](a)
    except InputError as exc:
        print(f"refit3d {a.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("refit3d: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        return 0


if __name__ == "__main__":
    sys.exit(main())
