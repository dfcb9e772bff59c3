"""Colour adjustment between views: global per-camera gains, then seam levelling.

Photographs of one person differ in exposure and white balance; a texture
stitched from them shows the difference at every seam.  Two steps, as in
Waechter, Moehrle and Goesele 2014 ("Let there be color!"), section 4:

1. **Global gains** (per camera and channel, multiplicative): for every pair
   of views ``a, b`` the median log-ratio ``r_ab`` of the colours both see on
   the same faces (well-seen faces only, images blurred so that a small
   misregistration does not count) gives ``g_a - g_b = -r_ab``; the ``g``
   solve these in least squares (weights ``sqrt`` of the overlap) with
   ``sum_l g_l = 0`` (the mean exposure is kept).  Colour ``c`` of view ``l``
   becomes ``exp(g_l) c``.
2. **Seam levelling** (their "global" adjustment, section 4.3): an additive
   correction ``g_{v,l}`` per vertex ``v`` and label ``l`` of its faces,
   minimising

       sum_{seam vertices v, labels l != l'} (f_{v,l} + g_{v,l} - f_{v,l'} - g_{v,l'})^2
       + w_s sum_{edges (u, v) of a face labelled l} (g_{u,l} - g_{v,l})^2 + eps sum g^2

   (``f_{v,l}`` the colour of ``v`` in view ``l``), a sparse least-squares
   problem; inside each face the correction is interpolated between its corners.
"""

from __future__ import annotations

import cv2
import numpy as np
from scipy import sparse
from scipy.sparse.linalg import factorized

from facelift.geometry.cameras import Camera
from facelift.texture.raster import pixels


__all__ = ["sample_image", "blurred", "global_gains", "corner_nodes", "seam_levelling"]


def sample_image(img: np.ndarray, xy: np.ndarray) -> np.ndarray:
    """Bilinear samples ``(k, 3)`` float of an image at OpenCV pixel coordinates ``xy`` (k, 2) (border clamped)."""
    xy = np.asarray(xy, dtype=np.float32).reshape(-1, 1, 2)
    if len(xy) == 0:
        return np.zeros((0, img.shape[2]), np.float64)
    out = []
    # cv2.remap takes maps of fewer than 32767 columns: chunk the points
    for i in range(0, len(xy), 16384 * 64):
        part = xy[i:i + 16384 * 64]
        k = len(part)
        rows = -(-k // 16384)
        pad = np.zeros((rows * 16384, 1, 2), np.float32)
        pad[:k] = part
        mp = pad.reshape(rows, 16384, 2)
        s = cv2.remap(img, mp[..., 0], mp[..., 1], interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
        out.append(s.reshape(-1, img.shape[2])[:k])
    return np.concatenate(out).astype(np.float64)


def blurred(img: np.ndarray, sigma: float = 2.0) -> np.ndarray:
    """``img`` as float32 in [0, 1], Gaussian-blurred (sigma in pixels); a float32 ``img`` is taken as already
    in [0, 1] (:func:`facelift.texture.bake.as_float`)."""
    f = img if isinstance(img, np.ndarray) and img.dtype == np.float32 else np.asarray(img, dtype=np.float32) / 255.0
    return cv2.GaussianBlur(f, (0, 0), sigma)


def global_gains(V: np.ndarray, F: np.ndarray, q: np.ndarray, cameras: list[Camera], images_blur: list,
                 *, min_overlap: int = 20, good: float = 0.5) -> tuple[np.ndarray, dict]:
    """``(L, 3)`` multiplicative gains ``exp(g_l)`` per camera and channel (step 1 of the module docstring).

    Parameters
    ----------
    q : (m, L) float
        :func:`facelift.texture.views.view_quality`.
    images_blur : list of (h, w, 3) float32
        :func:`blurred` photographs.
    good : float
        A face is compared in the views that see it with at least ``good`` times its best projected area.

    Returns
    -------
    gains : (L, 3) float
    info : dict
        ``pairs``: the number of view pairs used.
    """
    L = len(cameras)
    C = np.asarray(V)[np.asarray(F)].mean(axis=1)
    best = q.max(axis=1)
    ok = (q >= good * best[:, None]) & (q > 0)
    # per view, the log colours of the faces it sees well only, and each face's row in them (no (m, L, 3) array)
    logs, row = [], np.zeros((L, len(F)), np.int64)
    for j, cam in enumerate(cameras):
        f = np.flatnonzero(ok[:, j])
        row[j, f] = np.arange(len(f))
        logs.append(np.log(np.clip(sample_image(images_blur[j], pixels(cam, C[f])), 1e-3, None)))
    counts = ok.T.astype(np.int32) @ ok.astype(np.int32)  # (L, L) faces both views see well
    rows, rhs, wts = [], [], []
    for a in range(L):
        for b in range(a + 1, L):
            n = int(counts[a, b])
            if n < min_overlap:
                continue
            both = np.flatnonzero(ok[:, a] & ok[:, b])
            r = np.median(logs[a][row[a, both]] - logs[b][row[b, both]], axis=0)
            e = np.zeros(L)
            e[a], e[b] = 1.0, -1.0
            rows.append(e)
            rhs.append(-r)
            wts.append(np.sqrt(n))
    if not rows:
        return np.ones((L, 3)), {"pairs": 0}
    w = np.array(wts)
    A = np.vstack([np.array(rows) * w[:, None], np.full((1, L), w.sum())])
    b = np.vstack([np.array(rhs) * w[:, None], np.zeros((1, 3))])
    g, *_ = np.linalg.lstsq(A, b, rcond=None)
    return np.exp(g), {"pairs": len(rows)}


def corner_nodes(F: np.ndarray, labels: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """One node per (vertex, label) pair of the labelled faces' corners.

    Returns
    -------
    node : (m, 3) int
        Node of each corner, -1 on unlabelled faces.
    node_vertex, node_label : (k,) int
    """
    F = np.asarray(F, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    lab = np.repeat(labels[:, None], 3, axis=1)
    ok = lab >= 0
    key = F * (int(labels.max()) + 2) + (lab + 1)
    uk, inv = np.unique(key[ok], return_inverse=True)
    node = np.full(F.shape, -1, np.int64)
    node[ok] = inv
    L1 = int(labels.max()) + 2
    return node, uk // L1, uk % L1 - 1


def seam_levelling(V: np.ndarray, F: np.ndarray, labels: np.ndarray, cameras: list[Camera], images_blur: list,
                   gains: np.ndarray, *, smooth: float = 1.0, eps: float = 1e-3) -> tuple[np.ndarray, dict]:
    """``(m, 3, 3)`` additive colour correction at every face corner (step 2 of the module docstring).

    Colours are in [0, 1] after the global ``gains``; unlabelled faces get 0.

    Returns
    -------
    corr : (m, 3 corners, 3 channels) float
    info : dict
        ``seam_vertices``, ``nodes``, ``mean_abs_correction`` (0..255 scale).
    """
    node, nv, nl = corner_nodes(F, labels)
    k = len(nv)
    corr = np.zeros((len(F), 3, 3))
    if k == 0:
        return corr, {"seam_vertices": 0, "nodes": 0, "mean_abs_correction": 0.0}
    fcol = np.zeros((k, 3))
    for j, cam in enumerate(cameras):
        s = np.flatnonzero(nl == j)
        if len(s):
            fcol[s] = sample_image(images_blur[j], pixels(cam, np.asarray(V)[nv[s]])) * gains[j]
    # seam constraints: consecutive nodes of the same vertex (nodes are sorted by vertex, then label)
    same = nv[1:] == nv[:-1]
    a, b = np.flatnonzero(same), np.flatnonzero(same) + 1
    # smoothness: the three edges of every labelled face, within its label
    lab = labels >= 0
    nf = node[lab]
    e = np.concatenate([nf[:, [0, 1]], nf[:, [1, 2]], nf[:, [2, 0]]])
    ns, ne = len(a), len(e)
    r = np.arange(ns + ne)
    A = sparse.csr_matrix((np.concatenate([np.ones(ns), -np.ones(ns), np.full(ne, np.sqrt(smooth)),
                                           np.full(ne, -np.sqrt(smooth))]),
                           (np.concatenate([r[:ns], r[:ns], r[ns:], r[ns:]]),
                            np.concatenate([a, b, e[:, 0], e[:, 1]]))), shape=(ns + ne, k))
    rhs = np.zeros((ns + ne, 3))
    rhs[:ns] = fcol[b] - fcol[a]
    M = (A.T @ A + eps * sparse.identity(k)).tocsc()
    solve = factorized(M)
    Atb = A.T @ rhs
    g = np.stack([solve(Atb[:, c]) for c in range(3)], axis=1)
    corr[lab] = g[nf]
    return corr, {"seam_vertices": int(len(np.unique(nv[a]))), "nodes": int(k),
                  "mean_abs_correction": round(float(np.abs(g).mean() * 255), 3)}
