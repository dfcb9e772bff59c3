"""Which camera sees each face, and how well: the data term of view selection.

Waechter, Moehrle and Goesele 2014 ("Let there be color! Large-scale
texturing of 3D reconstructions", ECCV), section 3: a face can take its
texture from a view only where it is visible in it (here: depth-tested in the
renderer's exact depth, :mod:`facelift.texture.raster`), and views are
ranked by how much of the image the face covers.  Their data term integrates
the gradient magnitude over the projection (to avoid blurred images); our
photographs are sharp, so the term is the projected area in pixels, which
holds both the resolution (``f^2 / z^2``) and the viewing angle (``cos``):

    q(f, l) = area_px(f, l) * [centroid visible in l] * [cos(angle) > cos_min]

and the data cost ``D(f, l) = 1 - q(f, l) / max_l q(f, l)`` (0 for the best
view, 1 for a view that does not see the face at all).
"""

from __future__ import annotations

import cv2
import numpy as np

from facelift.geometry.cameras import Camera, pinhole_canvas
from facelift.geometry.mesh import face_normals
from facelift.texture.raster import project, raster_camera

__all__ = ["view_quality", "data_cost", "on_mask"]


def view_quality(V: np.ndarray, F: np.ndarray, cameras: list[Camera], *, max_angle_deg: float = 80.0,
                 depth_tol: float = 0.005, margin: float = 0.005, masks=None) -> tuple[np.ndarray, list]:
    """Visible projected area of every face in every camera.

    Parameters
    ----------
    V : (n, 3) float
    F : (m, 3) int
    cameras : list of Camera
        With lens distortion, areas and the image bounds are taken at the
        distorted projections (the photograph's pixels), and depth and
        silhouette tests in the rasterized pinhole canvas
        (:func:`facelift.geometry.cameras.pinhole_canvas`) at the pinhole ones.
    max_angle_deg : float
        Faces seen more obliquely than this take no texture from the view.
    depth_tol : float
        A face's centroid is visible when the rendered depth at its pixel is
        not nearer than its own depth by more than ``depth_tol`` times that depth.
    margin : float
        Faces whose centroid is within ``margin`` metres (at the mesh's median
        depth in the view, at least one pixel) of the mesh's own silhouette in
        a view take no texture from it: a visual hull is larger than the
        person, so near its silhouette it projects onto the background.
    masks : list of ((h, w) bool or None), optional, one per camera: the person in the photograph (keyed, or given
        with the case); a face with a corner on the backdrop takes no texture from that photograph (where the hull
        is looser than ``margin``, e.g. 12-14 mm voxels, its rim projects onto the backdrop beyond it)

    Returns
    -------
    q : (m, L) float
        Projected area in pixels where visible, else 0.
    rasters : list of :class:`~facelift.texture.raster.Raster`, one per camera (on its pinhole canvas)
    """
    V = np.asarray(V, dtype=np.float64)
    F = np.asarray(F, dtype=np.int64)
    N = face_normals(V, F)
    C = V[F].mean(axis=1)
    q = np.zeros((len(F), len(cameras)))
    rasters = []
    cos_min = np.cos(np.radians(max_angle_deg))
    for j, cam in enumerate(cameras):
        pc, _off = pinhole_canvas(cam)
        r = raster_camera(V, F, pc, barycentric=False)
        rasters.append(r)
        uv, _ = project(cam, V)
        P = uv[F]  # (m, 3, 2)
        e1, e2 = P[:, 1] - P[:, 0], P[:, 2] - P[:, 0]
        area = 0.5 * np.abs(e1[:, 0] * e2[:, 1] - e1[:, 1] * e2[:, 0])
        cuv, cz = project(pc, C)  # pinhole canvas pixels: where the raster holds the centroid
        Pf = P.reshape(-1, 2)
        inb = (Pf[:, 0] >= -0.5) & (Pf[:, 0] <= cam.width - 0.5) & (Pf[:, 1] >= -0.5) & (Pf[:, 1] <= cam.height - 0.5)
        inside = inb.reshape(-1, 3).all(axis=1) & (cz > 0)
        if masks is not None and masks[j] is not None:
            inside &= on_mask(masks[j], uv)[F].all(axis=1)
        # and on the canvas: far outside the field of view a lens polynomial folds points back into the image
        inside &= (cuv[:, 0] >= -0.5) & (cuv[:, 0] <= pc.width - 0.5) & (cuv[:, 1] >= -0.5) & (cuv[:, 1] <= pc.height - 0.5)
        ci0 = np.nan_to_num(cuv)
        ci = np.round(np.clip(ci0, -1, max(pc.width, pc.height) + 1)).astype(np.int64)
        ci[:, 0] = np.clip(ci[:, 0], 0, pc.width - 1)
        ci[:, 1] = np.clip(ci[:, 1], 0, pc.height - 1)
        zr = r.depth[ci[:, 1], ci[:, 0]]
        seen = inside & (zr >= cz * (1.0 - depth_tol))
        zin = cz[inside]
        px_per_m = float(cam.K[0, 0]) / float(np.median(zin)) if len(zin) else 0.0
        rad = max(1, int(round(margin * px_per_m)))
        core = cv2.erode((r.face >= 0).astype(np.uint8), np.ones((2 * rad + 1, 2 * rad + 1), np.uint8)) > 0
        seen &= core[ci[:, 1], ci[:, 0]]
        # a face the raster shows anywhere is seen too (its centroid may fall between pixels of another)
        shown = np.zeros(len(F), bool)
        ids = r.face[r.face >= 0]
        shown[ids] = True
        shown &= core[ci[:, 1], ci[:, 0]]
        view = cam.center - C
        view /= np.maximum(np.linalg.norm(view, axis=1, keepdims=True), 1e-300)
        facing = (N * view).sum(axis=1) > cos_min
        q[:, j] = np.where(inside & (seen | shown) & facing, area, 0.0)
    return q, rasters


def on_mask(mask: np.ndarray, uv: np.ndarray) -> np.ndarray:
    """``(n,)`` bool: the pixel positions ``uv`` (n, 2) that fall on ``mask`` (h, w) (nearest pixel; outside: False)."""
    mask = np.asarray(mask, dtype=bool)
    h, w = mask.shape
    p = np.round(np.nan_to_num(np.asarray(uv, dtype=np.float64), nan=-1.0)).astype(np.int64)
    ok = (p[:, 0] >= 0) & (p[:, 0] < w) & (p[:, 1] >= 0) & (p[:, 1] < h)
    out = np.zeros(len(p), bool)
    out[ok] = mask[p[ok, 1], p[ok, 0]]
    return out


def data_cost(q: np.ndarray) -> np.ndarray:
    """``(m, L)`` data cost ``1 - q / max_l q`` in [0, 1]; 1 where the view does not see the face, or none does."""
    best = q.max(axis=1, keepdims=True)
    with np.errstate(invalid="ignore", divide="ignore"):
        d = 1.0 - np.where(best > 0, q / best, 0.0)
    return d
