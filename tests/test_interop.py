"""Camera importers (facelift.interop): files written by the tools' own libraries (pycolmap, cv2.FileStorage)
or hand-made from the published formats, read back and compared by reprojection (1e-6 px)."""

from __future__ import annotations

import json
import struct
from pathlib import Path

import cv2
import numpy as np
import pytest

from facelift.errors import CameraFileError, InputError
from facelift.geometry.cameras import Camera, look_at, similarity, transform_camera
from facelift.interop.cases import (case_document, frame_matrix, parse_transform, photo_foreground,
                                    read_cameras, silhouette_agreement)
from facelift.interop.colmap import quaternion_to_rotation, read_colmap
from facelift.interop.meshroom import read_meshroom
from facelift.interop.metashape import read_metashape
from facelift.interop.opencv import read_opencv

TOL_PX = 1e-6
DIST = [0.08, -0.03, 0.0012, -0.0009, 0.01]


def rig(dist=DIST, skew=0.0):
    cams = []
    for k, az in enumerate((-40.0, 0.0, 35.0)):
        a = np.radians(az)
        eye = [2.0 * np.sin(a), 0.2 * k, -2.0 * np.cos(a)]
        c = look_at(f"cam{k}", eye, [0, 0.1, 0], [0, 1, 0], f=1500 + 40 * k, width=1200, height=900,
                    cx=590.3 + k, cy=455.7 - k, dist=dist)
        K = c.K.copy()
        K[1, 1] *= 1.01
        K[0, 1] = skew
        cams.append(Camera(name=c.name, K=K, R=c.R, t=c.t, width=c.width, height=c.height, dist=c.dist,
                           image=f"{c.name}.png"))
    return cams


def points(n=200, seed=0):
    return np.random.default_rng(seed).uniform(-0.4, 0.4, (n, 3))


def rotation_to_quaternion(R):
    """(w, x, y, z) of a rotation matrix (scipy, an independent conversion)."""
    from scipy.spatial.transform import Rotation

    x, y, z, w = Rotation.from_matrix(R).as_quat()
    return np.array([w, x, y, z])


# ---------------------------------------------------------------- COLMAP (pycolmap writes, facelift reads)

pycolmap = pytest.importorskip("pycolmap")


def colmap_model(tmp, cams, model="OPENCV", *, binary=False):
    rec = pycolmap.Reconstruction()
    for i, c in enumerate(cams, 1):
        pc = pycolmap.Camera.create_from_model_name(i, model, float(c.K[0, 0]), c.width, c.height)
        fx, fy, cx, cy = c.K[0, 0], c.K[1, 1], c.K[0, 2] + 0.5, c.K[1, 2] + 0.5
        k1, k2, p1, p2, k3, k4, k5, k6 = np.r_[c.dist, np.zeros(3)][:8]
        params = {"SIMPLE_PINHOLE": [fx, cx, cy], "PINHOLE": [fx, fy, cx, cy], "SIMPLE_RADIAL": [fx, cx, cy, k1],
                  "RADIAL": [fx, cx, cy, k1, k2], "OPENCV": [fx, fy, cx, cy, k1, k2, p1, p2],
                  "FULL_OPENCV": [fx, fy, cx, cy, k1, k2, p1, p2, k3, k4, k5, k6],
                  "OPENCV_FISHEYE": [fx, fy, cx, cy, k1, k2, 0, 0]}[model]
        pc.params = params
        rec.add_camera_with_trivial_rig(pc)
        img = pycolmap.Image(name=f"{c.name}.jpg", camera_id=i, image_id=i)
        rec.add_image_with_trivial_frame(img, pycolmap.Rigid3d(pycolmap.Rotation3d(rotation_to_quaternion(c.R)[[1, 2, 3, 0]]), c.t))
    out = Path(tmp) / ("bin" if binary else "txt")
    out.mkdir()
    (rec.write_binary if binary else rec.write_text)(str(out))
    return rec, out


@pytest.mark.parametrize("binary", [False, True], ids=["text", "binary"])
@pytest.mark.parametrize("model", ["SIMPLE_PINHOLE", "PINHOLE", "SIMPLE_RADIAL", "RADIAL", "OPENCV", "FULL_OPENCV"])
def test_colmap_reprojects_as_pycolmap(tmp_path, model, binary):
    rec, folder = colmap_model(tmp_path, rig(), model, binary=binary)
    got = read_colmap(folder)
    assert [c.name for c in got] == ["cam0", "cam1", "cam2"]
    X = points()
    for c in got:
        img = rec.find_image_with_name(f"{c.name}.jpg")
        Xc = np.array([img.cam_from_world() * x for x in X])
        ref = np.array(rec.camera(img.camera_id).img_from_cam(Xc)) - 0.5  # COLMAP pixel centres at +0.5
        err = np.abs(c.project(X) - ref).max()
        assert err < TOL_PX, (model, c.name, err)


RATIONAL = [0.9, -0.35, 0.001, -0.001, 0.02, 1.15, -0.2, 0.05]


@pytest.mark.parametrize("binary", [False, True], ids=["text", "binary"])
def test_colmap_full_opencv_rational_terms_reproject_as_pycolmap(tmp_path, binary):
    """FULL_OPENCV's k4..k6 (OpenCV's rational model) are taken, not refused: COLMAP's own projection agrees."""
    rec, folder = colmap_model(tmp_path, rig(dist=RATIONAL), "FULL_OPENCV", binary=binary)
    got = read_colmap(folder)
    X = points()
    for c in got:
        assert c.dist.shape == (8,) and np.array_equal(c.dist, RATIONAL)
        img = rec.find_image_with_name(f"{c.name}.jpg")
        ref = np.array(rec.camera(img.camera_id).img_from_cam(np.array([img.cam_from_world() * x for x in X]))) - 0.5
        assert np.abs(c.project(X) - ref).max() < TOL_PX


def test_colmap_quaternion_matches_pycolmap():
    q = np.array([0.3, -0.2, 0.5, 0.78])
    q /= np.linalg.norm(q)
    R = pycolmap.Rotation3d(q[[1, 2, 3, 0]]).matrix()
    assert np.abs(quaternion_to_rotation(q) - R).max() < 1e-12


def test_colmap_fisheye_is_refused_naming_file_and_camera(tmp_path):
    _, folder = colmap_model(tmp_path, rig(), "OPENCV_FISHEYE")
    with pytest.raises(CameraFileError, match=r"cameras\.txt:\d+: camera model OPENCV_FISHEYE is not supported"):
        read_colmap(folder)


def test_colmap_truncated_binary_is_one_line_error(tmp_path):
    _, folder = colmap_model(tmp_path, rig(), "OPENCV", binary=True)
    data = (folder / "images.bin").read_bytes()
    (folder / "images.bin").write_bytes(data[:40])
    with pytest.raises(CameraFileError, match=r"images\.bin: ends inside") as e:
        read_colmap(folder)
    assert "\n" not in str(e.value)


def test_colmap_bad_text_line_names_line(tmp_path):
    _, folder = colmap_model(tmp_path, rig(), "PINHOLE")
    txt = (folder / "cameras.txt").read_text().replace("PINHOLE 1200 900", "PINHOLE 1200 900 7", 1)
    (folder / "cameras.txt").write_text(txt)
    with pytest.raises(CameraFileError, match=r"cameras\.txt:4: camera model PINHOLE has 4 parameters"):
        read_colmap(folder)


# ---------------------------------------------------------------- OpenCV FileStorage (cv2 writes)

def write_fs(path, cams, *, per_key=False, rodrigues=True):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    for c in cams:
        if per_key:
            fs.startWriteStruct(c.name, cv2.FILE_NODE_MAP)
        fs.write("image_width", c.width)
        fs.write("image_height", c.height)
        fs.write("camera_matrix", np.array(c.K))
        fs.write("distortion_coefficients", np.array(c.dist).reshape(1, 5))
        if rodrigues:
            fs.write("rvec", cv2.Rodrigues(np.array(c.R))[0])
            fs.write("tvec", np.array(c.t).reshape(3, 1))
        else:
            fs.write("R", np.array(c.R))
            fs.write("T", np.array(c.t).reshape(3, 1))
        if per_key:
            fs.endWriteStruct()
    fs.release()


@pytest.mark.parametrize("suffix", [".yml", ".xml"])
@pytest.mark.parametrize("layout", ["folder", "keys", "R_T"])
def test_opencv_reprojects_as_cv2(tmp_path, suffix, layout):
    cams = rig()
    if layout == "folder":
        for c in cams:
            write_fs(tmp_path / f"{c.name}{suffix}", [c])
        got = read_opencv(tmp_path)
    else:
        write_fs(tmp_path / f"rig{suffix}", cams, per_key=True, rodrigues=layout == "keys")
        got = read_opencv(tmp_path / f"rig{suffix}")
    assert [c.name for c in got] == [c.name for c in cams]
    X = points()
    for c, ref in zip(got, cams):
        uv = cv2.projectPoints(X, cv2.Rodrigues(np.array(ref.R))[0], np.array(ref.t), np.array(ref.K),
                               np.array(ref.dist))[0].reshape(-1, 2)
        assert np.abs(c.project(X) - uv).max() < TOL_PX


def _opencv_file(path, c, dist):
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", c.width), fs.write("image_height", c.height), fs.write("camera_matrix", np.array(c.K))
    fs.write("distortion_coefficients", np.array(dist, float))
    fs.write("rvec", cv2.Rodrigues(np.array(c.R))[0]), fs.write("tvec", np.array(c.t))
    fs.release()


@pytest.mark.parametrize("n", [8, 12, 14])
def test_opencv_rational_and_thin_prism_models_project_as_cv2(tmp_path, n):
    """CALIB_RATIONAL_MODEL (8), CALIB_THIN_PRISM_MODEL (12) and a zero tilt (14) are read and project as
    ``cv2.projectPoints`` does with the same vector."""
    c = rig(dist=None)[1]
    dist = np.zeros(n)
    dist[:8] = RATIONAL
    if n >= 12:
        dist[8:12] = [0.002, -0.001, 0.0015, 0.0004]
    _opencv_file(tmp_path / "c.yml", c, dist)
    got = read_opencv(tmp_path / "c.yml")[0]
    assert got.dist.shape == ((8,) if n == 8 else (12,))
    X = points()
    X = X[c.depth(X) > 0]
    uv = cv2.projectPoints(X, cv2.Rodrigues(np.array(c.R))[0], np.array(c.t), np.array(c.K), dist)[0].reshape(-1, 2)
    assert np.abs(got.project(X) - uv).max() < TOL_PX
    assert np.abs(got.normalized(uv) - (c.to_camera(X)[:, :2] / c.depth(X)[:, None])).max() < 1e-9


def test_a_lens_that_folds_inside_the_photograph_is_refused_before_a_case_is_written(tmp_path):
    c = rig(dist=None)[0]
    _opencv_file(tmp_path / "c.yml", c, [-2.0, 0, 0, 0, 0])  # folds back at half the focal length
    with pytest.raises(CameraFileError, match=r"c\.yml: camera 'c': its lens model folds back inside the photograph"):
        read_cameras("opencv", tmp_path / "c.yml")


def test_opencv_tilt_refused_and_zero_extras_kept_short(tmp_path):
    c = rig(dist=None)[0]
    _opencv_file(tmp_path / "c.yml", c, [0.1, 0, 0, 0, 0, 0.2, 0, 0, 0, 0, 0, 0, 0.01, 0])
    with pytest.raises(CameraFileError, match=r"c\.yml: distortion_coefficients: the tilted-sensor terms"):
        read_opencv(tmp_path / "c.yml")
    _opencv_file(tmp_path / "c.yml", c, [0.1, 0.02, 0, 0, 0.003, 0, 0, 0])  # rational terms all zero
    got = read_opencv(tmp_path / "c.yml")[0]
    assert got.dist.shape == (5,) and np.array_equal(got.dist, [0.1, 0.02, 0, 0, 0.003])


def test_opencv_missing_extrinsics_named(tmp_path):
    fs = cv2.FileStorage(str(tmp_path / "c.yml"), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", 100), fs.write("image_height", 100), fs.write("camera_matrix", np.eye(3))
    fs.release()
    with pytest.raises(CameraFileError, match=r"c\.yml: missing the extrinsics"):
        read_opencv(tmp_path / "c.yml")


def test_opencv_garbage_is_one_line_error(tmp_path):
    (tmp_path / "c.yml").write_text("%YAML:1.0\n---\ncamera_matrix: [unclosed\n")
    with pytest.raises(CameraFileError, match=r"c\.yml") as e:
        read_opencv(tmp_path / "c.yml")
    assert "\n" not in str(e.value)


# ---------------------------------------------------------------- Metashape (hand-made from the manual)

def metashape_project(X_chunk, C2L, f, cx, cy, b1, b2, k, p, w, h):
    """Metashape Pro manual, appendix 'Camera models' (frame camera), in Metashape pixels."""
    L2C = np.linalg.inv(C2L)
    Xc = X_chunk @ L2C[:3, :3].T + L2C[:3, 3]
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    r2 = x * x + y * y
    rad = 1 + k[0] * r2 + k[1] * r2 ** 2 + k[2] * r2 ** 3 + k[3] * r2 ** 4
    xp = x * rad + p[0] * (r2 + 2 * x * x) + 2 * p[1] * x * y
    yp = y * rad + p[1] * (r2 + 2 * y * y) + 2 * p[0] * x * y
    return np.stack([w * 0.5 + cx + xp * f + xp * b1 + yp * b2, h * 0.5 + cy + yp * f], axis=1)


MS_CAL = dict(f=1510.2, cx=-7.3, cy=4.1, b1=2.5, b2=0.4, k=(0.07, -0.02, 0.004, 0.0), p=(0.0011, -0.0007))


def metashape_xml(path, poses, *, chunk=None, sensor_type="frame", k4=0.0):
    cal = MS_CAL
    s = [f'<?xml version="1.0" encoding="UTF-8"?>\n<document version="1.5.0">\n  <chunk label="Chunk 1" enabled="true">',
         f'    <sensors next_id="1">\n      <sensor id="0" label="Canon (50 mm)" type="{sensor_type}">',
         '        <resolution width="1200" height="900"/>\n        <property name="fixed" value="false"/>',
         '        <calibration type="frame" class="adjusted">\n          <resolution width="1200" height="900"/>',
         f'          <f>{cal["f"]!r}</f>\n          <cx>{cal["cx"]!r}</cx>\n          <cy>{cal["cy"]!r}</cy>',
         f'          <b1>{cal["b1"]!r}</b1>\n          <b2>{cal["b2"]!r}</b2>',
         f'          <k1>{cal["k"][0]!r}</k1>\n          <k2>{cal["k"][1]!r}</k2>\n          <k3>{cal["k"][2]!r}</k3>',
         (f'          <k4>{k4!r}</k4>' if k4 else ''),
         f'          <p1>{cal["p"][0]!r}</p1>\n          <p2>{cal["p"][1]!r}</p2>',
         '        </calibration>\n      </sensor>\n    </sensors>\n    <cameras next_id="3" next_group_id="0">']
    for i, (label, C2L) in enumerate(poses):
        if C2L is None:
            s.append(f'      <camera id="{i}" sensor_id="0" label="{label}"/>')
        else:
            s.append(f'      <camera id="{i}" sensor_id="0" label="{label}">\n        <transform>'
                     + " ".join(repr(float(v)) for v in C2L.ravel()) + '</transform>\n      </camera>')
    s.append('    </cameras>')
    if chunk is not None:
        sc, Q, T = chunk
        s.append('    <transform>\n      <rotation locked="false">' + " ".join(repr(float(v)) for v in Q.ravel())
                 + '</rotation>\n      <translation locked="false">' + " ".join(repr(float(v)) for v in T)
                 + f'</translation>\n      <scale locked="true">{sc!r}</scale>\n    </transform>')
    s.append('  </chunk>\n</document>\n')
    Path(path).write_text("\n".join(x for x in s if x))


def c2l(cam):
    M = np.eye(4)
    M[:3, :3] = cam.R.T
    M[:3, 3] = cam.center
    return M


@pytest.mark.parametrize("with_chunk", [False, True])
def test_metashape_reprojects_as_the_manual(tmp_path, with_chunk):
    cams = rig(dist=None)
    poses = [(f"{c.name}.JPG", c2l(c)) for c in cams]
    chunk = None
    if with_chunk:
        Q = cv2.Rodrigues(np.array([0.3, -1.1, 0.4]))[0]
        chunk = (2.5, Q, np.array([10.0, -4.0, 2.0]))
    metashape_xml(tmp_path / "cams.xml", poses + [("unaligned", None)], chunk=chunk)
    with pytest.warns(UserWarning, match="1 camera.*not aligned.*unaligned"):
        got = read_metashape(tmp_path / "cams.xml")
    assert [c.name for c in got] == ["cam0", "cam1", "cam2"]
    Xl = points()
    Xw = Xl if chunk is None else chunk[0] * Xl @ chunk[1].T + chunk[2]
    cal = MS_CAL
    for c, (_, C2L) in zip(got, poses):
        ref = metashape_project(Xl, C2L, cal["f"], cal["cx"], cal["cy"], cal["b1"], cal["b2"], cal["k"], cal["p"],
                                1200, 900) - 0.5  # Metashape pixel centres at +0.5
        assert np.abs(c.project(Xw) - ref).max() < TOL_PX


def test_metashape_refuses_k4_and_fisheye(tmp_path):
    c = rig(dist=None)[0]
    metashape_xml(tmp_path / "a.xml", [("a", c2l(c))], k4=0.001)
    with pytest.raises(CameraFileError, match=r"a\.xml: sensor 0\.calibration\.k4: non-zero"):
        read_metashape(tmp_path / "a.xml")
    metashape_xml(tmp_path / "b.xml", [("a", c2l(c))], sensor_type="fisheye")
    with pytest.raises(CameraFileError, match=r"b\.xml: sensor 0: sensor type 'fisheye'"):
        read_metashape(tmp_path / "b.xml")
    (tmp_path / "c.xml").write_text("<document><chunk><cameras>")
    with pytest.raises(CameraFileError, match=r"c\.xml: invalid XML"):
        read_metashape(tmp_path / "c.xml")


# ---------------------------------------------------------------- Meshroom (hand-made from AliceVision's source)

def alicevision_project(X, rot_colmajor, center, fx, fy, pp, params):
    """AliceVision: Pose3(R, c): x = R (X - c); DistortionBrown [k1, k2, k3, t1, t2]; pixel = f * xd + pp."""
    R = np.asarray(rot_colmajor, float).reshape(3, 3, order="F")
    Xc = (X - center) @ R.T
    x, y = Xc[:, 0] / Xc[:, 2], Xc[:, 1] / Xc[:, 2]
    k1, k2, k3, t1, t2 = params
    r2 = x * x + y * y
    kd = k1 * r2 + k2 * r2 ** 2 + k3 * r2 ** 3
    tx = t2 * (r2 + 2 * x * x) + 2 * t1 * x * y
    ty = t1 * (r2 + 2 * y * y) + 2 * t2 * x * y
    xd, yd = x + x * kd + tx, y + y * kd + ty
    return np.stack([fx * xd + pp[0], fy * yd + pp[1]], axis=1)


def meshroom_sfm(path, cams, *, version=("1", "2", "6"), kind="brown", params=(0.05, -0.01, 0.002, 0.0008, -0.0005)):
    views, intr, poses = [], [], []
    for i, c in enumerate(cams):
        views.append({"viewId": str(100 + i), "poseId": str(200 + i), "intrinsicId": "7",
                      "path": f"/data/shoot/{c.name}.JPG", "width": "1200", "height": "900", "metadata": {}})
        poses.append({"poseId": str(200 + i), "pose": {"transform": {
            "rotation": [repr(float(v)) for v in c.R.ravel(order="F")],
            "center": [repr(float(v)) for v in c.center]}, "locked": "1"}})
    views.append({"viewId": "999", "poseId": "999", "intrinsicId": "7", "path": "/data/shoot/lost.JPG"})
    intr.append({"intrinsicId": "7", "width": "1200", "height": "900", "sensorWidth": "36", "sensorHeight": "24",
                 "type": kind, "focalLength": repr(1500.0 * 36 / 1200), "pixelRatio": "1.02",
                 "principalPoint": ["-3.5", "2.25"], "distortionParams": [repr(v) for v in params]})
    Path(path).write_text(json.dumps({"version": list(version), "views": views, "intrinsics": intr, "poses": poses}))


def test_meshroom_reprojects_as_alicevision(tmp_path):
    cams = rig(dist=None)
    meshroom_sfm(tmp_path / "cameras.sfm", cams)
    with pytest.warns(UserWarning, match="1 view.*without a pose.*lost"):
        got = read_meshroom(tmp_path / "cameras.sfm")
    assert [c.name for c in got] == ["cam0", "cam1", "cam2"]
    X = points()
    fx = 1500.0
    for c, ref in zip(got, cams):
        uv = alicevision_project(X, ref.R.ravel(order="F"), ref.center, fx, fx * 1.02, (600 - 3.5, 450 + 2.25),
                                 (0.05, -0.01, 0.002, 0.0008, -0.0005))
        assert np.abs(c.project(X) - uv).max() < TOL_PX


def test_meshroom_refuses_fisheye_naming_field(tmp_path):
    meshroom_sfm(tmp_path / "cameras.sfm", rig(dist=None)[:1], kind="fisheye4", params=(0.1, 0, 0, 0))
    with pytest.raises(CameraFileError, match=r"cameras\.sfm: intrinsics\[7\]\.type: 'fisheye4' is not supported"):
        read_meshroom(tmp_path / "cameras.sfm")


# ---------------------------------------------------------------- frames, case documents, silhouettes

def test_transform_camera_keeps_pixels():
    c = rig()[0]
    M = similarity(scale=0.001, rotation=cv2.Rodrigues(np.array([0.2, 0.5, -0.3]))[0], translation=[1, 2, 3])
    X = points()
    Xb = 0.001 * X @ M[:3, :3].T / 0.001 + M[:3, 3]
    assert np.abs(transform_camera(c, M).project(Xb) - c.project(X)).max() < TOL_PX


def test_parse_transform_and_scale():
    M = parse_transform("1,0,0,0, 0,1,0,0, 0,0,1,0.5, 0,0,0,1")
    assert M[2, 3] == 0.5
    assert np.allclose(frame_matrix(scale=10, transform=M)[:3, :3], 10 * np.eye(3))
    with pytest.raises(InputError, match="16 numbers expected"):
        parse_transform("1,2,3")
    with pytest.raises(InputError, match="shears or scales unevenly"):
        parse_transform("2,0,0,0, 0,1,0,0, 0,0,1,0, 0,0,0,1")
    with pytest.raises(InputError, match="--scale"):
        frame_matrix(scale=-1)


def _unused_dup(tmp_path):
    cams = rig()
    for i, c in enumerate(cams):
        write_fs(tmp_path / f"c{i}.yml", [Camera(name="x", K=c.K, R=c.R, t=c.t, width=c.width, height=c.height)])
    with pytest.raises(CameraFileError, match="two cameras are named 'c0'|two cameras"):
        read_cameras("opencv", tmp_path)  # names come from the file stems: c0, c1, c2 are distinct


def test_metashape_old_photoscan_calibration_refused(tmp_path):
    c = rig(dist=None)[0]
    metashape_xml(tmp_path / "a.xml", [("a", c2l(c))])
    txt = (tmp_path / "a.xml").read_text().replace("<f>", "<fx>").replace("</f>", "</fx>")
    (tmp_path / "a.xml").write_text(txt)
    with pytest.raises(CameraFileError, match=r"a\.xml: sensor 0\.calibration: <fx>/<fy>"):
        read_metashape(tmp_path / "a.xml")


@pytest.mark.parametrize("binary", [False, True], ids=["text", "binary"])
def test_colmap_rig_images_carry_their_composed_pose(tmp_path, binary):
    """A two-camera rig (COLMAP >= 3.12 frames): each image's pose in images.* is cam_from_world, rig included."""
    rec = pycolmap.Reconstruction()
    for i in (1, 2):
        rec.add_camera(pycolmap.Camera.create_from_model_name(i, "PINHOLE", 1000.0, 640, 480))
    rig = pycolmap.Rig(rig_id=1)
    rig.add_ref_sensor(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, 1))
    q = np.array([0, 0.2, 0, 0.98]) / np.linalg.norm([0, 0.2, 0, 0.98])
    rig.add_sensor(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, 2),
                   pycolmap.Rigid3d(pycolmap.Rotation3d(q), np.array([0.3, 0, 0])))
    rec.add_rig(rig)
    frame = pycolmap.Frame(frame_id=1, rig_id=1)
    frame.rig_from_world = pycolmap.Rigid3d(pycolmap.Rotation3d(), np.array([0, 0, 3.0]))
    for i in (1, 2):
        frame.add_data_id(pycolmap.data_t(pycolmap.sensor_t(pycolmap.SensorType.CAMERA, i), i))
    rec.add_frame(frame)
    for i in (1, 2):
        im = pycolmap.Image(name=f"c{i}.png", camera_id=i, image_id=i)
        im.frame_id = 1
        rec.add_image(im)
    rec.register_frame(1)
    (tmp_path / "m").mkdir()
    (rec.write_binary if binary else rec.write_text)(str(tmp_path / "m"))
    X = points(50) * 0.5
    for c in read_colmap(tmp_path / "m"):
        img = rec.find_image_with_name(c.image)
        ref = np.array(rec.camera(img.camera_id).img_from_cam(np.array([img.cam_from_world() * x for x in X]))) - 0.5
        assert np.abs(c.project(X) - ref).max() < TOL_PX
