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


def test_concave_band_depth_is_the_reading_plus_the_sections_concavity():
    """looseness_concave: in the band, a dent the hull cannot see (1.7 mm inside its section's convex hull) is
    held as deep as the reading (2 mm) plus t; the convex part at the reading alone; off: the reading only."""
    import trimesh

    from facelift.surgery.deform import pyramids_hull_warp, slice_tightness

    m = trimesh.creation.icosahedron()
    B, bases = np.zeros(3), (np.asarray(m.vertices) * 0.1)[np.asarray(m.faces)]
    s = trimesh.creation.icosphere(5)
    hV, hF = np.asarray(s.vertices) * 0.080, np.asarray(s.faces, np.int64)
    s = trimesh.creation.icosphere(4)
    u = np.asarray(s.vertices)
    g = np.linalg.norm(u - [1.0, 0.0, 0.0], axis=1) * 0.0805
    V = u * (0.0805 - 0.0035 * np.exp(-0.5 * (g / 0.007) ** 2))[:, None]  # 0.5 mm outside the hull, a 3.5 mm dent
    F = np.asarray(s.faces, np.int64)
    F = F[V[F].mean(axis=1)[:, 2] < 0.06]  # open at the top: the band is measured from that border
    t = slice_tightness(V, F, (0.0, 0.0, 1.0))[0]
    A = hV[::7]
    reading = (A, np.full(len(A), 0.002))
    kw = dict(offset=0.001, cp_falloff=0.0, looseness=reading, looseness_band=10.0, tightness=t)
    off = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, **kw)
    on = pyramids_hull_warp(V, F, B, bases, B, bases, hV, hF, looseness_concave=1.0, **kw)
    used = np.zeros(len(V), bool)
    used[F.ravel()] = True
    c = np.flatnonzero(used)[np.argmin(g[used])]
    assert 0.001 < t[c] < 0.004  # the dent is a concavity of its horizontal section (1.7 mm)
    far = used & (g > 0.04) & (np.abs(V[:, 2]) < 0.05)
    r_off, r_on = np.linalg.norm(off, axis=1), np.linalg.norm(on, axis=1)
    assert np.median(np.abs(r_off[far] - 0.078)) < 3e-4  # the convex part: at the reading, both ways
    assert np.median(np.abs(r_on[far] - 0.078)) < 3e-4
    assert abs(r_off[c] - np.linalg.norm(V[c])) < 1e-9  # off: the dent (3 mm deep) is deeper than the reading
    assert abs(r_on[c] - (0.080 - 0.002 - t[c])) < 3e-4  # on: the reading plus its concavity
