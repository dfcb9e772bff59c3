"""Files of texturing: ``texture.json`` (extra and held-out photographs) in, textured OBJ + MTL + PNG out.

``texture.json`` sits beside ``case.json`` (``facelift synth`` writes one)::

    {"facelift_texture_cameras": 1, "units": "m",
     "cameras": {name: camera, ...},      # photographs used for texturing only (e.g. the VH ring)
     "holdout": {name: camera, ...}}      # photographs texturing must not use (for measuring it)

each camera as in ``case.json`` (``width``, ``height``, ``K``, ``R``, ``t`` in
the file's units, ``image`` relative to the file).  The case's own cameras
with an ``image`` are used for texturing too.

The textured OBJ keeps the result's vertices in their order (``v`` lines as
``result.ply``, so ``landmarks.json`` indices stay valid) and gives every
face corner its own texture coordinate (``f v/vt``); ``vt`` is ``u`` right,
``v`` up, as the MTL's ``map_Kd`` PNG is read by Blender, trimesh and others.
"""

from __future__ import annotations

import contextlib
import io
import json
import os
import threading
from pathlib import Path

import numpy as np

from facelift.errors import CaseError, InputError
from facelift.geometry.cameras import Camera
from facelift.geometry.units import UNITS
from facelift.io.atomic import atomic_write_bytes, atomic_write_text

__all__ = ["read_texture_cameras", "read_photo", "read_rgb", "decoded_photos", "write_textured_obj", "png_bytes",
           "unique_uv"]


def _camera(name: str, d: dict, scale: float, folder: Path, where: str) -> Camera:
    try:
        K = np.asarray(d["K"], float).reshape(3, 3)
        R = np.asarray(d["R"], float).reshape(3, 3)
        t = np.asarray(d["t"], float).reshape(3) * scale
        w, h = int(d["width"]), int(d["height"])
    except (KeyError, TypeError, ValueError) as e:
        raise CaseError(f"{where}: cameras.{name}: needs width, height, K (3x3), R (3x3) and t (3) ({e})") from None
    if not (np.isfinite(K).all() and np.isfinite(R).all() and np.isfinite(t).all()) or K[0, 0] <= 0 or K[1, 1] <= 0:
        raise CaseError(f"{where}: cameras.{name}: K, R, t must be finite with positive focal lengths")
    if np.abs(R.T @ R - np.eye(3)).max() > 1e-5:
        raise CaseError(f"{where}: cameras.{name}.R: not a rotation matrix")
    image = d.get("image")
    try:
        return Camera(name, K, R, t, w, h, dist=d.get("dist"), image=None if image is None else str(folder / image))
    except (TypeError, ValueError) as e:  # the distortion vector (lens_coefficients)
        raise CaseError(f"{where}: cameras.{name}.dist: {e}") from None


def read_texture_cameras(case_dir) -> tuple[list[Camera], list[Camera]]:
    """``(texturing cameras, held-out cameras)`` of ``case_dir/texture.json``; two empty lists without one."""
    path = Path(case_dir) / "texture.json"
    if not path.exists():
        return [], []
    try:
        doc = json.loads(path.read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise CaseError(f"{path}: cannot read ({e})") from None
    if not isinstance(doc, dict) or doc.get("facelift_texture_cameras") != 1:
        raise CaseError(f"{path}: not a texture.json (needs \"facelift_texture_cameras\": 1)")
    units = doc.get("units", "m")
    if units not in UNITS:
        raise CaseError(f"{path}: units must be one of {', '.join(UNITS)}, got {units!r}")
    scale = UNITS[units]
    out = []
    for key in ("cameras", "holdout"):
        cams = doc.get(key, {})
        if not isinstance(cams, dict):
            raise CaseError(f"{path}: {key} must be an object of cameras")
        out.append([_camera(n, c, scale, path.parent, str(path)) for n, c in sorted(cams.items())])
    return out[0], out[1]


#: the photographs decoded inside :func:`decoded_photos` (None outside): (path, mtime, size) -> (h, w, 3) uint8
_DECODED: dict | None = None
_DECODED_LOCK = threading.Lock()


@contextlib.contextmanager
def decoded_photos():
    """Within it, :func:`read_rgb` (and :func:`read_photo`) decode each image file once: ``facelift run``'s
    surgery (silhouette fit, stereo) and its report's photo figures read the same photographs (issue 12:
    4 x 1024^2 PNGs, 0.15 s of CPU decoded twice).  A file changed in between (its modification time or
    size) is decoded again.  The arrays are read-only; they are let go when the block ends.
    """
    global _DECODED
    with _DECODED_LOCK:
        outer, _DECODED = _DECODED, {}
    try:
        yield
    finally:
        with _DECODED_LOCK:
            _DECODED = outer


def read_rgb(path) -> np.ndarray:
    """``(h, w, 3) uint8``, read-only: the image file ``path`` in RGB (Pillow: any mode it reads; the alpha
    channel dropped), decoded once inside :func:`decoded_photos`.  Raises :class:`OSError` as Pillow does."""
    from PIL import Image

    memo = _DECODED
    key = None
    if memo is not None:
        st = os.stat(path)
        key = (os.fspath(path), st.st_mtime_ns, st.st_size)
        a = memo.get(key)
        if a is not None:
            return a
    with Image.open(path) as im:
        a = np.asarray(im.convert("RGB"))
    if a.flags.writeable:  # (Pillow's array interface gives a read-only view; kept so if that changes)
        a = a.copy()
        a.flags.writeable = False
    if memo is not None:
        memo[key] = a
    return a


def read_photo(camera: Camera) -> np.ndarray:
    """``(h, w, 3) uint8`` photograph of ``camera`` (its ``image``), checked against its size (:func:`read_rgb`)."""
    if camera.image is None:
        raise CaseError(f"camera {camera.name!r} has no image")
    try:
        a = read_rgb(camera.image)
    except OSError as e:
        raise CaseError(f"{camera.image}: cannot read the photograph of camera {camera.name!r} ({e})") from None
    if a.shape[:2] != (camera.height, camera.width):
        raise CaseError(f"{camera.image}: {a.shape[1]}x{a.shape[0]} pixels, camera {camera.name!r} says "
                        f"{camera.width}x{camera.height}")
    return a


def png_bytes(rgb: np.ndarray, *, compress_level: int = 3) -> bytes:
    """An RGB uint8 image encoded as PNG (deterministic: no timestamp)."""
    from PIL import Image

    a = np.asarray(rgb)
    if a.dtype != np.uint8:
        raise InputError(f"png: expected uint8, got {a.dtype}")
    buf = io.BytesIO()
    Image.fromarray(a).save(buf, format="PNG", compress_level=compress_level)
    return buf.getvalue()


def unique_uv(uv: np.ndarray, decimals: int = 6) -> tuple[np.ndarray, np.ndarray]:
    """``(vt (t, 2), inverse (k,))``: the distinct rows of ``uv`` (k, 2) rounded to ``decimals``, sorted, as
    ``np.unique(np.round(uv, decimals), axis=0, return_inverse=True)``.

    Texture coordinates in [0, 1] (with some margin) round to integers of at most ~2^20 at 6 decimals, so
    each row packs into one int64 key ``u * 2^31 + v`` in the same lexicographic order and a 1-D unique
    replaces the row-wise one (about 10x faster at 250k corners); other inputs take the row-wise path.
    """
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    q = np.round(uv, decimals)
    s = 10.0 ** decimals
    lim = 2.0 ** 30
    if len(q) and np.isfinite(q).all() and np.abs(q).max() * s < lim:
        iq = np.rint(q * s).astype(np.int64) + (1 << 30)  # non-negative, < 2^31
        keys, first, inv = np.unique(iq[:, 0] * (1 << 31) + iq[:, 1], return_index=True, return_inverse=True)
        return q[first], inv.ravel()
    vt, inv = np.unique(q, axis=0, return_inverse=True)
    return vt, inv.ravel()


def _rows(fmt: str, A: np.ndarray) -> str:
    """The lines ``np.savetxt(f, A, fmt=fmt)`` writes, by one ``%`` on the whole array (savetxt formats row by row
    in Python: 0.4 s for a 100k-face OBJ, this 5-10 times less; same text)."""
    A = np.asarray(A)
    if len(A) == 0:
        return ""
    return ((fmt + "\n") * len(A)) % tuple(A.ravel().tolist())


def write_textured_obj(path, V: np.ndarray, F: np.ndarray, uv: np.ndarray, image: np.ndarray, *,
                       material: str = "facelift_skin") -> list[Path]:
    """Write ``path`` (OBJ), ``path.with_suffix('.mtl')`` and ``path.with_suffix('.png')``, each atomically.

    Parameters
    ----------
    V : (n, 3) float
        Vertices in the output units (their order is kept).
    F : (m, 3) int
    uv : (m, 3, 2) float
        Texture coordinates of every face corner (``v`` up).
    image : (S, S, 3) uint8

    Returns
    -------
    list of Path
        The three files written.
    """
    path = Path(path)
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    uv = np.asarray(uv, dtype=np.float64).reshape(-1, 2)
    if uv.shape[0] != 3 * len(F):
        raise InputError(f"{path}: uv has {uv.shape[0]} corners, the mesh has {3 * len(F)}")
    vt, inv = unique_uv(uv)
    inv = inv.reshape(-1, 3)
    mtl, png = path.with_suffix(".mtl"), path.with_suffix(".png")
    lines = [f"# facelift textured result: {len(V)} vertices, {len(F)} faces", f"mtllib {mtl.name}", "o result"]
    body = io.StringIO()
    body.write(_rows("v %.9g %.9g %.9g", V))
    body.write(_rows("vt %.6f %.6f", vt))
    body.write(f"usemtl {material}\n")
    fi = np.stack([F[:, 0] + 1, inv[:, 0] + 1, F[:, 1] + 1, inv[:, 1] + 1, F[:, 2] + 1, inv[:, 2] + 1], axis=1)
    body.write(_rows("f %d/%d %d/%d %d/%d", fi))
    atomic_write_bytes(png, png_bytes(image))
    atomic_write_text(mtl, f"newmtl {material}\nKa 1 1 1\nKd 1 1 1\nKs 0 0 0\nd 1\nillum 1\nmap_Kd {png.name}\n")
    atomic_write_text(path, "\n".join(lines) + "\n" + body.getvalue())
    return [path, mtl, png]
