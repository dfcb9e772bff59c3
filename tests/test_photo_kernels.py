"""The photo stages' faster kernels give the old implementations' answers (issue 12: the surgery's cost).

Each new kernel is compared, bit for bit, with the implementation it replaced on
random inputs: the ray-cast z-buffer look-up (:func:`facelift.surgery.silhouette.zbuffer_layer`)
with the drawn z-buffer over a base, and the channel sum of :func:`facelift.surgery.stereo.gray`.
"""

from __future__ import annotations

import numpy as np
import pytest

from facelift.surgery import silhouette as S
from facelift.surgery import stereo as ST


def _random_mesh(rng, n_faces, box, *, size=30.0, behind=0.05):
    """Random triangles over a box (pixels), depths 1-2, some with a corner behind the camera, some degenerate."""
    x0, y0, w, h = box
    c = rng.uniform([x0 - 20, y0 - 20], [x0 + w + 20, y0 + h + 20], (n_faces, 1, 2))
    uv = (c + rng.normal(0, size, (n_faces, 3, 2))).reshape(-1, 2)
    z = rng.uniform(1.0, 2.0, len(uv))
    z[rng.random(len(uv)) < behind] = -1.0
    F = np.arange(len(uv)).reshape(-1, 3)
    F[:5, 2] = F[:5, 1]  # degenerate faces: never drawn
    # shared vertices, so pixels on shared edges and corners are tested too
    F[5:40, 0] = F[4:39, 1]
    return uv, z, F


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_layer_lookup_equals_drawn_zbuffer(seed):
    rng = np.random.default_rng(seed)
    box = (37, 11, 160, 120)
    uv_b, z_b, F_b = _random_mesh(rng, 150, box, size=40.0)
    base = S.zbuffer(uv_b, z_b, F_b, box)
    uv, z, F = _random_mesh(rng, 400, box, size=8.0)
    z = np.where(z > 0, z * 0.5 + 0.5, z)  # the layer (depth 1-1.5) partly in front of the base (1-2), partly behind it
    first = 1 << 40
    for b in (None, base):
        ids, depth = S.zbuffer(uv, z, F, box, base=b, first=first)
        layer = S.zbuffer_layer(uv, z, F, box, base=b, first=first)
        # every pixel of the box, pixels outside it, and points off pixel centres
        yy, xx = np.mgrid[-3:box[3] + 3, -3:box[2] + 3]
        q = np.stack([xx.ravel() + box[0], yy.ravel() + box[1]], axis=1).astype(np.float64)
        q = np.vstack([q, q[::7] + rng.uniform(-0.49, 0.49, (len(q[::7]), 2))])
        got_id, got_d = layer.lookup(q)
        j = np.rint(q[:, 0] - box[0]).astype(np.int64)
        i = np.rint(q[:, 1] - box[1]).astype(np.int64)
        ok = (i >= 0) & (i < box[3]) & (j >= 0) & (j < box[2])
        assert ok.sum() > 10000 and (~ok).sum() > 100
        want_id = np.full(len(q), -1, np.int64)
        want_d = np.full(len(q), np.inf)
        want_id[ok] = ids[i[ok], j[ok]]
        want_d[ok] = depth[i[ok], j[ok]]
        assert np.array_equal(got_id, want_id)
        assert np.array_equal(got_d, want_d)
        assert (want_id >= first).sum() > 300  # the layer is seen ...
        if b is not None:
            assert ((want_id >= 0) & (want_id < first)).sum() > 300  # ... and so is the base


def test_layer_of_no_faces_is_the_base():
    box = (0, 0, 20, 10)
    base = (np.arange(200).reshape(10, 20), np.linspace(1, 2, 200).reshape(10, 20))
    layer = S.zbuffer_layer(np.zeros((0, 2)), np.zeros(0), np.zeros((0, 3), np.int64), box, base=base, first=99)
    ids, d = layer.lookup(np.array([[3.0, 4.0], [25.0, 1.0]]))
    assert ids.tolist() == [83, -1] and d[0] == base[1][4, 3] and d[1] == np.inf


def test_gray_channel_sum_is_the_old_reduction():
    rng = np.random.default_rng(3)
    a = rng.integers(0, 256, (61, 47, 3), dtype=np.uint8)
    for blur in (0.0, 1.0):
        old = a.astype(np.float32).sum(axis=2)
        if blur:
            import cv2

            old = cv2.GaussianBlur(old, (0, 0), blur)
        got = ST.gray(a, blur_px=blur)
        assert got.dtype == np.float32 and np.array_equal(got, old)
    f = rng.uniform(0, 255, (9, 8, 3))  # float input: the reduction as before
    assert np.array_equal(ST.gray(f, blur_px=0.0), f.astype(np.float32).sum(axis=2))


def test_key_kernel_is_the_numpy_key():
    """:func:`facelift.surgery.silhouette._key` (compiled) = its numpy expressions, bit for bit (a backdrop varying
    over the crop, pixels in its shadow, brighter than it, at its colour)."""
    rng = np.random.default_rng(4)
    for shadow in (0.7, 1.0):
        crop = rng.integers(0, 256, (90, 70, 3), dtype=np.uint8)[::2, 1::2]  # a strided view, as a crop is
        h, w = crop.shape[:2]
        E = (np.array([120, 130, 140], np.float32) * np.linspace(0.9, 1.1, h, dtype=np.float32)[:, None, None]
             + rng.normal(0, 0.01, (h, w, 3)).astype(np.float32))
        E = np.broadcast_to(E, (h, w, 3)).astype(np.float32)
        crop[:3, :3] = np.rint(E[:3, :3])  # pixels at the backdrop's colour: m2 at or below 0
        crop[3:6, :4] = np.rint(0.8 * E[3:6, :4])  # in its shadow
        E[6, 6] = 0.0  # a black backdrop pixel: no shadow ratio
        C = np.cov(rng.normal(size=(3, 50))) * 30 + 4 * np.eye(3)
        Q = np.linalg.inv(C).astype(np.float32)
        m_np, a_np = S._key_numpy(crop, E, Q, (3.0, 6.0), shadow)
        m, a = S._key(crop, E, Q, (3.0, 6.0), shadow)
        assert m.dtype == a.dtype == np.float32
        assert m.tobytes() == m_np.tobytes() and a.tobytes() == a_np.tobytes()
        assert 0 < (a_np == 0).sum() and 0 < (a_np == 1).sum() and ((a_np > 0) & (a_np < 1)).sum() > 0
        assert (a_np[3:6, :4] == 0).all() == (shadow < 0.8)  # the shadow is backdrop only with its allowance


def test_layer_over_a_layer_and_as_arrays():
    """A body :class:`~facelift.surgery.silhouette.Layer` as the base (ray-cast too) and a layer read as arrays."""
    rng = np.random.default_rng(6)
    box = (5, 9, 140, 100)
    uv_b, z_b, F_b = _random_mesh(rng, 120, box, size=50.0)  # big faces: the body's cells are coarser
    uv, z, F = _random_mesh(rng, 300, box, size=6.0)
    z = np.where(z > 0, z * 0.5 + 0.5, z)
    base_arrays = S.zbuffer(uv_b, z_b, F_b, box)
    body = S.zbuffer_layer(uv_b, z_b, F_b, box)
    assert body.cell > S.zbuffer_layer(uv, z, F, box).cell
    want = S.zbuffer(uv, z, F, box, base=base_arrays, first=1000)
    layer = S.zbuffer_layer(uv, z, F, box, base=body, first=1000)
    i, j = np.divmod(np.arange(box[2] * box[3]), box[2])
    got = layer.at(i, j)
    assert np.array_equal(got[0], want[0].ravel()) and np.array_equal(got[1], want[1].ravel())
    ids, depth = layer  # drawn whole on demand: the same arrays
    assert np.array_equal(ids, want[0]) and np.array_equal(depth, want[1]) and len(layer) == 2
    assert np.array_equal(body[1], base_arrays[1])


def test_used_vertices_keeps_the_faces_on_the_same_points():
    V = np.arange(30.0).reshape(10, 3)
    F = np.array([[7, 2, 9], [2, 7, 4]])
    U, G = S.used_vertices(V, F)
    assert np.array_equal(U[G], V[F]) and len(U) == 4 and U.tolist() == V[[2, 4, 7, 9]].tolist()
    W, H = S.used_vertices(V[:3], np.array([[0, 1, 2]]))
    assert W is not None and len(W) == 3 and H.tolist() == [[0, 1, 2]]
