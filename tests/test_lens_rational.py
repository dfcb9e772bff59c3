"""OpenCV's longer distortion vectors (trial 16: an 8-number ``dist`` was refused in a case): the rational model
(``k4, k5, k6``) and the thin-prism terms (``s1..s4``) project as ``cv2.projectPoints``, invert, load from a
case, and leave the 5-coefficient lens exactly as it was."""

from __future__ import annotations

import json

import cv2
import numpy as np
import pytest
from conftest import write_mini_case

from facelift.capture import lens
from facelift.errors import CaseError, InputError
from facelift.geometry.cameras import Camera, _distort_jacobian, distort_normalized, lens_coefficients, look_at
from facelift.io.case import load_case

RATIONAL = [0.9, -0.35, 0.001, -0.001, 0.02, 1.15, -0.2, 0.05]
PRISM = RATIONAL + [0.002, -0.001, 0.0015, 0.0004]


def cam(dist):
    return look_at("c", [0.3, 0.2, -2.0], [0, 0, 0], [0, 1, 0], f=1200, width=1024, height=768, dist=dist)


@pytest.mark.parametrize("dist", [RATIONAL, PRISM, PRISM + [0.0, 0.0]], ids=["8", "12", "14"])
def test_long_vectors_project_as_opencv_and_invert(dist):
    c = cam(dist)
    X = np.random.default_rng(0).normal(size=(300, 3)) * 0.3
    X = X[c.in_image(c.project(X))]
    assert len(X) > 200
    ref = cv2.projectPoints(X, cv2.Rodrigues(np.ascontiguousarray(c.R))[0], c.t, c.K, np.array(dist))[0]
    assert np.abs(c.project(X) - ref.reshape(-1, 2)).max() < 1e-9
    bare = Camera("b", c.K, c.R, c.t, c.width, c.height)
    assert np.abs(c.project(X) - bare.project(X)).max() > 1.0  # the lens moves these points: the check can fail
    Xc = c.to_camera(X)
    assert np.abs(c.normalized(c.project(X)) - Xc[:, :2] / Xc[:, 2:]).max() < 1e-10


def test_the_jacobian_is_the_derivative():
    x = np.random.default_rng(1).uniform(-0.5, 0.5, (100, 2))
    for d in (RATIONAL, PRISM):
        _, J = _distort_jacobian(x, lens_coefficients(d))
        e = 1e-7
        num = np.stack([(distort_normalized(x + [e, 0], d) - distort_normalized(x - [e, 0], d)) / (2 * e),
                        (distort_normalized(x + [0, e], d) - distort_normalized(x - [0, e], d)) / (2 * e)], axis=2)
        assert np.abs(J - num).max() < 1e-6


def test_zero_extra_terms_keep_the_five_coefficient_lens_bit_for_bit():
    five = [0.1, -0.05, 0.001, 0.002, 0.01]
    X = np.random.default_rng(2).normal(size=(50, 3)) * 0.3
    ref = cam(five).project(X)
    for d in (five + [0, 0, 0], five + [0] * 7, five + [0] * 9):
        c = cam(d)
        assert c.dist.shape == (5,) and np.array_equal(c.project(X), ref)
    assert cam(RATIONAL).dist.shape == (8,) and cam(PRISM).dist.shape == (12,)
    for bad, msg in (([0.1] * 6, "not 6"), (PRISM + [0.01, 0.0], "tilted-sensor")):
        with pytest.raises(ValueError, match=msg):
            lens_coefficients(bad)


def _with_dist(dist):
    def mutate(doc):
        for c in doc["cameras"].values():
            c["dist"] = dist
    return mutate


def _lensed_clicks(doc):
    """The mini case's cameras given the rational lens and its clicks made through it (the template's CPs)."""
    from facelift.surgery.template import load_template

    t = load_template("makehuman")
    X = t.cp_positions()
    for name, c in doc["cameras"].items():
        c["dist"] = RATIONAL
        cam = Camera(name, c["K"], c["R"], c["t"], c["width"], c["height"], dist=RATIONAL)
        doc["points_2d"][name] = {cp: cam.project(X[i:i + 1])[0].tolist() for i, cp in enumerate(t.cp_names)}


def test_a_case_takes_an_eight_number_dist_and_its_clicks_triangulate(tmp_path):
    """Clicks made through a rational lens load with it and triangulate back to the CPs; ignoring the lens would
    put them millimetres off."""
    from facelift.surgery.template import load_template
    from facelift.surgery.triangulate import triangulate_cps

    p = write_mini_case(tmp_path / "case", mutate=_lensed_clicks)
    doc = json.loads(p.read_text())
    case = load_case(p)
    for name, c in case.cameras.items():
        assert np.array_equal(c.dist, RATIONAL)
        assert doc["cameras"][name]["dist"] == RATIONAL
    t = load_template("makehuman")
    truth = dict(zip(t.cp_names, t.cp_positions()))
    tri = triangulate_cps(case.cameras, case.points_2d, drop_frac=0)
    assert np.abs(tri.X - np.array([truth[n] for n in tri.names])).max() < 1e-6
    bare = {n: Camera(n, c.K, c.R, c.t, c.width, c.height) for n, c in case.cameras.items()}
    wrong = triangulate_cps(bare, case.points_2d, drop_frac=0)
    assert np.abs(wrong.X - np.array([truth[n] for n in wrong.names])).max() > 1e-4
    p0 = write_mini_case(tmp_path / "zeros", mutate=_with_dist([0.0] * 8))
    assert all(c.dist.shape == (5,) and not c.has_distortion for c in load_case(p0).cameras.values())


@pytest.mark.parametrize("dist, msg", [
    (PRISM + [0.01, 0.0], r"cameras\.face_left\.dist: the tilted-sensor terms"),
    ([0.1] * 9, r"cameras\.face_left\.dist: OpenCV's distortion has 4, 5, 8, 12 or 14 coefficients, not 9"),
    ([0.0, 0, 0, 0, 0, -10.0, 0, 0], r"cameras\.face_left\.dist: the rational model's denominator"),
    ([0.1] * 15, r"dist"),
    ([-2.0, 0, 0, 0, 0], r"cameras\.face_left\.dist: the lens model folds back inside the photograph"),
])
def test_a_case_with_a_wrong_long_dist_is_refused_naming_it(tmp_path, dist, msg):
    p = write_mini_case(tmp_path / "case", mutate=_with_dist(dist))
    with pytest.raises(CaseError, match=msg):
        load_case(p)


def test_synth_takes_the_rational_preset_and_long_vectors():
    assert np.array_equal(lens.parse_distortion("rational"), lens.DISTORTION_PRESETS["rational"])
    assert lens.parse_distortion("rational").shape == (8,)
    assert lens.parse_distortion(",".join(map(str, PRISM))).shape == (12,)
    assert lens.parse_distortion(",".join(map(str, PRISM + [0, 0]))).shape == (12,)
    for bad in ("0.1,0,0,0,0,0.2", ",".join(map(str, PRISM + [0.01, 0]))):
        with pytest.raises(InputError, match="4, 5, 8, 12 or 14"):
            lens.parse_distortion(bad)
    c = look_at("c", [0.0, -1.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0], f=1400.0, width=1024, height=1024,
                dist=lens.parse_distortion("rational"))
    lens.check_distortion(c)  # one-to-one over the photograph
    canvas = lens.canvas_camera(c)
    assert canvas.width > c.width


def test_the_preset_is_one_to_one_far_beyond_the_photograph():
    """Body parts beside a face camera (50-70 degrees off its axis) must not project back into its photograph:
    the preset's distorted radius keeps growing out to 79 degrees (review: the first choice folded at 50)."""
    r = np.linspace(0, 5.0, 5001)
    for a in np.linspace(0, 2 * np.pi, 12, endpoint=False):
        rd = np.linalg.norm(distort_normalized(r[:, None] * [np.cos(a), np.sin(a)], lens.parse_distortion("rational")),
                            axis=1)
        assert (np.diff(rd) > 0).all()


def test_a_texture_file_with_a_wrong_dist_names_it():
    from pathlib import Path

    from facelift.io.textured import _camera

    d = {"K": np.eye(3).tolist(), "R": np.eye(3).tolist(), "t": [0, 0, 1], "width": 10, "height": 10,
         "dist": [0.1] * 6}
    with pytest.raises(CaseError, match=r"texture\.json: cameras\.c\.dist: OpenCV's distortion has 4, 5, 8, 12"):
        _camera("c", d, 1.0, Path("."), "texture.json")
