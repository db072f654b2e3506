"""Tests of refit3d.seam: Darboux frames, frame motions, ranking, circle deviation, edges."""

from __future__ import annotations

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _helpers import noisy_sheet
from refit3d import seam
from refit3d.align import small_motion


def _disc(n=4000, radius=20.0, seed=0):
    """A planar disc sampled on a jittered grid, and its boundary circle as a contour."""
    rng = np.random.default_rng(seed)
    g = np.arange(-radius, radius, 0.5)
    x, y = np.meshgrid(g, g)
    p = np.column_stack([x.ravel(), y.ravel()]) + rng.uniform(-0.1, 0.1, (x.size, 2))
    p = p[np.linalg.norm(p, axis=1) < radius]
    pts = np.column_stack([p, np.zeros(len(p))])
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    r_in = radius - 0.25
    stations = np.column_stack([r_in * np.cos(t), r_in * np.sin(t), 0 * t])
    tangents = np.column_stack([-np.sin(t), np.cos(t), 0 * t])
    normals = np.tile([0.0, 0.0, 1.0], (len(pts), 1))
    return pts, normals, stations, tangents


def test_frames_point_into_the_fragment_and_are_orthonormal():
    pts, nrm, st, tg = _disc()
    f = seam.station_frames(st, tg, pts, nrm, radius=2.0)
    np.testing.assert_allclose(np.einsum("mij,mkj->mik", f, f), np.broadcast_to(np.eye(3), f.shape),
                               atol=1e-9)
    # w points to the disc's centre (into the fragment)
    inward = -st / np.linalg.norm(st, axis=1, keepdims=True)
    assert np.all(np.einsum("mj,mj->m", f[:, 1], inward) > 0.99)
    assert np.all(np.linalg.det(f) > 0)


def test_frames_do_not_depend_on_the_normals_sign():
    pts, nrm, st, tg = _disc()
    sign = np.where(np.random.default_rng(1).random(len(nrm)) < 0.5, -1.0, 1.0)
    a = seam.station_frames(st, tg, pts, nrm, radius=2.0)
    b = seam.station_frames(st, tg, pts, nrm * sign[:, None], radius=2.0)
    np.testing.assert_allclose(a, b, atol=1e-9)


def test_frame_motion_puts_the_mate_across_the_seam():
    # fragment A: the disc; fragment B: its complement ring seen through a random motion.
    pts, nrm, st, tg = _disc()
    fa = seam.station_frames(st, tg, pts, nrm, radius=2.0)
    rng = np.random.default_rng(2)
    t = np.linspace(0, 2 * np.pi, 2000)
    ring = np.column_stack([np.cos(t), np.sin(t), 0 * t])
    ring = np.vstack([ring * r for r in np.arange(20.25, 26, 0.5)])
    st_b = st / np.linalg.norm(st, axis=1, keepdims=True) * 20.25
    R, d = Rotation.random(random_state=3).as_matrix(), rng.normal(size=3) * 30
    move = lambda p: p @ R.T + d  # noqa: E731
    fb = seam.station_frames(move(st_b), tg @ R.T, move(ring), np.tile(R[:, 2], (len(ring), 1)),
                             radius=2.0)
    T = seam.frame_motions(fa, st, fb, move(st_b), np.array([[10, 10]]))
    # one of the two candidates maps B back where it came from (up to the station offset)
    back = [np.linalg.norm(move(st_b) @ Tk[:3, :3].T + Tk[:3, 3] - st_b, axis=1).max()
            for Tk in T]
    assert min(back) < 0.6
    for Tk in T:
        np.testing.assert_allclose(Tk[:3, :3] @ Tk[:3, :3].T, np.eye(3), atol=1e-9)
        assert np.linalg.det(Tk[:3, :3]) == pytest.approx(1.0)


def test_rank_motions_prefers_the_motion_that_lays_the_contours_together():
    t = np.linspace(0, 2 * np.pi, 300, endpoint=False)
    a = np.column_stack([10 * np.cos(t) + np.cos(5 * t), 10 * np.sin(t), np.sin(3 * t)])
    good = np.eye(4)
    bad = np.eye(4)
    bad[:3, 3] = [0.0, 0.0, 5.0]
    near = np.eye(4)
    near[:3, 3] = [0.0, 0.0, 0.05]
    order, support, first = seam.rank_motions(np.stack([bad, good, near]), a, a,
                                              [0, 150, 299], scale=0.5, half_window=20,
                                              closed_b=True, top=3, min_separation=0.5)
    assert order[0] == 1 and support[0] == pytest.approx(41.0)  # every window station on a
    # the near duplicate of the best is suppressed; 5 units off (10 kernel widths) is no support
    assert list(order) == [1] and first == 1


def test_rank_motions_counts_only_the_stations_near_the_anchor():
    # b is a copy of a whose second half is bent away: a motion anchored in the first half
    # has full local support, one anchored in the bent half has none.
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    a = np.column_stack([10 * np.cos(t), 10 * np.sin(t), np.sin(3 * t)])
    b = a.copy()
    b[100:, 2] += 4.0
    eye = np.stack([np.eye(4), np.eye(4)])
    order, support, _ = seam.rank_motions(eye, a, b, [50, 150], scale=0.5, half_window=10,
                                          closed_b=True, top=2, min_separation=0.0)
    assert list(order) == [0]  # the bent half's anchor has no support: dropped
    assert support[0] == pytest.approx(21.0)
    # an open b is clipped at its ends, not wrapped
    _, s_open, _ = seam.rank_motions(eye[:1], a, b, [0], scale=0.5, half_window=10,
                                     closed_b=False, top=1, min_separation=0.0)
    assert s_open[0] == pytest.approx(21.0)


def test_rank_motions_dedupes_like_the_plain_greedy_loop():
    # reference: walk the motions by support, keep one unless it moves b's probe stations
    # within min_separation (mean) of a kept one; more than one chunk of candidates
    rng = np.random.default_rng(5)
    t = np.linspace(0, 2 * np.pi, 150, endpoint=False)
    a = np.column_stack([10 * np.cos(t), 10 * np.sin(t), np.sin(3 * t)])
    motions = np.stack([np.eye(4)] * 400)
    motions[:, :3, 3] = rng.normal(scale=1.5, size=(400, 3))
    anchors = rng.integers(0, 150, 400)
    flagged = rng.uniform(size=400) < 0.5
    one = [seam.rank_motions(motions[k:k + 1], a, a, anchors[k:k + 1], scale=1.0,
                             half_window=10, closed_b=True, top=1,
                             min_separation=1.0)[1] for k in range(400)]
    full = np.array([x[0] if len(x) else 0.0 for x in one])
    probe = a[:: max(1, len(a) // 100)]

    def greedy(top, cap):
        keep: list[int] = []
        for o in np.lexsort((np.arange(400), -full)):
            if len(keep) == top or full[o] <= 0:
                break
            if flagged[o] and flagged[keep].sum() >= cap:
                continue  # passed over: strikes out nothing
            pos = probe + motions[o, :3, 3]
            if all(np.linalg.norm(pos - (probe + motions[k, :3, 3]), axis=1).mean() >= 1.0
                   for k in keep):
                keep.append(int(o))
        return keep

    for top, cap in ((10, 400), (60, 400), (60, 7)):
        # the list with at most `cap` flagged motions, then the plain list's others
        order, support, first = seam.rank_motions(
            motions, a, a, anchors, scale=1.0, half_window=10, closed_b=True, top=top,
            min_separation=1.0, capped=flagged, cap=cap)
        capped = greedy(top, cap)
        keep = capped + [k for k in greedy(top, 400) if k not in capped]
        assert list(order) == keep and first == len(capped)
        np.testing.assert_allclose(support, full[keep])
    assert flagged[capped].sum() == 7 and len(capped) == 60  # the cap bit, the top filled
    assert len(order) > 60  # the plain list's flagged motions follow


def test_circle_deviation_of_a_circle_a_line_and_a_wiggle():
    t = np.linspace(0, 1.5, 80)
    circle = np.column_stack([30 * np.cos(t), 30 * np.sin(t), np.full_like(t, 4.0)])
    assert seam.circle_deviation(circle) < 1e-8
    line = np.column_stack([t, 2 * t, -t])
    assert seam.circle_deviation(line) < 1e-8
    wiggle = circle + np.column_stack([np.zeros_like(t), np.zeros_like(t), np.sin(20 * t)])
    assert seam.circle_deviation(wiggle) == pytest.approx(np.sqrt(0.5), rel=0.15)
    batch = seam.circle_deviation(np.stack([circle, wiggle]))
    assert batch.shape == (2,) and batch[0] < 1e-8 < batch[1]


def test_edge_stations_move_out_to_where_the_surface_ends():
    pts, nrm, st, tg = _disc(radius=20.0)
    f = seam.station_frames(st, tg, pts, nrm, radius=2.0)
    edge = seam.edge_stations(st, f, pts, spacing=0.5, radius=2.0)
    r = np.linalg.norm(edge, axis=1)
    # the outermost points lie within 0.5 of the rim; the edge lands half a spacing beyond them
    assert np.median(r) > np.median(np.linalg.norm(st, axis=1)) + 0.15
    assert np.median(r) == pytest.approx(20.0, abs=0.3)
    assert np.all(np.abs(r - 20.0) < 0.4)



def test_edge_stations_move_in_where_the_contour_overshoots_the_points():
    pts, nrm, _, tg = _disc(radius=20.0)
    t = np.linspace(0, 2 * np.pi, 200, endpoint=False)
    outside = 20.8 * np.column_stack([np.cos(t), np.sin(t), 0 * t])  # beyond every point
    f = seam.station_frames(outside, tg, pts, nrm, radius=2.0)
    edge = seam.edge_stations(outside, f, pts, spacing=0.5, radius=2.0)
    # same edge as from inside: the outermost points plus half a spacing
    assert np.median(np.linalg.norm(edge, axis=1)) == pytest.approx(20.0, abs=0.3)


def _half_discs(seed=0):
    """Two halves of a sphere cap (radius 60) cut along a wiggly line, b moved away."""
    rng = np.random.default_rng(seed)
    g = np.arange(-15.0, 15.0, 0.5)
    x, y = np.meshgrid(g, g)
    p = np.column_stack([x.ravel(), y.ravel()]) + rng.uniform(-0.1, 0.1, (x.size, 2))
    cut = 1.5 * np.sin(p[:, 0] / 3.0)
    z = 60.0 - np.sqrt(60.0**2 - (p**2).sum(axis=1))
    pts = np.column_stack([p, z])
    a_pts, b_pts = pts[p[:, 1] > cut], pts[p[:, 1] <= cut]
    xs = np.arange(-14.0, 14.0, 0.5)
    line = np.column_stack([xs, 1.5 * np.sin(xs / 3.0)])
    zl = 60.0 - np.sqrt(60.0**2 - (line**2).sum(axis=1))
    edge = np.column_stack([line, zl])

    def normals(q):
        n = -q + np.array([0.0, 0.0, 60.0])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.3, -0.2, 0.5]).as_matrix()
    T[:3, 3] = [5.0, -3.0, 2.0]
    inv = np.linalg.inv(T)
    move = lambda q: q @ inv[:3, :3].T + inv[:3, 3]  # noqa: E731
    return (a_pts, normals(a_pts), edge, move(b_pts), normals(b_pts) @ inv[:3, :3].T,
            move(edge), T)


def test_polish_join_recovers_a_perturbed_true_motion():
    pa, na, ea, pb, nb, eb, T = _half_discs()
    start = np.eye(4)
    start[:3, :3] = Rotation.from_rotvec([0.01, -0.01, 0.01]).as_matrix()  # 1 degree
    start[:3, 3] = [0.2, -0.1, 0.1]
    out = seam.polish_join(pa, na, ea, pb, nb, eb, start @ T, h=1.0)
    E = out @ np.linalg.inv(T)
    assert np.degrees(Rotation.from_matrix(E[:3, :3]).magnitude()) < 0.2
    assert np.linalg.norm(E[:3, 3] + E[:3, :3] @ ea.mean(axis=0) - ea.mean(axis=0)) < 0.05
    # tangent planes taken from 3 h away bend the hinge (the cap curves away from them)
    far = seam.polish_join(pa, na, ea, pb, nb, eb, start @ T, h=1.0, plane_radius=3.0)
    E_far = far @ np.linalg.inv(T)
    assert np.degrees(Rotation.from_matrix(E_far[:3, :3]).magnitude()) > 0.4


def _cylinder_halves(radius=20.0, h=0.5, seed=0):
    """Two halves of a cylinder (axis z, radius 40 h) cut along the generator x = radius,
    y = 0, each 0.6 rad wide and 30 long: seam sides, with exact normals and edge."""
    rng = np.random.default_rng(seed)
    zs = np.arange(0.0, 30.0, 0.9 * h)
    edge = np.column_stack([np.full_like(zs, radius), 0 * zs, zs])

    def half(lo, hi):
        th, z = rng.uniform(lo, hi, 6000), rng.uniform(0.0, 30.0, 6000)
        p = np.column_stack([radius * np.cos(th), radius * np.sin(th), z])
        n = np.column_stack([np.cos(th), np.sin(th), 0 * th])
        return seam.seam_side(p, n, edge, h=h)

    return half(-0.6, 0.0), half(0.0, 0.6)


def _hinge(degrees, radius=20.0):
    """A turn of b about the seam line (x = radius, y = 0, along z)."""
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec([0.0, 0.0, np.radians(degrees)]).as_matrix()
    T[:3, 3] = np.array([radius, 0.0, 0.0]) - T[:3, :3] @ [radius, 0.0, 0.0]
    return T


def test_the_symmetric_objective_keeps_a_curved_seams_hinge_where_tangent_planes_bend_it():
    a, b = _cylinder_halves()
    h = 0.5

    def hinge_after(**kw):
        T = seam.polish_sides(a, b, _hinge(1.0), h=h, iterations=30, **kw)
        return np.degrees(np.arctan2(T[1, 0], T[0, 0]))

    # tangent planes: a point d across the seam lies kappa d^2 / 2 off the other's, and
    # the hinge turns by about kappa d / 2 (kappa = 1 / 40 h): more, the farther the pairs
    assert abs(hinge_after(plane_radius=1.5)) > 0.5
    assert abs(hinge_after(plane_radius=5.0)) > 2.0
    # the chord of an arc is perpendicular to the sum of its ends' normals: no bias
    for r in (1.5, 5.0):
        assert abs(hinge_after(plane_radius=r, symmetric=True)) < 0.01


def _creased_sides(crease, degrees=20.0, h=0.5, seed=0):
    """Two sheets meeting along the y axis at the identity: a flat (x < 0), and b flat out
    to ``crease`` h, then creased up by `degrees`. Exact points and normals."""
    rng = np.random.default_rng(seed)
    ys = np.arange(0.0, 30.0, 0.9 * h)
    edge = np.column_stack([0 * ys, ys, 0 * ys])
    n = int(12.0 * 30.0 / h**2)
    pa = np.column_stack([rng.uniform(-12.0, 0.0, n), rng.uniform(0.0, 30.0, n), np.zeros(n)])
    s, y, th = rng.uniform(0.0, 12.0, n), rng.uniform(0.0, 30.0, n), np.radians(degrees)
    c = crease * h
    far = s > c
    pb = np.column_stack([np.where(far, c + (s - c) * np.cos(th), s), y,
                          np.where(far, (s - c) * np.sin(th), 0.0)])
    nb = np.where(far[:, None], [-np.sin(th), 0.0, np.cos(th)], [0.0, 0.0, 1.0])
    na = np.tile([0.0, 0.0, 1.0], (n, 1))
    return seam.seam_side(pa, na, edge, h=h), seam.seam_side(pb, nb, edge, h=h)


@pytest.mark.parametrize("crease", [1.5, 2.0])
def test_robust_weights_keep_a_crease_near_the_seam_from_turning_the_hinge(crease):
    a, b = _creased_sides(crease)
    start = np.eye(4)
    start[:3, :3] = Rotation.from_rotvec([0.0, np.radians(1.0), 0.0]).as_matrix()

    def error(robust):
        T = seam.polish_sides(a, b, start, h=0.5, iterations=30, plane_radius=3.0,
                              symmetric=True, robust=robust)
        return np.degrees(Rotation.from_matrix(T[:3, :3]).magnitude())

    # the creased part of b lies off a's plane, and pulls the hinge its way
    assert error(False) > 3.0
    # its pairs' normals disagree by 20 degrees, and their residuals stand out: weighed out
    assert error(True) < 0.3


def test_robust_weights_leave_a_clean_curved_seam_alone():
    a, b = _cylinder_halves()
    T = seam.polish_sides(a, b, _hinge(1.0), h=0.5, iterations=30, plane_radius=3.0,
                          symmetric=True, robust=True)
    assert abs(np.degrees(np.arctan2(T[1, 0], T[0, 0]))) < 0.01


def test_symmetric_seam_rows_are_the_derivative_of_their_residuals():
    a, b = _cylinder_halves()
    T = _hinge(0.5)
    J, r = seam.seam_rows(a, b, T, h=0.5, plane_radius=5.0, symmetric=True)
    edge = 3 * int(np.isfinite(a.edge_tree.query(
        b.edge @ T[:3, :3].T + T[:3, 3], distance_upper_bound=0.75)[0]).sum())
    surface = slice(edge, None)  # the rows after the edge term's three per station
    for k in range(6):
        x = np.zeros(6)
        x[k] = 1e-6
        J2, r2 = seam.seam_rows(a, b, small_motion(x) @ T, h=0.5, plane_radius=5.0,
                                symmetric=True)
        assert len(r2) == len(r)  # the same pairs
        fd = (r - r2) / 1e-6
        # the turn of the normalisation of n_a + n_b is left out: a term in the residual,
        # here a hinge of 0.5 degrees, so a few per cent of the surface rows at most
        scale = np.abs(J[surface, k]).max()
        np.testing.assert_allclose(fd[surface], J[surface, k], atol=0.02 * scale + 1e-9)
        np.testing.assert_allclose(fd[:edge], J[:edge, k], atol=1e-6 * np.abs(J[:, k]).max())


def test_polish_sides_is_polish_join_on_prebuilt_sides():
    pa, na, ea, pb, nb, eb, T = _half_discs()
    start = np.eye(4)
    start[:3, :3] = Rotation.from_rotvec([0.01, -0.01, 0.01]).as_matrix()
    sa, sb = seam.seam_side(pa, na, ea, h=1.0), seam.seam_side(pb, nb, eb, h=1.0)
    for steps in (2, 15):
        np.testing.assert_allclose(
            seam.polish_sides(sa, sb, start @ T, h=1.0, iterations=steps),
            seam.polish_join(pa, na, ea, pb, nb, eb, start @ T, h=1.0, iterations=steps))


def test_seam_support_counts_the_close_stations_and_discounts_their_distance():
    pa, na, ea, pb, nb, eb, T = _half_discs()
    sa, sb = seam.seam_side(pa, na, ea, h=1.0), seam.seam_side(pb, nb, eb, h=1.0)
    assert seam.seam_support(sa, sb, T, h=1.0) == pytest.approx(len(eb))
    lift = np.eye(4)
    lift[2, 3] = 0.5  # every station 0.5 h off a's edge: exp(-0.25) each
    assert seam.seam_support(sa, sb, lift @ T, h=1.0) == pytest.approx(
        len(eb) * np.exp(-0.25), rel=0.02)
    lift[2, 3] = 2.0  # beyond the 1.5 h gate
    assert seam.seam_support(sa, sb, lift @ T, h=1.0) == 0.0


def test_geodesic_curvature_of_a_disc_rim_and_of_a_hole():
    # the rim of a disc of radius r turns into the disc: kappa_g = +1/r; the same circle
    # bounding a plate with a hole (the fragment outside) turns away from it: -1/r
    pts, nrm, st, tg = _disc()
    r = np.linalg.norm(st[0])
    kappa = np.full(len(st), 1.0 / r)
    normal = -st / r  # the principal normal points to the centre
    kg = seam.geodesic_curvature(kappa, normal, seam.station_frames(st, tg, pts, nrm,
                                                                    radius=2.0))
    np.testing.assert_allclose(kg, 1.0 / r, rtol=1e-6)
    ring = np.vstack([pts * 0.4, 1.6 * pts[np.linalg.norm(pts, axis=1) > 12.5]])
    ring = ring[np.linalg.norm(ring, axis=1) > r + 0.25]
    kg_out = seam.geodesic_curvature(kappa, normal, seam.station_frames(
        st, tg, ring, np.tile([0.0, 0.0, 1.0], (len(ring), 1)), radius=3.0))
    np.testing.assert_allclose(kg_out, -1.0 / r, rtol=1e-6)


def test_fit_circles_recovers_centre_axis_and_radius():
    t = np.linspace(0.2, 1.4, 40)
    R = Rotation.from_euler("xyz", [0.3, -0.7, 1.1]).as_matrix()
    arc = np.column_stack([25 * np.cos(t), 25 * np.sin(t), np.zeros_like(t)]) @ R.T + [3, -2, 7]
    line = np.column_stack([t, 2 * t, -t])
    centre, axis, radius = seam.fit_circles(np.stack([arc, line]))
    assert radius[0] == pytest.approx(25.0, rel=1e-9)
    assert np.allclose(centre[0], [3, -2, 7], atol=1e-8)
    assert abs(axis[0] @ R[:, 2]) == pytest.approx(1.0, abs=1e-12)
    assert radius[1] > 1e6  # a straight set: no finite circle


def _cut_sheet(height, motion=None):
    """A sheet ``z = height(x, y)`` on a 0.5 grid, cut along the x axis: the two sides'
    points, analytic normals and edge rows. b's side is moved by the inverse of `motion`
    (4, 4), so that `motion` is the true join (default: the identity, one frame)."""
    g = np.arange(-15.0, 15.0 + 1e-9, 0.5)
    x, y = np.meshgrid(g, np.arange(-9.75, 10.0, 0.5))
    x, y = x.ravel(), y.ravel()
    eps = 1e-4

    def point(x, y):
        return np.column_stack([x, y, height(x, y)])

    def normal(x, y):
        zx = (height(x + eps, y) - height(x - eps, y)) / (2 * eps)
        zy = (height(x, y + eps) - height(x, y - eps)) / (2 * eps)
        n = np.column_stack([-zx, -zy, np.ones_like(x)])
        return n / np.linalg.norm(n, axis=1, keepdims=True)

    inv = np.linalg.inv(np.eye(4) if motion is None else motion)
    sides = []
    for k, (mask, row) in enumerate(((y > 0, 0.25), (y < 0, -0.25))):
        edge, pts, nrm = point(g, np.full_like(g, row)), point(x[mask], y[mask]), \
            normal(x[mask], y[mask])
        if k == 1:
            edge, pts = (q @ inv[:3, :3].T + inv[:3, 3] for q in (edge, pts))
            nrm = nrm @ inv[:3, :3].T
        sides.append(seam.seam_side(pts, nrm, edge, h=0.5))
    return sides


def test_slide_motions_move_a_circle_along_itself():
    t = np.linspace(0.0, 1.0, 40)
    circle = np.column_stack([10 * np.cos(t), 10 * np.sin(t), 3 + 0 * t])
    for M in seam.slide_motions(circle, 2.0):
        moved = circle @ M[:3, :3].T + M[:3, 3]
        np.testing.assert_allclose(np.hypot(moved[:, 0], moved[:, 1]), 10.0, atol=1e-9)
        np.testing.assert_allclose(moved[:, 2], 3.0, atol=1e-9)
        # each point moves by the chord of an arc of length 2
        np.testing.assert_allclose(np.linalg.norm(moved - circle, axis=1), 20 * np.sin(0.1))
    line = np.column_stack([np.linspace(0, 9, 10), np.zeros(10), np.zeros(10)])
    shifts = sorted(M[0, 3] for M in seam.slide_motions(line, 1.5))
    assert shifts == pytest.approx([-1.5, 1.5])


def test_self_slides_keep_a_sphere_on_itself_where_the_seams_circle_misses_its_axis():
    # a clean break of a sphere (radius 30) along a circle of latitude, its stations
    # jittered by 0.15: fitted to a short arc (a quarter of a radian), the circle's axis
    # tilts, and sliding about it moves the sphere off itself; the screw fitted to the
    # seam and the surface together is a rotation about an axis through the centre
    rng = np.random.default_rng(0)
    polar, azimuth = np.radians(rng.uniform(40, 55, 3000)), rng.uniform(0.0, 0.5, 3000)
    band = 30.0 * np.column_stack([np.sin(polar) * np.cos(azimuth),
                                   np.sin(polar) * np.sin(azimuth), np.cos(polar)])
    a = np.linspace(0.0, 0.5, 40)
    ring = 30.0 * np.sin(np.radians(40.0))
    arc = np.column_stack([ring * np.cos(a), ring * np.sin(a),
                           30.0 * np.cos(np.radians(40.0)) + 0 * a])
    jittered = arc + rng.normal(scale=0.15, size=arc.shape)

    def off_sphere(motions):
        return max(np.max(np.abs(np.linalg.norm(band @ M[:3, :3].T + M[:3, 3], axis=1) - 30.0))
                   for M in motions)

    screws = seam.self_slides(jittered, band, band / 30.0, 2.5,
                              seam_scale=seam.circle_deviation(jittered), surface_scale=0.01)
    assert off_sphere(screws) < 0.01 < 0.3 < off_sphere(seam.slide_motions(jittered, 2.5))
    moved = [arc @ M[:3, :3].T + M[:3, 3] for M in screws]
    for m in moved:  # along the seam's circle, by about the slide
        np.testing.assert_allclose(np.hypot(m[:, 0], m[:, 1]), ring, atol=0.3)
        assert 2.0 < np.mean(np.linalg.norm(m - arc, axis=1)) < 3.5
    assert np.mean(moved[0][:, 1] - arc[:, 1]) * np.mean(moved[1][:, 1] - arc[:, 1]) < 0


def test_self_slides_of_a_straight_seam_on_a_plane_and_of_degenerate_seams():
    # a straight cut of a plane slides along its line; stations that repeat carry no
    # tangent, and a seam of fewer than 3 that do gives no slide
    rng = np.random.default_rng(1)
    plane = np.column_stack([rng.uniform(0, 20, 500), rng.uniform(0, 5, 500), np.zeros(500)])
    up = np.tile([0.0, 0.0, 1.0], (500, 1))
    line = np.column_stack([np.linspace(0, 20, 30), np.zeros(30), np.zeros(30)])
    for seam_points in (line, np.repeat(line, 2, axis=0)):
        M = seam.self_slides(seam_points, plane, up, 2.0, seam_scale=0.05, surface_scale=0.05)
        assert M.shape == (2, 4, 4)
        np.testing.assert_allclose(M[:, :3, :3], np.tile(np.eye(3), (2, 1, 1)), atol=1e-9)
        assert sorted(M[:, 0, 3]) == pytest.approx([-2.0, 2.0])
    same = np.repeat(line[:2], 5, axis=0)
    assert seam.self_slides(same, plane, up, 2.0, seam_scale=0.05,
                            surface_scale=0.05).shape == (0, 4, 4)


def test_slide_return_tells_a_locked_seam_from_a_sliding_one():
    # seams that map onto themselves slid along them, across surfaces that do too: a
    # straight cut across a cylinder-like sheet, a circular cut of a sphere (the rim of a
    # bowl); the polish leaves them slid
    for height in (lambda x, y: 0.4 * y + 0.03 * y**2,
                   lambda x, y: 30.0 - np.sqrt(900.0 - x**2 - y**2)):
        a, b = _cut_sheet(height)
        assert seam.slide_return(a, b, np.eye(4), b.edge, h=0.5, slide=2.5) < 0.1
    # a seam that wiggles by about one spacing: slid 5 h, the polish pulls it back
    a, b = _cut_sheet(lambda x, y: 0.4 * y + np.cos(x / 2.0) * np.cos(y / 2.0))
    assert seam.slide_return(a, b, np.eye(4), b.edge, h=0.5, slide=2.5) > 0.7
    # the same with b in a frame of its own: the slides act on b's seam where the join
    # puts it
    G = np.eye(4)
    G[:3, :3] = Rotation.from_rotvec([0.4, -0.3, 0.9]).as_matrix()
    G[:3, 3] = [7.0, -4.0, 12.0]
    a, b = _cut_sheet(lambda x, y: 0.4 * y + np.cos(x / 2.0) * np.cos(y / 2.0), motion=G)
    assert seam.slide_return(a, b, G, b.edge, h=0.5, slide=2.5) > 0.7
    a, b = _cut_sheet(lambda x, y: 0.4 * y + 0.03 * y**2, motion=G)
    assert seam.slide_return(a, b, G, b.edge, h=0.5, slide=2.5) < 0.1


def test_slide_departure_tells_a_surface_that_slides_onto_itself_from_one_that_does_not():
    # a sheet that is a cylinder along the seam, and a sphere cut along a plane section:
    # slid along the seam (a line, a circle) each maps onto itself, and its points lie
    # from their slid neighbours as they do from their own (the noise and the sampling)
    for height in (lambda x, y: 0.4 * y + 0.03 * y**2,
                   lambda x, y: 30.0 - np.sqrt(900.0 - x**2 - y**2)):
        pts, nrm, edge = noisy_sheet(height)
        d = seam.slide_departure(pts, nrm, edge, h=0.5, slide=2.5, radius=5.0)
        assert 0.7 < d < 1.5
    # a sheet cut along a straight line, its slope across the seam changing along it by
    # 0.02 x per unit (not at an even rate, which a screw would follow: a helicoid): 2.5
    # units along, the surface 1-5 units from the seam stands off itself by several times
    # its noise of 0.02, however it is slid
    pts, nrm, edge = noisy_sheet(lambda x, y: 0.4 * y + 0.01 * x**2 * y)
    assert seam.slide_departure(pts, nrm, edge, h=0.5, slide=2.5, radius=5.0) > 5.0
    # a slope that turns at an even rate (to first order: a helicoid about the cut) slides
    # onto itself along a screw
    pts, nrm, edge = noisy_sheet(lambda x, y: 0.4 * y + 0.05 * x * y)
    assert seam.slide_departure(pts, nrm, edge, h=0.5, slide=2.5, radius=5.0) < 2.0
    # a seam too short to slide along: nothing stays on the fragment
    assert np.isnan(seam.slide_departure(pts[:5], nrm[:5], edge, h=0.5, slide=2.5, radius=5.0))


def _profile_sheet(seam, n=4000, seed=0, noise=0.0):
    """Points and normals of an extruded parabolic sheet ``z = x^2 / 20`` (x in [-10, 10],
    y in [0, 10]) and a seam on it: ``"profile"``, its end y = 0; ``"oblique"``, a cut
    at 31 degrees to the extrusion's motion; ``"wiggle"``, a cut round the end that wanders by 1."""
    rng = np.random.default_rng(seed)
    x, y = rng.uniform(-10, 10, n), rng.uniform(0, 10, n)
    p = np.column_stack([x, y, x**2 / 20.0])
    nrm = np.column_stack([-x / 10.0, np.zeros(n), np.ones(n)])
    nrm /= np.linalg.norm(nrm, axis=1, keepdims=True)
    p += noise * rng.standard_normal(n)[:, None] * nrm
    s = np.linspace(-8, 8, 60)
    ys = {"profile": 0 * s, "oblique": 5.0 + 0.6 * s, "wiggle": np.sin(s)}[seam]
    e = np.column_stack([s, ys, s**2 / 20.0])
    t = np.gradient(e, axis=0)
    return p, nrm, e, t / np.linalg.norm(t, axis=1, keepdims=True)


def test_cross_slides_move_an_extrusions_profile_square_across_itself():
    # the end profile of an extruded sheet: the extrusion is the surface's motion, and it
    # moves the profile square across itself, by the RMS slide
    p, nrm, e, t = _profile_sheet("profile")
    alignment, M = seam.cross_slides(e, t, p, nrm, 2.0, surface_scale=0.01)
    assert alignment < 1e-6
    for m in M:
        np.testing.assert_allclose(m[:3, :3], np.eye(3), atol=1e-6)
        np.testing.assert_allclose(np.abs(m[:3, 3]), [0.0, 2.0, 0.0], atol=1e-4)
    # an oblique cut is moved partly along itself: cos^2 = 0.36 / (1.36 + x^2 / 100) of its
    # tangent (1, 0.6, x / 10) to the extrusion, 0.237 at the median |x| = 4; one that
    # wanders is not moved square across itself either
    oblique = seam.cross_slides(*_profile_sheet("oblique")[2:], p, nrm, 2.0,
                                surface_scale=0.01)[0]
    assert oblique == pytest.approx(0.237, abs=0.01)
    assert seam.cross_slides(*_profile_sheet("wiggle")[2:], p, nrm, 2.0,
                             surface_scale=0.01)[0] > 0.05
    assert np.isnan(seam.cross_slides(e[:2], t[:2], p, nrm, 2.0, surface_scale=0.01)[0])


def test_section_departure_tells_a_cross_section_from_a_cut_across_a_generic_surface():
    # the profile of the extruded sheet, with noise 0.02: the motion keeps the sheet on
    # itself (a departure of about 1) and moves the seam square across itself
    p, nrm, e, t = _profile_sheet("profile", noise=0.02)
    alignment, departure = seam.section_departure(p, nrm, e, t, h=0.25, slide=1.25,
                                                  radius=2.5)
    assert alignment < 0.005 and departure < 2.0
    # a sheet with no motion of its own: whatever moves its edge across itself moves it
    # off itself
    x, y = p[:, 0], p[:, 1]
    bumpy = np.column_stack([x, y, x**2 / 20.0 + 0.2 * np.cos(x) * np.cos(y)])
    g = np.column_stack([-x / 10.0 + 0.2 * np.sin(x) * np.cos(y), 0.2 * np.cos(x) * np.sin(y),
                         np.ones(len(x))])
    g /= np.linalg.norm(g, axis=1, keepdims=True)
    edge = np.column_stack([e[:, 0], e[:, 1], e[:, 2] + 0.2 * np.cos(e[:, 0])])
    assert seam.section_departure(bumpy, g, edge, t, h=0.25, slide=1.25, radius=2.5)[1] > 3.0
    # too few points near the seam
    far = e + [0.0, 100.0, 0.0]
    assert np.isnan(seam.section_departure(p, nrm, far, t, h=0.25, slide=1.25,
                                           radius=2.5)).all()


def test_cross_slides_on_a_cylinder_move_a_square_cut_along_the_axis():
    # a cylinder (radius 10) cut square to its axis: of its motions (turns about the axis,
    # slides along it), only the slide moves the circular cut square across itself
    rng = np.random.default_rng(2)
    a, z = rng.uniform(0.0, 1.5, 3000), rng.uniform(0.0, 8.0, 3000)
    points = np.column_stack([10.0 * np.cos(a), 10.0 * np.sin(a), z])
    normals = np.column_stack([np.cos(a), np.sin(a), 0 * a])
    c = np.linspace(0.1, 1.4, 50)
    cut = np.column_stack([10.0 * np.cos(c), 10.0 * np.sin(c), 0 * c])
    t = np.column_stack([-np.sin(c), np.cos(c), 0 * c])
    alignment, M = seam.cross_slides(cut, t, points, normals, 2.0, surface_scale=0.01)
    assert alignment < 1e-6
    for m in M:
        np.testing.assert_allclose(m[:3, :3], np.eye(3), atol=1e-6)
        np.testing.assert_allclose(np.abs(m[:3, 3]), [0.0, 0.0, 2.0], atol=1e-4)


def test_cross_slides_take_the_median_and_leave_out_stations_without_a_tangent():
    # the profile of the extruded sheet whose two ends turn off along the extrusion, as a
    # contour does where it leaves the seam (a fifth of the stations): the median still
    # finds the profile square to the extrusion, where the mean would not
    p, nrm, e, t = _profile_sheet("profile")
    ends = np.r_[0:6, 54:60]
    t = t.copy()
    t[ends] = [0.0, 1.0, 0.0]
    alignment, _ = seam.cross_slides(e, t, p, nrm, 2.0, surface_scale=0.01)
    assert alignment < 1e-6
    # tangents of any length count by their direction; zero and NaN ones are left out
    scaled = t * np.linspace(0.5, 3.0, len(t))[:, None]
    assert seam.cross_slides(e, scaled, p, nrm, 2.0, surface_scale=0.01)[0] < 1e-6
    broken = t.copy()
    broken[10], broken[20] = 0.0, np.nan
    assert seam.cross_slides(e, broken, p, nrm, 2.0, surface_scale=0.01)[0] < 1e-6
    none = np.full_like(t, np.nan)
    none[:2] = t[:2]
    alignment, M = seam.cross_slides(e, none, p, nrm, 2.0, surface_scale=0.01)
    assert np.isnan(alignment) and M.shape == (0, 4, 4)
