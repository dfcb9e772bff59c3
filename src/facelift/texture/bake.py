"""Filling the atlas: every texel from its face's view, colour-adjusted; unseen faces by diffusion.

A texel of the atlas sees, through :func:`facelift.texture.raster.raster_uv_texels`,
a point ``X`` on one face ``f``; its colour is the photograph of ``f``'s
view ``l`` at ``X``'s projection, times the view's global gain, plus the
seam-levelling correction interpolated from ``f``'s corners
(:mod:`facelift.texture.colour`; Waechter, Moehrle and Goesele 2014,
section 4).  Faces no camera sees take colours diffused over the mesh from
the seen ones (harmonic interpolation of vertex colours: ``L x = 0`` on the
unknown vertices, the known ones fixed), and the empty texels around every
chart (the gutter) copy their nearest chart texel, so that bilinear
filtering and mip-mapping do not bleed the background into the surface.
"""

from __future__ import annotations

import numpy as np
from scipy import sparse
from scipy.sparse.linalg import spsolve

from facelift.geometry.cameras import Camera
from facelift.texture.atlas import Atlas
from facelift.texture.colour import sample_image
from facelift.texture.raster import pixels, raster_uv_texels


__all__ = ["bake", "as_float", "small_face_texels", "blend_weights", "seam_feather_weights", "dilate", "gutter_rings", "labelled_vertex_colours", "best_view_vertex_colours", "diffuse_vertex_colours"]


def as_float(images) -> list:
    """The photographs as float32 in [0, 1] (``uint8 / 255``), converted once: a float32 image is taken as
    already converted and passed through (so :func:`facelift.texture.pipeline.texture_mesh`, :func:`bake`
    and the held-out baseline share one conversion of 14 photographs instead of three)."""
    return [im if isinstance(im, np.ndarray) and im.dtype == np.float32 else np.asarray(im, dtype=np.float32) / 255.0
            for im in images]


def blend_weights(q: np.ndarray, labels: np.ndarray, ratio: float) -> np.ndarray:
    """``(m, L)`` blending weights: the face's own view 1, each other view ``(q / q_own)^2`` where ``q >= ratio q_own``.

    ``ratio >= 1`` (or ``q`` None): no blending, the own view only.
    """
    m, L = q.shape
    w = np.zeros((m, L))
    lab = np.asarray(labels)
    ok = lab >= 0
    own = np.zeros(m)
    own[ok] = q[np.flatnonzero(ok), lab[ok]]
    if ratio < 1.0:
        with np.errstate(invalid="ignore", divide="ignore"):
            r = np.where(own[:, None] > 0, q / own[:, None], 0.0)
        w = np.where((r >= ratio) & ok[:, None], np.minimum(r, 1.0) ** 2, 0.0)
    w[np.flatnonzero(ok), lab[ok]] = 1.0
    return w


def seam_feather_weights(labels: np.ndarray, pairs: np.ndarray, q: np.ndarray, rings: int) -> np.ndarray | None:
    """``(m, L)`` blending weights that feather each seam over ``rings`` rings of faces on both sides.

    A face ``k`` rings (0: on the seam) from a seam to view ``b`` takes, beside
    its own view (weight 1), view ``b`` with weight ``((rings - k) / rings)^2``:
    both sides of a seam then blend 50/50 at it and fade to their own view
    over ``rings`` faces (where ``b`` sees the face:
    ``q > 0``), a feathering of the seams only, so that the interior keeps one
    sharp view (blending everywhere, :func:`blend_weights`, smears the
    misregistered views; Waechter, Moehrle and Goesele 2014 level the seam
    colours for the same reason instead of blending).  None when ``rings`` < 1.
    """
    if rings < 1:
        return None
    lab = np.asarray(labels, dtype=np.int64)
    p = np.asarray(pairs, dtype=np.int64)
    m, L = q.shape
    ring = np.full(m, -1, np.int64)
    other = np.full(m, -1, np.int64)
    a, b = p[:, 0], p[:, 1]
    d = (lab[a] != lab[b]) & (lab[a] >= 0) & (lab[b] >= 0)
    for x, y in ((a[d], b[d]), (b[d], a[d])):
        ring[x] = 0
        other[x] = lab[y]
    same = lab[a] == lab[b]
    for k in range(1, int(rings)):
        for x, y in ((a[same], b[same]), (b[same], a[same])):
            grow = (ring[x] == k - 1) & (ring[y] < 0)
            ring[y[grow]] = k
            other[y[grow]] = other[x[grow]]
    w = np.zeros((m, L))
    ok = lab >= 0
    w[np.flatnonzero(ok), lab[ok]] = 1.0
    f = np.flatnonzero((ring >= 0) & ok)
    wb = ((rings - ring[f]) / float(rings)) ** 2
    sees = q[f, other[f]] > 0
    w[f[sees], other[f[sees]]] = np.maximum(w[f[sees], other[f[sees]]], wb[sees])
    return w


def _face_colours(V, F, faces, bary, labels, cameras, images_f, gains, corr, weights=None, multi_faces=None,
                  view_corr=None) -> np.ndarray:
    """``(k, 3)`` colours of points ``bary`` (k, 3) on ``faces`` (k,), from their face's view (or a weighted
    blend of views, ``weights`` (m, L)), gain-adjusted, plus the face's seam correction.  ``multi_faces`` (m,)
    bool: the faces with more than one weighted view, when the caller has it (else computed).  ``view_corr``
    (:func:`facelift.texture.colour.blend_levelling`): in a blend each view takes its own correction
    (``corr`` for the face's own view); without it the blend takes the own view's correction."""
    X = np.einsum("kj,kjd->kd", bary, V[F[faces]])
    out = np.zeros((len(faces), 3))
    L = len(cameras)
    # points of faces with one view: that view; the others (blended, feathered): their weighted views
    if weights is None:
        multi = np.zeros(len(faces), bool)
    else:
        multi = ((weights > 0).sum(axis=1) > 1 if multi_faces is None else multi_faces)[faces]
    # the points of each view at once, in increasing order (one stable sort, not a scan of all points per view)
    group = np.where(multi, L, labels[faces])
    order = np.argsort(group, kind="stable")
    cut = np.searchsorted(group[order], np.arange(L + 1))
    for j, cam in enumerate(cameras):
        s = order[cut[j]:cut[j + 1]]
        if len(s):
            out[s] = sample_image(images_f[j], pixels(cam, X[s])) * gains[j]
    mi = np.flatnonzero(multi)
    if len(mi):
        W = weights[faces[mi]]  # (k, L)
        wsum = np.zeros(len(mi))
        acc = np.zeros((len(mi), 3))
        jj, ss = np.nonzero(W.T > 0)  # by view, then point: each view's points in increasing order
        cut = np.searchsorted(jj, np.arange(L + 1))
        for j, cam in enumerate(cameras):
            s = ss[cut[j]:cut[j + 1]]
            if len(s):
                wj = W[s, j]
                c = sample_image(images_f[j], pixels(cam, X[mi[s]])) * gains[j]
                if corr is not None and view_corr is not None:  # each view levelled by its own correction
                    ff = faces[mi[s]]
                    row = view_corr[0][ff, j]
                    cj = np.where((labels[ff] == j)[:, None, None], corr[ff],
                                  view_corr[1][np.maximum(row, 0)] if len(view_corr[1]) else 0.0)
                    cj = np.where(((labels[ff] != j) & (row < 0))[:, None, None], 0.0, cj)
                    c += np.einsum("kj,kjc->kc", bary[mi[s]], cj)
                acc[s] += wj[:, None] * c
                wsum[s] += wj
        out[mi] = acc / np.maximum(wsum, 1e-12)[:, None]
    if corr is not None:
        if view_corr is None or not len(mi):
            out += np.einsum("kj,kjc->kc", bary, corr[faces])
        else:
            one = np.flatnonzero(~multi)
            out[one] += np.einsum("kj,kjc->kc", bary[one], corr[faces[one]])
    return out


def labelled_vertex_colours(V, F, labels, cameras, images_f, gains, corr) -> tuple[np.ndarray, np.ndarray]:
    """``(n, 3)`` vertex colours averaged over the labelled faces' corners, and ``(n,)`` bool: known."""
    n = len(V)
    lab = labels >= 0
    faces = np.repeat(np.flatnonzero(lab), 3)
    corner = np.tile(np.eye(3), (int(lab.sum()), 1))
    col = _face_colours(V, F, faces, corner, labels, cameras, images_f, gains, corr)
    vid = F[lab].ravel()
    acc = np.zeros((n, 3))
    cnt = np.zeros(n)
    np.add.at(acc, vid, col)
    np.add.at(cnt, vid, 1.0)
    known = cnt > 0
    acc[known] /= cnt[known, None]
    return acc, known


def best_view_vertex_colours(V, F, q, cameras, images, gains) -> tuple[np.ndarray, np.ndarray]:
    """The per-vertex-colour baseline: each vertex from the view its faces see best (summed ``q``), gain applied.

    Returns ``(n, 3)`` colours and ``(n,)`` bool: seen by some view.
    """
    n = len(V)
    qv = np.zeros((n, q.shape[1]))
    for j in range(3):
        np.add.at(qv, F[:, j], q)
    best = np.argmax(qv, axis=1)
    known = qv.max(axis=1) > 0
    col = np.zeros((n, 3))
    images_f = as_float(images)
    for j, cam in enumerate(cameras):
        s = np.flatnonzero(known & (best == j))
        col[s] = sample_image(images_f[j], pixels(cam, V[s])) * gains[j]
    return col, known


def diffuse_vertex_colours(F: np.ndarray, colours: np.ndarray, known: np.ndarray) -> np.ndarray:
    """Harmonic fill: unknown vertex colours solving ``L x = 0`` with the known ones fixed (graph Laplacian)."""
    n = len(colours)
    out = np.array(colours, dtype=np.float64)
    unk = np.flatnonzero(~known)
    if len(unk) == 0:
        return out
    if not known.any():
        out[:] = 0.5
        return out
    E = np.concatenate([F[:, [0, 1]], F[:, [1, 2]], F[:, [2, 0]]])
    A = sparse.coo_matrix((np.ones(len(E)), (E[:, 0], E[:, 1])), shape=(n, n)).tocsr()
    A = ((A + A.T) > 0).astype(np.float64)
    L = sparse.diags(np.asarray(A.sum(axis=1)).ravel()) - A
    kn = np.flatnonzero(known)
    Luu = L[unk][:, unk].tocsc()
    # an unknown component touching no known vertex would be singular: a tiny pull to the mean colour
    Luu = Luu + 1e-6 * sparse.identity(len(unk), format="csc")
    rhs = -(L[unk][:, kn] @ out[kn]) + 1e-6 * out[kn].mean(axis=0)
    out[unk] = spsolve(Luu, rhs).reshape(len(unk), -1)
    return np.clip(out, 0.0, 1.0)


def dilate(img: np.ndarray, mask: np.ndarray, rings: int) -> np.ndarray:
    """``img`` with ``rings`` rings of texels around ``mask`` set to the mean of their filled 8-neighbours.

    Only the ring texels are touched (found by a 3 x 3 dilation of the mask), so the cost follows the
    charts' perimeter, not the atlas' area.
    """
    import cv2

    out = np.array(img, dtype=np.float32)
    m = np.asarray(mask, dtype=bool).copy()
    H, W = m.shape
    off = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])
    k3 = np.ones((3, 3), np.uint8)
    for _ in range(int(rings)):
        grown = cv2.dilate(m.view(np.uint8), k3) > 0
        rr, cc = np.nonzero(grown & ~m)
        if len(rr) == 0:
            break
        nr = np.clip(rr[:, None] + off[None, :, 0], 0, H - 1)
        nc = np.clip(cc[:, None] + off[None, :, 1], 0, W - 1)
        w = m[nr, nc].astype(np.float32)  # (k, 8)
        out[rr, cc] = np.einsum("kn,knc->kc", w, out[nr, nc]) / np.maximum(w.sum(axis=1), 1.0)[:, None]
        m[rr, cc] = True
    return out


def small_face_texels(uv: np.ndarray, size: int, covered: np.ndarray,
                      has_texel: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Texels for the faces that cover no texel centre in the atlas raster (slivers, sub-texel triangles).

    The rasterizer fills only texels whose centre is inside a triangle, so a
    triangle of less than about a texel's area may get none, and bilinear
    lookups at its UVs then read the empty (black) atlas unless a neighbour's
    gutter happens to reach it.  Each such face claims the still-empty texels
    under its three corners and its centroid (a conservative rasterisation of
    the small ones only; the first claim of a texel wins).

    Parameters
    ----------
    uv : (m, 3, 2) float, corner UVs in [0, 1] (``v`` up, row 0 is ``v = 1``)
    size : int, atlas side
    covered : (size, size) bool, texels the raster already filled
    has_texel : (m,) bool, faces the raster gave a texel

    Returns
    -------
    rows, cols : (k,) int, texels claimed (each once)
    faces : (k,) int, the face of each
    bary : (k, 3) float, barycentric coordinates of the point sampled for it (a corner or the centroid)
    """
    uv = np.asarray(uv, dtype=np.float64)
    small = np.flatnonzero(~np.asarray(has_texel, bool))
    pts = np.concatenate([uv[small], uv[small].mean(axis=1, keepdims=True)], axis=1)  # (k, 4, 2)
    corners = np.array([[1, 0, 0], [0, 1, 0], [0, 0, 1], [1 / 3, 1 / 3, 1 / 3]], float)
    col = np.clip(np.floor(pts[..., 0] * size), 0, size - 1).astype(np.int64).ravel()
    row = np.clip(np.floor((1.0 - pts[..., 1]) * size), 0, size - 1).astype(np.int64).ravel()
    face = np.repeat(small, 4)
    which = np.tile(np.arange(4), len(small))
    free = np.flatnonzero(~covered[row, col])
    _, first = np.unique(row[free] * size + col[free], return_index=True)
    sel = free[first]
    return row[sel], col[sel], face[sel], corners[which[sel]]


def gutter_rings(mask: np.ndarray, rings: int) -> list[np.ndarray]:
    """Flat indices (increasing) of the ``rings`` rings of texels around ``mask`` (S, S), ring by ring.

    Ring ``k`` is what a 3 x 3 dilation of the mask grown by the rings before
    it adds (the texels at chessboard distance ``k``), as :func:`dilate` finds
    them; ``mask`` (uint8 or bool) is not changed.
    """
    import cv2

    m = np.ascontiguousarray(mask, dtype=np.uint8).copy()
    mf = m.ravel()
    k3 = np.ones((3, 3), np.uint8)
    out = []
    for _ in range(int(rings)):
        grown = cv2.dilate(m, k3)
        idx = np.flatnonzero(np.greater(grown, m, out=grown.view(bool)).ravel())
        if len(idx) == 0:
            break
        mf[idx] = 1
        out.append(idx)
    return out


_OFF = np.array([(-1, -1), (-1, 0), (-1, 1), (0, -1), (0, 1), (1, -1), (1, 0), (1, 1)])
_CHUNK = 1 << 18  # texels per block: a block's temporaries (a few MB) are reused from the heap, not page-faulted anew


def _gutter_colours(col: np.ndarray, slot: np.ndarray, ring: np.ndarray, S: int) -> np.ndarray:
    """``(k, 3)`` float32 colours of the ring texels ``ring`` (flat): the mean of their 8-neighbours that have a
    slot (``slot`` (S * S,) int32, row of ``col``, -1: none; ``col[-1]`` is zero), exactly as :func:`dilate`."""
    rr, cc = np.divmod(ring, S)
    nr = np.clip(rr[:, None] + _OFF[None, :, 0], 0, S - 1)
    nc = np.clip(cc[:, None] + _OFF[None, :, 1], 0, S - 1)
    s = slot[nr * S + nc]  # (k, 8)
    w = (s >= 0).astype(np.float32)
    return np.einsum("kn,knc->kc", w, col[s]) / np.maximum(w.sum(axis=1), 1.0)[:, None]


def bake(V: np.ndarray, F: np.ndarray, atlas: Atlas, labels: np.ndarray, cameras: list[Camera], images: list,
         gains: np.ndarray, corr: np.ndarray | None, *, gutter: int | None = None,
         weights: np.ndarray | None = None, view_corr: tuple | None = None) -> tuple[np.ndarray, dict]:
    """The texture image of ``atlas``.

    Works on the covered texels only (:func:`facelift.texture.raster.raster_uv_texels`):
    their colours are computed in blocks of :data:`_CHUNK` texels into one
    compact float32 array, the gutter's rings (:func:`gutter_rings`) are
    appended to it from their neighbours' rows, and the uint8 image is
    written once at the end.  The result equals the dense formulation
    (full-atlas float images, :func:`dilate`) texel for texel.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    atlas : Atlas
    labels : (m,) int
        View per face, -1: none.
    cameras : list of Camera
    images : list of (h, w, 3) uint8
    gains : (L, 3) float
        :func:`facelift.texture.colour.global_gains`.
    corr : (m, 3, 3) float or None
        :func:`facelift.texture.colour.seam_levelling`.
    gutter : int, optional
        Texels around the charts that copy their nearest chart texel (default 4).
    weights : (m, L) float, optional
        Blend the views of each face with these weights (:func:`blend_weights`); default its own view only.
    view_corr : (index (m, L) int, values (k, 3, 3) float), optional
        The correction of every blended view (:func:`facelift.texture.colour.blend_levelling`, which levelled
        them): each view of a blend takes its own; without it the blend takes the face's own ``corr``.

    Returns
    -------
    image : (S, S, 3) uint8
    info : dict
        ``texels`` covered, ``unseen_faces`` (filled by diffusion), ``sub_texel_faces`` (faces the raster
        gave no texel: :func:`small_face_texels`).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    labels = np.asarray(labels, dtype=np.int64)
    S = atlas.size
    images_f = as_float(images)
    fmap, tex, bary = raster_uv_texels(atlas.uv, S)
    flat = fmap.ravel()
    f_all = flat[tex]
    k = len(tex)
    has = np.zeros(len(F), bool)
    has[f_all] = True
    mask = np.zeros((S, S), np.uint8)
    mask.ravel()[tex] = 1
    # faces too small in the atlas to hold a texel centre get the texels under their corners and centroid
    # (else those stay empty, and an isolated sliver renders black)
    tr, tc, tf, tw = small_face_texels(atlas.uv, S, mask.view(bool), has)
    small = tr * S + tc
    mask.ravel()[small] = 1
    rings = gutter_rings(mask, 4 if gutter is None else int(gutter))
    del mask
    ns = len(small)
    total = k + ns + sum(len(r) for r in rings)
    col = np.zeros((total + 1, 3), np.float32)  # row -1 stays 0: the colour gathered for "no texel"
    unseen_faces = int((labels < 0).sum())
    vc = None
    if unseen_faces:
        vc, known = labelled_vertex_colours(V, F, labels, cameras, images_f, gains, corr)
        vc = diffuse_vertex_colours(F, vc, known)

    multi = None if weights is None else (weights > 0).sum(axis=1) > 1  # once, not per block

    def colours(faces, bc):
        bc = bc.astype(np.float64)
        out = np.empty((len(faces), 3))
        ok = labels[faces] >= 0
        if ok.all():
            return _face_colours(V, F, faces, bc, labels, cameras, images_f, gains, corr, weights, multi, view_corr)
        out[ok] = _face_colours(V, F, faces[ok], bc[ok], labels, cameras, images_f, gains, corr, weights, multi,
                                view_corr)
        out[~ok] = np.einsum("kj,kjc->kc", bc[~ok], vc[F[faces[~ok]]])  # unseen faces: diffused vertex colours
        return out

    for a in range(0, k, _CHUNK):
        e = min(a + _CHUNK, k)
        col[a:e] = colours(f_all[a:e].astype(np.int64), bary[a:e])
    if ns:
        col[k:k + ns] = colours(tf, tw)
    del bary
    # the gutter: each ring from the rows of the texels before it; fmap's buffer becomes the slot map
    slot = flat
    slot.fill(-1)
    slot[tex] = np.arange(k, dtype=np.int32)
    slot[small] = np.arange(k, k + ns, dtype=np.int32)
    base = k + ns
    for ring in rings:
        n = len(ring)
        for a in range(0, n, _CHUNK):
            col[base + a:base + min(a + _CHUNK, n)] = _gutter_colours(col, slot, ring[a:a + _CHUNK], S)
        slot[ring] = np.arange(base, base + n, dtype=np.int32)
        base += n
    del slot, flat, fmap
    c = col[:total]
    np.clip(c, 0.0, 1.0, out=c)
    c *= np.float32(255)
    c += np.float32(0.5)  # rounded
    img = np.zeros((S, S, 3), np.uint8)
    out = img.reshape(-1, 3)
    base = 0
    for idx in (tex, small, *rings):
        out[idx] = c[base:base + len(idx)]
        base += len(idx)
    return img, {"texels": int(k + ns), "unseen_faces": unseen_faces,
                 "sub_texel_faces": int((~has).sum())}
