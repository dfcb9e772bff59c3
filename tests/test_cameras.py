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
