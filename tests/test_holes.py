"""Tests for facelift.surgery.holes: hole loops, the minimum-weight triangulation, hole filling, shore adaptation."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.intersections import self_intersections
from facelift.geometry.quality import mesh_checks, triangle_quality
from facelift.surgery.bridge import bridge
from facelift.surgery.kinds import FaceKind
from facelift.errors import MeshError, SurgeryError
from facelift.surgery.holes import adapt_shores, fill_holes, hole_loops, refine_and_fair, triangulate_hole
from facelift.geometry.mesh import face_normals
from facelift.geometry.topology import boundary_loops, is_consistently_oriented, is_edge_manifold

from test_bridge import sew_fixture

WEIGHTS = ("equilateral", "liepa")


def polygon(n, r=1.0):
    a = np.linspace(0, 2 * np.pi, n, endpoint=False)
    return np.c_[r * np.cos(a), r * np.sin(a), np.zeros(n)]


def as_disk_ok(T, loop):
    """T triangulates the polygon ``loop``: L-2 triangles, loop edges once, diagonals twice (opposite)."""
    L = len(loop)
    assert T.shape == (L - 2, 3)
    assert set(np.unique(T)) == set(loop.tolist())
    assert is_edge_manifold(T) and is_consistently_oriented(T)
    # the boundary of the patch is the loop, traversed the other way
    bl = boundary_loops(T)
    assert len(bl) == 1 and len(bl[0]) == L


@pytest.mark.parametrize("weight", WEIGHTS)
def test_square_gives_two_triangles(weight):
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0]])
    loop = np.arange(4)
    T = triangulate_hole(V, loop, weight=weight)
    as_disk_ok(T, loop)
    # the loop runs counter-clockwise about +z, so the surface is on its left and the patch faces -z
    assert np.allclose(face_normals(V, T), [0, 0, -1])
    assert triangle_quality(V, T)["area"].sum() == pytest.approx(1.0)


@pytest.mark.parametrize("weight", WEIGHTS)
@pytest.mark.parametrize("n", [5, 12, 40])
def test_regular_polygon(weight, n):
    V = polygon(n)
    loop = np.arange(n)
    T = triangulate_hole(V, loop, weight=weight)
    as_disk_ok(T, loop)
    N = face_normals(V, T)
    assert np.all(N[:, 2] < -0.999)  # flat, nothing folded
    area = 0.5 * n * np.sin(2 * np.pi / n)
    assert triangle_quality(V, T)["area"].sum() == pytest.approx(area)


def test_equilateral_beats_liepa_on_flat_collinear_boundaries():
    # a long rectangle with many collinear boundary vertices: Liepa's area weight
    # cannot tell a sliver from a good triangle on a flat hole
    x = np.linspace(0, 10, 11)
    V = np.vstack([np.c_[x, np.zeros(11), np.zeros(11)], np.c_[x[::-1], np.ones(11), np.zeros(11)]])
    loop = np.arange(22)
    qe = triangle_quality(V, triangulate_hole(V, loop, weight="equilateral"))
    ql = triangle_quality(V, triangulate_hole(V, loop, weight="liepa"))
    assert qe["min_angle"].min() > np.radians(40)
    assert qe["q"].mean() >= ql["q"].mean()


def test_saddle_loop():
    # boundary of a square patch of z = x^2 - y^2, sampled 6 points a side
    t = np.linspace(-1, 1, 7)[:-1]
    xy = np.vstack([np.c_[t, -np.ones(6)], np.c_[np.ones(6), t], np.c_[-t, np.ones(6)], np.c_[-np.ones(6), -t]])
    V = np.c_[xy, xy[:, 0] ** 2 - xy[:, 1] ** 2]
    loop = np.arange(len(V))
    for weight in WEIGHTS:
        T = triangulate_hole(V, loop, weight=weight)
        as_disk_ok(T, loop)
        assert len(self_intersections(V, T)) == 0
        # the patch faces -z overall (loop counter-clockwise seen from +z)
        assert face_normals(V, T, unit=False)[:, 2].sum() < 0


def test_forbidden_chords_are_avoided():
    V = np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0.0], [0.5, 0.5, 1.0]])
    loop = np.arange(4)
    # the diagonal 0-2 would be chosen freely; forbid it
    forbid = np.zeros((4, 4), bool)
    forbid[0, 2] = forbid[2, 0] = True
    T = triangulate_hole(V, loop, forbid=forbid)
    assert sorted(map(sorted, T.tolist())) == [[0, 1, 3], [1, 2, 3]]
    # an existing mesh edge 0-2 (through vertex 4, away from the hole) forbids it too
    F = np.array([[0, 2, 4]])
    T = triangulate_hole(V, loop, F=F)
    assert not any({0, 2} <= set(t) for t in T.tolist())
    # both diagonals taken: no manifold triangulation
    F = np.array([[0, 2, 4], [1, 4, 3]])
    with pytest.raises(SurgeryError, match="no triangulation"):
        triangulate_hole(V, loop, F=F)


def test_too_large_hole_is_refused_with_its_size():
    V = polygon(60)
    with pytest.raises(SurgeryError, match="60 vertices"):
        triangulate_hole(V, np.arange(60), max_boundary=50)


def test_dp_on_a_200_gon():
    """(Its speed is measured in benchmarks/bench_kernels.py.)"""
    V = polygon(200) + np.random.default_rng(0).normal(scale=0.01, size=(200, 3))
    T = triangulate_hole(V, np.arange(200))
    assert T.shape == (198, 3)


def punched_sphere(sub=3, directions=((1, 0, 0), (-1, 0, 0), (0, 1, 0), (0, 0, 1)), rings=2):
    """Icosphere minus the faces within ``rings`` rings of the vertices nearest to ``directions``."""
    s = trimesh.creation.icosphere(sub)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    rm = np.zeros(len(F), bool)
    for d in directions:
        vs = np.array([int(np.argmax(V @ np.asarray(d, float)))])
        for _ in range(rings - 1):
            vs = np.unique(F[np.isin(F, vs).any(axis=1)])
        rm |= np.isin(F, vs).any(axis=1)
    return V, F[~rm]


@pytest.mark.parametrize("weight", WEIGHTS)
@pytest.mark.parametrize("refine", [False, True])
def test_punched_sphere_is_restored(weight, refine):
    V, F = punched_sphere()
    loops = hole_loops(F)
    assert len(loops) == 4 and mesh_checks(V, F)["euler_characteristic"] == 2 - 4
    V2, F2, filled = fill_holes(V, F, weight=weight, refine=refine)
    c = mesh_checks(V2, F2)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert c["euler_characteristic"] == 2 and c["self_intersections"] == 0 and c["degenerate_faces_angle"] == 0
    assert filled.sum() == len(F2) - (~filled).sum()
    assert np.array_equal(F2[~filled], F) and np.array_equal(V2[: len(V)], V)
    q = triangle_quality(V2, F2[filled])
    if refine:
        assert len(V2) > len(V)
        # refinement matches the surrounding density and lies near the sphere
        assert q["q"].mean() > 0.85
        assert np.abs(np.linalg.norm(V2[len(V):], axis=1) - 1).max() < 0.02
    else:
        assert len(V2) == len(V)
        assert q["min_angle"].min() > np.radians(10)


def test_hole_loops_through_a_bow_tie_vertex():
    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    # two faces touching only at vertex v
    v = 0
    ring = np.flatnonzero(np.any(F == v, axis=1))
    f0 = ring[0]
    f1 = next(f for f in ring[1:] if len(set(F[f]) & set(F[f0])) == 1)
    G = np.delete(F, [f0, f1], axis=0)
    with pytest.raises(MeshError):
        boundary_loops(G)
    loops = hole_loops(G)
    assert sorted(len(l) for l in loops) == [3, 3]
    assert all(v in l for l in loops)
    V2, F2, _ = fill_holes(V, G)
    c = mesh_checks(V2, F2)
    assert c["closed"] and c["vertex_manifold"] and c["euler_characteristic"] == 2


def test_hole_loops_with_three_fans_at_a_vertex():
    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    deg = np.bincount(F.ravel())
    v = int(np.flatnonzero(deg == 6)[0])
    ring = np.flatnonzero(np.any(F == v, axis=1))
    # order the ring faces around v, then drop every second one
    order = [ring[0]]
    while len(order) < 6:
        f = order[-1]
        a = F[f][(list(F[f]).index(v) + 2) % 3]  # the vertex before v in f
        order.append(next(g for g in ring if g not in order and F[g][(list(F[g]).index(v) + 1) % 3] == a))
    G = np.delete(F, order[::2], axis=0)
    with pytest.raises(MeshError, match="pass V"):
        hole_loops(G)
    loops = hole_loops(G, V=V)
    assert sorted(len(l) for l in loops) == [3, 3, 3]
    V2, F2, _ = fill_holes(V, G)
    c = mesh_checks(V2, F2)
    assert c["closed"] and c["vertex_manifold"] and c["euler_characteristic"] == 2


def test_split_large_holes(caplog):
    # a thin annulus-like hole: a band around the equator, closed into one hole by a bridge strip
    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    z = V[F].mean(axis=1)[:, 2]
    x = V[F].mean(axis=1)[:, 0]
    y = V[F].mean(axis=1)[:, 1]
    band = (np.abs(z) < 0.12) & ~((x > 0.9) & (np.abs(y) < 0.15))
    G = F[~band]
    loops = hole_loops(G)
    assert len(loops) == 1 and len(loops[0]) > 100
    with caplog.at_level("INFO", logger="facelift.surgery.holes"):
        V2, F2, filled = fill_holes(V, G, split_above=40)
    assert "split into" in caplog.text
    c = mesh_checks(V2, F2)
    assert c["closed"] and c["edge_manifold"] and c["oriented"] and c["euler_characteristic"] == 2
    assert c["self_intersections"] == 0


def test_refine_and_fair_keeps_the_rest():
    V, F = punched_sphere(directions=((0, 0, 1),))
    V1, F1, filled = fill_holes(V, F)
    V2, F2, patch = refine_and_fair(V1, F1, filled)
    assert np.array_equal(F2[~patch], F1[~filled])
    assert np.array_equal(V2[: len(V1)], V1)
    assert mesh_checks(V2, F2)["closed"]


# ---------------------------------------------------------------------- shore adaptation


def bridged(**kw):
    V, F, side, cps = sew_fixture(**kw)
    FB, _ = bridge(V, F, side, cps)
    F1 = np.vstack([F, FB])
    s1 = np.r_[side, np.full(len(FB), FaceKind.BRIDGE, np.int8)]
    return V, F1, s1, cps


def test_adapt_shores_removes_the_step():
    V, F, side, cps = bridged(step=0.02, gap=0.5)
    V0 = V.copy()
    V2, F2, vmap, moved = adapt_shores(V, F, side, cps)
    assert np.array_equal(V, V0)
    assert np.array_equal(V2[cps], V[cps]) and np.array_equal(vmap[cps], cps)
    body = np.unique(F[side == FaceKind.BODY])
    assert not moved[body].any()
    mask_loop = boundary_loops(F[side == FaceKind.MASK])[0]
    shore = mask_loop[~np.isin(mask_loop, cps)]
    before = np.linalg.norm(V[shore], axis=1) - 0.1
    after = np.linalg.norm(V2[shore], axis=1) - 0.1
    assert np.abs(before).min() > 1.9e-3  # a 2 mm step
    assert np.abs(after).max() < 0.15e-3  # onto the body sphere (chord sag of the body ~0.1 mm)
    assert moved[shore].all()
    # the tangent-plane variant overshoots on a curved body
    V3, *_ = adapt_shores(V, F, side, cps, surface="plane")
    assert np.abs(np.linalg.norm(V3[shore], axis=1) - 0.1).max() > np.abs(after).max()


def test_adapt_shores_falloff():
    V, F, side, cps = bridged(step=0.02, gap=0.5)
    mask_v = np.unique(F[side == FaceKind.MASK])
    mask_loop = boundary_loops(F[side == FaceKind.MASK])[0]
    interior = np.setdiff1d(mask_v, mask_loop)
    edge = 3.9e-3
    d_shore = np.min(np.linalg.norm(V[interior][:, None] - V[mask_loop][None], axis=2), axis=1)
    V2, _, _, moved = adapt_shores(V, F, side, cps, falloff=4.0)
    disp = np.linalg.norm(V2[interior] - V[interior], axis=1)
    assert np.all(disp[d_shore > 5 * edge] == 0)  # nothing beyond the falloff band (graph distance >= Euclidean)
    near = d_shore < 1.2 * edge
    shore_move = np.linalg.norm(V2[mask_loop] - V[mask_loop], axis=1)[~np.isin(mask_loop, cps)].mean()
    assert disp[near].min() > 0.2 * shore_move
    # monotone on average: displacement shrinks with distance from the shore
    bins = np.digitize(d_shore, edge * np.array([1, 2, 3, 4]))
    means = [disp[bins == b].mean() for b in range(4) if np.any(bins == b)]
    assert all(a >= b for a, b in zip(means, means[1:]))
    # hard step: only the shore moves
    V3, _, _, moved3 = adapt_shores(V, F, side, cps, falloff=0.0)
    assert not moved3[interior].any()


def test_adapt_shores_merges_touching_shores():
    # overlapping caps (negative gap): several mask-shore vertices land on body vertices
    V, F, side, cps = bridged(gap=-0.2, n_cp=12)
    V2, F2, vmap, moved = adapt_shores(V, F, side, cps)
    merged = np.flatnonzero(vmap != np.arange(len(V)))
    assert len(merged) > 0
    assert np.array_equal(V2[merged], V2[vmap[merged]])
    assert not np.isin(merged, cps).any()
    assert is_edge_manifold(F2) and is_consistently_oriented(F2)
    assert not np.isin(F2, merged).any()


# --------------------------------------------------------------------------
# the fast paths agree with the plain definitions


def _punched_sphere(level=3, holes=(0, 40, 41, 200)):
    s = trimesh.creation.icosphere(level)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    return V, F[~np.isin(F, holes).any(axis=1)]


def test_hole_loops_takes_the_plain_tracer_without_pinched_vertices():
    V, F = _punched_sphere()
    assert len(boundary_loops(F)) >= 3  # several holes: the loop order is compared too
    assert all(np.array_equal(a, b) for a, b in zip(hole_loops(F), boundary_loops(F)))
    assert len(hole_loops(F)) == len(boundary_loops(F))


def _surviving_faces_reference(F, vertex_map):
    """The rule of surviving_faces written plainly (a loop over faces)."""
    G = np.asarray(vertex_map)[F]
    keep = np.zeros(len(F), bool)
    groups: dict[tuple, list[int]] = {}
    for f, g in enumerate(G.tolist()):
        if len(set(g)) == 3:
            groups.setdefault(tuple(sorted(g)), []).append(f)
    for fs in groups.values():
        if len(fs) == 1:
            keep[fs[0]] = True
            continue

        def parity(f):
            g = G[f].tolist()
            r = g.index(min(g))
            return g[(r + 1) % 3]

        # the first copy survives unless some later copy has the opposite orientation
        keep[fs[0]] = all(parity(f) == parity(fs[0]) for f in fs[1:])
    return keep


def test_surviving_faces_against_the_plain_rule():
    from facelift.surgery.holes import surviving_faces

    s = trimesh.creation.icosphere(2)
    F0 = np.asarray(s.faces)
    rng = np.random.default_rng(5)
    n = F0.max() + 1
    for trial in range(30):
        F = F0.copy()
        if trial % 3 == 0:  # copies already in F, both orientations
            extra = F[rng.integers(0, len(F), 4)]
            extra[::2] = extra[::2, ::-1]
            F = np.vstack([F, extra])
        vm = np.arange(n)
        src = rng.choice(n, size=trial % 7 + 1, replace=False)
        vm[src] = rng.integers(0, n, len(src))
        assert np.array_equal(surviving_faces(F, vm), _surviving_faces_reference(F, vm)), trial


def test_edge_index_restricted_to_the_loops_answers_like_the_whole_mesh():
    from facelift.surgery.holes import _EdgeIndex

    V, F = _punched_sphere()
    loops = hole_loops(F)
    full = _EdgeIndex(V, F, len(V))
    near = _EdgeIndex(V, F, len(V), verts=np.concatenate(loops))
    patch = triangulate_hole(V, loops[0], F=F)
    full.add(patch)
    near_f = near.fork([patch])
    edges = {frozenset(e) for e in np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]], patch[:, [0, 1]],
                                                    patch[:, [1, 2]], patch[:, [2, 0]]]).tolist()}
    for loop in loops:
        fb = near_f.forbid(loop)
        assert np.array_equal(fb, full.forbid(loop))
        L = len(loop)
        for i in range(L):
            for j in range(L):
                cons = abs(i - j) == 1 or {i, j} == {0, L - 1}
                want = loop[i] == loop[j] or (L >= 4 and not cons and frozenset((loop[i], loop[j])) in edges)
                assert fb[i, j] == want
        ON, has = near_f.outer_normals(loop)
        ON2, has2 = full.outer_normals(loop)
        assert np.array_equal(ON, ON2) and np.array_equal(has, has2)
    # the first loop's edges now have the patch on their other side; the boundary faces are found
    assert near_f.outer_normals(loops[1])[1].all()


@pytest.mark.parametrize("where", ["inside", "edge"])
def test_reattach_vertices_puts_a_stranded_vertex_back_without_changing_the_surface(where):
    """A vertex whose faces were all cut out and refilled goes back on the surface: closed, same area, same shape."""
    import trimesh

    from facelift.geometry.mesh import face_areas
    from facelift.geometry.topology import euler_characteristic, is_edge_manifold
    from facelift.surgery.holes import reattach_vertices

    ico = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(ico.vertices, float), np.asarray(ico.faces, np.int64)
    v = 0
    F_cut = F[~(F == v).any(axis=1)]
    _, F_fill, _ = fill_holes(V, F_cut)
    assert not np.isin(v, F_fill).any()
    area = face_areas(V, F_fill).sum()
    if where == "edge":  # a stranded vertex right above an edge of the fill
        a, b = F_fill[-1, 0], F_fill[-1, 1]
        V = V.copy()
        V[v] = 0.5 * (V[a] + V[b]) * 1.001
    kind = np.zeros(len(F_fill), np.int8)
    V2, F2, k2, moved = reattach_vertices(V, F_fill, kind, [v, 5])
    assert list(moved) == [v] and np.isin(v, F2).any()
    assert len(k2) == len(F2) and is_edge_manifold(F2) and euler_characteristic(F2) == 2
    assert face_areas(V2, F2).sum() == pytest.approx(area, rel=1e-9)
    assert np.all(face_areas(V2, F2) > 0)
    np.testing.assert_array_equal(V2[np.arange(len(V)) != v], V[np.arange(len(V)) != v])


@pytest.mark.parametrize("L,limit", [(4, 1), (5, 2), (6, 3), (9, 2), (40, 5)])
def test_split_loop_ends_on_small_limits(L, limit):
    """The split fallbacks ask for halves and thirds of short loops too: every piece is a real split (>= 3
    vertices, fewer than the loop) and the recursion ends (it once recursed until Python's limit)."""
    from facelift.surgery.holes import _split_loop

    t = np.linspace(0, 2 * np.pi, L, endpoint=False)
    V = np.c_[np.cos(t), np.sin(t), 0 * t]
    pieces = _split_loop(V, np.arange(L), np.zeros((L, L), bool), limit)
    assert all(3 <= len(p) for p in pieces)
    assert len(pieces) == 1 or all(len(p) < L for p in pieces)


# --------------------------------------------------------------------------
# holes filled on a part of the mesh, as on the whole (issue 12: the cost follows the head)


def _one_sided_punched_sphere(seed):
    V, F = punched_sphere(sub=4, directions=((1, 0, 0), (0.8, 0.6, 0), (0.8, 0, 0.6)), rings=2)
    rng = np.random.default_rng(seed)
    return V + rng.normal(scale=0.01, size=V.shape), F


@pytest.mark.parametrize("seed", [0, 1])
def test_fill_holes_on_a_head_part_gives_the_whole_meshs_patches(seed):
    from facelift.geometry.intersections import touching_eps
    from facelift.surgery.holes import _fill_guard_part

    V, F = _one_sided_punched_sphere(seed)
    loops = hole_loops(F, V=V)
    assert len(loops) == 3
    _, F2, filled = fill_holes(V, F)
    part, bverts, eps_of = _fill_guard_part(V, np.zeros_like(V), F, loops)
    assert len(part) < 0.6 * len(F)  # the holes are on one side: the part leaves most of the sphere out
    assert all(np.array_equal(a, b) for a, b in zip(hole_loops(part, V=V, verts=bverts), loops))
    assert eps_of(V) == touching_eps(V, F)
    _, P2, pfilled = fill_holes(V, part, boundary_verts=bverts, eps=eps_of(V))
    assert np.array_equal(P2[pfilled], F2[filled])


def test_the_fill_guard_part_holds_every_scaled_move():
    from facelift.geometry.intersections import touching_eps
    from facelift.surgery.holes import _fill_guard_part

    V, F = _one_sided_punched_sphere(2)
    loops = hole_loops(F, V=V)
    rng = np.random.default_rng(5)
    D = np.zeros_like(V)
    shore = np.unique(np.concatenate(loops))
    D[shore] = rng.normal(scale=0.02, size=(len(shore), 3))
    D[int(np.argmax(V[:, 0]))] = (0.3, 0, 0)  # one vertex moves out, widening the mesh's box: eps follows
    part, bverts, eps_of = _fill_guard_part(V, D, F, loops)
    for s in (1.0, 0.5, rng.random(len(V))):
        W = V + np.reshape(s, (-1, 1)) * D
        assert eps_of(W) == touching_eps(W, F)
        _, F2, filled = fill_holes(W, F)
        _, P2, pfilled = fill_holes(W, part, boundary_verts=bverts, eps=eps_of(W))
        assert np.array_equal(P2[pfilled], F2[filled])
        want = self_intersections(W, F2, faces=filled)
        got = self_intersections(W, P2, faces=pfilled, eps=eps_of(W))
        assert np.array_equal(np.unique(F2[np.unique(want)]), np.unique(P2[np.unique(got)]))


def test_a_needle_fill_is_flipped_with_its_neighbour():
    """Three collinear shore vertices closed by a zero-area fill triangle: its long edge is flipped with the fill
    triangle across it (no vertex moves, orientation kept, the needle gone); body and mask faces are never touched."""
    from facelift.surgery.holes import _min_angle_deg, flip_flat_fills
    from facelift.surgery.kinds import FaceKind

    V = np.array([[0.0, 0, 0], [1, 0, 0], [2, 0, 0], [1, 1, 0]])  # 0-1-2 collinear
    F = np.array([[0, 2, 1], [2, 0, 3]])  # the needle (0, 2, 1) and its neighbour across 0-2, both facing -z/+z alike
    n0 = np.cross(V[F[1][1]] - V[F[1][0]], V[F[1][2]] - V[F[1][0]])
    kinds = np.full(2, FaceKind.FILL, np.int8)
    F2, n = flip_flat_fills(V, F, kinds)
    assert n == 1 and _min_angle_deg(V[F2]).min() > 40.0
    assert sorted(map(tuple, np.sort(F2, axis=1))) == [(0, 1, 3), (1, 2, 3)]
    N = np.cross(V[F2[:, 1]] - V[F2[:, 0]], V[F2[:, 2]] - V[F2[:, 0]])
    assert (N @ n0 > 0).all()
    F3, n = flip_flat_fills(V, F, np.array([FaceKind.FILL, FaceKind.MASK], np.int8))
    assert n == 0 and np.array_equal(F3, F)
