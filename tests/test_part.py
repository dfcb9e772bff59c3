"""The trial's hand at the chin (session 10): the verdict's Euler expectation, one measure of "near the face"
for self-intersecting pairs, and a body part removed with the face (facelift.surgery.verdict)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest

from facelift.api import failed_checks
from facelift.geometry.mesh import Mesh
from facelift.geometry.topology import euler_characteristic
from facelift.surgery.kinds import FaceKind
from facelift.surgery.verdict import (
    pair_crossings,
    pairs_near_face,
    put_in,
    removed_beyond_face,
    removed_part,
    removed_region,
    verdict,
    where_on_body,
)


def torus(nu=24, nv=12, R=1.0, r=0.35):
    """A closed torus (genus 1, chi 0) of ``2 nu nv`` faces, oriented outward; vertex ``i * nv + j``."""
    u = 2 * np.pi * np.arange(nu) / nu
    v = 2 * np.pi * np.arange(nv) / nv
    U, W = np.meshgrid(u, v, indexing="ij")
    V = np.stack([(R + r * np.cos(W)) * np.cos(U), (R + r * np.cos(W)) * np.sin(U), r * np.sin(W)], -1).reshape(-1, 3)
    i, j = np.meshgrid(np.arange(nu), np.arange(nv), indexing="ij")
    a, b = i * nv + j, ((i + 1) % nu) * nv + j
    c, d = ((i + 1) % nu) * nv + (j + 1) % nv, i * nv + (j + 1) % nv
    F = np.concatenate([np.stack([a, b, c], -1).reshape(-1, 3), np.stack([a, c, d], -1).reshape(-1, 3)])
    return V, F, nv


def patch_faces(F, nv, cells=3):
    """The faces of a ``cells x cells`` patch on the torus's outer equator (a disk)."""
    nu = len(F) // (2 * nv)
    i, j = np.meshgrid(np.arange(cells), (np.arange(cells) - cells // 2) % nv, indexing="ij")
    cell = (i * nv + j).ravel()
    return np.concatenate([cell, cell + nu * nv])


def lens(V, F, keep):
    """The patch ``F[keep]`` closed by a fan from an apex behind it: a sphere (chi 2); the fan's faces last."""
    from facelift.geometry.topology import boundary_edges

    P = F[keep]
    be = boundary_edges(P)
    loop = np.unique(be)
    apex = V[loop].mean(axis=0) * 0.9  # towards the torus's centre: behind the bulging patch
    Va = np.vstack([V, apex])
    fan = np.c_[be[:, 1], be[:, 0], np.full(len(be), len(V))]
    return Va, np.vstack([P, fan]), len(P)


def run_verdict(body, mesh, kind, cps, *, full):
    cp = np.asarray(cps)
    return verdict(body, mesh, np.asarray(kind, np.int8), cp, mesh.V[cp], full=full, near_face=0.05)


@pytest.mark.parametrize("full", [False, True])
def test_a_handle_in_the_removed_region_is_expected_to_go(full):
    # the body: a torus (chi 0); the surgery removes all but a disk (the removed region carries the
    # handle) and puts a disk in: a sphere (chi 2), which is what the removal makes expected
    V, F, nv = torus()
    keep = patch_faces(F, nv)
    Va, Fr, n_kept = lens(V, F, keep)
    kind = np.r_[np.full(n_kept, FaceKind.BODY), np.full(len(Fr) - n_kept, FaceKind.MASK)]
    body, mesh = Mesh(V, F), Mesh(Va, Fr)
    c = run_verdict(body, mesh, kind, [len(V), Fr[-1, 0], Fr[-1, 1]], full=full)
    assert euler_characteristic(F) == 0 and c["euler_characteristic"] == 2
    assert c["input_euler_characteristic"] == 0
    assert c["expected_euler_characteristic"] == 2
    assert c["removed_region"]["handles"] == 1 and c["removed_region"]["boundary_loops"] == 1
    assert c["put_in"]["handles"] == 0 and c["put_in"]["shore_loops"] == 1
    assert c["valid"], failed_checks(c)


@pytest.mark.parametrize("full", [False, True])
def test_a_sewing_that_makes_a_handle_fails(full):
    # the body: the lens (a sphere); the surgery removes its fan (a disk) and puts in the rest of the torus
    # (a disk with a handle): chi 0 where one disk put in leaves 2
    V, F, nv = torus()
    keep = patch_faces(F, nv)
    Va, Fl, _ = lens(V, F, keep)
    rest = np.setdiff1d(np.arange(len(F)), keep)
    Fr = np.vstack([F[keep], F[rest]])
    kind = np.r_[np.full(len(keep), FaceKind.BODY), np.full(len(rest), FaceKind.MASK)]
    body, mesh = Mesh(Va, Fl), Mesh(V, Fr)
    c = run_verdict(body, mesh, kind, F[rest[:3], 0], full=full)
    assert c["euler_characteristic"] == 0 and c["input_euler_characteristic"] == 2
    assert c["expected_euler_characteristic"] == 2
    assert c["put_in"]["handles"] == 1
    assert not c["valid"]
    msg = " ".join(failed_checks(c))
    assert "Euler characteristic 0, expected 2" in msg and "1 handle the surgery made" in msg


def test_one_patch_joining_two_shore_loops_is_a_handle():
    # a sphere-like tube: two disks kept as body, the cylinder between them put in: chi(P) = 0 on 2 loops
    _, F, _ = torus(nu=12, nv=8)
    # cut the torus open into a tube: faces of rings 0 and 6 are the "body" caps' stand-ins (annuli)
    ring = np.arange(len(F)) % (12 * 8) // 8
    body_faces = (ring == 0) | (ring == 6)
    P = put_in(F, np.where(body_faces, FaceKind.BODY, FaceKind.MASK))
    assert P.shore_loops == 4 and P.euler_characteristic == 0 and P.handles == 2


def test_removed_region_counts_handles_and_loops():
    _, F, nv = torus()
    keep = patch_faces(F, nv)
    rest = np.setdiff1d(np.arange(len(F)), keep)
    g = removed_region(F, rest)
    assert (g.faces, g.euler_characteristic, g.boundary_loops, g.handles, g.closed_components) == (len(rest), -1, 1, 1, 0)
    g = removed_region(F, keep)  # the disk itself
    assert (g.euler_characteristic, g.boundary_loops, g.handles) == (1, 1, 0)
    g = removed_region(F, np.arange(len(F)))  # a whole closed piece
    assert g.closed_components == 1 and g.handles == 1 and g.boundary_loops == 0


def test_pair_crossings_at_the_shared_segment():
    # triangle 0 in z = 0; triangle 1 vertical, crossing it along x in [0.2, 0.6] at y = 0.2
    V = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0.2, 0.2, -1], [0.2, 0.2, 1], [2, 0.2, 0]], float)
    F = np.array([[0, 1, 2], [3, 4, 5]])
    P, ok = pair_crossings(V, F, [[0, 1]])
    pts = P[0][ok[0]]
    assert len(pts) >= 2
    assert np.allclose(pts[:, 2], 0) and np.allclose(pts[:, 1], 0.2)
    assert pts[:, 0].min() == pytest.approx(0.2) and pts[:, 0].max() == pytest.approx(0.8)


def test_pairs_near_face_measures_the_crossing_not_a_corner():
    # a long sliver with a corner at the face (origin) crossing a triangle 6 cm away: 6 cm from the face
    face = Mesh(np.array([[0, 0, 0], [0.001, 0, 0], [0, 0.001, 0]], float), np.array([[0, 1, 2]]))
    kind = np.array([FaceKind.MASK], np.int8)
    V = np.array([[0, 0, 0.0], [0.12, 0.001, 0], [0.12, -0.001, 0],  # the sliver along x, a corner at the face
                  [0.06, -0.01, -0.01], [0.06, 0.01, -0.01], [0.06, 0, 0.01]], float)  # across it at x = 6 cm
    F = np.array([[0, 1, 2], [3, 4, 5]])
    near, d = pairs_near_face(V, F, [[0, 1]], face, kind, 0.03)
    assert not near[0] and d[0] == pytest.approx(0.06, abs=2e-3)
    near, d = pairs_near_face(V, F, [[0, 1]], face, kind, 0.07)
    assert near[0]
    assert where_on_body([[0, 0, -0.05]], face, kind, up=[0, 0, 1]) == ["below the chin"]


def test_removed_beyond_face_measures_depth_in_front():
    # the face: a unit-ish square at z = 0 facing +z; removed points 1 cm and 8 cm in front of it, one behind
    MV = np.array([[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]], float)
    MF = np.array([[0, 1, 2], [0, 2, 3]])
    P = np.array([[0, 0, 0.01], [0.02, 0, 0.08], [0, 0, -0.02], [0.2, 0, 0.01], [0.05, 0.05, 0.05]])
    d, beside = removed_beyond_face(P, MV, MF)
    assert d[:3] == pytest.approx([0.01, 0.08, -0.02])
    assert beside.tolist() == [False, False, False, True, False]  # the fourth is beyond the face's edge
    assert d[3] == pytest.approx(np.hypot(0.1, 0.01))


def test_removed_part_counts_only_what_is_in_front():
    MV = np.array([[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]], float)
    MF = np.array([[0, 1, 2], [0, 2, 3]])
    # removed faces: a triangle 8 cm in front of the face, one 8-9 cm beside it; a kept one
    V = np.array([[0, 0, 0.08], [0.01, 0, 0.08], [0, 0.01, 0.08],
                  [0.18, 0, 0], [0.19, 0, 0], [0.18, 0.01, 0], [1, 1, 1], [1.1, 1, 1], [1, 1.1, 1]], float)
    F = np.array([[0, 1, 2], [3, 4, 5], [6, 7, 8]])
    out = removed_part(V, F, np.array([False, False, True]), MV, MF)
    assert out["vertices"] == 6 and out["beyond_face"] == 3
    assert out["in_front_mm_max"] == pytest.approx(80.0) and out["distance_mm_max"] == pytest.approx(90.0)  # the beside one, not counted


def _sphere_and_two_tets(shift_b=(0.003, 0.003, 0.003)):
    """An icosphere (r 10 cm) and two interpenetrating 1 cm tetrahedra 2 cm above its top: crossing pairs near the cap."""
    import trimesh

    m = trimesh.creation.icosphere(3, radius=0.1)
    V, F = np.array(m.vertices), np.asarray(m.faces, np.int64)
    tv = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 0], [0, 0, 1]], float) * 0.01 + [0, 0, 0.12]
    tf = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]])
    V = np.vstack([V, tv, tv + shift_b])
    n = len(m.vertices)
    F = np.vstack([F, tf + n, tf + n + 4])
    c = V[F].mean(axis=1)
    kind = np.where((c[:, 2] > 0.07) & (np.arange(len(F)) < len(m.faces)), FaceKind.MASK, FaceKind.BODY).astype(np.int8)
    return V, F, kind


@pytest.mark.parametrize("full", [False, True])
def test_the_inputs_own_unchanged_pairs_near_the_face_are_reported_not_failed(full):
    V, F, kind = _sphere_and_two_tets()
    body = Mesh(V, F)
    cps = np.unique(F[kind == FaceKind.MASK])[:3]
    c = verdict(body, body, kind, cps, V[cps], full=full, up=[0, 0, 1])
    assert c["self_intersections_input"] > 0 and c["self_intersections_input_near_face"] == c["self_intersections_input"]
    assert c["self_intersections_inherited_near_face"] == c["self_intersections"] > 0
    assert c["self_intersections_near_face"] == 0 and c["self_intersections_new"] == 0
    lo, hi = c["self_intersections_inherited_near_face_cm"]
    assert 1.0 < lo <= hi < 3.0
    assert c["self_intersections_inherited_near_face_where"] == ["above the forehead"]
    assert c["valid"], failed_checks(c)
    # the same crossing with one tetrahedron moved by the surgery (10 um): the surgery's, near the face: fails
    W = V.copy()
    W[-4:] += 1e-5
    c = verdict(body, Mesh(W, F), kind, cps, V[cps], full=full, up=[0, 0, 1])
    assert c["self_intersections_near_face"] > 0 and not c["valid"]
    assert any("within 3 cm of the face (with a face the surgery made or moved)" in s for s in failed_checks(c))


def _strip(n, x0, z):
    """A strip of ``2 n`` triangles along x from ``x0`` at height ``z`` (vertices 2 per column)."""
    x = x0 + 0.01 * np.arange(n + 1)
    V = np.stack([np.repeat(x, 2), np.tile([0.0, 0.01], n + 1), np.full(2 * (n + 1), z)], -1)
    i = 2 * np.arange(n)
    F = np.concatenate([np.stack([i, i + 2, i + 1], -1), np.stack([i + 1, i + 2, i + 3], -1)])
    return V, F


def test_faces_in_front_need_every_corner_far_in_front_of_the_face():
    from facelift.surgery.cut import faces_in_front

    MV = np.array([[-0.1, -0.1, 0], [0.1, -0.1, 0], [0.1, 0.1, 0], [-0.1, 0.1, 0]], float)
    MF = np.array([[0, 1, 2], [0, 2, 3]])
    V = np.array([[0, 0, 0.08], [0.01, 0, 0.08], [0, 0.01, 0.08],  # 8 cm in front
                  [0, 0, 0.03], [0.01, 0, 0.08], [0, 0.01, 0.08],  # a corner at 3 cm
                  [0.2, 0, 0.08], [0.21, 0, 0.08], [0.2, 0.01, 0.08]], float)  # beyond the face's edge
    F = np.arange(9).reshape(3, 3)
    assert faces_in_front(V, F, np.ones(3, bool), MV, MF, depth=0.06).tolist() == [True, False, False]
    assert faces_in_front(V, F, np.array([False, True, True]), MV, MF, depth=0.06).tolist() == [False] * 3


def test_keep_parts_in_front_restores_only_islands_that_reach_in_front():
    from facelift.surgery.cut import keep_parts_in_front

    Va, Fa = _strip(4, 0.0, 0.0)  # the regular part
    Vb, Fb = _strip(4, 1.0, 0.0)  # an island in front of the face
    _, Fc = _strip(4, 2.0, 0.0)  # an island that is not
    F = np.vstack([Fa, Fb + len(Va), Fc + len(Va) + len(Vb)])
    m = len(Fa)
    regular = np.r_[np.ones(m, bool), np.zeros(2 * m, bool)]
    keep_cut = np.ones(3 * m, bool)
    front = np.zeros(3 * m, bool)
    front[m + 3] = True
    out = keep_parts_in_front(F, keep_cut, regular, front)
    assert out.tolist() == [True] * (2 * m) + [False] * m
    # an island sharing a vertex with the regular part would join them at a vertex: its faces there go
    F2 = F.copy()
    F2[m:2 * m][F2[m:2 * m] == len(Va)] = 2 * 4 + 1  # the island's first vertex is the regular strip's last
    out = keep_parts_in_front(F2, keep_cut, regular, front)
    at = np.isin(F2, [2 * 4 + 1]).any(axis=1)
    assert not out[m:2 * m][at[m:2 * m]].any() and out[m:2 * m][~at[m:2 * m]].any()


def _demo_with_a_prop(length=0.12, radius=0.012):
    """The demo with a closed tube (a prop, a finger) grown out of the body at the nose, 12 cm along the face's forward."""
    import dataclasses
    from pathlib import Path

    from facelift.geometry.topology import boundary_loops
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    case = load_case(Path(__file__).resolve().parents[1] / "examples" / "demo" / "case.json")
    tri = triangulate_case(case)
    P = np.asarray(tri.X)
    nose = P[list(tri.names).index("nose_tip")]
    fwd = (nose - P.mean(axis=0)) / np.linalg.norm(nose - P.mean(axis=0))
    V, F = case.body.V, case.body.F
    at = V[np.argmin(np.linalg.norm(V - nose, axis=1))]
    disk = np.linalg.norm(V[F].mean(axis=1) - at, axis=1) < radius
    (L,) = boundary_loops(F[disk])
    m, K, n = len(L), 8, len(V)
    rings = [L] + [n + k * m + np.arange(m) for k in range(K)]
    Vt = [V[L] + fwd * (length * (k + 1) / K) for k in range(K)] + [(V[L].mean(axis=0) + fwd * (length + 0.005))[None]]
    j, jn = np.arange(m), (np.arange(m) + 1) % m
    Ft = [F[~disk]]
    for a, b in itertools.pairwise(rings):
        Ft += [np.c_[a[j], a[jn], b[jn]], np.c_[a[j], b[jn], b[j]]]
    Ft.append(np.c_[rings[-1][j], rings[-1][jn], np.full(m, n + K * m)])
    body = Mesh(np.vstack([V] + Vt), np.vstack(Ft))
    return dataclasses.replace(case, body=body), body.V[-1]


@pytest.mark.parametrize("keep", [True, False, "pyramids"])
def test_a_prop_touching_the_face_is_kept_or_told(keep, monkeypatch):
    """KEEP_IN_FRONT keeps it; 0, or the paper's deformer (review: `--deform pyramids` must stay the paper's cut),
    removes it with the face and says so."""
    import warnings

    from facelift.surgery import pipeline

    case, tip = _demo_with_a_prop()
    if keep is False:
        monkeypatch.setattr(pipeline, "KEEP_IN_FRONT", 0.0)
    with warnings.catch_warnings(record=True) as w:
        warnings.simplefilter("always")
        res = pipeline.run(case, deform="pyramids") if keep == "pyramids" else pipeline.run(case)
    keep = keep is True
    told = [str(x.message) for x in w if str(x.message).startswith("cut: a part in front of the face")]
    c, rem = res.report["checks"], res.report["removed_with_face"]
    assert c["valid"], failed_checks(c)
    has_tip = bool(np.any(np.all(res.mesh.V == tip, axis=1)))
    if keep:  # the tube beyond 6 cm stays, cut where it met the face and closed: a component of its own
        assert has_tip and rem["kept_in_front_parts"] == 1 and rem["kept_in_front_faces"] > 100
        assert c["components"] == c["expected_components"] == 2
        assert len(told) == 1 and "was kept" in told[0]
    else:  # the paper's cut: the tube goes with the face, and the run says so
        assert not has_tip and rem["beyond_face"] > 50 and rem["in_front_mm_max"] > 100
        assert c["components"] == c["expected_components"] == 1
        assert len(told) == 1 and "was removed with the face" in told[0]


@pytest.mark.parametrize("full", [False, True])
def test_the_euler_check_compares_with_the_input_a_body_handle_or_a_stray_piece_fails(full):
    """Review: the put-in form (chi(result) - chi(put in) + disks) called a handle made in the body part, and a stray
    closed piece of mask faces, valid. The expectation is the input's less what the cut removed plus its disks."""
    V, F, nv = torus()
    keep = patch_faces(F, nv)
    Va, Fl, _ = lens(V, F, keep)  # the body: a sphere (chi 2)
    nothing = removed_region(Fl, np.zeros(len(Fl), bool))
    # a handle in the body part, no face put in: the torus's faces, all body
    kind = np.full(len(F), FaceKind.BODY)
    c = verdict(Mesh(Va, Fl), Mesh(V, F), kind.astype(np.int8), F[:3, 0], V[F[:3, 0]], full=full, near_face=0.05,
                cut_removed=nothing)
    assert c["euler_characteristic"] == 0 and c["expected_euler_characteristic"] == 2 and not c["valid"]
    # a stray closed piece (a tetrahedron of mask faces) beside an unchanged body
    T = np.array([[5.0, 0, 0], [6, 0, 0], [5, 1, 0], [5, 0, 1]])
    n = len(Va)
    FT = np.array([[0, 2, 1], [0, 1, 3], [0, 3, 2], [1, 2, 3]]) + n
    mesh = Mesh(np.vstack([Va, T]), np.vstack([Fl, FT]))
    kind = np.r_[np.full(len(Fl), FaceKind.BODY), np.full(4, FaceKind.MASK)].astype(np.int8)
    cps = np.array([n, n + 1, n + 2])
    c = verdict(Mesh(Va, Fl), mesh, kind, cps, mesh.V[cps], full=full, near_face=0.05, cut_removed=nothing)
    assert c["euler_characteristic"] == 4 and c["expected_euler_characteristic"] == 2 and not c["valid"]
    assert "closed piece" in " ".join(failed_checks(c))
