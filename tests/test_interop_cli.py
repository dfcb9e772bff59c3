"""``facelift import-cameras``: a synthetic capture's cameras -> COLMAP / Meshroom file -> case -> the same pixels."""

from __future__ import annotations

import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from facelift.cli import main
from facelift.geometry.cameras import Camera
from facelift.io.case import load_case

DEMO = Path(__file__).resolve().parents[1] / "examples" / "demo"
pycolmap = pytest.importorskip("pycolmap")


def write_colmap_mm(demo_case, folder: Path, dist=(0.0, 0.0, 0.0, 0.0)):
    """The demo's cameras as a binary COLMAP model in millimetres (world x 1000), written by pycolmap."""
    from scipy.spatial.transform import Rotation

    rec = pycolmap.Reconstruction()
    for i, (n, c) in enumerate(demo_case.cameras.items(), 1):
        pc = pycolmap.Camera.create_from_model_name(i, "OPENCV", 1.0, c.width, c.height)
        pc.params = [c.K[0, 0], c.K[1, 1], c.K[0, 2] + 0.5, c.K[1, 2] + 0.5, *dist]
        rec.add_camera_with_trivial_rig(pc)
        x, y, z, w = Rotation.from_matrix(c.R).as_quat()
        rec.add_image_with_trivial_frame(pycolmap.Image(name=f"{n}.png", camera_id=i, image_id=i),
                                         pycolmap.Rigid3d(pycolmap.Rotation3d([x, y, z, w]), c.t * 1000))
    folder.mkdir(parents=True)
    rec.write_binary(str(folder))


@pytest.fixture(scope="module")
def demo():
    return load_case(DEMO / "case.json")


def test_round_trip_reprojects_within_1e6_px(tmp_path, demo, capsys):
    write_colmap_mm(demo, tmp_path / "sparse", dist=(0.04, -0.01, 0.0005, -0.0003))
    out = tmp_path / "case" / "case.json"
    out.parent.mkdir()
    rc = main(["import-cameras", "colmap", str(tmp_path / "sparse"), "-o", str(out), "--scale", "0.001",
               "--body", str(DEMO / "body.ply"), "--photos", str(DEMO / "photos"), "--clicks", str(DEMO / "case.json")])
    assert rc == 0
    printed = capsys.readouterr().out
    assert "4 cameras (4 with distortion)" in printed
    case = load_case(out)
    assert sorted(case.cameras) == sorted(demo.cameras)
    assert case.points_2d.keys() == demo.points_2d.keys()
    for n, c in case.cameras.items():
        X = demo.body.V[::50]
        X = X[demo.cameras[n].in_image(demo.cameras[n].project(X))]
        d = demo.cameras[n]
        ref = Camera(name=n, K=d.K, R=d.R, t=d.t, width=d.width, height=d.height,
                     dist=[0.04, -0.01, 0.0005, -0.0003, 0.0])
        assert np.abs(c.project(X) - ref.project(X)).max() < 1e-6
        assert Path(c.image).name == f"{n}.png"


def test_silhouette_check_passes_and_warns_with_a_number(tmp_path, demo, capsys):
    write_colmap_mm(demo, tmp_path / "sparse")
    args = ["import-cameras", "colmap", str(tmp_path / "sparse"), "--body", str(DEMO / "body.ply"),
            "--photos", str(DEMO / "photos")]
    assert main(args + ["-o", str(tmp_path / "good.json"), "--scale", "0.001"]) == 0
    cap = capsys.readouterr()
    assert "silhouette IoU 0.9" in cap.out and "warning" not in cap.err
    assert main(args + ["-o", str(tmp_path / "bad.json"), "--scale", "0.00125"]) == 0  # written, but warned
    err = capsys.readouterr().err
    assert err.count("facelift: warning: camera '") == 4
    iou = float(err.split("silhouette IoU ")[1].split(",")[0])
    assert iou < 0.7


def test_transform_option_moves_the_cameras(tmp_path, demo, capsys):
    """Cameras in a frame shifted by 1 m along x: --transform brings them back onto the body."""
    write_colmap_mm(demo, tmp_path / "sparse")
    # the model's world is the body's shifted: x_model = x_body + 1000 mm along x
    rec = pycolmap.Reconstruction(str(tmp_path / "sparse"))
    rec.transform(pycolmap.Sim3d(1.0, pycolmap.Rotation3d(), np.array([1000.0, 0, 0])))
    rec.write_binary(str(tmp_path / "sparse"))
    out = tmp_path / "c.json"
    assert main(["import-cameras", "colmap", str(tmp_path / "sparse"), "-o", str(out), "--scale", "0.001",
                 "--transform", "1,0,0,-1, 0,1,0,0, 0,0,1,0, 0,0,0,1"]) == 0
    doc = json.loads(out.read_text())
    for n, c in doc["cameras"].items():
        assert np.allclose(c["t"], demo.cameras[n].t, atol=1e-9)


def _w(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


@pytest.mark.parametrize("fmt, make, needle", [
    ("colmap", lambda p: (p / "m").mkdir() or p / "m", "not a COLMAP model"),
    ("meshroom", lambda p: _w(p / "cameras.sfm", json.dumps({"views": [{"path": "a.jpg", "poseId": "1", "intrinsicId": "2"}],
                                                             "poses": [{"poseId": "1"}]})), "intrinsicId: 2 is not among"),
    ("metashape", lambda p: _w(p / "c.xml", "<document><chunk><cameras>"), "invalid XML"),
    ("opencv", lambda p: _w(p / "c.yml", "%YAML:1.0\n---\nfoo: 1\n"), "no camera in it"),
])
def test_bad_files_exit_2_with_one_line(tmp_path, capsys, fmt, make, needle):
    path = make(tmp_path)
    out = tmp_path / "case.json"
    assert main(["import-cameras", fmt, str(path), "-o", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and needle in err[0] and err[0].startswith("facelift: error: ")
    assert not out.exists()


# ---------------------------------------------------------------- every format: camera -> file -> case -> same pixels

LENS = (0.05, -0.012, 0.0007, -0.0004, 0.002)


def _lensed(demo):
    return {n: Camera(name=n, K=c.K, R=c.R, t=c.t, width=c.width, height=c.height, dist=LENS)
            for n, c in demo.cameras.items()}


def _write_opencv(cams, folder: Path) -> Path:
    import cv2

    folder.mkdir()
    for n, c in cams.items():
        fs = cv2.FileStorage(str(folder / f"{n}.yml"), cv2.FILE_STORAGE_WRITE)
        fs.write("image_width", c.width)
        fs.write("image_height", c.height)
        fs.write("camera_matrix", np.array(c.K))
        fs.write("distortion_coefficients", np.array(c.dist))
        fs.write("rvec", cv2.Rodrigues(np.array(c.R))[0])
        fs.write("tvec", np.array(c.t))
        fs.release()
    return folder


def _write_metashape(cams, folder: Path) -> Path:
    """Inverse of the documented mapping: f = fy, B1 = fx - fy, cx = K02 + 0.5 - w/2, P1 = p2, P2 = p1."""
    folder.mkdir()
    parts = ['<?xml version="1.0"?>', '<document version="1.5.0"><chunk label="c"><sensors>']
    for i, (n, c) in enumerate(cams.items()):
        k1, k2, p1, p2, k3 = c.dist
        w, h = c.width, c.height
        vals = dict(f=c.K[1, 1], b1=c.K[0, 0] - c.K[1, 1], b2=c.K[0, 1], cx=c.K[0, 2] + 0.5 - w / 2,
                    cy=c.K[1, 2] + 0.5 - h / 2, k1=k1, k2=k2, k3=k3, p1=p2, p2=p1)
        parts.append(f'<sensor id="{i}" type="frame"><resolution width="{w}" height="{h}"/>'
                     '<calibration type="frame" class="adjusted">'
                     + "".join(f"<{k}>{float(v)!r}</{k}>" for k, v in vals.items()) + "</calibration></sensor>")
    parts.append("</sensors><cameras>")
    for i, (n, c) in enumerate(cams.items()):
        M = np.eye(4)
        M[:3, :3], M[:3, 3] = c.R.T, c.center
        parts.append(f'<camera id="{i}" sensor_id="{i}" label="{n}.png"><transform>'
                     + " ".join(repr(float(v)) for v in M.ravel()) + "</transform></camera>")
    parts.append("</cameras></chunk></document>")
    (folder / "cams.xml").write_text("\n".join(parts))
    return folder / "cams.xml"


def _write_meshroom(cams, folder: Path) -> Path:
    """Inverse of the documented mapping: focalLength = fx * sensorWidth / w, pixelRatio = fy / fx (v1.2.6)."""
    folder.mkdir()
    views, intr, poses = [], [], []
    for i, (n, c) in enumerate(cams.items()):
        k1, k2, p1, p2, k3 = c.dist
        views.append({"viewId": str(i), "poseId": str(i), "intrinsicId": str(i), "path": f"/x/{n}.png"})
        intr.append({"intrinsicId": str(i), "width": str(c.width), "height": str(c.height), "sensorWidth": "36",
                     "type": "brown", "focalLength": repr(float(c.K[0, 0] * 36 / c.width)),
                     "pixelRatio": repr(float(c.K[1, 1] / c.K[0, 0])),
                     "principalPoint": [repr(float(c.K[0, 2] - c.width / 2)), repr(float(c.K[1, 2] - c.height / 2))],
                     "distortionParams": [repr(float(v)) for v in (k1, k2, k3, p1, p2)]})
        poses.append({"poseId": str(i), "pose": {"transform": {"rotation": [repr(float(v)) for v in c.R.ravel(order="F")],
                                                               "center": [repr(float(v)) for v in c.center]}}})
    (folder / "cameras.sfm").write_text(json.dumps({"version": ["1", "2", "6"], "views": views,
                                                    "intrinsics": intr, "poses": poses}))
    return folder / "cameras.sfm"


def _write_colmap(cams, folder: Path) -> Path:
    from scipy.spatial.transform import Rotation

    rec = pycolmap.Reconstruction()
    for i, (n, c) in enumerate(cams.items(), 1):
        pc = pycolmap.Camera.create_from_model_name(i, "FULL_OPENCV", 1.0, c.width, c.height)
        k1, k2, p1, p2, k3 = c.dist
        pc.params = [c.K[0, 0], c.K[1, 1], c.K[0, 2] + 0.5, c.K[1, 2] + 0.5, k1, k2, p1, p2, k3, 0, 0, 0]
        rec.add_camera_with_trivial_rig(pc)
        rec.add_image_with_trivial_frame(pycolmap.Image(name=f"{n}.png", camera_id=i, image_id=i),
                                         pycolmap.Rigid3d(pycolmap.Rotation3d(Rotation.from_matrix(c.R).as_quat()), c.t))
    folder.mkdir()
    rec.write_text(str(folder))
    return folder


@pytest.mark.parametrize("fmt, write", [("colmap", _write_colmap), ("opencv", _write_opencv),
                                        ("metashape", _write_metashape), ("meshroom", _write_meshroom)])
def test_every_format_round_trips_to_the_same_pixels(tmp_path, demo, fmt, write):
    cams = _lensed(demo)
    src = write(cams, tmp_path / "src")
    out = tmp_path / "case.json"
    shutil.copy(DEMO / "body.ply", tmp_path / "body.ply")
    assert main(["import-cameras", fmt, str(src), "-o", str(out), "--body", str(tmp_path / "body.ply"),
                 "--clicks", str(DEMO / "case.json")]) == 0
    case = load_case(out)
    for n, c in cams.items():
        X = demo.body.V[::20]
        X = X[c.in_image(c.project(X)) & (c.depth(X) > 0)]  # points the photograph sees (far outside, a lens diverges)
        assert len(X) > 100
        assert np.abs(case.cameras[n].project(X) - c.project(X)).max() < 1e-6, (fmt, n)


def test_a_wrong_units_flag_is_refused_before_the_case_is_written(tmp_path, demo, capsys):
    """Trial 10: `--units m` on a millimetre body wrote a case that only `validate` then refused."""
    write_colmap_mm(demo, tmp_path / "sparse")
    out = tmp_path / "case.json"
    rc = main(["import-cameras", "colmap", str(tmp_path / "sparse"), "-o", str(out), "--scale", "0.001",
               "--body", str(DEMO / "body.ply"), "--units", "mm"])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "--units mm" in err[0] and "did you mean --units m" in err[0]
    assert not out.exists()
