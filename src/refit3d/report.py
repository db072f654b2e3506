"""Outputs of a reassembly: transforms.json, assembled.ply, report.html, before/after PNGs.

Only this module, :mod:`refit3d.io` and :mod:`refit3d.cli` touch files (DESIGN.md). Every
file is written atomically (temporary file beside the target, then rename), so re-running
into the same folder replaces the files cleanly and an interrupted run leaves the old ones.

``report.html`` is one self-contained page that works offline: the 3-D viewer is a small
canvas renderer written here (orthographic projection with a z-buffer, no WebGL, no
external script), the curvature / torsion profiles are inline SVG, and the point data is
embedded as base64 arrays quantized to 16 bits per coordinate.
"""

from __future__ import annotations

import base64
import html
import json
import math
import os
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from refit3d.colors import palette
from refit3d.io import atomic_output, write_json, write_ply

__all__ = ["MAX_VIEW_POINTS", "write_outputs"]

#: Most points drawn per 3-D view of the report (two views: scanned and reassembled).
MAX_VIEW_POINTS = 30_000
#: Most points per fragment set drawn in each PNG.
_MAX_PNG_POINTS = 20_000
#: Most rejected candidates listed in the report (best score first).
_MAX_REJECTED_ROWS = 300
#: Fewest points kept per fragment when subsampling (small fragments stay visible).
_MIN_FRAGMENT_POINTS = 300

# The seams are drawn in black, which is not in the fragment palette (refit3d.colors).
_SEAM_RGB = (0, 0, 0)


def _hex(rgb: Sequence[int]) -> str:
    return "#{:02x}{:02x}{:02x}".format(*(int(c) for c in rgb))


# ---------------------------------------------------------------------------- geometry


def _apply(T: np.ndarray, pts: np.ndarray) -> np.ndarray:
    """``p' = T @ [p, 1]`` for rows of `pts` (N, 3)."""
    T = np.asarray(T, dtype=np.float64)
    return pts @ T[:3, :3].T + T[:3, 3]


def _subsample_counts(sizes: Sequence[int], budget: int) -> list[int]:
    """Points kept per fragment: proportional to size, at least a few, total about `budget`."""
    sizes = [int(s) for s in sizes]
    total = sum(sizes)
    if total <= budget:
        return sizes
    return [min(s, max(_MIN_FRAGMENT_POINTS, round(budget * s / total))) for s in sizes]


def _even_indices(n: int, k: int) -> np.ndarray:
    """`k` evenly spaced indices into ``range(n)`` (deterministic, no randomness)."""
    if k >= n:
        return np.arange(n)
    return np.unique(np.round(np.linspace(0, n - 1, k)).astype(np.int64))


def _seams(fragments: Sequence, result) -> list[tuple[int, int, np.ndarray, np.ndarray]]:
    """Seam stations of each accepted join, each in its own fragment's frame.

    Returns a list of ``(a, b, points_a (L, 3), points_b (L, 3))``; joins whose curves are
    not available are skipped.
    """
    out = []
    feats = list(getattr(result, "features", []) or [])
    for j in result.joins:
        ca, cb = _curve(feats, j.a, j.curve_a), _curve(feats, j.b, j.curve_b)
        if ca is None or cb is None:
            continue
        pairs = np.asarray(j.pairs, dtype=np.int64).reshape(-1, 2)
        pa, pb = np.asarray(ca.points, dtype=float), np.asarray(cb.points, dtype=float)
        ok = ((pairs >= 0).all(axis=1) & (pairs[:, 0] < len(pa)) & (pairs[:, 1] < len(pb)))
        pairs = pairs[ok]
        out.append((j.a, j.b, pa[pairs[:, 0]], pb[pairs[:, 1]]))
    return out


def _curve(feats: list, frag: int, idx: int):
    if not (0 <= frag < len(feats)):
        return None
    curves = list(getattr(feats[frag], "curves", []) or [])
    return curves[idx] if 0 <= idx < len(curves) else None


def _grid_offsets(units: Sequence[np.ndarray]) -> list[np.ndarray]:
    """Translations that lay point sets side by side on a square-ish grid (x right, y down).

    Parameters
    ----------
    units : list of ndarray of shape (N_i, 3)

    Returns
    -------
    offsets : list of ndarray of shape (3,)
        Adding ``offsets[i]`` centres unit i's bounding box on its grid cell; cells are
        1.15 times the largest bounding-box diagonal apart.
    """
    boxes = [(u.min(axis=0), u.max(axis=0)) for u in units]
    diam = max((float(np.linalg.norm(hi - lo)) for lo, hi in boxes), default=1.0) or 1.0
    cell = 1.15 * diam
    cols = max(1, math.ceil(math.sqrt(len(units))))
    offs = []
    for i, (lo, hi) in enumerate(boxes):
        r, c = divmod(i, cols)
        offs.append(np.array([c * cell, -r * cell, 0.0]) - 0.5 * (lo + hi))
    return offs


def _scene(fragments: Sequence, result, budget: int, *, assembled: bool) -> dict:
    """Subsampled points of one view, their fragment ids and the seam points, in one frame.

    The scanned view lays every fragment out on a grid in its own frame (translated only).
    The assembled view applies the poses; when there is more than one assembly component
    or an unplaced fragment, each component (and each unplaced fragment, in its own frame)
    is moved as a whole onto a grid so that they do not overlap.

    Returns
    -------
    dict with ``points`` (P, 3), ``ids`` (P,) fragment index of each point, ``seams``
    (S, 3): for each accepted join with both sides drawn, the L stations of curve a then
    the L stations of curve b (pairs order), ``frames`` (F, 4, 4) the display transform
    of each fragment, ``units`` the number of separately laid-out groups.
    """
    F = len(fragments)
    counts = _subsample_counts([len(f.points) for f in fragments], budget)
    placed = np.asarray(result.placed, dtype=bool)
    comp = np.asarray(result.component)
    frames = np.tile(np.eye(4), (F, 1, 1))
    if assembled:
        frames[placed] = np.asarray(result.poses, dtype=float)[placed]
        comps = sorted(set(comp[placed].tolist()),
                       key=lambda c: -sum(len(fragments[i].points)
                                          for i in np.flatnonzero(placed & (comp == c))))
        groups = [np.flatnonzero(placed & (comp == c)) for c in comps]
        groups += [np.array([i]) for i in np.flatnonzero(~placed)]
    else:
        groups = [np.array([i]) for i in range(F)]
    if len(groups) > 1:
        units = [np.vstack([_apply(frames[i], fragments[i].points) for i in g]) for g in groups]
        for g, off in zip(groups, _grid_offsets(units), strict=True):
            frames[g, :3, 3] += off
    pts, ids = [], []
    for i, f in enumerate(fragments):
        sel = _even_indices(len(f.points), counts[i])
        pts.append(_apply(frames[i], f.points[sel]))
        ids.append(np.full(len(sel), i, dtype=np.int32))
    seam_pts = []
    for a, b, pa, pb in _seams(fragments, result):
        if assembled and not (placed[a] and placed[b]):
            continue
        seam_pts += [_apply(frames[a], pa), _apply(frames[b], pb)]
    P = np.vstack(pts) if pts else np.zeros((0, 3))
    S = np.vstack(seam_pts) if seam_pts else np.zeros((0, 3))
    return {"points": P, "ids": np.concatenate(ids) if ids else np.zeros(0, np.int32),
            "seams": S, "frames": frames, "units": len(groups)}


# ---------------------------------------------------------------------------- JSON helpers


def _jsonable(x):
    """Plain-JSON copy of `x` (numpy scalars/arrays to Python, non-finite floats to None)."""
    if isinstance(x, dict):
        return {str(k): _jsonable(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return [_jsonable(v) for v in x]
    if isinstance(x, np.ndarray):
        return _jsonable(x.tolist())
    if isinstance(x, (np.bool_, bool)):
        return bool(x)
    if isinstance(x, (np.integer, int)):
        return int(x)
    if isinstance(x, (np.floating, float)):
        v = float(x)
        return v if math.isfinite(v) else None
    if x is None or isinstance(x, str):
        return x
    if isinstance(x, os.PathLike):
        return os.fspath(x)
    return str(x)


def _script_json(obj) -> str:
    """JSON safe to put inside ``<script type="application/json">``."""
    s = json.dumps(_jsonable(obj), separators=(",", ":"), allow_nan=False)
    return s.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def _b64(a: np.ndarray) -> str:
    return base64.b64encode(np.ascontiguousarray(a).tobytes()).decode("ascii")


def _pack_scene(sc: dict) -> dict:
    """Quantize a scene to uint16 (little-endian) around its bounding box, base64-encode."""
    P, S = sc["points"], sc["seams"]
    allp = np.vstack([P, S]) if len(S) else P
    if len(allp) == 0:
        allp = np.zeros((1, 3))
    lo, hi = allp.min(axis=0), allp.max(axis=0)
    ext = np.maximum(hi - lo, 1e-12)

    def q(x: np.ndarray) -> str:
        if len(x) == 0:
            return ""
        return _b64(np.round((x - lo) / ext * 65535).astype("<u2"))

    ids = sc["ids"].astype("<u2")
    return {"lo": lo.tolist(), "ext": ext.tolist(), "n": int(len(P)), "pts": q(P),
            "ids": _b64(ids) if len(ids) else "", "ns": int(len(S)), "seams": q(S)}


# ---------------------------------------------------------------------------- HTML pieces


def _e(x) -> str:
    return html.escape(str(x), quote=True)


def _fmt(x, digits: int = 4) -> str:
    if x is None:
        return "&ndash;"
    if isinstance(x, (bool, np.bool_)):
        return "yes" if x else "no"
    if isinstance(x, (int, np.integer)):
        return str(int(x))
    if isinstance(x, (float, np.floating)):
        v = float(x)
        if not math.isfinite(v):
            return _e(v)
        return f"{v:.{digits}g}"
    return _e(x)


def _curve_label(names: Sequence[str], frag: int, curve: int) -> str:
    name = names[frag] if 0 <= frag < len(names) else f"#{frag}"
    return f"{name} C{curve + 1}"


def _swatch(rgb) -> str:
    return f'<span class="sw" style="background:{_hex(rgb)}"></span>'


_JOIN_HEAD = ("#", "curve 1", "feature points", "curve 2", "feature points",
              "LCS length", "similarity &xi;", "residual rms", "seam length", "score", "verdict")


def _join_rows(joins: Sequence, names: Sequence[str], colors: np.ndarray, *,
               with_reason: bool, in_assembly: bool) -> str:
    rows = []
    for k, j in enumerate(joins, 1):
        ca = _swatch(colors[j.a]) + _e(_curve_label(names, j.a, j.curve_a))
        cb = _swatch(colors[j.b]) + _e(_curve_label(names, j.b, j.curve_b))
        if not j.accepted:
            verdict, cls = "rejected", "rejected"
        elif in_assembly:
            verdict, cls = "accepted", "accepted"
        else:  # passed verification but the assembly did not use it
            verdict, cls = "verified, unused", "unused"
        cells = [str(k), ca, _fmt(j.m), cb, _fmt(j.n), _fmt(j.lcs_length),
                 _fmt(j.similarity, 3), _fmt(j.rms), _fmt(j.seam_length), _fmt(j.score),
                 f'<span class="{cls}">{verdict}</span>']
        if with_reason:
            cells.append(_e(j.reason))
        tds = "".join(f"<td>{c}</td>" for c in cells)
        rows.append(f'<tr class="join-row">{tds}</tr>')
    return "\n".join(rows)


def _join_table(joins: Sequence, names, colors, *, table_id: str, in_assembly: bool,
                max_rows: int | None = None) -> str:
    head = list(_JOIN_HEAD) + ["reason"]
    ths = "".join(f"<th>{h}</th>" for h in head)
    shown = list(joins)[:max_rows] if max_rows else list(joins)
    body = _join_rows(shown, names, colors, with_reason=True, in_assembly=in_assembly)
    if not joins:
        body = f'<tr><td colspan="{len(head)}" class="none">none</td></tr>'
    more = ""
    if len(shown) < len(joins):
        more = (f'<p class="muted">The first {len(shown)} of {len(joins)} candidates, '
                "best score first; the rest are left out.</p>")
    return (f'<table id="{table_id}" class="joins"><thead><tr>{ths}</tr></thead>'
            f"<tbody>\n{body}\n</tbody></table>{more}")


def _kv_table(d: dict, table_id: str) -> str:
    if not d:
        return f'<p id="{table_id}" class="none">none recorded</p>'
    def cell(v) -> str:
        return _e(json.dumps(_jsonable(v))) if isinstance(v, (dict, list)) else _fmt(v)

    rows = "".join(f"<tr><th>{_e(k)}</th><td>{cell(v)}</td></tr>" for k, v in d.items())
    return f'<table id="{table_id}" class="kv">{rows}</table>'


def _polyline(xs: np.ndarray, ys: np.ndarray, max_n: int = 900) -> str:
    sel = _even_indices(len(xs), max_n)
    return " ".join(f"{x:.1f},{y:.1f}" for x, y in zip(xs[sel], ys[sel], strict=True))


def _profile_svg(ca, cb, pairs: np.ndarray, attr: str, symbol: str, label_a: str,
                 label_b: str, col_a: str, col_b: str) -> str:
    """Two bands (curve a above, curve b below) of `attr` vs arc length, LCS matches joined.

    Both bands share one y scale (the same physical units, DESIGN.md "Units and scale").
    """
    W, H, ml, mr, band, gap, mt = 920, 250, 70, 12, 90, 34, 18
    sa, sb = np.asarray(ca.s, float), np.asarray(cb.s, float)
    ya, yb = np.asarray(getattr(ca, attr), float), np.asarray(getattr(cb, attr), float)
    vals = np.concatenate([ya[np.isfinite(ya)], yb[np.isfinite(yb)]])
    if len(vals) == 0:
        vals = np.zeros(1)
    lo, hi = np.percentile(vals, [0.5, 99.5]) if len(vals) > 20 else (vals.min(), vals.max())
    if hi - lo < 1e-12:
        lo, hi = lo - 1.0, hi + 1.0
    smax = max(float(sa.max(initial=0.0)), float(sb.max(initial=0.0)), 1e-12)
    pw = W - ml - mr

    def X(s):
        return ml + pw * np.asarray(s, float) / smax

    def Y(v, top):
        v = np.clip(np.nan_to_num(np.asarray(v, float), nan=lo), lo, hi)
        return top + band * (1.0 - (v - lo) / (hi - lo))

    top_a, top_b = mt, mt + band + gap
    parts = [f'<svg class="profile" viewBox="0 0 {W} {H}" width="100%" '
             f'role="img" '
             f'aria-label="{_e(symbol)} profiles of {_e(label_a)} and {_e(label_b)}">']
    for top in (top_a, top_b):
        parts.append(f'<rect x="{ml}" y="{top}" width="{pw}" height="{band}" class="band"/>')
        if lo < 0 < hi:
            y0 = float(Y(0.0, top))
            parts.append(f'<line x1="{ml}" x2="{ml + pw}" y1="{y0:.1f}" y2="{y0:.1f}" '
                         'class="zero"/>')
        for y, v in ((top + 10, hi), (top + band, lo)):
            v = 0.0 if abs(v) < 1e-9 * (hi - lo) else v
            parts.append(f'<text x="{ml - 6}" y="{y}" class="tick" '
                         f'text-anchor="end">{v:.3g}</text>')
    pairs = np.asarray(pairs, dtype=np.int64).reshape(-1, 2)
    ok = ((pairs >= 0).all(axis=1) & (pairs[:, 0] < len(sa)) & (pairs[:, 1] < len(sb))
          & (pairs[:, 0] < len(ya)) & (pairs[:, 1] < len(yb)))
    pairs = pairs[ok]
    for i, j in pairs[_even_indices(len(pairs), 60)]:
        parts.append(f'<line x1="{X(sa[i]):.1f}" y1="{Y(ya[i], top_a):.1f}" x2="{X(sb[j]):.1f}" '
                     f'y2="{Y(yb[j], top_b):.1f}" class="match"/>')
    for s, y, top, col in ((sa, ya, top_a, col_a), (sb, yb, top_b, col_b)):
        if len(s):
            parts.append(f'<polyline points="{_polyline(X(s), Y(y, top))}" fill="none" '
                         f'stroke="{col}" stroke-width="1.6"/>')
    for idx, s, y, top in ((pairs[:, 0], sa, ya, top_a), (pairs[:, 1], sb, yb, top_b)):
        for i in idx[_even_indices(len(idx), 240)]:
            parts.append(f'<circle cx="{X(s[i]):.1f}" cy="{Y(y[i], top):.1f}" r="2.2" '
                         'class="lcs"/>')
    for top, label in ((top_a, label_a), (top_b, label_b)):
        parts.append(f'<text x="{ml + 4}" y="{top - 5}" class="lab">'
                     f"{_e(symbol)}(s) of {_e(label)}</text>")
    parts.append(f'<text x="{ml + pw}" y="{H - 4}" class="tick" text-anchor="end">'
                 f'arc length s (0 to {smax:.4g})</text>')
    parts.append("</svg>")
    return "".join(parts)


def _profiles_section(result, names, colors) -> str:
    feats = list(getattr(result, "features", []) or [])
    out = []
    for k, j in enumerate(result.joins, 1):
        ca, cb = _curve(feats, j.a, j.curve_a), _curve(feats, j.b, j.curve_b)
        la, lb = _curve_label(names, j.a, j.curve_a), _curve_label(names, j.b, j.curve_b)
        title = f"Join {k}: {_e(la)} &harr; {_e(lb)}"
        if ca is None or cb is None:
            out.append(f'<div class="join-profile"><h3>{title}</h3>'
                       f'<p class="none">curves not available</p></div>')
            continue
        info = (f"LCS length {_fmt(j.lcs_length)} of {_fmt(j.m)} / {_fmt(j.n)} stations, "
                f"&xi; = {_fmt(j.similarity, 3)}, residual rms {_fmt(j.rms)}; "
                f"curve lengths {_fmt(float(ca.length))} and {_fmt(float(cb.length))}")
        svgs = "".join(
            _profile_svg(ca, cb, j.pairs, attr, sym, la, lb, _hex(colors[j.a]), _hex(colors[j.b]))
            for attr, sym in (("kappa", "\u03ba"), ("tau", "\u03c4")))
        out.append(f'<div class="join-profile"><h3>{title}</h3><p>{info}</p>{svgs}</div>')
    if not out:
        return '<p class="none">no accepted joins</p>'
    return "\n".join(out)


def _score_section(score, names: Sequence[str], colors: np.ndarray) -> str:
    if score is None:
        return ('<p class="none">No ground truth was given, so the result is not scored '
                "(run <code>refit3d reassemble IN -o OUT --ground-truth JSON</code> or "
                "<code>refit3d demo</code>).</p>")
    d = _jsonable(score.to_dict()) if hasattr(score, "to_dict") else {}
    F = len(names)
    scal = {k: v for k, v in d.items() if not isinstance(v, (list, dict))}
    # per-fragment values: lists of F scalars, or a list of F dicts (one per fragment)
    # (dicts with a "name" are matched to the fragments by name)
    cols: dict[str, list] = {}
    used = set(scal)
    for k, v in d.items():
        if not isinstance(v, list) or not v:
            continue
        if all(isinstance(x, dict) and "name" in x for x in v):
            by_name = {x["name"]: x for x in v}
            if not set(by_name) & set(names):
                continue
            rows_d = [by_name.get(n, {}) for n in names]
        elif len(v) == F and all(isinstance(x, dict) for x in v):
            rows_d = v
        elif len(v) == F and not any(isinstance(x, (list, dict)) for x in v):
            cols[k] = v
            used.add(k)
            continue
        else:
            continue
        for key in dict.fromkeys(kk for x in rows_d for kk in x if kk != "name"):
            cols[key] = [x.get(key) for x in rows_d]
        used.add(k)
    other = {k: v for k, v in d.items() if k not in used}
    parts = []
    if "part_accuracy" in scal:
        parts.append(f'<p class="headline">part accuracy <b>{_fmt(scal["part_accuracy"], 3)}'
                     "</b></p>")
    parts.append(_kv_table(scal, "score-table"))
    if cols:
        ths = "<th>fragment</th>" + "".join(f"<th>{_e(k)}</th>" for k in cols)
        rows = []
        for i, n in enumerate(names):
            tds = "".join(f"<td>{_fmt(v[i])}</td>" for v in cols.values())
            rows.append(f"<tr><td>{_swatch(colors[i])}{_e(n)}</td>{tds}</tr>")
        parts.append(f'<table id="score-per-fragment" class="kv"><tr>{ths}</tr>'
                     f'{"".join(rows)}</table>')
    if other:
        parts.append(_kv_table(other, "score-other"))
    if hasattr(score, "summary"):
        parts.append(f'<details><summary>as printed by the command line</summary>'
                     f'<pre class="summary">{_e(score.summary())}</pre></details>')
    return "\n".join(parts)


def _warnings(result) -> str:
    return "".join(f'<p class="warning"><strong>Warning:</strong> {_e(w)}.</p>'
                   for w in getattr(result, "warnings", []) or [])


def _fragments_table(fragments, result, colors) -> str:
    feats = list(getattr(result, "features", []) or [])
    stray = list((getattr(result, "params", None) or {}).get("outliers", []))
    rows = []
    for i, f in enumerate(fragments):
        ft = feats[i] if i < len(feats) else None
        h = _fmt(float(ft.h)) if ft is not None else "&ndash;"
        nloops = len(ft.contours) if ft is not None else "&ndash;"
        off = int(stray[i]) if i < len(stray) else "&ndash;"
        outline = f"{ft.outline_h:.0f}" if ft is not None and ft.curves else "&ndash;"
        rows.append(
            f"<tr><td>{_swatch(colors[i])}{_e(f.name)}</td><td>{_e(f.file)}</td>"
            f"<td>{len(f.points)}</td><td>{off}</td><td>{h}</td><td>{nloops}</td><td>{outline}</td>"
            f"<td>{_fmt(bool(result.placed[i]))}</td><td>{int(result.component[i])}</td></tr>")
    return ('<table id="fragments" class="kv"><tr><th>fragment</th><th>file</th><th>points</th>'
            '<th title="points set aside as floating off the surface">stray</th>'
            "<th>spacing h</th><th>contours</th>"
            '<th title="length of the longest contour, in spacings h">outline / h</th>'
            "<th>placed</th><th>component</th></tr>"
            + "".join(rows) + "</table>")


_CSS = """
body{font:14px/1.45 system-ui,-apple-system,Segoe UI,Roboto,sans-serif;margin:0 auto;
 max-width:1200px;padding:0 18px 40px;color:#222;background:#fff}
h1{font-size:22px;margin:18px 0 4px}
h2{font-size:18px;margin:28px 0 8px;border-bottom:1px solid #ddd}
h3{font-size:15px;margin:16px 0 4px}.muted{color:#666}.none{color:#888;font-style:italic}
table{border-collapse:collapse;margin:6px 0}td,th{border:1px solid #ddd;padding:3px 8px;
 text-align:left;vertical-align:top}th{background:#f4f4f4}table.joins td{white-space:nowrap}
table.joins td:last-child{white-space:normal}
.sw{display:inline-block;width:11px;height:11px;border-radius:2px;margin-right:5px;
 vertical-align:-1px;border:1px solid rgba(0,0,0,.25)}
.accepted{color:#17803d;font-weight:600}.unused{color:#8a6d00;font-weight:600}.rejected{color:#b42318;font-weight:600}
.views{display:flex;gap:12px;flex-wrap:wrap}.view{flex:1 1 520px;min-width:320px}
.view canvas{width:100%;height:440px;border:1px solid #ccc;border-radius:4px;
 background:#fff;touch-action:none;cursor:grab;display:block}
#legend{margin:8px 0;display:flex;flex-wrap:wrap;gap:4px 14px}
#legend label{cursor:pointer;user-select:none}
svg.profile{max-width:920px;display:block;margin:4px 0 10px}
svg .band{fill:#fafafa;stroke:#ddd}svg .zero{stroke:#bbb;stroke-dasharray:3 3}
svg .match{stroke:#999;stroke-width:.6;opacity:.7}svg .lcs{fill:#000;opacity:.75}
svg .tick{font-size:10px;fill:#666}svg .lab{font-size:11px;fill:#333}
p.headline{font-size:16px}
p.warning{background:#fff7e0;border:1px solid #e8c66a;padding:6px 10px;border-radius:4px}
pre.summary{background:#f7f7f7;padding:8px;border:1px solid #eee;overflow:auto}
"""

# The viewer: orthographic projection, z-buffered square splats into an ImageData, shading
# by depth; drag rotates, shift/right drag pans, wheel zooms, double click resets.
_JS = r"""
(function () {
"use strict";
var D = JSON.parse(document.getElementById("refit3d-data").textContent);
function bytes(s) {
  var b = atob(s), u = new Uint8Array(b.length);
  for (var i = 0; i < b.length; i++) u[i] = b.charCodeAt(i);
  return u.buffer;
}
// uint16 coordinates over the view's bounding box -> float, centred, unit radius
function decode(v) {
  var n = v.n, ns = v.ns;
  var P = new Float32Array(3 * n), S = new Float32Array(3 * ns), ids = new Uint16Array(n);
  var c = [0, 1, 2].map(function (k) { return v.lo[k] + v.ext[k] / 2; });
  var e = v.ext, r = 0.5 * Math.sqrt(e[0] * e[0] + e[1] * e[1] + e[2] * e[2]) || 1;
  function fill(src, dst, cnt) {
    if (!cnt) return;
    var q = new Uint16Array(bytes(src));
    for (var i = 0; i < cnt; i++) {
      for (var k = 0; k < 3; k++) {
        dst[3 * i + k] = (v.lo[k] + q[3 * i + k] / 65535 * e[k] - c[k]) / r;
      }
    }
  }
  fill(v.pts, P, n);
  fill(v.seams, S, ns);
  if (n) ids.set(new Uint16Array(bytes(v.ids)));
  return {P: P, S: S, ids: ids, n: n, ns: ns};
}
var colors = D.colors, visible = colors.map(function () { return true; }), viewers = [];
var showSeams = true, linked = false;
function redrawAll() { viewers.forEach(function (v) { v.request(); }); }

function Viewer(canvas, scene) {
  this.c = canvas; this.s = scene; this.ctx = canvas.getContext("2d");
  this.pending = false; this.reset();
  var self = this, drag = null;
  canvas.addEventListener("pointerdown", function (e) {
    drag = {x: e.clientX, y: e.clientY, pan: e.shiftKey || e.button === 2};
    canvas.setPointerCapture(e.pointerId); canvas.style.cursor = "grabbing";
  });
  canvas.addEventListener("pointermove", function (e) {
    if (!drag) return;
    var dx = e.clientX - drag.x, dy = e.clientY - drag.y, dpr = window.devicePixelRatio || 1;
    drag.x = e.clientX; drag.y = e.clientY;
    if (drag.pan) {
      self.px += dx * dpr / self.scale(); self.py -= dy * dpr / self.scale();
    } else {
      self.yaw += dx * 0.01;
      self.pitch = Math.max(-1.57, Math.min(1.57, self.pitch + dy * 0.01));
    }
    self.changed();
  });
  function up() { drag = null; canvas.style.cursor = "grab"; }
  canvas.addEventListener("pointerup", up);
  canvas.addEventListener("pointercancel", up);
  canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
  canvas.addEventListener("wheel", function (e) {
    e.preventDefault();
    self.zoom = Math.max(0.2, Math.min(40, self.zoom * Math.exp(-e.deltaY * 0.0015)));
    self.changed();
  }, {passive: false});
  canvas.addEventListener("dblclick", function () { self.reset(); self.changed(); });
}
Viewer.prototype.reset = function () {
  this.yaw = 0.6; this.pitch = Number(this.c.getAttribute("data-pitch") || -0.5);
  this.zoom = 1; this.px = 0; this.py = 0;
};
Viewer.prototype.scale = function () {
  return 0.46 * Math.min(this.c.width, this.c.height) * this.zoom;
};
Viewer.prototype.changed = function () {
  var me = this;
  if (linked) {
    viewers.forEach(function (v) {
      if (v !== me) { v.yaw = me.yaw; v.pitch = me.pitch; v.zoom = me.zoom; v.request(); }
    });
  }
  this.request();
};
Viewer.prototype.request = function () {
  var self = this;
  if (this.pending) return;
  this.pending = true;
  requestAnimationFrame(function () { self.pending = false; self.draw(); });
};
// z-buffered square splats into an ImageData, shaded by depth
Viewer.prototype.draw = function () {
  var dpr = window.devicePixelRatio || 1, c = this.c, s = this.s;
  var W = Math.max(1, Math.round(c.clientWidth * dpr));
  var H = Math.max(1, Math.round(c.clientHeight * dpr));
  if (c.width !== W || c.height !== H) { c.width = W; c.height = H; }
  var img = this.ctx.createImageData(W, H);
  var px = new Uint32Array(img.data.buffer), zb = new Float32Array(W * H);
  px.fill(0xffffffff); zb.fill(-1e9);
  var cy = Math.cos(this.yaw), sy = Math.sin(this.yaw);
  var cp = Math.cos(this.pitch), sp = Math.sin(this.pitch);
  var sc = this.scale(), ox = W / 2 + this.px * sc, oy = H / 2 - this.py * sc;
  var ps = Math.max(1, Math.round(1.6 * dpr * Math.sqrt(this.zoom)));
  var q = [0, 0, 0];
  function proj(A, i) {  // yaw about z (the vessel axis), then pitch about the screen x axis
    var x = A[3 * i], y = A[3 * i + 1], z = A[3 * i + 2];
    var x1 = cy * x - sy * y, y1 = sy * x + cy * y;
    q[0] = x1; q[1] = cp * z - sp * y1; q[2] = sp * z + cp * y1;
  }
  function splat(size, r, g, b, bias) {
    var X0 = Math.round(ox + q[0] * sc) - (size >> 1);
    var Y0 = Math.round(oy - q[1] * sc) - (size >> 1);
    var zz = q[2] + bias, shade = 0.55 + 0.45 * Math.max(0, Math.min(1, (q[2] + 1) / 2));
    var col = ((255 << 24) | ((b * shade) << 16) | ((g * shade) << 8) | (r * shade)) >>> 0;
    for (var yy = Math.max(0, Y0); yy < Math.min(H, Y0 + size); yy++) {
      for (var xx = Math.max(0, X0); xx < Math.min(W, X0 + size); xx++) {
        var k = yy * W + xx;
        if (zz > zb[k]) { zb[k] = zz; px[k] = col; }
      }
    }
  }
  for (var i = 0; i < s.n; i++) {
    var f = s.ids[i];
    if (!visible[f]) continue;
    proj(s.P, i);
    splat(ps, colors[f][0], colors[f][1], colors[f][2], 0);
  }
  if (showSeams) {
    for (var j = 0; j < s.ns; j++) { proj(s.S, j); splat(ps + 2, 0, 0, 0, 0.03); }
  }
  this.ctx.putImageData(img, 0, 0);
  this.ctx.fillStyle = "#555";
  this.ctx.font = (12 * dpr) + "px sans-serif";
  this.ctx.fillText(c.getAttribute("data-title"), 8 * dpr, 16 * dpr);
  var body = document.body;
  body.setAttribute("data-drawn", String(1 + Number(body.getAttribute("data-drawn") || 0)));
};

[["view-scanned", "scanned"], ["view-assembled", "assembled"]].forEach(function (p) {
  var el = document.getElementById(p[0]);
  if (el && D.views[p[1]]) viewers.push(new Viewer(el, decode(D.views[p[1]])));
});
var leg = document.getElementById("legend");
D.names.forEach(function (n, i) {
  var lab = document.createElement("label"), cb = document.createElement("input");
  var sw = document.createElement("span");
  cb.type = "checkbox"; cb.checked = true;
  sw.className = "sw"; sw.style.background = "rgb(" + colors[i].join(",") + ")";
  cb.addEventListener("change", function () { visible[i] = cb.checked; redrawAll(); });
  lab.appendChild(cb); lab.appendChild(sw);
  lab.appendChild(document.createTextNode(n + (D.placed[i] ? "" : " (not placed)")));
  leg.appendChild(lab);
});
var sb = document.getElementById("show-seams");
sb.addEventListener("change", function () { showSeams = sb.checked; redrawAll(); });
var lk = document.getElementById("link-views");
lk.addEventListener("change", function () {
  linked = lk.checked;
  if (linked && viewers.length) viewers[0].changed();
});
window.addEventListener("resize", redrawAll);
viewers.forEach(function (v) { v.draw(); });
document.body.setAttribute("data-viewer-ready", String(viewers.length));
})();
"""


_HOW_TO_READ = """
<p>Each fragment has one colour throughout this report (views, tables, profiles and the
PNGs). <b>As scanned</b> shows every fragment in its own coordinate frame, only moved apart
onto a grid (seen from above); <b>Reassembled</b> applies the poses of <code>transforms.json</code>
(<code>p_assembled = T @ [p, 1]</code>); fragments that could not be joined are drawn to the
side and marked &ldquo;not placed&rdquo;, and separate assembly components are moved
apart as a whole (each is rigid in itself; how they relate is unknown). Black dots are
the <b>seams</b>: the boundary stations that the longest common subsequence (LCS) matched
between two contours. Drag to rotate, shift- or right-drag to pan, scroll to zoom,
double-click to reset; the legend toggles fragments.</p>
<p>The <b>joins table</b> follows the paper's Table 1: contour <i>C<sub>ij</sub></i> is
contour <i>j</i> of fragment <i>i</i>; <i>feature points</i> are the arc-length stations of
each compared segment (m, n); the <i>LCS length</i> L counts stations whose curvature
&kappa; and torsion &tau; agree within the threshold (paper eq. 14&ndash;15);
<i>similarity</i> &xi; = L / min(m, n). A high &xi; is only a hypothesis: the <i>residual
rms</i> is the distance between the two seams after rigid alignment (Kabsch then ICP), in
the scan's units, and the <i>seam length</i> is how far the contours coincide. Only joins
that pass that verification are accepted; the others are listed with the reason they were
rejected. The <b>profiles</b> plot &kappa;(s) and &tau;(s) of both contours against arc
length (the second contour runs the other way round the seam, so the grey lines joining
matched stations cross); black dots are the LCS matches. Torsion is a third derivative, so
it is smoothed at a scale tied to the point spacing h (see the parameters).</p>
"""


def _html(fragments, result, score, ground_truth, colors, views: dict) -> str:
    names = [f.name for f in fragments]
    F = len(fragments)
    placed = int(np.asarray(result.placed, bool).sum())
    data = {"names": names, "colors": colors.tolist(),
            "placed": [bool(p) for p in result.placed], "views": views}
    gt_note = ""
    if ground_truth is not None:
        gt = ground_truth if isinstance(ground_truth, dict) else {}
        bits = [f"{len(gt.get('pieces', []))} piece(s)"]
        bits += [f"{k} {_fmt(gt[k])}" for k in ("shape", "noise", "diameter", "h", "seed")
                 if k in gt]
        gt_note = f'<p class="muted">Ground truth: {_e(", ".join(bits))}.</p>'
    timings = {k: v for k, v in (getattr(result, "timings", {}) or {}).items()}
    if timings:
        tot = sum(float(v) for v in timings.values() if isinstance(v, (int, float, np.number)))
        timings = {**timings, "total": tot}
    n_loose = F - placed
    title_after = "reassembled"
    if result.n_components > 1 or n_loose:
        bits = [f"{result.n_components} components"] if result.n_components > 1 else []
        bits += [f"{n_loose} not placed"] if n_loose else []
        title_after += f" ({', '.join(bits)}; laid apart)"
    rejected = sorted(result.rejected, key=lambda j: -float(j.score)
                      if math.isfinite(float(j.score)) else math.inf)
    params = getattr(result, "params", {}) or {}
    if hasattr(params, "to_dict"):
        params = params.to_dict()
    return f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<title>refit3d report: {F} fragments</title>
<style>{_CSS}</style></head>
<body>
<h1>refit3d reassembly report</h1>
<p class="muted">{F} fragment(s), {placed} placed in {result.n_components} component(s),
{len(result.joins)} accepted join(s), {len(result.rejected)} rejected candidate(s).</p>
{_warnings(result)}
<h2 id="how">How to read this report</h2>
{_HOW_TO_READ}
<h2 id="scores">Scores</h2>
{gt_note}
{_score_section(score, names, colors)}
<h2 id="view">3-D view</h2>
<div id="legend"></div>
<p><label><input type="checkbox" id="show-seams" checked> show seams</label>
&nbsp; <label><input type="checkbox" id="link-views"> link rotation of the two views</label></p>
<div class="views" id="views3d">
<div class="view"><canvas id="view-scanned" data-pitch="-1.1"
 data-title="as scanned (own frames, laid apart)"
 aria-label="3-D view of the fragments as scanned"></canvas></div>
<div class="view"><canvas id="view-assembled" data-pitch="-0.5" data-title="{_e(title_after)}"
 aria-label="3-D view of the reassembled fragments"></canvas></div>
</div>
<h2 id="joins">Joins (accepted)</h2>
{_join_table(result.joins, names, colors, table_id="joins-table", in_assembly=True)}
<h2 id="rejected">Rejected candidates</h2>
{_join_table(rejected, names, colors, table_id="rejected-table", in_assembly=False,
             max_rows=_MAX_REJECTED_ROWS)}
<h2 id="profiles">Curvature and torsion profiles of the accepted joins</h2>
{_profiles_section(result, names, colors)}
<h2 id="fragments-h">Fragments</h2>
{_fragments_table(fragments, result, colors)}
<h2 id="params">Parameters</h2>
{_kv_table(params, "params-table")}
<h2 id="timings">Timings (seconds)</h2>
{_kv_table(timings, "timings-table")}
<p class="muted">Files beside this report: transforms.json (poses and joins),
assembled.ply (placed points, coloured as here), before.png, after.png.</p>
<script type="application/json" id="refit3d-data">{_script_json(data)}</script>
<script>{_JS}</script>
</body></html>
"""


# ---------------------------------------------------------------------------- PNG


def _write_png(path: Path, scene: dict, colors: np.ndarray, names: Sequence[str], title: str,
               *, elev: float) -> None:
    """A matplotlib (Agg) 3-D scatter of a scene, coloured by fragment, seams in black."""
    from matplotlib.backends.backend_agg import FigureCanvasAgg
    from matplotlib.figure import Figure
    from matplotlib.lines import Line2D

    fig = Figure(figsize=(8.0, 6.0), dpi=110)
    FigureCanvasAgg(fig)
    ax = fig.add_subplot(projection="3d")
    P, ids, S = scene["points"], scene["ids"], scene["seams"]
    sel = _even_indices(len(P), _MAX_PNG_POINTS)
    P, ids = P[sel], ids[sel]
    if len(P):
        ax.scatter(P[:, 0], P[:, 1], P[:, 2], c=colors[ids] / 255.0, s=1.5, depthshade=True,
                   linewidths=0)
    if len(S):
        ax.scatter(S[:, 0], S[:, 1], S[:, 2], c=[np.array(_SEAM_RGB) / 255.0], s=4,
                   linewidths=0, depthshade=False)
    allp = np.vstack([P, S]) if len(S) else P
    if len(allp):
        lo, hi = allp.min(axis=0), allp.max(axis=0)
        ext = np.maximum(hi - lo, 0.05 * float((hi - lo).max()) + 1e-12)
        c = 0.5 * (lo + hi)
        ax.set_xlim(c[0] - ext[0] / 2, c[0] + ext[0] / 2)
        ax.set_ylim(c[1] - ext[1] / 2, c[1] + ext[1] / 2)
        ax.set_zlim(c[2] - ext[2] / 2, c[2] + ext[2] / 2)
        ax.set_box_aspect(tuple(ext / ext.max()), zoom=1.05)  # equal scale on every axis
    ax.view_init(elev=elev, azim=-60)
    ax.set_axis_off()
    ax.set_title(title)
    if 0 < len(names) <= 24:
        handles = [Line2D([], [], ls="", marker="o", ms=5, color=colors[i] / 255.0,
                          label=names[i]) for i in range(len(names))]
        if len(S):
            handles.append(Line2D([], [], ls="", marker="o", ms=3, color="k", label="seams"))
        ax.legend(handles=handles, loc="upper left", fontsize=7, frameon=False,
                  ncols=1 + len(handles) // 13)
    fig.subplots_adjust(0, 0, 1, 0.95)
    with atomic_output(path, "wb") as fh:
        fig.savefig(fh, format="png", bbox_inches="tight", pad_inches=0.1)


# ---------------------------------------------------------------------------- PLY


def _write_empty_ply(path: Path) -> None:
    from plyfile import PlyData, PlyElement

    arr = np.empty(0, dtype=[("x", "f8"), ("y", "f8"), ("z", "f8"),
                             ("red", "u1"), ("green", "u1"), ("blue", "u1")])
    with atomic_output(path, "wb") as fh:
        PlyData([PlyElement.describe(arr, "vertex")], text=False, byte_order="<").write(fh)


# ---------------------------------------------------------------------------- entry point


def write_outputs(out_dir: str | os.PathLike, fragments: Sequence, result, *, score=None,
                  ground_truth: dict | None = None) -> None:
    """Write every output of a reassembly into `out_dir` (created if missing).

    Files, each written atomically (DESIGN.md "Contracts"):

    - ``transforms.json``: :meth:`Reassembly.transforms_dict` plus ``"score"`` when given.
    - ``assembled.ply``: every placed fragment's points mapped by its pose
      (``p = T @ [p_own, 1]``), coloured by fragment with :func:`refit3d.colors.palette`.
    - ``report.html``: one offline page: 3-D views as scanned / reassembled with the seams,
      the joins table (paper Table 1), rejected candidates, curvature / torsion profiles
      with the LCS matches (paper 2.2, eq. 14-15), scores, parameters and timings.
    - ``before.png``, ``after.png``: matplotlib renders of the two views.

    Parameters
    ----------
    out_dir : path-like
        Output folder; files of the same names are replaced.
    fragments : list of refit3d.io.Fragment
        The fragments, in the order of `result` (``result.names``).
    result : refit3d.pipeline.Reassembly
    score : refit3d.metrics.Score, optional
        Score against the ground truth, added to ``transforms.json`` and the report.
    ground_truth : dict, optional
        The ground-truth document the score was computed from (mentioned in the report).

    Raises
    ------
    ValueError
        When `fragments` and `result` disagree on the number or order of the fragments.
        Nothing is written then.
    """
    fragments = list(fragments)
    F = len(fragments)
    if len(result.poses) != F or len(result.placed) != F:
        raise ValueError(f"fragments: {F} given but the result has {len(result.poses)} poses")
    got = [f.name for f in fragments]
    if got != list(result.names):
        k = next(i for i, (x, y) in enumerate(zip(got, result.names, strict=True)) if x != y)
        raise ValueError(f"fragments: fragment {k} is {got[k]!r} but the result names it "
                         f"{result.names[k]!r} (same fragments, same order expected)")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    colors = palette(F)
    poses = np.asarray(result.poses, dtype=float)
    placed = np.asarray(result.placed, dtype=bool)

    doc = result.transforms_dict()
    if score is not None:
        doc["score"] = score.to_dict()
    write_json(out / "transforms.json", _jsonable(doc))

    idx = np.flatnonzero(placed)
    if len(idx):
        pts = np.vstack([_apply(poses[i], fragments[i].points) for i in idx])
        cols = np.vstack([np.repeat(colors[i][None], len(fragments[i].points), axis=0)
                          for i in idx])
        write_ply(out / "assembled.ply", pts, colors=cols)
    else:
        _write_empty_ply(out / "assembled.ply")

    before = _scene(fragments, result, MAX_VIEW_POINTS, assembled=False)
    after = _scene(fragments, result, MAX_VIEW_POINTS, assembled=True)
    views = {"scanned": _pack_scene(before), "assembled": _pack_scene(after)}
    page = _html(fragments, result, score, ground_truth, colors, views)
    with atomic_output(out / "report.html", "wb") as fh:
        fh.write(page.encode("utf-8"))

    names = [f.name for f in fragments]
    _write_png(out / "before.png", before, colors, names, "as scanned (laid apart)", elev=55)
    _write_png(out / "after.png", after, colors, names, "reassembled", elev=25)
