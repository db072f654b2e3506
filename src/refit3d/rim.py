"""The vessel's own rim: circular arcs of outline that several fragments share.

A fracture line is jagged; the rim of a wheel-made vessel (or its base ring, or the round
edge of a machined part) is one circle, and every fragment that carries a piece of it
carries an arc of the same radius. A seam can never run along it. The per-fragment test
of :func:`refit3d.seam.smooth_stations` finds only the middle of such an arc (a station
needs a clean circle on either side of it), and now and then a short, circular stretch
of fracture. Here an arc counts as rim when arcs of about the same radius turn up on
several fragments, and then all of it is marked, ends included. A fracture that runs
along a parallel of a surface of revolution (round a neck) is such an arc too, on the
fragments of both sides; so the pipeline only lets the rim make a weak join suspect
(:func:`refit3d.joins.rim_seam`).

Pure functions over numpy arrays; :func:`refit3d.joins.with_rims` applies them to the
fragments' match data (paper 2.2: which contour stretches can mate at all).
"""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np

from refit3d.seam import fit_circles

__all__ = ["RIM_MIN_FRAGMENTS", "RIM_MIN_SAGITTA_H", "RIM_RADIUS_TOL", "circular_arcs",
           "rim_stations"]

#: Arcs are of one circle when their radii differ by less than this fraction.
RIM_RADIUS_TOL = 0.05
#: A circle counts as the rim when arcs of its radius lie on at least this many fragments.
RIM_MIN_FRAGMENTS = 3
#: An arc's radius is measured only if the arc bulges (sagitta ``L^2 / 8 r``) at least
#: this many spacings h: a nearly straight arc has no meaningful radius.
RIM_MIN_SAGITTA_H = 1.0


def circular_arcs(smooth: np.ndarray, *, closed: bool, half_window: int) -> list[np.ndarray]:
    """The stations of each circular arc of a curve.

    A station is smooth when the ``2 half_window + 1`` stations around it lie on a circle
    (:func:`refit3d.seam.smooth_stations`); so a run of smooth stations, widened by
    `half_window` on either side, is one circular arc.

    Parameters
    ----------
    smooth : ndarray of shape (M,), bool
    closed : bool
        Runs wrap around a closed curve.
    half_window : int
        Stations.

    Returns
    -------
    list of ndarray of int64
        Station indices of each arc in traversal order (unique; the whole curve if every
        station is smooth).
    """
    smooth = np.asarray(smooth, dtype=bool)
    m = len(smooth)
    if m == 0 or not smooth.any():
        return []
    if smooth.all():
        return [np.arange(m, dtype=np.int64)]
    start = int(np.flatnonzero(~smooth)[0]) if closed else 0
    order = (np.arange(m) + start) % m  # a closed curve is read from a non-smooth station
    s = smooth[order]
    edges = np.diff(np.r_[0, s.astype(np.int8), 0])
    arcs = []
    for lo, hi in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1), strict=True):
        pos = np.arange(lo - half_window, hi + half_window)
        if closed:
            pos = pos[: m] % m
            idx = order[pos]
        else:
            idx = order[np.unique(np.clip(pos, 0, m - 1))]
        arcs.append(idx.astype(np.int64))
    return arcs


def rim_stations(curves: Sequence[Sequence[tuple[np.ndarray, np.ndarray, bool, int]]], *,
                 h: Sequence[float]) -> list[list[np.ndarray]]:
    """Which stations of every fragment's curves lie on the rim.

    Parameters
    ----------
    curves : sequence (per fragment) of sequences (per curve) of tuples
        ``(stations (M, 3), smooth (M,) bool, closed, half_window)``: the curve's points at
        a uniform arc-length step and its smooth stations
        (:func:`refit3d.seam.smooth_stations` with that half window).
    h : sequence of float
        Point spacing of each fragment.

    Returns
    -------
    list (per fragment) of lists (per curve) of ndarray of shape (M,), bool
        True on every arc (:func:`circular_arcs`) whose radius is that, within
        ``RIM_RADIUS_TOL``, of arcs on at least ``RIM_MIN_FRAGMENTS - 1`` other fragments;
        arcs whose sagitta is under ``RIM_MIN_SAGITTA_H`` h are never rim. Fewer than
        ``RIM_MIN_FRAGMENTS`` fragments: no rim is found.
    """
    arcs = []  # (fragment, curve, station indices, radius)
    for f, (frag, hf) in enumerate(zip(curves, h, strict=True)):
        for c, (stations, smooth, closed, half_window) in enumerate(frag):
            stations = np.asarray(stations, dtype=np.float64)
            for idx in circular_arcs(smooth, closed=closed, half_window=half_window):
                if len(idx) < 3:
                    continue
                p = stations[idx]
                radius = float(fit_circles(p[None])[2][0])
                length = float(np.linalg.norm(np.diff(p, axis=0), axis=1).sum())
                if np.isfinite(radius) and length**2 / (8.0 * radius) >= RIM_MIN_SAGITTA_H * hf:
                    arcs.append((f, c, idx, radius))
    out = [[np.zeros(len(stations), dtype=bool) for stations, *_ in frag] for frag in curves]
    radii = np.array([a[3] for a in arcs])
    frags = np.array([a[0] for a in arcs], dtype=np.int64)
    for f, c, idx, radius in arcs:
        near = np.abs(radii - radius) < RIM_RADIUS_TOL * radius
        if len(np.unique(frags[near & (frags != f)])) + 1 >= RIM_MIN_FRAGMENTS:
            out[f][c][idx] = True
    return out
