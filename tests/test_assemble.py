"""Tests of refit3d.assemble: greedy cluster merging with collision checks, loop closure."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from _helpers import rigid as _rigid
from refit3d.align import apply_transform
from refit3d.assemble import Assembly, AssemblyThresholds, Clouds, assemble
from refit3d.errors import InputError


def rigid(seed: int, scale: float = 3.0) -> np.ndarray:
    return _rigid(seed, scale)


def inv(T):
    return np.linalg.inv(T)


def cylinder_grid(nu: int, nv: int, *, n: int = 4000, seed: int = 0, offset=(0.0, 0, 0),
                  frame_seed: int = 100):
    """Uniform points on a cylinder patch cut into an nu x nv grid of fragments.

    Returns the fragments' clouds in their own frames, the true poses P_f (own frame ->
    world), and the grid adjacency as (i, j) pairs.
    """
    rng = np.random.default_rng(seed)
    a = rng.uniform(0, 2.4, n)
    z = rng.uniform(0, 1.6, n)
    pts = np.c_[np.cos(a), np.sin(a), z] + offset
    cu = np.minimum((a / 2.4 * nu).astype(int), nu - 1)
    cv = np.minimum((z / 1.6 * nv).astype(int), nv - 1)
    cell = cu * nv + cv
    F = nu * nv
    poses, clouds = [], []
    for f in range(F):
        G = rigid(frame_seed + f)              # world -> own frame
        clouds.append(apply_transform(G, pts[cell == f]))
        poses.append(inv(G))
    adj = []
    for u in range(nu):
        for v in range(nv):
            f = u * nv + v
            if u + 1 < nu:
                adj.append((f, f + nv))
            if v + 1 < nv:
                adj.append((f, f + 1))
    return clouds, np.array(poses), adj


def true_edge(P, i, j):
    return inv(P[i]) @ P[j]                     # maps j into i


def edges_from(P, pairs, *, noise_deg=0.0, seed=0, clouds=None):
    """True joins, optionally each perturbed by a random rotation of `noise_deg` about the
    centroid of fragment j plus a random shift of 0.003 (about 0.07 h)."""
    rng = np.random.default_rng(seed)
    out = []
    for k, (i, j) in enumerate(pairs):
        T = true_edge(P, i, j)
        if noise_deg:
            c = clouds[j].mean(axis=0)
            R = Rotation.from_rotvec(np.radians(noise_deg) * rng.normal(size=3)
                                     / np.sqrt(3)).as_matrix()
            N = np.eye(4)
            N[:3, :3] = R
            N[:3, 3] = c - R @ c + rng.normal(scale=0.003, size=3)
            T = T @ N
        out.append((i, j, T, 10.0 - 0.1 * k))
    return out


def assert_poses(asm: Assembly, P, members, anchor, atol):
    for f in members:
        np.testing.assert_allclose(asm.poses[f], inv(P[anchor]) @ P[f], atol=atol)


def edge_residual(poses, edges, clouds):
    """Sum over edges of the mean squared displacement of j's points between the pose the
    join predicts (pose_i T_ij) and the pose assigned (pose_j)."""
    return sum(float(np.mean(np.sum((apply_transform(poses[i] @ T, clouds[j])
                                      - apply_transform(poses[j], clouds[j])) ** 2, axis=1)))
               for i, j, T, _ in edges)


def test_chain_recovers_poses_exactly():
    clouds, P, adj = cylinder_grid(3, 2)
    chain = [(0, 1), (1, 3), (3, 2), (2, 4), (4, 5)]
    asm = assemble(6, edges_from(P, chain), clouds=clouds)
    assert asm.placed.all() and (asm.component == 0).all()
    assert sorted(asm.used) == list(range(5)) and asm.rejected == []
    anchor = max(range(6), key=lambda f: (len(clouds[f]), -f))
    np.testing.assert_allclose(asm.poses[anchor], np.eye(4), atol=1e-12)
    assert_poses(asm, P, range(6), anchor, 1e-9)
    # the assembled clouds coincide with the world points up to the anchor's pose
    world = np.vstack([apply_transform(P[f], c) for f, c in enumerate(clouds)])
    assembled = np.vstack([apply_transform(asm.poses[f], c) for f, c in enumerate(clouds)])
    np.testing.assert_allclose(apply_transform(P[anchor], assembled), world, atol=1e-9)


def test_without_clouds_anchor_is_first_fragment():
    _, P, _ = cylinder_grid(2, 2)
    asm = assemble(4, edges_from(P, [(2, 3), (3, 1), (0, 1)]))
    np.testing.assert_allclose(asm.poses[0], np.eye(4), atol=1e-12)
    assert_poses(asm, P, range(4), 0, 1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_loops_are_closed_by_refinement(seed):
    clouds, P, adj = cylinder_grid(3, 2, seed=seed)
    edges = edges_from(P, adj, noise_deg=0.5, seed=seed, clouds=clouds)  # 7 edges, 2 loops
    asm = assemble(6, edges, clouds=clouds)
    assert len(asm.used) == 7 and len(asm.loops) == 2, asm.rejected
    # the tree alone (greedy) vs refined over the loops: the joint fit has lower residual
    tree_only = assemble(6, [edges[k] for k in asm.used if k not in asm.loops], clouds=clouds)
    assert (edge_residual(asm.poses, edges, clouds)
            < 0.8 * edge_residual(tree_only.poses, edges, clouds))
    # and stays close to the truth
    anchor = max(range(6), key=lambda f: (len(clouds[f]), -f))
    for f in range(6):
        R = asm.poses[f][:3, :3] @ (inv(P[anchor]) @ P[f])[:3, :3].T
        assert np.degrees(Rotation.from_matrix(R).magnitude()) < 1.5


def grid_with_colliding_edge():
    """The 3 x 2 grid's true joins and a wrong join with the best score: 5 laid onto 0."""
    clouds, P, adj = cylinder_grid(3, 2)
    c0 = apply_transform(P[0], clouds[0]).mean(axis=0)
    c5 = apply_transform(P[5], clouds[5]).mean(axis=0)
    S = np.eye(4)
    S[:3, 3] = c0 - c5
    return clouds, P, edges_from(P, adj), (0, 5, inv(P[0]) @ S @ P[5], 99.0)


def test_colliding_wrong_edge_is_rejected():
    clouds, P, edges, wrong = grid_with_colliding_edge()
    asm = assemble(6, [*edges, wrong], clouds=clouds)
    assert sorted(asm.used) == list(range(len(edges)))
    rej = dict(asm.rejected)
    assert len(edges) in rej and "collision" in rej[len(edges)]
    anchor = max(range(6), key=lambda f: (len(clouds[f]), -f))
    assert_poses(asm, P, range(6), anchor, 1e-9)
    # without clouds there is nothing to check the wrong join against: it is taken
    blind = assemble(6, [*edges, wrong])
    assert len(edges) in blind.used


def test_one_prebuilt_clouds_serves_many_assemblies():
    # the pipeline builds one Clouds and assembles the same fragments many times with it:
    # every assembly must be the one the raw clouds give, the wrong join refused each time
    clouds, P, edges, wrong = grid_with_colliding_edge()
    h = 0.05
    shared = Clouds(clouds, np.full(6, h), AssemblyThresholds())
    for trial in ([*edges, wrong], edges[:3] + [wrong], [*edges, wrong]):
        want = assemble(6, trial, clouds=clouds, h=h)
        got = assemble(6, trial, clouds=shared)
        assert got.used == want.used and got.rejected == want.rejected
        np.testing.assert_array_equal(got.poses, want.poses)
    assert "collision" in dict(got.rejected)[len(edges)]
    with pytest.raises(InputError, match="expected Clouds of 5 fragments, got 6"):
        assemble(5, edges[:1], clouds=shared)
    with pytest.raises(InputError, match="h: not taken"):
        assemble(6, edges, clouds=shared, h=h)
    with pytest.raises(InputError, match="collision_density differ"):
        assemble(6, edges, clouds=shared, thresholds=AssemblyThresholds(contact_radius=3.0))
    # other thresholds are the caller's: a lower max_collision refuses more, never fewer
    strict = assemble(6, [*edges, wrong], clouds=shared,
                      thresholds=AssemblyThresholds(max_collision=0.0))
    assert len(edges) in dict(strict.rejected)


def test_inconsistent_loop_closure_is_rejected():
    clouds, P, adj = cylinder_grid(3, 2)
    edges = edges_from(P, adj)
    # a weak wrong join 0-5 that does not collide but disagrees with the chain of joins
    Wr = np.eye(4)
    Wr[:3, :3] = Rotation.from_rotvec([0, 0, 0.6]).as_matrix()
    wrong = (0, 5, true_edge(P, 0, 5) @ Wr, -1.0)
    asm = assemble(6, [*edges, wrong], clouds=clouds)
    rej = dict(asm.rejected)
    assert "loop closure" in rej[len(edges)]
    anchor = max(range(6), key=lambda f: (len(clouds[f]), -f))
    assert_poses(asm, P, range(6), anchor, 1e-9)


def test_two_objects_and_an_isolated_fragment():
    c1, P1, adj1 = cylinder_grid(2, 2, seed=1, frame_seed=10)
    c2, P2, adj2 = cylinder_grid(2, 1, seed=2, frame_seed=20, offset=(5.0, 0, 0))
    stray = [np.random.default_rng(3).normal(size=(300, 3))]
    # fragment order: object 2 first (0, 1), then the stray (2), then object 1 (3..6)
    clouds = [*c2, *stray, *c1]
    edges = [(0, 1, true_edge(P2, 0, 1), 1.0)]
    edges += [(i + 3, j + 3, true_edge(P1, i, j), 2.0 + 0.1 * k) for k, (i, j) in enumerate(adj1)]
    asm = assemble(7, edges, clouds=clouds)
    assert asm.n_components == 2
    assert list(asm.placed) == [True, True, False, True, True, True, True]
    assert list(asm.component) == [0, 0, 1, 2, 2, 2, 2]
    np.testing.assert_array_equal(asm.poses[2], np.eye(4))
    a2 = max(range(2), key=lambda f: (len(c2[f]), -f))
    assert_poses(asm, P2, [0, 1], a2, 1e-9)
    np.testing.assert_allclose(asm.poses[a2], np.eye(4), atol=1e-12)
    a1 = max(range(4), key=lambda f: (len(c1[f]), -f))
    for f in range(4):
        np.testing.assert_allclose(asm.poses[f + 3], inv(P1[a1]) @ P1[f], atol=1e-9)


@pytest.mark.parametrize("seed", range(3))
def test_independent_of_edge_order(seed):
    clouds, P, adj = cylinder_grid(3, 2)
    edges = edges_from(P, adj, noise_deg=0.5, seed=7, clouds=clouds)
    c0 = apply_transform(P[0], clouds[0]).mean(axis=0)
    c5 = apply_transform(P[5], clouds[5]).mean(axis=0)
    S = np.eye(4)
    S[:3, 3] = c0 - c5
    edges.append((0, 5, inv(P[0]) @ S @ P[5], 5.0))
    edges.append((1, 0, true_edge(P, 1, 0), 10.0 - 0.1 * 0))   # a tie with edge 0, reversed
    ref = assemble(6, edges, clouds=clouds)
    perm = np.random.default_rng(seed).permutation(len(edges))
    got = assemble(6, [edges[k] for k in perm], clouds=clouds)
    np.testing.assert_allclose(got.poses, ref.poses, atol=1e-12)
    assert [int(perm[k]) for k in got.used] == ref.used
    assert sorted((int(perm[k]), r) for k, r in got.rejected) == sorted(ref.rejected)


def test_accepts_join_like_objects_and_validates():
    _, P, _ = cylinder_grid(2, 1)
    j = SimpleNamespace(a=0, b=1, transform=true_edge(P, 0, 1), score=1.0)
    asm = assemble(2, [j])
    np.testing.assert_allclose(asm.poses[1], true_edge(P, 0, 1), atol=1e-12)
    empty = assemble(3, [])
    assert not empty.placed.any() and list(empty.component) == [0, 1, 2]
    with pytest.raises(InputError, match=r"edges\[0\]: fragment indices \(0, 5\) outside"):
        assemble(2, [(0, 5, np.eye(4), 1.0)])
    with pytest.raises(InputError, match=r"edges\[0\]: joins fragment 1 to itself"):
        assemble(2, [(1, 1, np.eye(4), 1.0)])
    with pytest.raises(InputError, match=r"edges\[0\]: transform is not a rigid motion"):
        assemble(2, [(0, 1, 2 * np.eye(4), 1.0)])
    with pytest.raises(InputError, match=r"clouds: expected 2 point clouds"):
        assemble(2, [], clouds=[np.zeros((5, 3))])


def test_generated_vessel_true_joins_do_not_collide():
    """Joins between true neighbours of a generated vessel (seams of real, jagged fracture
    lines) pass the collision check; the poses agree with the ground truth; a piece laid
    onto another is refused."""
    synth = pytest.importorskip("refit3d.synth")
    v = synth.make_broken_vessel(shape="jar", pieces=8, noise=0.001, points=16000, seed=4)
    gt = v.ground_truth
    P = np.array([r["pose"] for r in gt["pieces"]])   # file coords -> object
    clouds = [p[::2] for _, p in v.pieces]
    edges = [(i, j, inv(P[i]) @ P[j], float(s)) for i, j, s in gt["adjacency"]]
    asm = assemble(len(clouds), edges, clouds=clouds)
    assert asm.placed.all() and asm.n_components == 1
    assert sorted(asm.used) == list(range(len(edges))), asm.rejected
    anchor = int(np.flatnonzero(np.all(np.isclose(asm.poses, np.eye(4)), axis=(1, 2)))[0])
    for f in range(len(clouds)):
        np.testing.assert_allclose(asm.poses[f], inv(P[anchor]) @ P[f], atol=1e-6)
    # a wrong join: piece b laid onto piece a (centroids coincide), with the best score
    a, b = gt["adjacency"][0][:2]
    ca = apply_transform(P[a], clouds[a]).mean(axis=0)
    cb = apply_transform(P[b], clouds[b]).mean(axis=0)
    S = np.eye(4)
    S[:3, 3] = ca - cb
    wrong = (a, b, inv(P[a]) @ S @ P[b], 1e9)
    asm2 = assemble(len(clouds), [wrong, *edges], clouds=clouds)
    assert 0 in dict(asm2.rejected)
    assert "collision" in dict(asm2.rejected)[0]
    np.testing.assert_allclose(asm2.poses, asm.poses, atol=1e-9)
