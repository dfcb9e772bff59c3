"""Per-view sub-pixel registration: one 2D shift per photograph that makes the views agree on the surface.

The mesh is millimetres off the person (a visual hull, a reshaped template),
so a surface point projects a little off its true place in every
photograph, differently in each (parallax); colours stitched from two views
then disagree across a seam and smear where views are blended.  A shift
``s_l`` of each view's image coordinates (a principal-point correction)
absorbs the common part of that error.  The shifts minimise the
photo-consistency between every pair of views on the points both see well
(a multi-view Lucas-Kanade, Lucas and Kanade 1981; Baker and Matthews 2004):

    sum_{a < b} sum_{X seen by a, b} || g_a I_a(P_a X + s_a) - g_b I_b(P_b X + s_b) ||^2
    + mu sum_l ||s_l||^2

by Gauss-Newton on the image gradients (``g`` the global gains of
:func:`facelift.texture.colour.global_gains`), with ``sum_l s_l = 0`` (no
reference view: the mean placement of the views compared is kept; views in no
pair keep their calibration) imposed by a heavy weight.
Images are blurred (``sigma`` pixels) so that the linearisation holds over a
few pixels.  Shifts are clipped at ``max_shift`` pixels.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse.linalg import lsqr

from facelift.geometry.cameras import Camera
from facelift.texture.colour import sample_image
from facelift.texture.raster import pixels

__all__ = ["view_shifts", "shifted_cameras"]


def shifted_cameras(cameras: list[Camera], shifts: np.ndarray) -> list[Camera]:
    """``cameras`` with their principal points moved by ``shifts`` (L, 2) pixels (the image moves by the shift)."""
    out = []
    for c, s in zip(cameras, np.asarray(shifts, dtype=np.float64)):
        K = np.array(c.K)
        K[0, 2] += s[0]
        K[1, 2] += s[1]
        out.append(Camera(c.name, K, c.R, c.t, c.width, c.height, dist=c.dist, image=c.image))
    return out


def view_shifts(V: np.ndarray, F: np.ndarray, q: np.ndarray, cameras: list[Camera], images: list, gains: np.ndarray,
                *, faces: np.ndarray | None = None, good: float = 0.5, sigma: float = 1.5, iterations: int = 4,
                mu: float = 1e-3, max_shift: float = 6.0, max_points: int = 20000, seed: int = 0) -> tuple[np.ndarray, dict]:
    """``(L, 2)`` pixel shifts of the views (module docstring).

    Parameters
    ----------
    q : (m, L) float, :func:`facelift.texture.views.view_quality`
    images : list of (h, w, 3) uint8
    gains : (L, 3) float
    faces : (m,) bool, optional
        Faces whose centroids are compared (default all).
    good : float
        A face counts in the views that see it with at least ``good`` times its best projected area.

    Returns
    -------
    shifts : (L, 2) float
    info : dict
        ``pairs`` used, ``points``, ``rms_before`` and ``rms_after`` (0..255 colour residual).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    L = len(cameras)
    C = V[F].mean(axis=1)
    best = q.max(axis=1)
    ok = (q >= good * best[:, None]) & (q > 0)
    if faces is not None:
        ok &= np.asarray(faces, bool)[:, None]
    imgs = [cv2.GaussianBlur(np.asarray(im, np.float32) / 255.0, (0, 0), sigma) for im in images]
    grads = [(cv2.Sobel(im, cv2.CV_32F, 1, 0, ksize=3) / 8.0, cv2.Sobel(im, cv2.CV_32F, 0, 1, ksize=3) / 8.0)
             for im in imgs]
    P = [pixels(c, C) for c in cameras]
    rng = np.random.default_rng(seed)
    pairs = []
    for a in range(L):
        for b in range(a + 1, L):
            idx = np.flatnonzero(ok[:, a] & ok[:, b])
            if len(idx) < 50:
                continue
            if len(idx) > max_points:
                idx = np.sort(rng.choice(idx, max_points, replace=False))
            pairs.append((a, b, idx))
    s = np.zeros((L, 2))
    info = {"pairs": len(pairs), "points": int(sum(len(p[2]) for p in pairs))}
    if not pairs:
        return s, {**info, "rms_before": 0.0, "rms_after": 0.0}
    used = np.unique([p[:2] for p in pairs])  # views in some pair: the gauge is theirs; the others stay put
    rms = []
    for it in range(iterations + 1):
        rows, cols, vals, res = [], [], [], []
        r0 = 0
        for a, b, idx in pairs:
            pa, pb = P[a][idx] + s[a], P[b][idx] + s[b]
            ca = sample_image(imgs[a], pa) * gains[a]
            cb = sample_image(imgs[b], pb) * gains[b]
            r = (ca - cb).ravel()  # (3k,)
            k3 = len(r)
            gxa, gya = (sample_image(g, pa) * gains[a] for g in grads[a])
            gxb, gyb = (sample_image(g, pb) * gains[b] for g in grads[b])
            rr = r0 + np.arange(k3)
            rows += [rr] * 4
            cols += [np.full(k3, 2 * a), np.full(k3, 2 * a + 1), np.full(k3, 2 * b), np.full(k3, 2 * b + 1)]
            vals += [gxa.ravel(), gya.ravel(), -gxb.ravel(), -gyb.ravel()]
            res.append(r)
            r0 += k3
        res = np.concatenate(res)
        rms.append(float(np.sqrt(np.mean(res ** 2)) * 255))
        if it == iterations:
            break
        # gauge (sum of shifts 0) and damping rows
        big = 10.0 * np.sqrt(r0 / L) * float(np.abs(np.concatenate(vals)).mean())
        g_rows = [np.full(len(used), r0), np.full(len(used), r0 + 1)]
        g_cols = [2 * used, 2 * used + 1]
        d = np.arange(2 * L)
        rows += g_rows + [r0 + 2 + d]
        cols += g_cols + [d]
        damp = np.sqrt(mu * r0) * float(np.abs(np.concatenate(vals)).mean())
        vals += [np.full(len(used), big), np.full(len(used), big), np.full(2 * L, damp)]
        A = sparse.csr_matrix((np.concatenate(vals), (np.concatenate(rows), np.concatenate(cols))),
                              shape=(r0 + 2 + 2 * L, 2 * L))
        rhs = np.concatenate([-res, -big * s[used].sum(axis=0), -damp * s.ravel()])
        ds = lsqr(A, rhs, atol=1e-10, btol=1e-10, iter_lim=2000)[0].reshape(L, 2)
        s = np.clip(s + ds, -max_shift, max_shift)
    info.update({"rms_before": round(rms[0], 3), "rms_after": round(rms[-1], 3)})
    return s, info
