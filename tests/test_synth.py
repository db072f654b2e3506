"""Tests of the synthetic broken-vessel generator (refit3d.synth)."""

from __future__ import annotations

import json

import numpy as np
import pytest
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components
from scipy.spatial import cKDTree

from refit3d import io, synth
from refit3d.cli import main
from refit3d.errors import InputError
from refit3d.neighbors import knn, point_spacing

N = 6000  # points per test vessel: small, fast


@pytest.fixture(scope="module", params=synth.SHAPES)
def vessel(request):
    return synth.make_broken_vessel(shape=request.param, pieces=6, points=N, seed=3)


def _to_object(gt_piece: dict, pts: np.ndarray) -> np.ndarray:
    pose = np.asarray(gt_piece["pose"])
    return pts @ pose[:3, :3].T + pose[:3, 3]


def _connected(points: np.ndarray, k: int = 8) -> bool:
    _, idx = knn(points, k)
    n = len(points)
    g = coo_matrix((np.ones(idx.size), (np.repeat(np.arange(n), idx.shape[1]), idx.ravel())),
                   shape=(n, n))
    return connected_components(g, directed=False)[0] == 1


# ---------------------------------------------------------------------------- structure


def test_counts_sizes_and_names(vessel):
    gt = vessel.ground_truth
    n = [len(p) for _, p in vessel.pieces]
    assert sum(n) == N == gt["points"]
    assert [p["n_points"] for p in gt["pieces"]] == n
    assert min(n) >= 0.3 * N / 6
    assert [name for name, _ in vessel.pieces] == [f"piece_{k:02d}" for k in range(6)]
    assert 100.0 <= gt["diameter"] <= 250.0
    json.dumps(gt)  # JSON-ready


def test_pieces_are_connected(vessel):
    for rec, (_, pts) in zip(vessel.ground_truth["pieces"], vessel.pieces, strict=True):
        assert _connected(_to_object(rec, pts)), rec["name"]


def test_poses_invert_the_applied_motion(vessel):
    for rec in vessel.ground_truth["pieces"]:
        r, t, pose = (np.asarray(rec[k]) for k in ("rotation", "translation", "pose"))
        np.testing.assert_allclose(r @ r.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(r) == pytest.approx(1.0)
        m = np.eye(4)
        m[:3, :3], m[:3, 3] = r, t
        np.testing.assert_allclose(pose @ m, np.eye(4), atol=1e-9)


def test_poses_reproduce_the_object_noise_free(vessel):
    gt = vessel.ground_truth
    back = np.concatenate([_to_object(r, p) for r, (_, p) in zip(gt["pieces"], vessel.pieces,
                                                                   strict=True)])
    d, idx = cKDTree(vessel.object_points).query(back)
    assert d.max() < 1e-9
    assert len(np.unique(idx)) == len(back)  # a bijection: every object point exactly once


def test_points_lie_on_the_potters_profile():
    for shape in ("bowl", "jar", "vase", "plate", "lobed"):
        pts, _ = synth.sample_vessel(shape, 4000, rng=1)
        r, z = synth._profile_curve(shape, 20000)
        rho = np.hypot(pts[:, 0], pts[:, 1])
        if shape == "lobed":  # undo the angular modulation of the radius
            theta = np.arctan2(pts[:, 1], pts[:, 0])
            zmax = synth._PROFILES["lobed"][-1][1]
            rho = rho / (1.0 + synth._LOBE_AMP * np.cos(
                synth._LOBES * (theta - synth._LOBE_TWIST * pts[:, 2] / zmax)))
        d, _ = cKDTree(np.c_[r, z]).query(np.c_[rho, pts[:, 2]])
        assert d.max() < 0.1, shape  # mm; grid chordal error + profile sampling


def test_samples_are_uniform_over_area():
    # bowl: the fraction of points below height z equals the area fraction below z
    pts, area = synth.sample_vessel("bowl", 20000, rng=4)
    verts, faces = synth._mesh("bowl", 600, 720)
    tri = verts[faces]
    a = synth._triangle_areas(tri)
    assert a.sum() == pytest.approx(area, rel=2e-3)
    zc = tri[:, :, 2].mean(axis=1)
    for z in (5.0, 20.0, 40.0, 60.0):
        assert np.mean(pts[:, 2] < z) == pytest.approx(a[zc < z].sum() / a.sum(), abs=0.01)
    # angular uniformity
    hist = np.histogram(np.arctan2(pts[:, 1], pts[:, 0]), bins=8)[0]
    assert hist.min() > 0.9 * hist.mean()


def test_lobed_is_not_a_surface_of_revolution():
    pts, _ = synth.sample_vessel("lobed", 8000, rng=0)
    band = np.abs(pts[:, 2] - 60.0) < 3.0
    rho = np.hypot(pts[band, 0], pts[band, 1])
    assert rho.max() / rho.min() > 1.15
    pts, _ = synth.sample_vessel("jar", 8000, rng=0)
    band = np.abs(pts[:, 2] - 60.0) < 3.0
    rho = np.hypot(pts[band, 0], pts[band, 1])
    assert rho.max() / rho.min() < 1.02


def test_plate_is_nearly_flat():
    pts, _ = synth.sample_vessel("plate", 4000, rng=0)
    ext = np.ptp(pts, axis=0)
    assert ext[2] < 0.05 * min(ext[0], ext[1])


# ---------------------------------------------------------------------------- boundary


def test_boundary_indices_refer_to_the_shuffled_order(vessel):
    """Recompute the band by brute force in the object frame, via the file order."""
    gt = vessel.ground_truth
    h = gt["h"]
    back = [_to_object(r, p) for r, (_, p) in zip(gt["pieces"], vessel.pieces, strict=True)]
    rim = synth._rim_curve(gt["shape"])
    for k, rec in enumerate(gt["pieces"]):
        others = np.concatenate([b for j, b in enumerate(back) if j != k])
        d_other = cKDTree(others).query(back[k])[0]
        d_rim = cKDTree(rim).query(back[k])[0]
        b = synth.BOUNDARY_BAND * h
        want = np.flatnonzero((d_other <= 2 * b * (1 + 1e-9)) | (d_rim <= b * (1 + 1e-9)))
        got = np.asarray(rec["boundary_indices"])
        # allow the few points that sit exactly at the threshold (round-off)
        assert len(np.setxor1d(want, got)) <= 2, rec["name"]
        assert np.all(np.diff(got) > 0)
        # seam indices: the fracture part of the band, split by the piece faced
        seams = rec["seam_indices"]
        fracture = np.flatnonzero(d_other <= 2 * b * (1 + 1e-9))
        joined = np.sort(np.concatenate([np.asarray(v, dtype=np.int64) for v in seams.values()]))
        assert len(np.setxor1d(joined, fracture)) <= 2 and len(np.unique(joined)) == len(joined)
        for other, ids in seams.items():
            j = int(other[-2:])
            assert j != k
            d_j = cKDTree(back[j]).query(back[k][ids])[0]
            np.testing.assert_array_less(d_j, 2 * b * (1 + 1e-9))
        rim_idx = np.asarray(rec["rim_indices"], dtype=np.int64)
        assert np.isin(rim_idx, got).all()
        np.testing.assert_array_less(d_rim[rim_idx], b * (1 + 1e-9))


def test_rim_points_are_on_the_top_edge():
    v = synth.make_broken_vessel(shape="jar", pieces=5, points=N, seed=1)
    ztop = synth._PROFILES["jar"][-1][1]
    n_rim = 0
    for rec, (_, pts) in zip(v.ground_truth["pieces"], v.pieces, strict=True):
        q = _to_object(rec, pts)[rec["rim_indices"]]
        n_rim += len(q)
        if len(q):
            assert np.all(q[:, 2] > ztop - 2.0)
    # the rim circle (~290 mm) at about one point per spacing
    assert n_rim > 0.5 * 2 * np.pi * 46 / v.ground_truth["h"]


def test_adjacency_symmetric_connected_and_touching(vessel):
    gt = vessel.ground_truth
    h = gt["h"]
    pairs = [(i, j) for i, j, _ in gt["adjacency"]]
    assert all(i < j for i, j in pairs) and len(set(pairs)) == len(pairs)
    assert all(s > 0 for *_, s in gt["adjacency"])
    n = len(gt["pieces"])
    a = np.zeros((n, n), dtype=bool)
    for i, j in pairs:
        a[i, j] = a[j, i] = True
    assert connected_components(a.astype(int), directed=False)[0] == 1
    bnd = [_to_object(r, p)[r["boundary_indices"]]
           for r, (_, p) in zip(gt["pieces"], vessel.pieces, strict=True)]
    for i in range(n):
        for j in range(n):
            if i == j:
                continue
            d, _ = cKDTree(bnd[j]).query(bnd[i])
            if a[i, j]:  # a seam is long: many boundary points of i face j
                assert np.count_nonzero(d < h) >= 5
            else:  # at most a corner contact
                assert np.count_nonzero(d < h) <= 8


def test_fracture_is_not_a_straight_cut():
    """On the (nearly flat) plate, seams deviate from their best-fit straight line."""
    v = synth.make_broken_vessel(shape="plate", pieces=6, points=20000, seed=2)
    p, lab, h = v.object_points, v.labels, v.ground_truth["h"]
    ratios = []
    for i, j, _ in v.ground_truth["adjacency"]:
        a, b = p[lab == i], p[lab == j]
        d, k = cKDTree(b).query(a, distance_upper_bound=h)
        m = np.isfinite(d)
        mid = (a[m] + b[k[m]])[:, :2] / 2
        x = mid - mid.mean(axis=0)
        _, _, vt = np.linalg.svd(x, full_matrices=False)
        ratios.append(np.abs(x @ vt[1]).max() / np.ptp(x @ vt[0]))
    # a straight cut (or a Voronoi edge on a flat plate) would give ~ h / length ~ 0.02
    assert np.median(ratios) > 0.05


def test_noise_level():
    v = synth.make_broken_vessel(shape="bowl", pieces=3, points=N, seed=5, noise=0.004)
    v0 = synth.make_broken_vessel(shape="bowl", pieces=3, points=N, seed=5, noise=0.0)
    d = v.ground_truth["diameter"]
    res = np.concatenate([_to_object(r, p) - _to_object(r, p0) for r, (_, p), (_, p0)
                          in zip(v.ground_truth["pieces"], v.pieces, v0.pieces, strict=True)])
    assert np.std(res) == pytest.approx(0.004 * d, rel=0.05)


# ---------------------------------------------------------------------------- determinism, I/O


def _files(folder):
    return {p.name: p.read_bytes() for p in sorted(folder.iterdir())}


@pytest.mark.parametrize("fmt", ["ply", "npy", "xyz"])
def test_same_seed_byte_identical(tmp_path, fmt):
    kw = dict(shape="vase", pieces=4, noise=0.001, points=3000, seed=11, fmt=fmt)
    s1 = synth.write_broken_vessel(tmp_path / "a", **kw)
    s2 = synth.write_broken_vessel(tmp_path / "b", **kw)
    assert s1.replace("/a/", "/b/").startswith(s2.split("->")[0])
    fa, fb = _files(tmp_path / "a"), _files(tmp_path / "b")
    assert sorted(fa) == ["ground_truth.json"] + [f"piece_{k:02d}.{fmt}" for k in range(4)]
    assert fa == fb
    # a different seed changes the output
    synth.write_broken_vessel(tmp_path / "c", **{**kw, "seed": 12})
    assert _files(tmp_path / "c")["piece_00." + fmt] != fa["piece_00." + fmt]
    # the files read back to the generator's points, in order
    v = synth.make_broken_vessel(shape="vase", pieces=4, noise=0.001, points=3000, seed=11)
    gt = json.loads(fa["ground_truth.json"])
    for rec, (_, pts) in zip(gt["pieces"], v.pieces, strict=True):
        frag = io.read_fragment(tmp_path / "a" / rec["file"])
        np.testing.assert_array_equal(frag.points, pts)
        np.testing.assert_array_equal(np.asarray(rec["sample_points"]), pts[:200])


def test_cli_synth(tmp_path, capsys):
    assert main(["synth", str(tmp_path / "o"), "--shape", "plate", "--pieces", "3",
                 "--points", "2000", "--seed", "1", "--format", "npy"]) == 0
    assert "plate: 3 piece(s), 2000 points" in capsys.readouterr().out
    assert len(io.read_folder(tmp_path / "o")) == 3


def test_refuses_folder_with_other_fragments(tmp_path, capsys):
    (tmp_path / "scan.ply").write_bytes(b"")
    with pytest.raises(InputError, match=r"already holds other fragment files \(scan.ply\)"):
        synth.write_broken_vessel(tmp_path, pieces=2, points=2000)
    assert main(["synth", str(tmp_path), "--points", "2000"]) == 2
    assert "scan.ply" in capsys.readouterr().err


@pytest.mark.parametrize(("kw", "msg"), [
    ({"shape": "teapot"}, r"shape: unknown shape 'teapot' \(expected one of bowl, jar"),
    ({"pieces": 0}, r"pieces: expected an integer from 1 to 20"),
    ({"pieces": 21}, r"pieces: expected an integer from 1 to 20"),
    ({"points": 10}, r"points: expected an integer >= 1000, got 10"),
    ({"noise": -0.1}, r"noise: expected a fraction of the diameter in \[0, 0.05\]"),
    ({"noise": float("nan")}, r"noise: expected a fraction"),
])
def test_bad_arguments(kw, msg):
    with pytest.raises(InputError, match=msg):
        synth.make_broken_vessel(**{"points": 6000, **kw})


def test_sample_vessel_bad_arguments():
    with pytest.raises(InputError, match="shape: unknown shape 'cup'"):
        synth.sample_vessel("cup", 100)
    with pytest.raises(InputError, match="points: expected a positive integer, got 0"):
        synth.sample_vessel("bowl", 0)


def test_bad_format(tmp_path):
    with pytest.raises(InputError, match="fmt: unknown format 'obj'"):
        synth.write_broken_vessel(tmp_path, points=2000, fmt="obj")


def test_single_piece_has_only_the_rim_as_boundary():
    v = synth.make_broken_vessel(shape="bowl", pieces=1, points=3000, seed=0)
    rec = v.ground_truth["pieces"][0]
    assert rec["boundary_indices"] == rec["rim_indices"] and rec["rim_indices"]
    assert v.ground_truth["adjacency"] == []


def test_random_rotation_is_uniform():
    rs = np.stack([synth.random_rotation(np.random.default_rng(i)) for i in range(2000)])
    np.testing.assert_allclose(rs @ rs.transpose(0, 2, 1), np.broadcast_to(np.eye(3), rs.shape),
                               atol=1e-12)
    # Haar measure: E[R] = 0 and the angle has density (1 - cos a) / pi, mean pi/2 + 2/pi
    assert np.abs(rs.mean(axis=0)).max() < 0.05
    ang = np.arccos(np.clip((np.trace(rs, axis1=1, axis2=2) - 1) / 2, -1, 1))
    assert ang.mean() == pytest.approx(np.pi / 2 + 2 / np.pi, abs=0.03)


def test_pieces_enclose_nothing(vessel):
    """No piece encloses an island of the surface."""
    p, lab, h = vessel.object_points, vessel.labels, vessel.ground_truth["h"]
    _, nbr = knn(p, synth._GRAPH_K)
    rim = cKDTree(synth._rim_curve(vessel.ground_truth["shape"])).query(p)[0] <= 1.5 * h
    assert synth._count_holes(lab, nbr, 6, rim) == 0


def test_count_holes_detects_an_annulus():
    p, _ = synth.sample_vessel("plate", 4000, rng=0)
    h = point_spacing(p)
    _, nbr = knn(p, synth._GRAPH_K)
    rim = cKDTree(synth._rim_curve("plate")).query(p)[0] <= 1.5 * h
    rho, theta = np.hypot(p[:, 0], p[:, 1]), np.arctan2(p[:, 1], p[:, 0])
    rings = np.digitize(rho, [40.0, 60.0])  # centre disc, annulus, outer ring
    assert synth._count_holes(rings, nbr, 3, rim) == 2  # both rings enclose the centre
    wedges = (theta > 0).astype(np.int64)
    assert synth._count_holes(wedges, nbr, 2, rim) == 0
    # a vase's neck broken off whole (a ring with the rim) is a natural sherd
    p, _ = synth.sample_vessel("vase", 4000, rng=0)
    h = point_spacing(p)
    _, nbr = knn(p, synth._GRAPH_K)
    rim = cKDTree(synth._rim_curve("vase")).query(p)[0] <= 1.5 * h
    neck = np.digitize(p[:, 2], [150.0, 190.0])  # body, neck ring, lip ring
    assert synth._count_holes(neck, nbr, 3, rim) == 0


def test_seam_length_of_a_straight_cut():
    """A plate cut along x = 0: one seam as long as the plate's width there (2 x 112 mm)."""
    p, area = synth.sample_vessel("plate", 20000, rng=0)
    h = point_spacing(p)
    lab = (p[:, 0] > 0).astype(np.int64)
    adj = synth._adjacency(lab, synth._distance_to_labels(p, lab, 2, 4 * h), 2, h,
                           area / len(p))
    assert len(adj) == 1 and adj[0][:2] == [0, 1]
    # the rim rises to z = 8.6 at r = 112: the seam's true length is a bit above 224 mm
    assert adj[0][2] == pytest.approx(226.2, rel=0.04)


def _sheet_scan(seed=0):
    """An open, curved sheet sampled on a jittered grid (a range scan's stand-in), with a
    small patch apart from it (scan debris that is not part of the object)."""
    rng = np.random.default_rng(seed)
    g = np.arange(0.0, 60.0, 1.0)
    x, y = (a.ravel() for a in np.meshgrid(g, g))
    x, y = x + rng.uniform(-0.2, 0.2, x.size), y + rng.uniform(-0.2, 0.2, y.size)
    sheet = np.column_stack([x, y, 5 * np.sin(x / 9) * np.cos(y / 13)])
    patch = np.column_stack([rng.uniform(0, 5, 40), rng.uniform(0, 5, 40), np.full(40, 30.0)])
    return np.vstack([sheet, patch])


def test_break_scan_cuts_the_scan_into_moved_pieces_of_its_own_points():
    scan = _sheet_scan()
    before = scan.copy()
    v = synth.break_scan(scan, pieces=5, seed=2)
    np.testing.assert_array_equal(scan, before)  # input not modified
    gt = v.ground_truth
    assert gt["shape"] == "scan" and len(v.pieces) == len(gt["pieces"]) == 5
    # the patch apart from the sheet is left out; the pieces cover the sheet exactly once
    assert len(v.object_points) == 3600 and gt["points"] == 3600
    back = np.concatenate([_to_object(r, p) for r, (_, p) in zip(gt["pieces"], v.pieces,
                                                                   strict=True)])
    d, idx = cKDTree(scan[:3600]).query(back)
    assert d.max() < 1e-9 and len(np.unique(idx)) == 3600
    # every piece is moved away from where it was, and touches another one
    for (_, p), rec in zip(v.pieces, gt["pieces"], strict=True):
        assert np.linalg.norm(p.mean(axis=0) - _to_object(rec, p).mean(axis=0)) > 1.0
    touching = {i for a, b, _ in gt["adjacency"] for i in (a, b)}
    assert touching == set(range(5))
    same = synth.break_scan(scan, pieces=5, seed=2)
    for (_, p), (_, q) in zip(v.pieces, same.pieces, strict=True):
        np.testing.assert_array_equal(p, q)


def test_break_scan_bad_input():
    with pytest.raises(InputError, match="pieces"):
        synth.break_scan(_sheet_scan(), pieces=1)
    with pytest.raises(InputError, match="pieces"):
        synth.break_scan(_sheet_scan(), pieces=13)  # 3600 points: at most 12
    with pytest.raises(InputError):
        synth.break_scan(np.full((2000, 3), np.nan), pieces=3)


def test_cli_synth_from_a_scan(tmp_path, capsys):
    np.save(tmp_path / "scan.npy", _sheet_scan())
    out = tmp_path / "o"
    assert main(["synth", str(out), "--from", str(tmp_path / "scan.npy"), "--pieces", "3",
                 "--quiet"]) == 0
    assert "scan.npy broken: 3 piece(s), 3600 points" in capsys.readouterr().out
    assert len(io.read_folder(out)) == 3
    assert json.loads((out / "ground_truth.json").read_text())["shape"] == "scan"
    assert main(["synth", str(tmp_path / "p"), "--from", str(tmp_path / "none.ply")]) == 2
    assert "none.ply" in capsys.readouterr().err


def _border_plane_rms(v) -> list[float]:
    """RMS distance of the border points of each adjacent pair from their best plane."""
    obj, labels = v.object_points, v.labels
    tree = cKDTree(obj)
    out = []
    for a, b, _ in v.ground_truth["adjacency"]:
        pa = obj[labels == a]
        _, idx = tree.query(pa, k=6)
        border = pa[(labels[idx] == b).any(axis=1)]
        out.append(np.linalg.svd(border - border.mean(axis=0), compute_uv=False)[2]
                   / np.sqrt(len(border)))
    return out


def test_break_scan_straight_cuts_are_plane_sections():
    # grid spacing 1: a plane section's border points lie within about a spacing of it
    straight = _border_plane_rms(synth.break_scan(_sheet_scan(), pieces=4, seed=1,
                                                  fracture="straight"))
    jagged = _border_plane_rms(synth.break_scan(_sheet_scan(), pieces=4, seed=1))
    assert max(straight) < 0.7
    assert max(jagged) > 1.0
    with pytest.raises(InputError, match="fracture"):
        synth.break_scan(_sheet_scan(), pieces=4, fracture="shattered")


def test_break_scan_of_a_flat_sheet_and_bad_arguments(tmp_path, capsys):
    flat = _sheet_scan()[:3600] * [1.0, 1.0, 0.0]  # planar: no 3-D convex hull
    assert len(synth.break_scan(flat, pieces=3).pieces) == 3
    with pytest.raises(InputError, match="seed"):
        synth.break_scan(flat, pieces=3, seed=-1)
    np.save(tmp_path / "scan.npy", _sheet_scan())
    # straight cuts need a scan; the scan may not sit in the output folder
    assert main(["synth", str(tmp_path / "o"), "--fracture", "straight"]) == 2
    assert "--from" in capsys.readouterr().err
    assert main(["synth", str(tmp_path), "--from", str(tmp_path / "scan.npy")]) == 2
    assert "output folder" in capsys.readouterr().err
    assert main(["synth", str(tmp_path / "p"), "--from", str(tmp_path / "scan.npy"),
                 "--pieces", "20"]) == 2
    assert "scan.npy" in capsys.readouterr().err


def test_thick_sherds_close_each_piece_with_an_inner_face_and_walls():
    v = synth.make_broken_vessel(shape="bowl", pieces=4, points=N, seed=2)
    t = 3.0 * v.ground_truth["h"]
    tv = synth.thick_sherds(v, t, seed=1)
    assert tv.ground_truth["thickness"] == t
    outward = synth._outward_normals(v.object_points)
    for (name, thin), (name2, pts), g in zip(v.pieces, tv.pieces, tv.ground_truth["pieces"],
                                             strict=True):
        assert name == name2 and g["n_points"] == len(pts)
        outer = np.asarray(g["outer_indices"])
        # the outer face is the piece's own points, in a new order
        assert np.array_equal(np.sort(pts[outer], axis=0), np.sort(thin, axis=0))
        assert set(g["boundary_indices"]) <= set(outer.tolist())
        rest = np.setdiff1d(np.arange(len(pts)), outer)
        depth = cKDTree(thin).query(pts[rest])[0]
        # inner points lie the thickness below the outer face (to the curvature), the
        # walls' between the faces
        assert np.percentile(depth, 90) == pytest.approx(t, rel=0.05)
        assert depth.min() > 0.2 * t and depth.max() < 1.1 * t
        # every one inwards, on the inside of the outer face (signed, object frame)
        ob = _to_object(g, pts[rest])
        k = cKDTree(v.object_points).query(ob)[1]
        assert np.all(np.einsum("ij,ij->i", ob - v.object_points[k], outward[k]) < 0)
    with pytest.raises(InputError, match="thickness"):
        synth.thick_sherds(v, 0.0)


@pytest.mark.parametrize("shape", synth.SHAPES)
def test_outward_normals_point_out_of_every_shape(shape):
    # every shape stands on its base: the base's normals point down, the wall's away from
    # the axis (the plate's flat well too, where a point on the axis gives no direction)
    v = synth.make_broken_vessel(shape=shape, pieces=1, points=N, seed=0)
    o, n = v.object_points, synth._outward_normals(v.object_points)
    r = np.linalg.norm(o[:, :2], axis=1)
    assert np.all(n[r < 0.2 * r.max(), 2] < 0)
    wall = r > 0.5 * r.max()
    assert np.all(np.einsum("ij,ij->i", n[wall, :2], o[wall, :2] / r[wall, None]) > -0.05)
