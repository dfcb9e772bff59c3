"""facelift.surgery.neighbours.radius_pairs: a k-d tree's ball query's pairs, in its order (issue 12)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from scipy.spatial import cKDTree

from facelift.surgery import deform
from facelift.surgery import neighbours as nbm


def _tree_pairs(P, A, r):
    near = cKDTree(A).query_ball_point(P, r)
    cnt = np.array([len(x) for x in near], np.int64)
    return np.repeat(np.arange(len(P)), cnt), np.fromiter(itertools.chain.from_iterable(near), np.int64, int(cnt.sum()))


@pytest.mark.parametrize("seed", range(6))
def test_radius_pairs_are_the_trees_in_its_order(seed):
    rng = np.random.default_rng(seed)
    P, A = rng.random((300, 3)) * 0.2, rng.random((500, 3)) * 0.2
    if seed % 2:  # a lattice: many pairs exactly at the radius, repeated points
        P, A = np.round(P * 100) / 100, np.round(A * 100) / 100
    P[:20] += 0.3  # some queries outside the searched points' box
    for r in (0.005, 0.01, 0.02, 0.05):
        i, j = nbm.radius_pairs(P, A, r)
        ti, tj = _tree_pairs(P, A, r)
        assert np.array_equal(i, ti) and np.array_equal(j, tj)
        assert len(i) > 0


def test_radius_pairs_edge_cases(monkeypatch):
    A = np.array([[0.0, 0, 0], [1, 0, 0], [0, 1, 0]])
    i, j = nbm.radius_pairs(np.zeros((0, 3)), A, 1.0)
    assert len(i) == len(j) == 0
    i, j = nbm.radius_pairs(A, np.zeros((0, 3)), 1.0)
    assert len(i) == len(j) == 0
    i, j = nbm.radius_pairs(A, A, 0.0)  # radius 0: each point finds itself (the tree's fallback)
    assert i.tolist() == [0, 1, 2] and j.tolist() == [0, 1, 2]
    i, j = nbm.radius_pairs(A[:1], A, 1.0)  # exactly at the radius counts (<=)
    assert j.tolist() == [0, 1, 2]
    monkeypatch.setattr(nbm, "MAX_CELLS", 1)  # too fine a grid: the tree answers, the same pairs
    P = np.random.default_rng(1).random((50, 3))
    assert all(np.array_equal(a, b) for a, b in zip(nbm.radius_pairs(P, P, 0.3), _tree_pairs(P, P, 0.3)))


def _smooth_normals_before(V, F, Q, radius):
    """deform.smooth_normals as it was (every face, the tree's lists, a COO matrix): the answer to keep."""
    import scipy.sparse as sp

    An = 0.5 * np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    a = np.linalg.norm(An, axis=1)
    near = cKDTree(V[F].mean(axis=1)).query_ball_point(Q, radius)
    rows = np.repeat(np.arange(len(Q)), [len(x) for x in near])
    cols = np.concatenate([np.asarray(x, dtype=np.int64) for x in near])
    W = sp.csr_matrix((np.ones(len(rows)), (rows, cols)), shape=(len(Q), len(F)))
    S, tot = W @ An, W @ a
    m = np.linalg.norm(S, axis=1)
    return S / np.maximum(m, 1e-300)[:, None], np.where(tot > 0, m / np.maximum(tot, 1e-300), 0.0)


def test_smooth_normals_and_local_looseness_as_with_the_tree(monkeypatch):
    """The two users of radius_pairs give the k-d tree's answer bit for bit (the same pairs, summed in its order)."""
    rng = np.random.default_rng(3)
    th, ph = rng.random(4000) * np.pi, rng.random(4000) * 2 * np.pi
    V = 0.1 * np.stack([np.sin(th) * np.cos(ph), np.sin(th) * np.sin(ph), np.cos(th)], axis=1)
    F = rng.integers(0, len(V), (6000, 3))
    F = F[(F[:, 0] != F[:, 1]) & (F[:, 1] != F[:, 2]) & (F[:, 0] != F[:, 2])]
    Q, anchors = V[:800] * 1.01, V[1000:1400]
    depth = rng.random(len(anchors)) * 0.003
    got_n = deform.smooth_normals(V, F, Q, radius=0.015)
    got_l = deform.local_looseness(Q, anchors, depth, width=0.02, prior=0.001)
    before = _smooth_normals_before(V, F, Q, 0.015)
    assert np.array_equal(got_n[0], before[0]) and np.array_equal(got_n[1], before[1])
    monkeypatch.setattr(nbm, "radius_pairs", _tree_pairs)
    want_n = deform.smooth_normals(V, F, Q, radius=0.015)
    want_l = deform.local_looseness(Q, anchors, depth, width=0.02, prior=0.001)
    assert np.array_equal(got_n[0], want_n[0]) and np.array_equal(got_n[1], want_n[1])
    assert np.array_equal(got_l, want_l)
    assert np.mean(got_n[1] > 0) > 0.5  # (the points have faces within reach)


def _grid_mesh(n=24):
    x, y = np.meshgrid(np.linspace(0, 0.1, n), np.linspace(0, 0.1, n))
    V = np.stack([x.ravel(), y.ravel(), 0.01 * np.sin(40 * x.ravel())], axis=1)
    k = np.arange(n * n).reshape(n, n)
    a, b, c, d = k[:-1, :-1].ravel(), k[:-1, 1:].ravel(), k[1:, :-1].ravel(), k[1:, 1:].ravel()
    return V, np.concatenate([np.stack([a, b, d], 1), np.stack([a, d, c], 1)])


def test_fairing_is_smooth_field_bit_for_bit():
    """One factorisation for several fields (pyramids_hull_warp's clamp and pull): spsolve's answer, bit for bit."""
    import igl
    from scipy.sparse.linalg import spsolve

    V, F = _grid_mesh()
    rng = np.random.default_rng(0)
    fa = deform.Fairing(V, F, 0.004)
    for _ in range(3):
        X = rng.normal(size=(len(V), 3)) * 1e-3
        M = igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)
        want = np.asarray(spsolve((M - 0.004 ** 2 * igl.cotmatrix(V, F)).tocsc(), M @ X))  # the formula, unfactored
        assert np.array_equal(fa.apply(X), want)
        assert np.array_equal(deform.smooth_field(V, F, X, 0.004, fairing=fa), want)
        assert np.array_equal(deform.smooth_field(V, F, X, 0.004), want)
        assert np.std(want) < np.std(X)  # (a low-pass)
    assert np.array_equal(fa.apply(np.zeros((len(V), 3))), np.zeros((len(V), 3)))
    assert fa._lu is not None  # factorised once, kept


@pytest.mark.parametrize("argv0, orig, want", [
    ("/venv/bin/facelift", ["/venv/bin/python", "/venv/bin/facelift", "run", "c.json"], True),  # the script
    ("C:/venv/Scripts/facelift.exe", ["python", "facelift.exe"], True),
    ("-m", ["python", "-m", "facelift", "run", "c.json", "-o", "out"], True),
    ("-m", ["python", "-X", "importtime", "-m", "facelift.cli"], False),  # (an option's value stops the scan)
    ("-m", ["python", "-mfacelift", "run"], True),
    ("-m", ["python", "-m", "pytest", "tests"], False),
    ("-m", ["python", "-m", "faceliftx"], False),
    ("-c", ["python", "-c", "import facelift"], False),
    ("/home/me/script.py", ["python", "/home/me/script.py"], False),
    ("", [], False),
])
def test_command_process(argv0, orig, want):
    import facelift

    assert facelift._command_process(argv0, orig) is want


def test_the_command_runs_blas_on_one_thread_and_a_library_user_keeps_it():
    """In the command's process OpenBLAS starts no worker thread (numpy's and scipy's); imported, facelift changes
    nothing; a variable set by the user wins."""
    import os
    import subprocess
    import sys

    probe = ("import sys, os; sys.orig_argv = {argv!r}\n"
             "import facelift, numpy, scipy.linalg\n"
             "print(os.environ.get('OPENBLAS_NUM_THREADS'), len(os.listdir('/proc/self/task')))")
    env = {k: v for k, v in os.environ.items() if k != "OPENBLAS_NUM_THREADS"}

    def run(argv, **extra):
        out = subprocess.run([sys.executable, "-c", probe.format(argv=argv)], env={**env, **extra},
                             capture_output=True, text=True, check=True).stdout.split()
        return out[0], int(out[1])

    cmd, lib = run(["python", "-m", "facelift", "run"]), run(["python", "-c", "x"])
    assert cmd[0] == "1" and lib[0] == "None"
    if os.path.isdir("/proc/self/task") and (os.cpu_count() or 1) > 1:
        assert cmd[1] < lib[1]  # the BLAS worker threads are not started
    assert run(["python", "-m", "facelift", "run"], OPENBLAS_NUM_THREADS="2")[0] == "2"


@pytest.mark.parametrize("tree", [False, True])
def test_radius_sums_are_the_sparse_product(monkeypatch, tree):
    """radius_sums == W @ X bit for bit (W: the CSR matrix of ones of the ball query's pairs), grid or tree."""
    import scipy.sparse as sp

    if tree:
        monkeypatch.setattr(nbm, "MAX_CELLS", 1)
    rng = np.random.default_rng(5)
    P, A = rng.random((400, 3)) * 0.1, rng.random((900, 3)) * 0.1
    X = rng.normal(size=(900, 4))
    i, j = _tree_pairs(P, A, 0.02)
    indptr = np.concatenate([[0], np.cumsum(np.bincount(i, minlength=len(P)))])
    want = sp.csr_matrix((np.ones(len(j)), j, indptr), shape=(len(P), len(A))) @ X
    got = nbm.radius_sums(P, A, X, 0.02)
    assert got.shape == want.shape and np.array_equal(got, want)
    assert np.array_equal(nbm.radius_sums(P, A, X[:, 0], 0.02), want[:, 0])  # a vector: W @ x
    assert np.count_nonzero(np.bincount(i, minlength=len(P))) > 300
