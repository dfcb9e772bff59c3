"""The compiled kernels of issue 12's fourth surgery pass against the numpy code they replaced: the same answers,
bit for bit, on random inputs (degenerate, non-manifold and misoriented faces included)."""

from __future__ import annotations

import numpy as np
import pytest

from facelift.geometry import quality, topology
from facelift.geometry.topology import TopologyCounts, edges_of, run_starts, stable_argsort


@pytest.fixture(autouse=True)
def _compiled_always(monkeypatch):
    """The kernels run at every size here (the pipeline uses them from ``COMPILED_MIN`` rows on)."""
    monkeypatch.setattr(topology, "COMPILED_MIN", 0)


def _random_mesh(rng, n=400, m=1500):
    V = rng.standard_normal((n, 3)) * 10.0 ** rng.uniform(-4, 1, (n, 1))
    F = rng.integers(0, n, (m, 3))
    F[:20, 1] = F[:20, 0]  # an edge of zero length
    F[20:30] = F[20:30, :1]  # a face on one vertex
    F[30:60] = F[60:90]  # copies (non-manifold, misoriented edges)
    F[90:120] = F[120:150][:, ::-1]  # reversed copies
    V[3] = V[4] + 1e-300
    return V, F


def _topology_counts_numpy(F, n, dirty=None) -> TopologyCounts:
    """topology_counts as it was (one numpy stable sort of the half-edge keys)."""
    F = np.asarray(F, np.int64).reshape(-1, 3)
    he = edges_of(F)
    s, t = he[:, 0], he[:, 1]
    key = (np.minimum(s, t) * np.int64(n) + np.maximum(s, t)) * 2 + (s > t)
    order = stable_argsort(key, 2 * n * n)
    ks = key[order]
    starts, cnt = run_starts(ks >> 1)
    new_edge = np.zeros(len(ks), bool)
    new_edge[starts] = True
    rep = np.zeros(len(ks), bool)
    rep[1:] = ks[1:] == ks[:-1]
    mis = np.zeros(len(starts), bool)
    mis[(np.cumsum(new_edge) - 1)[rep]] = True
    first = he[order[starts]]
    used = np.zeros(n, bool)
    used[F.ravel()] = True
    lab = topology._fan_labels(F, order, new_edge)
    fans = np.bincount(F.T.ravel()[lab == np.arange(len(lab))], minlength=n)
    if dirty is None:
        on_e, on_v = np.ones(len(starts), bool), used
    else:
        on_e = dirty[first[:, 0]] | dirty[first[:, 1]]
        on_v = used & dirty
    b = on_e & (cnt == 1)
    return TopologyCounts(int(on_v.sum()), int(on_e.sum()), he[np.sort(order[starts[b]])],
                          int((on_e & (cnt > 2)).sum()), int((on_e & mis).sum()),
                          np.flatnonzero((fans > 1) & on_v), len(F))


def _same_counts(a: TopologyCounts, b: TopologyCounts):
    for x, y in zip(a, b):
        assert np.array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.parametrize("seed", range(4))
def test_triangle_quality_kernel_is_the_numpy_code(seed):
    V, F = _random_mesh(np.random.default_rng(seed))
    got, want = quality.triangle_quality(V, F), quality._triangle_quality_numpy(V, F)
    assert set(got) == set(want)
    for k in want:  # bit for bit, signed zeros and infinities included
        assert np.array_equal(got[k].view(np.uint64), want[k].view(np.uint64)), k
    assert quality.triangle_quality(V, F[:0])["q"].shape == (0,)


def test_triangle_quality_bad_index_is_numpy_s_answer():
    V, F = _random_mesh(np.random.default_rng(0))
    with pytest.raises(IndexError):
        quality.triangle_quality(V, np.vstack([F, [[0, 1, len(V)]]]))


@pytest.mark.parametrize("seed", range(4))
def test_topology_counts_kernels_are_the_numpy_sort(seed):
    rng = np.random.default_rng(seed)
    V, F = _random_mesh(rng)
    n = len(V)
    _same_counts(topology.topology_counts(F, n), _topology_counts_numpy(F, n))
    dirty = rng.random(n) < 0.3
    _same_counts(topology.topology_counts(F, n, dirty), _topology_counts_numpy(F, n, dirty))
    # the order itself: numpy's stable argsort of the keys
    he = edges_of(F)
    s, t = he[:, 0], he[:, 1]
    key = (np.minimum(s, t) * np.int64(n) + np.maximum(s, t)) * 2 + (s > t)
    assert np.array_equal(topology._halfedge_order(F, n), np.argsort(key, kind="stable"))


def test_topology_counts_past_the_bucket_limit(monkeypatch):
    """A vertex with more half-edges than the insertion sort takes: numpy's sort, the same counts."""
    rng = np.random.default_rng(5)
    V, F = _random_mesh(rng, n=30, m=800)
    monkeypatch.setattr(topology, "_BUCKET_MAX", 4)
    _same_counts(topology.topology_counts(F, len(V)), _topology_counts_numpy(F, len(V)))


@pytest.mark.parametrize("seed", range(3))
def test_vertex_faces_counting_sort_is_the_stable_sort(seed):
    rng = np.random.default_rng(seed)
    _, F = _random_mesh(rng)
    n = 450  # some vertices without a face
    indptr, faces = topology.vertex_faces(F, n)
    flat = F.ravel()
    assert np.array_equal(faces, np.argsort(flat, kind="stable") // 3)
    assert np.array_equal(indptr, np.concatenate([[0], np.cumsum(np.bincount(flat, minlength=n))]))


def test_faces_touching_is_the_numpy_any():
    rng = np.random.default_rng(7)
    _, F = _random_mesh(rng)
    flag = rng.random(400) < 0.05
    assert np.array_equal(topology.faces_touching(F, flag), flag[F].any(axis=1))
    assert topology.faces_touching(F[:0], flag).shape == (0,)


@pytest.mark.parametrize("nan", [False, True])
def test_used_diagonal_is_the_numpy_norm(nan):
    rng = np.random.default_rng(8)
    V, _ = _random_mesh(rng)
    used = rng.random(len(V)) < 0.5
    if nan:
        V[np.flatnonzero(used)[3], 1] = np.nan
    want = float(np.linalg.norm(V[used].max(0) - V[used].min(0)))
    got = quality.used_diagonal(V, used)
    assert (np.isnan(got) and np.isnan(want)) if nan else got == want
    assert quality.used_diagonal(V, np.zeros(len(V), bool)) == 0.0


def test_unique_map_is_the_numpy_code():
    rng = np.random.default_rng(9)
    vmap = rng.integers(-1, 300, 2000)
    ok = vmap >= 0
    c = np.bincount(vmap[ok], minlength=300)
    want = vmap.copy()
    want[ok & (c[np.maximum(vmap, 0)] > 1)] = -1
    assert np.array_equal(quality._unique_map(vmap, 300), want)
    c10 = np.bincount(vmap[ok], minlength=10)  # targets past n_target: numpy's answer (its bincount grows)
    want10 = vmap.copy()
    want10[ok & (c10[np.maximum(vmap, 0)] > 1)] = -1
    assert np.array_equal(quality._unique_map(vmap, 10), want10)


@pytest.mark.parametrize("seed", range(3))
def test_splice_merge_kernel_is_the_stable_merge(seed):
    """submesh.splice's compiled merge of the part's faces (in order, with ties) and the faces outside it."""
    from facelift.geometry import submesh

    rng = np.random.default_rng(seed)
    m = 3000
    F = rng.integers(0, 10**6, (m, 3))
    inpart = rng.random(m) < 0.2
    rows = np.flatnonzero(inpart)
    pos = np.sort(rng.choice(rows, size=len(rows) + 30))  # edited faces share an unedited one's place
    head_w = rng.integers(0, 10**6, (len(pos), 3))
    rest_w = rng.integers(0, 10**6, (17, 3))
    m_out, rest_row = len(pos) + 40 + 17, len(pos) + 40
    out_idx = np.flatnonzero(~inpart)
    o = np.argsort(np.concatenate([pos, out_idx]), kind="stable")
    src = np.concatenate([np.arange(len(pos)), m_out + np.arange(len(out_idx))])[o]
    want_take = np.concatenate([src, rest_row + np.arange(len(rest_w))])
    want_F = np.concatenate([np.concatenate([head_w, F[out_idx]])[o], rest_w])
    got_F, got_take = submesh._merge_in_order(pos, head_w, F, ~inpart, rest_w, m_out, rest_row)
    assert np.array_equal(got_F, want_F) and np.array_equal(got_take, want_take)


def test_box_kernels_are_the_numpy_tests():
    from facelift.surgery import verdict

    rng = np.random.default_rng(11)
    P = rng.uniform(-1, 1, (5000, 3))
    P[:50] = np.round(P[:50], 1)  # on the box's faces
    P[50, 1] = np.nan
    lo, hi = np.array([-0.5, -0.3, -0.2]), np.array([0.4, 0.5, 0.3])
    assert np.array_equal(verdict._in_box(P, lo, hi), np.all((P >= lo) & (P <= hi), axis=1))
    F = rng.integers(0, len(P), (8000, 3))
    code = np.zeros(len(P), np.uint8)
    for i in range(3):
        code |= (P[:, i] < lo[i]).astype(np.uint8) << np.uint8(2 * i)
        code |= (P[:, i] > hi[i]).astype(np.uint8) << np.uint8(2 * i + 1)
    c = code[F]
    assert np.array_equal(verdict._maybe_in_box(P, F, lo, hi), (c[:, 0] & c[:, 1] & c[:, 2]) == 0)


@pytest.mark.parametrize("inp", ["clean", "hole", "flipped", "duplicate_coordinates"])
def test_incremental_checks_and_verdict_through_the_kernels(inp):
    """The incremental checks with every kernel on: the full checks' numbers (as tests/test_incremental_checks.py
    asks of the numpy path), and the verdict the numpy path gives."""
    import test_incremental_checks as tic

    from facelift.surgery.verdict import verdict

    rng = np.random.default_rng(tic.INPUTS.index(inp))
    V0, F0 = tic._input(inp, rng)
    facts = quality.mesh_facts(V0, F0)
    for edit in tic.EDITS:
        V, F, _ = tic._edit(edit, V0, F0, rng)
        inc, _ = quality.incremental_checks(facts, V, F)
        assert inc == quality.mesh_checks(V, F, self_intersections=False), (inp, edit)
        body, mesh, kind, cps, cpx = tic._verdict_case(inp, edit, 7)
        got = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)
        topology.COMPILED_MIN = 10**12
        want = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)
        topology.COMPILED_MIN = 0
        assert got == want, (inp, edit)


def _flip_flat_fills_set(V, F, face_kind, *, min_angle_deg=0.5):
    """holes.flip_flat_fills as it was: a set of every edge of F, built up front."""
    from facelift.surgery.holes import _min_angle_deg
    from facelift.surgery.kinds import FaceKind

    F = np.array(F, dtype=np.int64, copy=True)
    fill = np.flatnonzero(np.asarray(face_kind) == FaceKind.FILL)
    bad = fill[_min_angle_deg(V[F[fill]]) < min_angle_deg] if len(fill) else fill
    if len(bad) == 0:
        return F, 0
    he = {}
    for f in fill:
        a, b, c = (int(x) for x in F[f])
        he[(a, b)], he[(b, c)], he[(c, a)] = f, f, f
    edges = {tuple(sorted(e)) for e in zip(F.ravel(), np.roll(F, -1, axis=1).ravel())}
    n = 0
    for f in bad:
        tri = F[f]
        k = int(np.argmax(np.linalg.norm(V[np.roll(tri, -1)] - V[tri], axis=1)))
        u, w, b = int(tri[k]), int(tri[(k + 1) % 3]), int(tri[(k + 2) % 3])
        g = he.get((w, u))
        if g is None or g == f:
            continue
        d = [int(x) for x in F[g] if x not in (u, w)]
        if len(d) != 1 or d[0] == b or tuple(sorted((b, d[0]))) in edges:
            continue
        d = d[0]
        new = np.array([[b, u, d], [d, w, b]])
        if _min_angle_deg(V[new]).min() <= _min_angle_deg(V[np.array([F[f], F[g]])]).min():
            continue
        N_old = np.cross(V[F[g][1]] - V[F[g][0]], V[F[g][2]] - V[F[g][0]])
        if (np.cross(V[new[:, 1]] - V[new[:, 0]], V[new[:, 2]] - V[new[:, 0]]) @ N_old <= 0).any():
            continue
        for x, y in ((u, w), (w, b), (b, u), (w, u), (u, d), (d, w)):
            he.pop((x, y), None)
        edges.discard(tuple(sorted((u, w))))
        edges.add(tuple(sorted((b, d))))
        F[f], F[g] = new
        for t, face in ((new[0], f), (new[1], g)):
            for i in range(3):
                he[(int(t[i]), int(t[(i + 1) % 3]))] = face
        n += 1
    return F, n


@pytest.mark.parametrize("seed", range(6))
def test_flip_flat_fills_without_the_edge_set_is_the_same(seed):
    """A strip of needle fills (collinear shore points) beside fans of other faces: the same flips as with the
    set of every edge, among them flips refused because the new edge already exists."""
    from facelift.surgery.holes import flip_flat_fills
    from facelift.surgery.kinds import FaceKind

    rng = np.random.default_rng(seed)
    k = 30
    top = np.column_stack([np.arange(k, dtype=float), np.zeros(k), np.zeros(k)])
    bottom = np.column_stack([np.arange(k - 1) + 0.5, -rng.uniform(0.5, 1.5, k - 1), np.zeros(k - 1)])
    V = np.vstack([top, bottom, [[k / 2, 5.0, 0.0]]])
    F = [[i, i + 2, i + 1] for i in range(0, k - 2, 2)]  # needles on collinear top points
    F += [[i + 2, i, k + i] for i in range(0, k - 2, 2)]  # their neighbours below
    F += [[i, i + 1, 2 * k - 1] for i in range(k - 1)]  # a fan above
    F += [[i + 1, k + i, 2 * k - 1] for i in range(0, k - 2, 4)]  # faces holding edges some flips would make
    F = np.array(F)
    kinds = np.full(len(F), FaceKind.FILL, np.int8)
    kinds[rng.random(len(F)) < 0.2] = FaceKind.BODY
    perm = rng.permutation(len(F))
    F, kinds = F[perm], kinds[perm]
    got, want = flip_flat_fills(V, F, kinds), _flip_flat_fills_set(V, F, kinds)
    assert got[1] == want[1] and np.array_equal(got[0], want[0])
    assert 0 < got[1] < (k - 1) // 2  # some flipped, some refused
