"""Distorted synthetic photographs (issue 16): the lens warp, and a capture whose clicks triangulate exactly."""

from __future__ import annotations

import json

import numpy as np
import pytest

from facelift.capture import lens
from facelift.errors import InputError
from facelift.geometry.cameras import Camera, look_at

STRONG = lens.DISTORTION_PRESETS["strong"]


def _cam(dist, size=256, f=300.0):
    return look_at("c", [0.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], f=f, width=size, height=size,
                   cx=size / 2 - 3.2, cy=size / 2 + 4.1, dist=dist)


def test_parse_distortion_presets_numbers_and_refusals():
    assert np.array_equal(lens.parse_distortion("strong"), STRONG)
    assert np.array_equal(lens.parse_distortion("-0.1,0.02,0,0"), [-0.1, 0.02, 0, 0, 0])
    assert np.array_equal(lens.parse_distortion([-0.1, 0.02, 0.001, 0, 0.3]), [-0.1, 0.02, 0.001, 0, 0.3])
    for bad in ("fisheye", "0.1,0.2", "0.1,0.2,0,0,0,0", "0.1,nan,0,0", "a,b,c,d"):
        with pytest.raises(InputError, match="--distortion"):
            lens.parse_distortion(bad)


def test_warped_blobs_land_on_the_distorted_projections():
    """Known answer: Gaussian dots drawn on the undistorted canvas at the ideal projections of 3D points
    appear, after the warp, centred on ``Camera.project`` (distorted pixels), not on the ideal ones."""
    cam = _cam(STRONG)
    canvas = lens.canvas_camera(cam)
    assert canvas.width > cam.width and not canvas.has_distortion
    rng = np.random.default_rng(0)
    X = np.c_[rng.uniform(-0.35, 0.35, 12), np.zeros(12), rng.uniform(-0.35, 0.35, 12)]
    p = canvas.project(X)
    yy, xx = np.mgrid[0:canvas.height, 0:canvas.width]
    img = np.zeros((canvas.height, canvas.width), np.float32)
    for u, v in p:
        img += np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 1.5 ** 2)).astype(np.float32)
    out = lens.distort_image(img, lens.distortion_maps(cam, canvas))
    q = cam.project(X)
    ideal = Camera("i", cam.K, cam.R, cam.t, cam.width, cam.height).project(X)
    assert np.abs(q - ideal).max() > 5  # the lens moves these points by pixels: the check below can fail
    Y, Xg = np.mgrid[0:cam.height, 0:cam.width]
    for qu, qv in q:
        w = out * (((Xg - qu) ** 2 + (Y - qv) ** 2) < 6 ** 2)
        c = np.array([(w * Xg).sum(), (w * Y).sum()]) / w.sum()
        assert np.hypot(c[0] - qu, c[1] - qv) < 0.1


def test_nearest_warp_keeps_values_and_undistorted_cameras_are_untouched():
    cam = _cam(STRONG)
    canvas = lens.canvas_camera(cam)
    depth = np.random.default_rng(1).uniform(1, 2, (canvas.height, canvas.width)).astype(np.float32)
    out = lens.distort_image(depth, lens.distortion_maps(cam, canvas), nearest=True)
    assert out.shape == (cam.height, cam.width) and np.isin(out, depth).all()
    plain = _cam(None)
    mx, my = lens.distortion_maps(plain, lens.canvas_camera(plain, pad=0))
    assert np.abs(mx - np.arange(plain.width)[None]).max() < 1e-3 and np.abs(my - np.arange(plain.height)[:, None]).max() < 1e-3


def test_a_lens_that_folds_inside_the_image_is_refused():
    lens.check_distortion(_cam(STRONG))
    with pytest.raises(InputError, match="folds back"):
        lens.check_distortion(_cam([-2.0, 0, 0, 0, 0], f=200.0))


def test_cli_refuses_a_bad_distortion_before_any_work(tmp_path, capsys):
    from facelift.cli import main

    assert main(["synth", str(tmp_path / "x"), "--distortion", "-0.1,0.2"]) == 2
    assert "--distortion" in capsys.readouterr().err
    assert not (tmp_path / "x").exists()


@pytest.mark.slow
def test_distorted_capture_round_trip(tmp_path):
    """True 3D CP -> distorted pixel in the case -> triangulated back within 1e-6 m (no click noise); ignoring
    the case's distortion would miss by millimetres."""
    from facelift.capture.synth import synthesize
    from facelift.io.case import load_case
    from facelift.surgery.triangulate import triangulate_cps

    d = tmp_path / "case"
    synthesize(d, seed=3, voxel=0.03, image_size=384, n_ring=8, views=[-30, 0, 30], noise=0.0,
               distortion="strong", ring_photos=False, holdout=False)
    doc = json.loads((d / "case.json").read_text())
    assert all(c["dist"] == list(STRONG) for c in doc["cameras"].values())
    assert json.loads((d / "ground_truth" / "studio.json").read_text())["distortion"] == list(STRONG)
    case = load_case(d / "case.json")
    gt = json.loads((d / "ground_truth" / "cps.json").read_text())
    tri = triangulate_cps(case.cameras, case.points_2d, drop_frac=0)
    assert len(tri.names) >= 30
    truth = np.array([gt["points"][n] for n in tri.names])
    assert np.abs(tri.X - truth).max() < 1e-6
    for v, cam in case.cameras.items():  # the clicks are the distorted projections (4 decimals in the file)
        uv = np.array([case.points_2d[v][n] for n in case.points_2d[v]])
        X = np.array([gt["points"][n] for n in case.points_2d[v]])
        assert np.abs(cam.project(X) - uv).max() < 1e-3
    bare = {n: Camera(n, c.K, c.R, c.t, c.width, c.height) for n, c in case.cameras.items()}
    wrong = triangulate_cps(bare, case.points_2d, drop_frac=0)
    assert np.abs(wrong.X - truth).max() > 1e-3
