"""Tests of refit3d.report: the output files of a reassembly and the HTML report.

The input is a real synthetic broken vessel (refit3d.synth) with its ground-truth poses, and
seam curves fitted (refit3d.curve.fit_curve) along the true borders between pieces, packed
into the pipeline's result types without running the pipeline. The browser test opens
report.html in a real headless Chromium (Debian packages chromium, chromium-driver;
Python package selenium) and is skipped, saying why, where they are missing.
"""

from __future__ import annotations

import base64
import io as _io
import json
import os
import re
import shutil
import subprocess
from dataclasses import replace

import numpy as np
import pytest
from plyfile import PlyData
from scipy.spatial import cKDTree

from refit3d import io, metrics, report, synth
from refit3d.colors import palette
from refit3d.curve import fit_curve
from refit3d.pipeline import FragmentFeatures, Join, Reassembly

ODD_NAME = 'odd <b>&"name"</b>'
ODD_ESCAPED = "odd &lt;b&gt;&amp;&quot;name&quot;&lt;/b&gt;"
OUTPUTS = {"transforms.json", "assembled.ply", "report.html", "before.png", "after.png"}


def _apply(T, p):
    return p @ np.asarray(T)[:3, :3].T + np.asarray(T)[:3, 3]


def _seam_polyline(obj_a: np.ndarray, obj_b: np.ndarray, h: float) -> np.ndarray:
    """Ordered polyline (object frame) through a's points next to b: PCA order, binned."""
    near = obj_a[cKDTree(obj_b).query(obj_a, distance_upper_bound=1.5 * h)[0] < np.inf]
    c = near - near.mean(axis=0)
    axis = np.linalg.svd(c, full_matrices=False)[2][0]
    t = c @ axis
    edges = np.linspace(t.min(), t.max(), max(8, len(near) // 6) + 1)
    which = np.clip(np.searchsorted(edges, t) - 1, 0, len(edges) - 2)
    return np.array([near[which == k].mean(axis=0) for k in range(len(edges) - 1)
                     if np.any(which == k)])


@pytest.fixture(scope="module")
def case():
    """Three vessel pieces at their true poses + one unplaced oddly named fragment."""
    v = synth.make_broken_vessel(shape="bowl", pieces=3, points=6000, seed=1)
    gt = v.ground_truth
    h = gt["h"]
    frags = [io.Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces]
    rng = np.random.default_rng(3)
    frags.append(io.Fragment(name=ODD_NAME, file=ODD_NAME + ".xyz",
                             points=rng.normal(size=(150, 3)) * 5.0))
    F = len(frags)
    poses = np.stack([np.asarray(r["pose"]) for r in gt["pieces"]] + [np.eye(4)])
    placed = np.array([True, True, True, False])
    obj = [_apply(poses[i], frags[i].points) for i in range(3)]
    curves: list[list] = [[] for _ in range(F)]
    joins = []
    for a, b in ((0, 1), (0, 2), (1, 2)):
        poly = _seam_polyline(obj[a], obj[b], h)
        inv_a, inv_b = np.linalg.inv(poses[a]), np.linalg.inv(poses[b])
        ca = fit_curve(_apply(inv_a, poly), closed=False, h=h, smoothing=0)
        cb = fit_curve(_apply(inv_b, poly[::-1]), closed=False, h=h, smoothing=0)  # reversed
        curves[a].append(ca)
        curves[b].append(cb)
        pa, pb = _apply(poses[a], ca.points), _apply(poses[b], cb.points)
        d, j = cKDTree(pb).query(pa)
        keep = d < 2 * h
        pairs = np.column_stack([np.flatnonzero(keep), j[keep]]).astype(np.int64)
        m, n = len(ca.s), len(cb.s)
        joins.append(Join(
            a=a, b=b, curve_a=len(curves[a]) - 1, curve_b=len(curves[b]) - 1,
            transform=inv_a @ poses[b], score=float(len(pairs)), lcs_length=len(pairs),
            similarity=len(pairs) / min(m, n), m=m, n=n, pairs=pairs,
            rms=float(np.sqrt(np.mean(d[keep] ** 2))), seam_length=float(ca.length),
            accepted=True, reason="residual within 2 h", evidence={"rms_h": 0.3}))
    rejected = [replace(joins[2], accepted=False, reason="rms < 2 h but surfaces overlap & cross",
                        score=-1.0),
                replace(joins[2], reason="not used by the assembly", score=5.0)]
    feats = [FragmentFeatures(name=f.name, h=h, normals=np.zeros_like(f.points),
                              boundary_indices=np.zeros(0, np.int64), contours=[],
                              curves=curves[i]) for i, f in enumerate(frags)]
    result = Reassembly(
        names=[f.name for f in frags], files=[f.file for f in frags], poses=poses,
        placed=placed, component=np.array([0, 0, 0, 1]), joins=joins[:2], rejected=rejected,
        features=feats, params={"k": 12, "sigma": None, "h": h, "eps": np.float64(0.1)},
        timings={"boundary": 0.5, "match": np.float64(1.25)},
        warnings=["scanned <coarsely> & more"])
    score = metrics.score_assembly(gt, result.transforms_dict(), source="test")
    return {"frags": frags, "result": result, "score": score, "gt": gt, "h": h}


@pytest.fixture(scope="module")
def out(case, tmp_path_factory):
    d = tmp_path_factory.mktemp("report") / "out"  # does not exist yet: created
    report.write_outputs(d, case["frags"], case["result"], score=case["score"],
                         ground_truth=case["gt"])
    return d


def _embedded(html: str) -> dict:
    m = re.search(r'<script type="application/json" id="refit3d-data">(.*?)</script>', html, re.S)
    assert m
    return json.loads(m.group(1))


def _unpack(view: dict, key: str, n: int) -> np.ndarray:
    if n == 0:
        return np.zeros((0, 3))
    q = np.frombuffer(base64.b64decode(view[key]), dtype="<u2").reshape(n, 3)
    return np.asarray(view["lo"]) + q / 65535.0 * np.asarray(view["ext"])


# ---------------------------------------------------------------------------- files


def test_all_files_written_and_no_temporaries(out):
    assert {p.name for p in out.iterdir()} == OUTPUTS
    for name in OUTPUTS:
        assert (out / name).stat().st_size > 0


def test_transforms_json_is_the_contract(out, case):
    r = case["result"]
    doc = json.loads((out / "transforms.json").read_text())
    assert set(doc) == {"fragments", "joins", "parameters", "warnings", "score"}
    assert doc["warnings"] == r.warnings
    assert [f["name"] for f in doc["fragments"]] == r.names
    assert [f["file"] for f in doc["fragments"]] == r.files
    for f, T, p, c in zip(doc["fragments"], r.poses, r.placed, r.component, strict=True):
        assert set(f) == {"name", "file", "transform", "placed", "component"}
        np.testing.assert_allclose(np.array(f["transform"]), T, rtol=0, atol=1e-12)
        assert f["placed"] is bool(p) and f["component"] == int(c)
    assert len(doc["joins"]) == 2 and doc["joins"][0]["a"] == r.names[0]
    np.testing.assert_allclose(doc["joins"][1]["transform"], r.joins[1].transform, atol=1e-12)
    assert doc["parameters"]["eps"] == 0.1 and doc["parameters"]["sigma"] is None
    assert doc["score"] == case["score"].to_dict()
    assert doc["score"]["part_accuracy"] == 1.0  # the true poses
    json.loads((out / "transforms.json").read_text(), parse_constant=pytest.fail)  # strict JSON


def test_jsonable_makes_strict_json():
    got = report._jsonable({"a": np.float64("nan"), "b": [np.int64(2), np.bool_(True)],
                            "c": np.arange(2.0), 3: (float("inf"), None, "x")})
    assert got == {"a": None, "b": [2, True], "c": [0.0, 1.0], "3": [None, None, "x"]}
    json.dumps(got, allow_nan=False)


def test_assembled_ply_holds_placed_points_at_their_poses(out, case):
    r, frags = case["result"], case["frags"]
    got = io.read_fragment(out / "assembled.ply")
    placed = np.flatnonzero(r.placed)
    assert len(got.points) == sum(len(frags[i].points) for i in placed)
    want = np.vstack([_apply(r.poses[i], frags[i].points) for i in placed])
    np.testing.assert_allclose(got.points, want, rtol=0, atol=1e-9)
    v = PlyData.read(str(out / "assembled.ply"))["vertex"].data
    rgb = np.column_stack([v["red"], v["green"], v["blue"]])
    want_rgb = np.vstack([np.repeat(palette(len(frags))[i][None], len(frags[i].points), axis=0)
                          for i in placed])
    np.testing.assert_array_equal(rgb, want_rgb)
    # the pieces at their true poses rebuild the vessel: a seam point has a mate nearby
    pa = _apply(r.poses[0], frags[0].points)
    pb = _apply(r.poses[1], frags[1].points)
    assert np.median(cKDTree(pb).query(pa)[0]) > 10 * case["h"]  # most of a is not at the seam
    assert cKDTree(pb).query(pa)[0].min() < case["h"]


def test_pngs_are_images_with_content(out):
    import matplotlib.image as mpimg

    for name in ("before.png", "after.png"):
        img = mpimg.imread(out / name)
        assert img.ndim == 3 and img.shape[0] > 300 and img.shape[1] > 300
        rgb = np.round(img[..., :3] * 255).astype(np.uint8).reshape(-1, 3)
        assert len(np.unique(rgb, axis=0)) > 50
        assert np.mean(rgb.min(axis=1) < 200) > 0.01  # not a blank white page


def test_no_files_for_an_empty_assembly(tmp_path, case):
    r = replace(case["result"], placed=np.zeros(4, bool), joins=[], rejected=[])
    report.write_outputs(tmp_path, case["frags"], r)
    assert len(PlyData.read(str(tmp_path / "assembled.ply"))["vertex"].data) == 0
    doc = json.loads((tmp_path / "transforms.json").read_text())
    assert "score" not in doc and all(not f["placed"] for f in doc["fragments"])
    html = (tmp_path / "report.html").read_text(encoding="utf-8")
    assert "no accepted joins" in html and "not scored" in html


def test_mismatched_fragments_raise(tmp_path, case):
    with pytest.raises(ValueError, match="fragments: 3 given but the result has 4 poses"):
        report.write_outputs(tmp_path, case["frags"][:3], case["result"])
    with pytest.raises(ValueError, match="fragment 0 is 'piece_01' but the result names it"):
        report.write_outputs(tmp_path, case["frags"][1:2] + case["frags"][:1] + case["frags"][2:],
                             case["result"])
    assert not any(tmp_path.iterdir())


# ---------------------------------------------------------------------------- HTML


def test_html_tables_and_escaping(out, case):
    r = case["result"]
    html = (out / "report.html").read_text(encoding="utf-8")
    assert html.count('class="join-row"') == len(r.joins) + len(r.rejected)
    joins_table = html[html.index('id="joins-table"'):html.index('id="rejected-table"')]
    for j in r.joins:
        row = re.search(rf"<td>{j.lcs_length}</td><td>{j.similarity:.3g}</td>", joins_table)
        assert row, f"no row with LCS {j.lcs_length} and xi {j.similarity:.3g}"
        assert f"<td>{j.m}</td>" in joins_table and f"<td>{j.n}</td>" in joins_table
    for head in ("curve 1", "feature points", "curve 2", "LCS length", "similarity &xi;",
                 "residual rms", "seam length", "verdict"):
        assert f"<th>{head}</th>" in html
    assert "piece_00 C1" in joins_table and "piece_02 C1" in joins_table
    rejected = html[html.index('id="rejected-table"'):]
    assert "rms &lt; 2 h but surfaces overlap &amp; cross" in rejected
    assert 'class="rejected">rejected' in rejected
    assert 'class="unused">verified, unused' in rejected
    assert rejected.index("not used by the assembly") < rejected.index("overlap")  # by score
    # names escaped everywhere, never raw (the embedded JSON escapes < > & too)
    assert ODD_ESCAPED in html and ODD_NAME not in html and '<b>&"' not in html
    scores = html[html.index('id="score-per-fragment"'):html.index('id="view"')]
    assert scores.count("<tr>") == 1 + len(r.names)  # header + every fragment, matched by name
    assert "<th>rotation_error_deg</th>" in scores and ODD_ESCAPED in scores
    assert 'part accuracy <b>1</b>' in html
    assert 'id="params-table"' in html and "<th>eps</th><td>0.1</td>" in html
    assert 'id="timings-table"' in html and "<th>total</th><td>1.75</td>" in html
    assert html.count('<svg class="profile"') == 2 * len(r.joins)  # kappa and tau per join
    assert "How to read this report" in html
    assert "<strong>Warning:</strong> scanned &lt;coarsely&gt; &amp; more." in html
    # the outline of each fragment in spacings: the longest of its curves (two seams each)
    frag = html[html.index('id="fragments"'):]
    assert "outline / h</th>" in frag
    for ft in r.features[:3]:
        L = max(c.length for c in ft.curves) / case["h"]
        assert ft.outline_h == pytest.approx(L) and f"<td>{L:.0f}</td>" in frag


def test_html_is_self_contained(out):
    html = (out / "report.html").read_text(encoding="utf-8")
    assert "http://" not in html and "https://" not in html and "//cdn" not in html
    assert not re.search(r"<script[^>]*\bsrc=", html)
    assert not re.search(r"<link\b", html)
    assert not re.search(r"""(src|href)\s*=\s*["']?(?!#)[a-z]+:""", html)
    size = (out / "report.html").stat().st_size
    assert size < 2_000_000


def test_embedded_views_match_the_poses_and_seams(out, case):
    r, frags, h = case["result"], case["frags"], case["h"]
    data = _embedded((out / "report.html").read_text(encoding="utf-8"))
    assert data["names"] == r.names and data["placed"] == [bool(p) for p in r.placed]
    assert data["colors"] == palette(len(frags)).tolist()
    total = sum(v["n"] for v in data["views"].values())
    assert 0 < total <= 2 * report.MAX_VIEW_POINTS
    for key, assembled in (("scanned", False), ("assembled", True)):
        v = data["views"][key]
        pts = _unpack(v, "pts", v["n"])
        ids = np.frombuffer(base64.b64decode(v["ids"]), dtype="<u2")
        assert set(ids.tolist()) == set(range(len(frags)))  # every fragment drawn
        seams = _unpack(v, "seams", v["ns"])
        # seam blocks: [a of join 1, b of join 1, a of join 2, b of join 2]
        sizes = [len(j.pairs) for j in r.joins for _ in (0, 1)]
        assert v["ns"] == sum(sizes)
        blocks = np.split(seams, np.cumsum(sizes)[:-1])
        for k in range(len(r.joins)):
            gap = np.linalg.norm(blocks[2 * k] - blocks[2 * k + 1], axis=1)
            if assembled:
                assert np.median(gap) < 2 * h  # the two sides of a seam meet
            else:
                assert np.median(gap) > 5 * h  # laid apart as scanned
        # every fragment is drawn rigidly: its own (scanned) or posed (assembled) points,
        # subsampled and moved by one translation, shared by a whole assembly component
        tol = 2e-5 * np.linalg.norm(v["ext"])  # 16-bit quantization
        shift = {}
        for i, f in enumerate(frags):
            mine = pts[ids == i]
            src = f.points[report._even_indices(len(f.points), len(mine))]
            if assembled and r.placed[i]:
                src = _apply(r.poses[i], src)
            off = mine - src
            np.testing.assert_allclose(off, np.broadcast_to(off[0], off.shape), atol=tol)
            shift[i] = off[0]
        if assembled:
            np.testing.assert_allclose(shift[1], shift[0], atol=tol)
            np.testing.assert_allclose(shift[2], shift[0], atol=tol)
        lo = [pts[ids == i].min(axis=0) for i in range(len(frags))]
        hi = [pts[ids == i].max(axis=0) for i in range(len(frags))]
        units = [[0, 1, 2], [3]] if assembled else [[0], [1], [2], [3]]
        for x in range(len(units)):  # laid apart: bounding boxes of the units are disjoint
            for y in range(x + 1, len(units)):
                lx, hx = np.min([lo[i] for i in units[x]], 0), np.max([hi[i] for i in units[x]], 0)
                ly, hy = np.min([lo[i] for i in units[y]], 0), np.max([hi[i] for i in units[y]], 0)
                assert np.any((hx < ly) | (hy < lx)), (key, units[x], units[y])


# ---------------------------------------------------------------------------- re-running


def test_rerun_replaces_files_atomically(tmp_path, case):
    in_dir = tmp_path / "in"
    for f in case["frags"][:3]:
        io.write_ply(in_dir / f.file, f.points)
    before_in = {p.name: p.stat().st_mtime_ns for p in in_dir.iterdir()}
    frags = io.read_folder(in_dir)
    r = replace(case["result"], names=case["result"].names[:3], files=case["result"].files[:3],
                poses=case["result"].poses[:3], placed=case["result"].placed[:3],
                component=case["result"].component[:3], features=case["result"].features[:3],
                rejected=[])
    out_dir = tmp_path / "out"
    report.write_outputs(out_dir, frags, r)
    inodes = {p.name: p.stat().st_ino for p in out_dir.iterdir()}
    first = (out_dir / "transforms.json").read_text()
    r2 = replace(r, joins=r.joins[:1])
    report.write_outputs(out_dir, frags, r2)
    assert {p.name for p in out_dir.iterdir()} == OUTPUTS  # no temporaries left
    for p in out_dir.iterdir():  # replaced by rename, not rewritten in place
        assert p.stat().st_ino != inodes[p.name], p.name
    doc = json.loads((out_dir / "transforms.json").read_text())
    assert len(doc["joins"]) == 1 and len(json.loads(first)["joins"]) == 2
    assert (out_dir / "report.html").read_text(encoding="utf-8").count('class="join-row"') == 1
    assert {p.name: p.stat().st_mtime_ns for p in in_dir.iterdir()} == before_in


def test_failed_write_keeps_previous_files(tmp_path, case, monkeypatch):
    report.write_outputs(tmp_path, case["frags"], case["result"])
    old = (tmp_path / "report.html").read_bytes()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(report, "_html", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        report.write_outputs(tmp_path, case["frags"], case["result"])
    assert (tmp_path / "report.html").read_bytes() == old
    assert not [p for p in tmp_path.iterdir() if p.name.endswith(".tmp")]


# ---------------------------------------------------------------------------- browser

_CHROMIUM_ARGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--no-first-run", "--disable-component-update", "--disable-sync",
                  "--disable-dev-shm-usage", "--hide-scrollbars", "--window-size=1280,1400")


def _chromium() -> str:
    chromium = shutil.which("chromium") or shutil.which("chromium-browser")
    if chromium is None:
        pytest.skip("headless Chromium not installed (Debian: apt-get install -y chromium)")
    return chromium


def _run_chromium(tmp_path, url: str, *args: str) -> subprocess.CompletedProcess:
    profile = tmp_path / f"profile-{len(list(tmp_path.glob('profile-*')))}"
    cmd = [_chromium(), *_CHROMIUM_ARGS, f"--user-data-dir={profile}", "--enable-logging=stderr",
           "--v=0", "--virtual-time-budget=5000", *args, url]
    return subprocess.run(cmd, capture_output=True, text=True, timeout=120, check=False)


def test_report_in_headless_chromium_command_line(out, tmp_path):
    """Chromium alone (no WebDriver): console errors, the DOM after scripts ran, a screenshot.

    The same page with a throwing script is the control: its error must show in the log,
    and its views stay empty, so its screenshot has far fewer coloured pixels.
    """
    broken = tmp_path / "broken.html"
    broken.write_text((out / "report.html").read_text(encoding="utf-8").replace(
        '"use strict";', '"use strict"; null.refit3dBroken();', 1), encoding="utf-8")
    runs, coloured = {}, {}
    for name, page in (("good", (out / "report.html").resolve()), ("broken", broken)):
        shot = tmp_path / f"{name}.png"  # a tall window holds the two views
        res = _run_chromium(tmp_path, page.as_uri(), "--dump-dom", f"--screenshot={shot}",
                            "--window-size=1280,2400")
        assert res.returncode == 0 and shot.is_file(), res.stderr[-2000:]
        px = _pixels(shot.read_bytes()).reshape(-1, 3).astype(int)
        coloured[name] = np.mean(px.max(axis=1) - px.min(axis=1) > 60)
        runs[name] = (res, px)
    dom, px = runs["good"]
    console = [ln for ln in dom.stderr.splitlines() if ":CONSOLE" in ln]
    assert not console, console  # the page logs nothing: no uncaught error, no warning
    body = re.search(r"<body[^>]*>", dom.stdout)
    assert body and 'data-viewer-ready="2"' in body.group(0), body  # both views drew
    for el in ('<canvas id="view-scanned"', '<canvas id="view-assembled"',
               '<table id="joins-table"', '<table id="rejected-table"'):
        assert el in dom.stdout
    assert dom.stdout.count("<label>") >= 4 + 2  # the legend the script built + 2 toggles
    assert len(np.unique(px, axis=0)) > 200
    bad = runs["broken"][0]
    assert any("refit3dBroken" in ln for ln in bad.stderr.splitlines() if ":CONSOLE" in ln)
    assert "data-viewer-ready" not in re.search(r"<body[^>]*>", bad.stdout).group(0)
    # about 1 % of this window against 0.25 % (legend swatches, profile curves) when broken
    assert coloured["good"] - coloured["broken"] > 0.004, coloured
    assert coloured["good"] > 2 * coloured["broken"], coloured


def _browser(tmp_path):
    chromium = _chromium()
    driver = shutil.which("chromedriver")
    if driver is None:
        pytest.skip("chromedriver not installed (Debian: apt-get install -y chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.service import Service

    opts = webdriver.ChromeOptions()
    opts.binary_location = chromium
    for a in _CHROMIUM_ARGS:
        opts.add_argument(a)
    opts.add_argument(f"--user-data-dir={tmp_path / 'chromium-profile'}")
    opts.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    return webdriver.Chrome(service=Service(executable_path=driver), options=opts)


def _pixels(png: bytes) -> np.ndarray:
    import matplotlib.image as mpimg

    img = mpimg.imread(_io.BytesIO(png), format="png")
    return np.round(img[..., :3] * 255).astype(np.uint8)


def test_report_in_headless_chromium(out, case, tmp_path):
    """Through WebDriver: the browser log, elements, element screenshots, a mouse drag."""
    _chromium()
    pytest.importorskip("selenium", reason="selenium not installed (pip install selenium)")
    from selenium.webdriver.common.action_chains import ActionChains
    from selenium.webdriver.common.by import By
    from selenium.webdriver.support.ui import WebDriverWait

    drv = _browser(tmp_path)
    try:
        drv.get((out / "report.html").resolve().as_uri())
        WebDriverWait(drv, 30).until(lambda d: d.execute_script(
            "return document.body.getAttribute('data-viewer-ready')") == "2")
        errors = [e for e in drv.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
        assert not errors, errors
        # the table, with one row per accepted join; the legend with every fragment
        rows = drv.find_elements(By.CSS_SELECTOR, "#joins-table tr.join-row")
        assert len(rows) == len(case["result"].joins)
        assert "piece_00 C1" in rows[0].text
        labels = drv.find_elements(By.CSS_SELECTOR, "#legend label")
        assert [x.text for x in labels][-1] == ODD_NAME + " (not placed)"
        shots = {}
        for cid in ("view-scanned", "view-assembled"):
            el = drv.find_element(By.ID, cid)
            assert el.size["width"] > 300 and el.size["height"] > 300
            drv.execute_script("arguments[0].scrollIntoView()", el)
            px = _pixels(el.screenshot_as_png)
            shots[cid] = px
            flat = px.reshape(-1, 3)
            assert len(np.unique(flat, axis=0)) > 100, cid  # many distinct colours
            assert np.mean(flat.min(axis=1) < 230) > 0.02, cid  # points drawn, not blank
            dark = np.mean(flat.max(axis=1) < 40)  # the black seams
            assert dark > 1e-4, cid
        # dragging rotates the view: the pixels change, still without errors
        el = drv.find_element(By.ID, "view-assembled")
        ActionChains(drv).move_to_element(el).click_and_hold().move_by_offset(80, 30) \
            .release().perform()
        drv.execute_script("return new Promise(r => requestAnimationFrame(() => r()))")
        moved = _pixels(el.screenshot_as_png)
        assert moved.shape == shots["view-assembled"].shape
        assert np.mean(np.any(moved != shots["view-assembled"], axis=2)) > 0.01
        assert not [e for e in drv.get_log("browser") if e["level"] in ("SEVERE", "ERROR")]
        drv.save_screenshot(str(tmp_path / "page.png"))
        if os.environ.get("REFIT3D_KEEP_SCREENSHOT"):
            shutil.copy(tmp_path / "page.png", os.environ["REFIT3D_KEEP_SCREENSHOT"])
        # the harness itself: a page whose script throws is caught by the log check
        broken = tmp_path / "broken.html"
        broken.write_text((out / "report.html").read_text(encoding="utf-8").replace(
            '"use strict";', '"use strict"; null.refit3dBroken();', 1), encoding="utf-8")
        drv.get(broken.as_uri())
        WebDriverWait(drv, 30).until(lambda d: d.execute_script(
            "return document.readyState") == "complete")
        logs = [e for e in drv.get_log("browser") if e["level"] == "SEVERE"]
        assert any("refit3dBroken" in e["message"] for e in logs), logs
        assert drv.execute_script(
            "return document.body.getAttribute('data-viewer-ready')") is None
    finally:
        drv.quit()
