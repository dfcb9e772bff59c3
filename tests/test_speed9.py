"""Issue 12, session 12: `facelift run`'s work done once (the same results as doing it again)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest


def _counting(monkeypatch):
    from facelift.surgery import pipeline

    calls = []
    real = pipeline.triangulate_case

    def counted(case, **kw):
        calls.append(case)
        return real(case, **kw)

    monkeypatch.setattr(pipeline, "triangulate_case", counted)
    return calls


def test_run_uses_check_cases_triangulation_and_gives_the_same_result(mini_case, monkeypatch):
    from facelift.api import check_case
    from facelift.surgery import pipeline

    case, tri = check_case(mini_case)
    calls = _counting(monkeypatch)
    again = pipeline.run(case)
    assert len(calls) == 1  # triangulated here
    given = pipeline.run(case, triangulation=tri)
    assert len(calls) == 1  # not again: check_case's was used
    assert np.array_equal(given.mesh.V, again.mesh.V) and np.array_equal(given.mesh.F, again.mesh.F)
    assert np.array_equal(given.cp_xyz, again.cp_xyz)
    assert given.report["triangulation"] == again.report["triangulation"]
    assert given.report["checks"]["valid"] == again.report["checks"]["valid"]


def test_run_triangulates_again_when_the_case_is_not_the_one_triangulated(mini_case, monkeypatch):
    from facelift.api import check_case
    from facelift.surgery import pipeline

    case, tri = check_case(mini_case)
    calls = _counting(monkeypatch)
    pipeline.run(mini_case, triangulation=tri)  # a path: loaded here, another case object
    assert len(calls) == 1
    # another case's triangulation (other CPs to place) is refused, not used
    T = case.template
    fewer = dataclasses.replace(tri, names=tuple(tri.names[1:]))
    with pytest.raises(ValueError, match="not this case's"):
        pipeline._triangulate(case, fewer)
    assert pipeline._triangulate(case, tri)[0] is tri
    assert len(T.cp_names) >= len(tri.names)


def test_spd_solve_is_spsolves_solution_for_coupled_and_plain_systems():
    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    from facelift.geometry.topology import uniform_laplacian
    from facelift.surgery.deform import spd_solve

    # outward_pull's shape of system: screening + a squared Laplacian, three coordinates coupled by ties
    import trimesh

    s = trimesh.creation.icosphere(3)
    F = np.asarray(s.faces, np.int64)
    n = len(s.vertices)
    L = uniform_laplacian(F, n)
    rng = np.random.default_rng(3)
    A = (sp.diags(rng.uniform(0, 1, n) + 0.05) + 40.0 * (L.T @ L)).tocsr()
    pairs = rng.choice(n, (30, 2), replace=False)
    Ti = sp.lil_matrix((3 * n, 3 * n))
    for i, j in pairs:  # sum ((D_i - D_j) . u)^2: a PSD coupling of the coordinates
        u = rng.normal(size=3)
        u /= np.linalg.norm(u)
        idx = np.concatenate([i + n * np.arange(3), j + n * np.arange(3)])
        g = np.concatenate([u, -u])
        Ti[np.ix_(idx, idx)] += np.outer(g, g)
    A3 = (sp.kron(sp.identity(3), A) + 2.0 * Ti.tocsr()).tocsr()
    b3 = rng.normal(size=3 * n)
    want = spsolve(A3.tocsc(), b3)
    got = spd_solve(A3, b3)
    assert got.shape == want.shape
    assert np.allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())
    B = rng.normal(size=(n, 3))  # three right-hand sides, one factorisation
    want = spsolve(A.tocsc(), B)
    got = spd_solve(A, B)
    assert got.shape == (n, 3) and np.allclose(got, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_spd_solve_falls_back_to_spsolve_where_superlu_cannot_factorise():
    import warnings

    import scipy.sparse as sp
    from scipy.sparse.linalg import spsolve

    from facelift.surgery.deform import spd_solve

    b = np.array([2.0, 3.0])
    # a zero diagonal (not SPD) that SuperLU's symmetric mode still solves
    M = sp.csc_matrix(np.array([[0.0, 1.0], [1.0, 0.0]]))
    assert np.allclose(spd_solve(M, b), [3.0, 2.0])
    # singular: splu raises, spsolve (the code before) warns and answers NaN; spd_solve answers as spsolve did
    S = sp.csc_matrix(np.array([[1.0, 1.0], [1.0, 1.0]]))
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        want, got = spsolve(S, b), spd_solve(S, b)
    assert np.isnan(want).all() and np.isnan(got).all()
    assert spd_solve(sp.csc_matrix((0, 0)), np.zeros((0, 3))).shape == (0, 3)
