"""Cameras of another tool -> a facelift case (``facelift import-cameras``), and the silhouette check.

The case written names the body, the template, the cameras (OpenCV
conventions, in the body's units after ``--scale`` / ``--transform``) and an
empty ``points_2d`` per camera for the clicks (or those of ``--clicks``).
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from facelift.errors import CameraFileError, InputError
from facelift.geometry.cameras import Camera, lens_fold, similarity, similarity_parts, transform_camera

__all__ = ["FORMATS", "read_cameras", "frame_matrix", "parse_transform", "case_document", "find_photo",
           "silhouette_agreement", "photo_foreground", "body_silhouette", "SilhouetteCheck", "MIN_IOU",
           "import_cameras", "check_silhouettes"]

#: below this intersection-over-union of body and photo silhouettes, import-cameras warns
MIN_IOU = 0.7
PHOTO_SUFFIXES = (".png", ".jpg", ".jpeg", ".tif", ".tiff", ".bmp", ".webp")


def _readers():
    from facelift.interop.colmap import read_colmap
    from facelift.interop.meshroom import read_meshroom
    from facelift.interop.metashape import read_metashape
    from facelift.interop.opencv import read_opencv

    return {"colmap": read_colmap, "opencv": read_opencv, "metashape": read_metashape, "meshroom": read_meshroom}


#: format name -> what PATH is
FORMATS = {
    "colmap": "a COLMAP sparse model folder (cameras/images .txt or .bin)",
    "opencv": "an OpenCV FileStorage .yml/.xml file, or a folder of them",
    "metashape": "an Agisoft Metashape camera .xml",
    "meshroom": "a Meshroom/AliceVision cameras.sfm",
}


def read_cameras(fmt: str, path) -> list[Camera]:
    """Cameras of ``path`` in format ``fmt`` (a key of :data:`FORMATS`), names unique."""
    readers = _readers()
    if fmt not in readers:
        raise InputError(f"import-cameras: unknown format '{fmt}' (one of {', '.join(readers)})")
    p = Path(path)
    if not p.exists():
        raise CameraFileError(f"{path}: no such file or folder")
    cams = readers[fmt](p)
    seen = {}
    for c in cams:
        if c.name in seen:
            raise CameraFileError(f"{p.name}: two cameras are named '{c.name}' (images '{seen[c.name]}' and "
                                  f"'{c.image}'): camera names are image file names without extension")
        seen[c.name] = c.image
        fold = lens_fold(c)
        if fold is not None:  # the case's loader refuses it too: say it here, before a case is written
            raise CameraFileError(f"{p.name}: camera '{c.name}': its lens model folds back inside the photograph "
                                  f"(two rays on one pixel, {fold:.2f} focal lengths from its centre)")
    return cams


def parse_transform(text: str) -> np.ndarray:
    """``--transform``: 16 numbers (row major, commas or spaces) or a JSON / text file holding them."""
    p = Path(text)
    src = text
    if p.is_file():
        src = p.read_text(encoding="utf-8", errors="replace")
    cleaned = src.replace("[", " ").replace("]", " ").replace(",", " ").replace(";", " ")
    try:
        vals = np.asarray([float(v) for v in cleaned.split()], float)
    except ValueError:
        raise InputError(f"--transform {text[:60]}: 16 numbers (a 4x4 matrix, row major) or a file of them") from None
    if vals.size != 16:
        raise InputError(f"--transform {text[:60]}: 16 numbers expected (a 4x4 matrix), got {vals.size}")
    M = vals.reshape(4, 4)
    try:
        similarity_parts(M)
    except ValueError as e:
        raise InputError(f"--transform: {e}") from None
    return M


def frame_matrix(*, scale: float = 1.0, transform=None) -> np.ndarray:
    """The similarity taking the tool's world into the body's: ``transform @ scale``."""
    if not (np.isfinite(scale) and scale > 0):
        raise InputError(f"--scale {scale:g}: must be a positive number")
    M = similarity(scale=scale)
    return M if transform is None else np.asarray(transform, float) @ M


def find_photo(photos: Path, cam: Camera) -> Path | None:
    """The photograph of ``cam`` in ``photos``: its image file name, else its name with a photo suffix."""
    if cam.image:
        for cand in (photos / cam.image, photos / Path(cam.image.replace("\\", "/")).name):
            if cand.is_file():
                return cand
    for suf in PHOTO_SUFFIXES:
        for cand in (photos / f"{cam.name}{suf}", photos / f"{cam.name}{suf.upper()}"):
            if cand.is_file():
                return cand
    return None


def _photo_size(path: Path) -> tuple[int, int]:
    from PIL import Image, UnidentifiedImageError

    try:
        with Image.open(path) as im:
            return im.size
    except (UnidentifiedImageError, OSError) as e:
        raise InputError(f"{path}: not an image facelift can read ({type(e).__name__})") from None


def _cam_json(c: Camera, image: str | None) -> dict:
    d = {"width": int(c.width), "height": int(c.height), "K": c.K.tolist(), "R": c.R.tolist(), "t": c.t.tolist()}
    if c.has_distortion:
        d["dist"] = c.dist.tolist()
    if image:
        d["image"] = image
    return d


def case_document(cams: list[Camera], *, case_path, body, units: str = "m", template: str = "makehuman",
                  photos=None, clicks: dict | None = None, notes: str | None = None) -> tuple[dict, list[str]]:
    """The case JSON document for ``cams`` (already in the body's frame) and the warnings to print.

    ``body`` and the photos are written relative to the case file's folder;
    ``clicks`` is a case document whose ``points_2d`` / ``points_3d`` / ``up``
    are carried over (clicks of cameras not imported are dropped, with a warning).
    """
    base = Path(case_path).resolve().parent
    warnings = []
    cameras = {}
    for c in cams:
        image = None
        if photos is not None:
            ph = find_photo(Path(photos), c)
            if ph is None:
                warnings.append(f"camera '{c.name}': no photograph in {photos} (looked for "
                                f"'{c.image or c.name + '.*'}'); the case names none")
            else:
                w, h = _photo_size(ph)
                if (w, h) != (c.width, c.height):
                    raise InputError(f"{ph}: the photo is {w}x{h} pixels but camera '{c.name}' is calibrated for "
                                     f"{c.width}x{c.height} (a resized or rotated photo?)")
                image = os.path.relpath(ph.resolve(), base)
        cameras[c.name] = _cam_json(c, image)
    doc = {"facelift_case": 1, "units": units, "body": os.path.relpath(Path(body).resolve(), base),
           "template": template, "cameras": cameras, "points_2d": {n: {} for n in cameras}}
    if clicks:
        p2 = clicks.get("points_2d", {}) or {}
        dropped = sorted(set(p2) - set(cameras))
        if dropped:
            warnings.append(f"--clicks: clicks of camera(s) not imported dropped: {', '.join(dropped)}")
        doc["points_2d"].update({n: v for n, v in p2.items() if n in cameras})
        for key in ("points_3d", "up"):
            if key in clicks:
                doc[key] = clicks[key]
    if notes:
        doc["notes"] = notes
    return doc, warnings


# ---------------------------------------------------------------- silhouette check

@dataclass(frozen=True)
class SilhouetteCheck:
    """How well the body's projection covers a photograph's foreground (both as binary masks)."""

    camera: str
    iou: float | None  # intersection over union; None when the photo's background cannot be told
    body_in_image: float  # fraction of body vertices in front of the camera that project inside the image
    photo_foreground: float | None  # fraction of the photo that is foreground

    def line(self) -> str:
        iou = "n/a (no uniform background)" if self.iou is None else f"{self.iou:.2f}"
        return f"camera '{self.camera}': silhouette IoU {iou}, body vertices in the image {self.body_in_image:.0%}"


def body_silhouette(V: np.ndarray, F: np.ndarray, cam: Camera) -> np.ndarray:
    """``(h, w)`` bool: pixels covered by the projected triangles (distortion included) of the mesh.

    Only triangles facing the camera are drawn (on a closed mesh they cover
    the silhouette), one ``cv2.fillConvexPoly`` each: a single ``fillPoly``
    call would fill overlapping triangles by the even-odd rule and leave holes.
    The loop runs once per camera at import, over ~half the faces (0.1 s for
    70k triangles).
    """
    mask = np.zeros((cam.height, cam.width), np.uint8)
    z = cam.depth(V)
    uv = cam.project(V)
    tri = uv[F]
    e1, e2 = tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0]
    area = e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0]  # image y is down: > 0 is clockwise on screen
    keep = (z[F] > 1e-9).all(axis=1) & (area != 0)
    centre = np.array([cam.width, cam.height]) / 2.0
    lim = 4.0 * max(cam.width, cam.height)
    keep &= (np.abs(tri - centre) < lim).all(axis=(1, 2))
    if not keep.any():
        return mask.astype(bool)
    # facing the camera: the projected winding of an outward-oriented triangle seen from outside
    Vc = cam.to_camera(V)
    n = np.cross(Vc[F[:, 1]] - Vc[F[:, 0]], Vc[F[:, 2]] - Vc[F[:, 0]])
    facing = np.einsum("ij,ij->i", n, Vc[F[:, 0]]) < 0
    shift = 4
    pts = np.round(tri[keep & facing] * (1 << shift)).astype(np.int32)  # pixel centres at integers, as facelift's
    for p in pts:
        cv2.fillConvexPoly(mask, p, 1, lineType=cv2.LINE_8, shift=shift)
    return mask.astype(bool)


def photo_foreground(img: np.ndarray, *, threshold: float = 30.0) -> np.ndarray | None:
    """``(h, w)`` bool foreground of a photo on a plain backdrop, or None when its border is not one colour.

    The backdrop colour is the median of the one-pixel border; a pixel is
    foreground when a channel differs from it by more than ``threshold``
    (0-255), then a 5x5 opening and closing.  Refuses (None) when less than
    half of the border is within ``threshold`` of the median.
    """
    a = np.asarray(img)
    if a.ndim == 2:
        a = a[..., None]
    a = a[..., :3].astype(np.int16)
    border = np.concatenate([a[0], a[-1], a[:, 0], a[:, -1]])
    bg = np.median(border, axis=0)
    if (np.abs(border - bg).max(axis=1) <= threshold).mean() < 0.5:
        return None
    fg = (np.abs(a - bg).max(axis=2) > threshold).astype(np.uint8)
    k = np.ones((5, 5), np.uint8)
    fg = cv2.morphologyEx(cv2.morphologyEx(fg, cv2.MORPH_OPEN, k), cv2.MORPH_CLOSE, k)
    return fg.astype(bool)


def silhouette_agreement(V: np.ndarray, F: np.ndarray, cam: Camera, photo: np.ndarray | None) -> SilhouetteCheck:
    """IoU of the body's projected silhouette and the photo's foreground (:func:`photo_foreground`).

    A body in the wrong units or frame projects off the person: small, large
    or shifted, and the IoU drops (a visual hull is a little larger than the
    person: about 0.9 on the synthetic captures).
    """
    V = np.asarray(V, float)
    z = cam.depth(V)
    front = z > 1e-9
    inside = float(cam.in_image(cam.project(V[front])).mean()) if front.any() else 0.0
    if photo is None:
        return SilhouetteCheck(cam.name, None, inside, None)
    fg = photo_foreground(photo)
    if fg is None:
        return SilhouetteCheck(cam.name, None, inside, None)
    body = body_silhouette(V, F, cam)
    union = np.logical_or(body, fg).sum()
    iou = float(np.logical_and(body, fg).sum() / union) if union else 0.0
    return SilhouetteCheck(cam.name, iou, inside, float(fg.mean()))


def check_silhouettes(body_V: np.ndarray, body_F: np.ndarray, cams: list[Camera], photos: dict) -> list[SilhouetteCheck]:
    """:func:`silhouette_agreement` of every camera; ``photos``: camera name -> image path (or absent)."""
    from PIL import Image

    out = []
    for c in cams:
        img = None
        if photos.get(c.name):
            with Image.open(photos[c.name]) as im:
                img = np.asarray(im.convert("RGB"))
        out.append(silhouette_agreement(body_V, body_F, c, img))
    return out


def _check_units(mesh, units: str, body) -> None:
    """The body must be a person's height in ``units`` (as :func:`facelift.io.case.load_case` checks it), before the
    case is written: a wrong ``--units`` made a case that only ``validate`` then refused."""
    from facelift.io.case import PLAUSIBLE_HEIGHT_M, UNITS

    if units not in UNITS or mesh.n_vertices == 0:
        return
    h = float((mesh.V.max(0) - mesh.V.min(0)).max()) * UNITS[units]
    lo, hi = PLAUSIBLE_HEIGHT_M
    if not lo <= h <= hi:
        fits = [u for u, s in UNITS.items() if lo <= h / UNITS[units] * s <= hi]
        hint = f"; did you mean --units {fits[0]}?" if fits else ""
        raise InputError(f"--units {units}: the body '{Path(body).name}' would be {h:.3g} m tall, not a person{hint}")


def import_cameras(fmt: str, path, output, *, body=None, photos=None, scale: float = 1.0, transform=None,
                   units: str = "m", template: str = "makehuman", clicks=None):
    """Read ``path`` (format ``fmt``), write the case ``output`` atomically; return what the CLI prints.

    Returns ``(output, cameras, warnings, checks)``: the cameras in the
    body's frame, warning lines, and one :class:`SilhouetteCheck` per camera
    when the body is given and readable (else an empty list).
    """
    from facelift.io.atomic import atomic_write_json
    from facelift.io.case import read_json_strict
    from facelift.io.meshes import read_mesh

    output = Path(output)
    if output.is_dir():
        raise InputError(f"-o {output}: is a folder; give the case file to write (case.json)")
    if not output.resolve().parent.is_dir():
        raise InputError(f"-o {output}: the folder {output.parent} does not exist")
    cams = read_cameras(fmt, path)
    M = frame_matrix(scale=scale, transform=transform)
    cams = [transform_camera(c, M) for c in cams]
    body_path = Path(body) if body is not None else output.parent / "body.ply"
    click_doc = read_json_strict(clicks) if clicks is not None else None
    doc, warns = case_document(cams, case_path=output, body=body_path, units=units, template=template,
                               photos=photos, clicks=click_doc,
                               notes=f"imported from {fmt} '{Path(path).name}' by facelift import-cameras")
    checks = []
    if body is None:
        warns.append(f"no --body: the case names '{doc['body']}'; put the body mesh there")
    elif not body_path.is_file():
        raise InputError(f"--body {body}: no such file")
    else:
        mesh = read_mesh(body_path, name=f"--body '{body}'")
        _check_units(mesh, units, body)
        base = output.resolve().parent
        imgs = {n: base / c["image"] for n, c in doc["cameras"].items() if "image" in c}
        checks = check_silhouettes(mesh.V, mesh.F, cams, imgs)
        for ch in checks:
            if ch.body_in_image < 0.05:
                warns.append(f"{ch.line()}: the body does not project into the image; check --scale, --transform "
                             "and the units")
            elif ch.iou is not None and ch.iou < MIN_IOU:
                warns.append(f"{ch.line()}: the body does not project onto the person (IoU below {MIN_IOU}); check "
                             "--scale, --transform and the units")
    atomic_write_json(output, doc)
    return output, cams, warns, checks
