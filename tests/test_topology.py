"""facelift.geometry.topology against plain definitions (loops over faces, scipy graphs, np.unique on rows)."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.sparse as sp
import trimesh
from scipy.sparse.csgraph import connected_components as cc

from facelift.errors import MeshError
from facelift.geometry import topology as tp


def sphere(level=2):
    s = trimesh.creation.icosphere(level)
    return np.asarray(s.vertices), np.asarray(s.faces, np.int64)


def punched(level=3, holes=(0, 40, 41, 200)):
    V, F = sphere(level)
    return V, F[~np.isin(F, holes).any(axis=1)]


def odd_meshes():
    """Meshes with every kind of defect (name, n_vertices, F)."""
    V, F = sphere(2)
    n = len(V)
    yield "sphere", n, F
    yield "flipped face", n, np.vstack([F[:1, ::-1], F[1:]])
    yield "repeated face", n, np.vstack([F, F[:1]])
    yield "punched", n, F[~np.isin(F, [0, 7]).any(axis=1)]
    G = F + n - 1
    G[F == 0] = 0
    yield "bow tie", 2 * n + 3, np.vstack([F, G])
    yield "fin", n + 1, np.vstack([F, [[F[0, 0], F[0, 1], n]]])
    yield "degenerate", n, np.vstack([F, [[0, 0, 1], [2, 2, 2]]])
    yield "two spheres", 2 * n, np.vstack([F, F + n])
    yield "empty", n, np.zeros((0, 3), np.int64)


ODD = list(odd_meshes())
IDS = [m[0] for m in ODD]


def plain_halfedges(F):
    return [(int(F[f, k]), int(F[f, (k + 1) % 3])) for k in range(3) for f in range(len(F))]


def plain_boundary_loops(F):
    """Boundary loops by a dict walk over the half-edges whose reverse is missing (first loop from the first such row)."""
    count: dict = {}
    for a, b in plain_halfedges(F):
        count[frozenset((a, b))] = count.get(frozenset((a, b)), 0) + 1
    be = [(a, b) for a, b in plain_halfedges(F) if count[frozenset((a, b))] == 1]
    nxt = dict(be)
    loops, seen = [], set()
    for s, _ in be:
        if s in seen:
            continue
        loop, v = [s], nxt[s]
        seen.add(s)
        while v != s:
            loop.append(v)
            seen.add(v)
            v = nxt[v]
        loops.append(loop)
    return loops


def plain_fans(F, n):
    """Number of fans per vertex: corners of a vertex joined when their faces share an edge at it (scipy graph)."""
    rows, cols = [], []
    by_edge: dict = {}
    for f in range(len(F)):
        for k in range(3):
            by_edge.setdefault(frozenset((int(F[f, k]), int(F[f, (k + 1) % 3]))), []).append(f)
    for e, fs in by_edge.items():
        for v in e:
            cs = [3 * f + list(F[f]).index(v) for f in fs]
            rows += cs[:-1]
            cols += cs[1:]
    A = sp.coo_matrix((np.ones(len(rows)), (rows, cols)), shape=(3 * len(F), 3 * len(F)))
    _, lab = cc(A, directed=False)
    fans = np.zeros(n, np.int64)
    for v, l in set(zip(F.ravel().tolist(), lab.tolist())):
        fans[v] += 1
    return fans


@pytest.mark.parametrize("name,n,F", ODD, ids=IDS)
def test_edges_and_counts_match_np_unique_on_rows(name, n, F):
    E, inv = tp.unique_edges(F)
    he = np.sort(tp.edges_of(F), axis=1)
    want, want_inv, want_cnt = np.unique(he.reshape(-1, 2), axis=0, return_inverse=True, return_counts=True)
    assert np.array_equal(E, want.reshape(-1, 2)) and np.array_equal(inv, want_inv.ravel())
    E2, cnt = tp.edge_face_counts(F)
    assert np.array_equal(E2, E) and np.array_equal(cnt, want_cnt)
    assert tp.is_edge_manifold(F) == bool(np.all(want_cnt <= 2))
    g = tp.edge_groups(F)
    assert np.array_equal(g.edges, E) and np.array_equal(g.halfedge_edge, inv)
    r1, r2 = g.pairs
    assert np.all(inv[r1] == inv[r2]) and len(r1) == int(np.sum(want_cnt - 1))


@pytest.mark.parametrize("name,n,F", ODD, ids=IDS)
def test_fans_match_a_plain_corner_graph(name, n, F):
    fans = tp.fans_per_vertex(F, n)
    if name != "degenerate":  # a corner of a face with a repeated vertex is ambiguous in the plain graph
        assert np.array_equal(fans, plain_fans(F, n))
    assert np.array_equal(tp.non_manifold_vertices(F, n), np.flatnonzero(fans > 1))
    if name == "bow tie":
        assert tp.non_manifold_vertices(F, n).tolist() == [0]
    lab = tp.corner_fans(F)
    # a label is the smallest corner of its fan, and a fan holds one vertex
    corner_vertex = F.T.ravel()
    assert np.all(lab <= np.arange(len(lab))) and np.all(corner_vertex[lab] == corner_vertex)


@pytest.mark.parametrize("name,n,F", ODD, ids=IDS)
def test_topology_facts_agree_with_the_single_helpers(name, n, F):
    t = tp.topology_facts(F, n)
    _, cnt = tp.edge_face_counts(F)
    assert t.n_edges == len(cnt) and np.array_equal(t.edge_counts, cnt)
    assert np.array_equal(t.boundary_halfedges, tp.boundary_edges(F))
    assert t.oriented == tp.is_consistently_oriented(F)
    assert np.array_equal(t.non_manifold_vertices, tp.non_manifold_vertices(F, n))
    used = np.unique(F)
    _, lab = tp.connected_components(F, n)
    assert t.components == len(np.unique(lab[used]))
    assert t.euler_characteristic == tp.euler_characteristic(F)


def test_orientation_and_repeated_halfedges():
    _, F = sphere(1)
    assert tp.is_consistently_oriented(F) and len(tp.repeated_halfedges(F)) == 0
    G = np.vstack([F[:1, ::-1], F[1:]])
    rep = tp.repeated_halfedges(G)
    assert not tp.is_consistently_oriented(G) and len(rep) == 3
    assert {tuple(e) for e in rep.tolist()} <= set(plain_halfedges(G))


def test_boundary_loops_match_a_plain_walk():
    _, F = punched()
    rng = np.random.default_rng(0)
    for G in (F, F[rng.permutation(len(F))], F[:, [1, 2, 0]], np.zeros((0, 3), np.int64)):
        got = tp.boundary_loops(G)
        want = plain_boundary_loops(G)
        assert [lp.tolist() for lp in got] == want
    assert len(tp.boundary_loops(F)) >= 3  # several holes: the loop order is compared too
    assert tp.count_boundary_loops(tp.boundary_edges(F)) == len(tp.boundary_loops(F))


def test_a_pinched_boundary_is_refused_by_name():
    _, F = punched()
    ring = np.flatnonzero(np.any(F == 100, axis=1))
    f0 = ring[0]
    f1 = next(f for f in ring[1:] if len(set(F[f]) & set(F[f0])) == 1)
    G = np.delete(F, [f0, f1], axis=0)
    assert tp.boundary_pinches(tp.boundary_edges(G)).tolist() == [100]
    with pytest.raises(MeshError, match="non-manifold boundary at vertex 100"):
        tp.boundary_loops(G)


def test_trace_cycles_names_the_vertex_where_a_walk_does_not_close():
    # 0 -> 1 -> 2 -> 0 closes; 5 -> 6 has no successor
    loops = tp.trace_cycles([0, 1, 2], [1, 2, 0], [1, 2, 0])
    assert [lp.tolist() for lp in loops] == [[0, 1, 2]]
    with pytest.raises(MeshError, match="at vertex 6"):
        tp.trace_cycles([5], [6], [-1])
    # 0 -> 1 -> 2 -> 1: runs into itself at vertex 1
    with pytest.raises(MeshError, match="at vertex 1"):
        tp.trace_cycles([0, 1, 2], [1, 2, 1], [1, 2, 1])
    assert tp.trace_boundary(np.zeros((0, 2), np.int64)) == []


def test_find_halfedges_and_faces_with_vertices():
    _, F = sphere(1)
    m = len(F)
    he = tp.edges_of(F)
    rows = tp.find_halfedges(F, he[[5, 17, 2 * m + 3]])
    assert rows.tolist() == [5, 17, 2 * m + 3]
    assert tp.find_halfedges(F, [[F[0, 1], F[0, 0]], [0, 0]])[1] == -1  # the twin exists, a loop does not
    twin = tp.find_halfedges(F, [[F[0, 1], F[0, 0]]])[0]
    assert twin >= 0 and tuple(he[twin]) == (F[0, 1], F[0, 0])
    assert np.array_equal(tp.faces_with_vertices(F, [0, 5], F.max() + 1), np.isin(F, [0, 5]).any(axis=1))
    assert tp.find_halfedges(np.zeros((0, 3), np.int64), [[0, 1]]).tolist() == [-1]


def test_face_adjacency_and_components():
    _, F = sphere(1)
    G = np.vstack([F, F + F.max() + 1])
    A = tp.face_adjacency(G)
    # adjacency = sharing an edge (two vertices)
    want = np.zeros((len(G), len(G)), bool)
    for i in range(len(G)):
        for j in range(i + 1, len(G)):
            want[i, j] = len(set(G[i]) & set(G[j])) == 2
    got = (A + A.T).toarray() > 0
    assert np.array_equal(np.triu(got, 1), want)
    n, lab = tp.face_components(G)
    assert n == 2 and len(np.unique(lab[: len(F)])) == 1 and lab[0] != lab[-1]
    n, lab = tp.connected_components(G, G.max() + 3)  # two unused vertices are their own components
    assert n == 4


def test_union_labels_and_stable_argsort():
    lab = tp.union_labels(6, [1, 4, 2], [3, 5, 3])
    assert lab.tolist() == [0, 1, 1, 1, 4, 4]
    k = np.random.default_rng(1).integers(0, 50, 1000)
    assert np.array_equal(tp.stable_argsort(k), np.argsort(k, kind="stable"))


def test_keys_and_key_base():
    E = np.array([[3, 1], [1, 3], [2, 0]])
    assert tp.edge_keys(E, 10).tolist() == [13, 13, 2]
    assert tp.halfedge_keys(E, 10).tolist() == [31, 13, 20]
    assert tp.key_base(E) == 4 and tp.key_base(np.zeros((0, 3))) == 1 and tp.key_base(E, [[9, 0]]) == 10
