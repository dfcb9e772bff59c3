"""Pictures and a self-contained HTML report for every run.

``facelift run`` writes, beside the result, PNG figures rendered offscreen on
the CPU with exact cameras (:mod:`facelift.viz.render`):

* ``fig_before_after_{front,threequarter,side}.png``: the input body and the
  result, shaded and wireframe, the mask, bridges and hole fills in their
  region colours (:data:`facelift.viz.viewer.KIND_COLORS`);
* ``fig_photo_<camera>.png``: each photograph with the clicked control
  points and their reprojections from the triangulated 3D points;
* ``fig_error_heatmap.png`` (``facelift eval``): the distance to the ground
  truth on the face, in mm with a colour bar, input body and result side by
  side;

and ``report.html``: one file that opens from disk with no network (CSS
inline, images as base64 data URIs, no script), holding the figures, the
inputs, the reprojection errors per CP and view, the stage timings, the
counts and the validity checks (passed in green, failed in red).

Region colours are composited from two renders of the same camera: a smooth
shaded grey render gives the shading ``s = I / albedo`` and an unlit render
of the unshared triangles gives the exact per-face colour ``c``; the pixel is
``c * s``.  Every render is supersampled 2x and box-filtered, so edges are
antialiased while the cameras stay exact.
"""

from __future__ import annotations

import base64
import datetime as _dt
import html
import io
import json
from pathlib import Path

import numpy as np

from facelift.geometry.mesh import Mesh
from facelift.viz.viewer import (KIND_COLORS, KIND_NAMES, NO_ERROR_COLOR, default_front, error_colormap, error_range,
                     error_ticks, hex_to_rgb)

__all__ = ["figures", "write_report", "build_report", "rebuild_report", "error_heatmap_figure",
           "before_after_figure", "photo_figure", "VIEWS"]

#: The report's three views: name -> (azimuth, elevation) in degrees about ``up`` from ``front``.
VIEWS = {"front": (0.0, 0.0), "threequarter": (40.0, 5.0), "side": (90.0, 0.0)}
_VIEW_TITLES = {"front": "front", "threequarter": "three-quarter", "side": "side"}
_BG = (1.0, 1.0, 1.0)
_GREY = 0.82
_SS = 2  # supersampling factor


# ---------------------------------------------------------------- rendering helpers

def _downsample(img: np.ndarray, k: int) -> np.ndarray:
    if k == 1:
        return img
    h, w = img.shape[0] // k * k, img.shape[1] // k * k
    a = img[:h, :w].astype(np.float64).reshape(h // k, k, w // k, k, -1).mean(axis=(1, 3))
    return np.clip(np.round(a), 0, 255).astype(np.uint8)


def _camera(points, *, view: str, up, front, size):
    from facelift.viz.render import view_camera

    az, el = VIEWS[view]
    return view_camera(points, azimuth_deg=az, elevation_deg=el, up=up, front=front,
                       size=(size[0] * _SS, size[1] * _SS), fov_deg=25.0, margin=0.04)


def _render_colored(V, F, cam, *, face_rgb=None, vertex_rgb=None, wireframe=False) -> np.ndarray:
    """Smooth-shaded render with exact per-face (or per-vertex) colours; ``(h, w, 3) uint8`` at camera size / _SS."""
    from facelift.viz.render import render

    grey, depth = render(V, F, cam, colors=(_GREY, _GREY, _GREY), background=_BG, wireframe=wireframe,
                         wire_color=(0.16, 0.17, 0.19))
    hit = np.isfinite(depth)
    if face_rgb is None and vertex_rgb is None:
        return _downsample(grey, _SS)
    if face_rgb is not None:
        Vu = np.asarray(V)[np.asarray(F)].reshape(-1, 3)
        Fu = np.arange(len(Vu)).reshape(-1, 3)
        albedo, _ = render(Vu, Fu, cam, colors=np.repeat(face_rgb, 3, axis=0), background=_BG, shaded=False)
    else:
        albedo, _ = render(V, F, cam, colors=vertex_rgb, background=_BG, shaded=False)
    shade = grey.astype(np.float64) / (255.0 * _GREY)
    out = np.where(hit[..., None], albedo.astype(np.float64) * shade, 255.0 * np.asarray(_BG))
    return _downsample(np.clip(np.round(out), 0, 255).astype(np.uint8), _SS)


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
    c = 0.5 * (lo + hi)
    h = 0.5 * float((hi - lo).max())
    c = c - 0.3 * h * np.asarray(front)
    corners = np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)
    return c + h * corners


def _mpl():
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    return Figure


def _save_fig(fig, path: Path, *, dpi=100) -> Path:
    from facelift.io.atomic import atomic_write_bytes

    buf = io.BytesIO()
    fig.savefig(buf, format="png", dpi=dpi, facecolor="white")
    return atomic_write_bytes(path, buf.getvalue())


def _kind_rgb(face_kind) -> np.ndarray:
    lut = np.array([hex_to_rgb(c) for c in KIND_COLORS])
    return lut[np.asarray(face_kind, dtype=np.int64)]


def _norm(v) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    return v / np.linalg.norm(v)


# ---------------------------------------------------------------- figures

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
    cam = _camera(_face_frame_points(after, face_kind, up, front), view=view, up=up, front=front, size=panel)
    meshes = ([("Input body", before, None)] if before is not None else []) + [("Result", after, face_kind)]
    cols = [(t, m, k, False) for t, m, k in meshes] + [(t, m, k, True) for t, m, k in meshes]
    Figure = _mpl()
    w_in, h_in = panel[0] / 100, panel[1] / 100
    W_in, H_in = w_in * len(cols), h_in + 1.25
    fig = Figure(figsize=(W_in, H_in))
    gs = fig.add_gridspec(1, len(cols), left=0, right=1, top=1 - 0.72 / H_in, bottom=0.5 / H_in, wspace=0.0)
    for j, (title, mesh, kind, wire) in enumerate(cols):
        face_rgb = _kind_rgb(kind) if kind is not None else None
        img = _render_colored(mesh.V, mesh.F, cam, face_rgb=face_rgb, wireframe=wire)
        ax = fig.add_subplot(gs[0, j])
        ax.imshow(img, interpolation="none")  # rendered at the panel size: no resampling
        ax.set_xticks([])
        ax.set_yticks([])
        for sp in ax.spines.values():
            sp.set_visible(False)
        ax.set_title(f"{title}, {'wireframe' if wire else 'shaded'}\n{mesh.n_faces:,} triangles", fontsize=11.5, pad=4)
    from matplotlib.patches import Patch

    if face_kind is not None:
        counts = np.bincount(np.asarray(face_kind, np.int64), minlength=len(KIND_NAMES))
        handles = [Patch(facecolor=KIND_COLORS[k], edgecolor="#555", label=f"{KIND_NAMES[k]} ({counts[k]:,} triangles)")
                   for k in range(len(KIND_NAMES))]
        fig.legend(handles=handles, loc="lower center", ncol=len(handles), frameon=False, fontsize=11,
                   handlelength=1.2, columnspacing=1.6, bbox_to_anchor=(0.5, 0.0))
    fig.text(0.006, 1 - 0.1 / H_in, f"{_VIEW_TITLES[view]} view", fontsize=13.5, va="top", fontweight="bold")
    return _save_fig(fig, Path(path))


def photo_figure(path, *, name: str, image_path=None, camera=None, clicked: dict, reprojected: dict,
                 width_px: int = 960) -> Path:
    """A photograph with its clicked CPs (hollow green circles) and their reprojections (red crosses).

    ``clicked`` / ``reprojected``: CP name -> (u, v) pixels (OpenCV: (0, 0) is
    the centre of the top-left pixel).  A thin line joins each click to its
    reprojection.  When the CPs cover a small part of the photo, the figure is
    a crop around them (the crop box is drawn on a thumbnail of the whole
    photo).
    """
    from matplotlib import patheffects

    img = None
    if image_path is not None and Path(image_path).is_file():
        from PIL import Image

        with Image.open(image_path) as im:
            img = np.asarray(im.convert("RGB"))
    if img is None:
        W = int(camera.width) if camera is not None else 1000
        H = int(camera.height) if camera is not None else 1000
        img = np.full((H, W, 3), 235, np.uint8)
    H, W = img.shape[:2]
    names = [n for n in clicked]
    C = np.array([clicked[n] for n in names], float).reshape(-1, 2)
    Rn = [n for n in names if n in reprojected]
    Rp = np.array([reprojected[n] for n in Rn], float).reshape(-1, 2)
    err = np.array([np.linalg.norm(np.subtract(reprojected[n], clicked[n])) for n in Rn]) if Rn else np.zeros(0)
    pts = np.vstack([C, Rp]) if len(Rp) else C
    lo, hi = (pts.min(0), pts.max(0)) if len(pts) else (np.zeros(2), np.array([W - 1, H - 1.0]))
    span = max(float((hi - lo).max()), 0.05 * max(W, H))
    c = 0.5 * (lo + hi)
    half = 0.5 * span * 1.35 + 0.04 * max(W, H)
    x0, x1 = max(-0.5, c[0] - half), min(W - 0.5, c[0] + half)
    y0, y1 = max(-0.5, c[1] - half), min(H - 0.5, c[1] + half)
    crop = (x1 - x0) * (y1 - y0) < 0.8 * W * H

    Figure = _mpl()
    aspect = (y1 - y0) / (x1 - x0) if crop else H / W
    fw = width_px / 100
    fig = Figure(figsize=(fw, fw * aspect * 0.86 + 0.75))
    ax = fig.add_axes([0.0, 0.55 / (fw * aspect * 0.86 + 0.75), 0.86, 1 - 0.75 / (fw * aspect * 0.86 + 0.75)])
    ax.imshow(img, interpolation="lanczos" if crop else "antialiased")
    if crop:
        ax.set_xlim(x0, x1)
        ax.set_ylim(y1, y0)
    ax.set_xticks([])
    ax.set_yticks([])
    halo = [patheffects.withStroke(linewidth=2.6, foreground="white")]
    for n in Rn:
        a, b = clicked[n], reprojected[n]
        ax.plot([a[0], b[0]], [a[1], b[1]], color="#ffd33d", lw=1.2, zorder=3)
    ms = 9 if crop else 6
    ax.scatter(C[:, 0], C[:, 1], s=ms * ms, facecolors="none", edgecolors="#22c55e", linewidths=1.8, zorder=4,
               label="clicked")
    if len(Rp):
        ax.scatter(Rp[:, 0], Rp[:, 1], s=ms * ms * 0.9, marker="x", color="#e11d48", linewidths=1.8, zorder=5,
                   label="reprojected")
    fs = 8.0 if len(names) <= 20 else 7.0
    for n, (u, v), (dx, dy) in zip(names, C, _label_offsets(names, C, ax, fig, fs)):
        ax.annotate(n, (u, v), xytext=(dx, dy), textcoords="offset points", fontsize=fs, color="#111",
                    ha="left" if dx > 0 else "right", va="center", path_effects=halo, zorder=6, clip_on=True)
    leg = ax.legend(loc="lower left", fontsize=9, framealpha=0.9)
    leg.set_zorder(10)
    rms = float(np.sqrt(np.mean(err ** 2))) if len(err) else float("nan")
    title = f"{name}: {len(names)} clicked CPs"
    if len(err):
        title += f", reprojection error RMS {rms:.2f} px, max {err.max():.2f} px"
    fig.text(0.01, 0.3 / (fw * aspect * 0.86 + 0.75), title, fontsize=11)
    # thumbnail of the whole photo with the crop box
    tax = fig.add_axes([0.865, 0.55 / (fw * aspect * 0.86 + 0.75), 0.13, 0.3])
    tax.imshow(img, interpolation="antialiased")
    tax.set_xticks([])
    tax.set_yticks([])
    tax.set_title(f"{W}x{H} px", fontsize=8)
    if crop:
        from matplotlib.patches import Rectangle

        tax.add_patch(Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="#e11d48", lw=1.2))
    return _save_fig(fig, Path(path))


def _label_offsets(names, C, ax, fig, fontsize) -> list[tuple[float, float]]:
    """Greedy label placement: for each CP the first of eight offsets (points) whose text box overlaps no
    marker and no label placed before; falls back to the least crowded one."""
    if len(C) == 0:
        return []
    fig.canvas.draw() if fig.canvas is not None and hasattr(fig.canvas, "draw") else None
    P = ax.transData.transform(C) * 72.0 / fig.dpi  # display points, y up
    cw, ch = 0.55 * fontsize, 1.1 * fontsize  # character width, line height (points)
    cands = [(6, 0), (6, 7), (6, -7), (-6, 0), (-6, 7), (-6, -7), (6, 13), (6, -13)]
    boxes: list[tuple[float, float, float, float]] = []
    out = []
    r = 3.5  # marker radius (points)

    def area(b, c):
        return max(0.0, min(b[2], c[2]) - max(b[0], c[0])) * max(0.0, min(b[3], c[3]) - max(b[1], c[1]))

    for n, p in zip(names, P):
        w = cw * len(n)
        best, best_cost = cands[0], np.inf
        for dx, dy in cands:
            x0 = p[0] + dx if dx > 0 else p[0] + dx - w
            b = (x0, p[1] + dy - ch / 2, x0 + w, p[1] + dy + ch / 2)
            cost = sum(area(b, c) for c in boxes) + sum(area(b, (q[0] - r, q[1] - r, q[0] + r, q[1] + r)) for q in P)
            if cost < best_cost:
                best, best_cost = (dx, dy), cost
            if cost == 0:
                break
        dx, dy = best
        x0 = p[0] + dx if dx > 0 else p[0] + dx - w
        boxes.append((x0, p[1] + dy - ch / 2, x0 + w, p[1] + dy + ch / 2))
        out.append((dx, dy))
    return out


def _error_rgb(err_mm: np.ndarray, vmax: float) -> np.ndarray:
    lut = error_colormap(256)
    e = np.asarray(err_mm, float)
    out = np.tile(hex_to_rgb(NO_ERROR_COLOR), (len(e), 1))
    ok = np.isfinite(e)
    out[ok] = lut[np.clip(np.round(e[ok] / vmax * 255), 0, 255).astype(int)]
    return out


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

    Both panels share one colour scale, 0 to :func:`facelift.viz.viewer.error_range`.
    Rows: front and three-quarter views.
    """
    up = _norm((0, 0, 1) if up is None else up)
    if gt is not None:
        idx = np.asarray(maps["vertices"], dtype=np.int64)
        e_in = np.full(gt.n_vertices, np.nan)
        e_res = np.full(gt.n_vertices, np.nan)
        e_in[idx] = np.asarray(maps["input_mm"], float)
        e_res[idx] = np.asarray(maps["result_mm"], float)
        panels = [("Input body", gt, e_in), ("Result", gt, e_res)]
        focus = gt.V[idx]
        region_mesh, region = gt, np.isfinite(e_in)[gt.F].all(1)
    else:
        if before is None or after is None:
            raise ValueError("error_heatmap_figure: give gt, or both before and after")
        panels = [("Input body", before, np.asarray(maps["input_mm"], float)),
                  ("Result", after, np.asarray(maps["result_mm"], float))]
        ok = np.isfinite(panels[1][2])
        focus = after.V[ok] if ok.any() else after.V
        region_mesh, region = after, np.isfinite(panels[1][2])[after.F].all(1)
    kind = region.astype(np.int8)
    front = _norm(default_front(region_mesh, kind, up) if front is None else front)
    vmax = float(maps.get("max_mm") or error_range(panels[0][2], panels[1][2]))
    lo, hi = focus.min(0), focus.max(0)
    h = 0.62 * float((hi - lo).max())
    cc = 0.5 * (lo + hi) - 0.15 * h * front
    corners = cc + h * np.array([[sx, sy, sz] for sx in (-1, 1) for sy in (-1, 1) for sz in (-1, 1)], float)

    Figure = _mpl()
    w_in, h_in = panel[0] / 100, panel[1] / 100
    W_in, H_in = 2 * w_in + 1.3, 2 * h_in + 1.3
    fig = Figure(figsize=(W_in, H_in))
    gs = fig.add_gridspec(2, 2, left=0.35 / W_in, right=(2 * w_in + 0.35) / W_in, top=1 - 1.0 / H_in,
                          bottom=0.3 / H_in, wspace=0, hspace=0)
    for i, view in enumerate(("front", "threequarter")):
        cam = _camera(corners, view=view, up=up, front=front, size=panel)
        for j, (title, mesh, e) in enumerate(panels):
            img = _render_colored(mesh.V, mesh.F, cam, vertex_rgb=_error_rgb(e, vmax))
            ax = fig.add_subplot(gs[i, j])
            ax.imshow(img, interpolation="none")  # rendered at the panel size: no resampling
            ax.set_xticks([])
            ax.set_yticks([])
            for s in ax.spines.values():
                s.set_visible(False)
            if i == 0:
                f = e[np.isfinite(e)]
                stats = f"mean {f.mean():.2f}, p95 {np.percentile(f, 95):.2f}, max {f.max():.2f} mm" if f.size else "no values"
                ax.set_title(f"{title}\n{stats}", fontsize=11.5, pad=6)
            if j == 0:
                ax.set_ylabel(_VIEW_TITLES[view], fontsize=11, labelpad=6)
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import ListedColormap, Normalize

    cax = fig.add_axes([(2 * w_in + 0.55) / W_in, 0.25, 0.22 / W_in, 0.5])
    sm = ScalarMappable(norm=Normalize(0, vmax), cmap=ListedColormap(error_colormap(256)))
    cb = fig.colorbar(sm, cax=cax, ticks=error_ticks(vmax), extend="max")
    cb.set_label("distance to the ground truth (mm)", fontsize=10.5)
    cb.ax.tick_params(labelsize=9.5)
    fig.suptitle("Face error to the ground truth (every true face vertex, eye and mouth pockets included;\neval.json counts only the surface the photographs see)", fontsize=13, fontweight="bold", y=1 - 0.12 / H_in, va="top")
    return _save_fig(fig, Path(path))


def figures(outdir, *, before: Mesh | None, after: Mesh, face_kind=None, up=(0, 0, 1), front=None,
            photos=(), error_maps: dict | None = None) -> dict[str, Path]:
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

    Returns
    -------
    dict with keys ``before_after_front``, ``before_after_threequarter``,
    ``before_after_side``, ``photo_<camera>`` and ``error_heatmap`` (when
    ``error_maps`` is given), in that order.
    """
    outdir = Path(outdir)
    outdir.mkdir(parents=True, exist_ok=True)
    up = _norm(up)
    front = _norm(default_front(after, face_kind, up) if front is None else front)
    out: dict[str, Path] = {}
    for view in VIEWS:
        out[f"before_after_{view}"] = before_after_figure(outdir / f"fig_before_after_{view}.png", before=before,
                                                          after=after, face_kind=face_kind, up=up, front=front,
                                                          view=view)
    for ph in photos or ():
        safe = "".join(ch if ch.isalnum() or ch in "-_." else "_" for ch in str(ph["name"]))
        out[f"photo_{safe}"] = photo_figure(outdir / f"fig_photo_{safe}.png", name=str(ph["name"]),
                                            image_path=ph.get("image_path"), camera=ph.get("camera"),
                                            clicked=ph.get("clicked") or {}, reprojected=ph.get("reprojected") or {})
    if error_maps is not None:
        em = dict(error_maps)
        gt = em.pop("gt", None)
        out["error_heatmap"] = error_heatmap_figure(outdir / "fig_error_heatmap.png", maps=em, gt=gt,
                                                    before=before, after=after, up=up,
                                                    front=None if gt is not None else front)
    return out


# ---------------------------------------------------------------- HTML

_CSS = """
:root { --ink:#1f2328; --muted:#59636e; --line:#d1d9e0; --soft:#f6f8fa; --accent:#0969da;
  --ok:#1a7f37; --okbg:#dafbe1; --bad:#cf222e; --badbg:#ffebe9; --warn:#9a6700; --warnbg:#fff8c5; }
* { box-sizing:border-box; }
body { margin:0; color:var(--ink); background:#f3f4f6;
  font:14px/1.5 system-ui, -apple-system, "Segoe UI", Roboto, "Helvetica Neue", Arial, sans-serif; }
header.top { background:#0d1117; color:#f0f6fc; padding:22px 32px 18px; }
header.top .brand { color:#58a6ff; font-weight:700; letter-spacing:.03em; font-size:13px; text-transform:uppercase; }
header.top h1 { margin:4px 0 6px; font-size:26px; font-weight:600; }
header.top .meta { color:#9198a1; font-size:13px; }
header.top .meta span + span::before { content:" · "; }
.badge { display:inline-block; padding:3px 10px; border-radius:999px; font-size:13px; font-weight:600; vertical-align:middle; margin-left:10px; }
.badge.ok { background:var(--okbg); color:var(--ok); } .badge.bad { background:var(--badbg); color:var(--bad); }
main { max-width:1240px; margin:0 auto; padding:22px 24px 40px; }
nav.toc { margin:0 0 18px; font-size:13px; }
nav.toc a { color:var(--accent); text-decoration:none; margin-right:14px; }
section { background:#fff; border:1px solid var(--line); border-radius:10px; padding:18px 22px; margin:0 0 18px; }
section h2 { margin:0 0 12px; font-size:18px; }
section h3 { margin:16px 0 8px; font-size:15px; color:var(--muted); font-weight:600; }
.cards { display:grid; grid-template-columns:repeat(auto-fit, minmax(170px, 1fr)); gap:12px; margin-bottom:18px; }
.card { background:#fff; border:1px solid var(--line); border-radius:10px; padding:12px 16px; }
.card .k { color:var(--muted); font-size:12px; text-transform:uppercase; letter-spacing:.05em; }
.card .v { font-size:22px; font-weight:600; margin-top:2px; }
.card .s { color:var(--muted); font-size:12px; }
.card.ok { border-left:4px solid var(--ok); } .card.bad { border-left:4px solid var(--bad); }
table { border-collapse:collapse; width:100%; font-size:13px; }
th, td { padding:5px 10px; border-bottom:1px solid var(--line); text-align:left; vertical-align:top; }
th { background:var(--soft); font-weight:600; }
td.num, th.num { text-align:right; font-variant-numeric:tabular-nums; }
tr.pass td.status { color:var(--ok); font-weight:600; } tr.fail td.status { color:var(--bad); font-weight:600; }
tr.fail { background:var(--badbg); }
td.good { background:var(--okbg); } td.warn { background:var(--warnbg); } td.poor { background:var(--badbg); }
.bar { position:relative; height:10px; background:var(--soft); border-radius:5px; min-width:120px; }
.bar > span { position:absolute; left:0; top:0; bottom:0; background:#54aeff; border-radius:5px; }
.figs { display:grid; grid-template-columns:repeat(auto-fit, minmax(360px, 1fr)); gap:14px; }
figure { margin:0; }
figure img { width:100%; height:auto; border:1px solid var(--line); border-radius:6px; background:#fff; display:block; }
figcaption { color:var(--muted); font-size:12.5px; margin-top:4px; }
.two { display:grid; grid-template-columns:1fr 1fr; gap:18px; }
@media (max-width: 900px) { .two { grid-template-columns:1fr; } }
.note { color:var(--muted); font-size:12.5px; }
ul.warn { margin:8px 0 0; padding-left:18px; color:var(--warn); }
code { font:12.5px ui-monospace, SFMono-Regular, Menlo, monospace; background:var(--soft); padding:1px 4px; border-radius:4px; }
details summary { cursor:pointer; color:var(--accent); }
pre { background:var(--soft); padding:10px; border-radius:6px; overflow:auto; font-size:12px; }
a.button { display:inline-block; background:var(--accent); color:#fff; text-decoration:none; padding:6px 14px; border-radius:6px; font-weight:600; font-size:13px; }
footer { color:var(--muted); font-size:12px; text-align:center; margin-top:10px; }
"""

#: Topology checks and the value a valid result must have.
_CHECK_EXPECT = [
    ("closed", True, "no boundary edge"),
    ("boundary_edges", 0, "edges with one face"),
    ("edge_manifold", True, "every edge has at most two faces"),
    ("non_manifold_edges", 0, ""),
    ("vertex_manifold", True, "every vertex has one fan of faces"),
    ("non_manifold_vertices", 0, ""),
    ("oriented", True, "neighbouring faces agree on orientation"),
    ("self_intersections_new", 0, "triangle pairs that intersect, made by the surgery"),
    ("degenerate_faces_area", 0, "faces of (nearly) zero area"),
    ("components", 1, "connected pieces"),
]
_CHECK_INFO = ["self_intersections_from_input", "n_vertices", "n_faces", "euler_characteristic", "genus", "boundary_loops", "degenerate_faces_angle",
               "min_angle_deg", "quality_mean", "quality_min", "aspect_mean", "aspect_p95", "aspect_max"]


def _e(x) -> str:
    return html.escape(str(x))


def _fmt(v, nd=3) -> str:
    if v is None:
        return "–"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (int, np.integer)):
        return f"{int(v):,}"
    if isinstance(v, (float, np.floating)):
        if not np.isfinite(v):
            return "–"
        a = abs(float(v))
        if a != 0 and (a < 1e-3 or a >= 1e6):
            return f"{float(v):.3g}"
        if a != 0 and a < 0.1:
            return f"{float(v):.{nd}g}"
        return f"{float(v):,.{nd}f}"
    if isinstance(v, (list, tuple)):
        if all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v) and len(v) <= 4:
            return "(" + ", ".join(_fmt(x) for x in v) + ")"
        return ", ".join(str(x) for x in v)
    if isinstance(v, dict):
        return ", ".join(f"{k}: {_fmt(x)}" for k, x in v.items())
    return str(v)


def _img_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _kv_table(d: dict) -> str:
    rows = "".join(f"<tr><th>{_e(k.replace('_', ' '))}</th><td>{_e(_fmt(v))}</td></tr>" for k, v in d.items())
    return f"<table>{rows}</table>"


def _figure(path: Path, caption: str) -> str:
    return (f'<figure><a href="{_e(Path(path).name)}"><img src="{_img_uri(path)}" alt="{_e(caption)}"></a>'
            f"<figcaption>{_e(caption)}</figcaption></figure>")


def _check_rows(checks: dict) -> tuple[str, int, int]:
    rows, n_pass, n_all = [], 0, 0
    for key, want, what in _CHECK_EXPECT:
        if key not in checks:
            continue
        got = checks[key]
        ok = got == want
        n_all += 1
        n_pass += bool(ok)
        cls = "pass" if ok else "fail"
        rows.append(f'<tr class="{cls}"><td>{_e(key.replace("_", " "))}</td><td class="num">{_e(_fmt(got))}</td>'
                    f'<td class="num">{_e(_fmt(want))}</td><td class="status">{"passed" if ok else "FAILED"}</td>'
                    f"<td class='note'>{_e(what)}</td></tr>")
    return "".join(rows), n_pass, n_all


def _reprojection_table(tri: dict) -> str:
    rows = tri.get("cps") or []
    if not rows:
        return "<p class='note'>No triangulated control points (all given in 3D).</p>"
    views = list(tri.get("views") or sorted({v for r in rows for v in (r.get("errors_px") or {})}))

    def cls(px):
        if px is None:
            return ""
        return "good" if px <= 2.0 else ("warn" if px <= 5.0 else "poor")

    head = "".join(f'<th class="num">{_e(v)}</th>' for v in views)
    body = []
    for r in rows:
        per = r.get("errors_px") or {}
        cells = "".join(f'<td class="num {cls(per.get(v))}">{_e(_fmt(per.get(v), 2))}</td>' for v in views)
        body.append(f"<tr><td>{_e(r.get('cp'))}</td><td>{_e(r.get('source', 'triangulated'))}</td>"
                    f"<td class='num'>{_e(_fmt(r.get('sigma_mm'), 1))}</td><td class='num'>{_e(_fmt(r.get('n_views')))}</td>"
                    f"<td class='num'>{_e(_fmt(r.get('angle_deg'), 1))}</td>"
                    f"<td class='num {cls(r.get('rms_px'))}'>{_e(_fmt(r.get('rms_px'), 2))}</td>{cells}</tr>")
    # a CP clicked once sits on its ray (zero error by construction): only triangulated clicks measure the clicking
    allpx = [p for r in rows if r.get("source", "triangulated") == "triangulated"
             for p in (r.get("errors_px") or {}).values() if p is not None]
    summ = (f"<p class='note'>{len(rows)} CPs; over the {len(allpx)} clicks of triangulated CPs, reprojection error RMS "
            f"{np.sqrt(np.mean(np.square(allpx))):.2f} px, max {max(allpx):.2f} px. "
            "Cells: green ≤ 2 px, yellow ≤ 5 px, red above. Source: triangulated (two photographs or more), "
            "one_view_hull (one photograph: on its ray, at the template's predicted depth, behind the visual hull), "
            "predicted (no click); sd: one standard deviation, along the ray for one_view_hull.</p>") if allpx else ""
    warn = tri.get("warnings") or []
    warn_html = ("<ul class='warn'>" + "".join(f"<li>{_e(w)}</li>" for w in warn) + "</ul>") if warn else ""
    return (summ + "<table><tr><th>control point</th><th>source</th><th class='num'>sd (mm)</th>"
            "<th class='num'>views</th><th class='num'>ray angle (°)</th>"
            f"<th class='num'>RMS (px)</th>{head}</tr>" + "".join(body) + "</table>" + warn_html)


def _timing_table(times: dict) -> str:
    if not times:
        return "<p class='note'>No timings.</p>"
    stages = {k: v for k, v in times.items() if k != "total" and isinstance(v, (int, float))}
    total = times.get("total") or sum(stages.values())
    mx = max(stages.values()) if stages else 1.0
    rows = "".join(f"<tr><td>{_e(k)}</td><td class='num'>{v:.3f}</td><td class='num'>{100 * v / total:.1f}%</td>"
                   f"<td><div class='bar'><span style='width:{100 * v / mx:.1f}%'></span></div></td></tr>"
                   for k, v in stages.items()) if total else ""
    return ("<table><tr><th>stage</th><th class='num'>seconds</th><th class='num'>share</th><th style='width:45%'></th></tr>"
            + rows + f"<tr><th>total</th><th class='num'>{total:.3f}</th><th class='num'>100%</th><th></th></tr></table>")


def _counts_table(counts: dict) -> str:
    flat = {}
    for k, v in (counts or {}).items():
        if isinstance(v, dict):
            for k2, v2 in v.items():
                flat[f"{k.replace('_', ' ')}: {k2}"] = v2
        else:
            flat[k] = v
    rows = "".join(f"<tr><td>{_e(k.replace('_', ' '))}</td><td class='num'>{_e(_fmt(v))}</td></tr>" for k, v in flat.items())
    return f"<table><tr><th>quantity</th><th class='num'>value</th></tr>{rows}</table>"


def _eval_table(ev: dict) -> str:
    rows = []
    for key, label in (("input", "input body"), ("result", "result")):
        e = ev.get(key)
        if isinstance(e, dict):
            rows.append(f"<tr><td>{label}</td>" + "".join(f"<td class='num'>{_e(_fmt(e.get(s), 2))}</td>"
                                                           for s in ("mean_mm", "median_mm", "p95_mm", "max_mm")) + "</tr>")
    extra = f"<p class='note'>{_e(_fmt(ev.get('samples')))} samples of the true face surface" + (
        ", visible from the cameras only" if ev.get("visible_only") else "") + (
        f"; result / input mean error: {ev['ratio_mean']:.2f}" if isinstance(ev.get("ratio_mean"), (int, float)) else "") + ".</p>"
    return ("<table><tr><th>distance of the true face to</th><th class='num'>mean (mm)</th><th class='num'>median (mm)</th>"
            "<th class='num'>p95 (mm)</th><th class='num'>max (mm)</th></tr>" + "".join(rows) + "</table>" + extra)


def write_report(outdir, *, report: dict, figures: dict) -> Path:
    """Write ``outdir/report.html``: self-contained (inline CSS, images as data URIs, no script, no network).

    Parameters
    ----------
    outdir : the run's output folder
    report : the JSON-able run report (the content of ``report.json``).  Keys
        used when present: ``case``, ``template``, ``units``, ``inputs``,
        ``triangulation`` (``views``, ``cps`` rows with ``cp``, ``n_views``,
        ``angle_deg``, ``rms_px``, ``errors_px`` {view: px}, ``warnings``),
        ``timings_s`` (stage -> s, ``total``), ``counts``, ``checks``
        (:func:`facelift.geometry.checks.mesh_checks` plus ``valid``), ``eval``
        (:func:`facelift.evaluation.evaluate.evaluate_run` output); other keys are
        listed under "More details".
    figures : {name: path} as returned by :func:`figures` (``before_after_*``,
        ``photo_*``, ``error_heatmap``); missing files are skipped.

    Returns
    -------
    Path of ``report.html`` (written atomically).
    """
    from facelift import __version__
    from facelift.io.atomic import atomic_write_text, to_jsonable

    outdir = Path(outdir)
    rep = to_jsonable(dict(report))
    figs = {k: Path(v) if (Path(v).is_absolute() or Path(v).is_file()) else outdir / v
            for k, v in (figures or {}).items()}
    figs = {k: p for k, p in figs.items() if p.is_file()}
    checks = rep.get("checks") or {}
    case = rep.get("case") or ""
    case_name = Path(case).parent.name if Path(case).name == "case.json" else Path(case).stem or "run"
    rows, n_pass, n_all = _check_rows(checks)
    valid = checks.get("valid", n_pass == n_all and n_all > 0)
    tri = rep.get("triangulation") or {}
    allpx = [p for r in (tri.get("cps") or []) if r.get("source", "triangulated") == "triangulated"
             for p in (r.get("errors_px") or {}).values() if p is not None]
    times = rep.get("timings_s") or {}
    ev = rep.get("eval")

    cards = [("status", "valid" if valid else "INVALID", f"{n_pass}/{n_all} checks passed", "ok" if valid else "bad")]
    if checks.get("n_faces") is not None:
        cards.append(("result", f"{checks['n_faces']:,}", f"triangles, {checks.get('n_vertices', 0):,} vertices", ""))
    if times:
        cards.append(("surgery time", f"{(times.get('total') or sum(v for v in times.values() if isinstance(v, (int, float)))):.2f} s",
                      f"{len([k for k in times if k != 'total'])} stages", ""))
    if allpx:
        cards.append(("reprojection", f"{np.sqrt(np.mean(np.square(allpx))):.2f} px",
                      f"RMS over {len(allpx)} clicks, max {max(allpx):.2f}", ""))
    if isinstance(ev, dict) and isinstance(ev.get("result"), dict):
        r_, i_ = ev["result"], ev.get("input") or {}
        cards.append(("face error", f"{r_.get('mean_mm', float('nan')):.2f} mm",
                      f"mean (input body {i_.get('mean_mm', float('nan')):.2f} mm)", ""))
    cards_html = "".join(f"<div class='card {c}'><div class='k'>{_e(k)}</div><div class='v'>{_e(v)}</div>"
                         f"<div class='s'>{_e(s)}</div></div>" for k, v, s, c in cards)

    sections = []
    toc = []

    def add(sid, title, body):
        toc.append(f"<a href='#{sid}'>{_e(title)}</a>")
        sections.append(f"<section id='{sid}'><h2>{_e(title)}</h2>{body}</section>")

    ba = [(k, p) for k, p in figs.items() if k.startswith("before_after_")]
    if ba or (outdir / "viewer.html").is_file():
        body = ""
        if (outdir / "viewer.html").is_file():
            body += ("<p><a class='button' href='viewer.html'>Open the interactive 3D viewer</a> "
                     "<span class='note'>(viewer.html in this folder: orbit, before/after, wireframe, control points)</span></p>")
        body += ("<p class='note'>Exact offscreen renders of the same camera for the input body and the result. "
                 "Regions: " + ", ".join(f"<span style='color:{c};font-weight:600'>■</span> {n}"
                                         for n, c in zip(KIND_NAMES, KIND_COLORS)) + ".</p>")
        body += "<div class='figs' style='grid-template-columns:1fr'>" + "".join(_figure(p, k.replace("before_after_", "").replace("threequarter", "three-quarter") + " view")
                                              for k, p in ba) + "</div>"
        add("result", "Before and after", body)
    if "error_heatmap" in figs or ev:
        body = _eval_table(ev) if isinstance(ev, dict) else ""
        if "error_heatmap" in figs:
            body += "<div class='figs' style='grid-template-columns:1fr'>" + _figure(
                figs["error_heatmap"], "distance of the true face to the input body and to the result (mm)") + "</div>"
        add("accuracy", "Accuracy against the ground truth", body)
    photos = [(k, p) for k, p in figs.items() if k.startswith("photo_")]
    body = ""
    if photos:
        body += ("<p class='note'>Green circles: clicked control points; red crosses: the triangulated points "
                 "projected back through each calibrated camera.</p><div class='figs'>"
                 + "".join(_figure(p, k[len("photo_"):]) for k, p in photos) + "</div>")
    body += "<h3>Reprojection errors (pixels) per control point and view</h3>" + _reprojection_table(tri)
    add("cps", "Control points", body)

    inputs = dict(rep.get("inputs") or {})
    info = {"case": case, "template": rep.get("template"), "units": rep.get("units")}
    body_in = inputs.pop("body", None)
    if isinstance(body_in, dict):
        info["body mesh"] = f"{body_in.get('path', '')} ({_fmt(body_in.get('vertices'))} vertices, {_fmt(body_in.get('faces'))} faces)"
    info.update(inputs)
    if isinstance(rep.get("place"), dict):
        for k, v in rep["place"].items():
            info[f"place: {k}"] = v
    add("inputs", "Inputs", _kv_table({k: v for k, v in info.items() if v not in (None, "", [], {})}))
    add("stages", "Stages", "<div class='two'><div><h3>Timings</h3>" + _timing_table(times) +
        "</div><div><h3>Counts</h3>" + _counts_table(rep.get("counts") or {}) + "</div></div>")
    info_rows = "".join(f"<tr><td>{_e(k.replace('_', ' '))}</td><td class='num'>{_e(_fmt(checks[k]))}</td></tr>"
                        for k in _CHECK_INFO if k in checks)
    add("checks", "Validity checks",
        (f"<p><span class='badge {'ok' if valid else 'bad'}' style='margin-left:0'>{'valid' if valid else 'INVALID'}</span> "
         f"<span class='note'>{n_pass} of {n_all} topology checks passed.</span></p>")
        + "<div class='two'><div><table><tr><th>check</th><th class='num'>value</th><th class='num'>required</th>"
        "<th>status</th><th></th></tr>" + rows + "</table></div><div><h3 style='margin-top:0'>Mesh statistics</h3>"
        "<table>" + info_rows + "</table></div></div>")
    known = {"facelift_report", "case", "template", "units", "inputs", "triangulation", "timings_s", "counts",
             "checks", "eval", "figures", "place"}
    other = {k: v for k, v in rep.items() if k not in known}
    if other:
        add("more", "More details", "<details><summary>raw values</summary><pre>" +
            _e(json.dumps(other, indent=1)[:200000]) + "</pre></details>")

    when = _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z")
    page = f"""<!DOCTYPE html>
<html lang="en"><head><meta charset="utf-8"><meta name="viewport" content="width=device-width, initial-scale=1">
<title>{_e(case_name)} · facelift report</title><link rel="icon" href="data:,"><style>{_CSS}</style></head>
<body>
<header class="top"><div class="brand">facelift report</div>
<h1>{_e(case_name)}<span class="badge {'ok' if valid else 'bad'}">{'valid' if valid else 'INVALID'}</span></h1>
<div class="meta"><span>template {_e(rep.get('template') or '–')}</span><span>units {_e(rep.get('units') or 'm')}</span><span>generated {_e(when)}</span><span>facelift {_e(__version__)}</span></div>
</header>
<main>
<div class="cards">{cards_html}</div>
<nav class="toc">{''.join(toc)}</nav>
{''.join(sections)}
<footer>facelift {_e(__version__)} · Pages, Arnaldo, Moran: Face Lift Surgery for Reconstructed Virtual Humans (2011)</footer>
</main></body></html>
"""
    return atomic_write_text(outdir / "report.html", page)


# ---------------------------------------------------------------- pipeline glue

def _photos_of(res) -> list[dict]:
    case, tri = res.case, res.triangulation
    if case is None:
        return []
    X = {}
    if tri is not None:
        X = {n: np.asarray(x, float) for n, x in zip(tri.names, tri.X)}
    for n, x in (case.points_3d or {}).items():
        X.setdefault(n, np.asarray(x, float))
    out = []
    for name, cam in case.cameras.items():
        clicked = {n: tuple(map(float, uv)) for n, uv in (case.points_2d.get(name) or {}).items()}
        if not clicked:
            continue
        reproj = {}
        for n in clicked:
            if n in X:
                reproj[n] = tuple(map(float, cam.project(X[n][None])[0]))
        img = cam.image
        if img is not None and not Path(img).is_absolute():
            img = case.dir / img
        out.append({"name": name, "image_path": img, "camera": cam, "clicked": clicked, "reprojected": reproj})
    return out


def build_report(outdir, res) -> dict:
    """Figures, ``viewer.html`` and ``report.html`` of a :class:`facelift.surgery.pipeline.Result` into ``outdir``.

    Called by :func:`facelift.surgery.pipeline.save_result`.  Returns the JSON-able
    ``figures`` entry of ``report.json``: {figure name: file name}, plus
    ``report`` and ``viewer``.
    """
    from facelift.viz.viewer import write_viewer

    outdir = Path(outdir)
    case = res.case
    rep = res.report or {}
    up = (rep.get("place") or {}).get("up")
    if up is None:
        up = case.up if case is not None and case.up is not None else (0.0, 0.0, 1.0)
    before = case.body if case is not None else None
    figs = figures(outdir, before=before, after=res.mesh, face_kind=res.face_kind, up=up, photos=_photos_of(res))
    landmarks = {n: res.mesh.V[int(i)] for n, i in (res.landmarks or {}).items()}
    title = Path(str(rep.get("case", "facelift"))).parent.name or "facelift"
    write_viewer(outdir / "viewer.html", after=res.mesh, before=before, face_kind=res.face_kind,
                 landmarks=landmarks, title=title, up=up)
    rep_for_html = dict(rep)
    write_report(outdir, report=rep_for_html, figures=figs)
    out = {k: p.name for k, p in figs.items()}
    out["report"] = "report.html"
    out["viewer"] = "viewer.html"
    return out


def rebuild_report(outdir) -> Path:
    """Re-write ``outdir/report.html`` from ``report.json``, ``eval.json`` and the ``fig_*.png`` on disk.

    For ``facelift eval``: after it writes ``eval.json`` and
    ``fig_error_heatmap.png``, this puts the accuracy section into the report.
    """
    from facelift.errors import InputError

    outdir = Path(outdir)
    rp = outdir / "report.json"
    if not rp.is_file():
        raise InputError(f"{outdir}: no report.json (is this the output folder of `facelift run`?)")
    rep = json.loads(rp.read_text())
    ev = outdir / "eval.json"
    if ev.is_file():
        rep["eval"] = json.loads(ev.read_text())
    figs = {}
    for p in sorted(outdir.glob("fig_*.png")):
        figs[p.stem[len("fig_"):]] = p
    order = [f"before_after_{v}" for v in VIEWS]
    figs = dict(sorted(figs.items(), key=lambda kv: (order.index(kv[0]) if kv[0] in order else len(order), kv[0])))
    return write_report(outdir, report=rep, figures=figs)
