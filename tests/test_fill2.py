"""The fill patches and the lower seam (issue 11): the shore's share of the step, and the fill's invariants.

Fixtures: the sewing fixture of ``test_bridge`` (a coarse icosphere "body" with a polar hole and a finer,
smaller "mask" cap inside it: a 2 mm step), a box with a square hole punched in its top (a planar hole),
an icosphere with a hole.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.quality import mesh_checks
from facelift.geometry.topology import boundary_loops, edges_of
from facelift.surgery import pipeline
from facelift.surgery.holes import adapt_shores, fill_holes, hole_loops
from facelift.surgery.kinds import FaceKind

from test_holes import bridged


def _mask_shore(F, side, cps):
    loop = boundary_loops(F[side == FaceKind.MASK])[0]
    return loop[~np.isin(loop, cps)]


def test_step_share_moves_the_shore_that_share_of_the_step():
    V, F, side, cps = bridged(step=0.02, gap=0.5)
    shore = _mask_shore(F, side, cps)
    full, *_ = adapt_shores(V, F, side, cps, falloff=0.0)
    half, *_ = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.5)
    none, _, _, moved = adapt_shores(V, F, side, cps, falloff=0.0, step_share=0.0)
    np.testing.assert_allclose(half[shore] - V[shore], 0.5 * (full[shore] - V[shore]), atol=1e-12)
    assert not moved[shore].any() and np.array_equal(none, V)
    # the 2 mm step under the body sphere (radius 0.1): halved
    step = 0.1 - np.linalg.norm(V[shore], axis=1)
    left = 0.1 - np.linalg.norm(half[shore], axis=1)
    assert step.min() > 1.9e-3
    np.testing.assert_allclose(left, 0.5 * step, atol=0.15e-3)


def test_step_share_outside_zero_one_is_refused():
    V, F, side, cps = bridged(step=0.02, gap=0.5)
    with pytest.raises(ValueError, match="step_share"):
        adapt_shores(V, F, side, cps, step_share=1.5)


def test_the_pipelines_adapt_options_are_adapt_shores_keywords():
    import inspect

    params = inspect.signature(adapt_shores).parameters
    assert set(pipeline.ADAPT_OPTIONS) <= set(params)
    assert 0.0 <= pipeline.ADAPT_OPTIONS.get("step_share", 1.0) <= 1.0


def _box_with_square_hole():
    """A closed box (2 x 2 x 1) subdivided to edges of 0.25 or less, minus its top's middle faces (a planar hole)."""
    b = trimesh.creation.box(extents=(2.0, 2.0, 1.0))
    V, F = np.asarray(b.vertices), np.asarray(b.faces)
    for _ in range(3):
        V, F = trimesh.remesh.subdivide(V, F)
    c = V[F].mean(axis=1)
    hole = (np.abs(c[:, 2] - 0.5) < 1e-9) & (np.abs(c[:, 0]) < 0.45) & (np.abs(c[:, 1]) < 0.45)
    return np.asarray(V, float), np.asarray(F, np.int64)[~hole]


def _rim_edge(V, F, filled):
    """The median length of the non-patch edges at the patches' rims."""
    rim = np.unique(np.concatenate(hole_loops(F[~filled])))
    E = edges_of(F[~filled])
    E = E[np.isin(E, rim).any(axis=1)]
    return float(np.median(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)))


def test_a_planar_hole_is_filled_flat_closed_and_at_the_rims_size():
    V, F = _box_with_square_hole()
    assert len(hole_loops(F)) == 1
    V2, F2, filled = fill_holes(V, F, refine=True)
    c = mesh_checks(V2, F2)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
    assert c["euler_characteristic"] == 2 and c["self_intersections"] == 0
    assert len(V2) > len(V)  # refined: new vertices inside the hole
    assert np.abs(V2[len(V):, 2] - 0.5).max() < 1e-9  # on the plane
    assert np.abs(V2[len(V):, :2]).max() < 0.45  # inside the hole
    P = F2[filled]
    longest = np.linalg.norm(V2[P[:, [1, 2, 0]]] - V2[P], axis=2).max(axis=1)
    assert np.median(longest) < 2.0 * _rim_edge(V2, F2, filled)


def test_a_hole_in_a_sphere_is_filled_near_the_sphere_and_nearer_than_the_flat_fill():
    s = trimesh.creation.icosphere(3)
    V, F = np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)
    top = int(np.argmax(V[:, 2]))
    ring = np.unique(F[np.isin(F, [top]).any(axis=1)])
    ring = np.unique(F[np.isin(F, ring).any(axis=1)])
    F = F[~np.isin(F, ring).any(axis=1)]  # a hole of three rings round the pole
    V_flat, F_flat, filled_flat = fill_holes(V, F)
    V2, F2, filled = fill_holes(V, F, refine=True)
    c = mesh_checks(V2, F2)
    assert c["closed"] and c["edge_manifold"] and c["oriented"] and c["euler_characteristic"] == 2
    r = np.linalg.norm(V2[len(V):], axis=1)
    assert len(r) > 0 and np.abs(r - 1).max() < 0.02
    # the flat patch sags under the sphere at its middle; the faired one is nearer it
    centre_flat = V_flat[F_flat[filled_flat]].mean(axis=1)
    centre = V2[F2[filled]].mean(axis=1)
    assert np.abs(np.linalg.norm(centre, axis=1) - 1).max() < np.abs(np.linalg.norm(centre_flat, axis=1) - 1).max()
    P = F2[filled]
    longest = np.linalg.norm(V2[P[:, [1, 2, 0]]] - V2[P], axis=2).max(axis=1)
    assert longest.max() < 2.5 * _rim_edge(V2, F2, filled)


# ---------------------------------------------------------------------- the body's shore onto the pyramids' sides


def _cut_grid(angle_deg=20.0, half=0.5):
    """A flat grid (z = 0, spacing 0.1) cut by a square pyramid (apex below, base a square turned by ``angle_deg``):
    ``(V, F, keep, B, loop)``, the kept faces those with no vertex inside the square (a saw-tooth shore)."""
    x = np.linspace(-1.0, 1.0, 21)
    X, Y = np.meshgrid(x, x, indexing="ij")
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    idx = np.arange(X.size).reshape(X.shape)
    a, b, c, d = idx[:-1, :-1].ravel(), idx[1:, :-1].ravel(), idx[1:, 1:].ravel(), idx[:-1, 1:].ravel()
    F = np.vstack([np.column_stack([a, b, c]), np.column_stack([a, c, d])])
    t = np.radians(angle_deg)
    R = np.array([[np.cos(t), -np.sin(t)], [np.sin(t), np.cos(t)]])
    loop2 = np.array([[half, -half], [half, half], [-half, half], [-half, -half]]) @ R.T
    loop = np.column_stack([loop2, np.zeros(4)])
    local = V[:, :2] @ R  # the square's own frame
    inside = (np.abs(local) < half).all(axis=1)
    keep = ~inside[F].any(axis=1)
    return V, F, keep, np.array([0.0, 0.0, -1.0]), loop


def _to_square(P, loop):
    A, B = loop, np.roll(loop, -1, axis=0)
    AB = B - A
    t = np.clip(np.einsum("skj,kj->sk", P[:, None] - A[None], AB) / np.einsum("kj,kj->k", AB, AB), 0, 1)
    return np.linalg.norm(A[None] + t[..., None] * AB[None] - P[:, None], axis=2).min(axis=1)


def test_straighten_shore_moves_the_shore_along_the_surface_onto_the_pyramids_sides():
    from facelift.geometry.mesh import face_normals
    from facelift.surgery.cut import straighten_shore

    V, F, keep, B, loop = _cut_grid()
    shore = np.unique(boundary_edges_of(F[keep], F))
    before = _to_square(V[shore], loop)
    assert before.mean() > 0.02  # a saw-tooth: up to an edge (0.1) outside the square
    V2, moved = straighten_shore(V, F, keep, B, loop, max_move=1.0)
    after = _to_square(V2[shore], loop)
    assert after.mean() < 0.5 * before.mean()
    assert np.abs(V2[:, 2]).max() < 1e-12  # along the surface (the plane z = 0)
    assert not moved[np.setdiff1d(np.arange(len(V)), shore)].any()  # only the shore (not the grid's own border)
    assert (face_normals(V2, F[keep])[:, 2] > 0).all()  # no kept face turned over
    # at most max_move of the vertex's mean edge (0.1 to 0.14 here)
    V3, _ = straighten_shore(V, F, keep, B, loop, max_move=0.2)
    assert np.linalg.norm(V3 - V, axis=1).max() <= 0.2 * 0.1415 + 1e-12
    V4, moved4 = straighten_shore(V, F, keep, B, loop, max_move=0.0)
    assert np.array_equal(V4, V) and not moved4.any()


def boundary_edges_of(Fk, F):
    """The edges of ``Fk``'s border that are not ``F``'s own border (the cut's shore)."""
    from facelift.geometry.topology import boundary_edges

    be, outer = boundary_edges(Fk), boundary_edges(F)
    n = int(F.max()) + 1
    return be[~np.isin(np.sort(be, 1) @ [n, 1], np.sort(outer, 1) @ [n, 1])]


def test_a_split_bridge_never_runs_along_the_shore_the_mask_s_way():
    """bridge._split_bridge at a CP's neighbour along the mask shore: its triangle may use that shore edge only the
    other way round; the mask's own direction made two faces share a directed edge (the surface folded over, the
    fill's boundary did not close: midpoint refinement of the test's ellipsoid hull met it)."""
    from facelift.surgery.bridge import _split_bridge

    V = np.array([[0.0, 0.0, 0.0],    # 0: the CP c
                  [1.0, 0.0, 0.0],    # 1
                  [0.0, 1.0, 0.0],    # 2
                  [0.5, 0.02, 0.0],   # 3: a shore vertex next to c, nearly on the ray c -> 1
                  [0.02, 0.5, 0.0],   # 4: the same by the ray c -> 2
                  [-1.0, -1.0, 0.0]])
    n = np.array([0.0, 0.0, 1.0])
    found = 0
    for b1, b0 in ((1, 2), (2, 1)):
        for shore in (np.array([0, 3, 5, 4]), np.array([4, 5, 3, 0])):
            fwd = {(int(shore[i]), int(shore[(i + 1) % len(shore)])) for i in range(len(shore))}
            tris = _split_bridge(V, 0, b1, b0, (3, 4), n, np.radians(12.0), shore)
            if tris is None:
                continue
            found += 1
            for t in tris:
                assert not any((t[k], t[(k + 1) % 3]) in fwd for k in range(3)), (b1, b0, shore, tris)
    assert found >= 1  # a split is still made where it is consistent


@pytest.mark.parametrize("deform, paper", [("pyramids", True), ("pyramids_hull", False)])
def test_the_papers_method_keeps_the_papers_shore_adaptation(mini_case, monkeypatch, deform, paper):
    """`--deform pyramids` is the paper: its shore moves all the way (adapt_shores' defaults), not halfway."""
    from facelift.io.case import load_case
    from facelift.surgery import holes, pipeline

    seen = {}

    class _Stop(Exception):
        pass

    def spy(*a, **k):
        seen.update(k)
        raise _Stop

    monkeypatch.setattr(holes, "adapt_shores", spy)
    with pytest.raises(_Stop):
        pipeline.run(load_case(mini_case), deform=deform, silhouette=False, stereo=False)
    if paper:
        assert "step_share" not in seen and "falloff" not in seen
    else:
        assert seen["step_share"] == pipeline.ADAPT_OPTIONS["step_share"] < 1
