"""End-to-end tests of refit3d.pipeline and the reassemble / demo / match commands."""

from __future__ import annotations

import hashlib
import json
from dataclasses import replace
from pathlib import Path
from types import SimpleNamespace

import numpy as np
import pytest

from _helpers import debris, make_join
from refit3d import cli, io, joins, neighbors, pipeline, report, synth
from refit3d.errors import InputError
from refit3d.io import Fragment
from refit3d.joins import Join


@pytest.fixture(scope="module")
def vessel():
    return synth.make_broken_vessel(shape="bowl", pieces=4, noise=0.0005, points=12000, seed=3)


def _fragments(v, *, rng=None, order=None):
    rng = np.random.default_rng(rng) if rng is not None else None
    out = []
    for name, pts in v.pieces:
        p = pts[rng.permutation(len(pts))] if rng is not None else pts
        out.append(Fragment(name=name, file=f"{name}.ply", points=p))
    return [out[i] for i in order] if order is not None else out


def _relative_poses(res: pipeline.Reassembly) -> dict:
    """Pose of every placed fragment relative to every other of its component."""
    rel = {}
    for i, ni in enumerate(res.names):
        for j, nj in enumerate(res.names):
            if res.placed[i] and res.placed[j] and res.component[i] == res.component[j]:
                rel[(ni, nj)] = np.linalg.inv(res.poses[i]) @ res.poses[j]
    return rel


@pytest.fixture(scope="module")
def result(vessel):
    return pipeline.reassemble(_fragments(vessel), params=pipeline.Params(jobs=1))


def test_result_has_one_pose_per_fragment(result, vessel):
    n = len(vessel.pieces)
    assert result.poses.shape == (n, 4, 4)
    for T, placed in zip(result.poses, result.placed, strict=True):
        R = T[:3, :3]
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=1e-9)
        assert np.linalg.det(R) > 0
        if not placed:
            np.testing.assert_array_equal(T, np.eye(4))
    d = result.transforms_dict()
    assert [f["name"] for f in d["fragments"]] == [n for n, _ in vessel.pieces]
    assert all(set(f) >= {"name", "file", "transform", "placed", "component"}
               for f in d["fragments"])
    json.dumps(d)  # JSON-ready


def test_every_join_is_verified_and_explained(result):
    for j in result.joins:
        assert j.accepted and j.reason.startswith("accepted")
        assert 0.0 <= j.similarity <= 1.0 and j.lcs_length <= min(j.m, j.n)
    for j in result.rejected:
        assert j.reason


def test_point_order_and_file_order_do_not_change_the_result(result, vessel):
    n = len(vessel.pieces)
    other = pipeline.reassemble(_fragments(vessel, rng=7, order=list(range(n))[::-1]),
                                params=pipeline.Params(jobs=1))
    a, b = _relative_poses(result), _relative_poses(other)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-6 * 200)


def test_jobs_do_not_change_the_result(result, vessel):
    other = pipeline.reassemble(_fragments(vessel), params=pipeline.Params(jobs=2))
    np.testing.assert_array_equal(other.placed, result.placed)
    np.testing.assert_allclose(other.poses, result.poses, atol=1e-9)


def _between_moved(T: np.ndarray, a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """Motion `T` (b into a) between the frames of a and b moved by `a` and `b`."""
    A, B = np.eye(4), np.eye(4)
    A[:3, 3], B[:3, 3] = a, -b
    return A @ T @ B


@pytest.mark.parametrize("unit, offset", [(1e-3, 0.0), (25.4, 0.0), (1.0, 2000.0)])
def test_the_unit_and_the_origin_of_the_scans_do_not_change_the_result(result, vessel, unit,
                                                                       offset):
    # millimetres read as metres or as inches; scans in scanner coordinates, each piece
    # some 12 diameters off the origin
    rng = np.random.default_rng(5)
    shift = offset * rng.normal(size=(len(vessel.pieces), 3))
    frags = [replace(f, points=f.points * unit + d) for f, d in zip(_fragments(vessel), shift,
                                                                  strict=True)]
    other = pipeline.reassemble(frags, params=pipeline.Params(jobs=1))
    assert [(j.a, j.b) for j in other.joins] == [(j.a, j.b) for j in result.joins]
    np.testing.assert_allclose([j.score for j in other.joins],
                               [j.score for j in result.joins], rtol=1e-5)
    size = 200 * unit  # about the vessel's diameter
    for j, k in zip(result.joins, other.joins, strict=True):  # in the fragments' own frames
        T = _between_moved(np.diag([unit, unit, unit, 1.0]) @ j.transform
                   @ np.diag([1 / unit] * 3 + [1.0]), shift[j.a], shift[j.b])
        np.testing.assert_allclose(k.transform[:3, :3], T[:3, :3], atol=1e-4)
        np.testing.assert_allclose(k.transform[:3, 3], T[:3, 3], atol=1e-4 * size)
    for fa, fb, d in zip(result.features, other.features, shift, strict=True):
        np.testing.assert_allclose(fb.curves[0].points, unit * fa.curves[0].points + d,
                                   atol=1e-6 * size)
        sa, sb = fa.curves[0].spline, fb.curves[0].spline  # parameter ~ arc length
        np.testing.assert_allclose(sb(np.linspace(*sb.domain, 7)),
                                   unit * sa(np.linspace(*sa.domain, 7)) + d, atol=1e-6 * size)
    for j in other.joins:  # the poses and the joins agree, in the fragments' own frames
        T = np.linalg.inv(other.poses[j.a]) @ other.poses[j.b]
        p = frags[j.b].points
        gap = p @ (T[:3, :3] - j.transform[:3, :3]).T + T[:3, 3] - j.transform[:3, 3]
        assert np.sqrt(np.mean(np.sum(gap**2, axis=1))) < 0.02 * size
    for c in set(other.component[other.placed]):  # each component's largest piece stays put
        members = [i for i in np.flatnonzero(other.component == c) if other.placed[i]]
        big = max(members, key=lambda i: len(frags[i].points))
        np.testing.assert_allclose(other.poses[big], np.eye(4), atol=1e-12)
    a, b = _relative_poses(result), _relative_poses(other)
    assert a.keys() == b.keys() and len(a) > len(frags)
    idx = {n: i for i, n in enumerate(result.names)}
    for (ni, nj), T in a.items():
        S = _between_moved(np.diag([unit, unit, unit, 1.0]) @ T @ np.diag([1 / unit] * 3 + [1.0]),
                   shift[idx[ni]], shift[idx[nj]])
        np.testing.assert_allclose(b[(ni, nj)][:3, :3], S[:3, :3], atol=1e-4)
        np.testing.assert_allclose(b[(ni, nj)][:3, 3], S[:3, 3], atol=1e-4 * size)


def test_stray_scan_points_do_not_change_the_result(result, vessel, tmp_path):
    frags, strays = [], []
    for f in _fragments(vessel):
        h = neighbors.point_spacing(f.points)
        junk = debris(f.points, len(f.points) // 50, clearance=10 * h, seed=len(f.points))
        frags.append(replace(f, points=np.vstack([f.points, junk])))
        strays.append(len(junk))
    other = pipeline.reassemble(frags, params=pipeline.Params(jobs=1))
    assert other.params["outliers"] == strays
    report.write_outputs(tmp_path, frags, other)  # the report lists them per fragment
    html = (tmp_path / "report.html").read_text()
    for f, n in zip(frags, strays, strict=True):
        assert f"<td>{len(f.points)}</td><td>{n}</td>" in html
    assert len(io.read_fragment(tmp_path / "assembled.ply").points) == sum(
        len(f.points) for f in frags)  # every point as read, strays included
    a, b = _relative_poses(result), _relative_poses(other)
    assert a.keys() == b.keys()
    for k in a:
        np.testing.assert_allclose(a[k], b[k], atol=1e-9)


def test_a_closed_surface_has_no_boundary():
    # a scan-like even sampling of a sphere (Fibonacci lattice)
    n = 4000
    i = np.arange(n) + 0.5
    z, phi = 1 - 2 * i / n, np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    sphere = 50 * np.column_stack([r * np.cos(phi), r * np.sin(phi), z])
    frags = [Fragment("ball", "ball.ply", sphere), Fragment("ball2", "ball2.ply", sphere + 1)]
    with pytest.raises(InputError, match=r"ball\.ply.*no boundary"):
        pipeline.reassemble(frags, params=pipeline.Params(jobs=1))


def test_one_fragment_is_not_enough(vessel):
    with pytest.raises(InputError, match="at least two fragments"):
        pipeline.reassemble(_fragments(vessel)[:1])


# ---------------------------------------------------------------------------- command line


def _tree_digest(folder: Path) -> dict:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(folder.iterdir())}


def test_a_fragment_with_nan_is_bad_input_naming_its_file(vessel):
    frags = _fragments(vessel)
    pts = frags[1].points.copy()
    pts[7, 2] = np.nan
    frags[1] = replace(frags[1], points=pts)
    with pytest.raises(InputError, match=rf"{frags[1].file}: .*NaN"):
        pipeline.reassemble(frags, params=pipeline.Params(jobs=1))


def test_cli_reassemble_writes_outputs_and_leaves_input_alone(tmp_path, capsys):
    src = tmp_path / "in"
    synth.write_broken_vessel(src, shape="bowl", pieces=3, noise=0.0, points=9000, seed=5)
    before = _tree_digest(src)
    out = tmp_path / "out"
    rc = cli.main(["reassemble", str(src), "-o", str(out), "--quiet", "--jobs", "1",
                   "--ground-truth", str(src / "ground_truth.json")])
    assert rc == 0
    assert _tree_digest(src) == before
    names = {p.name for p in out.iterdir()}
    assert {"transforms.json", "assembled.ply", "report.html"} <= names
    assert not [n for n in names if n.endswith(".tmp")]
    d = json.loads((out / "transforms.json").read_text())
    assert len(d["fragments"]) == 3 and "parameters" in d and "warnings" in d
    placed = [f for f in d["fragments"] if f["placed"]]
    if placed:
        assert len(io.read_fragment(out / "assembled.ply").points) > 0
    assert "part accuracy" in capsys.readouterr().out


def _circle_features(outline_h: float, h: float = 0.5) -> pipeline.FragmentFeatures:
    """A fragment whose one contour is a circle `outline_h` spacings long."""
    from refit3d.curve import fit_curve

    r = outline_h * h / (2 * np.pi)
    t = np.linspace(0, 2 * np.pi, int(outline_h), endpoint=False)
    cv = fit_curve(np.column_stack([r * np.cos(t), r * np.sin(t), 0 * t]), closed=True, h=h)
    return pipeline.FragmentFeatures(name="c", h=h, normals=np.zeros((0, 3)),
                                     boundary_indices=np.zeros(0, np.int64), contours=[],
                                     curves=[cv])


def test_a_coarse_scan_is_warned_about():
    # the bar: MEAN_SIDES seams of MIN_UNCORROBORATED_SCORE spacings each, 6 x 20 = 120
    need = pipeline.MEAN_SIDES * pipeline.MIN_UNCORROBORATED_SCORE
    assert need == 120
    long_ones = [_circle_features(L) for L in (130, 200, 125)]
    np.testing.assert_allclose([f.outline_h for f in long_ones], [130, 200, 125], rtol=2e-3)
    assert pipeline.coarse_scan_warning(long_ones) == ""
    short = [_circle_features(L) for L in (60, 60, 200)]  # median outline 60 spacings
    w = pipeline.coarse_scan_warning(short)
    assert "median outline is 60 point spacings" in w
    assert "about 4.0 times the points" in w  # (120 / 60)^2


def test_cli_warns_about_a_coarse_scan(tmp_path, capsys):
    src = tmp_path / "in"  # about 1,000 points per piece: outlines of 70-90 spacings
    synth.write_broken_vessel(src, shape="bowl", pieces=3, noise=0.0, points=3000, seed=5)
    out = tmp_path / "out"
    assert cli.main(["reassemble", str(src), "-o", str(out), "--jobs", "1"]) == 0
    err = capsys.readouterr().err
    assert "refit3d reassemble: warning: the fragments are scanned coarsely" in err
    (w,) = json.loads((out / "transforms.json").read_text())["warnings"]
    assert w in err and "scanned coarsely" in (out / "report.html").read_text()


@pytest.mark.parametrize("setup, message", [
    ("missing", "no such folder"),
    ("one", "at least 2 needed"),
    ("nan", "NaN"),
    ("line", "b.npy: its 200 points coincide or lie on one line"),
])
def test_cli_reassemble_bad_input_exit_2(tmp_path, capsys, setup, message):
    src = tmp_path / "in"
    if setup != "missing":
        src.mkdir()
        pts = np.random.default_rng(0).normal(size=(200, 3))
        np.save(src / "a.npy", pts)
        if setup == "nan":
            pts2 = pts.copy()
            pts2[5, 1] = np.nan
            np.save(src / "b.npy", pts2)
        if setup == "line":
            np.save(src / "b.npy", np.outer(np.linspace(0, 50, 200), [1.0, 2.0, 3.0]))
    rc = cli.main(["reassemble", str(src), "-o", str(tmp_path / "out"), "--quiet"])
    err = capsys.readouterr().err
    assert rc == 2
    assert message in err and "Traceback" not in err
    assert len(err.strip().splitlines()) == 1


def test_cli_output_folder_may_not_be_the_input(tmp_path, capsys):
    synth.write_broken_vessel(tmp_path, shape="plate", pieces=2, noise=0.0, points=4000, seed=1)
    rc = cli.main(["reassemble", str(tmp_path), "-o", str(tmp_path), "--quiet"])
    assert rc == 2 and "must not be the input folder" in capsys.readouterr().err


def test_cli_match_lists_candidates(tmp_path, capsys):
    synth.write_broken_vessel(tmp_path, shape="bowl", pieces=3, noise=0.0, points=9000, seed=5)
    files = sorted(tmp_path.glob("piece_*.ply"))
    rc = cli.main(["match", str(files[0]), str(files[1]), "--json", "--quiet"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    assert d["a"] == files[0].stem and d["b"] == files[1].stem
    scores = [j["score"] for j in d["joins"]]
    acc = [j["accepted"] for j in d["joins"]]
    assert acc == sorted(acc, reverse=True)
    for j in d["joins"]:
        assert set(j) >= {"score", "lcs_length", "similarity", "rms", "transform"}
        T = np.asarray(j["transform"])
        assert T.shape == (4, 4)
    assert all(np.isfinite(scores))


def test_match_pair_gives_transforms_in_the_fragments_own_frames(vessel):
    a, b = _fragments(vessel)[0], _fragments(vessel)[3]
    da, db = np.array([1500.0, -900.0, 400.0]), np.array([-2000.0, 700.0, 1200.0])
    near = pipeline.match_pair(a, b, pipeline.Params())
    far = pipeline.match_pair(replace(a, points=a.points + da),
                              replace(b, points=b.points + db), pipeline.Params())
    assert near[0].accepted and far[0].accepted
    assert far[0].score == pytest.approx(near[0].score, rel=1e-5)
    T = _between_moved(near[0].transform, da, db)
    np.testing.assert_allclose(far[0].transform, T, atol=1e-3)
    # it lays b's points, moved, where a's moved frame expects them
    moved = b.points[:50] + db
    np.testing.assert_allclose(moved @ far[0].transform[:3, :3].T + far[0].transform[:3, 3],
                               b.points[:50] @ near[0].transform[:3, :3].T
                               + near[0].transform[:3, 3] + da, atol=1e-3)


def test_cli_boundary_json_contract_and_coloured_ply(tmp_path, capsys):
    synth.write_broken_vessel(tmp_path / "v", shape="plate", pieces=2, noise=0.0, points=6000,
                              seed=2)
    f = sorted((tmp_path / "v").glob("piece_*.ply"))[0]
    gt = json.loads((tmp_path / "v" / "ground_truth.json").read_text())
    rc = cli.main(["boundary", str(f), "--json", "-o", str(tmp_path / "b.ply"), "--quiet"])
    assert rc == 0
    d = json.loads(capsys.readouterr().out)
    n = gt["pieces"][0]["n_points"]
    assert d["n_points"] == n
    b = np.asarray(d["boundary_indices"])
    assert np.all(np.diff(b) > 0) and b.max() < n
    # every loop is made of boundary points, and the outer loop is closed
    assert d["loops"] and d["closed"][0]
    assert set(np.concatenate(d["loops"]).tolist()) <= set(b.tolist())
    # most found boundary points are true ones (the generator's ground truth)
    true = set(gt["pieces"][0]["boundary_indices"])
    assert np.mean([i in true for i in b]) > 0.8
    assert len(io.read_fragment(tmp_path / "b.ply").points) == len(b)


def test_cli_boundary_drops_stray_points_and_indexes_the_file(tmp_path, capsys):
    v = synth.make_broken_vessel(shape="plate", pieces=2, noise=0.0, points=6000, seed=2)
    pts = v.pieces[0][1]
    junk = debris(pts, 30, clearance=10 * __import__("refit3d.neighbors").neighbors
                  .point_spacing(pts))
    outs = []
    for name, p in (("clean", pts), ("dirty", np.vstack([junk[:15], pts, junk[15:]]))):
        io.write_ply(tmp_path / f"{name}.ply", p)
        assert cli.main(["boundary", str(tmp_path / f"{name}.ply"), "--json", "--quiet"]) == 0
        outs.append(json.loads(capsys.readouterr().out))
    clean, dirty = outs
    assert (dirty["n_points"], dirty["outliers"], clean["outliers"]) == (len(pts) + 30, 30, 0)
    # the same boundary, indexed into the dirty file's points (shifted past the 15 strays)
    assert dirty["boundary_indices"] == [i + 15 for i in clean["boundary_indices"]]
    assert dirty["loops"] == [[i + 15 for i in c] for c in clean["loops"]]


def test_cli_boundary_of_a_closed_surface_is_bad_input(tmp_path, capsys):
    n = 3000
    i = np.arange(n) + 0.5
    z, phi = 1 - 2 * i / n, np.pi * (1 + 5**0.5) * i
    r = np.sqrt(1 - z**2)
    np.save(tmp_path / "ball.npy", 30 * np.column_stack([r * np.cos(phi), r * np.sin(phi), z]))
    rc = cli.main(["boundary", str(tmp_path / "ball.npy")])
    err = capsys.readouterr().err
    assert rc == 2 and "ball.npy" in err and "no boundary" in err


@pytest.fixture(scope="module")
def vase():
    return synth.make_broken_vessel(shape="vase", pieces=4, noise=0.0005, points=16000, seed=1)


def _relative_error_deg(res, gt, i, j):
    """Rotation error (degrees) of the relative pose of fragments i and j against the truth."""
    pose = {p["name"]: np.asarray(p["pose"]) for p in gt["pieces"]}
    ni, nj = res.names[i], res.names[j]
    rel = np.linalg.inv(res.poses[i]) @ res.poses[j]
    true = np.linalg.inv(pose[ni]) @ pose[nj]
    r = rel[:3, :3].T @ true[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1) / 2, -1, 1))))


def test_a_stray_fragment_from_another_vessel_stays_unplaced(vase):
    plate = synth.make_broken_vessel(shape="plate", pieces=3, noise=0.0005, points=10000, seed=2)
    frags = _fragments(vase) + [Fragment("stray", "stray.ply", plate.pieces[0][1])]
    res = pipeline.reassemble(frags, params=pipeline.Params(jobs=1))
    k = res.names.index("stray")
    assert not res.placed[k]
    np.testing.assert_array_equal(res.poses[k], np.eye(4))
    assert all(k not in (j.a, j.b) for j in res.joins)
    assert res.transforms_dict()["fragments"][k]["placed"] is False


def test_a_missing_piece_does_not_stop_the_rest(vase):
    frags = _fragments(vase)[1:]
    res = pipeline.reassemble(frags, params=pipeline.Params(jobs=1))
    assert res.placed.all()
    gt = vase.ground_truth
    gt = dict(gt, pieces=[p for p in gt["pieces"] if p["name"] != vase.pieces[0][0]])
    for j in res.joins:  # every join used is a true one
        assert _relative_error_deg(res, gt, j.a, j.b) < 5.0


def test_two_vessels_mixed_in_one_folder_come_out_as_two_components(vase):
    plate = synth.make_broken_vessel(shape="plate", pieces=3, noise=0.0005, points=12000, seed=2)
    frags = _fragments(vase) + [Fragment(f"plate_{n}", f"plate_{n}.ply", p)
                                for n, p in plate.pieces]
    res = pipeline.reassemble(frags, params=pipeline.Params(jobs=1))
    is_plate = np.array([n.startswith("plate_") for n in res.names])
    for j in res.joins:  # no join between the two vessels
        assert is_plate[j.a] == is_plate[j.b]
    comp_vase = set(res.component[~is_plate & res.placed].tolist())
    comp_plate = set(res.component[is_plate & res.placed].tolist())
    assert len(comp_vase) == 1 and len(comp_plate) == 1 and comp_vase != comp_plate
    assert res.placed[~is_plate].all() and res.placed[is_plate].sum() >= 2
    assert res.n_components == 2


def _patch(pts: np.ndarray, outline: np.ndarray):
    """A flat patch of points ``(P, 2)`` in the plane z = 0 with its outline ``(M, 2)``."""
    z = np.zeros((len(pts), 1))
    edge = np.column_stack([outline, np.zeros(len(outline))])
    t = np.roll(edge, -1, axis=0) - np.roll(edge, 1, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    up = np.tile([0.0, 0.0, 1.0], (len(edge), 1))
    frames = np.stack([t, np.cross(up, t), up], axis=1)  # (t, w, n), w inward if CCW
    return SimpleNamespace(h=0.5, points=np.hstack([pts, z]),
                           normals=np.tile([0.0, 0.0, 1.0], (len(pts), 1)), edges=[edge],
                           frames=[frames],
                           rim=[], smooth=[np.zeros(len(edge), dtype=bool)], check_scale=1.0,
                           crowding=1.0)


def _square(x0: float, y0: float, size: float = 20.0):
    """A flat square patch (points at the cell centres, spacing 0.5), its outline."""
    g = np.arange(0.25, size, 0.5)
    x, y = np.meshgrid(g, g)
    s = np.arange(0.0, size, 0.5)
    outline = np.vstack([np.column_stack([s, 0 * s]), np.column_stack([size + 0 * s, s]),
                         np.column_stack([size - s, size + 0 * s]),
                         np.column_stack([0 * s, size - s])])
    return _patch(np.column_stack([x.ravel(), y.ravel()]) + [x0, y0], outline + [x0, y0])


def _wave(x: np.ndarray, amplitude: float) -> np.ndarray:
    """The seam between tiles 1 and 2 of :func:`_tiles_2x2`: y = 20 + this, x in [20, 40]."""
    return amplitude * np.sin(2.0 * np.pi * (x - 20.0) / 10.0)


def _tiles_2x2(wave: float = 0.0) -> list:
    """Four 20 x 20 tiles (40 h): 0 | 1 below, 3 | 2 above; with `wave`, 1 and 2 meet along
    two periods of a sine of that amplitude (a seam whose shape fixes the join) instead of
    the straight line y = 20 (a seam that slides along itself)."""
    if not wave:
        return [_square(0, 0), _square(20, 0), _square(20, 20), _square(0, 20)]
    g = np.arange(0.25, 40.0, 0.5)
    x, y = np.meshgrid(g + 20.0, g)
    x, y = x.ravel(), y.ravel()
    below = y < 20.0 + _wave(x, wave)
    s = np.arange(0.0, 20.0, 0.5)
    top = np.column_stack([40.0 - s, 20.0 + _wave(40.0 - s, wave)])  # x from 40 down to 20
    one = np.vstack([np.column_stack([20.0 + s, 0 * s]), np.column_stack([40.0 + 0 * s, s]),
                     top, np.column_stack([20.0 + 0 * s, 20.0 - s])])
    bottom = np.column_stack([20.0 + s, 20.0 + _wave(20.0 + s, wave)])
    two = np.vstack([bottom, np.column_stack([40.0 + 0 * s, 20.0 + s]),
                     np.column_stack([40.0 - s, 40.0 + 0 * s]),
                     np.column_stack([20.0 + 0 * s, 40.0 - s])])
    keep = x < 40.0
    return [_square(0, 0),
            _patch(np.column_stack([x, y])[below & keep], one),
            _patch(np.column_stack([x, y])[~below & keep], two), _square(0, 20)]


#: Stations of tiles 1 and 2 of :func:`_tiles_2x2` on their seam: 1's top, 2's bottom side.
SEAM_1_2 = (np.arange(80, 120), np.arange(0, 40))


def _moved(x: float = 0.0, y: float = 0.0) -> np.ndarray:
    """The translation by (x, y, 0), (4, 4)."""
    T = np.eye(4)
    T[:2, 3] = x, y
    return T


def _corroborate(data: list, weak: Join) -> tuple:
    """``_corroborated_merges`` of the tiles joined 0-1 and 3-2, with the soft join `weak`."""
    from refit3d import assemble

    strong = [make_join(0, 1, np.eye(4), 20.0), make_join(3, 2, np.eye(4), 20.0)]
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in strong],
                            clouds=[d.points for d in data], h=0.5)
    return pipeline._corroborated_merges(asm, strong, [weak], data, list(range(4)),
                                         pipeline._clouds(data, 0.5))


@pytest.mark.parametrize("shift, check, score, wave, merged",
                         [(0.0, "rival", 12.0, 0.0, True), (0.0, "fill", 12.0, 1.0, True),
                          (0.0, "fill", 12.0, 0.0, False), (0.0, "fill", 5.0, 1.0, False),
                          (0.0, "evidence", 5.0, 1.0, False), (0.0, "overlap", 12.0, 1.0, False),
                          (0.0, "smooth", 12.0, 1.0, False), (30.0, "fill", 12.0, 1.0, False)])
def test_a_weak_join_merges_only_when_a_second_seam_corroborates_it(shift, check, score,
                                                                    wave, merged):
    # 2 x 2 tiles (20 x 20, 40 h): 0 | 1 below, 3 | 2 above; 0-1 and 3-2 are joined, 1-2
    # only weakly (a rival about as good, outlines that do not quite fill). Put right, the
    # weak join also closes the seam between 0 and 3 (which verifies as a join); shifted,
    # it closes nothing. A join that failed a hard test, or scores under MIN_SCORE (too
    # little evidence on its own), never merges; nor does one that failed the fill and,
    # verified again without it, fails another test: along the straight seam of two flat
    # tiles (no wave) it would slide (joins.recheck_soft), which corroboration never
    # overrules. A rival's join was verified in full.
    data = _tiles_2x2(wave)
    eye = np.eye(4)
    asm2, used, rejected = _corroborate(data, make_join(1, 2, _moved(y=shift), score, check,
                                                    seam=SEAM_1_2))
    assert (len(used) == 3) is merged
    assert (asm2.n_components == 1) is merged
    assert (len(rejected) == 1) is not merged and all((r.a, r.b) == (1, 2) for r in rejected)
    if merged:
        assert used[-1].accepted and used[-1].reason.startswith("accepted by corroboration")
        assert used[-1].check == "corroborated"
        np.testing.assert_allclose(np.linalg.inv(asm2.poses[0]) @ asm2.poses[3], eye, atol=1e-9)
    elif check == "fill" and score >= joins.MIN_SCORE and not shift:
        (r,) = rejected
        assert r.check == "smooth" and "a second seam corroborates it, but" in r.reason
    else:
        assert rejected[0].check == check


@pytest.mark.parametrize("claimed, merged", [(range(120, 160), True), (range(90, 130), False)])
def test_a_weak_join_never_merges_on_a_stretch_that_a_used_join_claims(claimed, merged):
    # the weak 1-2 join of the tiles lies along tile 1's top side (stations 80-120 of its
    # outline). When the used join 0-1 claims its left side (120-160), the second seam 0-3
    # corroborates 1-2 as above; when it claims most of the top side, that stretch of
    # tile 1's contour already mates with tile 0 and a fracture edge has one mate
    # (joins.claimed_by): the weak join stays out, however its second seam fits
    from refit3d import assemble

    data, eye = _tiles_2x2(wave=1.0), np.eye(4)
    strong = [make_join(0, 1, eye, 20.0, seam=(np.arange(40, 80), np.array(claimed))),
              make_join(3, 2, eye, 20.0)]
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in strong],
                            clouds=[d.points for d in data], h=0.5)
    weak = make_join(1, 2, eye, 12.0, "rival", SEAM_1_2)
    _, used, rejected = pipeline._corroborated_merges(asm, strong, [weak], data,
                                                      list(range(4)), pipeline._clouds(data, 0.5))
    assert (len(used) == 3) is merged
    assert [r.check for r in rejected] == ([] if merged else ["rival"])


@pytest.mark.parametrize("rim_0, rim_3", [(False, False), (True, False), (True, True)])
def test_a_second_seam_along_the_rim_on_both_sides_corroborates_nothing(rim_0, rim_3):
    # the weak 1-2 join of the tiles closes the seam 0-3 (tile 0's top side, stations 80-120
    # of its outline, on tile 3's bottom, 0-40); marked rim on both sides, that contact is a
    # rim on a rim (a sherd flipped onto another's rim lays its own along a third's), and
    # it corroborates nothing; on one side only, it is a fracture along an arc of the rim's
    # radius (joins.rim_contact)
    data = _tiles_2x2(wave=1.0)
    for d in data:
        d.rim = [np.zeros(len(d.edges[0]), dtype=bool)]
    data[0].rim[0][80:120] = rim_0
    data[3].rim[0][0:40] = rim_3
    _, used, rejected = _corroborate(data, make_join(1, 2, np.eye(4), 12.0, "fill", SEAM_1_2))
    assert (len(used) == 3) is not (rim_0 and rim_3)
    assert (len(rejected) == 1) is (rim_0 and rim_3)


def test_a_join_rejected_for_its_fill_is_verified_again_without_it():
    # joins.recheck_soft on the weak 1-2 join of the tiles: with a shaped seam it passes every
    # other test; along a straight seam of flat tiles it slides; folded up about the seam by
    # 60 degrees, the surfaces no longer continue
    def recheck(wave: float, T: np.ndarray) -> tuple:
        data = _tiles_2x2(wave)
        return joins.recheck_soft(data[1], data[2], make_join(1, 2, T, 12.0, "fill", SEAM_1_2), 0.5)

    assert recheck(1.0, np.eye(4))[0] == "accepted"
    check, why = recheck(0.0, np.eye(4))
    assert check == "smooth" and why.startswith("ambiguous")
    c, s = np.cos(np.radians(60.0)), np.sin(np.radians(60.0))
    fold = np.eye(4)
    fold[1:3, 1:3] = [[c, -s], [s, c]]  # about the x axis through y = z = 0 ...
    to_seam, back = _moved(y=-20.0), _moved(y=20.0)  # ... moved to the seam, y = 20
    assert recheck(1.0, back @ fold @ to_seam)[0] == "normals"


def test_a_join_is_verified_again_in_the_order_it_was_matched_in(monkeypatch):
    # pairs are matched with the lower content key as fragment a (_pair_task) and swapped
    # back; the re-check of a fill-rejected join must verify it in that same order
    from refit3d import assemble

    data, eye = _tiles_2x2(wave=1.0), np.eye(4)
    strong = [make_join(0, 1, eye, 20.0), make_join(3, 2, eye, 20.0)]
    weak = make_join(1, 2, eye, 12.0, "fill", SEAM_1_2)
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in strong],
                            clouds=[d.points for d in data], h=0.5)
    seen, real = [], joins.recheck_soft

    def spy(da, db, j, h):
        at = [next(i for i, d in enumerate(data) if d is x) for x in (da, db)]
        seen.append((*at, j.a, j.b))
        return real(da, db, j, h)

    monkeypatch.setattr(joins, "recheck_soft", spy)
    for keys, order in (([0, 1, 2, 3], (1, 2)), ([0, 3, 2, 1], (2, 1))):
        seen.clear()
        got = pipeline._corroborated_merges(asm, strong, [weak], data, keys,
                                            pipeline._clouds(data, 0.5))
        assert seen == [(*order, *order)] and len(got[1]) == 3


@pytest.mark.parametrize("above", [False, True])
def test_a_second_seam_corroborates_only_with_enough_evidence(monkeypatch, above):
    # the 0-3 seam that the weak join 1-2 closes on the 2 x 2 tiles corroborates it only
    # if it scores at least MIN_SECOND_SEAM_SCORE (a wrong pose closes short, loose seams)
    from refit3d import align, assemble
    from refit3d.joins import VERIFY_THRESHOLDS, verified_score

    data, eye = _tiles_2x2(wave=1.0), np.eye(4)
    v = align.verify_join(data[0].points, data[0].normals, data[0].edges[0], data[3].points,
                          data[3].normals, data[3].edges[0], eye, h=0.5,
                          thresholds=VERIFY_THRESHOLDS)
    seam = verified_score(v, 0.5)
    assert v.accepted and seam > pipeline.MIN_SECOND_SEAM_SCORE == 0.5 * joins.MIN_SCORE
    # (polished, the trial poses fit that seam to within a few per cent of its exact score)
    monkeypatch.setattr(pipeline, "MIN_SECOND_SEAM_SCORE", seam * (1.05 if above else 0.95))
    strong = [make_join(0, 1, eye, 20.0), make_join(3, 2, eye, 20.0)]
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in strong],
                            clouds=[d.points for d in data], h=0.5)
    weak = make_join(1, 2, eye, 12.0, "fill", SEAM_1_2)
    got = pipeline._corroborated_merges(asm, strong, [weak], data, list(range(4)),
                                        pipeline._clouds(data, 0.5))
    assert len(got[1]) == (2 if above else 3)


def _tile_seam_0_3() -> float:
    """The score of the seam 0-3 of the 2 x 2 tiles, put right (verified on its own)."""
    from refit3d import align
    from refit3d.joins import VERIFY_THRESHOLDS, verified_score

    data = _tiles_2x2(wave=1.0)
    v = align.verify_join(data[0].points, data[0].normals, data[0].edges[0], data[3].points,
                          data[3].normals, data[3].edges[0], np.eye(4), h=0.5,
                          thresholds=VERIFY_THRESHOLDS)
    assert v.accepted
    return verified_score(v, 0.5)


@pytest.mark.parametrize("enough", [False, True])
def test_a_weak_join_and_its_second_seams_must_together_score_what_a_join_needs(
        monkeypatch, enough):
    # the weak join 1-2 of the tiles (score 12) closes the verified seam 0-3: it merges, or
    # stays as a bridge, only if the two together score MIN_UNCORROBORATED_SCORE (a wrong
    # pose closes a short seam by chance; a true one, the seams of all its neighbours)
    from refit3d import assemble

    seam, weak_score = _tile_seam_0_3(), 12.0
    assert seam > pipeline.MIN_SECOND_SEAM_SCORE
    total = weak_score + seam
    monkeypatch.setattr(pipeline, "MIN_UNCORROBORATED_SCORE", total * (0.95 if enough else 1.05))
    data, eye = _tiles_2x2(wave=1.0), np.eye(4)
    _, used, rejected = _corroborate(data, make_join(1, 2, eye, weak_score, "fill", SEAM_1_2))
    assert len(used) == (3 if enough else 2)
    strong = [make_join(0, 1, eye, 1000.0), make_join(3, 2, eye, 1000.0)]
    bridge = make_join(1, 2, eye, weak_score)
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in strong + [bridge]],
                            clouds=[d.points for d in data], h=0.5)
    _, out, rejected = pipeline._pruned_bridges(asm, strong + [bridge], [], data,
                                                list(range(4)), pipeline._clouds(data, 0.5))
    assert len(out) == (3 if enough else 2)
    assert len(rejected) == (0 if enough else 1)
    if not enough:
        (r,) = rejected
        assert r.check == "uncorroborated"
        got = float(r.reason.split("between them that verify score ")[1].split()[0])
        assert got == pytest.approx(seam, rel=0.05)  # at the polished poses


def test_second_seams_add_up_until_they_score_what_is_needed(monkeypatch):
    # _second_seam sums the scores of the verified contacts across the two sides (a rim
    # on a rim adds nothing), stops once they reach `need`, and caches each verdict
    verdicts = {(0, 2, 0, 0): (pipeline.SEAM_VERIFIES, 6.0),
                (1, 2, 0, 0): (pipeline.SEAM_ALONG_RIM, 9.0),
                (1, 3, 0, 0): (pipeline.SEAM_VERIFIES, 5.0),
                (0, 1, 0, 0): (pipeline.SEAM_VERIFIES, 50.0),  # both on one side
                (0, 3, 0, 0): (pipeline.SEAM_NONE, 0.0)}
    asked = []

    def verdict(poses, data, *c):
        asked.append(c)
        return verdicts[c]

    monkeypatch.setattr(pipeline, "_seam_verdict", verdict)
    found, sides = list(verdicts), ({0, 1}, {2, 3})
    cache: dict = {}
    assert pipeline._second_seam(None, found, [], *sides, cache, 10.0) == (
        pipeline.SEAM_VERIFIES, 11.0)
    assert asked == [(0, 2, 0, 0), (1, 2, 0, 0), (1, 3, 0, 0)]
    assert pipeline._second_seam(None, found, [], *sides, cache, 100.0) == (
        pipeline.SEAM_VERIFIES, 11.0)
    assert asked[3:] == [(0, 3, 0, 0)]  # the others came from the cache
    assert pipeline._second_seam(None, found[1:2], [], *sides, {}, 0.0) == (
        pipeline.SEAM_ALONG_RIM, 0.0)
    assert pipeline._second_seam(None, found[:1], [], *sides, {}, 0.0) == (
        pipeline.SEAM_VERIFIES, 6.0)


def test_a_trial_merge_is_judged_once_per_component_joins_and_poses():
    # the pruning repeats the same trial merges after each drop: the verdict of a trial is
    # remembered, keyed by the merged component's joins, its two sides and its poses
    from refit3d import assemble

    data, eye = _tiles_2x2(wave=1.0), np.eye(4)
    strong = [make_join(0, 1, eye, 20.0), make_join(3, 2, eye, 20.0)]
    weak = make_join(1, 2, eye, 12.0, "fill", SEAM_1_2)
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in strong],
                            clouds=[d.points for d in data], h=0.5)
    clouds, seen = pipeline._clouds(data, 0.5), {}
    args = (asm, strong, [weak], data, list(range(4)), clouds)
    first = pipeline._corroborated_merges(*args, seen)
    (verdict,) = seen.values()
    assert verdict is True and len(first[1]) == 3
    again = pipeline._corroborated_merges(*args, seen)
    assert len(seen) == 1 and len(again[1]) == 3
    np.testing.assert_array_equal(again[0].poses, first[0].poses)
    # the remembered verdict is what decides (here, forged: the merge no longer happens)
    seen[next(iter(seen))] = False
    assert len(pipeline._corroborated_merges(*args, seen)[1]) == 2
    # another pose of the merged component is another trial
    moved = [strong[0], make_join(3, 2, _moved(x=1e-3), 20.0)]
    pipeline._corroborated_merges(asm, moved, [weak], data, list(range(4)), clouds, seen)
    assert len(seen) == 2
    # but a join elsewhere in the assembly is not part of it: two more tiles far off,
    # joined one way or another, leave the trial as it was (one verdict, the true one)
    data6 = data + [_square(200, 0), _square(220, 0)]
    seen6: dict = {}
    for shift in (0.0, 1e-3):
        far = make_join(4, 5, _moved(y=shift), 20.0)
        asm6 = assemble.assemble(6, [(j.a, j.b, j.transform, j.score) for j in [*strong, far]],
                                 clouds=[d.points for d in data6], h=0.5)
        got = pipeline._corroborated_merges(asm6, [*strong, far], [weak], data6,
                                            list(range(6)), pipeline._clouds(data6, 0.5), seen6)
        assert len(seen6) == 1 and list(seen6.values()) == [True] and len(got[1]) == 4


def test_weak_bridges_along_the_rim_are_dropped_before_weak_scores():
    # a bridge that scores at least MIN_UNCORROBORATED_SCORE is weak only for its rim seam:
    # those go first, the weakest of them first; then the others by score, ties by key
    eye = np.eye(4)
    bar = pipeline.MIN_UNCORROBORATED_SCORE
    rim_strong, rim_weaker = make_join(0, 1, eye, bar + 8.0), make_join(2, 3, eye, bar + 1.0)
    low, lower = make_join(4, 5, eye, bar - 3.0), make_join(6, 7, eye, bar - 9.0)
    keys = list(range(8))
    pick = lambda js: min(js, key=lambda j: pipeline._drop_order(j, keys))  # noqa: E731
    assert pick([lower, low, rim_strong, rim_weaker]) is rim_weaker
    assert pick([lower, low, rim_strong]) is rim_strong
    assert pick([low, lower]) is lower
    tie = make_join(1, 0, eye, bar - 9.0)  # same score as `lower`: the smaller keys go first
    assert pick([lower, tie]) is tie


@pytest.mark.parametrize("shift, rim, kept", [(0.0, False, True), (30.0, False, False),
                                              (0.0, True, False)])
def test_a_weak_bridge_stays_only_when_a_second_seam_corroborates_it(shift, rim, kept):
    # the same 2 x 2 tiles; 1-2 is accepted but weak (below MIN_UNCORROBORATED_SCORE) and
    # the only link between {0, 1} and {3, 2}. Put right, the seam 0-3 corroborates it;
    # shifted, nothing does and it goes; put right with the 0-3 seam marked rim on both
    # sides, that seam corroborates nothing and the report says so. The strong joins stay,
    # corroborated or not.
    from refit3d import assemble

    data = _tiles_2x2()
    if rim:  # as in test_a_second_seam_along_the_rim_on_both_sides_corroborates_nothing
        for d in data:
            d.rim = [np.zeros(len(d.edges[0]), dtype=bool)]
        data[0].rim[0][80:120] = True
        data[3].rim[0][0:40] = True
    eye = np.eye(4)
    weak_T = _moved(y=shift)
    weak_score = pipeline.MIN_UNCORROBORATED_SCORE - 2.0
    used = [make_join(0, 1, eye, 20.0), make_join(3, 2, eye, 20.0),
            make_join(1, 2, weak_T, weak_score)]
    asm = assemble.assemble(4, [(j.a, j.b, j.transform, j.score) for j in used],
                            clouds=[d.points for d in data], h=0.5)
    assert asm.n_components == 1
    asm2, out, rejected = pipeline._pruned_bridges(asm, used, [], data, list(range(4)),
                                                   pipeline._clouds(data, 0.5))
    assert (len(out) == 3) is kept
    assert asm2.n_components == (1 if kept else 2)
    if not kept:
        assert [(j.a, j.b) for j in rejected] == [(1, 2)]
        assert rejected[0].reason.startswith("uncorroborated")
        assert ("runs along the rim on both sides" in rejected[0].reason) is rim
        assert ("no second seam between them verifies" in rejected[0].reason) is not rim
        assert rejected[0].check == "uncorroborated"
        assert asm2.placed.all()  # both halves stay assembled


def test_a_join_kept_out_by_a_dropped_bridge_gets_another_chance():
    # the same 2 x 2 tiles; 0-1 and 3-2 strong. A wrong weak join 1-2 (shifted 30 along y)
    # comes first and puts {3, 2} in the wrong place, so the true 0-3 (weaker) disagrees
    # with the loop and is left out. 1-2 is then dropped as an uncorroborated bridge; the
    # assembly is rebuilt without it, 0-3 joins the halves right and the seam 1-2 it closes
    # corroborates it.
    data = _tiles_2x2()
    eye = np.eye(4)
    wrong = _moved(y=30.0)
    weak = pipeline.MIN_UNCORROBORATED_SCORE - 2.0
    cand = [[make_join(0, 1, eye, 20.0)], [make_join(3, 2, eye, 20.0)],
            [make_join(1, 2, wrong, weak)], [make_join(0, 3, eye, weak - 3.0)]]
    names = [f"tile_{k}" for k in range(4)]
    poses, asm, joins, rejected = pipeline.assemble_candidates(cand, data, list(range(4)),
                                                               names, 0.5)
    assert asm.n_components == 1 and asm.placed.all()
    assert sorted((j.a, j.b) for j in joins) == [(0, 1), (0, 3), (3, 2)]
    # dropped as uncorroborated, 1-2 then contradicts the assembly, which refutes it
    assert [(j.a, j.b, j.check) for j in rejected] == [(1, 2, "refuted")]
    for k in range(4):
        np.testing.assert_allclose(np.linalg.inv(poses[0]) @ poses[k], eye, atol=0.1)  # h 0.5


@pytest.mark.parametrize("wrong_y", [30.0, -20.0])
def test_a_pair_whose_best_join_fails_offers_its_next_one(wrong_y):
    # the same 2 x 2 tiles; 0-1 and 3-2 strong. Tiles 1 and 2 have two weak candidates:
    # a wrong one that scores a little better, and the true one. Shifted 30 along y, the
    # wrong one is dropped as an uncorroborated bridge; shifted -20, it lays 2 on top of 1
    # and the merge collides. Either way the pair's next candidate then becomes its edge,
    # and the seam 0-3 it closes corroborates it. Before, only a pair's first accepted
    # candidate was ever an edge: the halves stayed apart.
    data = _tiles_2x2()
    eye = np.eye(4)
    weak = pipeline.MIN_UNCORROBORATED_SCORE - 2.0
    cand = [[make_join(0, 1, eye, 20.0)], [make_join(3, 2, eye, 20.0)],
            [make_join(1, 2, _moved(y=wrong_y), weak), make_join(1, 2, eye, weak - 1.0)]]
    names = [f"tile_{k}" for k in range(4)]
    poses, asm, joins, rejected = pipeline.assemble_candidates(cand, data, list(range(4)),
                                                               names, 0.5)
    assert asm.n_components == 1 and asm.placed.all()
    assert sorted((j.a, j.b, j.score) for j in joins) == [(0, 1, 20.0), (1, 2, weak - 1.0),
                                                          (3, 2, 20.0)]
    assert [(j.a, j.b, j.score) for j in rejected] == [(1, 2, weak)]
    for k in range(4):
        np.testing.assert_allclose(np.linalg.inv(poses[0]) @ poses[k], eye, atol=0.1)  # h 0.5


@pytest.mark.parametrize("shift, revived", [(30.0, True), (0.0, False)])
def test_a_join_made_ambiguous_by_a_candidate_the_assembly_refutes_counts_again(
        shift, revived):
    # tiles 0 | 1 | 2 in a row, 3 on top of 2; 0-1 and 1-2 strong. The true 3-2 and a
    # candidate 0-2 claim the same stretch of 2's outline about equally well, so
    # exclusive() rejects both, and no second seam corroborates 3-2. Shifted 30 along y,
    # 0-2 contradicts the assembly of 0, 1, 2, which refutes it: assembled again, 3-2 is
    # no longer ambiguous and places 3. Put right, 0-2 agrees with the assembly, the ambiguity
    # stands and 3 stays unplaced.
    data = [_square(0, 0), _square(20, 0), _square(40, 0), _square(40, 20)]
    eye = np.eye(4)
    other = _moved(y=shift)
    stretch = np.arange(80, 120, dtype=np.int64)  # the top side of 2's outline
    seam = (np.arange(40, dtype=np.int64), stretch)
    cand = [[make_join(0, 1, eye, 30.0)], [make_join(1, 2, eye, 30.0)],
            [replace(make_join(3, 2, eye, 20.0), seam=seam)],
            [replace(make_join(0, 2, other, 19.5), seam=seam)]]
    names = [f"tile_{k}" for k in range(4)]
    assert [j[0].check for j in joins.exclusive(cand, names)][2:] == ["rival", "rival"]
    poses, asm, used, rejected = pipeline.assemble_candidates(cand, data, list(range(4)),
                                                              names, 0.5)
    assert bool(asm.placed[3]) is revived
    assert ((3, 2) in [(j.a, j.b) for j in used]) is revived
    if revived:
        np.testing.assert_allclose(np.linalg.inv(poses[2]) @ poses[3], eye, atol=0.1)
    assert (0, 2) not in [(j.a, j.b) for j in used]
    j02 = next(j for j in rejected if (j.a, j.b) == (0, 2))
    assert j02.check == ("refuted" if revived else "rival")
    assert j02.reason.startswith("contradicts the assembly") is revived


@pytest.mark.parametrize("lands_on_1", [True, False])
def test_a_candidate_that_would_lay_a_free_fragment_over_the_assembly_is_refuted(lands_on_1):
    # tiles 0 | 1 | 2 in a row; 0-1 strong. The true 1-2 and a wrong 0-2 claim the same
    # stretch of 2's outline (its left side), and 0-2 scores enough higher that exclusive()
    # keeps it and rejects 1-2 as its rival. If 0-2 lays 2 over 1, the first assembly
    # cannot use it (a collision) and leaves 2 out; 0-2 then contradicts that assembly,
    # which refutes it, and assembled again 1-2 places 2. If 0-2 puts 2 where nothing
    # lies (above 0), nothing contradicts it: it places 2 there, and it is 1-2 that
    # contradicts the assembly and is refuted (the synthetic tiles cannot tell which of
    # two candidates is true; the assembly only keeps the two from both counting).
    data = [_square(0, 0), _square(20, 0), _square(40, 0)]
    eye = np.eye(4)
    wrong = _moved(-20.0) if lands_on_1 else _moved(-40.0, 20.0)
    left_of_2 = np.arange(120, 160, dtype=np.int64)
    right_side = np.arange(40, 80, dtype=np.int64)
    cand = [[make_join(0, 1, eye, 30.0)],
            [replace(make_join(1, 2, eye, pipeline.MIN_UNCORROBORATED_SCORE),
                     seam=(right_side, left_of_2))],
            [replace(make_join(0, 2, wrong, 25.0), seam=(right_side, left_of_2))]]
    names = [f"tile_{k}" for k in range(3)]
    assert [row[0].check for row in joins.exclusive(cand, names)] == [
        "accepted", "rival", "accepted"]
    poses, asm, used, rejected = pipeline.assemble_candidates(cand, data, list(range(3)),
                                                              names, 0.5)
    pairs = [(j.a, j.b) for j in used]
    assert asm.placed.all()
    assert ((1, 2) in pairs) is lands_on_1 and ((0, 2) in pairs) is not lands_on_1
    if lands_on_1:
        np.testing.assert_allclose(np.linalg.inv(poses[1]) @ poses[2], eye, atol=0.1)
        j02 = next(j for j in rejected if (j.a, j.b) == (0, 2))
        assert j02.check == "refuted"
        assert j02.reason.startswith("contradicts the assembly: it would lay tile_2 over tile_1")
    else:
        j12 = next(j for j in rejected if (j.a, j.b) == (1, 2))
        assert j12.check == "refuted" and "(RMS) from where the joins" in j12.reason


def test_weak_bridges_are_dropped_one_at_a_time():
    # the 2 x 2 tiles: 0 | 1 below, 3 | 2 above; 3-2 strong, 0-3 true but weak (a bridge
    # under MIN_UNCORROBORATED_SCORE), 1-2 true (along a shaped seam) but rejected for its
    # fill, so it can only come in by corroboration (the seam 0-1 it closes). A wrong weak
    # join 3-1 places 1 first, far off, and so pre-empts that merge. Pruning drops 3-1 (the
    # weakest uncorroborated bridge); dropping 0-3 in the same pass too (nothing
    # corroborates it while 1 is away) would lose it. Assembled again without 3-1, 1-2
    # merges, corroborated by the seam 0-1, which also corroborates 0-3: every tile is
    # placed.
    data = _tiles_2x2(wave=1.0)
    eye = np.eye(4)
    far = _moved(100.0)
    weak = pipeline.MIN_UNCORROBORATED_SCORE - 2.0
    cand = [[make_join(3, 2, eye, 30.0)], [make_join(0, 3, eye, weak)],
            [make_join(1, 2, eye, 25.0, "fill", SEAM_1_2)], [make_join(3, 1, far, 12.0)]]
    names = [f"tile_{k}" for k in range(4)]
    poses, asm, used, rejected = pipeline.assemble_candidates(cand, data, list(range(4)),
                                                              names, 0.5)
    assert asm.placed.all() and asm.n_components == 1
    assert sorted((j.a, j.b, j.check) for j in used) == [
        (0, 3, "accepted"), (1, 2, "corroborated"), (3, 2, "accepted")]
    assert [(j.a, j.b) for j in rejected] == [(3, 1)]
    for k in range(4):
        np.testing.assert_allclose(np.linalg.inv(poses[0]) @ poses[k], eye, atol=0.1)  # h 0.5


def _best_join_of_two(v) -> tuple[Join, float]:
    """The best candidate join of a vessel broken in two, and its RMS distance from the true
    pose over b's points, in units of the diameter."""
    a, b = _fragments(v)
    best = pipeline.match_pair(a, b, pipeline.Params())[0]
    pose = {p["name"]: np.asarray(p["pose"]) for p in v.ground_truth["pieces"]}
    true = np.linalg.inv(pose[a.name]) @ pose[b.name]
    gap = b.points @ (best.transform[:3, :3] - true[:3, :3]).T + best.transform[:3, 3] - true[:3, 3]
    return best, float(np.sqrt(np.mean(np.sum(gap**2, axis=1)))) / v.ground_truth["diameter"]


@pytest.mark.parametrize("shape", ["jar", "bowl"])
def test_a_densely_scanned_vessel_broken_in_two_joins(shape):
    # 40,000 points per piece: the check points are thinned (check_points) and the jigsaw
    # fit's discs grow with their spacing; before, the jar's true join failed it (fill
    # 1.67). The bowl's true proposal ranked behind the slides of its rims along each
    # other, which at this density filled the list (joins.SMOOTH_PROPOSALS)
    v = synth.make_broken_vessel(shape=shape, pieces=2, noise=0.0005, points=80000, seed=0)
    best, off = _best_join_of_two(v)
    assert best.accepted
    assert off < 0.01


def test_continuity_is_checked_on_thinned_check_points(monkeypatch):
    # A dense scan's check points are thinned to a fixed count (joins.MAX_CHECK_POINTS):
    # at 1,000,000 points, 6.6 times one per h voxel. Emulated here on a small vessel with
    # 200 check points (about 7 times): the continuity discs must grow with the spacing, as
    # the fill discs do, or they hold no points and the true join is rejected for want of any
    monkeypatch.setattr(joins, "MAX_CHECK_POINTS", 200)
    v = synth.make_broken_vessel(shape="jar", pieces=2, noise=0.0005, points=30000, seed=0)
    best, off = _best_join_of_two(v)
    assert best.accepted, best.reason
    assert best.evidence["continuity_stations"] > 0
    assert off < 0.01


def _threads(_: int) -> tuple[int, int]:
    """The BLAS / OpenMP threads and numba's threads of the process that runs it."""
    import numba
    from threadpoolctl import threadpool_info

    return max((i["num_threads"] for i in threadpool_info()), default=1), numba.get_num_threads()


def test_worker_processes_run_one_thread_each():
    # --jobs workers fill the cores; a BLAS thread per core in each would oversubscribe them
    assert pipeline._pool_map(_threads, range(4), jobs=2, desc="threads") == [(1, 1)] * 4
