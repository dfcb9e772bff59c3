"""Texturing (issue 14): raster, view selection, colour adjustment, atlas, bake, OBJ output, end to end.

Known answers on small scenes: an icosphere photographed (with a known
texture, :func:`facelift.capture.skin.textured_photo`) by cameras around it,
each with its own exposure, so that the texture's photo-consistency on a
held-out view, the recovered gains and the seams can be checked.
"""

from __future__ import annotations

import itertools

import numpy as np
import pytest
import trimesh

from facelift.capture.skin import textured_photo
from facelift.errors import InputError
from facelift.geometry.cameras import look_at
from facelift.io.textured import write_textured_obj
from facelift.texture import atlas as atlas_mod
from facelift.texture import colour, evaluate, labels, pipeline, views
from facelift.texture.raster import raster_camera, raster_uv


def _sphere(sub=4, r=0.1):
    s = trimesh.creation.icosphere(subdivisions=sub, radius=r)
    V, F = np.asarray(s.vertices, float), np.asarray(s.faces, np.int64)
    return V, F


def _ring(n=6, dist=0.6, size=256, elev=0.3, name="c"):
    cams = []
    for i in range(n):
        a = 2 * np.pi * i / n + 0.1
        eye = dist * np.array([np.cos(a), np.sin(a), elev if i % 2 else -elev])
        cams.append(look_at(f"{name}{i}", eye, np.zeros(3), np.array([0, 0, 1.0]), f=size * 1.6, width=size,
                            height=size))
    return cams


def _scene_texture(S=256, seed=0, sigma=6.0):
    """A smooth colourful texture with some detail, (S, S, 3) float."""
    from scipy.ndimage import gaussian_filter

    rng = np.random.default_rng(seed)
    t = np.stack([gaussian_filter(rng.standard_normal((S, S)), sigma, mode="wrap") for _ in range(3)], axis=2)
    t = 0.5 + 0.25 * t / t.std()
    return np.clip(t, 0.05, 0.95)


def _sphere_uv(V, F):
    """Corner UVs: a planar projection (x, y) -> (u, v), continuous over the whole sphere (two-sided)."""
    P = V[F]
    return np.stack([0.5 + 2.0 * P[..., 0], 0.5 + 2.0 * P[..., 1]], axis=-1)


@pytest.fixture(scope="module")
def scene():
    V, F = _sphere()
    tex = _scene_texture()
    uv = _sphere_uv(V, F)
    cams = _ring(6)
    gains = [np.array(g) for g in ([1.0, 1.0, 1.0], [1.2, 1.1, 1.0], [0.85, 0.9, 0.95], [1.1, 0.95, 1.05],
                                   [0.9, 1.0, 1.1], [1.05, 1.05, 0.9])]
    light = np.array([0.0, 0.0, 1.0])
    photos = [textured_photo(V, F, uv, tex, np.zeros((len(V), 3)), c, light=light, ambient=1.0, gain=g)[0]
              for c, g in zip(cams, gains)]
    hold = look_at("held", np.array([0.35, 0.45, 0.1]), np.zeros(3), np.array([0, 0, 1.0]), f=400, width=256,
                   height=256)
    hphoto = textured_photo(V, F, uv, tex, np.zeros((len(V), 3)), hold, light=light, ambient=1.0)[0]
    return dict(V=V, F=F, cams=cams, photos=photos, gains=np.array(gains), hold=hold, hphoto=hphoto)


# ------------------------------------------------------------------ raster


def test_raster_points_reproject_to_their_pixel_centres():
    V, F = _sphere(3)
    cam = _ring(1, size=200)[0]
    r = raster_camera(V, F, cam)
    rows, cols, X = r.points(V, F)
    assert len(rows) > 1000
    assert np.abs(cam.project(X) - np.c_[cols, rows]).max() < 0.02
    assert np.abs(cam.depth(X) - r.depth[rows, cols]).max() < 1e-5
    assert np.allclose(r.bary.sum(axis=2)[r.face >= 0], 1.0, atol=1e-5)
    assert np.isinf(r.depth[r.face < 0]).all()


def test_raster_uv_covers_each_triangle_once():
    uv = np.array([[[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]], [[1.0, 0.0], [1.0, 1.0], [0.0, 1.0]]])
    r = raster_uv(uv, 64)
    assert (r.face >= 0).all()  # the two triangles tile the square
    # row 0 is v = 1: the top-left texel is in triangle 0 (u + v < 1 there? u = 0.008, v = 0.992: yes, barely)
    assert r.face[-1, 0] == 0 and r.face[0, -1] == 1


# ------------------------------------------------------------------ labels


def test_face_adjacency_of_a_tetrahedron_is_every_pair():
    F = np.array([[0, 1, 2], [0, 3, 1], [1, 3, 2], [2, 3, 0]])
    P = labels.face_adjacency(F)
    assert sorted(map(tuple, np.sort(P, axis=1))) == list(itertools.combinations(range(4), 2))


def test_alpha_expansion_matches_brute_force_on_a_small_strip():
    rng = np.random.default_rng(3)
    m, L = 7, 3
    D = rng.uniform(0, 1, (m, L))
    D[2, 1] = 1.0  # face 2 cannot take view 1
    pairs = np.array([[i, i + 1] for i in range(m - 1)])
    lam = 0.3
    lab, info = labels.alpha_expansion(D, pairs, lam, max_sweeps=5)
    best = min(labels.energy(D, np.array(c), pairs, lam) for c in itertools.product(range(L), repeat=m)
               if D[2, c[2]] < 1.0)
    e = labels.energy(D, lab, pairs, lam)
    assert e <= 2 * best + 1e-9 and e == pytest.approx(best, abs=1e-2)  # chains: expansion is exact here
    assert lab[2] != 1
    assert all(a >= b - 1e-9 for a, b in zip(info["energy"], info["energy"][1:]))  # never increases


def test_smoothness_removes_isolated_labels_and_zero_smoothness_is_best_view():
    m = 50
    D = np.zeros((m, 2))
    D[:, 1] = 0.2
    D[[10, 30], 0], D[[10, 30], 1] = 0.1, 0.0  # two faces slightly prefer view 1
    pairs = np.array([[i, i + 1] for i in range(m - 1)])
    assert (labels.best_view_labels(D)[[10, 30]] == 1).all()
    lab, _ = labels.alpha_expansion(D, pairs, 0.5)
    assert (lab == 0).all()
    D[5] = 1.0  # seen by nobody
    lab, _ = labels.alpha_expansion(D, pairs, 0.5)
    assert lab[5] == -1


# ------------------------------------------------------------------ views and colour


def test_view_quality_is_zero_for_the_far_side(scene):
    V, F, cams = scene["V"], scene["F"], scene["cams"]
    q, _ = views.view_quality(V, F, cams)
    C = V[F].mean(axis=1)
    for j, cam in enumerate(cams):
        toward = (C / np.linalg.norm(C, axis=1, keepdims=True)) @ (cam.center / np.linalg.norm(cam.center))
        assert (q[toward < -0.02, j] == 0).all()
        assert (q[toward > 0.5, j] > 0).mean() > 0.97  # facing the camera: seen (silhouette margin aside)
    D = views.data_cost(q)
    seen = q.max(axis=1) > 0
    assert (D.min(axis=1)[seen] == 0).all() and (D[~seen] == 1).all()


def test_global_gains_recover_the_cameras_exposure_ratios(scene):
    V, F, cams, photos = scene["V"], scene["F"], scene["cams"], scene["photos"]
    q, _ = views.view_quality(V, F, cams)
    g, info = colour.global_gains(V, F, q, cams, [colour.blurred(p) for p in photos])
    assert info["pairs"] >= 6
    prod = g * scene["gains"]  # each camera's gain times its exposure: one common factor
    assert np.abs(prod / prod.mean(axis=0) - 1).max() < 0.03


def test_seam_levelling_cancels_a_step_between_two_views():
    V = np.array([[x, y, 0.0] for y in range(3) for x in range(4)], float)
    F = np.array([[0, 1, 5], [0, 5, 4], [1, 2, 6], [1, 6, 5], [2, 3, 7], [2, 7, 6],
                  [4, 5, 9], [4, 9, 8], [5, 6, 10], [5, 10, 9], [6, 7, 11], [6, 11, 10]])
    lab = np.where(V[F].mean(axis=1)[:, 0] < 1.5, 0, 1)
    cams = [look_at(f"c{i}", np.array([1.5, 1.0, 5.0]), np.array([1.5, 1.0, 0]), np.array([0, 1.0, 0]),
                    f=100, width=64, height=64) for i in range(2)]
    imgs = [np.full((64, 64, 3), 0.4, np.float32), np.full((64, 64, 3), 0.5, np.float32)]
    corr, info = colour.seam_levelling(V, F, lab, cams, imgs, np.ones((2, 3)), smooth=0.1)
    node, nv, nl = colour.corner_nodes(F, lab)
    seam = [v for v in range(len(V)) if len(set(nl[nv == v])) == 2]
    assert info["seam_vertices"] == len(seam) >= 3
    left = 0.4 + corr[lab == 0].reshape(-1, 3)[(F[lab == 0].ravel() == 5)]
    right = 0.5 + corr[lab == 1].reshape(-1, 3)[(F[lab == 1].ravel() == 5)]
    assert np.abs(left.mean(0) - right.mean(0)).max() < 0.01  # the step is gone at the seam


# ------------------------------------------------------------------ atlas


def test_face_template_uv_follows_the_template_faces():
    Ft = np.array([[0, 1, 2], [0, 2, 3]])
    tuv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)
    F = np.array([[7, 5, 6], [4, 5, 6], [5, 7, 8]])  # result vertices 5..8 are template 0..3 (rotated corners)
    tv = np.array([-1, -1, -1, -1, -1, 0, 1, 2, 3])
    out = atlas_mod.face_template_uv(F, tv, Ft, tuv)
    assert np.allclose(out[0], tuv[0][[2, 0, 1]])
    assert np.isnan(out[1]).all()  # a body vertex
    assert np.allclose(out[2], tuv[1])  # template face 1 (0, 2, 3), corners in the same order
    with pytest.raises(InputError, match="template_vertex"):
        atlas_mod.face_template_uv(F, tv[:5], Ft, tuv)


def test_shelf_pack_never_overlaps():
    rng = np.random.default_rng(0)
    sizes = rng.integers(1, 40, (60, 2))
    pos, h = atlas_mod.shelf_pack(sizes, 128)
    canvas = np.zeros((h, 128), int)
    for (x, y), (w, hh) in zip(pos, sizes):
        assert x + w <= 128
        canvas[y:y + hh, x:x + w] += 1
    assert canvas.max() == 1


def test_atlas_charts_are_disjoint_and_inside(scene):
    V, F, cams = scene["V"], scene["F"], scene["cams"]
    q, _ = views.view_quality(V, F, cams)
    pairs = labels.face_adjacency(F)
    lab, _ = labels.alpha_expansion(views.data_cost(q), pairs, 0.5)
    at = atlas_mod.build_atlas(V, F, lab, cams, pairs, size=512)
    assert (at.uv >= 0).all() and (at.uv <= 1).all()
    # texels covered == UV area (charts do not overlap)
    e1, e2 = at.uv[:, 1] - at.uv[:, 0], at.uv[:, 2] - at.uv[:, 0]
    a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() * 512 ** 2
    covered = (raster_uv(at.uv, 512).face >= 0).sum()
    assert covered == pytest.approx(a, rel=0.03)


# ------------------------------------------------------------------ end to end


def test_texture_beats_vertex_colours_on_a_held_out_view(scene):
    V, F, cams, photos = scene["V"], scene["F"], scene["cams"], scene["photos"]
    t = pipeline.texture_mesh(V, F, cams, photos, size=1024)
    S = t.report["atlas_size"]  # the smallest power of two holding the charts at the photographs' resolution
    assert t.image.shape == (S, S, 3) and t.image.dtype == np.uint8 and 256 <= S <= 1024
    assert t.report["texels_per_pixel"] == 1.0
    assert 0 < t.report["unseen_faces"] < 0.03 * len(F)  # the poles: no camera looks from above or below
    h = pipeline.holdout(V, F, t, cams, photos, scene["hold"], scene["hphoto"], face_region=np.ones(len(F), bool))
    assert h["holdout_psnr_db"] > 30.0  # exact geometry: the photographs are reproduced
    assert h["holdout_psnr_db"] > h["baseline_psnr_db"] + 1.0
    assert h["holdout_ssim"] > h["baseline_ssim"]
    t0 = pipeline.texture_mesh(V, F, cams, photos, size=1024, smoothness=0.0, quality=t.quality)
    assert t.report["seam_edges"] < t0.report["seam_edges"]  # the smoothness term removes seams
    with pytest.raises(InputError, match="held-out"):
        pipeline.holdout(V, F, t, cams, photos, cams[0], photos[0], face_region=np.ones(len(F), bool))


def test_texture_refuses_mismatched_photographs(scene):
    V, F, cams, photos = scene["V"], scene["F"], scene["cams"], scene["photos"]
    with pytest.raises(InputError, match="c0"):
        pipeline.texture_mesh(V, F, cams, [p[:100] for p in photos])
    with pytest.raises(InputError, match="no photograph"):
        pipeline.texture_mesh(V, F, [], [])


def test_textured_obj_round_trips_through_trimesh(tmp_path, scene):
    V, F = scene["V"], scene["F"]
    uv = _sphere_uv(V, F).clip(0, 1)
    img = (np.random.default_rng(0).uniform(0, 255, (32, 32, 3))).astype(np.uint8)
    files = write_textured_obj(tmp_path / "t.obj", V, F, uv, img)
    assert [f.name for f in files] == ["t.obj", "t.mtl", "t.png"]
    text = (tmp_path / "t.obj").read_text()
    assert text.count("\nv ") == len(V)  # vertices kept in order, not split
    m = trimesh.load(tmp_path / "t.obj", process=False)
    assert len(m.faces) == len(F)
    tuv = np.asarray(m.visual.uv)[np.asarray(m.faces)]
    assert np.abs(tuv - uv).max() < 1e-5
    assert np.asarray(m.visual.material.image).shape[:2] == (32, 32)


def test_xatlas_charts_are_an_option(scene):
    V, F, cams, photos = scene["V"], scene["F"], scene["cams"], scene["photos"]
    V2, F2 = _sphere(2)
    q, _ = views.view_quality(V2, F2, cams)
    pairs = labels.face_adjacency(F2)
    lab = labels.best_view_labels(views.data_cost(q))
    at = atlas_mod.build_atlas(V2, F2, lab, cams, pairs, size=512, charts="xatlas")
    assert at.n_charts == 1 and (at.uv >= 0).all() and (at.uv <= 1).all()
    e1, e2 = at.uv[:, 1] - at.uv[:, 0], at.uv[:, 2] - at.uv[:, 0]
    a = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]).sum() * at.size ** 2
    assert (raster_uv(at.uv, at.size).face >= 0).sum() == pytest.approx(a, rel=0.1)  # no overlaps
    with pytest.raises(InputError, match="charts"):
        atlas_mod.build_atlas(V2, F2, lab, cams, pairs, charts="cube")


def test_per_vertex_uv_splits_only_at_uv_seams():
    F = np.array([[0, 1, 2], [0, 2, 3]])
    uv = np.array([[[0, 0], [1, 0], [1, 1]], [[0, 0], [1, 1], [0, 1]]], float)  # continuous: no split
    vtx, F2, uv2 = atlas_mod.per_vertex_uv(F, uv)
    assert len(vtx) == 4 and np.allclose(uv2[F2], uv) and (vtx[F2] == F).all()
    uv[1, 0] = [0.5, 0.5]  # vertex 0 gets a second UV in face 1
    vtx, F2, uv2 = atlas_mod.per_vertex_uv(F, uv)
    assert len(vtx) == 5 and np.allclose(uv2[F2], uv) and (vtx[F2] == F).all()


# ------------------------------------------------------------------ lens distortion (issue 16)

_DIST = np.array([-0.28, 0.09, 0.002, -0.0015, 0.0])  # strong barrel: ~12 px at the corners of 256 px


def _distorted_photo(pinhole_photo_of, cam):
    """The photograph a distorted ``cam`` takes: the ideal pinhole image rendered with a margin, then warped by
    the inverse map (each distorted pixel's undistorted position, ``cv2.undistortPoints``) with ``cv2.remap``.

    ``pinhole_photo_of(camera)`` renders an undistorted photograph through ``camera``; this helper is
    independent of :mod:`facelift.texture.raster`'s canvas.
    """
    import cv2

    from facelift.geometry.cameras import Camera

    pad = 48
    K = np.array(cam.K)
    K[0, 2] += pad
    K[1, 2] += pad
    big = Camera("big", K, cam.R, cam.t, cam.width + 2 * pad, cam.height + 2 * pad)
    img = pinhole_photo_of(big)
    cc, rr = np.meshgrid(np.arange(cam.width, dtype=np.float64), np.arange(cam.height, dtype=np.float64))
    und = cv2.undistortPoints(np.c_[cc.ravel(), rr.ravel()].reshape(-1, 1, 2), np.array(cam.K), np.array(cam.dist),
                              P=K).reshape(cam.height, cam.width, 2).astype(np.float32)
    return cv2.remap(img, und[..., 0], und[..., 1], cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)


@pytest.fixture(scope="module")
def distorted(scene):
    """The sphere photographed off the image centre (where a lens distorts most) by pinhole cameras and by
    the same cameras with :data:`_DIST`; a sharper texture than ``scene``'s, so misregistration shows."""
    from facelift.geometry.cameras import Camera
    from facelift.texture.raster import pinhole_canvas

    V, F = scene["V"], scene["F"]
    tex = _scene_texture(seed=1, sigma=2.0)
    uv = _sphere_uv(V, F)
    light = np.array([0.0, 0.0, 1.0])
    pin = []
    for i in range(6):
        a = 2 * np.pi * i / 6 + 0.1
        eye = 0.6 * np.array([np.cos(a), np.sin(a), 0.3 if i % 2 else -0.3])
        side = np.cross([0, 0, 1.0], -eye)
        side /= np.linalg.norm(side)
        pin.append(look_at(f"c{i}", eye, 0.11 * side + np.array([0, 0, 0.08]), np.array([0, 0, 1.0]), f=410,
                           width=256, height=256))
    cams = [Camera(c.name, c.K, c.R, c.t, c.width, c.height, dist=_DIST) for c in pin]

    def shot(cam, g):
        return textured_photo(V, F, uv, tex, np.zeros((len(V), 3)), cam, light=light, ambient=1.0, gain=g)[0]

    pin_photos = [shot(c, g) for c, g in zip(pin, scene["gains"])]
    photos = [_distorted_photo(lambda b, g=g: shot(b, g), c) for c, g in zip(cams, scene["gains"])]
    hphoto = shot(scene["hold"], np.ones(3))
    assert pinhole_canvas(cams[0])[0].width > cams[0].width
    return dict(cams=cams, photos=photos, pin=pin, pin_photos=pin_photos, hphoto=hphoto, tex=tex, uv=uv,
                light=light)


def test_distorted_photographs_texture_as_the_undistorted_ones(scene, distorted):
    from facelift.geometry.cameras import Camera

    V, F, hold, hphoto = scene["V"], scene["F"], scene["hold"], distorted["hphoto"]
    region = np.ones(len(F), bool)
    ref = pipeline.texture_mesh(V, F, distorted["pin"], distorted["pin_photos"], size=1024)
    h_ref = pipeline.holdout(V, F, ref, distorted["pin"], distorted["pin_photos"], hold, hphoto, face_region=region)
    t = pipeline.texture_mesh(V, F, distorted["cams"], distorted["photos"], size=1024)
    h = pipeline.holdout(V, F, t, distorted["cams"], distorted["photos"], hold, hphoto, face_region=region)
    assert h["holdout_psnr_db"] > 28.0 and abs(h["holdout_psnr_db"] - h_ref["holdout_psnr_db"]) < 1.0
    assert abs(t.report["unseen_faces"] - ref.report["unseen_faces"]) <= 0.01 * len(F)
    # the same photographs with the distortion ignored (pinhole cameras) texture visibly worse
    flat = [Camera(c.name, c.K, c.R, c.t, c.width, c.height) for c in distorted["cams"]]
    t0 = pipeline.texture_mesh(V, F, flat, distorted["photos"], size=1024)
    h0 = pipeline.holdout(V, F, t0, flat, distorted["photos"], hold, hphoto, face_region=region)
    assert h0["holdout_psnr_db"] < h["holdout_psnr_db"] - 3.0, (h0, h, h_ref)


def test_renders_and_synthetic_photographs_follow_the_lens(scene, distorted):
    """A distorted held-out camera: the textured render and ``textured_photo`` go through its lens."""
    from facelift.geometry.cameras import Camera

    V, F = scene["V"], scene["F"]
    hold = scene["hold"]
    dcam = Camera("held_d", hold.K, hold.R, hold.t, hold.width, hold.height, dist=_DIST)
    args = (V, F, distorted["uv"], distorted["tex"], np.zeros((len(V), 3)))
    truth = _distorted_photo(lambda b: textured_photo(*args, b, light=distorted["light"], ambient=1.0)[0], dcam)
    mine, depth = textured_photo(*args, dcam, light=distorted["light"], ambient=1.0)
    fg = np.isfinite(depth)
    assert fg.sum() > 5000
    inner = binary_erosion_(fg, 2)
    assert np.abs(mine[inner].astype(float) - truth[inner]).mean() < 2.0
    t = pipeline.texture_mesh(V, F, distorted["cams"], distorted["photos"], size=1024)
    rgb, fid = evaluate.render_textured(V, F, t.uv, t.image, dcam)
    assert ((fid >= 0) == fg)[inner].all()
    s = evaluate.photo_scores(rgb, truth, evaluate.face_mask(fid, np.ones(len(F), bool)))
    assert s["psnr_db"] > 30.0


def binary_erosion_(m, k):
    from scipy.ndimage import binary_erosion

    return binary_erosion(m, iterations=k)


def test_sub_texel_faces_get_texels_and_render_no_black(scene, monkeypatch):
    """Faces too small for a texel centre (a coarse atlas) claim texels: no black at any face's UVs."""
    from facelift.texture import bake as bake_mod

    covered = np.zeros((8, 8), bool)
    covered[0, 0] = True
    uv = np.array([[[0.01, 0.99], [0.02, 0.99], [0.01, 0.98]],  # inside texel (0, 0): already covered
                   [[0.51, 0.49], [0.52, 0.49], [0.51, 0.48]],  # texel (4, 4)
                   [[0.9, 0.1], [0.99, 0.1], [0.9, 0.2]]])  # has its own texel
    rr, cc, ff, bb = bake_mod.small_face_texels(uv, 8, covered, np.array([False, False, True]))
    assert list(zip(rr, cc, ff)) == [(4, 4, 1)] and np.allclose(bb.sum(1), 1)
    V, F, cams, photos = scene["V"], scene["F"], scene["cams"], scene["photos"]

    def black_faces(t):
        S = t.image.shape[0]
        c = t.uv.reshape(-1, 2)
        col = colour.sample_image(t.image.astype(np.float32), np.c_[c[:, 0] * S - 0.5, (1 - c[:, 1]) * S - 0.5])
        return int((col.reshape(-1, 3, 3).max(axis=2) < 8).any(axis=1).sum())

    t = pipeline.texture_mesh(V, F, cams, photos, size=64)
    assert t.image.shape[0] == 64 and black_faces(t) == 0
    monkeypatch.setattr(bake_mod, "small_face_texels", lambda *a: (np.zeros(0, int),) * 3 + (np.zeros((0, 3)),))
    assert black_faces(pipeline.texture_mesh(V, F, cams, photos, size=64, quality=t.quality)) > 0  # without: some


def test_region_scores_put_the_error_where_it_is():
    fid = np.full((80, 120), -1)
    fid[10:70, 10:50], fid[10:70, 50:80], fid[10:70, 80:110] = 0, 1, 2  # views 0, 0, 1: a seam between 1 and 2
    photo = np.full((80, 120, 3), 120, np.uint8)
    rendered = photo.copy()
    rendered[30:50, 25:35] = 150  # error inside face 0, far from the border and the seam
    r = evaluate.region_scores(rendered, photo, fid, np.ones(3, bool), np.array([0, 0, 1]),
                               np.array([[0, 1], [1, 2]]), erode=0, band=5)
    assert r["interior"]["error_share"] > 0.9 and r["seam"]["error_share"] < 0.05  # (the gain fit spreads a little)
    assert r["band"]["psnr_db"] > r["all"]["psnr_db"] + 10 and r["interior"]["psnr_db"] < r["all"]["psnr_db"]
    assert sum(r[k]["pixels"] for k in ("band", "seam", "interior")) == r["all"]["pixels"] == 60 * 100


def test_seam_feathering_fades_over_its_rings():
    from facelift.texture.bake import seam_feather_weights

    lab = np.array([0, 0, 0, 1, 1, 1])
    pairs = np.array([[i, i + 1] for i in range(5)])
    q = np.ones((6, 2))
    q[5, 0] = 0.0  # view 0 does not see face 5
    w = seam_feather_weights(lab, pairs, q, 2)
    assert np.allclose(w[:, 0], [1, 1, 1, 1, 0.25, 0]) and np.allclose(w[:, 1], [0, 0.25, 1, 1, 1, 1])
    assert seam_feather_weights(lab, pairs, q, 0) is None
    w3 = seam_feather_weights(lab, pairs, np.ones((6, 2)), 3)
    assert np.allclose(w3[:, 1], [1 / 9, 4 / 9, 1, 1, 1, 1])


def test_atlas_raster_matches_the_gl_rasterizer_texel_for_texel():
    """raster_uv (CPU, numba) against the GL path it replaced: same coverage, same surface point per texel."""
    from facelift.texture import raster

    n = 40
    g = np.stack(np.meshgrid(np.linspace(0.02, 0.97, n), np.linspace(0.03, 0.96, n)), -1).reshape(-1, 2)
    g = g + np.random.default_rng(0).uniform(-0.004, 0.004, g.shape)  # irregular, not axis-aligned edges
    i = np.arange(n * n).reshape(n, n)
    a, b, c, d = i[:-1, :-1].ravel(), i[1:, :-1].ravel(), i[:-1, 1:].ravel(), i[1:, 1:].ravel()
    uvc = g[np.concatenate([np.stack([a, b, c], 1), np.stack([b, d, c], 1)])]
    uvc = np.concatenate([uvc, uvc[:1, [0, 0, 1]]])  # a degenerate triangle covers nothing
    S = 300
    cpu = raster.raster_uv(uvc, S)
    flat = uvc.reshape(-1, 2)
    gl = raster.rasterize(raster.uv_clip(flat), np.arange(len(flat)).reshape(-1, 3), S, S, depth_test=False)
    hit = (cpu.face >= 0) & (gl.face >= 0)
    assert ((cpu.face >= 0) != (gl.face >= 0)).sum() <= 3  # texel centres within GL's float32 of the border
    assert 0.8 < hit.mean() < 0.95 and not (cpu.face == len(uvc) - 1).any()
    same = cpu.face == gl.face
    assert same[hit].mean() > 0.98  # texel centres on shared edges may go to either triangle
    assert np.abs(cpu.bary[same & hit] - gl.bary[same & hit]).max() < 1e-3
    P_cpu = np.einsum("kj,kjd->kd", cpu.bary[hit], uvc[cpu.face[hit]])
    P_gl = np.einsum("kj,kjd->kd", gl.bary[hit], uvc[gl.face[hit]])
    assert np.abs(P_cpu - P_gl).max() < 1e-5  # the same atlas point either way
    assert np.all(cpu.depth[cpu.face >= 0] == 0) and np.all(np.isinf(cpu.depth[cpu.face < 0]))


def test_atlas_texels_equal_the_dense_raster_and_the_gutter_equals_dilate():
    """raster_uv_texels: raster_uv's covered texels, faces and barycentrics, bit for bit; the compact gutter
    (gutter_rings + slots) gives dilate's colours exactly, including at the atlas border."""
    from facelift.texture import bake as bake_mod
    from facelift.texture import raster

    rng = np.random.default_rng(3)
    c = rng.uniform(0.0, 1.0, (150, 1, 2))
    uvc = np.clip(c + rng.uniform(-0.1, 0.1, (150, 3, 2)), 0.0, 1.0)  # overlapping: the later triangle wins
    S = 97
    dense = raster.raster_uv(uvc, S)
    fmap, tex, bary = raster.raster_uv_texels(uvc, S)
    assert np.array_equal(fmap, dense.face) and np.array_equal(tex, np.flatnonzero(dense.face.ravel() >= 0))
    assert bary.dtype == np.float32 and np.array_equal(bary, dense.bary.reshape(-1, 3)[tex])
    assert 0.2 < len(tex) / S**2 < 0.9
    img = np.zeros((S, S, 3), np.float32)
    img.reshape(-1, 3)[tex] = rng.uniform(0, 1, (len(tex), 3))
    mask = dense.face >= 0
    ref = bake_mod.dilate(img, mask, 3)
    rings = bake_mod.gutter_rings(mask, 3)
    assert len(rings) == 3 and not mask[np.unravel_index(np.concatenate(rings), mask.shape)].any()
    col = np.zeros((len(tex) + sum(map(len, rings)) + 1, 3), np.float32)
    col[:len(tex)] = img.reshape(-1, 3)[tex]
    slot = np.full(S * S, -1, np.int32)
    slot[tex] = np.arange(len(tex))
    base = len(tex)
    for ring in rings:
        col[base:base + len(ring)] = bake_mod._gutter_colours(col, slot, ring, S)
        slot[ring] = np.arange(base, base + len(ring))
        base += len(ring)
    got = np.zeros_like(img).reshape(-1, 3)
    got[slot >= 0] = col[slot[slot >= 0]]
    assert np.array_equal(got.reshape(img.shape), ref) and (ref.reshape(-1, 3)[slot < 0] == 0).all()


def test_unique_uv_equals_the_row_wise_unique():
    """The packed-key unique of textured.obj's vt lines: np.unique(np.round(uv, 6), axis=0)'s rows and inverse."""
    from facelift.io.textured import unique_uv

    rng = np.random.default_rng(1)
    uv = np.round(rng.uniform(-0.05, 1.05, (3000, 2)), 4)
    uv = np.concatenate([uv, uv[::3] + 4e-7, uv[::5]])  # ties after rounding, and exact repeats
    for x in (uv, np.c_[uv[:, 0] * 1e4, uv[:, 1]], np.r_[uv, [[np.nan, 0.5]]]):  # packed; out of range; NaN: row-wise
        vt, inv = unique_uv(x)
        ref, rinv = np.unique(np.round(x, 6), axis=0, return_inverse=True)
        assert np.array_equal(vt, ref, equal_nan=True) and np.array_equal(inv, rinv.ravel())
        assert np.array_equal(vt[inv], np.round(x, 6), equal_nan=True) or np.isnan(x).any()


def test_float_photographs_give_the_same_texture_and_obj_lines_equal_savetxt(scene):
    """``as_float`` photographs (converted once by the caller) texture exactly as the uint8 ones; the OBJ
    writer's one-format lines are savetxt's text."""
    import io

    from facelift.io.textured import _rows
    from facelift.texture.bake import as_float

    V, F, cams, photos = scene["V"], scene["F"], scene["cams"], scene["photos"]
    a = pipeline.texture_mesh(V, F, cams, photos, size=256)
    pf = as_float(photos)
    assert as_float(pf)[0] is pf[0]  # converted once only
    b = pipeline.texture_mesh(V, F, cams, pf, size=256)
    assert np.array_equal(a.image, b.image) and np.array_equal(a.labels, b.labels)
    A = np.random.default_rng(0).normal(size=(50, 3))
    for fmt, X in (("v %.9g %.9g %.9g", A), ("f %d/%d %d/%d %d/%d", np.arange(60).reshape(10, 6))):
        buf = io.StringIO()
        np.savetxt(buf, X, fmt=fmt)
        assert _rows(fmt, X) == buf.getvalue()
