"""The interactive viewer: one self-contained ``viewer.html`` per run.

The page shows the result (the body with the new face) in the browser:
orbit (drag), zoom (wheel), pan (right or shift drag), a before/after toggle
(result or input body), a wireframe toggle, control-point markers whose names
show on hover, region colours (body, mask, bridge, hole fill) and, when
ground truth was given, the error heat map in millimetres with a colour bar.

It works offline and from disk, with no JavaScript library at all: the page
carries its own small WebGL 2 renderer (about 27 kB of script), so nothing is
fetched at view time and nothing has to be vendored at install time.  The
page, its style and its script are package data a web developer edits as
such: ``static/viewer.html`` (a jinja2 template, autoescaped),
``static/viewer.css`` and ``static/viewer.js``; :func:`render_page` inlines
them with the data into one file.

A general plotting library was tried first (plotly.js, 4.8 MB inlined): at
150k triangles in Chromium's software WebGL (SwiftShader) it needed 9 s to
open and 2-45 s per toggle, because every toggle re-converts every trace; the
hand-written renderer uploads each mesh once and a toggle only re-draws.

Mesh arrays are embedded as base64 little-endian typed arrays (float32
positions, uint16/uint32 indices, int8 face kinds, float32 errors) in a
``<script type="application/json">`` element (``<``, ``>``, ``&`` escaped
as ``\\u`` sequences, so no name in it can end the element): for a closed
mesh about 17 bytes per triangle with 16-bit indices (up to 65535 vertices)
and 25 with 32-bit ones, so a 150k-triangle result is about 3.8 MB (and its
input body comes on top).

The region colours and the error colour map are shared with
:mod:`facelift.viz.report` (:data:`KIND_COLORS`, :func:`error_colormap`,
:func:`error_range`), so the viewer and the PNG figures agree.
"""

from __future__ import annotations

import base64
import json
import os
import sys
import webbrowser
from pathlib import Path

import numpy as np

from facelift.errors import InputError
from facelift.geometry.mesh import Mesh, face_normals, vertex_normals
from facelift.surgery.kinds import FaceKind
from facelift.viz.decimate import decimate_away_from, face_sphere

__all__ = [
    "write_viewer",
    "open_viewer",
    "rebuild_viewer",
    "screenshot",
    "viewer_payload",
    "texture_block",
    "read_obj_corner_uv",
    "VIEWER_TEXTURE_SIDE",
    "VIEWER_MAX_FACES",
    "KIND_NAMES",
    "KIND_COLORS",
    "ERROR_CMAP",
    "NO_ERROR_COLOR",
    "error_colormap",
    "error_range",
    "error_ticks",
    "default_front",
    "hex_to_rgb",
    "morph_block",
    "MORPH_KEY_TARGETS",
]

#: Face kinds of a result mesh, in :class:`~facelift.surgery.kinds.FaceKind` order (body, mask, bridge, hole fill).
KIND_NAMES = tuple("hole fill" if k is FaceKind.FILL else k.name.lower() for k in FaceKind)
#: Region colours (sRGB hex) for the face kinds, shared by the viewer and the report.
KIND_COLORS = ("#c5c9cf", "#efb36c", "#2f7fc1", "#2ca25f")
#: The colour map of error heat maps (a matplotlib name; sampled into the viewer).
ERROR_CMAP = "turbo"
#: Colour of vertices without an error value (NaN), e.g. outside the face region.
NO_ERROR_COLOR = "#9aa0a6"
#: Vertical field of view of the viewer's perspective camera (degrees).
VIEWER_FOV_DEG = 35.0


def hex_to_rgb(h: str) -> np.ndarray:
    """``"#rrggbb"`` -> ``(3,)`` float in ``[0, 1]``."""
    h = h.lstrip("#")
    return np.array([int(h[i:i + 2], 16) for i in (0, 2, 4)], dtype=np.float64) / 255.0


def error_colormap(n: int = 256) -> np.ndarray:
    """``(n, 3)`` float RGB samples of :data:`ERROR_CMAP` from 0 (low error) to 1 (high)."""
    from matplotlib import colormaps

    return np.asarray(colormaps[ERROR_CMAP](np.linspace(0.0, 1.0, n)))[:, :3]


def error_range(*errors, q: float = 99.0) -> float:
    """Upper end of the error colour scale (mm) shared by several error arrays.

    The ``q``-th percentile (default 99) of all finite values, rounded up to a "nice" number
    (1, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 times a power of ten), so that a few
    outliers do not wash out the map.  Returns 1.0 when there is no finite value.
    """
    vals = [np.asarray(e, dtype=np.float64).ravel() for e in errors if e is not None]
    vals = np.concatenate(vals) if vals else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return 1.0
    hi = float(np.percentile(np.abs(vals), q))
    if hi <= 0:
        return 1.0
    p = 10.0 ** np.floor(np.log10(hi))
    for m in (1.0, 1.5, 2.0, 2.5, 3.0, 4.0, 5.0, 6.0, 8.0, 10.0):
        if hi <= m * p * (1 + 1e-9):
            return float(m * p)
    return float(10 * p)  # pragma: no cover


def error_ticks(max_mm: float) -> list[float]:
    """Colour-bar ticks from 0 to ``max_mm`` (a value of :func:`error_range`).

    At most 6 intervals of 1, 2, 2.5 or 5 times a power of ten.
    """
    p = 10.0 ** np.floor(np.log10(max_mm)) / 10
    for m in (1.0, 2.0, 2.5, 5.0, 10.0, 20.0, 25.0, 50.0, 100.0):
        step = m * p
        if max_mm / step <= 6 + 1e-9:
            break
    n = int(round(max_mm / step))
    return [float(round(i * step, 10)) for i in range(n + 1)]


def default_front(mesh: Mesh, face_kind: np.ndarray | None, up) -> np.ndarray:
    """The direction the face looks to (unit, orthogonal to ``up``).

    The area-weighted mean normal of the non-body faces (mask, bridge, fill)
    when ``face_kind`` marks any, else world ``-y`` (``+z`` for a y-up frame),
    the default of :func:`facelift.viz.render.view_camera`.
    """
    up = np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    fallback = np.array([0.0, -1.0, 0.0]) if abs(up[1]) < 0.9 else np.array([0.0, 0.0, 1.0])
    d = fallback
    if face_kind is not None and len(face_kind) == mesh.n_faces and np.any(np.asarray(face_kind) > 0):
        sel = np.asarray(face_kind) > 0
        n = face_normals(mesh.V, mesh.F[sel], unit=False).sum(0)
        n = n - up * (n @ up)
        if np.linalg.norm(n) > 1e-12:
            d = n
    d = d - up * (d @ up)
    return d / np.linalg.norm(d)


# ---------------------------------------------------------------- payload

#: Faces of one mesh in ``viewer.html`` above which the far body is coarsened (about 7.5 MB each).
VIEWER_MAX_FACES = 300_000


def _b64(a: np.ndarray, dtype: str) -> dict:
    a = np.ascontiguousarray(a, dtype=np.dtype(dtype))
    code = {"<f4": "f4", "<u4": "u4", "<u2": "u2", "|i1": "i1"}[a.dtype.str]
    return {"dtype": code, "b64": base64.b64encode(a.tobytes()).decode("ascii")}


def _edge_scale(mesh: Mesh) -> float:
    """Mean half-edge length (the mean edge length on a closed mesh; no sort, so fast)."""
    V, F = mesh.V, mesh.F
    if len(F) == 0:
        return 0.0
    return float(np.mean([np.linalg.norm(V[F[:, a]] - V[F[:, b]], axis=1).mean() for a, b in ((0, 1), (1, 2), (2, 0))]))


def _mesh_block(mesh: Mesh, *, kind=None, error=None) -> dict:
    n, m = mesh.n_vertices, mesh.n_faces
    block = {
        "n": n,
        "m": m,
        # component-major: x..., y..., z... and i..., j..., k...
        "V": _b64(mesh.V.T.ravel(), "<f4"),
        "F": _b64(mesh.F.T.ravel(), "<u2" if n <= 65535 else "<u4"),
    }
    if kind is not None:
        block["kind"] = _b64(kind, "i1")
        block["kind_counts"] = np.bincount(np.asarray(kind, np.int64), minlength=len(KIND_NAMES)).tolist()
    if error is not None:
        e = np.asarray(error, dtype=np.float64)
        fin = e[np.isfinite(e)]
        block["err"] = _b64(np.where(np.isfinite(e), e, np.nan), "<f4")
        block["err_stats"] = ({"mean": float(fin.mean()), "p95": float(np.percentile(fin, 95)),
                               "max": float(fin.max()), "n": int(fin.size)} if fin.size else None)
    return block


#: Longest side of the texture image embedded in ``viewer.html`` (the atlas is downscaled to it) and its JPEG quality.
VIEWER_TEXTURE_SIDE = 2048
VIEWER_TEXTURE_QUALITY = 85


def texture_block(uv, image, n_faces: int, *, side: int = VIEWER_TEXTURE_SIDE,
                  quality: int = VIEWER_TEXTURE_QUALITY) -> dict:
    """The ``"texture"`` entry of the viewer payload: corner UVs as ``uint16`` and the atlas as a JPEG data URI.

    The page draws every triangle with unshared corners already (for its
    per-face region colours), so the texture coordinates travel per face
    corner, in face order (``u0 v0 u1 v1 u2 v2`` per face, ``v`` up as in the
    OBJ), quantised to 1/65535 (1/16 texel of a 4096 atlas): 12 bytes per
    face, less than the seam-split per-vertex layout
    (:func:`facelift.texture.atlas.per_vertex_uv`: 4 bytes per corner index
    plus the split vertices).  The atlas is downscaled (area filter) to at
    most ``side`` texels and stored as a JPEG of ``quality``, so the page
    grows by about a megabyte, not by the 4096-texel PNG.
    """
    import io as _io

    import cv2
    from PIL import Image

    uv = np.asarray(uv, dtype=np.float64)
    if uv.shape != (n_faces, 3, 2):
        raise InputError(f"write_viewer: texture uv has shape {uv.shape}, expected ({n_faces}, 3, 2) (one per face corner)")
    img = np.asarray(image)
    if img.ndim != 3 or img.shape[2] not in (3, 4) or img.dtype != np.uint8 or min(img.shape[:2]) < 1:
        raise InputError(f"write_viewer: texture image must be (h, w, 3) uint8, got {img.shape} {img.dtype}")
    img = np.ascontiguousarray(img[:, :, :3])
    h, w = img.shape[:2]
    k = min(1.0, side / max(h, w))
    if k < 1.0:
        img = cv2.resize(img, (max(1, round(w * k)), max(1, round(h * k))), interpolation=cv2.INTER_AREA)
    buf = _io.BytesIO()
    Image.fromarray(img).save(buf, format="JPEG", quality=int(quality))
    q = np.round(np.clip(np.nan_to_num(uv, nan=0.0), 0.0, 1.0) * 65535).astype(np.uint16)
    return {"uv": _b64(q.ravel(), "<u2"), "width": int(img.shape[1]), "height": int(img.shape[0]),
            "atlas": [int(w), int(h)],
            "jpeg": "data:image/jpeg;base64," + base64.b64encode(buf.getvalue()).decode("ascii")}


def _check_inputs(after, before, face_kind, landmarks, error_after, error_before):
    if not isinstance(after, Mesh):
        raise TypeError("write_viewer: after must be a facelift.geometry.mesh.Mesh")
    if after.n_faces == 0:
        raise InputError("write_viewer: the result mesh 'after' has no faces")
    if before is not None and not isinstance(before, Mesh):
        raise TypeError("write_viewer: before must be a facelift.geometry.mesh.Mesh or None")
    if before is not None and before.n_faces == 0:
        raise InputError("write_viewer: the input mesh 'before' has no faces")
    if face_kind is not None:
        k = np.asarray(face_kind)
        if k.shape != (after.n_faces,):
            raise InputError(f"write_viewer: face_kind has shape {k.shape}, expected ({after.n_faces},) (one per result face)")
        if k.size and (k.min() < 0 or k.max() >= len(KIND_NAMES)):
            bad = int(np.flatnonzero((k < 0) | (k >= len(KIND_NAMES)))[0])
            raise InputError(f"write_viewer: face_kind of face {bad} is {int(k[bad])}, expected 0..{len(KIND_NAMES) - 1}")
    if error_after is not None and np.shape(error_after) != (after.n_vertices,):
        raise InputError(f"write_viewer: error_after has shape {np.shape(error_after)}, expected ({after.n_vertices},)")
    if error_before is not None:
        if before is None:
            raise InputError("write_viewer: error_before given without a 'before' mesh")
        if np.shape(error_before) != (before.n_vertices,):
            raise InputError(f"write_viewer: error_before has shape {np.shape(error_before)}, expected ({before.n_vertices},)")
    for name, p in (landmarks or {}).items():
        if np.shape(p) != (3,) or not np.all(np.isfinite(np.asarray(p, float))):
            raise InputError(f"write_viewer: landmark '{name}' must be a finite (3,) position, got {p!r}")


def _view_dir(up, front, azimuth_deg: float, elevation_deg: float) -> np.ndarray:
    """Unit direction from the target towards the camera (the turntable of the page)."""
    side = np.cross(up, front)
    a, e = np.radians(azimuth_deg), np.radians(elevation_deg)
    return np.cos(e) * (np.cos(a) * front + np.sin(a) * side) + np.sin(e) * up


def _frame(points: np.ndarray, *, up, front, azimuth: float, elevation: float, margin: float = 0.06,
           aspect: float = 1.6) -> dict:
    """A camera of the page (target, distance, azimuth, elevation) that frames ``points``.

    The target is the bounding-box centre; the distance is the smallest at
    which every point projects inside the image shrunk by ``margin`` on each
    side, for the page's vertical field of view and a typical ``aspect``
    (width / height) of the browser window.
    """
    c = 0.5 * (points.min(0) + points.max(0))
    d = _view_dir(up, front, azimuth, elevation)
    z = -d
    x = np.cross(z, up)
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    Q = points - c
    qx, qy, qz = Q @ x, Q @ y, Q @ z
    half_h = (1.0 - 2 * margin) * np.tan(np.radians(VIEWER_FOV_DEG) / 2)
    half_w = half_h * aspect
    dist = max(float(np.max(np.abs(qx) / half_w - qz)), float(np.max(np.abs(qy) / half_h - qz)),
               float(np.max(-qz)) + 1e-9, 1e-9)
    return {"target": c.tolist(), "dist": dist, "azimuth": float(azimuth), "elevation": float(elevation)}


def _hex(rgb) -> str:
    return "%02x%02x%02x" % tuple(int(round(255 * float(np.clip(v, 0, 1)))) for v in rgb)


def viewer_payload(*, after: Mesh, before: Mesh | None = None, face_kind=None, landmarks=None,
                   error_after=None, error_before=None, title: str = "facelift", up=None, front=None,
                   max_faces: int = VIEWER_MAX_FACES, texture=None, error_max_mm: float | None = None) -> dict:
    """The JSON document embedded in ``viewer.html`` (see :func:`write_viewer`).

    A mesh of more than ``max_faces`` faces is coarsened away from the face
    (:func:`facelift.viz.decimate.decimate_away_from`; the face and twice its
    size around it kept exactly), so the page stays small whatever the body.

    Holds the meshes (base64 typed arrays), the control points (lifted by
    0.6 mean edge along the nearest vertex normal, so that their markers sit
    on the skin rather than half inside it, with that normal for the
    facing test of labels and hover), the world ``up`` and ``front``, and the
    two initial cameras ``face`` and ``body`` (target, distance, azimuth,
    elevation), and with ``texture`` (``{"uv": (m, 3, 2), "image": (h, w, 3)
    uint8}``, the result's corner UVs and atlas) its :func:`texture_block`.
    A coarsened result has no texture in the page (its faces are new):
    ``"texture"`` is then ``{"dropped": reason}``.  ``error_max_mm``: the top
    of the error colour scale (default :func:`error_range` of the errors);
    ``facelift eval`` gives the heat map figure's, so the two agree.
    """
    _check_inputs(after, before, face_kind, landmarks, error_after, error_before)
    tex = None if texture is None else texture_block(texture["uv"], texture["image"], after.n_faces)
    full = {"after": after.n_faces, "before": None if before is None else before.n_faces}
    if tex is not None and after.n_faces > max_faces:
        tex = {"dropped": f"the result ({after.n_faces:,} triangles) is coarsened for the viewer; "
                          "textured.obj has the texture"}
    if after.n_faces > max_faces or (before is not None and before.n_faces > max_faces):
        # for looking, not for the data: a big body is coarsened away from the face (result.ply keeps it all)
        centre, radius = face_sphere(after, face_kind)
        after, face_kind, error_after = decimate_away_from(after, centre, radius, max_faces, face_kind=face_kind,
                                                           vertex_values=error_after)
        if before is not None:
            before, _, error_before = decimate_away_from(before, centre, radius, max_faces,
                                                         vertex_values=error_before)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    kind = None if face_kind is None else np.asarray(face_kind).astype(np.int8)
    front = default_front(after, kind, up) if front is None else np.asarray(front, dtype=np.float64)
    front = front - up * (front @ up)
    if np.linalg.norm(front) < 1e-12:
        raise InputError("write_viewer: front is parallel to up")
    front = front / np.linalg.norm(front)

    meshes = [after] + ([before] if before is not None else [])
    allV = np.concatenate([m.V for m in meshes])
    lo, hi = allV.min(0), allV.max(0)
    cams = {"body": _frame(after.V, up=up, front=front, azimuth=20.0, elevation=5.0)}
    if kind is not None and np.any(kind > 0):
        P = after.V[np.unique(after.F[kind > 0])]
        cams["face"] = _frame(P, up=up, front=front, azimuth=25.0, elevation=6.0, margin=0.12, aspect=1.0)
    else:
        cams["face"] = dict(cams["body"])

    cps = None
    if landmarks:
        from scipy.spatial import cKDTree

        names = [str(k) for k in landmarks]
        X = np.array([np.asarray(landmarks[k], float) for k in landmarks])
        vn = vertex_normals(after.V, after.F)
        _, nearest = cKDTree(after.V).query(X)
        N = vn[nearest]
        edge = _edge_scale(after)
        Xs = X + 0.6 * edge * N
        # bias_m: the markers are depth-tested against the mesh, pulled this far towards the eye (viewer.js)
        cps = {"names": names, "X": _b64(Xs.T.ravel(), "<f4"), "N": _b64(N.T.ravel(), "<f4"),
               "xyz_mm": np.round(X * 1000.0, 1).tolist(), "bias_m": float(edge)}

    has_err = error_after is not None or error_before is not None
    emax = float(error_max_mm) if error_max_mm else error_range(error_after, error_before)
    blocks = {"after": _mesh_block(after, kind=kind, error=error_after),
              "before": None if before is None else _mesh_block(before, error=error_before)}
    for k, b in blocks.items():
        if b is not None and b["m"] != full[k]:
            b["m_full"] = int(full[k])  # the page says the mesh it shows is coarsened
    return {
        "title": str(title),
        "after": blocks["after"],
        "before": blocks["before"],
        "cps": cps,
        "kinds": {"names": list(KIND_NAMES), "colors": list(KIND_COLORS)},
        "error": None if not has_err else {
            "max_mm": emax,
            "ticks": error_ticks(emax),
            "lut": "".join(_hex(c) for c in error_colormap(64)),
            "none_color": NO_ERROR_COLOR,
        },
        "up": up.tolist(),
        "front": front.tolist(),
        "scene": {"center": (0.5 * (lo + hi)).tolist(), "radius": 0.5 * float(np.linalg.norm(hi - lo))},
        "fov_deg": VIEWER_FOV_DEG,
        "cameras": cams,
        "texture": tex,
    }


# ---------------------------------------------------------------- page

def _script_safe_json(doc: dict) -> str:
    """JSON for a ``<script type="application/json">`` element: ``<``, ``>`` and ``&`` as ``\\u`` escapes.

    The text can then never close the element or open a comment, whatever
    the names in it (a control point called ``</script>`` stays data), and
    ``JSON.parse`` gives the same document back.
    """
    text = json.dumps(doc, separators=(",", ":"), allow_nan=False)
    return text.replace("<", "\\u003c").replace(">", "\\u003e").replace("&", "\\u0026")


def render_page(payload: dict) -> str:
    """``viewer.html`` for a :func:`viewer_payload` document.

    The page is the package-data template ``static/viewer.html`` (rendered
    by jinja2 with autoescape: the title is escaped) with ``static/viewer.css``
    and ``static/viewer.js`` inlined and the payload as script-safe JSON, so
    the written file is self-contained.
    """
    from markupsafe import Markup

    from facelift import __version__
    from facelift.viz.templating import inline_asset, template

    return template("static", "viewer.html").render(
        title=str(payload["title"]), version=__version__,
        css=Markup(inline_asset("static", "viewer.css", closing="</style")),
        script=Markup(inline_asset("static", "viewer.js", closing="</script")),
        data=Markup(_script_safe_json(payload)))


def write_viewer(path, *, after: Mesh, before: Mesh | None = None, face_kind=None, landmarks=None,
                 error_after=None, error_before=None, title: str = "facelift", up=None, front=None,
                 texture=None, morphs=None, error_max_mm: float | None = None) -> Path:
    """Write a self-contained interactive ``viewer.html`` (opens from disk, no network).

    Parameters
    ----------
    path : output file (written atomically: a temporary file, then ``os.replace``)
    after : Mesh
        The result (body with the new face), ``n`` vertices, ``m`` faces.
    before : Mesh, optional
        The input body, shown by the "Input body" toggle.
    face_kind : (m,) int, optional
        Region of every result face: 0 body, 1 mask, 2 bridge, 3 hole fill.
    landmarks : dict of str -> (3,) float, optional
        Control-point positions (metres), shown as markers named on hover.
    error_after : (n,) float, optional
        Distance of each result vertex to the ground truth, **millimetres**
        (NaN where undefined, e.g. away from the face: drawn grey).
    error_before : (n_before,) float, optional
        The same for the input body's vertices.
    title : str
        Page title (e.g. the case name).
    up : (3,) float, optional
        World up (default ``+z``); the turntable orbits about it.
    front : (3,) float, optional
        Direction the face looks to (default: :func:`default_front`).
    texture : dict, optional
        ``{"uv": (m, 3, 2) float, "image": (h, w, 3) uint8}``: texture
        coordinates of every result face corner (``v`` up) and the atlas
        (:func:`facelift.api.texture_output`); the page then has a
        "Texture" colour mode (key T), shown first.
    morphs : blendshapes, optional
        The result's expressions (:class:`facelift.animation.blendshapes.Blendshapes`, metres): the page
        then has an "Expressions" panel of sliders (:func:`morph_block`).
    error_max_mm : float, optional
        Top of the error colour scale (default: :func:`error_range` of the errors).

    Returns
    -------
    Path of the written file.

    Notes
    -----
    The page needs WebGL 2 and nothing else.  It exposes
    ``window.faceliftViewer`` (``state``, ``set({...})``, ``setCamera``,
    ``controlPoints``, ``screenOf(name)``, ``frames()``) and sets
    ``document.body.dataset.ready`` once the first frame is drawn and
    ``document.body.dataset.state`` (JSON) after every toggle.
    """
    from facelift.io.atomic import atomic_write_text

    payload = viewer_payload(after=after, before=before, face_kind=face_kind, landmarks=landmarks,
                             error_after=error_after, error_before=error_before, title=title, up=up, front=front,
                             texture=texture, error_max_mm=error_max_mm)
    if morphs is not None:
        payload["morphs"] = morph_block(morphs, payload)
    return atomic_write_text(path, render_page(payload))


# ---------------------------------------------------------------- expressions (issue 15)

#: the sliders the "Expressions" panel shows first (the other ARKit targets follow, in a list)
MORPH_KEY_TARGETS = ("jawOpen", "mouthSmileLeft", "mouthSmileRight", "eyeBlinkLeft", "eyeBlinkRight", "browInnerUp",
                     "mouthPucker", "mouthClose")


def morph_block(blendshapes, payload: dict) -> dict:
    """The payload's ``morphs``: each target's sparse deltas for the viewer's sliders.

    ``{"names": [...], "key": [names shown first], "count": [k per target], "index": u4 (sum k,),
    "delta": f4 (sum k, 3) row-major}`` (metres, the result's vertices in order); the page adds
    ``sum_t w_t D_t`` to the result's vertices and recomputes its normals as a slider moves.  A result
    the page shows coarsened (its vertices are new) gets ``{"dropped": reason}`` instead.
    """
    after = payload.get("after") or {}
    if after.get("m_full"):
        return {"dropped": f"the result ({after['m_full']:,} triangles) is coarsened for the viewer; "
                           "result.glb and `facelift animate` have the expressions"}
    if int(blendshapes.n_vertices) != int(after.get("n", -1)):
        raise InputError(f"write_viewer: morphs: {blendshapes.n_vertices} vertices, the result has {after.get('n')}")
    names = [str(n) for n in blendshapes.names]
    order = [n for n in MORPH_KEY_TARGETS if n in names] + [n for n in names if n not in MORPH_KEY_TARGETS]
    idx = [np.asarray(blendshapes.index[n], np.int64) for n in order]
    dl = [np.asarray(blendshapes.delta[n], np.float64).reshape(-1, 3) for n in order]
    index = np.concatenate(idx) if idx else np.zeros(0, np.int64)
    delta = np.concatenate(dl) if dl else np.zeros((0, 3))
    return {"names": order, "key": [n for n in MORPH_KEY_TARGETS if n in names], "count": [len(i) for i in idx],
            "index": _b64(index, "<u4"), "delta": _b64(delta.ravel(), "<f4")}


def _morphs_on_disk(outdir: Path, n_vertices: int):
    """The blendshapes of a run that shows its expressions (``rig.npz`` of the same result, and ``result.glb`` or
    ``fig_expressions.png``: ``run --format glb``, ``facelift animate``), else None."""
    from facelift.animation.rig import RIG_FILE, read_rig
    from facelift.viz.expressions import FIGURE

    shown = (outdir / "result.glb").is_file() or (outdir / FIGURE).is_file()
    if not (shown and (outdir / RIG_FILE).is_file()):
        return None
    try:
        bs = read_rig(outdir / RIG_FILE).blendshapes
    except InputError:
        return None
    return bs if bs.n_vertices == n_vertices else None


# ---------------------------------------------------------------- open

def _load_landmarks(path: Path, V: np.ndarray) -> dict:
    """``landmarks.json`` -> {name: (3,)}; accepts positions or vertex indices.

    Accepted layouts: ``{name: [x, y, z]}``, ``{name: index}``,
    ``{name: {"position": [...]} or {"vertex": i}}``, and any of these under
    a top-level ``"landmarks"`` or ``"cps"`` key.
    """
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read landmarks ({e})") from None
    if isinstance(doc, dict):
        for key in ("landmarks", "cps", "control_points"):
            if isinstance(doc.get(key), (dict, list)):
                doc = doc[key]
                break
    if isinstance(doc, list):  # [{"name":..., "position"/"vertex": ...}, ...]
        doc = {d.get("name", str(i)): d for i, d in enumerate(doc) if isinstance(d, dict)}
    if not isinstance(doc, dict):
        raise InputError(f"{path}: expected an object of control points")
    out = {}
    for name, val in doc.items():
        if isinstance(val, dict):
            val = val.get("position", val.get("xyz", val.get("vertex", val.get("index"))))
        if isinstance(val, (int, np.integer)) and not isinstance(val, bool):
            if not 0 <= val < len(V):
                raise InputError(f"{path}: control point '{name}' names vertex {val}, outside 0..{len(V) - 1}")
            out[str(name)] = V[int(val)]
        elif isinstance(val, (list, tuple)) and len(val) == 3:
            out[str(name)] = np.asarray(val, dtype=np.float64)
        else:
            raise InputError(f"{path}: control point '{name}' is neither a position [x, y, z] nor a vertex index")
    return out


def _first(outdir: Path, names) -> Path | None:
    for n in names:
        p = outdir / n
        if p.is_file():
            return p
    return None


def _read_json(path: Path) -> dict:
    if not path.is_file():
        return {}
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError) as e:
        raise InputError(f"{path}: cannot read JSON ({e})") from None
    return doc if isinstance(doc, dict) else {}


def read_obj_corner_uv(path, F: np.ndarray) -> np.ndarray | None:
    """``(m, 3, 2)`` texture coordinates of a textured OBJ's face corners, or None when its faces are not ``F``.

    Reads the ``vt`` and ``f v/vt`` lines that
    :func:`facelift.io.textured.write_textured_obj` writes (one triangle per
    ``f`` line); an OBJ of other faces (a stale texture) gives None; faces after ``F``'s (the eyeballs
    of a rigged run) are ignored.
    """
    lines = Path(path).read_text().splitlines()
    vt_lines = [ln[3:] for ln in lines if ln.startswith("vt ")]
    f_lines = [ln[2:] for ln in lines if ln.startswith("f ")]
    F = np.asarray(F, dtype=np.int64)
    if not vt_lines or len(f_lines) < len(F):
        return None
    f_lines = f_lines[:len(F)]  # faces after the result's: the rig's eyeballs `facelift texture` appends
    try:
        vt = np.array(" ".join(vt_lines).split(), dtype=np.float64).reshape(-1, 2)
        idx = np.array(" ".join(f_lines).replace("/", " ").split(), dtype=np.int64)
    except ValueError:  # vt with w, or faces without texture indices / with normals
        return None
    if idx.size != 6 * len(F):
        return None
    idx = idx.reshape(-1, 3, 2) - 1
    if not np.array_equal(idx[:, :, 0], F):
        return None
    ft = idx[:, :, 1]
    if ft.min() < 0 or ft.max() >= len(vt):
        return None
    return vt[ft]


def _texture_on_disk(outdir: Path, F: np.ndarray) -> dict | None:
    """``textured.obj`` + ``textured.png`` of a run folder as :func:`write_viewer`'s ``texture``, if they fit ``F``."""
    obj, png = outdir / "textured.obj", outdir / "textured.png"
    if not (obj.is_file() and png.is_file()):
        return None
    uv = read_obj_corner_uv(obj, F)
    if uv is None:
        return None
    from PIL import Image

    with Image.open(png) as im:
        image = np.asarray(im.convert("RGB"))
    return {"uv": uv, "image": image}


def rebuild_viewer(outdir, *, error_after=None, error_before=None, title: str | None = None,
                   texture=None, error_max_mm: float | None = None) -> Path:
    """(Re)write ``outdir/viewer.html`` from the files of a ``facelift run`` output folder.

    Reads ``result.ply`` (required), ``landmarks.json``, ``input_body.ply``,
    ``face_kind.npy``, ``report.json`` (units, ``place.up``) and, when the
    run is textured, ``textured.obj`` + ``textured.png``; meshes and
    landmark positions are converted from the run's units to metres.  Use it
    from ``facelift eval`` to add the error heat maps.

    Parameters
    ----------
    outdir : the output folder
    error_after : (n,) float mm per ``result.ply`` vertex, optional (NaN: no value)
    error_before : (n_body,) float mm per ``input_body.ply`` vertex, optional
    title : page title (default: the case folder's name, else the output folder's)
    texture : ``{"uv", "image"}`` as :func:`write_viewer` takes, optional
        (default: read back from ``textured.obj`` + ``textured.png`` when they fit ``result.ply``)
    error_max_mm : top of the error colour scale, optional (:func:`write_viewer`)

    Returns
    -------
    Path of ``viewer.html``.
    """
    from facelift.geometry.units import UNITS
    from facelift.io.meshes import read_mesh

    outdir = Path(outdir)
    res = _first(outdir, ("result.ply", "result.obj", "result.glb"))
    if res is None:
        raise InputError(f"{outdir}: no viewer.html and no result.ply to build one from (is this a `facelift run` output folder?)")
    rep = _read_json(outdir / "report.json")
    lm_doc = _read_json(outdir / "landmarks.json")
    units = rep.get("units") or lm_doc.get("units") or "m"
    if units not in UNITS:
        raise InputError(f"{outdir / 'report.json'}: unknown units '{units}' (use {', '.join(UNITS)})")
    scale = UNITS[units]
    after = read_mesh(res, drop_unreferenced=False)
    after = after.with_(V=after.V * scale)
    landmarks = None
    if (outdir / "landmarks.json").is_file():
        landmarks = {n: np.asarray(x) * scale for n, x in _load_landmarks(outdir / "landmarks.json", after.V / scale).items()}
    before_p = _first(outdir, ("input_body.ply", "body.ply", "before.ply"))
    before = read_mesh(before_p, drop_unreferenced=False) if before_p else None
    if before is not None:
        before = before.with_(V=before.V * scale)
    kind = None
    kp = outdir / "face_kind.npy"
    if kp.is_file():
        k = np.load(kp)
        kind = k if k.shape == (after.n_faces,) else None
    up = (rep.get("place") or {}).get("up") if isinstance(rep.get("place"), dict) else None
    up = np.asarray(up, dtype=np.float64) if up is not None and np.shape(up) == (3,) else None
    if title is None:
        case = str(rep.get("case") or "")
        title = Path(case).parent.name if case else outdir.resolve().name
    return write_viewer(outdir / "viewer.html", after=after, before=before, face_kind=kind, landmarks=landmarks,
                        error_after=error_after, error_before=error_before if before is not None else None,
                        title=title, up=up, error_max_mm=error_max_mm,
                        texture=texture if texture is not None else _texture_on_disk(outdir, after.F),
                        morphs=_morphs_on_disk(outdir, after.n_vertices))


#: Flags for headless Chromium (measured: WebGL 2 through SwiftShader, no GPU, no network, no profile state).
CHROMIUM_FLAGS = ("--headless", "--no-sandbox", "--disable-gpu", "--disable-background-networking",
                  "--disable-component-update", "--disable-sync", "--no-first-run")


def _chromium() -> tuple[str, str]:
    import shutil

    chrome = next((p for p in (shutil.which("chromium"), shutil.which("chromium-browser"), "/usr/bin/chromium")
                   if p and Path(p).is_file()), None)
    driver = next((p for p in (shutil.which("chromedriver"), "/usr/bin/chromedriver") if p and Path(p).is_file()), None)
    if chrome is None or driver is None:
        from facelift.errors import EnvironmentProblem

        raise EnvironmentProblem("screenshots of the viewer need headless Chromium: apt-get install chromium chromium-driver")
    return chrome, driver


def screenshot(html, png, *, size=(1280, 800), state: dict | None = None, hover: str | None = None,
               scale: float = 1.0, timeout: float = 30.0) -> Path:
    """Save a PNG of a viewer page as headless Chromium draws it (for docs and reports).

    Parameters
    ----------
    html : a ``viewer.html``
    png : output PNG (written atomically)
    size : browser window (w, h) in CSS pixels
    state : toggles to apply first, e.g. ``{"wire": True, "mesh": "before", "color": "error", "labels": True}``
    hover : a control-point name to hover (shows its tooltip)
    scale : device pixel ratio (2 gives a sharper picture)

    Needs the Debian packages ``chromium`` and ``chromium-driver`` and the
    PyPI package ``selenium`` (raises :class:`facelift.errors.EnvironmentProblem`).
    """
    import tempfile
    import time

    from facelift.errors import EnvironmentProblem
    from facelift.io.atomic import atomic_write_bytes

    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
        from selenium.webdriver.common.action_chains import ActionChains
    except ImportError as e:
        raise EnvironmentProblem(f"screenshots of the viewer need selenium ({e}): pip install selenium") from e
    chrome, driver = _chromium()
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for a in CHROMIUM_FLAGS + (f"--window-size={int(size[0])},{int(size[1])}", f"--force-device-scale-factor={scale}"):
        opts.add_argument(a)
    with tempfile.TemporaryDirectory(prefix="facelift-chromium-") as profile:
        opts.add_argument(f"--user-data-dir={profile}")
        d = webdriver.Chrome(service=Service(driver), options=opts)
        try:
            d.get(Path(html).resolve().as_uri())
            iw, ih = d.execute_script("return [window.innerWidth, window.innerHeight]")
            if (iw, ih) != (int(size[0]), int(size[1])):  # the window size counts the (invisible) browser frame
                d.set_window_size(2 * int(size[0]) - iw, 2 * int(size[1]) - ih)

            def settle(after):
                t0 = time.monotonic()
                while time.monotonic() - t0 < timeout:
                    st = d.execute_script("var b = document.body; return b ? [b.dataset.ready || '', +(b.dataset.frame || 0), b.dataset.quality || ''] : null")
                    if st and st[0] == "1" and st[1] > after and st[2] == "full":
                        return st[1]
                    time.sleep(0.05)
                raise EnvironmentProblem(f"{html}: the viewer drew no frame within {timeout} s in headless Chromium")

            f = settle(0)
            t0 = time.monotonic()  # a textured page decodes its atlas after the first frame, then redraws
            while (d.execute_script("var v = window.faceliftViewer; return !!v && v.textured && !v.textureReady()")
                   and time.monotonic() - t0 < timeout):
                time.sleep(0.05)
            if d.execute_script("return !!(window.faceliftViewer && window.faceliftViewer.textured)"):
                f = d.execute_script("window.faceliftViewer.set({}); return +document.body.dataset.frame")
                f = settle(f)
            if state:
                d.execute_script("window.faceliftViewer.set(arguments[0])", state)
                f = settle(f)
            if hover:
                p = d.execute_script("return window.faceliftViewer.screenOf(arguments[0])", hover)
                if p is None:
                    raise InputError(f"{html}: no control point named '{hover}'")
                c = d.find_element("id", "gl")
                sz = c.size
                ActionChains(d).move_to_element_with_offset(c, int(p["x"] - sz["width"] / 2),
                                                            int(p["y"] - sz["height"] / 2)).perform()
                time.sleep(0.3)
                settle(f - 1)
            data = d.get_screenshot_as_png()
        finally:
            d.quit()
    return atomic_write_bytes(png, data)


def _has_browser() -> bool:
    if sys.platform in ("darwin", "win32"):
        return True
    if os.environ.get("BROWSER"):
        return True
    if not (os.environ.get("DISPLAY") or os.environ.get("WAYLAND_DISPLAY")):
        return False
    try:
        webbrowser.get()
        return True
    except webbrowser.Error:
        return False


def open_viewer(outdir_or_html, *, browser: bool = True) -> Path:
    """Open a run's ``viewer.html`` in the browser (``facelift view OUTDIR``).

    Parameters
    ----------
    outdir_or_html : a ``facelift run`` output folder or an HTML file
    browser : open it with :mod:`webbrowser` when a browser is available;
        otherwise (or with ``browser=False``) only return the path, which the
        CLI prints.

    If the folder has no ``viewer.html`` but has ``result.ply`` (and
    optionally ``landmarks.json``, ``input_body.ply``/``body.ply``,
    ``face_kind.npy``), the viewer is built first.

    Returns
    -------
    Path of the viewer file (absolute).
    """
    p = Path(outdir_or_html).expanduser()
    if p.is_dir():
        html = p / "viewer.html"
        if not html.is_file():
            html = rebuild_viewer(p)
    elif p.is_file():
        html = p
    else:
        raise InputError(f"{p}: no such folder or file")
    html = html.resolve()
    if browser and _has_browser():
        webbrowser.open(html.as_uri())
    return html
