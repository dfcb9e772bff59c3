"""OpenCV ``FileStorage`` calibration files (YAML or XML, as written by ``cv2.FileStorage``).

One camera per file (its name: the file stem), or one per top-level map
(its name: the key); ``PATH`` is a file or a folder of ``.yml`` / ``.yaml``
/ ``.xml`` files.  The fields of a camera (the names of OpenCV's
``calibration.cpp`` sample, with the usual aliases):

==================  =========================================================
``camera_matrix``   3x3 ``K`` (aliases ``K``, ``cameraMatrix``, ``M``)
``distortion_coefficients``  ``[k1, k2, p1, p2[, k3[, k4, k5, k6[, s1..s4[, tau_x, tau_y]]]]]`` (aliases
                    ``dist_coeffs``, ``distCoeffs``, ``D``): the rational and thin-prism
                    models are used as OpenCV uses them; the tilt must be zero
``rvec``, ``tvec``  Rodrigues vector and translation, world -> camera (as
                    ``cv2.solvePnP`` / ``cv2.calibrateCamera`` give them), or
``R``, ``T``        3x3 rotation and translation, world -> camera (alias ``t``)
``image_width``,    image size in pixels (aliases ``width`` / ``height``, or
``image_height``    ``image_size: [w, h]``)
``image``           optional: the photograph's file name
==================  =========================================================

Conventions: OpenCV's, which are facelift's: ``x_cam = R x + t``, x right,
y down, z forward, pixel ``(0, 0)`` the centre of the top-left pixel.  Units:
those of the calibration target's square size (``--scale`` converts).  An
extrinsic missing is an error (facelift needs every camera in one frame).
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from facelift.errors import CameraFileError
from facelift.geometry.cameras import Camera, lens_coefficients

__all__ = ["read_opencv", "SUFFIXES"]

SUFFIXES = (".yml", ".yaml", ".xml", ".json")
_ALIASES = {
    "K": ("camera_matrix", "K", "cameraMatrix", "M", "intrinsic_matrix"),
    "dist": ("distortion_coefficients", "dist_coeffs", "distCoeffs", "D", "distortion"),
    "rvec": ("rvec", "rotation_vector"),
    "tvec": ("tvec", "translation_vector"),
    "R": ("R", "rotation_matrix", "rotation"),
    "T": ("T", "t", "translation"),
    "width": ("image_width", "width", "imageWidth"),
    "height": ("image_height", "height", "imageHeight"),
    "size": ("image_size", "imageSize"),
    "image": ("image", "image_name", "filename"),
}


def _get(node, key: str):
    """The first present alias of ``key`` under ``node``, or None."""
    for k in _ALIASES[key]:
        n = node.getNode(k)
        if not n.empty():
            return k, n
    return None, None


def _number_array(node, where: str, field: str) -> np.ndarray:
    if node.isSeq():
        vals = [node.at(i).real() for i in range(node.size())]
        return np.asarray(vals, float)
    m = node.mat()
    if m is None:
        if node.isReal() or node.isInt():
            return np.asarray([node.real()], float)
        raise CameraFileError(f"{where}: {field}: not a matrix or a list of numbers")
    return np.asarray(m, float)


def _camera_from_node(node, name: str, where: str) -> Camera:
    k, n = _get(node, "K")
    if n is None:
        raise CameraFileError(f"{where}: missing field 'camera_matrix' (or K, cameraMatrix)")
    K = _number_array(n, where, k)
    if K.size != 9:
        raise CameraFileError(f"{where}: {k}: a 3x3 matrix expected, got {K.size} numbers")
    K = K.reshape(3, 3)
    if K[0, 1] != 0 or K[1, 0] != 0 or np.any(K[2] != [0, 0, 1]):
        raise CameraFileError(f"{where}: {k}: must be [[fx, 0, cx], [0, fy, cy], [0, 0, 1]] (OpenCV ignores a skew "
                              f"K[0][1] = {K[0, 1]:g}, so facelift refuses it)")
    dist = np.zeros(5)
    k, n = _get(node, "dist")
    if n is not None:
        d = _number_array(n, where, k).ravel()
        try:
            dist = lens_coefficients(d)
        except ValueError as e:
            raise CameraFileError(f"{where}: {k}: {e}") from None
    kr, rv = _get(node, "rvec")
    kR, Rn = _get(node, "R")
    if rv is not None:
        r = _number_array(rv, where, kr).ravel()
        if r.size != 3:
            raise CameraFileError(f"{where}: {kr}: a Rodrigues vector has 3 numbers, not {r.size}")
        R = cv2.Rodrigues(r.reshape(3, 1))[0]
        kt, tn = _get(node, "tvec")
    elif Rn is not None:
        R = _number_array(Rn, where, kR)
        if R.size == 3:
            R = cv2.Rodrigues(R.reshape(3, 1))[0]
        elif R.size != 9:
            raise CameraFileError(f"{where}: {kR}: a 3x3 rotation (or a Rodrigues vector) expected")
        R = R.reshape(3, 3)
        kt, tn = _get(node, "T")
    else:
        raise CameraFileError(f"{where}: missing the extrinsics: 'rvec' + 'tvec' or 'R' + 'T' (world -> camera)")
    if tn is None:
        raise CameraFileError(f"{where}: missing field '{'tvec' if rv is not None else 'T'}' (world -> camera translation)")
    t = _number_array(tn, where, kt).ravel()
    if t.size != 3:
        raise CameraFileError(f"{where}: {kt}: a translation has 3 numbers, not {t.size}")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-5 or np.linalg.det(R) < 0:
        raise CameraFileError(f"{where}: {kR or kr}: not a rotation matrix")
    kw, wn = _get(node, "width")
    kh, hn = _get(node, "height")
    if wn is not None and hn is not None:
        w, h = int(wn.real()), int(hn.real())
    else:
        ks, sn = _get(node, "size")
        if sn is None:
            raise CameraFileError(f"{where}: missing field 'image_width' / 'image_height' (or image_size)")
        size = _number_array(sn, where, ks).ravel()
        if size.size != 2:
            raise CameraFileError(f"{where}: {ks}: [width, height] expected")
        w, h = int(size[0]), int(size[1])
    if w <= 0 or h <= 0:
        raise CameraFileError(f"{where}: the image size {w}x{h} is not positive")
    for arr, fld in ((K, "camera_matrix"), (dist, "distortion_coefficients"), (t, "tvec")):
        if not np.all(np.isfinite(arr)):
            raise CameraFileError(f"{where}: {fld}: must be finite numbers")
    _, im = _get(node, "image")
    image = im.string() if im is not None and im.isString() else None
    if image:
        name = Path(image).stem
    return Camera(name=name, K=K, R=R, t=t, width=w, height=h, dist=dist, image=image or None)


def _is_camera(node) -> bool:
    return _get(node, "K")[1] is not None


def _read_file(path: Path) -> list[Camera]:
    try:
        fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    except (cv2.error, SystemError) as e:  # cv2 raises SystemError wrapping its parse error
        err = e.__cause__ or e.__context__ or e
        lines = [ln for ln in str(err).strip().splitlines() if ln.strip()]
        msg = lines[-1].strip() if lines else "unreadable"
        msg = msg.split(" error: ", 1)[-1].split(" in function")[0][:120]
        raise CameraFileError(f"{path.name}: not an OpenCV FileStorage file ({msg})") from None
    try:
        if not fs.isOpened():
            raise CameraFileError(f"{path.name}: cannot be opened as an OpenCV FileStorage file")
        root = fs.root()
        if _is_camera(root):
            return [_camera_from_node(root, path.stem, path.name)]
        out = []
        for key in root.keys():
            node = root.getNode(key)
            if node.isMap() and _is_camera(node):
                out.append(_camera_from_node(node, key, f"{path.name}: {key}"))
        if not out:
            raise CameraFileError(f"{path.name}: no camera in it (no 'camera_matrix' at the top level or in a map)")
        return out
    finally:
        fs.release()


def read_opencv(path) -> list[Camera]:
    """Cameras from one FileStorage file or from every ``.yml``/``.yaml``/``.xml``/``.json`` file of a folder."""
    path = Path(path)
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() in SUFFIXES and p.is_file())
        if not files:
            raise CameraFileError(f"{path}: no .yml, .yaml, .xml or .json calibration file in the folder")
        return [c for f in files for c in _read_file(f)]
    if not path.is_file():
        raise CameraFileError(f"{path}: no such file")
    return _read_file(path)
