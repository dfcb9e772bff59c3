"""The report's PNG figures, composed from exact offscreen renders with Pillow.

* ``fig_before_after_{front,threequarter,side}.png``: the input body and the
  result, shaded and wireframe, the mask, bridges and hole fills in their
  region colours (:data:`facelift.viz.viewer.KIND_COLORS`), one exact camera
  for every panel;
* ``fig_photo_<camera>.png``: each photograph with the clicked control
  points (hollow green circles), their reprojections from the triangulated
  3D points (red crosses) and their names;
* ``fig_error_heatmap.png`` (``facelift eval``): the distance to the ground
  truth on the face, in mm with a colour bar, input body and result side by
  side.

Every mesh is uploaded once into the one OpenGL context
(:meth:`facelift.viz.render.Renderer.upload`) and drawn at the size it is
shown, 2x supersampled and box-filtered on the GPU
(:meth:`~facelift.viz.render.Renderer.picture`): region colours are exact
per face (read at ``gl_PrimitiveID``), shading is ``albedo * (ambient + (1 -
ambient) max(n.l, 0))``, and wireframe edges take the wire colour times their
region's albedo relative to the neutral grey.  Text and marks are drawn by
:mod:`facelift.viz.canvas` at 100 pixels per inch.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facelift.geometry.mesh import Mesh
from facelift.viz.canvas import Canvas, px
from facelift.viz.viewer import (KIND_COLORS, KIND_NAMES, NO_ERROR_COLOR, default_front, error_colormap, error_range,
                                 error_ticks, hex_to_rgb)

__all__ = ["figures", "prepare_renderer", "before_after_figure", "photo_figure", "photo_canvas", "photo_figures_ahead",
           "error_heatmap_figure", "heatmap_scale", "faces_in_views", "VIEWS"]

#: The report's three views: name -> (azimuth, elevation) in degrees about ``up`` from ``front``.
VIEWS = {"front": (0.0, 0.0), "threequarter": (40.0, 5.0), "side": (90.0, 0.0)}
_VIEW_TITLES = {"front": "front", "threequarter": "three-quarter", "side": "side"}
_BG = (1.0, 1.0, 1.0)
_GREY = 0.82  # albedo of a mesh without regions; wireframe tints are relative to it
_WIRE = (0.16, 0.17, 0.19)
_SS = 2  # supersampling factor
_INK = "#111111"
#: zlib level of the figures' PNGs: 1 encodes the demo's three before/after figures in 0.77 of level 3's CPU time
#: (103 against 134 ms, median of 7, load 6) and its four photo figures in 0.60, for files 6 % and 3 % larger
#: (issue 12, session 14: benchmarks/results/report_speed.md); 6 costs about 2x.  The pixels are the same.
PNG_LEVEL = 1


#: (w, h) pixels of one panel of the before/after figures
PANEL = (440, 480)


def prepare_renderer() -> None:
    """Start making the renderer of :func:`figures` on a thread while the caller goes on (``facelift run``: during
    the surgery): :meth:`facelift.viz.render.Renderer.prepare`, its first picture at the panels' size."""
    from facelift.viz.render import Renderer

    Renderer.prepare(warm_size=PANEL)


# ---------------------------------------------------------------- cameras and colours

def _norm(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


def _camera(points, *, view: str, up, front, size):
    """The exact camera of a panel of ``size`` (w, h) pixels framing ``points`` from one of :data:`VIEWS`."""
    from facelift.viz.render import view_camera

    az, el = VIEWS[view]
    return view_camera(points, azimuth_deg=az, elevation_deg=el, up=up, front=front, size=size, fov_deg=25.0,
                       margin=0.04)


def _face_frame_points(after: Mesh, face_kind, up, front) -> np.ndarray:
    """Points to frame for head close-ups: a cube around the non-body region, pushed back a little.

    The cube (half-size the half-extent of the mask region, its centre
    moved back by 0.3 of that) keeps the framing identical for every view
    and includes the head behind the face in the side view.  Without regions,
    the whole mesh.
    """
    if face_kind is None or not np.any(np.asarray(face_kind) > 0):
        return np.asarray(after.V)
    P = after.V[np.unique(after.F[np.asarray(face_kind) > 0])]
    lo, hi = P.min(0), P.max(0)
    h = 0.5 * float((hi - lo).max())
    c = 0.5 * (lo + hi) - 0.3 * h * np.asarray(front)
    return c + h * _CUBE


_CUBE = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)


def _kind_rgb(face_kind) -> np.ndarray:
    lut = np.array([hex_to_rgb(c) for c in KIND_COLORS])
    return lut[np.asarray(face_kind, dtype=np.int64)]


def _error_rgb(err_mm: np.ndarray, vmax: float) -> np.ndarray:
    lut = error_colormap(256)
    e = np.asarray(err_mm, float)
    out = np.tile(hex_to_rgb(NO_ERROR_COLOR), (len(e), 1))
    ok = np.isfinite(e)
    out[ok] = lut[np.clip(np.round(e[ok] / vmax * 255), 0, 255).astype(int)]
    return out


def _render_colored(V, F, cam, *, face_rgb=None, vertex_rgb=None, wireframe=False) -> np.ndarray:
    """One picture at the camera's size: grey, or per-face / per-vertex albedo, shaded; ``(h, w, 3) uint8``.

    Uploads the mesh for this one picture; the figures upload each mesh once
    and draw it from all their cameras instead.
    """
    from facelift.viz.render import Renderer

    r = Renderer.get()
    colors = (_GREY,) * 3 if vertex_rgb is None else vertex_rgb
    with r.upload(V, F, colors=colors, face_colors=face_rgb) as g:
        return _picture(r, g, cam, wireframe=wireframe, tinted=face_rgb is not None or vertex_rgb is not None)


def _picture(r, g, cam, *, wireframe: bool, tinted: bool) -> np.ndarray:
    return r.picture(g, cam, supersample=_SS, background=_BG, wireframe=wireframe, wire_color=_WIRE,
                     wire_tint=_GREY if tinted else None)


# ---------------------------------------------------------------- before / after

@dataclass
class _Shown:
    """A mesh of the before/after figure, uploaded: its caption, size, and whether it has region colours."""

    title: str
    n_faces: int
    gpu: object
    regions: bool


#: faces whose projection misses every view's picture grown by this fraction of its size are not uploaded
CULL_MARGIN = 0.15


def faces_in_views(V: np.ndarray, F: np.ndarray, cameras, *, margin: float = CULL_MARGIN) -> np.ndarray:
    """(m,) bool: faces that may show in at least one of ``cameras`` (the rest need not be drawn).

    A face is kept when one of its corners projects into a camera's picture
    grown by ``margin`` of its size on each side.  That is conservative (never
    drops a face that covers a pixel) for a face whose longest edge, seen at
    the nearest depth of the mesh, is shorter than the margin; the few longer
    ones (and every face when part of the mesh is behind a camera) take the
    exact test of :func:`_faces_in_views_boxes`.  The margin also keeps the
    dropped faces' effect on the kept vertices' smooth normals off the
    picture.  The report's close-ups show about a third of an 85k-triangle
    body: the rest was rasterised for nothing.
    """
    from facelift.viz.render import camera_coordinates

    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    if len(F) == 0:
        return np.zeros(0, bool)
    C = [np.take(V, F[:, k], axis=0) for k in range(3)]
    edge = np.sqrt(np.max([np.einsum("ij,ij->i", d, d) for d in (C[0] - C[1], C[1] - C[2], C[2] - C[0])], axis=0))
    seen = np.zeros(len(V), bool)
    long = np.zeros(len(F), bool)
    for cam in cameras:
        Xc = camera_coordinates(cam, V)
        z = Xc[:, 2]
        mx, my = margin * cam.width, margin * cam.height
        if z.min() <= 1e-9:
            return _faces_in_views_boxes(V, F, cameras, margin=margin)
        long |= edge * float(max(cam.K[0, 0], cam.K[1, 1])) / float(z.min()) >= min(mx, my)
        u = Xc[:, 0] / z * cam.K[0, 0] + cam.K[0, 2]
        v = Xc[:, 1] / z * cam.K[1, 1] + cam.K[1, 2]
        seen |= (u >= -mx) & (u <= cam.width + mx) & (v >= -my) & (v <= cam.height + my)
    keep = seen[F].any(axis=1)
    if long.any():
        keep[long] = _faces_in_views_boxes(V, F[long], cameras, margin=margin)
    return keep


def _faces_in_views_boxes(V: np.ndarray, F: np.ndarray, cameras, *, margin: float) -> np.ndarray:
    """The exact form of :func:`faces_in_views`: a face's corner box (of its corners in front) meets a grown
    picture, or the face crosses the camera plane."""
    from facelift.viz.render import camera_coordinates

    keep = np.zeros(len(F), bool)
    used, F = np.unique(F, return_inverse=True)  # only the corners of these faces are projected (the same numbers)
    F = F.reshape(-1, 3)
    V = V[used]
    for cam in cameras:
        Xc = camera_coordinates(cam, V)
        z = Xc[:, 2]
        front = z > 1e-9
        uv = np.full((len(V), 2), np.nan)
        uv[front] = Xc[front, :2] / z[front, None] * np.diag(cam.K)[:2] + cam.K[:2, 2]
        tri = uv[F]                                   # (m, 3, 2), NaN behind the camera
        infront = front[F]
        anyfront = infront.any(1)
        lo = np.where(infront[..., None], tri, np.inf).min(1)
        hi = np.where(infront[..., None], tri, -np.inf).max(1)
        mx, my = margin * cam.width, margin * cam.height
        hit = (hi[:, 0] >= -mx) & (lo[:, 0] <= cam.width + mx) & (hi[:, 1] >= -my) & (lo[:, 1] <= cam.height + my)
        keep |= anyfront & (hit | ~infront.all(1))     # crossing the camera plane: kept, the clipper handles it
    return keep


def _upload_before_after(before: Mesh | None, after: Mesh, face_kind, cameras=None) -> list[_Shown]:
    """The input body (grey) and the result (region colours) uploaded once; with ``cameras``, only the faces
    that may show in one of them (:func:`faces_in_views`)."""
    from facelift.viz.render import Renderer

    def shown(m: Mesh):
        return np.ones(m.n_faces, bool) if cameras is None else faces_in_views(m.V, m.F, cameras)

    r = Renderer.get()
    out = []
    if before is not None:
        k = shown(before)
        out.append(_Shown("Input body", before.n_faces, r.upload(before.V, before.F[k], colors=(_GREY,) * 3), False))
    rgb = _kind_rgb(face_kind) if face_kind is not None else None
    k = shown(after)
    out.append(_Shown("Result", after.n_faces, r.upload(after.V, after.F[k], colors=(_GREY,) * 3,
                                                        face_colors=None if rgb is None else rgb[k]), rgb is not None))
    return out


def _before_after_panels(shown: list[_Shown], cam) -> list[tuple[list[str], np.ndarray]]:
    """Shaded panels, then wireframe panels: ``[(caption lines, (h, w, 3) uint8)]`` (one face pass per mesh)."""
    from facelift.viz.render import Renderer

    r = Renderer.get()
    pairs = [r.picture_pair(s.gpu, cam, supersample=_SS, background=_BG, wire_color=_WIRE,
                            wire_tint=_GREY if s.regions else None) for s in shown]
    return [([f"{s.title}, {'wireframe' if wire else 'shaded'}", f"{s.n_faces:,} triangles"], pair[int(wire)])
            for wire in (False, True) for s, pair in zip(shown, pairs)]


def _kind_legend(face_kind) -> list[tuple[str, str]]:
    counts = np.bincount(np.asarray(face_kind, np.int64), minlength=len(KIND_NAMES))
    return [(KIND_COLORS[k], f"{KIND_NAMES[k]} ({counts[k]:,} triangles)") for k in range(len(KIND_NAMES))]


def _draw_legend_row(cv: Canvas, cy: float, items, points: float) -> None:
    """Colour swatches with labels in one centred row, vertical centre ``cy``."""
    sw, gap, col = px(points) * 1.2, px(points) * 0.6, px(points) * 1.6
    widths = [sw + gap + cv.text_size(label, points)[0] for _, label in items]
    x = (cv.size[0] - (sum(widths) + col * (len(items) - 1))) / 2
    for (color, label), w in zip(items, widths):
        h = px(points) * 0.7
        cv.rect(round(x), round(cy - h / 2), round(x + sw), round(cy + h / 2), fill=color, outline="#555555")
        cv.text(x + sw + gap, cy, label, points, color=_INK, anchor="lm")
        x += w + col


def _compose_before_after(panels, *, view: str, panel, legend) -> Canvas:
    """Panels in one row under their captions, the view's name top-left, the region legend below."""
    w, h = int(panel[0]), int(panel[1])
    top, bottom = 72, 53
    cv = Canvas(w * len(panels), top + h + bottom)
    cv.text(10, 8, f"{_VIEW_TITLES[view]} view", 13.5, bold=True, anchor="la")
    for j, (caption, img) in enumerate(panels):
        cv.paste(img, j * w, top)
        cv.lines(j * w + w / 2, top - 5, caption, 11.5, color=_INK, bottom=True)
    if legend:
        _draw_legend_row(cv, top + h + bottom / 2, legend, 11.0)
    return cv


def _before_after_cameras(after: Mesh, face_kind, up, front, panel, views=VIEWS) -> dict:
    """{view: the exact camera of its panels}, all framing the same face region."""
    pts = _face_frame_points(after, face_kind, up, front)
    return {v: _camera(pts, view=v, up=up, front=front, size=panel) for v in views}


def _before_after_canvas(shown: list[_Shown], cam, *, face_kind, view: str, panel) -> Canvas:
    return _compose_before_after(_before_after_panels(shown, cam), view=view, panel=panel,
                                 legend=_kind_legend(face_kind) if face_kind is not None else None)


def before_after_figure(path, *, before: Mesh | None, after: Mesh, face_kind=None, up=(0, 0, 1), front=None,
                        view: str = "front", panel=(440, 480)) -> Path:
    """One view of the input body and the result, shaded and wireframe, side by side (one row).

    Parameters
    ----------
    path : PNG to write (atomically)
    before : the input body (None: only the result panels)
    after : the result; ``face_kind`` (m,) colours its regions
    up, front : world up and the direction the face looks to (default :func:`facelift.viz.viewer.default_front`)
    view : one of :data:`VIEWS`
    panel : (w, h) pixels of one panel

    Every panel uses the same exact camera (:func:`facelift.viz.render.view_camera`
    framing the face region), so they can be compared pixel for pixel.
    """
    up = _norm(up)
    front = _norm(default_front(after, face_kind, up) if front is None else front)
    cam = _before_after_cameras(after, face_kind, up, front, panel, views=(view,))[view]
    shown = _upload_before_after(before, after, face_kind, cameras=[cam])
    try:
        cv = _before_after_canvas(shown, cam, face_kind=face_kind, view=view, panel=panel)
    finally:
        for s in shown:
            s.gpu.release()
    return cv.png(Path(path), compress_level=PNG_LEVEL)


# ---------------------------------------------------------------- photographs

_CLICK, _REPROJ, _JOIN = "#22c55e", "#e11d48", "#ffd33d"
_DETECT = "#2563eb"  # a CP the landmark model proposed (``run --auto``), not a click


def _photo_pixels(image_path, camera) -> np.ndarray:
    """The photograph as ``(H, W, 3) uint8``, or a light grey page of the camera's size when there is none."""
    if image_path is not None and Path(image_path).is_file():
        from facelift.io.textured import read_rgb

        return read_rgb(image_path)  # (decoded once in a run: facelift.io.textured.decoded_photos)
    W = int(camera.width) if camera is not None else 1000
    H = int(camera.height) if camera is not None else 1000
    return np.full((H, W, 3), 235, np.uint8)


def _photo_crop(pts: np.ndarray, W: int, H: int) -> tuple[tuple[float, float, float, float], bool]:
    """The box ``(x0, x1, y0, y1)`` (pixel edges) to show around the CPs, and whether it is a crop."""
    lo, hi = (pts.min(0), pts.max(0)) if len(pts) else (np.zeros(2), np.array([W - 1, H - 1.0]))
    span = max(float((hi - lo).max()), 0.05 * max(W, H))
    c = 0.5 * (lo + hi)
    half = 0.5 * span * 1.35 + 0.04 * max(W, H)
    x0, x1 = max(-0.5, c[0] - half), min(W - 0.5, c[0] + half)
    y0, y1 = max(-0.5, c[1] - half), min(H - 0.5, c[1] + half)
    crop = (x1 - x0) * (y1 - y0) < 0.8 * W * H
    return ((x0, x1, y0, y1) if crop else (-0.5, W - 0.5, -0.5, H - 0.5)), crop


def _resample(img: np.ndarray, box, size) -> np.ndarray:
    """``box`` (x0, x1, y0, y1 in OpenCV pixel edges) of ``img`` resampled to ``size`` (w, h), Lanczos.

    Shrinking by more than 3x first box-reduces by an integer factor (Pillow's
    ``reducing_gap``), which is much faster and indistinguishable at that scale.
    """
    from PIL import Image

    x0, x1, y0, y1 = box
    im = Image.fromarray(img).resize((int(size[0]), int(size[1])), Image.Resampling.LANCZOS,
                                     box=(x0 + 0.5, y0 + 0.5, x1 + 0.5, y1 + 0.5), reducing_gap=3.0)
    return np.asarray(im)


def _label_candidates(wh, marker_r: float, pad: float) -> list[tuple[float, float, bool]]:
    """Offsets ``(dx, dy, far)`` (pixels, y down) tried for a label of size ``wh``: beside the marker, then farther out.

    ``dx > 0`` puts the label's left end at ``dx``, ``dx < 0`` its right end, ``dx == 0`` centres it.
    """
    g = marker_r + pad + 1.5
    v = marker_r + pad + wh[1] / 2 + 1.0
    near = [(g, 0.0), (g, -0.8 * marker_r), (g, 0.8 * marker_r), (-g, 0.0), (-g, -0.8 * marker_r),
            (-g, 0.8 * marker_r), (0.0, -v), (0.0, v)]
    far = [(2.2 * g, -1.6 * v), (2.2 * g, 1.6 * v), (-2.2 * g, -1.6 * v), (-2.2 * g, 1.6 * v), (0.0, -2.2 * v),
           (0.0, 2.2 * v), (3.2 * g, 0.0), (-3.2 * g, 0.0)]
    return [(dx, dy, False) for dx, dy in near] + [(dx, dy, True) for dx, dy in far]


def _label_box(p, d, wh, pad: float) -> tuple[float, float, float, float]:
    """The text box (x0, y0, x1, y1) of a label at offset ``d`` from ``p`` (left-anchored when ``d[0] >= 0``), padded."""
    if d[0] > 0:
        x0 = p[0] + d[0]
    elif d[0] < 0:
        x0 = p[0] + d[0] - wh[0]
    else:
        x0 = p[0] - wh[0] / 2
    return (x0 - pad, p[1] + d[1] - wh[1] / 2 - pad, x0 + wh[0] + pad, p[1] + d[1] + wh[1] / 2 + pad)


def _overlap(b, c) -> float:
    return max(0.0, min(b[2], c[2]) - max(b[0], c[0])) * max(0.0, min(b[3], c[3]) - max(b[1], c[1]))


def _label_offsets(names, P: np.ndarray, sizes, *, marker_r: float, pad: float = 0.0,
                   bounds=None) -> list[tuple[float, float, bool]]:
    """Greedy label placement in display pixels (y down): ``(dx, dy, far)`` per CP.

    The most crowded CPs are placed first; each takes the first of
    :func:`_label_candidates` (beside its marker, then farther out, ``far``)
    whose text box, grown by ``pad`` (the halo), overlaps no marker (radius
    ``marker_r``), no label placed before, and stays inside ``bounds``
    (x0, y0, x1, y1); else the least bad one (label overlaps weigh 4x a
    marker's).  ``sizes`` are the labels' (w, h) in pixels.  Review finding:
    marker sizes and halos were left out of the test, so labels touched their
    neighbours' markers and labels.
    """
    P = np.asarray(P, float).reshape(-1, 2)
    markers = [(q[0] - marker_r, q[1] - marker_r, q[0] + marker_r, q[1] + marker_r) for q in P]
    if len(P):
        d2 = ((P[:, None, :] - P[None, :, :]) ** 2).sum(-1)
        order = np.lexsort((np.arange(len(P)), -(d2 < (6 * marker_r) ** 2).sum(1)))
    else:
        order = np.zeros(0, int)
    boxes: list[tuple[float, float, float, float]] = []
    out: list[tuple[float, float, bool]] = [(0.0, 0.0, False)] * len(P)
    for i in order:
        p, wh = P[i], sizes[i]
        cands = _label_candidates(wh, marker_r, pad)
        best, best_cost = cands[0], np.inf
        for d in cands:
            b = _label_box(p, d, wh, pad)
            cost = 4 * sum(_overlap(b, c) for c in boxes) + sum(_overlap(b, m) for m in markers)
            if bounds is not None:
                cost += 4 * ((b[2] - b[0]) * (b[3] - b[1]) - _overlap(b, bounds))
            cost = cost if cost > 1e-6 else 0.0  # (rounding of the areas)
            if cost < best_cost:
                best, best_cost = d, cost
            if cost == 0:
                break
        boxes.append(_label_box(p, best, wh, pad))
        out[i] = best
    return out


def _draw_photo_marks(cv: Canvas, clicked: dict, reprojected: dict, to_px, *, crop: bool, detected=()) -> None:
    """Join lines, clicked circles (blue for the ``detected`` CPs), reprojected crosses and the CP names (with a
    white halo).

    A label placed away from its marker gets a thin leader line to it.
    """
    names = list(clicked)
    C = np.array([to_px(clicked[n]) for n in names], float).reshape(-1, 2)
    Rn = [n for n in names if n in reprojected]
    w, h = cv.size
    mk = cv.marks(0, 0, w, h)
    for n in Rn:
        mk.line(to_px(clicked[n]), to_px(reprojected[n]), _JOIN, px(1.2))
    ms = 9 if crop else 6  # marker size, points
    detected = set(detected)
    for n, c in zip(names, C):
        mk.circle(c, px(ms) / 2, _DETECT if n in detected else _CLICK, px(1.8))
    for n in Rn:
        mk.cross(to_px(reprojected[n]), px(ms * np.sqrt(0.9)) / 2, _REPROJ, px(1.8))  # area 0.9 of the circle's
    fs = 8.0 if len(names) <= 20 else 7.0
    sizes = [(cv.text_size(n, fs)[0], px(1.1 * fs)) for n in names]
    marker_r = px(ms) / 2 + px(1.8) / 2
    offsets = _label_offsets(names, C, sizes, marker_r=marker_r, pad=px(1.3), bounds=(0, 0, w, h))
    for p, (dx, dy, far) in zip(C, offsets):
        if far:  # a leader from the marker's edge towards the label's near end
            v = np.array([dx, dy])
            mk.line(p + v / np.linalg.norm(v) * marker_r, p + v * 0.9, "#333333", px(0.7))
    mk.done()
    for n, p, (dx, dy, _) in zip(names, C, offsets):
        cv.text(p[0] + dx, p[1] + dy, n, fs, color=_INK, anchor="lm" if dx > 0 else ("rm" if dx < 0 else "mm"),
                halo=px(1.3))


def _draw_marker_legend(cv: Canvas, *, with_reprojected: bool, ms: float, clicked: bool = True,
                        detected: bool = False) -> None:
    """The lower-left legend of the photo: a hollow circle "clicked" (and/or "detected"), a cross "reprojected"."""
    fs = 9.0
    rows = (([("clicked", "circle")] if clicked or not detected else []) + ([("detected", "detect")] if detected else [])
            + ([("reprojected", "cross")] if with_reprojected else []))
    line = px(fs) * 1.45
    bw = 20 + px(fs) * 1.6 + max(cv.text_size(t, fs)[0] for t, _ in rows)
    bh = line * len(rows) + 10
    x0, y1 = 7, cv.size[1] - 7
    y0 = y1 - bh
    cv.blend_rect(x0, y0, x0 + bw, y1, fill="#ffffff", alpha=0.9, outline="#d0d0d0")
    mk = cv.marks(0, 0, *cv.size)
    for i, (_, kind) in enumerate(rows):
        c = (x0 + 8 + px(fs) * 0.8, y0 + 5 + line * (i + 0.5))
        if kind in ("circle", "detect"):
            mk.circle(c, px(ms) / 2, _CLICK if kind == "circle" else _DETECT, px(1.8))
        else:
            mk.cross(c, px(ms * np.sqrt(0.9)) / 2, _REPROJ, px(1.8))
    mk.done()
    for i, (text, _) in enumerate(rows):
        cv.text(x0 + 12 + px(fs) * 1.6, y0 + 5 + line * (i + 0.5), text, fs, color=_INK, anchor="lm")


def _photo_title(name: str, n_clicked: int, err: np.ndarray, n_detected: int = 0) -> str:
    if n_detected == 0:
        title = f"{name}: {n_clicked} clicked CPs"
    elif n_detected == n_clicked:
        title = f"{name}: {n_clicked} detected CPs"
    else:
        title = f"{name}: {n_clicked} CPs ({n_clicked - n_detected} clicked, {n_detected} detected)"
    if len(err):
        rms = float(np.sqrt(np.mean(err ** 2)))
        title += f", reprojection error RMS {rms:.2f} px, max {err.max():.2f} px"
    return title


def _compose_photo(img: np.ndarray, box, crop: bool, *, name: str, clicked: dict, reprojected: dict,
                   width_px: int, detected=()) -> Canvas:
    """The photo (or its crop) with the marks at 86% of the width, a thumbnail at the right, the title below."""
    x0, x1, y0, y1 = box
    aspect = (y1 - y0) / (x1 - x0)
    main_w = int(round(0.86 * width_px))
    main_h = int(round(main_w * aspect))
    top, bottom = 20, 55
    cv = Canvas(width_px, top + main_h + bottom)
    main = Canvas(main_w, main_h)
    main.paste(_resample(img, box, (main_w, main_h)), 0, 0)
    s = main_w / (x1 - x0)

    def to_px(uv):  # photo pixel (centre convention) -> display pixel centre
        return ((uv[0] - x0) * s - 0.5, (uv[1] - y0) * s - 0.5)

    detected = [n for n in clicked if n in set(detected)]
    _draw_photo_marks(main, clicked, reprojected, to_px, crop=crop, detected=detected)
    _draw_marker_legend(main, with_reprojected=any(n in reprojected for n in clicked), ms=9 if crop else 6,
                        clicked=len(detected) < len(clicked), detected=bool(detected))
    cv.paste(main.image, 0, top)
    cv.rect(0, top, main_w - 1, top + main_h - 1, outline="#000000")
    Rn = [n for n in clicked if n in reprojected]
    err = np.array([np.linalg.norm(np.subtract(reprojected[n], clicked[n])) for n in Rn]) if Rn else np.zeros(0)
    cv.text(10, cv.size[1] - 30, _photo_title(name, len(clicked), err, len(detected)), 11, color=_INK, anchor="ls")
    _draw_thumbnail(cv, img, box if crop else None, x=int(round(0.865 * width_px)), w=int(round(0.13 * width_px)),
                    bottom=cv.size[1] - bottom, height=0.3 * cv.size[1])
    return cv


def _draw_thumbnail(cv: Canvas, img: np.ndarray, box, *, x: int, w: int, bottom: int, height: float) -> None:
    """The whole photo small, centred in its box, with the crop drawn on it and its size above."""
    H, W = img.shape[:2]
    tw = w
    th = int(round(w * H / W))
    if th > height:
        th = int(round(height))
        tw = int(round(th * W / H))
    tx = x + (w - tw) // 2
    ty = int(round(bottom - height / 2 - th / 2))
    cv.paste(_resample(img, (-0.5, W - 0.5, -0.5, H - 0.5), (tw, th)), tx, ty)
    cv.rect(tx - 1, ty - 1, tx + tw, ty + th, outline="#000000")
    if box is not None:
        s = tw / W
        mk = cv.marks(tx, ty, tw, th)
        bx0, bx1, by0, by1 = ((box[0] + 0.5) * s - 0.5, (box[1] + 0.5) * s - 0.5,
                              (box[2] + 0.5) * s - 0.5, (box[3] + 0.5) * s - 0.5)
        for p, q in (((bx0, by0), (bx1, by0)), ((bx1, by0), (bx1, by1)), ((bx1, by1), (bx0, by1)), ((bx0, by1), (bx0, by0))):
            mk.line(p, q, _REPROJ, px(1.2))
        mk.done()
    cv.text(tx + tw / 2, ty - 5, f"{W}x{H} px", 8, color=_INK, anchor="md")


def photo_figure(path, *, name: str, image_path=None, camera=None, clicked: dict, reprojected: dict,
                 width_px: int = 960, detected=()) -> Path:
    """A photograph with its clicked CPs (hollow green circles; blue: the ``detected`` ones, ``run --auto``'s
    landmark model's) and their reprojections (red crosses).

    ``clicked`` / ``reprojected``: CP name -> (u, v) pixels (OpenCV: (0, 0) is
    the centre of the top-left pixel).  A thin line joins each click to its
    reprojection; each CP is named beside its marker.  When the CPs cover a
    small part of the photo, the figure is a crop around them (Lanczos
    resampled; the crop box is drawn on a thumbnail of the whole photo).
    """
    cv = photo_canvas(name=name, image_path=image_path, camera=camera, clicked=clicked, reprojected=reprojected,
                      width_px=width_px, detected=detected)
    return cv.png(Path(path), compress_level=PNG_LEVEL)


def photo_canvas(*, name: str, image_path=None, camera=None, clicked: dict, reprojected: dict,
                 width_px: int = 960, detected=()) -> Canvas:
    """The :class:`~facelift.viz.canvas.Canvas` of :func:`photo_figure` (not written)."""
    img = _photo_pixels(image_path, camera)
    H, W = img.shape[:2]
    names = list(clicked)
    pts = np.array([clicked[n] for n in names] + [reprojected[n] for n in names if n in reprojected],
                   float).reshape(-1, 2)
    box, crop = _photo_crop(pts, W, H)
    return _compose_photo(img, box, crop, name=name, clicked=clicked, reprojected=reprojected, width_px=width_px,
                          detected=detected)


# ---------------------------------------------------------------- error heat map

def _heatmap_panels(maps: dict, gt, before, after):
    """``([(title, mesh, err_mm)], focus points, region mesh, region faces)`` for the two forms of ``maps``."""
    if gt is not None:
        idx = np.asarray(maps["vertices"], dtype=np.int64)
        e_in = np.full(gt.n_vertices, np.nan)
        e_res = np.full(gt.n_vertices, np.nan)
        e_in[idx] = np.asarray(maps["input_mm"], float)
        e_res[idx] = np.asarray(maps["result_mm"], float)
        if maps.get("counted") is not None:  # vertices outside the summary's region: no value (grey)
            off = idx[~np.asarray(maps["counted"], bool)]
            e_in[off] = np.nan
            e_res[off] = np.nan
        return [("Input body", gt, e_in), ("Result", gt, e_res)], gt.V[idx], gt, np.isfinite(e_in)[gt.F].all(1)
    if before is None or after is None:
        raise ValueError("error_heatmap_figure: give gt, or both before and after")
    panels = [("Input body", before, np.asarray(maps["input_mm"], float)),
              ("Result", after, np.asarray(maps["result_mm"], float))]
    ok = np.isfinite(panels[1][2])
    focus = after.V[ok] if ok.any() else after.V
    return panels, focus, after, np.isfinite(panels[1][2])[after.F].all(1)


def _stats_line(e: np.ndarray, summary: dict | None = None) -> str:
    """``mean, p95, max`` in mm: the summary's own numbers (eval.json's) when given, else of the finite ``e``."""
    if summary is not None:
        return f"mean {summary['mean_mm']:.2f}, p95 {summary['p95_mm']:.2f}, max {summary['max_mm']:.2f} mm"
    f = e[np.isfinite(e)]
    return f"mean {f.mean():.2f}, p95 {np.percentile(f, 95):.2f}, max {f.max():.2f} mm" if f.size else "no values"


def heatmap_scale(maps: dict, result_mm: np.ndarray) -> tuple[float, str]:
    """Top of the heat map's colour scale (mm) and how it was chosen, for the legend.

    The result's face error sets it: its 95th percentile (eval.json's
    ``result.p95_mm`` when ``maps`` carries the summary, else of the finite
    ``result_mm``) rounded up to a nice number (:func:`facelift.viz.viewer.error_range`),
    so that the millimetre-scale errors of the face are told apart; larger
    values (the input body's, mostly) take the top colour.  ``maps["max_mm"]``
    overrides it.  Review finding: a scale set by the input's eye pockets (a few cm)
    drew the whole result face in one colour.
    """
    if maps.get("max_mm"):
        return float(maps["max_mm"]), "scale set by the caller"
    summary = (maps.get("summary") or {}).get("result")
    p95 = float(summary["p95_mm"]) if summary else float(np.nanpercentile(result_mm, 95)) \
        if np.isfinite(result_mm).any() else 1.0
    return error_range(np.array([p95]), q=100.0), "the result's face p95, rounded up (larger errors: top colour)"


def _colour_bar(cv: Canvas, x: int, y: int, w: int, h: int, *, vmax: float, ticks, label: str) -> None:
    """A vertical colour bar of :func:`error_colormap` from 0 (bottom) to ``vmax`` in the box ``(x, y, w, h)``.

    The top 5% of the box is an "extend max" arrow: values above ``vmax`` get the top colour.
    """
    lut = np.round(error_colormap(256) * 255).astype(np.uint8)
    tip = int(round(0.05 * h))
    y, h = y + tip, h - tip
    rows = lut[np.clip(((h - 1 - np.arange(h)) + 0.5) / h * 256, 0, 255).astype(int)]
    cv.paste(np.repeat(rows[:, None, :], w, axis=1), x, y)
    cols = np.arange(w, dtype=np.float64)
    for i in range(tip):
        half = (w / 2) * (i + 0.5) / tip  # triangle half-width at row i from the apex
        cover = np.clip(half + 0.5 - np.abs(cols - (w - 1) / 2), 0, 1)[:, None]
        row = np.asarray(cv.image)[y - tip + i, x:x + w].astype(np.float64)
        cv.paste(np.round(row + cover * (lut[-1] - row)).astype(np.uint8)[None], x, y - tip + i)
    mk = cv.marks(x - 2, y - tip - 2, w + 4, tip + 3)
    mk.line((1.5, tip + 1.5), ((w + 3) / 2, 1.5), "#000000", 1.0)
    mk.line(((w + 3) / 2, 1.5), (w + 1.5, tip + 1.5), "#000000", 1.0)
    mk.done()
    cv.rect(x, y, x + w - 1, y + h - 1, outline="#000000")
    for t in ticks:
        ty = y + (h - 1) * (1 - t / vmax)
        cv.rect(x + w, round(ty), x + w + 4, round(ty), fill="#000000")
        cv.text(x + w + 7, ty, f"{t:g}", 9.5, color=_INK, anchor="lm")
    tw = max(cv.text_size(f"{t:g}", 9.5)[0] for t in ticks)
    cv.vertical_text(x + w + 12 + tw + px(10.5) * 0.7, y + h / 2, label, 10.5, color=_INK)


def _compose_heatmap(images, titles, *, panel, vmax: float, heading, footnote: str) -> Canvas:
    """2 x 2 panels (rows front and three-quarter; columns input body and result), titles, colour bar."""
    w, h = int(panel[0]), int(panel[1])
    left, top = 35, 112
    cv = Canvas(2 * w + 150, 2 * h + 162)  # the colour bar, its ticks and its vertical label inside
    cv.lines(cv.size[0] / 2, 12, heading, 13, bold=True, color=_INK)
    cv.text(10, cv.size[1] - 14, footnote, 9.5, color=_INK, anchor="ls")
    for i, view in enumerate(("front", "threequarter")):
        for j in range(2):
            cv.paste(images[i][j], left + j * w, top + i * h)
        cv.vertical_text(left - px(11) * 0.9, top + i * h + h / 2, _VIEW_TITLES[view], 11, color=_INK)
    for j, t in enumerate(titles):
        cv.lines(left + j * w + w / 2, top - 8, t, 11.5, color=_INK, bottom=True)
    _colour_bar(cv, 2 * w + 55, int(0.25 * cv.size[1]), 22, int(0.5 * cv.size[1]), vmax=vmax, ticks=error_ticks(vmax),
                label="distance to the ground truth (mm)")
    return cv


def error_heatmap_figure(path, *, maps: dict, gt: Mesh | None = None, before: Mesh | None = None,
                         after: Mesh | None = None, up=None, front=None, panel=(440, 480)) -> Path:
    """Error heat maps on the face, input body and result side by side, in mm with a colour bar.

    Two forms of ``maps``:

    * on the ground-truth surface (as :func:`facelift.evaluation.evaluate.face_errors`
      computes them): ``gt`` is the true mesh, ``maps["vertices"]`` the face
      vertices of ``gt`` and ``maps["input_mm"]`` / ``maps["result_mm"]``
      their distances to the input body and to the result; both panels show
      the true face, coloured by each distance;
    * on the meshes themselves: ``before`` and ``after`` with
      ``maps["input_mm"]`` (n_before,) and ``maps["result_mm"]`` (n_after,)
      (NaN: no value, drawn grey).

    Optional keys (as :func:`~facelift.evaluation.evaluate.face_errors` gives them):
    ``counted`` (bool per vertex: in the summary's region; the others are
    drawn grey), ``summary`` ({"input"|"result": stats}: the titles print these
    numbers, the same as eval.json), ``region`` (its name, for the heading).

    Both panels share one colour scale, 0 to :func:`heatmap_scale` (the
    result's face p95, stated in the footnote).  Rows: front and three-quarter views.
    """
    from facelift.viz.render import Renderer

    up = _norm((0, 0, 1) if up is None else up)
    panels, focus, region_mesh, region = _heatmap_panels(maps, gt, before, after)
    front = _norm(default_front(region_mesh, region.astype(np.int8), up) if front is None else front)
    vmax, scale_note = heatmap_scale(maps, panels[1][2])
    lo, hi = focus.min(0), focus.max(0)
    hh = 0.62 * float((hi - lo).max())
    corners = 0.5 * (lo + hi) - 0.15 * hh * front + hh * _CUBE
    r = Renderer.get()
    gpus = [r.upload(m.V, m.F, colors=_error_rgb(e, vmax)) for _, m, e in panels]
    try:
        images = [[_picture(r, g, _camera(corners, view=view, up=up, front=front, size=panel), wireframe=False,
                            tinted=True) for g in gpus] for view in ("front", "threequarter")]
    finally:
        for g in gpus:
            g.release()
    summary = maps.get("summary") or {}
    titles = [[t, _stats_line(e, summary.get(k))] for (t, _, e), k in zip(panels, ("input", "result"))]
    region = maps.get("region") or ("every true face vertex" if gt is not None else "the vertices with a value")
    n = (summary.get("result") or {}).get("n")
    heading = [f"Face error to the ground truth on {region.split(' (')[0]}",
               ", ".join(x for x in (region.partition(" (")[2].rstrip(")"),
                                     f"{n:,} surface samples: the numbers of eval.json" if n else "") if x)]
    footnote = (f"Colour scale 0 to {vmax:g} mm: {scale_note}."
                + (" Grey: not counted (unseen by the photographs)." if maps.get("counted") is not None else ""))
    return _compose_heatmap(images, titles, panel=panel, vmax=vmax, heading=heading,
                            footnote=footnote).png(Path(path), compress_level=PNG_LEVEL)


# ---------------------------------------------------------------- all figures of a run

def _safe_name(name) -> str:
    return "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(name))


def _photo_key(ph: dict) -> str:
    return f"photo_{_safe_name(ph['name'])}"


def _photo_signature(ph: dict) -> tuple:
    """Everything :func:`photo_canvas` reads of a ``photos`` entry (the camera only for its size)."""
    cam = ph.get("camera")
    path = ph.get("image_path")
    return (str(ph["name"]), None if path is None else str(path), tuple((ph.get("clicked") or {}).items()),
            tuple((ph.get("reprojected") or {}).items()),
            None if cam is None else (int(cam.width), int(cam.height)), tuple(sorted(ph.get("detected") or ())))


def photo_figures_ahead(photos) -> dict[str, tuple[tuple, bytes]]:
    """``{figure name: (inputs, PNG bytes)}``: the photo figures of :func:`figures`, encoded, for its ``ready``.

    They need only the case and its triangulation, so :func:`facelift.api.report_head_start` renders them
    while the surgery runs (in a forked process); ``inputs`` is what each figure was drawn from, and
    :func:`figures` uses the bytes only for an entry of ``photos`` with the same inputs.
    """
    from facelift.viz.render import png_bytes

    return {_photo_key(ph): (_photo_signature(ph), png_bytes(
        np.asarray(photo_canvas(name=str(ph["name"]), image_path=ph.get("image_path"), camera=ph.get("camera"),
                                clicked=ph.get("clicked") or {}, reprojected=ph.get("reprojected") or {},
                                detected=ph.get("detected") or ()).image),
        compress_level=PNG_LEVEL)) for ph in photos or ()}


def figures(outdir, *, before: Mesh | None, after: Mesh, face_kind=None, up=(0, 0, 1), front=None,
            photos=(), error_maps: dict | None = None, ready: dict | None = None) -> dict[str, Path]:
    """Write the report's PNG figures into ``outdir``; return {figure name: path}.

    Parameters
    ----------
    outdir : folder (created if needed)
    before : the input body (metres), or None
    after : the result (metres); ``face_kind`` (m,) int: 0 body, 1 mask, 2 bridge, 3 hole fill
    up : (3,) world up; front : (3,) direction the face looks to (default from the mask normals)
    photos : list of dicts ``name``, ``image_path`` (or None), ``camera``
        (:class:`facelift.geometry.cameras.Camera`), ``clicked`` {cp: (u, v)},
        ``reprojected`` {cp: (u, v)}
    error_maps : optional, see :func:`error_heatmap_figure` (keys ``input_mm``,
        ``result_mm`` and either ``gt`` + ``vertices`` or per-mesh arrays)
    ready : optional :func:`photo_figures_ahead` of (some of) ``photos``: those written as they are
        (when drawn from the same inputs), the others drawn here; or a function of no argument returning
        it, called once the before/after views are written (e.g. :meth:`facelift.background.Forked.result`
        of a child drawing them: it gets that much longer)

    Returns
    -------
    dict with keys ``before_after_front``, ``before_after_threequarter``,
    ``before_after_side``, ``photo_<camera>`` and ``error_heatmap`` (when
    ``error_maps`` is given), in that order.

    The input body and the result are uploaded once for the three views.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    up = _norm(up)
    front = _norm(default_front(after, face_kind, up) if front is None else front)
    out: dict[str, Path] = {}
    panel = PANEL
    cams = _before_after_cameras(after, face_kind, up, front, panel)

    def write(key: str, cv: Canvas) -> None:
        # (encoding in a background thread was measured slower on 2 cores: the rasteriser's threads use both)
        out[key] = cv.png(outdir / f"fig_{key}.png", compress_level=PNG_LEVEL)

    shown = _upload_before_after(before, after, face_kind, cameras=list(cams.values()))
    try:
        for view, cam in cams.items():
            write(f"before_after_{view}", _before_after_canvas(shown, cam, face_kind=face_kind, view=view, panel=panel))
    finally:
        for s in shown:
            s.gpu.release()
    if callable(ready):
        ready = ready() if photos else None
    for ph in photos or ():
        key = _photo_key(ph)
        pre = (ready or {}).get(key)
        if pre is not None and pre[0] == _photo_signature(ph):
            from facelift.viz.render import save_png_bytes

            save_png_bytes(outdir / f"fig_{key}.png", pre[1])
            out[key] = outdir / f"fig_{key}.png"
            continue
        write(key, photo_canvas(name=str(ph["name"]), image_path=ph.get("image_path"), camera=ph.get("camera"),
                                clicked=ph.get("clicked") or {}, reprojected=ph.get("reprojected") or {},
                                detected=ph.get("detected") or ()))
    if error_maps is not None:
        em = dict(error_maps)
        gt = em.pop("gt", None)
        out["error_heatmap"] = error_heatmap_figure(outdir / "fig_error_heatmap.png", maps=em, gt=gt,
                                                    before=before, after=after, up=up,
                                                    front=None if gt is not None else front)
    return out
