"""Multi-view photo-consistency refinement of the reshaped mask (issue 11: closer between the CPs).

An improvement of ours (not in the paper).  Between the CPs the mask keeps the
template's shape (warped by the pyramids, paper III-B, held in the visual hull,
its profile fitted to the photographs' silhouettes by
:mod:`facelift.surgery.silhouette`).  The photographs the CPs are clicked in
see the skin's own texture (pores, freckles, blotches) at about 0.2 mm a pixel
from 2-3 directions: what multi-view stereo needs.  So each mask vertex seen
front-on by two photographs or more is moved along its normal to where the
photographs agree best, the moves are spread with a smoothness prior, and the
whole is repeated on the moved mask with a narrower search.

The match is the patch-based one of Furukawa and Ponce, *Accurate, dense and
robust multi-view stereopsis* (PMVS), IEEE TPAMI 2010: a small square patch in
the surface's tangent plane (here a grid of ``patch_points^2`` points over
``patch_size``), projected into each photograph through the camera's lens model
(:mod:`facelift.geometry.cameras`), scored by the mean zero-mean normalised
cross-correlation (NCC) of the views' samples over all pairs of views (so that
each camera's exposure and white balance cancel), and searched along the normal
as in Beeler, Bickel, Beardsley, Sumner and Gross, *High-quality single-shot
capture of facial geometry*, SIGGRAPH 2010 (refinement of a face mesh along its
normals by NCC, with a smoothness prior).  Only confident, peaked matches are
kept; they are spread over the mask by the screened biharmonic fit of
:func:`facelift.surgery.silhouette.spread_moves` (CPs and the mask's border
held), capped, never folding a face (as Vlasic et al. 2008 spread their moves).

Steps (:func:`refine_mask` runs them ``iterations`` times):

1. :func:`visible`: per photograph, the vertices whose normal faces it
   (``n . v >= min_cos``) and that the z-buffer (:func:`facelift.surgery.silhouette.zbuffer`)
   of the mask with the body shows.
2. :func:`search_offsets`: per vertex seen by two photographs or more, the NCC
   score of the patch moved by each offset ``d`` of ``[-range, range]`` along
   the normal; the best offset (a parabola through its neighbours), kept when
   its score is high, the photographs textured there, and the peak clear of the
   best score farther than ``peak_gap`` from it.
3. the moves spread (:func:`facelift.surgery.silhouette.spread_moves`), capped, unfolded.

Photographs without texture, one photograph only, or none: no moves, no error.
All functions are pure (inputs never modified); lengths are metres.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import cv2
import numba as nb
import numpy as np
import scipy.sparse as sp
from scipy.spatial import cKDTree

from facelift.geometry.mesh import face_normals, vertex_normals
from facelift.geometry.topology import boundary_loops, uniform_laplacian, unique_edges
from facelift.surgery import silhouette as sil

__all__ = ["CP_DEPTH_DEFAULTS", "STEREO_DEFAULTS", "PhotoView", "fit_stereo", "gray", "make_photo_view", "ncc_scores",
           "place_on_rims", "depth_noise", "refine_cp_depths", "refine_mask", "rim_depths", "search_offsets", "smooth_displacement",
           "tangent_frames", "texture_level", "thin_plate_operator", "thin_vertices", "unfold", "visible"]


@dataclass(frozen=True, eq=False)
class PhotoView:
    """A photograph ready for matching: its camera, its grey image in a box (float32, blurred) and the body's z-buffer.

    ``box`` ``(x0, y0, w, h)``: the part of the image kept and rendered (around
    the mask): ``image`` (h, w) is image pixels ``x0 .. x0 + w - 1``, ``y0 .. y0 + h - 1``;
    ``body`` ``(ids, depth)``: the body's z-buffer there (None: no body; a :class:`.silhouette.Layer`).
    """

    camera: object
    image: np.ndarray = field(repr=False)
    box: tuple
    body: tuple | None = field(repr=False, default=None)


def gray(rgb, *, blur_px: float = 1.0) -> np.ndarray:
    """``(h, w) float32``: the sum of the colour channels (0-765), Gaussian-blurred by ``blur_px`` (anti-aliasing).

    The skin's texture multiplies all three channels alike (pores, blotches,
    freckles: :func:`facelift.capture.skin.skin_texture`), so the sum keeps it;
    a camera's gain per channel scales the sum by nearly one factor, which the
    zero-mean NCC cancels.
    """
    a = np.asarray(rgb)
    if a.ndim == 3 and a.dtype.kind in "ui" and a.dtype.itemsize <= 2:
        # integer levels: the float32 sum is exact in any order, and three whole-plane adds are ~10x faster than
        # a reduction over the short last axis
        g = a[..., 0].astype(np.float32)
        for c in range(1, a.shape[2]):
            g += a[..., c]
    else:
        g = a.astype(np.float32).sum(axis=2) if a.ndim == 3 else a.astype(np.float32)
    if blur_px > 0:
        g = cv2.GaussianBlur(g, (0, 0), blur_px)
    return g


def make_photo_view(camera, rgb, box, body_V=None, body_F=None, *, blur_px: float = 1.0, sums=None) -> PhotoView:
    """A :class:`PhotoView` of a photograph, the body rendered in ``box`` (:func:`.silhouette.view_box`).

    ``sums``: optional, ``(sum, (a0, b0))``: the channel sum of the photograph (``gray(rgb, blur_px=0)``) over a
    region holding the box and ``3 blur_px + 1`` pixels round it (where the image has them), ``(a0, b0)`` its first
    column and row (:func:`_channel_sums`; issue 12: the sum made once for the view and :func:`texture_level`).
    """
    x0, y0, w, h = (int(b) for b in box)
    m = int(np.ceil(3 * blur_px)) + 1  # blurred with the pixels round the box, then cropped to it
    a0, b0 = max(x0 - m, 0), max(y0 - m, 0)
    if sums is None:
        g = gray(np.asarray(rgb)[b0:y0 + h + m, a0:x0 + w + m], blur_px=blur_px)
    else:  # the same pixels summed (cropped from the larger sum), blurred as gray blurs them
        (g, (c0, r0)) = sums
        g = np.ascontiguousarray(g[b0 - r0:y0 + h + m - r0, a0 - c0:x0 + w + m - c0])
        if blur_px > 0:
            g = cv2.GaussianBlur(g, (0, 0), blur_px)
    g = g[y0 - b0:y0 - b0 + h, x0 - a0:x0 - a0 + w]
    v = sil.make_view(camera, None, (x0, y0, w, h), body_V, body_F)
    return PhotoView(camera, np.ascontiguousarray(g), (x0, y0, w, h), v.body)


def _channel_sums(rgb, box, *, blur_px: float = 1.0):
    """``(sum, (a0, b0))``: :func:`gray` unblurred over ``box`` and the ``3 blur_px + 1`` pixels round it, and the
    region's first column and row: :func:`make_photo_view`'s and :func:`texture_level`'s ``sums``."""
    x0, y0, w, h = (int(b) for b in box)
    m = int(np.ceil(3 * blur_px)) + 1
    a0, b0 = max(x0 - m, 0), max(y0 - m, 0)
    return gray(np.asarray(rgb)[b0:y0 + h + m, a0:x0 + w + m], blur_px=0.0), (a0, b0)


# --------------------------------------------------------------------------
# 1. which photographs see which vertex


def visible(view: PhotoView, V, F, N, *, min_cos: float = 0.3, depth_tol: float = 0.0015, margin_px: float = 8.0,
            Fn=None, only=None):
    """``(n,) bool``: the vertices ``view`` sees front-on: ``n . v >= min_cos``, not hidden by the mask or the body.

    ``N`` (n, 3): unit vertex normals; a vertex is hidden when the z-buffer of
    the mask's front faces (drawn over the body's) is nearer than its depth by
    more than ``depth_tol`` at its pixel; vertices within ``margin_px`` of the
    box's edge are not used.  ``Fn`` (m, 3): the faces' unit normals
    (:func:`facelift.geometry.mesh.face_normals` of ``V, F``) if already computed.
    ``only`` (n,) bool: the vertices asked about (the others are False; every face still hides them).

    The z-buffer is looked up only at the vertices that pass the other tests
    (front-on, in front of the camera, inside the box: issue 12): the answer is
    the same, at about half the lookups.
    """
    cam = view.camera
    V = np.asarray(V, dtype=np.float64)
    to_cam = cam.center - V
    dist = np.linalg.norm(to_cam, axis=1)
    cos = np.einsum("ij,ij->i", N, to_cam) / np.maximum(dist, 1e-300)
    uv, z = cam.project_depth(V)
    Fn = face_normals(V, F) if Fn is None else Fn  # (m, 3) the faces' unit normals if known (the same for every view)
    front = np.einsum("ij,ij->i", Fn, V[F[:, 0]] - cam.center) < 0
    x0, y0, w, h = view.box
    j = np.rint(uv[:, 0] - x0).astype(np.int64)
    i = np.rint(uv[:, 1] - y0).astype(np.int64)
    on = (i >= 0) & (i < h) & (j >= 0) & (j < w)
    inside = ((uv[:, 0] - x0 > margin_px) & (uv[:, 0] - x0 < w - 1 - margin_px)
              & (uv[:, 1] - y0 > margin_px) & (uv[:, 1] - y0 < h - 1 - margin_px))
    out = (cos >= min_cos) & (z > 0) & inside
    if only is not None:
        out &= np.asarray(only, dtype=bool)
    ask = out & on  # (inside implies on: the lookup's own test kept)
    # the nearest surface drawn at the vertex's pixel (the mask's faces over the body), where it decides
    d_at = sil.zbuffer_layer(uv, z, F[front], view.box, base=view.body, first=1 << 40).lookup(uv[ask])[1]
    out[ask] = d_at >= z[ask] - depth_tol
    out[~ask] = False
    return out


def texture_level(rgb, box, uv, *, fine=(0.7, 1.5), coarse=(1.5, 4.0), window_px: float = 4.0, sums=None):
    """``(level, ratio)``: the skin's fine texture in a photograph at pixels ``uv`` (k, 2), and its share.

    ``level``: the median at ``uv`` of the local rms (a Gaussian window of
    ``window_px``) of a difference of Gaussians of ``fine`` pixels of the
    channel sum (:func:`gray`, grey levels 0-765): pores and freckles at 0.2 mm
    a pixel.  ``ratio``: ``level`` over the same measure for the ``coarse``
    band (shading, facets, features).  Textured skin has a flat spectrum
    (ratio 0.57-0.64 on the studio-like captures, level 4-10); smooth shaded
    skin (the bundled demo's first photographs, since replaced) has little fine content for its
    coarse one (ratio 0.25-0.27, level 2.3-2.8), a flat colour nearly none.
    Measured in ``box`` (``x0, y0, w, h``) only.  ``sums``: the channel sum over a region holding the box
    (:func:`_channel_sums`) if already made.
    """
    x0, y0, w, h = (int(b) for b in box)
    if len(uv) == 0:
        return 0.0, 0.0
    if sums is None:
        g = gray(np.asarray(rgb)[y0:y0 + h, x0:x0 + w], blur_px=0.0)
    else:  # the box's pixels of the larger sum (the same sums)
        (g, (c0, r0)) = sums
        hh, ww = min(y0 + h, np.asarray(rgb).shape[0]) - y0, min(x0 + w, np.asarray(rgb).shape[1]) - x0
        g = np.ascontiguousarray(g[y0 - r0:y0 - r0 + hh, x0 - c0:x0 - c0 + ww])
    j = np.clip(np.rint(uv[:, 0] - x0).astype(np.int64), 0, w - 1)
    i = np.clip(np.rint(uv[:, 1] - y0).astype(np.int64), 0, h - 1)
    out = []
    blurred = {}  # the same sigma once (the fine band's outer sigma is the coarse band's inner one)

    def blur(sigma):
        if sigma not in blurred:
            blurred[sigma] = cv2.GaussianBlur(g, (0, 0), sigma)
        return blurred[sigma]

    for a, b in (fine, coarse):
        dog = blur(a) - blur(b)
        out.append(float(np.median(np.sqrt(cv2.GaussianBlur(dog * dog, (0, 0), window_px))[i, j])))
    return out[0], out[0] / max(out[1], 1e-9)


# --------------------------------------------------------------------------
# 2. the search along the normal


def tangent_frames(N):
    """``(T1 (n, 3), T2 (n, 3))``: unit tangents with ``(T1, T2, N)`` right-handed and orthonormal."""
    N = np.asarray(N, dtype=np.float64)
    a = np.where(np.abs(N[:, 0:1]) < 0.9, np.array([[1.0, 0.0, 0.0]]), np.array([[0.0, 1.0, 0.0]]))
    T1 = np.cross(N, a)
    T1 /= np.maximum(np.linalg.norm(T1, axis=1, keepdims=True), 1e-300)
    return T1, np.cross(N, T1)


@nb.njit(cache=True, nogil=True)
def _ncc_kernel(images, origin, U0, J1, J2, seen, grid, min_std, score, textured):  # pragma: no cover - compiled
    # per point i: each view's patch at every offset j (sampled, then normalised), then the pairs' NCC per offset.
    # Each number is computed with the same operations in the same order as the per-offset loop of session 14
    # (tests/test_stereo_fast.py keeps that loop): the patch's tangent steps (grid * J) once per point and view
    # instead of once per offset, the patches of all offsets kept, the pixels read by one flat index (issue 12)
    nv, k, nd = U0.shape[0], U0.shape[1], U0.shape[2]
    g = grid.shape[0]
    H, W = images.shape[1], images.shape[2]
    flat = images.reshape(-1)  # the pixels by one unsigned index (no negative-index wrap to test: x, y >= 0)
    uW = np.uint64(W)
    uW1 = np.uint64(W + 1)
    buf = np.empty((nv, nd, g), np.float32)
    good = np.zeros((nv, nd), np.bool_)
    ax = np.empty(g)
    bx = np.empty(g)
    ay = np.empty(g)
    by = np.empty(g)
    for i in range(k):
        for v in range(nv):
            for j in range(nd):
                good[v, j] = False
            if not seen[v, i]:
                continue
            for q in range(g):
                ax[q] = grid[q, 0] * J1[v, i, 0]
                bx[q] = grid[q, 1] * J2[v, i, 0]
                ay[q] = grid[q, 0] * J1[v, i, 1]
                by[q] = grid[q, 1] * J2[v, i, 1]
            base = v * H * W
            o0 = origin[v, 0]
            o1 = origin[v, 1]
            for j in range(nd):
                u0 = U0[v, i, j, 0]
                u1 = U0[v, i, j, 1]
                row = buf[v, j]
                ok = True
                s1 = 0.0
                s2 = 0.0
                for q in range(g):
                    x = u0 + ax[q] + bx[q] - o0
                    y = u1 + ay[q] + by[q] - o1
                    if not (x >= 0.0 and y >= 0.0 and x < W - 1 and y < H - 1):
                        ok = False
                        break
                    x0 = int(x)
                    y0 = int(y)
                    fx = x - x0
                    fy = y - y0
                    p = np.uint64(base + y0 * W + x0)
                    val = ((1 - fy) * ((1 - fx) * flat[p] + fx * flat[p + np.uint64(1)])
                           + fy * ((1 - fx) * flat[p + uW] + fx * flat[p + uW1]))
                    row[q] = val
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
                    row[q] = (row[q] - m) / sd
                good[v, j] = True
        for j in range(nd):
            tot = 0.0
            cnt = 0
            for a in range(nv):
                if not good[a, j]:
                    continue
                ra = buf[a, j]
                for b in range(a + 1, nv):
                    if not good[b, j]:
                        continue
                    rb = buf[b, j]
                    c = 0.0
                    for q in range(g):
                        c += ra[q] * rb[q]
                    tot += c / g
                    cnt += 1
            if cnt > 0:
                score[i, j] = tot / cnt
                textured[i] = True


def _projections(views, C, V, T1, T2, seen, eps: float = 0.001):
    """``(U0 (v, k, d, 2), J1 (v, k, 2), J2 (v, k, 2))``: the patch centres ``C`` (k, d, 3) in each view and the
    image Jacobian of the tangents at ``V`` (the camera's lens model, by finite differences of ``eps``)."""
    k, d = C.shape[:2]
    nv = len(views)
    U0 = np.full((nv, k, d, 2), -1e9)
    J1 = np.zeros((nv, k, 2))
    J2 = np.zeros((nv, k, 2))
    for vi, view in enumerate(views):
        on = np.flatnonzero(seen[vi])
        if len(on) == 0:
            continue
        cam = view.camera
        U0[vi, on] = cam.project(C[on].reshape(-1, 3)).reshape(len(on), d, 2)
        u = cam.project(V[on])
        J1[vi, on] = (cam.project(V[on] + eps * T1[on]) - u) / eps
        J2[vi, on] = (cam.project(V[on] + eps * T2[on]) - u) / eps
    return U0, J1, J2


def _stack(views):
    """``(images (v, h, w) float32, origin (v, 2))``: each view's image cropped to its box, padded to one size."""
    H = max(v.box[3] for v in views)
    W = max(v.box[2] for v in views)
    out = np.zeros((len(views), H, W), np.float32)
    origin = np.zeros((len(views), 2))
    for i, v in enumerate(views):
        x0, y0, w, h = v.box
        crop = v.image[:h, :w]
        out[i, :crop.shape[0], :crop.shape[1]] = crop
        origin[i] = (x0, y0)
    return out, origin


def ncc_scores(views, C, V, T1, T2, seen, grid, *, min_std: float = 1.0, stacked=None):
    """``(score (k, d), textured (k,))``: the mean zero-mean NCC over all pairs of views of the patches at ``C``.

    ``C`` (k, d, 3): the patch centres (each point ``V`` moved by each offset);
    the patch at ``C[i, j]`` is ``C[i, j] + a T1[i] + b T2[i]`` for ``(a, b)`` in
    ``grid`` (g, 2) metres, sampled (bilinear) in each view that sees point
    ``i`` (``seen`` (v, k)).  The NCC of a pair (Furukawa and Ponce 2010, eq. 1)::

        ncc(a, b) = sum (a - mean a)(b - mean b) / (g std a std b)

    A pair counts where both patches lie in their images and both vary by at
    least ``min_std`` (grey levels); ``score`` is the mean over the pairs that
    count (NaN where none does); ``textured``: some pair counted at some offset.
    ``stacked``: ``_stack(views)`` if already made (the same for every search with these views).
    """
    k, d = C.shape[:2]
    score = np.full((k, d), np.nan)
    textured = np.zeros(k, bool)
    if k == 0 or len(views) < 2:
        return score, textured
    images, origin = _stack(views) if stacked is None else stacked
    U0, J1, J2 = _projections(views, C, V, T1, T2, seen)
    seen = np.ascontiguousarray(seen, dtype=np.bool_)
    grid = np.ascontiguousarray(grid, dtype=np.float64)
    n = min(sil.photo_threads(), max(k // 64, 1))
    if n <= 1:
        _ncc_kernel(images, origin, U0, J1, J2, seen, grid, float(min_std), score, textured)
        return score, textured
    # the points in n runs on the photographs' threads (the kernel holds no GIL; each point's numbers are its own)
    cuts = np.linspace(0, k, n + 1).astype(np.int64)

    def run(r):
        a, b = cuts[r], cuts[r + 1]
        part = (np.ascontiguousarray(U0[:, a:b]), np.ascontiguousarray(J1[:, a:b]), np.ascontiguousarray(J2[:, a:b]),
                np.ascontiguousarray(seen[:, a:b]))
        _ncc_kernel(images, origin, *part, grid, float(min_std), score[a:b], textured[a:b])

    sil.map_photos(run, range(n))
    return score, textured


def search_offsets(views, V, N, seen, *, search: float, step: float, patch_size: float = 0.003,
                   patch_points: int = 5, min_std: float = 1.0, min_ncc: float = 0.6, peak_gap: float = 0.001,
                   peak_margin: float = 0.05):
    """Best offsets along the normals by multi-view NCC: ``(delta (k,), score (k,), ok (k,))``.

    Parameters
    ----------
    views : list of :class:`PhotoView`; V : (k, 3) points; N : (k, 3) unit normals
    seen : (views, k) bool, which view sees which point (:func:`visible`); only views that see a
        point are sampled for it
    search, step : the offsets ``-search .. search`` every ``step`` (metres)
    patch_size, patch_points : the patch's side (metres) and its samples per side
    min_std : the least grey-level spread of a patch that is matched (less: no texture)
    min_ncc : the least score of a match kept
    peak_gap, peak_margin : a match is kept only if every offset farther than ``peak_gap`` from the
        best scores at least ``peak_margin`` less (a single clear peak)

    Notes
    -----
    The best offset is refined by the parabola through it and its two
    neighbours (sub-step); a best offset at either end of the range is refused
    (the true one may lie beyond).
    """
    return peak_offsets(views, V, N, seen, search=search, step=step, patch_size=patch_size, patch_points=patch_points,
                        min_std=min_std, min_ncc=min_ncc, peak_gap=peak_gap, peak_margin=peak_margin)[:3]


def peak_offsets(views, V, N, seen, *, search: float, step: float, patch_size: float = 0.003, patch_points: int = 5,
                 min_std: float = 1.0, min_ncc: float = 0.6, peak_gap: float = 0.001, peak_margin: float = 0.05,
                 stacked=None):
    """:func:`search_offsets` and the sharpness of each peak: ``(delta, score, ok, sharpness (k,))``.

    ``sharpness``: the score's curvature at the best offset, ``-(s[-1] - 2 s[0] + s[+1]) / step^2`` (per
    square metre; 0 where not kept).  Near its peak the score is a parabola of this curvature, so a
    given noise in the scores moves the peak less where it is sharp: on tuning capture t101 the
    depth's robust spread falls from 0.22 to 0.09 mm from the bluntest quarter of the peaks to the
    sharpest (benchmarks/results/stereo_ripple.md); as a confidence it measured no better than the score.
    ``stacked``: :func:`ncc_scores`' (the views' images stacked once for every search).
    """
    V = np.asarray(V, dtype=np.float64)
    k = len(V)
    offs = np.arange(-search, search + step / 2, step)
    nd = len(offs)
    if k == 0 or nd < 3:
        return np.zeros(k), np.full(k, np.nan), np.zeros(k, bool), np.zeros(k)
    T1, T2 = tangent_frames(N)
    a = (np.arange(patch_points) - (patch_points - 1) / 2) * (patch_size / max(patch_points - 1, 1))
    grid = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)
    C = V[:, None, :] + offs[None, :, None] * N[:, None, :]
    score, textured = ncc_scores(views, C, V, T1, T2, seen, grid, min_std=min_std, stacked=stacked)
    filled = np.where(np.isfinite(score), score, -np.inf)
    best = np.argmax(filled, axis=1)
    rk = np.arange(k)
    sb = filled[rk, best]
    interior = (best > 0) & (best < nd - 1)
    lo = filled[rk, np.maximum(best - 1, 0)]
    hi = filled[rk, np.minimum(best + 1, nd - 1)]
    with np.errstate(invalid="ignore", divide="ignore"):  # -inf where an offset is not scored
        den = lo - 2 * sb + hi
        frac = np.where(interior & np.isfinite(den) & (den < 0), 0.5 * (lo - hi) / den, 0.0)
    frac = np.clip(np.nan_to_num(frac), -0.5, 0.5)
    delta = offs[best] + frac * step
    far = np.abs(offs[None, :] - offs[best][:, None]) > peak_gap
    rival = np.max(np.where(far, filled, -np.inf), axis=1)
    ok = (textured & interior & np.isfinite(sb) & (sb >= min_ncc) & np.isfinite(lo) & np.isfinite(hi)
          & (rival <= sb - peak_margin))
    with np.errstate(invalid="ignore"):
        sharp = np.where(ok & np.isfinite(den), -den / step ** 2, 0.0)
    return np.where(ok, delta, 0.0), np.where(np.isfinite(sb), sb, np.nan), ok, np.maximum(sharp, 0.0)


# --------------------------------------------------------------------------
# 3. the whole refinement


def _consistent(P, delta, *, radius, tol, k: int = 12):
    """(k,) bool: moves within ``tol`` (or 3 MADs) of the median move of their ``k`` nearest neighbours in ``radius``.

    (As :func:`facelift.surgery.silhouette.refine_mask`'s outlier test.)
    """
    if len(P) < 3:
        return np.ones(len(P), bool)
    dist, idx = cKDTree(P).query(P, k=min(k, len(P)), distance_upper_bound=radius)
    vals = np.where(np.isfinite(dist), np.append(delta, np.nan)[np.minimum(idx, len(P))], np.nan)
    dev = np.abs(delta - sil.row_nanmedian(vals))  # each point is among its own neighbours
    return dev <= max(tol, 3.0 * 1.4826 * float(np.median(dev)))


def _distance_to(V, mask):
    """(n,) Euclidean distance of each vertex to the nearest vertex of ``mask`` (inf: none)."""
    if not mask.any():
        return np.full(len(V), np.inf)
    return cKDTree(V[mask]).query(V)[0]


def _smoothness(V, F):
    """``(L^T L, h)``: the squared uniform Laplacian and the mean edge (for :func:`~.silhouette.spread_moves`)."""
    return _smoothness_edges(V, F)[0]


def _smoothness_edges(V, F):
    """``((L^T L, h), E)``: :func:`_smoothness` and the mesh's edges (:func:`facelift.geometry.topology.unique_edges`,
    for :func:`depth_noise`)."""
    def build():
        L = uniform_laplacian(F, len(V))
        return unique_edges(F)[0], sp.csr_matrix(L.T @ L)

    E, LtL = sil.topology_kept("stereo", F, len(V), build)  # (the mask's connectivity: built once a run)
    h = float(np.mean(np.linalg.norm(V[E[:, 0]] - V[E[:, 1]], axis=1)))
    return (LtL, h), E


def thin_vertices(V, F, *, thickness: float = 0.003, opposed: float = -0.5, N=None) -> np.ndarray:
    """``(n,) bool``: vertices of thin tissue, another sheet of the mask facing the other way within ``thickness`` behind them.

    The eyelids in front of the eye pockets' lining, the lips in front of the mouth pocket, the nose's wings:
    a vertex ``i`` is thin when some vertex ``j`` lies behind it (``(x_j - x_i) . n_i < 0``, within
    ``thickness``) with a normal turned away from it (``n_i . n_j < opposed``).  Moved by the photographs alone,
    the front sheet would pass through the back one (the lids through the lining, folds at the lid margins,
    and a blink rig that crosses itself), so :func:`refine_mask` holds them as it holds the closed lips.
    ``N``: the vertex normals of ``V, F`` (:func:`facelift.geometry.mesh.vertex_normals`) if already computed.
    """
    V = np.asarray(V, dtype=np.float64)
    n = len(V)
    out = np.zeros(n, bool)
    if n == 0 or len(F) == 0:
        return out
    N = vertex_normals(V, F) if N is None else N
    pairs = cKDTree(V).query_pairs(thickness, output_type="ndarray")
    if len(pairs) == 0:
        return out
    i, j = pairs[:, 0], pairs[:, 1]
    d = V[j] - V[i]
    facing = np.einsum("ij,ij->i", N[i], N[j]) < opposed
    behind_i = np.einsum("ij,ij->i", d, N[i]) < 0.0  # j behind i
    behind_j = np.einsum("ij,ij->i", -d, N[j]) < 0.0  # i behind j
    thin = facing & behind_i & behind_j
    out[i[thin]] = True
    out[j[thin]] = True
    return out


def depth_noise(F, n: int, idx, delta, *, edges=None) -> float:
    """The matches' depth noise (metres): the robust spread of each match's offset less its matched neighbours' mean.

    ``idx`` (k,) the matched vertices of a mesh of ``n`` vertices and faces ``F``, ``delta`` (k,) their
    offsets.  The true offsets vary smoothly from a vertex to its neighbours and the noise does not
    (on the tuning captures the error's neighbour correlation is 0.35, the true offsets' 0.65), so
    ``delta_i - mean_j delta_j`` over the 1-ring is mostly noise, ``sqrt(1 + 1/m)`` times it for ``m``
    neighbours; returned as ``1.4826 MAD / sqrt(1 + 1/m)`` (median ``m``).  NaN with fewer than 10 vertices
    with a matched neighbour.  ``edges``: ``unique_edges(F)[0]`` if already computed.
    """
    idx = np.asarray(idx, dtype=np.int64)
    if len(idx) < 10:
        return float("nan")
    E = unique_edges(np.asarray(F, dtype=np.int64))[0] if edges is None else edges
    pos = np.full(n, -1, np.int64)
    pos[idx] = np.arange(len(idx))
    a, b = pos[E[:, 0]], pos[E[:, 1]]
    keep = (a >= 0) & (b >= 0)
    a, b = a[keep], b[keep]
    k = len(idx)
    cnt = np.bincount(a, minlength=k) + np.bincount(b, minlength=k)
    tot = np.bincount(a, weights=delta[b], minlength=k) + np.bincount(b, weights=delta[a], minlength=k)
    has = cnt > 0
    if has.sum() < 10:
        return float("nan")
    r = delta[has] - tot[has] / cnt[has]
    mad = 1.4826 * float(np.median(np.abs(r - np.median(r))))
    return mad / np.sqrt(1.0 + 1.0 / float(np.median(cnt[has])))


def _border(F, n):
    held = np.zeros(n, bool)
    for loop in boundary_loops(F):
        held[np.asarray(loop)] = True
    return held


def refine_mask(V, F, cp_vertex, views, *, iterations: int = 3, search=(0.004, 0.0015, 0.001),
                step=(0.0003, 0.00015, 0.0001), patch_size: float = 0.003, patch_points: int = 5,
                min_cos: float = 0.3, min_std: float = 1.0, min_ncc: float = 0.6, peak_gap: float = 0.001,
                peak_margin: float = 0.02, spread=(0.012, 0.006, 0.004), max_move: float = 0.004,
                border_margin: float = 0.012, cp_radius: float = 0.003, consistency: float = 0.0008,
                thin: float = 0.003, min_agreement: float = 0.4, band_margin: float | None = None,
                band_min_ncc: float = 0.85, confidence: str = "score", smooth_length: float = 0.0,
                smooth_noise: float | None = None, smooth_floor: float = 0.05, thin_free=None, wide=None,
                wide_search: float = 0.010, wide_max_move: float = 0.010,
                reach: float | None = None, reach_min_matched: float = 0.6, normals=None, first_seen=None):
    """The mask moved along its normals to where the photographs agree (module docstring, steps 1-3).

    Parameters
    ----------
    V : (n, 3) the mask (world frame, metres); F : (m, 3) its faces
    cp_vertex : (c,) the CPs' vertices in ``V`` (held, with the mask's border and touching sheets)
    views : list of :class:`PhotoView` (two or more, else nothing moves)
    iterations : searches, each on the last one's result; ``search``, ``step`` : per iteration
        (the last value repeats), the half-range and step of the offsets (metres)
    patch_size, patch_points, min_std, min_ncc, peak_gap, peak_margin : :func:`search_offsets`
    min_cos : a view is used for a vertex whose normal is at least this cosine towards it
    spread : how far a move fades (metres, :func:`facelift.surgery.silhouette.spread_moves`), per iteration
        (the last value repeats): wide first (the moves reach the parts of the mask no patch matched),
        then narrow (the data are met, not smoothed away)
    max_move : the largest total move of a vertex (metres)
    border_margin : vertices nearer the mask's border are not matched (metres)
    band_margin, band_min_ncc : with ``band_margin`` (< ``border_margin``), vertices between
        ``band_margin`` and ``border_margin`` from the border are matched too, their moves kept only
        where the score is at least ``band_min_ncc`` (the seam band, where only confident moves help)
    cp_radius : moves fade to nothing at the CPs over this distance (metres)
    consistency : a move farther than this (or 3 MADs) from its neighbours' median is an outlier (metres)
    thin : tissue thinner than this is held (:func:`thin_vertices`: lids, lips, nose wings; metres, 0: none)
    thin_free : optional (n,) bool, vertices never held as thin tissue (the pipeline's ``free_lids``: the upper
        lids, whose front edge the template cannot place, ``benchmarks/results/eyelid.md``); default none
    wide : optional (n,) bool, vertices searched farther in the first pass (``wide_search``, the half-range, metres)
        and allowed to move farther (``wide_max_move``): the pipeline's ``lid_search``, the upper lids, whose fold
        can lie 4-7 mm from the template's along the normal (``benchmarks/results/lids.md``); their matches are
        tested for consistency among themselves
    min_agreement : if the first search matches fewer than this share of the vertices it tries (50 or more),
        the photographs disagree (swapped images, a wrong calibration): nothing moves, ``stats["disagree"]``
    confidence : the weight of a match in the spread: ``"score"`` (its NCC above ``min_ncc``) or
        ``"sharpness"`` (the curvature of its score's peak, :func:`peak_offsets`, over the pass's upper
        quartile, clipped to 0.05-1: the inverse of its depth's spread up to one factor)
    smooth_length : after the passes, the total displacement refitted as a confidence-weighted
        thin-plate spline of this length (metres, :func:`smooth_displacement`; 0: not): the ripples
    smooth_noise : with it, ``smooth_length`` is the length for matches of this depth noise (metres), and
        the length used is ``smooth_length sqrt(noise / smooth_noise)`` (clipped to half and twice it) with
        ``noise`` the last pass's :func:`depth_noise`: a smoothing spline's ``length^4`` grows as the
        noise's variance (Wahba 1990), so sharp photographs keep their detail and soft ones lose their noise
    smooth_floor : the confidence there of the vertices no pass matched (their moves were spread to them)
    reach : optional, metres: when the first search (at ``search[0]``) matches at least ``reach_min_matched`` of the
        vertices it tries, it is searched again this far, and ``max_move`` becomes at least this (``run --auto``,
        whose detected CPs put the mask several millimetres off, beyond a search chosen for clicks).  Where fewer
        match (noisy or soft photographs: a far NCC peak is then as likely a wrong one; 0.49-0.55 on an independent
        generator's captures against 0.70-0.85 on ours, benchmarks/results/detect.md 2026-12-17) it is not.
    normals : optional ``(vertex normals (n, 3), face normals (m, 3))`` of ``V, F``
        (:func:`facelift.geometry.mesh.vertex_normals`, :func:`~facelift.geometry.mesh.face_normals`) if already
        computed; first_seen : optional, per view, :func:`visible` of ``V`` with these normals and ``min_cos`` (the
        first pass's visibility, which :func:`fit_stereo` has computed for the texture gate; issue 12)

    Returns
    -------
    D : (n, 3) the displacement (``V + D`` is the refined mask); stats : dict
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    n = len(V)
    D = np.zeros((n, 3))
    stats = {"views": len(views), "matched_by_pass": [], "seen_by_pass": [], "median_offset_mm_by_pass": [],
             "consistent_share_by_pass": [], "noise_mm_by_pass": []}
    if len(views) < 2 or n == 0:
        return D, _summary(stats, D)
    border = _border(F, n)
    cp = np.zeros(n, bool)
    cp[np.asarray(cp_vertex, dtype=np.int64)] = True
    if normals is None:
        normals = (vertex_normals(V, F), face_normals(V, F))
    thin_held = thin_vertices(V, F, thickness=thin, N=normals[0])
    if thin_free is not None:
        thin_free = np.asarray(thin_free, dtype=bool)
        if thin_free.shape != (n,):
            raise ValueError(f"thin_free: shape {thin_free.shape}, expected ({n},)")
        thin_held &= ~thin_free
    if wide is not None:
        wide = np.asarray(wide, dtype=bool)
        if wide.shape != (n,):
            raise ValueError(f"wide: shape {wide.shape}, expected ({n},)")
    cap = np.full(n, float(max_move)) if wide is None else np.where(wide, max(wide_max_move, max_move), max_move)
    sheets = sil.contact_vertices(V, F) | thin_held
    held = border | cp | sheets
    d_border = _distance_to(V, border)
    d_cp = _distance_to(V, cp)
    smooth, edges = _smoothness_edges(V, F)
    inner = band_margin if band_margin is not None and band_margin < border_margin else border_margin
    cand = ~held & (d_border >= inner)
    in_band = d_border < border_margin
    spreads = tuple(np.atleast_1d(np.asarray(spread, dtype=np.float64)))
    trust = np.zeros(n)  # each vertex's confidence in its match (0: never matched), for ``smooth_length``
    stacked = _stack(views)  # the views' images, once for every search

    def matches(X, N, seen, use, s, h, far=None):
        """The consistent matches of the vertices ``use`` searched ``s`` either way (those ``far`` marks, the lids
        of ``wide``: at least ``wide_search``): indices, offsets, scores, sharpness, and the share kept by the
        consistency test (None: too few to test)."""
        far = np.zeros(len(use), bool) if far is None else far
        delta, score, ok, sharp = (np.zeros(len(use)), np.full(len(use), np.nan), np.zeros(len(use), bool),
                                   np.zeros(len(use)))
        for part, s_part in ((~far, s), (far, max(s, wide_search))):
            if part.any():
                r = peak_offsets(views, X[use[part]], N[use[part]], seen[:, use[part]], search=s_part, step=h,
                                 patch_size=patch_size, patch_points=patch_points, min_std=min_std, min_ncc=min_ncc,
                                 peak_gap=peak_gap, peak_margin=peak_margin, stacked=stacked)
                delta[part], score[part], ok[part], sharp[part] = r
        ok &= ~in_band[use] | (np.nan_to_num(score, nan=-1.0) >= band_min_ncc)
        idx, delta, score_k, sharp_k = use[ok], delta[ok], score[ok], sharp[ok]
        share = None
        if len(idx) >= 3:
            good = np.ones(len(idx), bool)
            grp = wide[idx] if wide is not None else np.zeros(len(idx), bool)
            for g in (~grp, grp):  # the lids' matches among themselves: their moves may be larger than their neighbours'
                if g.sum() >= 3:
                    good[g] = _consistent(X[idx[g]], delta[g], radius=0.012, tol=consistency)
            share = round(float(good.mean()), 3)
            idx, delta, score_k, sharp_k = idx[good], delta[good], score_k[good], sharp_k[good]
        return idx, delta, score_k, sharp_k, share

    for it in range(iterations):
        if it == 0:  # D is 0: X is V (+ 0.0), its normals those given
            X, (N, Fn) = V + D, normals
        else:
            X = V + D
            N = vertex_normals(X, F)
            Fn = face_normals(X, F)
        if it == 0 and first_seen is not None:
            seen = np.stack([np.asarray(s, dtype=bool) for s in first_seen]) & cand
        else:  # asked only at the candidates (the only vertices ``seen`` is read at)
            seen = np.stack(sil.map_photos(lambda v, X=X, N=N, Fn=Fn: visible(v, X, F, N, min_cos=min_cos, Fn=Fn,
                                                                               only=cand), views))
        use = np.flatnonzero(cand & (seen.sum(axis=0) >= 2))
        stats["seen_by_pass"].append(int(len(use)))
        s = search[min(it, len(search) - 1)]
        h = step[min(it, len(step) - 1)]
        far = wide[use] if wide is not None and it == 0 else None
        idx, delta, score_k, sharp_k, share = matches(X, N, seen, use, s, h, far)
        if it == 0 and reach is not None and reach > s and len(use):
            stats["reach_matched_share"] = round(len(idx) / len(use), 3)
            if len(idx) >= reach_min_matched * len(use):  # sharp photographs: a far peak can be trusted
                idx, delta, score_k, sharp_k, share = matches(X, N, seen, use, float(reach), h, far)
                cap = np.maximum(cap, float(reach))
                stats["reach_mm"] = round(1000 * float(reach), 3)
        if share is not None:
            stats["consistent_share_by_pass"].append(share)
        stats["matched_by_pass"].append(int(len(idx)))
        stats["noise_mm_by_pass"].append(round(1000 * depth_noise(F, n, idx, delta, edges=edges), 4))
        stats["median_offset_mm_by_pass"].append(round(float(np.median(np.abs(delta))) * 1000, 3) if len(idx) else 0.0)
        if it == 0 and len(use) >= 50 and len(idx) < min_agreement * len(use):
            # the photographs do not agree where they should (0.64-0.86 of the vertices on the tuning and evaluation
            # captures and the demo, 0.41-0.64 on an independent generator's weaker skin; 0.23 with two photographs
            # swapped, 0.28 with each photograph its own skin texture, 0.33 on smooth-shaded ones: session 13)
            stats["disagree"] = round(len(idx) / len(use), 3)
            break
        if len(idx) < 10:
            break
        sp_it = spreads[min(it, len(spreads) - 1)]
        x = np.clip(d_cp[idx] / cp_radius, 0.0, 1.0)
        if confidence == "sharpness":
            conf = np.clip(sharp_k / max(float(np.quantile(sharp_k, 0.75)), 1e-300), 0.05, 1.0)
        else:
            conf = np.clip((score_k - min_ncc) / (1 - min_ncc + 1e-9), 0.05, 1.0)
        trust[idx] = conf  # the last pass's (the finest search's) confidence of each matched vertex
        w = x * x * (3.0 - 2.0 * x) * conf
        k = len(idx)
        step_D = sil.spread_moves(X, F, np.arange(k), idx, np.ones(k), delta[:, None] * N[idx], w, held,
                                  spread=sp_it, max_move=cap.max(), smoothness=smooth)
        step_D = unfold(X, F, step_D, Fn=Fn)
        D = D + step_D
        m = np.linalg.norm(D, axis=1, keepdims=True)
        D = D * np.minimum(1.0, cap[:, None] / np.maximum(m, 1e-300))
    length = float(smooth_length)
    noise = stats["noise_mm_by_pass"][-1] / 1000 if stats["noise_mm_by_pass"] else float("nan")
    if smooth_noise is not None and np.isfinite(noise) and length > 0:
        length *= float(np.clip(np.sqrt(noise / smooth_noise), 0.5, 2.0))
    if length > 0 and np.abs(D).max(initial=0.0) > 0:
        # the CPs free in the fit, then their fade again: held in it, their dimple would widen to the length
        x = np.clip(d_cp / cp_radius, 0.0, 1.0)
        fade = x * x * (3.0 - 2.0 * x)
        D = smooth_displacement(V, F, D, np.where(trust > 0, trust, smooth_floor), border | sheets, length=length)
        D = unfold(V, F, D * fade[:, None], Fn=normals[1])
        stats["smooth_length_mm"] = round(1000 * length, 3)
    return D, _summary(stats, D)


def unfold(V, F, D, *, min_cos: float = 0.5, tries: int = 8, Fn=None):
    """``(n, 3)``: ``D`` halved at the corners of each face whose normal it turns by more than ``acos(min_cos)``.

    Local, unlike a global step halving: a fold near a held vertex (a CP, the
    closed lips) does not stop the moves elsewhere.  After ``tries`` halvings
    the corners of faces still folding do not move at all (then none folds:
    the faces are as they were).  ``Fn``: the unit face normals of ``V, F`` if already computed.
    """
    V = np.asarray(V, dtype=np.float64)
    D = np.array(D, dtype=np.float64, copy=True)
    N0 = face_normals(V, F) if Fn is None else Fn
    for i in range(tries + 1):
        bad = np.einsum("ij,ij->i", N0, face_normals(V + D, F)) < min_cos
        if not bad.any():
            return D
        corners = np.unique(F[bad])
        D[corners] *= 0.5 if i < tries else 0.0
    while True:  # zeroed corners can fold a neighbouring face: zero those too, until none folds
        bad = np.einsum("ij,ij->i", N0, face_normals(V + D, F)) < min_cos
        if not bad.any():
            return D
        D[np.unique(F[bad])] = 0.0


# --------------------------------------------------------------------------
# 4. the ripples: the displacement field regularised (trial 12: wrinkles under the eyes, creased nose wings)


def thin_plate_operator(V, F):
    """``(K (n, n), area (n,))``: the thin-plate energy ``d^T K d ~ integral (laplacian d)^2`` on the mesh, and each vertex's area.

    ``K = L^T M^-1 L`` with ``L`` the cotangent Laplacian and ``M`` the Voronoi
    mass matrix (libigl ``cotmatrix`` / ``massmatrix``; Pinkall and Polthier
    1993, Meyer et al. 2003), so lengths are metres whatever the mesh's edges:
    a Fourier mode of wavenumber ``k`` costs ``k^4`` times its squared amplitude
    per area.  Cotangent weights of degenerate corners are clipped (a zero-area
    face would make them infinite).
    """
    import igl

    V = np.ascontiguousarray(V, dtype=np.float64)
    F = np.ascontiguousarray(F, dtype=np.int64)
    n = len(V)
    L = sp.csr_matrix(igl.cotmatrix(V, F))
    L.data = np.clip(np.nan_to_num(L.data, nan=0.0, posinf=0.0, neginf=0.0), -1e4, 1e4)
    area = np.asarray(sp.csr_matrix(igl.massmatrix(V, F, igl.MASSMATRIX_TYPE_VORONOI)).diagonal(), dtype=np.float64)
    used = area > 0
    floor = 0.05 * float(np.median(area[used])) if used.any() else 1.0
    area = np.where(np.isfinite(area) & (area > floor), area, floor)
    Lt = L.T.tocsr()
    K = (Lt @ sp.diags(1.0 / area) @ L).tocsr()
    return K[:n, :n], area


def smooth_displacement(V, F, D, confidence, held, *, length: float, K=None):
    """``(n, 3)``: the displacement ``D`` refitted as a confidence-weighted thin-plate spline on the mesh.

    The NCC depths of a patch search are noisy vertex by vertex (0.14 mm
    robust spread on tuning capture t101, 0.46 mm on trial 12's c32, heavy
    tails, larger where the score is low: benchmarks/results/stereo_ripple.md), and a
    noise of ``s`` between vertices ``h`` apart turns the normals by about
    ``s / h``: ripples.  A patch of side ``a`` measures the depth averaged over
    ``a``, so the data carry no detail finer than the patch, only noise there.
    The field is therefore refitted (Wahba, *Spline models for observational
    data*, 1990: the smoothing spline; on a mesh with the thin-plate energy of
    :func:`thin_plate_operator`, as the Laplacian-regularised fits of
    Beeler et al. 2010 and Nehab et al. 2005)::

        min_D'  sum_i c_i A_i |D'_i - D_i|^2 + length^4 D'^T K D',   D' = D at ``held``

    ``c`` (n,) the confidence of each vertex's move (the inverse variance of
    its depth up to one factor, normalised to median 1 where it is positive; a
    vertex whose move was only spread to it has a small one), ``A`` its area.
    A mode of wavenumber ``k`` is kept by the factor ``c / (c + (k length)^4)``:
    half where ``k = 1 / length``; a bump wider than a few ``length`` stays
    (tests/test_ripple.py), ripples of a wavelength below ``2 pi length`` go.
    ``length <= 0``: ``D`` unchanged.
    """
    D = np.array(D, dtype=np.float64, copy=True)
    n = len(V)
    if length <= 0 or n == 0:
        return D
    c = np.asarray(confidence, dtype=np.float64)
    pos = c > 0
    if not pos.any():
        return D
    c = c / float(np.median(c[pos]))
    if K is None:
        K, area = thin_plate_operator(V, F)
    else:
        K, area = K
    free = np.flatnonzero(~np.asarray(held, dtype=bool))
    fixed = np.flatnonzero(np.asarray(held, dtype=bool))
    if len(free) == 0:
        return D
    lam = float(length) ** 4
    A = (sp.diags(c * area) + lam * K).tocsr()
    Aff = A[free][:, free].tocsc()
    rhs = (c * area)[:, None] * D
    if len(fixed):
        rhs = rhs - lam * (K[:, fixed] @ D[fixed])
    # keep the solution bounded where nothing is known (c = 0 on a component without data): a tiny screen
    Aff = Aff + sp.identity(len(free), format="csc") * (1e-9 * float(np.median(area)))
    from scipy.sparse.linalg import splu

    lu = splu(Aff)
    D[free] = lu.solve(np.ascontiguousarray(rhs[free]))
    return D


def _summary(stats, D):
    moved = np.linalg.norm(D, axis=1)
    big = moved > 1e-4
    return {**stats, "vertices_moved": int(big.sum()),
            "median_move_mm": round(float(np.median(moved[big])) * 1000, 3) if big.any() else 0.0,
            "max_move_mm": round(float(moved.max()) * 1000, 3) if len(moved) else 0.0}


#: :func:`fit_stereo`'s defaults (metres, counts), see :func:`refine_mask`; chosen on the tuning captures
#: t101-t104 of ``benchmarks/bench_accuracy_raw.py`` (benchmarks/results/stereo.md); the smoothing
#: (``smooth_length`` 3 mm at ``smooth_noise`` 0.1 mm) on t101-t104 and trial 12's c32, c34, c35
#: (benchmarks/results/stereo_ripple.md: the central face's normal p95 45 -> 42 deg on t101, 47 -> 39 on c32)
#: :func:`fit_stereo`'s photograph gate on :func:`texture_level`'s ratio (the fine band's share of the coarse): 0, none
#: (session 13).  What stereo must not run on is photographs whose matches are noise: no texture the photographs share
#: (smooth or faceted shading: the bundled demo's first photographs, ratio 0.25-0.27, which made the face 0.73 -> 0.82 mm
#: when the ratio gate was made), or each photograph its own texture (trial 15's first-generation captures).  Both are
#: what :func:`refine_mask`'s agreement test measures directly (the first search's consistent matches, ``min_agreement``
#: 0.4 of the vertices tried): the demo's first photographs run with no ratio gate agree on 33 % and are left alone
#: (their face bit-identical, 0.712 mm), trial 15's first ones on 28 %.  The ratio gate (0.33 until now, chosen
#: between our generator's numbers) refused real texture: the weaker skin of an independent generator (ratio 0.29-0.42,
#: its photographs agreeing on 41-64 %) turned stereo off in 17 of 24 captures; without it the 24's face error is
#: 0.901 -> 0.804 mm (median; 19 better, none worse, benchmarks/results/photos_s13.md), and on our own
#: photographs blurred by 1.5 px (ratio 0.31-0.33: 0.82 -> 0.55 mm on t101).  ``min_texture`` (the fine band's rms, 1.5
#: grey levels: a flat colour has nothing to match) stays.
MIN_TEXTURE_RATIO = 0.0
#: :func:`fit_stereo`'s warning when the photographs disagree names the face's size as the likely cause when most
#: of them see the mask smaller than this (pixels across; trial 16's full-body views t16_05: 150-151 px; the demo: 583-593)
SMALL_FACE_PX = 200
#: below this fine-texture ratio a photograph's texture is weak: named as the likely cause when the photographs disagree
WEAK_TEXTURE_RATIO = 0.3
#: :func:`refine_cp_depths`' ratio gate: it has no agreement test of its own, so it keeps the gate of before
CP_DEPTH_MIN_TEXTURE_RATIO = 0.33

STEREO_DEFAULTS = {"iterations": 3, "search": (0.004, 0.0015, 0.001), "step": (0.0003, 0.00015, 0.0001),
                   "patch_size": 0.003, "patch_points": 5, "min_cos": 0.3, "min_std": 1.0, "min_ncc": 0.6,
                   "peak_gap": 0.001, "peak_margin": 0.02, "spread": (0.012, 0.006, 0.004), "max_move": 0.004,
                   "border_margin": 0.012, "cp_radius": 0.003, "consistency": 0.0008, "thin": 0.006,
                   "min_agreement": 0.4, "smooth_length": 0.003, "smooth_noise": 0.0001}


def fit_stereo(cameras, V, F, cp_vertex, body_V=None, body_F=None, *, read_photo=None, warn=None, blur_px: float = 1.0,
               min_texture: float = 1.5, min_texture_ratio: float = MIN_TEXTURE_RATIO, **options):
    """The mask refined by multi-view photo-consistency with every photograph it can use; ``(D (n, 3), report)``.

    Photographs that cannot be used are skipped with a reason (no image, not
    readable, the mask not in view, no skin texture: :func:`texture_level` below
    ``min_texture`` grey levels, or below ``min_texture_ratio`` of the coarse band where the
    mask faces the camera, by default no bound: :data:`MIN_TEXTURE_RATIO`); with fewer than two left
    ``D`` is zero.  Photographs whose matches are noise (no texture they share, or each its own) are
    found by :func:`refine_mask`'s agreement test, which then moves nothing; the warning names weak
    texture (:data:`WEAK_TEXTURE_RATIO`) as the likely cause when most of them have it.  Skips of
    photographs that exist are told to ``warn`` (one line) if given.

    Parameters
    ----------
    cameras : iterable of :class:`facelift.geometry.cameras.Camera`
    V, F, cp_vertex : the mask and its CPs (:func:`refine_mask`)
    body_V, body_F : the body faces the mask will be sewn into (they hide parts of it)
    read_photo : ``camera -> (h, w, 3) uint8`` (default :func:`facelift.io.textured.read_photo`)
    options : :func:`refine_mask`'s keywords (:data:`STEREO_DEFAULTS`)
    """
    if read_photo is None:
        from facelift.io.textured import read_photo
    from facelift.errors import FaceliftError

    opts = {**STEREO_DEFAULTS, **options}
    views, used, skipped, texture = [], [], {}, {}
    normals = None
    if body_V is not None and body_F is not None and len(body_F):
        body_V, body_F = sil.used_vertices(body_V, body_F)  # once for every photograph
    cameras = list(cameras)
    Vm = np.asarray(V, dtype=np.float64)
    if any(cam.image is not None for cam in cameras):  # the mask's, once for every photograph
        normals = (vertex_normals(Vm, F), face_normals(Vm, F))

    def one_photo(cam):
        """``(view, texture entry or None, why it is skipped or None)`` of one camera."""
        if cam.image is None:
            return None, None, "no photograph"
        box = sil.view_box(cam, V, pad=0.015)
        if box is None:
            return None, None, "the face is not in the photograph"
        try:
            rgb = read_photo(cam)
        except (FaceliftError, OSError, ValueError) as e:
            return None, None, f"not readable ({e})"
        sums = _channel_sums(rgb, box, blur_px=blur_px)  # once for the view and the texture gate
        view = make_photo_view(cam, rgb, box, body_V, body_F, blur_px=blur_px, sums=sums)
        facing = visible(view, Vm, F, normals[0], min_cos=opts["min_cos"], Fn=normals[1])
        uv_facing = cam.project(Vm[facing])
        level, ratio = texture_level(rgb, box, uv_facing, sums=sums)
        span = float((uv_facing.max(axis=0) - uv_facing.min(axis=0)).max()) if len(uv_facing) else 0.0
        tex = {"level": round(level, 2), "ratio": round(ratio, 3), "face_px": round(span)}
        if level < min_texture or ratio < min_texture_ratio:
            return None, tex, (f"no skin texture to match (fine texture {level:.1f} grey levels, {ratio:.3f} of the "
                               f"coarse; at least {min_texture:g} and {min_texture_ratio:g} needed)")
        return (view, facing), tex, None

    first_seen = []  # each used photograph's visibility of the mask: the first pass's (refine_mask's ``first_seen``)
    for cam, (view, tex, why) in zip(cameras, sil.map_photos(one_photo, cameras)):  # each photograph on its own
        if tex is not None:
            texture[cam.name] = tex
        if why is not None:
            skipped[cam.name] = why
            continue
        views.append(view[0])
        first_seen.append(view[1])
        used.append(cam.name)
    if warn is not None:
        smooth = [n for n, why in skipped.items() if why.startswith("no skin texture")]
        for name, why in skipped.items():
            if why != "no photograph" and name not in smooth:
                warn(f"photo '{name}': stereo not used: {why}")
        if smooth:  # one line for them all (a whole set of smooth-shaded photographs is one cause)
            r = [texture[n]["ratio"] for n in smooth]
            span = f"{min(r):.3f}" if min(r) == max(r) else f"{min(r):.3f}-{max(r):.3f}"
            names = ", ".join(f"'{n}'" for n in smooth)
            warn(f"stereo: {'photo' if len(smooth) == 1 else 'photos'} {names} not used: no skin texture to match "
                 f"(fine texture {span} of the coarse, {min_texture_ratio:g} needed: out of focus, smoothed or "
                 f"rendered without texture)")
        if len(views) < 2 and any(why != "no photograph" for why in skipped.values()):
            warn(f"stereo: {len(views)} usable {'photograph' if len(views) == 1 else 'photographs'}, two needed; "
                 f"the mask is left as the silhouette fit made it (--no-stereo silences this)")
    if normals is not None:  # the first pass's normals and visibility: those the texture gate computed
        opts = {**opts, "normals": normals, "first_seen": first_seen}
    D, stats = refine_mask(V, F, cp_vertex, views, **opts)
    if warn is not None and "disagree" in stats:
        weak = [n for n in used if texture[n]["ratio"] < WEAK_TEXTURE_RATIO]
        why = (f"little fine skin texture to match ({min(texture[n]['ratio'] for n in weak):.2f}-"
               f"{max(texture[n]['ratio'] for n in weak):.2f} of the coarse: out of focus, smoothed or rendered without "
               f"texture), or " if len(weak) * 2 >= len(used) else "")
        small = [n for n in used if texture[n]["face_px"] < SMALL_FACE_PX]
        if len(small) * 2 >= len(used):  # a full-body view: too few pixels on the face to match skin
            px = [texture[n]["face_px"] for n in small]
            why = (f"the face is small in the photographs ({min(px)}-{max(px)} px across; the stereo matches skin "
                   f"texture and wants {SMALL_FACE_PX} px or more: a full-body view?), or " + why)
        warn(f"stereo: the photographs {', '.join(repr(n) for n in used)} agree on only {100 * stats['disagree']:.0f} % "
             f"of the face they see (usually 40-85 %): {why}check that each camera's image is its own photograph and "
             f"its calibration; the mask is left as the silhouette fit made it")
    return D, {"photos_used": used, "photos_skipped": skipped, "texture": texture, **stats}


# --------------------------------------------------------------------------
# 5. the depth of CPs clicked in one photograph (issue 11: the seam band)


#: :func:`refine_cp_depths`' defaults (metres, counts); chosen on the tuning captures t101-t104 of
#: ``benchmarks/bench_accuracy_raw.py`` (benchmarks/results/band.md)
CP_DEPTH_DEFAULTS = {"search": 0.008, "step": 0.0004, "fine_search": 0.0012, "fine_step": 0.0001,
                     "patch_size": 0.004, "patch_points": 7, "min_cos": 0.3, "min_ncc": 0.7, "peak_gap": 0.0015,
                     "peak_margin": 0.05, "depth_tol": 0.02, "max_move": 0.008}


def refine_cp_depths(cameras, X, N, click_view, which, body_V=None, body_F=None, *, read_photo=None,
                     min_texture: float = 1.5, min_texture_ratio: float = CP_DEPTH_MIN_TEXTURE_RATIO, blur_px: float = 1.0, **options):
    """CPs clicked in one photograph moved along their ray to where the photographs agree: ``(X_new, moved, report)``.

    A CP clicked once lies on the ray of its click; its depth there is a guess
    (:func:`facelift.surgery.triangulate.place_cps`: behind the visual hull).
    Where another photograph sees it front-on, the depth is searched along that
    ray by the patch NCC of :func:`ncc_scores` (the click's own photograph and the
    others: Furukawa and Ponce 2010's patch score; searched along a ray as the
    plane-sweep of Collins, *A space-sweep approach to true multi-image
    matching*, CVPR 1996), coarse then fine, the patch in the plane normal to
    ``N``; kept when peaked (every depth farther than ``peak_gap`` from the best
    scores ``peak_margin`` less), scored ``>= min_ncc``, interior to the range
    and within ``max_move`` of the guess.

    Parameters
    ----------
    cameras : dict name -> :class:`facelift.geometry.cameras.Camera`
    X, N : (c, 3) every CP's position and unit surface normal (the texture gate looks at all of them)
    click_view : (c,) the camera name each CP of ``which`` was clicked in (others: ignored)
    which : (k,) indices into ``X`` of the CPs to refine
    body_V, body_F : the visual hull (gross occlusion: a view whose hull lies ``depth_tol`` before the CP does not see it)
    read_photo : ``camera -> (h, w, 3) uint8`` (default :func:`facelift.io.textured.read_photo`)
    min_texture, min_texture_ratio, blur_px : the texture gate of :func:`fit_stereo`
    options : :data:`CP_DEPTH_DEFAULTS`
    """
    if read_photo is None:
        from facelift.io.textured import read_photo
    from facelift.errors import FaceliftError

    o = {**CP_DEPTH_DEFAULTS, **options}
    X = np.asarray(X, dtype=np.float64)
    N = np.asarray(N, dtype=np.float64)
    which = np.asarray(which, dtype=np.int64)
    X_new = X.copy()
    moved = np.zeros(len(X), bool)
    rep = {"asked": int(len(which)), "photos_used": [], "seen_by_two": 0, "moved": [], "moves_mm": {}}
    if len(which) == 0:
        return X_new, moved, rep
    views, names = [], []
    for name, cam in cameras.items():
        if cam.image is None:
            continue
        box = sil.view_box(cam, X, pad=0.02)
        if box is None:
            continue
        try:
            rgb = read_photo(cam)
        except (FaceliftError, OSError, ValueError):
            continue
        to_cam = cam.center - X
        facing = np.einsum("ij,ij->i", N, to_cam) >= o["min_cos"] * np.linalg.norm(to_cam, axis=1)
        if facing.sum() < 3:
            continue
        level, ratio = texture_level(rgb, box, cam.project(X[facing]))
        if level < min_texture or ratio < min_texture_ratio:
            continue
        views.append(make_photo_view(cam, rgb, box, body_V, body_F, blur_px=blur_px))
        names.append(name)
    rep["photos_used"] = names
    if len(views) < 2:
        return X_new, moved, rep
    P, Nk = X[which], N[which]
    seen = np.zeros((len(views), len(which)), bool)
    for vi, (view, name) in enumerate(zip(views, names)):
        cam = view.camera
        to_cam = cam.center - P
        dist = np.linalg.norm(to_cam, axis=1)
        front = np.einsum("ij,ij->i", Nk, to_cam) >= o["min_cos"] * dist
        uv, z = cam.project_depth(P)
        x0, y0, w, h = view.box
        j = np.rint(uv[:, 0] - x0).astype(np.int64)
        i = np.rint(uv[:, 1] - y0).astype(np.int64)
        on = (i >= 8) & (i < h - 8) & (j >= 8) & (j < w - 8) & (z > 0)
        if view.body is not None:
            d_at = np.full(len(P), np.inf)
            d_at[on] = view.body[1][i[on], j[on]]
            on &= ~(d_at < z - o["depth_tol"])  # the hull far before the CP: something else hides it
        own = np.array([click_view[int(c)] == name for c in which])
        seen[vi] = on & (front | own)
    own_ok = np.array([click_view[int(c)] in names for c in which])
    two = own_ok & (seen.sum(axis=0) >= 2)
    rep["seen_by_two"] = int(two.sum())
    if not two.any():
        return X_new, moved, rep
    sel = np.flatnonzero(two)
    origin = np.stack([cameras[click_view[int(which[s])]].center for s in sel])
    ray = P[sel] - origin
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    T1, T2 = tangent_frames(Nk[sel])
    a = (np.arange(o["patch_points"]) - (o["patch_points"] - 1) / 2) * (o["patch_size"] / max(o["patch_points"] - 1, 1))
    grid = np.stack(np.meshgrid(a, a, indexing="ij"), axis=-1).reshape(-1, 2)

    def sweep(C0, half, step):
        offs = np.arange(-half, half + step / 2, step)
        C = C0[:, None, :] + offs[None, :, None] * ray[:, None, :]
        score, textured = ncc_scores(views, C, C0, T1, T2, seen[:, sel], grid)
        filled = np.where(np.isfinite(score), score, -np.inf)
        best = np.argmax(filled, axis=1)
        rk = np.arange(len(sel))
        sb = filled[rk, best]
        interior = (best > 0) & (best < len(offs) - 1)
        lo = filled[rk, np.maximum(best - 1, 0)]
        hi = filled[rk, np.minimum(best + 1, len(offs) - 1)]
        with np.errstate(invalid="ignore", divide="ignore"):
            den = lo - 2 * sb + hi
            frac = np.where(interior & np.isfinite(den) & (den < 0), 0.5 * (lo - hi) / den, 0.0)
        frac = np.clip(np.nan_to_num(frac), -0.5, 0.5)
        far = np.abs(offs[None, :] - offs[best][:, None]) > o["peak_gap"]
        rival = np.max(np.where(far, filled, -np.inf), axis=1)
        ok = textured & interior & np.isfinite(sb) & (sb >= o["min_ncc"]) & (rival <= sb - o["peak_margin"])
        return offs[best] + frac * step, ok, sb

    d0, ok0, _ = sweep(P[sel], o["search"], o["step"])
    d1, ok1, sb = sweep(P[sel] + d0[:, None] * ray, o["fine_search"], o["fine_step"])
    delta = d0 + d1
    ok = ok0 & ok1 & (np.abs(delta) <= o["max_move"])
    for r, (s, d, good, score) in enumerate(zip(sel, delta, ok, sb)):
        c = int(which[s])
        if good:
            X_new[c] = P[s] + d * ray[r]
            moved[c] = True
            rep["moves_mm"][int(c)] = [round(float(d) * 1000, 2), round(float(score), 3)]
    rep["moved"] = [int(c) for c in np.flatnonzero(moved)]
    return X_new, moved, rep


def rim_depths(cameras, X, click_view, which, *, read_photo=None, alphas=None, search: float = 0.03,
               step: float = 0.00025):
    """Where each one-view CP's ray enters every other photograph's silhouette cone: ``(t_enter (k, v), names)``.

    The person lies inside the cone of every keyed silhouette
    (:func:`facelift.surgery.silhouette.foreground`; Laurentini, *The visual hull
    concept for silhouette-based image understanding*, TPAMI 1994), so a CP on
    its click's ray lies at or behind the first point of the ray that projects
    inside each other photograph's silhouette: ``t_enter`` (metres along the ray
    from ``X``, positive away from the clicking camera; NaN: no crossing within
    ``+-search`` or the photograph not usable).  The exact silhouettes bound the
    depth more tightly than the voxel hull; where the CP is on a photograph's
    occluding contour (its normal at right angles to the view) the bound is the depth.

    Parameters
    ----------
    cameras : dict name -> Camera; X : (c, 3) the CPs; click_view : (c,) camera name per CP
    which : (k,) indices of the CPs clicked once
    read_photo : ``camera -> (h, w, 3) uint8``; alphas : optional dict name -> (h, w) alpha (instead of keying)
    """
    if read_photo is None:
        from facelift.io.textured import read_photo
    from facelift.errors import FaceliftError

    X = np.asarray(X, dtype=np.float64)
    which = np.asarray(which, dtype=np.int64)
    names = list(cameras)
    t_enter = np.full((len(which), len(names)), np.nan)
    if len(which) == 0:
        return t_enter, names
    P = X[which]
    origin = np.stack([cameras[click_view[int(c)]].center for c in which])
    ray = P - origin
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    offs = np.arange(-search, search + step / 2, step)
    for vi, name in enumerate(names):
        cam = cameras[name]
        if alphas is not None and name in alphas:
            alpha = np.asarray(alphas[name], dtype=np.float32)
        else:
            if cam.image is None:
                continue
            box = sil.view_box(cam, P, pad=search + 0.02)
            if box is None:
                continue
            try:
                fg = sil.foreground(read_photo(cam), box=box)
            except (FaceliftError, OSError, ValueError):
                continue
            if not fg.usable:
                continue
            alpha = fg.alpha
        mine = np.array([click_view[int(c)] != name for c in which])
        if not mine.any():
            continue
        C = P[mine][:, None, :] + offs[None, :, None] * ray[mine][:, None, :]
        uv = cam.project(C.reshape(-1, 3)).reshape(len(C), len(offs), 2)
        h, w = alpha.shape
        u = np.clip(uv[..., 0], 0, w - 1.001)
        v = np.clip(uv[..., 1], 0, h - 1.001)
        j0, i0 = np.floor(u).astype(np.int64), np.floor(v).astype(np.int64)
        fu, fv = u - j0, v - i0
        a = (alpha[i0, j0] * (1 - fu) * (1 - fv) + alpha[i0, j0 + 1] * fu * (1 - fv)
             + alpha[i0 + 1, j0] * (1 - fu) * fv + alpha[i0 + 1, j0 + 1] * fu * fv)
        inside = a >= 0.5
        first = np.argmax(inside, axis=1)
        hit = inside.any(axis=1) & (first > 0)  # entered within the range (not already inside at its start)
        k = np.arange(len(C))
        # sub-step: the 0.5 crossing between the last outside and the first inside sample
        a0, a1 = a[k, np.maximum(first - 1, 0)], a[k, first]
        frac = np.clip((0.5 - a0) / np.maximum(a1 - a0, 1e-9), 0, 1)
        t = offs[np.maximum(first - 1, 0)] + frac * step
        col = np.full(len(C), np.nan)
        col[hit] = t[hit]
        t_enter[np.flatnonzero(mine), vi] = col
    return t_enter, names


def place_on_rims(cameras, X, N, click_view, which, *, read_photo=None, alphas=None, max_cos: float = 0.1,
                  min_click_cos: float = 0.3, max_move: float = 0.010, bound_only: bool = False):
    """One-view CPs that lie on another photograph's occluding contour moved along their ray onto it: ``(X_new, moved, report)``.

    A CP whose surface normal ``N`` is at right angles to another photograph's
    view (``|cos| <= max_cos``) is on that photograph's occluding contour, so
    its click's ray meets the person where it enters that silhouette's cone
    (:func:`rim_depths`); the CP is put there.  Kept only where the normal is
    trusted (``cos >= min_click_cos`` towards the clicking camera) and the move
    is at most ``max_move`` (a farther entry is another part of the body seen
    behind, e.g. the shoulders beside the jaw in a front view).  Measured on the
    tuning captures t101-t104 (benchmarks/results/band.md): on the contour the entry
    lies 0-1.8 mm in front of the true CP.

    ``bound_only``: only the hard constraint, for every CP whatever its normal: a
    CP in front of some photograph's cone (``t_enter > 0``) is moved back to
    the deepest entry (people in front of the rim, e.g. the shoulders behind the
    neck, only widen a silhouette, so the bound holds there too).
    """
    X = np.asarray(X, dtype=np.float64)
    N = np.asarray(N, dtype=np.float64)
    which = np.asarray(which, dtype=np.int64)
    X_new = X.copy()
    moved = np.zeros(len(X), bool)
    rep = {"asked": int(len(which)), "moved": [], "moves_mm": {}}
    if len(which) == 0:
        return X_new, moved, rep
    t_enter, names = rim_depths(cameras, X, click_view, which, read_photo=read_photo, alphas=alphas)
    for r, c in enumerate(which):
        c = int(c)
        O = cameras[click_view[c]].center
        ray = X[c] - O
        ray /= np.linalg.norm(ray)
        to = np.stack([cameras[n].center - X[c] for n in names])
        cos = (to @ N[c]) / np.linalg.norm(to, axis=1)
        if bound_only:
            others = [j for j, n in enumerate(names) if n != click_view[c] and np.isfinite(t_enter[r, j])]
            if others and 0 < max(t_enter[r, j] for j in others) <= max_move:
                j = max(others, key=lambda j: t_enter[r, j])
                X_new[c] = X[c] + t_enter[r, j] * ray
                moved[c] = True
                rep["moves_mm"][c] = [round(float(t_enter[r, j]) * 1000, 2), names[j]]
            continue
        if float(N[c] @ -ray) < min_click_cos:
            continue
        cand = [j for j, n in enumerate(names) if n != click_view[c] and abs(cos[j]) <= max_cos
                and np.isfinite(t_enter[r, j]) and abs(t_enter[r, j]) <= max_move]
        if not cand:
            continue
        j = min(cand, key=lambda j: abs(cos[j]))
        X_new[c] = X[c] + t_enter[r, j] * ray
        moved[c] = True
        rep["moves_mm"][c] = [round(float(t_enter[r, j]) * 1000, 2), names[j]]
    rep["moved"] = [int(c) for c in np.flatnonzero(moved)]
    return X_new, moved, rep
