"""Tests of the outward hull pull where the hull is tight (facelift.surgery.deform.outward_pull, slice_tightness)."""

import numpy as np
import pytest
import trimesh

from facelift.surgery.deform import pyramids_hull_warp, slice_tightness


@pytest.fixture(scope="module")
def ico_pyramids():
    """20 pyramids (icosahedron faces, circumradius 0.1 m) around B = 0: they tile space; identity CPs."""
    m = trimesh.creation.icosahedron()
    V = np.asarray(m.vertices) * 0.1
    return np.zeros(3), V[np.asarray(m.faces)]


def _sphere(r, sub=4):
    s = trimesh.creation.icosphere(sub)
    return np.asarray(s.vertices) * r, np.asarray(s.faces, np.int64)


def _dented(r, depth, sigma, axis=(1.0, 0.0, 0.0)):
    """A sphere of radius r with a smooth Gaussian dent of ``depth`` around ``axis`` (a concavity)."""
    V, F = _sphere(r)
    u = V / np.linalg.norm(V, axis=1, keepdims=True)
    g = np.linalg.norm(u - np.asarray(axis), axis=1) * r  # ~ surface distance from the dent's centre
    return V - (depth * np.exp(-0.5 * (g / sigma) ** 2))[:, None] * u, F, g


def test_tightness_is_zero_on_a_convex_body_and_positive_in_a_dent():
    V, F, g = _dented(0.075, 0.008, 0.007)
    t = slice_tightness(V, F, (0.0, 0.0, 1.0))[0]
    assert np.all(t >= 0)
    side = np.abs(V[:, 2]) < 0.95 * 0.075  # away from the poles (tiny sections)
    assert np.percentile(t[(g > 0.04) & side], 99) < 3e-4  # the convex part: on its section's hull
    assert t[np.argmin(g)] > 0.004  # the dent's centre: deep inside its section's hull


def test_outward_pull_brings_a_too_thin_sphere_to_the_hull_and_leaves_a_concavity(ico_pyramids):
    """The mask (r = 75 mm, dent of 8 mm) inside a tight hull (r = 80 mm): out to depth offset, dent kept."""
    B, bases = ico_pyramids
    hV, hF = _sphere(0.080, 5)
    V, F, g = _dented(0.075, 0.008, 0.007)
    t = slice_tightness(V, F, (0.0, 0.0, 1.0))[0]
    kw = dict(offset=0.001, cp_falloff=0.0)
    before = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    np.testing.assert_allclose(before, V, atol=1e-12)  # inward only: nothing to do inside the hull
    out = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, tightness=t, outward=True, **kw)
    r0, r = np.linalg.norm(V, axis=1), np.linalg.norm(out, axis=1)
    far = g > 0.03
    # the convex part goes out to depth ~offset (79 mm), never outside the hull
    assert np.all(r < 0.080)
    assert np.median(np.abs(r[far] - 0.079)) < 5e-4
    # the dent keeps (most of) its depth: its centre moves much less than the convex part
    c = np.argmin(g)
    assert r[c] - r0[c] < 0.5 * np.median(r[far] - r0[far])
    assert np.median(r[far]) - r[c] > 0.008
    # smooth and fold-free: every face keeps its orientation
    n0 = np.cross(V[F[:, 1]] - V[F[:, 0]], V[F[:, 2]] - V[F[:, 0]])
    n1 = np.cross(out[F[:, 1]] - out[F[:, 0]], out[F[:, 2]] - out[F[:, 0]])
    assert np.einsum("ij,ij->i", n0, n1).min() > 0


def test_outward_pull_leaves_a_loose_hull_alone(ico_pyramids):
    """A hull far outside the mask (a loose capture: 20 mm, beyond twice the 6 mm cap) does not inflate it."""
    B, bases = ico_pyramids
    hV, hF = _sphere(0.095, 5)
    V, F, _ = _dented(0.075, 0.008, 0.007)
    t = slice_tightness(V, F, (0.0, 0.0, 1.0))[0]
    out = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, offset=0.001, cp_falloff=0.0, tightness=t,
                             outward=True)
    np.testing.assert_allclose(out, V, atol=1e-12)


def test_outward_needs_faces_and_tightness(ico_pyramids):
    B, bases = ico_pyramids
    hV, hF = _sphere(0.08, 3)
    V, F = _sphere(0.07, 2)
    with pytest.raises(ValueError, match="outward"):
        pyramids_hull_warp(V, np.zeros((0, 3), np.int64), B, bases, B, bases, hV, hF, offset=0.0, outward=True)


def test_the_shipped_tightness_is_the_builtin_templates():
    """``tightness.npz`` beside the built-in template was made from its geometry (else run time recomputes it)."""
    from pathlib import Path

    from facelift.surgery import pipeline
    from facelift.surgery.template import load_template

    T = load_template("makehuman")
    with np.load(Path(T.path).parent / pipeline.TIGHTNESS_FILE) as z:
        assert str(z["key"]) == pipeline._tightness_key(T)
        depth, radius = z["depth"], z["radius"]
    assert depth.shape == radius.shape == (T.mesh.n_vertices,)
    # the chin and nose tip are on their sections' hulls, the inner eye corners deep inside theirs
    i = {n: T.cp_vertex[T.cp_index(n)] for n in ("chin", "nose_tip", "eye_inner_l")}
    assert depth[i["chin"]] < 1e-4 and depth[i["nose_tip"]] < 1e-4 and depth[i["eye_inner_l"]] > 0.005


def test_local_looseness_interpolates_the_cps_depths_and_falls_back_to_the_prior():
    from facelift.surgery.deform import local_looseness

    A = np.array([[0.0, 0, 0], [0.1, 0, 0]])
    d = np.array([0.004, 0.001])
    P = np.array([[0.0, 0, 0], [0.1, 0, 0], [0.05, 0, 0], [0.0, 1.0, 0]])
    got = local_looseness(P, A, d, width=0.01, prior=0.002, prior_weight=1.0)
    # at an anchor: (w0 prior + d_a) / (w0 + 1) (the other anchor's weight e^-100 ~ 0); far away: the prior
    assert got[0] == pytest.approx((0.002 + 0.004) / 2, rel=1e-9)
    assert got[1] == pytest.approx((0.002 + 0.001) / 2, rel=1e-9)
    w = np.exp(-25.0)  # midway: 0.05 / 0.01 = 5 widths from each anchor, weight e^-25
    assert got[2] == pytest.approx((0.002 + w * 0.005) / (1 + 2 * w), rel=1e-9)
    assert got[3] == pytest.approx(0.002, rel=1e-12)
    assert np.allclose(local_looseness(P, np.zeros((0, 3)), np.zeros(0), width=0.01, prior=0.003), 0.003)
    with pytest.raises(ValueError, match="width"):
        local_looseness(P, A, d, width=0.0, prior=0.002)
