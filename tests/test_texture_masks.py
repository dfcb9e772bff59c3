"""The texture keeps the backdrop out: a face with a corner off the person in a photograph takes no texture from it
(trial 10: a 14 mm hull's rim, looser than the 5 mm silhouette margin, took the blue backdrop at the top of the head
and on the shoulders)."""

import numpy as np

from facelift.geometry.cameras import look_at
from facelift.texture.views import on_mask, view_quality


def _grid(n=8):
    """A flat (n x n)-cell square in z = 0, 0.2 m wide, facing +z."""
    x = np.linspace(-0.1, 0.1, n + 1)
    X, Y = np.meshgrid(x, x)
    V = np.column_stack([X.ravel(), Y.ravel(), np.zeros(X.size)])
    i = np.arange(n * (n + 1)).reshape(n, n + 1)[:, :n].ravel()
    F = np.vstack([np.column_stack([i, i + 1, i + n + 2]), np.column_stack([i, i + n + 2, i + n + 1])])
    return V, F


def test_on_mask_reads_the_nearest_pixel_and_nothing_outside():
    m = np.zeros((4, 6), bool)
    m[1:3, 2:5] = True
    uv = np.array([[2.0, 1.0], [4.4, 2.4], [1.6, 1.0], [5.0, 3.0], [-1.0, 0.0], [2.0, 9.0], [np.nan, 1.0]])
    np.testing.assert_array_equal(on_mask(m, uv), [True, True, True, False, False, False, False])


def test_faces_on_the_backdrop_take_nothing_from_that_photograph():
    V, F = _grid()
    cam = look_at("c", [0.0, 0.0, 1.0], [0.0, 0.0, 0.0], [0, 1, 0], f=1000, width=400, height=400)
    q0, _ = view_quality(V, F, [cam], margin=0.0)
    assert (q0[:, 0] > 0).mean() > 0.9  # the whole square is seen
    uv = cam.project(V)
    person = np.zeros((400, 400), bool)
    person[:, : int(np.round(cam.project(np.zeros((1, 3)))[0, 0])) + 1] = True  # the left half of the image
    q, _ = view_quality(V, F, [cam], margin=0.0, masks=[person])
    on = on_mask(person, uv)[F].all(axis=1)
    assert 0.3 < on.mean() < 0.7
    np.testing.assert_array_equal(q[~on, 0], 0.0)  # a corner on the backdrop: nothing from it
    np.testing.assert_array_equal(q[on, 0], q0[on, 0])  # the rest as without the mask
    q2, _ = view_quality(V, F, [cam], margin=0.0, masks=[None])  # no mask: as before
    np.testing.assert_array_equal(q2, q0)
