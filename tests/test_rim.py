"""The vessel's rim: circular arcs shared by several fragments (refit3d.rim)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from refit3d import rim, seam


def test_circular_arcs_widen_each_run_of_smooth_stations_and_wrap_a_closed_curve():
    smooth = np.zeros(20, dtype=bool)
    smooth[[0, 1, 18, 19]] = True  # one run across the seam of a closed curve
    smooth[9:11] = True
    arcs = rim.circular_arcs(smooth, closed=True, half_window=2)
    assert sorted(map(tuple, arcs)) == [(7, 8, 9, 10, 11, 12), (16, 17, 18, 19, 0, 1, 2, 3)]
    open_arcs = rim.circular_arcs(smooth, closed=False, half_window=2)
    assert sorted(map(tuple, open_arcs)) == [(0, 1, 2, 3), (7, 8, 9, 10, 11, 12),
                                             (16, 17, 18, 19)]
    assert rim.circular_arcs(np.ones(7, bool), closed=True, half_window=3)[0].tolist() == \
        list(range(7))
    assert rim.circular_arcs(np.zeros(7, bool), closed=True, half_window=3) == []


def _sherd_outline(radius, arc_deg, seed):
    """A closed outline at unit spacing: an arc of a circle of `radius` (the rim, if it is
    shared), closed by a jagged fracture line of random waves; moved rigidly so no two
    share a frame."""
    rng = np.random.default_rng(seed)
    t = np.deg2rad(np.arange(0.0, arc_deg, np.rad2deg(1.0 / radius)))
    arc = np.column_stack([radius * np.cos(t), radius * np.sin(t), np.zeros_like(t)])
    a, b = arc[-1], arc[0]
    chord = np.linalg.norm(a - b)
    s = np.linspace(0, 1, int(chord * 1.6))[1:-1, None]
    inward = -(a + b) / np.linalg.norm(a + b)
    waves = sum(rng.uniform(1.0, 2.5) * np.sin(np.pi * s * k) for k in rng.integers(4, 16, 3))
    jag = a + (b - a) * s + inward * (0.35 * chord * np.sin(np.pi * s) + waves)
    pts = np.vstack([arc, jag])
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    return pts @ (q * np.sign(np.linalg.det(q))).T + rng.normal(size=3) * 100, len(arc)


def _inputs(outlines, half_window=8):
    out = []
    for pts, _ in outlines:
        smooth = seam.smooth_stations(pts, closed=True, half_window=half_window, tol=0.3)
        out.append([(pts, smooth, True, half_window)])
    return out


def test_rim_stations_mark_the_whole_arc_that_three_fragments_share():
    shared = [_sherd_outline(60.0, arc, seed) for seed, arc in enumerate((55, 70, 48))]
    other = _sherd_outline(25.0, 120, 7)  # an arc of another radius: not the rim
    curves = _inputs(shared + [other])
    got = rim.rim_stations(curves, h=[1.0] * 4)
    for (pts, n_arc), (_, smooth, _, _), on_rim in zip(shared, [c[0] for c in curves[:3]],
                                                       [g[0] for g in got[:3]], strict=True):
        # the per-station test finds the middle of the arc only; the rim is all of it ...
        assert not smooth[:3].any() and not smooth[n_arc - 3:n_arc].any()
        assert on_rim[3:n_arc - 3].all()
        # ... and not the fracture line beyond its corners
        assert on_rim[n_arc + 3:len(pts) - 3].mean() < 0.1
    assert not got[3][0].any()
    # two fragments are not enough to call a circle the rim
    assert not any(g[0].any() for g in rim.rim_stations(curves[:2], h=[1.0] * 2))
    # the fragments' order does not matter
    rev = rim.rim_stations(curves[::-1], h=[1.0] * 4)[::-1]
    assert all(np.array_equal(a[0], b[0]) for a, b in zip(got, rev, strict=True))


def test_a_nearly_straight_arc_has_no_radius_to_share():
    flat = [_sherd_outline(5000.0, 1.0, seed) for seed in range(3)]
    assert flat[0][1] > 60  # 87 stations of an almost straight edge
    got = rim.rim_stations(_inputs(flat), h=[1.0] * 3)
    assert not any(g[0].any() for g in got)


@pytest.mark.parametrize("tol", [rim.RIM_RADIUS_TOL])
def test_arcs_of_radii_further_apart_than_the_tolerance_are_not_one_circle(tol):
    outl = [_sherd_outline(60.0 * (1 + 2.5 * tol) ** k, 60, k) for k in range(3)]
    got = rim.rim_stations(_inputs(outl), h=[1.0] * 3)
    assert not any(g[0].any() for g in got)


def _rim_sherds() -> tuple:
    """Three sherd outlines sharing a rim of radius 60 (:func:`_sherd_outline`) and their
    match data (edge stations = outline points, smooth stations marked, no rim labels)."""
    from types import SimpleNamespace

    from refit3d import joins

    outl = [_sherd_outline(60.0, arc, seed) for seed, arc in enumerate((55, 70, 48))]
    data = []
    for pts, _ in outl:
        c = SimpleNamespace(points=pts, closed=True, step=1.0)
        half = joins._smooth_half_window(c, 1.0)
        smooth = seam.smooth_stations(pts, closed=True, half_window=half,
                                      tol=joins.SMOOTH_DEV_H)
        data.append(joins.MatchData(h=1.0, curves=[c], frames=[None], edges=[pts],
                                    smooth=[smooth], points=pts, normals=pts))
    return outl, data


def test_with_rims_marks_the_rim_and_rim_seam_tells_a_seam_along_it():
    from refit3d import joins

    outl, data = _rim_sherds()
    out = joins.with_rims(data)
    for d, o, (_, n_arc) in zip(data, out, outl, strict=True):
        assert d.rim == [] and np.array_equal(o.smooth[0], d.smooth[0])  # input untouched
        assert o.rim[0][:n_arc].all() and not d.smooth[0][:n_arc].all()

    def join(stations_a, stations_b):
        # measured as staying where it is slid along its seam, its surfaces sliding onto
        # themselves (joins.slide_locked)
        return joins.Join(a=0, b=1, curve_a=0, curve_b=0, transform=np.eye(4), score=30.0,
                          lcs_length=0, similarity=0.0, m=0, n=0, pairs=np.empty((0, 2)),
                          rms=0.0, seam_length=float(len(stations_a)), accepted=True,
                          reason="", seam=(np.asarray(stations_a), np.asarray(stations_b)),
                          evidence={"slide_return": 0.0, "slide_departure": 1.0})

    n0, n1 = outl[0][1], outl[1][1]
    # a 40-station seam on the end of fragment 0's rim arc, against the end of fragment 1's
    # rim arc and its fracture: along the rim
    along = join(range(n0 - 40, n0), range(n1 - 6, n1 + 34))
    assert joins.rim_seam(along, out)
    # against fragment 1's fracture alone, a shaped edge that no circle fits, fragment 0's
    # "rim" there can only be a chance arc: not suspect
    shaped_mate = join(range(n0 - 40, n0), range(n1 + 5, n1 + 45))
    assert not joins.rim_seam(shaped_mate, out)
    assert not joins.rim_seam(along, data)  # no rim labels (not from with_rims): never
    # a join that the polish pulled back when slid along its seam is locked, rim or not
    locked = dataclasses.replace(along, evidence={"slide_return": joins.MIN_SLIDE_RETURN,
                                                  "slide_departure": float("nan")})
    assert not joins.rim_seam(locked, out)
    stays = dataclasses.replace(along, evidence={"slide_return": 0.1, "slide_departure": 1.0})
    assert joins.rim_seam(stays, out)
    # so is one whose surfaces leave themselves when slid along it (a plane cut across a
    # generic surface), however smooth the seam
    held = dataclasses.replace(along, evidence={"slide_return": 0.1,
                                                "slide_departure": joins.MIN_SLIDE_DEPARTURE})
    assert not joins.rim_seam(held, out)
    # but a seam along the rim of both fragments stays suspect when only the polish pulls
    # it back: a sherd laid rim on rim, turned about the seam's normal, continues the wall
    # as a mirror image, and the rim's own shape locks that fit; only its surfaces leaving
    # themselves clear it
    rim_on_rim = join(range(n0 - 40, n0), range(0, 40))
    for ev in (locked.evidence, stays.evidence):
        assert joins.rim_seam(dataclasses.replace(rim_on_rim, evidence=ev), out)
    assert not joins.rim_seam(dataclasses.replace(rim_on_rim, evidence=held.evidence), out)
    # the same seam on the fracture lines of both fragments
    assert not joins.rim_seam(join(range(n0 + 5, n0 + 45), range(n1 + 5, n1 + 45)), out)


def test_rim_contact_tells_a_contact_along_the_rim_from_one_along_the_fracture():
    from types import SimpleNamespace

    from refit3d import align, joins

    outl, data = _rim_sherds()
    out = joins.with_rims(data)
    # fragment 1's rim laid along fragment 0's: the first 40 stations of both arcs are
    # congruent (one circle, one step)
    (pa, _), (pb, _) = outl[0], outl[1]
    T = align.kabsch(pb[:40], pa[:40])
    assert np.allclose(pb[:40] @ T[:3, :3].T + T[:3, 3], pa[:40], atol=1e-6)
    assert joins.rim_contact(out[0], 0, out[1], 0, T, 40.0)
    assert not joins.rim_contact(data[0], 0, data[1], 0, T, 40.0)  # no rim labels: never
    # fragment 0's fracture line along itself: no rim on either side of the contact
    n0 = outl[0][1]
    jag = pa[n0 + 3:-3]
    flat = dataclasses.replace(out[0], curves=[SimpleNamespace(points=jag, closed=False,
                                                                step=1.0)],
                               edges=[jag], smooth=[np.zeros(len(jag), bool)],
                               rim=[np.zeros(len(jag), bool)])
    assert not joins.rim_contact(out[0], 0, flat, 0, np.eye(4), float(len(jag)))
    # fragment 0's rim along a fracture line (stations not marked rim): the rim on one side
    # only is a fracture along an arc of the rim's radius, not a rim on a rim
    arc = pa[:n0]
    bare = dataclasses.replace(flat, curves=[SimpleNamespace(points=arc, closed=False,
                                                              step=1.0)],
                               edges=[arc], smooth=[np.zeros(n0, bool)],
                               rim=[np.zeros(n0, bool)])
    assert not joins.rim_contact(out[0], 0, bare, 0, np.eye(4), float(n0))
    assert joins.rim_contact(out[0], 0, dataclasses.replace(bare, rim=[np.ones(n0, bool)]),
                             0, np.eye(4), float(n0))
