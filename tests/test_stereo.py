"""Multi-view photo-consistency refinement of the mask (facelift.surgery.stereo, issue 11).

Known answers: a flat mask 2 mm behind a textured plane photographed by two (and three)
cameras 60 degrees apart, each with its own gain, is moved onto the plane within a tenth of
a millimetre, its border held; photographs of a flat colour, one photograph or none move
nothing; the search alone finds a known offset; the local unfold leaves no folded face.
"""

from __future__ import annotations

import numpy as np
import pytest
from scipy.ndimage import gaussian_filter, map_coordinates

from facelift.geometry.cameras import look_at
from facelift.geometry.mesh import face_normals
from facelift.surgery import stereo as S

PLANE_Z = 0.002  # the photographed plane; the mask lies at z = 0
TEX_MM = 0.2  # texel size of the plane's texture


def _texture(seed=0, n=500):
    rng = np.random.default_rng(seed)
    t = gaussian_filter(rng.standard_normal((n, n)), 1.5)
    return t / t.std()


def _camera(name, az_deg, *, size=320):
    a = np.radians(az_deg)
    eye = 0.5 * np.array([np.sin(a), 0.0, np.cos(a)])
    return look_at(name, eye, [0, 0, 0], [0, 1, 0], f=2500.0, width=size, height=size)  # 0.2 mm a pixel


def _photo(cam, tex, gain=1.0, flat=False):
    """(h, w, 3) uint8: the plane ``z = PLANE_Z`` with ``tex`` (centred, TEX_MM a texel) seen by ``cam``."""
    ys, xs = np.mgrid[0:cam.height, 0:cam.width].astype(float)
    xn = (xs.ravel() - cam.K[0, 2]) / cam.K[0, 0]
    yn = (ys.ravel() - cam.K[1, 2]) / cam.K[1, 1]
    d = np.stack([xn, yn, np.ones_like(xn)], axis=1) @ cam.R  # world ray directions
    s = (PLANE_Z - cam.center[2]) / d[:, 2]
    X = cam.center + s[:, None] * d
    n = len(tex)
    r = X[:, 1] / (TEX_MM / 1000) + n / 2
    c = X[:, 0] / (TEX_MM / 1000) + n / 2
    v = np.zeros(len(r)) if flat else map_coordinates(tex, [r, c], order=1, mode="nearest")
    g = (120.0 + 25.0 * v) * gain
    img = np.repeat(g.reshape(cam.height, cam.width, 1), 3, axis=2)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _grid(half=0.02, step=0.002):
    a = np.arange(-half, half + step / 2, step)
    X, Y = np.meshgrid(a, a, indexing="xy")
    V = np.stack([X.ravel(), Y.ravel(), np.zeros(X.size)], axis=1)
    m = len(a)
    i, j = np.meshgrid(np.arange(m - 1), np.arange(m - 1), indexing="xy")
    v0 = (j * m + i).ravel()
    F = np.concatenate([np.stack([v0, v0 + 1, v0 + m + 1], 1), np.stack([v0, v0 + m + 1, v0 + m], 1)])
    return V, F.astype(np.int64)  # normals +z, towards the cameras


def _views(azimuths, *, flat=False, gains=(0.9, 1.12, 1.0)):
    tex = _texture()
    out = []
    for k, az in enumerate(azimuths):
        cam = _camera(f"c{k}", az)
        out.append(S.make_photo_view(cam, _photo(cam, tex, gains[k % len(gains)], flat), (0, 0, cam.width, cam.height)))
    return out


@pytest.fixture(scope="module")
def mask():
    return _grid()


@pytest.mark.parametrize("azimuths", [(-30, 30), (-30, 0, 30)])
def test_refine_moves_the_mask_onto_the_photographed_plane(mask, azimuths):
    V, F = mask
    cp = np.array([np.argmin(np.linalg.norm(V - [0.006, -0.006, 0], axis=1))])
    D, st = S.refine_mask(V, F, cp, _views(azimuths), border_margin=0.004)  # a 40 mm mask: a narrower margin
    inner = (np.max(np.abs(V[:, :2]), axis=1) <= 0.008) & (np.linalg.norm(V - V[cp], axis=1) > 0.006)
    assert np.all(D[cp] == 0)  # the CP is held
    assert st["matched_by_pass"][0] > 100
    assert np.all(np.abs(D[inner, 2] - PLANE_Z) < 1e-4)  # within 0.1 mm of the 2 mm offset
    assert np.all(np.abs(D[inner, :2]) < 1e-4)  # along the normal
    border = np.max(np.abs(V[:, :2]), axis=1) >= 0.02 - 1e-9
    assert np.all(D[border] == 0)  # the mask's border is held


def test_search_finds_a_known_offset_and_refuses_flat_patches(mask):
    V, F = mask
    N = np.tile([0.0, 0.0, 1.0], (len(V), 1))
    sel = np.max(np.abs(V[:, :2]), axis=1) <= 0.01
    views = _views((-30, 30))
    seen = np.ones((2, sel.sum()), bool)
    delta, score, ok = S.search_offsets(views, V[sel], N[sel], seen, search=0.004, step=0.0002)
    assert ok.mean() > 0.9 and np.all(score[ok] > 0.8)
    assert np.median(np.abs(delta[ok] - PLANE_Z)) < 3e-5 and np.all(np.abs(delta[ok] - PLANE_Z) < 2e-4)
    delta, score, ok = S.search_offsets(_views((-30, 30), flat=True), V[sel], N[sel], seen, search=0.004, step=0.0002)
    assert not ok.any() and np.all(delta == 0)


@pytest.mark.parametrize("azimuths,flat", [((-30, 30), True), ((0,), False), ((), False)])
def test_flat_or_too_few_photographs_move_nothing(mask, azimuths, flat):
    V, F = mask
    D, st = S.refine_mask(V, F, np.zeros(0, np.int64), _views(azimuths, flat=flat))
    assert np.all(D == 0) and st["vertices_moved"] == 0


def test_fit_stereo_skips_cameras_without_photographs(mask):
    V, F = mask
    cams = [_camera("a", -30), _camera("b", 30)]  # no ``image``
    told = []
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), warn=told.append)
    assert np.all(D == 0) and rep["photos_used"] == [] and set(rep["photos_skipped"]) == {"a", "b"}
    assert told == []  # a case without photographs is told nothing


def test_unfold_leaves_no_folded_face_and_keeps_good_moves(mask):
    V, F = mask
    D = np.zeros_like(V)
    D[:, 2] = 0.001  # a uniform move folds nothing
    spike = np.argmin(np.linalg.norm(V - [0.01, 0.01, 0], axis=1))
    D[spike, 2] = 0.02  # 20 mm on 2 mm faces: folds its fan
    out = S.unfold(V, F, D)
    N0 = face_normals(V, F)
    assert np.all(np.einsum("ij,ij->i", N0, face_normals(V + out, F)) >= 0.5)
    far = np.linalg.norm(V - V[spike], axis=1) > 0.005
    assert np.all(out[far] == D[far])  # untouched away from the fold
    assert out[spike, 2] < 0.02


def test_fit_stereo_skips_photographs_without_skin_texture(mask):
    """Textured photographs are used and move the mask; smooth ones (shading only) are skipped with a reason."""
    import dataclasses

    V, F = mask
    tex = _texture()
    cams = [dataclasses.replace(_camera(f"c{k}", az), image=f"c{k}.png") for k, az in enumerate((-30, 30))]
    shots = {c.name: _photo(c, tex, 1.0 + 0.1 * k) for k, c in enumerate(cams)}
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: shots[c.name], border_margin=0.004)
    assert rep["photos_used"] == ["c0", "c1"] and np.abs(D).max() > 1e-3
    assert all(t["level"] > 1.5 and t["ratio"] > 0.4 for t in rep["texture"].values())
    ys = np.mgrid[0:cams[0].height, 0:cams[0].width][1].astype(float)
    smooth = np.repeat((100 + 0.2 * ys)[..., None], 3, axis=2).astype(np.uint8)  # a shading gradient, no texture
    told = []
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: smooth, warn=told.append)
    assert np.all(D == 0) and rep["photos_used"] == [] and max(t["level"] for t in rep["texture"].values()) < 1.5
    assert all("no skin texture" in why for why in rep["photos_skipped"].values())
    assert any("0 usable photographs, two needed" in m for m in told)
    assert any("photos 'c0', 'c1' not used: no skin texture" in m for m in told)


def test_fit_stereo_leaves_the_mask_when_the_photographs_disagree(mask):
    """One camera given another scene's photograph (a wrong image in the case): the first search matches few
    vertices, nothing moves, and the warning names the photographs and what to check."""
    import dataclasses

    V, F = mask
    tex = _texture()
    cams = [dataclasses.replace(_camera(f"c{k}", az), image=f"c{k}.png") for k, az in enumerate((-30, 30))]
    shots = {c.name: _photo(c, tex, 1.0 + 0.1 * k) for k, c in enumerate(cams)}
    swapped = {"c0": shots["c0"], "c1": _photo(cams[1], _texture(seed=7), 1.1)}
    told = []
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: swapped[c.name],
                          border_margin=0.004, warn=told.append)
    assert rep["photos_used"] == ["c0", "c1"] and rep["disagree"] < 0.4 and np.all(D == 0)
    assert any("agree on only" in m and "'c0', 'c1'" in m for m in told)


def test_the_demo_photographs_are_matched_and_the_thin_tissue_held(demo_result):
    """The bundled demo's photographs show the skin's texture: all four used, the mask moved, nothing folded
    (the lids and lips, thin tissue in front of the pockets, are held: :func:`S.thin_vertices`)."""
    from facelift.surgery.pipeline import STEREO_DEFAULT

    rep = demo_result.report["stereo"]
    assert STEREO_DEFAULT and rep["enabled"] and len(rep["photos_used"]) == 4 and not rep["photos_skipped"]
    assert min(t["ratio"] for t in rep["texture"].values()) > 0.4
    assert rep["vertices_moved"] > 500
    assert demo_result.report["checks"]["folded_pairs"] == 0
    assert demo_result.ok


def test_thin_vertices_are_the_front_of_a_thin_slab_not_a_thick_one():
    """Two opposed sheets 2 mm apart are thin tissue (both flagged); 10 mm apart they are not; one sheet never."""
    g = np.linspace(0.0, 0.02, 11)
    X, Y = np.meshgrid(g, g)
    P = np.c_[X.ravel(), Y.ravel(), np.zeros(X.size)]
    quads = np.array([[r * 11 + c, r * 11 + c + 1, (r + 1) * 11 + c + 1, (r + 1) * 11 + c]
                      for r in range(10) for c in range(10)])
    T = np.vstack([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])  # normals +z
    for gap, want in ((0.002, True), (0.010, False)):
        V = np.vstack([P + [0, 0, gap], P])  # the front sheet (normal +z) at z = gap, the back one faces -z
        F = np.vstack([T, T[:, ::-1] + len(P)])
        thin = S.thin_vertices(V, F, thickness=0.003)
        assert thin.all() == want and (thin.any() == want), gap
    assert not S.thin_vertices(P, T, thickness=0.003).any()


# --------------------------------------------------------------------------
# one-view CPs on another photograph's occluding contour (stereo.rim_depths, place_on_rims)

R_SPH, D_CAM = 0.1, 0.5  # a sphere at the origin, cameras 0.5 m away


def _rim_cameras():
    front = look_at("front", [0, 0, D_CAM], [0, 0, 0], [0, 1, 0], f=1000.0, width=600, height=600)
    side = look_at("side", [D_CAM, 0, 0], [0, 0, 0], [0, 1, 0], f=1000.0, width=600, height=600)
    return {"front": front, "side": side}


def _sphere_alpha(cam):
    """(h, w) 0/1: the sphere's silhouette in ``cam`` (a pixel's ray passes within R_SPH of the centre)."""
    ys, xs = np.mgrid[0:cam.height, 0:cam.width].astype(float)
    xn = (xs.ravel() - cam.K[0, 2]) / cam.K[0, 0]
    yn = (ys.ravel() - cam.K[1, 2]) / cam.K[1, 1]
    d = np.stack([xn, yn, np.ones_like(xn)], axis=1) @ cam.R
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    c = -cam.center
    dist2 = (c ** 2).sum() - (d @ c) ** 2
    return (dist2 <= R_SPH ** 2).reshape(cam.height, cam.width).astype(np.float32)


def test_a_one_view_cp_on_a_side_photographs_contour_is_moved_onto_it():
    cams = _rim_cameras()
    alphas = {"side": _sphere_alpha(cams["side"])}
    x = R_SPH ** 2 / D_CAM  # the side camera's contour: P . C = r^2
    P = np.array([[x, 0.0, np.sqrt(R_SPH ** 2 - x ** 2)], [0.0, R_SPH * np.sin(0.6), R_SPH * np.cos(0.6)]])
    ray = P - cams["front"].center
    ray /= np.linalg.norm(ray, axis=1, keepdims=True)
    X = P + 0.005 * ray  # the one-view guess: 5 mm behind the truth on the click's ray
    click = ["front", "front"]
    t, names = S.rim_depths(cams, X, click, [0, 1], alphas=alphas)
    assert names == ["front", "side"] and np.isnan(t[:, 0]).all()  # the clicking photograph bounds nothing
    assert abs(t[0, 1] + 0.005) < 0.0005  # the ray enters the side silhouette at the truth (0.5 mm a pixel)
    assert t[1, 1] < -0.005 - 0.002  # off the contour the entry is only a bound, in front of the truth
    N = P / R_SPH
    Xn, moved, rep = S.place_on_rims(cams, X, N, click, [0, 1], alphas=alphas)
    assert moved.tolist() == [True, False]  # the second CP's normal faces the side camera (|cos| 0.35 > 0.1)
    assert np.linalg.norm(Xn[0] - P[0]) < 0.0005 and np.array_equal(Xn[1], X[1])
    Xn, moved, _ = S.place_on_rims(cams, X, N, click, [0, 1], alphas=alphas, max_move=0.003)
    assert not moved.any()  # a move longer than max_move is refused (another part seen behind)


def test_the_cone_bound_moves_only_cps_in_front_of_a_silhouette_cone():
    cams = _rim_cameras()
    alphas = {"side": _sphere_alpha(cams["side"])}
    x = R_SPH ** 2 / D_CAM
    P = np.array([x, 0.0, np.sqrt(R_SPH ** 2 - x ** 2)])
    ray = P - cams["front"].center
    ray /= np.linalg.norm(ray)
    X = np.stack([P - 0.003 * ray, P + 0.003 * ray])  # 3 mm in front of the truth (outside the side cone), 3 mm behind
    N = np.stack([P, P]) / R_SPH
    Xn, moved, _ = S.place_on_rims(cams, X, N, ["front", "front"], [0, 1], alphas=alphas, bound_only=True)
    assert moved.tolist() == [True, False]
    assert np.linalg.norm(Xn[0] - P) < 0.0005 and np.array_equal(Xn[1], X[1])


def test_the_pipelines_one_view_depths_keep_each_cp_on_its_click_ray(demo_result):
    """``run(cp_depth=True)``'s hook: a moved one-view CP still projects onto its click; the others do not move.

    The demo's CPs are all clicked twice or more: eight keep only their first click here.
    """
    import dataclasses

    from facelift.surgery import pipeline as pl

    case = demo_result.case
    T = case.template
    p2 = {c: dict(p) for c, p in case.points_2d.items()}
    for n in ("jaw_angle_l", "jaw_angle_r", "forehead_l", "forehead_r", "brow_outer_l", "brow_outer_r", "neck_l", "neck_r"):
        for c in [c for c in p2 if n in p2[c]][1:]:
            del p2[c][n]
    case = dataclasses.replace(case, points_2d=p2)
    tri, cp = pl._triangulate(case)
    X, rep = pl._cp_depth(case, T, tri, cp, pl._photo_reader(None), {"max_cos": 0.3, "max_move": 0.02})
    src = {r["cp"]: r["source"] for r in tri.table()}
    assert rep["enabled"] and rep["asked"] == sum(s == "one_view_hull" for s in src.values()) == 8
    moved = np.any(X != cp, axis=1)
    assert moved.sum() >= 2  # the brows and forehead lie on the other side's 30-degree photograph's contour
    assert {T.cp_names[i] for i in np.flatnonzero(moved)} == set(rep["moved"])
    for i in np.flatnonzero(moved):
        n = T.cp_names[i]
        assert src[n] == "one_view_hull"
        (cam_name,) = [c for c, pts in case.points_2d.items() if n in pts]
        cam = case.cameras[cam_name]
        assert np.allclose(cam.project(X[i:i + 1]), cam.project(cp[i:i + 1]), atol=1e-6)  # along the ray
        assert np.linalg.norm(X[i] - cp[i]) <= 0.02 + 1e-9


def test_swapped_photographs_are_left_out_of_both_photo_stages(tmp_path):
    """Two of the demo's photographs swapped between their cameras (a case a person got wrong): the silhouette fit
    leaves them out (the person lies outside the hull's outline there) and so does the stereo stage, which matches the
    two right ones; one warning names them; still valid."""
    import json
    import shutil
    import warnings

    from conftest import DEMO
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import _stray_silhouettes, run

    assert _stray_silhouettes({"photos_used": [{"camera": "a", "outside_hull": 0.104},
                                               {"camera": "b", "outside_hull": 0.004, "outer": 135, "matched": 57},
                                               {"camera": "c"},
                                               {"camera": "d", "outside_hull": 0.019, "outer": 384, "matched": 46},
                                               {"camera": "e", "outer": 30, "matched": 2}]}) == {
        "a": "10.4 % of the person outside the visual hull's outline",
        "d": "its outline matches 46 of the face's 384 contour points"}
    shutil.copy(DEMO.parent / "body.ply", tmp_path)
    shutil.copytree(DEMO.parent / "photos", tmp_path / "photos")
    doc = json.loads(DEMO.read_text())
    cams = doc["cameras"]
    a, b = "face_left_30", "face_right_30"
    cams[a]["image"], cams[b]["image"] = cams[b]["image"], cams[a]["image"]
    (tmp_path / "case.json").write_text(json.dumps(doc))
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        res = run(load_case(tmp_path / "case.json"))
    msgs = [str(w.message) for w in told]
    assert any(m.startswith("silhouette:") and a in m and b in m and "not used" in m for m in msgs), msgs
    assert not any(m.startswith("stereo:") and "agree on only" in m for m in msgs), msgs
    assert set(res.report["silhouette"]["photos_skipped"]) == {a, b}
    # the stereo stage leaves them out too and matches the two right photographs
    assert set(res.report["stereo"]["photos_used"]) == {"face_left_60", "face_right_60"}
    assert "disagree" not in res.report["stereo"] and res.report["stereo"]["vertices_moved"] > 0 and res.ok


def test_thin_free_lets_the_photographs_move_a_thin_sheet_the_hold_keeps():
    """A sheet with another 4 mm behind it (facing away) is thin tissue: held, it stays; freed (``thin_free``,
    the pipeline's ``free_lids``) it moves onto the photographed plane as a lone sheet does (2 mm apart the
    sheets would be touching ones, :func:`facelift.surgery.silhouette.contact_vertices`, held regardless)."""
    V0, F0 = _grid()
    V = np.vstack([V0, V0 - [0, 0, 0.004]])
    F = np.vstack([F0, F0[:, ::-1] + len(V0)])
    cp = np.array([np.argmin(np.linalg.norm(V0 - [0.006, -0.006, 0], axis=1))])
    inner = np.zeros(len(V), bool)
    inner[:len(V0)] = (np.max(np.abs(V0[:, :2]), axis=1) <= 0.008) & (np.linalg.norm(V0 - V0[cp], axis=1) > 0.006)
    views = _views((-30, 30))
    held, _ = S.refine_mask(V, F, cp, views, border_margin=0.004, thin=0.006)
    assert np.all(held[inner] == 0)
    free = np.zeros(len(V), bool)
    free[:len(V0)] = True
    D, _ = S.refine_mask(V, F, cp, views, border_margin=0.004, thin=0.006, thin_free=free)
    assert np.all(np.abs(D[inner, 2] - PLANE_Z) < 1e-4)
    with pytest.raises(ValueError, match="thin_free"):
        S.refine_mask(V, F, cp, views, thin_free=free[:-1])


def test_lid_vertices_are_those_near_the_eye_cps_only():
    from facelift.surgery.pipeline import LID_CPS, lid_vertices
    from facelift.surgery.template import load_template

    T = load_template("makehuman")
    X = T.cp_positions()
    near = lid_vertices(T, X, X, radius=0.005)
    names = [n[:-2] if n[-2:] in ("_l", "_r") else n for n in T.cp_names]
    assert near.tolist() == [n in LID_CPS for n in names]  # the eye CPs themselves, no other CP within 5 mm
    assert sum(near) == 8
    assert not lid_vertices(T, X, X, radius=0.0).any()


def test_wide_vertices_reach_a_surface_beyond_the_normal_search():
    """The photographed plane 6.5 mm in front of the mask: beyond the first pass's 4 mm search and the 4 mm cap, so
    the default leaves the mask short of it; searched and capped at 10 mm (``wide``, the pipeline's ``lid_search``)
    the same vertices reach it."""
    V0, F = _grid()
    V = V0 - [0.0, 0.0, 0.0065 - PLANE_Z]
    cp = np.array([np.argmin(np.linalg.norm(V0 - [0.006, -0.006, 0], axis=1))])
    inner = (np.max(np.abs(V0[:, :2]), axis=1) <= 0.008) & (np.linalg.norm(V0 - V0[cp], axis=1) > 0.006)
    views = _views((-30, 30))
    short, _ = S.refine_mask(V, F, cp, views, border_margin=0.004)
    assert np.all(short[inner, 2] < 0.0045)  # at most the 4 mm cap
    wide = np.ones(len(V), bool)
    D, st = S.refine_mask(V, F, cp, views, border_margin=0.004, wide=wide, wide_search=0.010, wide_max_move=0.010)
    assert np.median(np.abs(D[inner, 2] - 0.0065)) < 2e-4
    assert np.all(D[cp] == 0)
    with pytest.raises(ValueError, match="wide"):
        S.refine_mask(V, F, cp, views, wide=wide[:-1])


def test_upper_lid_vertices_are_above_the_upper_lid_cps_only():
    from facelift.surgery.pipeline import upper_lid_vertices
    from facelift.surgery.template import load_template

    T = load_template("makehuman")
    X = T.cp_positions()
    V = np.asarray(T.mesh.V)
    up = upper_lid_vertices(T, V, X, radius=0.012)
    names = list(T.cp_names)
    for side in "lr":
        assert up[T.cp_vertex[names.index(f"eyelid_upper_{side}")]]
        assert not up[T.cp_vertex[names.index(f"eyelid_lower_{side}")]]  # below the margin
        assert not up[T.cp_vertex[names.index(f"nose_tip")]]
    near = np.linalg.norm(V - X[names.index("eyelid_upper_l")], axis=1) < 0.012
    assert 20 < up.sum() < 2 * near.sum()
    assert not upper_lid_vertices(T, V, X, radius=0.0).any()


def _blurred(img, sigma):
    from scipy.ndimage import gaussian_filter as gf

    return np.clip(np.rint(gf(img.astype(float), (sigma, sigma, 0))), 0, 255).astype(np.uint8)


def test_weak_texture_the_photographs_share_is_matched(mask):
    """Out-of-focus photographs of one texture (the fine band well under a third of the coarse, the gate of before
    session 13 refused them): used, and the mask moves onto the plane (their matches agree)."""
    import dataclasses

    V, F = mask
    tex = _texture()
    cams = [dataclasses.replace(_camera(f"c{k}", az), image=f"c{k}.png") for k, az in enumerate((-30, 30))]
    shots = {c.name: _blurred(_photo(c, tex, 1.0 + 0.1 * k), 2.5) for k, c in enumerate(cams)}
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: shots[c.name], border_margin=0.004)
    assert all(t["level"] > 1.5 and t["ratio"] < 0.3 for t in rep["texture"].values()), rep["texture"]
    assert rep["photos_used"] == ["c0", "c1"] and "disagree" not in rep
    inner = np.abs(V[:, :2]).max(axis=1) < 0.012
    assert np.median(D[inner, 2]) > 0.0015  # onto the plane 2 mm in front (z = PLANE_Z)
    D_old, rep_old = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: shots[c.name],
                                  border_margin=0.004, min_texture_ratio=0.33)
    assert rep_old["photos_used"] == [] and np.all(D_old == 0)  # what the ratio gate of before did


def test_weak_texture_that_differs_per_photograph_is_left_alone_and_said(mask):
    """Each photograph its own (weak) texture, the failure the ratio gate stood for: the agreement test refuses it,
    nothing moves, and the warning names the weak texture as the likely cause."""
    import dataclasses

    V, F = mask
    cams = [dataclasses.replace(_camera(f"c{k}", az), image=f"c{k}.png") for k, az in enumerate((-30, 30))]
    shots = {c.name: _blurred(_photo(c, _texture(seed=11 + k), 1.0 + 0.1 * k), 2.5) for k, c in enumerate(cams)}
    told = []
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: shots[c.name], border_margin=0.004,
                          warn=told.append)
    assert rep["photos_used"] == ["c0", "c1"] and rep["disagree"] < 0.4 and np.all(D == 0)
    assert any("agree on only" in m and "little fine skin texture" in m for m in told), told
