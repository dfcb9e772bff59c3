"""The placement's set-up done once (issue 12): the closest-point tree kept per mesh, the signed distances on the
faces near the points, the mask's graph kept per faces; each the same answer as computed afresh."""

from __future__ import annotations

from pathlib import Path

import igl
import numpy as np
import pytest

from facelift.geometry import distance
from facelift.geometry.topology import boundary_loops, uniform_laplacian, unique_edges
from facelift.io.meshes import read_mesh
from facelift.surgery import cut as cut_mod
from facelift.surgery import deform
from facelift.surgery import triangulate as tri_mod

DEMO = Path(__file__).resolve().parents[1] / "examples" / "demo" / "case.json"


@pytest.fixture(scope="module")
def hull():
    """The demo's visual hull (raw voxel steps: many closest points on shared edges and vertices)."""
    m = read_mesh(str(DEMO.parent / "body.ply"))
    return np.array(m.V, dtype=np.float64), np.array(m.F, dtype=np.int64)


@pytest.fixture(scope="module")
def head(hull):
    V, F = hull
    top = V[:, 1] > np.percentile(V[:, 1], 85)
    return V, np.ascontiguousarray(F[top[F].all(axis=1)])


def _queries(V, F, k, seed=0, spread=0.01):
    rng = np.random.default_rng(seed)
    f = rng.integers(0, len(F), k)
    # on vertices, on edges (ties between faces), at centroids, and off the surface both ways
    return np.vstack([V[F[f[: k // 4], 0]], 0.5 * (V[F[f[: k // 4], 0]] + V[F[f[: k // 4], 1]]),
                      V[F[f[: k // 4]]].mean(axis=1), V[F[f[k // 4:], 0]] + rng.normal(0, spread, (k - k // 4, 3))])


def test_mesh_distance_closest_is_igls_point_mesh_squared_distance_bit_for_bit(head):
    V, F = head
    Q = _queries(V, F, 2000)
    want = igl.point_mesh_squared_distance(Q, V, F)
    md = distance.MeshDistance(V, F)
    for _ in range(2):  # the tree asked twice: the same answers
        got = md.closest(Q)
        for a, b in zip(want, got):
            assert np.array_equal(np.asarray(a), np.asarray(b))


def test_mesh_distance_memo_keeps_a_tree_per_bytes_and_never_a_stale_one(head):
    V, F = head
    distance._MEMO.clear()
    a = distance.mesh_distance(V, F)
    assert distance.mesh_distance(V.copy(), F.copy()) is a  # the same bytes: the same tree
    assert V.flags.writeable and F.flags.writeable  # the caller's arrays are not frozen
    V2 = V.copy()
    v = F[0, 0]
    V2[v] += np.array([0.0, 0.0, 0.05])  # one vertex moved 5 cm: another mesh
    b = distance.mesh_distance(V2, F)
    assert b is not a
    q = V2[v][None] + 1e-4
    assert np.array_equal(b.closest(q)[0], igl.point_mesh_squared_distance(q, V2, F)[0])
    assert not np.array_equal(b.closest(q)[0], a.closest(q)[0])  # the old tree would have answered otherwise
    for i in range(distance.MEMO_SIZE + 2):  # the memo holds a few meshes only
        V3 = V.copy()
        V3[v] += 0.001 * (i + 1)
        distance.mesh_distance(V3, F)
    assert len(distance._MEMO) == distance.MEMO_SIZE


def test_closest_points_with_reuse_is_the_same_as_without(head):
    V, F = head
    mask = np.zeros(len(F), bool)
    mask[::2] = True
    Q = _queries(V, F, 300, seed=3)
    want = cut_mod.closest_points(Q, V, F, face_mask=mask)
    for _ in range(2):
        got = cut_mod.closest_points(Q, V, F, face_mask=mask, reuse=True)
        for a, b in zip(want, got):
            assert np.array_equal(a, b)


@pytest.mark.parametrize("spread", [0.002, 0.02, 0.2])
def test_near_faces_hold_every_closest_point(hull, spread):
    V, F = hull
    Q = _queries(V, F, 400, seed=5, spread=spread)
    near = distance.near_faces(V, F, Q)
    full = igl.point_mesh_squared_distance(Q, V, F)
    sub = igl.point_mesh_squared_distance(Q, V, F[near])
    assert np.array_equal(full[0], sub[0])  # the same minimum distances
    assert near[full[1]].all()  # every face libigl found on the whole mesh is kept
    # the found faces' vertices keep all their faces (their pseudonormals are summed over the same faces)
    mark = np.zeros(len(V), bool)
    mark[F[full[1]]] = True
    assert near[mark[F].any(axis=1)].all()


def test_signed_distance_on_the_near_faces_is_igls(hull):
    V, F = hull
    Q = _queries(V, F, 700, seed=7, spread=0.01)
    S0, I0, C0, N0 = igl.signed_distance(Q, V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    S, I, C, N = distance.signed_distance(Q, V, F)
    assert np.array_equal(S, S0)  # distances and signs bit for bit
    same = I == I0  # where libigl's tree picked the same face of two equally near ones: everything bit for bit
    assert same.mean() > 0.5
    assert np.array_equal(C[same], C0[same]) and np.array_equal(N[same], N0[same])
    assert np.abs(C - C0).max() < 1e-15  # elsewhere the other face's closest point: the same to the last bits


def test_hull_query_uses_fewer_faces_and_gives_the_hulls_answers(hull, head, monkeypatch):
    from types import SimpleNamespace

    V, F = hull
    body = SimpleNamespace(V=V, F=F)
    _, Fh = head
    A, B = _queries(V, Fh, 100, seed=9), _queries(V, Fh, 60, seed=10)  # near the head, as the CPs' queries are
    seen = []
    real = igl.signed_distance

    def spy(P, V_, F_, **k):
        seen.append(len(F_))
        return real(P, V_, F_, **k)

    monkeypatch.setattr(igl, "signed_distance", spy)
    got = tri_mod._hull_query(body, A, B)
    assert seen and seen[0] < 0.5 * len(F)
    S0, _, _, _ = real(np.vstack([A, B]), V, F, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    assert np.array_equal(np.concatenate([got[0][0], got[1][0]]), S0)


def _grid(k):
    """A k x k vertex grid's triangles: an open patch with one border loop, like the mask."""
    i, j = np.meshgrid(np.arange(k - 1), np.arange(k - 1), indexing="ij")
    a = (i * k + j).ravel()
    return np.vstack([np.column_stack([a, a + 1, a + k]), np.column_stack([a + 1, a + k + 1, a + k])])


def test_mask_graph_is_the_graph_computed_each_time_and_new_faces_get_a_new_one():
    Fl = _grid(30)
    n = int(Fl.max()) + 1
    deform._GRAPHS.clear()
    g = deform.mask_graph(Fl, n)
    assert deform.mask_graph(Fl.copy(), n) is g
    lap = uniform_laplacian(Fl, n)
    for a, b in ((g.lap, lap), (g.lap_tl, lap.T @ lap)):
        assert a.format == b.format
        for x, y in ((a.data, b.data), (a.indices, b.indices), (a.indptr, b.indptr)):
            assert np.array_equal(x, y)
    assert np.array_equal(g.E, unique_edges(Fl)[0])
    loops = boundary_loops(Fl)
    assert len(g.loops) == len(loops) and all(np.array_equal(a, b) for a, b in zip(g.loops, loops))
    with pytest.raises(ValueError):
        g.lap_tl.data[0] = 1.0  # read-only: a caller cannot change the kept graph
    g2 = deform.mask_graph(Fl[:-1], n)  # other faces: another graph, not the kept one
    assert g2 is not g and len(g2.E) != len(g.E)
