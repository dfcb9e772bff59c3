"""Pictures of a texture, as image arrays (the report wires them in): renders beside the photographs, seams.

Both render the textured mesh unlit (:func:`facelift.texture.evaluate.render_textured`)
through the photographs' own cameras, so a picture and its photograph can be
compared pixel for pixel.
"""

from __future__ import annotations

import cv2
import numpy as np

from facelift.geometry.cameras import Camera
from facelift.texture.evaluate import render_textured, render_textured_depth
from facelift.texture.raster import pixels


__all__ = ["textured_views", "seam_picture"]


def _fit(img: np.ndarray, height: int) -> np.ndarray:
    h, w = img.shape[:2]
    return cv2.resize(img, (max(1, round(w * height / h)), height), interpolation=cv2.INTER_AREA)


def _crop_box(face: np.ndarray, pad: float = 0.08):
    """Bounding box of the covered pixels of a visibility buffer, padded, as slices."""
    rows, cols = np.nonzero(face >= 0)
    if len(rows) == 0:
        return slice(None), slice(None)
    h, w = face.shape
    pr, pc = int(pad * (np.ptp(rows) + 1)), int(pad * (np.ptp(cols) + 1))
    return (slice(max(0, rows.min() - pr), min(h, rows.max() + pr + 1)),
            slice(max(0, cols.min() - pc), min(w, cols.max() + pc + 1)))


def textured_views(V: np.ndarray, F: np.ndarray, uv: np.ndarray, image: np.ndarray, cameras: list[Camera],
                   photos: list, *, height: int = 384, crop: bool = True, rendered: dict | None = None) -> np.ndarray:
    """``(rows * height, 2 * w, 3) uint8``: for each camera, its photograph (left) beside the textured render (right).

    With ``crop`` both are cut to the render's bounding box (the mesh fills the picture).  ``rendered``: camera
    name -> ``(rgb, face, ...)`` of :func:`facelift.texture.evaluate.render_textured_depth` already made (the
    held-out camera's), not rendered again.
    """
    rows = []
    rendered = rendered or {}
    image = np.asarray(image, np.float32)  # once, not per render (a 4096^2 atlas: 200 MB of fresh pages each)
    for cam, ph in zip(cameras, photos):
        rgb, face = rendered[cam.name][:2] if cam.name in rendered else render_textured(V, F, uv, image, cam)
        sl = _crop_box(face) if crop else (slice(None), slice(None))
        a, b = _fit(np.asarray(ph)[sl], height), _fit(rgb[sl], height)
        rows.append(np.hstack([a, b]))
    if not rows:
        return np.zeros((height, 2 * height, 3), np.uint8)
    w = max(r.shape[1] for r in rows)
    out = np.full((height * len(rows), w, 3), 255, np.uint8)
    for i, r in enumerate(rows):
        out[i * height:(i + 1) * height, :r.shape[1]] = r
    return out


def seam_picture(V: np.ndarray, F: np.ndarray, uv: np.ndarray, image: np.ndarray, seams: np.ndarray,
                 camera: Camera, *, color=(255, 0, 0), crop: bool = True, rendered: tuple | None = None) -> np.ndarray:
    """``(h, w, 3) uint8``: the textured mesh through ``camera`` with its seam edges drawn where visible.

    Parameters
    ----------
    seams : (s, 2) int
        Face pairs across a seam (:func:`facelift.texture.evaluate.seam_edges`); each pair's shared edge is drawn.
    rendered : (rgb, face, depth, ...), optional
        :func:`facelift.texture.evaluate.render_textured_depth` of ``camera`` when already made (not changed).
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    rgb, face, depth = (rendered if rendered is not None else render_textured_depth(V, F, uv, image, camera))[:3]
    rgb = rgb.copy()  # the seams are drawn on it
    s = np.asarray(seams, dtype=np.int64).reshape(-1, 2)
    if len(s):
        a, b = F[s[:, 0]], F[s[:, 1]]
        shared = (a[:, :, None] == b[:, None, :]).any(axis=2)  # (s, 3) corners of a also in b
        two = shared.sum(axis=1) >= 2
        a, shared = a[two], shared[two]
        e0 = a[np.arange(len(a)), np.argmax(shared, axis=1)]
        shared[np.arange(len(a)), np.argmax(shared, axis=1)] = False
        e1 = a[np.arange(len(a)), np.argmax(shared, axis=1)]
        mid = 0.5 * (V[e0] + V[e1])
        p = pixels(camera, mid)
        z = camera.depth(mid)
        pi = np.round(p).astype(np.int64)
        pi[:, 0] = np.clip(pi[:, 0], 0, depth.shape[1] - 1)
        pi[:, 1] = np.clip(pi[:, 1], 0, depth.shape[0] - 1)
        ok = camera.in_image(p) & (z > 0)
        vis = np.zeros(len(mid), bool)
        vis[ok] = depth[pi[ok, 1], pi[ok, 0]] >= z[ok] * (1 - 0.003)
        P0, P1 = pixels(camera, V[e0[vis]]), pixels(camera, V[e1[vis]])
        for x0, y0, x1, y1 in np.hstack([P0, P1]).round().astype(np.int64):  # one line per visible seam edge
            cv2.line(rgb, (int(x0), int(y0)), (int(x1), int(y1)), color, 1, cv2.LINE_AA)
    sl = _crop_box(face) if crop else (slice(None), slice(None))
    return np.ascontiguousarray(rgb[sl])
