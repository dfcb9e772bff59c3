import time

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st
from skimage.measure import marching_cubes

from facelift.geometry import mesh, topology
from facelift.errors import MeshError
from facelift.surgery.subdivide import butterfly_subdivide, refine_to_edge_length


# --------------------------------------------------------------------------
# fixtures


def _ico(level):
    m = trimesh.creation.icosphere(level)
    return np.asarray(m.vertices, dtype=np.float64), np.asarray(m.faces, dtype=np.int64)


def _mc_sphere(n=16):
    """A marching-cubes sphere: irregular valences 4..8, like a visual hull."""
    x = np.linspace(-1.3, 1.3, n)
    X, Y, Z = np.meshgrid(x, x, x, indexing="ij")
    V, F, _, _ = marching_cubes(np.sqrt(X**2 + Y**2 + Z**2) - 1.0, 0.0, spacing=(x[1] - x[0],) * 3)
    return V.astype(np.float64) - 1.3, F.astype(np.int64)


def _lattice(N=12):
    """A regular planar triangular lattice (valence 6 inside), open."""
    I, J = np.meshgrid(np.arange(N), np.arange(N), indexing="ij")
    XY = np.stack([I + 0.5 * J, J * np.sqrt(3) / 2], -1).reshape(-1, 2).astype(np.float64)
    idx = np.arange(N * N).reshape(N, N)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[:-1, 1:].ravel(), idx[1:, 1:].ravel()
    F = np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)]).astype(np.int64)
    return XY, F, idx


def _fan(k):
    """A planar regular k-gon fan: centre 0 (interior, valence k), ring 1..k (boundary)."""
    t = 2 * np.pi * np.arange(k) / k
    V = np.concatenate([[[0.0, 0.0, 0.0]], np.stack([np.cos(t), np.sin(t), 0 * t], 1)])
    F = np.array([[0, 1 + i, 1 + (i + 1) % k] for i in range(k)], dtype=np.int64)
    return V, F


def _edge_set(F):
    e = np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1)
    return set(map(tuple, e.tolist()))


def _min_angle(V, F):
    P = V[F]
    ang = []
    for i in range(3):
        u = P[:, (i + 1) % 3] - P[:, i]
        w = P[:, (i + 2) % 3] - P[:, i]
        c = np.einsum("ij,ij->i", u, w) / (np.linalg.norm(u, axis=1) * np.linalg.norm(w, axis=1))
        ang.append(np.degrees(np.arccos(np.clip(c, -1, 1))))
    return np.min(ang)


# --------------------------------------------------------------------------
# an independent, slow reference of the stencils (plain Python loops)


def _reference_points(V, F, edges):
    opp = {}
    for f in F.tolist():
        for i in range(3):
            opp[(f[i], f[(i + 1) % 3])] = f[(i + 2) % 3]
    nbr = {}
    for (u, v) in opp:
        nbr.setdefault(u, set()).add(v)
        nbr.setdefault(v, set()).add(u)
    bnd_next = {u: v for (u, v) in opp if (v, u) not in opp}
    bnd_prev = {v: u for u, v in bnd_next.items()}
    boundary = set(bnd_next) | set(bnd_prev)

    def ring(a, start):
        out, x = [start], opp[(a, start)]
        while x != start:
            out.append(x)
            x = opp[(a, x)]
        return out

    def zorin(a, b):
        r = ring(a, b)
        k = len(r)
        if k == 3:
            s = [5 / 12, -1 / 12, -1 / 12]
        elif k == 4:
            s = [3 / 8, 0, -1 / 8, 0]
        else:
            s = [(0.25 + np.cos(2 * np.pi * j / k) + 0.5 * np.cos(4 * np.pi * j / k)) / k for j in range(k)]
        return 0.75 * V[a] + sum(sj * V[v] for sj, v in zip(s, r))

    out = []
    for a, b in edges.tolist():
        if (a, b) not in opp:
            a, b = b, a
        if (b, a) not in opp:  # boundary edge, runs a -> b
            out.append(9 / 16 * (V[a] + V[b]) - 1 / 16 * (V[bnd_prev[a]] + V[bnd_next[b]]))
            continue
        irr = [x for x in (a, b) if x not in boundary and len(nbr[x]) != 6]
        if irr:
            other = {a: b, b: a}
            out.append(sum(zorin(x, other[x]) for x in irr) / len(irr))
            continue
        c, d = opp[(a, b)], opp[(b, a)]

        def wing(u, w, o):  # across edge u-w of a face whose third vertex is o
            return V[opp[(w, u)]] if (w, u) in opp else V[u] + V[w] - V[o]

        e = wing(b, c, a) + wing(c, a, b) + wing(a, d, b) + wing(d, b, a)
        out.append(0.5 * (V[a] + V[b]) + 1 / 8 * (V[c] + V[d]) - 1 / 16 * e)
    return np.array(out).reshape(-1, 3)


# --------------------------------------------------------------------------
# topology


@pytest.mark.parametrize("level", [2, 3])
def test_partial_subdivision_of_icosphere_stays_closed_manifold_oriented(level):
    V, F = _ico(level)
    mask = V[F].mean(1)[:, 2] > 0.3
    V2, F2, fp, ne = butterfly_subdivide(V, F, mask)
    m2 = mesh.Mesh(V2, F2)
    mesh.validate(m2, require=("nonempty", "manifold", "closed", "oriented", "no_degenerate", "single_component"))
    _, counts = topology.edge_face_counts(F2)
    assert np.all(counts == 2)  # no T-junction, no crack on a closed input
    assert topology.euler_characteristic(F2) == 2
    # every split edge is really gone (split in both its faces)
    assert not (set(map(tuple, ne.tolist())) & _edge_set(F2))
    # every new vertex is used, and the counts add up
    assert len(V2) - len(V) == len(ne)
    assert set(np.unique(F2).tolist()) == set(range(len(V2)))
    nchild = np.bincount(fp, minlength=len(F))
    assert np.all(nchild[mask] == 4) and set(np.unique(nchild).tolist()) <= {1, 2, 4}
    # normals agree with the parents (orientation kept)
    n_child = mesh.face_normals(V2, F2)
    n_par = mesh.face_normals(V, F)[fp]
    assert np.einsum("ij,ij->i", n_child, n_par).min() > 0.9


def test_original_vertices_are_interpolated_exactly():
    V, F = _mc_sphere()
    mask = V[F].mean(1)[:, 0] > 0
    V2, _, _, _ = butterfly_subdivide(V, F, mask)
    assert np.array_equal(V2[: len(V)], V)


def test_faces_away_from_the_border_are_untouched():
    V, F = _ico(3)
    mask = V[F].mean(1)[:, 2] > 0.5
    V2, F2, fp, _ = butterfly_subdivide(V, F, mask)
    touched_v = np.zeros(len(V), bool)
    touched_v[F[mask].ravel()] = True
    far = ~touched_v[F].any(axis=1)
    nchild = np.bincount(fp, minlength=len(F))
    assert np.all(nchild[far] == 1)
    rows = np.flatnonzero(far[fp])
    np.testing.assert_array_equal(F2[rows], F[fp[rows]])


def test_area_change_is_bounded_and_points_stay_on_the_sphere():
    V, F = _ico(4)
    mask = V[F].mean(1)[:, 2] > -0.2
    V2, F2, _, _ = butterfly_subdivide(V, F, mask)
    a0, a1 = mesh.face_areas(V, F).sum(), mesh.face_areas(V2, F2).sum()
    assert abs(a1 - a0) / a0 < 0.01
    r = np.linalg.norm(V2[len(V):], axis=1)
    assert np.abs(r - 1).max() < 2e-4  # level-4 icosphere vertices are on the unit sphere
    V3, F3 = _ico(3)
    V4, _, _, _ = butterfly_subdivide(V3, F3, np.ones(len(F3), bool))
    assert np.abs(np.linalg.norm(V4, axis=1) - 1).max() < 1e-3


def test_closure_promotes_faces_with_two_split_edges():
    V, F = _ico(2)
    # pick a face and select two of its three edge neighbours
    E, inv = topology.unique_edges(F)
    he_face = np.tile(np.arange(len(F)), 3)
    f0 = 10
    nbrs = []
    for e in inv.reshape(3, -1)[:, f0]:
        nbrs += [f for f in he_face[inv == e].tolist() if f != f0]
    mask = np.zeros(len(F), bool)
    mask[nbrs[:2]] = True
    V2, F2, fp, _ = butterfly_subdivide(V, F, mask)
    nchild = np.bincount(fp, minlength=len(F))
    assert nchild[f0] == 4  # promoted to red
    assert np.all(nchild[mask] == 4)
    assert (nchild == 2).sum() > 0  # some green closure
    _, counts = topology.edge_face_counts(F2)
    assert np.all(counts == 2)


@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), frac=st.floats(0.02, 0.9))
def test_property_random_selection_is_conforming(seed, frac):
    V, F = _mc_sphere(12)
    mask = np.random.default_rng(seed).random(len(F)) < frac
    V2, F2, fp, ne = butterfly_subdivide(V, F, mask)
    _, counts = topology.edge_face_counts(F2)
    assert np.all(counts == 2)
    assert topology.is_consistently_oriented(F2)
    assert len(topology.non_manifold_vertices(F2, len(V2))) == 0
    assert topology.euler_characteristic(F2) == 2
    assert np.array_equal(V2[: len(V)], V)
    assert not (set(map(tuple, ne.tolist())) & _edge_set(F2))


def test_empty_selection_returns_the_input():
    V, F = _ico(1)
    V2, F2, fp, ne = butterfly_subdivide(V, F, np.zeros(len(F), bool))
    assert np.array_equal(V2, V) and np.array_equal(F2, F)
    np.testing.assert_array_equal(fp, np.arange(len(F)))
    assert ne.shape == (0, 2)


def test_inputs_are_not_mutated():
    V, F = _ico(2)
    mask = V[F].mean(1)[:, 2] > 0
    V0, F0, m0 = V.copy(), F.copy(), mask.copy()
    butterfly_subdivide(V, F, mask)
    refine_to_edge_length(V, F, mask, 0.05)
    assert np.array_equal(V, V0) and np.array_equal(F, F0) and np.array_equal(mask, m0)


# --------------------------------------------------------------------------
# stencils


@pytest.mark.parametrize("which", ["closed_full", "closed_partial", "open_partial"])
def test_stencils_match_the_reference(which):
    V, F = _mc_sphere()
    if which == "open_partial":
        keep = V[F].mean(1)[:, 2] < 0.6  # punch a hole: boundary edges and boundary vertices
        F = F[keep]
        mask = V[F].mean(1)[:, 2] > 0.0
    elif which == "closed_partial":
        mask = V[F].mean(1)[:, 1] > 0.2
    else:
        mask = np.ones(len(F), bool)
    V2, F2, _, ne = butterfly_subdivide(V, F, mask)
    ref = _reference_points(V, F, ne)
    np.testing.assert_allclose(V2[len(V):], ref, rtol=0, atol=1e-12)
    if which == "open_partial":
        assert len(topology.boundary_loops(F2)) == 1
        assert topology.is_edge_manifold(F2) and topology.is_consistently_oriented(F2)


def test_butterfly_reproduces_cubics_on_a_regular_lattice():
    XY, F, _ = _lattice(12)
    f = lambda x, y: 0.3 * x**3 - 0.2 * x * x * y + 0.1 * y**3 + x * y - 0.5 * x + 2  # noqa: E731
    V = np.c_[XY, f(XY[:, 0], XY[:, 1])]
    V2, _, _, ne = butterfly_subdivide(V, F, np.ones(len(F), bool))
    new = V2[len(V):]
    # edges whose whole 8-point stencil is interior and regular
    far = np.linalg.norm(new[:, :2] - XY.mean(0), axis=1) < 3
    assert far.sum() > 50
    np.testing.assert_allclose(new[far, 2], f(new[far, 0], new[far, 1]), atol=1e-10)


def test_planar_lattice_stays_planar_and_midpoints_except_at_corners():
    XY, F, idx = _lattice(10)
    V = np.c_[XY, np.zeros(len(XY))]
    V2, _, _, ne = butterfly_subdivide(V, F, np.ones(len(F), bool))
    assert np.all(V2[:, 2] == 0)
    mid = 0.5 * (V[ne[:, 0]] + V[ne[:, 1]])
    corners = idx[[0, -1, 0, -1], [0, 0, -1, -1]]
    at_corner = np.isin(ne, corners).any(axis=1)
    np.testing.assert_allclose(V2[len(V):][~at_corner], mid[~at_corner], atol=1e-12)


@pytest.mark.parametrize("k", [3, 4, 5, 6, 7, 8, 11])
def test_zorin_stencils_reproduce_linear_fans(k):
    V, F = _fan(k)
    V2, _, _, ne = butterfly_subdivide(V, F, np.ones(len(F), bool))
    spokes = ne[:, 0] == 0
    np.testing.assert_allclose(V2[len(V):][spokes], 0.5 * V[ne[spokes, 1]], atol=1e-14)


def test_non_manifold_and_misoriented_input_raise():
    V, F = _ico(1)
    F_flip = F.copy()
    F_flip[0] = F_flip[0, ::-1]
    with pytest.raises(MeshError, match="orientation"):
        butterfly_subdivide(V, F_flip, np.ones(len(F), bool))
    a, b = F[0, 0], F[0, 1]
    V3 = np.vstack([V, [[5.0, 5.0, 5.0]]])
    F3 = np.vstack([F, [[a, b, len(V)]]])
    with pytest.raises(MeshError, match="non-manifold edge"):
        butterfly_subdivide(V3, F3, np.ones(len(F3), bool))


# --------------------------------------------------------------------------
# refine_to_edge_length


def test_refine_reaches_the_target_and_keeps_a_valid_mesh():
    V, F = _ico(3)
    region = V[F].mean(1)[:, 2] > 0.0
    e0 = mesh.mean_edge_length(V, F[region])
    for target, levels in [(e0, 0), (e0 / 2, 1), (e0 / 4, 2)]:
        V2, F2, region2, parent = refine_to_edge_length(V, F, region, target, max_levels=3)
        assert np.array_equal(V2[: len(V)], V)
        mesh.validate(mesh.Mesh(V2, F2), require=("manifold", "closed", "oriented", "no_degenerate"))
        np.testing.assert_array_equal(region2, region[parent])
        e = mesh.mean_edge_length(V2, F2[region2])
        assert e <= 1.2 * target
        if levels == 0:
            assert np.array_equal(F2, F)
        # each child's original-vertex corners belong to its ancestor
        orig = F2 < len(V)
        anc = F[parent]
        ok = (F2[:, :, None] == anc[:, None, :]).any(axis=2) | ~orig
        assert ok.all()
    # faces entirely outside the region and away from it are untouched
    far_v = np.zeros(len(V), bool)
    far_v[F[region].ravel()] = True
    far = ~far_v[F].any(axis=1)
    assert np.all(np.bincount(parent, minlength=len(F))[far] == 1)


def test_refine_is_graded_no_green_of_green():
    V, F = _ico(3)
    region = V[F].mean(1)[:, 2] > -0.3
    e0 = mesh.mean_edge_length(V, F[region])
    V1, F1, _, _ = refine_to_edge_length(V, F, region, e0 / 2, max_levels=1)
    V3, F3, r3, _ = refine_to_edge_length(V, F, region, e0 / 8, max_levels=3)
    assert len(F3) > 8 * region.sum()
    # a green split of a green child would roughly halve the worst angle again
    assert _min_angle(V3, F3) > 0.8 * _min_angle(V1, F1)
    mesh.validate(mesh.Mesh(V3, F3), require=("manifold", "closed", "oriented"))


def test_speed_100k_triangles():
    """One level on a 10 % cap of an 82k-triangle icosphere (print only)."""
    V, F = _ico(6)
    mask = V[F].mean(1)[:, 2] > 0.8
    t = time.perf_counter()
    V2, F2, _, _ = butterfly_subdivide(V, F, mask)
    dt = time.perf_counter() - t
    print(f"butterfly_subdivide: {len(F)} faces, {mask.sum()} selected -> {len(F2)} in {1e3 * dt:.0f} ms")


def test_midpoint_subdivision_has_the_butterflys_topology_and_keeps_the_surface():
    """The default refine (pipeline.REFINE_SCHEME): butterfly's red-green children, every new vertex at its edge's
    midpoint, so the refined head is the input's surface point for point (a decimated hull's back of the head
    wrinkled under the butterfly)."""
    import trimesh

    from facelift.surgery.subdivide import butterfly_subdivide, midpoint_subdivide, refine_region

    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces, np.int64)
    sel = V[F].mean(1)[:, 2] > 0.3
    Vb, Fb, pb, eb = butterfly_subdivide(V, F, sel)
    Vm, Fm, pm, em = midpoint_subdivide(V, F, sel)
    np.testing.assert_array_equal(Fm, Fb)
    np.testing.assert_array_equal(pm, pb)
    np.testing.assert_array_equal(em, eb)
    np.testing.assert_array_equal(Vm[:len(V)], V)
    np.testing.assert_allclose(Vm[len(V):], 0.5 * (V[em[:, 0]] + V[em[:, 1]]))
    assert np.abs(np.linalg.norm(Vb[len(V):], axis=1) - 1).mean() < np.abs(np.linalg.norm(Vm[len(V):], axis=1) - 1).mean()
    r = refine_region(V, F, sel, 0.02, max_levels=3, scheme="midpoint")
    assert r.levels == 3 and r.new_vertices > 0
    # every vertex on the input's faces: its distance to the input surface is 0
    import igl

    d, _, _ = igl.point_mesh_squared_distance(r.V, V, F)
    assert np.sqrt(d).max() < 1e-12
    with pytest.raises(ValueError, match="scheme"):
        refine_region(V, F, sel, 0.02, scheme="loop")
