"""The UV atlas of a result: the template's own UVs on the face, view-projected charts elsewhere.

* **Face**: faces whose three vertices come from one template face
  (:attr:`facelift.surgery.pipeline.Result.template_vertex`) keep that
  face's template UVs (for the MakeHuman template, hm08's ``vt``), so a
  texture painted for the template lines up, up to the one affine map
  (scale and offset) per UV island of the template that puts it into the
  atlas (:attr:`Atlas.template_uv_transforms`; hm08's face, ears, eye and
  mouth pockets are islands of their own).
* **Rest of the body**: each connected patch of faces that took their colour
  from the same view is one chart, its UVs the patch's projection into that
  view (Waechter, Moehrle and Goesele 2014, section 4.1: "texture patches"),
  so a texel maps to a pixel without distortion; faces no camera sees are
  charted by a planar projection along their patch's mean normal.
  ``xatlas`` (MIT) does general chart layout, but took 78 s on a 71k-triangle
  hull on this machine (10 s is the budget of the whole texturing): it is
  the option ``charts="xatlas"`` (one chart holding its packed layout).
* **Packing**: every chart's bounding box, scaled by one factor so that all
  fit, goes into a square atlas by shelf packing (tallest first), with a
  gutter of ``padding`` texels.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from scipy.sparse import coo_matrix
from scipy.sparse.csgraph import connected_components

from facelift.errors import InputError
from facelift.geometry.cameras import Camera
from facelift.geometry.mesh import face_normals
from facelift.texture.raster import pixels

__all__ = ["Atlas", "face_template_uv", "build_atlas", "shelf_pack", "per_vertex_uv"]


@dataclass(frozen=True, eq=False)
class Atlas:
    """UVs of a mesh in one square texture.

    Attributes
    ----------
    uv : (m, 3, 2) float
        Texture coordinates of every face corner, ``u`` right, ``v`` up, in [0, 1].
    size : int
        Texture side in texels.
    chart : (m,) int
        Chart of each face (0 is the template chart when there is one).
    template_face : (m,) bool
        Faces that carry template UVs.
    template_uv_transforms : dict
        Template chart (one per UV island of the template's faces) -> ``(2, 3)``
        ``T`` with ``uv_atlas = T[:, :2] @ uv_template + T[:, 2]`` on its faces
        (one scale for all islands; each keeps its shape).
    texels_per_pixel : float
        Atlas texels per photograph pixel (linear; 1 keeps the photographs' resolution).
    """

    uv: np.ndarray
    size: int
    chart: np.ndarray
    template_face: np.ndarray
    template_uv_transforms: dict
    texels_per_pixel: float

    @property
    def n_charts(self) -> int:
        return int(self.chart.max()) + 1 if len(self.chart) else 0


def face_template_uv(F: np.ndarray, template_vertex: np.ndarray, template_F: np.ndarray,
                     template_uv: np.ndarray) -> np.ndarray:
    """``(m, 3, 2)`` template UVs at the corners of the result faces that are template faces, NaN elsewhere.

    Parameters
    ----------
    F : (m, 3) int
        Result faces.
    template_vertex : (n,) int
        Template vertex of each result vertex, -1 for the others.
    template_F : (m_t, 3) int
    template_uv : (m_t, 3, 2) float
        UVs of the template's face corners (NaN where it has none).
    """
    F = np.asarray(F, dtype=np.int64)
    tv = np.asarray(template_vertex, dtype=np.int64)
    if len(tv) <= int(F.max(initial=-1)):
        raise InputError(f"texture: template_vertex has {len(tv)} entries, the mesh uses vertex {int(F.max())}")
    Ft = np.asarray(template_F, dtype=np.int64)
    out = np.full((len(F), 3, 2), np.nan)
    T = tv[F]
    cand = (T >= 0).all(axis=1)
    n = np.int64(max(int(Ft.max(initial=0)), int(tv.max(initial=0))) + 1)

    def key(X):
        s = np.sort(X, axis=1)
        return (s[:, 0] * n + s[:, 1]) * n + s[:, 2]

    kt = key(Ft)
    order = np.argsort(kt)
    kr = key(T[cand])
    pos = np.clip(np.searchsorted(kt[order], kr), 0, max(len(kt) - 1, 0))
    hit = kt[order][pos] == kr
    rows = np.flatnonzero(cand)[hit]
    tf = order[pos[hit]]
    for j in range(3):
        corner = np.argmax(Ft[tf] == T[rows, j][:, None], axis=1)
        out[rows, j] = template_uv[tf, corner]
    out[~np.isfinite(out).all(axis=(1, 2))] = np.nan
    return out


def per_vertex_uv(F: np.ndarray, uv: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Corner UVs as per-vertex UVs, splitting vertices along UV seams (for glTF and other per-vertex formats).

    Parameters
    ----------
    F : (m, 3) int
    uv : (m, 3, 2) float

    Returns
    -------
    vertex : (k,) int
        Original vertex of each new vertex (``V[vertex]`` are the new positions; vertices
        without a seam keep one copy).
    F_new : (m, 3) int
        Faces on the new vertices, same order and orientation.
    uv_new : (k, 2) float
    """
    F = np.asarray(F, dtype=np.int64)
    q = np.round(np.asarray(uv, dtype=np.float64).reshape(-1, 2) * 2 ** 24).astype(np.int64)
    key = np.column_stack([F.ravel(), q])
    uniq, first, inv = np.unique(key, axis=0, return_index=True, return_inverse=True)
    return uniq[:, 0].copy(), inv.ravel().reshape(-1, 3), np.asarray(uv, dtype=np.float64).reshape(-1, 2)[first]


def shelf_pack(sizes: np.ndarray, width: int) -> tuple[np.ndarray, int]:
    """Shelf packing of rectangles ``sizes`` (k, 2) = (w, h) integers into a strip ``width`` wide.

    Tallest first; each shelf is as tall as its first rectangle.  Returns
    the ``(k, 2)`` top-left corners (x, y) and the height used.
    """
    sizes = np.asarray(sizes, dtype=np.int64)
    order = np.lexsort((-sizes[:, 0], -sizes[:, 1]))
    pos = np.zeros_like(sizes)
    x = y = shelf = 0
    for i in order:  # one step per chart (hundreds), not per face
        w, h = int(sizes[i, 0]), int(sizes[i, 1])
        if x + w > width and x > 0:
            y += shelf
            x = shelf = 0
        pos[i] = (x, y)
        x += w
        shelf = max(shelf, h)
    return pos, y + shelf


def _components(F: np.ndarray, faces: np.ndarray, key: np.ndarray, pairs: np.ndarray) -> np.ndarray:
    """``(len(faces),)`` patch id: faces connected through edges with the same ``key``."""
    m = len(F)
    sel = np.zeros(m, bool)
    sel[faces] = True
    local = np.full(m, -1, np.int64)
    local[faces] = np.arange(len(faces))
    p = pairs[sel[pairs[:, 0]] & sel[pairs[:, 1]]]
    p = p[key[p[:, 0]] == key[p[:, 1]]]
    G = coo_matrix((np.ones(len(p)), (local[p[:, 0]], local[p[:, 1]])), shape=(len(faces), len(faces)))
    return connected_components(G, directed=False)[1]


def _planar_coords(V: np.ndarray, F: np.ndarray, faces: np.ndarray, comp: np.ndarray, density: float) -> np.ndarray:
    """``(len(faces), 3, 2)`` texel coordinates of a planar projection per component along its mean normal.

    A component whose normals cancel (a closed piece: the summed area vectors of a closed surface are zero)
    is projected along its largest face's normal instead (the z axis if every face is degenerate), not along
    a zero vector (which gave NaN UVs and an IndexError in the bake).
    """
    N = face_normals(V, F[faces], unit=False)
    out = np.zeros((len(faces), 3, 2))
    P = V[F[faces]]
    ncomp = int(comp.max()) + 1 if len(comp) else 0
    Nsum = np.zeros((ncomp, 3))
    np.add.at(Nsum, comp, N)
    Nabs = np.zeros(ncomp)
    np.add.at(Nabs, comp, np.linalg.norm(N, axis=1))
    area = np.linalg.norm(N, axis=1)
    for c in range(ncomp):  # per chart
        if np.linalg.norm(Nsum[c]) > 1e-6 * Nabs[c] and Nabs[c] > 0:
            n = Nsum[c] / np.linalg.norm(Nsum[c])
        else:
            i = np.flatnonzero(comp == c)
            big = i[np.argmax(area[i])]
            n = N[big] / area[big] if area[big] > 0 else np.array([0.0, 0.0, 1.0])
        a = np.cross(n, [1.0, 0.0, 0.0] if abs(n[0]) < 0.9 else [0.0, 1.0, 0.0])
        a /= np.linalg.norm(a)
        b = np.cross(n, a)
        i = comp == c
        out[i, :, 0] = P[i] @ a * density
        out[i, :, 1] = P[i] @ b * density
    return out


def build_atlas(V: np.ndarray, F: np.ndarray, labels: np.ndarray, cameras: list[Camera], pairs: np.ndarray, *,
                template_uv: np.ndarray | None = None, size: int = 4096, padding: int = 3,
                face_boost: float = 1.0, charts: str = "views") -> Atlas:
    """The atlas of the module docstring.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    labels : (m,) int
        View of each face (-1: none), :func:`facelift.texture.labels.alpha_expansion`.
    cameras : list of Camera
    pairs : (p, 2) int
        Adjacent faces (:func:`facelift.texture.labels.face_adjacency`).
    template_uv : (m, 3, 2) float, optional
        :func:`face_template_uv` (NaN rows: not template faces).
    size : int
        Largest atlas side in texels: the atlas is the smallest power of two
        (at least 256, at most ``size``) that holds every chart at the
        photographs' own resolution (one texel per pixel), else ``size`` with
        the charts scaled down to fit.
    padding : int
        Gutter around every chart, texels.
    face_boost : float
        Texel density of the template chart relative to its photographs' pixel density.
    charts : {"views", "xatlas"}
        The charts of the faces without template UVs: view patches (default),
        or one chart laid out by ``xatlas`` (its charts packed by it; slow on
        large meshes: 78 s for 71k triangles on this machine).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    m = len(F)
    if size < 16:
        raise InputError(f"texture: atlas size must be >= 16 texels, got {size}")
    tuv = np.full((m, 3, 2), np.nan) if template_uv is None else np.asarray(template_uv, dtype=np.float64)
    is_t = np.isfinite(tuv).all(axis=(1, 2))
    local = np.zeros((m, 3, 2))  # chart-local texel coordinates (x right, y down) before scaling
    chart = np.full(m, -1, np.int64)
    boxes = []
    # 1. the template charts: one per UV island of the template faces, all at one scale
    k = None
    if is_t.any():
        tf = np.flatnonzero(is_t)
        t = tuv[tf]
        # texels per UV unit: the photographs' pixels per UV unit on these faces
        cam_px = _labelled_areapixels(V, F, labels, cameras, tf)
        uv_area = 0.5 * np.abs(_cross2(t[:, 1] - t[:, 0], t[:, 2] - t[:, 0])).sum()
        k = face_boost * np.sqrt(max(cam_px, 1.0) / max(uv_area, 1e-12))
        island = _uv_islands(t)
        local[tf, :, 0] = t[..., 0] * k
        local[tf, :, 1] = -t[..., 1] * k
        chart[tf] = island
        _boxes_of(local, tf, island, boxes, 0)
    if charts not in ("views", "xatlas"):
        raise InputError(f"texture: charts must be 'views' or 'xatlas', got {charts!r}")
    nxt = len(boxes)
    if charts == "xatlas":
        rest = np.flatnonzero(~is_t)
        if len(rest):
            local[rest] = _xatlas_coords(V, F[rest])
            dens = np.sqrt(max(_labelled_areapixels(V, F, labels, cameras, rest), 1.0)
                           / max(_area2(local[rest]).sum(), 1e-12))
            local[rest] *= dens
            chart[rest] = nxt
            nxt = _boxes_of(local, rest, np.full(len(rest), nxt), boxes, nxt)
        rest = np.zeros(0, np.int64)
    # 2. view patches
    rest = np.flatnonzero(~is_t & (labels >= 0)) if charts == "views" else rest
    if len(rest):
        comp = _components(F, rest, labels, pairs)
        for j, cam in enumerate(cameras):
            s = labels[rest] == j
            if s.any():
                local[rest[s]] = pixels(cam, V[F[rest[s]]].reshape(-1, 3)).reshape(-1, 3, 2)
        ids = comp + nxt
        chart[rest] = ids
        nxt = _boxes_of(local, rest, ids, boxes, nxt)
    # 3. faces nobody sees: planar charts at the patches' median density
    unseen = np.flatnonzero(~is_t & (labels < 0)) if charts == "views" else np.zeros(0, np.int64)
    if len(unseen):
        comp = _components(F, unseen, np.zeros(m, np.int64), pairs)
        density = _median_density(V, F, rest, local) if len(rest) else size / max(np.ptp(V, axis=0).max(), 1e-9)
        local[unseen] = _planar_coords(V, F, unseen, comp, 0.5 * density)
        ids = comp + nxt
        chart[unseen] = ids
        nxt = _boxes_of(local, unseen, ids, boxes, nxt)
    boxes = np.array(boxes, dtype=np.float64).reshape(-1, 4)
    side = 256
    while side < size:
        try:
            _, sc, _ = _pack(local, chart, boxes, side, padding)
        except InputError:
            sc = 0.0
        if sc >= 0.999:
            break
        side *= 2
    size = min(side, int(size))
    uv, scale, off = _pack(local, chart, boxes, size, padding)
    transforms = {}
    if k is not None:  # X = (u k - x0) s + ox + 1/2, u_atlas = X / S; v_atlas = 1 - Y / S, Y = (-v k - y0) s + oy + 1/2
        ks = k * scale / size
        for c in range(int(chart[is_t].max()) + 1):
            transforms[c] = np.array([[ks, 0.0, (off[c, 0] + 0.5 - boxes[c, 0] * scale) / size],
                                      [0.0, ks, 1.0 - (off[c, 1] + 0.5 - boxes[c, 1] * scale) / size]])
    return Atlas(uv=uv, size=int(size), chart=chart, template_face=is_t, template_uv_transforms=transforms,
                 texels_per_pixel=float(scale / face_boost if k is not None else scale))


def _xatlas_coords(V: np.ndarray, F: np.ndarray) -> np.ndarray:
    """``(k, 3, 2)`` corner UVs in [0, 1] of the faces ``F`` laid out and packed by xatlas (v down)."""
    import xatlas

    used, inv = np.unique(F.ravel(), return_inverse=True)
    vmap, idx, uv = xatlas.parametrize(V[used].astype(np.float32), inv.reshape(-1, 3).astype(np.uint32))
    out = np.asarray(uv, np.float64)[np.asarray(idx, np.int64)]
    out[..., 1] = 1.0 - out[..., 1]
    return out


def _area2(L: np.ndarray) -> np.ndarray:
    """``(k,)`` areas of 2D triangles ``L`` (k, 3, 2)."""
    return 0.5 * np.abs(_cross2(L[:, 1] - L[:, 0], L[:, 2] - L[:, 0]))


def _cross2(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    """z of the cross product of 2D vectors (k, 2)."""
    return a[:, 0] * b[:, 1] - a[:, 1] * b[:, 0]


def _uv_islands(t: np.ndarray) -> np.ndarray:
    """``(k,)`` UV island of each face with corner UVs ``t`` (k, 3, 2): faces sharing a UV vertex are connected."""
    k = len(t)
    q = np.round(t.reshape(-1, 2) * 1e6).astype(np.int64)
    _, uvid = np.unique(q, axis=0, return_inverse=True)
    uvid = uvid.ravel()
    nuv = int(uvid.max()) + 1
    face = np.repeat(np.arange(k), 3)
    G = coo_matrix((np.ones(3 * k), (face, k + uvid)), shape=(k + nuv, k + nuv))
    lab = connected_components(G, directed=False)[1][:k]
    _, lab = np.unique(lab, return_inverse=True)
    return lab.ravel()


def _labelled_areapixels(V, F, labels, cameras, faces) -> float:
    """Total projected area (pixels) of ``faces`` in their own views (in the best-covering view if unlabelled)."""
    tot = 0.0
    for j, cam in enumerate(cameras):
        s = faces[labels[faces] == j]
        if len(s):
            P = pixels(cam, V[F[s]].reshape(-1, 3)).reshape(-1, 3, 2)
            tot += 0.5 * np.abs(_cross2(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0])).sum()
    return tot


def _median_density(V, F, faces, local) -> float:
    """Median texels per metre of the charted ``faces`` (from their areas in 3D and in the chart)."""
    P = V[F[faces]]
    a3 = 0.5 * np.linalg.norm(np.cross(P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]), axis=1)
    L = local[faces]
    a2 = 0.5 * np.abs(_cross2(L[:, 1] - L[:, 0], L[:, 2] - L[:, 0]))
    ok = a3 > 0
    return float(np.sqrt(np.median(a2[ok] / a3[ok]))) if ok.any() else 1.0


def _boxes_of(local, faces, ids, boxes, nxt) -> int:
    """Append the bounding box ``(x0, y0, w, h)`` of each chart in ``ids`` (numbered from ``nxt``)."""
    n = int(ids.max()) - nxt + 1
    x = local[faces, :, 0]
    y = local[faces, :, 1]
    lo = np.full((n, 2), np.inf)
    hi = np.full((n, 2), -np.inf)
    c = ids - nxt
    np.minimum.at(lo[:, 0], c, x.min(axis=1))
    np.minimum.at(lo[:, 1], c, y.min(axis=1))
    np.maximum.at(hi[:, 0], c, x.max(axis=1))
    np.maximum.at(hi[:, 1], c, y.max(axis=1))
    for i in range(n):
        boxes.append((lo[i, 0], lo[i, 1], hi[i, 0] - lo[i, 0], hi[i, 1] - lo[i, 1]))
    return nxt + n


def _pack(local, chart, boxes, size, padding):
    """Scale every chart by one factor and shelf-pack the boxes into ``size``: ``uv (m, 3, 2)``, the scale, ``(k, 2)`` offsets."""
    area = float(((boxes[:, 2] + 2 * padding) * (boxes[:, 3] + 2 * padding)).sum())
    scale = min(1.0, 0.8 * size / np.sqrt(max(area, 1.0)))
    for _ in range(60):
        wh = np.ceil(boxes[:, 2:] * scale).astype(np.int64) + 1 + 2 * padding
        if (wh <= size).all():
            pos, h = shelf_pack(wh, size)
            if h <= size:
                break
        scale *= 0.95
    else:  # pragma: no cover - 60 shrinks always fit
        raise InputError(f"texture: the charts do not fit an atlas of {size} texels")
    off = pos + padding  # top-left of each chart's content, texels
    X = (local[..., 0] - boxes[chart, 0][:, None]) * scale + off[chart, 0][:, None] + 0.5
    Y = (local[..., 1] - boxes[chart, 1][:, None]) * scale + off[chart, 1][:, None] + 0.5
    uv = np.stack([X / size, 1.0 - Y / size], axis=-1)
    return uv, scale, off
