"""Folded pairs (issue 9): faces folded flat onto each other, which the self-intersection check cannot see."""

from __future__ import annotations

import numpy as np

from facelift.geometry.mesh import Mesh
from facelift.geometry.quality import folded_pairs
from facelift.surgery.holes import unfold_patches
from facelift.surgery.kinds import FaceKind
from facelift.surgery.verdict import verdict

#: A tetrahedron: base (0, 2, 1) facing -z, apex 3 above the base's centroid.
_TET_F = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])


def _tet(height):
    return np.array([[0, 0, 0], [0.01, 0, 0], [0.005, 0.0087, 0], [0.005, 0.0029, height]], float)


def test_closed_tetrahedron_has_no_folds_and_a_flat_one_has_three():
    d, s = folded_pairs(_tet(0.008), _TET_F)
    assert len(d) == 0 and len(s) == 0
    d, s = folded_pairs(_tet(1e-6), _TET_F)  # the apex 1 um above the base: every side folds onto it
    assert sorted(map(tuple, d.tolist())) == [(0, 1), (0, 2), (0, 3)]
    assert len(s) == 0  # those share edges: dihedral, not sheets


def test_sheet_needs_facing_normals_and_a_tiny_gap():
    a = np.array([[0, 0, 0], [0.01, 0, 0], [0, 0.01, 0]], float)
    for dz, flip, want in ((1e-4, True, 1), (1e-3, True, 0), (1e-4, False, 0)):
        V = np.vstack([a, a + [0.002, 0.002, dz]])
        F = np.array([[0, 1, 2], [3, 5, 4] if flip else [3, 4, 5]])
        d, s = folded_pairs(V, F)
        assert len(d) == 0 and len(s) == want, (dz, flip)
    # the subset: only pairs with a face in it
    V = np.vstack([a, a + [0.002, 0.002, 1e-4]])
    F = np.array([[0, 1, 2], [3, 5, 4]])
    assert len(folded_pairs(V, F, faces=[1])[1]) == 1
    assert len(folded_pairs(V, F, faces=np.zeros(2, bool))[1]) == 0


def test_unfold_flips_a_patch_face_folded_onto_its_neighbour():
    # neighbour g = (b, a, d) in the plane z = 0; patch face f = (a, b, c) with c lying 1 um above g
    V = np.array([[0, 0, 0], [0.01, 0, 0], [0.004, -0.003, 1e-6], [0.005, -0.01, 0]], float)
    a, b, c, d = 0, 1, 2, 3
    F = np.array([[a, b, c], [b, a, d]])
    assert len(folded_pairs(V, F)[0]) == 1
    F2, flips = unfold_patches(V, F, np.array([True, False]))
    assert flips == 1 and len(folded_pairs(V, F2)[0]) == 0
    # the same boundary (a -> d -> b -> c), the other diagonal
    assert sorted(map(tuple, np.sort(F2, axis=1).tolist())) == [(0, 2, 3), (1, 2, 3)]


def test_verdict_fails_folds_near_the_face_and_keeps_the_inputs_far_ones():
    body = Mesh(_tet(0.008), _TET_F)
    flat = Mesh(_tet(1e-6), _TET_F)
    cps = np.array([0, 1, 2, 3])
    mask = np.full(4, FaceKind.MASK, np.int8)
    v = verdict(body, flat, mask, cps, flat.V[cps], full=True, folds_fail=True)
    assert v["folded_pairs"] == 3 and v["folded_pairs_new"] == 3 and v["folded_pairs_near_face"] == 3
    assert not v["valid"]
    assert verdict(body, flat, mask, cps, flat.V[cps], full=True, folds_fail=False)["valid"]  # counted, not failing
    # the input had the same folds and the face is nowhere near: inherited, valid
    body_kind = np.full(4, FaceKind.BODY, np.int8)
    v = verdict(flat, flat, body_kind, cps, flat.V[cps], full=True, folds_fail=True)
    assert v["folded_pairs_input"] == 3 and v["folded_pairs_inherited"] == 3 and v["folded_pairs_new"] == 0
    assert v["folded_pairs_near_face"] == 0 and v["valid"]  # the same mesh: only the folds made it invalid above


def test_a_subset_gives_the_whole_meshs_pairs_that_touch_it():
    """folded_pairs(faces=S) works on S's neighbourhood only, and must equal the whole mesh's pairs with a face in S."""
    from facelift.geometry.quality import folded_pairs

    # a strip folded back onto itself (dihedral folds along the crease) next to a flat sheet 0.1 mm under it
    n = 12
    x = np.linspace(0, 1, n)
    top = np.stack(np.meshgrid(x, x), -1).reshape(-1, 2)
    V = np.vstack([np.c_[top, np.zeros(len(top))], np.c_[top, np.full(len(top), -1e-4)]])
    i = np.arange(n * n).reshape(n, n)
    q = np.stack([i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()], 1)
    up = np.concatenate([q[:, [0, 1, 2]], q[:, [1, 3, 2]]])
    F = np.vstack([up, up[:, ::-1] + n * n])  # the lower sheet faces the upper one
    F = np.vstack([F, [[0, 1, n + 1], [0, n + 1, 1]]])  # plus one face folded onto its twin
    d_all, s_all = folded_pairs(V, F, gap=2e-4)
    assert len(s_all) > 0
    rng = np.random.default_rng(1)
    for frac in (0.02, 0.2, 0.7):
        sub = rng.random(len(F)) < frac
        d, s = folded_pairs(V, F, faces=sub, gap=2e-4)
        assert np.array_equal(d, d_all[sub[d_all].any(1)]) and np.array_equal(s, s_all[sub[s_all].any(1)])


def test_the_grid_broadphase_gives_the_sweeps_pairs(monkeypatch):
    """folded_pairs' grid (for finely tessellated parts) finds the sweeps' pairs, with and without a subset."""
    import facelift.geometry.quality as q

    rng = np.random.default_rng(3)
    n = 14
    x = np.linspace(0, 1, n)
    top = np.stack(np.meshgrid(x, x), -1).reshape(-1, 2)
    V = np.vstack([np.c_[top, np.zeros(len(top))], np.c_[top + 0.01, np.full(len(top), -1e-4)]])
    V += rng.normal(scale=2e-5, size=V.shape)
    i = np.arange(n * n).reshape(n, n)
    quads = np.stack([i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()], 1)
    up = np.concatenate([quads[:, [0, 1, 2]], quads[:, [1, 3, 2]]])
    F = np.vstack([up, up[:, ::-1] + n * n, [[0, 1, n + 1], [0, n + 1, 1]]])
    sweep = [q.folded_pairs(V, F, gap=2e-4)] + [q.folded_pairs(V, F, faces=s, gap=2e-4)
                                                for s in (rng.random(len(F)) < 0.1, rng.random(len(F)) < 0.6)]
    assert len(sweep[0][1]) > 100
    monkeypatch.setattr(q, "SWEEP_PAIRS_PER_FACE", -1)  # the grid always
    rng = np.random.default_rng(3)
    rng.normal(scale=2e-5, size=V.shape)
    grid = [q.folded_pairs(V, F, gap=2e-4)] + [q.folded_pairs(V, F, faces=s, gap=2e-4)
                                               for s in (rng.random(len(F)) < 0.1, rng.random(len(F)) < 0.6)]
    for a, b in zip(sweep, grid):
        assert np.array_equal(a[0], b[0]) and np.array_equal(a[1], b[1])
