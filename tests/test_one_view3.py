"""One-view CPs on grazing rays (issue 11, benchmarks/results/one_view3.md): known answers on a sphere.

The hull is a sphere of radius R, the person a sphere of radius R - L inside it (a looseness L everywhere).  A ray
offset b from the centre meets the hull at ``lam = sqrt(R^2 - b^2)`` before the centre and the person at
``sqrt((R - L)^2 - b^2)``: the shrunk hull's first hit is the person's skin, exactly; the closer b is to R - L,
the more the ray grazes the skin and the longer its slab between the level sets L -+ s.
"""
from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.mesh import Mesh
from facelift.surgery import triangulate as tr

R = 0.1
L = 0.004


@pytest.fixture(scope="module")
def hull():
    s = trimesh.creation.icosphere(subdivisions=6, radius=R)  # 40962 vertices: within 0.02 mm of the sphere
    return Mesh(np.asarray(s.vertices, float), np.asarray(s.faces, np.int64))


def _rays(b):
    b = np.atleast_1d(np.asarray(b, float))
    O = np.stack([b, np.zeros_like(b), np.full_like(b, -1.0)], axis=1)
    D = np.tile([0.0, 0.0, 1.0], (len(b), 1))
    return O, D


def _profile(hull, b, samples=2048):
    O, D = _rays(b)
    entry, exit_ = tr.hull_intervals(tr.ray_mesh_hits(O, D, hull.V, hull.F))
    return tr.ray_depth_profile(O, D, entry, exit_, hull, samples=samples), entry


def test_level_depth_is_the_skin_when_the_looseness_is_known(hull):
    b = np.array([0.0, 0.03, 0.06, 0.08, 0.09])
    prof, entry = _profile(hull, b)
    lam = tr.level_depth(prof, np.full(len(b), L))
    truth = 1.0 - np.sqrt((R - L) ** 2 - b ** 2)
    assert np.allclose(entry, 1.0 - np.sqrt(R ** 2 - b ** 2), atol=5e-5)
    assert np.allclose(lam, truth, atol=1.5e-4), 1e3 * (lam - truth)
    # the hull alone (the bound before) is off by more and more as the ray grazes
    assert np.all(np.diff(truth - entry) > 0)


def test_level_sigma_grows_as_the_ray_grazes(hull):
    b = np.array([0.0, 0.04, 0.07, 0.085, 0.093])
    s = 0.001
    prof, _ = _profile(hull, b)
    sig = tr.level_sigma(prof, np.full(len(b), L), np.full(len(b), s))
    # head-on (b = 0) the slab is 2 s long: sigma = s; then s / cos (cos of the skin's normal to the ray) and more
    assert sig[0] == pytest.approx(s, rel=0.05)
    assert np.all(np.diff(sig) > 0)
    lo = np.sqrt((R - L + s) ** 2 - b ** 2)
    hi = np.sqrt((R - L - s) ** 2 - b ** 2)
    assert np.allclose(sig, 0.5 * (lo - hi), rtol=0.05, atol=5e-5)


def test_a_ray_past_the_shrunk_hull_gets_its_deepest_point_and_the_slab_to_its_far_side(hull):
    b = np.array([R - 0.5 * L])  # through the hull, never L deep: it misses the person
    prof, _ = _profile(hull, b)
    lam = tr.level_depth(prof, np.array([L]))
    assert lam[0] == pytest.approx(1.0, abs=2e-4)  # the deepest point: the chord's middle
    sig = tr.level_sigma(prof, np.array([L]), np.array([0.6 * L]))
    half = np.sqrt((R - 0.4 * L) ** 2 - b[0] ** 2)  # the slab deeper than L - s runs from 1 - half to 1 + half
    assert sig[0] == pytest.approx(half, rel=0.05)
    assert np.isnan(tr.level_sigma(prof, np.array([L]), np.array([0.1 * L])))[0]  # never L - s deep either


def test_a_ray_that_misses_the_hull_has_no_depth(hull):
    prof, entry = _profile(hull, [0.2])
    assert np.isnan(entry[0])
    assert np.isnan(tr.level_depth(prof, np.array([L])))[0]
    assert np.isnan(tr.level_sigma(prof, np.array([L]), np.array([0.001])))[0]


def test_standoff_sd_is_the_looseness_spread_over_the_floored_cosine():
    dep = np.array([0.001, 0.002, 0.003, 0.004, 0.005])  # IQR 2 mm
    cos = np.array([1.0, 0.5, 0.1])
    sd = tr.standoff_sd(dep, cos)
    assert np.allclose(sd, 0.002 / 1.349 / np.array([1.0, 0.5, 0.3]))
    assert np.isnan(tr.standoff_sd(dep[:1], cos)).all()


def test_an_uncertain_bound_gives_an_honest_sd_that_grows_as_the_ray_grazes():
    from scipy.stats import norm

    sigma = 0.003
    # the prediction 10 mm in front of the bound: the CP sits on the bound, which the old sd took as exact
    lam_pred, b = np.array([1.0]), np.array([1.01])
    lam, sd_exact = tr.depth_on_ray(lam_pred, np.array([sigma]), b, 0.0)
    assert lam[0] == pytest.approx(1.01) and sd_exact[0] < 0.3 * sigma  # ~ sigma / a: claims 0.7 mm
    dep = np.array([0.001, 0.002, 0.003, 0.004, 0.005])
    cos = np.array([1.0, 0.7, 0.5, 0.3])
    sb = tr.standoff_sd(dep, cos)
    entry = np.full(4, 1.005)  # the hull's own entry 5 mm in front of the bound (the stand-off 5 mm)
    lam2, sd = tr.depth_on_ray(np.full(4, 1.0), np.full(4, sigma), entry, 0.005, bound_sd=sb)
    assert np.allclose(lam2, 1.01)  # the placed depth is unchanged
    assert np.all(np.diff(sd) > 0) and sd[0] > 0.5 * sb[0]
    # far from the bound the prediction's own sd; an exact bound (tiny sd) the RMS about the truncated mode
    _, sd_far = tr.depth_on_ray(np.array([1.1]), np.array([sigma]), np.array([1.0]), 0.0, bound_sd=np.array([0.001]))
    assert sd_far[0] == pytest.approx(sigma, rel=0.01)
    _, sd_hard = tr.depth_on_ray(np.array([1.0]), np.array([sigma]), np.array([1.0]), 0.002, bound_sd=np.array([1e-7]))
    a = 0.002 / sigma
    z = norm.pdf(a) / norm.sf(a)
    want = np.sqrt(sigma ** 2 * (1 + a * z - z * z) + (sigma * z - 0.002) ** 2)  # var + (mean - mode)^2
    assert sd_hard[0] == pytest.approx(want, rel=0.02)


def test_depth_on_ray_mean_lies_behind_the_mode_and_is_the_prediction_far_from_the_bound():
    lam_pred = np.array([1.0, 1.0, 1.0])
    sigma = np.array([0.003, 0.003, 0.003])
    entry = np.array([0.95, 1.0, 1.01])
    mode, sd = tr.depth_on_ray(lam_pred, sigma, entry)
    mean, sd2 = tr.depth_on_ray(lam_pred, sigma, entry, estimate="mean")
    assert np.allclose(mode, [1.0, 1.0, 1.01]) and np.allclose(sd, sd2)
    assert mean[0] == pytest.approx(1.0, abs=1e-9)  # the bound 17 sigma ahead: nothing truncated
    assert mean[1] == pytest.approx(1.0 + 0.003 * np.sqrt(2 / np.pi), rel=1e-6)  # half-normal mean
    assert mean[2] > 1.01
    with pytest.raises(ValueError, match="estimate"):
        tr.depth_on_ray(lam_pred, sigma, entry, estimate="median")


def _similarity(rng):
    from scipy.spatial.transform import Rotation

    return 1.3, Rotation.from_rotvec(rng.normal(size=3) * 0.4).as_matrix(), rng.normal(size=3)


def _rays_through(X, rng):
    """Rays from cameras about 2 units in front of the points ``X`` through them."""
    O = X + np.array([0.0, 0.0, -2.0]) + rng.normal(size=X.shape) * 0.3
    D = X - O
    return O, D / np.linalg.norm(D, axis=1, keepdims=True)


def test_similarity_with_rays_recovers_an_exact_similarity():
    rng = np.random.default_rng(1)
    s, Rm, t = _similarity(rng)
    Ta, Tq = rng.normal(size=(5, 3)), rng.normal(size=(8, 3))
    O, D = _rays_through(s * Tq @ Rm.T + t, rng)
    s2, R2, t2 = tr.similarity_with_rays(Ta, s * Ta @ Rm.T + t, Tq, O, D)
    assert s2 == pytest.approx(s, rel=1e-8) and np.allclose(R2, Rm, atol=1e-8) and np.allclose(t2, t, atol=1e-8)


def _objective(sim, Ta, Xa, Tq, O, D):
    s, Rm, t = sim
    P = s * Tq @ Rm.T + t
    lam = np.einsum("ij,ij->i", P - O, D)
    return np.sum((s * Ta @ Rm.T + t - Xa) ** 2) + np.sum((P - O - lam[:, None] * D) ** 2)


def test_similarity_with_rays_uses_the_rays_where_the_anchors_are_few_and_noisy():
    from facelift.surgery.pyramids import similarity_from_points

    rng = np.random.default_rng(2)
    s, Rm, t = _similarity(rng)
    Ta = rng.normal(size=(4, 3)) * 0.3  # a few anchors close together (the central face), noisy
    Xa = s * Ta @ Rm.T + t + rng.normal(size=Ta.shape) * 0.02
    Tq = rng.normal(size=(12, 3))  # the sides: far from them, seen along rays only (exact clicks)
    O, D = _rays_through(s * Tq @ Rm.T + t, rng)
    alone = similarity_from_points(Ta, Xa)
    joint = tr.similarity_with_rays(Ta, Xa, Tq, O, D)
    err = [np.linalg.norm(f[0] * Tq @ f[1].T + f[2] - (s * Tq @ Rm.T + t), axis=1).mean() for f in (alone, joint)]
    assert err[1] < 0.5 * err[0], err
    assert _objective(joint, Ta, Xa, Tq, O, D) < _objective(alone, Ta, Xa, Tq, O, D)
    # no rays: the anchors' own fit
    none = tr.similarity_with_rays(Ta, Xa, np.zeros((0, 3)), np.zeros((0, 3)), np.zeros((0, 3)))
    assert np.allclose(none[1], alone[1]) and none[0] == alone[0]
