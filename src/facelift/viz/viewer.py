"""The interactive viewer: one self-contained ``viewer.html`` per run.

The page shows the result (the body with the new face) in the browser:
orbit (drag), zoom (wheel), pan (right or shift drag), a before/after toggle
(result or input body), a wireframe toggle, control-point markers whose names
show on hover, region colours (body, mask, bridge, hole fill) and, when
ground truth was given, the error heat map in millimetres with a colour bar.

It works offline and from disk, with no JavaScript library at all: the page
carries its own small WebGL 2 renderer (about 27 kB of script, written here),
so nothing is fetched at view time and nothing has to be vendored at install
time.  A general plotting library was tried first (plotly.js, 4.8 MB inlined):
at 150k triangles in Chromium's software WebGL (SwiftShader) it needed 9 s to
open and 2-45 s per toggle, because every toggle re-converts every trace; the
hand-written renderer uploads each mesh once and a toggle only re-draws.

Mesh arrays are embedded as base64 little-endian typed arrays (float32
positions, uint16/uint32 indices, int8 face kinds, float32 errors) in a
``<script type="application/json">`` element: for a closed mesh about 17
bytes per triangle with 16-bit indices (up to 65535 vertices) and 25 with
32-bit ones, so a 150k-triangle result is about 3.8 MB (and its input body
comes on top).

The region colours and the error colour map are shared with
:mod:`facelift.viz.report` (:data:`KIND_COLORS`, :func:`error_colormap`,
:func:`error_range`), so the viewer and the PNG figures agree.
"""

from __future__ import annotations

import base64
import html as _html
import json
import os
import sys
import webbrowser
from pathlib import Path

import numpy as np

from facelift.errors import InputError
from facelift.geometry.mesh import Mesh, face_normals, vertex_normals
from facelift.surgery.kinds import FaceKind

__all__ = [
    "write_viewer",
    "open_viewer",
    "rebuild_viewer",
    "screenshot",
    "viewer_payload",
    "KIND_NAMES",
    "KIND_COLORS",
    "ERROR_CMAP",
    "NO_ERROR_COLOR",
    "error_colormap",
    "error_range",
    "error_ticks",
    "default_front",
    "hex_to_rgb",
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


def error_range(*errors) -> float:
    """Upper end of the error colour scale (mm) shared by several error arrays.

    The 99th percentile of all finite values, rounded up to a "nice" number
    (1, 1.5, 2, 2.5, 3, 4, 5, 6 or 8 times a power of ten), so that a few
    outliers do not wash out the map.  Returns 1.0 when there is no finite value.
    """
    vals = [np.asarray(e, dtype=np.float64).ravel() for e in errors if e is not None]
    vals = np.concatenate(vals) if vals else np.zeros(0)
    vals = vals[np.isfinite(vals)]
    if vals.size == 0:
        return 1.0
    hi = float(np.percentile(np.abs(vals), 99.0))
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
                   error_after=None, error_before=None, title: str = "facelift", up=None, front=None) -> dict:
    """The JSON document embedded in ``viewer.html`` (see :func:`write_viewer`).

    Holds the meshes (base64 typed arrays), the control points (lifted by
    0.6 mean edge along the nearest vertex normal, so that their markers sit
    on the skin rather than half inside it, with that normal for the
    facing test of labels and hover), the world ``up`` and ``front``, and the
    two initial cameras ``face`` and ``body`` (target, distance, azimuth,
    elevation).
    """
    _check_inputs(after, before, face_kind, landmarks, error_after, error_before)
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
        Xs = X + 0.6 * _edge_scale(after) * N
        cps = {"names": names, "X": _b64(Xs.T.ravel(), "<f4"), "N": _b64(N.T.ravel(), "<f4"),
               "xyz_mm": np.round(X * 1000.0, 1).tolist()}

    has_err = error_after is not None or error_before is not None
    emax = error_range(error_after, error_before)
    lut = error_colormap(64)
    return {
        "title": str(title),
        "after": _mesh_block(after, kind=kind, error=error_after),
        "before": None if before is None else _mesh_block(before, error=error_before),
        "cps": cps,
        "kinds": {"names": list(KIND_NAMES), "colors": list(KIND_COLORS)},
        "error": None if not has_err else {
            "max_mm": emax,
            "ticks": error_ticks(emax),
            "lut": "".join(_hex(c) for c in lut),
            "none_color": NO_ERROR_COLOR,
        },
        "up": up.tolist(),
        "front": front.tolist(),
        "scene": {"center": (0.5 * (lo + hi)).tolist(), "radius": 0.5 * float(np.linalg.norm(hi - lo))},
        "fov_deg": VIEWER_FOV_DEG,
        "cameras": cams,
    }


# ---------------------------------------------------------------- page

_PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="facelift __VERSION__">
<title>__TITLE__ · facelift viewer</title>
<link rel="icon" href="data:,">
<style>
:root { --panel:#ffffff; --ink:#1f2328; --muted:#656d76; --line:#d0d7de; --accent:#1f6feb; }
* { box-sizing: border-box; }
html, body { margin:0; height:100%; color:var(--ink); background:#e9ecf0;
  font: 14px/1.4 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif; }
body { display:flex; flex-direction:column; }
header { display:flex; align-items:baseline; gap:14px; padding:10px 16px; background:var(--panel);
  border-bottom:1px solid var(--line); }
header h1 { font-size:17px; margin:0; font-weight:600; }
header .brand { color:var(--accent); font-weight:700; letter-spacing:.02em; }
header .stats { color:var(--muted); font-size:13px; margin-left:auto; }
#toolbar { display:flex; flex-wrap:wrap; gap:8px 20px; align-items:center; padding:7px 16px;
  background:var(--panel); border-bottom:1px solid var(--line); }
.group { display:flex; align-items:center; gap:6px; }
.group > .label { color:var(--muted); font-size:11px; text-transform:uppercase; letter-spacing:.06em; margin-right:3px; }
.seg { display:inline-flex; border:1px solid var(--line); border-radius:6px; overflow:hidden; }
.seg button, button.toggle { font:inherit; font-size:13px; padding:4px 11px; border:0; background:#f6f8fa;
  color:var(--ink); cursor:pointer; }
.seg button + button { border-left:1px solid var(--line); }
button.toggle { border:1px solid var(--line); border-radius:6px; }
button[aria-pressed="true"] { background:var(--accent) !important; color:#fff !important; }
button:hover:not(:disabled) { background:#eaeef2; }
button:disabled { color:#a8aeb5; cursor:not-allowed; }
button:focus-visible { outline:2px solid var(--accent); outline-offset:1px; }
kbd { font: 11px ui-monospace, monospace; border:1px solid var(--line); border-bottom-width:2px; border-radius:3px; padding:0 3px; background:#f6f8fa; }
#main { position:relative; flex:1; min-height:0; overflow:hidden;
  background: radial-gradient(ellipse at 50% 40%, #fbfcfd 0%, #eceff3 55%, #d9dee4 100%); }
#gl { position:absolute; inset:0; width:100%; height:100%; display:block; touch-action:none; cursor:grab; }
#gl.dragging { cursor:grabbing; }
.overlay { position:absolute; pointer-events:none; }
#legend { left:14px; bottom:14px; background:rgba(255,255,255,.92); border:1px solid var(--line);
  border-radius:8px; padding:8px 11px; font-size:13px; }
#legend .item { display:flex; align-items:center; gap:7px; }
#legend .sw { width:13px; height:13px; border-radius:3px; border:1px solid rgba(0,0,0,.25); }
#legend .title { font-weight:600; margin-bottom:3px; }
#legend .n { color:var(--muted); }
#colorbar { right:18px; top:50%; transform:translateY(-50%); display:none; align-items:stretch; gap:6px;
  background:rgba(255,255,255,.92); border:1px solid var(--line); border-radius:8px; padding:10px 10px 10px 12px; }
#colorbar .bar { width:16px; height:240px; border:1px solid rgba(0,0,0,.3); }
#colorbar .ticks { position:relative; width:34px; font-size:12px; }
#colorbar .ticks span { position:absolute; left:0; transform:translateY(-50%); white-space:nowrap; }
#colorbar .cbtitle { writing-mode:vertical-rl; transform:rotate(180deg); font-size:12px; color:var(--muted); text-align:center; }
#hint { right:12px; bottom:10px; color:var(--muted); font-size:12px; text-align:right; background:rgba(255,255,255,.72);
  border-radius:6px; padding:3px 8px; }
#tip { display:none; background:#fff; border:1px solid #e8384f; border-radius:6px; padding:4px 8px; font-size:13px;
  box-shadow:0 2px 8px rgba(0,0,0,.15); white-space:nowrap; z-index:5; }
#tip.surface { border-color:var(--line); }
#tip .sub { color:var(--muted); font-size:12px; }
#labels { inset:0; }
#labels span { position:absolute; transform:translate(-50%, -135%); font-size:11px; white-space:nowrap; color:#1f2328;
  background:rgba(255,255,255,.8); border-radius:3px; padding:0 3px; }
#status { left:50%; top:45%; transform:translate(-50%,-50%); color:var(--muted); font-size:15px; }
#status.error { color:#b42318; font-weight:600; }
</style>
</head>
<body>
<header>
  <span class="brand">facelift</span>
  <h1 id="title">__TITLE__</h1>
  <span class="stats" id="stats"></span>
</header>
<div id="toolbar">
  <div class="group"><span class="label">Mesh</span>
    <div class="seg" role="group" aria-label="mesh">
      <button id="btn-after" aria-pressed="true" title="the result: body with the new face (B)">Result</button>
      <button id="btn-before" aria-pressed="false" title="the input visual-hull body (B)">Input body</button>
    </div></div>
  <div class="group"><span class="label">Colour</span>
    <div class="seg" role="group" aria-label="colour">
      <button id="btn-regions" aria-pressed="true" title="body, mask, bridge and hole fill in distinct colours (E)">Regions</button>
      <button id="btn-error" aria-pressed="false" title="distance to the ground truth in mm (E)">Error (mm)</button>
    </div></div>
  <div class="group"><span class="label">Show</span>
    <button class="toggle" id="btn-wire" aria-pressed="false" title="draw the triangle edges (W)">Wireframe</button>
    <button class="toggle" id="btn-cps" aria-pressed="true" title="control-point markers; hover one for its name (C)">Control points</button>
    <button class="toggle" id="btn-labels" aria-pressed="false" title="write every control point's name (N)">Names</button>
  </div>
  <div class="group"><span class="label">View</span>
    <div class="seg" role="group" aria-label="view">
      <button id="btn-view-face" title="frame the face (F)">Face</button>
      <button id="btn-view-body" title="frame the whole body (A)">Whole body</button>
    </div></div>
</div>
<div id="main">
  <canvas id="gl" aria-label="3D view of the mesh"></canvas>
  <div id="labels" class="overlay"></div>
  <div id="status" class="overlay">loading…</div>
  <div id="legend" class="overlay"></div>
  <div id="colorbar" class="overlay"><div class="cbtitle">error to ground truth (mm)</div><div class="bar"></div><div class="ticks"></div></div>
  <div id="tip" class="overlay"></div>
  <div id="hint" class="overlay">drag: orbit · wheel: zoom · right or shift drag: pan · double-click: centre here<br>
    <kbd>B</kbd> before/after · <kbd>W</kbd> wireframe · <kbd>E</kbd> error · <kbd>C</kbd> points · <kbd>N</kbd> names · <kbd>F</kbd>/<kbd>A</kbd> face/body</div>
</div>
<script id="facelift-data" type="application/json">__DATA__</script>
<script>
__SCRIPT__
</script>
</body>
</html>
"""

_SCRIPT = r"""
(function () {
"use strict";
function $(id) { return document.getElementById(id); }
function fail(msg) {
  var s = $("status"); s.textContent = msg; s.className = "overlay error"; s.style.display = "";
  console.error("facelift viewer: " + msg);
}
var D = JSON.parse($("facelift-data").textContent);
var canvas = $("gl");
var gl = canvas.getContext("webgl2", { antialias: false, alpha: true, premultipliedAlpha: true });
if (!gl) { fail("this viewer needs WebGL 2: enable hardware acceleration or use a current browser"); return; }

// ------------------------------------------------------------------ data
var TYPES = { f4: Float32Array, u4: Uint32Array, u2: Uint16Array, i1: Int8Array };
function decode(o) {
  if (!o) return null;
  var s = atob(o.b64), n = s.length, u = new Uint8Array(n);
  for (var i = 0; i < n; i++) u[i] = s.charCodeAt(i);
  return new TYPES[o.dtype](u.buffer);
}
function hexRGB(h) { h = h.replace("#", ""); return [parseInt(h.substr(0, 2), 16), parseInt(h.substr(2, 2), 16), parseInt(h.substr(4, 2), 16)]; }
var KIND_RGB = D.kinds.colors.map(hexRGB);
var LUT = [];
if (D.error) for (var t = 0; t < D.error.lut.length; t += 6) LUT.push(hexRGB(D.error.lut.substr(t, 6)));
var NONE_RGB = D.error ? hexRGB(D.error.none_color) : [154, 160, 166];

function loadMesh(b) {
  if (!b) return null;
  var n = b.n, m = b.m, V = decode(b.V), F = decode(b.F), kind = decode(b.kind), err = decode(b.err);
  var X = V.subarray(0, n), Y = V.subarray(n, 2 * n), Z = V.subarray(2 * n, 3 * n);
  var I = F.subarray(0, m), J = F.subarray(m, 2 * m), K = F.subarray(2 * m, 3 * m);
  // area-weighted vertex normals
  var N = new Float32Array(3 * n);
  for (var f = 0; f < m; f++) {
    var a = I[f], bb = J[f], c = K[f];
    var ux = X[bb] - X[a], uy = Y[bb] - Y[a], uz = Z[bb] - Z[a], vx = X[c] - X[a], vy = Y[c] - Y[a], vz = Z[c] - Z[a];
    var cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
    N[3 * a] += cx; N[3 * a + 1] += cy; N[3 * a + 2] += cz;
    N[3 * bb] += cx; N[3 * bb + 1] += cy; N[3 * bb + 2] += cz;
    N[3 * c] += cx; N[3 * c + 1] += cy; N[3 * c + 2] += cz;
  }
  // unshared corners: per-face colours and barycentrics need them
  var pos = new Float32Array(9 * m), nrm = new Float32Array(9 * m), bary = new Uint8Array(9 * m);
  var colR = new Uint8Array(9 * m), colE = err ? new Uint8Array(9 * m) : null;
  var L = LUT.length - 1, hi = D.error ? D.error.max_mm : 1;
  for (var g = 0; g < m; g++) {
    var kc = kind ? KIND_RGB[kind[g]] : KIND_RGB[0];
    var corners = [I[g], J[g], K[g]];
    for (var q = 0; q < 3; q++) {
      var v = corners[q], o = 9 * g + 3 * q;
      pos[o] = X[v]; pos[o + 1] = Y[v]; pos[o + 2] = Z[v];
      var nx = N[3 * v], ny = N[3 * v + 1], nz = N[3 * v + 2], l = Math.sqrt(nx * nx + ny * ny + nz * nz) || 1;
      nrm[o] = nx / l; nrm[o + 1] = ny / l; nrm[o + 2] = nz / l;
      bary[o + q] = 255;
      colR[o] = kc[0]; colR[o + 1] = kc[1]; colR[o + 2] = kc[2];
      if (colE) {
        var e = err[v], ec = (e === e) ? LUT[Math.round(Math.max(0, Math.min(1, e / hi)) * L)] : NONE_RGB;
        colE[o] = ec[0]; colE[o + 1] = ec[1]; colE[o + 2] = ec[2];
      }
    }
  }
  return { n: n, m: m, X: X, Y: Y, Z: Z, I: I, J: J, K: K, kind: kind, err: err, kindCounts: b.kind_counts || null,
           errStats: b.err_stats || null, pos: pos, nrm: nrm, bary: bary, colR: colR, colE: colE };
}
var M = { after: loadMesh(D.after), before: loadMesh(D.before) };
var CP = null;
if (D.cps) {
  var cx_ = decode(D.cps.X), cn_ = decode(D.cps.N), nc = D.cps.names.length;
  CP = { names: D.cps.names, mm: D.cps.xyz_mm, n: nc, X: [], N: [], pos: new Float32Array(3 * nc) };
  for (var p = 0; p < nc; p++) {
    CP.X.push([cx_[p], cx_[nc + p], cx_[2 * nc + p]]); CP.N.push([cn_[p], cn_[nc + p], cn_[2 * nc + p]]);
    CP.pos[3 * p] = cx_[p]; CP.pos[3 * p + 1] = cx_[nc + p]; CP.pos[3 * p + 2] = cx_[2 * nc + p];
  }
}
var hasError = !!(D.error && ((M.after && M.after.err) || (M.before && M.before.err)));
var state = { mesh: "after", color: "regions", wire: false, cps: !!CP, labels: false };

// ------------------------------------------------------------------ GL
function shader(type, src) {
  var s = gl.createShader(type); gl.shaderSource(s, src); gl.compileShader(s);
  if (!gl.getShaderParameter(s, gl.COMPILE_STATUS)) throw new Error(gl.getShaderInfoLog(s));
  return s;
}
function program(vs, fs, attribs) {
  var p = gl.createProgram();
  gl.attachShader(p, shader(gl.VERTEX_SHADER, vs)); gl.attachShader(p, shader(gl.FRAGMENT_SHADER, fs));
  attribs.forEach(function (a, i) { gl.bindAttribLocation(p, i, a); });
  gl.linkProgram(p);
  if (!gl.getProgramParameter(p, gl.LINK_STATUS)) throw new Error(gl.getProgramInfoLog(p));
  var u = {}, nu = gl.getProgramParameter(p, gl.ACTIVE_UNIFORMS);
  for (var i = 0; i < nu; i++) { var info = gl.getActiveUniform(p, i); u[info.name] = gl.getUniformLocation(p, info.name); }
  return { p: p, u: u };
}
var MESH_VS = "#version 300 es\n" +
  "uniform mat4 uView, uProj;\n" +
  "in vec3 aPos; in vec3 aNrm; in vec3 aCol; in vec3 aBary;\n" +
  "out vec3 vNrm; out vec3 vCol; out vec3 vBary; out vec3 vEye;\n" +
  "void main() { vec4 e = uView * vec4(aPos, 1.0); vEye = e.xyz; vNrm = mat3(uView) * aNrm;\n" +
  "  vCol = aCol; vBary = aBary; gl_Position = uProj * e; }\n";
var MESH_FS = "#version 300 es\nprecision highp float;\n" +
  "uniform int uWire; uniform vec3 uWireCol;\n" +
  "in vec3 vNrm; in vec3 vCol; in vec3 vBary; in vec3 vEye; out vec4 o;\n" +
  "void main() {\n" +
  "  vec3 n = normalize(vNrm), v = normalize(-vEye);\n" +
  "  if (dot(n, v) < 0.0) n = -n;\n" +
  "  vec3 L1 = normalize(vec3(-0.45, 0.6, 1.0)), L2 = normalize(vec3(0.7, -0.15, 0.5));\n" +
  "  float d = 0.68 * max(dot(n, L1), 0.0) + 0.22 * max(dot(n, L2), 0.0);\n" +
  "  float s = 0.10 * pow(max(dot(n, normalize(L1 + v)), 0.0), 48.0);\n" +
  "  vec3 c = vCol * (0.30 + d) + vec3(s);\n" +
  "  if (uWire == 1) {\n" +
  "    vec3 w = fwidth(vBary); vec3 a = smoothstep(vec3(0.0), 1.3 * w, vBary);\n" +
  "    float edge = 1.0 - min(min(a.x, a.y), a.z);\n" +
  "    c = mix(c, uWireCol, 0.8 * edge);\n" +
  "  }\n" +
  "  o = vec4(clamp(c, 0.0, 1.0), 1.0);\n" +
  "}\n";
var PICK_VS = "#version 300 es\nuniform mat4 uView, uProj; in vec3 aPos; flat out int vId;\n" +
  "void main() { vId = gl_VertexID / 3; gl_Position = uProj * uView * vec4(aPos, 1.0); }\n";
var PICK_FS = "#version 300 es\nprecision highp float; flat in int vId; out vec4 o;\n" +
  "void main() { o = vec4(float(vId & 255), float((vId >> 8) & 255), float((vId >> 16) & 255), 255.0) / 255.0; }\n";
var CP_VS = "#version 300 es\nuniform mat4 uView, uProj; uniform float uSize; uniform int uHot; in vec3 aPos; flat out int vHot;\n" +
  "void main() { vHot = gl_VertexID == uHot ? 1 : 0; gl_Position = uProj * uView * vec4(aPos, 1.0);\n" +
  "  gl_Position.z -= 0.0005 * gl_Position.w; gl_PointSize = uSize * (vHot == 1 ? 1.5 : 1.0); }\n";
var CP_FS = "#version 300 es\nprecision highp float; flat in int vHot; out vec4 o;\n" +
  "void main() { vec2 q = 2.0 * gl_PointCoord - 1.0; float r = length(q); if (r > 1.0) discard;\n" +
  "  vec3 red = vHot == 1 ? vec3(1.0, 0.78, 0.1) : vec3(0.91, 0.22, 0.31);\n" +
  "  o = vec4(r > 0.62 ? vec3(1.0) : red, 1.0); }\n";

var progMesh, progPick, progCP;
try {
  progMesh = program(MESH_VS, MESH_FS, ["aPos", "aNrm", "aCol", "aBary"]);
  progPick = program(PICK_VS, PICK_FS, ["aPos"]);
  progCP = program(CP_VS, CP_FS, ["aPos"]);
} catch (e) { fail("cannot compile the shaders: " + e.message); return; }

function buffer(data) { var b = gl.createBuffer(); gl.bindBuffer(gl.ARRAY_BUFFER, b); gl.bufferData(gl.ARRAY_BUFFER, data, gl.STATIC_DRAW); return b; }
function vao(attrs) {
  var a = gl.createVertexArray(); gl.bindVertexArray(a);
  attrs.forEach(function (s, i) {
    if (!s) return;
    gl.bindBuffer(gl.ARRAY_BUFFER, s.buf); gl.enableVertexAttribArray(i);
    gl.vertexAttribPointer(i, 3, s.type, s.norm, 0, 0);
  });
  gl.bindVertexArray(null);
  return a;
}
["after", "before"].forEach(function (key) {
  var m = M[key];
  if (!m) return;
  var P = { buf: buffer(m.pos), type: gl.FLOAT, norm: false }, Nn = { buf: buffer(m.nrm), type: gl.FLOAT, norm: false };
  var B = { buf: buffer(m.bary), type: gl.UNSIGNED_BYTE, norm: true };
  m.vaoR = vao([P, Nn, { buf: buffer(m.colR), type: gl.UNSIGNED_BYTE, norm: true }, B]);
  m.vaoE = m.colE ? vao([P, Nn, { buf: buffer(m.colE), type: gl.UNSIGNED_BYTE, norm: true }, B]) : null;
  m.vaoP = vao([P]);
  m.pos = m.nrm = m.bary = m.colR = m.colE = null;  // on the GPU now
});
var cpVao = CP ? vao([{ buf: buffer(CP.pos), type: gl.FLOAT, norm: false }]) : null;

// ------------------------------------------------------------------ camera (turntable about "up")
function sub3(a, b) { return [a[0] - b[0], a[1] - b[1], a[2] - b[2]]; }
function add3(a, b) { return [a[0] + b[0], a[1] + b[1], a[2] + b[2]]; }
function scale3(a, s) { return [a[0] * s, a[1] * s, a[2] * s]; }
function dot3(a, b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }
function cross3(a, b) { return [a[1] * b[2] - a[2] * b[1], a[2] * b[0] - a[0] * b[2], a[0] * b[1] - a[1] * b[0]]; }
function unit3(a) { var l = Math.sqrt(dot3(a, a)) || 1; return scale3(a, 1 / l); }
var UP = unit3(D.up), FRONT = unit3(D.front), SIDE = cross3(UP, FRONT);
var FOV = D.fov_deg * Math.PI / 180, R = D.scene.radius;
var cam = {};
function setCamera(which) {
  var c = D.cameras[which];
  cam = { target: c.target.slice(), dist: c.dist, az: c.azimuth * Math.PI / 180, el: c.elevation * Math.PI / 180 };
  redraw();
}
function camDir() {
  var ce = Math.cos(cam.el);
  return add3(add3(scale3(FRONT, ce * Math.cos(cam.az)), scale3(SIDE, ce * Math.sin(cam.az))), scale3(UP, Math.sin(cam.el)));
}
function eyePos() { return add3(cam.target, scale3(camDir(), cam.dist)); }
function basis() {  // camera right, up, back (world)
  var z = camDir(), x = unit3(cross3(UP, z)), y = cross3(z, x);
  return [x, y, z];
}
function matrices(w, h) {
  var b = basis(), x = b[0], y = b[1], z = b[2], e = eyePos();
  var view = new Float32Array([x[0], y[0], z[0], 0, x[1], y[1], z[1], 0, x[2], y[2], z[2], 0,
                               -dot3(x, e), -dot3(y, e), -dot3(z, e), 1]);
  var dc = dot3(sub3(D.scene.center, e), scale3(z, -1));  // depth of the scene centre
  var near = Math.max(1e-4 * R, Math.min(cam.dist * 0.05, dc - 1.5 * R)), far = dc + 1.5 * R;
  var f = 1 / Math.tan(FOV / 2), a = w / h, nf = 1 / (near - far);
  var proj = new Float32Array([f / a, 0, 0, 0, 0, f, 0, 0, 0, 0, (far + near) * nf, -1, 0, 0, 2 * far * near * nf, 0]);
  return { view: view, proj: proj, eye: e };
}
function project(mx, p) {  // world -> CSS pixels in the canvas, or null behind the camera
  var v = mx.view, P = mx.proj;
  var ex = v[0] * p[0] + v[4] * p[1] + v[8] * p[2] + v[12], ey = v[1] * p[0] + v[5] * p[1] + v[9] * p[2] + v[13],
      ez = v[2] * p[0] + v[6] * p[1] + v[10] * p[2] + v[14];
  if (ez >= 0) return null;
  var cx = P[0] * ex, cy = P[5] * ey, w = -ez;
  return [(cx / w * 0.5 + 0.5) * canvas.clientWidth, (0.5 - cy / w * 0.5) * canvas.clientHeight];
}

// ------------------------------------------------------------------ drawing
// Frames are drawn on demand into an offscreen target, then blitted to the canvas.  On a software
// renderer (SwiftShader, llvmpipe) a frame while the user drags is drawn at half resolution without
// multisampling (a few fps instead of one), and the full-quality frame (4x MSAA) follows when the
// pointer rests.
var dbg = gl.getExtension("WEBGL_debug_renderer_info");
var RENDERER = String(gl.getParameter(dbg ? dbg.UNMASKED_RENDERER_WEBGL : gl.RENDERER));
var SOFTWARE = /swiftshader|llvmpipe|softpipe|software|basic render/i.test(RENDERER);
var SAMPLES = Math.min(4, gl.getParameter(gl.MAX_SAMPLES) || 0);
var frames = 0, pending = false, hot = -1, lastMx = null, lastInput = 0, settleTimer = null;
function redraw() { if (!pending) { pending = true; requestAnimationFrame(draw); } }
function touched() {  // called on every orbit / pan / zoom step and toggle
  lastInput = performance.now();
  redraw();
}
function resize() {
  var dpr = Math.min(window.devicePixelRatio || 1, 2);
  var w = Math.max(1, Math.round(canvas.clientWidth * dpr)), h = Math.max(1, Math.round(canvas.clientHeight * dpr));
  if (canvas.width !== w || canvas.height !== h) { canvas.width = w; canvas.height = h; }
  return dpr;
}
var targets = {};
function target(key, w, h, samples) {
  var t = targets[key];
  if (t && t.w === w && t.h === h) return t;
  if (t) { gl.deleteFramebuffer(t.fbo); gl.deleteRenderbuffer(t.c); gl.deleteRenderbuffer(t.d); }
  var fbo = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, fbo);
  function rb(fmt, att) {
    var r = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, r);
    if (samples > 1) gl.renderbufferStorageMultisample(gl.RENDERBUFFER, samples, fmt, w, h);
    else gl.renderbufferStorage(gl.RENDERBUFFER, fmt, w, h);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, att, gl.RENDERBUFFER, r);
    return r;
  }
  t = targets[key] = { fbo: fbo, c: rb(gl.RGBA8, gl.COLOR_ATTACHMENT0), d: rb(gl.DEPTH_COMPONENT24, gl.DEPTH_ATTACHMENT), w: w, h: h };
  gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return t;
}
function surfaceMode() { return state.color === "error" && M[state.mesh].vaoE ? "error" : "regions"; }
function draw() {
  pending = false;
  var dpr = resize(), W = canvas.width, H = canvas.height, mesh = M[state.mesh];
  // quality: 0 half resolution (dragging), 1 full resolution, 2 full resolution with multisampling
  var since = performance.now() - lastInput, level = 2;
  if (SOFTWARE) {
    level = drag || since < 200 ? 0 : since < 700 ? 1 : 2;
    clearTimeout(settleTimer);
    if (level < 2) settleTimer = setTimeout(redraw, (level === 0 ? 220 : 720) - since);
  }
  var fast = level === 0;
  var w = fast ? Math.max(1, Math.round(W / (2 * dpr))) : W, h = fast ? Math.max(1, Math.round(H / (2 * dpr))) : H;
  var tg = target("q" + level, w, h, level === 2 ? SAMPLES : 0);
  var mx = matrices(W, H); lastMx = mx;
  gl.bindFramebuffer(gl.FRAMEBUFFER, tg.fbo);
  gl.viewport(0, 0, w, h);
  gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.enable(gl.DEPTH_TEST); gl.depthFunc(gl.LEQUAL); gl.disable(gl.CULL_FACE);
  gl.useProgram(progMesh.p);
  gl.uniformMatrix4fv(progMesh.u.uView, false, mx.view); gl.uniformMatrix4fv(progMesh.u.uProj, false, mx.proj);
  gl.uniform1i(progMesh.u.uWire, state.wire ? 1 : 0); gl.uniform3f(progMesh.u.uWireCol, 0.12, 0.14, 0.17);
  gl.bindVertexArray(surfaceMode() === "error" ? mesh.vaoE : mesh.vaoR);
  gl.drawArrays(gl.TRIANGLES, 0, 3 * mesh.m);
  if (CP && state.cps) {
    gl.useProgram(progCP.p);
    gl.uniformMatrix4fv(progCP.u.uView, false, mx.view); gl.uniformMatrix4fv(progCP.u.uProj, false, mx.proj);
    gl.uniform1f(progCP.u.uSize, 10 * dpr * w / W); gl.uniform1i(progCP.u.uHot, hot);
    gl.bindVertexArray(cpVao); gl.drawArrays(gl.POINTS, 0, CP.n);
  }
  gl.bindVertexArray(null);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, tg.fbo); gl.bindFramebuffer(gl.DRAW_FRAMEBUFFER, null);
  gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT);
  gl.blitFramebuffer(0, 0, w, h, 0, 0, W, H, gl.COLOR_BUFFER_BIT, fast ? gl.LINEAR : gl.NEAREST);
  gl.bindFramebuffer(gl.READ_FRAMEBUFFER, null);
  placeLabels(mx);
  frames++;
  document.body.dataset.frame = String(frames);
  document.body.dataset.quality = ["fast", "preview", "full"][level];
}
function facing(mx, i) { return dot3(CP.N[i], sub3(mx.eye, CP.X[i])) > 0; }
var labelEls = [];
function placeLabels(mx) {
  var box = $("labels");
  if (!CP) return;
  if (!labelEls.length) CP.names.forEach(function (n) { var s = document.createElement("span"); s.textContent = n; box.appendChild(s); labelEls.push(s); });
  var on = state.labels && state.cps;
  for (var i = 0; i < CP.n; i++) {
    var s = labelEls[i], p = on && facing(mx, i) ? project(mx, CP.X[i]) : null;
    if (!p) { s.style.display = "none"; continue; }
    s.style.display = ""; s.style.left = p[0] + "px"; s.style.top = p[1] + "px";
  }
}

// picking: the triangle under a pixel (ids in an offscreen colour buffer, one scissored pixel)
var pickFbo = null, pickW = 0, pickH = 0;
function pickTriangle(xCss, yCss) {
  var W = canvas.width, H = canvas.height, mesh = M[state.mesh], dpr = W / canvas.clientWidth;
  if (!pickFbo || pickW !== W || pickH !== H) {
    if (pickFbo) gl.deleteFramebuffer(pickFbo);
    pickFbo = gl.createFramebuffer(); gl.bindFramebuffer(gl.FRAMEBUFFER, pickFbo);
    var c = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, c); gl.renderbufferStorage(gl.RENDERBUFFER, gl.RGBA8, W, H);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.COLOR_ATTACHMENT0, gl.RENDERBUFFER, c);
    var d = gl.createRenderbuffer(); gl.bindRenderbuffer(gl.RENDERBUFFER, d); gl.renderbufferStorage(gl.RENDERBUFFER, gl.DEPTH_COMPONENT24, W, H);
    gl.framebufferRenderbuffer(gl.FRAMEBUFFER, gl.DEPTH_ATTACHMENT, gl.RENDERBUFFER, d);
    pickW = W; pickH = H;
  }
  var px = Math.floor(xCss * dpr), py = Math.floor(H - 1 - yCss * dpr);
  if (px < 0 || py < 0 || px >= W || py >= H) return -1;
  var mx = matrices(W, H);
  gl.bindFramebuffer(gl.FRAMEBUFFER, pickFbo); gl.viewport(0, 0, W, H);
  gl.enable(gl.SCISSOR_TEST); gl.scissor(px, py, 1, 1);
  gl.clearColor(0, 0, 0, 0); gl.clear(gl.COLOR_BUFFER_BIT | gl.DEPTH_BUFFER_BIT);
  gl.enable(gl.DEPTH_TEST);
  gl.useProgram(progPick.p);
  gl.uniformMatrix4fv(progPick.u.uView, false, mx.view); gl.uniformMatrix4fv(progPick.u.uProj, false, mx.proj);
  gl.bindVertexArray(mesh.vaoP); gl.drawArrays(gl.TRIANGLES, 0, 3 * mesh.m); gl.bindVertexArray(null);
  var px4 = new Uint8Array(4); gl.readPixels(px, py, 1, 1, gl.RGBA, gl.UNSIGNED_BYTE, px4);
  gl.disable(gl.SCISSOR_TEST); gl.bindFramebuffer(gl.FRAMEBUFFER, null);
  return px4[3] ? px4[0] + (px4[1] << 8) + (px4[2] << 16) : -1;
}

// ------------------------------------------------------------------ interaction
var drag = null;
canvas.addEventListener("contextmenu", function (e) { e.preventDefault(); });
canvas.addEventListener("pointerdown", function (e) {
  drag = { x: e.clientX, y: e.clientY, pan: e.button === 2 || e.button === 1 || e.shiftKey, moved: false };
  canvas.setPointerCapture(e.pointerId); canvas.classList.add("dragging"); hideTip();
});
canvas.addEventListener("pointerup", function (e) { drag = null; canvas.classList.remove("dragging"); touched(); });
canvas.addEventListener("pointermove", function (e) {
  var r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top;
  if (!drag) { hover(x, y); return; }
  var dx = e.clientX - drag.x, dy = e.clientY - drag.y;
  drag.x = e.clientX; drag.y = e.clientY; drag.moved = true;
  if (drag.pan) {
    var b = basis(), s = 2 * cam.dist * Math.tan(FOV / 2) / canvas.clientHeight;
    cam.target = add3(cam.target, add3(scale3(b[0], -dx * s), scale3(b[1], dy * s)));
  } else {
    cam.az -= dx * 0.008;
    cam.el = Math.max(-1.5, Math.min(1.5, cam.el + dy * 0.008));
  }
  touched();
});
canvas.addEventListener("wheel", function (e) {
  e.preventDefault();
  var k = e.deltaMode === 1 ? 0.05 : 0.0015;
  cam.dist = Math.max(0.005 * R, Math.min(20 * R, cam.dist * Math.exp(e.deltaY * k)));
  hideTip(); touched();
}, { passive: false });
canvas.addEventListener("dblclick", function (e) {
  var r = canvas.getBoundingClientRect(), x = e.clientX - r.left, y = e.clientY - r.top, t = pickTriangle(x, y);
  if (t < 0) return;
  var c = centroid(M[state.mesh], t);  // centre the orbit on the picked triangle
  cam.target = c; touched();
});
canvas.addEventListener("pointerleave", hideTip);
function centroid(m, t) {
  var a = m.I[t], b = m.J[t], c = m.K[t];
  return [(m.X[a] + m.X[b] + m.X[c]) / 3, (m.Y[a] + m.Y[b] + m.Y[c]) / 3, (m.Z[a] + m.Z[b] + m.Z[c]) / 3];
}
var tip = $("tip"), hoverTimer = null;
function hideTip() { tip.style.display = "none"; if (hot !== -1) { hot = -1; redraw(); } }
function showTip(x, y, html, cls) {
  tip.innerHTML = html; tip.className = "overlay " + (cls || ""); tip.style.display = "block";
  var w = canvas.clientWidth, tw = tip.offsetWidth;
  tip.style.left = Math.min(x + 14, w - tw - 6) + "px"; tip.style.top = Math.max(y - 34, 4) + "px";
}
function nearestCP(x, y) {
  if (!CP || !state.cps || !lastMx) return -1;
  var best = -1, bd = 11 * 11;
  for (var i = 0; i < CP.n; i++) {
    if (!facing(lastMx, i)) continue;
    var p = project(lastMx, CP.X[i]); if (!p) continue;
    var d = (p[0] - x) * (p[0] - x) + (p[1] - y) * (p[1] - y);
    if (d < bd) { bd = d; best = i; }
  }
  return best;
}
function hover(x, y) {
  var i = nearestCP(x, y);
  if (i >= 0) {
    var mm = CP.mm[i];
    showTip(x, y, "<b>" + CP.names[i] + "</b><div class='sub'>" + mm[0].toFixed(1) + ", " + mm[1].toFixed(1) + ", " + mm[2].toFixed(1) + " mm</div>", "cp");
    if (hot !== i) { hot = i; redraw(); }
    return;
  }
  if (hot !== -1) { hot = -1; redraw(); }
  tip.style.display = "none";
  clearTimeout(hoverTimer);
  hoverTimer = setTimeout(function () { surfaceTip(x, y); }, 120);  // pick only once the pointer rests
}
function surfaceTip(x, y) {
  if (drag) return;
  var t = pickTriangle(x, y), m = M[state.mesh];
  if (t < 0 || t >= m.m) return;
  var parts = [];
  if (m.kind) parts.push(D.kinds.names[m.kind[t]]);
  if (surfaceMode() === "error") {
    var s = 0, c = 0, vs = [m.I[t], m.J[t], m.K[t]];
    vs.forEach(function (v) { var e = m.err[v]; if (e === e) { s += e; c++; } });
    parts.push(c ? "error " + (s / c).toFixed(2) + " mm" : "no error value");
  }
  if (!parts.length) return;
  showTip(x, y, parts[0] + (parts[1] ? "<div class='sub'>" + parts[1] + "</div>" : "") + "<div class='sub'>triangle " + t + "</div>", "surface");
}

// ------------------------------------------------------------------ chrome
function press(id, on) { var b = $(id); if (b) b.setAttribute("aria-pressed", on ? "true" : "false"); }
function sync() {
  press("btn-after", state.mesh === "after"); press("btn-before", state.mesh === "before");
  press("btn-regions", state.color === "regions"); press("btn-error", state.color === "error");
  press("btn-wire", state.wire); press("btn-cps", state.cps); press("btn-labels", state.labels);
  var m = M[state.mesh], mode = surfaceMode(), html = "";
  if (mode === "regions" && m.kind) {
    html = '<div class="title">Regions</div>';
    D.kinds.names.forEach(function (name, k) {
      var cnt = m.kindCounts ? m.kindCounts[k] : 0;
      html += '<div class="item"><span class="sw" style="background:' + D.kinds.colors[k] + '"></span>' + name +
              ' <span class="n">' + cnt.toLocaleString("en-US") + ' tri</span></div>';
    });
  } else if (mode === "error" && m.errStats) {
    var s = m.errStats;
    html = '<div class="title">' + (state.mesh === "before" ? "Input body" : "Result") + ': error to ground truth</div>' +
           '<div>mean ' + s.mean.toFixed(2) + ' mm · p95 ' + s.p95.toFixed(2) + ' mm · max ' + s.max.toFixed(2) + ' mm</div>';
  } else {
    html = '<div class="title">' + (state.mesh === "before" ? "Input body" : "Result") + '</div>' +
           (state.color === "error" ? '<div class="n">no error values for this mesh</div>' : "");
  }
  $("legend").innerHTML = html;
  $("colorbar").style.display = mode === "error" ? "flex" : "none";
  $("stats").textContent = (state.mesh === "before" ? "input body: " : "result: ") + m.n.toLocaleString("en-US") + " vertices · " +
    m.m.toLocaleString("en-US") + " triangles" + (CP ? " · " + CP.n + " control points" : "");
  document.body.dataset.state = JSON.stringify(state);
}
function set(changes) {
  Object.keys(changes).forEach(function (k) { state[k] = changes[k]; });
  if (state.mesh === "before" && !M.before) state.mesh = "after";
  if (!CP) { state.cps = false; state.labels = false; }
  if (state.labels) state.cps = true;
  hideTip(); sync(); touched();
}
function bind(id, fn) { var b = $(id); b.addEventListener("click", function () { if (!b.disabled) set(fn()); }); }
bind("btn-after", function () { return { mesh: "after" }; });
bind("btn-before", function () { return { mesh: "before" }; });
bind("btn-regions", function () { return { color: "regions" }; });
bind("btn-error", function () { return { color: "error" }; });
bind("btn-wire", function () { return { wire: !state.wire }; });
bind("btn-cps", function () { return { cps: !state.cps, labels: state.cps ? false : state.labels }; });
bind("btn-labels", function () { return { labels: !state.labels }; });
$("btn-view-face").addEventListener("click", function () { setCamera("face"); });
$("btn-view-body").addEventListener("click", function () { setCamera("body"); });
window.addEventListener("keydown", function (e) {
  if (e.ctrlKey || e.metaKey || e.altKey) return;
  var k = e.key.toLowerCase();
  if (k === "b" && M.before) set({ mesh: state.mesh === "after" ? "before" : "after" });
  else if (k === "w") set({ wire: !state.wire });
  else if (k === "e" && hasError) set({ color: state.color === "error" ? "regions" : "error" });
  else if (k === "c" && CP) set({ cps: !state.cps, labels: false });
  else if (k === "n" && CP) set({ labels: !state.labels });
  else if (k === "f") setCamera("face");
  else if (k === "a") setCamera("body");
});
if (!M.before) { $("btn-before").disabled = true; $("btn-before").title = "no input body in this run"; }
if (!hasError) { $("btn-error").disabled = true; $("btn-error").title = "no ground truth: run `facelift eval` to get error maps"; }
if (!CP) { $("btn-cps").disabled = true; $("btn-labels").disabled = true; }
if (D.error) {
  var stops = LUT.map(function (c, i) { return "rgb(" + c.join(",") + ") " + (100 * i / (LUT.length - 1)).toFixed(1) + "%"; });
  document.querySelector("#colorbar .bar").style.background = "linear-gradient(to top, " + stops.join(", ") + ")";
  var ticks = document.querySelector("#colorbar .ticks"), hi = D.error.max_mm, tv = D.error.ticks;
  tv.forEach(function (val, q) {
    var s = document.createElement("span"); s.style.top = (100 * (1 - val / hi)) + "%";
    s.textContent = String(+val.toFixed(3)) + (q === tv.length - 1 ? "+" : "");
    ticks.appendChild(s);
  });
}
if (window.ResizeObserver) new ResizeObserver(redraw).observe(canvas); else window.addEventListener("resize", redraw);

// test and scripting hooks
window.faceliftViewer = {
  state: state, set: set, setCamera: setCamera, camera: function () { return cam; },
  frames: function () { return frames; },
  controlPoints: CP ? CP.names.slice() : [],
  screenOf: function (name) {  // CSS pixels in the canvas of a control point, and whether it faces the viewer
    var i = CP ? CP.names.indexOf(name) : -1; if (i < 0 || !lastMx) return null;
    var p = project(lastMx, CP.X[i]); return p ? { x: p[0], y: p[1], facing: facing(lastMx, i) } : null;
  },
  orbit: function (dAz, dEl) { cam.az += dAz; cam.el = Math.max(-1.5, Math.min(1.5, cam.el + dEl)); touched(); },
  pick: pickTriangle, renderer: RENDERER, software: SOFTWARE
};
$("status").style.display = "none";
setCamera("face");
sync();
requestAnimationFrame(function () { document.body.dataset.ready = "1"; });
})();
"""


def write_viewer(path, *, after: Mesh, before: Mesh | None = None, face_kind=None, landmarks=None,
                 error_after=None, error_before=None, title: str = "facelift", up=None, front=None) -> Path:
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
    from facelift import __version__
    from facelift.io.atomic import atomic_write_text

    payload = viewer_payload(after=after, before=before, face_kind=face_kind, landmarks=landmarks,
                             error_after=error_after, error_before=error_before, title=title, up=up, front=front)
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False).replace("</", "<\\/")
    page = (_PAGE.replace("__SCRIPT__", _SCRIPT, 1)
            .replace("__VERSION__", _html.escape(__version__))
            .replace("__TITLE__", _html.escape(str(title)))
            .replace("__DATA__", data, 1))
    return atomic_write_text(path, page)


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


def rebuild_viewer(outdir, *, error_after=None, error_before=None, title: str | None = None) -> Path:
    """(Re)write ``outdir/viewer.html`` from the files of a ``facelift run`` output folder.

    Reads ``result.ply`` (required), ``landmarks.json``, ``input_body.ply``,
    ``face_kind.npy`` and ``report.json`` (units, ``place.up``); meshes and
    landmark positions are converted from the run's units to metres.  Use it
    from ``facelift eval`` to add the error heat maps.

    Parameters
    ----------
    outdir : the output folder
    error_after : (n,) float mm per ``result.ply`` vertex, optional (NaN: no value)
    error_before : (n_body,) float mm per ``input_body.ply`` vertex, optional
    title : page title (default: the case folder's name, else the output folder's)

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
                        title=title, up=up)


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
