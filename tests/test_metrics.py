"""Tests of the scoring (refit3d.metrics)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial import cKDTree

from refit3d import metrics, synth
from refit3d.cli import main
from refit3d.errors import InputError


@pytest.fixture(scope="module")
def gt():
    return synth.make_broken_vessel(shape="jar", pieces=6, points=6000, seed=7,
                                    noise=0.001).ground_truth


def _rigid(rng, scale=100.0) -> np.ndarray:
    m = np.eye(4)
    m[:3, :3] = synth.random_rotation(rng)
    m[:3, 3] = np.random.default_rng(rng).uniform(-scale, scale, 3)
    return m


def _perfect(gt, s=None) -> dict:
    s = np.eye(4) if s is None else s
    return {"fragments": [{"name": p["name"], "file": p["file"],
                           "transform": (s @ np.asarray(p["pose"])).tolist(), "placed": True,
                           "component": 0} for p in gt["pieces"]],
            "joins": [], "parameters": {}}


def _about_centroid(gt_piece: dict, angle_deg: float, axis=(0.0, 0.0, 1.0)) -> np.ndarray:
    """A rotation by `angle_deg` about the piece's sample centroid, in the file frame."""
    c = np.asarray(gt_piece["sample_points"]).mean(axis=0)
    a = np.asarray(axis) / np.linalg.norm(axis)
    th = math.radians(angle_deg)
    k = np.array([[0, -a[2], a[1]], [a[2], 0, -a[0]], [-a[1], a[0], 0]])
    r = np.eye(3) + math.sin(th) * k + (1 - math.cos(th)) * k @ k
    m = np.eye(4)
    m[:3, :3], m[:3, 3] = r, c - r @ c
    return m


@pytest.mark.parametrize("seed", [None, 1, 2])
def test_perfect_assembly_any_global_frame(gt, seed):
    s = None if seed is None else _rigid(seed)
    sc = metrics.score_assembly(gt, _perfect(gt, s))
    assert sc.part_accuracy == 1.0 and sc.n_placed == 6 and sc.correct.all()
    assert np.nanmax(sc.rotation_error_deg) < 1e-6
    assert np.nanmax(sc.translation_error) < 1e-9
    assert np.nanmax(sc.rms) < 1e-9
    assert sc.anchor == "piece_00"  # all tie at ~0 RMS: the smallest total, then the first


def test_known_rotation_error_about_the_centroid(gt):
    tr = _perfect(gt, _rigid(3))
    t = np.asarray(tr["fragments"][4]["transform"]) @ _about_centroid(gt["pieces"][4], 30.0,
                                                                      (1.0, 2.0, 0.5))
    tr["fragments"][4]["transform"] = t.tolist()
    sc = metrics.score_assembly(gt, tr)
    assert sc.rotation_error_deg[4] == pytest.approx(30.0, abs=1e-9)
    assert sc.translation_error[4] == pytest.approx(0.0, abs=1e-9)  # centroid kept
    # RMS of a rotation about the centroid: 2 sin(15 deg) * RMS distance to the rotation axis
    p = np.asarray(gt["pieces"][4]["sample_points"])
    q = p - p.mean(axis=0)
    a = np.array([1.0, 2.0, 0.5]) / np.linalg.norm([1.0, 2.0, 0.5])
    r_perp = np.linalg.norm(q - np.outer(q @ a, a), axis=1)
    want = 2 * math.sin(math.radians(15)) * np.sqrt(np.mean(r_perp ** 2))
    assert sc.rms[4] == pytest.approx(want)
    assert sc.correct.sum() == 5 and not sc.correct[4]
    assert sc.median_rotation_error == pytest.approx(0.0, abs=1e-6)
    assert sc.rmse_rotation_error == pytest.approx(30.0 / math.sqrt(6), rel=1e-9)


def test_one_fragment_moved_is_exactly_one_wrong(gt):
    tr = _perfect(gt, _rigid(4))
    t = np.asarray(tr["fragments"][2]["transform"])
    t[:3, 3] += [0.0, 0.03 * gt["diameter"], 0.0]
    tr["fragments"][2]["transform"] = t.tolist()
    sc = metrics.score_assembly(gt, tr)
    assert sc.correct.tolist() == [True, True, False, True, True, True]
    assert sc.part_accuracy == pytest.approx(5 / 6)
    assert sc.translation_error[2] == pytest.approx(0.03 * gt["diameter"])
    assert sc.rms[2] == pytest.approx(0.03 * gt["diameter"])
    assert sc.anchor != "piece_02"
    # just under / over the 1 % threshold
    for f, ok in ((0.0099, True), (0.0101, False)):
        t2 = np.asarray(_perfect(gt)["fragments"][2]["transform"])
        t2[:3, 3] += [f * gt["diameter"], 0.0, 0.0]
        tr2 = _perfect(gt)
        tr2["fragments"][2]["transform"] = t2.tolist()
        assert bool(metrics.score_assembly(gt, tr2).correct[2]) is ok


def test_unplaced_fragment_counts_wrong(gt):
    tr = _perfect(gt, _rigid(5))
    tr["fragments"][1]["placed"] = False
    tr["fragments"][1]["transform"] = np.eye(4).tolist()
    sc = metrics.score_assembly(gt, tr)
    assert sc.n_placed == 5 and sc.part_accuracy == pytest.approx(5 / 6)
    assert not sc.correct[1] and not sc.placed[1]
    assert math.isnan(sc.rotation_error_deg[1]) and math.isnan(sc.rms[1])
    assert sc.median_rotation_error == pytest.approx(0.0, abs=1e-6)  # nan left out
    d = sc.to_dict()
    json.dumps(d, allow_nan=False)
    assert d["fragments"][1]["rms"] is None and d["n_correct"] == 5
    assert "no" in sc.summary().splitlines()[4]


def test_nothing_placed(gt):
    tr = _perfect(gt)
    for f in tr["fragments"]:
        f["placed"] = False
    sc = metrics.score_assembly(gt, tr)
    assert sc.part_accuracy == 0.0 and sc.anchor is None and sc.n_placed == 0
    assert math.isnan(sc.median_rotation_error)
    json.dumps(sc.to_dict(), allow_nan=False)


def test_best_anchor_is_the_largest_consistent_group(gt):
    """Pieces 0, 1 in one frame, 2..5 in another: the group of four wins."""
    s1, s2 = _rigid(6), _rigid(7)
    tr = _perfect(gt, s2)
    for k in (0, 1):
        tr["fragments"][k]["transform"] = (s1 @ np.asarray(gt["pieces"][k]["pose"])).tolist()
    sc = metrics.score_assembly(gt, tr)
    assert sc.correct.tolist() == [False, False, True, True, True, True]
    assert sc.anchor == "piece_02"


def test_misplaced_is_judged_inside_each_component(gt):
    """Two frames: as two components nothing is misplaced; as one, the smaller group is."""
    s1, s2 = _rigid(6), _rigid(7)
    tr = _perfect(gt, s2)
    for k in (0, 1):
        tr["fragments"][k]["transform"] = (s1 @ np.asarray(gt["pieces"][k]["pose"])).tolist()
    assert metrics.score_assembly(gt, tr).misplaced.tolist() == [True, True] + [False] * 4
    for k in (0, 1):
        tr["fragments"][k]["component"] = 1
    sc = metrics.score_assembly(gt, tr)
    assert not sc.misplaced.any() and sc.part_accuracy == pytest.approx(4 / 6)
    assert sc.to_dict()["n_misplaced"] == 0


@pytest.mark.parametrize("shift, bad", [(0.03, False), (0.049, False), (0.051, True),
                                        (0.3, True)])
def test_misplaced_bar_is_five_percent_of_the_diameter(gt, shift, bad):
    tr = _perfect(gt, _rigid(9))
    t = np.asarray(tr["fragments"][3]["transform"])
    t[:3, 3] += [0.0, 0.0, shift * gt["diameter"]]
    tr["fragments"][3]["transform"] = t.tolist()
    sc = metrics.score_assembly(gt, tr)
    assert sc.misplaced.tolist() == [False] * 3 + [bad] + [False] * 2
    assert not sc.correct[3]
    assert sc.to_dict()["fragments"][3]["misplaced"] is bad


def test_components_without_the_key_or_as_numpy_integers(gt):
    """No 'component': all placed fragments are one; numpy integers are integers."""
    s1, s2 = _rigid(6), _rigid(7)
    tr = _perfect(gt, s2)
    for k in (0, 1):
        tr["fragments"][k]["transform"] = (s1 @ np.asarray(gt["pieces"][k]["pose"])).tolist()
    for f in tr["fragments"]:
        del f["component"]
    assert metrics.score_assembly(gt, tr).misplaced.tolist() == [True, True] + [False] * 4
    for k, f in enumerate(tr["fragments"]):
        f["component"] = np.int64(1 if k < 2 else 0)
    assert not metrics.score_assembly(gt, tr).misplaced.any()


def test_order_of_fragments_does_not_matter(gt):
    tr = _perfect(gt, _rigid(8))
    t = np.asarray(tr["fragments"][3]["transform"])
    t[:3, 3] += 5.0
    tr["fragments"][3]["transform"] = t.tolist()
    a = metrics.score_assembly(gt, tr)
    tr["fragments"] = tr["fragments"][::-1] + [{"name": "extra", "transform": np.eye(4).tolist(),
                                                "placed": True}]
    b = metrics.score_assembly(gt, tr)
    assert a.to_dict() == b.to_dict()


def test_missing_fragment_names_the_source(gt):
    tr = _perfect(gt)
    del tr["fragments"][3]
    with pytest.raises(InputError, match=r"run/transforms.json: no fragment named 'piece_03'"):
        metrics.score_assembly(gt, tr, source="run/transforms.json")


@pytest.mark.parametrize(("mutate", "msg"), [
    (lambda tr: tr.pop("fragments"), r"t.json: expected a 'fragments' list"),
    (lambda tr: tr["fragments"][0].pop("name"), r"t.json: fragments\[0\] has no 'name'"),
    (lambda tr: tr["fragments"][0].update(transform=[[1, 0], [0, 1]]),
     r"t.json: transform of piece_00: expected a finite array of shape \(4, 4\), got \(2, 2\)"),
    (lambda tr: tr["fragments"][1].update(placed="no"),
     r"t.json: 'placed' of piece_01 must be true or false, got 'no'"),
    (lambda tr: tr["fragments"][0].update(transform="x"),
     r"t.json: transform of piece_00: expected a numeric array"),
    (lambda tr: tr["fragments"][2].update(component="a"),
     r"t.json: 'component' of piece_02 must be an integer, got 'a'"),
])
def test_bad_transforms(gt, mutate, msg):
    tr = _perfect(gt)
    mutate(tr)
    with pytest.raises(InputError, match=msg):
        metrics.score_assembly(gt, tr, source="t.json")


def test_bad_ground_truth():
    with pytest.raises(InputError, match="ground truth: expected keys 'diameter' and 'pieces'"):
        metrics.score_assembly({"pieces": []}, {"fragments": []})


# ---------------------------------------------------------------------------- CLI end to end


def test_cli_synth_then_score(tmp_path, capsys):
    out = tmp_path / "v"
    assert main(["synth", str(out), "--shape", "lobed", "--pieces", "5", "--points", "4000",
                 "--noise", "0.002", "--seed", "9"]) == 0
    gt = json.loads((out / "ground_truth.json").read_text())
    good = tmp_path / "good.json"
    good.write_text(json.dumps(_perfect(gt, _rigid(10))))
    capsys.readouterr()
    assert main(["score", str(out / "ground_truth.json"), str(good), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert d["part_accuracy"] == 1.0 and d["median_rotation_error_deg"] < 1e-6
    assert d["rmse_translation_error"] < 1e-9
    # identity S, human summary
    good.write_text(json.dumps(_perfect(gt)))
    assert main(["score", str(out / "ground_truth.json"), str(good)]) == 0
    assert "part accuracy 1.000 (5/5 correct" in capsys.readouterr().out
    # one moved
    tr = _perfect(gt, _rigid(11))
    tr["fragments"][0]["transform"] = (np.asarray(tr["fragments"][0]["transform"])
                                       @ _about_centroid(gt["pieces"][0], 10.0)).tolist()
    bad = tmp_path / "moved.json"
    bad.write_text(json.dumps(tr))
    assert main(["score", str(out / "ground_truth.json"), str(bad), "--json"]) == 0
    d = json.loads(capsys.readouterr().out)
    assert [f["correct"] for f in d["fragments"]] == [False, True, True, True, True]
    assert d["fragments"][0]["rotation_error_deg"] == pytest.approx(10.0)
    # missing fragment: exit status 2, message names the file and the fragment
    del tr["fragments"][2]
    bad.write_text(json.dumps(tr))
    assert main(["score", str(out / "ground_truth.json"), str(bad)]) == 2
    err = capsys.readouterr().err
    assert "moved.json: no fragment named 'piece_02'" in err


# ---------------------------------------------------------------------------- boundary_prf


def test_boundary_prf_analytic():
    pts = np.c_[np.arange(20.0), np.zeros(20), np.zeros(20)]  # unit spacing on a line
    assert metrics.boundary_prf(np.arange(10), np.arange(10), pts, tol=0.5) == (1.0, 1.0, 1.0)
    p, r, f = metrics.boundary_prf(np.arange(5, 15), np.arange(10), pts, tol=0.5)
    assert (p, r, f) == (0.5, 0.5, 0.5)
    # tolerance one step: 5..15 predicted vs 0..9 true -> predicted 5..10 hit (6/11),
    # true 4..9 recalled (6/10)
    p, r, f = metrics.boundary_prf(np.arange(5, 16), np.arange(10), pts, tol=1.0)
    assert p == pytest.approx(6 / 11) and r == pytest.approx(6 / 10)
    assert f == pytest.approx(2 * p * r / (p + r))
    # duplicates ignored; empty sets
    assert metrics.boundary_prf([1, 1, 2], [1, 2], pts, tol=0.1) == (1.0, 1.0, 1.0)
    assert metrics.boundary_prf([], [], pts, tol=1.0) == (1.0, 1.0, 1.0)
    assert metrics.boundary_prf([], [1], pts, tol=1.0) == (0.0, 0.0, 0.0)


def test_boundary_prf_brute_force():
    rng = np.random.default_rng(0)
    pts = rng.uniform(0, 10, size=(400, 3))
    pred, true = rng.choice(400, 60, replace=False), rng.choice(400, 80, replace=False)
    d = np.linalg.norm(pts[pred][:, None] - pts[true][None], axis=-1)
    tol = 1.5
    p, r, f = metrics.boundary_prf(pred, true, pts, tol=tol)
    assert p == pytest.approx(np.mean(d.min(axis=1) <= tol))
    assert r == pytest.approx(np.mean(d.min(axis=0) <= tol))
    # order of the indices does not matter
    assert metrics.boundary_prf(pred[::-1], true[::-1], pts, tol=tol) == (p, r, f)


def test_boundary_prf_on_the_synthetic_truth():
    v = synth.make_broken_vessel(shape="bowl", pieces=4, points=4000, seed=2)
    rec, (_, pts) = v.ground_truth["pieces"][0], v.pieces[0]
    true = np.asarray(rec["boundary_indices"])
    h = v.ground_truth["h"]
    assert metrics.boundary_prf(true, true, pts, tol=h) == (1.0, 1.0, 1.0)
    # the interior points far from the border are all false positives
    far = np.setdiff1d(np.arange(len(pts)), true)
    d = cKDTree(pts[true]).query(pts[far])[0]
    p, r, _ = metrics.boundary_prf(far[d > 2 * h], true, pts, tol=h)
    assert p == 0.0 and r == 0.0


@pytest.mark.parametrize(("args", "msg"), [
    (([0, 99], [0]), r"predicted_indices: indices must lie in \[0, 20\), got \[0, 99\]"),
    (([0], [-1]), r"true_indices: indices must lie in \[0, 20\)"),
    (([0.5], [0]), r"predicted_indices: expected a 1-D array of integer indices"),
])
def test_boundary_prf_bad_input(args, msg):
    pts = np.zeros((20, 3))
    with pytest.raises(InputError, match=msg):
        metrics.boundary_prf(*args, pts, tol=1.0)
    with pytest.raises(InputError, match="tol: expected a positive distance"):
        metrics.boundary_prf([0], [0], pts, tol=0.0)
