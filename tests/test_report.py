"""Report figures (offscreen renders) and the self-contained report.html."""

from __future__ import annotations

import base64
import io
import json
import re
from types import SimpleNamespace

import numpy as np
import pytest
import trimesh
from PIL import Image

from facelift.geometry.cameras import look_at
from facelift.geometry.mesh import Mesh
from facelift.viz.figures import _camera, _face_frame_points, _render_colored
from facelift.viz.report import (VIEWS, build_report, figures,
                             rebuild_report, write_report)
from facelift.viz.viewer import KIND_COLORS, error_colormap, hex_to_rgb

UP = np.array([0.0, 0.0, 1.0])


def _meshes():
    s = trimesh.creation.icosphere(subdivisions=3, radius=0.1)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    before = Mesh(V * 0.97, F)
    d = np.linalg.norm(V - [0, -0.1, 0], axis=1)
    after = Mesh(V + (V / 0.1) * 0.02 * np.exp(-(d / 0.03) ** 2)[:, None], F)
    c = V[F].mean(1)
    kind = np.zeros(len(F), np.int8)
    kind[c[:, 1] < -0.05] = 1
    kind[(c[:, 1] < -0.05) & (np.abs(c[:, 2] + 0.06) < 0.01)] = 2
    kind[(c[:, 1] < -0.05) & (c[:, 0] > 0.05)] = 3
    return before, after, kind


@pytest.fixture(scope="module")
def run(tmp_path_factory):
    """A small run: figures for two photos and per-mesh error maps, and report.html."""
    out = tmp_path_factory.mktemp("run")
    before, after, kind = _meshes()
    lm = {"nose_tip": after.V[np.argmin(after.V[:, 1])], "eye_l": after.V[np.argmin(np.linalg.norm(after.V - [0.04, -0.09, 0.03], axis=1))]}
    photos = []
    from facelift.viz.render import render, save_png

    for name, az in (("cam left", 30.0), ("cam_right", -30.0)):
        a = np.radians(az)
        cam = look_at(name, 0.6 * np.array([np.sin(a), -np.cos(a), 0.0]), [0, 0, 0], UP, f=1200, width=640, height=480)
        rgb, _ = render(after.V, after.F, cam, background=(0.3, 0.3, 0.35))
        save_png(out / f"photo_{az:+.0f}.png", rgb)
        uv = {n: tuple(cam.project(x[None])[0]) for n, x in lm.items()}
        photos.append({"name": name, "image_path": out / f"photo_{az:+.0f}.png", "camera": cam,
                       "clicked": {n: (u + 1.5, v - 1.0) for n, (u, v) in uv.items()}, "reprojected": uv})
    err_after = np.where(after.V[:, 1] < 0, 1.0 + 20 * np.abs(after.V[:, 0]), np.nan)
    err_before = np.where(after.V[:, 1] < 0, 6.0 - 30 * np.abs(after.V[:, 2]), np.nan)
    figs = figures(out, before=before, after=after, face_kind=kind, up=UP, photos=photos,
                   error_maps={"input_mm": err_before, "result_mm": err_after})
    report = {
        "facelift_report": 1, "case": "/cases/subject <b>7</b>/case.json", "units": "m", "template": "makehuman",
        "inputs": {"body": {"path": "body.ply", "vertices": before.n_vertices, "faces": before.n_faces},
                   "cameras": ["cam left", "cam_right"], "clicks": {"cam left": 2, "cam_right": 2}, "points_3d": []},
        "triangulation": {"views": ["cam left", "cam_right"], "warnings": ["CP eye_l: small ray angle"],
                          "cps": [{"cp": "nose_tip", "n_views": 2, "angle_deg": 60.0, "rms_px": 1.8,
                                   "errors_px": {"cam left": 1.8, "cam_right": 1.8}},
                                  {"cp": "eye_l", "n_views": 1, "angle_deg": 0.0, "rms_px": 7.5,
                                   "errors_px": {"cam left": 7.5, "cam_right": None}}]},
        "timings_s": {"triangulate": 0.01, "cut": 0.25, "fill": 0.5, "total": 0.8},
        "counts": {"bridges": 12, "faces_by_kind": {"body": 900, "mask": 300}},
        "checks": {"n_vertices": 642, "n_faces": 1280, "closed": True, "boundary_edges": 0, "edge_manifold": True,
                   "vertex_manifold": True, "oriented": True, "self_intersections_new": 3, "components": 1,
                   "euler_characteristic": 2, "genus": 0, "min_angle_deg": 31.2, "valid": False},
        "cp_status": {"cp": [1, 2]},
    }
    html_path = write_report(out, report=report, figures=figs)
    return SimpleNamespace(out=out, figs=figs, html=html_path, report=report, before=before, after=after, kind=kind)


def _png(path) -> np.ndarray:
    with Image.open(path) as im:
        assert im.format == "PNG"
        return np.asarray(im.convert("RGB"), dtype=np.float64)


def test_figures_are_written_and_not_trivial(run):
    names = [f"before_after_{v}" for v in VIEWS] + ["photo_cam_left", "photo_cam_right", "error_heatmap"]
    assert list(run.figs) == names
    for k, p in run.figs.items():
        assert p.parent == run.out and p.name == f"fig_{k}.png"
        assert p.stat().st_size > 20_000, k
        img = _png(p)
        assert img.shape[0] > 300 and img.shape[1] > 600, (k, img.shape)
        assert img.std(axis=(0, 1)).mean() > 15, k  # not a blank page
        assert len(np.unique(img.reshape(-1, 3)[::7], axis=0)) > 500, k  # shaded renders, not flat fills
    assert not list(run.out.glob(".*tmp*")), "temporary files left"


def _fraction_near(img, hexcolor, tol=0.05):
    """Fraction of pixels whose chromaticity is within ``tol`` of ``hexcolor``'s (shading-invariant)."""
    c = hex_to_rgb(hexcolor)
    px = img.reshape(-1, 3)
    px = px[(px.sum(1) > 60) & (px.min(1) < 245)]  # neither black text nor the white page
    chrom = px / px.sum(1, keepdims=True)
    return float((np.abs(chrom - c / c.sum()).sum(1) < tol).mean())


def test_region_colours_in_before_after(run):
    img = _png(run.figs["before_after_front"])
    assert _fraction_near(img, KIND_COLORS[1]) > 0.02  # the mask
    assert _fraction_near(img, KIND_COLORS[2], 0.04) > 0.001  # a bridge band
    # the input body is grey: no mask colour in the left quarter (its shaded panel)
    left = img[:, : img.shape[1] // 4]
    assert _fraction_near(left, KIND_COLORS[1]) < 0.002


def test_heatmap_uses_the_error_colours(run):
    """Most coloured (non-grey) pixels have the chromaticity of some error-map colour."""
    img = _png(run.figs["error_heatmap"]).reshape(-1, 3)
    px = img[(img.sum(1) > 90) & (img.max(1) - img.min(1) > 40)][::5]  # saturated pixels
    assert len(px) > 5000  # a good part of the picture is coloured
    lut = error_colormap(256)
    chrom = px / px.sum(1, keepdims=True)
    lchrom = lut / lut.sum(1, keepdims=True)
    d = np.abs(chrom[:, None, :] - lchrom[None, :, :]).sum(-1).min(1)
    assert np.mean(d < 0.04) > 0.9


def test_composited_colours_follow_faces_with_an_exact_camera(run):
    """A mask face seen head-on gets the mask colour at its projected pixel; silhouettes match the exact render.

    The picture is drawn at the panel camera's size from 2x2 samples per pixel
    (:func:`facelift.viz.render.scaled_camera`): a pixel is coloured where any
    of its samples sees the mesh in the exact (unfiltered) render at 2x.
    """
    from facelift.viz.render import render, scaled_camera

    after, kind = run.after, run.kind
    cam = _camera(_face_frame_points(after, kind, UP, np.array([0, -1.0, 0])), view="front", up=UP,
                  front=np.array([0, -1.0, 0]), size=(200, 200))
    rgb = _render_colored(after.V, after.F, cam, face_rgb=np.array([hex_to_rgb(c) for c in KIND_COLORS])[kind])
    assert rgb.shape == (200, 200, 3)  # at the size shown
    grey, depth = render(after.V, after.F, scaled_camera(cam, 2))
    hit = np.isfinite(depth).reshape(200, 2, 200, 2).any(axis=(1, 3))
    nonwhite = (rgb < 250).any(-1)
    assert np.mean(hit != nonwhite) < 0.01
    # the mask face whose centroid is closest to the camera axis
    c = after.V[after.F].mean(1)
    cand = np.flatnonzero(kind == 1)
    f = cand[np.argmin(np.linalg.norm(c[cand][:, [0, 2]], axis=1))]
    u, v = np.round(cam.project(c[f][None])[0]).astype(int)
    px = rgb[v, u].astype(float)
    want = hex_to_rgb(KIND_COLORS[1])
    assert np.abs(px / px.sum() - want / want.sum()).sum() < 0.03


def test_report_is_self_contained(run):
    text = run.html.read_text()
    assert not re.search(r"""(src|href)\s*=\s*["']?\s*(https?:)?//""", text, re.I), "external URL"
    assert "http://" not in text and "https://" not in text
    assert "<script" not in text.lower()
    assert "@import" not in text and "url(" not in text
    imgs = re.findall(r"""src=["']data:image/png;base64,([A-Za-z0-9+/=]+)["']""", text)
    assert len(imgs) == len(run.figs)
    for b in imgs:
        with Image.open(io.BytesIO(base64.b64decode(b))) as im:
            assert im.format == "PNG" and im.size[0] > 300
    # relative links only (the PNG files and the viewer beside the report), in either quote style
    hrefs = re.findall(r"""href\s*=\s*["']([^"']+)["']""", text)
    assert len(hrefs) > len(run.figs)
    for href in hrefs:
        assert href.startswith(("#", "fig_", "viewer.html", "data:")), href


def test_report_tables_and_checks(run):
    text = run.html.read_text()
    q = "[\"']"  # either quote style
    for sid in ("result", "accuracy", "cps", "inputs", "stages", "checks"):
        assert re.search(f"<section id={q}{sid}{q}>", text), sid
        assert re.search(f"<a href={q}#{sid}{q}>", text), sid  # in the table of contents
    assert text.count("<table") >= 6
    # the failed check is marked, the passed ones too
    assert re.search(f'<tr class={q}fail{q}><td>self intersections new</td><td class={q}num{q}>3</td>', text)
    assert len(re.findall(f"<tr class={q}pass{q}>", text)) == 6
    assert "INVALID" in text
    # reprojection table: rows per CP, a column per view, colour classes, a missing view as a dash
    assert re.search(f"<th class={q}num{q}>cam left</th>", text) and re.search(f"<th class={q}num{q}>cam_right</th>", text)
    assert re.search(f"<td>eye_l</td>.*?class={q}num poor{q}>7.50<.*?>–</td>", text, re.S)
    assert re.search(f"class={q}num good{q}>1.80<", text)
    assert "small ray angle" in text
    # timings with their share
    assert re.search(f"<td>fill</td><td class={q}num{q}>0.500</td><td class={q}num{q}>62.5%</td>", text)
    # the case name is escaped
    assert "subject &lt;b&gt;7&lt;/b&gt;" in text and "<b>7</b>" not in text
    assert "cp_status" in text  # unknown keys land under "More details"


def test_report_written_atomically_and_rewritten(run, tmp_path):
    p = write_report(tmp_path, report={"checks": {"closed": True, "valid": True}}, figures={})
    assert p == tmp_path / "report.html"
    assert [q.name for q in tmp_path.iterdir()] == ["report.html"]
    t = p.read_text()
    assert "valid" in t and "INVALID" not in t and "1/1 checks passed" in t


def test_rebuild_report_adds_the_evaluation(run, tmp_path):
    import shutil

    for p in run.figs.values():
        shutil.copy(p, tmp_path / p.name)
    (tmp_path / "report.json").write_text(json.dumps(run.report))
    (tmp_path / "eval.json").write_text(json.dumps({"input": {"mean_mm": 4.5, "median_mm": 4.0, "p95_mm": 8.0, "max_mm": 9.0},
                                                    "result": {"mean_mm": 1.25, "median_mm": 1.0, "p95_mm": 2.5, "max_mm": 3.0},
                                                    "samples": 5000, "ratio_mean": 0.28}))
    text = rebuild_report(tmp_path).read_text()
    assert "1.25 mm" in text  # the summary card
    assert re.search("<td>result</td><td class=[\"']num[\"']>1.25</td>", text)
    assert text.index("fig_before_after_front") < text.index("fig_before_after_threequarter") < text.index("fig_before_after_side")
    assert len(re.findall(r'src="data:image/png', text)) == len(run.figs)


def test_build_report_from_a_pipeline_result(tmp_path):
    before, after, kind = _meshes()
    cam = look_at("front", [0, -0.6, 0.0], [0, 0, 0], UP, f=1000, width=400, height=300)
    nose = int(np.argmin(after.V[:, 1]))
    case = SimpleNamespace(body=before, cameras={"front": cam}, points_2d={"front": {"nose_tip": (200.0, 150.0)}},
                           points_3d={}, up=None, dir=tmp_path)
    tri = SimpleNamespace(names=("nose_tip",), X=np.array([after.V[nose]]))
    res = SimpleNamespace(mesh=after, face_kind=kind, landmarks={"nose_tip": nose}, case=case, triangulation=tri,
                          report={"case": str(tmp_path / "subj" / "case.json"), "place": {"up": [0, 0, 1]},
                                  "checks": {"closed": True, "valid": True}})
    out = build_report(tmp_path, res)
    assert out["report"] == "report.html" and out["viewer"] == "viewer.html"
    assert out["photo_front"] == "fig_photo_front.png"  # no image file: drawn on a blank canvas
    for name in out.values():
        assert (tmp_path / name).is_file(), name
    json.dumps(out)
    assert "nose_tip" in (tmp_path / "viewer.html").read_text()


def test_minimal_figures_and_ground_truth_heatmap(tmp_path):
    """No input body, no regions, no photos; heat maps on the ground-truth surface (facelift eval's form)."""
    from facelift.viz.report import error_heatmap_figure

    _, after, _ = _meshes()
    figs = figures(tmp_path, before=None, after=after, up=UP)
    assert list(figs) == [f"before_after_{v}" for v in VIEWS]
    img = _png(figs["before_after_front"])
    assert img.shape[1] < 1000  # two panels (shaded, wireframe) instead of four
    gt = Mesh(after.V * 1.01, after.F)
    idx = np.flatnonzero(gt.V[:, 1] < -0.03)
    p = error_heatmap_figure(tmp_path / "heat.png", gt=gt, up=UP,
                             maps={"vertices": idx, "input_mm": np.full(len(idx), 5.0), "result_mm": np.linspace(0, 2, len(idx))})
    img = _png(p)
    # left panel (input body, 5 mm everywhere) is one colour; right panel varies
    h, w, _ = img.shape
    left, right = img[h // 8: h // 2, : w // 2 - 60], img[h // 8: h // 2, w // 2: w - 160]
    sat = lambda a: a[(a.max(-1) - a.min(-1)) > 40]
    assert len(sat(left)) > 2000 and len(sat(right)) > 2000
    chrom = lambda a: a / a.sum(-1, keepdims=True)
    assert chrom(sat(left)).std(0).mean() < 0.5 * chrom(sat(right)).std(0).mean()


def test_heatmap_scale_follows_the_face_not_the_pockets(tmp_path):
    """Review finding: pockets with cm errors set the colour scale, so the face's mm errors were one colour.

    The scale's top is the result's face p95 (rounded up), uncounted vertices are grey, and the titles print the
    summary's numbers exactly."""
    from facelift.viz.figures import heatmap_scale
    from facelift.viz.report import error_heatmap_figure

    assert heatmap_scale({"summary": {"result": {"p95_mm": 2.42}}}, np.zeros(3))[0] == 2.5
    assert heatmap_scale({}, np.r_[np.linspace(0, 1.0, 96), np.full(4, 40.0)])[0] == 1.0
    assert heatmap_scale({"max_mm": 7.0}, np.zeros(3))[0] == 7.0
    _, after, _ = _meshes()
    gt = Mesh(after.V * 1.01, after.F)
    idx = np.flatnonzero(gt.V[:, 1] < -0.03)
    pocket = gt.V[idx, 2] > 0.05  # the top of the face: "pockets" with 40 mm errors, not counted
    res = np.where(pocket, 40.0, np.linspace(0, 2, len(idx)))
    stats = {"mean_mm": 1.0, "median_mm": 1.0, "p95_mm": 1.9, "max_mm": 2.0, "n": 999}
    p = error_heatmap_figure(tmp_path / "heat.png", gt=gt, up=UP, maps={
        "vertices": idx, "input_mm": np.where(pocket, 40.0, 5.0), "result_mm": res, "counted": ~pocket,
        "summary": {"input": dict(stats, p95_mm=5.0), "result": stats}, "region": "the face (pockets excluded)"})
    img = _png(p)
    h, w, _ = img.shape
    right = img[h // 8: h // 2, w // 2: w - 160]
    sat = right[(right.max(-1) - right.min(-1)) > 40]
    chrom = sat / sat.sum(-1, keepdims=True)
    assert len(sat) > 2000 and chrom.std(0).mean() > 0.05  # the 0-2 mm face is many colours, not one
    grey = hex_to_rgb(__import__("facelift.viz.viewer", fromlist=["x"]).NO_ERROR_COLOR) * 255
    assert (np.abs(right - grey).max(-1) < 40).mean() > 0.01  # the uncounted pockets are drawn grey


HOSTILE_CAM = "<script>alert('cam')</script>"
HOSTILE_CP = '<img src=x onerror="alert(1)">'


def test_hostile_camera_and_cp_names_are_text(tmp_path):
    """Names from a case file are escaped by the templates' autoescape: no markup gets into report.html."""
    _, after, kind = _meshes()
    cam = look_at(HOSTILE_CAM, [0, -0.6, 0.0], [0, 0, 0], UP, f=1000, width=400, height=300)
    uv = tuple(cam.project(after.V[np.argmin(after.V[:, 1])][None])[0])
    figs = figures(tmp_path, before=None, after=after, face_kind=kind, up=UP,
                   photos=[{"name": HOSTILE_CAM, "image_path": None, "camera": cam, "clicked": {HOSTILE_CP: uv},
                            "reprojected": {HOSTILE_CP: uv}}])
    photo = [k for k in figs if k.startswith("photo_")]
    assert len(photo) == 1 and "<" not in figs[photo[0]].name and "/" not in photo[0][len("photo_"):]
    report = {"case": f"/x/{HOSTILE_CP}/case.json", "template": HOSTILE_CP, "units": "m",
              "inputs": {"cameras": [HOSTILE_CAM]},
              "triangulation": {"views": [HOSTILE_CAM], "warnings": [f"CP {HOSTILE_CP}: small ray angle"],
                                "cps": [{"cp": HOSTILE_CP, "n_views": 1, "angle_deg": 0.0, "rms_px": 1.0,
                                         "errors_px": {HOSTILE_CAM: 1.0}}]},
              "counts": {HOSTILE_CP: 1}, "checks": {"closed": True, "valid": True}, HOSTILE_CAM: HOSTILE_CP}
    text = write_report(tmp_path, report=report, figures=figs).read_text()
    assert "<script" not in text.lower() and "<img src=x" not in text and "onerror=\"" not in text
    assert "&lt;script&gt;alert(&#39;cam&#39;)&lt;/script&gt;" in text  # the camera name, as text
    assert "&lt;img src=x onerror=&#34;alert(1)&#34;&gt;" in text  # the CP name, as text
    # every place a name appears: reprojection header, inputs (cameras), more details
    assert text.count("&lt;script&gt;alert(") >= 3
    # title, header, template, reprojection row, warning, inputs (case, template), counts, more details
    assert text.count("&lt;img src=x") >= 8
    assert re.search(r"<title>&lt;img src=x", text) and re.search(r"<h1>&lt;img src=x", text)


def test_markup_is_package_data():
    """The templates and static files are in the package and listed in pyproject's package-data."""
    import fnmatch
    import tomllib
    from importlib import resources
    from pathlib import Path

    root = resources.files("facelift.viz")
    want = ["static/viewer.html", "static/viewer.js", "static/viewer.css", "templates/report.html",
            "templates/report.css", "templates/report/_macros.html"]
    want += [f"templates/report/{s}.html" for s in ("result", "accuracy", "cps", "inputs", "stages", "checks", "more")]
    for rel in want:
        f = root.joinpath(rel)
        assert f.is_file(), rel
        assert len(f.read_text(encoding="utf-8")) > 20, rel
    assert "WebGL" in root.joinpath("static/viewer.js").read_text()  # the viewer's renderer lives in the file
    pyproject = Path(__file__).resolve().parents[1] / "pyproject.toml"
    globs = tomllib.loads(pyproject.read_text())["tool"]["setuptools"]["package-data"]["facelift.viz"]
    pkg = Path(str(root))
    files = [p.relative_to(pkg).as_posix() for d in ("static", "templates") for p in (pkg / d).rglob("*") if p.is_file()]
    assert set(want) <= set(files)
    for rel in files:
        assert any(fnmatch.fnmatch(rel, g) for g in globs), f"{rel} is not in package-data {globs}"


def test_templates_refuse_unsafe_inlining(tmp_path, monkeypatch):
    """A static file that would close the element it is inlined into is refused, not written."""
    from facelift.viz import templating

    templating.inline_asset.cache_clear()
    real = templating.resources.files

    class Fake:
        def joinpath(self, *parts):
            return self

        def read_text(self, encoding=None):
            return "body { color: red } </STYLE><script>alert(1)</script>"

    monkeypatch.setattr(templating.resources, "files", lambda pkg: Fake())
    try:
        with pytest.raises(ValueError, match="cannot be inlined"):
            templating.inline_asset("templates", "report.css", closing="</style")
    finally:
        monkeypatch.setattr(templating.resources, "files", real)
        templating.inline_asset.cache_clear()


def test_photo_labels_do_not_overlap_labels_or_markers():
    """Review finding: labels of crowded CPs (eye corners and lids) overlapped; now no two label boxes (halo
    included) overlap, none covers a marker, and each stays near its CP (leader lines for the far ones)."""
    from facelift.viz.figures import _label_box, _label_offsets, _overlap

    rng = np.random.default_rng(3)
    # an "eye": 6 CPs within 25 px, plus 20 scattered ones, on an 800 px page
    P = np.vstack([[400, 300] + rng.normal(0, 9, (6, 2)), rng.uniform(50, 750, (20, 2))])
    sizes = [(float(rng.integers(30, 80)), 11.0) for _ in P]
    r, pad = 7.5, 1.8
    offs = _label_offsets([str(i) for i in range(len(P))], P, sizes, marker_r=r, pad=pad, bounds=(0, 0, 800, 800))
    boxes = [_label_box(p, d, wh, pad) for p, d, wh in zip(P, offs, sizes)]
    marks = [(q[0] - r, q[1] - r, q[0] + r, q[1] + r) for q in P]
    for i, b in enumerate(boxes):
        assert all(_overlap(b, c) == 0 for j, c in enumerate(boxes) if j != i), i
        assert all(_overlap(b, m) == 0 for m in marks), i
        assert 0 <= b[0] and b[2] <= 800 and 0 <= b[1] and b[3] <= 800
        assert np.hypot(*offs[i][:2]) < 60
    assert sum(o[2] for o in offs[6:]) <= 2  # isolated CPs keep their label beside the marker


def test_photographs_section_says_what_each_stage_made_of_each_photograph():
    """The silhouette fit's and the stereo refinement's use of each photograph, skips with their reason, the
    photographs' disagreement, a photograph whose contour hardly matched flagged, its share outside the hull told;
    no section when both are off."""
    from facelift.viz.report import _photos_section

    assert _photos_section({"silhouette": {"enabled": False}, "stereo": {"enabled": False}}) is None
    assert _photos_section({}) is None
    rep = {"silhouette": {"enabled": True, "vertices_moved": 900, "median_move_mm": 0.4, "max_move_mm": 2.0,
                          "photos_used": [{"camera": "a", "source": "keyed", "outer": 135, "matched": 54,
                                           "outside_hull": 0.021},
                                          {"camera": "b", "source": "mask", "outer": 130, "matched": 128}],
                          "photos_skipped": {"c": "no person in front of the backdrop"}},
           "stereo": {"enabled": True, "photos_used": ["a", "b"], "texture": {"a": {"ratio": 0.6}, "b": {"ratio": 0.7}},
                      "photos_skipped": {"c": "no skin texture to match"}, "seen_by_pass": [1000],
                      "matched_by_pass": [230], "disagree": 0.23}}
    s = _photos_section(rep)
    rows = {r["camera"]: r for r in s["rows"]}
    assert set(rows) == {"a", "b", "c"}
    assert "54 of 135" in rows["a"]["silhouette"] and "few: the face's outline differs" in rows["a"]["silhouette"]
    assert "2.1 % of the person outside the visual hull" in rows["a"]["silhouette"]
    assert "few" not in rows["b"]["silhouette"] and "(mask)" in rows["b"]["silhouette"]
    assert "outside" not in rows["b"]["silhouette"]
    assert rows["c"]["silhouette"].startswith("not used: no person") and rows["c"]["stereo"].startswith("not used")
    assert any("agree on only 23 %" in line for line in s["summary"])
    del rep["stereo"]["disagree"]
    rep["stereo"].update(matched_by_pass=[840], vertices_moved=1300, median_move_mm=0.7, max_move_mm=3.7)
    assert any("84 % of the vertices" in line for line in _photos_section(rep)["summary"])


def test_cp_table_shows_errors_for_triangulated_cps_only_and_the_reread_moves():
    """A CP clicked once lies on its ray (its 'error' is rounding, 2.8e-13 px): '–', not a number; the re-read's move
    along the ray is its own column; a camera left out and a stereo stage whose photographs disagree are told."""
    from facelift.viz.report import _photos_section, _reprojection_table

    tri = {"views": ["a", "b"], "cps": [
        {"cp": "nose_tip", "source": "triangulated", "n_views": 2, "rms_px": 0.8, "errors_px": {"a": 0.7, "b": 0.9}},
        {"cp": "jaw_l", "source": "one_view_hull", "n_views": 1, "rms_px": 2.84e-13, "errors_px": {"a": 2.84e-13}}]}
    t = _reprojection_table(tri, {"enabled": True, "moved": {"jaw_l": -1.234}})
    rows = {r["cp"]: r for r in t["rows"]}
    assert rows["nose_tip"]["rms"]["text"] == "0.80" and rows["nose_tip"]["reread"] == "–"
    assert rows["jaw_l"]["rms"]["text"] == "–" and [c["text"] for c in rows["jaw_l"]["cells"]] == ["–", "–"]
    assert rows["jaw_l"]["reread"] == "-1.2" and t["reread"]
    assert not _reprojection_table(tri)["reread"]
    s = _photos_section({"silhouette": {"enabled": True, "photos_used": [{"camera": "a", "outer": 100, "matched": 90}]},
                         "stereo": {"enabled": True, "photos_used": ["a", "b"], "disagree": 0.3},
                         "cameras_left_out": {"c": "its clicks lie a median 64 px off"}})
    rows = {r["camera"]: r for r in s["rows"]}
    assert rows["a"]["stereo"].startswith("read, but the photographs disagree")
    assert rows["c"]["silhouette"].startswith("camera left out of every stage: its clicks")


def test_the_components_row_wants_the_bodys_own_count():
    """A body with a prop (2 pieces) gives a valid result of 2 pieces: the row passes (trial 10: it showed FAILED)."""
    from facelift.viz.report import _check_rows

    rows, n_pass, n_all = _check_rows({"closed": True, "components": 2, "expected_components": 2})
    row = [r for r in rows if r["check"] == "components"][0]
    assert row["ok"] and row["want"] == "2" and n_pass == n_all
    rows, *_ = _check_rows({"components": 3, "expected_components": 2})
    assert not [r for r in rows if r["check"] == "components"][0]["ok"]
    rows, *_ = _check_rows({"components": 1})  # an older report.json: one piece wanted, as before
    assert [r for r in rows if r["check"] == "components"][0]["ok"]
