"""h-neck6 (issue 11, the neck): the looseness band held at its depth from both sides (``looseness_two_sided``)."""

import numpy as np
import pytest

from facelift.surgery.deform import TWO_SIDED_MAX, pyramids_hull_warp, two_sided_move
from conftest import band_sphere_case


def _plane(depths):
    """Points at the given depths (metres) under a hull plane z = 0 (outward normal +z)."""
    d = np.asarray(depths, float)
    P = np.column_stack([np.arange(len(d)) * 0.01, np.zeros(len(d)), -d])
    C = P.copy()
    C[:, 2] = 0.0
    N = np.tile([0.0, 0.0, 1.0], (len(d), 1))
    return -d, C, N, P


def test_two_sided_move_known_answers():
    excess = np.array([-0.001, 0.0, 0.001, 0.004, 0.0079, 0.008, 0.02])
    S, C, N, P = _plane(0.003 + excess)
    D = two_sided_move(S, C, N, P, np.full(len(P), 0.003), np.ones(len(P)))
    assert np.allclose(D[:, :2], 0.0)  # along the hull's normal only
    e = np.clip(excess / TWO_SIDED_MAX, 0.0, 1.0)
    want = np.where(excess > 0, excess * (1.0 - (3 * e ** 2 - 2 * e ** 3)), 0.0)
    assert np.allclose(D[:, 2], want, atol=1e-12)
    assert D[0, 2] == 0.0 and D[1, 2] == 0.0  # at or shallower than the depth: untouched (the clamp's side)
    assert abs(D[2, 2] - 0.001 * (1 - (3 * 0.125 ** 2 - 2 * 0.125 ** 3))) < 1e-12  # 1 mm too deep: ~0.96 mm out
    assert D[5, 2] == 0.0 and D[6, 2] == 0.0  # beyond TWO_SIDED_MAX: another part of the head, left alone
    # the weight scales it; a point never crosses the target depth
    D2 = two_sided_move(S, C, N, P, 0.003, np.full(len(P), 0.5))
    assert np.allclose(D2, 0.5 * D)
    D3 = two_sided_move(S, C, N, P, 0.003, np.ones(len(P)), max_excess=0.016)  # a wider fade: 8 mm excess half out
    assert abs(D3[5, 2] - 0.008 * 0.5) < 1e-12 and D3[6, 2] == 0.0
    deep = -S >= 0.003
    assert np.all(-(S[deep] + D[deep, 2]) >= 0.003 - 1e-12)


@pytest.mark.parametrize("radius", [0.0755, 0.0775, 0.081])
def test_band_held_at_the_reading_from_both_sides(radius):
    """A mask sphere inside a spherical hull (80 mm), the reading 2 mm: the one-sided band (default) moves it in
    when it lies shallower than 78 mm and leaves it when deeper; the two-sided one also brings a deeper one
    (75.5 / 77.5 mm: 2.5 / 0.5 mm too deep) out to 78 mm, to within the fade's own shortfall."""
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * radius
    used = np.unique(F)
    off = np.linalg.norm(pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw), axis=1)[used]
    on = np.linalg.norm(pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_two_sided=1.0, **kw),
                        axis=1)[used]
    target = 0.078
    if radius > target:  # too shallow: both move it in to the reading, identically
        assert np.median(np.abs(off - target)) < 3e-4
        assert np.array_equal(off, on)
    else:
        e = target - radius
        x = e / TWO_SIDED_MAX
        want = radius + e * (1 - (3 * x * x - 2 * x ** 3))
        assert np.allclose(off, np.linalg.norm(V[used], axis=1))  # one-sided: left too deep
        assert np.median(np.abs(on - want)) < 2e-4  # two-sided: out towards the reading
        assert np.all(on <= target + 3e-4)  # never beyond it


def test_two_sided_zero_is_the_default():
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    V = u * 0.0755
    a = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    b = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_two_sided=0.0, **kw)
    assert np.array_equal(a, b)


def test_two_sided_drop_spares_the_upper_band():
    """looseness_two_sided_drop: the outward move only from that far below the barycenter (fading in over the
    ramp); above it the too-deep mask stays where the one-sided band leaves it, far below it comes out as without."""
    u, F, B, bases, hV, hF, kw = band_sphere_case()
    kw = dict(kw, looseness_below=((0.0, 0.0, 1.0), 0.01))
    V = u * 0.0755
    used = np.unique(F)
    one = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    two = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_two_sided=1.0, **kw)
    drop = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_two_sided=1.0,
                              looseness_two_sided_drop=0.04, **kw)
    z = V[used, 2]
    hi, lo = used[z > -0.04], used[z < -0.05 - 0.001]
    assert np.allclose(drop[hi], one[hi])  # above the drop: as the one-sided band
    assert np.allclose(drop[lo], two[lo])  # below drop + ramp: as the two-sided band
    assert np.linalg.norm(two[lo], axis=1).min() > np.linalg.norm(one[lo], axis=1).max() - 1e-9
