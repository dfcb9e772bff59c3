"""Expressions, eyes, teeth and tongue on a result (:mod:`facelift.animation`), on the demo's result."""

from __future__ import annotations

import numpy as np
import pytest

from facelift.animation.blendshapes import COMBOS, METHODS, blendshapes, carry_deltas, extend_into_band, face_band
from facelift.animation.faceunits import ARKIT_NAMES, HELPERS, helper_mesh, template_deltas
from facelift.animation.helpers import fit_sphere, rotation_between
from facelift.animation.measure import lid_gap_mm, lip_gap_mm, new_self_intersections
from facelift.animation.rig import build_rig, parse_weights, read_rig, write_rig
from facelift.errors import InputError
from facelift.surgery.kinds import FaceKind
from facelift.surgery.pipeline import Deformation


@pytest.fixture(scope="module")
def rig(demo_result):
    return build_rig(demo_result)


def _deformation(T, s=1.0, R=np.eye(3), t=np.zeros(3)):
    """A Deformation that maps the template by the similarity ``x -> s R x + t`` (the pyramid map is exact on it)."""
    tcp = T.cp_positions()
    B, bases = T.barycenter(), tcp[T.pyramids]
    f = lambda X: s * X @ R.T + t  # noqa: E731
    return Deformation("pyramids", B, bases, f(B), f(bases), (s, R, t))


def test_arkit_names_are_the_52_faceunit_files():
    assert len(ARKIT_NAMES) == len(set(ARKIT_NAMES)) == 52
    from facelift.animation.faceunits import faceunit_path

    folder = faceunit_path("jawOpen").parent
    assert {p.stem for p in folder.glob("*.target")} == set(ARKIT_NAMES)


def test_template_vertex_maps_result_vertices_to_the_template(demo_result):
    res, T = demo_result, demo_result.case.template
    tv = res.template_vertex
    assert tv.shape == (res.mesh.n_vertices,) and tv.dtype == np.int64
    assert tv.min() == -1 and tv.max() < T.mesh.n_vertices
    used = tv[tv >= 0]
    assert len(np.unique(used)) == len(used)
    # the CPs are the template's CP vertices
    cps = np.array([res.landmarks[n] for n in T.cp_names])
    assert np.array_equal(tv[cps], T.cp_vertex)
    # the mask faces are made of template vertices, but where a shore vertex was merged into the body's
    corners = tv[res.mesh.F[res.face_kind == FaceKind.MASK]] >= 0
    assert corners.any(1).all() and corners.all(1).mean() > 0.97
    # most face vertices are exactly where the deformer put them (shore adaptation and untangling move a few)
    face = np.flatnonzero(tv >= 0)
    err = np.linalg.norm(res.mesh.V[face] - res.deformation.warp(T.mesh.V[tv[face]]), axis=1)
    assert np.mean(err < 1e-9) > 0.85, np.mean(err < 1e-9)


@pytest.mark.parametrize("method", METHODS)
def test_carry_deltas_is_exact_on_a_similarity(demo_result, method):
    T = demo_result.case.template
    a = 0.3
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    dz = _deformation(T, 1.7, R, np.array([0.1, -2.0, 0.5]))
    d = template_deltas(T, "jawOpen")
    m = np.abs(d).max(1) > 0
    out = carry_deltas(dz, T.mesh.V[m], d[m], method=method)
    assert np.allclose(out, 1.7 * d[m] @ R.T, atol=1e-12)


def test_jacobian_and_reevaluation_agree_to_first_order(demo_result):
    T, dz = demo_result.case.template, demo_result.deformation
    d = template_deltas(T, "mouthSmileLeft")
    m = np.abs(d).max(1) > 0
    P = T.mesh.V[m]
    small = [carry_deltas(dz, P, 1e-4 * d[m], method=k) for k in ("pyramids", "jacobian")]
    # equal but on the cones' common faces, where the map is continuous and its Jacobian jumps
    same = np.linalg.norm(small[0] - small[1], axis=1) < 1e-14
    assert same.mean() > 0.98
    # at full weight a few points change cone: the two differ there, not everywhere
    big = [carry_deltas(dz, P, d[m], method=k) for k in ("pyramids", "jacobian")]
    diff = np.linalg.norm(big[0] - big[1], axis=1)
    assert np.median(diff) < 1e-9 < diff.max()


def test_neutral_weights_reproduce_the_result_exactly(demo_result, rig):
    V = demo_result.mesh.V
    assert np.array_equal(rig.blendshapes.apply(V, {}), V)
    zero = {n: 0.0 for n in rig.names}
    Vp, hv = rig.pose(V, zero)
    assert np.array_equal(Vp, V)
    assert all(np.array_equal(hv[n], h.V) for n, h in rig.helpers.items())


def test_every_target_is_zero_outside_the_face_and_its_band(demo_result, rig):
    res = demo_result
    V, F, face = res.mesh.V, res.mesh.F, res.template_vertex >= 0
    Vf = V[face]
    radius = 0.1 * float(np.linalg.norm(Vf.max(0) - Vf.min(0)))
    g = face_band(V, F, face, radius)
    inside = face | (g < radius)
    assert 0 < (inside & ~face).sum() < 0.2 * len(V)
    for n in ARKIT_NAMES:
        idx = rig.blendshapes.index[n]
        assert inside[idx].all(), n
        D = rig.blendshapes.dense(n)
        assert not D[~inside].any(), n  # exactly zero
    # jawOpen moves the face and, falling off, the body next to it
    D = rig.blendshapes.dense("jawOpen")
    band = ~face & (g < radius)
    assert np.abs(D[band]).max() > 1e-3


def test_falloff_across_bridges_and_fills_leaves_no_step(demo_result, rig):
    """The seam's edges to the body (bridges, fills) stretch less with the band than without, and less than the
    face's own edges do (jawOpen, the one target that reaches the mask's edge, under the chin)."""
    res = demo_result
    V, F, face = res.mesh.V, res.mesh.F, res.template_vertex >= 0
    seam = np.isin(res.face_kind, (FaceKind.BRIDGE, FaceKind.FILL))
    mask = res.face_kind == FaceKind.MASK
    D = rig.blendshapes.dense("jawOpen")
    no_band = extend_into_band(V, F, face, D[..., None], 0.0)[..., 0]

    def strain(D, faces, *, to_body):
        E = F[faces][:, [[0, 1], [1, 2], [2, 0]]].reshape(-1, 2)
        if to_body:
            E = E[(~face[E]).any(1)]
        return np.linalg.norm(D[E[:, 0]] - D[E[:, 1]], axis=1) / np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)

    with_band, without = strain(D, seam, to_body=True), strain(no_band, seam, to_body=True)
    assert without.max() > 0.3  # a 30 % stretch of the seam at weight 1 without the band
    assert with_band.max() < 0.6 * without.max()
    assert with_band.max() < np.percentile(strain(D, mask, to_body=False), 95)


def test_no_new_self_intersection_but_the_templates_own(demo_result, rig):
    """At weight 1 of each single target: the seam and the band add no intersection; the face only those the
    MakeHuman targets make on the template itself (lids and lips pressed through each other)."""
    res, T = demo_result, demo_result.case.template
    V, F = res.mesh.V, res.mesh.F
    clean_on_template = 0
    for n in ARKIT_NAMES:
        on_t = len(new_self_intersections(T.mesh.V, T.mesh.F, template_deltas(T, n))[1.0])
        pairs = new_self_intersections(V, F, rig.blendshapes.dense(n))[1.0]
        assert (res.face_kind[pairs] == FaceKind.MASK).all(), n
        if on_t == 0:
            clean_on_template += 1
            assert len(pairs) == 0, n
        else:
            assert len(pairs) <= 1.2 * on_t + 5, (n, len(pairs), on_t)
    assert clean_on_template >= 30


def test_common_combinations_add_no_intersection_at_the_seam(demo_result, rig):
    """Both eyes, both mouth corners, the jaw with the mouth (:data:`COMBOS`) at weight 1: no pair with a face
    beyond the mask (body, bridge or fill: the falloff band's), and the seam's folds under the chin stay apart."""
    res = demo_result
    V, F = res.mesh.V, res.mesh.F
    for combo in COMBOS:
        D = sum(w * rig.blendshapes.dense(n) for n, w in combo.items())
        pairs = new_self_intersections(V, F, D)[1.0]
        assert (res.face_kind[pairs] == FaceKind.MASK).all(), combo


def test_contact_ties_hold_the_folds_together(demo_result):
    """The chin's fills no longer fold flat over the body (issue 9: the verdict's folded pairs, 0 on the demo),
    which is what made the untied rig cross the body on jawForward; with the ties, still nothing crosses."""
    res = demo_result
    V, F = res.mesh.V, res.mesh.F
    names = ("jawForward", "jawOpen")
    loose = blendshapes(res, names=names, contact=0.0, rounds=0, combos=())
    tied = blendshapes(res, names=names, combos=())
    beyond = lambda P: int((res.face_kind[P] != FaceKind.MASK).any(1).sum())  # noqa: E731
    assert res.report["checks"]["folded_pairs"] == 0  # the cause the ties were for is gone
    for n in names:
        assert beyond(new_self_intersections(V, F, tied.dense(n))[1.0]) == 0, n
        # the ties change the band only: the face's own deltas are the template's, as before
        face = np.flatnonzero(res.template_vertex >= 0)
        assert np.allclose(tied.dense(n)[face], loose.dense(n)[face], atol=1e-12)


def test_lids_close_on_blink_and_lips_on_mouth_close(demo_result, rig):
    V, F, lm = demo_result.mesh.V, demo_result.mesh.F, demo_result.landmarks
    for eye, blink in (("eye_left", "eyeBlinkLeft"), ("eye_right", "eyeBlinkRight")):
        assert lid_gap_mm(rig, V, F, {}, eye) > 6.0
        assert 1.0 < lid_gap_mm(rig, V, F, {blink: 0.5}, eye) < 6.0
        assert lid_gap_mm(rig, V, F, {blink: 1.0}, eye) <= 0.2
    lips = [lm["lip_upper"], lm["lip_lower"]]
    assert lip_gap_mm(rig, V, F, {}, lips) < 1.0
    assert lip_gap_mm(rig, V, F, {"jawOpen": 1.0}, lips) > 20.0
    assert lip_gap_mm(rig, V, F, {"jawOpen": 1.0, "mouthClose": 1.0}, lips) < 1.0


def test_eyeballs_are_round_and_rotate(demo_result, rig):
    for name in ("eye_left", "eye_right"):
        h = rig.helpers[name]
        V0, _, _ = helper_mesh(name)
        c0, r0 = fit_sphere(V0)
        c, r = fit_sphere(h.V)
        assert np.allclose(c, h.pivot) and r == pytest.approx(h.radius)
        # not deformed: the placed eyeball is the template's up to a similarity
        res0 = np.linalg.norm(V0 - c0, axis=1) / r0
        assert np.allclose(np.linalg.norm(h.V - c, axis=1) / r, res0, atol=1e-9)
        assert 0.010 < r < 0.016
        looks = [k for k in h.morphs if k.startswith("eyeLook")]
        assert len(looks) == 4
        for k in looks:
            P = h.V + h.morphs[k]
            c2, r2 = fit_sphere(P)
            assert np.allclose(c2, c, atol=1e-9) and r2 == pytest.approx(r, abs=1e-9)
            Q = rotation_between(h.V, P, c)
            assert 5.0 < np.degrees(np.arccos(np.clip((np.trace(Q) - 1) / 2, -1, 1))) < 45.0
    # eyeLookUp turns the front of the eye up
    h = rig.helpers["eye_left"]
    front = (h.V - h.pivot) @ rig.front > 0.9 * h.radius
    assert (h.morphs["eyeLookUpLeft"][front] @ rig.up).mean() > 0


def test_eyes_sit_behind_the_lids(demo_result, rig):
    """From each eyeball's centre, the skin lies in front (the face covers the eye but for the lid gap)."""
    from facelift.animation.measure import first_hits

    V, F = demo_result.mesh.V, demo_result.mesh.F
    for name in ("eye_left", "eye_right"):
        h = rig.helpers[name]
        t, _ = first_hits(V, F, h.pivot[None] + 0.5 * h.radius * rig.up, rig.front)
        assert h.radius * 0.5 < t[0] < 3 * h.radius


def test_jaw_moves_the_lower_teeth_and_tongue(demo_result, rig):
    H = rig.helpers
    assert "jawOpen" not in H["teeth_upper"].morphs
    chin = rig.blendshapes.dense("jawOpen")[demo_result.landmarks["chin"]] @ rig.up
    for name in ("teeth_lower", "tongue"):
        d = H[name].morphs["jawOpen"] @ rig.up
        assert d.mean() < 0 and 0.2 * abs(chin) < abs(d.mean()) < 1.5 * abs(chin), (name, d.mean(), chin)
    assert set(H) == set(HELPERS)


def test_blendshape_methods_differ_only_where_the_hull_acts(demo_result):
    """'deformer' re-evaluates the hull constraint: it changes the outward-moving targets, not the others."""
    a = blendshapes(demo_result, names=("jawOpen", "browInnerUp"), method="pyramids")
    b = blendshapes(demo_result, names=("jawOpen", "browInnerUp"), method="deformer")
    assert not np.allclose(a.dense("jawOpen"), b.dense("jawOpen"))
    with pytest.raises(ValueError, match="unknown method"):
        carry_deltas(demo_result.deformation, np.zeros((1, 3)), np.zeros((1, 3)), method="nope")


def test_rig_round_trip(tmp_path, rig):
    p = write_rig(tmp_path / "rig.npz", rig)
    r = read_rig(p)
    assert r.names == rig.names and r.method == rig.method
    for n in rig.names:
        assert np.array_equal(r.blendshapes.index[n], rig.blendshapes.index[n])
        assert np.allclose(r.blendshapes.delta[n], rig.blendshapes.delta[n], atol=1e-7)
    for n, h in rig.helpers.items():
        assert np.array_equal(r.helpers[n].V, h.V) and set(r.helpers[n].morphs) == set(h.morphs)
    with pytest.raises(InputError, match="no animation rig"):
        read_rig(tmp_path / "missing.npz")
    (tmp_path / "bad.npz").write_bytes(b"not a zip")
    with pytest.raises(InputError, match="not a facelift rig"):
        read_rig(tmp_path / "bad.npz")


def test_parse_weights():
    assert parse_weights("jawOpen=0.6, eyeBlinkLeft=1,tongueOut") == {"jawOpen": 0.6, "eyeBlinkLeft": 1.0,
                                                                     "tongueOut": 1.0}
    assert parse_weights("") == {}
    for bad in ("jawOpen=x", "jawOpen=nan", "jawOpen=5"):
        with pytest.raises(InputError, match="--weights"):
            parse_weights(bad)


def test_eyeballs_cross_their_sockets_about_as_much_as_on_the_template(demo_result, rig):
    """The round eye is inscribed in the deformed one: it crosses the deformed socket about as often as the
    template's eyeball crosses its own (MakeHuman's sockets hug the eyeball), not twice as often."""
    from facelift.geometry.intersections import self_intersections

    def crossings(V, F, hV, hF):
        Vs, Fs = np.vstack([V, hV]), np.vstack([F, hF + len(V)])
        P = self_intersections(Vs, Fs, faces=np.arange(len(F), len(Fs)))
        return int(((P[:, 0] < len(F)) ^ (P[:, 1] < len(F))).sum())

    T = demo_result.case.template
    for name in ("eye_left", "eye_right"):
        V0, F0, _ = helper_mesh(name)
        on_template = crossings(T.mesh.V, T.mesh.F, V0, F0)
        on_result = crossings(demo_result.mesh.V, demo_result.mesh.F, rig.helpers[name].V, rig.helpers[name].F)
        assert on_result <= 1.5 * on_template, (name, on_result, on_template)


def test_mouth_close_is_carried_in_the_jaw_open_pose(demo_result, rig):
    """jawOpen + mouthClose at weight 1 is exactly the template's pair mapped: f(P + d_jaw + d_close) - f(P)."""
    res, T = demo_result, demo_result.case.template
    tv = res.template_vertex
    rows = np.flatnonzero(tv >= 0)
    P = T.mesh.V[tv[rows]]
    d = template_deltas(T, "jawOpen")[tv[rows]] + template_deltas(T, "mouthClose")[tv[rows]]
    m = np.abs(d).max(1) > 0
    want = res.deformation.pyramid_map(P[m] + d[m]) - res.deformation.pyramid_map(P[m])
    got = (rig.blendshapes.dense("jawOpen") + rig.blendshapes.dense("mouthClose"))[rows[m]]
    assert np.abs(got - want).max() < 1e-12
    # alone, mouthClose is not the plain re-evaluation any more
    alone = carry_deltas(res.deformation, P, template_deltas(T, "mouthClose")[tv[rows]])
    assert np.abs(rig.blendshapes.dense("mouthClose")[rows] - alone).max() > 1e-4


# ---------------------------------------------------------------- contacts (the band's ties), known answers

def test_closest_on_triangles_matches_trimesh():
    import trimesh

    from facelift.animation.contacts import closest_on_triangles

    rng = np.random.default_rng(3)
    T = rng.normal(size=(400, 3, 3))
    T[:5, 2] = T[:5, 0]  # degenerate (a segment): no division by zero
    P = rng.normal(size=(400, 3)) * 2
    dist, w = closest_on_triangles(P, T[:, 0], T[:, 1], T[:, 2])
    assert np.all(w >= -1e-12) and np.allclose(w.sum(1), 1)
    X = np.einsum("nk,nkj->nj", w, T)
    assert np.allclose(np.linalg.norm(P - X, axis=1), dist)
    ref = trimesh.triangles.closest_point(T[5:], P[5:])
    assert np.allclose(X[5:], ref, atol=1e-9)


def test_plane_barycentric_extends_the_affine_map():
    from facelift.animation.contacts import plane_barycentric

    T = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]] * 3)
    P = np.array([[0.2, 0.3, 0.5], [1.5, 0.2, -0.1], [0.0, 0.0, 0.0]])
    b = plane_barycentric(P, T)
    assert np.allclose(b, [[0.5, 0.2, 0.3], [-0.7, 1.5, 0.2], [1, 0, 0]])
    # the tied point moves with the triangle's affine map, wherever it is beside it
    A = np.array([[1.1, 0.2, 0.0], [-0.1, 0.9, 0.3], [0.0, 0.1, 1.0]])
    assert np.allclose(np.einsum("nk,nkj->nj", b, T @ A.T), np.c_[P[:, :2], 0 * P[:, 2]] @ A.T)


def test_contact_ties_find_a_flap_and_not_a_neighbour():
    """A triangle folded flat over another, 0.1 mm above it: its free corner is tied to the one below; an
    ordinary neighbour across an edge is not (it is farther than ``eps`` from the other face's inside)."""
    from facelift.animation.contacts import contact_ties

    V = np.array([[0.0, 0, 0], [0.01, 0, 0], [0, 0.01, 0], [0.003, 0.003, 1e-4], [0.01, 0.01, 0]])
    F = np.array([[0, 1, 2], [0, 1, 3], [1, 4, 2]])
    v, f, b = contact_ties(V, F, np.arange(5), np.arange(3), 5e-4)
    assert list(zip(v.tolist(), f.tolist())) == [(3, 0)]
    assert np.allclose(b[0] @ V[F[0]], [0.003, 0.003, 0])


def test_plane_barycentric_never_divides_by_a_cancelled_sum():
    """Clipping can cancel the coordinates' sum ((-1, 2, -1) at limit 1): such a point ties to the centroid, finite
    (a fuzzed case once made the band's system singular with infinite tie weights)."""
    from facelift.animation.contacts import plane_barycentric

    T = np.array([[[0.0, 0, 0], [1, 0, 0], [0, 1, 0]]] * 3)
    P = np.array([[0.25, 0.25, 0.0], [-40.0, 90.0, 0.0], [3.0, -5.0, 1.0]])
    b = plane_barycentric(P, T, limit=1.0)
    assert np.isfinite(b).all() and np.allclose(b.sum(1), 1.0)
    assert np.allclose(b[0], [0.5, 0.25, 0.25])


def test_band_solution_on_the_face_neighbourhood_is_the_whole_mesh_solve(demo_result):
    """The band is solved on the faces near the face only (issue 12): the same band and deltas, bit for bit, as
    on the whole body, with contact ties and a crossing round."""
    from facelift.animation.blendshapes import BAND_FRACTION, _band_solution, band_solution, face_neighbourhood

    res, T = demo_result, demo_result.case.template
    V, F, tv = res.mesh.V, res.mesh.F, res.template_vertex
    face = tv >= 0
    D = np.stack([template_deltas(T, n)[tv[face]] for n in ("jawOpen", "mouthLeft", "eyeBlinkLeft")], 2)
    radius = BAND_FRACTION * float(np.linalg.norm(V[face].max(0) - V[face].min(0)))
    contact = 2e-4
    used, sub = face_neighbourhood(V, F, face, radius + contact)
    assert len(sub) < 0.5 * len(F) and np.isin(np.flatnonzero(face), used).all()
    u, X = band_solution(V, F, face, D, radius, contact=contact, rounds=2)
    u0, X0 = _band_solution(V, F, face, D, radius, contact=contact, rounds=2, combos=())
    assert len(u) > 100 and np.array_equal(u, u0) and np.array_equal(X, X0)
    assert np.abs(X).max() > 1e-4  # jawOpen falls off across the band
