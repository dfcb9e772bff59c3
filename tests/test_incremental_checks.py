"""Incremental checks (issue 12) give the full checks' answers: the same numbers on many edited meshes.

Each case is an input mesh (some broken: a hole, a flipped face, a far
self-intersection, duplicated coordinates) and a result made from it by the
kinds of edit the surgery makes (faces cut out, a patch with new vertices,
faces flipped or repeated, vertices moved, merged or renumbered).  The full
checks (:func:`mesh_checks`, ``verdict(full=True)``) are the oracle.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.mesh import Mesh
from facelift.geometry.quality import incremental_checks, match_input, mesh_checks, mesh_facts
from facelift.geometry.topology import topology_counts
from facelift.surgery.kinds import FaceKind
from facelift.surgery.verdict import verdict


def _sphere(sub=3, r=1.0, c=(0.0, 0.0, 0.0)):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    return np.asarray(s.vertices, float) + np.asarray(c), np.asarray(s.faces, np.int64)


def _two_spheres():
    """A body and a far-away prop (two components)."""
    V1, F1 = _sphere(3)
    V2, F2 = _sphere(1, 0.3, (3.0, 0.0, 0.0))
    return np.vstack([V1, V2]), np.vstack([F1, F2 + len(V1)])


# ---------------------------------------------------------------- inputs (some broken)

def _input(kind, rng):
    V, F = _two_spheres()
    if kind == "clean":
        pass
    elif kind == "hole":  # an open input: faces missing far from the edits (on the prop)
        F = F[:-3]
    elif kind == "flipped":  # a misoriented face on the prop
        F = F.copy()
        F[-1] = F[-1, ::-1]
    elif kind == "far_intersection":  # the prop's vertex pushed through it
        V = V.copy()
        v = F[-1, 0]
        c = np.array([3.0, 0, 0])
        V[v] = c - 1.3 * (V[v] - c)  # through the far side
    elif kind == "duplicate_coordinates":  # two vertices at one point (not joined)
        V = V.copy()
        V[-1] = V[-2]
    elif kind == "shuffled":  # faces in another order: the result still copies them
        F = F[rng.permutation(len(F))]
    return V, F


# ---------------------------------------------------------------- results (edits near vertex 0's side)

def _near(V, F, centre, radius):
    return np.linalg.norm(V[F].mean(axis=1) - centre, axis=1) < radius


def _edit(kind, V, F, rng):
    """A result made from ``(V, F)``; the changed faces are returned as MASK faces."""
    n = len(V)
    c = V[0] + 0.05 * rng.normal(size=3)
    cut = _near(V, F, c, 0.25 + 0.1 * rng.random())
    if kind == "none":
        return V, F, np.zeros(len(F), bool)
    if kind == "hole":  # faces cut out, hole left open
        return V, F[~cut], np.zeros((~cut).sum(), bool)
    if kind == "patch":  # faces cut out, the hole closed by a fan around a new vertex (exact Euler)
        import facelift.geometry.topology as topo
        Fk = F[~cut]
        loops = topo.boundary_loops(Fk)
        V2, new = V.copy(), []
        for lp in loops:
            p = len(V2)
            V2 = np.vstack([V2, V[lp].mean(axis=0)])
            new += [[lp[i], lp[i - 1], p] for i in range(len(lp))]
        Fn = np.asarray(new, np.int64).reshape(-1, 3)
        # the fan's orientation: that of the shore's faces (boundary half-edges run the other way)
        F2 = np.vstack([Fk, Fn])
        if not topo.is_consistently_oriented(F2):
            F2 = np.vstack([Fk, Fn[:, ::-1]])
        return V2, F2, np.r_[np.zeros(len(Fk), bool), np.ones(len(Fn), bool)]
    if kind == "flip":
        F2 = F.copy()
        F2[cut] = F2[cut][:, ::-1]
        return V, F2, cut
    if kind == "repeat":  # a face twice: three faces on its edges
        i = np.flatnonzero(cut)[0]
        return V, np.vstack([F, F[i]]), np.r_[np.zeros(len(F), bool), True]
    if kind == "move":  # vertices of the region pushed inwards through the surface
        V2 = V.copy()
        vs = np.unique(F[cut])
        V2[vs] = V2[vs] - 1.3 * (V2[vs] - 0.0) * rng.random((len(vs), 1))
        return V2, F, cut
    if kind == "pinch":  # two vertices of the region merged: non-manifold
        vs = np.unique(F[cut])
        a, b = vs[0], vs[-1]
        F2 = np.where(F == b, a, F)
        ok = (F2[:, 0] != F2[:, 1]) & (F2[:, 1] != F2[:, 2]) & (F2[:, 0] != F2[:, 2])
        return V, F2[ok], (F == b).any(axis=1)[ok]
    if kind == "renumber":  # vertices and faces renumbered, a few faces rotated (a rotated face counts as changed)
        p = rng.permutation(n)
        inv = np.argsort(p)
        F2 = inv[F][rng.permutation(len(F))]
        F2[:5] = F2[:5][:, [1, 2, 0]]
        return V[p], F2, np.zeros(len(F2), bool)
    raise AssertionError(kind)


INPUTS = ["clean", "hole", "flipped", "far_intersection", "duplicate_coordinates", "shuffled"]
EDITS = ["none", "hole", "patch", "flip", "repeat", "move", "pinch", "renumber"]


@pytest.mark.parametrize("inp", INPUTS)
def test_incremental_mesh_checks_equal_full(inp):
    rng = np.random.default_rng(INPUTS.index(inp))
    V0, F0 = _input(inp, rng)
    facts = mesh_facts(V0, F0)
    for edit in EDITS:
        for _ in range(2):
            V, F, _ = _edit(edit, V0, F0, rng)
            full = mesh_checks(V, F, self_intersections=False)
            inc, change = incremental_checks(facts, V, F)
            assert inc == full, (inp, edit, {k: (full[k], inc[k]) for k in full if full[k] != inc[k]})
            # the region is small where the edit is: an untouched result is all copies
            if edit == "none" and inp != "duplicate_coordinates":
                assert not change.changed.any() and len(change.removed) == 0
                assert len(change.local) == 0


def test_the_checks_can_fail():
    """The edits do break what they should (the comparison above is not between two trivially clean meshes)."""
    rng = np.random.default_rng(7)
    V0, F0 = _input("clean", rng)
    facts = mesh_facts(V0, F0)
    seen = {}
    for edit in ("hole", "flip", "repeat", "pinch"):
        V, F, _ = _edit(edit, V0, F0, rng)
        seen[edit], _ = incremental_checks(facts, V, F)
    assert not seen["hole"]["closed"] and seen["hole"]["boundary_loops"] >= 1
    assert not seen["flip"]["oriented"]
    assert not seen["repeat"]["edge_manifold"]
    assert not (seen["pinch"]["vertex_manifold"] and seen["pinch"]["edge_manifold"])


def test_topology_counts_add_up():
    """Counts at the dirty vertices (from their faces alone) + counts away from them = counts of the whole."""
    V, F = _input("flipped", np.random.default_rng(0))
    F = np.vstack([F, F[:1]])  # and a non-manifold edge
    n = len(V)
    dirty = np.zeros(n, bool)
    dirty[F[:40].ravel()] = True
    dirty[F[-2]] = True  # the flipped face
    whole = topology_counts(F, n)
    part = topology_counts(F[dirty[F].any(axis=1)], n, dirty)
    rest = topology_counts(F, n, ~dirty)
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    mixed = int((dirty[E[:, 0]] != dirty[E[:, 1]]).sum())  # counted on both sides
    assert whole.edges == len(E) == part.edges + rest.edges - mixed
    assert whole.used == part.used + rest.used == n
    # the flipped face's three edges, and the repeated face's (each runs the same way twice)
    assert whole.misoriented_edges == 6 == part.misoriented_edges
    assert whole.non_manifold_edges == 3 == part.non_manifold_edges
    assert whole.euler_characteristic == n - len(E) + len(F)


def test_match_input_is_exact():
    V, F = _sphere(2)
    facts = mesh_facts(V, F)
    p = np.random.default_rng(1).permutation(len(V))
    vmap, match = match_input(facts, V[p], np.argsort(p)[F])
    assert np.array_equal(vmap, p) and np.array_equal(match, np.arange(len(F)))
    W = V.copy()
    W[3] += 1e-15  # one ulp away is not the same vertex
    vmap, match = match_input(facts, W, F)
    assert vmap[3] == -1 and (match[(F == 3).any(axis=1)] == -1).all() and (match >= 0).sum() == len(F) - 5


def test_match_input_with_claimed_sources_is_the_hash_answer():
    """The surgery's claims of which input vertex each result vertex copies (checked) give the hash lookup's answer."""
    V, F = _sphere(2)
    V = np.vstack([V, V[:1]])  # vertex 0's coordinates twice in the input: the table cannot tell them apart
    F = np.vstack([F, [[len(V) - 1, 1, 2]]])
    facts = mesh_facts(V, F)
    rng = np.random.default_rng(4)
    p = rng.permutation(len(V))
    W, G = V[p].copy(), np.argsort(p)[F]
    W[5] += 1e-12  # moved: a claim that does not hold
    W[7] = V[p[8]]  # moved onto another input vertex: the claim fails, the hash finds the other
    W[9, 0] = -0.0 if V[p[9], 0] == 0.0 else W[9, 0]
    want = match_input(facts, W, G)
    src = p.copy()
    src[[11, 12]] = -1  # unknown
    src[13] = p[14]  # a wrong claim
    got = match_input(facts, W, G, source=src)
    assert np.array_equal(got[0], want[0]) and np.array_equal(got[1], want[1])
    # the duplicate pair, the moved vertex, and 7 and 8 on one input vertex (a copy is one to one)
    assert (want[0] == -1).sum() >= 5 and want[0][7] == want[0][8] == want[0][5] == -1
    with pytest.raises(ValueError, match="source"):
        match_input(facts, W, G, source=src[:-1])


def _verdict_case(inp, edit, seed):
    rng = np.random.default_rng(seed)
    V0, F0 = _input(inp, rng)
    V, F, changed = _edit(edit, V0, F0, rng)
    kind = np.where(changed, FaceKind.MASK, FaceKind.BODY).astype(np.int8)
    if not changed.any():  # the face is somewhere: the faces around vertex 0's side
        kind[np.flatnonzero(_near(V, F, V[0], 0.15))] = FaceKind.MASK
    used = np.unique(F)
    cps = used[:: max(1, len(used) // 7)][:7]
    return Mesh(V0, F0), Mesh(V, F), kind, cps, V[cps]


@pytest.mark.parametrize("inp", INPUTS)
def test_incremental_verdict_agrees(inp):
    agree_all = inp not in ("far_intersection",)  # far input pairs are not looked for incrementally
    for j, edit in enumerate(EDITS):
        body, mesh, kind, cps, cpx = _verdict_case(inp, edit, 100 * INPUTS.index(inp) + j)
        full = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=True)
        inc = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)
        assert inc["valid"] == full["valid"], (inp, edit)
        same = {k for k in full if k not in ("scope", "checked_faces")}
        # folds are looked for incrementally only at changed faces or near the face (far ones are the
        # input's own, copied): the totals may differ, what decides validity may not
        same -= {"folded_pairs", "folded_pairs_input", "folded_pairs_inherited", "folded_pairs_dihedral",
                 "folded_pairs_sheet", "folded_pairs_at"}
        if not agree_all:
            same -= {"self_intersections", "self_intersections_input", "self_intersections_inherited",
                     "self_intersections_from_input"}
        diff = {k: (full[k], inc.get(k)) for k in same if full[k] != inc.get(k)}
        assert not diff, (inp, edit, diff)
        assert inc["self_intersections"] <= full["self_intersections"]


def test_verdicts_fail_and_pass():
    """The verdicts compared above are not all one way: clean edits pass, broken ones fail, in both modes."""
    out = {}
    for edit in ("none", "patch", "move", "hole"):
        body, mesh, kind, cps, cpx = _verdict_case("clean", edit, 3)
        out[edit] = (verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=True)["valid"],
                     verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)["valid"])
    assert out["none"] == (True, True) and out["patch"] == (True, True)
    assert out["hole"] == (False, False)
    body, mesh, kind, cps, cpx = _verdict_case("clean", "move", 3)
    c = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)
    assert c["self_intersections_new"] > 0 and not c["valid"]


def test_far_input_pairs_are_inherited_in_both_modes():
    body, mesh, kind, cps, cpx = _verdict_case("far_intersection", "patch", 5)
    full = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=True)
    inc = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)
    assert full["self_intersections_input"] > 0 and full["self_intersections_new"] == 0
    assert inc["self_intersections_new"] == 0 and inc["valid"] == full["valid"]
    assert inc["checked_faces"] < mesh.n_faces


def test_match_input_more_rows_than_the_table_holds():
    """Needles are sorted in chunks the size of the table's row field: a small input, a larger result."""
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float)
    F = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    facts = mesh_facts(V, F)
    extra = np.random.default_rng(0).random((37, 3)) + 5
    W = np.vstack([extra[:20], V[::-1], extra[20:]])  # the input's vertices in the middle, reversed
    vmap, _ = match_input(facts, W, np.array([[20, 21, 22]]))
    assert np.array_equal(vmap[20:24], [3, 2, 1, 0]) and (np.delete(vmap, range(20, 24)) == -1).all()


def test_demo_verdicts_agree(demo_result):
    """On the demo result the incremental checks give the full checks' report block, key for key."""
    res = demo_result
    body = res.case.body
    cps = np.array([res.landmarks[n] for n in res.case.template.cp_names])
    full = verdict(body, res.mesh, res.face_kind, cps, res.cp_xyz, full=True)
    inc = verdict(body, res.mesh, res.face_kind, cps, res.cp_xyz, full=False)
    assert res.report["checks"]["scope"] == "incremental"
    assert {k: v for k, v in inc.items() if k not in ("scope", "checked_faces")} == \
        {k: v for k, v in full.items() if k != "scope"}
    assert inc["valid"] and inc["checked_faces"] < 0.5 * res.mesh.n_faces


@pytest.mark.parametrize("radius", [0.01, 0.02, 0.1, 0.4])
def test_centroids_near_face_is_points_near_face_of_the_centroids(radius):
    """The outcode prefilter drops only faces that cannot be near: the same answer as forming every centroid,
    also for faces straddling the box and centroids exactly on its edge."""
    from facelift.surgery.verdict import centroids_near_face, points_near_face

    rng = np.random.default_rng(7)
    V = rng.uniform(-1, 1, (3000, 3))
    F = rng.integers(0, len(V), (6000, 3))
    kind = np.zeros(len(F), np.int8)
    kind[:200] = FaceKind.MASK  # the "mask": 200 random faces, a box inside the cube
    result = Mesh(V * 0.3, F)
    # a face whose centroid sits on the grown box's edge, exactly
    M = result.V[np.unique(F[:200])]
    edge = M.max(0) + radius
    V2 = np.vstack([V, [edge, edge + 0.5, edge - 0.5]])
    F2 = np.vstack([F, [[len(V), len(V) + 1, len(V) + 2]]])
    want = points_near_face(V2[F2].mean(axis=1), result, kind, radius)
    got = centroids_near_face(V2, F2, result, kind, radius)
    assert np.array_equal(got, want)
    assert 0 < want.sum() < len(F2)  # some near, some not: the test can tell


@pytest.mark.parametrize("inp", ["clean", "far_intersection", "flipped"])
def test_input_pairs_computed_ahead_give_the_same_verdict(inp):
    """``verdict(body_pairs=input_pairs(body, R))`` with R holding the input region: the same block, key for key;
    with an R that does not hold it, the input is searched again (still the same block)."""
    from facelift.surgery.verdict import input_pairs

    for j, edit in enumerate(("patch", "move", "flip", "pinch")):
        body, mesh, kind, cps, cpx = _verdict_case(inp, edit, 40 + j)
        plain = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False)
        everything = input_pairs(body, np.ones(body.n_faces, bool))
        ahead = verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False, body_pairs=everything)
        assert ahead == plain, (inp, edit)
        few = input_pairs(body, np.arange(body.n_faces) < 3)  # cannot hold the region: ignored
        assert verdict(body, mesh, kind, cps, cpx, near_face=0.3, full=False, body_pairs=few) == plain
    # the pairs of a subset are the superset's filtered, as a search of the subset finds them
    sub = np.zeros(body.n_faces, bool)
    sub[: body.n_faces // 2] = True
    a, b = everything.within(sub), input_pairs(body, sub)
    for x, y in ((a.dihedral, b.dihedral), (a.sheets, b.sheets), (a.intersections, b.intersections)):
        np.testing.assert_array_equal(x, y)
    if inp == "far_intersection":
        assert len(everything.intersections) > 0
