import numpy as np
import pytest
from hypothesis import given, settings, strategies as st

from facelift.geometry.cameras import Camera, look_at


def cam(dist=None):
    return look_at("c", [0.3, 0.2, -2.0], [0, 0, 0], [0, 1, 0], f=1200, width=1024, height=768, dist=dist)


def test_look_at_conventions():
    c = look_at("c", [0, 0, -2], [0, 0, 0], [0, 1, 0], f=1000, width=1024, height=768)
    assert np.allclose(c.center, [0, 0, -2])
    assert np.linalg.det(c.R) == pytest.approx(1)
    # the target projects to the principal point = image centre with pixel centres at integers
    assert np.allclose(c.project(np.zeros((1, 3))), [[511.5, 383.5]])
    # world up appears towards smaller v (image y points down)
    assert c.project(np.array([[0, 0.1, 0]]))[0, 1] < 383.5
    assert c.depth(np.zeros((1, 3)))[0] == pytest.approx(2)


def test_projection_matches_opencv():
    import cv2

    c = cam(dist=[0.1, -0.05, 0.001, 0.002, 0.01])
    X = np.random.default_rng(0).normal(size=(50, 3)) * 0.3
    ref = cv2.projectPoints(X, cv2.Rodrigues(np.ascontiguousarray(c.R))[0], c.t, c.K, c.dist)[0].reshape(-1, 2)
    assert np.allclose(c.project(X), ref, atol=1e-9)


@settings(max_examples=30, deadline=None)
@given(st.floats(-0.4, 0.4), st.floats(-0.4, 0.4), st.floats(-0.2, 0.2), st.floats(-0.1, 0.1))
def test_normalized_inverts_projection(x, y, k1, p1):
    c = cam(dist=[k1, 0.0, p1, 0.0, 0.0])
    X = np.array([[x, y, 0.0]])
    uv = c.project(X)
    Xc = c.to_camera(X)
    assert np.allclose(c.normalized(uv), Xc[:, :2] / Xc[:, 2:], atol=1e-9)


def test_camera_arrays_are_readonly():
    c = cam()
    with pytest.raises(ValueError):
        c.K[0, 0] = 1
    assert isinstance(c, Camera)


# ---------------------------------------------------------------- the one lens model (issue 14)

STRONG = [-0.35, 0.15, 0.002, -0.0015, 0.0]


def test_distort_pixels_inverts_undistort_pixels():
    from facelift.geometry.cameras import distort_pixels

    c = cam(dist=STRONG)
    q = np.random.default_rng(2).uniform([0, 0], [1023, 767], (200, 2))
    assert np.abs(distort_pixels(c.undistort_pixels(q), c) - q).max() < 1e-8
    X = np.random.default_rng(3).normal(size=(20, 3)) * 0.2
    ideal = Camera("i", c.K, c.R, c.t, c.width, c.height).project(X)
    assert np.abs(distort_pixels(ideal, c) - c.project(X)).max() < 1e-9  # ideal -> distorted is the lens
    plain = cam()
    assert np.array_equal(distort_pixels(q, plain), q)


def test_canvas_maps_send_each_photograph_pixel_to_the_canvas_pixel_of_the_same_ray():
    from facelift.geometry.cameras import canvas_maps, pinhole_canvas

    c = cam(dist=STRONG)
    pc, off = pinhole_canvas(c)
    assert not pc.has_distortion and pc.width > c.width and pc.height > c.height
    assert np.allclose(pc.K[:2, 2], c.K[:2, 2] + off)
    mx, my = canvas_maps(c, pc)
    X = np.c_[np.random.default_rng(4).uniform(-0.5, 0.5, (30, 2)), np.zeros(30)]
    q = np.round(c.project(X)).astype(int)  # photograph pixels...
    ok = c.in_image(q)
    assert ok.sum() > 10
    ray = c.normalized(q[ok].astype(float))  # ...and the canvas pixel on the same ray
    want = pc.project((np.c_[ray, np.ones(len(ray))] - c.t) @ c.R)  # the world point at depth 1 on that ray
    got = np.c_[mx[q[ok, 1], q[ok, 0]], my[q[ok, 1], q[ok, 0]]]
    assert np.abs(got - want).max() < 1e-3
    assert (mx.min() >= 0) and (mx.max() <= pc.width - 1) and (my.min() >= 0) and (my.max() <= pc.height - 1)
    c0 = cam()
    assert pinhole_canvas(c0)[0] is c0 and np.array_equal(pinhole_canvas(c0)[1], [0, 0])


def test_remap_to_distorted_nearest_keeps_values_and_borders():
    from facelift.geometry.cameras import remap_to_distorted

    img = np.arange(20, dtype=np.int64).reshape(4, 5)
    mx = np.array([[0.4, 4.6, -2.0]], np.float32)
    my = np.array([[0.0, 3.4, 1.0]], np.float32)
    assert remap_to_distorted(img, (mx, my), nearest=True).tolist() == [[0, 19, 5]]  # border replicated
    assert remap_to_distorted(img, (mx, my), nearest=True, border_value=-1).tolist() == [[0, -1, -1]]
    f = img.astype(np.float32)
    lin = remap_to_distorted(f, (np.array([[1.5]], np.float32), np.array([[2.0]], np.float32)))
    assert lin[0, 0] == pytest.approx(11.5)
