"""The self-intersection finder against libigl's exact one, on random, rounded and far-away meshes; the undo helpers."""

from __future__ import annotations

import igl.predicates
import numpy as np
import pytest
import trimesh

from facelift.geometry.intersections import NewIntersections, self_intersections, undo_until_clean


def libigl_pairs(V, F) -> set:
    """Intersecting face pairs by libigl's exact finder (exact predicates; pairs sharing a vertex or edge only where they meet beyond it)."""
    _, IF, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(V, np.float64), np.ascontiguousarray(F, np.int64))
    return set(map(tuple, np.sort(np.asarray(IF, np.int64).reshape(-1, 2), axis=1).tolist()))


def ours(V, F, **kw) -> set:
    return set(map(tuple, self_intersections(V, F, **kw).tolist()))


def crumpled(seed, level=2, noise=0.2):
    s = trimesh.creation.icosphere(level)
    rng = np.random.default_rng(seed)
    return np.asarray(s.vertices) + rng.normal(scale=noise, size=s.vertices.shape), np.asarray(s.faces)


def split_faces(V, F, k, seed=0):
    """Each face cut into ``2 k + 1`` coplanar sub-triangles at ``k`` random inner points (thin slivers among them)."""
    rng = np.random.default_rng(seed)
    V = [np.asarray(v, float) for v in V]
    out = []
    for f in np.asarray(F).tolist():
        tris = [tuple(f)]
        for _ in range(k):
            a, b, c = tris.pop(int(rng.integers(len(tris))))
            w = rng.dirichlet([1.0, 1.0, 1.0])
            V.append(w[0] * V[a] + w[1] * V[b] + w[2] * V[c])
            q = len(V) - 1
            tris += [(a, b, q), (b, c, q), (c, a, q)]
        out += tris
    return np.array(V), np.array(out, np.int64)


def flat_body():
    """A body-sized ellipsoid whose faces are split into coplanar sub-triangles: no pair intersects."""
    s = trimesh.creation.icosphere(2)
    return split_faces(np.asarray(s.vertices) * [0.25, 0.85, 0.15], s.faces, 6)


@pytest.mark.parametrize("seed", range(6))
@pytest.mark.parametrize("noise", [0.05, 0.2, 0.5])
def test_same_pairs_as_libigl_on_crumpled_spheres(seed, noise):
    V, F = crumpled(seed, 2, noise)
    want = libigl_pairs(V, F)
    assert ours(V, F) == want
    # the subset mode gives the pairs with a face in the subset
    sub = np.random.default_rng(seed).random(len(F)) < 0.3
    assert ours(V, F, faces=sub) == {p for p in want if sub[p[0]] or sub[p[1]]}


@pytest.mark.parametrize("seed", range(8))
def test_same_pairs_as_libigl_on_perturbed_fans_and_folds(seed):
    """Small meshes with many pairs sharing a vertex or an edge: a subdivided sphere with a few vertices pushed around."""
    s = trimesh.creation.icosphere(1)
    rng = np.random.default_rng(seed)
    V = np.asarray(s.vertices).copy()
    moved = rng.choice(len(V), 8, replace=False)
    V[moved] += rng.normal(scale=0.8, size=(8, 3))
    F = np.asarray(s.faces)
    want = libigl_pairs(V, F)
    assert any(len(set(F[f]) & set(F[g])) for f, g in want)  # pairs sharing a vertex are among them
    assert ours(V, F) == want


def test_no_false_pairs_on_a_float32_rounded_flat_mesh():
    """Sub-triangles of one face stay apart after rounding to float32 (as a PLY stores them)."""
    V, F = flat_body()
    V32 = V.astype(np.float32).astype(np.float64)
    assert libigl_pairs(V32, F) == set()
    assert ours(V32, F) == set()
    assert ours(V, F) == set()


@pytest.mark.parametrize("offset", [[1e5, 0.0, 0.0], [1e5, -1e5, 1e5]])
def test_no_false_pairs_100_km_from_the_origin(offset):
    V, F = flat_body()
    far = V + offset
    assert libigl_pairs(far, F) == set()
    assert ours(far, F) == set()
    # rounded to float32 first, then moved away
    far32 = V.astype(np.float32).astype(np.float64) + offset
    assert ours(far32, F) == libigl_pairs(far32, F) == set()


@pytest.mark.parametrize("seed", range(3))
def test_real_pairs_kept_when_rounded_or_far_away(seed):
    V, F = crumpled(seed, 2, 0.2)
    for W in (V.astype(np.float32).astype(np.float64), V + [1e5, 0.0, 0.0]):
        want = libigl_pairs(W, F)
        assert len(want) > 20
        assert ours(W, F) == want


def test_new_intersections_ignores_pairs_the_mesh_had():
    V, F = crumpled(4, 2, 0.2)
    old = self_intersections(V, F)
    assert len(old) > 0
    guard = NewIntersections(V, F)
    assert guard.pairs(V, F).shape == (0, 2)  # nothing changed: nothing new
    # pull a vertex through the sphere: its faces make pairs the mesh did not have
    s = trimesh.creation.icosphere(2)
    V0, F0 = np.asarray(s.vertices), np.asarray(s.faces)
    guard = NewIntersections(V0, F0)
    V1 = V0.copy()
    V1[0] *= -1.1
    new = guard.pairs(V1, F0)
    assert len(new) > 0 and np.all(np.isin(new, np.flatnonzero((F0 == 0).any(axis=1))).any(axis=1))
    # rows renumbered after dropping faces: compared in the old numbering
    keep = np.ones(len(F0), bool)
    keep[np.flatnonzero(~(F0 == 0).any(axis=1))[:3]] = False
    new2 = guard.pairs(V1, F0[keep], origin=np.flatnonzero(keep))
    assert {tuple(np.flatnonzero(keep)[p]) for p in new2.tolist()} <= set(map(tuple, new.tolist()))
    # without a mesh before, every pair is new
    assert np.array_equal(NewIntersections().pairs(V, F), old)


def test_undo_until_clean_stops_when_clean_when_undo_gives_up_or_after_max_rounds():
    calls = []

    def check(r):
        calls.append(r)
        return [1] * (2 - r) if r < 2 else []

    assert undo_until_clean(check, lambda blamed, r: True, max_rounds=5) is True
    assert calls == [0, 1, 2]
    assert undo_until_clean(lambda r: [1], lambda blamed, r: False, max_rounds=5) is False
    rounds = []
    assert undo_until_clean(lambda r: rounds.append(r) or [1], lambda blamed, r: True, max_rounds=3) is False
    assert rounds == [0, 1, 2]


# --------------------------------------------------------------------------
# parts of a mesh tested as the whole mesh (issue 12: the cost follows the head)


def test_faces_meeting_box_holds_every_scaled_move():
    from facelift.geometry.intersections import faces_meeting_box

    rng = np.random.default_rng(3)
    V, F = crumpled(3)
    V2 = V + rng.normal(scale=0.3, size=V.shape) * (rng.random((len(V), 1)) < 0.3)
    lo, hi = np.array([-0.2, -0.3, -0.1]), np.array([0.4, 0.2, 0.5])
    both = np.concatenate([V[F], V2[F]], axis=1)  # (m, 6, 3): the corners at both positions
    want = np.all((both.max(axis=1) >= lo) & (both.min(axis=1) <= hi), axis=1)
    assert np.array_equal(faces_meeting_box(V, F, lo, hi, V2=V2), want)
    plain = np.all((V[F].max(axis=1) >= lo) & (V[F].min(axis=1) <= hi), axis=1)
    assert np.array_equal(faces_meeting_box(V, F, lo, hi), plain)
    assert 0 < plain.sum() < want.sum() < len(F)  # the moves widen the boxes, and the test selects


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_a_part_with_the_whole_meshs_eps_gives_the_whole_meshs_pairs(seed):
    from facelift.geometry.intersections import faces_meeting_box, touching_eps

    V, F = crumpled(seed, level=3, noise=0.08)
    subset = np.zeros(len(F), bool)
    subset[np.flatnonzero(V[F].mean(axis=1)[:, 0] > 0.5)] = True
    want = ours(V, F, faces=subset)
    assert want  # the crumpled sphere intersects itself there
    eps = touching_eps(V, F)
    P = V[F[subset].ravel()]
    part = np.flatnonzero(faces_meeting_box(V, F, P.min(axis=0) - eps, P.max(axis=0) + eps))
    assert len(part) < len(F)
    got = self_intersections(V, F[part], faces=subset[part], eps=eps)
    assert set(map(tuple, part[got].tolist())) == want
