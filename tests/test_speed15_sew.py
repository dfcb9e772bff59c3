"""Session 15, issue 12 (h-sew): the sewing checks' kernels give the same answers as before, faster."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
from scipy.sparse.csgraph import connected_components

import facelift.geometry.intersections as it
import facelift.geometry.quality as q
from facelift.geometry.intersections import pair_distance, self_intersections
from facelift.geometry.topology import stable_argsort
from facelift.surgery.kinds import FaceKind
from facelift.surgery.verdict import fill_patches_in_mask


@pytest.mark.parametrize("L,n", [(1, 1), (7, 3), (1000, 900), (50000, 30000), (200, 800)])
def test_the_grids_counting_order_is_the_stable_argsort(L, n):
    key = np.random.default_rng(L).integers(0, n, L)
    assert np.array_equal(it._cell_argsort(key, n), stable_argsort(key, n - 1))
    assert np.array_equal(it._cell_argsort(key, n), np.argsort(key, kind="stable"))


def _sheets(seed, n=10):
    """Two wavy, randomly turned sheets facing each other 0.05-0.3 mm apart, and a third across them."""
    rng = np.random.default_rng(seed)
    x = np.linspace(0, 0.03, n)
    P = np.stack(np.meshgrid(x, x), -1).reshape(-1, 2)
    z = 2e-4 * np.sin(P[:, 0] * 300)
    gap = rng.uniform(5e-5, 3e-4, len(P))
    V = np.vstack([np.c_[P, z], np.c_[P + 1e-3, z + gap], np.c_[P[:, :1] + 0.01, np.full(len(P), 0.01), P[:, 1:] - 0.01]])
    V += rng.normal(scale=3e-5, size=V.shape)
    R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    V = V @ R.T
    i = np.arange(n * n).reshape(n, n)
    quads = np.stack([i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()], 1)
    up = np.concatenate([quads[:, [0, 1, 2]], quads[:, [1, 3, 2]]])
    return V, np.vstack([up, up[:, ::-1] + n * n, up + 2 * n * n])


def _brute_sheets(V, F, faces=None, cos_max=q.FOLD_COS, gap=q.FOLD_GAP):
    """The definition of folded_pairs' sheets, pair by pair."""
    N = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    ln = np.linalg.norm(N, axis=1)
    N = N / np.where(ln > 0, ln, 1)[:, None]
    lo, hi = V[F].min(axis=1), V[F].max(axis=1)
    out = []
    for a in range(len(F)):
        for b in range(a + 1, len(F)):
            if faces is not None and not (faces[a] or faces[b]):
                continue
            if ln[a] == 0 or ln[b] == 0 or not N[a] @ N[b] < cos_max:
                continue
            if np.any(lo[a] > hi[b] + gap) or np.any(lo[b] > hi[a] + gap):
                continue
            if len(np.intersect1d(F[a], F[b])) >= 2:
                continue
            if pair_distance(V, F, a, b) <= gap:
                out.append((a, b))
    return np.array(out, np.int64).reshape(-1, 2)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_sheet_kernels_give_the_pairs_of_the_definition(seed, monkeypatch):
    """The grid, the rows' sweep and the whole sweep (the normals' test moved first in each) find the same sheets."""
    V, F = _sheets(seed)
    sub = np.random.default_rng(seed).random(len(F)) < 0.3
    want_all, want_sub = _brute_sheets(V, F), _brute_sheets(V, F, sub)
    assert len(want_all) > 20 and len(want_sub) > 5
    for per_face in (-1, 10**9):  # the grid always; a sweep always (rows or whole, by their costs)
        monkeypatch.setattr(q, "SWEEP_PAIRS_PER_FACE", per_face)
        assert np.array_equal(q.folded_pairs(V, F)[1], want_all)
        assert np.array_equal(q.folded_pairs(V, F, faces=sub)[1], want_sub)
        # the rows' sweep (a small subset) and the whole sweep
        few = np.zeros(len(F), bool)
        few[::37] = True
        assert np.array_equal(q.folded_pairs(V, F, faces=few)[1], _brute_sheets(V, F, few))


def test_self_intersections_by_the_counting_order_as_by_sorting(monkeypatch):
    """The dense grid's counting order leaves the pairs as they were (the same cells, faces in the same order)."""
    V, F = _sheets(4, n=14)
    V = V.copy()
    V[F[5]] += 2e-4 * np.array([0.3, -0.2, 1.0])  # a few crossings
    F = np.vstack([F, F[[3, 40, 77]] + 0])  # and copies (a face always meets its copy)
    sub = np.random.default_rng(4).random(len(F)) < 0.4
    fast = [self_intersections(V, F), self_intersections(V, F, faces=sub)]
    monkeypatch.setattr(it, "_cell_argsort", lambda cells, n_cells: stable_argsort(cells, n_cells - 1))
    slow = [self_intersections(V, F), self_intersections(V, F, faces=sub)]
    assert len(fast[0]) >= 3
    for a, b in zip(fast, slow):
        assert np.array_equal(a, b)


def _fill_patches_in_mask_loop(F, face_kind):
    """fill_patches_in_mask as it was before session 15: a sparse adjacency, one component at a time."""
    fill = np.flatnonzero(face_kind == FaceKind.FILL)
    if len(fill) == 0:
        return []
    m = len(F)
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    key = e[:, 0] * np.int64(F.max() + 1) + e[:, 1]
    fid = np.tile(np.arange(m), 3)
    o = np.argsort(key, kind="stable")
    same = key[o][1:] == key[o][:-1]
    a, b = fid[o][:-1][same], fid[o][1:][same]
    A = sp.coo_matrix((np.ones(len(a)), (a, b)), shape=(m, m)).tocsr()
    A = A + A.T
    is_fill = face_kind == FaceKind.FILL
    n, lab = connected_components(A[fill][:, fill], directed=False)
    out = []
    for c in range(n):
        faces = fill[lab == c]
        nb = np.unique(A[faces].indices)
        nb = nb[~is_fill[nb]]
        if len(nb) and np.all(face_kind[nb] == FaceKind.MASK):
            out.append(int(len(faces)))
    return out


def test_fill_patches_in_mask_as_the_loop_gave():
    _, F = _sheets(5, n=16)
    rng = np.random.default_rng(5)
    kinds = [np.full(len(F), FaceKind.MASK, np.int8), np.full(len(F), FaceKind.FILL, np.int8)]
    for share in (0.01, 0.05, 0.2, 0.5, 0.9):
        for _ in range(4):
            k = np.where(rng.random(len(F)) < 0.7, FaceKind.MASK, rng.choice([0, 2], len(F))).astype(np.int8)
            k[rng.random(len(F)) < share] = FaceKind.FILL
            kinds.append(k)
    found = 0
    for k in kinds:
        want = _fill_patches_in_mask_loop(F, k)
        assert fill_patches_in_mask(F, k) == want
        found += len(want)
    assert found > 10
    # a face with a repeated corner (its own neighbour) and a non-manifold edge
    F2 = np.vstack([F, [[0, 0, 1], [0, 1, 17]]])
    k2 = np.concatenate([kinds[5], [FaceKind.FILL, FaceKind.FILL]]).astype(np.int8)
    assert fill_patches_in_mask(F2, k2) == _fill_patches_in_mask_loop(F2, k2)


@pytest.mark.parametrize("seed", [0, 1, 2, 3])
def test_self_intersections_across_are_the_pairs_between_the_set_and_the_rest(seed):
    """``across=True``: the pairs of ``faces=`` with one face in the set and one out, found without the others."""
    rng = np.random.default_rng(seed)
    V, F = _sheets(seed, n=12)
    V = V + rng.normal(scale=4e-4, size=V.shape)  # crumpled: the sheets cross each other and themselves
    F = np.vstack([F, F[rng.choice(len(F), 5)]])  # and a few repeated faces
    for share in (0.05, 0.4, 0.9):
        sub = rng.random(len(F)) < share
        every = self_intersections(V, F, faces=sub)
        want = every[sub[every[:, 0]] != sub[every[:, 1]]]
        got = self_intersections(V, F, faces=sub, across=True)
        assert len(want) > 0 and np.array_equal(got, want), share
        assert np.array_equal(self_intersections(V, F, faces=np.flatnonzero(sub), across=True), want)
    with pytest.raises(ValueError):
        self_intersections(V, F, across=True)


def test_the_cut_finds_the_body_faces_the_mask_crosses_as_before():
    """body_crossing_mask (body against mask only) marks the body faces of every crossing body-mask pair."""
    from facelift.surgery.cut import body_crossing_mask

    rng = np.random.default_rng(7)
    V, F = _sheets(7, n=12)
    half = len(F) // 3
    body_F, mask_F = F[:half], F[half:2 * half] - 144  # the first sheet as the body, the second as the mask
    MV = V[144:288] + rng.normal(scale=3e-4, size=(144, 3))  # crumpled through the body
    Vb = V[:144]
    faces = rng.random(len(body_F)) < 0.6
    got = body_crossing_mask(Vb, body_F, faces, MV, mask_F)
    # the definition: the pairs of the stacked mesh with a mask face, one body face in each
    cand = np.flatnonzero(faces)
    used = np.unique(body_F[cand])
    W = np.vstack([Vb[used], MV])
    G = np.vstack([np.searchsorted(used, body_F[cand]), mask_F + len(used)])
    is_mask = np.arange(len(G)) >= len(cand)
    pairs = self_intersections(W, G, faces=is_mask)
    pairs = pairs[is_mask[pairs[:, 0]] != is_mask[pairs[:, 1]]]
    want = np.zeros(len(body_F), bool)
    want[cand[pairs[:, 0]]] = True
    assert want.sum() > 3 and np.array_equal(got, want)



def test_put_in_counts_the_closed_pieces_from_the_shore_faces():
    """put_in's closed pieces: put-in components with no body vertex (read from the body faces at the put-in)."""
    from facelift.surgery.verdict import put_in

    _, F = _sheets(9, n=8)
    body = F[: 2 * 7 * 7]
    n = int(body.max()) + 1
    tet = np.array([[0, 2, 1], [0, 1, 3], [1, 2, 3], [2, 0, 3]])
    away = tet + n  # a closed piece of its own
    touching = tet.copy()
    touching[touching > 0] += n + 3  # shares vertex 0 with the body
    for pieces, closed in (([away], 1), ([touching], 0), ([away, touching], 1), ([away, away + 4], 2)):
        F2 = np.vstack([body, *pieces])
        kind = np.concatenate([np.full(len(body), FaceKind.BODY), np.full(len(F2) - len(body), FaceKind.MASK)]).astype(np.int8)
        assert put_in(F2, kind).closed_components == closed, (len(pieces), closed)
