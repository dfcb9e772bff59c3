"""The hull's low-pass in the hull-constrained warp (deform.smooth_field, pyramids_hull_warp(hull_smooth=)) and the
normal error of the evaluation (evaluate.normal_angles)."""

import numpy as np
import pytest
import trimesh

from facelift.evaluation.evaluate import normal_angles
from facelift.surgery.deform import pyramids_hull_warp, smooth_field


def _grid(n=41, size=0.1):
    x = np.linspace(0.0, size, n)
    X, Y = np.meshgrid(x, x)
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    i = np.arange(n - 1)
    a = (i[:, None] * n + i[None, :]).ravel()
    F = np.vstack([np.column_stack([a, a + 1, a + n]), np.column_stack([a + 1, a + n + 1, a + n])])
    return V, F.astype(np.int64)


def test_smooth_field_keeps_constants_and_is_the_identity_at_zero_length():
    V, F = _grid()
    X = np.tile([0.001, -0.002, 0.003], (len(V), 1))
    np.testing.assert_allclose(smooth_field(V, F, X, 0.01), X, atol=1e-12)
    Z = np.random.default_rng(0).normal(size=(len(V), 3))
    np.testing.assert_array_equal(smooth_field(V, F, Z, 0.0), Z)


def test_smooth_field_damps_short_waves_more_than_long_ones():
    V, F = _grid(121, 0.12)
    inner = (V[:, 0] > 0.03) & (V[:, 0] < 0.09) & (V[:, 1] > 0.03) & (V[:, 1] < 0.09)  # away from the border
    length = 0.004
    gains = []
    for wavelength in (0.008, 0.06):
        k = 2 * np.pi / wavelength
        x = np.sin(k * V[:, 0])[:, None]
        y = smooth_field(V, F, x, length)
        gains.append(float(np.abs(y[inner]).max() / np.abs(x[inner]).max()))
        # the continuous answer 1 / (1 + (length k)^2), up to the grid's discretisation
        assert gains[-1] == pytest.approx(1.0 / (1.0 + (length * k) ** 2), rel=0.2)
    assert gains[0] < 0.2 < 0.8 < gains[1]


def test_unused_vertices_keep_their_values():
    V, F = _grid(11)
    V = np.vstack([V, [[1.0, 1.0, 1.0]]])
    X = np.zeros((len(V), 3))
    X[-1] = 5.0
    X[0] = 1.0
    Y = smooth_field(V, F, X, 0.02)
    np.testing.assert_array_equal(Y[-1], X[-1])
    assert 0 < Y[0, 0] < 1.0


def _cap(r, sub=5, zmin=0.03):
    s = trimesh.creation.icosphere(sub)
    V, F = np.asarray(s.vertices) * r, np.asarray(s.faces, np.int64)
    keep = (V[F][:, :, 2] > zmin).all(1)
    used = np.unique(F[keep])
    return V[used], np.searchsorted(used, F[keep])


def test_the_face_does_not_copy_the_hulls_facets():
    """A smooth cap outside a coarse, faceted hull: projected point by point it takes the facets' flats and creases;
    low-passed at the facet size it stays round (normals near the round hull's), and the CPs stay where they are."""
    m = trimesh.creation.icosahedron()
    B, bases = np.zeros(3), (np.asarray(m.vertices) * 0.1)[np.asarray(m.faces)]
    hull = trimesh.creation.icosphere(1)  # 80 flat facets, edges ~7 cm at r = 0.08
    hV, hF = np.asarray(hull.vertices) * 0.08, np.asarray(hull.faces, np.int64)
    P, F = _cap(0.09)
    edge = float(np.median(np.linalg.norm(hV[hF] - hV[hF][:, [1, 2, 0]], axis=2)))
    kw = dict(offset=0.0, cp_falloff=0.0, outward=False)
    raw = pyramids_hull_warp(P, F, B, bases, B, bases, hV, hF, **kw)
    smooth = pyramids_hull_warp(P, F, B, bases, B, bases, hV, hF, hull_smooth=0.5 * edge, **kw)

    def normal_spread(X):  # angle between each face's normal and the radial direction (the round surface's)
        n = np.cross(X[F[:, 1]] - X[F[:, 0]], X[F[:, 2]] - X[F[:, 0]])
        n /= np.linalg.norm(n, axis=1, keepdims=True)
        c = X[F].mean(1)
        c /= np.linalg.norm(c, axis=1, keepdims=True)
        return np.degrees(np.arccos(np.clip((n * c).sum(1), -1, 1)))

    a_raw, a_smooth = np.percentile(normal_spread(raw), 95), np.percentile(normal_spread(smooth), 95)
    assert a_smooth < 0.6 * a_raw, (a_raw, a_smooth)
    # still pulled inwards to about the hull, not left where the pyramids put it
    r = np.linalg.norm(smooth, axis=1)
    assert np.median(r) < 0.084


def test_cps_stay_exact_with_the_low_pass():
    m = trimesh.creation.icosahedron()
    cps = np.asarray(m.vertices) * 0.1
    B, bases = np.zeros(3), cps[np.asarray(m.faces)]
    hull = trimesh.creation.icosphere(1)
    hV, hF = np.asarray(hull.vertices) * 0.07, np.asarray(hull.faces, np.int64)
    s = trimesh.creation.icosphere(4)
    P, F = np.asarray(s.vertices) * 0.1, np.asarray(s.faces, np.int64)  # the CPs are among its vertices
    on_cp = np.min(np.linalg.norm(P[:, None] - cps[None], axis=2), axis=1) < 1e-12
    assert on_cp.sum() == len(cps)
    out = pyramids_hull_warp(P, F, B, bases, B, bases, hV, hF, offset=0.0, hull_smooth=0.01, outward=False)
    np.testing.assert_allclose(out[on_cp], P[on_cp], atol=1e-12)


def test_normal_angles_of_a_tilted_plane():
    V, F = _grid(11)
    tilt = np.radians(20.0)
    Rx = np.array([[1, 0, 0], [0, np.cos(tilt), -np.sin(tilt)], [0, np.sin(tilt), np.cos(tilt)]])
    P = np.array([[0.05, 0.05, 0.001], [0.02, 0.07, -0.002]])
    N = np.tile([0.0, 0.0, 1.0], (2, 1))
    np.testing.assert_allclose(normal_angles(P, N, V, F), 0.0, atol=1e-6)
    np.testing.assert_allclose(normal_angles(P, N @ Rx.T, V, F), 20.0, atol=1e-6)


def test_deformation_warp_takes_the_low_pass_options(demo_result):
    """``deform_options={"hull_smooth_edges": k}`` is the pipeline's (a length in hull edges): the deformation's
    point-wise warp (the rig's and the blendshapes' deformer) must not hand it to the deformer (it raised TypeError)."""
    from facelift.surgery.pipeline import run

    res = run(demo_result.case, deform_options={"hull_smooth_edges": 0.25}, silhouette=False, stereo=False)
    T = demo_result.case.template
    out = res.deformation.warp(T.mesh.V[:50])
    assert out.shape == (50, 3) and np.isfinite(out).all()
