"""Lens distortion for synthetic photographs (issue 16: "test with synthetic distorted photographs").

A real photograph is the ideal pinhole image warped by the lens: the pixel
``q`` of a camera with distortion ``[k1, k2, p1, p2, k3]`` (OpenCV's
Brown-Conrady model, :func:`facelift.geometry.cameras.distort_normalized`;
or its rational / thin-prism vector of 8 or 12 coefficients)
shows the scene point on the ray ``K^-1 q`` *undistorted*, i.e. the ideal
pixel ``K undistort(K^-1 q)``.  So a distorted photograph is made by

1. rendering the scene with a distortion-free camera of the same pose and
   focal lengths on a larger canvas (:func:`canvas_camera`: every ray the
   distorted image sees falls on it, barrel distortion looks further out
   than the image's border),
2. looking every pixel of the distorted image up on that canvas
   (:func:`distortion_maps`, :func:`distort_image`: ``cv2.remap``, bilinear
   for colours, nearest for depths),

which is how OpenCV's own ``initUndistortRectifyMap`` + ``remap`` pair works,
in the other direction (Bradski & Kaehler, *Learning OpenCV*, ch. 11).  The
maps invert the distortion with Newton's method
(:meth:`facelift.geometry.cameras.Camera.normalized`), so the true
projection ``Camera.project(X)`` of a point lands on the pixel that shows it
to well under a pixel.
"""

from __future__ import annotations

import math

import numpy as np

from facelift.errors import InputError
from facelift.geometry.cameras import Camera, canvas_maps, lens_fold, remap_to_distorted

__all__ = ["DISTORTION_PRESETS", "parse_distortion", "check_distortion", "canvas_camera", "distortion_maps",
           "distort_image"]

#: named distortions ``[k1, k2, p1, p2, k3]``: ``mild`` a portrait lens (under 1 px on the face of the
#: synthetic photographs, about 8 px in the corners); ``strong`` a wide zoom at its short end (about 5 px on
#: the face's outline, 60 px in the corners of a 1024 px photograph), with some decentring
DISTORTION_PRESETS = {
    "none": (0.0, 0.0, 0.0, 0.0, 0.0),
    "mild": (-0.05, 0.01, 0.0, 0.0, 0.0),
    "strong": (-0.35, 0.15, 0.002, -0.0015, 0.0),
    # a lens as OpenCV's CALIB_RATIONAL_MODEL fits one: large numerator and denominator terms that mostly cancel
    # (f = 1400 px on a 1024 px photograph: 1.35 px at 200 px from the centre, 62 px in the corners; strong: 1.7,
    # 84), one-to-one out to 79 degrees off the axis (the review's first choice folded back at 50: body parts
    # beside a face camera projected back into its photograph)
    "rational": (0.6, 0.2, 0.001, -0.001, 0.02, 0.9, 0.25, 0.03),
}
#: the largest canvas side, as a multiple of the photograph's (a lens that sees further out is refused)
MAX_CANVAS = 3.0


def parse_distortion(spec) -> np.ndarray:
    """Coefficients from ``"k1,k2,p1,p2[,k3[,k4,k5,k6[,s1,s2,s3,s4]]]"``, a preset name
    (:data:`DISTORTION_PRESETS`) or numbers: ``(5,)``, or OpenCV's ``(8,)`` / ``(12,)`` rational and thin-prism
    vector as given (:func:`facelift.geometry.cameras.lens_coefficients` keeps it).

    Raises
    ------
    InputError
        Not 4, 5, 8, 12 or 14 finite numbers (a tilt not 0), or an unknown preset.
    """
    if isinstance(spec, str):
        s = spec.strip()
        if s in DISTORTION_PRESETS:
            return np.array(DISTORTION_PRESETS[s], float)
        try:
            vals = [float(x) for x in s.split(",")]
        except ValueError:
            raise InputError(f"synth: --distortion '{spec}': k1,k2,p1,p2[,k3[,k4,k5,k6[,s1,s2,s3,s4]]] or one of "
                             f"{', '.join(DISTORTION_PRESETS)} expected") from None
    else:
        vals = [float(x) for x in np.asarray(spec, float).ravel()]
    if len(vals) not in (4, 5, 8, 12, 14) or not all(math.isfinite(v) for v in vals) or any(vals[12:]):
        raise InputError(f"synth: --distortion {spec!r}: 4, 5, 8, 12 or 14 finite coefficients "
                         "k1,k2,p1,p2[,k3[,k4,k5,k6[,s1,s2,s3,s4[,tau_x,tau_y]]]] expected (OpenCV's order; the tilt "
                         "tau_x, tau_y 0)")
    return np.array(vals + [0.0] * (5 - len(vals)), float) if len(vals) < 5 else np.array(vals[:12], float)


def _border(cam: Camera, step: int = 4) -> np.ndarray:
    """(n, 2) pixels along the image's border (every ``step`` pixels, corners included)."""
    w, h = cam.width, cam.height
    us = np.unique(np.r_[np.arange(0, w, step), w - 1]).astype(float)
    vs = np.unique(np.r_[np.arange(0, h, step), h - 1]).astype(float)
    return np.concatenate([np.c_[us, np.zeros_like(us)], np.c_[us, np.full_like(us, h - 1)],
                           np.c_[np.zeros_like(vs), vs], np.c_[np.full_like(vs, w - 1), vs]])


def check_distortion(cam: Camera) -> None:
    """Refuse (InputError) a distortion that is not one-to-one over ``cam``'s image.

    The Brown-Conrady polynomial folds back beyond some radius (``d r_d / d r
    <= 0``); a photograph whose corners lie beyond the fold cannot be made
    (two rays on one pixel): :func:`facelift.geometry.cameras.lens_fold`, along
    the rays of the image's diagonal and border, out to 10 % past the corners.
    """
    if lens_fold(cam) is not None:
        k = ", ".join(f"{v:g}" for v in cam.dist)
        raise InputError(f"synth: --distortion {k}: the lens model folds back inside camera '{cam.name}''s image "
                         "(two rays on one pixel); use smaller coefficients")


def canvas_camera(cam: Camera, *, pad: int = 3) -> Camera:
    """A distortion-free camera with ``cam``'s pose and focal lengths whose image holds every ray ``cam`` sees.

    Its principal point is shifted by the margin; ``pad`` pixels more on every side for the bilinear lookup.

    Raises
    ------
    InputError
        The canvas would be larger than :data:`MAX_CANVAS` times the photograph.
    """
    q = cam.undistort_pixels(_border(cam))
    lo = np.floor(q.min(0)) - pad
    hi = np.ceil(q.max(0)) + pad
    lo = np.minimum(lo, [-pad, -pad])
    hi = np.maximum(hi, [cam.width - 1 + pad, cam.height - 1 + pad])
    size = (hi - lo + 1).astype(int)
    if np.any(size > MAX_CANVAS * np.array([cam.width, cam.height])):
        raise InputError(f"synth: --distortion: camera '{cam.name}' would see a {size[0]}x{size[1]} px undistorted "
                         f"image (more than {MAX_CANVAS:g}x its own); use smaller coefficients")
    K = np.array(cam.K, float)
    K[0, 2] -= lo[0]
    K[1, 2] -= lo[1]
    return Camera(cam.name, K, cam.R, cam.t, int(size[0]), int(size[1]))


def distortion_maps(cam: Camera, canvas: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``(h, w)`` float32 canvas coordinates (x, y) that each pixel of ``cam``'s distorted image shows.

    ``map(q) = K_canvas undistort(K^-1 q)``: :func:`facelift.geometry.cameras.canvas_maps`.
    """
    return canvas_maps(cam, canvas)


def distort_image(img: np.ndarray, maps: tuple[np.ndarray, np.ndarray], *, nearest: bool = False) -> np.ndarray:
    """The distorted photograph from the canvas render ``img`` (``(H, W[, 3])``, uint8 or float32).

    Bilinear (colours) or nearest (``nearest=True``: depths, labels), the border replicated; the same dtype
    comes back (:func:`facelift.geometry.cameras.remap_to_distorted`).
    """
    return remap_to_distorted(img, maps, nearest=nearest)
