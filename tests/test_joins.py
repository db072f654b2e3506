"""The join search's pieces that need no fragment: score, exclusivity, contacts of placed edges."""

from __future__ import annotations

from dataclasses import replace
from types import SimpleNamespace

import numpy as np
import pytest

from refit3d import joins


def _edge(x0: float, n: int = 40) -> np.ndarray:
    """A straight edge of n stations one unit apart along y, at x = x0."""
    return np.column_stack([np.full(n, x0), np.arange(n, dtype=float), np.zeros(n)])


def test_score_rewards_seam_length_and_fill_and_halves_at_the_rms_scale():
    h = 2.0
    base = joins._score(40.0, 0.0, h, 1.0)
    assert base == pytest.approx(20.0)  # 20 spacings of seam
    assert joins._score(40.0, 0.0, h, 0.5) == pytest.approx(10.0)
    assert joins._score(40.0, joins.RMS_SCALE_H * h, h, 1.0) == pytest.approx(10.0)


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


def test_a_rejected_join_without_a_check_code_is_not_called_accepted():
    j = _claim(0, 1, 20.0, range(0, 50))
    assert j.check == "accepted"
    assert replace(j, accepted=False, reason="by hand").check == "rejected"
    assert replace(j, accepted=False, check="rival").check == "rival"
    assert j.to_dict()["check"] == "accepted"
