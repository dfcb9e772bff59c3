"""Offscreen rendering on the CPU: exact OpenCV-camera images, depth and silhouettes.

One EGL OpenGL context (moderngl on Mesa llvmpipe; no display, no GPU) is
created on first use and reused (:meth:`Renderer.get`).  Images follow the
OpenCV conventions of :class:`facelift.geometry.cameras.Camera`: pixel ``(0, 0)`` is
the centre of the top-left pixel, and a world point ``X`` covers the pixel
``round(camera.project(X))``.  Distortion is ignored: the image is the ideal
pinhole image with the camera's ``K`` (synthetic cameras have zero
distortion).  Multisampling stays off, so every depth sample is the exact
surface depth at a pixel centre.

Projection from ``K`` (with ``z`` camera depth, ``W x H`` the image)::

    x_clip = (2 fx / W) x + (2 s / W) y + (2 (cx + 1/2) / W - 1) z
    y_clip = (2 fy / H) y + (2 (cy + 1/2) / H - 1) z
    z_clip = A z + B,   w_clip = z

The ``+ 1/2`` moves OpenCV's integer pixel centres onto OpenGL's half-integer
ones.  OpenCV's ``v`` grows downwards and OpenGL's window ``y`` upwards; the
projection maps image row ``v`` to GL row ``v`` counted from the bottom, so the
rows read back bottom-first are already in top-first image order (this is the
usual "flip the read-back" folded into the projection).  The flip mirrors the
image, so the rasteriser sees counter-clockwise triangles as clockwise; no
face culling is done and lighting is two-sided.

Depth is written as camera ``z`` (metres, float32) into its own colour
attachment: ``z`` is an affine function on each planar triangle, so its
perspective-correct interpolation is the exact depth of the surface point seen
through the pixel centre (no near/far nonlinearity).  The depth buffer
(32-bit float) only resolves visibility.
"""

from __future__ import annotations

import os
import tempfile
import threading

import numpy as np

from facelift.geometry.cameras import Camera, look_at
from facelift.errors import EnvironmentProblem
from facelift.geometry.mesh import vertex_normals

__all__ = ["Renderer", "render", "silhouette", "save_png", "view_camera", "DEFAULT_COLOR"]

DEFAULT_COLOR = (0.80, 0.80, 0.82)

_EGL_HELP = ("cannot create an offscreen OpenGL context (EGL): install the Debian packages "
             "libegl1 libgl1-mesa-dri libegl-mesa0 (apt-get install libegl1 libgl1-mesa-dri libegl-mesa0)")

_VERT = """
#version 330
uniform mat4 M;          // world -> OpenCV camera (R | t)
uniform mat4 P;          // OpenCV camera -> clip
in vec3 in_pos;
in vec3 in_nrm;
in vec3 in_col;
out vec3 v_nrm;
out vec3 v_col;
out vec3 v_cam;
void main() {
    vec4 pc = M * vec4(in_pos, 1.0);
    v_cam = pc.xyz;
    v_nrm = mat3(M) * in_nrm;
    v_col = in_col;
    gl_Position = P * pc;
}
"""

_FRAG = """
#version 330
uniform vec3 light_dir;   // camera frame, towards the light
uniform float ambient;
uniform int shaded;
in vec3 v_nrm;
in vec3 v_col;
in vec3 v_cam;
layout(location = 0) out vec4 f_col;
layout(location = 1) out float f_z;
void main() {
    vec3 n = normalize(v_nrm);
    // two-sided: face the viewer (camera at the origin looking along +z)
    if (dot(n, v_cam) > 0.0) n = -n;
    float lam = max(dot(n, normalize(light_dir)), 0.0);
    vec3 c = shaded == 1 ? v_col * (ambient + (1.0 - ambient) * lam) : v_col;
    f_col = vec4(clamp(c, 0.0, 1.0), 1.0);
    f_z = v_cam.z;
}
"""

_LINE_FRAG = """
#version 330
uniform vec3 line_col;
in vec3 v_nrm;
in vec3 v_col;
in vec3 v_cam;
layout(location = 0) out vec4 f_col;
layout(location = 1) out float f_z;
void main() {
    f_col = vec4(line_col, 1.0);
    f_z = v_cam.z;
}
"""


def _projection(K: np.ndarray, width: int, height: int, near: float, far: float) -> np.ndarray:
    """``(4, 4)`` OpenCV camera frame -> GL clip matrix (see the module docstring)."""
    fx, s, cx = K[0]
    fy, cy = K[1, 1], K[1, 2]
    A = (far + near) / (far - near)
    B = -2.0 * far * near / (far - near)
    return np.array([
        [2 * fx / width, 2 * s / width, 2 * (cx + 0.5) / width - 1.0, 0.0],
        [0.0, 2 * fy / height, 2 * (cy + 0.5) / height - 1.0, 0.0],
        [0.0, 0.0, A, B],
        [0.0, 0.0, 1.0, 0.0],
    ])


class Renderer:
    """A reusable offscreen OpenGL renderer (one EGL context).

    Use :meth:`get` for the process-wide instance.  Rendering is serialised by
    a lock, so the instance may be shared between threads.

    Raises
    ------
    EnvironmentProblem
        If no EGL context can be created (missing Mesa EGL packages).
    """

    _instance: "Renderer | None" = None
    _instance_lock = threading.Lock()

    def __init__(self):
        try:
            import moderngl
        except ImportError as e:  # pragma: no cover - declared dependency
            raise EnvironmentProblem(f"moderngl is not installed ({e}): pip install moderngl") from e
        try:
            self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as e:  # moderngl raises plain Exceptions here
            raise EnvironmentProblem(f"{_EGL_HELP} [{type(e).__name__}: {e}]") from e
        self._mgl = moderngl
        self.prog = self.ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG)
        self.line_prog = self.ctx.program(vertex_shader=_VERT, fragment_shader=_LINE_FRAG)
        self._fbos: dict[tuple[int, int], object] = {}
        self._lock = threading.Lock()

    @classmethod
    def get(cls) -> "Renderer":
        """The cached process-wide renderer (created on first call)."""
        with cls._instance_lock:
            if cls._instance is None:
                cls._instance = cls()
            return cls._instance

    @property
    def info(self) -> dict:
        """OpenGL vendor / renderer / version strings."""
        i = self.ctx.info
        return {k: i[k] for k in ("GL_VENDOR", "GL_RENDERER", "GL_VERSION")}

    def _fbo(self, width: int, height: int):
        key = (int(width), int(height))
        fbo = self._fbos.get(key)
        if fbo is None:
            ctx = self.ctx
            col = ctx.renderbuffer(key, components=4, dtype="f1", samples=0)
            zc = ctx.renderbuffer(key, components=1, dtype="f4", samples=0)
            dep = ctx.depth_renderbuffer(key, samples=0)
            fbo = ctx.framebuffer(color_attachments=[col, zc], depth_attachment=dep)
            if len(self._fbos) > 8:  # keep memory bounded
                for old in self._fbos.values():
                    old.release()
                self._fbos.clear()
            self._fbos[key] = fbo
        return fbo

    def render(self, V: np.ndarray, F: np.ndarray, camera: Camera, *, colors=None, light=None,
               ambient: float = 0.3, background=(1.0, 1.0, 1.0), wireframe: bool = False,
               wire_color=(0.1, 0.1, 0.1), shaded: bool = True) -> tuple[np.ndarray, np.ndarray]:
        """Render a triangle mesh through ``camera``.

        Parameters
        ----------
        V : (n, 3) float
            Vertex positions, world frame, metres (any unit consistent with ``camera.t``).
        F : (m, 3) int
            Triangles.
        camera : Camera
            OpenCV camera; distortion is ignored (ideal pinhole with ``K``).
        colors : (n, 3) or (3,) float in [0, 1], optional
            Per-vertex or uniform albedo (default light grey).
        light : (3,) float, optional
            Direction *towards* the light in world coordinates.  Default: from
            above-left of the camera (a fixed direction in the camera frame).
        ambient : float
            Ambient fraction; shade = albedo * (ambient + (1 - ambient) * max(n.l, 0)).
        background : (3,) float
            Colour of empty pixels.
        wireframe : bool
            Draw the mesh edges on top (depth tested; for report pictures).
        shaded : bool
            ``False`` gives flat albedo (no lighting).

        Returns
        -------
        rgb : (h, w, 3) uint8
        depth : (h, w) float32
            Camera ``z`` of the surface seen at each pixel centre, ``inf`` where empty.
        """
        rgb, z, _ = self._draw(V, F, camera, colors=colors, light=light, ambient=ambient,
                               background=background, wireframe=wireframe, wire_color=wire_color,
                               shaded=shaded, coverage_only=False)
        return rgb, z

    def _draw(self, V, F, camera, *, colors, light, ambient, background, wireframe, wire_color, shaded,
              coverage_only):
        """Shared body of :meth:`render` and :meth:`silhouette`: ``(rgb or None, z or None, covered)``."""
        V = np.asarray(V, dtype=np.float64)
        F = np.asarray(F, dtype=np.int64)
        W, H = int(camera.width), int(camera.height)
        n = len(V)
        if colors is None:
            colors = DEFAULT_COLOR
        C = np.asarray(colors, dtype=np.float64)
        if C.ndim == 1:
            C = np.broadcast_to(C.reshape(1, 3), (n, 3))
        if C.shape != (n, 3):
            raise ValueError(f"colors must be (3,) or ({n}, 3), got {C.shape}")
        bg = np.asarray(background, dtype=np.float64).reshape(3)
        Xc = camera.to_camera(V) if n else np.zeros((0, 3))
        if len(F) == 0 or n == 0 or float(Xc[:, 2].max()) <= 0:
            rgb = np.empty((H, W, 3), np.uint8)
            rgb[:] = np.round(np.clip(bg, 0, 1) * 255).astype(np.uint8)
            return rgb, np.full((H, W), np.inf, np.float32), np.zeros((H, W), bool)
        zmax = float(Xc[:, 2].max())
        zpos = Xc[:, 2][Xc[:, 2] > 0]
        # near plane: in front of every vertex when possible (else a small fraction of far)
        near = max(float(zpos.min()) * 0.5, zmax * 1e-4)
        far = zmax * 1.5 + 1e-9
        P = _projection(camera.K, W, H, near, far)
        M = np.eye(4)
        M[:3, :3] = camera.R
        M[:3, 3] = camera.t
        if light is None:
            # up-left of the viewer, towards the scene front (camera frame: y down)
            ldir = np.array([-0.35, -0.45, -1.0])
        else:
            ldir = camera.R @ np.asarray(light, dtype=np.float64).reshape(3)
        Nrm = np.zeros_like(V) if coverage_only else vertex_normals(V, F)
        data = np.hstack([V, Nrm, C]).astype("f4")

        with self._lock:
            ctx = self.ctx
            mgl = self._mgl
            fbo = self._fbo(W, H)
            fbo.use()
            ctx.viewport = (0, 0, W, H)
            fbo.clear(red=float(bg[0]), green=float(bg[1]), blue=float(bg[2]), alpha=1.0, depth=1.0)
            ctx.disable(mgl.CULL_FACE | mgl.BLEND)
            ctx.enable(mgl.DEPTH_TEST)
            ctx.depth_func = "<"
            vbo = ctx.buffer(data.tobytes())
            ibo = ctx.buffer(F.astype("i4").tobytes())
            prog = self.prog
            prog["M"].write(M.T.astype("f4").tobytes())
            prog["P"].write(P.T.astype("f4").tobytes())
            prog["light_dir"].value = tuple(float(x) for x in ldir)
            prog["ambient"].value = float(ambient)
            prog["shaded"].value = 1 if shaded else 0
            vao = ctx.vertex_array(prog, [(vbo, "3f 3f 3f", "in_pos", "in_nrm", "in_col")], ibo)
            try:
                # wireframe: push the fill back a little so that the edges win the depth test
                ctx.polygon_offset = (1.0, 1.0) if wireframe else (0.0, 0.0)
                vao.render(mgl.TRIANGLES)
                ctx.polygon_offset = (0.0, 0.0)
                if wireframe:
                    from facelift.geometry.topology import unique_edges

                    E, _ = unique_edges(F)
                    lprog = self.line_prog
                    lprog["M"].write(M.T.astype("f4").tobytes())
                    lprog["P"].write(P.T.astype("f4").tobytes())
                    lprog["line_col"].value = tuple(float(x) for x in wire_color)
                    ebo = ctx.buffer(E.astype("i4").tobytes())
                    lvao = ctx.vertex_array(lprog, [(vbo, "3f 24x", "in_pos")], ebo)
                    ctx.depth_func = "<="
                    lvao.render(mgl.LINES)
                    ctx.depth_func = "<"
                    lvao.release()
                    ebo.release()
                ctx.finish()
                # covered pixels: the depth buffer is < 1 there
                dbuf = fbo.read(components=1, dtype="f4", attachment=-1)
                raw = zraw = None
                if not coverage_only:
                    raw = fbo.read(components=3, attachment=0, dtype="f1")
                    zraw = fbo.read(components=1, attachment=1, dtype="f4")
            finally:
                vao.release()
                vbo.release()
                ibo.release()
        covered = np.frombuffer(dbuf, dtype=np.float32).reshape(H, W) < 1.0
        if coverage_only:
            return None, None, covered
        rgb = np.frombuffer(raw, dtype=np.uint8).reshape(H, W, 3).copy()
        z = np.frombuffer(zraw, dtype=np.float32).reshape(H, W).copy()
        z[~covered] = np.inf
        return rgb, z, covered

    def silhouette(self, V: np.ndarray, F: np.ndarray, camera: Camera) -> np.ndarray:
        """``(h, w) bool``: pixels whose centre sees the mesh (exact coverage, no antialiasing)."""
        return self._draw(V, F, camera, colors=None, light=None, ambient=1.0, background=(1, 1, 1),
                          wireframe=False, wire_color=(0, 0, 0), shaded=False, coverage_only=True)[2]


def render(V, F, camera, **kw):
    """:meth:`Renderer.render` on the shared renderer (see there)."""
    return Renderer.get().render(V, F, camera, **kw)


def silhouette(V, F, camera) -> np.ndarray:
    """:meth:`Renderer.silhouette` on the shared renderer: ``(h, w) bool``."""
    return Renderer.get().silhouette(V, F, camera)


def save_png(path, rgb: np.ndarray, *, compress_level: int = 6) -> None:
    """Write an RGB (or grey) uint8 image as PNG, atomically and deterministically.

    The file is written to a temporary name in the same folder and renamed
    over ``path``; Pillow writes no timestamp, so equal images give equal bytes.
    """
    from PIL import Image

    a = np.asarray(rgb)
    if a.dtype != np.uint8:
        raise ValueError(f"save_png: expected uint8, got {a.dtype}")
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".png", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            Image.fromarray(a).save(fh, format="PNG", compress_level=compress_level)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


def view_camera(V: np.ndarray, *, azimuth_deg: float, elevation_deg: float = 0.0, up=(0.0, 0.0, 1.0),
                front=None, size=(800, 800), fov_deg: float = 30.0, margin: float = 0.05,
                name: str = "view") -> Camera:
    """An orbit camera that frames the points ``V`` (for report pictures).

    Parameters
    ----------
    V : (n, 3) float
        Points to frame (the camera looks at their bounding-box centre).
    azimuth_deg : float
        Rotation about ``up`` from ``front`` (counter-clockwise seen from above).
    elevation_deg : float
        Angle above the plane orthogonal to ``up``.
    up : (3,) float
        World up; it is image-up.
    front : (3,) float, optional
        Direction from the target towards the camera at azimuth 0; default any
        direction orthogonal to ``up`` (world ``-y`` for z up).
    size : (w, h)
    fov_deg : float
        Vertical field of view; the distance is chosen so that ``V`` fits with ``margin``.

    Returns
    -------
    Camera
    """
    V = np.asarray(V, dtype=np.float64)
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    if front is None:
        cand = np.array([0.0, -1.0, 0.0]) if abs(up[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
        front = cand
    front = np.asarray(front, dtype=np.float64)
    front = front - up * (front @ up)
    front /= np.linalg.norm(front)
    side = np.cross(up, front)
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    d = np.cos(e) * (np.cos(a) * front + np.sin(a) * side) + np.sin(e) * up
    w, h = int(size[0]), int(size[1])
    f = 0.5 * h / np.tan(np.radians(fov_deg) / 2)
    c = 0.5 * (V.min(0) + V.max(0))
    # distance so that every point's projection fits: place at unit distance then scale
    z_axis = -d
    x_axis = np.cross(-up, z_axis)
    x_axis /= np.linalg.norm(x_axis)
    y_axis = np.cross(z_axis, x_axis)
    Q = V - c
    qx, qy, qz = Q @ x_axis, Q @ y_axis, Q @ z_axis
    half_w = (0.5 - margin) * w / f
    half_h = (0.5 - margin) * h / f
    # need |qx| / (D + qz) <= half_w  ->  D >= |qx| / half_w - qz
    D = max(float(np.max(np.abs(qx) / half_w - qz)), float(np.max(np.abs(qy) / half_h - qz)),
            float(np.max(-qz)) + 1e-6 * (np.ptp(V, axis=0).max() + 1e-12))
    eye = c + D * d
    return look_at(name, eye, c, up, f=f, width=w, height=h)
