"""Photo-consistency of a texture on a held-out photograph, and its seams.

The textured result is rendered (unlit: the texture holds the photographed
radiance) from a camera whose photograph texturing did not use, and compared
with that photograph on the face: the pixels that see template faces,
eroded by ``erode`` pixels so that silhouettes, where a millimetre of shape
error moves the background in, do not count.  The held-out camera's own
exposure and white balance are unknown to the texture, so one gain per
channel (least squares on the face) is fitted before comparing, for every
method alike.  Scores: PSNR (dB) and mean SSIM (scikit-image, 7 x 7 windows,
colour) over the face pixels.
"""

from __future__ import annotations

import numpy as np
from scipy.ndimage import binary_erosion

from facelift.geometry.cameras import Camera, pinhole_canvas, remap_to_distorted
from facelift.texture.colour import sample_image
from facelift.texture.raster import Raster, canvas_map, raster_camera

__all__ = ["render_textured", "render_textured_depth", "render_vertex_colours", "face_mask", "photo_scores", "seam_edges", "region_scores"]


def render_textured(V: np.ndarray, F: np.ndarray, uv: np.ndarray, image: np.ndarray, camera: Camera, *,
                    background=(255, 255, 255)) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb (h, w, 3) uint8, face (h, w) int)``: the mesh with its texture (bilinear, unlit) through ``camera``
    (with its lens distortion: :func:`_distorted`)."""
    return render_textured_depth(V, F, uv, image, camera, background=background)[:2]


def render_textured_depth(V: np.ndarray, F: np.ndarray, uv: np.ndarray, image: np.ndarray, camera: Camera, *,
                          background=(255, 255, 255)) -> tuple[np.ndarray, np.ndarray, np.ndarray, Raster]:
    """``(rgb, face, depth (h, w) float32, raster)``: :func:`render_textured`, the camera depth it saw (``inf``
    where empty) and its visibility buffer on the pinhole canvas, so that the held-out scores, the per-vertex
    baseline (:func:`render_vertex_colours` ``raster=``) and the figures share one render of a camera."""
    pc, off = pinhole_canvas(camera)
    r = raster_camera(V, F, pc)
    rr, cc = np.nonzero(r.face >= 0)
    f = r.face[rr, cc]
    t = np.einsum("kj,kjd->kd", r.bary[rr, cc].astype(np.float64), np.asarray(uv)[f])
    S_h, S_w = image.shape[:2]
    col = sample_image(np.asarray(image, np.float32), np.stack([t[:, 0] * S_w - 0.5, (1.0 - t[:, 1]) * S_h - 0.5], 1))
    out = np.empty((pc.height, pc.width, 3), np.uint8)
    out[:] = np.asarray(background, np.uint8)
    out[rr, cc] = np.round(np.clip(col, 0, 255)).astype(np.uint8)
    maps = canvas_map(camera, off) if camera.has_distortion else None  # once for the three images
    rgb, face = _distorted(out, r.face, camera, maps, background)
    depth = r.depth if maps is None else remap_to_distorted(r.depth, maps, nearest=True, border_value=np.inf)
    return rgb, face, depth, r


def render_vertex_colours(V: np.ndarray, F: np.ndarray, colours: np.ndarray, camera: Camera, *,
                          background=(255, 255, 255), raster: Raster | None = None) -> tuple[np.ndarray, np.ndarray]:
    """``(rgb, face)``: the mesh with per-vertex colours (in [0, 1], interpolated, unlit) through ``camera``
    (``raster``: its visibility buffer on the pinhole canvas when already drawn, :func:`render_textured_depth`)."""
    pc, off = pinhole_canvas(camera)
    r = raster_camera(V, F, pc) if raster is None else raster
    rr, cc = np.nonzero(r.face >= 0)
    f = r.face[rr, cc]
    col = np.einsum("kj,kjc->kc", r.bary[rr, cc].astype(np.float64), np.asarray(colours)[np.asarray(F)[f]])
    out = np.empty((pc.height, pc.width, 3), np.uint8)
    out[:] = np.asarray(background, np.uint8)
    out[rr, cc] = np.round(np.clip(col, 0, 1) * 255).astype(np.uint8)
    return _distorted(out, r.face, camera, canvas_map(camera, off) if camera.has_distortion else None, background)


def _distorted(rgb: np.ndarray, face: np.ndarray, camera: Camera, maps, background):
    """A pinhole-canvas rendering as ``camera`` sees it: resampled through its lens distortion (``maps``:
    :func:`facelift.texture.raster.canvas_map`; colours bilinear, face ids nearest); as is without one."""
    if maps is None:
        return rgb, face
    bg = tuple(int(b) for b in np.broadcast_to(np.asarray(background), (3,)))
    return (remap_to_distorted(rgb, maps, border_value=bg),
            remap_to_distorted(face, maps, nearest=True, border_value=-1))


def face_mask(face_ids: np.ndarray, face_region: np.ndarray, *, erode: int = 3) -> np.ndarray:
    """``(h, w) bool``: pixels that see a face of ``face_region`` (m,) bool, eroded by ``erode`` pixels."""
    m = np.zeros(face_ids.shape, bool)
    hit = face_ids >= 0
    m[hit] = np.asarray(face_region, bool)[face_ids[hit]]
    return binary_erosion(m, iterations=int(erode)) if erode > 0 else m


def photo_scores(rendered: np.ndarray, photo: np.ndarray, mask: np.ndarray) -> dict:
    """PSNR (dB) and mean SSIM on ``mask`` after a per-channel gain fit of ``rendered`` to ``photo``."""
    from skimage.metrics import structural_similarity

    if mask.sum() < 50:
        return {"psnr_db": float("nan"), "ssim": float("nan"), "pixels": int(mask.sum())}
    a = rendered.astype(np.float64)
    b = photo.astype(np.float64)
    x, y = a[mask], b[mask]
    gain = (x * y).sum(0) / np.maximum((x * x).sum(0), 1e-12)
    a = np.clip(a * gain, 0, 255)
    mse = float(((a[mask] - y) ** 2).mean())
    psnr = 10 * np.log10(255.0 ** 2 / max(mse, 1e-12))
    rows, cols = np.nonzero(mask)
    r0, r1, c0, c1 = rows.min(), rows.max() + 1, cols.min(), cols.max() + 1
    _, smap = structural_similarity(a[r0:r1, c0:c1], b[r0:r1, c0:c1], channel_axis=2, data_range=255.0,
                                    full=True)
    ssim = float(smap.mean(axis=2)[mask[r0:r1, c0:c1]].mean())
    return {"psnr_db": round(float(psnr), 3), "ssim": round(ssim, 4), "pixels": int(mask.sum()),
            "gain": np.round(gain, 4).tolist()}


def seam_edges(F: np.ndarray, labels: np.ndarray, pairs: np.ndarray, region: np.ndarray | None = None) -> np.ndarray:
    """``(s, 2)`` face pairs across a seam (different views), both faces in ``region`` if given."""
    p = np.asarray(pairs)
    d = labels[p[:, 0]] != labels[p[:, 1]]
    if region is not None:
        d &= region[p[:, 0]] & region[p[:, 1]]
    return p[d]


def region_scores(rendered: np.ndarray, photo: np.ndarray, face_ids: np.ndarray, face_region: np.ndarray,
                  labels: np.ndarray, pairs: np.ndarray, *, erode: int = 3, band: int = 10, seam_px: int = 2) -> dict:
    """Where the held-out error is: PSNR and share of the squared error per region of the face mask.

    Regions (disjoint, covering :func:`face_mask`): ``band``, the pixels within
    ``band`` pixels of the mask's border (silhouettes and the face's edge, where
    shape errors move other surface in); ``seam``, the rest within ``seam_px``
    pixels of a face on a seam (adjacent faces of different views); and
    ``interior``, the rest.  The per-channel gain of :func:`photo_scores` is
    fitted on the whole mask first.

    Returns
    -------
    dict
        region -> ``{"psnr_db", "error_share", "pixels"}`` (and ``"all"``).
    """
    from scipy.ndimage import binary_dilation

    M = face_mask(face_ids, face_region, erode=erode)
    if M.sum() < 50:
        return {}
    border = M & ~binary_erosion(M, iterations=int(band))
    lab = np.asarray(labels)
    p = np.asarray(pairs)
    on_seam = np.zeros(len(lab), bool)
    d = lab[p[:, 0]] != lab[p[:, 1]]
    on_seam[p[d].ravel()] = True
    hit = face_ids >= 0
    sp = np.zeros(face_ids.shape, bool)
    sp[hit] = on_seam[face_ids[hit]]
    seam = binary_dilation(sp, iterations=int(seam_px)) & M & ~border
    a = rendered.astype(np.float64)
    b = photo.astype(np.float64)
    x, y = a[M], b[M]
    gain = (x * y).sum(0) / np.maximum((x * x).sum(0), 1e-12)
    e = ((np.clip(a * gain, 0, 255) - b) ** 2).mean(axis=2)
    total = float(e[M].sum())
    out = {}
    for name, m in (("all", M), ("band", border), ("seam", seam), ("interior", M & ~border & ~seam)):
        mse = float(e[m].mean()) if m.any() else float("nan")
        out[name] = {"psnr_db": round(10 * np.log10(255.0 ** 2 / max(mse, 1e-12)), 2) if m.any() else None,
                     "error_share": round(float(e[m].sum()) / max(total, 1e-12), 3), "pixels": int(m.sum())}
    return out
