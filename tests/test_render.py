"""Offscreen renderer: exact OpenCV intrinsics, exact depth, silhouettes, PNG writing."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.ndimage import map_coordinates

from facelift.geometry.cameras import Camera, look_at
from facelift.viz.render import Renderer, render, save_png, silhouette, view_camera


@pytest.fixture(scope="module")
def sphere():
    m = trimesh.creation.icosphere(subdivisions=5, radius=0.2)
    return np.asarray(m.vertices), np.asarray(m.faces, dtype=np.int64)


def odd_camera(width=640, height=480):
    """A camera with unequal focal lengths, an off-centre principal point and skew."""
    cam = look_at("c", [0.15, -1.1, 0.2], [0.01, 0.0, -0.02], [0, 0, 1], f=900.0, width=width, height=height)
    K = np.array([[900.0, 0.7, 333.3], [0.0, 930.0, 228.6], [0.0, 0.0, 1.0]])
    return Camera("odd", K, cam.R, cam.t, width, height)


def test_projected_vertices_match_rendered_depth(sphere):
    """Visible vertices project onto pixels whose rendered depth is the vertex depth."""
    V, F = sphere
    cam = odd_camera()
    _, z = render(V, F, cam)
    uv = cam.project(V)
    d = cam.depth(V)
    n = V / np.linalg.norm(V, axis=1, keepdims=True)
    view = cam.center - V
    view /= np.linalg.norm(view, axis=1, keepdims=True)
    facing = (n * view).sum(1) > 0.5  # well inside the visible cap, away from the rim
    assert facing.sum() > 500
    zi = map_coordinates(z.astype(np.float64), [uv[facing, 1], uv[facing, 0]], order=1, mode="nearest")
    assert np.all(np.isfinite(zi))
    # bilinear interpolation of a smooth depth map: error is second order in the pixel size
    assert np.max(np.abs(zi - d[facing])) < 2e-4
    # and at the nearest pixel centre the depth is within the local slope * half a pixel
    ui = np.round(uv[facing]).astype(int)
    zn = z[ui[:, 1], ui[:, 0]]
    assert np.max(np.abs(zn - d[facing])) < 2e-3


def test_plane_depth_is_exact_at_pixel_centres():
    """A tilted plane: every pixel's depth equals the ray/plane intersection through its centre."""
    cam = odd_camera()
    # plane through p0 with normal nrm, spanning the whole view
    p0 = np.array([0.0, 0.0, 0.0])
    nrm = np.array([0.3, -1.0, 0.4])
    nrm /= np.linalg.norm(nrm)
    a = np.cross(nrm, [0, 0, 1.0])
    a /= np.linalg.norm(a)
    b = np.cross(nrm, a)
    s = 3.0
    V = np.array([p0 + s * (x * a + y * b) for x, y in [(-1, -1), (1, -1), (1, 1), (-1, 1)]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    _, z = render(V, F, cam)
    assert np.isfinite(z).all()
    jj, ii = np.mgrid[0:cam.height, 0:cam.width]
    rays = cam.normalized(np.stack([ii.ravel(), jj.ravel()], 1).astype(float))
    rays = np.hstack([rays, np.ones((len(rays), 1))])  # camera frame, z = 1
    # plane in camera frame: n_c . x = d_c
    n_c = cam.R @ nrm
    d_c = n_c @ (cam.R @ p0 + cam.t)
    z_true = (d_c / (rays @ n_c)).reshape(cam.height, cam.width)
    rel = np.abs(z - z_true) / z_true
    assert rel.max() < 2e-6  # float32 precision, no half-pixel shift


def test_silhouette_of_triangle_is_exact():
    """Pixel centres inside the projected triangle are covered, those clearly outside are not."""
    cam = odd_camera()
    # a triangle 1 m in front of the camera, in world coordinates
    pts_c = np.array([[-0.11, -0.07, 1.0], [0.13, -0.05, 1.2], [0.01, 0.12, 0.9]])
    V = (pts_c - cam.t) @ cam.R  # camera -> world
    F = np.array([[0, 1, 2]])
    sil = silhouette(V, F, cam)
    uv = cam.project(V)
    jj, ii = np.mgrid[0:cam.height, 0:cam.width]
    P = np.stack([ii.ravel(), jj.ravel()], 1).astype(float)

    def edge(a, b):
        return (b[0] - a[0]) * (P[:, 1] - a[1]) - (b[1] - a[1]) * (P[:, 0] - a[0])

    e = np.stack([edge(uv[0], uv[1]), edge(uv[1], uv[2]), edge(uv[2], uv[0])], 1)
    sign = np.sign(e.sum(1, keepdims=True))
    e = e * sign
    lens = np.array([np.linalg.norm(uv[1] - uv[0]), np.linalg.norm(uv[2] - uv[1]), np.linalg.norm(uv[0] - uv[2])])
    dist = e / lens  # signed distance in pixels to each edge line, positive inside
    inside = (dist > 1e-3).all(1).reshape(sil.shape)
    outside = (dist < -1e-3).any(1).reshape(sil.shape)
    assert inside.sum() > 1000
    assert sil[inside].all()
    assert not sil[outside].any()


def test_colors_background_and_shapes(sphere):
    V, F = sphere
    cam = look_at("c", [0, -1.5, 0], [0, 0, 0], [0, 0, 1], f=800, width=200, height=150)
    rgb, z = render(V, F, cam, colors=(1.0, 0.0, 0.0), background=(0.0, 0.0, 1.0), shaded=False)
    assert rgb.shape == (150, 200, 3) and rgb.dtype == np.uint8
    assert z.shape == (150, 200) and z.dtype == np.float32
    assert np.all(rgb[0, 0] == [0, 0, 255]) and np.isinf(z[0, 0])
    c = rgb[75, 100]
    assert c[0] == 255 and c[1] == 0 and c[2] == 0
    assert abs(z[75, 100] - 1.3) < 1e-4
    # per-vertex colours, shaded: still reddish and darker at the rim
    C = np.tile([0.9, 0.2, 0.2], (len(V), 1))
    rgb2, _ = render(V, F, cam, colors=C)
    assert rgb2[75, 100, 0] > rgb2[75, 100, 1]
    with pytest.raises(ValueError):
        render(V, F, cam, colors=np.zeros((3, 3)))


def test_wireframe_draws_edges(sphere):
    V, F = sphere
    cam = look_at("c", [0, -1.5, 0], [0, 0, 0], [0, 0, 1], f=800, width=200, height=150)
    a, _ = render(V, F, cam, shaded=False, colors=(1, 1, 1), background=(1, 1, 1))
    b, _ = render(V, F, cam, shaded=False, colors=(1, 1, 1), background=(1, 1, 1), wireframe=True)
    assert (a < 128).sum() == 0
    assert (b[..., 0] < 128).sum() > 500


def test_empty_and_behind_camera(sphere):
    V, F = sphere
    cam = look_at("c", [0, -1.5, 0], [0, 0, 0], [0, 0, 1], f=800, width=64, height=48)
    rgb, z = render(V + [0, -5.0, 0], F, cam)  # all behind the camera
    assert np.isinf(z).all() and (rgb == 255).all()
    rgb, z = render(np.zeros((0, 3)), np.zeros((0, 3), np.int64), cam)
    assert np.isinf(z).all()


def test_view_camera_frames_points(sphere):
    V, F = sphere
    V = V * [1.0, 1.0, 4.0] + [3.0, 2.0, 1.0]
    for az in (0, 90, 200):
        cam = view_camera(V, azimuth_deg=az, elevation_deg=20, size=(300, 400))
        uv = cam.project(V)
        assert np.all(cam.depth(V) > 0)
        assert np.all(uv >= -0.5) and np.all(uv[:, 0] <= 299.5) and np.all(uv[:, 1] <= 399.5)
        # tight: the extent fills most of the image in one direction
        ext = np.ptp(uv, axis=0) / [300, 400]
        assert ext.max() > 0.8
        # image-up is world-up: the top of the object is at small v
        top = V[:, 2].argmax()
        bottom = V[:, 2].argmin()
        assert uv[top, 1] < uv[bottom, 1]


def test_save_png_roundtrip_and_determinism(tmp_path):
    from PIL import Image

    rgb = (np.arange(32 * 48 * 3) % 251).astype(np.uint8).reshape(32, 48, 3)
    p1, p2 = tmp_path / "a.png", tmp_path / "sub" / "b.png"
    save_png(p1, rgb)
    save_png(p2, rgb)
    assert np.array_equal(np.asarray(Image.open(p1)), rgb)
    assert p1.read_bytes() == p2.read_bytes()
    assert not [p for p in tmp_path.rglob(".tmp-*")]
    with pytest.raises(ValueError):
        save_png(p1, rgb.astype(np.float32))


def test_renderer_is_cached(sphere):
    """One process-wide context: the same instance every time, and renders through it repeat exactly."""
    assert Renderer.get() is Renderer.get()
    V, F = sphere
    cam = look_at("c", [0, -1.5, 0], [0, 0, 0], [0, 0, 1], f=1500, width=256, height=256)
    a, za = render(V, F, cam)
    b, zb = render(V, F, cam)
    assert np.array_equal(a, b) and np.array_equal(za, zb)


# ---------------------------------------------------------------- pictures (upload once, draw at the size shown)

def test_scaled_camera_keeps_pixel_centres(sphere):
    """Pixel (u, v) of the camera is the mean centre of the k x k block k u .. k u + k - 1 of the scaled one."""
    from facelift.viz.render import scaled_camera

    V, _ = sphere
    cam = odd_camera()
    for k in (2, 3):
        big = scaled_camera(cam, k)
        assert (big.width, big.height) == (k * cam.width, k * cam.height)
        np.testing.assert_allclose(big.project(V), k * cam.project(V) + (k - 1) / 2, atol=1e-9)


def test_picture_is_the_box_filtered_supersampled_render(sphere):
    """Renderer.picture == the 2x2 mean of render() through scaled_camera (same shading), to 8-bit rounding."""
    from facelift.viz.render import scaled_camera

    V, F = sphere
    r = Renderer.get()
    cam = odd_camera(160, 120)
    C = np.clip(0.5 + V / 0.4, 0, 1)  # per-vertex colours
    ref, _ = r.render(V, F, scaled_camera(cam, 2), colors=C, background=(0.2, 0.3, 0.4))
    ref = ref.astype(float).reshape(120, 2, 160, 2, 3).mean(axis=(1, 3))
    with r.upload(V, F, colors=C) as g:
        pic = r.picture(g, cam, supersample=2, background=(0.2, 0.3, 0.4))
        again = r.picture(g, cam, supersample=2, background=(0.2, 0.3, 0.4))
        one = r.picture(g, cam, supersample=1, background=(0.2, 0.3, 0.4))
    assert pic.shape == (120, 160, 3) and pic.dtype == np.uint8
    assert np.array_equal(pic, again)  # drawing again from the uploaded mesh changes nothing
    assert np.abs(pic - ref).max() <= 1.0
    ref1, _ = r.render(V, F, cam, colors=C, background=(0.2, 0.3, 0.4))
    assert np.abs(one.astype(int) - ref1).max() <= 1


def test_picture_face_colours_are_exact_per_face():
    """Two triangles sharing an edge and its vertices, one red and one blue: no colour bleeds across the edge."""
    cam = look_at("c", [0, -2.0, 0], [0, 0, 0], [0, 0, 1], f=400, width=120, height=100)
    V = np.array([[-0.5, 0, -0.4], [0.5, 0, -0.4], [0.5, 0, 0.4], [-0.5, 0, 0.4]])
    F = np.array([[0, 1, 2], [0, 2, 3]])
    r = Renderer.get()
    with r.upload(V, F, face_colors=[[1.0, 0.0, 0.0], [0.0, 0.0, 1.0]]) as g:
        pic = r.picture(g, cam, supersample=1, ambient=1.0)  # unlit: the albedo itself
        wire = r.picture(g, cam, supersample=1, ambient=1.0, wireframe=True, wire_color=(0.5, 0.5, 0.5), wire_tint=1.0)
    uv = cam.project(V[F].mean(axis=1))  # the two centroids
    (u0, v0), (u1, v1) = np.round(uv).astype(int)
    assert pic[v0, u0].tolist() == [255, 0, 0] and pic[v1, u1].tolist() == [0, 0, 255]
    on = (pic != 255).any(-1)
    assert set(map(tuple, pic[on].reshape(-1, 3))) <= {(255, 0, 0), (0, 0, 255)}  # exactly two colours, no mixing
    # tinted edges: wire colour times the albedo of their face (0.5 of red or of blue), never grey
    edge = (wire != pic).any(-1)
    assert edge.sum() > 100
    cols = {tuple(c) for c in wire[edge].reshape(-1, 3)}
    assert cols <= {(128, 0, 0), (0, 0, 128)}, cols


def test_picture_pair_is_the_two_pictures(sphere):
    """picture_pair (one pass over the faces) gives exactly picture() without and with the wireframe."""
    V, F = sphere
    r = Renderer.get()
    cam = odd_camera(200, 150)
    kw = dict(supersample=2, wire_color=(0.2, 0.1, 0.1), wire_tint=0.8)
    with r.upload(V, F, face_colors=np.tile([0.9, 0.6, 0.3], (len(F), 1))) as g:
        shaded, wire = r.picture_pair(g, cam, **kw)
        assert np.array_equal(shaded, r.picture(g, cam, **kw))
        assert np.array_equal(wire, r.picture(g, cam, wireframe=True, **kw))
    assert (np.abs(wire.astype(int) - shaded).max(-1) > 20).mean() > 0.01  # the edges are there (0.019 measured)


def test_picture_rejects_a_foreign_mesh_and_frees_it(sphere):
    V, F = sphere
    r = Renderer.get()
    g = r.upload(V, F)
    other = Renderer.__new__(Renderer)  # a different renderer object
    with pytest.raises(ValueError, match="another renderer"):
        other.picture(g, odd_camera())
    with pytest.raises(ValueError, match="supersample"):
        r.picture(g, odd_camera(), supersample=0)
    g.release()
    with pytest.raises(ValueError, match="face_colors"):
        r.upload(V, F, face_colors=np.zeros((3, 3)))


def test_missing_egl_says_what_to_install(monkeypatch):
    import moderngl

    from facelift.errors import EnvironmentProblem

    def boom(*a, **k):
        raise Exception("libEGL.so.1: cannot open shared object file")

    monkeypatch.setattr(moderngl, "create_standalone_context", boom)
    with pytest.raises(EnvironmentProblem) as e:
        Renderer()
    msg = str(e.value)
    assert "libegl1" in msg and "libgl1-mesa-dri" in msg and "libegl-mesa0" in msg
    assert "\n" not in msg


def test_faces_in_views_keeps_every_face_that_shows():
    """The report's culling (viz.figures.faces_in_views): the faces it drops change no pixel of the picture, the
    ones far outside are dropped, and a huge triangle spanning the view with its corners outside is kept."""
    from facelift.geometry.cameras import look_at
    from facelift.viz.figures import faces_in_views
    from facelift.viz.render import render

    s = trimesh.creation.icosphere(subdivisions=4, radius=0.1)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    V = np.vstack([V, V + [0.5, 0, 0]])  # a second sphere well out of the picture
    F = np.vstack([F, F + len(s.vertices)])
    cam = look_at("c", [0.0, -0.5, 0.03], [0.0, 0.0, 0.03], [0, 0, 1], f=1500, width=200, height=160)  # close-up
    keep = faces_in_views(V, F, [cam])
    assert keep[: len(s.faces)].any() and not keep[len(s.faces):].any()
    assert 0.05 < keep[: len(s.faces)].mean() < 0.6  # a close-up: most of the sphere is dropped
    full, _ = render(V, F, cam)
    culled, _ = render(V, F[keep], cam)
    assert np.array_equal(full, culled)
    # one triangle far larger than the picture, corners outside it: kept
    big = np.array([[-3.0, 0.0, -3.0], [3.0, 0.0, -3.0], [0.0, 0.0, 3.0]])
    assert faces_in_views(big, np.array([[0, 1, 2]]), [cam]).all()


def test_faces_in_views_exact_test_of_some_faces_is_that_of_all_faces():
    """issue 12, session 14: the exact test (viz.figures._faces_in_views_boxes) projects only the corners of the
    faces it is given; its answer for each face is the one it gives that face among all the mesh's faces, with
    faces behind the camera, crossing its plane, and vertices no face uses."""
    from facelift.geometry.cameras import look_at
    from facelift.viz.figures import _faces_in_views_boxes

    rng = np.random.default_rng(3)
    V = rng.uniform(-1.0, 1.0, (400, 3)) * [1.0, 1.5, 1.0]
    F = rng.integers(0, 300, (900, 3))  # vertices 300-399 unused
    cams = [look_at("a", [0.0, -0.6, 0.0], [0.0, 0.0, 0.0], [0, 0, 1], f=800, width=200, height=160),
            look_at("b", [0.6, 0.0, 0.1], [0.0, 0.0, 0.0], [0, 0, 1], f=500, width=120, height=100)]
    assert (cams[0].R @ V.T + cams[0].t[:, None])[2].min() < 0  # some corners behind camera a
    whole = _faces_in_views_boxes(V, F, cams, margin=0.15)
    assert 0 < whole.sum() < len(F)
    for sub in (rng.choice(len(F), 37, replace=False), np.arange(0, len(F), 2), np.arange(len(F))[::-1]):
        assert np.array_equal(_faces_in_views_boxes(V, F[sub], cams, margin=0.15), whole[sub])
