"""Work the photo stages share between their calls gives the same answers as doing it again (issue 12).

:func:`facelift.surgery.silhouette.foreground` keeps a read-only photograph's backdrop statistics
(``silhouette._backdrops``); a box keyed with them must be the box keyed afresh, bit for bit, in any order of
boxes, and a photograph that can change is never cached.  :meth:`facelift.geometry.cameras.Camera.project_depth` is ``project`` and ``depth`` in one transform.
"""

from __future__ import annotations

import gc

import numpy as np
import pytest

from facelift.geometry.cameras import Camera
from facelift.surgery import silhouette as S


def _photo(seed=0, h=160, w=140):
    """A backdrop with noise and a person-like blob touching the bottom edge, uint8."""
    rng = np.random.default_rng(seed)
    img = np.empty((h, w, 3), np.float64)
    img[:] = (40.0, 120.0, 200.0)
    yy, xx = np.mgrid[0:h, 0:w]
    blob = ((xx - w / 2) / (0.28 * w)) ** 2 + ((yy - 0.62 * h) / (0.35 * h)) ** 2 < 1.0
    img[blob] = (190.0, 150.0, 120.0)
    img[(yy > 0.9 * h) & (np.abs(xx - w / 2) < 0.2 * w)] = (180.0, 140.0, 110.0)  # the neck to the border
    img += rng.normal(0.0, 2.5, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _same(a: S.Foreground, b: S.Foreground):
    assert a.alpha.tobytes() == b.alpha.tobytes()
    assert a.confidence == b.confidence and a.reason == b.reason
    assert np.asarray(a.backdrop).tobytes() == np.asarray(b.backdrop).tobytes()


BOXES = [(10, 12, 100, 120), (20, 30, 60, 70), (0, 0, 140, 160), (5, 40, 130, 119), (70, 80, 60, 60)]


@pytest.mark.parametrize("order", [(0, 1, 2, 3, 4), (1, 4, 0, 3, 2), (2, 0, 1, 4, 3), (4, 3, 2, 1, 0)])
def test_cached_keys_are_the_fresh_keys_in_any_order(order):
    base = _photo(1)
    fresh = [S.foreground(base.copy(), box=BOXES[k]) for k in order]  # writeable copies: never cached
    frozen = base.copy()
    frozen.flags.writeable = False
    cached = [S.foreground(frozen, box=BOXES[k]) for k in order]
    assert S._backdrops(frozen)  # (the cache was used)
    for a, b in zip(fresh, cached):
        _same(a, b)
    assert any(f.usable for f in fresh)


def test_the_whole_image_and_other_options_as_fresh():
    img = _photo(2)
    img.flags.writeable = False
    for kw in ({}, {"border": 4}, {"noise": 3.0}, {"key": (2.5, 5.0)}, {}):
        _same(S.foreground(img, **kw), S.foreground(np.array(img), **kw))


def test_a_photograph_that_can_change_is_not_cached():
    img = _photo(3)
    assert S._backdrops(img) is None  # writeable
    view = img.view()
    view.flags.writeable = False
    assert S._backdrops(view) is None  # read-only, but its owner can still be written
    first = S.foreground(view, box=BOXES[0])
    img[:] = np.roll(img.copy(), 17, axis=1)  # the owner changes (the person moves): the next call must see it
    again = S.foreground(view, box=BOXES[0])
    _same(again, S.foreground(img.copy(), box=BOXES[0]))
    assert first.alpha.tobytes() != again.alpha.tobytes()


def test_the_cache_goes_with_its_photograph():
    img = _photo(4)
    img.flags.writeable = False
    S.foreground(img, box=BOXES[1])
    k = id(img)
    assert k in S._BACKDROPS
    del img
    gc.collect()
    assert k not in S._BACKDROPS


def test_project_depth_is_project_and_depth():
    rng = np.random.default_rng(5)
    for dist in (None, [0.1, -0.05, 0.001, -0.002, 0.01]):
        R, _ = np.linalg.qr(rng.normal(size=(3, 3)))
        cam = Camera("c", K=[[900.0, 0.3, 320.5], [0.0, 910.0, 240.25], [0.0, 0.0, 1.0]], R=R,
                     t=[0.01, -0.02, 1.5], width=640, height=480, dist=dist)
        X = rng.normal(0.0, 0.3, (1001, 3))
        uv, z = cam.project_depth(X)
        assert uv.tobytes() == cam.project(X).tobytes() and z.tobytes() == cam.depth(X).tobytes()
        uv1, z1 = cam.project_depth(X[3])  # one point, as project takes it
        assert uv1.tobytes() == cam.project(X[3]).tobytes() and z1.tobytes() == cam.depth(X[3:4]).tobytes()



def test_hull_looseness_with_its_normals_given_is_the_same():
    """The looseness reading's faces' normals computed once for every photograph (``normals=``): the same answer."""
    import trimesh

    from facelift.geometry.cameras import look_at

    from conftest import ellipsoid_alpha

    cam = look_at("front", [0.02, -0.01, -0.5], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], f=800.0, width=300, height=300)
    truth = np.array([0.080, 0.100, 0.080])
    alpha = ellipsoid_alpha(cam, truth, ss=2).astype(np.float32)
    s = trimesh.creation.icosphere(4)
    V, F = np.asarray(s.vertices) * (truth + 0.003), np.asarray(s.faces, np.int64)
    box = S.view_box(cam, V, pad=0.01)
    ref = S.hull_looseness(cam, alpha, V, F, box)
    got = S.hull_looseness(cam, alpha, V, F, box, edges=S.edge_faces(F), normals=S.face_unit_normals(V, F))
    assert len(ref[0]) > 50
    for a, b in zip(ref, got):
        assert a.tobytes() == b.tobytes()


@pytest.mark.parametrize("n", [0, 1, 2, 5, 32, 33, 100, 1000, 5000])
def test_the_grid_kernels_sort_is_numpys(n):
    """:func:`facelift.surgery.neighbours._sort_ints` (insertion / radix sort of a run in place) = ``np.sort``."""
    from facelift.surgery import neighbours as NB

    rng = np.random.default_rng(n)
    for hi in (1, 7, 300, 70_000, 1 << 40):
        J = rng.integers(0, hi, n + 7).astype(np.int64)
        want = J.copy()
        want[3:3 + n] = np.sort(want[3:3 + n])
        NB._sort_run_kernel(J, 3, 3 + n)
        assert J.tobytes() == want.tobytes()

