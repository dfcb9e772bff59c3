"""Tests of the hull-constrained pyramid warp (facelift.surgery.deform.pyramids_hull_warp)."""

import numpy as np
import pytest
import trimesh

from facelift.surgery.deform import hull_offset_from_cps, pyramid_warp, pyramids_hull_warp
from facelift.errors import SurgeryError


@pytest.fixture
def ico_pyramids():
    """20 pyramids (icosahedron faces, circumradius 0.1 m) around B = 0: they tile space; identity CPs."""
    m = trimesh.creation.icosahedron()
    V = np.asarray(m.vertices) * 0.1
    return np.zeros(3), V[np.asarray(m.faces)]


def _sphere(r, sub=5):
    s = trimesh.creation.icosphere(sub)
    return np.asarray(s.vertices) * r, np.asarray(s.faces, np.int64)


def _chord_sag(r, sub=5):
    V, F = _sphere(r, sub)
    c = V[F].mean(1)
    return r - np.linalg.norm(c, axis=1).min()


def _directions(n, seed):
    rng = np.random.default_rng(seed)
    d = rng.normal(size=(n, 3))
    return d / np.linalg.norm(d, axis=1, keepdims=True)


def test_points_outside_go_onto_the_hull_points_inside_stay(ico_pyramids):
    B, bases = ico_pyramids
    bV, bF = _sphere(0.08)
    d = _directions(400, 0)
    P = np.vstack([d[:200] * 0.09, d[200:] * 0.07])  # outside / inside the r = 0.08 hull
    P0 = P.copy()
    out = pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF, offset=0.0,
                             cp_falloff=0.0)
    np.testing.assert_array_equal(P, P0)  # pure
    r = np.linalg.norm(out, axis=1)
    sag = _chord_sag(0.08)
    assert np.all(np.abs(r[:200] - 0.08) <= sag + 1e-9)
    ref = pyramid_warp(P, B, bases, B, bases)[0]  # identity up to rounding
    np.testing.assert_allclose(ref, P, atol=1e-15)
    np.testing.assert_array_equal(out[200:], ref[200:])  # deeper than offset 0: untouched
    # inward only, along the ray to the centre (closest point of a sphere)
    cos = np.einsum("ij,ij->i", out[:200], P[:200]) / (r[:200] * 0.09)
    assert cos.min() > 1 - 1e-3


def test_offset_moves_points_to_that_depth(ico_pyramids):
    B, bases = ico_pyramids
    bV, bF = _sphere(0.08)
    d = _directions(300, 1)
    P = np.vstack([d[:100] * 0.09, d[100:200] * 0.079, d[200:] * 0.07])
    out = pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF, offset=0.003,
                             cp_falloff=0.0)
    r = np.linalg.norm(out, axis=1)
    sag = _chord_sag(0.08)
    # outside, and inside but shallower than the offset: to depth 3 mm
    assert np.all(np.abs(r[:200] - 0.077) <= sag + 1e-9)
    np.testing.assert_array_equal(out[200:], pyramid_warp(P, B, bases, B, bases)[0][200:])


def test_equals_pyramid_warp_when_everything_is_inside(ico_pyramids):
    B, bases = ico_pyramids
    rng = np.random.default_rng(2)
    bases_new = bases * 1.1 + rng.normal(scale=0.003, size=bases.shape)
    bV, bF = _sphere(1.0, 3)
    P = _directions(500, 3) * rng.uniform(0.02, 0.12, size=(500, 1))
    out = pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases_new, bV, bF, offset=0.0)
    ref, inside = pyramid_warp(P, B, bases, B, bases_new)
    assert inside.all()
    np.testing.assert_array_equal(out, ref)


def test_cps_keep_their_positions_and_the_correction_fades_around_them(ico_pyramids):
    B, bases = ico_pyramids
    bV, bF = _sphere(0.07)  # every CP (radius 0.1) lies outside this hull
    cps = np.unique(bases.reshape(-1, 3), axis=0)
    d = _directions(2000, 4)
    P = np.vstack([cps, d * 0.09])
    out = pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF, offset=0.0, cp_falloff=0.1)
    np.testing.assert_allclose(out[: len(cps)], cps, atol=1e-15)  # CPs are pyramid corners: exact up to rounding
    diag = np.linalg.norm(P.max(0) - P.min(0))
    dist = np.min(np.linalg.norm(P[len(cps):, None] - cps[None], axis=2), axis=1)
    far = dist > 0.1 * diag
    assert far.sum() > 10
    r = np.linalg.norm(out[len(cps):], axis=1)
    assert np.all(np.abs(r[far] - 0.07) <= _chord_sag(0.07) + 1e-9)
    # near a CP the move is partial: between the hull and the original radius
    near = (dist > 0) & (dist < 0.05 * diag)
    assert near.any() and np.all((r[near] > 0.07 - 1e-9) & (r[near] < 0.09 + 1e-12))
    # inward only, never further than onto the hull
    move = np.linalg.norm(out[len(cps):] - P[len(cps):], axis=1)
    assert move.max() <= 0.02 + _chord_sag(0.07) + 1e-9


def test_band_pulls_the_border_both_ways_and_leaves_the_middle(ico_pyramids):
    B, bases = ico_pyramids
    V, F = _sphere(0.06, 4)
    cap = (V[F][:, :, 2] > 0.02).all(1)  # a spherical cap: one boundary loop at z = 0.02
    used = np.unique(F[cap])
    P = V[used]
    Fl = np.searchsorted(used, F[cap])
    bV, bF = _sphere(0.07)  # the cap lies 1 cm inside the hull: the clamp alone does nothing
    only_clamp = pyramids_hull_warp(P, Fl, B, bases, B, bases, bV, bF, offset=0.0, cp_falloff=0.0)
    ref = pyramid_warp(P, B, bases, B, bases)[0]
    np.testing.assert_array_equal(only_clamp, ref)
    out = pyramids_hull_warp(P, Fl, B, bases, B, bases, bV, bF, offset=0.0, clamp=False, band=0.15, cp_falloff=0.0)
    from facelift.geometry.topology import boundary_loops

    border = np.asarray(boundary_loops(Fl)[0])
    r = np.linalg.norm(out, axis=1)
    assert np.all(np.abs(r[border] - 0.07) <= _chord_sag(0.07) + 1e-9)  # weight 1 at the border
    pole = np.argmax(P[:, 2])
    np.testing.assert_array_equal(out[pole], ref[pole])  # weight 0 far inside
    assert np.all((r >= 0.06 - 1e-9) & (r <= 0.07 + 1e-9))


def test_offset_auto_is_the_first_quartile_of_cp_depths():
    bV, bF = _sphere(0.1)
    d = _directions(13, 5)
    depths = np.array([0.0, 0.0, 0.0, 0.001, 0.002, 0.002, 0.003, 0.004, 0.006, 0.01, 0.02, 0.03, 0.04])
    # the first three are "snapped" (on a vertex of the hull, exactly)
    cps = d * (0.1 - depths)[:, None]
    cps[:3] = bV[[0, 10, 20]]
    est = hull_offset_from_cps(cps, bV, bF, tol=1e-9)
    sag = _chord_sag(0.1)
    true = np.percentile(depths[3:], 25)
    assert abs(est - true) <= sag
    assert hull_offset_from_cps(bV[[0, 1, 2]], bV, bF, tol=1e-9) == 0.0


def test_behind_the_barycenter_is_refused():
    # a single pyramid around +z: points below B are outside every cone and behind no base
    B = np.zeros(3)
    bases = np.array([[[0.1, 0, 0.1], [-0.05, 0.087, 0.1], [-0.05, -0.087, 0.1]]])
    bV, bF = _sphere(0.2, 3)
    P = np.array([[0.0, 0.0, 0.05], [0.0, 0.0, -0.05]])
    with pytest.raises(SurgeryError, match="behind the barycenter"):
        pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF)


def test_bad_offset_string_is_refused(ico_pyramids):
    B, bases = ico_pyramids
    bV, bF = _sphere(0.1, 3)
    with pytest.raises(ValueError, match="offset"):
        pyramids_hull_warp(np.zeros((1, 3)) + 0.01, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF,
                           offset="big")


def test_default_offset_is_estimated_from_the_cps(ico_pyramids):
    # CPs 2 mm inside a hull of radius 0.1: with the default offset, outside points land 2 mm inside
    B, bases = ico_pyramids
    bV, bF = _sphere(0.102)
    d = _directions(300, 6)
    P = d * 0.12
    out = pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF, cp_falloff=0.0)
    r = np.linalg.norm(out, axis=1)
    assert np.all(np.abs(r - 0.100) <= 2 * _chord_sag(0.102) + 1e-9)


def test_auto_offset_is_capped(ico_pyramids):
    # a hull far larger than the face: the CP depths say ~0.9 m; the cap keeps the move to 3 % of the diagonal
    B, bases = ico_pyramids
    bV, bF = _sphere(1.0, 3)
    P = _directions(200, 7) * 0.09
    out = pyramids_hull_warp(P, np.zeros((0, 3), np.int64), B, bases, B, bases, bV, bF, cp_falloff=0.0)
    diag = np.linalg.norm(P.max(0) - P.min(0))
    np.testing.assert_array_equal(out, pyramid_warp(P, B, bases, B, bases)[0])  # all deeper than the cap
    assert 0.03 * diag < 0.9
