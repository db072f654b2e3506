"""The join search's pieces that need no fragment: score, exclusivity, contacts of placed edges."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from _helpers import rigid
from refit3d import joins
from refit3d.align import small_motion


def _edge(x0: float, n: int = 40) -> np.ndarray:
    """A straight edge of n stations one unit apart along y, at x = x0."""
    return np.column_stack([np.full(n, x0), np.arange(n, dtype=float), np.zeros(n)])


def test_score_rewards_seam_length_and_fill_and_halves_at_the_rms_and_step_scales():
    h = 2.0
    base = joins._score(40.0, 0.0, h, 1.0)
    assert base == pytest.approx(20.0)  # 20 spacings of seam
    assert joins._score(40.0, 0.0, h, 0.5) == pytest.approx(10.0)
    assert joins._score(40.0, joins.RMS_SCALE_H * h, h, 1.0) == pytest.approx(10.0)
    # a step between the surfaces of the floor plus STEP_SCATTER times their scatter halves
    # it; three times that divides it by 10
    scatter = 0.1 * h
    unit = joins.STEP_FLOOR_H * h + joins.STEP_SCATTER * scatter
    assert joins._score(40.0, 0.0, h, 1.0, unit, scatter) == pytest.approx(10.0)
    assert joins._score(40.0, 0.0, h, 1.0, 3 * unit, scatter) == pytest.approx(2.0)
    assert joins._score(40.0, 0.0, h, 1.0, 0.0, scatter) == pytest.approx(base)


def test_score_halves_at_a_kink_of_the_floor_plus_the_normals_tilt_from_the_scatter():
    h, tilt = 2.0, 1.5  # degrees that the scatter tilts a disc's normal
    unit = joins.BEND_FLOOR_DEG + joins.BEND_SCATTER * tilt
    assert joins._score(40.0, 0.0, h, 1.0, bend=unit, bend_noise=tilt) == pytest.approx(10.0)
    assert joins._score(40.0, 0.0, h, 1.0, bend=3 * unit, bend_noise=tilt) == pytest.approx(2.0)
    # noise-free surfaces: the floor alone
    assert joins._score(40.0, 0.0, h, 1.0, bend=joins.BEND_FLOOR_DEG) == pytest.approx(10.0)
    # surfaces that bend less across the seam than on their own sides are not discounted
    assert joins._score(40.0, 0.0, h, 1.0, bend=-5.0, bend_noise=tilt) == pytest.approx(20.0)


def test_verified_score_discounts_the_kink_only_where_continuity_was_measured():
    ev = {"fill_ok_fraction": 1.0, "surface_step_h": 0.0, "surface_noise_h": 0.0}
    flat = SimpleNamespace(seam_length=40.0, rms=0.0, evidence=ev)
    kinked = SimpleNamespace(seam_length=40.0, rms=0.0, evidence=dict(
        ev, bend_excess_deg=joins.BEND_FLOOR_DEG, normal_noise_deg=0.0))
    assert joins.verified_score(flat, 2.0) == pytest.approx(20.0)
    assert joins.verified_score(kinked, 2.0) == pytest.approx(10.0)


def test_contacts_find_edges_the_assembly_brought_together_without_a_join():
    # fragments 0-1 and 1-2 are joined; 0 and 2 end up side by side (a closed seam), 3 is
    # joined to 2 but lies far from 0
    data = [SimpleNamespace(h=1.0, edges=[_edge(0.0)]), SimpleNamespace(h=1.0, edges=[_edge(5.0)]),
            SimpleNamespace(h=1.0, edges=[_edge(0.0)]), SimpleNamespace(h=1.0, edges=[_edge(0.0)])]
    poses = np.tile(np.eye(4), (4, 1, 1))
    poses[2, 0, 3] = 0.5   # 2's edge runs 0.5 from 0's: in contact
    poses[3, 0, 3] = 30.0  # 3 is far away
    used = [SimpleNamespace(a=0, b=1), SimpleNamespace(a=1, b=2), SimpleNamespace(a=2, b=3)]
    found = joins.contacts(poses, used, data)
    assert [(i, k) for i, k, _, _ in found] == [(0, 2)]
    # a fragment of another component is never a contact, however close
    assert joins.contacts(poses, used[:1] + used[2:], data) == []


def _claim(a: int, b: int, score: float, stations_a: range, stations_b: range = range(0, 30),
           *, curve_a: int = 0) -> joins.Join:
    """An accepted join of fragment b onto a claiming the given stations of both contours."""
    return joins.Join(a=a, b=b, curve_a=curve_a, curve_b=0, transform=np.eye(4), score=score,
                      lcs_length=0, similarity=0.0, m=0, n=0,
                      pairs=np.empty((0, 2), dtype=np.int64), rms=0.0, seam_length=0.0,
                      accepted=True, reason="accepted",
                      seam=(np.array(stations_a, dtype=np.int64),
                            np.array(stations_b, dtype=np.int64)))


def _verdicts(cand: list[list[joins.Join]]) -> dict:
    names = [f"f{i}" for i in range(5)]
    return {(j.a, j.b, j.score): (j.accepted, j.evidence.get("margin"))
            for js in joins.exclusive(cand, names) for j in js}


def test_exclusive_keeps_a_clear_best_mate_and_records_its_margin():
    # f1 and f2 both claim stations 0-49 of f0's contour; f1 fits it twice as well
    v = _verdicts([[_claim(0, 1, 20.0, range(0, 50))], [_claim(0, 2, 10.0, range(5, 45))]])
    assert v[(0, 1, 20.0)] == (True, pytest.approx(10.0))
    assert v[(0, 2, 10.0)][0] is False
    out = joins.exclusive([[_claim(0, 1, 20.0, range(0, 50))],
                           [_claim(0, 2, 10.0, range(5, 45))]], ["f0", "f1", "f2"])
    assert [js[0].check for js in out] == ["accepted", "rival"]  # a soft rejection


def test_exclusive_rejects_both_claims_of_a_stretch_that_two_fragments_fit_alike():
    # a rim: f1 and f2 fit the same stretch within AMBIGUITY_RATIO: neither is evidence
    low = joins.AMBIGUITY_RATIO * 20.0 + 0.1
    v = _verdicts([[_claim(0, 1, 20.0, range(0, 50))], [_claim(0, 2, low, range(0, 50))]])
    assert not v[(0, 1, 20.0)][0] and not v[(0, 2, low)][0]
    # the rival need not survive itself: a third, weaker claim is still beaten by it
    v = _verdicts([[_claim(0, 1, 20.0, range(0, 50))], [_claim(0, 2, low, range(0, 50))],
                   [_claim(0, 3, 15.0, range(10, 40))]])
    assert not any(ok for ok, _ in v.values())


def test_exclusive_ignores_other_stretches_other_curves_and_the_same_mate():
    cand = [[_claim(0, 1, 20.0, range(0, 50)), _claim(0, 1, 19.9, range(0, 50))],
            [_claim(0, 2, 19.8, range(45, 95))],           # 5 of 50 shared: another stretch
            [_claim(0, 3, 19.7, range(0, 50), curve_a=1)]]  # same stations, another contour
    v = _verdicts(cand)
    assert all(ok for ok, _ in v.values())
    assert v[(0, 1, 20.0)][1] == pytest.approx(20.0)  # no rival: margin = score
    assert v[(0, 3, 19.7)][1] == pytest.approx(19.7)
    # a quarter of the stations shared is the same stretch
    v = _verdicts([[_claim(0, 1, 20.0, range(0, 40))], [_claim(0, 2, 10.0, range(30, 70))]])
    assert v[(0, 1, 20.0)] == (True, pytest.approx(10.0)) and not v[(0, 2, 10.0)][0]


def test_exclusive_does_not_depend_on_the_order_of_the_candidates():
    cand = [[_claim(0, 1, 20.0, range(0, 50))], [_claim(0, 2, 12.0, range(20, 60))],
            [_claim(2, 3, 11.0, range(0, 30), range(0, 30))], [_claim(0, 3, 19.5, range(40, 80))]]
    shuffled = [cand[2], cand[0], cand[3], cand[1]]
    assert _verdicts(cand) == _verdicts(cand[::-1]) == _verdicts(shuffled)


def test_claimed_by_finds_a_join_of_another_pair_on_the_same_stretch():
    j = _claim(0, 1, 12.0, range(0, 40), range(100, 140))
    same_stretch = _claim(0, 2, 20.0, range(30, 70))       # 10 of 40 stations of f0's
    other_stretch = _claim(0, 3, 20.0, range(45, 95))      # f0's contour, further on
    other_curve = _claim(0, 4, 20.0, range(0, 40), curve_a=1)
    same_pair = _claim(0, 1, 20.0, range(0, 40), range(100, 140))
    on_b = _claim(4, 1, 20.0, range(0, 30), range(120, 150))  # f1's 120-150 of 100-140
    assert joins.claimed_by(j, [other_stretch, same_stretch]) is same_stretch
    assert joins.claimed_by(j, [other_stretch, other_curve, same_pair]) is None
    assert joins.claimed_by(j, [on_b]) is on_b
    assert joins.claimed_by(j, []) is None


def test_a_rejected_join_without_a_check_code_is_not_called_accepted():
    j = _claim(0, 1, 20.0, range(0, 50))
    assert j.check == "accepted"
    assert replace(j, accepted=False, reason="by hand").check == "rejected"
    assert replace(j, accepted=False, check="rival").check == "rival"
    assert j.to_dict()["check"] == "accepted"


def _cylinder_strips(n: int = 4, radius: float = 40.0, height: float = 40.0):
    """`n` strips of a cylinder side by side, cut along wavy lines; each in its own frame.

    Returns the MatchData-like fragments (points, normals, left and right edge), their true
    poses (own frame -> world) and the joins of the chain 0-1-...-(n-1).
    """
    rng = np.random.default_rng(0)
    width = 20.0  # arc length of a strip

    def cut(k, z):
        return k * width + 2.0 * np.sin(2.0 * np.pi * z / 15.0 + k)

    def on_cylinder(arc, z):
        th = arc / radius
        p = np.column_stack([radius * np.cos(th), radius * np.sin(th), z])
        return p, np.column_stack([np.cos(th), np.sin(th), np.zeros_like(th)])

    g = np.arange(-5.0, n * width + 5.0, 0.5)
    arc, z = (x.ravel() for x in np.meshgrid(g, np.arange(0.0, height, 0.5)))
    arc = arc + rng.uniform(-0.1, 0.1, arc.size)
    zs = np.arange(1.0, height - 1.0, 0.5)
    data, poses, used = [], [], []
    for k in range(n):
        inside = (arc >= cut(k, z)) & (arc < cut(k + 1, z))
        p, nrm = on_cylinder(arc[inside], z[inside])
        edges = [on_cylinder(cut(k, zs), zs)[0], on_cylinder(cut(k + 1, zs), zs)[0]]
        own = rigid(k + 1, scale=30.0)  # world -> the fragment's own frame
        move = lambda q, own=own: q @ own[:3, :3].T + own[:3, 3]  # noqa: E731
        data.append(SimpleNamespace(h=0.5, points=move(p), normals=nrm @ own[:3, :3].T,
                                    edges=[move(e) for e in edges]))
        poses.append(np.linalg.inv(own))
        if k:
            used.append(SimpleNamespace(a=k - 1, b=k, curve_a=1, curve_b=0))
    return data, np.array(poses), used


def test_polish_assembly_closes_the_errors_of_a_chain_of_joins_at_once():
    data, true, used = _cylinder_strips()
    rng = np.random.default_rng(1)
    start = true.copy()
    for k in range(1, len(start)):  # each join off by about half a degree and a third h
        c = data[k].points.mean(axis=0)
        D = small_motion(np.concatenate([rng.normal(scale=0.006, size=3),
                                          rng.normal(scale=0.15, size=3)]))
        join = np.linalg.inv(true[k - 1]) @ true[k] @ np.linalg.inv(_about(c)) @ D @ _about(c)
        start[k] = start[k - 1] @ join  # the errors add up along the chain

    def rms(poses, k):
        d = data[k].points @ (poses[k] - true[k])[:3, :3].T + (poses[k] - true[k])[:3, 3]
        return float(np.sqrt(np.mean(np.sum(d * d, axis=1))))

    out = joins.polish_assembly(start, used, data, order=[0, 1, 2, 3])
    assert np.array_equal(out[0], start[0])  # the first fragment of the component stays
    before = [rms(start, k) for k in range(1, 4)]
    after = [rms(out, k) for k in range(1, 4)]
    assert min(before) > 0.2 and max(after) < 0.05, (before, after)  # h = 0.5
    # which fragment is held fixed moves the whole, never the fit of the seams
    out2 = joins.polish_assembly(start, used, data, order=[2, 0, 1, 3])
    assert np.array_equal(out2[2], start[2])
    rel = [np.linalg.inv(out[k]) @ out[k + 1] for k in range(3)]
    rel2 = [np.linalg.inv(out2[k]) @ out2[k + 1] for k in range(3)]
    np.testing.assert_allclose(rel, rel2, atol=1e-3)


def _about(c: np.ndarray) -> np.ndarray:
    """The translation taking point `c` to the origin (4, 4)."""
    T = np.eye(4)
    T[:3, 3] = -c
    return T


def test_screen_keeps_the_best_ranked_and_adds_the_best_supported_of_the_rest():
    from scipy.spatial.transform import Rotation

    from refit3d import seam
    from test_seam import _half_discs

    pa, na, ea, pb, nb, eb, T = _half_discs()
    sides = (seam.seam_side(pa, na, ea, h=1.0), seam.seam_side(pb, nb, eb, h=1.0))
    rng = np.random.default_rng(3)

    def off(angle: float, shift: float) -> np.ndarray:
        M = np.eye(4)
        M[:3, :3] = Rotation.from_rotvec(rng.normal(size=3) * angle).as_matrix()
        M[:3, 3] = rng.normal(size=3) * shift
        return M @ T

    # 29 wrong motions ranked above the one true motion, which ranks last
    motions = np.stack([off(0.5, 8.0) for _ in range(joins.PROPOSALS_PER_CURVE_PAIR - 1)]
                       + [off(0.01, 0.2)])
    n = len(motions)
    out = joins._screened(motions, n, sides, 1.0)
    assert len(out) == joins.VERIFIED_PER_CURVE_PAIR
    for k in range(joins.RANKED_VERIFIED):  # taken as ranked, unpolished
        assert out[k][1] == 0 and np.array_equal(out[k][0], motions[k])
    assert all(steps == joins.SCREEN_STEPS for _, steps in out[joins.RANKED_VERIFIED:])
    # the true motion, pre-polished, is screened in first
    E = out[joins.RANKED_VERIFIED][0] @ np.linalg.inv(T)
    assert np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()) < 0.5
    # fewer proposals than ranked slots: all of them, nothing screened
    assert [s for _, s in joins._screened(motions[:3], 3, sides, 1.0)] == [0, 0, 0]
    # motions appended from the plain list, better supported than the true one, are
    # screened among themselves on their own budget: the capped list's screen is unchanged
    appended = np.stack([off(0.5, 8.0), off(0.002, 0.05), off(0.5, 8.0), off(0.3, 5.0)])
    both = joins._screened(np.concatenate([motions, appended]), n, sides, 1.0)
    assert len(both) == joins.VERIFIED_PER_CURVE_PAIR + joins.APPENDED_VERIFIED
    for (M, k), (M0, k0) in zip(both[:len(out)], out, strict=True):
        assert k == k0 and np.array_equal(M, M0)
    E = both[joins.VERIFIED_PER_CURVE_PAIR][0] @ np.linalg.inv(T)
    assert np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()) < 0.5
    assert all(steps == joins.SCREEN_STEPS for _, steps in both[len(out):])


def test_check_points_thin_a_dense_scan_evenly_edge_included():
    rng = np.random.default_rng(3)  # a dense disc of radius 50
    r, t = 50 * np.sqrt(rng.uniform(0, 1, 80000)), rng.uniform(0, 2 * np.pi, 80000)
    pts = np.column_stack([r * np.cos(t), r * np.sin(t), rng.normal(scale=0.01, size=80000)])
    h = 0.5
    full, one = joins.check_points(pts, h, 10**9)
    idx, scale = joins.check_points(pts, h, 6000)
    assert one == 1.0 and len(idx) == 6000
    assert scale == pytest.approx(np.sqrt(len(full) / 6000))
    assert set(idx.tolist()) <= set(full.tolist())

    def edge_share(sel):  # share of the points within 3 (thinned) spacings of the rim
        return np.mean(np.linalg.norm(pts[sel, :2], axis=1) > 50 - 3 * h * scale)

    # even thinning keeps the edge as dense as one point per h voxel has it; growing the
    # voxel (the earlier method) kept 16 % more there, a point for each voxel the rim cuts
    assert edge_share(idx) == pytest.approx(edge_share(full), rel=0.06)
    again, _ = joins.check_points(pts[::-1].copy(), h, 6000)  # any point order
    np.testing.assert_array_equal(np.sort(len(pts) - 1 - again), idx)


def test_a_smooth_seam_is_tried_for_a_lock_at_the_assemblys_bar_for_a_lone_join():
    from refit3d import pipeline

    # a join too weak to stand alone in the assembly is not worth the slide test
    assert joins.MIN_LOCKED_SCORE == pipeline.MIN_UNCORROBORATED_SCORE


def _shift(offset: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = offset
    return T


def test_true_pairs_of_a_noisy_plate_pass_the_jigsaw_fit_at_their_true_poses():
    # noise 0.2 % of D: each fragment's check points thinned on their own crowd at the seam;
    # without the correction for it (seam_crowding) the discs at the seams of 15 of these
    # 18 true pairs filled to 1.16-1.30 at the exact true pose and failed the jigsaw fit
    from scipy.spatial import cKDTree

    from refit3d import pipeline, synth
    from refit3d.align import apply_transform
    from refit3d.io import Fragment

    v = synth.make_broken_vessel(shape="plate", pieces=12, noise=0.002, seed=0)
    frags = [pipeline.centred(pipeline.surface_fragment(Fragment(name=n, file=n, points=p))[0])
             for n, p in v.pieces]
    data = [joins.match_data(f, pipeline.fragment_features(f, pipeline.Params()))
            for f, _ in frags]
    pose = {p["name"]: np.asarray(p["pose"]) for p in v.ground_truth["pieces"]}
    names = [n for n, _ in v.pieces]
    verdicts = []
    for a in range(len(names)):
        for b in range(a + 1, len(names)):
            # the true motion of b's centred frame into a's
            T = (_shift(-frags[a][1]) @ np.linalg.inv(pose[names[a]]) @ pose[names[b]]
                 @ _shift(frags[b][1]))
            h = 0.5 * (data[a].h + data[b].h)
            for ia, ea in enumerate(data[a].edges):
                for ib, eb in enumerate(data[b].edges):
                    d, _ = cKDTree(apply_transform(T, eb)).query(ea, distance_upper_bound=2.5 * h)
                    if np.isfinite(d).sum() >= 20:
                        verdicts.append(joins.verify_edges(data[a], ia, data[b], ib, T,
                                                           h=h).accepted)
    assert len(verdicts) >= 15
    assert np.mean(verdicts) >= 0.8
    # the pieces' check points crowd where two of them meet (1.16-1.30 at these seams)
    assert np.mean([d.crowding for d in data]) > 1.05


def test_seam_crowding_is_one_for_points_that_thinning_leaves_alone():
    # points one per voxel already (a grid): thinning keeps them all, nothing crowds
    g = np.stack(np.meshgrid(np.arange(-30, 30) + 0.5, np.arange(-15, 15) + 0.5), -1)
    grid = np.column_stack([g.reshape(-1, 2), np.zeros(g.size // 2)])
    assert joins.seam_crowding(grid, np.zeros((0, 3)), 1.0, 10**9,
                               radius=2.0) == pytest.approx(1.0)


def test_seam_crowding_does_not_depend_on_the_points_order_and_rescales_with_the_disc():
    rng = np.random.default_rng(4)  # a noisy, curved patch, about 1.3 points per h^2
    xy = rng.uniform(-20, 20, (2100, 2))
    pts = np.column_stack([xy, 0.01 * (xy**2).sum(axis=1) + rng.normal(scale=0.2, size=2100)])
    edges = np.zeros((0, 3))
    c = joins.seam_crowding(pts, edges, 1.0, 10**9, radius=2.0)
    for seed in range(3):
        shuffled = pts[np.random.default_rng(seed).permutation(len(pts))]
        assert joins.seam_crowding(shuffled, edges, 1.0, 10**9, radius=2.0) == c
    assert c >= 1.0
    d = SimpleNamespace(crowding=1.2, check_scale=1.0)
    assert joins.crowding_at(d, 1.0) == pytest.approx(1.2)
    assert joins.crowding_at(d, 2.0) == pytest.approx(1.1)  # an excess along the seam


def test_a_fragment_whose_crowding_cannot_be_measured_gets_the_sets_median():
    # fewer than 20 points: no measure (NaN), and match data stands in 1 until the set's
    # median excess, taken in discs of check scale 1, is given it at its own check scale
    assert np.isnan(joins.seam_crowding(np.zeros((10, 3)), np.zeros((0, 3)), 1.0, 10**9,
                                        radius=2.0))

    def data(crowding: float, measured: bool, scale: float = 1.0) -> joins.MatchData:
        return joins.MatchData(h=1.0, curves=[], frames=[], edges=[], smooth=[],
                               points=np.zeros((0, 3)), normals=np.zeros((0, 3)),
                               check_scale=scale, crowding=crowding,
                               crowding_measured=measured)

    # excesses 0.1, 0.2 (0.1 at check scale 2) and 0.4: median 0.2
    got = joins.with_set_crowding([data(1.1, True), data(1.1, True, 2.0), data(1.4, True),
                                   data(1.0, False), data(1.0, False, 4.0)])
    assert [d.crowding for d in got[:3]] == [1.1, 1.1, 1.4]
    assert got[3].crowding == pytest.approx(1.2) and not got[3].crowding_measured
    assert got[4].crowding == pytest.approx(1.05)  # 0.2 in discs 4 times as wide
    alone = [data(1.0, False), data(1.0, False)]
    assert [d.crowding for d in joins.with_set_crowding(alone)] == [1.0, 1.0]


def test_a_smooth_seam_is_held_by_surfaces_that_leave_themselves_when_slid_along_it():
    from _helpers import noisy_sheet

    def pair(height):
        (pa, na, ea), (pb, nb, eb) = (noisy_sheet(height, seed=k, side=s)
                                      for k, s in ((1, 1), (2, -1)))
        data = [joins.MatchData(h=0.5, curves=[None], frames=[None], edges=[e], smooth=[None],
                                points=p, normals=n) for p, n, e in ((pa, na, ea), (pb, nb, eb))]
        j = joins.Join(a=0, b=1, curve_a=0, curve_b=0, transform=np.eye(4), score=30.0,
                       lcs_length=0, similarity=0.0, m=0, n=0, pairs=np.empty((0, 2)), rms=0.0,
                       seam_length=24.0, accepted=True, reason="",
                       seam=(np.arange(len(ea)), np.arange(len(eb))), evidence={})
        return j, data

    # a straight cut across a sheet whose slope across the cut changes along it, and not
    # at an even rate: slid along the cut, both halves leave themselves, by any screw too;
    # held without a polish
    j, data = pair(lambda x, y: 0.4 * y + 0.01 * x**2 * y)
    assert joins.slide_locked(j, data)
    assert j.evidence["slide_departure"] >= joins.MIN_SLIDE_DEPARTURE
    assert not np.isfinite(j.evidence["slide_return"])
    # the same cut across a sheet that is a cylinder along it: both halves slide onto
    # themselves, and the polish leaves the slid join where it is
    j, data = pair(lambda x, y: 0.4 * y + 0.03 * y**2)
    assert not joins.slide_locked(j, data)
    assert j.evidence["slide_departure"] < 1.5 and j.evidence["slide_return"] < 0.1


def test_a_join_of_a_bent_sheets_edge_profile_onto_the_other_is_a_section():
    # a bent sheet-metal bracket broken in 6 (python -m benchmarks heldout, seed 0): piece
    # 4's outer edge profile fits piece 2's, 0.53 D from where piece 4 belongs, with the
    # surfaces continuing (the bracket is an extrusion); the true join stands
    from benchmarks.bench_heldout import held_out_cloud

    from refit3d import pipeline, synth
    from refit3d.io import Fragment

    pts, _ = held_out_cloud("bracket", 30000, 0.0, "normal", 0)
    v = synth.break_scan(pts, pieces=6, noise=0.0, seed=0, fracture="jagged")
    frags = {n: Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces}
    pose = {p["name"]: np.asarray(p["pose"]) for p in v.ground_truth["pieces"]}
    true = np.linalg.inv(pose["piece_02"]) @ pose["piece_04"]
    b = frags["piece_04"].points[::20]

    def error(j):  # RMS displacement of b from its true place, in diameters
        d = b @ (j.transform[:3, :3] - true[:3, :3]).T + j.transform[:3, 3] - true[:3, 3]
        return np.sqrt(np.mean(np.sum(d * d, axis=1))) / v.ground_truth["diameter"]

    found = pipeline.match_pair(frags["piece_02"], frags["piece_04"], pipeline.Params())
    accepted = [j for j in found if j.accepted]
    assert accepted and all(error(j) < 0.01 for j in accepted)
    profile = [j for j in found if j.check == "section" and j.score > 25]
    assert len(profile) == 1 and 0.5 < error(profile[0]) < 0.56
    assert profile[0].evidence["section_alignment"] < joins.MAX_SECTION_ALIGNMENT
    assert "cross-section" in profile[0].reason


def test_a_half_turn_about_a_bent_sheets_bend_scores_below_the_true_join_for_its_kink():
    # the bracket cut by planes into 6 (python -m benchmarks heldout, noise 0.1 %, seed 0),
    # matched as the pipeline matches it (centred, in the context of all six fragments):
    # piece 4 half turned about the bend fits piece 2 over a longer seam than its true
    # join, but the surfaces meet at a kink of 4.4 degrees; the kink's discount ranks the
    # true join first (without it the half turn scored 33.3 against 30.2)
    from benchmarks.bench_heldout import held_out_cloud

    from refit3d import pipeline, synth
    from refit3d.io import Fragment

    pts, iso = held_out_cloud("bracket", 30000, 0.001, "normal", 0)
    v = synth.break_scan(pts, pieces=6, noise=iso, seed=0, fracture="straight")
    names = [n for n, _ in v.pieces]
    frags, centres = zip(*[pipeline.centred(Fragment(name=n, file=f"{n}.ply", points=p))
                           for n, p in v.pieces], strict=True)
    feats = [pipeline.fragment_features(f, pipeline.Params()) for f in frags]
    data = joins.with_set_crowding(joins.with_rims(
        [joins.match_data(f, ft) for f, ft in zip(frags, feats, strict=True)]))
    a, b = names.index("piece_02"), names.index("piece_04")
    scale = joins.feature_scale(feats)
    if joins.content_key(frags[a].points) < joins.content_key(frags[b].points):
        found = joins.candidate_joins(data[a], data[b], a, b, scale)
    else:  # matched in the order of the fragments' content, as the pipeline does
        found = [joins.swap(j) for j in joins.candidate_joins(data[b], data[a], b, a, scale)]

    def shift(c):
        M = np.eye(4)
        M[:3, 3] = c
        return M

    pose = {p["name"]: np.asarray(p["pose"]) for p in v.ground_truth["pieces"]}
    true = (shift(-centres[a]) @ np.linalg.inv(pose["piece_02"]) @ pose["piece_04"]
            @ shift(centres[b]))
    q = frags[b].points[::20]

    def error(j):  # RMS displacement of b from its true place, in diameters
        d = q @ (j.transform[:3, :3] - true[:3, :3]).T + j.transform[:3, 3] - true[:3, 3]
        return np.sqrt(np.mean(np.sum(d * d, axis=1))) / v.ground_truth["diameter"]

    accepted = [j for j in found if j.accepted]
    assert accepted and error(accepted[0]) < 0.01
    assert accepted[0].evidence["bend_excess_deg"] < 1.0
    turned = [j for j in accepted if 0.2 < error(j) < 0.3]
    assert turned and turned[0].evidence["bend_excess_deg"] > 3.0
    assert turned[0].score < accepted[0].score


def test_section_seam_needs_both_sides_to_be_sections():
    # the end profile of an extruded parabolic sheet, on both sides (the sheet and its
    # copy beyond the end): a section; with one side a sheet that has no motion of its
    # own, not
    rng = np.random.default_rng(0)
    x, y = rng.uniform(-10, 10, 3000), rng.uniform(0, 10, 3000)
    nrm = np.column_stack([-x / 10.0, np.zeros_like(x), np.ones_like(x)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    s = np.linspace(-8, 8, 60)
    edge = np.column_stack([s, 0 * s, s**2 / 20.0])
    t = np.gradient(edge, axis=0)
    t /= np.linalg.norm(t, axis=1, keepdims=True)
    sheet = (np.column_stack([x, y, x**2 / 20.0]), nrm, edge, t)
    beyond = (sheet[0] - [0.0, 10.0, 0.0], nrm, edge, t)
    g = np.column_stack([0.3 * np.sin(x) * np.cos(y) - x / 10.0, 0.3 * np.cos(x) * np.sin(y),
                         np.ones_like(x)])
    bumpy = (sheet[0] + np.column_stack([0 * x, 0 * x, 0.3 * np.cos(x) * np.cos(y)]),
             g / np.linalg.norm(g, axis=1, keepdims=True),
             edge + np.column_stack([0 * s, 0 * s, 0.3 * np.cos(s)]), t)
    section, alignment, departure = joins.section_seam([sheet, beyond], h=0.3)
    assert section and alignment < 1e-4 and departure < 1.0
    section, alignment, departure = joins.section_seam([sheet, bumpy], h=0.3)
    assert not section and alignment > joins.MAX_SECTION_ALIGNMENT
    assert departure > joins.MIN_SLIDE_DEPARTURE
