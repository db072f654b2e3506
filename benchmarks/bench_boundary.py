"""Boundary stage benchmark: method sweep, real range scans, refit3d against Open3D.

``python -m benchmarks boundary [--quick] [--no-open3d] [--no-sweep]``

1. Sweep: methods x k x sigma over every synthetic shape at noise 0, 0.05 %, 0.1 % and
   0.2 % of the diameter (6 pieces, 30 000 points, seed 1); F1 of the boundary points
   against the generator's ground truth with tolerance h (:func:`refit3d.metrics.boundary_prf`),
   averaged over the pieces of every shape.
2. The defaults on the two Stanford bunny range scans (true boundary from the scanner grid,
   see ``../shared/data/bunny/README.md``).
3. refit3d's defaults against Open3D's ``compute_boundary_points`` (normals estimated by
   Open3D with the same neighbourhood) on clouds of 10^5 and 10^6 points: time, F1, ratio.
"""

from __future__ import annotations

import argparse
import os
import time
from pathlib import Path

import numpy as np

from benchmarks._record import markdown_table, record

__all__ = ["BUNNY_DIR", "load_range_scan", "main", "synthetic_cases"]

BUNNY_DIR = Path(os.environ.get("REFIT3D_BUNNY", Path(__file__).resolve().parents[2]
                                / "shared" / "data" / "bunny"))
if not BUNNY_DIR.is_dir():
    BUNNY_DIR = Path("/work/shared/data/bunny")

NOISES = (0.0, 0.0005, 0.001, 0.002)


def load_range_scan(path: str | os.PathLike) -> tuple[np.ndarray, np.ndarray]:
    """Points and true boundary indices of a Cyberware range scan with a ``range_grid``.

    A vertex is a boundary point when one of its four grid neighbours is an empty pixel or
    a vertex farther than 4 times the median grid edge length (the folder's README).

    Returns
    -------
    points : (N, 3) float64
    true_indices : (B,) int64, ascending
    """
    import plyfile

    ply = plyfile.PlyData.read(str(path))
    v = ply["vertex"]
    pts = np.column_stack([v["x"], v["y"], v["z"]]).astype(np.float64)
    info = dict(line.split()[:2] for line in ply.obj_info if len(line.split()) >= 2)
    ncol, nrow = int(info["num_cols"]), int(info["num_rows"])
    grid = np.array([e[0] if len(e) else -1 for e in ply["range_grid"].data["vertex_indices"]],
                    dtype=np.int64).reshape(nrow, ncol)
    g = np.pad(grid, 1, constant_values=-1)
    centre = g[1:-1, 1:-1]
    steps = [(0, 1), (1, 0), (0, -1), (-1, 0)]

    def shifted(dr: int, dc: int) -> np.ndarray:
        return g[1 + dr: nrow + 1 + dr, 1 + dc: ncol + 1 + dc]

    lengths = []
    for dr, dc in steps[:2]:
        b = shifted(dr, dc)
        both = (centre >= 0) & (b >= 0)
        lengths.append(np.linalg.norm(pts[centre[both]] - pts[b[both]], axis=1))
    med = float(np.median(np.concatenate(lengths)))
    bnd = np.zeros(len(pts), dtype=bool)
    for dr, dc in steps:
        b = shifted(dr, dc)
        have = centre >= 0
        bnd[centre[have & (b < 0)]] = True
        both = have & (b >= 0)
        far = np.linalg.norm(pts[centre[both]] - pts[b[both]], axis=1) > 4.0 * med
        bnd[centre[both][far]] = True
    return pts, np.flatnonzero(bnd).astype(np.int64)


def synthetic_cases(*, shapes=None, noises=NOISES, points: int = 30000, pieces: int = 6,
                    seed: int = 1) -> list[tuple[str, float, np.ndarray, np.ndarray, float]]:
    """``(shape, noise, piece_points, true_boundary_indices, h)`` for every piece."""
    from refit3d.synth import SHAPES, make_broken_vessel

    out = []
    for shape in shapes or SHAPES:
        for noise in noises:
            v = make_broken_vessel(shape=shape, pieces=pieces, noise=noise, points=points,
                                   seed=seed)
            gt = v.ground_truth
            for (_, pts), rec in zip(v.pieces, gt["pieces"], strict=True):
                out.append((shape, noise, pts, np.asarray(rec["boundary_indices"], np.int64),
                            float(gt["h"])))
    return out


def _f1(pred_mask: np.ndarray, true_idx: np.ndarray, pts: np.ndarray, tol: float) -> tuple:
    from refit3d.metrics import boundary_prf

    return boundary_prf(np.flatnonzero(pred_mask), true_idx, pts, tol=tol)


def sweep(cases, *, ks, radii, sigmas: dict[str, list[float]]) -> dict:
    """F1 per (method, k, radius factor, sigma) and group ("noise" value or "bunny")."""
    from refit3d import boundary
    from refit3d.neighbors import point_spacing

    res: dict = {}
    for group, pts, true_idx, tol in cases:
        h = point_spacing(pts)
        for k in ks:
            for rf in radii:
                methods = [m for m in sigmas if m != "paper" or rf == radii[0]]
                st = boundary.local_statistics(pts, k=k, radius=rf * h,
                                               strip=boundary.STRIP_FACTOR * h)
                for method in methods:
                    score = boundary.method_score(st, method, h)
                    for sig in sigmas[method]:
                        f1 = _f1(score > sig, true_idx, pts, tol)[2]
                        key = (method, k, "-" if method == "paper" else rf, sig)
                        res.setdefault(key, {}).setdefault(group, []).append(f1)
    return res


def _bunny_cases() -> list:
    files = sorted(BUNNY_DIR.glob("*.ply")) if BUNNY_DIR.is_dir() else []
    out = []
    for f in files:
        from refit3d.neighbors import point_spacing

        pts, true_idx = load_range_scan(f)
        out.append((f.stem, pts, true_idx, point_spacing(pts)))
    return out


def _run_sweep(quick: bool) -> None:
    syn = synthetic_cases(shapes=["bowl", "lobed"] if quick else None)
    cases = [(noise, pts, t, h) for _, noise, pts, t, h in syn]
    cases += [("bunny", p, t, h) for _, p, t, h in _bunny_cases()]
    ks = [30, 40] if quick else [20, 30, 40, 60]
    radii = [np.inf, 3.0] if quick else [np.inf, 2.5, 3.0, 4.0]
    grid = {
        "paper": [0.25, 0.3, 0.35, 0.4, 0.45],
        "magnitude": [0.25, 0.3, 0.35, 0.4, 0.45],
        "gap": [0.15, 0.2, 0.25, 0.3, 0.35],
        "magnitude-depth": [0.2, 0.25, 0.3, 0.35, 0.4],
        "gap-depth": [0.15, 0.2, 0.25, 0.3, 0.35],
    }
    res = sweep(cases, ks=ks, radii=radii, sigmas=grid)
    groups = [*NOISES, "bunny"]
    rows = []
    for (method, k, rf, sig), d in res.items():
        means = [float(np.mean(d[g])) if g in d else float("nan") for g in groups]
        rows.append([method, k, rf, sig, *means, min(means)])
    rows.sort(key=lambda r: -r[-1])
    best_per_method = {}
    for r in rows:
        best_per_method.setdefault(r[0], r)
    header = ["method", "k", "radius / h", "sigma", *[f"F1 noise {g}" for g in NOISES],
              "F1 bunny", "min"]
    body = "Best setting of each method (by the smallest mean F1 over the groups):\n\n"
    body += markdown_table(header, list(best_per_method.values()))
    body += "\n\nTop 15 settings overall:\n\n" + markdown_table(header, rows[:15])
    base = [r for r in rows if r[0] == "paper" and r[1] == 60 and r[3] == 0.4]
    if base:
        body += ("\n\nThe paper's test as the issue states it (k = 60, sigma = 0.4):\n\n"
                 + markdown_table(header, base))
    record("boundary: method sweep (synthetic shapes x noise, bunny)", body,
           notes="F1 = mean over pieces of boundary_prf(tol = ground-truth h); noise as a "
                 "fraction of the diameter; 5 shapes, each a 30000-point vessel in 6 pieces, "
                 "seed 1"
                 + (" (quick: bowl and lobed only)" if quick else "") + ".")


def _run_fine_sweep() -> None:
    """The default method near its optimum, with a finer sigma grid."""
    syn = synthetic_cases()
    cases = [(noise, pts, t, h) for _, noise, pts, t, h in syn]
    cases += [("bunny", p, t, h) for _, p, t, h in _bunny_cases()]
    res = sweep(cases, ks=[40, 60], radii=[3.0],
                sigmas={"gap": [0.15, 0.1625, 0.175, 0.1875, 0.2, 0.2125, 0.225]})
    groups = [*NOISES, "bunny"]
    rows = []
    for (method, k, rf, sig), d in res.items():
        means = [float(np.mean(d[g])) for g in groups]
        rows.append([method, k, rf, sig, *means, min(means)])
    header = ["method", "k", "radius / h", "sigma", *[f"F1 noise {g}" for g in NOISES],
              "F1 bunny", "min"]
    record("boundary: fine sweep of the default method", markdown_table(header, rows),
           notes="As the method sweep, gap test only, radius 3 h, finer sigma.")


def _run_defaults(quick: bool) -> None:
    from refit3d.boundary import detect_boundary
    from refit3d.contour import order_contours

    syn = synthetic_cases(shapes=["bowl", "lobed"] if quick else None)
    per: dict = {}
    for shape, noise, pts, t, h in syn:
        r = detect_boundary(pts)
        loops = order_contours(pts, r.indices, h=r.h)
        closed = bool(loops) and loops[0].closed
        for key in ((shape, noise), ("all shapes", noise)):
            per.setdefault(key, []).append([*_f1(r.mask, t, pts, h), closed])
    rows = []
    for (shape, noise), v in sorted(per.items(), key=lambda kv: (kv[0][0] == "all shapes",
                                                                 kv[0][0], kv[0][1])):
        a = np.asarray(v, dtype=float)
        rows.append([shape, noise, *a[:, :3].mean(axis=0), float(a[:, 2].min()),
                     f"{int(a[:, 3].sum())}/{len(a)}"])
    for name, pts, t, h in _bunny_cases():
        r = detect_boundary(pts)
        rows.append([name, "real scan", *_f1(r.mask, t, pts, h), float("nan"), "-"])
    record("boundary: defaults (detect_boundary())", markdown_table(
        ["shape", "noise", "precision", "recall", "F1", "worst piece F1",
         "pieces whose longest contour is closed"], rows),
        notes="Synthetic: one vessel of 30000 points in 6 pieces per shape and noise, seed 1, "
              "mean over pieces, "
              "tolerance = ground-truth h. Bunny: true boundary from the range grid, "
              "tolerance = h of the scan. Contours: refit3d.contour.order_contours defaults.")


def _open3d_run(o3d, pts: np.ndarray, radius: float, max_nn: int, angle: float):
    pc = o3d.t.geometry.PointCloud(o3d.core.Tensor(pts))
    pc.estimate_normals(max_nn=max_nn, radius=radius)
    _, mask = pc.compute_boundary_points(radius, max_nn, angle)
    return mask.numpy().astype(bool)


def _timed(fn, repeats: int) -> tuple[float, object]:
    best, out = np.inf, None
    for _ in range(repeats):
        t0 = time.perf_counter()
        out = fn()
        best = min(best, time.perf_counter() - t0)
    return best, out


def _open3d_compare(sizes: list[int], repeats: int = 3) -> None:
    from refit3d.boundary import DEFAULT_K, DEFAULT_METHOD, detect_boundary
    from refit3d.synth import make_broken_vessel

    try:
        import open3d as o3d
    except ImportError as exc:
        record("boundary: refit3d vs Open3D", f"Open3D not available: {exc}")
        return
    rows, setting = [], None
    for n in sizes:
        v = make_broken_vessel(shape="bowl", pieces=2, noise=0.0005, points=2 * n, seed=3)
        pts = v.pieces[0][1]
        t = np.asarray(v.ground_truth["pieces"][0]["boundary_indices"], np.int64)
        h = float(v.ground_truth["h"])
        if setting is None:  # Open3D's best setting, chosen on the first (smallest) cloud
            best = -1.0
            for rad_f in (1.5, 2.0, 3.0, 4.0):
                for nn in (30, 60):
                    for ang in (70.0, 90.0, 110.0):
                        f = _f1(_open3d_run(o3d, pts, rad_f * h, nn, ang), t, pts, h)[2]
                        if f > best:
                            best, setting = f, (rad_f, nn, ang)
        rad_f, nn, ang = setting
        t_o3d = t_ours = np.inf
        for _ in range(repeats):  # alternate, keep the fastest of each (shared machine)
            dt, res = _timed(lambda: detect_boundary(pts), 1)  # noqa: B023
            t_ours = min(t_ours, dt)
            dt, mask = _timed(lambda: _open3d_run(o3d, pts, rad_f * h, nn, ang), 1)  # noqa: B023
            t_o3d = min(t_o3d, dt)
        f_ours = _f1(res.mask, t, pts, h)
        f_o3d = _f1(mask, t, pts, h)
        rows.append([len(pts), f"{DEFAULT_METHOD} k={DEFAULT_K[DEFAULT_METHOD]}", t_ours,
                     *f_ours, f"radius {rad_f} h, max_nn {nn}, {ang:g} deg", t_o3d, *f_o3d,
                     t_ours / t_o3d])
    record("boundary: refit3d vs Open3D compute_boundary_points", markdown_table(
        ["points", "refit3d", "refit3d s", "P", "R", "F1", "Open3D setting", "Open3D s",
         "P", "R", "F1", "time ratio refit3d / Open3D"], rows),
        notes=f"Same cloud for both: one piece of a 2-piece bowl (noise 0.0005 D, seed 3). "
              f"Open3D {o3d.__version__} (open3d-cpu): time includes its normal estimation "
              f"(estimate_normals with the same radius / max_nn); its setting is the best F1 "
              f"over radius x max_nn x angle threshold on the smallest cloud. refit3d: "
              f"detect_boundary() defaults, time includes h and the kd-tree. Wall clock, all "
              f"cores, fastest of {repeats} alternating runs (the machine is shared).")


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks boundary")
    ap.add_argument("--quick", action="store_true", help="two shapes, fewer k")
    ap.add_argument("--no-sweep", action="store_true")
    ap.add_argument("--no-open3d", action="store_true")
    ap.add_argument("--fine", action="store_true", help="also a fine sigma sweep of gap")
    ap.add_argument("--sizes", default="100000,1000000")
    ap.add_argument("--repeats", type=int, default=3, help="alternating timed runs")
    a = ap.parse_args(argv)
    if not a.no_sweep:
        _run_sweep(a.quick)
    if a.fine:
        _run_fine_sweep()
    _run_defaults(a.quick)
    if not a.no_open3d:
        _open3d_compare([int(s) for s in a.sizes.split(",")], repeats=a.repeats)
