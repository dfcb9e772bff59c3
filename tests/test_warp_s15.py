"""Session 15 (issue 12), the snap and transform stages' fixed cost: the outward pull's tied system solved through
one factorisation shared by the three coordinates (:func:`facelift.surgery.deform.tied_solve`), the band's seam
distances computed once, the looseness kernel's pair distances by coordinate."""

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh

from facelift.surgery import deform
from facelift.surgery.deform import _tie_matrix, band_looseness_pull, mask_graph, polyline_closest, spd_solve, tied_solve


def _mask(sub=3, seed=0):
    """A hemisphere-like open mesh (an icosphere's upper part, jittered): a border loop, as a mask has."""
    s = trimesh.creation.icosphere(sub)
    V = np.asarray(s.vertices) * 0.08
    F = np.asarray(s.faces, np.int64)
    keep = V[F].mean(axis=1)[:, 2] > -0.02
    used = np.unique(F[keep])
    F = np.searchsorted(used, F[keep])
    V = V[used] + np.random.default_rng(seed).normal(scale=1e-4, size=(len(used), 3))
    return V, F


def _system(V, F, seed, n_ties):
    """outward_pull's matrix ``A`` (n, n), free vertices, right-hand sides and random ties (some held, some free)."""
    rng = np.random.default_rng(seed)
    n = len(V)
    g = mask_graph(F, n)
    w = rng.uniform(0, 1, n) * (rng.uniform(size=n) < 0.4)
    A = (sp.diags(w + 0.05) + 0.05 * (0.008 / 0.004) ** 4 * g.lap_tl).tocsr()
    held = np.zeros(n, bool)
    for loop in g.loops:
        held[np.asarray(loop)] = True
    held[rng.choice(n, 5, replace=False)] = True
    free = np.flatnonzero(~held)
    rhs = rng.normal(size=(len(free), 3)) * 1e-3
    ties = np.column_stack([rng.choice(n, n_ties), rng.choice(n, n_ties)])
    ties = ties[ties[:, 0] != ties[:, 1]]
    loop = np.asarray(g.loops[0])
    ties = np.vstack([ties, np.column_stack([loop[:3], loop[3:6]])])  # pairs of two held vertices tie nothing
    return A, free, rhs, ties, g


def _coupled(A, free, rhs, V, ties, weight):
    n = A.shape[0]
    A3 = (sp.kron(sp.identity(3), A) + weight * _tie_matrix(V, ties, n)).tocsr()
    free3 = np.concatenate([free + c * n for c in range(3)])
    return spd_solve(A3[free3][:, free3], rhs.T.ravel()).reshape(3, len(free)).T


@pytest.mark.parametrize("sub,seed,n_ties", [(2, 0, 10), (3, 1, 40), (3, 2, 150), (4, 3, 60)])
def test_tied_solve_is_the_coupled_systems_solution(sub, seed, n_ties):
    V, F = _mask(sub, seed)
    A, free, rhs, ties, g = _system(V, F, seed, n_ties)
    want = _coupled(A, free, rhs, V, ties, deform.TIE_WEIGHT)
    for order in (None, deform.graph_order(g)):
        got = tied_solve(A, rhs, free, V, ties, deform.TIE_WEIGHT, order=order)
        assert got.shape == want.shape
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    # the ties do couple: without them the answer differs (the test can fail)
    plain = spd_solve(A[free][:, free].tocsc(), rhs)
    assert np.abs(plain - want).max() > 1e-6 * np.abs(want).max()


def test_tied_solve_with_only_held_pairs_is_the_plain_solve():
    V, F = _mask(3, 4)
    A, free, rhs, _, g = _system(V, F, 4, 0)
    loop = np.asarray(g.loops[0])
    ties = np.column_stack([loop[:4], loop[4:8]])  # every pair on the held border
    got = tied_solve(A, rhs, free, V, ties, deform.TIE_WEIGHT, order=deform.graph_order(g))
    want = spd_solve(A[free][:, free].tocsc(), rhs)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_graph_order_is_a_permutation_computed_once_per_graph():
    V, F = _mask(3, 5)
    g = mask_graph(F, len(V))
    o = deform.graph_order(g)
    assert np.array_equal(np.sort(o), np.arange(len(V)))
    assert deform.graph_order(g) is o


def test_outward_pull_factorises_the_masks_system_once_not_the_coupled_one(monkeypatch):
    """The pull with ties: tied_solve's one factorisation of n_free unknowns, not spd_solve's of 3 n_free."""
    V, F = _mask(3, 6)
    n = len(V)
    rng = np.random.default_rng(6)
    S = -0.004 * np.ones(n)
    N = V / np.linalg.norm(V, axis=1, keepdims=True)
    C = V + 0.004 * N
    t = np.zeros(n)
    cps = V[rng.choice(n, 6, replace=False)]
    ties = np.column_stack([rng.choice(n, 30), rng.choice(n, 30)])
    ties = ties[ties[:, 0] != ties[:, 1]]
    kw = dict(tol=0.001, spread=0.008, max_pull=0.006, cp_radius=0.006, ties=ties)
    sizes = []
    import scipy.sparse.linalg as spla

    real = spla.splu

    def spy(M, *a, **k):
        sizes.append(M.shape[0])
        return real(M, *a, **k)

    monkeypatch.setattr(spla, "splu", spy)
    D = deform.outward_pull(V, F, S, C, N, t, 0.001, cps, **kw)
    monkeypatch.setattr(spla, "splu", real)
    assert np.abs(D).max() > 1e-4  # it pulled
    assert sizes and max(sizes) <= n  # no 3n system factorised
    # and the same pull as the coupled solve (the code before)
    monkeypatch.setattr(deform, "tied_solve", lambda A, rhs, free, P, ties, w, order=None: _coupled(A, free, rhs, P, ties, w))
    D0 = deform.outward_pull(V, F, S, C, N, t, 0.001, cps, **kw)
    np.testing.assert_allclose(D, D0, rtol=0, atol=1e-15)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_pair_sq_dist_is_the_row_sum_bit_for_bit(seed):
    rng = np.random.default_rng(seed)
    P = rng.normal(size=(500, 3)) * rng.uniform(0.01, 10)
    A = rng.normal(size=(80, 3))
    i, j = rng.integers(0, 500, 4000), rng.integers(0, 80, 4000)
    assert np.array_equal(deform._pair_sq_dist(P, A, i, j), np.sum((P[i] - A[j]) ** 2, axis=1))


@pytest.mark.parametrize("seed", [0, 1])
def test_band_pull_with_the_callers_seam_distances_is_the_same(seed):
    rng = np.random.default_rng(seed)
    V = rng.uniform(-0.1, 0.1, size=(3000, 3))
    N = rng.normal(size=(3000, 3))
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    seam = np.column_stack([0.05 * np.cos(np.linspace(0, 6, 12)), 0.05 * np.sin(np.linspace(0, 6, 12)), np.zeros(12)])
    region = rng.uniform(size=3000) < 0.6
    inside, depth = rng.uniform(-0.001, 0.003, 3000), rng.uniform(0, 0.004, 3000)
    want = band_looseness_pull(V, N, inside, region, seam, depth, radius=0.03, cp_fade=0.01)
    r = polyline_closest(V[region], seam)[0]
    got = band_looseness_pull(V, N, inside, region, seam, depth, radius=0.03, cp_fade=0.01, seam_distance=r)
    assert np.array_equal(got, want)
    assert np.abs(want).max() > 0
    with pytest.raises(ValueError):
        band_looseness_pull(V, N, inside, region, seam, depth, radius=0.03, seam_distance=r[:-1])


def test_fairing_order_is_a_permutation_of_the_masks_vertices_after_it_factorised():
    V, F = _mask(3, 7)
    n = len(V) + 2  # two vertices no face uses: last
    fa = deform.Fairing(np.vstack([V, np.zeros((2, 3))]), F, 0.004)
    assert fa.order(n) is None  # not factorised yet
    fa.apply(np.random.default_rng(7).normal(size=(n, 3)))
    o = fa.order(n)
    assert np.array_equal(np.sort(o), np.arange(n))
    assert list(o[-2:]) == [n - 2, n - 1]
    # as good an order for the tied solve: the same solution
    A, free, rhs, ties, g = _system(V, F, 7, 50)
    want = _coupled(A, free, rhs, V, ties, deform.TIE_WEIGHT)
    got = tied_solve(A, rhs, free, V, ties, deform.TIE_WEIGHT, order=fa.order(len(V)))
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_the_hull_warp_hands_the_fairings_order_to_the_tied_solve(monkeypatch):
    """pyramids_hull_warp with hull_smooth and ties: the tied solve gets the low-pass's order (no graph_order)."""
    import trimesh as tm

    m = tm.creation.icosahedron()
    B, bases = np.zeros(3), (np.asarray(m.vertices) * 0.1)[np.asarray(m.faces)]
    V, F = _mask(3, 8)
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    z = (V[:, 2] - V[:, 2].min()) / np.ptp(V[:, 2])
    V = u * (0.080 - (0.0005 + 0.0035 * z))[:, None]  # a band within the offset (clamped), the rest deeper (pulled)
    s = tm.creation.icosphere(5)
    hV, hF = np.asarray(s.vertices) * 0.080, np.asarray(s.faces, np.int64)
    t = np.zeros(len(V))
    rng = np.random.default_rng(8)
    ties = np.column_stack([rng.choice(len(V), 30), rng.choice(len(V), 30)])
    ties = ties[ties[:, 0] != ties[:, 1]]
    seen = []
    real = deform.tied_solve

    def spy(*a, order=None, **k):
        seen.append(order)
        return real(*a, order=order, **k)

    monkeypatch.setattr(deform, "tied_solve", spy)
    monkeypatch.setattr(deform, "graph_order", lambda g: (_ for _ in ()).throw(AssertionError("graph_order called")))
    kw = dict(offset=0.001, cp_falloff=0.0, tightness=t, outward=True, outward_ties=ties, hull_smooth=0.004)
    out = deform.pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    assert len(seen) == 1 and seen[0] is not None
    assert np.abs(out - V).max() > 1e-4
