"""h-neck5 (issue 11, the neck): the outward pull's border hold released along the measured lower seam."""

import numpy as np

from facelift.geometry.topology import boundary_loops
from facelift.surgery.deform import outward_pull


def _grid(n=9, h=0.004):
    """A flat n x n grid at z = 0 (faces counter-clockwise seen from +z), and its border vertices."""
    x, y = np.meshgrid(np.arange(n) * h, np.arange(n) * h, indexing="ij")
    P = np.column_stack([x.ravel(), y.ravel(), np.zeros(n * n)])
    i = np.arange(n - 1)[:, None] * n + np.arange(n - 1)[None]
    i = i.ravel()
    F = np.vstack([np.column_stack([i, i + n, i + 1]), np.column_stack([i + 1, i + n, i + n + 1])])
    border = np.zeros(n * n, bool)
    for loop in boundary_loops(F):
        border[np.asarray(loop)] = True
    return P, F, border


def _pull(release=None, depth_inside=0.006):
    P, F, border = _grid()
    S = np.full(len(P), -depth_inside)  # the mask lies depth_inside behind a hull plane above it
    N = np.tile([0.0, 0.0, 1.0], (len(P), 1))
    C = P + depth_inside * N
    D = outward_pull(P, F, S, C, N, np.zeros(len(P)), 0.002, np.array([[1.0, 1.0, 1.0]]), tol=0.001,
                     spread=0.008, max_pull=0.006, cp_radius=0.006, release=release)
    return D, border


def test_border_held_by_default():
    D, border = _pull()
    assert np.all(D[border] == 0.0)
    assert D[~border, 2].max() > 1e-4  # the inside is pulled out, towards 2 mm under the hull


def test_released_border_reaches_the_target_depth():
    D0, border = _pull()
    D1, _ = _pull(release=border)
    # free border: pulled out too, about as far as the 4 mm the target asks (6 mm deep, target 2 mm), never past it
    assert np.all(D1[border, 2] > 1e-3)
    assert np.all(D1[:, 2] <= 0.004 + 1e-9)
    assert D1[~border, 2].mean() > D0[~border, 2].mean()
    assert np.allclose(D1[:, :2], 0.0, atol=1e-9)  # along the hull's normal only


def test_release_nothing_is_the_default():
    D0, border = _pull()
    D1, _ = _pull(release=np.zeros_like(border))
    assert np.array_equal(D0, D1)
