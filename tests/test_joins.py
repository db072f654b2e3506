"""The join search's pieces that need no fragment: score, contacts between placed edges."""

from __future__ import annotations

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
