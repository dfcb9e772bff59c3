"""A known skin texture and colour photographs of it: the ground truth of texturing.

The synthetic subject (:mod:`facelift.capture.synth`) wears a procedural skin
texture in the MakeHuman hm08 mesh's own UVs (``vt`` of ``base.obj``): a
skin tone from the race mix, low-frequency blotches, freckles and pore-scale
noise, MakeHuman's own lips and eyelid UV masks, eyebrows (the band of
:func:`facelift.capture.synth`'s brow mask, rasterised into the atlas), dark
eye and mouth cavities.  The eyeballs keep per-vertex colours (white sclera,
a coloured iris, a black pupil).  Photographs are rendered under one studio
light fixed in the world (Lambertian, so the radiance of a surface point is
the same in every view, as texture mapping assumes) and then each camera
applies its own exposure and white balance (a gain per channel), so that
texturing has a global colour adjustment to make (Waechter, Moehrle and
Goesele 2014, "Let there be color!", section 4.3).
"""

from __future__ import annotations

import functools

import numpy as np
from scipy.ndimage import gaussian_filter, map_coordinates

from facelift.capture import makehuman as mh
from facelift.geometry.cameras import Camera, canvas_maps, pinhole_canvas, remap_to_distorted
from facelift.geometry.mesh import vertex_normals
from facelift.texture.raster import raster_camera, raster_uv

__all__ = ["body_corner_uv", "template_corner_uv", "template_pocket_vertices", "skin_texture", "sample_texture", "photometric_gains",
           "shade", "textured_photo", "studio_light"]


@functools.lru_cache(maxsize=1)
def body_corner_uv() -> np.ndarray:
    """``(26756, 3, 2)`` MakeHuman UVs at the corners of :func:`facelift.capture.makehuman.body_triangles`."""
    base = mh.load_base()
    q = base.groups["body"]
    uv = base.uv[q]  # (13378, 4, 2)
    out = np.empty((2 * len(q), 3, 2))
    out[0::2] = uv[:, [0, 1, 2]]
    out[1::2] = uv[:, [0, 2, 3]]
    out.setflags(write=False)
    return out


def template_corner_uv(template) -> np.ndarray:
    """``(m_t, 3, 2)`` MakeHuman UVs at the corners of a template's faces, NaN where unknown.

    A template face is matched to the MakeHuman body triangle with the same
    three source vertices (``template.source_vertex``), in any corner order;
    each corner takes that triangle's UV of its vertex.  Template faces that
    are no body triangle (caps, added faces) get NaN.
    """
    Ft = np.asarray(template.mesh.F, dtype=np.int64)
    out = np.full((len(Ft), 3, 2), np.nan)
    if template.source_vertex is None:
        return out
    src = np.asarray(template.source_vertex, dtype=np.int64)[Ft]
    Fb = mh.body_triangles()
    uvb = body_corner_uv()
    n = np.int64(mh.N_VERTICES)

    def key(T):
        s = np.sort(T, axis=1)
        return (s[:, 0] * n + s[:, 1]) * n + s[:, 2]

    kb = key(Fb)
    order = np.argsort(kb)
    kt = key(src)
    pos = np.clip(np.searchsorted(kb[order], kt), 0, len(kb) - 1)
    hit = kb[order][pos] == kt
    tri = order[pos[hit]]
    # corner j of the template face is the corner of the body triangle with the same vertex
    for j in range(3):
        match = Fb[tri] == src[hit, j][:, None]  # (h, 3), one True per row
        out[np.flatnonzero(hit), j] = uvb[tri, np.argmax(match, axis=1)]
    return out


def template_pocket_vertices(template) -> np.ndarray:
    """``(n_t,) bool``: template vertices on MakeHuman's eye and mouth cavities (the pockets behind lids and lips).

    The person's eyeballs fill the eye pockets in the photographs, and the
    result has none; photo-consistency is measured on the face without them.
    """
    out = np.zeros(len(template.mesh.V), bool)
    if template.source_vertex is None:
        return out
    labels = mh.quad_part_labels()
    quads = mh.load_base().quads
    cav = np.zeros(mh.N_VERTICES, bool)
    cav[np.unique(quads[np.isin(labels, mh.HEAD_CAVITY_LABELS)])] = True
    return cav[np.asarray(template.source_vertex, dtype=np.int64)]


def _noise(rng, shape, sigma: float) -> np.ndarray:
    """Zero-mean, unit-std Gaussian-filtered white noise (float32)."""
    a = gaussian_filter(rng.standard_normal(shape, dtype=np.float32), sigma, mode="wrap", truncate=3.0)
    return a / max(float(a.std()), 1e-12)


def _per_vertex_in_atlas(values: np.ndarray, size: int) -> np.ndarray:
    """A per-body-vertex field ``(13380, k)`` interpolated over the UV atlas, ``(size, size, k)`` float32.

    Only the triangles where the field is non-zero are drawn (the rest is 0).
    """
    Fb = mh.body_triangles()
    faces = np.flatnonzero(np.abs(values[Fb]).sum(axis=(1, 2)) > 0)
    out = np.zeros((size, size, values.shape[1]), np.float32)
    if len(faces) == 0:
        return out
    r = raster_uv(body_corner_uv()[faces], size)
    rr, cc = np.nonzero(r.face >= 0)
    f = faces[r.face[rr, cc]]
    out[rr, cc] = np.einsum("kj,kjd->kd", r.bary[rr, cc].astype(np.float64), values[Fb[f]])
    return out


def _uv_image(name: str, size: int) -> np.ndarray:
    """MakeHuman's ``textures/mpfb_{name}.jpg`` (grey, [0, 1]) resampled to ``(size, size)``, float32."""
    from PIL import Image

    img = Image.open(mh.data_dir() / "mpfb2" / "textures" / f"mpfb_{name}.jpg").convert("L")
    return np.asarray(img.resize((size, size), Image.BILINEAR), dtype=np.float32) / 255.0


def skin_texture(skin: np.ndarray, *, brow: np.ndarray, brow_color: np.ndarray, seed: int, cavities,
                 size: int = 2048) -> np.ndarray:
    """The subject's albedo in MakeHuman UV space, ``(size, size, 3)`` float32 in [0, 1] (row 0 is ``v = 1``).

    Parameters
    ----------
    skin : (3,) float
        Base skin colour.
    brow : (13380,) float in [0, 1]
        Eyebrow weight per body vertex.
    brow_color : (3,) float
    seed : int
        Noise stream (blotches, freckles, pores, brow hairs).
    cavities : ((e,) int, (k,) int)
        Body vertices of the eye cavities and of the mouth cavity.

    Notes
    -----
    ``albedo = skin * (1 + 0.08 n_low) * (1 + 0.06 n_pore) * (1 - 0.3 freckles)``
    (``n_low`` white noise blurred over ``size / 256`` texels, ``n_pore``
    over 0.8 texel, freckles the peaks of a 1.5-texel noise), then lips
    ``skin * (0.72, 0.45, 0.45)`` by MakeHuman's lips mask, eyelids darkened
    by 25 % by its eyelid mask, brows (``brow`` times a streaky hair noise)
    towards ``brow_color``, and the eye (0.08) and mouth (0.30, 0.10, 0.10) cavities.
    """
    from scipy.ndimage import zoom

    rng = np.random.default_rng([int(seed), 5])
    S = int(size)
    low = zoom(_noise(rng, (256, 256), 1.0), S / 256.0, order=1, grid_mode=True, mode="grid-wrap")
    pore = _noise(rng, (S, S), 0.8)
    fr = np.clip(_noise(rng, (S, S), 1.5) - 2.6, 0, 0.4) / 0.4
    skin = np.asarray(skin, np.float32)
    g = (1 + 0.08 * low) * (1 + 0.06 * pore) * (1 - 0.3 * fr)
    lips = _uv_image("lips", S)
    lids = _uv_image("eyelids", S)
    lip_col = skin * np.array([0.72, 0.45, 0.45], np.float32)
    col = (skin[None, None, :] * (1 - lips)[..., None] + lips[..., None] * lip_col) * g[..., None]
    col *= (1 - 0.25 * lids)[..., None]
    eye_v, mouth_v = cavities
    fields = np.zeros((mh.BODY_VERTICES, 3))
    fields[:, 0] = brow
    fields[eye_v, 1] = 1.0
    fields[mouth_v, 2] = 1.0
    f = _per_vertex_in_atlas(fields, S)
    hair = np.clip(0.7 + 0.6 * _noise(rng, (S, S), (0.5, 2.5)) / 3.0, 0.3, 1.0)
    b = np.clip(0.85 * 1.2 * f[..., 0] * hair, 0, 0.95)[..., None]
    col = col * (1 - b) + b * np.asarray(brow_color, np.float32)
    col = col * (1 - f[..., 1:2]) + f[..., 1:2] * 0.08
    col = col * (1 - f[..., 2:3]) + f[..., 2:3] * np.array([0.30, 0.10, 0.10], np.float32)
    return np.clip(col, 0.0, 1.0)


def sample_texture(texture: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """Bilinear samples ``(k, c)`` of a ``(S, S, c)`` texture at ``uv`` (k, 2) (``v`` up, clamped at the border)."""
    S_h, S_w = texture.shape[:2]
    rows = (1.0 - uv[:, 1]) * S_h - 0.5
    cols = uv[:, 0] * S_w - 0.5
    return np.stack([map_coordinates(texture[..., c], [rows, cols], order=1, mode="nearest")
                     for c in range(texture.shape[2])], axis=1)


def studio_light(front: np.ndarray, left: np.ndarray, up: np.ndarray) -> np.ndarray:
    """The one studio key light, towards the light (unit): in front of the subject, above, a little to its left."""
    d = 0.8 * np.asarray(front) + 0.55 * np.asarray(up) + 0.25 * np.asarray(left)
    return d / np.linalg.norm(d)


def shade(normals: np.ndarray, light: np.ndarray, *, ambient: float) -> np.ndarray:
    """Lambertian shading ``ambient + (1 - ambient) max(n . l, 0)`` per row, ``(k,)``."""
    return ambient + (1.0 - ambient) * np.clip(normals @ light, 0.0, None)


def photometric_gains(names, seed: int) -> dict:
    """Per-camera ``(3,)`` gains: exposure ``U(0.85, 1.15)`` times white balance ``U(0.94, 1.06)`` per channel."""
    rng = np.random.default_rng([int(seed), 6])
    out = {}
    for n in names:
        e = rng.uniform(0.85, 1.15)
        out[n] = np.round(e * rng.uniform(0.94, 1.06, 3), 4)
    return out


def textured_photo(V: np.ndarray, F: np.ndarray, corner_uv: np.ndarray, texture: np.ndarray,
                   vertex_colors: np.ndarray, camera: Camera, *, light: np.ndarray, ambient: float = 0.4,
                   gain=(1.0, 1.0, 1.0), background=(0.82, 0.83, 0.85)) -> tuple[np.ndarray, np.ndarray]:
    """A colour photograph of a partly textured mesh, and its depth.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    corner_uv : (m, 3, 2) float
        Texture coordinates of each face corner; NaN rows take ``vertex_colors``.
    texture : (S, S, 3) float
    vertex_colors : (n, 3) float
    camera : Camera
    light : (3,) float
        World direction towards the light (unit); the shading does not depend on the view.
    gain : (3,) float
        The camera's exposure times white balance, applied before 8-bit quantisation.

    Returns
    -------
    rgb : (h, w, 3) uint8
    depth : (h, w) float32 (camera ``z``, ``inf`` where empty)

    A camera with lens distortion photographs through it: the ideal pinhole
    image is rendered on a canvas holding the whole distorted field of view
    and resampled at each photograph pixel's undistorted position (bilinear;
    depth nearest; :mod:`facelift.geometry.cameras`, the package's one lens model).
    """
    if camera.has_distortion:
        pc, _off = pinhole_canvas(camera)
        rgb, depth = textured_photo(V, F, corner_uv, texture, vertex_colors, pc, light=light, ambient=ambient,
                                    gain=gain, background=background)
        maps = canvas_maps(camera, pc)
        return (remap_to_distorted(rgb, maps, border_value=0),
                remap_to_distorted(depth, maps, nearest=True, border_value=np.inf))
    r = raster_camera(V, F, camera)
    rr, cc = np.nonzero(r.face >= 0)
    f = r.face[rr, cc]
    w = r.bary[rr, cc].astype(np.float64)
    N = vertex_normals(V, F)
    n = np.einsum("kj,kjd->kd", w, N[F[f]])
    n /= np.maximum(np.linalg.norm(n, axis=1, keepdims=True), 1e-12)
    X = np.einsum("kj,kjd->kd", w, V[F[f]])
    view = camera.center - X
    n[(n * view).sum(1) < 0] *= -1  # two-sided, as the grey renders
    uv = np.einsum("kj,kjd->kd", w, corner_uv[f])
    alb = np.empty((len(f), 3))
    tex = np.isfinite(uv[:, 0])
    alb[tex] = sample_texture(texture, uv[tex])
    alb[~tex] = np.einsum("kj,kjd->kd", w[~tex], vertex_colors[F[f[~tex]]])
    img = np.empty((camera.height, camera.width, 3))
    img[:] = np.asarray(background, dtype=np.float64)
    img[rr, cc] = alb * shade(n, light, ambient=ambient)[:, None]
    img = img * np.asarray(gain, dtype=np.float64)
    return np.round(np.clip(img, 0, 1) * 255).astype(np.uint8), r.depth


#: :func:`uneven_backdrop`'s kinds (``facelift synth --backdrop``); ``flat`` leaves the photograph as rendered
BACKDROP_KINDS = ("flat", "gradient", "vignette", "shadow", "uneven")


def uneven_backdrop(rgb: np.ndarray, depth: np.ndarray, kind: str = "uneven", *, gradient: float = 0.10,
                    vignette: float = 0.30, shadow: float = 0.25) -> np.ndarray:
    """``(h, w, 3)`` uint8: a photograph ``rgb`` with a real studio's uneven backdrop (``facelift synth --backdrop``).

    A studio's backdrop is never one flat colour.  ``gradient``: the light falls off down and across the backdrop
    (the backdrop's pixels, ``depth`` infinite, times ``1 + gradient (0.4 u - v)``, ``u, v`` in ``[-1, 1]``
    across and down); ``vignette``: the lens darkens the corners (every pixel times ``1 - vignette r^2``, ``r``
    1 at the corners); ``shadow``: the person's soft shadow on the backdrop (their silhouette moved 6 % of the
    width sideways and 3 % down, blurred by 2.5 % of the width, darkening the backdrop's pixels by up to
    ``shadow``); ``uneven``: all three.  Deterministic (no noise); the person's pixels change only by the vignetting.
    """
    import cv2

    if kind not in BACKDROP_KINDS:
        raise ValueError(f"backdrop must be one of {', '.join(BACKDROP_KINDS)}, got {kind!r}")
    if kind == "flat":
        return rgb
    h, w = rgb.shape[:2]
    img = rgb.astype(np.float64)
    u = np.linspace(-1.0, 1.0, w)[None, :]
    v = np.linspace(-1.0, 1.0, h)[:, None]
    back = ~np.isfinite(np.asarray(depth, dtype=np.float64))
    gain = np.ones((h, w))
    if kind in ("gradient", "uneven"):
        gain = gain * np.where(back, 1.0 + gradient * (0.4 * u - v), 1.0)
    if kind in ("shadow", "uneven"):
        person = (~back).astype(np.float32)
        M = np.float32([[1, 0, 0.06 * w], [0, 1, 0.03 * h]])
        cast = cv2.warpAffine(person, M, (w, h), borderValue=0.0)
        cast = cv2.GaussianBlur(cast, (0, 0), 0.025 * w)
        gain = gain * np.where(back, 1.0 - shadow * cast, 1.0)
    if kind in ("vignette", "uneven"):
        gain = gain * (1.0 - vignette * (u ** 2 + v ** 2) / 2.0)
    return np.round(np.clip(img * gain[..., None], 0, 255)).astype(np.uint8)
