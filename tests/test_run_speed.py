"""The `facelift run` path's shortcuts (issue 12) give the answers of the long way."""

from __future__ import annotations

import numpy as np


def _sphere_body():
    import trimesh

    from facelift.geometry.mesh import Mesh

    s = trimesh.creation.icosphere(5, radius=0.1)
    return Mesh(np.asarray(s.vertices), np.asarray(s.faces, np.int64))


def test_cps_outside_the_body_on_the_faces_near_them_equal_the_whole_body():
    from facelift.api import CP_NEAR_BODY, _outside_body
    from facelift.surgery.triangulate import outside_hull

    body = _sphere_body()
    # a cluster on one side (the face): the near faces hold the answer
    u = np.array([[1.0, 0.1, 0.0], [1.0, -0.1, 0.05], [1.0, 0.0, -0.1]])
    P = 0.1 * u / np.linalg.norm(u, axis=1, keepdims=True) * np.array([[0.98], [1.02], [1.0]])
    got, want = _outside_body(P, body), outside_hull(P, body)
    assert np.array_equal(got, want) and np.allclose(got, [-0.002, 0.002, 0.0], atol=2e-4)
    # a point deep inside (farther than CP_NEAR_BODY from the surface): the whole body answers, the same
    Q = np.vstack([P, [[0.0, 0.0, 0.0]]])
    assert 0.1 > CP_NEAR_BODY
    assert np.array_equal(_outside_body(Q, body), outside_hull(Q, body))
    assert np.isclose(_outside_body(Q, body)[-1], -0.1, atol=2e-4)
    assert _outside_body(np.zeros((0, 3)), body).shape == (0,)
    # a CP 3 cm out: beyond the first radius, within the second: the same answer
    from facelift.api import CP_NEAR_BODY_FIRST

    R = np.vstack([P, 0.13 * u[:1] / np.linalg.norm(u[0])])
    assert CP_NEAR_BODY_FIRST < 0.03 < CP_NEAR_BODY
    got = _outside_body(R, body)
    assert np.array_equal(got, outside_hull(R, body)) and np.isclose(got[-1], 0.03, atol=3e-4)


def test_faces_meeting_a_box_from_vertex_bits_equal_the_corner_min_max():
    from facelift.api import _faces_meeting_box

    rng = np.random.default_rng(5)
    V = np.round(rng.uniform(-1, 1, (400, 3)), 1)  # on a grid: corners exactly on the box's planes too
    F = rng.integers(0, 400, (3000, 3))
    for lo, hi in (([-0.2, -0.3, 0.0], [0.2, 0.3, 0.5]), ([0.5, 0.5, 0.5], [0.5, 0.5, 0.5]), ([2, 2, 2], [3, 3, 3])):
        lo, hi = np.asarray(lo, float), np.asarray(hi, float)
        X = V[F]
        want = ((X.max(1) >= lo) & (X.min(1) <= hi)).all(1)
        got = _faces_meeting_box(V, F, lo, hi)
        assert np.array_equal(got, want)
    assert 0 < _faces_meeting_box(V, F, np.array([-0.2, -0.3, 0.0]), np.array([0.2, 0.3, 0.5])).sum() < len(F)


def test_camera_coordinates_are_the_cameras_own():
    from facelift.geometry.cameras import look_at
    from facelift.viz.render import camera_coordinates

    rng = np.random.default_rng(3)
    cam = look_at("c", eye=[0.3, -1.2, 0.4], target=[0.0, 0.0, 0.1], up=[0, 0, 1], f=800.0, width=640, height=480)
    V = rng.normal(size=(1000, 3))
    want = cam.to_camera(V)
    assert np.allclose(camera_coordinates(cam, V), want, rtol=0, atol=1e-12)
    z = camera_coordinates(cam, V, rows=(2,))
    assert z.shape == (1000, 1) and np.allclose(z[:, 0], want[:, 2], rtol=0, atol=1e-12)
    assert not np.allclose(want[:, 2], want[:, 0])  # (rows are told apart)
