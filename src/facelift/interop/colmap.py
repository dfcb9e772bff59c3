"""COLMAP sparse models (``cameras.txt`` + ``images.txt``, or ``cameras.bin`` + ``images.bin``).

Conventions (COLMAP documentation, "Output format" and "Camera models"):

* ``images``: ``QW QX QY QZ TX TY TZ`` is ``cam_from_world``, a unit quaternion
  (Hamilton, w first) and a translation: ``x_cam = R(q) x_world + t``.  Camera
  axes x right, y down, z forward: OpenCV's, so ``R`` and ``t`` are taken as they are.
* Pixels: COLMAP's image origin is the top-left *corner* of the image; the
  centre of the top-left pixel is ``(0.5, 0.5)``.  facelift puts that centre at
  ``(0, 0)``, so the principal point becomes ``(cx - 0.5, cy - 0.5)``.
* Units: whatever the reconstruction's (arbitrary unless it was scaled);
  ``--scale`` / ``--transform`` bring it to the body's.
* Distortion models mapped to OpenCV's ``[k1, k2, p1, p2, k3[, k4, k5, k6]]``:
  SIMPLE_PINHOLE, PINHOLE (none), SIMPLE_RADIAL (``k -> k1``), RADIAL (``k1,
  k2``), OPENCV (``k1, k2, p1, p2``, the same formula), FULL_OPENCV (``k1, k2,
  p1, p2, k3, k4, k5, k6``: OpenCV's rational model, the same formula).
  Refused with a one-line error: the fisheye, FOV, thin-prism fisheye,
  division, EUCM and equirectangular models (undistort the images with
  ``colmap image_undistorter`` first).
* Names: the image name's file stem (``left/cam01.jpg`` -> ``cam01``).

Binary layout (``src/colmap/scene/reconstruction_io_binary.cc``): little endian;
``cameras.bin``: ``uint64 n``, then ``uint32 id, int32 model, uint64 width,
uint64 height, double params[k]``; ``images.bin``: ``uint64 n``, then ``uint32
id, double q[4], double t[3], uint32 camera_id, name NUL-terminated, uint64
m, m x (double x, double y, int64 point3D_id)``.
"""

from __future__ import annotations

import struct
from pathlib import Path

import numpy as np

from facelift.errors import CameraFileError
from facelift.geometry.cameras import Camera, lens_coefficients

__all__ = ["read_colmap", "quaternion_to_rotation", "MODELS"]

#: model id -> (name, number of parameters); pycolmap 4.2's table
MODELS = {
    0: ("SIMPLE_PINHOLE", 3), 1: ("PINHOLE", 4), 2: ("SIMPLE_RADIAL", 4), 3: ("RADIAL", 5), 4: ("OPENCV", 8),
    5: ("OPENCV_FISHEYE", 8), 6: ("FULL_OPENCV", 12), 7: ("FOV", 5), 8: ("SIMPLE_RADIAL_FISHEYE", 4),
    9: ("RADIAL_FISHEYE", 5), 10: ("THIN_PRISM_FISHEYE", 12), 11: ("RAD_TAN_THIN_PRISM_FISHEYE", 16),
    12: ("SIMPLE_DIVISION", 4), 13: ("DIVISION", 5), 14: ("SIMPLE_FISHEYE", 3), 15: ("FISHEYE", 4),
    16: ("EUCM", 6), 17: ("EQUIRECTANGULAR", 2),
}
_BY_NAME = {name: (mid, n) for mid, (name, n) in MODELS.items()}
#: COLMAP's pixel centre of the top-left pixel, minus facelift's
PIXEL_SHIFT = 0.5


def quaternion_to_rotation(q) -> np.ndarray:
    """``(3, 3)`` rotation of a Hamilton quaternion ``(w, x, y, z)`` (normalised first)."""
    w, x, y, z = np.asarray(q, float) / np.linalg.norm(q)
    return np.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)],
    ])


def intrinsics(model: str, params, where: str) -> tuple[np.ndarray, np.ndarray]:
    """``K`` (facelift's pixel origin) and OpenCV ``dist`` of a COLMAP camera model, or CameraFileError."""
    p = np.asarray(params, float)
    if model in ("SIMPLE_PINHOLE", "SIMPLE_RADIAL", "RADIAL"):
        fx = fy = p[0]
        cx, cy = p[1], p[2]
        k = p[3:]
        dist = [k[0] if len(k) > 0 else 0.0, k[1] if len(k) > 1 else 0.0, 0.0, 0.0, 0.0]
    elif model in ("PINHOLE", "OPENCV", "FULL_OPENCV"):
        fx, fy, cx, cy = p[:4]
        d = np.zeros(8)
        d[: len(p) - 4] = p[4:]
        dist = lens_coefficients(d)  # FULL_OPENCV's k4..k6: OpenCV's rational model
    else:
        raise CameraFileError(f"{where}: camera model {model} is not supported (facelift takes SIMPLE_PINHOLE, "
                              "PINHOLE, SIMPLE_RADIAL, RADIAL, OPENCV, FULL_OPENCV; undistort the images first)")
    if not np.all(np.isfinite(p)):
        raise CameraFileError(f"{where}: parameters must be finite numbers")
    K = np.array([[fx, 0.0, cx - PIXEL_SHIFT], [0.0, fy, cy - PIXEL_SHIFT], [0.0, 0.0, 1.0]])
    return K, np.asarray(dist, float)


def _data_lines(path: Path):
    """``(line number, text)`` of the non-comment lines (blank ones kept: an image's points line may be empty)."""
    try:
        text = path.read_text(encoding="utf-8")
    except UnicodeDecodeError:
        raise CameraFileError(f"{path}: not a text (UTF-8) file") from None
    lines = text.splitlines()
    return [(i + 1, ln) for i, ln in enumerate(lines) if not ln.lstrip().startswith("#")]


def _read_cameras_text(path: Path) -> dict:
    cams = {}
    for no, ln in _data_lines(path):
        if not ln.strip():
            continue
        f = ln.split()
        where = f"{path.name}:{no}"
        if len(f) < 4 or f[1] not in _BY_NAME:
            raise CameraFileError(f"{where}: expected 'CAMERA_ID MODEL WIDTH HEIGHT PARAMS...', got '{ln[:60]}'")
        n = _BY_NAME[f[1]][1]
        if len(f) != 4 + n:
            raise CameraFileError(f"{where}: camera model {f[1]} has {n} parameters, the line has {len(f) - 4}")
        try:
            cams[int(f[0])] = (f[1], int(f[2]), int(f[3]), [float(v) for v in f[4:]], where)
        except ValueError:
            raise CameraFileError(f"{where}: not a number in '{ln[:60]}'") from None
    return cams


def _read_images_text(path: Path) -> list:
    rows = _data_lines(path)
    out = []
    i = 0
    while i < len(rows):
        no, ln = rows[i]
        if not ln.strip():  # tolerate blank lines between records
            i += 1
            continue
        f = ln.split(maxsplit=9)
        where = f"{path.name}:{no}"
        if len(f) < 10:
            raise CameraFileError(f"{where}: expected 'IMAGE_ID QW QX QY QZ TX TY TZ CAMERA_ID NAME', got '{ln[:60]}'")
        try:
            q = [float(v) for v in f[1:5]]
            t = [float(v) for v in f[5:8]]
            cid = int(f[8])
        except ValueError:
            raise CameraFileError(f"{where}: not a number in '{ln[:60]}'") from None
        out.append((f[9].strip(), q, t, cid, where))
        i += 2  # the POINTS2D line follows, possibly empty
    return out


class _Reader:
    def __init__(self, path: Path):
        self.path, self.data, self.pos = path, path.read_bytes(), 0

    def take(self, fmt: str, what: str):
        size = struct.calcsize(fmt)
        if self.pos + size > len(self.data):
            raise CameraFileError(f"{self.path.name}: ends inside {what} (byte {self.pos}: truncated file?)")
        v = struct.unpack_from(fmt, self.data, self.pos)
        self.pos += size
        return v

    def name(self, what: str) -> str:
        end = self.data.find(b"\0", self.pos)
        if end < 0:
            raise CameraFileError(f"{self.path.name}: ends inside {what} (no NUL after the image name)")
        s = self.data[self.pos:end].decode("utf-8", errors="replace")
        self.pos = end + 1
        return s


def _read_cameras_binary(path: Path) -> dict:
    r = _Reader(path)
    (n,) = r.take("<Q", "the camera count")
    if n > 100_000:
        raise CameraFileError(f"{path.name}: claims {n} cameras (not a cameras.bin?)")
    cams = {}
    for k in range(n):
        cid, mid, w, h = r.take("<IiQQ", f"camera #{k}")
        if mid not in MODELS:
            raise CameraFileError(f"{path.name}: camera {cid}: unknown model id {mid}")
        name, npar = MODELS[mid]
        params = r.take(f"<{npar}d", f"camera {cid}'s parameters")
        cams[cid] = (name, int(w), int(h), list(params), f"{path.name}: camera {cid}")
    return cams


def _read_images_binary(path: Path) -> list:
    r = _Reader(path)
    (n,) = r.take("<Q", "the image count")
    if n > 1_000_000:
        raise CameraFileError(f"{path.name}: claims {n} images (not an images.bin?)")
    out = []
    for k in range(n):
        iid, qw, qx, qy, qz, tx, ty, tz, cid = r.take("<I4d3dI", f"image #{k}")
        name = r.name(f"image {iid}'s name")
        (m,) = r.take("<Q", f"image {iid}'s point count")
        r.take(f"<{24 * m}x", f"image {iid}'s points") if m else None
        out.append((name, [qw, qx, qy, qz], [tx, ty, tz], cid, f"{path.name}: image {iid} ('{name}')"))
    return out


def _model_files(path: Path) -> tuple[Path, Path, str]:
    path = Path(path)
    if path.is_file():
        path = path.parent
    if not path.is_dir():
        raise CameraFileError(f"{path}: no such COLMAP model folder")
    for ext, kind in ((".bin", "binary"), (".txt", "text")):
        c, i = path / f"cameras{ext}", path / f"images{ext}"
        if c.is_file() and i.is_file():
            return c, i, kind
    raise CameraFileError(f"{path}: not a COLMAP model (no cameras.txt + images.txt, nor cameras.bin + images.bin)")


def read_colmap(path) -> list[Camera]:
    """The registered images of a COLMAP sparse model folder (text or binary, found by file name) as cameras.

    ``path`` is the model folder (``sparse/0``) or a file in it.  Each
    camera's ``image`` is the image name as COLMAP stores it (relative to its
    image folder); the camera name is its stem.
    """
    cpath, ipath, kind = _model_files(path)
    cams = _read_cameras_text(cpath) if kind == "text" else _read_cameras_binary(cpath)
    images = _read_images_text(ipath) if kind == "text" else _read_images_binary(ipath)
    out = []
    for name, q, t, cid, where in images:
        if cid not in cams:
            raise CameraFileError(f"{where}: CAMERA_ID {cid} is not in {cpath.name}")
        model, w, h, params, cwhere = cams[cid]
        K, dist = intrinsics(model, params, cwhere)
        if not np.all(np.isfinite(q + t)) or np.linalg.norm(q) == 0:
            raise CameraFileError(f"{where}: the pose must be finite with a non-zero quaternion")
        out.append(Camera(name=Path(name).stem, K=K, R=quaternion_to_rotation(q), t=np.asarray(t, float),
                          width=w, height=h, dist=dist, image=name))
    return out
