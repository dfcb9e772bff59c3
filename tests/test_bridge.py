"""Tests for facelift.surgery.bridge, and the whole sewing chain bridge -> adapt_shores -> fill_holes.

Fixture (``sew_fixture``): an icosphere (4 subdivisions, radius 0.1 m, edges
about 7.8 mm) as the closed "body" with a polar cap cut away, and a finer
icosphere (5 subdivisions, edges about 3.9 mm) of a slightly smaller radius
(the "step") cut to a smaller cap as the "mask", leaving a gap.  External CPs
are mask-shore vertices snapped onto the uncut body surface; some lose their
mask faces (they must then be bridged to both shores).
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.quality import mesh_checks
from facelift.surgery.bridge import attach_cps, bridge, shore_loops
from facelift.surgery.kinds import FaceKind
from facelift.errors import SurgeryError
from facelift.surgery.holes import adapt_shores, fill_holes, surviving_faces
from facelift.geometry.topology import boundary_loops, is_consistently_oriented, is_edge_manifold


def sew_fixture(*, step=0.01, gap=0.3, n_cp=10, drop=(2, 5, 8), theta_b=0.6, radius=0.1, body_sub=4, mask_sub=5):
    """Merged (V, F, face_side, cps) for the sewing stages.

    ``step``: mask radius is ``radius * (1 - step)``.  ``gap``: the mask cap
    is smaller than the body hole by ``gap`` coarse edge lengths (the real
    gap is 0-1 edge more, as the cut follows the triangles).  ``drop``: CPs
    (positions in the CP list) whose mask faces are removed.
    """
    R = radius
    body = trimesh.creation.icosphere(body_sub, radius=R)
    mask = trimesh.creation.icosphere(mask_sub, radius=R * (1 - step))
    Vb, Fb = np.asarray(body.vertices), np.asarray(body.faces, np.int64)
    Vm, Fm = np.asarray(mask.vertices), np.asarray(mask.faces, np.int64)
    eb = np.linalg.norm(Vb[Fb[:, 0]] - Vb[Fb[:, 1]], axis=1).mean()
    ang_b = np.arccos(np.clip(Vb[:, 2] / np.linalg.norm(Vb, axis=1), -1, 1))
    ang_m = np.arccos(np.clip(Vm[:, 2] / np.linalg.norm(Vm, axis=1), -1, 1))
    theta_m = theta_b - gap * eb / R
    Fb = Fb[~(ang_b[Fb] < theta_b).any(1)]
    Fm = Fm[(ang_m[Fm] < theta_m).all(1)]
    nb = len(Vb)
    V = np.vstack([Vb, Vm])
    Fm = Fm + nb
    loop = boundary_loops(Fm)
    assert len(loop) == 1
    loop = loop[0]
    cps = loop[np.linspace(0, len(loop), n_cp, endpoint=False).astype(int)]
    cp_pos, _, _ = body.nearest.on_surface(V[cps])
    V[cps] = cp_pos
    drop_cp = cps[list(drop)] if len(drop) else np.zeros(0, np.int64)
    Fm = Fm[~np.isin(Fm, drop_cp).any(1)]
    F = np.vstack([Fb, Fm])
    side = np.r_[np.full(len(Fb), FaceKind.BODY, np.int8), np.full(len(Fm), FaceKind.MASK, np.int8)]
    return V, F, side, cps


def sew(V, F, side, cps, **fill):
    FB, status = bridge(V, F, side, cps)
    F1 = np.vstack([F, FB])
    s1 = np.r_[side, np.full(len(FB), FaceKind.BRIDGE, np.int8)]
    V2, F2, vmap, moved = adapt_shores(V, F1, s1, cps)
    V3, F3, filled = fill_holes(V2, F2, **fill)
    return dict(FB=FB, status=status, F1=F1, s1=s1, V2=V2, F2=F2, vmap=vmap, moved=moved, V3=V3, F3=F3, filled=filled)


def signed_area_xy(V, loop):
    P = V[loop][:, :2]
    return 0.5 * np.sum(P[:, 0] * np.roll(P[:, 1], -1) - np.roll(P[:, 0], -1) * P[:, 1])


def test_shore_loops_orientation():
    V, F, side, cps = sew_fixture()
    vs = -np.ones(len(V), np.int8)
    vs[np.unique(F[side == FaceKind.BODY])] = 0
    vs[np.unique(F[side == FaceKind.MASK])] = 1
    vs[cps] = 1
    body_loop, mask_loop = shore_loops(F, vs)
    assert np.all(vs[body_loop] == 0) and np.all(vs[mask_loop] == 1)
    # seen from outside (+z, the cap is at the north pole): body shore clockwise, mask shore counter-clockwise
    assert signed_area_xy(V, body_loop) < 0 < signed_area_xy(V, mask_loop)
    assert 40 <= len(body_loop) <= 60 and len(mask_loop) > len(body_loop)


def test_bridge_fixture():
    V, F, side, cps = sew_fixture()
    V0, F0 = V.copy(), F.copy()
    FB, st = bridge(V, F, side, cps)
    assert np.array_equal(V, V0) and np.array_equal(F, F0)  # pure
    # every CP lacks the body; three lack the mask too
    assert not st["in_body"].any()
    assert st["in_mask"].sum() == len(cps) - 3
    assert len(FB) >= len(cps) + 3
    assert np.all(np.isin(FB, cps).sum(axis=1) == 1)  # each bridge holds exactly one CP
    assert np.all(st["body_edge"] >= 0)
    assert np.all((st["mask_edge"][:, 0] >= 0) == ~st["in_mask"])
    assert st["spoke"].all() and sorted(st["order"].tolist()) == list(range(len(cps)))
    assert np.nanmin(st["bridge_min_angle_deg"]) > 10
    F1 = np.vstack([F, FB])
    assert is_edge_manifold(F1) and is_consistently_oriented(F1)
    # the order does not depend on the order of the CP list
    perm = np.random.default_rng(0).permutation(len(cps))
    FB2, _ = bridge(V, F, side, cps[perm])
    key = lambda T: sorted(map(tuple, np.sort(T, axis=1).tolist()))
    assert key(FB) == key(FB2)


@pytest.mark.parametrize(
    "kw",
    [
        dict(),
        dict(gap=0.0, step=0.005, drop=()),
        dict(gap=1.0, step=0.02, n_cp=12, drop=(1, 3, 5)),
        dict(gap=2.0, step=0.015, n_cp=8, drop=(0, 4), theta_b=0.9),
        dict(gap=0.0, step=0.02, n_cp=8, drop=(1, 3, 5), theta_b=0.9),
    ],
)
def test_sewing_closes_the_surface(kw):
    V, F, side, cps = sew_fixture(**kw)
    r = sew(V, F, side, cps)
    V3, F3 = r["V3"], r["F3"]
    c = mesh_checks(V3, F3)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"], c
    assert c["euler_characteristic"] == 2 and c["genus"] == 0 and c["components"] == 1, c
    assert c["degenerate_faces_area"] == 0 and c["degenerate_faces_angle"] == 0, c
    assert c["self_intersections"] == 0, c
    assert c["min_angle_deg"] > 5.0, c
    # CP indices stay valid, positions unchanged, and they are part of the surface
    assert np.array_equal(r["vmap"][cps], cps)
    assert np.array_equal(V3[cps], V[cps])
    assert np.all(np.isin(cps, F3))
    # the body is untouched
    body_v = np.unique(F[side == FaceKind.BODY])
    assert np.array_equal(V3[body_v], V[body_v])
    # the step is gone: the mask shore lies on the body sphere within the body's chord sag
    mask_loop = boundary_loops(F[side == FaceKind.MASK])[0]
    mask_loop = mask_loop[~np.isin(mask_loop, cps)]
    dev = np.abs(np.linalg.norm(V3[r["vmap"][mask_loop]], axis=1) - 0.1)
    assert dev.max() < 0.15e-3 < kw.get("step", 0.01) * 0.1


def test_sewing_with_refinement():
    V, F, side, cps = sew_fixture()
    r = sew(V, F, side, cps, refine=True)
    c = mesh_checks(r["V3"], r["F3"])
    assert c["closed"] and c["oriented"] and c["edge_manifold"] and c["euler_characteristic"] == 2
    assert c["self_intersections"] == 0
    assert len(r["V3"]) > len(V)
    assert np.array_equal(r["V3"][: len(V)], r["V2"])  # original vertices first, unchanged


def test_cp_on_a_surviving_body_face_is_refused():
    V, F, side, cps = sew_fixture(gap=-0.5)
    with pytest.raises(SurgeryError, match="surviving body face"):
        bridge(V, F, side, cps)


def test_too_few_cps_and_bad_shores():
    V, F, side, cps = sew_fixture()
    with pytest.raises(SurgeryError, match="at least 2"):
        bridge(V, F, side, cps[:1])
    # a second hole in the body: two body loops
    fb = np.flatnonzero(side == FaceKind.BODY)
    keep = np.ones(len(F), bool)
    keep[fb[len(fb) // 2]] = False
    with pytest.raises(SurgeryError, match="body has 2 boundary loops"):
        bridge(V, F[keep], side[keep], cps)


def test_surviving_faces_helper():
    F = np.array([[0, 1, 2], [2, 1, 3], [0, 4, 5], [4, 5, 6]])
    vm = np.arange(7)
    vm[3] = 0  # face 1 becomes (2, 1, 0): the opposite copy of face 0 -> both dropped
    vm[6] = 0  # face 3 becomes (4, 5, 0): the same orientation as face 2 -> the later copy dropped
    assert surviving_faces(F, vm).tolist() == [False, False, True, False]
    vm = np.arange(7)
    vm[1] = 2  # faces 0 and 1 collapse
    assert surviving_faces(F, vm).tolist() == [False, False, True, True]


def test_attach_cps_on_the_body_shore():
    V, F, side, cps = sew_fixture(gap=0.0, drop=(5,))
    body_loop = boundary_loops(F[side == FaceKind.BODY])[0]
    V = V.copy()
    # CP 0 exactly on a body-shore vertex, CP 5 (no mask faces) on a shore vertex, CP 2 on a shore edge
    d = np.linalg.norm(V[body_loop][None] - V[cps][:, None], axis=2)
    k0, k5 = int(np.argmin(d[0])), int(np.argmin(d[5]))
    V[cps[0]] = V[body_loop[k0]]
    V[cps[5]] = V[body_loop[k5]]
    k2 = int(np.argmin(d[2]))
    V[cps[2]] = 0.5 * (V[body_loop[k2]] + V[body_loop[(k2 + 1) % len(body_loop)]])
    # without attaching, a bridge there would be degenerate
    with pytest.raises(SurgeryError, match="attach_cps"):
        bridge(V, F, side, cps)
    F0, s0, vmap = attach_cps(V, F, side, cps)
    assert vmap[body_loop[k0]] == cps[0] and vmap[body_loop[k5]] == cps[5]
    assert (vmap != np.arange(len(V))).sum() == 2
    assert len(F0) == len(F) + 1 and np.all(s0[len(F):] == 0)  # one split face
    assert np.all(np.isin(cps[[0, 2, 5]], F0[s0 == 0]))
    assert is_edge_manifold(F0) and is_consistently_oriented(F0)
    FB, st = bridge(V, F0, s0, cps)
    assert st["in_body"][[0, 2, 5]].all() and not st["in_body"][[1, 3, 4]].any()
    assert np.all(st["body_edge"][[0, 2, 5]] == -1)  # no body bridge for them
    assert np.all(st["mask_edge"][5] >= 0)  # the one without mask faces still needs a mask bridge
    r_V2, r_F2, _, _ = adapt_shores(V, np.vstack([F0, FB]), np.r_[s0, np.full(len(FB), FaceKind.BRIDGE, np.int8)], cps)
    V3, F3, _ = fill_holes(r_V2, r_F2)
    c = mesh_checks(V3, F3)
    assert c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"], c
    assert c["euler_characteristic"] == 2 and c["self_intersections"] == 0 and c["degenerate_faces_angle"] == 0, c
    assert np.array_equal(V3[cps], V[cps])


def test_nearest_centroids_match_a_kd_tree():
    from scipy.spatial import cKDTree

    from facelift.surgery.bridge import _nearest_centroids

    rng = np.random.default_rng(4)
    V = rng.random((300, 3))
    F = rng.integers(0, 300, (500, 3))
    Q = rng.random((7, 3))
    got = _nearest_centroids(V, F, Q, 8)
    _, ref = cKDTree(V[F].mean(axis=1)).query(Q, k=8)
    assert np.array_equal(got, ref)
