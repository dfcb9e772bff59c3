"""Detection through a lens (issue 16): photographs of distorted cameras are detected on their ideal image."""

from __future__ import annotations

import numpy as np

from facelift.capture.lens import DISTORTION_PRESETS
from facelift.detection.detect import ideal_photo, to_distorted_pixels
from facelift.geometry.cameras import Camera, look_at


def _cam(dist, size=256):
    return look_at("c", [0.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], f=300.0, width=size, height=size,
                   cx=size / 2 + 2.7, cy=size / 2 - 1.9, dist=dist)


def test_to_distorted_pixels_inverts_undistort_pixels():
    cam = _cam(DISTORTION_PRESETS["strong"])
    q = np.random.default_rng(0).uniform(0, 255, (50, 2))
    assert np.abs(to_distorted_pixels(cam.undistort_pixels(q), cam) - q).max() < 1e-9
    plain = _cam(None)
    assert np.array_equal(to_distorted_pixels(q, plain), q)


def test_ideal_photo_moves_a_dot_from_its_distorted_to_its_ideal_projection():
    cam = _cam(DISTORTION_PRESETS["strong"])
    ideal = Camera("i", cam.K, cam.R, cam.t, cam.width, cam.height)
    X = np.array([[0.35, 0.0, 0.3], [-0.35, 0.0, -0.2], [0.1, 0.0, 0.36]])
    q, p = cam.project(X), ideal.project(X)
    assert np.linalg.norm(q - p, axis=1).min() > 4  # the lens moves them: the test can fail
    yy, xx = np.mgrid[0:cam.height, 0:cam.width]
    img = np.zeros((cam.height, cam.width))
    for u, v in q:
        img += 255 * np.exp(-((xx - u) ** 2 + (yy - v) ** 2) / (2 * 1.5 ** 2))
    rgb = np.repeat(np.clip(img, 0, 255).astype(np.uint8)[..., None], 3, axis=2)
    out = ideal_photo(rgb, cam)[..., 0].astype(float)
    out[out == 128] = 0  # the grey outside the photograph
    for u, v in p:
        w = out * (((xx - u) ** 2 + (yy - v) ** 2) < 6 ** 2)
        c = np.array([(w * xx).sum(), (w * yy).sum()]) / w.sum()
        assert np.hypot(c[0] - u, c[1] - v) < 0.15
    assert ideal_photo(rgb, _cam(None)) is rgb


def test_a_face_found_in_the_mirror_only_keeps_the_photographs_yaw(monkeypatch):
    """When only the mirror image gives a face, the photograph's yaw is the mirror's negated (it read
    180 - yaw before: a 60-degree photograph came out at -120 and its CPs were mapped with the wrong bin)."""
    import facelift.detection.detect as D
    from facelift.detection.landmarks import mirror_landmarks
    from facelift.detection.mapping import LEFT_CONTOUR, RIGHT_CONTOUR, estimate_yaw, load_map
    from facelift.surgery.template import load_template

    w, yaw = 640, 55.0
    rng = np.random.default_rng(3)
    Q = np.c_[rng.uniform(200, 400, (478, 2)), rng.uniform(-20, 20, 478)]  # the mirror image's own landmarks
    a = np.radians(yaw)  # the mirror image shows the face turned the other way: its yaw is -55
    Q[RIGHT_CONTOUR] = [250.0, 300.0, 0.0]
    Q[LEFT_CONTOUR] = [250.0 + 150 * np.cos(a), 300.0, 150 * np.sin(a)]
    assert abs(estimate_yaw(Q) + yaw) < 1e-9

    def fake(rgb, *, mirrored=False, fallback=True):
        return mirror_landmarks(Q, rgb.shape[1]) if mirrored else None

    monkeypatch.setattr(D, "detect_landmarks", fake)
    d = D.detect_photo(np.zeros((480, w, 3), np.uint8), load_map(load_template("makehuman")))
    assert d.found and abs(d.yaw_deg - yaw) < 1e-9


def test_run_auto_leaves_out_photographs_only_one_run_finds(monkeypatch):
    """``min_runs=2`` (run --auto): a photograph whose face only the mirror run finds proposes nothing and is
    flagged; ``min_runs=1`` (detect) keeps its proposals."""
    import dataclasses as dc

    import facelift.detection.detect as D
    from facelift.io.case import load_case

    case = load_case(__import__("pathlib").Path(__file__).parents[1] / "examples/demo/case.json")
    photos = {n: np.zeros((c.height, c.width, 3), np.uint8) for n, c in case.cameras.items()}
    real = D.detect_photo

    def fake(rgb, lmap, *, camera="", max_expected_error=0.05):
        names = lmap.names
        uv = np.zeros((len(names), 2))
        return D.PhotoDetection(camera, True, 0.0, 300.0, uv + 500, np.full(len(names), 0.9),
                                np.ones(len(names), bool), np.full(len(names), 3.0), 1 if camera == "face_left_60" else 2)

    monkeypatch.setattr(D, "detect_photo", fake)
    two = D.detect_case(dc.replace(case, points_2d={}), photos=photos, min_runs=2, max_reprojection_px=1e9)
    one = D.detect_case(dc.replace(case, points_2d={}), photos=photos, min_runs=1, max_reprojection_px=1e9)
    assert two.points_2d["face_left_60"] == {} and two.one_run == ("face_left_60",)
    assert len(one.points_2d["face_left_60"]) == len(case.template.cp_names) and one.one_run == ()
    assert two.to_json()["flagged"]["one_run"] == ["face_left_60"]


def test_run_auto_leaves_out_turned_photographs_unless_too_few_remain(monkeypatch):
    """``run --auto`` leaves out photographs whose face is turned more than AUTO_MAX_YAW_DEG (flagged ``turned``),
    except when fewer than two photographs would remain; ``detect`` keeps them all."""
    import dataclasses as dc

    import facelift.detection.detect as D
    from facelift.io.case import load_case

    case = load_case(__import__("pathlib").Path(__file__).parents[1] / "examples/demo/case.json")
    cams = list(case.cameras)
    yaws = {"face_left_30": 28.0, "face_left_60": 52.0, "face_right_30": -31.0, "face_right_60": -58.0}

    def fake(rgb, lmap, *, camera="", max_expected_error=0.05):
        names = lmap.names
        cam = case.cameras[camera]
        uv = cam.project(case.template.cp_positions() * 0 + cam.center + 0.5 * cam.R[2])  # on the optical axis
        return D.PhotoDetection(camera, True, yaws[camera], 300.0, np.repeat(uv[:1], len(names), 0),
                                np.full(len(names), 0.9), np.ones(len(names), bool), np.full(len(names), 3.0), 2)

    monkeypatch.setattr(D, "detect_photo", fake)
    photos = {n: np.zeros((c.height, c.width, 3), np.uint8) for n, c in case.cameras.items()}
    bare = dc.replace(case, points_2d={})
    det = D.detect_case(bare, photos=photos, max_reprojection_px=1e9, reproject=False,
                        max_yaw_deg=D.AUTO_MAX_YAW_DEG)
    assert det.turned == ("face_left_60", "face_right_60")
    assert det.points_2d["face_left_60"] == {} and len(det.points_2d["face_left_30"]) == len(case.template.cp_names)
    assert det.to_json()["flagged"]["turned"] == ["face_left_60", "face_right_60"]
    assert D.detect_case(bare, photos=photos, max_reprojection_px=1e9).turned == ()  # detect: none left out
    yaws.update(face_left_30=50.0)  # only one photograph within the limit: auto uses every photograph
    _, det = D.auto_case(bare, photos=photos, max_reprojection_px=1e9)
    assert det.turned == () and all(det.points_2d[n] for n in cams)
