"""Points beyond a lens's fold are projected outside the photograph, not back into it as ghosts
(geometry.cameras.beyond_fold; session 14's review: Camera.project did not mask them)."""

import numpy as np
import pytest

from facelift.geometry.cameras import (FOLD_FAR, beyond_fold, distort_normalized, fold_radii, look_at)


def _cam(dist):
    # a face close-up: 1 m in front of the face, 2000 px focal length, 1000 x 1000 px (0.35 focal lengths to a corner)
    return look_at("c", [0, 1.6, 1.0], [0, 1.6, 0], [0, 1, 0], f=2000, width=1000, height=1000, dist=dist)


def test_barrel_lens_feet_are_not_ghosts():
    cam = _cam([-0.25, 0, 0, 0, 0])  # folds at r = 1/sqrt(0.75) = 1.155 (49 degrees off the axis)
    feet = np.array([[0.0, 1.6 - 1.9, 0.0], [0.2, 1.6 - 1.95, 0.0]])  # about 1.9 focal lengths below the axis
    Xc = cam.to_camera(feet)
    raw = distort_normalized(Xc[:, :2] / Xc[:, 2:3], cam.dist) * 2000 + 499.5
    assert cam.in_image(raw).all()  # the polynomial alone brings them back into the photograph
    uv = cam.project(feet)
    assert not cam.in_image(uv).any()
    assert np.isfinite(uv).all() and (np.abs(uv - 499.5).max(axis=1) > 0.5 * FOLD_FAR * 2000).all()
    assert uv[0, 1] > 499.5  # out along its own direction (below the centre: image y down)


def test_points_before_the_fold_are_unchanged_bit_for_bit():
    cam = _cam([-0.25, 0.02, 0.001, -0.002, 0.0])
    rng = np.random.default_rng(3)
    X = np.c_[rng.uniform(-1.3, 1.3, (2000, 2)) + [0, 1.6], rng.uniform(-0.1, 0.1, 2000)]
    Xc = cam.to_camera(X)
    xn = Xc[:, :2] / Xc[:, 2:3]
    inside = np.hypot(xn[:, 0], xn[:, 1]) < 1.25  # its fold: r = 1.32
    d = distort_normalized(xn[inside], cam.dist)
    want = np.c_[2000 * d[:, 0] + 499.5, 2000 * d[:, 1] + 499.5]
    assert np.array_equal(cam.project(X[inside]), want)
    far = beyond_fold(xn, cam.dist)
    assert far is not None and not far[inside].any() and far[np.hypot(xn[:, 0], xn[:, 1]) > 1.4].all()


@pytest.mark.parametrize("dist", [[0.1, 0.01, 0, 0, 0], [0.6, 0.2, 0.001, -0.001, 0.02, 0.9, 0.25, 0.03], [0, 0, 0, 0, 0]])
def test_lenses_that_do_not_fold(dist):
    cam = _cam(dist)
    assert np.isinf(fold_radii(cam.dist)).all()
    assert beyond_fold(np.array([[3.0, 4.0]]), cam.dist) is None


def test_rational_pole_is_a_fold():
    # denominator 1 - 0.5 r^2 reaches 0 at r = 1.414: the fold is found before it
    lim = fold_radii(np.array([0, 0, 0, 0, 0, -0.5, 0, 0], float))
    assert np.isfinite(lim).all() and (lim < 1.4143).all() and (lim > 1.3).all()
    cam = _cam([0, 0, 0, 0, 0, -0.5, 0, 0])
    uv = cam.project(np.array([[0.0, 1.6 - 2.5, 0.0]]))  # beyond the pole: the raw model mirrors it into the image
    assert not cam.in_image(uv).any()
