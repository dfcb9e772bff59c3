"""h-neck7 (issue 11, the neck): the band's prior fused with the pyramids' depth (``looseness_fuse``) and the priors
spared beside measured CPs (``looseness_measured``)."""

import numpy as np
import pytest

from facelift.surgery.deform import TWO_SIDED_MAX, fused_move, measured_spare, pyramids_hull_warp
from conftest import band_sphere_case


def test_fused_move_known_answers():
    """On a plane (outward normal +z): a point at depth d moves to (1 - k) d + k target, along the normal only,
    inward when shallower than the target (no fade), outward when deeper, fading over ``max_excess``."""
    target = 0.004
    d = np.array([0.0, 0.002, 0.004, 0.006, 0.010, 0.016, 0.03])
    N = np.tile([0.0, 0.0, 1.0], (len(d), 1))
    D = fused_move(d, N, target, np.full(len(d), 0.5), max_excess=0.012)
    assert np.allclose(D[:, :2], 0.0)
    new_depth = d - D[:, 2]  # moving along +N makes a point shallower
    assert np.allclose(new_depth[:3], [0.002, 0.003, 0.004])  # halfway to the target, inward: no fade
    e = np.clip((d - target) / 0.012, 0.0, 1.0)
    f = 1.0 - (3 * e * e - 2 * e ** 3)
    assert np.allclose(new_depth[3:], d[3:] - 0.5 * f[3:] * (d[3:] - target))
    assert abs(new_depth[3] - (0.006 - 0.5 * (1 - (3 / 36 - 2 / 216)) * 0.002)) < 1e-12
    assert new_depth[-1] == d[-1]  # 26 mm too deep: beyond the fade, another part of the head, left alone
    # k = 1 takes it all the way (inside the fade's full-weight part); weight 0 leaves it
    assert np.allclose(d[:3] - fused_move(d, N, target, np.ones(len(d)))[:3, 2], target)
    assert np.array_equal(fused_move(d, N, target, np.zeros(len(d))), np.zeros_like(N))
    # the default fade is TWO_SIDED_MAX
    assert np.array_equal(fused_move(d, N, target, np.ones(len(d))),
                          fused_move(d, N, target, np.ones(len(d)), max_excess=TWO_SIDED_MAX))


def test_measured_spare_known_answers():
    P = np.array([[0.0, 0, 0], [0.01, 0, 0], [0.02, 0, 0], [0.05, 0, 0], [0.0, 0.005, 0]])
    w = measured_spare(P, np.zeros((1, 3)), 0.02)
    assert np.allclose(w, [0.0, 0.5, 1.0, 1.0, 3 * 0.25 ** 2 - 2 * 0.25 ** 3])
    assert np.array_equal(measured_spare(P, np.zeros((0, 3)), 0.02), np.ones(len(P)))  # nothing measured
    with pytest.raises(ValueError, match="radius"):
        measured_spare(P, np.zeros((1, 3)), 0.0)


@pytest.mark.parametrize("radius", [0.0750, 0.0770, 0.0790, 0.0810])
def test_fused_band_on_a_sphere(radius):
    """A mask sphere inside a spherical hull (80 mm), the reading 2 mm (no concavity: the prior is the reading):
    the bound moves a too-shallow sphere in to 78 mm as the one-sided default does (the fusion then has nothing
    to add), and k = 0.5 brings a too-deep one half the way out (within the fade's shortfall)."""
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * radius
    used = np.unique(F)
    off = np.linalg.norm(pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw), axis=1)[used]
    on = np.linalg.norm(pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_fuse=0.5, **kw), axis=1)[used]
    target = 0.078
    if radius > target:
        assert np.median(np.abs(on - target)) < 3e-4
        assert np.median(np.abs(on - off)) < 1e-5
    else:
        e = target - radius
        x = e / TWO_SIDED_MAX
        want = radius + 0.5 * e * (1 - (3 * x * x - 2 * x ** 3))
        assert np.allclose(off, np.linalg.norm(V[used], axis=1))  # one-sided: left too deep
        assert np.median(np.abs(on - want)) < 2e-4


def test_fuse_and_two_sided_are_alternatives_and_off_is_the_default():
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * 0.077
    with pytest.raises(ValueError, match="alternatives"):
        pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_fuse=0.5, looseness_two_sided=1.0, **kw)
    base = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    same = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_fuse=0.0, looseness_measured=V[:3],
                              looseness_measured_radius=0.0, **kw)
    assert np.array_equal(base, same)


def test_measured_points_spare_the_two_sided_move():
    """Beside a measured point the two-sided move gives way (the pyramids' depth is kept); far from it, it acts."""
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * 0.0755
    used = np.unique(F)
    m = V[used][np.argmin(V[used][:, 2])][None]  # the bottom pole, measured
    on = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_two_sided=1.0, **kw)
    spared = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_two_sided=1.0, looseness_measured=m,
                                looseness_measured_radius=0.02, **kw)
    d = np.linalg.norm(V[used] - m, axis=1)
    r_on, r_sp = np.linalg.norm(on, axis=1)[used], np.linalg.norm(spared, axis=1)[used]
    assert abs(r_sp[np.argmin(d)] - 0.0755) < 1e-9  # at the measured point: not moved
    far = d > 0.03
    assert np.allclose(r_sp[far], r_on[far])  # beyond the radius: the two-sided band as before
    assert np.all(r_sp[d < 0.02] <= r_on[d < 0.02] + 1e-12)  # between: less of the outward move
