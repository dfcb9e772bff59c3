import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st
from hypothesis.extra.numpy import arrays

from facelift.surgery import pyramids as pm
from facelift.errors import SurgeryError
from facelift.surgery.pyramids import (
    apply_pyramid_coordinates,
    pyramid_coordinates,
    similarity_from_points,
    transform_points,
)


def _rotation(rng):
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    if np.linalg.det(q) < 0:
        q[:, 0] = -q[:, 0]
    return q


@pytest.fixture
def ico():
    """20 pyramids (icosahedron faces, outward) around B = 0: they tile all of space."""
    m = trimesh.creation.icosahedron()
    V = np.asarray(m.vertices) * 0.1
    F = np.asarray(m.faces)
    return np.zeros(3), V[F], V, F


def _perturbed(V, F, rng, amount=0.02):
    Vn = V + rng.normal(scale=amount, size=V.shape)
    return Vn[F]


def test_every_point_inside_exactly_one_icosahedral_pyramid(ico):
    B, bases, V, F = ico
    rng = np.random.default_rng(0)
    P = rng.normal(size=(5000, 3)) * rng.uniform(0.01, 2.0, size=(5000, 1))
    pyr, u, v, delta = pyramid_coordinates(P, B, bases)
    assert np.all(pyr >= 0)
    assert np.all(u >= -1e-9) and np.all(v >= -1e-9) and np.all(u + v <= 1 + 1e-9)
    assert np.all(delta > 0)
    # delta = |BP| / |BC| with C on the base plane of pyr
    A = bases[pyr]
    C = A[:, 0] + u[:, None] * (A[:, 1] - A[:, 0]) + v[:, None] * (A[:, 2] - A[:, 0])
    np.testing.assert_allclose(np.linalg.norm(P - B, axis=1) / np.linalg.norm(C - B, axis=1), delta, rtol=1e-12)
    # C is on the segment / ray B -> P
    cr = np.cross(C - B, P - B)
    assert np.max(np.linalg.norm(cr, axis=1) / (np.linalg.norm(C - B, axis=1) * np.linalg.norm(P - B, axis=1))) < 1e-9
    assert np.all(np.einsum("ij,ij->i", C - B, P - B) > 0)


def test_identity_returns_points_unchanged(ico):
    B, bases, _, _ = ico
    rng = np.random.default_rng(1)
    P = rng.normal(size=(2000, 3))
    P2, inside = transform_points(P, B, bases, B, bases)
    assert inside.all()
    np.testing.assert_allclose(P2, P, rtol=0, atol=1e-12 * np.abs(P).max())


def test_similarity_is_reproduced_exactly(ico):
    B, bases, V, F = ico
    rng = np.random.default_rng(2)
    bases = _perturbed(V, F, rng, 0.01)  # not a regular set
    B = np.array([0.003, -0.002, 0.001])
    s, R, t = 1.7, _rotation(rng), np.array([0.3, -1.2, 2.0])
    B_new = s * R @ B + t
    bases_new = s * bases @ R.T + t
    P = rng.normal(size=(3000, 3)) * 0.2
    P2, inside = transform_points(P, B, bases, B_new, bases_new)
    assert inside.all()
    expected = s * P @ R.T + t
    err = np.linalg.norm(P2 - expected, axis=1) / (s * np.linalg.norm(P - B, axis=1))
    assert err.max() < 1e-9


def test_map_is_continuous_across_shared_faces(ico):
    B, bases, V, F = ico
    rng = np.random.default_rng(3)
    bases_new = _perturbed(V, F, rng, 0.03)  # a strongly non-similar deformation
    B_new = np.array([0.01, 0.0, -0.01])
    # every interior edge (i, j) of the icosahedron: a point on the face (B, V_i, V_j)
    E = np.unique(np.sort(np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]]), axis=1), axis=0)
    w = rng.uniform(0.1, 0.9, size=len(E))
    r = rng.uniform(0.5, 3.0, size=len(E))
    X = (w[:, None] * V[E[:, 0]] + (1 - w[:, None]) * V[E[:, 1]]) * r[:, None]
    # normal of the shared face plane through B, V_i, V_j
    n = np.cross(V[E[:, 0]] - B, V[E[:, 1]] - B)
    n /= np.linalg.norm(n, axis=1, keepdims=True)
    for eps in (1e-3, 1e-6, 1e-9):
        Pa = X + eps * n
        Pb = X - eps * n
        pa, _ = transform_points(Pa, B, bases, B_new, bases_new)
        pb, _ = transform_points(Pb, B, bases, B_new, bases_new)
        pyr_a = pyramid_coordinates(Pa, B, bases)[0]
        pyr_b = pyramid_coordinates(Pb, B, bases)[0]
        assert np.all(pyr_a != pyr_b)  # really on both sides of the shared face
        jump = np.linalg.norm(pa - pb, axis=1)
        # Lipschitz: a jump of the order of the distance, never a finite gap
        assert jump.max() < 50 * 2 * eps, (eps, jump.max())


def test_points_on_a_shared_face_are_assigned_deterministically(ico):
    B, bases, V, F = ico
    # exactly on the face through B and an icosahedron edge
    P = np.array([0.5 * (V[F[0, 0]] + V[F[0, 1]]) * 3.0])
    a = pyramid_coordinates(P, B, bases)[0]
    b = pyramid_coordinates(np.repeat(P, 4, axis=0), B, bases)[0]
    assert a[0] >= 0 and np.all(b == a[0])


def _cap():
    """One pyramid around +z: base at z = 1, apex at the origin."""
    base = np.array([[[1.0, 0.0, 1.0], [-0.5, 0.8, 1.0], [-0.5, -0.8, 1.0]]])
    return np.zeros(3), base


def test_behind_apex_and_outside_are_minus_one():
    B, bases = _cap()
    P = np.array([
        [0.0, 0.0, 0.5],    # inside, below the base (pyramids are cones: inside)
        [0.0, 0.0, 5.0],    # inside, far beyond the base (infinite outward)
        [0.0, 0.0, -0.5],   # behind the apex: the line meets the base plane at lambda < 0
        [0.0, 0.0, 0.0],    # the apex itself
        [3.0, 0.0, 1.0],    # beside the base
        [0.1, 0.0, -2.0],   # behind
        [0.0, 2.0, 0.5],    # outside a side plane
    ])
    pyr, u, v, delta = pyramid_coordinates(P, B, bases)
    np.testing.assert_array_equal(pyr, [0, 0, -1, -1, -1, -1, -1])
    np.testing.assert_allclose(delta[:2], [0.5, 5.0])
    assert np.all(np.isnan(u[2:])) and np.all(np.isnan(v[2:])) and np.all(np.isnan(delta[2:]))
    out = apply_pyramid_coordinates(pyr, u, v, delta, B, bases)
    assert np.all(np.isnan(out[2:]))
    np.testing.assert_allclose(out[:2], P[:2], atol=1e-14)
    P2, inside = transform_points(P, B, bases, B + 1.0, bases + 1.0)
    np.testing.assert_array_equal(P2[~inside], P[~inside])
    np.testing.assert_allclose(P2[inside], P[inside] + 1.0)


def test_tolerance_is_relative_to_the_base_size():
    B, bases = _cap()
    for scale in (1e-3, 1.0, 1e3):
        Bs, bs = B * scale, bases * scale
        # a point just outside an edge of the base, by 1e-11 of the base size
        edge_mid = 0.5 * (bs[0, 1] + bs[0, 2])
        out_dir = np.array([-1.0, 0.0, 0.0])
        P = np.array([edge_mid + 1e-11 * scale * out_dir, edge_mid + 1e-6 * scale * out_dir])
        pyr = pyramid_coordinates(P, Bs, bs)[0]
        np.testing.assert_array_equal(pyr, [0, -1])


def test_degenerate_pyramid_raises():
    base = np.array([[[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [-1.0, -1.0, 0.0]]])
    with pytest.raises(SurgeryError, match="pyramid 0"):
        pyramid_coordinates(np.ones((1, 3)), np.zeros(3), base)


def test_a_points_answer_does_not_depend_on_the_batch(ico):
    B, bases, _, _ = ico
    P = np.random.default_rng(4).normal(size=(999, 3))
    ref = pyramid_coordinates(P, B, bases)
    for sl in (slice(None, None, 7), slice(500, None), slice(3, 4)):
        got = pyramid_coordinates(P[sl], B, bases)
        for a, b in zip(ref, got):
            np.testing.assert_array_equal(a[sl], b)


def _array_coordinates(P, B, bases, tol, extend):
    """The (n, k) array formulation the compiled loop replaced (issue 12): the reference, bit for bit."""
    Minv = pm._cone_inverses(np.asarray(B, float), np.asarray(bases, float))
    D = P - B
    a0, a1, a2 = (D[:, 0:1] * Minv[None, :, i, 0] + D[:, 1:2] * Minv[None, :, i, 1]
                  + D[:, 2:3] * Minv[None, :, i, 2] for i in range(3))
    s = a0 + a1 + a2
    amin = np.minimum(np.minimum(a0, a1), a2)
    ok = (s > 0) & (amin >= -tol * s)
    if extend:
        ok = ok | ((s > 0) & ~ok.any(axis=1, keepdims=True))
    with np.errstate(divide="ignore", invalid="ignore"):
        score = np.where(ok, amin / s, -np.inf)
    j = np.argmax(score >= score.max(axis=1, keepdims=True) - tol, axis=1)
    idx = np.flatnonzero(ok[np.arange(len(D)), j])
    pyr, u, v, delta = np.full(len(P), -1), np.full(len(P), np.nan), np.full(len(P), np.nan), np.full(len(P), np.nan)
    jj, sj = j[idx], s[idx, j[idx]]
    pyr[idx], u[idx], v[idx], delta[idx] = jj, a1[idx, jj] / sj, a2[idx, jj] / sj, sj
    return pyr, u, v, delta


@pytest.mark.parametrize("extend", [False, True])
@pytest.mark.parametrize("tol", [0.0, 1e-9, 1e-3])
def test_compiled_loop_is_the_array_formulation_bit_for_bit(ico, tol, extend):
    B, bases, _, _ = ico
    rng = np.random.default_rng(6)
    corners = bases.reshape(-1, 3)
    # random points, the corners themselves, edge midpoints and base centres (shared faces: ties)
    P = np.vstack([rng.normal(size=(3000, 3)), corners, 0.5 * (bases[:, 0] + bases[:, 1]), bases.mean(axis=1),
                   B + 0.0 * corners[:3]])
    want = _array_coordinates(P, B, bases, tol, extend)
    got = pyramid_coordinates(P, B, bases, tol=tol, extend=extend)
    assert (got[0] >= 0).sum() > 100
    for a, b in zip(want, got):
        np.testing.assert_array_equal(a, b)


def test_template_scale_agrees_with_a_direct_solve():
    """8000 points x 40 overlapping pyramids (template scale) against ``np.linalg.solve`` per pyramid.

    The reference solves ``P - B = sum_i alpha_i (CP_i - B)`` for every (point,
    pyramid) pair, independently of the code's inverses and chunking; inside iff
    every ``alpha_i >= 0`` and ``delta = sum alpha_i > 0``.  (Its speed is
    measured in ``benchmarks/bench_kernels.py``.)
    """
    rng = np.random.default_rng(5)
    B = np.zeros(3)
    bases = rng.normal(size=(40, 3, 3)) + np.array([0, 0, 3.0])
    P = rng.normal(size=(8000, 3))
    pyr, u, v, delta = pyramid_coordinates(P, B, bases)
    M = np.transpose(bases - B, (0, 2, 1))  # (k, 3, 3), columns CP_i - B
    alpha = np.linalg.solve(M[None], (P - B)[:, None, :, None])[..., 0]  # (n, k, 3)
    s = alpha.sum(axis=2)
    with np.errstate(divide="ignore", invalid="ignore"):
        margin = np.where(s > 0, alpha.min(axis=2) / s, -np.inf)  # min barycentric coordinate of C in each base
    best = margin.max(axis=1)
    found = pyr >= 0
    assert 0.05 * len(P) < found.sum() < 0.95 * len(P)  # the test exercises both answers
    # found iff inside some cone, away from a thin band around the cones' sides
    clear = np.abs(best) > 1e-7
    assert np.array_equal(found[clear], best[clear] > 0)
    inside = margin >= -1e-9
    # the chosen pyramid contains the point and is the deepest one (largest minimum barycentric coordinate)
    i = np.flatnonzero(found)
    assert inside[i, pyr[i]].all()
    np.testing.assert_allclose(margin[i, pyr[i]], best[i], atol=1e-9)
    # (u, v, delta) are the reference's alpha_2 / delta, alpha_3 / delta, sum alpha
    np.testing.assert_allclose(delta[i], s[i, pyr[i]], rtol=1e-9)
    np.testing.assert_allclose(u[i], alpha[i, pyr[i], 1] / s[i, pyr[i]], atol=1e-9)
    np.testing.assert_allclose(v[i], alpha[i, pyr[i], 2] / s[i, pyr[i]], atol=1e-9)
    assert np.isnan(u[~found]).all() and np.isnan(delta[~found]).all()


finite = st.floats(-1.0, 1.0, allow_nan=False)


@settings(max_examples=60, deadline=None)
@given(
    base=arrays(np.float64, (3, 3), elements=finite),
    alpha=arrays(np.float64, (3,), elements=st.floats(0.01, 3.0)),
    seed=st.integers(0, 2**32 - 1),
)
def test_property_coordinates_and_similarity(base, alpha, seed):
    B = np.zeros(3)
    base = base + np.array([0.0, 0.0, 2.0])  # keep the apex off the base plane, mostly
    M = (base - B).T
    if abs(np.linalg.det(M)) < 1e-3:
        return
    P = (M @ alpha)[None, :]
    pyr, u, v, delta = pyramid_coordinates(P, B, base[None])
    assert pyr[0] == 0
    s = alpha.sum()
    np.testing.assert_allclose([u[0], v[0], delta[0]], [alpha[1] / s, alpha[2] / s, s], rtol=1e-7, atol=1e-9)
    rng = np.random.default_rng(seed)
    sc, R, t = rng.uniform(0.2, 5.0), _rotation(rng), rng.normal(size=3)
    P2 = apply_pyramid_coordinates(pyr, u, v, delta, sc * R @ B + t, (sc * base @ R.T + t)[None])
    np.testing.assert_allclose(P2[0], sc * R @ P[0] + t, atol=1e-9 * sc * max(1.0, np.abs(P).max()))


@settings(max_examples=60, deadline=None)
@given(seed=st.integers(0, 2**32 - 1), reflect=st.booleans())
def test_property_similarity_from_points(seed, reflect):
    rng = np.random.default_rng(seed)
    src = rng.normal(size=(12, 3))
    s, R, t = rng.uniform(0.1, 10.0), _rotation(rng), rng.normal(size=3) * 3
    dst = s * src @ R.T + t
    s2, R2, t2 = similarity_from_points(src, dst)
    np.testing.assert_allclose(s2, s, rtol=1e-9)
    np.testing.assert_allclose(R2, R, atol=1e-9)
    np.testing.assert_allclose(t2, t, atol=1e-8)
    if reflect:
        # a mirrored target still gives a proper rotation
        _, R3, _ = similarity_from_points(src, dst * np.array([-1.0, 1.0, 1.0]))
        assert np.linalg.det(R3) > 0
        np.testing.assert_allclose(R3 @ R3.T, np.eye(3), atol=1e-9)


def test_similarity_rigid_option_and_noise():
    rng = np.random.default_rng(6)
    src = rng.normal(size=(30, 3))
    R = _rotation(rng)
    dst = 2.0 * src @ R.T + 1.0 + rng.normal(scale=1e-3, size=src.shape)
    s, R2, _ = similarity_from_points(src, dst)
    assert abs(s - 2.0) < 1e-2 and np.abs(R2 - R).max() < 1e-2
    s1, _, _ = similarity_from_points(src, dst, scale=False)
    assert s1 == 1.0


def test_similarity_degenerate_inputs_raise():
    line = np.outer(np.arange(5.0), [1.0, 2.0, 3.0])
    with pytest.raises(SurgeryError, match="collinear"):
        similarity_from_points(line, line)
    with pytest.raises(SurgeryError, match="at least 3"):
        similarity_from_points(np.eye(3)[:2], np.eye(3)[:2])


def test_base_corners_are_inside_and_map_onto_the_new_corners(ico):
    """The pipeline relies on template CP vertices (pyramid corners) landing on the person's CPs."""
    B, bases, V, F = ico
    rng = np.random.default_rng(7)
    Vn = V + rng.normal(scale=0.01, size=V.shape)
    B_new = np.array([0.002, 0.001, -0.003])
    P2, inside = transform_points(V, B, bases, B_new, Vn[F])
    assert inside.all()
    np.testing.assert_allclose(P2, Vn, atol=1e-15)
    # also the corners of an open fan (CPs on the outer border of the mask)
    B1, cap = _cap()
    pyr = pyramid_coordinates(cap[0], B1, cap)[0]
    np.testing.assert_array_equal(pyr, [0, 0, 0])
