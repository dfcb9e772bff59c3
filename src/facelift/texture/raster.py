"""Which triangle, and where in it, each pixel sees: the one raster primitive of texturing.

Every texturing step needs, per pixel of a photograph or texel of the atlas,
the triangle whose surface it sees and the barycentric coordinates of the
point seen (a "visibility buffer", Burns and Hunt 2013).  This module draws
the triangles un-indexed (three vertices per triangle, each carrying one of
the barycentric corners ``(1, 0)``, ``(0, 1)``, ``(0, 0)``) into an integer
id attachment (``gl_PrimitiveID + 1``) and a float attachment with the
perspective-correct barycentrics and the camera depth, on the shared EGL
context of :class:`facelift.viz.render.Renderer` (moderngl, Mesa llvmpipe).
Colours, shading and sampling are then plain numpy on the CPU.

Cameras follow the OpenCV conventions of :mod:`facelift.geometry.cameras`
exactly as :mod:`facelift.viz.render` does (pixel ``(0, 0)`` is the centre of
the top-left pixel; the ``+ 1/2`` of the principal point and the vertical
flip folded into the projection).  A rasterizer draws straight edges, so a
camera with lens distortion is rasterized as its ideal pinhole on a canvas
large enough to hold the undistorted footprint of the whole photograph
(:func:`pinhole_canvas`); a photograph's pixel ``u_d`` is looked up in it at
``K (undistort(K^-1 u_d)) + offset`` (:func:`canvas_map`), and points are
looked up at their pinhole projection, while colours are sampled from the
photograph at the distorted projection (:func:`pixels`), as OpenCV's
``projectPoints`` does (Brown-Conrady, :mod:`facelift.geometry.cameras`).  The atlas is drawn with ``u`` to the right
and ``v`` up (OBJ convention): texel ``(row r, column c)`` of an ``S x S``
atlas has its centre at ``u = (c + 1/2) / S``, ``v = 1 - (r + 1/2) / S``.
"""

from __future__ import annotations

from dataclasses import dataclass

import numba as nb
import numpy as np

from facelift.geometry.cameras import Camera, canvas_maps, pinhole_canvas, remap_to_distorted

__all__ = ["Raster", "rasterize", "to_camera", "project", "pixels", "camera_clip", "uv_clip", "raster_camera", "raster_uv",
           "raster_uv_texels", "pinhole_canvas", "canvas_map", "to_distorted"]

_VERT = """
#version 330
in vec4 in_clip;
in vec3 in_aux;   // barycentric corner (2) and camera depth (1)
out vec3 v_aux;
void main() { v_aux = in_aux; gl_Position = in_clip; }
"""

_FRAG = """
#version 330
in vec3 v_aux;
layout(location = 0) out int f_id;
layout(location = 1) out vec4 f_aux;
void main() { f_id = gl_PrimitiveID + 1; f_aux = vec4(v_aux, 1.0); }
"""


@dataclass(frozen=True, eq=False)
class Raster:
    """A visibility buffer.

    Attributes
    ----------
    face : (h, w) int32
        Triangle seen at each pixel centre, -1 where none.
    bary : (h, w, 3) float32 or None
        Barycentric coordinates of the point seen (sum 1), 0 where none (None when not asked for).
    depth : (h, w) float32
        Camera ``z`` of that point (``inf`` where none; 0 in the atlas).
    """

    face: np.ndarray
    bary: np.ndarray
    depth: np.ndarray

    def points(self, V: np.ndarray, F: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """``(rows, cols, X)``: the covered pixels and the 3D points ``X`` (k, 3) they see."""
        r, c = np.nonzero(self.face >= 0)
        f = self.face[r, c]
        X = np.einsum("kj,kjd->kd", self.bary[r, c].astype(np.float64), np.asarray(V)[np.asarray(F)[f]])
        return r, c, X


class _Program:
    """The id/barycentric program and its framebuffers, compiled once per context."""

    _cache: dict = {}

    @classmethod
    def get(cls, ctx):
        key = id(ctx)
        if key not in cls._cache:
            cls._cache[key] = (ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG), {})
        return cls._cache[key]


def _context():
    from facelift.viz.render import Renderer

    return Renderer.get().ctx


def rasterize(clip: np.ndarray, F: np.ndarray, width: int, height: int, *, depth: np.ndarray | None = None,
              depth_test: bool = True, barycentric: bool = True) -> Raster:
    """Draw triangles given in clip space; which triangle each pixel centre sees, and where.

    Parameters
    ----------
    clip : (n, 4) float
        Clip-space vertex positions (``gl_Position``).
    F : (m, 3) int
    width, height : int
    depth : (n,) float, optional
        A per-vertex value interpolated into :attr:`Raster.depth` (camera ``z``).
    depth_test : bool
        Nearest triangle wins (cameras); ``False`` for the atlas (charts do not overlap).
    barycentric : bool
        ``False``: :attr:`Raster.bary` is None (visibility and depth only, less to read back).

    Returns
    -------
    Raster
        Read-back rows are window rows bottom-first; the projections of
        :func:`camera_clip` and :func:`uv_clip` flip ``y`` so that they are
        image rows top-first.
    """
    import moderngl

    clip = np.asarray(clip, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    W, H = int(width), int(height)
    m = len(F)
    if m == 0:
        return Raster(np.full((H, W), -1, np.int32), np.zeros((H, W, 3), np.float32),
                      np.full((H, W), np.inf, np.float32))
    if barycentric:  # un-indexed: each corner carries its barycentric corner
        data = np.empty((3 * m, 7), np.float32)
        data[:, :4] = clip[F.ravel()]
        data[:, 4:6] = np.tile(np.array([[1.0, 0.0], [0.0, 1.0], [0.0, 0.0]], np.float32), (m, 1))
        data[:, 6] = 0.0 if depth is None else np.asarray(depth, dtype=np.float64)[F.ravel()]
        index = None
    else:  # ids and depth only: the vertices once and an index buffer (same triangles in the same order, so the
        # same coverage, gl_PrimitiveID and interpolated depth; a third of the vertex data to build and shade)
        data = np.zeros((len(clip), 7), np.float32)
        data[:, :4] = clip
        if depth is not None:
            data[:, 6] = np.asarray(depth, dtype=np.float64)
        index = np.ascontiguousarray(F, dtype=np.int32)
    ctx = _context()
    prog, fbos = _Program.get(ctx)
    fbo = fbos.get((W, H))
    if fbo is None:
        if len(fbos) > 6:
            for old in fbos.values():
                old.release()
            fbos.clear()
        fbo = ctx.framebuffer(color_attachments=[ctx.renderbuffer((W, H), components=1, dtype="i4"),
                                                 ctx.renderbuffer((W, H), components=4, dtype="f4")],
                              depth_attachment=ctx.depth_renderbuffer((W, H)))
        fbos[(W, H)] = fbo
    vbo = ctx.buffer(data.tobytes())
    ibo = None if index is None else ctx.buffer(index.tobytes())
    vao = ctx.vertex_array(prog, [(vbo, "4f 3f", "in_clip", "in_aux")], index_buffer=ibo, index_element_size=4)
    try:
        fbo.use()
        ctx.viewport = (0, 0, W, H)
        fbo.clear(0.0, 0.0, 0.0, 0.0, depth=1.0)
        ctx.disable(moderngl.CULL_FACE | moderngl.BLEND)
        if depth_test:
            ctx.enable(moderngl.DEPTH_TEST)
            ctx.depth_func = "<"
        else:
            ctx.disable(moderngl.DEPTH_TEST)
        vao.render(moderngl.TRIANGLES)
        ctx.finish()
        ids = np.frombuffer(fbo.read(components=1, attachment=0, dtype="i4"), np.int32).reshape(H, W) - 1
        aux = np.frombuffer(fbo.read(components=4, attachment=1, dtype="f4"), np.float32).reshape(H, W, 4)
    finally:
        vao.release()
        vbo.release()
        if ibo is not None:
            ibo.release()
    hit = ids >= 0
    bary = None
    if barycentric:
        bary = np.empty((H, W, 3), np.float32)
        bary[..., :2] = aux[..., :2]
        bary[..., 2] = 1.0 - aux[..., 0] - aux[..., 1]
        bary[~hit] = 0.0
    zz = np.where(hit, aux[..., 2], np.float32(np.inf))
    return Raster(np.ascontiguousarray(ids), bary, zz)


def to_camera(camera: Camera, X: np.ndarray) -> np.ndarray:
    """``(n, 3)`` camera coordinates ``R X + t`` (as :meth:`Camera.to_camera`, by ``einsum``: a BLAS
    ``(n, 3) @ (3, 3)`` is 6 times slower when its threads compete for a loaded machine)."""
    return np.einsum("ij,nj->ni", camera.R, np.asarray(X, dtype=np.float64)) + camera.t


def project(camera: Camera, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(uv (n, 2), z (n,))``: pixels (with distortion and points beyond the lens's fold put outside the
    photograph, as :meth:`Camera.project`) and camera depths."""
    Xc = to_camera(camera, np.atleast_2d(X))
    with np.errstate(divide="ignore", invalid="ignore"):
        return camera._pixels(Xc), Xc[:, 2]


def pixels(camera: Camera, X: np.ndarray) -> np.ndarray:
    """``(n, 2)`` pixels of world points (:func:`project` without the depths)."""
    return project(camera, X)[0]


def camera_clip(V: np.ndarray, camera: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``(clip (n, 4), z (n,))``: OpenCV camera projection to clip space (as :mod:`facelift.viz.render`).

    ``x_clip = (2 fx / W) x + (2 s / W) y + (2 (cx + 1/2) / W - 1) z``, the same
    for ``y`` with ``fy, cy, H``; ``w_clip = z``; near and far planes from the
    vertices' depths.
    """
    Xc = to_camera(camera, V)
    z = Xc[:, 2]
    W, H = int(camera.width), int(camera.height)
    K = camera.K
    zpos = z[z > 0]
    zmax = float(z.max()) if len(z) else 1.0
    near = max(float(zpos.min()) * 0.5, zmax * 1e-4) if len(zpos) else 1e-3
    far = max(zmax, near) * 1.5 + 1e-9
    A = (far + near) / (far - near)
    B = -2.0 * far * near / (far - near)
    clip = np.empty((len(V), 4))
    clip[:, 0] = (2 * K[0, 0] / W) * Xc[:, 0] + (2 * K[0, 1] / W) * Xc[:, 1] + (2 * (K[0, 2] + 0.5) / W - 1.0) * z
    clip[:, 1] = (2 * K[1, 1] / H) * Xc[:, 1] + (2 * (K[1, 2] + 0.5) / H - 1.0) * z
    clip[:, 2] = A * z + B
    clip[:, 3] = z
    return clip, z


def uv_clip(uv: np.ndarray) -> np.ndarray:
    """``(k, 4)`` clip positions of atlas coordinates ``uv`` (k, 2) in [0, 1]: ``v = 1`` on image row 0."""
    uv = np.asarray(uv, dtype=np.float64)
    out = np.zeros((len(uv), 4))
    out[:, 0] = 2.0 * uv[:, 0] - 1.0
    out[:, 1] = 1.0 - 2.0 * uv[:, 1]
    out[:, 3] = 1.0
    return out


def _canvas_of(camera: Camera, offset: np.ndarray) -> Camera:
    """The pinhole canvas of :func:`pinhole_canvas` from ``camera`` and its ``offset`` (its size does not matter to
    the maps)."""
    K = np.array(camera.K, dtype=np.float64)
    K[0, 2] += float(offset[0])
    K[1, 2] += float(offset[1])
    return Camera(camera.name, K, camera.R, camera.t, camera.width, camera.height)


def canvas_map(camera: Camera, offset: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(map_x, map_y)`` (h, w) float32: where each pixel of ``camera``'s photograph is on its pinhole canvas
    (:func:`facelift.geometry.cameras.canvas_maps`, the canvas's principal point shifted by ``offset``).

    For ``cv2.remap(canvas_image, map_x, map_y, ...)``: the canvas rendering as the distorted camera sees it.
    """
    return canvas_maps(camera, _canvas_of(camera, offset))


def to_distorted(canvas_image: np.ndarray, camera: Camera, offset: np.ndarray, *, nearest: bool = False,
                 border_value=0) -> np.ndarray:
    """A rendering on ``camera``'s pinhole canvas (:func:`pinhole_canvas`) resampled to its distorted photograph
    (:func:`facelift.geometry.cameras.remap_to_distorted`; ``border_value`` outside the canvas)."""
    return remap_to_distorted(canvas_image, canvas_map(camera, offset), nearest=nearest, border_value=border_value)


def raster_camera(V: np.ndarray, F: np.ndarray, camera: Camera, *, barycentric: bool = True) -> Raster:
    """The visibility buffer of a mesh seen through ``camera``'s ideal pinhole (``K``, no distortion: for a
    distorted camera rasterize :func:`pinhole_canvas` and resample, :func:`to_distorted`)."""
    clip, z = camera_clip(V, camera)
    return rasterize(clip, F, camera.width, camera.height, depth=z, barycentric=barycentric)


def raster_uv(uv_corners: np.ndarray, size: int) -> Raster:
    """The atlas' visibility buffer: triangle ``i`` drawn at its corner UVs ``uv_corners[i]`` (m, 3, 2).

    Drawn on the CPU (:func:`raster_uv_texels`, numba), not with
    :func:`rasterize`: the atlas is flat and its charts do not overlap, so no
    depth test or perspective is needed, and Mesa's llvmpipe spent about 7 s
    on a 4096 x 4096 atlas of 180k triangles (fragment work and reading back
    three full-size attachments) against about 0.2 s here.  Same texel centres
    and barycentric convention as the GL path (module docstring); a texel
    centre exactly on an edge shared by two triangles goes to the later one
    (GL's top-left rule may pick the other: either sees the same surface point).
    """
    face, texels, tb = raster_uv_texels(uv_corners, size)
    S = face.shape[0]
    bary = np.zeros((S * S, 3), np.float32)
    bary[texels] = tb
    bary = bary.reshape(S, S, 3)
    depth = np.where(face >= 0, np.float32(0.0), np.float32(np.inf))
    return Raster(face, bary, depth)


def raster_uv_texels(uv_corners: np.ndarray, size: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """The atlas' visibility buffer as its covered texels only: ``(face_map, texels, bary)``.

    Same coverage, faces and barycentrics as :func:`raster_uv` (the same edge
    functions, in float64, stored as float32), without its full-atlas
    barycentric and depth arrays (200 MB and 67 MB at 4096^2): a first pass
    draws only the face ids, a second evaluates the barycentrics of the
    covered texels alone, in texel order (row-major, as ``np.nonzero``).

    Returns
    -------
    face_map : (S, S) int32, triangle per texel, -1 where none (the caller may reuse this buffer)
    texels : (k,) int64, flat indices ``r S + c`` of the covered texels, increasing
    bary : (k, 3) float32, barycentric coordinates of each covered texel's centre in its triangle
    """
    uvc = np.ascontiguousarray(np.asarray(uv_corners, dtype=np.float64).reshape(-1, 3, 2))
    S = int(size)
    face = np.full((S, S), -1, np.int32)
    if len(uvc):
        _raster_uv_ids_kernel(uvc, S, face)
    texels = np.flatnonzero(face.ravel() >= 0)
    bary = np.empty((len(texels), 3), np.float32)
    if len(texels):
        _texel_bary_kernel(uvc, S, face.ravel(), texels, bary)
    return face, texels, bary


@nb.njit(cache=True, nogil=True)
def _raster_uv_ids_kernel(uvc, S, face):  # pragma: no cover - compiled
    """Scan each triangle's texel bounding box and write its id where the texel centre is inside: texel ``(r, c)``
    has its centre at ``x = c + 1/2, y = r + 1/2`` in atlas pixels (``x = u S``, ``y = (1 - v) S``); inside when the
    three edge-function barycentrics are all >= 0 (a centre on a shared edge goes to the later triangle)."""
    for f in range(uvc.shape[0]):
        x0 = uvc[f, 0, 0] * S
        y0 = (1.0 - uvc[f, 0, 1]) * S
        x1 = uvc[f, 1, 0] * S
        y1 = (1.0 - uvc[f, 1, 1]) * S
        x2 = uvc[f, 2, 0] * S
        y2 = (1.0 - uvc[f, 2, 1]) * S
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        if not (area > 0.0 or area < 0.0):
            continue
        inv = 1.0 / area
        c_lo = max(int(np.ceil(min(x0, x1, x2) - 0.5)), 0)
        c_hi = min(int(np.floor(max(x0, x1, x2) - 0.5)), S - 1)
        r_lo = max(int(np.ceil(min(y0, y1, y2) - 0.5)), 0)
        r_hi = min(int(np.floor(max(y0, y1, y2) - 0.5)), S - 1)
        for r in range(r_lo, r_hi + 1):
            y = r + 0.5
            for c in range(c_lo, c_hi + 1):
                x = c + 0.5
                b0 = ((x1 - x) * (y2 - y) - (x2 - x) * (y1 - y)) * inv
                b1 = ((x2 - x) * (y0 - y) - (x0 - x) * (y2 - y)) * inv
                b2 = 1.0 - b0 - b1
                if b0 >= 0.0 and b1 >= 0.0 and b2 >= 0.0:
                    face[r, c] = f


@nb.njit(cache=True, nogil=True)
def _texel_bary_kernel(uvc, S, face_flat, texels, bary):  # pragma: no cover - compiled
    """Barycentrics of texel centres ``texels`` in their triangles ``face_flat[texels]`` (the edge functions of
    :func:`_raster_uv_ids_kernel`)."""
    for i in range(texels.shape[0]):
        t = texels[i]
        f = face_flat[t]
        r = t // S
        c = t - r * S
        x0 = uvc[f, 0, 0] * S
        y0 = (1.0 - uvc[f, 0, 1]) * S
        x1 = uvc[f, 1, 0] * S
        y1 = (1.0 - uvc[f, 1, 1]) * S
        x2 = uvc[f, 2, 0] * S
        y2 = (1.0 - uvc[f, 2, 1]) * S
        area = (x1 - x0) * (y2 - y0) - (x2 - x0) * (y1 - y0)
        inv = 1.0 / area
        y = r + 0.5
        x = c + 0.5
        b0 = ((x1 - x) * (y2 - y) - (x2 - x) * (y1 - y)) * inv
        b1 = ((x2 - x) * (y0 - y) - (x0 - x) * (y2 - y)) * inv
        bary[i, 0] = b0
        bary[i, 1] = b1
        bary[i, 2] = 1.0 - b0 - b1
