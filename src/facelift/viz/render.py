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

__all__ = ["Renderer", "GpuMesh", "render", "silhouette", "save_png", "view_camera", "scaled_camera",
           "DEFAULT_COLOR"]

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


# Pictures (report figures): albedo per vertex or per face (a texture indexed
# by gl_PrimitiveID, so shared vertices need no splitting), one colour output.
_PIC_VERT = _VERT  # the same transform; only the fragment stage differs

_PIC_FRAG = """
#version 330
uniform vec3 light_dir;
uniform float ambient;
uniform int per_face;       // 1: albedo from prim_col at gl_PrimitiveID
uniform int lines;          // 1: an edge pass, colour = line_col * albedo / tint_ref
uniform vec3 line_col;
uniform float tint_ref;     // <= 0: lines in plain line_col
uniform sampler2D prim_col; // (4096, rows) RGBA8, primitive i at (i % 4096, i / 4096)
in vec3 v_nrm;
in vec3 v_col;
in vec3 v_cam;
out vec4 f_col;
void main() {
    vec3 albedo = v_col;
    if (per_face == 1) {
        int i = gl_PrimitiveID;
        albedo = texelFetch(prim_col, ivec2(i % 4096, i / 4096), 0).rgb;
    }
    if (lines == 1) {
        f_col = vec4(tint_ref > 0.0 ? clamp(line_col * albedo / tint_ref, 0.0, 1.0) : line_col, 1.0);
        return;
    }
    vec3 n = normalize(v_nrm);
    if (dot(n, v_cam) > 0.0) n = -n;
    float lam = max(dot(n, normalize(light_dir)), 0.0);
    f_col = vec4(clamp(albedo * (ambient + (1.0 - ambient) * lam), 0.0, 1.0), 1.0);
}
"""

# k x k box filter of a supersampled picture: one output pixel per k x k block.
_BOX_VERT = """
#version 330
in vec2 in_xy;
void main() { gl_Position = vec4(in_xy, 0.0, 1.0); }
"""

_BOX_FRAG = """
#version 330
uniform sampler2D src;
uniform int k;
out vec4 f_col;
void main() {
    ivec2 p = ivec2(gl_FragCoord.xy) * k;
    vec4 s = vec4(0.0);
    for (int j = 0; j < k; j++)
        for (int i = 0; i < k; i++)
            s += texelFetch(src, p + ivec2(i, j), 0);
    f_col = s / float(k * k);
}
"""

_TEX_WIDTH = 4096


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
            try:  # the usual sonames first: glcontext would look them up with ``ldconfig -p`` (two forks of this process)
                self.ctx = moderngl.create_standalone_context(backend="egl", libgl="libGL.so.1", libegl="libEGL.so.1")
            except Exception:
                self.ctx = moderngl.create_standalone_context(backend="egl")
        except Exception as e:  # moderngl raises plain Exceptions here
            raise EnvironmentProblem(f"{_EGL_HELP} [{type(e).__name__}: {e}]") from e
        self._mgl = moderngl
        self.prog = self.ctx.program(vertex_shader=_VERT, fragment_shader=_FRAG)
        self.line_prog = self.ctx.program(vertex_shader=_VERT, fragment_shader=_LINE_FRAG)
        self._pic_prog = None  # the picture programs are compiled on first use
        self._fbos: dict[tuple[int, int], object] = {}
        self._pic_fbos: dict[tuple, object] = {}
        self._lock = threading.RLock()

    #: the thread of :meth:`prepare` and what it made: ``[thread, Renderer or None]``
    _pending: "list | None" = None

    @classmethod
    def get(cls) -> "Renderer":
        """The cached process-wide renderer (created on first call, or taken from :meth:`prepare`'s thread and
        made current on this one)."""
        with cls._instance_lock:
            if cls._instance is None:
                pending, cls._pending = cls._pending, None
                made = None
                if pending is not None:
                    pending[0].join()
                    made = pending[1]
                if made is not None:
                    made.ctx.__enter__()  # the context, released by the thread that made it, current here
                    cls._instance = made
                else:  # none prepared, or it failed there: made here (its error, if any, raised here)
                    cls._instance = cls()
            return cls._instance

    @classmethod
    def prepare(cls, warm_size=None) -> None:
        """Create the process-wide renderer on a thread of its own while the caller goes on (``facelift run``
        with its report: during the surgery, which draws nothing).

        Creating the EGL context, compiling its programs and llvmpipe's first draw (its shaders compiled for
        the pipeline's state) took 0.09 s of CPU and 0.4-0.7 s of wall time (its threads started, at a load
        of 20) at the start of the report's figures; it mostly waits outside the interpreter's lock.  The
        thread releases the context; :meth:`get` waits for the thread and makes the context current on its
        own thread.  ``warm_size``: ``(w, h)`` of a first picture drawn there (a triangle; nothing of it is
        kept but the framebuffers of that size and the compiled shaders).  The pictures are the same: the
        same context, programs and framebuffers, cleared for every picture.  A failure there is forgotten
        (:meth:`get` then makes the renderer itself and raises its error).
        """
        with cls._instance_lock:
            if cls._instance is not None or cls._pending is not None:
                return
            box = [None, None]

            def make():
                r = None
                try:
                    r = cls()
                    if warm_size is not None:
                        r._warm(warm_size)
                    r.ctx.__exit__(None, None, None)  # no longer current on this thread
                    box[1] = r
                except Exception:  # (get() makes it again and says why)
                    box[1] = None
                    if r is not None:
                        try:
                            r.ctx.release()
                        except Exception:
                            pass

            box[0] = threading.Thread(target=make, name="facelift-renderer", daemon=True)
            cls._pending = box
            box[0].start()

    def _warm(self, size) -> None:
        """One picture pair of a triangle at ``size``, per-face coloured, with a wireframe (see :meth:`prepare`)."""
        V = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]])
        cam = Camera(K=np.array([[500.0, 0, size[0] / 2], [0, 500.0, size[1] / 2], [0, 0, 1]]), R=np.eye(3),
                     t=np.zeros(3), width=int(size[0]), height=int(size[1]), name="warm-up")
        g = self.upload(V, np.array([[0, 1, 2]]), colors=(0.82,) * 3, face_colors=np.full((1, 3), 0.5))
        try:
            self.picture_pair(g, cam, supersample=2, wire_tint=0.82)
        finally:
            g.release()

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

    # ------------------------------------------------------------ pictures

    def upload(self, V: np.ndarray, F: np.ndarray, *, colors=None, face_colors=None) -> "GpuMesh":
        """Put a mesh into this context once, to draw it with :meth:`picture` from many cameras.

        Parameters
        ----------
        V : (n, 3) float
        F : (m, 3) int
        colors : (n, 3) or (3,) float in [0, 1], optional
            Per-vertex or uniform albedo (default :data:`DEFAULT_COLOR`).
        face_colors : (m, 3) float in [0, 1], optional
            Per-face albedo (exact: no interpolation across a face's edges);
            overrides ``colors``.

        Returns
        -------
        GpuMesh
            Release it (or use it as a context manager) when done.
        """
        return GpuMesh(self, V, F, colors=colors, face_colors=face_colors)

    def _picture_programs(self):
        if self._pic_prog is None:
            ctx = self.ctx
            self._pic_prog = ctx.program(vertex_shader=_PIC_VERT, fragment_shader=_PIC_FRAG)
            self._box_prog = ctx.program(vertex_shader=_BOX_VERT, fragment_shader=_BOX_FRAG)
            tri = ctx.buffer(np.array([-1, -1, 3, -1, -1, 3], "f4").tobytes())  # one triangle covers the view
            self._box_vao = ctx.vertex_array(self._box_prog, [(tri, "2f", "in_xy")])
        return self._pic_prog, self._box_prog, self._box_vao

    def _picture_fbos(self, W: int, H: int, k: int):
        key = (W, H, k)
        pair = self._pic_fbos.get(key)
        if pair is None:
            ctx = self.ctx
            big = ctx.texture((W * k, H * k), 4, dtype="f1")
            big.filter = (self._mgl.NEAREST, self._mgl.NEAREST)
            fbig = ctx.framebuffer(color_attachments=[big], depth_attachment=ctx.depth_renderbuffer((W * k, H * k)))
            fsmall = ctx.framebuffer(color_attachments=[ctx.renderbuffer((W, H), components=4, dtype="f1")])
            if len(self._pic_fbos) > 8:  # keep memory bounded
                for fb, fs, tex in self._pic_fbos.values():
                    fb.release(), fs.release(), tex.release()
                self._pic_fbos.clear()
            pair = self._pic_fbos[key] = (fbig, fsmall, big)
        return pair

    def picture(self, mesh: "GpuMesh", camera: Camera, *, supersample: int = 2, light=None, ambient: float = 0.3,
                background=(1.0, 1.0, 1.0), wireframe: bool = False, wire_color=(0.1, 0.1, 0.1),
                wire_tint: float | None = None) -> np.ndarray:
        """A shaded, antialiased picture of an uploaded mesh at the camera's own size.

        The mesh is drawn at ``supersample`` times the camera's resolution
        (:func:`scaled_camera`: the same view, exact to the pixel centre) and
        box-filtered on the GPU, so pixel ``(u, v)`` of the result is the mean
        of the ``supersample**2`` samples around the centre the camera gives
        it.  Shading as :meth:`render`: ``albedo * (ambient + (1 - ambient) *
        max(n.l, 0))``, two-sided.

        Parameters
        ----------
        mesh : GpuMesh from :meth:`upload` of this renderer
        camera : Camera (distortion ignored)
        supersample : int >= 1
        light, ambient, background : as in :meth:`render`
        wireframe : draw the edges on top (depth tested)
        wire_color : (3,) float
        wire_tint : float, optional
            If given, an edge is drawn in ``wire_color * albedo / wire_tint``
            (its face's albedo): edges keep the hue of their region.

        The faces are drawn with a small polygon offset (pushed back by one
        depth unit and their slope) with or without wireframe, so the edges
        win the depth test and the shaded picture is the same in both.

        Returns
        -------
        rgb : (camera.height, camera.width, 3) uint8
        """
        shaded, wire = self._pictures(mesh, camera, supersample=supersample, light=light, ambient=ambient,
                                      background=background, wire_color=wire_color, wire_tint=wire_tint,
                                      shaded=not wireframe, wire=wireframe)
        return wire if wireframe else shaded

    def picture_pair(self, mesh: "GpuMesh", camera: Camera, *, supersample: int = 2, light=None,
                     ambient: float = 0.3, background=(1.0, 1.0, 1.0), wire_color=(0.1, 0.1, 0.1),
                     wire_tint: float | None = None) -> tuple[np.ndarray, np.ndarray]:
        """``(shaded, wireframe)`` pictures (as :meth:`picture`) from one pass over the faces.

        The wireframe picture is the shaded one with the edges drawn on top,
        so the faces are rasterised once for both.
        """
        return self._pictures(mesh, camera, supersample=supersample, light=light, ambient=ambient,
                              background=background, wire_color=wire_color, wire_tint=wire_tint, shaded=True, wire=True)

    def _pictures(self, mesh, camera, *, supersample, light, ambient, background, wire_color, wire_tint, shaded, wire):
        """Body of :meth:`picture` and :meth:`picture_pair`: ``(shaded or None, wireframe or None)``."""
        if mesh.renderer is not self:
            raise ValueError("picture: the mesh was uploaded to another renderer")
        k = int(supersample)
        if k < 1:
            raise ValueError(f"picture: supersample must be >= 1, got {supersample}")
        W, H = int(camera.width), int(camera.height)
        bg = np.asarray(background, dtype=np.float64).reshape(3)
        z = camera_coordinates(camera, mesh.V, rows=(2,))[:, 0]  # the depths (near and far planes)
        if mesh.m == 0 or float(z.max()) <= 0:
            out = np.empty((H, W, 3), np.uint8)
            out[:] = np.round(np.clip(bg, 0, 1) * 255).astype(np.uint8)
            return (out if shaded else None), (out.copy() if wire else None)
        zmax = float(z.max())
        near = max(float(z[z > 0].min()) * 0.5, zmax * 1e-4)
        P = _projection(scaled_camera(camera, k).K, W * k, H * k, near, zmax * 1.5 + 1e-9)
        Mv = np.eye(4)
        Mv[:3, :3] = camera.R
        Mv[:3, 3] = camera.t
        ldir = np.array([-0.35, -0.45, -1.0]) if light is None else camera.R @ np.asarray(light, float).reshape(3)
        with self._lock:
            ctx, mgl = self.ctx, self._mgl
            prog = self._picture_programs()[0]
            fbig, fsmall, big = self._picture_fbos(W, H, k)
            fbig.use()
            ctx.viewport = (0, 0, W * k, H * k)
            fbig.clear(red=float(bg[0]), green=float(bg[1]), blue=float(bg[2]), alpha=1.0, depth=1.0)
            ctx.disable(mgl.CULL_FACE | mgl.BLEND)
            ctx.enable(mgl.DEPTH_TEST)
            ctx.depth_func = "<"
            prog["M"].write(Mv.T.astype("f4").tobytes())
            prog["P"].write(P.T.astype("f4").tobytes())
            prog["light_dir"].value = tuple(float(x) for x in ldir)
            prog["ambient"].value = float(ambient)
            prog["line_col"].value = tuple(float(x) for x in wire_color)
            prog["tint_ref"].value = float(wire_tint) if wire_tint else 0.0
            prog["prim_col"].value = 0
            prog["lines"].value = 0
            prog["per_face"].value = int(mesh.face_tex is not None)
            if mesh.face_tex is not None:
                mesh.face_tex.use(0)
            ctx.polygon_offset = (1.0, 1.0)  # faces pushed back: the edges win the depth test
            mesh.vao.render(mgl.TRIANGLES)
            ctx.polygon_offset = (0.0, 0.0)
            out_shaded = self._box_filtered(fsmall, big, W, H, k) if shaded else None
            out_wire = None
            if wire:
                lvao, etex = mesh.edges()
                fbig.use()
                ctx.viewport = (0, 0, W * k, H * k)
                ctx.enable(mgl.DEPTH_TEST)
                prog["lines"].value = 1
                prog["per_face"].value = int(etex is not None)
                if etex is not None:
                    etex.use(0)
                ctx.depth_func = "<="
                lvao.render(mgl.LINES)
                ctx.depth_func = "<"
                out_wire = self._box_filtered(fsmall, big, W, H, k)
        return out_shaded, out_wire

    def _box_filtered(self, fsmall, big, W: int, H: int, k: int) -> np.ndarray:
        """Mean of each ``k x k`` block of the supersampled colour texture, drawn into ``fsmall`` and read back."""
        ctx, mgl = self.ctx, self._mgl
        _, box, box_vao = self._picture_programs()
        fsmall.use()
        ctx.viewport = (0, 0, W, H)
        ctx.disable(mgl.DEPTH_TEST)
        big.use(0)
        box["src"].value = 0
        box["k"].value = k
        box_vao.render(mgl.TRIANGLES)
        raw = fsmall.read(components=3, dtype="f1")
        return np.frombuffer(raw, dtype=np.uint8).reshape(H, W, 3).copy()

    def silhouette(self, V: np.ndarray, F: np.ndarray, camera: Camera) -> np.ndarray:
        """``(h, w) bool``: pixels whose centre sees the mesh (exact coverage, no antialiasing)."""
        return self._draw(V, F, camera, colors=None, light=None, ambient=1.0, background=(1, 1, 1),
                          wireframe=False, wire_color=(0, 0, 0), shaded=False, coverage_only=True)[2]


def _colour_texture(ctx, rgb: np.ndarray):
    """(k, 3) float colours in [0, 1] -> an RGBA8 texture, colour ``i`` at texel ``(i % 4096, i // 4096)``."""
    k = len(rgb)
    rows = max(1, -(-k // _TEX_WIDTH))
    a = np.zeros((rows * _TEX_WIDTH, 4), np.uint8)
    a[:k, :3] = np.round(np.clip(rgb, 0.0, 1.0) * 255)
    a[:k, 3] = 255
    tex = ctx.texture((_TEX_WIDTH, rows), 4, a.tobytes(), dtype="f1")
    tex.filter = (0x2600, 0x2600)  # GL_NEAREST
    return tex


class GpuMesh:
    """A mesh uploaded once into a :class:`Renderer`'s context (:meth:`Renderer.upload`).

    Holds the positions and smooth vertex normals, the albedo (per vertex, or
    per face as a texture read at ``gl_PrimitiveID``), and, once a wireframe
    is asked for, the unique edges with the albedo of one of their faces.
    ``V`` stays on the CPU for the near/far planes of each view.
    """

    def __init__(self, renderer: Renderer, V, F, *, colors=None, face_colors=None):
        from facelift.geometry.mesh import vertex_normals

        V = np.ascontiguousarray(V, dtype=np.float64)
        F = np.ascontiguousarray(F, dtype=np.int64)
        self.renderer, self.V, self.F = renderer, V, F
        self.n, self.m = len(V), len(F)
        C = np.asarray(DEFAULT_COLOR if colors is None else colors, dtype=np.float64)
        if C.ndim == 1:
            C = np.broadcast_to(C.reshape(1, 3), (self.n, 3))
        if C.shape != (self.n, 3):
            raise ValueError(f"colors must be (3,) or ({self.n}, 3), got {C.shape}")
        self.face_rgb = None
        if face_colors is not None:
            self.face_rgb = np.asarray(face_colors, dtype=np.float64)
            if self.face_rgb.shape != (self.m, 3):
                raise ValueError(f"face_colors must be ({self.m}, 3), got {self.face_rgb.shape}")
        ctx = renderer.ctx
        prog = renderer._picture_programs()[0]
        with renderer._lock:
            nrm = vertex_normals(V, F) if self.m else np.zeros_like(V)
            self._geom = ctx.buffer(np.hstack([V, nrm]).astype("f4").tobytes())
            self._col = ctx.buffer(C.astype("f4").tobytes())
            self._ibo = ctx.buffer(F.astype("i4").tobytes())
            self.vao = ctx.vertex_array(prog, [(self._geom, "3f 3f", "in_pos", "in_nrm"), (self._col, "3f", "in_col")],
                                        self._ibo)
            self.face_tex = None if self.face_rgb is None else _colour_texture(ctx, self.face_rgb)
        self._edges = None

    def edges(self):
        """``(vao, texture or None)`` of the unique edges (made on first use)."""
        if self._edges is None:
            from facelift.geometry.mesh import unique_edges

            r = self.renderer
            E, he_to_edge = unique_edges(self.F)
            with r._lock:
                ebo = r.ctx.buffer(E.astype("i4").tobytes())
                vao = r.ctx.vertex_array(r._picture_programs()[0],
                                         [(self._geom, "3f 3f", "in_pos", "in_nrm"), (self._col, "3f", "in_col")], ebo)
                tex = None
                if self.face_rgb is not None:
                    edge_face = np.empty(len(E), np.int64)
                    edge_face[he_to_edge] = np.arange(3 * self.m) % self.m  # one face of each edge
                    tex = _colour_texture(r.ctx, self.face_rgb[edge_face])
            self._edges = (vao, tex, ebo)
        return self._edges[:2]

    def release(self) -> None:
        """Free the GPU buffers (the object cannot be drawn afterwards)."""
        with self.renderer._lock:
            parts = [self.vao, self._geom, self._col, self._ibo, self.face_tex]
            if self._edges is not None:
                parts += list(self._edges)
            for p in parts:
                if p is not None:
                    p.release()
        self._edges = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def camera_coordinates(camera: Camera, V, *, rows=(0, 1, 2)) -> np.ndarray:
    """``(n, len(rows))``: the ``rows`` of :meth:`Camera.to_camera` (``R x + t``), one fused line per row.

    The same numbers up to rounding, without the ``(n, 3) @ (3, 3)`` BLAS call: on this 2-core machine
    OpenBLAS's threads made that product 10-20x slower (143k vertices: 58 ms CPU against 2.7 ms, load 5),
    and the report projects every vertex of both meshes for each view.
    """
    V = np.asarray(V, dtype=np.float64)
    R, t = np.asarray(camera.R, np.float64), np.asarray(camera.t, np.float64)
    x, y, z = V[:, 0], V[:, 1], V[:, 2]
    return np.stack([x * R[k, 0] + y * R[k, 1] + z * R[k, 2] + t[k] for k in rows], axis=1)


def scaled_camera(camera: Camera, k: int) -> Camera:
    """The same view at ``k`` times the resolution (OpenCV pixel centres kept).

    Pixel ``(u, v)`` of ``camera`` is covered by the ``k x k`` block of
    pixels ``k u .. k u + k - 1`` of the result, whose mean centre is the
    original pixel's centre: ``K' = diag(k, k, 1) K`` with ``c' = k c + (k - 1) / 2``.
    """
    K = np.array(camera.K, dtype=np.float64)
    K[0, :2] *= k
    K[1, 1] *= k
    K[0, 2] = k * K[0, 2] + (k - 1) / 2.0
    K[1, 2] = k * K[1, 2] + (k - 1) / 2.0
    return Camera(camera.name, K, camera.R, camera.t, int(camera.width) * k, int(camera.height) * k)


def render(V, F, camera, **kw):
    """:meth:`Renderer.render` on the shared renderer (see there)."""
    return Renderer.get().render(V, F, camera, **kw)


def silhouette(V, F, camera) -> np.ndarray:
    """:meth:`Renderer.silhouette` on the shared renderer: ``(h, w) bool``."""
    return Renderer.get().silhouette(V, F, camera)


def save_png(path, rgb: np.ndarray, *, compress_level: int = 6) -> None:
    """Write an RGB (or grey) uint8 image as PNG, atomically and deterministically.

    The file is written to a temporary name in the same folder and renamed
    over ``path``; no timestamp is written, so equal images give equal bytes (:func:`png_bytes`).
    """
    save_png_bytes(path, png_bytes(rgb, compress_level=compress_level))


def png_bytes(rgb: np.ndarray, *, compress_level: int = 6) -> bytes:
    """The bytes :func:`save_png` writes for ``rgb`` (no timestamp: equal images, equal bytes).

    Encoded by libpng through OpenCV (``cv2.imencode``) with every row's filter "Up" and zlib at
    ``compress_level``: the report's figures in 0.6-0.7 of Pillow's time at its adaptive filter (7 demo
    figures: 0.20 against 0.29 s of CPU), the files within 1 % of its size (issue 12, third pass); the
    pixels are the same.  Pillow (its adaptive filter) where OpenCV cannot (no filter option, or a layout it
    does not write).
    """
    a = np.asarray(rgb)
    if a.dtype != np.uint8:
        raise ValueError(f"save_png: expected uint8, got {a.dtype}")
    data = _png_opencv(a, compress_level)
    return data if data is not None else _png_pillow(a, compress_level)


def _png_opencv(a: np.ndarray, compress_level: int) -> bytes | None:
    """``a`` (h, w) grey, (h, w, 3) RGB or (h, w, 4) RGBA as PNG by libpng (filter "Up"), or None."""
    import cv2

    flt = getattr(cv2, "IMWRITE_PNG_FILTER", None)
    if flt is None or not (a.ndim == 2 or (a.ndim == 3 and a.shape[2] in (3, 4))) or 0 in a.shape:
        return None
    if a.ndim == 3:  # OpenCV's channel order: BGR(A)
        a = a[..., [2, 1, 0, 3]] if a.shape[2] == 4 else a[..., ::-1]
    ok, buf = cv2.imencode(".png", np.ascontiguousarray(a), [cv2.IMWRITE_PNG_COMPRESSION, int(compress_level),
                                                             flt, cv2.IMWRITE_PNG_FILTER_UP])
    return buf.tobytes() if ok else None


def _png_pillow(a: np.ndarray, compress_level: int) -> bytes:
    import io

    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def save_png_bytes(path, data: bytes) -> None:
    """Write encoded PNG ``data`` as :func:`save_png` does: a temporary name in the folder, renamed over ``path``."""
    path = os.fspath(path)
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=".tmp-", suffix=".png", dir=folder)
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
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
