"""The stereo refinement's fixed cost (issue 12): its fast paths give the same numbers, bit for bit.

- :func:`facelift.surgery.stereo.ncc_scores`' kernel (the tangent steps once per point and view, every
  offset's patch kept) against the per-offset loop it replaced (kept here as the reference), on random
  patches in random views (some partly outside their image, some of a flat colour);
- :func:`~facelift.surgery.stereo.visible` looking the z-buffer up only where the other tests pass, and
  ``only``, against the lookup at every vertex;
- :func:`~facelift.surgery.stereo.refine_mask` with the first pass's normals and visibility given (as
  :func:`~facelift.surgery.stereo.fit_stereo` gives them) against computing them itself.
"""

from __future__ import annotations

import dataclasses

import numba as nb
import numpy as np
import pytest

from facelift.geometry.mesh import face_normals, vertex_normals
from facelift.surgery import silhouette as sil
from facelift.surgery import stereo as S

from test_stereo import _camera, _grid, _views


@nb.njit(cache=True, nogil=True)
def _ncc_reference(images, origin, U0, J1, J2, seen, grid, min_std, score, textured):  # pragma: no cover - compiled
    # the kernel of session 14: per point, per offset, per view
    nv, k, nd = U0.shape[0], U0.shape[1], U0.shape[2]
    g = grid.shape[0]
    H, W = images.shape[1], images.shape[2]
    buf = np.empty((nv, g), np.float32)
    good = np.zeros(nv, np.bool_)
    for i in range(k):
        for j in range(nd):
            for v in range(nv):
                good[v] = False
                if not seen[v, i]:
                    continue
                ok = True
                s1 = 0.0
                s2 = 0.0
                for q in range(g):
                    x = U0[v, i, j, 0] + grid[q, 0] * J1[v, i, 0] + grid[q, 1] * J2[v, i, 0] - origin[v, 0]
                    y = U0[v, i, j, 1] + grid[q, 0] * J1[v, i, 1] + grid[q, 1] * J2[v, i, 1] - origin[v, 1]
                    if not (x >= 0.0 and y >= 0.0 and x < W - 1 and y < H - 1):
                        ok = False
                        break
                    x0 = int(x)
                    y0 = int(y)
                    fx = x - x0
                    fy = y - y0
                    val = ((1 - fy) * ((1 - fx) * images[v, y0, x0] + fx * images[v, y0, x0 + 1])
                           + fy * ((1 - fx) * images[v, y0 + 1, x0] + fx * images[v, y0 + 1, x0 + 1]))
                    buf[v, q] = val
                    s1 += val
                    s2 += val * val
                if not ok:
                    continue
                m = s1 / g
                var = s2 / g - m * m
                sd = np.sqrt(max(var, 0.0))
                if sd < min_std:
                    continue
                for q in range(g):
                    buf[v, q] = (buf[v, q] - m) / sd
                good[v] = True
            tot = 0.0
            cnt = 0
            for a in range(nv):
                if not good[a]:
                    continue
                for b in range(a + 1, nv):
                    if not good[b]:
                        continue
                    c = 0.0
                    for q in range(g):
                        c += buf[a, q] * buf[b, q]
                    tot += c / g
                    cnt += 1
            if cnt > 0:
                score[i, j] = tot / cnt
                textured[i] = True


def _kernel_inputs(seed, nv, k, nd):
    rng = np.random.default_rng(seed)
    H, W = 120, 160
    images = (rng.random((nv, H, W)) * 300).astype(np.float32)
    if nv >= 3:
        images[-1, :, : W // 2] = 100.0  # half a view of a flat colour: no patch there varies enough
    origin = np.floor(rng.uniform(500, 2500, (nv, 2)))  # boxes in photographs of a few thousand pixels
    # centres round each view's box, some near or past its edge (those patches do not count); 0.2 mm a pixel
    U0 = origin[:, None, None, :] + rng.uniform(-4, 164, (nv, k, 1, 2)) + rng.normal(0, 4, (nv, k, nd, 2))
    J1 = rng.normal(0, 5000, (nv, k, 2))
    J2 = rng.normal(0, 5000, (nv, k, 2))
    seen = rng.random((nv, k)) < 0.7
    a = (np.arange(5) - 2) * (0.003 / 4)
    grid = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
    return images, origin, U0, J1, J2, seen, grid


@pytest.mark.parametrize("seed,nv,k,nd", [(0, 2, 1500, 27), (1, 3, 1000, 21), (2, 4, 800, 9), (3, 1, 50, 5)])
def test_ncc_kernel_gives_the_reference_loop_bit_for_bit(seed, nv, k, nd):
    images, origin, U0, J1, J2, seen, grid = _kernel_inputs(seed, nv, k, nd)
    out = []
    for fn in (S._ncc_kernel, _ncc_reference):
        score = np.full((k, nd), np.nan)
        textured = np.zeros(k, bool)
        fn(images, origin, U0, J1, J2, seen, grid, 1.0, score, textured)
        out.append((score, textured))
    (s_new, t_new), (s_ref, t_ref) = out
    if nv >= 2:
        assert np.isfinite(s_ref).sum() > 0 and (~np.isfinite(s_ref)).sum() > 0  # both kinds of entry are tested
    assert np.array_equal(s_new, s_ref, equal_nan=True)
    assert np.array_equal(t_new, t_ref)


@pytest.mark.parametrize("chunks", [1, 2, 3])
def test_ncc_scores_in_chunks_gives_the_same(monkeypatch, chunks):
    """The points split over threads (:func:`facelift.surgery.silhouette.photo_threads` > 1) give the same scores."""
    V, F = _grid()
    views = _views((-30, 0, 30))
    N = vertex_normals(V, F)
    seen = np.stack([S.visible(v, V, F, N) for v in views])
    T1, T2 = S.tangent_frames(N)
    offs = np.arange(-0.003, 0.003 + 1e-5, 0.0003)
    C = V[:, None, :] + offs[None, :, None] * N[:, None, :]
    a = (np.arange(5) - 2) * (0.003 / 4)
    grid = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
    monkeypatch.setenv("FACELIFT_PHOTO_THREADS", "1")
    ref = S.ncc_scores(views, C, V, T1, T2, seen, grid)
    monkeypatch.setenv("FACELIFT_PHOTO_THREADS", str(chunks))
    got = S.ncc_scores(views, C, V, T1, T2, seen, grid)
    assert np.isfinite(ref[0]).any()
    assert np.array_equal(got[0], ref[0], equal_nan=True)
    assert np.array_equal(got[1], ref[1])


def _visible_everywhere(view, V, F, N, *, min_cos=0.3, depth_tol=0.0015, margin_px=8.0):
    """:func:`visible` of session 14: the z-buffer looked up at every vertex in the box."""
    cam = view.camera
    to_cam = cam.center - V
    cos = np.einsum("ij,ij->i", N, to_cam) / np.maximum(np.linalg.norm(to_cam, axis=1), 1e-300)
    uv, z = cam.project_depth(V)
    front = np.einsum("ij,ij->i", face_normals(V, F), V[F[:, 0]] - cam.center) < 0
    x0, y0, w, h = view.box
    j = np.rint(uv[:, 0] - x0).astype(np.int64)
    i = np.rint(uv[:, 1] - y0).astype(np.int64)
    on = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    d_at = np.full(len(V), -np.inf)
    d_at[on] = sil.zbuffer_layer(uv, z, F[front], view.box, base=view.body, first=1 << 40).lookup(uv[on])[1]
    inside = ((uv[:, 0] - x0 > margin_px) & (uv[:, 0] - x0 < w - 1 - margin_px)
              & (uv[:, 1] - y0 > margin_px) & (uv[:, 1] - y0 < h - 1 - margin_px))
    return (cos >= min_cos) & (z > 0) & inside & (d_at >= z - depth_tol)


def _bumpy(seed):
    """A 40 mm mask with bumps and a fold (some vertices face away, some hide others)."""
    V, F = _grid()
    rng = np.random.default_rng(seed)
    V = V.copy()
    V[:, 2] += 0.004 * np.sin(V[:, 0] * 300 + seed) + 0.002 * rng.standard_normal(len(V))
    V[:, 2] += 0.01 * np.exp(-((V[:, 0] - 0.005) ** 2 + V[:, 1] ** 2) / 0.004 ** 2)  # a nose: hides its sides
    return V, F


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_visible_looks_up_only_what_decides(seed):
    V, F = _bumpy(seed)
    N = vertex_normals(V, F)
    views = _views((-40, 0, 35))
    only = np.random.default_rng(seed).random(len(V)) < 0.6
    for view in views:
        ref = _visible_everywhere(view, V, F, N)
        assert 0 < ref.sum() < len(V)
        assert np.array_equal(S.visible(view, V, F, N), ref)
        assert np.array_equal(S.visible(view, V, F, N, Fn=face_normals(V, F)), ref)
        assert np.array_equal(S.visible(view, V, F, N, only=only), ref & only)


def test_refine_mask_with_the_first_visibility_given_moves_the_same():
    V, F = _grid()
    views = _views((-30, 0, 30))
    cp = np.array([np.argmin(np.linalg.norm(V - [0.006, -0.006, 0], axis=1))])
    normals = (vertex_normals(V, F), face_normals(V, F))
    first = [S.visible(v, V, F, normals[0], Fn=normals[1]) for v in views]
    D0, st0 = S.refine_mask(V, F, cp, views, border_margin=0.004)
    D1, st1 = S.refine_mask(V, F, cp, views, border_margin=0.004, normals=normals, first_seen=first)
    assert np.abs(D0).max() > 0.001
    assert np.array_equal(D0, D1)
    assert st0 == st1


def test_fit_stereo_gives_its_first_visibility_to_refine_mask(monkeypatch):
    """fit_stereo's texture gate computes the first pass's visibility; refine_mask does not compute it again."""
    V, F = _grid()
    cams = [_camera(f"c{k}", az) for k, az in enumerate((-30, 0, 30))]
    photos = {v.camera.name: None for v in _views((-30, 0, 30))}
    from test_stereo import _photo, _texture

    tex = _texture()
    for k, cam in enumerate(cams):
        photos[cam.name] = _photo(cam, tex, (0.9, 1.12, 1.0)[k])
        cams[k] = dataclasses.replace(cam, image=f"{cam.name}.png")
    calls = []
    real = S.visible

    def counted(*a, **k):
        calls.append(k.get("only") is not None)
        return real(*a, **k)

    monkeypatch.setattr(S, "visible", counted)
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: photos[c.name],
                          border_margin=0.004, iterations=3)
    assert rep["photos_used"] == ["c0", "c1", "c2"]
    # 3 for the texture gate (the first pass's), 3 in each later pass; none again for the first
    assert calls.count(False) == 3
    assert calls.count(True) == 3 * (len(rep["matched_by_pass"]) - 1)


@pytest.mark.parametrize("box", [(0, 0, 320, 320), (40, 30, 200, 150), (1, 2, 318, 317), (250, 260, 70, 60)])
def test_one_channel_sum_for_the_view_and_the_texture_gate(box):
    """make_photo_view and texture_level from one channel sum (cropped) give what each gives from the photograph."""
    from test_stereo import _photo, _texture

    cam = _camera("c0", 20)
    rgb = _photo(cam, _texture(3), 1.1)
    rgb = (rgb.astype(np.int16) + np.random.default_rng(1).integers(0, 9, rgb.shape)).clip(0, 255).astype(np.uint8)
    sums = S._channel_sums(rgb, box, blur_px=1.0)
    ref = S.make_photo_view(cam, rgb, box, blur_px=1.0)
    got = S.make_photo_view(cam, rgb, box, blur_px=1.0, sums=sums)
    assert np.array_equal(got.image, ref.image)
    x0, y0, w, h = box
    uv = np.random.default_rng(2).uniform([x0, y0], [x0 + w - 1, y0 + h - 1], (200, 2))
    assert S.texture_level(rgb, box, uv, sums=sums) == S.texture_level(rgb, box, uv)
