"""The photographs' silhouettes as a constraint on the mask (facelift.surgery.silhouette, issue 11).

Known answers: an ellipsoid cap (the "template" mask) inside a photographed ellipsoid whose
profile is 2 mm wider is fitted until its silhouette meets the photograph's within a pixel,
the CPs unmoved; a busy backdrop is refused with a warning; a case without photographs gives
the same result with the stage on or off.
"""

from __future__ import annotations

import numpy as np
import pytest
import trimesh

from facelift.geometry.cameras import look_at
from facelift.surgery import silhouette as S

from conftest import ellipsoid_alpha

BACKDROP = np.array([205.0, 208.0, 214.0])
SKIN = np.array([222.0, 180.0, 150.0])


def _photo(alpha, rng=None, noise=1.0):
    img = alpha[..., None] * SKIN + (1 - alpha[..., None]) * BACKDROP
    if rng is not None:
        img = img + rng.normal(0, noise, img.shape)
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def _cap(axes, *, z_max=0.03):
    """The front cap (z < z_max) of an ellipsoid mesh facing a camera on -z: ``(V, F)``, outward normals."""
    s = trimesh.creation.icosphere(4)
    V = s.vertices * axes
    keep = (V[s.faces][:, :, 2] < z_max).all(axis=1)
    F = s.faces[keep]
    used = np.unique(F)
    remap = -np.ones(len(V), np.int64)
    remap[used] = np.arange(len(used))
    return V[used], remap[F]


@pytest.fixture(scope="module")
def scene():
    cam = look_at("front", [0.0, 0.0, -0.5], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], f=800.0, width=480, height=480)
    truth = np.array([0.082, 0.100, 0.080])
    alpha = ellipsoid_alpha(cam, truth)
    rgb = _photo(alpha, np.random.default_rng(0))
    V, F = _cap(np.array([0.080, 0.100, 0.080]))
    front = np.argsort(V[:, 2])[:1]  # the cap's tip, and points on its face, are CPs
    sides = np.flatnonzero((np.abs(V[:, 1]) < 0.004) & (V[:, 2] < -0.06))
    cps = np.unique(np.concatenate([front, sides]))
    return cam, rgb, V, F, cps, alpha


def _offsets(cam, alpha, V, F):
    """Offsets (px) from the outer contour of (V, F) to the photograph's silhouette."""
    E, EF = S.edge_faces(F)
    box = S.view_box(cam, V, pad=0.01)
    view = S.make_view(cam, alpha, box)
    c, n2, uv, rate, _ = S.outer_contour(view, V, F, E, EF, first=1 << 40, held_distance=np.full(len(V), np.inf),
                                         min_held_distance=0.0)
    return S.match_silhouette(alpha, uv, n2, 0.004 * rate), c


def test_foreground_keys_a_uniform_backdrop_to_within_a_pixel(scene):
    _, rgb, *_, truth = scene
    fg = S.foreground(rgb)
    assert fg.usable and fg.confidence > 0.8
    assert np.allclose(fg.backdrop, BACKDROP, atol=1.5)
    # the 0.5 level set of alpha is the truth's (antialiased) edge: disagreement only on edge pixels
    wrong = (fg.alpha >= 0.5) != (truth >= 0.5)
    edge = (truth > 0.05) & (truth < 0.95)
    assert wrong.sum() <= 0.5 * edge.sum()
    assert not wrong[~edge].any()


def test_fit_moves_the_contour_onto_the_photographed_silhouette_and_keeps_the_cps(scene):
    cam, rgb, V, F, cps, _ = scene
    fg = S.foreground(rgb)
    before, _ = _offsets(cam, fg.alpha, V, F)
    ok = np.isfinite(before)
    assert ok.mean() > 0.9
    # the truth is 2 mm wider in x at 0.5 m with f = 800: about 3.5 px off at the sides, 0 at top and bottom
    assert np.nanmax(before) > 2.5 and np.nanmedian(before) > 1.0
    box = S.view_box(cam, V, pad=0.013)
    D, stats = S.refine_mask(V, F, cps, [S.make_view(cam, fg.alpha, box)], border_margin=0.0)
    assert np.all(D[cps] == 0.0)
    after, _ = _offsets(cam, fg.alpha, V + D, F)
    assert np.isfinite(after).mean() > 0.9
    assert np.nanmedian(np.abs(after)) < 0.5
    assert np.nanpercentile(np.abs(after), 90) < 1.0
    assert stats["median_offset_mm_by_pass"][-1] < stats["median_offset_mm_by_pass"][0] / 3
    # the moves go outwards, at most about the 2 mm the profiles differ by, and never fold a face
    big = np.linalg.norm(D, axis=1) > 0.0005
    assert big.sum() > 20
    N = V / np.array([0.080, 0.100, 0.080]) ** 2
    N /= np.linalg.norm(N, axis=1, keepdims=True)
    cos = np.einsum("ij,ij->i", D[big], N[big]) / np.linalg.norm(D[big], axis=1)
    assert np.median(cos) > 0.9 and cos.min() > 0.5  # along the surface's outward normal
    assert 0.0015 < np.abs(D[:, 0]).max() < 0.003
    n0 = S._face_normals(V, F)
    n1 = S._face_normals(V + D, F)
    assert np.einsum("ij,ij->i", n0, n1).min() > 0.5


def test_a_busy_backdrop_is_skipped_with_a_warning(scene):
    _, rgb, V, F, cps, alpha = scene
    rng = np.random.default_rng(1)
    busy = rgb.copy()
    clutter = rng.integers(0, 256, busy.shape, dtype=np.uint8)
    busy[alpha < 0.5] = clutter[alpha < 0.5]
    fg = S.foreground(busy)
    assert not fg.usable and "backdrop" in fg.reason
    told = []
    cam_img = look_at("front", [0.0, 0.0, -0.5], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], f=800.0, width=480, height=480)
    cam_img = type(cam_img)(**{**cam_img.__dict__, "image": "busy.png"})
    D, rep = S.fit_photographs([cam_img], V, F, cps, read_photo=lambda c: busy, warn=told.append)
    assert np.all(D == 0.0)
    assert list(rep["photos_skipped"]) == ["front"] and rep["photos_used"] == []
    assert any("photo 'front': silhouette not used: the backdrop" in m for m in told)
    assert any("no usable photograph" in m for m in told)


def test_no_photographs_leaves_the_result_identical(demo_result):
    """A case without photographs: the fit (on by default) skips every camera silently, the result is the fit-off one."""
    import dataclasses
    import warnings

    from conftest import DEMO

    from facelift.io.case import load_case
    from facelift.surgery.pipeline import SILHOUETTE_DEFAULT, run

    assert SILHOUETTE_DEFAULT and demo_result.report["silhouette"]["photos_used"]  # the demo's photographs are used
    case = load_case(DEMO)
    case = dataclasses.replace(case, cameras={n: dataclasses.replace(c, image=None) for n, c in case.cameras.items()})
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        on = run(case)
    assert not [w for w in told if "silhouette" in str(w.message)]  # nothing to say: no photograph was given
    off = run(case, silhouette=False)
    assert np.array_equal(off.mesh.V, on.mesh.V) and np.array_equal(off.mesh.F, on.mesh.F)
    assert on.report["silhouette"]["photos_skipped"] == {n: "no photograph" for n in case.cameras}
    assert on.report["silhouette"]["vertices_moved"] == 0
    assert off.report["silhouette"] == {"enabled": False}


def test_zbuffer_keeps_the_nearest_triangle():
    uv = np.array([[0.0, 0.0], [10.0, 0.0], [0.0, 10.0], [0.0, 0.0], [10.0, 0.0], [0.0, 10.0]])
    z = np.array([2.0, 2.0, 2.0, 1.0, 1.0, 1.0])
    F = np.array([[0, 1, 2], [3, 4, 5]])
    ids, depth = S.zbuffer(uv, z, F, (0, 0, 12, 12))
    assert ids[2, 2] == 1 and depth[2, 2] == pytest.approx(1.0)
    assert ids[9, 9] == -1 and np.isinf(depth[9, 9])
    ids2, _ = S.zbuffer(uv, z, F[:1], (0, 0, 12, 12), first=7)
    assert ids2[2, 2] == 7


def test_the_fit_honours_lens_distortion():
    """A photograph through a barrel lens (k1 = -0.3): the contour still meets the silhouette within a pixel."""
    cam = look_at("lens", [0.0, 0.0, -0.35], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], f=400.0, width=320, height=320,
                  dist=[-0.3, 0.0, 0.0, 0.0, 0.0])
    truth = np.array([0.082, 0.100, 0.080])
    o = (np.arange(2) + 0.5) / 2 - 0.5
    ys, xs = np.mgrid[0:cam.height, 0:cam.width].astype(float)
    alpha = np.zeros(xs.shape)
    for dy in o:
        for dx in o:
            xn = cam.normalized(np.stack([xs.ravel() + dx, ys.ravel() + dy], axis=1))  # through the lens
            d = np.c_[xn, np.ones(len(xn))] @ cam.R / truth
            C = cam.center / truth
            a, b, c = np.einsum("ij,ij->i", d, d), 2 * d @ C, C @ C - 1
            alpha += ((b * b - 4 * a * c) >= 0).reshape(alpha.shape) / 4
    fg = S.foreground(_photo(alpha))
    assert fg.usable
    V, F = _cap(np.array([0.080, 0.100, 0.080]))
    cps = np.argsort(V[:, 2])[:1]
    before, _ = _offsets(cam, fg.alpha, V, F)
    D, _ = S.refine_mask(V, F, cps, [S.make_view(cam, fg.alpha, S.view_box(cam, V, pad=0.013))], border_margin=0.0)
    after, _ = _offsets(cam, fg.alpha, V + D, F)
    assert np.nanmedian(np.abs(before)) > 0.5 and np.nanmax(before) > 2.0
    assert np.nanmedian(np.abs(after)) < 0.4 and np.nanpercentile(np.abs(after), 90) < 1.0
    # ignoring the lens would put the contour off by pixels: the fit did use it
    flat = type(cam)(**{**cam.__dict__, "dist": np.zeros(5)})
    wrong, _ = _offsets(flat, fg.alpha, V + D, F)
    assert np.nanmedian(np.abs(wrong)) > 1.0


def test_a_given_mask_replaces_keying_even_without_a_photograph(scene):
    cam, _, V, F, cps, alpha = scene
    asked = []

    def read_mask(path, w, h):
        asked.append((path, w, h))
        return alpha

    D, rep = S.fit_photographs([cam], V, F, cps, masks={"front": "front_mask.png"}, read_mask=read_mask,
                               read_photo=lambda c: pytest.fail("the photograph must not be read"),
                               border_margin=0.0)
    assert asked == [("front_mask.png", 480, 480)]
    assert rep["photos_used"][0]["source"] == "mask" and rep["photos_skipped"] == {}
    assert rep["contour_points_matched"] > 20 and 0.0015 < np.abs(D[:, 0]).max() < 0.003


def test_the_case_may_name_a_mask_per_camera(tmp_path):
    from conftest import write_mini_case
    from PIL import Image

    from facelift.errors import CaseError
    from facelift.io.case import case_inputs, load_case
    from facelift.io.images import read_mask

    def add(size):
        def mutate(doc):
            doc["cameras"]["face_left"]["mask"] = "left_mask.png"
        Image.fromarray(np.full(size, 255, np.uint8)).save(tmp_path / "case" / "left_mask.png")
        return mutate

    (tmp_path / "case").mkdir()
    case = load_case(write_mini_case(tmp_path / "case", mutate=add((1024, 1024))))
    assert ("the mask of camera 'face_left'", tmp_path / "case" / "left_mask.png") in [
        (w, p.resolve() if hasattr(p, "resolve") else p) for w, p in case_inputs(case)]
    assert read_mask(tmp_path / "case" / "left_mask.png", 1024, 1024).min() == 1.0
    with pytest.raises(CaseError, match=r"cameras\.face_left\.mask: the photo is 20x10 pixels"):
        load_case(write_mini_case(tmp_path / "case", mutate=add((10, 20))))


def test_contact_vertices_are_the_touching_sheets_only():
    """Two sheets 1 mm apart (closed lips, the pocket between them far along the surface) are held; a flat grid is not."""
    n = 6
    xs, ys = np.meshgrid(np.arange(n) * 0.002, np.arange(n) * 0.002)
    P = np.c_[xs.ravel(), ys.ravel(), np.zeros(n * n)]
    F = np.array([f for i in range(n - 1) for j in range(n - 1)
                  for f in ([i * n + j, i * n + j + 1, i * n + j + n], [i * n + j + 1, i * n + j + n + 1, i * n + j + n])])
    assert not S.contact_vertices(P, F).any()
    V2 = np.vstack([P, P + [0.0, 0.0, 0.001]])
    F2 = np.vstack([F, F[:, ::-1] + n * n])
    assert S.contact_vertices(V2, F2).all()
    V3 = np.vstack([P, P + [0.0, 0.0, 0.004]])  # 4 mm apart: not touching
    assert not S.contact_vertices(V3, F2).any()


def test_a_photograph_read_ahead_that_fails_is_skipped_as_before(tmp_path):
    """The pipeline reads the photographs beside its first stages (issue 12); one that cannot be read is
    still skipped with its reason and a warning, the others used."""
    import dataclasses
    import warnings

    from conftest import DEMO

    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case = load_case(DEMO)
    bad = sorted(case.cameras)[0]
    (tmp_path / "broken.png").write_bytes(b"not a png")
    cams = {n: dataclasses.replace(c, image=str(tmp_path / "broken.png")) if n == bad else c
            for n, c in case.cameras.items()}
    with warnings.catch_warnings(record=True) as told:
        warnings.simplefilter("always")
        res = run(dataclasses.replace(case, cameras=cams))
    sil = res.report["silhouette"]
    assert sil["photos_skipped"][bad].startswith("not readable") and "broken.png" in sil["photos_skipped"][bad]
    assert sorted(u["camera"] for u in sil["photos_used"]) == sorted(n for n in case.cameras if n != bad)
    assert any(f"photo '{bad}': silhouette not used: not readable" in str(w.message) for w in told)
    assert res.ok


def test_the_fits_cg_is_scipys_bit_for_bit():
    """``_jacobi_cg`` repeats scipy's Jacobi-preconditioned ``cg`` step for step (issue 12: no operator wrappers)."""
    import scipy.sparse as sp
    import trimesh
    from scipy.sparse.linalg import cg

    from facelift.geometry.topology import uniform_laplacian

    rng = np.random.default_rng(2)
    s = trimesh.creation.icosphere(subdivisions=3)
    L = uniform_laplacian(np.asarray(s.faces), len(s.vertices))
    n = L.shape[0]
    M = (50.0 * (L.T @ L) + 0.05 * sp.identity(n) + sp.diags(rng.random(n))).tocsr()
    dinv = 1.0 / M.diagonal()
    for b in (rng.normal(size=n), rng.normal(size=n) * (rng.random(n) < 0.3), np.zeros(n)):
        want, info_w = cg(M, b, rtol=1e-7, maxiter=5000, M=sp.diags(dinv))
        got, info_g = S._jacobi_cg(M, b.copy(), dinv, rtol=1e-7, maxiter=5000)
        assert info_w == info_g == 0
        np.testing.assert_array_equal(got, want)
    # not converged within maxiter: the same partial answer and the same info
    want, info_w = cg(M, b := rng.normal(size=n), rtol=1e-12, maxiter=7, M=sp.diags(dinv))
    got, info_g = S._jacobi_cg(M, b.copy(), dinv, rtol=1e-12, maxiter=7)
    assert info_w == info_g == 7
    np.testing.assert_array_equal(got, want)


def test_outside_hull_is_the_share_of_the_person_the_hull_does_not_cover():
    """A person of 40 x 40 px; the hull's z-buffer covers image columns 10..59 of it (30..69): 10/40 outside; with the
    person eroded by 2 px (36 x 36, columns 32..67) 8/36; sampled every 3rd pixel, the samples' share."""
    from types import SimpleNamespace

    alpha = np.zeros((100, 100), np.float32)
    alpha[30:70, 30:70] = 1.0
    ids = np.full((80, 80), -1, np.int64)  # box (10, 10, 80, 80): image columns 10..89
    ids[:, :50] = 0  # image columns 10..59 covered
    view = S.View(SimpleNamespace(), alpha, (10, 10, 80, 80), (ids, np.zeros((80, 80))))
    assert S.outside_hull(view, np.zeros((0, 3)), margin_px=0, stride=1) == pytest.approx(10 / 40)
    assert S.outside_hull(view, np.zeros((0, 3)), margin_px=2, stride=1) == pytest.approx(8 / 36)
    assert abs(S.outside_hull(view, np.zeros((0, 3))) - 8 / 36) < 0.05
    full = S.View(SimpleNamespace(), alpha, (10, 10, 80, 80), (np.zeros((80, 80), np.int64), np.zeros((80, 80))))
    assert S.outside_hull(full, np.zeros((0, 3))) == 0.0


def test_outside_hull_on_a_body_layer_with_the_cut_faces_drawn_over_it():
    """As the pipeline calls it: the body a ray-cast Layer covering image columns 10..49 of a 40 x 40 px person
    (30..69), the head region's faces (``extra_F``, projected by the camera) covering columns 50..59: 10/40 outside."""
    from types import SimpleNamespace

    alpha = np.zeros((100, 100), np.float32)
    alpha[30:70, 30:70] = 1.0
    box = (10, 10, 80, 80)

    def quad(x0, x1):  # two triangles over image columns x0..x1, rows 0..99 (pixel centres), depth 1
        return np.array([[x0 - 0.5, -0.5], [x1 + 0.5, -0.5], [x1 + 0.5, 99.5], [x0 - 0.5, 99.5]])

    body = S.zbuffer_layer(quad(10, 49), np.ones(4), np.array([[0, 1, 2], [0, 2, 3]]), box)
    cam = SimpleNamespace(project=lambda X: np.asarray(X)[:, :2], depth=lambda X: np.asarray(X)[:, 2])
    head_V = np.column_stack([quad(50, 59), np.ones(4)])
    view = S.View(cam, alpha, box, body)
    got = S.outside_hull(view, head_V, np.array([[0, 1, 2], [0, 2, 3]]), margin_px=0, stride=1)
    assert got == pytest.approx(10 / 40)
    assert S.outside_hull(view, head_V, None, margin_px=0, stride=1) == pytest.approx(20 / 40)


def test_a_one_view_cp_left_free_gets_its_true_depth_back_from_the_other_photograph(scene):
    # issue 11, pipeline._reread_depths: a CP on the cap's side, clicked only by a camera looking along -x,
    # placed 2 mm too deep on its ray (on the cap, x = 0.080; the person's side is at x = 0.082). Held, the
    # front photograph's silhouette fit leaves it there; free, its vertex follows the contour out to the
    # silhouette, and its depth read back along the click's ray is the person's
    from facelift.surgery.triangulate import depth_from_surface

    cam, rgb, V, F, cps, _ = scene
    fg = S.foreground(rgb)
    view = S.make_view(cam, fg.alpha, S.view_box(cam, V, pad=0.013))
    # a CP on the front camera's contour at the cap's +x side (a camera 0.5 m off a radius-8 cm side sees it
    # at z = -r^2 / d = -13 mm)
    side = int(np.argmin(np.linalg.norm(V - [0.0789, 0.0, -0.0128], axis=1)))
    cps = np.append(cps, side)
    assert V[side, 0] > 0.078 and abs(V[side, 1]) < 0.004
    O = np.array([[0.5, V[side, 1], V[side, 2]]])  # the side camera's centre, its ray through the CP along -x
    Dir = np.array([[-1.0, 0.0, 0.0]])
    true_depth = 0.5 - 0.082 * np.sqrt(1 - (V[side, 1] / 0.100) ** 2 - (V[side, 2] / 0.080) ** 2)
    held, _ = S.refine_mask(V, F, cps, [view], border_margin=0.0)
    free, _ = S.refine_mask(V, F, cps[cps != side], [view], border_margin=0.0)
    lam_held = depth_from_surface(O, Dir, (V + held)[[side]])[0]
    lam_free = depth_from_surface(O, Dir, (V + free)[[side]])[0]
    assert abs(lam_held - true_depth) > 0.0015  # held: the CP's placement, about 2 mm too deep
    assert abs(lam_free - true_depth) < 0.0005
    # the hull's entry bounds it: a surface point in front of the hull goes back to the entry
    assert depth_from_surface(O, Dir, (V + free)[[side]], np.array([lam_free + 0.001]))[0] == lam_free + 0.001
    assert depth_from_surface(O, Dir, (V + free)[[side]], np.array([np.nan]))[0] == lam_free
