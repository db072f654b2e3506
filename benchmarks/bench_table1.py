"""Table 1 of the paper on generated data, and the xi / ranking statistics behind it (issue 5).

``python -m benchmarks table1 [--shapes ...] [--noise 0 0.0005 0.001] [--pairs 20]
[--pieces 12] [--points 30000] [--max-seeds 3] [--jobs 2]``

Paper 2.2, Table 1: one sherd's contour against its true neighbour and three non-neighbours,
with the feature points of each, the LCS length and the similarity xi = L / min(m, n) of the
best segment pair (the paper separates 0.823 from <= 0.325).  Two methods are reported:

(a) *plain*: :func:`refit3d.match.match_features` on the two scaled (kappa, tau) strings
    (scale :func:`refit3d.joins.feature_scale` over the whole vessel), best segment pair
    over all curve pairs, no geometry.  m, n are the segment lengths in stations.
(b) *refit3d*: the best accepted (else best) :class:`refit3d.pipeline.Join` of
    ``refit3d.joins.candidate_joins``; xi is the fuzzy LCS along the aligned seam, m, n the seam
    stations of the two contours; with its verdict and whether its transform is the true
    relative pose ``inv(pose_a) @ pose_b`` (rotation error < 5 degrees).

Then, for every shape and noise level, every pair of pieces of one or more vessels (seeds
0, 1, ... until at least ``--pairs`` true-neighbour pairs and ``--pairs`` non-neighbour
pairs, at most ``--max-seeds`` vessels): median xi of true neighbours and of non-neighbours
for (a) and (b), the fraction of true neighbours above 0.8 and of non-neighbours below 0.3,
and the fraction of pieces whose true neighbour ranks first among all other pieces — by the
best accepted join's ``score`` for (b) (no accepted join: a miss) and by xi for (a).
"""

from __future__ import annotations

import argparse
import time
from concurrent.futures import ProcessPoolExecutor

import numpy as np

from benchmarks._record import markdown_table, record
from refit3d import match, pipeline, synth
from refit3d.io import Fragment
from refit3d.joins import content_key, feature_scale, match_data

#: A join is correct when its rotation is within this many degrees of the true relative pose.
MAX_ROTATION_ERROR_DEG = 5.0
#: The issue's goals (and the paper's Table 1 separation).
XI_TRUE, XI_FALSE = 0.8, 0.3

_W: dict = {}  # worker state: match data, feature strings, keys, scale, params


def _init(data: list, strings: list, closed: list, keys: list, scale: np.ndarray,
          params: pipeline.Params) -> None:
    pipeline._init_shared(data, keys, scale)
    _W.update(strings=strings, closed=closed)


def _plain(a: int, b: int) -> dict:
    """Best segment pair of method (a) over all curve pairs of fragments a and b."""
    best = None
    for ia, (fa, cla) in enumerate(zip(_W["strings"][a], _W["closed"][a], strict=True)):
        for ib, (fb, clb) in enumerate(zip(_W["strings"][b], _W["closed"][b], strict=True)):
            res = match.match_features(fa, fb, closed_a=cla, closed_b=clb, top=1)
            if not res:
                continue
            r = res[0]
            key = (r.similarity, r.lcs_length)
            if best is None or key > best[0]:
                best = (key, dict(curve_a=ia, curve_b=ib, stations_a=len(fa),
                                  stations_b=len(fb), m=r.m, n=r.n, L=r.lcs_length,
                                  xi=r.similarity))
    if best is None:
        return dict(curve_a=-1, curve_b=-1, stations_a=0, stations_b=0, m=0, n=0, L=0, xi=0.0)
    return best[1]


def _pair(pair: tuple[int, int]) -> tuple[int, int, dict, list, float]:
    a, b = pair
    t0 = time.perf_counter()
    plain = _plain(a, b)
    joins = pipeline._pair_task(pair)  # fixed content-key order, oriented as (a, b)
    return a, b, plain, joins, time.perf_counter() - t0


def _features(frag: Fragment) -> pipeline.FragmentFeatures:
    return pipeline.fragment_features(frag, pipeline.Params())


def rotation_error_deg(T: np.ndarray, true: np.ndarray) -> float:
    r = np.asarray(T)[:3, :3].T @ true[:3, :3]
    return float(np.degrees(np.arccos(np.clip((np.trace(r) - 1.0) / 2.0, -1.0, 1.0))))


def run_vessel(shape: str, noise: float, seed: int, pieces: int, points: int,
               jobs: int) -> dict:
    """Every pair of pieces of one vessel: both methods, true relative poses, timings."""
    v = synth.make_broken_vessel(shape=shape, pieces=pieces, noise=noise, points=points,
                                 seed=seed)
    frags = [Fragment(name=n, file=f"{n}.ply", points=p) for n, p in v.pieces]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs) as ex:
        feats = list(ex.map(_features, frags, chunksize=1))
    data = [match_data(f, ft) for f, ft in zip(frags, feats, strict=True)]
    scale = feature_scale(feats)
    strings = [[match.feature_string(c.kappa, c.tau, scale) for c in ft.curves] for ft in feats]
    closed = [[bool(c.closed) for c in ft.curves] for ft in feats]
    keys = [content_key(f.points) for f in frags]
    t_feat = time.perf_counter() - t0
    ok = [i for i, ft in enumerate(feats) if ft.curves]
    pairs = [(a, b) for ai, a in enumerate(ok) for b in ok[ai + 1:]]
    t0 = time.perf_counter()
    with ProcessPoolExecutor(max_workers=jobs, initializer=_init,
                             initargs=(data, strings, closed, keys, scale,
                                       pipeline.Params())) as ex:
        out = list(ex.map(_pair, pairs, chunksize=1))
    t_pairs = time.perf_counter() - t0
    gt = v.ground_truth
    pose = [np.asarray(p["pose"], dtype=float) for p in gt["pieces"]]
    seams = {(int(i), int(j)): float(s) for i, j, s in gt["adjacency"]}
    adj = set(seams)
    rows = []
    for a, b, plain, joins, dt in out:
        true = np.linalg.inv(pose[a]) @ pose[b]
        best = joins[0] if joins else None
        acc = next((j for j in joins if j.accepted), None)
        rows.append(dict(
            a=a, b=b, neighbour=(min(a, b), max(a, b)) in adj, plain=plain, join=best,
            accepted_score=acc.score if acc is not None else None,
            accepted_rot_err=rotation_error_deg(acc.transform, true) if acc is not None
            else None,
            rot_err=rotation_error_deg(best.transform, true) if best is not None else None,
            time=dt))
    return dict(shape=shape, noise=noise, seed=seed, n=len(frags), names=[f.name for f in frags],
                stations=[[len(c.s) for c in ft.curves] for ft in feats], adj=adj, seams=seams,
                rows=rows,
                t_feat=t_feat, t_pairs=t_pairs, n_pairs=len(pairs))


def _join_cells(j, rot_err: float | None, neighbour: bool) -> list:
    if j is None:
        return ["-", "-", 0, 0.0, "no candidate", "-"]
    verdict = "accepted" if j.accepted else "rejected: " + j.reason.split(":")[0]
    if neighbour:
        correct = "yes" if rot_err is not None and rot_err < MAX_ROTATION_ERROR_DEG else \
            f"no ({rot_err:.0f} deg)"
    else:
        correct = "n/a (not neighbours)"
    return [j.m, j.n, j.lcs_length, j.similarity, verdict, correct]


def table1(res: dict) -> tuple[str, str, list[dict]]:
    """Table 1: the piece with most neighbours (and >= 3 non-neighbours) of one vessel.

    Returns the title, the markdown table and the rows shown (true neighbour first).
    """
    n, adj = res["n"], res["adj"]
    nbrs = [{j for i, j in adj if i == p} | {i for i, j in adj if j == p} for p in range(n)]
    cand = [p for p in range(n) if n - 1 - len(nbrs[p]) >= 3] or list(range(n))
    p = max(cand, key=lambda q: (len(nbrs[q]), -q))
    by_pair = {(r["a"], r["b"]): r for r in res["rows"]}

    def row_of(q: int) -> dict | None:
        return by_pair.get((min(p, q), max(p, q)))

    # true neighbour: the one sharing the longest seam; non-neighbours: three, lowest index
    others = sorted(q for q in range(n) if q != p and q not in nbrs[p])[:3]
    true_q = max(nbrs[p], key=lambda q: (res["seams"][(min(p, q), max(p, q))], -q)) \
        if nbrs[p] else None
    names = res["names"]
    out, shown = [], []
    for q in ([true_q] if true_q is not None else []) + others:
        r = row_of(q)
        if r is None:
            continue
        shown.append(r)
        pl = r["plain"]
        flip = r["a"] != p  # rows are stored as (a < b); show p as curve 1
        m_pl, n_pl = (pl["n"], pl["m"]) if flip else (pl["m"], pl["n"])
        j = r["join"]
        jm = _join_cells(j, r["rot_err"], r["neighbour"])
        if flip and j is not None:
            jm[0], jm[1] = jm[1], jm[0]
        st_p, st_q = (pl["stations_b"], pl["stations_a"]) if flip else \
            (pl["stations_a"], pl["stations_b"])
        out.append([names[p], names[q], "yes" if r["neighbour"] else "no",
                    f"{st_p} / {st_q}", m_pl, n_pl, pl["L"], pl["xi"], *jm])
    header = ["curve 1", "curve 2", "neighbour", "stations 1 / 2",
              "(a) m", "(a) n", "(a) L", "(a) xi",
              "(b) m", "(b) n", "(b) L", "(b) xi", "(b) verdict", "(b) transform correct"]
    title = (f"{res['shape']}, seed {res['seed']}, noise {res['noise']}, {n} pieces: "
             f"{names[p]} ({len(nbrs[p])} neighbours, contour stations "
             f"{res['stations'][p]})")
    return title, markdown_table(header, out), shown


def _source_state() -> str:
    """The commit of the library measured, and whether src/ had uncommitted edits."""
    import subprocess

    try:
        head = subprocess.run(["git", "rev-parse", "--short", "HEAD"], capture_output=True,
                              text=True, check=True).stdout.strip()
        dirty = subprocess.run(["git", "status", "--porcelain", "src"], capture_output=True,
                               text=True, check=True).stdout.split()
    except (OSError, subprocess.CalledProcessError):
        return "unknown commit"
    files = [f for f in dirty if f.endswith(".py")]
    return f"commit {head}" + (f" + uncommitted edits to {', '.join(files)}" if files else "")


def _median(x: list) -> float:
    return float(np.median(x)) if len(x) else float("nan")


def _frac(x: list) -> float:
    return float(np.mean(x)) if len(x) else float("nan")


def statistics(runs: list[dict]) -> dict:
    """xi separation of both methods and the rank-1 rate over the vessels of one setting."""
    true_rows = [r for v in runs for r in v["rows"] if r["neighbour"]]
    false_rows = [r for v in runs for r in v["rows"] if not r["neighbour"]]

    def xi_a(rows):
        return [r["plain"]["xi"] for r in rows]

    def xi_b(rows):
        return [r["join"].similarity if r["join"] is not None else 0.0 for r in rows]

    first_b, first_a, n_pieces = 0, 0, 0
    for v in runs:
        by = {}
        for r in v["rows"]:
            by[(r["a"], r["b"])] = by[(r["b"], r["a"])] = r
        nb = [{j for i, j in v["adj"] if i == p} | {i for i, j in v["adj"] if j == p}
              for p in range(v["n"])]
        for p in range(v["n"]):
            if not nb[p]:
                continue
            n_pieces += 1
            others = [q for q in range(v["n"]) if q != p and (p, q) in by]
            sc = [(by[(p, q)]["accepted_score"], q) for q in others
                  if by[(p, q)]["accepted_score"] is not None]
            if sc and max(sc)[1] in nb[p]:
                first_b += 1
            xs = [(by[(p, q)]["plain"]["xi"], q) for q in others]
            if xs and max(xs)[1] in nb[p]:
                first_a += 1
    acc_true = [r for r in true_rows if r["accepted_score"] is not None]
    return dict(
        n_true=len(true_rows), n_false=len(false_rows), n_pieces=n_pieces,
        a_med_true=_median(xi_a(true_rows)), a_med_false=_median(xi_a(false_rows)),
        a_true_hi=_frac([x > XI_TRUE for x in xi_a(true_rows)]),
        a_false_lo=_frac([x < XI_FALSE for x in xi_a(false_rows)]),
        a_first=first_a / n_pieces if n_pieces else float("nan"),
        b_med_true=_median(xi_b(true_rows)), b_med_false=_median(xi_b(false_rows)),
        b_true_hi=_frac([x > XI_TRUE for x in xi_b(true_rows)]),
        b_false_lo=_frac([x < XI_FALSE for x in xi_b(false_rows)]),
        b_first=first_b / n_pieces if n_pieces else float("nan"),
        b_true_accepted=len(acc_true) / len(true_rows) if true_rows else float("nan"),
        b_true_correct=_frac([r["accepted_rot_err"] < MAX_ROTATION_ERROR_DEG
                              for r in acc_true]) if acc_true else float("nan"),
        b_false_accepted=_frac([r["accepted_score"] is not None for r in false_rows]),
        sec_per_pair=_median([r["time"] for v in runs for r in v["rows"]]),
        wall=sum(v["t_feat"] + v["t_pairs"] for v in runs),
    )


def findings(runs: dict, t1_rows: list[dict]) -> str:
    """What the numbers show, in words computed from them (the notes of the record)."""
    stats = {k: statistics(v) for k, v in runs.items()}
    n = len(stats)

    def rng(key: str) -> str:
        x = [st[key] for st in stats.values()]
        return f"{min(x):.2f}-{max(x):.2f}" if n > 1 else f"{x[0]:.2f}"

    out = []
    if t1_rows:
        tr = [r for r in t1_rows if r["neighbour"]]
        nr = [r for r in t1_rows if not r["neighbour"]]
        for tag, get in (("(a) plain", lambda r: r["plain"]["xi"]),
                         ("(b) seam", lambda r: r["join"].similarity if r["join"] else 0.0)):
            xt = [get(r) for r in tr]
            xn = [get(r) for r in nr]
            sep = bool(xt) and bool(xn) and min(xt) > max(xn)
            out.append(f"Table 1, {tag}: true neighbour xi {', '.join(f'{x:.3f}' for x in xt)}"
                       f" vs non-neighbours <= {max(xn):.3f} "
                       f"({'separated' if sep else 'NOT separated'}; paper: 0.823 vs <= 0.325; "
                       f"goal > {XI_TRUE} vs < {XI_FALSE}: "
                       f"{'met' if xt and min(xt) > XI_TRUE and max(xn) < XI_FALSE else 'not met'}"
                       ").")
    out.append(f"Over {n} setting(s): (a) plain segment LCS, median xi of true neighbours "
               f"{rng('a_med_true')} vs non-neighbours {rng('a_med_false')}; true > {XI_TRUE}: "
               f"{rng('a_true_hi')}, non < {XI_FALSE}: {rng('a_false_lo')}; rank-1 by xi "
               f"{rng('a_first')}. (b) xi along the aligned seam: median true "
               f"{rng('b_med_true')} vs non {rng('b_med_false')}; true > {XI_TRUE}: "
               f"{rng('b_true_hi')}, non < {XI_FALSE}: {rng('b_false_lo')}.")
    met = sum(st["b_first"] >= 0.9 for st in stats.values())
    out.append(f"Rank-1 by score (b): {rng('b_first')} ({met} of {n} settings reach the "
               f"90% goal). A join is accepted for {rng('b_true_accepted')} of the true-neighbour "
               f"pairs, {rng('b_true_correct')} of those with the right rotation (< 5 deg), and "
               f"for {rng('b_false_accepted')} of the non-neighbour pairs (false accepts).")
    a_sep = all(st["a_true_hi"] >= 0.9 and st["a_false_lo"] >= 0.9 for st in stats.values())
    b_sep = all(st["b_true_hi"] >= 0.9 and st["b_false_lo"] >= 0.9 for st in stats.values())
    out.append("Reading: " + (
        "the plain (kappa, tau) LCS separates neighbours as in the paper. " if a_sep else
        "the plain (kappa, tau) LCS does not reproduce the paper's separation on these "
        "vessels: true neighbours score no higher than non-neighbours, so the feature strings "
        "alone cannot pick the mate. ") + (
        "The seam xi separates them. " if b_sep else
        "Along the aligned seam xi stays low for true joins too (mating stations' features "
        "differ by more than eps), so xi is not what identifies a join in refit3d: the joins "
        "come from the geometric stages (frame proposals, polish, verification) and the "
        "ranking by score is dominated by the seam length. ") + (
        "The issue's xi goal (true > 0.8, non < 0.3) is not met by either method"
        if not (a_sep or b_sep) else "The xi goal is met") + "; the rank-1 goal "
        + ("is met in every setting." if met == n else f"is met in {met} of {n} settings."))
    return " ".join(out)


def _render(runs: dict, a: argparse.Namespace, source: str, wall: float) -> tuple[str, str]:
    t1_res = runs[(a.table_shape, a.table_noise)][0]
    t1_title, t1_body, t1_rows = table1(t1_res)
    header = ["shape", "noise / D", "vessels", "true pairs", "non-nbr pairs",
              "(a) med xi true", "(a) med xi non", "(a) true > 0.8", "(a) non < 0.3",
              "(a) rank-1 by xi",
              "(b) med xi true", "(b) med xi non", "(b) true > 0.8", "(b) non < 0.3",
              "(b) rank-1 by score", "(b) true accepted", "(b) accepted correct",
              "(b) non accepted", "s / pair"]
    rows = []
    for (shape, noise), vs in runs.items():
        st = statistics(vs)
        rows.append([shape, noise, len(vs), st["n_true"], st["n_false"],
                     st["a_med_true"], st["a_med_false"], st["a_true_hi"], st["a_false_lo"],
                     st["a_first"],
                     st["b_med_true"], st["b_med_false"], st["b_true_hi"], st["b_false_lo"],
                     st["b_first"], st["b_true_accepted"], st["b_true_correct"],
                     st["b_false_accepted"], st["sec_per_pair"]])
    pieces = runs[(a.table_shape, a.table_noise)][0]["n"]
    body = (f"**Table 1** — {t1_title}\n\n{t1_body}\n\n"
            f"**Statistics** over all piece pairs of each setting ({pieces} pieces, "
            f"{a.points} points per vessel)\n\n{markdown_table(header, rows)}")
    notes = (findings(runs, t1_rows) + "\n\n"
             f"Library measured: {source}. Wall time {wall:.0f} s ({a.jobs} worker "
             "processes, machine shared with other jobs). (a) = plain segment LCS of the "
             "scaled (kappa, tau) strings (`match.match_features`, default windows, eps = "
             "match.DEFAULT_EPS, fuzzy 2, best over curve pairs), m, n = segment lengths; "
             "(b) = best accepted (else best) join of `refit3d.joins.candidate_joins`, "
             "xi = fuzzy LCS along the aligned seam, m, n = seam stations. Rank-1: fraction "
             "of pieces (with at least one true neighbour) whose top-ranked other piece is a "
             "true neighbour; "
             "(b) ranks by the best accepted join's score per pair before the pipeline's "
             "exclusivity step, no accepted join = miss. 'accepted correct': rotation within "
             "5 deg of inv(pose_a) @ pose_b. 'true accepted', 'non accepted': fractions of "
             "the pairs with an accepted join.")
    return body, notes


def main(argv: list[str]) -> None:
    ap = argparse.ArgumentParser(prog="python -m benchmarks table1")
    ap.add_argument("--shapes", nargs="+", default=["bowl", "jar"], choices=list(synth.SHAPES))
    ap.add_argument("--noise", nargs="+", type=float, default=[0.0, 0.0005, 0.001])
    ap.add_argument("--pairs", type=int, default=20,
                    help="at least this many true-neighbour and non-neighbour pairs per setting")
    ap.add_argument("--pieces", type=int, default=12)
    ap.add_argument("--points", type=int, default=30000)
    ap.add_argument("--max-seeds", type=int, default=3)
    ap.add_argument("--jobs", type=int, default=2)
    ap.add_argument("--table-shape", default="bowl", choices=list(synth.SHAPES))
    ap.add_argument("--table-noise", type=float, default=0.0005)
    ap.add_argument("--no-record", action="store_true", help="print only")
    ap.add_argument("--dump", default=None, help="also pickle the raw per-pair results here")
    ap.add_argument("--from-dump", default=None,
                    help="re-render a --dump file (no matching) with its stored settings")
    a = ap.parse_args(argv)
    if a.from_dump:
        import pickle

        with open(a.from_dump, "rb") as fh:
            d = pickle.load(fh)
        runs, source, wall = d["runs"], d["source"], d["wall"]
        command = d.get("command", "python -m benchmarks table1") + \
            f" (rendered later from its dump, --from-dump {a.from_dump})"
    else:
        t_start = time.perf_counter()
        source = _source_state()  # before the run: workers import the stages from the tree
        command = "python -m benchmarks table1 " + " ".join(argv)
        settings = [(s, nz) for s in a.shapes for nz in a.noise]
        runs = {}
        for shape, noise in settings:
            vs: list[dict] = []
            for seed in range(a.max_seeds):
                v = run_vessel(shape, noise, seed, a.pieces, a.points, a.jobs)
                vs.append(v)
                nt = sum(r["neighbour"] for w in vs for r in w["rows"])
                nf = sum(not r["neighbour"] for w in vs for r in w["rows"])
                print(f"{shape} noise {noise} seed {seed}: {v['n_pairs']} pairs, features "
                      f"{v['t_feat']:.1f} s, pairs {v['t_pairs']:.1f} s", flush=True)
                if nt >= a.pairs and nf >= a.pairs:
                    break
            runs[(shape, noise)] = vs
        wall = time.perf_counter() - t_start
        if a.dump:
            import pickle

            with open(a.dump, "wb") as fh:
                pickle.dump(dict(runs=runs, source=source, wall=wall, command=command), fh)
    if (a.table_shape, a.table_noise) not in runs:
        a.table_shape, a.table_noise = next(iter(runs))
    body, notes = _render(runs, a, source, wall)
    if a.no_record:
        print(body + "\n\n" + notes)
    else:
        record("Table 1 (paper 2.2) on generated data, and xi / rank-1 statistics (issue 5)",
               body, command=command, notes=notes)
