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


__all__ = ["sample_image", "blurred", "global_gains", "corner_nodes", "seam_levelling", "blend_levelling"]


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
    ok = labels >= 0
    node = np.full(F.shape, -1, np.int64)
    sub, nv, nl = _pair_nodes(F, np.flatnonzero(ok), labels[ok], int(labels.max(initial=-1)) + 1)
    node[ok] = sub
    return node, nv, nl


def _pair_nodes(F: np.ndarray, faces: np.ndarray, views: np.ndarray, L: int):
    """Nodes of (face, view) pairs: ``(k, 3)`` node of each pair's corners, one node per (vertex, view),
    sorted by vertex then view; ``node_vertex``, ``node_label``."""
    L1 = int(max(L, int(views.max(initial=-1)) + 1)) + 1
    key = F[faces] * L1 + (views[:, None] + 1)
    uk, inv = np.unique(key, return_inverse=True)
    return inv.reshape(-1, 3), uk // L1, uk % L1 - 1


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
    corr, _, info = blend_levelling(V, F, labels, cameras, images_blur, gains, None, smooth=smooth, eps=eps)
    return corr, info


def blend_levelling(V: np.ndarray, F: np.ndarray, labels: np.ndarray, cameras: list[Camera], images_blur: list,
                    gains: np.ndarray, weights: np.ndarray | None, *, smooth: float = 1.0,
                    eps: float = 1e-3) -> tuple[np.ndarray, tuple | None, dict]:
    """Seam levelling (:func:`seam_levelling`) that also levels every view a face is blended with.

    Waechter, Moehrle and Goesele 2014 level the views where they meet, at
    the seam vertices, and then take each face from its one view.  A bake
    that blends views over a band of faces (the seam feathering,
    :func:`facelift.texture.bake.seam_feather_weights`) makes the views meet
    over that whole band, so here every (face, view) pair with a positive
    ``weights`` gets its own corner nodes: the seam term of the module
    docstring holds at every vertex where two views are used, and each view's
    samples take their own view's correction.  (Adding the face's own
    label's correction to a blend of raw views instead counts the
    difference twice: a one-seam island of view ``a`` in view ``b`` gets
    ``(f_a + f_b) / 2 + g_a``, about ``f_b + (f_b - f_a) / 2``, a light or
    dark patch; ``benchmarks/results/texture_patch.md``.)

    Parameters
    ----------
    weights : (m, L) float or None
        The bake's blending weights; None: the face's own view only (then this is :func:`seam_levelling`).

    Returns
    -------
    corr : (m, 3, 3) float
        Correction of each face's own view at its corners (0 on unlabelled faces).
    view_corr : ``(index (m, L) int32, values (k, 3, 3) float)`` or None
        Correction of the other weighted views: ``values[index[f, j]]`` at face ``f``'s corners for view
        ``j`` (``index`` -1 where ``j`` is ``f``'s own view or has no weight); None without ``weights``.
    info : dict
        ``seam_vertices``, ``nodes``, ``mean_abs_correction`` (0..255 scale), ``blended_pairs``.
    """
    F = np.asarray(F, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    m, L = len(F), len(cameras)
    own_f = np.flatnonzero(labels >= 0)
    ex_f = ex_l = np.zeros(0, np.int64)
    if weights is not None:
        W = np.asarray(weights) > 0
        W[np.arange(m), np.clip(labels, 0, None)] &= labels < 0  # the own view is not an extra pair
        W[labels < 0] = False
        ex_f, ex_l = np.nonzero(W)
    pf = np.concatenate([own_f, ex_f])
    pl = np.concatenate([labels[own_f], ex_l])
    corr = np.zeros((m, 3, 3))
    view_corr = None
    if weights is not None:
        index = np.full((m, L), -1, np.int32)
        index[ex_f, ex_l] = np.arange(len(ex_f), dtype=np.int32)
        view_corr = (index, np.zeros((len(ex_f), 3, 3)))
    if len(pf) == 0:
        return corr, view_corr, {"seam_vertices": 0, "nodes": 0, "mean_abs_correction": 0.0, "blended_pairs": 0}
    nf, nv, nl = _pair_nodes(F, pf, pl, L)
    k = len(nv)
    fcol = np.zeros((k, 3))
    for j, cam in enumerate(cameras):
        s = np.flatnonzero(nl == j)
        if len(s):
            fcol[s] = sample_image(images_blur[j], pixels(cam, np.asarray(V)[nv[s]])) * gains[j]
    # seam constraints: consecutive nodes of the same vertex (nodes are sorted by vertex, then label)
    same = nv[1:] == nv[:-1]
    a, b = np.flatnonzero(same), np.flatnonzero(same) + 1
    # smoothness: the three edges of every (face, view) pair, within its view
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
    no = len(own_f)
    corr[own_f] = g[nf[:no]]
    if view_corr is not None:
        view_corr[1][:] = g[nf[no:]]
    # seam vertices: those of two labels or more (a label and a blended view only is the feather band)
    lv = nv[np.unique(nf[:no])]
    seam_vertices = int((np.bincount(lv) >= 2).sum()) if len(lv) else 0
    return corr, view_corr, {"seam_vertices": seam_vertices, "nodes": int(k),
                             "mean_abs_correction": round(float(np.abs(g).mean() * 255), 3),
                             "blended_pairs": int(len(ex_f))}
