"""Placing left-out fragments against an assembled component's free outline (refit3d.place)."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from _helpers import make_join
from refit3d import joins, pipeline, place, synth
from refit3d.assemble import pose_disagreement
from refit3d.io import Fragment


def _square_outline(x0: float, size: float = 20.0, step: float = 0.5) -> np.ndarray:
    """The outline of the square [x0, x0 + size] x [0, size] in z = 0, stations `step` apart
    (counter-clockwise from its lower left corner)."""
    s = np.arange(0.0, size, step)
    sides = [np.column_stack([x0 + s, 0 * s]), np.column_stack([x0 + size + 0 * s, s]),
             np.column_stack([x0 + size - s, size + 0 * s]),
             np.column_stack([x0 + 0 * s, size - s])]
    xy = np.vstack(sides)
    return np.column_stack([xy, np.zeros(len(xy))])


def _flat(stations: np.ndarray, smooth: np.ndarray) -> SimpleNamespace:
    """What free_outline reads of a fragment (refit3d.joins.MatchData's fields)."""
    g = np.arange(0.25, 20.0, 0.5)
    x, y = np.meshgrid(g, g)
    x0 = stations[:, 0].min()
    pts = np.column_stack([x.ravel() + x0, y.ravel(), np.zeros(x.size)])
    frames = np.tile(np.eye(3), (len(stations), 1, 1))
    return SimpleNamespace(edges=[stations], frames=[frames], smooth=[smooth], rim=[],
                           points=pts, normals=np.tile([0.0, 0.0, 1.0], (len(pts), 1)),
                           check_scale=1.0, crowding=1.0)


def test_free_outline_drops_the_stations_another_member_covers():
    left, right = _square_outline(0.0), _square_outline(20.0)
    smooth = np.zeros(len(left), dtype=bool)
    smooth[:10] = True  # the first 10 stations of each bottom side
    data = [_flat(left, smooth), _flat(right, smooth)]
    poses = np.tile(np.eye(4), (2, 1, 1))
    out = place.free_outline(poses, [0, 1], data, tol=0.75)
    # the shared side x = 20 (both squares' stations on it, and within 0.75 of it) is covered
    assert np.all(np.abs(out.stations[:, 0] - 20.0) > 0.75 - 1e-9)
    kept = np.vstack([left, right])
    covered = np.abs(kept[:, 0] - 20.0) <= 0.75
    assert len(out.stations) == int((~covered).sum())
    assert set(out.owner.tolist()) == {0, 1}
    # smooth flags follow their stations; the rim is unknown, so no station is on it
    assert int((~out.shaped).sum()) == int(np.r_[smooth, smooth][~covered].sum()) == 18
    assert out.off_rim.all()
    assert len(out.points) == len(data[0].points) + len(data[1].points)
    # a member moved elsewhere covers nothing
    poses[1, :3, 3] = [100.0, 0.0, 0.0]
    assert len(place.free_outline(poses, [0, 1], data, tol=0.75).stations) == 2 * len(left)


def test_outline_support_counts_the_stations_along_the_outline():
    from scipy.spatial import cKDTree

    outline = _square_outline(0.0)
    tree = cKDTree(outline)
    shift = np.eye(4)
    shift[:3, 3] = [0.0, 0.0, 50.0]
    sup = place.outline_support(np.stack([np.eye(4), shift]), outline[:40], tree, h=0.5)
    np.testing.assert_allclose(sup, [40.0, 0.0], atol=1e-9)


def _sheet_sides(wave: float, h: float = 0.5) -> tuple:
    """Two sheets meeting along y = 0 at the identity, 40 h long, 12 h wide: a placement's
    target (the sheet y < 0 as a component's outline) and the fragment (y > 0), both on
    ``z = wave sin(2 pi x / 10 h)``; the seam stations h apart."""
    x = np.arange(0.0, 40 * h, h)
    g = np.arange(0.25 * h, 12 * h, 0.5 * h)

    def sheet(sign: float) -> tuple[np.ndarray, np.ndarray]:
        X, Y = np.meshgrid(x, sign * g)
        X, Y = X.ravel(), Y.ravel()
        k = 2 * np.pi / (10 * h)
        pts = np.column_stack([X, Y, wave * np.sin(k * X)])
        nrm = np.column_stack([-wave * k * np.cos(k * X), np.zeros_like(X), np.ones_like(X)])
        return pts, nrm / np.linalg.norm(nrm, axis=1, keepdims=True)

    edge = np.column_stack([x, np.zeros_like(x), wave * np.sin(2 * np.pi * x / (10 * h))])
    frames = np.tile(np.eye(3), (len(edge), 1, 1))
    pa, na = sheet(-1.0)
    pb, nb = sheet(1.0)
    outline = place.Outline(stations=edge, frames=frames, shaped=np.ones(len(edge), bool),
                            off_rim=np.ones(len(edge), bool),
                            owner=np.zeros(len(edge), np.int64), points=pa, normals=na)
    db = SimpleNamespace(points=pb, normals=nb, edges=[edge])
    return place.target(outline, h=h), db, h


@pytest.mark.parametrize("wave, slides", [(0.0, True), (0.15, False)])
def test_a_placement_along_a_seam_without_shape_stands_only_where_the_slide_locks_it(
        wave, slides):
    from refit3d import seam

    tgt, db, h = _sheet_sides(wave)
    eb = db.edges[0]
    side_b = seam.seam_side(db.points, db.normals, eb, h=h)
    on_a, on_b, _ = joins.seam_stations(tgt.outline.stations, eb, np.eye(4),
                                        joins.SEAM_TOL_H * h)
    got, ev = place._slides(tgt, side_b, db, eb, on_a, on_b, np.eye(4), h, 25.0)
    # a straight seam on a plane, or one gently waved (0.2 h from a circle): no shape to
    # match either way; slid along itself, the plane stays on itself, the waved sheet does not
    assert ev["seam_circle_deviation_h"] < joins.MIN_SEAM_DEVIATION_H
    assert got is slides
    assert (ev["slide_departure"] >= joins.MIN_SLIDE_DEPARTURE) is not slides
    # a seam with shape (the same sheets waved 2 h, 1.2 h from a circle) is not put to the test
    tgt, db, h = _sheet_sides(1.0)
    got, ev = place._slides(tgt, side_b, db, db.edges[0], on_a, on_b, np.eye(4), h, 25.0)
    assert not got and "slide_departure" not in ev


def test_a_placement_stands_only_with_a_lead_over_its_rival():
    def p(score, runner_up):
        return place.Placement(transform=np.eye(4), score=score, verification=None,
                               runner_up=runner_up)

    assert place.PLACE_MARGIN == joins.MIN_SCORE
    # the held-out bowl's false placement (plane cuts, 12 pieces at 0.1 %, seed 0): 26.6
    # against a rival 22 h away at 17.4, within the ratio but 9.2 ahead
    assert not place.stands(p(26.6, 17.4))
    # a true one on the held-out bracket: 31.7 against 21.4, 10.3 ahead
    assert place.stands(p(31.7, 21.4))
    # the ratio still binds where the lead would do: 120 against 110
    assert not place.stands(p(120.0, 110.0))
    assert place.stands(p(25.0, 0.0)) and not place.stands(p(19.9, 0.0))
    assert not place.stands(None)


@pytest.fixture(scope="module")
def jar():
    """A jar in 8 pieces, prepared for matching as the pipeline does, with true poses."""
    v = synth.make_broken_vessel(shape="jar", pieces=8, noise=0.0005, points=20000, seed=0)
    params = pipeline.Params(jobs=1)
    frags, centres = zip(*[pipeline.centred(pipeline.surface_fragment(
        Fragment(n, f"{n}.ply", p))[0]) for n, p in v.pieces], strict=True)
    feats = [pipeline.fragment_features(f, params) for f in frags]
    data = joins.with_rims([joins.match_data(f, ft) for f, ft in zip(frags, feats, strict=True)])
    gt = {p["name"]: np.asarray(p["pose"]) for p in v.ground_truth["pieces"]}
    shift = [np.eye(4) for _ in centres]
    for s, c in zip(shift, centres, strict=True):
        s[:3, 3] = c
    poses = np.stack([gt[f.name] @ s for f, s in zip(frags, shift, strict=True)])
    degree = np.zeros(len(frags), dtype=int)
    for i, j, _ in v.ground_truth["adjacency"]:
        degree[[i, j]] += 1
    h = float(np.median([f.h for f in feats]))
    keys = [joins.content_key(f.points) for f in frags]
    return SimpleNamespace(v=v, data=data, poses=poses, h=h, keys=keys,
                           b=int(np.argmax(degree)), D=v.ground_truth["diameter"])


def _left_out(jar) -> tuple[np.ndarray, np.ndarray]:
    """The jar assembled at its true poses but for piece `jar.b`, left out (identity pose):
    ``(placed (F,) bool, poses (F, 4, 4))``."""
    placed = np.ones(len(jar.data), dtype=bool)
    placed[jar.b] = False
    start = jar.poses.copy()
    start[jar.b] = np.eye(4)
    return placed, start


def test_a_left_out_fragment_is_placed_where_its_neighbours_leave_room(jar):
    n = len(jar.data)
    placed, start = _left_out(jar)
    component = np.where(placed, 0, 1)
    poses, now, comp, found = place.place_left_out(start, placed, component, jar.data,
                                                   jar.keys, h=jar.h)
    assert now.all() and len(set(comp.tolist())) == 1
    assert [m for m, _, _ in found] == [[jar.b]]
    moved, target, p = found[0]
    assert sorted(target) == [i for i in range(n) if i != jar.b]
    assert place.stands(p) and p.score >= place.MIN_PLACE_SCORE
    assert pose_disagreement(poses[jar.b], jar.poses[jar.b], jar.data[jar.b].points) < 0.01 * jar.D
    # the inputs are not modified, and the others do not move
    assert not placed[jar.b]
    np.testing.assert_array_equal(poses[placed], jar.poses[placed])
    # the report's join: with a true neighbour, at the placed relative pose
    (j,) = pipeline._placement_joins(poses, found, jar.data, jar.keys,
                                     joins.feature_scale(jar.data), jar.h)
    neighbours = {i if k == jar.b else k for i, k, _ in jar.v.ground_truth["adjacency"]
                  if jar.b in (i, k)}
    assert j.b == jar.b and j.a in neighbours and j.accepted and j.check == "placed"
    np.testing.assert_allclose(j.transform, np.linalg.inv(poses[j.a]) @ poses[jar.b])
    assert j.score == p.score and j.seam_length > 0 and len(j.seam[0]) > 0


def test_a_fragment_of_another_vessel_finds_no_place(jar):
    plate = synth.make_broken_vessel(shape="plate", pieces=3, noise=0.0005, points=10000,
                                     seed=2)
    params = pipeline.Params(jobs=1)
    f, _ = pipeline.centred(pipeline.surface_fragment(
        Fragment("stray", "stray.ply", plate.pieces[0][1]))[0])
    stray = joins.with_rims(list(jar.data) + [joins.match_data(
        f, pipeline.fragment_features(f, params))])
    n = len(stray)
    placed = np.r_[np.ones(n - 1, dtype=bool), False]
    start = np.concatenate([jar.poses, np.eye(4)[None]])
    poses, now, comp, found = place.place_left_out(
        start, placed, np.where(placed, 0, 1), stray, jar.keys + [joins.content_key(f.points)],
        h=jar.h)
    assert not now[-1] and found == []
    np.testing.assert_array_equal(poses, start)
    assert comp.tolist() == [0] * (n - 1) + [1]


def test_two_components_are_placed_as_one_against_the_other(jar):
    from _helpers import rigid

    n = len(jar.data)
    # the vessel cut in two components by height: the upper pieces moved away as one
    z = np.array([(d.points @ p[:3, :3].T + p[:3, 3])[:, 2].mean()
                  for d, p in zip(jar.data, jar.poses, strict=True)])
    upper = z > np.median(z)
    move = rigid(5, scale=100.0)
    start = jar.poses.copy()
    start[upper] = move @ start[upper]
    component = upper.astype(np.int64)
    poses, now, comp, found = place.place_left_out(start, np.ones(n, dtype=bool), component,
                                                   jar.data, jar.keys, h=jar.h)
    assert len(found) == 1 and len(set(comp.tolist())) == 1
    moved, target, _ = found[0]
    assert sorted(moved + target) == list(range(n))
    # one rigid motion takes the whole result onto the truth
    ref = target[0]
    for i in range(n):
        rel = np.linalg.inv(poses[ref]) @ poses[i]
        true = np.linalg.inv(jar.poses[ref]) @ jar.poses[i]
        assert pose_disagreement(rel, true, jar.data[i].points) < 0.01 * jar.D


def test_placement_does_not_depend_on_the_order_of_the_fragments(jar):
    n = len(jar.data)
    placed, start = _left_out(jar)
    poses, *_ = place.place_left_out(start, placed, placed.astype(np.int64) ^ 1, jar.data,
                                     jar.keys, h=jar.h)
    perm = np.random.default_rng(3).permutation(n)
    shuffled, *_ = place.place_left_out(start[perm], placed[perm],
                                        (placed[perm]).astype(np.int64) ^ 1,
                                        [jar.data[i] for i in perm],
                                        [jar.keys[i] for i in perm], h=jar.h)
    np.testing.assert_allclose(shuffled[np.argsort(perm)], poses, atol=1e-9)


def _seams_but_b(jar, poses: np.ndarray) -> list[tuple[int, int, int, int]]:
    """``(i, k, curve of i, curve of k)`` of the true neighbours other than piece `jar.b`
    whose edges meet (within 2 h) at `poses`."""
    edges = [[e @ p[:3, :3].T + p[:3, 3] for e in d.edges]
             for d, p in zip(jar.data, poses, strict=True)]
    out = []
    for i, k, _ in jar.v.ground_truth["adjacency"]:
        contact = joins.edge_contact(edges[i], edges[k], 2.0 * jar.h)
        if jar.b not in (i, k) and contact:
            out.append((i, k, *contact[1:]))
    return out


def test_the_final_polish_pulls_a_placed_fragment_back_onto_its_seams(jar):
    # reassemble polishes every seam once more after the placements (each placement was
    # polished against its component alone, and chains of them drift): a placement's join
    # joins the component's seams. The left-out piece, placed and then knocked 1.5 degrees
    # and 0.3 % of D off, comes back; the component's joins are its true neighbours' seams.
    from dataclasses import replace

    from scipy.spatial.transform import Rotation

    placed, start = _left_out(jar)
    poses, _, _, found = place.place_left_out(start, placed, np.where(placed, 0, 1),
                                              jar.data, jar.keys, h=jar.h)
    knock = np.eye(4)  # about the piece's own centre (its frame's origin)
    knock[:3, :3] = Rotation.from_rotvec(np.radians(1.5) * np.array([0.6, 0.0, 0.8])).as_matrix()
    knock[:3, 3] = 0.003 * jar.D * np.array([0.0, 0.8, -0.6])
    off = poses.copy()
    off[jar.b] = poses[jar.b] @ knock
    (placement,) = pipeline._placement_joins(off, found, jar.data, jar.keys,
                                             joins.feature_scale(jar.data), jar.h)
    component = [replace(placement, a=i, b=k, curve_a=ci, curve_b=ck)
                 for i, k, ci, ck in _seams_but_b(jar, jar.poses)]

    def err(P: np.ndarray) -> float:  # RMS over the piece, relative to the others
        return pose_disagreement(np.linalg.inv(P[placement.a]) @ P[jar.b],
                                 np.linalg.inv(jar.poses[placement.a]) @ jar.poses[jar.b],
                                 jar.data[jar.b].points)

    def polished(P: np.ndarray) -> np.ndarray:
        return pipeline._polished_poses(P, component + [placement], jar.data, jar.keys,
                                        joins.POLISH_ITERATIONS)

    def relative(P: np.ndarray) -> np.ndarray:
        return np.linalg.inv(P[placement.a]) @ P[jar.b]

    back, optimum = polished(off), polished(jar.poses)
    assert err(off) > 0.004 * jar.D  # 0.56 % of D
    # it comes back to where the polish puts it from the true poses (0.003 % of D apart),
    # which is the seams' own optimum, 0.27 % of D from the truth
    assert pose_disagreement(relative(back), relative(optimum),
                             jar.data[jar.b].points) < 0.0005 * jar.D
    assert err(optimum) < 0.003 * jar.D


def _lifted(jar) -> np.ndarray:
    """The jar's true poses, but for piece `jar.b` lifted 1.5 D above the rest (it meets
    nothing there)."""
    lift = np.eye(4)
    lift[2, 3] = 1.5 * jar.D
    poses = jar.poses.copy()
    poses[jar.b] = lift @ poses[jar.b]
    return poses


def _rest(jar) -> list[int]:
    return sorted((i for i in range(len(jar.data)) if i != jar.b), key=jar.keys.__getitem__,
                  reverse=True)


def test_a_fragment_fits_elsewhere_only_away_from_where_it_is(jar):
    # at its true pose the placement against the rest of the jar stands where it already is
    assert place.elsewhere(jar.poses, _rest(jar), jar.b, jar.data, h=jar.h) is None
    # lifted away from its neighbours, it is placed back into the hole they leave
    p = place.elsewhere(_lifted(jar), _rest(jar), jar.b, jar.data, h=jar.h)
    assert place.stands(p)
    assert pose_disagreement(p.transform, jar.poses[jar.b], jar.data[jar.b].points) < 0.01 * jar.D


def _true_joins(jar, poses: np.ndarray) -> list[joins.Join]:
    """Joins at the relative poses of `poses` between the true neighbours other than piece
    `jar.b` whose edges meet, each scored 30."""
    return [make_join(i, k, np.linalg.inv(poses[i]) @ poses[k], 30.0, curves=(ci, ck))
            for i, k, ci, ck in _seams_but_b(jar, poses)]


@pytest.mark.parametrize("case", ["outscored", "outscores", "meets another", "two joins"])
def test_a_leaf_that_only_its_join_holds_and_fits_elsewhere_is_left_out(
        jar, monkeypatch, case):
    # piece b held 1.5 D above the jar by one join with a piece y of it: it meets nothing
    # there, and the hole its neighbours leave fits it with score p.score
    n = len(jar.data)
    poses = _lifted(jar)
    p = place.elsewhere(poses, _rest(jar), jar.b, jar.data, h=jar.h)
    y, z = _rest(jar)[:2]
    lifted = np.linalg.inv(poses[y]) @ poses[jar.b]
    leaf = make_join(y, jar.b, lifted, p.score + (1.0 if case == "outscores" else -1.0))
    used = _true_joins(jar, poses) + [leaf]
    if case == "two joins":  # a second join holds b there: it is no leaf
        used.append(make_join(z, jar.b, np.linalg.inv(poses[z]) @ poses[jar.b], 5.0))
    if case == "meets another":  # b's edge runs along z's there too (the contacts say so):
        # a contact the join's pose may have made by chance, which does not hold b (a
        # held-out dome in 6 jagged pieces, seed 0: a leaf 34 % of D off touched a third
        # fragment along 22 stations)
        contacts = joins.contacts
        monkeypatch.setattr(joins, "contacts", lambda *a: contacts(*a) + [(z, jar.b, 0, 0)])
    asm = SimpleNamespace(placed=np.ones(n, dtype=bool), component=np.zeros(n, dtype=np.int64))
    names = [f"piece_{i}" for i in range(n)]
    before = poses.copy()
    out, placed, kept, rejected = pipeline._displaced_leaves(poses, asm, used, [], jar.data,
                                                             jar.keys, names, jar.h)
    assert asm.placed.all()  # the inputs are not modified
    np.testing.assert_array_equal(poses, before)
    if case not in ("outscored", "meets another"):
        assert placed.all() and kept == used and rejected == []
        np.testing.assert_array_equal(out, poses)
        return
    assert placed.tolist() == [i != jar.b for i in range(n)]
    assert kept == used[:-1]
    (r,) = rejected
    assert (r.a, r.b, r.check, r.accepted) == (y, jar.b, "displaced", False)
    assert f"only its join with piece_{y} holds piece_{jar.b} in its component" in r.reason
    np.testing.assert_array_equal(out[jar.b], np.eye(4))
    np.testing.assert_array_equal(out[placed], poses[placed])
    # left out, it is placed back where it belongs
    final, now, _, found = place.place_left_out(out, placed, asm.component, jar.data,
                                                jar.keys, h=jar.h)
    assert now.all() and [m for m, _, _ in found] == [[jar.b]]
    assert pose_disagreement(final[jar.b], jar.poses[jar.b], jar.data[jar.b].points) < 0.01 * jar.D
