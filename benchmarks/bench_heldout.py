"""Reassembly of objects the method was never tuned on (held-out shapes, sampling, noise).

``python -m benchmarks heldout [--shapes ...] [--fracture ...] [--pieces ...] [--noise ...]
[--noise-model normal|iso] [--points N] [--seeds N] [--jobs J]``

Every default of refit3d was chosen on the generator's five vessels (:data:`refit3d.synth.SHAPES`),
sampled on a jittered grid and noised isotropically, and on the bunny range scans. This
benchmark asks how far those defaults carry to what neither has:

- **shapes**: a straight-walled cup with a filleted base (cylinder and plane, whose seams
  have constant or zero curvature), a flask of elliptic section (no axis of revolution),
  an open tube (two rims, 30 mm across), a bent sheet-metal bracket (two planes and a
  fillet: torsion zero, curvature zero away from the bend) and a shallow dome 1.3 m
  across; sizes from 95 mm to 1.8 m, so nothing may hide a length in mm;
- **sampling**: points drawn uniformly at random over the surface's area (clumps and
  gaps of a Poisson process), not the generator's jittered grid;
- **noise**: along the surface normal (as a triangulation scanner's depth error), as a
  fraction of the object's diameter, added before the break (``--noise-model iso`` adds
  the generator's isotropic noise to each piece instead);
- **fracture**: the vessels' jagged borders or straight plane sections
  (:func:`refit3d.synth.break_scan`).

Not all of it stayed held out: the twenty-eighth session designed two rules on its first
runs (the dome in 6 pieces, seeds 0-1; the cup cut by planes, seed 1; BENCHMARKS.md,
twenty-eighth session's design measurements), so those rows are no longer a fair test of
them; other seeds (``--first-seed``) are.

Two control rows take the generator's own bowl through the same noise and fracture:
``bowl (generator)`` with the generator's stratified sampling, ``bowl (random)`` with this
benchmark's; so a drop on a held-out shape can be told from a drop caused by the sampling
or the noise. The table reports what ``python -m benchmarks reassemble``
reports: part accuracy, pieces placed, joins used, false joins, misplaced fragments, time.
"""

from __future__ import annotations

import argparse
import itertools

import numpy as np
from scipy.interpolate import PchipInterpolator

from benchmarks._record import markdown_table, record
from benchmarks.bench_scans import run_one
from refit3d import synth
from refit3d.neighbors import plane_normals

_GRID = (160, 320)  # (u, v) stations of each surface's triangulation


def _revolved(profile: list[tuple[float, float]], sx: float = 1.0, sy: float = 1.0):
    """A surface ``(u, v) -> xyz`` revolving the PCHIP profile ``(r, z)`` (u along it, v
    the angle), its section scaled by ``(sx, sy)``."""
    ctrl = np.asarray(profile, dtype=np.float64)
    chord = np.r_[0.0, np.cumsum(np.linalg.norm(np.diff(ctrl, axis=0), axis=1))]
    f = PchipInterpolator(chord / chord[-1], ctrl, axis=0)

    def surf(u: np.ndarray, v: np.ndarray) -> np.ndarray:
        rz = f(u)
        r, z, t = rz[..., 0], rz[..., 1], 2.0 * np.pi * v
        return np.stack([sx * r * np.cos(t), sy * r * np.sin(t), z], axis=-1)

    return surf


def _tube(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    t = 2.0 * np.pi * v
    return np.stack([15.0 * np.cos(t), 15.0 * np.sin(t), 120.0 * u], axis=-1)


def _bracket(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """A bent sheet: a 60 mm leg, a 6 mm fillet through 90 degrees, a 40 mm leg; 50 mm wide."""
    legs, r = (60.0, 40.0), 6.0
    arc = 0.5 * np.pi * r
    s = u * (legs[0] + arc + legs[1])
    x = np.where(s < legs[0], s, 0.0)
    z = np.zeros_like(s)
    on_arc = (s >= legs[0]) & (s < legs[0] + arc)
    phi = (s - legs[0]) / r
    x = np.where(on_arc, legs[0] + r * np.sin(phi), x)
    z = np.where(on_arc, r * (1.0 - np.cos(phi)), z)
    up = s >= legs[0] + arc
    x = np.where(up, legs[0] + r, x)
    z = np.where(up, r + (s - legs[0] - arc), z)
    return np.stack([x, 50.0 * v, z], axis=-1)


def _dome(u: np.ndarray, v: np.ndarray) -> np.ndarray:
    big, half = 1500.0, np.radians(25.0)
    a, t = half * u, 2.0 * np.pi * v
    return np.stack([big * np.sin(a) * np.cos(t), big * np.sin(a) * np.sin(t),
                     big * np.cos(a)], axis=-1)


#: Held-out surfaces ``(u, v) in [0, 1]^2 -> xyz`` (mm).
SURFACES = {
    "cup": _revolved([(0, 0), (30, 0), (36, 0.8), (39.2, 4), (40, 10), (40, 90)]),
    "flask": _revolved([(0, 0), (35, 0), (44, 4), (60, 40), (52, 80), (30, 100), (15, 112),
                        (15, 140)], sx=1.0, sy=0.6),
    "tube": _tube,
    "bracket": _bracket,
    "dome": _dome,
}
HELD_OUT = tuple(SURFACES)
#: Controls: the generator's bowl with its own (stratified) sampling, and with this
#: benchmark's random sampling.
CONTROLS = ("bowl (generator)", "bowl (random)")
_BOWL = _revolved(synth._PROFILES["bowl"])


def sample_surface(surf, points: int, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
    """`points` samples uniformly at random over the area of `surf` (of its triangulation on
    a ``_GRID`` of (u, v) stations, within 0.2 % of a spacing of the surface here), and the
    unit normals of their triangles.

    Returns
    -------
    xyz, normals : ndarray of shape (points, 3), float64
    """
    nu, nv = _GRID
    u, v = np.meshgrid(np.linspace(0.0, 1.0, nu), np.linspace(0.0, 1.0, nv), indexing="ij")
    verts = surf(u, v).reshape(-1, 3)
    i = np.arange(nu - 1)[:, None] * nv + np.arange(nv - 1)[None, :]
    quads = np.stack([i, i + nv, i + nv + 1, i + 1], axis=-1).reshape(-1, 4)
    tri = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    p0, p1, p2 = verts[tri[:, 0]], verts[tri[:, 1]], verts[tri[:, 2]]
    cross = np.cross(p1 - p0, p2 - p0)
    area = 0.5 * np.linalg.norm(cross, axis=1)
    keep = area > 1e-12 * area.max()  # the degenerate triangles at a pole
    tri, p0, p1, p2, cross, area = tri[keep], p0[keep], p1[keep], p2[keep], cross[keep], area[keep]
    pick = rng.choice(len(tri), size=points, p=area / area.sum())
    a, b = rng.random(points), rng.random(points)
    flip = a + b > 1.0
    a[flip], b[flip] = 1.0 - a[flip], 1.0 - b[flip]
    xyz = p0[pick] + a[:, None] * (p1[pick] - p0[pick]) + b[:, None] * (p2[pick] - p0[pick])
    normals = cross[pick] / (2.0 * area[pick])[:, None]
    return xyz, normals


def held_out_cloud(shape: str, points: int, noise: float, model: str,
                   seed: int) -> tuple[np.ndarray, float]:
    """The object's points with `noise` (fraction of its diameter) along the normal when
    `model` is ``"normal"``; returns the points and the isotropic noise left for
    :func:`refit3d.synth.break_scan` to add (`noise` when `model` is ``"iso"``, else 0)."""
    rng = np.random.default_rng(seed)
    if shape == CONTROLS[0]:
        xyz, normals = synth.sample_vessel("bowl", points, rng=rng)[0], None
    else:
        xyz, normals = sample_surface(_BOWL if shape == CONTROLS[1] else SURFACES[shape],
                                      points, rng)
    if model == "iso" or noise == 0.0:
        return xyz, noise
    if normals is None:  # the generator's sampling: normals of the points' planes
        normals = plane_normals(xyz, xyz, 12)
    diameter = synth._diameter(xyz)  # as break_scan measures it
    return xyz + normals * rng.normal(scale=noise * diameter, size=(len(xyz), 1)), 0.0


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks heldout")
    ap.add_argument("--shapes", nargs="+", choices=(*HELD_OUT, *CONTROLS),
                    default=[*HELD_OUT, *CONTROLS])
    ap.add_argument("--fracture", nargs="+", choices=synth.FRACTURES,
                    default=list(synth.FRACTURES))
    ap.add_argument("--pieces", nargs="+", type=int, default=[6, 12])
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.001])
    ap.add_argument("--noise-model", choices=("normal", "iso"), default="normal")
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--seeds", type=int, default=2)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--jobs", type=int, default=0)
    a = ap.parse_args(argv)
    rows, per = [], []
    for shape, fracture, pieces, noise in itertools.product(a.shapes, a.fracture, a.pieces,
                                                            a.noise):
        runs = []
        for seed in range(a.first_seed, a.first_seed + a.seeds):
            pts, iso = held_out_cloud(shape, a.points, noise, a.noise_model, seed)
            runs.append(run_one(pts, pieces, iso, seed, a.jobs, fracture))
        per += runs
        m = {k: float(np.mean([r[k] for r in runs])) for k in runs[0]}
        rows.append([shape, fracture, pieces, noise, a.seeds, m["part_accuracy"],
                     f"{m['placed']:.1f}", f"{m['joins']:.1f}", int(sum(r["false"] for r in runs)),
                     int(sum(r["misplaced"] for r in runs)), m["time"]])
        print(rows[-1], flush=True)
    header = ["shape", "fracture", "pieces", f"noise (x D, {a.noise_model})", "seeds", "part acc",
              "placed", "joins", "false joins", "misplaced", "time (s)"]
    held = [r["part_accuracy"] for r in per]
    record("Reassembly of held-out objects (shapes, sampling and noise never tuned on)",
           markdown_table(header, rows),
           notes=f"{a.points} points per object, drawn uniformly at random over its area; "
                 f"mean part accuracy over all {len(per)} runs {np.mean(held):.3f}, false "
                 f"joins in total {sum(r['false'] for r in per)}, misplaced fragments in "
                 f"total {sum(r['misplaced'] for r in per)}. Means over seeds "
                 f"{a.first_seed}..{a.first_seed + a.seeds - 1}.")
