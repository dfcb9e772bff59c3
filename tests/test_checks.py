"""Tests for facelift.geometry.intersections (the self-intersection finder) and facelift.geometry.quality (the mesh report).

More finder tests, against libigl's exact finder, are in test_intersections.py.
"""

from __future__ import annotations

import json

import igl
import numpy as np
import pytest
import trimesh

import facelift.geometry.intersections as intersections
from facelift.geometry import topology
from facelift.geometry.intersections import self_intersections
from facelift.geometry.quality import mesh_checks, triangle_quality


def two(P, Q):
    V = np.vstack([P, Q]).astype(float)
    return V, np.array([[0, 1, 2], [3, 4, 5]])


def test_two_crossing_triangles_give_one_pair():
    V, F = two([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0.2, 0.2, -1], [0.2, 0.2, 1], [2, 2, 0]])
    assert self_intersections(V, F).tolist() == [[0, 1]]


def test_separate_triangles_give_none():
    V, F = two([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[0, 0, 1], [1, 0, 1], [0, 1, 1]])
    assert len(self_intersections(V, F)) == 0


def test_coplanar_overlap_and_touching():
    # coplanar, overlapping
    V, F = two([[0, 0, 0], [2, 0, 0], [0, 2, 0]], [[0.5, 0.5, 0], [3, 0.5, 0], [0.5, 3, 0]])
    assert len(self_intersections(V, F)) == 1
    # coplanar, apart
    V, F = two([[0, 0, 0], [1, 0, 0], [0, 1, 0]], [[2, 2, 0], [3, 2, 0], [2, 3, 0]])
    assert len(self_intersections(V, F)) == 0
    # a vertex of one touching the inside of the other (not shared): counts
    V, F = two([[0, 0, 0], [2, 0, 0], [0, 2, 0]], [[0.5, 0.5, 0], [0.5, 0.5, 1], [1.5, 0.5, 1]])
    assert len(self_intersections(V, F)) == 1


def test_icosphere_has_none_and_a_pushed_vertex_has_some():
    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    assert len(self_intersections(V, F)) == 0
    V2 = V.copy()
    V2[0] *= -1.1  # through the opposite side
    assert len(self_intersections(V2, F)) > 0
    # only the faces around vertex 0 and the faces they pierce are involved
    pairs = self_intersections(V2, F)
    ring = np.flatnonzero(np.any(F == 0, axis=1))
    assert np.all(np.isin(pairs, ring).any(axis=1))


def test_shared_vertex_rules():
    # a flat fan around vertex 0: neighbours share a vertex or an edge, nothing crosses
    a = np.linspace(0, 2 * np.pi, 7)[:-1]
    V = np.vstack([[0, 0, 0], np.c_[np.cos(a), np.sin(a), np.zeros(6)]])
    F = np.array([[0, 1 + k, 1 + (k + 1) % 6] for k in range(6)])
    assert len(self_intersections(V, F)) == 0
    # two triangles sharing vertex 0, one passing through the other
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [0.5, 0.5, -1], [0.5, 0.5, 1.0]])
    F = np.array([[0, 1, 2], [0, 3, 4]])
    assert len(self_intersections(V, F)) == 1
    # sharing vertex 0, crossing the plane only away from the other triangle
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [-1, -1, -1], [-1, -1, 1.0]])
    assert len(self_intersections(V, F)) == 0
    # coplanar wedges at a shared vertex that overlap
    V = np.array([[0, 0, 0], [2, 0, 0], [0, 2, 0], [2, 1, 0], [1, 2, 0.0]])
    assert len(self_intersections(V, F)) == 1


def test_shared_edge_rules():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, 1, 0], [0.5, -1, 0.2], [0.5, 0.8, 0.0]])
    # proper neighbours (opposite sides of the edge)
    assert len(self_intersections(V, np.array([[0, 1, 2], [1, 0, 3]]))) == 0
    # folded flat onto each other
    assert len(self_intersections(V, np.array([[0, 1, 2], [1, 0, 4]]))) == 1
    # the same face twice
    assert len(self_intersections(V, np.array([[0, 1, 2], [2, 0, 1]]))) == 1


def test_agrees_with_libigl_pairwise_test():
    rng = np.random.default_rng(7)
    mismatches = 0
    hits = 0
    for _ in range(400):
        P = rng.normal(size=(3, 3))
        Q = rng.normal(size=(3, 3)) + rng.normal(size=3) * 0.5
        V, F = two(P, Q)
        mine = len(self_intersections(V, F)) > 0
        ref = igl.tri_tri_intersection_test_3d(P[[0]], P[[1]], P[[2]], Q[[0]], Q[[1]], Q[[2]])[0]
        hits += ref
        mismatches += mine != ref
    assert hits > 40
    assert mismatches == 0


def test_faces_subset_and_max_pairs():
    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices).copy(), np.asarray(s.faces)
    V[0] *= -1.1
    allp = self_intersections(V, F)
    ring = np.any(F == 0, axis=1)
    sub = self_intersections(V, F, faces=ring)
    assert len(sub) == len(allp)  # every pair involves the ring
    far = np.flatnonzero(~np.isin(np.arange(len(F)), np.unique(allp)))[:50]
    assert len(self_intersections(V, F, faces=far)) == 0
    assert len(self_intersections(V, F, max_pairs=2)) == 2


def test_no_false_positive_on_a_large_mesh():
    """(Its speed is measured in benchmarks/bench_kernels.py.)"""
    s = trimesh.creation.icosphere(6)  # 81920 faces
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    assert len(self_intersections(V, F)) == 0


def test_triangle_quality_known_values():
    V = np.array([[0, 0, 0], [1, 0, 0], [0.5, np.sqrt(3) / 2, 0], [0, 1, 0]])
    q = triangle_quality(V, np.array([[0, 1, 2], [0, 1, 3]]))
    assert q["q"][0] == pytest.approx(1.0)
    assert q["aspect"][0] == pytest.approx(1.0)
    assert np.degrees(q["min_angle"][0]) == pytest.approx(60.0)
    assert np.degrees(q["min_angle"][1]) == pytest.approx(45.0)
    assert np.degrees(q["max_angle"][1]) == pytest.approx(90.0)


def test_mesh_checks_sphere_cylinder_torus():
    s = trimesh.creation.icosphere(3)
    c = mesh_checks(s.vertices, s.faces)
    json.dumps(c)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert c["euler_characteristic"] == 2 and c["genus"] == 0 and c["components"] == 1
    assert c["self_intersections"] == 0 and c["degenerate_faces_area"] == 0 and c["degenerate_faces_angle"] == 0
    assert c["min_angle_deg"] > 40
    cyl = trimesh.creation.cylinder(radius=1, height=2, sections=24)
    F = np.asarray(cyl.faces)
    # open cylinder: drop the cap faces (those with a vertex on the axis)
    ax = np.flatnonzero(np.linalg.norm(np.asarray(cyl.vertices)[:, :2], axis=1) < 1e-9)
    F = F[~np.isin(F, ax).any(axis=1)]
    c = mesh_checks(cyl.vertices, F)
    assert not c["closed"] and c["boundary_loops"] == 2 and c["euler_characteristic"] == 0 and c["genus"] is None
    tor = trimesh.creation.torus(major_radius=1.0, minor_radius=0.3)
    c = mesh_checks(tor.vertices, tor.faces)
    assert c["closed"] and c["genus"] == 1 and c["euler_characteristic"] == 0
    assert mesh_checks(s.vertices, s.faces, self_intersections=False)["self_intersections"] is None
    # a flipped face breaks orientation
    F = np.asarray(s.faces).copy()
    F[0] = F[0, ::-1]
    assert not mesh_checks(s.vertices, F)["oriented"]


# --------------------------------------------------------------------------
# the fast paths agree with the plain definitions


def _reference_report(V, F):
    """The topology numbers of mesh_checks, each from its facelift.geometry.topology helper."""
    _, cnt = topology.edge_face_counts(F)
    used = np.unique(F)
    _, lab = topology.connected_components(F, len(V))
    return {
        "n_vertices": len(used), "boundary_edges": len(topology.boundary_edges(F)),
        "edge_manifold": bool(np.all(cnt <= 2)), "non_manifold_edges": int(np.sum(cnt > 2)),
        "non_manifold_vertices": len(topology.non_manifold_vertices(F, len(V))),
        "oriented": bool(topology.is_consistently_oriented(F)), "euler_characteristic": topology.euler_characteristic(F),
        "components": len(np.unique(lab[used])),
    }


def _odd_meshes():
    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    yield "sphere", V, F
    yield "flipped face", V, np.vstack([F[:1, ::-1], F[1:]])
    yield "repeated face", V, np.vstack([F, F[:1]])
    yield "repeated face, opposite", V, np.vstack([F, F[:1, ::-1]])
    yield "punched", V, F[~np.isin(F, [0, 7]).any(axis=1)]
    # two spheres, one sharing vertex 0 of the other (a bow-tie vertex), plus unused vertices
    V2 = np.vstack([V, V[1:] + [3.0, 0, 0], np.zeros((4, 3))])
    G = F + len(V) - 1
    G[F == 0] = 0
    yield "bow tie", V2, np.vstack([F, G])
    # a fin: a third face on an edge
    a, b = F[0, 0], F[0, 1]
    yield "fin", np.vstack([V, [[2.0, 2.0, 2.0]]]), np.vstack([F, [[a, b, len(V)]]])
    # degenerate faces with a repeated vertex
    yield "degenerate", V, np.vstack([F, [[0, 0, 1], [2, 2, 2]]])
    yield "two spheres", np.vstack([V, V + [3.0, 0, 0]]), np.vstack([F, F + len(V)])


@pytest.mark.parametrize("name,V,F", list(_odd_meshes()), ids=lambda x: x if isinstance(x, str) else "")
def test_mesh_checks_topology_matches_the_mesh_helpers(name, V, F):
    c = mesh_checks(V, F, self_intersections=False)
    ref = _reference_report(np.asarray(V, float), np.asarray(F, np.int64))
    got = {k: c[k] for k in ref}
    got["non_manifold_vertices"] = c["non_manifold_vertices"]
    assert got == ref, name


def test_stable_argsort_matches_numpy():
    _stable_argsort = topology.stable_argsort
    rng = np.random.default_rng(3)
    for hi in (5, 1000, 2**40):
        k = rng.integers(0, hi, 5000)
        assert np.array_equal(_stable_argsort(k), np.argsort(k, kind="stable"))
    k = rng.integers(0, 2**60, 100)  # packed keys would overflow: the fallback
    assert np.array_equal(_stable_argsort(k), np.argsort(k, kind="stable"))
    assert len(_stable_argsort(np.zeros(0, np.int64))) == 0


def _crumpled(seed, level=2, noise=0.2):
    s = trimesh.creation.icosphere(level)
    rng = np.random.default_rng(seed)
    V = np.asarray(s.vertices) + rng.normal(scale=noise, size=s.vertices.shape)
    return V, np.asarray(s.faces)


def test_self_intersections_against_all_pairs():
    """The grid finds exactly the pairs that the narrowphase accepts among all pairs."""
    _pair_intersects = intersections._pair_intersects
    V, F = _crumpled(1)
    eps = 1e-9 * float(np.linalg.norm(V.max(0) - V.min(0)))
    got = self_intersections(V, F)
    ii, jj = np.triu_indices(len(F), 1)
    ref = [(i, j) for i, j in zip(ii.tolist(), jj.tolist()) if _pair_intersects(V, F, i, j, eps)]
    assert len(ref) > 20
    assert got.tolist() == [list(p) for p in ref]


@pytest.mark.parametrize("seed", [2, 3])
def test_local_and_threaded_self_intersections_agree_with_the_full_test(seed, monkeypatch):
    ch = intersections
    V, F = _crumpled(seed, level=3)
    full = self_intersections(V, F)
    assert len(full) > 20
    rng = np.random.default_rng(seed)
    for frac in (0.01, 0.2, 0.9):
        sub = rng.random(len(F)) < frac
        want = full[sub[full].any(axis=1)]
        assert np.array_equal(self_intersections(V, F, faces=sub), want)
        assert np.array_equal(self_intersections(V, F, faces=np.flatnonzero(sub)), want)
    monkeypatch.setattr(ch, "_THREADED_FACES", 10)
    monkeypatch.setattr(ch, "_N_THREADS", 2)
    assert np.array_equal(self_intersections(V, F), full)
    monkeypatch.setattr(ch, "_N_THREADS", 1)
    assert np.array_equal(self_intersections(V, F), full)
    first = self_intersections(V, F, max_pairs=5)
    assert len(first) == 5 and set(map(tuple, first.tolist())) <= set(map(tuple, full.tolist()))
