"""The interactive viewer: one self-contained ``viewer.html`` per run.

The page shows the result (the body with the new face) in the browser:
orbit (drag), zoom (wheel), pan (right drag), a before/after toggle (result
or input body), a wireframe toggle, control-point markers whose names show
on hover, region colours (body, mask, bridge, hole fill) and, when ground
truth was given, the error heat map in millimetres.

It works offline and from disk: the JavaScript library is plotly.js, taken
at write time from the ``plotly`` wheel installed with facelift
(:func:`plotly.offline.get_plotlyjs`) and inlined, never fetched from a CDN.
Mesh arrays are embedded as base64 little-endian typed arrays (float32
positions, uint16/uint32 indices, int8 face kinds, float32 errors), so a
150k-triangle result plus its body is a few megabytes on top of plotly.js
(about 4.8 MB).

The region colours and the error colour map are shared with
:mod:`facelift.report` (:data:`KIND_COLORS`, :func:`error_colormap`), so the
viewer and the PNG figures agree.
"""

from __future__ import annotations

import base64
import json
import os
import shutil
import sys
import webbrowser
from pathlib import Path

import numpy as np

from .errors import EnvironmentProblem, InputError
from .mesh import Mesh, face_areas, face_normals, mean_edge_length, vertex_normals

__all__ = [
    "write_viewer",
    "open_viewer",
    "viewer_payload",
    "KIND_NAMES",
    "KIND_COLORS",
    "ERROR_CMAP",
    "error_colormap",
    "error_range",
    "default_front",
]

#: Face kinds of a result mesh, in code order (0 body, 1 mask, 2 bridge, 3 hole fill).
KIND_NAMES = ("body", "mask", "bridge", "hole fill")
#: Region colours (sRGB hex) for the face kinds, shared by the viewer and the report.
KIND_COLORS = ("#c5c9cf", "#efb36c", "#2f7fc1", "#2ca25f")
#: The colour map of error heat maps (a matplotlib name; sampled into the viewer).
ERROR_CMAP = "turbo"
#: Colour of vertices without an error value (NaN), e.g. outside the face region.
NO_ERROR_COLOR = "#9aa0a6"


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
    (1, 2, 2.5 or 5 times a power of ten), so that a few outliers do not wash
    out the map.  Returns 1.0 when there is no finite value.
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
    for m in (1.0, 2.0, 2.5, 5.0, 10.0):
        if hi <= m * p * (1 + 1e-9):
            return float(m * p)
    return float(10 * p)  # pragma: no cover


def default_front(mesh: Mesh, face_kind: np.ndarray | None, up) -> np.ndarray:
    """The direction the face looks to (unit, orthogonal to ``up``).

    The area-weighted mean normal of the non-body faces (mask, bridge, fill)
    when ``face_kind`` marks any, else world ``-y`` (``+z`` for a y-up frame),
    the default of :func:`facelift.render.view_camera`.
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
    a = np.ascontiguousarray(a, dtype=np.dtype(dtype).newbyteorder("<"))
    return {"dtype": {"<f4": "f4", "<u4": "u4", "<u2": "u2", "|i1": "i1"}[a.dtype.str], "b64": base64.b64encode(a.tobytes()).decode("ascii")}


def _mesh_block(mesh: Mesh, *, kind=None, error=None) -> dict:
    n, m = mesh.n_vertices, mesh.n_faces
    idx = "<u2" if n <= 65535 else "<u4"
    block = {
        "n": n,
        "m": m,
        # component-major: x..., y..., z... (and i..., j..., k...), ready for plotly
        "V": _b64(mesh.V.T.ravel(), "<f4"),
        "F": _b64(mesh.F.T.ravel(), idx),
        "mean_edge": mean_edge_length(mesh.V, mesh.F),
    }
    if kind is not None:
        block["kind"] = _b64(kind, "i1")
        block["kind_counts"] = np.bincount(np.asarray(kind, np.int64), minlength=len(KIND_NAMES)).tolist()
    if error is not None:
        e = np.asarray(error, dtype=np.float64)
        fin = e[np.isfinite(e)]
        block["err"] = _b64(e, "<f4")
        block["err_stats"] = ({"mean": float(fin.mean()), "p95": float(np.percentile(fin, 95)), "max": float(fin.max())}
                              if fin.size else None)
    return block


def _check_inputs(after, before, face_kind, landmarks, error_after, error_before):
    if not isinstance(after, Mesh):
        raise TypeError("write_viewer: after must be a facelift.mesh.Mesh")
    if after.n_faces == 0:
        raise InputError("write_viewer: the result mesh 'after' has no faces")
    if before is not None and not isinstance(before, Mesh):
        raise TypeError("write_viewer: before must be a facelift.mesh.Mesh or None")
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


def viewer_payload(*, after: Mesh, before: Mesh | None = None, face_kind=None, landmarks=None,
                   error_after=None, error_before=None, title: str = "facelift", up=None, front=None) -> dict:
    """The JSON document embedded in ``viewer.html`` (see :func:`write_viewer`).

    Holds the meshes (base64 typed arrays), the control points (offset a
    little along the surface normal so that their markers sit on the skin
    rather than half inside it), the scene bounds and the initial cameras
    (``face`` and ``body``) in plotly's normalised scene units.
    """
    _check_inputs(after, before, face_kind, landmarks, error_after, error_before)
    up = np.array([0.0, 0.0, 1.0]) if up is None else np.asarray(up, dtype=np.float64)
    up = up / np.linalg.norm(up)
    kind = None if face_kind is None else np.asarray(face_kind).astype(np.int8)
    front = default_front(after, kind, up) if front is None else np.asarray(front, dtype=np.float64)
    front = front - up * (front @ up)
    front = front / np.linalg.norm(front)

    meshes = [after] + ([before] if before is not None else [])
    allV = np.concatenate([m.V for m in meshes])
    lo, hi = allV.min(0), allV.max(0)
    ext = float((hi - lo).max())
    pad = 0.02 * ext
    rng_lo, rng_hi = lo - pad, hi + pad
    R = float((rng_hi - rng_lo).max())
    mid = 0.5 * (rng_lo + rng_hi)

    def scene(x):  # world -> plotly scene units (the box spans aspect * [-0.5, 0.5])
        return (np.asarray(x, float) - mid) / R

    # framing: fovy of gl-plot3d is pi/4; keep a margin
    tan_half = np.tan(np.pi / 8)

    def cam(points, *, azimuth=25.0, elevation=8.0, margin=1.15):
        c = 0.5 * (points.min(0) + points.max(0))
        r = 0.5 * float(np.linalg.norm(points.max(0) - points.min(0)))
        side = np.cross(up, front)
        a, e = np.radians(azimuth), np.radians(elevation)
        d = np.cos(e) * (np.cos(a) * front + np.sin(a) * side) + np.sin(e) * up
        dist = margin * r / tan_half
        eye = c + d * dist
        ce, ee = scene(c), scene(eye)
        return {"center": dict(zip("xyz", map(float, ce))), "eye": dict(zip("xyz", map(float, ee))),
                "up": dict(zip("xyz", map(float, up)))}

    cams = {"body": cam(after.V, azimuth=20.0, elevation=5.0, margin=0.8)}
    if kind is not None and np.any(kind > 0):
        fv = np.unique(after.F[kind > 0])
        P = after.V[fv]
        c = 0.5 * (P.min(0) + P.max(0))
        r = 0.5 * float(np.linalg.norm(P.max(0) - P.min(0)))
        near = after.V[np.linalg.norm(after.V - c, axis=1) < 1.6 * r]  # the head around the face
        cams["face"] = cam(near, margin=0.75)
    else:
        cams["face"] = cams["body"]

    cps = None
    if landmarks:
        names = [str(k) for k in landmarks]
        X = np.array([np.asarray(landmarks[k], float) for k in landmarks])
        from scipy.spatial import cKDTree

        vn = vertex_normals(after.V, after.F)
        _, nearest = cKDTree(after.V).query(X)
        lift = 0.6 * mean_edge_length(after.V, after.F)
        Xs = X + lift * vn[nearest]
        cps = {"names": names, "X": _b64(Xs.T.ravel(), "<f4"), "xyz_mm": np.round(X * 1000.0, 1).tolist()}

    emax = error_range(error_after, error_before) if (error_after is not None or error_before is not None) else None
    lut = error_colormap(256)
    return {
        "title": str(title),
        "after": _mesh_block(after, kind=kind, error=error_after),
        "before": None if before is None else _mesh_block(before, error=error_before),
        "cps": cps,
        "kinds": {"names": list(KIND_NAMES), "colors": list(KIND_COLORS)},
        "error": None if emax is None else {
            "max_mm": emax,
            "colorscale": [[float(t), "#%02x%02x%02x" % tuple(int(round(255 * v)) for v in c)]
                           for t, c in zip(np.linspace(0, 1, 11), lut[np.linspace(0, 255, 11).astype(int)])],
            "lut": "".join("%02x%02x%02x" % tuple(int(round(255 * v)) for v in c) for c in lut),
            "none_color": NO_ERROR_COLOR,
        },
        "ranges": {"x": [float(rng_lo[0]), float(rng_hi[0])], "y": [float(rng_lo[1]), float(rng_hi[1])],
                   "z": [float(rng_lo[2]), float(rng_hi[2])]},
        "aspect": dict(zip("xyz", map(float, (rng_hi - rng_lo) / R))),
        "cameras": cams,
        "light": dict(zip("xyz", map(float, 1e5 * (front + 0.6 * up + 0.4 * np.cross(up, front))))),
    }


# ---------------------------------------------------------------- page

_PAGE = r"""<!DOCTYPE html>
<html lang="en">
<head>
<meta charset="utf-8">
<meta name="viewport" content="width=device-width, initial-scale=1">
<meta name="generator" content="facelift __VERSION__">
<title>__TITLE__ — facelift viewer</title>
<link rel="icon" href="data:,">
<style>
:root { --bg:#eef0f3; --panel:#ffffff; --ink:#1f2328; --muted:#656d76; --line:#d0d7de; --accent:#1f6feb; }
* { box-sizing: border-box; }
html, body { margin:0; height:100%; background:var(--bg); color:var(--ink);
  font: 14px/1.4 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif; }
body { display:flex; flex-direction:column; }
header { display:flex; align-items:baseline; gap:16px; padding:10px 16px; background:var(--panel);
  border-bottom:1px solid var(--line); }
header h1 { font-size:17px; margin:0; font-weight:600; }
header .brand { color:var(--accent); font-weight:700; letter-spacing:.02em; }
header .stats { color:var(--muted); font-size:13px; }
#toolbar { display:flex; flex-wrap:wrap; gap:10px 18px; align-items:center; padding:8px 16px;
  background:var(--panel); border-bottom:1px solid var(--line); }
.group { display:flex; align-items:center; gap:6px; }
.group > .label { color:var(--muted); font-size:12px; text-transform:uppercase; letter-spacing:.05em; margin-right:2px; }
.seg { display:inline-flex; border:1px solid var(--line); border-radius:6px; overflow:hidden; }
.seg button, button.toggle { font:inherit; font-size:13px; padding:4px 11px; border:0; background:#f6f8fa;
  color:var(--ink); cursor:pointer; }
.seg button + button { border-left:1px solid var(--line); }
button.toggle { border:1px solid var(--line); border-radius:6px; }
.seg button[aria-pressed="true"], button.toggle[aria-pressed="true"] { background:var(--accent); color:#fff; }
button:disabled { color:#aaa; cursor:default; }
button:focus-visible { outline:2px solid var(--accent); outline-offset:1px; }
#main { position:relative; flex:1; min-height:0; }
#plot { position:absolute; inset:0; }
#legend { position:absolute; left:14px; bottom:14px; background:rgba(255,255,255,.92); border:1px solid var(--line);
  border-radius:8px; padding:8px 10px; font-size:13px; pointer-events:none; }
#legend .item { display:flex; align-items:center; gap:7px; }
#legend .sw { width:14px; height:14px; border-radius:3px; border:1px solid rgba(0,0,0,.25); }
#legend .title { font-weight:600; margin-bottom:3px; }
#hint { position:absolute; right:14px; bottom:10px; color:var(--muted); font-size:12px; pointer-events:none; }
#status { position:absolute; left:50%; top:45%; transform:translate(-50%,-50%); color:var(--muted); font-size:15px; }
</style>
<script>
__PLOTLY__
</script>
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
      <button id="btn-after" aria-pressed="true" title="the result: body with the new face">Result</button>
      <button id="btn-before" aria-pressed="false" title="the input visual-hull body">Input body</button>
    </div></div>
  <div class="group"><span class="label">Colour</span>
    <div class="seg" role="group" aria-label="colour">
      <button id="btn-regions" aria-pressed="true" title="body, mask, bridge and hole fill in distinct colours">Regions</button>
      <button id="btn-error" aria-pressed="false" title="distance to the ground truth (mm)">Error (mm)</button>
    </div></div>
  <div class="group"><span class="label">Show</span>
    <button class="toggle" id="btn-wire" aria-pressed="false" title="draw the triangle edges">Wireframe</button>
    <button class="toggle" id="btn-cps" aria-pressed="true" title="control-point markers (hover for names)">Control points</button>
    <button class="toggle" id="btn-labels" aria-pressed="false" title="write the control-point names">Names</button>
  </div>
  <div class="group"><span class="label">View</span>
    <div class="seg" role="group" aria-label="view">
      <button id="btn-view-face" title="frame the face">Face</button>
      <button id="btn-view-body" title="frame the whole body">Whole body</button>
    </div></div>
</div>
<div id="main">
  <div id="plot"></div>
  <div id="status">loading…</div>
  <div id="legend"></div>
  <div id="hint">drag: orbit · wheel: zoom · right-drag: pan · hover a marker for its name</div>
</div>
<script id="facelift-data" type="application/json">__DATA__</script>
<script>
(function () {
"use strict";
var D = JSON.parse(document.getElementById("facelift-data").textContent);
var TYPES = { f4: Float32Array, u4: Uint32Array, u2: Uint16Array, i1: Int8Array };
function decode(o) {
  if (!o) return null;
  var s = atob(o.b64), n = s.length, u = new Uint8Array(n);
  for (var i = 0; i < n; i++) u[i] = s.charCodeAt(i);
  return new TYPES[o.dtype](u.buffer);
}
function load(b) {
  if (!b) return null;
  var n = b.n, m = b.m, V = decode(b.V), F = decode(b.F);
  return { n: n, m: m, x: V.subarray(0, n), y: V.subarray(n, 2 * n), z: V.subarray(2 * n, 3 * n),
           i: F.subarray(0, m), j: F.subarray(m, 2 * m), k: F.subarray(2 * m, 3 * m),
           kind: decode(b.kind), err: decode(b.err), meanEdge: b.mean_edge, errStats: b.err_stats || null,
           kindCounts: b.kind_counts || null };
}
var M = { after: load(D.after), before: load(D.before) };
var hasError = !!(D.error && ((M.after && M.after.err) || (M.before && M.before.err)));
var state = { mesh: "after", color: "regions", wire: false, cps: !!D.cps, labels: false };

// ---- colours
function faceColors(mesh) {
  var out = new Array(mesh.m), cols = D.kinds.colors, k = mesh.kind;
  for (var f = 0; f < mesh.m; f++) out[f] = cols[k[f]];
  return out;
}
function errorColors(mesh) {
  var lut = [], s = D.error.lut;
  for (var t = 0; t < s.length; t += 6) lut.push("#" + s.substr(t, 6));
  var out = new Array(mesh.n), e = mesh.err, hi = D.error.max_mm, L = lut.length - 1;
  for (var v = 0; v < mesh.n; v++) {
    var x = e[v];
    if (!(x === x)) { out[v] = D.error.none_color; continue; }
    var q = Math.round(Math.max(0, Math.min(1, x / hi)) * L);
    out[v] = lut[q];
  }
  return out;
}
var LIGHTING = { ambient: 0.42, diffuse: 0.72, specular: 0.12, roughness: 0.55, fresnel: 0.05 };
function meshTrace(mesh, role, colorMode) {
  var t = { type: "mesh3d", name: role, x: mesh.x, y: mesh.y, z: mesh.z, i: mesh.i, j: mesh.j, k: mesh.k,
            flatshading: false, lighting: LIGHTING, lightposition: D.light, showscale: false,
            hoverinfo: "skip", visible: false, meta: role };
  if (colorMode === "regions" && mesh.kind) t.facecolor = faceColors(mesh);
  else if (colorMode === "error") {
    t.vertexcolor = errorColors(mesh);
    var txt = new Array(mesh.n);
    for (var v = 0; v < mesh.n; v++) txt[v] = mesh.err[v] === mesh.err[v] ? mesh.err[v].toFixed(2) + " mm" : "no value";
    t.text = txt; t.hovertemplate = "error %{text}<extra></extra>"; t.hoverinfo = undefined;
  } else t.color = D.kinds.colors[0];
  return t;
}
// ---- wireframe: unique edges, lifted a little along the vertex normals so that they win the depth test
function wireTrace(mesh, role) {
  var n = mesh.n, m = mesh.m, X = mesh.x, Y = mesh.y, Z = mesh.z, I = mesh.i, J = mesh.j, K = mesh.k;
  var nx = new Float32Array(n), ny = new Float32Array(n), nz = new Float32Array(n);
  for (var f = 0; f < m; f++) {
    var a = I[f], b = J[f], c = K[f];
    var ux = X[b] - X[a], uy = Y[b] - Y[a], uz = Z[b] - Z[a], vx = X[c] - X[a], vy = Y[c] - Y[a], vz = Z[c] - Z[a];
    var cx = uy * vz - uz * vy, cy = uz * vx - ux * vz, cz = ux * vy - uy * vx;
    nx[a] += cx; ny[a] += cy; nz[a] += cz; nx[b] += cx; ny[b] += cy; nz[b] += cz; nx[c] += cx; ny[c] += cy; nz[c] += cz;
  }
  var lift = 0.08 * mesh.meanEdge;
  var px = new Float32Array(n), py = new Float32Array(n), pz = new Float32Array(n);
  for (var v = 0; v < n; v++) {
    var l = Math.sqrt(nx[v] * nx[v] + ny[v] * ny[v] + nz[v] * nz[v]) || 1;
    px[v] = X[v] + lift * nx[v] / l; py[v] = Y[v] + lift * ny[v] / l; pz[v] = Z[v] + lift * nz[v] / l;
  }
  var seen = new Set(), E = [];
  function edge(p, q) {
    var key = p < q ? p * n + q : q * n + p;
    if (!seen.has(key)) { seen.add(key); E.push(p, q); }
  }
  for (var g = 0; g < m; g++) { edge(I[g], J[g]); edge(J[g], K[g]); edge(K[g], I[g]); }
  var ne = E.length / 2, lx = new Float32Array(3 * ne), ly = new Float32Array(3 * ne), lz = new Float32Array(3 * ne);
  for (var e = 0; e < ne; e++) {
    var p = E[2 * e], q = E[2 * e + 1], o = 3 * e;
    lx[o] = px[p]; ly[o] = py[p]; lz[o] = pz[p];
    lx[o + 1] = px[q]; ly[o + 1] = py[q]; lz[o + 1] = pz[q];
    lx[o + 2] = NaN; ly[o + 2] = NaN; lz[o + 2] = NaN;
  }
  return { type: "scatter3d", mode: "lines", name: role, x: lx, y: ly, z: lz, connectgaps: false,
           line: { color: "rgb(45,50,58)", width: 1 }, hoverinfo: "skip", showlegend: false, visible: false, meta: role };
}
function cpTrace() {
  var c = D.cps, X = decode(c.X), n = c.names.length;
  var custom = c.xyz_mm.map(function (p) { return p[0].toFixed(1) + ", " + p[1].toFixed(1) + ", " + p[2].toFixed(1); });
  return { type: "scatter3d", mode: "markers", name: "control points", meta: "cps",
           x: X.subarray(0, n), y: X.subarray(n, 2 * n), z: X.subarray(2 * n, 3 * n),
           text: c.names, customdata: custom, textposition: "top center",
           textfont: { size: 11, color: "#1f2328" },
           marker: { size: 4.5, color: "#e8384f", line: { color: "#ffffff", width: 1 } },
           hovertemplate: "<b>%{text}</b><br>%{customdata} mm<extra></extra>",
           hoverlabel: { bgcolor: "#ffffff", bordercolor: "#e8384f", font: { color: "#1f2328" } },
           showlegend: false, visible: state.cps };
}
function colorbarTrace() {
  var c = D.ranges;
  return { type: "scatter3d", mode: "markers", meta: "colorbar", name: "error",
           x: [0.5 * (c.x[0] + c.x[1])], y: [0.5 * (c.y[0] + c.y[1])], z: [0.5 * (c.z[0] + c.z[1])],
           marker: { size: 0.1, opacity: 0, color: [0], cmin: 0, cmax: D.error.max_mm, colorscale: D.error.colorscale,
                     showscale: true, colorbar: { title: { text: "error (mm)", side: "right" }, thickness: 16, len: 0.55,
                                                  x: 0.98, xanchor: "right", y: 0.5, outlinewidth: 0, ticks: "outside" } },
           hoverinfo: "skip", showlegend: false, visible: false };
}

// ---- traces: built on first need, then shown/hidden
var gd = document.getElementById("plot");
var built = {};  // role -> trace index
var roleOf = [];
function available(mesh, mode) {
  var m = M[mesh];
  if (!m) return false;
  if (mode === "regions") return true;
  if (mode === "error") return !!(m.err && D.error);
  return true;
}
function surfaceRole() {
  var mode = state.color === "error" && available(state.mesh, "error") ? "error" : "regions";
  return state.mesh + ":" + mode;
}
function wantedRoles() {
  var r = [surfaceRole()];
  if (state.wire) r.push(state.mesh + ":wire");
  if (state.cps && D.cps) r.push("cps");
  if (r[0].split(":")[1] === "error") r.push("colorbar");
  return r;
}
function makeTrace(role) {
  if (role === "cps") return cpTrace();
  if (role === "colorbar") return colorbarTrace();
  var p = role.split(":"), mesh = M[p[0]];
  if (p[1] === "wire") return wireTrace(mesh, role);
  return meshTrace(mesh, role, p[1]);
}
function layout() {
  var ax = { visible: false, showspikes: false, autorange: false };
  var c = D.cameras.face;
  return {
    margin: { l: 0, r: 0, t: 0, b: 0 }, paper_bgcolor: "#eef0f3", showlegend: false,
    hoverlabel: { font: { family: "system-ui, sans-serif" } },
    scene: { bgcolor: "#eef0f3", dragmode: "turntable", aspectmode: "manual", aspectratio: D.aspect,
             xaxis: Object.assign({ range: D.ranges.x }, ax), yaxis: Object.assign({ range: D.ranges.y }, ax),
             zaxis: Object.assign({ range: D.ranges.z }, ax),
             camera: { center: c.center, eye: c.eye, up: c.up, projection: { type: "perspective" } } },
    uirevision: "keep"
  };
}
var busy = Promise.resolve();
function apply() {
  busy = busy.then(function () {
    var want = wantedRoles(), add = want.filter(function (r) { return !(r in built); });
    var p = Promise.resolve();
    if (add.length) {
      var traces = add.map(makeTrace);
      p = Plotly.addTraces(gd, traces).then(function () {
        add.forEach(function (r) { built[r] = roleOf.length; roleOf.push(r); });
      });
    }
    return p.then(function () {
      var vis = roleOf.map(function (r) {
        if (r === "cps") return want.indexOf(r) >= 0;
        return want.indexOf(r) >= 0;
      });
      var upd = { visible: vis };
      if (D.cps && "cps" in built) {
        upd.mode = roleOf.map(function (r) { return r === "cps" ? (state.labels ? "markers+text" : "markers") : (r.split(":")[1] === "wire" ? "lines" : (r === "colorbar" ? "markers" : undefined)); });
      }
      return Plotly.restyle(gd, { visible: vis }).then(function () {
        if ("cps" in built) return Plotly.restyle(gd, { mode: state.labels ? "markers+text" : "markers" }, [built.cps]);
      });
    }).then(function () { sync(); });
  }).catch(function (err) { console.error("facelift viewer: " + err); });
  return busy;
}

// ---- chrome: buttons, legend, stats
function $(id) { return document.getElementById(id); }
function press(id, on) { var b = $(id); if (b) b.setAttribute("aria-pressed", on ? "true" : "false"); }
function sync() {
  press("btn-after", state.mesh === "after"); press("btn-before", state.mesh === "before");
  press("btn-regions", state.color === "regions"); press("btn-error", state.color === "error");
  press("btn-wire", state.wire); press("btn-cps", state.cps); press("btn-labels", state.labels);
  var m = M[state.mesh], shownMode = surfaceRole().split(":")[1], html = "";
  if (shownMode === "regions" && m.kind) {
    html = '<div class="title">Regions</div>';
    D.kinds.names.forEach(function (name, k) {
      var cnt = m.kindCounts ? m.kindCounts[k] : 0;
      if (!cnt && k > 0) return;
      html += '<div class="item"><span class="sw" style="background:' + D.kinds.colors[k] + '"></span>' + name +
              ' <span style="color:#656d76">(' + cnt.toLocaleString() + ' tri)</span></div>';
    });
  } else if (shownMode === "error" && m.errStats) {
    var s = m.errStats;
    html = '<div class="title">Error to ground truth</div><div>mean ' + s.mean.toFixed(2) + ' mm · p95 ' + s.p95.toFixed(2) +
           ' mm · max ' + s.max.toFixed(2) + ' mm</div>';
  } else {
    html = '<div class="title">' + (state.mesh === "before" ? "Input body" : "Result") + '</div>';
  }
  $("legend").innerHTML = html;
  $("stats").textContent = (state.mesh === "before" ? "input body: " : "result: ") + m.n.toLocaleString() + " vertices · " +
                           m.m.toLocaleString() + " triangles" + (D.cps ? " · " + D.cps.names.length + " control points" : "");
  document.body.dataset.state = JSON.stringify(state);
}
function setView(which) {
  var c = D.cameras[which];
  return Plotly.relayout(gd, { "scene.camera": { center: c.center, eye: c.eye, up: c.up, projection: { type: "perspective" } } });
}
function bind(id, fn) { var b = $(id); if (b) b.addEventListener("click", function () { fn(); apply(); }); }
bind("btn-after", function () { state.mesh = "after"; });
bind("btn-before", function () { state.mesh = "before"; });
bind("btn-regions", function () { state.color = "regions"; });
bind("btn-error", function () { state.color = "error"; });
bind("btn-wire", function () { state.wire = !state.wire; });
bind("btn-cps", function () { state.cps = !state.cps; });
bind("btn-labels", function () { state.labels = !state.labels; if (state.labels) state.cps = true; });
$("btn-view-face").addEventListener("click", function () { setView("face"); });
$("btn-view-body").addEventListener("click", function () { setView("body"); });
if (!M.before) { $("btn-before").disabled = true; $("btn-before").title = "no input body in this run"; }
if (!hasError) { $("btn-error").disabled = true; $("btn-error").title = "no ground truth: run `facelift eval`"; }
if (!D.cps) { ["btn-cps", "btn-labels"].forEach(function (id) { $(id).disabled = true; }); }

var config = { displaylogo: false, responsive: true, scrollZoom: true,
               modeBarButtonsToRemove: ["toImage", "resetCameraLastSave3d", "hoverClosest3d"] };
Plotly.newPlot(gd, [], layout(), config).then(function () { return apply(); }).then(function () {
  $("status").remove();
  window.faceliftViewer = { gd: gd, state: state, apply: apply, setView: setView, data: D, roles: roleOf };
  document.body.dataset.ready = "1";
}).catch(function (err) { console.error("facelift viewer: " + err); $("status").textContent = "could not draw: " + err; });
})();
</script>
</body>
</html>
"""


def _plotly_js() -> str:
    try:
        from plotly.offline import get_plotlyjs
    except ImportError as e:
        raise EnvironmentProblem(f"the viewer needs the plotly package ({e}): pip install plotly") from e
    js = get_plotlyjs()
    # never let the inlined library close the <script> element early
    return js.replace("</script", "<\\/script")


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
    plotly.js (from the installed ``plotly`` wheel) is inlined; mesh arrays
    are base64 typed arrays inside a ``<script type="application/json">``
    element.  The page exposes ``window.faceliftViewer`` (plot element,
    state, trace roles) and sets ``document.body.dataset.ready`` once drawn,
    for tests and scripting.
    """
    from . import __version__
    from .io.atomic import atomic_write_text

    payload = viewer_payload(after=after, before=before, face_kind=face_kind, landmarks=landmarks,
                             error_after=error_after, error_before=error_before, title=title, up=up, front=front)
    data = json.dumps(payload, separators=(",", ":"), allow_nan=False)
    data = data.replace("</", "<\\/")  # a title cannot close the data element
    import html as _html

    page = (_PAGE.replace("__PLOTLY__", _plotly_js(), 1)
            .replace("__VERSION__", __version__)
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


def _build_from_outdir(outdir: Path) -> Path:
    from .io.meshes import read_mesh

    res = _first(outdir, ("result.ply", "result.obj", "result.glb"))
    if res is None:
        raise InputError(f"{outdir}: no viewer.html and no result.ply to build one from (is this a `facelift run` output folder?)")
    after = read_mesh(res, drop_unreferenced=False)
    lm = outdir / "landmarks.json"
    landmarks = _load_landmarks(lm, after.V) if lm.is_file() else None
    before_p = _first(outdir, ("input_body.ply", "body.ply", "before.ply"))
    before = read_mesh(before_p, drop_unreferenced=False) if before_p else None
    kind = None
    kp = _first(outdir, ("face_kind.npy",))
    if kp is not None:
        k = np.load(kp)
        kind = k if k.shape == (after.n_faces,) else None
    up = None
    rp = outdir / "report.json"
    if rp.is_file():
        try:
            rep = json.loads(rp.read_text())
            u = rep.get("up") or (rep.get("inputs") or {}).get("up")
            if u is not None and np.shape(u) == (3,):
                up = np.asarray(u, dtype=np.float64)
        except (OSError, ValueError, AttributeError):
            pass
    return write_viewer(outdir / "viewer.html", after=after, before=before, face_kind=kind,
                        landmarks=landmarks, title=outdir.name, up=up)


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
            html = _build_from_outdir(p)
    elif p.is_file():
        html = p
    else:
        raise InputError(f"{p}: no such folder or file")
    html = html.resolve()
    if browser and _has_browser():
        webbrowser.open(html.as_uri())
    return html
