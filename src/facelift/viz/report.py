"""Pictures and a self-contained HTML report for every run.

``facelift run`` writes, beside the result, the PNG figures of
:mod:`facelift.viz.figures` (before/after views, photographs with their
control points, and with ``facelift eval`` the error heat map),
``viewer.html`` (:mod:`facelift.viz.viewer`) and ``report.html``: one file
that opens from disk with no network (CSS inline, images as base64 data URIs,
no script), holding the figures, the inputs, the reprojection errors per CP
and view, the stage timings, the counts and the validity checks (passed in
green, failed in red).

The page is the jinja2 template ``templates/report.html`` (one include per
section, ``templates/report/<section>.html``; style in
``templates/report.css``), rendered with autoescape: every name and value
from the case is text, never markup.  :func:`report_context` builds the
values the template shows, one named step per section.
"""

from __future__ import annotations

import base64
import datetime as _dt
import json
import time
from pathlib import Path

import numpy as np

from facelift.viz.figures import VIEWS, before_after_figure, error_heatmap_figure, figures, photo_figure
from facelift.viz.viewer import KIND_COLORS, KIND_NAMES

__all__ = ["figures", "write_report", "render_report", "report_context", "build_report", "rebuild_report",
           "report_photos_ahead", "write_result_viewer", "error_heatmap_figure", "before_after_figure", "photo_figure", "VIEWS"]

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
_CHECK_INFO = ["self_intersections_from_input", "folded_pairs_new", "folded_pairs_near_face", "n_vertices", "n_faces", "euler_characteristic", "genus",
               "boundary_loops", "degenerate_faces_angle", "min_angle_deg", "quality_mean", "quality_min",
               "aspect_mean", "aspect_p95", "aspect_max"]
#: report.json keys with a section of their own; the others go under "More details".
_KNOWN = {"facelift_report", "case", "template", "units", "inputs", "triangulation", "timings_s", "counts",
          "checks", "eval", "figures", "place", "texture"}


# ---------------------------------------------------------------- values as text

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


def _label(key: str) -> str:
    return key.replace("_", " ")


def _px_class(px) -> str:
    """Colour class of a reprojection error: good <= 2 px, warn <= 5 px, poor above."""
    if px is None:
        return ""
    return "good" if px <= 2.0 else ("warn" if px <= 5.0 else "poor")


def _all_click_errors(tri: dict) -> list[float]:
    """Reprojection errors of the clicks of triangulated CPs (a CP clicked once sits on its ray: zero by construction)."""
    return [p for r in (tri.get("cps") or []) if r.get("source", "triangulated") == "triangulated"
            for p in (r.get("errors_px") or {}).values() if p is not None]


def _surgery_seconds(times: dict) -> float:
    return times.get("total") or sum(v for k, v in times.items() if k != "total" and isinstance(v, (int, float)))


# ---------------------------------------------------------------- figures

def _img_uri(path: Path) -> str:
    return "data:image/png;base64," + base64.b64encode(Path(path).read_bytes()).decode("ascii")


def _figure(path: Path, caption: str) -> dict:
    """A figure of the page: the PNG inline (data URI), linked to its file beside the report."""
    from markupsafe import Markup

    # base64 and "data:image/png;base64," only: nothing to escape, and escaping megabytes costs time
    return {"uri": Markup(_img_uri(path)), "href": Path(path).name, "caption": caption}


def _existing_figures(outdir: Path, figures: dict) -> dict[str, Path]:
    """{name: path} of the figures whose files exist (relative paths are taken in ``outdir``)."""
    figs = {k: Path(v) if (Path(v).is_absolute() or Path(v).is_file()) else outdir / v
            for k, v in (figures or {}).items()}
    return {k: p for k, p in figs.items() if p.is_file()}


# ---------------------------------------------------------------- one step per part of the page

def _check_rows(checks: dict) -> tuple[list[dict], int, int]:
    """Rows of the validity table (the checks present in ``checks``), passed count, total count."""
    rows = []
    for key, want, what in _CHECK_EXPECT:
        if key in checks:
            got = checks[key]
            if key == "components" and checks.get("expected_components") is not None:
                want = checks["expected_components"]  # the body's own pieces (a prop, a detached hand) are kept
            rows.append({"check": _label(key), "got": _fmt(got), "want": _fmt(want), "ok": got == want, "what": what})
    n_pass = sum(r["ok"] for r in rows)
    return rows, n_pass, len(rows)


def _cards(rep: dict, *, valid: bool, n_pass: int, n_all: int) -> list[dict]:
    """The summary cards at the top: status, result size, surgery time, reprojection, face error."""
    checks = rep.get("checks") or {}
    times = rep.get("timings_s") or {}
    allpx = _all_click_errors(rep.get("triangulation") or {})
    ev = rep.get("eval")
    cards = [{"key": "status", "value": "valid" if valid else "INVALID", "sub": f"{n_pass}/{n_all} checks passed",
              "cls": "ok" if valid else "bad"}]
    if checks.get("n_faces") is not None:
        cards.append({"key": "result", "value": f"{checks['n_faces']:,}",
                      "sub": f"triangles, {checks.get('n_vertices', 0):,} vertices", "cls": ""})
    if times:
        cards.append({"key": "surgery time", "value": f"{_surgery_seconds(times):.2f} s",
                      "sub": f"{len([k for k in times if k != 'total'])} stages", "cls": ""})
    if allpx:
        cards.append({"key": "reprojection", "value": f"{np.sqrt(np.mean(np.square(allpx))):.2f} px",
                      "sub": f"RMS over {len(allpx)} clicks, max {max(allpx):.2f}", "cls": ""})
    tex = rep.get("texture")
    if isinstance(tex, dict) and isinstance(tex.get("holdout_psnr_db"), (int, float)):
        base = tex.get("baseline_psnr_db")
        cards.append({"key": "texture", "value": f"{tex['holdout_psnr_db']:.1f} dB",
                      "sub": f"held-out PSNR, SSIM {tex.get('holdout_ssim', float('nan')):.3f}"
                             + (f" (per-vertex {base:.1f} dB)" if isinstance(base, (int, float)) else ""), "cls": ""})
    if isinstance(ev, dict) and isinstance(ev.get("result"), dict):
        r_, i_ = ev["result"], ev.get("input") or {}
        cards.append({"key": "face error", "value": f"{r_.get('mean_mm', float('nan')):.2f} mm",
                      "sub": f"mean (input body {i_.get('mean_mm', float('nan')):.2f} mm)", "cls": ""})
    return cards


def _result_section(figs: dict, *, viewer: bool) -> dict | None:
    ba = [(k, p) for k, p in figs.items() if k.startswith("before_after_")]
    if not ba and not viewer:
        return None
    return {"id": "result", "title": "Before and after", "viewer": viewer, "kinds": list(zip(KIND_NAMES, KIND_COLORS)),
            "figures": [_figure(p, k[len("before_after_"):].replace("threequarter", "three-quarter") + " view")
                        for k, p in ba]}


def _eval_table(ev: dict) -> dict:
    rows = []
    for key, label in (("input", "input body"), ("result", "result")):
        e = ev.get(key)
        if isinstance(e, dict):
            rows.append((label, [_fmt(e.get(s), 2) for s in ("mean_mm", "median_mm", "p95_mm", "max_mm")]))
    note = f"{_fmt(ev.get('samples'))} samples of the true face surface"
    if ev.get("visible_only"):
        note += ", visible from the cameras only"
    if isinstance(ev.get("ratio_mean"), (int, float)):
        note += f"; result / input mean error: {ev['ratio_mean']:.2f}"
    return {"rows": rows, "note": note + "."}


def _accuracy_section(figs: dict, ev) -> dict | None:
    if "error_heatmap" not in figs and not ev:
        return None
    return {"id": "accuracy", "title": "Accuracy against the ground truth",
            "eval": _eval_table(ev) if isinstance(ev, dict) else None,
            "figures": [_figure(figs["error_heatmap"], "distance of the true face to the input body and to the "
                                "result (mm)")] if "error_heatmap" in figs else []}


def _texture_rows(tex: dict) -> tuple[list[dict], list[tuple[str, str]]]:
    """Held-out photo-consistency (textured vs the two baselines of issue 14) and the texture's counts."""
    rows = []
    for label, p, q in (("textured (view selection with smoothness, colour levelling)", "holdout_psnr_db", "holdout_ssim"),
                        ("per-face best view, no smoothness term", "no_smoothness_psnr_db", "no_smoothness_ssim"),
                        ("per-vertex colour from the best view (baseline)", "baseline_psnr_db", "baseline_ssim")):
        if isinstance(tex.get(p), (int, float)):
            rows.append({"method": label, "psnr": _fmt(tex[p], 2), "ssim": _fmt(tex.get(q), 3)})
    info = {"photographs used": len(tex.get("photographs") or []) or None,
            "atlas": f"{tex['atlas_size']} × {tex['atlas_size']} texels, {_fmt(tex.get('charts'))} charts"
            if tex.get("atlas_size") else None,
            "seam edges (on the face)": f"{_fmt(tex.get('seam_edges'))} ({_fmt(tex.get('seam_edges_face'))})"
            if tex.get("seam_edges") is not None else None,
            "seam edges on the face without smoothness": tex.get("no_smoothness_seam_edges_face"),
            "faces no camera sees (filled)": f"{_fmt(tex.get('unseen_faces'))} of {_fmt(tex.get('faces'))}"
            if tex.get("unseen_faces") is not None else None,
            "texturing time": f"{tex['timings_s']['total']:.1f} s" if isinstance(tex.get("timings_s"), dict)
            and isinstance(tex["timings_s"].get("total"), (int, float)) else None}
    return rows, [(k, _fmt(v)) for k, v in info.items() if v is not None]


def _texture_section(figs: dict, tex, *, viewer: bool = False) -> dict | None:
    """Issue 14: the photographs beside the textured renders from the same cameras, the seams, the held-out numbers."""
    if not isinstance(tex, dict) and not any(k.startswith("texture_") for k in figs):
        return None
    tex = tex if isinstance(tex, dict) else {}
    rows, info = _texture_rows(tex)
    held = tex.get("holdout_camera")
    names = list(tex.get("photographs") or [])[:3]
    order = ([f"{held} (held out: not used for texturing)"] if held else []) + names
    cap = ("each photograph (left) beside the textured result rendered unlit through the same camera (right)"
           + (f"; rows: {', '.join(order)}" if order else ""))
    out = []
    if "texture_views" in figs:
        out.append(_figure(figs["texture_views"], cap))
    if "texture_seams" in figs:
        out.append(_figure(figs["texture_seams"], "the textured face with its seam edges (red: neighbouring faces "
                           f"textured from different photographs){' through ' + held if held else ''}"))
    note = None
    if rows:
        note = (f"Render of the textured result through the held-out camera {held or ''} compared with its photograph on "
                f"the {tex.get('holdout_region') or 'face'} ({_fmt(tex.get('face_pixels'))} pixels; PSNR and SSIM, "
                "scikit-image).")
    return {"id": "texture", "title": "Texture", "rows": rows, "note": note, "info": info, "figures": out,
            "viewer": viewer}


def _expressions_section(figs: dict) -> dict | None:
    """Issue 15: the result and the template at a few expressions (:mod:`facelift.viz.expressions`), when made."""
    if "expressions" not in figs:
        return None
    from facelift.viz.expressions import CAPTION

    return {"id": "expressions", "title": "Expressions", "figures": [_figure(figs["expressions"], CAPTION)]}


def _reprojection_table(tri: dict, reread: dict | None = None) -> dict:
    """Per CP: views, ray angle, RMS and the error in every view, with colour classes; a summary line.

    Errors only for triangulated CPs (a CP clicked once lies on its ray: zero by construction, "–");
    ``reread``: CP -> its move along its ray (mm) by the re-read of the one-view CPs' depths.
    """
    rows = tri.get("cps") or []
    views = list(tri.get("views") or sorted({v for r in rows for v in (r.get("errors_px") or {})}))
    moved = dict((reread or {}).get("moved") or {}) if isinstance(reread, dict) else {}
    out = []
    for r in rows:
        measured = str(r.get("source", "triangulated")) == "triangulated"
        per = (r.get("errors_px") or {}) if measured else {}
        rms = r.get("rms_px") if measured else None
        cp = str(r.get("cp"))
        out.append({"cp": cp, "source": str(r.get("source", "triangulated")),
                    "sd": _fmt(r.get("sigma_mm"), 1),
                    "n_views": _fmt(r.get("n_views")), "angle": _fmt(r.get("angle_deg"), 1),
                    "rms": {"text": _fmt(rms, 2), "cls": _px_class(rms)},
                    "reread": _fmt(moved.get(cp), 1) if cp in moved else "–",
                    "cells": [{"text": _fmt(per.get(v), 2), "cls": _px_class(per.get(v))} for v in views]})
    allpx = _all_click_errors(tri)
    summary = (f"{len(rows)} CPs; over the {len(allpx)} clicks of triangulated CPs, reprojection error RMS "
               f"{np.sqrt(np.mean(np.square(allpx))):.2f} px, max {max(allpx):.2f} px.") if allpx else None
    return {"views": views, "rows": out, "summary": summary, "warnings": list(tri.get("warnings") or []),
            "reread": bool(isinstance(reread, dict) and reread.get("enabled"))}


def _cps_section(figs: dict, tri: dict, reread: dict | None = None) -> dict:
    return {"id": "cps", "title": "Control points",
            "figures": [_figure(p, k[len("photo_"):]) for k, p in figs.items() if k.startswith("photo_")],
            "reprojection": _reprojection_table(tri, reread)}


def _photos_section(rep: dict) -> dict | None:
    """What the silhouette fit and the stereo refinement made of each photograph (used, or skipped and why).

    From the report's ``silhouette`` and ``stereo`` blocks (:mod:`facelift.surgery.silhouette`,
    :mod:`facelift.surgery.stereo`); None when neither stage ran.
    """
    sil = rep.get("silhouette") if isinstance(rep.get("silhouette"), dict) else {}
    st = rep.get("stereo") if isinstance(rep.get("stereo"), dict) else {}
    if not sil.get("enabled") and not st.get("enabled"):
        return None
    cams: dict[str, dict] = {}
    for u in sil.get("photos_used") or []:
        if isinstance(u, dict) and "camera" in u:
            few = (u.get("outer") or 0) >= 50 and (u.get("matched") or 0) < 0.6 * u["outer"]
            out = u.get("outside_hull")
            cams.setdefault(u["camera"], {})["silhouette"] = (
                f"used ({u.get('source', 'keyed')}): {_fmt(u.get('matched'))} of {_fmt(u.get('outer'))} contour "
                f"points matched" + ("; few: the face's outline differs from the template's there" if few else "")
                + (f"; {100 * out:.1f} % of the person outside the visual hull's outline" if out is not None else ""))
    for name, why in (sil.get("photos_skipped") or {}).items():
        cams.setdefault(name, {})["silhouette"] = f"not used: {why}"
    for name in st.get("photos_used") or []:
        t = (st.get("texture") or {}).get(name) or {}
        cams.setdefault(name, {})["stereo"] = (
            "read, but the photographs disagree: nothing moved" if "disagree" in st
            else f"used (skin texture {_fmt(t.get('ratio'), 2)} of the coarse)")
    for name, why in (st.get("photos_skipped") or {}).items():
        cams.setdefault(name, {})["stereo"] = f"not used: {why}"
    for name, why in (rep.get("cameras_left_out") or {}).items():
        cams[name] = {"silhouette": f"camera left out of every stage: {why}",
                      "stereo": "camera left out of every stage"}
    off = {"silhouette": "off" if not sil.get("enabled") else "–", "stereo": "off" if not st.get("enabled") else "–"}
    rows = [{"camera": n, "silhouette": c.get("silhouette", off["silhouette"]), "stereo": c.get("stereo", off["stereo"])}
            for n, c in sorted(cams.items())]
    summary = []
    if sil.get("enabled"):
        summary.append(f"Silhouette fit: {_fmt(sil.get('vertices_moved'))} mask vertices moved (median "
                       f"{_fmt(sil.get('median_move_mm'), 2)} mm, at most {_fmt(sil.get('max_move_mm'), 2)} mm).")
    if st.get("enabled"):
        seen, matched = st.get("seen_by_pass") or [], st.get("matched_by_pass") or []
        share = f"{100 * matched[0] / seen[0]:.0f} %" if seen and matched and seen[0] else "–"
        if "disagree" in st:
            summary.append(f"Stereo refinement: the photographs agree on only {100 * st['disagree']:.0f} % of the "
                           f"face they see (usually 65-85 %): the mask was left as the silhouette fit made it. Check "
                           f"that each camera's image is its own photograph and its calibration.")
        elif len(st.get("photos_used") or []) < 2:
            summary.append("Stereo refinement: fewer than two usable photographs, nothing moved.")
        else:
            summary.append(f"Stereo refinement: {len(st['photos_used'])} photographs, {share} of the vertices they "
                           f"see matched on the first search; {_fmt(st.get('vertices_moved'))} mask vertices moved "
                           f"(median {_fmt(st.get('median_move_mm'), 2)} mm, at most "
                           f"{_fmt(st.get('max_move_mm'), 2)} mm).")
    return {"id": "photos", "title": "Photographs", "rows": rows, "summary": summary}


def _inputs_section(rep: dict) -> dict:
    inputs = dict(rep.get("inputs") or {})
    info = {"case": rep.get("case") or "", "template": rep.get("template"), "units": rep.get("units")}
    body_in = inputs.pop("body", None)
    if isinstance(body_in, dict):
        info["body mesh"] = (f"{body_in.get('path', '')} ({_fmt(body_in.get('vertices'))} vertices, "
                             f"{_fmt(body_in.get('faces'))} faces)")
    info.update(inputs)
    if isinstance(rep.get("place"), dict):
        for k, v in rep["place"].items():
            info[f"place: {k}"] = v
    return {"id": "inputs", "title": "Inputs",
            "rows": [(_label(k), _fmt(v)) for k, v in info.items() if v not in (None, "", [], {})]}


def _timing_rows(times: dict) -> dict:
    stages = {k: v for k, v in times.items() if k != "total" and isinstance(v, (int, float))}
    total = times.get("total") or sum(stages.values())
    mx = max(stages.values()) if stages else 1.0
    rows = [{"stage": k, "seconds": f"{v:.3f}", "share": f"{100 * v / total:.1f}%", "bar": f"{100 * v / mx:.1f}"}
            for k, v in stages.items()] if total else []
    return {"rows": rows, "total": f"{total:.3f}" if times else None}


def _count_rows(counts: dict) -> list[tuple[str, str]]:
    flat = {}
    for k, v in (counts or {}).items():
        if isinstance(v, dict):
            for k2, v2 in v.items():
                flat[f"{_label(k)}: {k2}"] = v2
        else:
            flat[k] = v
    return [(_label(k), _fmt(v)) for k, v in flat.items()]


def _stages_section(rep: dict) -> dict:
    return {"id": "stages", "title": "Stages", "timings": _timing_rows(rep.get("timings_s") or {}),
            "counts": _count_rows(rep.get("counts") or {})}


def _checks_section(checks: dict, rows: list[dict], *, valid: bool, n_pass: int, n_all: int) -> dict:
    return {"id": "checks", "title": "Validity checks", "valid": valid, "n_pass": n_pass, "n_all": n_all, "rows": rows,
            "info": [(_label(k), _fmt(checks[k])) for k in _CHECK_INFO if k in checks]}


def _more_section(rep: dict) -> dict | None:
    other = {k: v for k, v in rep.items() if k not in _KNOWN}
    if not other:
        return None
    return {"id": "more", "title": "More details", "raw": json.dumps(other, indent=1)[:200000]}


def _case_name(case: str) -> str:
    return Path(case).parent.name if Path(case).name == "case.json" else Path(case).stem or "run"


def report_context(rep: dict, figs: dict[str, Path], *, viewer: bool) -> dict:
    """Everything ``templates/report.html`` shows, as plain values (the template escapes them).

    Parameters
    ----------
    rep : the JSON-able run report (see :func:`write_report`)
    figs : {figure name: existing PNG path}
    viewer : whether ``viewer.html`` sits beside the report (the page links it)

    Returns
    -------
    dict with ``case_name``, ``valid``, ``template_name``, ``units``,
    ``generated``, ``version``, ``cards`` and ``sections`` (in page order;
    each a dict with ``id``, ``title`` and the fields of
    ``templates/report/<id>.html``).
    """
    from facelift import __version__

    checks = rep.get("checks") or {}
    rows, n_pass, n_all = _check_rows(checks)
    valid = checks.get("valid", n_pass == n_all and n_all > 0)
    tri = rep.get("triangulation") or {}
    sections = [_result_section(figs, viewer=viewer), _expressions_section(figs),
                _texture_section(figs, rep.get("texture"), viewer=viewer),
                _accuracy_section(figs, rep.get("eval")), _cps_section(figs, tri, rep.get("cp_reread")), _photos_section(rep),
                _inputs_section(rep), _stages_section(rep),
                _checks_section(checks, rows, valid=valid, n_pass=n_pass, n_all=n_all), _more_section(rep)]
    return {"case_name": _case_name(rep.get("case") or ""), "valid": bool(valid),
            "template_name": rep.get("template") or "–", "units": rep.get("units") or "m",
            "generated": _dt.datetime.now().astimezone().strftime("%Y-%m-%d %H:%M %Z"), "version": __version__,
            "cards": _cards(rep, valid=bool(valid), n_pass=n_pass, n_all=n_all),
            "sections": [s for s in sections if s is not None]}


def render_report(rep: dict, figs: dict[str, Path], *, viewer: bool = False) -> str:
    """The HTML of ``report.html`` (see :func:`report_context` for what it shows)."""
    from markupsafe import Markup

    from facelift.viz.templating import inline_asset, template

    ctx = report_context(rep, figs, viewer=viewer)
    return template("templates", "report.html").render(css=Markup(inline_asset("templates", "report.css",
                                                                               closing="</style")), **ctx)


def write_report(outdir, *, report: dict, figures: dict, viewer: bool | None = None) -> Path:
    """Write ``outdir/report.html``: self-contained (inline CSS, images as data URIs, no script, no network).

    Parameters
    ----------
    outdir : the run's output folder
    report : the JSON-able run report (the content of ``report.json``).  Keys
        used when present: ``case``, ``template``, ``units``, ``inputs``,
        ``triangulation`` (``views``, ``cps`` rows with ``cp``, ``n_views``,
        ``angle_deg``, ``rms_px``, ``errors_px`` {view: px}, ``warnings``),
        ``timings_s`` (stage -> s, ``total``), ``counts``, ``checks``
        (:func:`facelift.geometry.quality.mesh_checks` plus ``valid``), ``eval``
        (:func:`facelift.evaluation.evaluate.evaluate_run` output); other keys are
        listed under "More details".
    figures : {name: path} as returned by :func:`figures` (``before_after_*``,
        ``photo_*``, ``error_heatmap``, and of a textured run ``texture_views``
        and ``texture_seams``); missing files are skipped.  A ``texture``
        block (:func:`facelift.api.texture_output`) adds the "Texture" section.
    viewer : whether the page links ``viewer.html`` (default: whether it is in ``outdir``)

    Returns
    -------
    Path of ``report.html`` (written atomically).
    """
    from facelift.io.atomic import atomic_write_text, to_jsonable

    outdir = Path(outdir)
    if viewer is None:
        viewer = (outdir / "viewer.html").is_file()
    page = render_report(to_jsonable(dict(report)), _existing_figures(outdir, figures), viewer=viewer)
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
        raw = getattr(case, "raw", None)
        detected = (raw.get("points_2d_detected") or {}).get(name, ()) if isinstance(raw, dict) else ()
        out.append({"name": name, "image_path": img, "camera": cam, "clicked": clicked, "reprojected": reproj,
                    "detected": tuple(n for n in detected if n in clicked)})
    return out


def report_photos_ahead(case, triangulation) -> dict:
    """The report's photo figures (:func:`facelift.viz.figures.photo_figures_ahead`) from the case and its
    triangulation alone, before the surgery: :func:`build_report`'s ``ready``."""
    from types import SimpleNamespace

    from facelift.viz.figures import photo_figures_ahead

    return photo_figures_ahead(_photos_of(SimpleNamespace(case=case, triangulation=triangulation)))


#: The stages :func:`build_report` tells its ``progress`` of, in order.
REPORT_STAGES = ("figures", "viewer", "report")


def _report_up(res) -> tuple:
    rep = res.report or {}
    up = (rep.get("place") or {}).get("up")
    if up is None:
        up = res.case.up if res.case is not None and res.case.up is not None else (0.0, 0.0, 1.0)
    return up


def write_result_viewer(outdir, res, *, rig=None) -> Path:
    """``outdir/viewer.html`` of a :class:`facelift.surgery.pipeline.Result` (:func:`facelift.viz.viewer.write_viewer`:
    the result and the input body, regions, landmarks; ``rig``'s blendshapes when given), as :func:`build_report`
    writes it."""
    from facelift.viz.viewer import write_viewer

    outdir = Path(outdir)
    rep = res.report or {}
    landmarks = {n: res.mesh.V[int(i)] for n, i in (res.landmarks or {}).items()}
    title = Path(str(rep.get("case", "facelift"))).parent.name or "facelift"
    return write_viewer(outdir / "viewer.html", after=res.mesh, before=res.case.body if res.case is not None else None,
                        face_kind=res.face_kind, landmarks=landmarks, title=title, up=_report_up(res),
                        morphs=None if rig is None else rig.blendshapes)


def build_report(outdir, res, *, progress=None, rig=None, ready=None, viewer: bool = True) -> dict:
    """Figures, ``viewer.html`` and ``report.html`` of a :class:`facelift.surgery.pipeline.Result` into ``outdir``.

    Called by :func:`facelift.api.save_result`.  Returns the JSON-able
    ``figures`` entry of ``report.json``: {figure name: file name}, plus
    ``report`` and ``viewer``.  ``progress``: optional callable ``(stage,
    "start"|"end", seconds)``, told of :data:`REPORT_STAGES`.  ``rig``: the result's animation rig, to show
    the expressions (:func:`facelift.viz.expressions.expressions_figure`; None: no such figure).  ``ready``:
    photo figures drawn ahead (:func:`report_photos_ahead`), used where drawn from the same inputs, or a function
    returning them (called after the before/after views: :func:`facelift.viz.figures.figures`).
    ``viewer=False``: ``viewer.html`` is the caller's to write (:func:`write_result_viewer`, e.g. in a forked
    process beside the figures); ``report.html`` links it either way.
    """

    def tell(stage, event, t0=None):
        if progress:
            progress(stage, event, None if t0 is None else time.perf_counter() - t0)

    outdir = Path(outdir)
    case = res.case
    rep = res.report or {}
    up = _report_up(res)
    before = case.body if case is not None else None
    tell("figures", "start")
    t0 = time.perf_counter()
    figs = figures(outdir, before=before, after=res.mesh, face_kind=res.face_kind, up=up, photos=_photos_of(res),
                   ready=ready)
    if rig is not None:
        from facelift.viz.expressions import FIGURE, expressions_figure

        figs["expressions"] = expressions_figure(outdir / FIGURE, V=res.mesh.V, F=res.mesh.F, rig=rig,
                                                 template=case.template if case is not None else None)
    tell("figures", "end", t0)
    if viewer:
        tell("viewer", "start")
        t0 = time.perf_counter()
        write_result_viewer(outdir, res, rig=rig)
        tell("viewer", "end", t0)
    tell("report", "start")
    t0 = time.perf_counter()
    rep_for_html = dict(rep)
    write_report(outdir, report=rep_for_html, figures=figs, viewer=True)
    tell("report", "end", t0)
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
