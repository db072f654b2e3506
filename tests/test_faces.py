"""Tests of one face of a closed scan of a thick sherd (refit3d.faces, `refit3d face`)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.spatial import cKDTree

from _helpers import rigid
from refit3d import faces, io
from refit3d.cli import main
from refit3d.errors import InputError

H = 1.0  # point spacing of the test shells
THICKNESS = 3.0


def _shell(r, dr, z0: float, z1: float, theta1: float, *, noise: float = 0.0,
           seed: int = 0, thickness: float = THICKNESS,
           ) -> tuple[np.ndarray, np.ndarray, np.ndarray, tuple]:
    """A thick shell of the surface of revolution ``r(z)`` (axis z) over ``[z0, z1]`` and
    angles ``[0, theta1]``, moved by a rigid motion: its closed scan, which points are on
    the outer face and which on the inner one, and the axis (point, direction) moved.

    The outer face is a jittered grid at spacing H; the inner face the same points moved
    `thickness` inwards along their exact normals; the four fracture faces are points at
    depths H, 2H, ... below the outer face's border rows."""
    rng = np.random.default_rng(seed)
    rows, zs = [], np.arange(z0, z1 + 1e-9, H)
    for z in zs:
        m = int(round(r(z) * theta1 / H))
        th = (np.arange(m + 1) + rng.uniform(-0.2, 0.2, m + 1)) * (theta1 / m)
        zz = z + rng.uniform(-0.2, 0.2, m + 1) * H
        border = (z == zs[0]) | (z == zs[-1]) | (np.arange(m + 1) == 0) | (np.arange(m + 1) == m)
        rows.append(np.column_stack([th, zz, border]))
    g = np.vstack(rows)
    th, z, border = g[:, 0], g[:, 1], g[:, 2].astype(bool)
    rad = r(z)
    outer = np.column_stack([rad * np.cos(th), rad * np.sin(th), z])
    n = np.column_stack([np.cos(th), np.sin(th), -dr(z)])
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    inner = outer - thickness * n
    depths = np.arange(1, int(round(thickness / H))) * H
    wall = outer[border][:, None, :] - depths[None, :, None] * n[border][:, None, :]
    wall = wall.reshape(-1, 3)
    pts = np.vstack([outer, inner, wall])
    pts = pts + rng.normal(scale=noise, size=pts.shape)
    T = rigid(seed, scale=50.0)
    moved = pts @ T[:3, :3].T + T[:3, 3]
    is_outer = np.zeros(len(pts), dtype=bool)
    is_outer[:len(outer)] = True
    is_inner = np.zeros(len(pts), dtype=bool)
    is_inner[len(outer):2 * len(outer)] = True
    return moved, is_outer, is_inner, (T[:3, 3], T[:3, 2])


def cylinder(*, width: float = 30.0, height: float = 25.0, **kw):
    return _shell(lambda z: np.full_like(z, 30.0), np.zeros_like, 0.0, height, width / 30.0,
                  **kw)


def neck(**kw):
    # a vase's neck: around, convex (radius 30); along the profile, concave (curvature
    # 0.1): the outer face's mean curvature is negative, the inner face's positive
    return _shell(lambda z: 30.0 + 0.05 * z**2, lambda z: 0.1 * z, -12.0, 12.0, 1.0, **kw)


def _precision_recall(got: np.ndarray, truth: np.ndarray) -> tuple[float, float]:
    mask = np.zeros(len(truth), dtype=bool)
    mask[got] = True
    tp = float((mask & truth).sum())
    return tp / max(1.0, mask.sum()), tp / truth.sum()


@pytest.mark.parametrize("make", [cylinder, neck])
def test_the_axis_of_revolution_is_found_from_points_and_normals(make):
    # exact normals of the outer face: every normal line meets the axis
    pts, is_outer, is_inner, (origin, direction) = make()
    p = pts[is_outer]
    # the inner face is the outer one moved along the normals; signs flipped at random
    n = (p - pts[is_inner]) / THICKNESS
    n *= np.random.default_rng(2).choice([-1.0, 1.0], len(n))[:, None]
    centre, d = faces.revolution_axis(p, n)
    assert abs(abs(d @ direction) - 1.0) < 1e-9
    off = np.cross(centre - origin, direction)
    assert np.linalg.norm(off) < 1e-6


def test_a_flat_patch_fixes_no_axis():
    rng = np.random.default_rng(1)
    p = np.column_stack([rng.uniform(0, 20, 500), rng.uniform(0, 20, 500), np.zeros(500)])
    assert faces.revolution_axis(p, np.tile([0.0, 0.0, 1.0], (500, 1))) is None


@pytest.mark.parametrize("make", [cylinder, neck])
@pytest.mark.parametrize("noise", [0.0, 0.1 * H])
def test_the_outer_and_inner_faces_of_a_thick_shell(make, noise):
    pts, is_outer, is_inner, _ = make(noise=noise)
    out = faces.sherd_face(pts)
    assert (out.side, out.faces, out.cue) == ("outer", 2, "axis")
    assert out.margin > 0.5 * THICKNESS / H  # the mean distances to the axis differ by ~t
    p, r = _precision_recall(out.indices, is_outer)
    assert p >= 0.99 and r >= 0.95
    inn = faces.sherd_face(pts, side="inner")
    p, r = _precision_recall(inn.indices, is_inner)
    assert inn.side == "inner" and p >= 0.99 and r >= 0.95


def test_the_neck_needs_the_axis_its_curvature_points_the_wrong_way():
    # on the neck the outer face bends less than the inner (both normals turned away from
    # the other face): the curvature alone would take the inner face for the outer one
    pts, is_outer, is_inner, _ = neck()
    labels, normals, _ = faces.split_faces(pts)
    a, b = np.flatnonzero(is_outer & (labels >= 0)), np.flatnonzero(is_inner & (labels >= 0))
    assert faces._mean_curvature(pts, normals, a, b) < faces._mean_curvature(pts, normals, b, a)


def test_the_face_does_not_depend_on_the_order_of_the_points():
    pts, is_outer, _, _ = cylinder(noise=0.05)
    perm = np.random.default_rng(4).permutation(len(pts))
    a = faces.sherd_face(pts).indices
    b = perm[faces.sherd_face(pts[perm]).indices]
    assert np.array_equal(np.sort(a), np.sort(b))


def test_an_open_sheet_is_kept_whole():
    pts, is_outer, _, _ = cylinder()
    out = faces.sherd_face(pts[is_outer])
    assert out.side == "sheet" and len(out.indices) == is_outer.sum()


def _ball(n: int = 4000, radius: float = 15.0) -> np.ndarray:
    # a Fibonacci sphere: a closed surface with no crease and no wall
    k = np.arange(n) + 0.5
    phi, z = np.pi * (1 + 5**0.5) * k, 1 - 2 * k / n
    s = np.sqrt(1 - z**2)
    return radius * np.column_stack([s * np.cos(phi), s * np.sin(phi), z])


def test_a_closed_surface_without_two_faces_is_refused():
    with pytest.raises(InputError, match="closed surface"):
        faces.sherd_face(_ball())


def test_an_unknown_side_is_refused():
    with pytest.raises(InputError, match="side"):
        faces.sherd_face(cylinder()[0], side="top")


def test_refit3d_face_writes_one_face_per_sherd(tmp_path, capsys):
    src = tmp_path / "scans"
    src.mkdir()
    truth = {}
    for name, make in (("a", cylinder), ("b", neck)):
        pts, is_outer, _, _ = make()
        io.write_ply(src / f"{name}.ply", pts)
        truth[name] = pts[is_outer]
    assert main(["face", str(src), "-o", str(tmp_path / "faces"), "--json", "--quiet"]) == 0
    rows = json.loads(capsys.readouterr().out)["fragments"]
    assert [r["face"] for r in rows] == ["outer (axis)", "outer (axis)"]
    for name, outer in truth.items():
        got = io.read_fragment(tmp_path / "faces" / f"{name}.ply").points
        # every outer point is kept, and nothing off the outer face
        assert np.mean(cKDTree(got).query(outer)[0] < 1e-9) >= 0.95
        assert np.max(cKDTree(outer).query(got)[0]) < 0.5 * THICKNESS
    assert sorted(p.name for p in src.iterdir()) == ["a.ply", "b.ply"]  # input untouched


def test_refit3d_face_names_the_file_it_cannot_split(tmp_path, capsys):
    np.save(tmp_path / "ball.npy", _ball())
    assert main(["face", str(tmp_path / "ball.npy"), "-o", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert "ball.npy" in err and "closed surface" in err and "Traceback" not in err
    assert main(["face", str(tmp_path / "missing.ply"), "-o", str(tmp_path / "out")]) == 2


def test_an_exact_cylinder_fixes_its_axis():
    # normals exactly perpendicular to the axis span a plane: the complex's pitch is free
    th = np.linspace(0.0, 1.0, 40)
    z = np.linspace(0.0, 20.0, 30)
    tt, zz = np.meshgrid(th, z)
    p = np.column_stack([30 * np.cos(tt.ravel()), 30 * np.sin(tt.ravel()), zz.ravel()])
    n = np.column_stack([np.cos(tt.ravel()), np.sin(tt.ravel()), np.zeros(tt.size)])
    centre, d = faces.revolution_axis(p, n)
    assert abs(abs(d[2]) - 1.0) < 1e-9 and np.linalg.norm(centre[:2]) < 1e-6


def test_the_mean_curvature_of_a_spherical_shell():
    # outer face radius 20, inner 17, each with normals turned away from the other
    rng = np.random.default_rng(0)
    u = rng.normal(size=(3000, 3))
    u = u[u[:, 2] > 0.8]
    u /= np.linalg.norm(u, axis=1, keepdims=True)
    pts = np.vstack([20.0 * u, 17.0 * u])
    a, b = np.arange(len(u)), np.arange(len(u), 2 * len(u))
    nrm = np.vstack([u, u])
    assert faces._mean_curvature(pts, nrm, a, b) == pytest.approx(1 / 20.0, rel=0.02)
    assert faces._mean_curvature(pts, nrm, b, a) == pytest.approx(-1 / 17.0, rel=0.02)


@pytest.mark.parametrize("width, thickness", [(20.0, 8.0), (24.0, 10.0)])
def test_the_fracture_faces_of_a_small_sherd_stay_out(width, thickness):
    # its opposite fracture faces see each other across it; they join neither side (a
    # sherd only about 10 h across, whose crease bands hold half its points, is refused)
    pts, is_outer, _, _ = cylinder(width=width, height=width, thickness=thickness)
    p, r = _precision_recall(faces.sherd_face(pts).indices, is_outer)
    assert p >= 0.97 and r >= 0.9


def test_a_thick_wall_far_beyond_the_point_spacing():
    pts, is_outer, _, _ = cylinder(width=60.0, height=40.0, thickness=22.0)
    p, r = _precision_recall(faces.sherd_face(pts).indices, is_outer)
    assert p >= 0.99 and r >= 0.95


def test_refit3d_face_keeps_going_past_a_bad_file_and_says_which(tmp_path, capsys):
    src = tmp_path / "scans"
    src.mkdir()
    pts, _, is_inner, _ = cylinder()
    io.write_ply(src / "good.ply", pts)
    np.save(src / "ball.npy", _ball())
    out = tmp_path / "faces"
    assert main(["face", str(src), "-o", str(out), "--side", "inner", "--json"]) == 2
    got = capsys.readouterr()
    report = json.loads(got.out)
    assert [f["file"] for f in report["failed"]] == ["ball.npy"]
    assert [r["face"] for r in report["fragments"]] == ["inner (axis)"]
    assert "ball.npy" in got.err
    kept = io.read_fragment(out / "good.ply").points
    assert np.max(cKDTree(pts[is_inner]).query(kept)[0]) < 0.5 * THICKNESS
    (tmp_path / "a_file").write_text("x")
    assert main(["face", str(src / "good.ply"), "-o", str(tmp_path / "a_file")]) == 2
    assert "not a folder" in capsys.readouterr().err
