"""Calibrated pinhole cameras with OpenCV conventions, and the one lens model of the package.

``x_cam = R @ x_world + t``; camera axes x right, y down, z forward; pixel
``(0, 0)`` is the centre of the top-left pixel; distortion ``[k1, k2, p1, p2, k3]``
(Brown-Conrady, as ``cv2.projectPoints``), or OpenCV's longer vectors: 8 coefficients
add the rational model's denominator ``k4, k5, k6`` (``CALIB_RATIONAL_MODEL``), 12 add the
thin-prism terms ``s1..s4`` (``CALIB_THIN_PRISM_MODEL``); OpenCV's 14-coefficient tilted
sensor (``tau_x, tau_y``) is taken only with its tilt zero (:func:`lens_coefficients`).

Lens distortion lives here only (capture, texture, detection and
triangulation call it): :func:`distort_normalized` and its inverse
:func:`undistort_normalized`; in pixels :meth:`Camera.project` (world ->
distorted pixels), :meth:`Camera.normalized` / :meth:`Camera.undistort_pixels`
(distorted -> ideal) and :func:`distort_pixels` (ideal -> distorted).  A
rasterizer draws straight edges, so an image through the lens is made on the
camera's ideal pinhole *canvas*, large enough to hold every ray the
photograph sees (:func:`pinhole_canvas`), and resampled at each photograph
pixel's undistorted position, ``map(q) = K_canvas undistort(K^-1 q)``
(:func:`canvas_maps`, :func:`remap_to_distorted`), which is OpenCV's
``initUndistortRectifyMap`` + ``remap`` pair in the other direction
(Bradski and Kaehler, *Learning OpenCV*, ch. 11).
"""

from __future__ import annotations

import functools
from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Camera", "look_at", "lens_coefficients", "lens_fold", "LENS_SIZES", "distort_normalized", "undistort_normalized", "distort_pixels", "pinhole_canvas",
           "fold_radii", "beyond_fold",
           "canvas_maps", "remap_to_distorted", "transform_camera", "similarity", "similarity_parts"]


#: how many coefficients OpenCV's distortion vector may have (``cv2.projectPoints``: 4, 5, 8, 12 or 14)
LENS_SIZES = (4, 5, 8, 12, 14)


def lens_coefficients(dist) -> np.ndarray:
    """The distortion a :class:`Camera` keeps: ``(5,)`` ``[k1, k2, p1, p2, k3]`` when every term past ``k3`` is
    zero (the Brown-Conrady model, the same numbers bit for bit), else OpenCV's ``(8,)`` ``[k1, k2, p1, p2, k3, k4,
    k5, k6]`` (the rational model) or, with thin-prism terms, ``(12,)`` ``[.., s1, s2, s3, s4]``.

    Raises ValueError (the loaders name the field) for a length not in :data:`LENS_SIZES` (and not 0) or a
    non-zero tilt ``tau_x, tau_y`` (coefficients 13-14: a tilted sensor, Scheimpflug optics).
    """
    d = np.zeros(5) if dist is None else np.asarray(dist, float).ravel()
    if d.size and d.size not in LENS_SIZES:
        raise ValueError(f"OpenCV's distortion has 4, 5, 8, 12 or 14 coefficients, not {d.size}")
    if d.size == 14 and np.any(d[12:] != 0):
        raise ValueError("the tilted-sensor terms tau_x, tau_y (coefficients 13-14) are not supported: they must be 0")
    if d.size <= 5 or not np.any(d[5:] != 0):
        out = np.zeros(5)
        out[: min(5, d.size)] = d[:5]
        return out
    out = np.zeros(12)
    out[: min(12, d.size)] = d[:12]
    return out if np.any(out[8:] != 0) else out[:8]


def _ro(a, shape, dtype=np.float64):
    a = np.array(a, dtype=dtype, copy=True).reshape(shape)
    a.setflags(write=False)
    return a


@dataclass(frozen=True)
class Camera:
    """One calibrated view.

    Attributes
    ----------
    name : str
    K : (3, 3) float, intrinsics ``[[fx, s, cx], [0, fy, cy], [0, 0, 1]]``
    R : (3, 3) float, world -> camera rotation
    t : (3,) float, world -> camera translation (case units converted to metres)
    width, height : int, image size in pixels
    dist : (5,) float ``[k1, k2, p1, p2, k3]``, or (8,) ``[.., k4, k5, k6]`` / (12,) ``[.., s1, s2, s3, s4]`` when
        the rational or thin-prism terms are not zero (:func:`lens_coefficients`)
    image : str or None, path of the photograph
    """

    name: str
    K: np.ndarray
    R: np.ndarray
    t: np.ndarray
    width: int
    height: int
    dist: np.ndarray = None  # type: ignore[assignment]
    image: str | None = None

    def __post_init__(self):
        object.__setattr__(self, "K", _ro(self.K, (3, 3)))
        object.__setattr__(self, "R", _ro(self.R, (3, 3)))
        object.__setattr__(self, "t", _ro(self.t, (3,)))
        d = lens_coefficients(self.dist)
        object.__setattr__(self, "dist", _ro(d, d.shape))

    # -- geometry ---------------------------------------------------------
    @property
    def center(self) -> np.ndarray:
        """Optical centre in world coordinates, ``-R^T t``."""
        return -self.R.T @ self.t

    @property
    def P(self) -> np.ndarray:
        """``(3, 4)`` projection matrix ``K [R | t]`` (ignores distortion)."""
        return self.K @ np.hstack([self.R, self.t[:, None]])

    @property
    def has_distortion(self) -> bool:
        return bool(np.any(self.dist != 0))

    def to_camera(self, X: np.ndarray) -> np.ndarray:
        """``(n, 3)`` world points -> camera coordinates."""
        return np.asarray(X, float) @ self.R.T + self.t

    def depth(self, X: np.ndarray) -> np.ndarray:
        """``(n,)`` z in camera coordinates (positive in front)."""
        return self.to_camera(X)[:, 2]

    def distort(self, xn: np.ndarray) -> np.ndarray:
        """Apply the distortion model to ``(n, 2)`` normalised image coordinates."""
        return distort_normalized(xn, self.dist)

    def project(self, X: np.ndarray) -> np.ndarray:
        """``(n, 3)`` world points -> ``(n, 2)`` pixels, with distortion."""
        return self._pixels(self.to_camera(np.atleast_2d(X)))

    def project_depth(self, X: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """``(uv (n, 2), z (n,))``: :meth:`project` and :meth:`depth` of ``(n, 3)`` world points from one
        transform to camera coordinates (the same numbers as the two calls, bit for bit)."""
        Xc = self.to_camera(np.atleast_2d(X))
        return self._pixels(Xc), Xc[:, 2]

    def _pixels(self, Xc: np.ndarray) -> np.ndarray:
        """``(n, 2)`` pixels of ``(n, 3)`` camera coordinates, with distortion.

        A point beyond the lens's fold (:func:`beyond_fold`: so far off the axis that the model's distorted radius
        has stopped growing, where a polynomial lens would bring it back into the photograph as a ghost) is put
        :data:`FOLD_FAR` focal lengths out along its own direction: outside the photograph, finite.
        """
        xn = Xc[:, :2] / Xc[:, 2:3]
        if self.has_distortion:
            far = beyond_fold(xn, self.dist)
            xd = self.distort(xn)
            if far is not None:
                xd[far] = _far_out(xn[far])
            xn = xd
        K = self.K
        u = K[0, 0] * xn[:, 0] + K[0, 1] * xn[:, 1] + K[0, 2]
        v = K[1, 1] * xn[:, 1] + K[1, 2]
        return np.stack([u, v], axis=1)

    def normalized(self, uv: np.ndarray) -> np.ndarray:
        """``(n, 2)`` pixels -> undistorted normalised coordinates (``z = 1`` rays).

        OpenCV's iterative inverse of the distortion model (``cv2.undistortPoints``),
        polished by Newton steps (:func:`undistort_normalized`) so that
        re-distorting the result gives the click back to ~1e-12 of a pixel.
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        K = self.K
        y = (uv[:, 1] - K[1, 2]) / K[1, 1]
        x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
        xd = np.stack([x, y], axis=1)
        if not self.has_distortion:
            return xd
        start = cv2.undistortPoints(
            uv.reshape(-1, 1, 2), np.ascontiguousarray(self.K), np.ascontiguousarray(self.dist),
            R=np.eye(3), P=np.eye(3),
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15),
        ).reshape(-1, 2)
        return undistort_normalized(xd, self.dist, start=start)

    def undistort_pixels(self, uv: np.ndarray) -> np.ndarray:
        """Pixels -> the pixels an ideal (distortion-free) camera with the same K would see."""
        xn = self.normalized(uv)
        K = self.K
        return np.stack([K[0, 0] * xn[:, 0] + K[0, 1] * xn[:, 1] + K[0, 2], K[1, 1] * xn[:, 1] + K[1, 2]], axis=1)

    def in_image(self, uv: np.ndarray, margin: float = 0.0) -> np.ndarray:
        uv = np.asarray(uv, float).reshape(-1, 2)
        return ((uv[:, 0] >= -0.5 - margin) & (uv[:, 0] <= self.width - 0.5 + margin)
                & (uv[:, 1] >= -0.5 - margin) & (uv[:, 1] <= self.height - 0.5 + margin))


def look_at(name: str, eye, target, up, *, f: float, width: int, height: int,
            cx: float | None = None, cy: float | None = None, dist=None) -> Camera:
    """A camera at ``eye`` looking at ``target`` with image-up along ``up`` (world).

    ``f`` is the focal length in pixels; the principal point defaults to the
    image centre ``((width - 1) / 2, (height - 1) / 2)`` (pixel centres at integers).
    """
    eye = np.asarray(eye, float)
    z = np.asarray(target, float) - eye
    z /= np.linalg.norm(z)
    x = np.cross(-np.asarray(up, float), z)  # camera x = y_down x z
    n = np.linalg.norm(x)
    if n < 1e-12:
        raise ValueError("look_at: up is parallel to the viewing direction")
    x /= n
    y = np.cross(z, x)
    R = np.stack([x, y, z])
    t = -R @ eye
    cx = (width - 1) / 2.0 if cx is None else cx
    cy = (height - 1) / 2.0 if cy is None else cy
    K = np.array([[f, 0, cx], [0, f, cy], [0, 0, 1.0]])
    return Camera(name=name, K=K, R=R, t=t, width=width, height=height, dist=dist)


# ---------------------------------------------------------------- distortion

def _distort_jacobian(xn: np.ndarray, dist) -> tuple[np.ndarray, np.ndarray]:
    """Distorted ``(n, 2)`` points and the ``(n, 2, 2)`` Jacobian of the Brown-Conrady map at ``xn``
    (OpenCV's rational and thin-prism model when ``dist`` has more than five coefficients)."""
    dist = np.asarray(dist, float).ravel()
    if dist.size > 5:
        return _distort_jacobian_full(xn, lens_coefficients(dist))
    k1, k2, p1, p2, k3 = dist[:5]
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
    dradial = k1 + 2 * k2 * r2 + 3 * k3 * r2 * r2  # d radial / d r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
    J = np.empty((len(xn), 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x
    J[:, 0, 1] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 0] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y
    J[:, 1, 1] = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x
    return np.stack([xd, yd], axis=1), J


def _distort_jacobian_full(xn: np.ndarray, d: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """:func:`_distort_jacobian` of OpenCV's 12-coefficient model ``[k1, k2, p1, p2, k3, k4, k5, k6, s1..s4]``."""
    k1, k2, p1, p2, k3, k4, k5, k6 = d[:8]
    s1, s2, s3, s4 = (d[8:12] if d.size >= 12 else np.zeros(4))
    x, y = xn[:, 0], xn[:, 1]
    r2 = x * x + y * y
    a = 1 + r2 * (k1 + r2 * (k2 + r2 * k3))
    b = 1 + r2 * (k4 + r2 * (k5 + r2 * k6))
    da = k1 + r2 * (2 * k2 + 3 * k3 * r2)
    db = k4 + r2 * (2 * k5 + 3 * k6 * r2)
    radial = a / b
    dradial = (da * b - a * db) / (b * b)  # d radial / d r2
    px, py = s1 + 2 * s2 * r2, s3 + 2 * s4 * r2  # d (thin prism) / d r2
    xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x) + r2 * (s1 + s2 * r2)
    yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y + r2 * (s3 + s4 * r2)
    J = np.empty((len(xn), 2, 2))
    J[:, 0, 0] = radial + 2 * x * x * dradial + 2 * p1 * y + 6 * p2 * x + 2 * x * px
    J[:, 0, 1] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y + 2 * y * px
    J[:, 1, 0] = 2 * x * y * dradial + 2 * p1 * x + 2 * p2 * y + 2 * x * py
    J[:, 1, 1] = radial + 2 * y * y * dradial + 6 * p1 * y + 2 * p2 * x + 2 * y * py
    return np.stack([xd, yd], axis=1), J


def lens_fold(cam, *, margin: float = 1.1) -> float | None:
    """None when ``cam``'s distortion is one-to-one over its photograph (out to ``margin`` times the corners'
    radius), else the distorted radius (normalised: a share of the focal length) at which it folds back.

    Along 72 rays from the principal point, out to 4 times the corners' radius: the distorted radius must keep
    growing with the ideal one up to the corners (a Brown-Conrady polynomial folds back beyond some radius, a
    rational model's denominator can reach 0; either way two rays would land on one pixel and the photograph's
    pixels beyond could not be undistorted).  A camera without distortion: None.
    """
    if not cam.has_distortion:
        return None
    K = cam.K
    corners = np.array([[-0.5, -0.5], [cam.width - 0.5, -0.5], [-0.5, cam.height - 0.5],
                        [cam.width - 0.5, cam.height - 0.5]])
    y = (corners[:, 1] - K[1, 2]) / K[1, 1]
    x = (corners[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    r_max = margin * float(np.hypot(x, y).max())
    ang = np.linspace(0, 2 * np.pi, 72, endpoint=False)
    r = np.linspace(0, 4.0 * r_max, 800)
    pts = (r[:, None, None] * np.stack([np.cos(ang), np.sin(ang)], axis=1)[None]).reshape(-1, 2)
    with np.errstate(all="ignore"):
        rd = np.linalg.norm(distort_normalized(pts, cam.dist), axis=1).reshape(len(r), len(ang))
        grows = np.diff(rd, axis=0) > 0
    fold = np.where(grows.all(axis=0), len(r) - 1, np.argmin(grows, axis=0))  # first sample where rd stops growing
    reach = rd[fold, np.arange(len(ang))]  # the largest distorted radius before the fold
    bad = ~(reach > r_max)
    return float(reach[bad].min()) if bad.any() else None


#: how far out (focal lengths) :meth:`Camera.project` puts a point beyond its lens's fold
FOLD_FAR = 1.0e3
#: the ideal radius (focal lengths; 50 is 88.9 degrees off the axis) out to which :func:`fold_radii` looks
FOLD_SEARCH = 50.0
#: the directions :func:`fold_radii` samples (5 degrees apart)
FOLD_RAYS = 72


@functools.lru_cache(maxsize=64)
def _fold_radii(dist_bytes: bytes) -> np.ndarray:
    dist = np.frombuffer(dist_bytes, float)
    ang = np.linspace(0.0, 2 * np.pi, FOLD_RAYS, endpoint=False)
    r = np.concatenate([np.linspace(0.0, 2.0, 501)[:-1], np.geomspace(2.0, FOLD_SEARCH, 500)])
    d = np.stack([np.cos(ang), np.sin(ang)], axis=1)
    with np.errstate(all="ignore"):
        xd = distort_normalized((r[:, None, None] * d[None]).reshape(-1, 2), dist).reshape(len(r), len(ang), 2)
        rd = np.einsum("rak,ak->ra", xd, d)  # the distorted radius along the ray, signed: a pole flips it
        grows = np.diff(rd, axis=0) > 0  # a NaN or inf stops it too
    first = np.argmin(grows, axis=0)  # the first step along each ray where the distorted radius stops growing
    out = np.where(grows.all(axis=0), np.inf, r[first])
    out.setflags(write=False)
    return out


def fold_radii(dist) -> np.ndarray:
    """``(FOLD_RAYS,)``: along rays 5 degrees apart from the axis (angle ``atan2(y, x)`` of normalised coordinates),
    the ideal radius out to which the lens model ``dist`` is one-to-one (its distorted radius keeps growing), or
    inf when it does out to :data:`FOLD_SEARCH` focal lengths.

    A Brown-Conrady polynomial with ``k1 < 0`` (barrel distortion) folds back: ``1 - 0.25 r^2`` at ``r = 1.15``
    (49 degrees off the axis), and a point at 61 degrees lands back inside the photograph; a rational model's
    denominator can reach 0.  The loader refuses a fold inside the photograph (:func:`lens_fold`); this is for
    the points a camera cannot see, e.g. a body's feet under a face close-up.  Cached per coefficient vector.
    """
    return _fold_radii(np.ascontiguousarray(dist, float).tobytes())


def beyond_fold(xn: np.ndarray, dist) -> np.ndarray | None:
    """``(n,)`` bool: ideal normalised points ``xn`` beyond the fold of the lens ``dist`` (:func:`fold_radii`; the
    smaller of the two nearest rays' radii), or None when the lens does not fold within :data:`FOLD_SEARCH`."""
    lim = fold_radii(dist)
    if not np.isfinite(lim).any():
        return None
    x, y = xn[:, 0], xn[:, 1]
    k = np.floor(np.mod(np.arctan2(y, x), 2 * np.pi) / (2 * np.pi / FOLD_RAYS)).astype(np.int64) % FOLD_RAYS
    with np.errstate(invalid="ignore"):
        return np.hypot(x, y) > np.minimum(lim[k], lim[(k + 1) % FOLD_RAYS])


def _far_out(xy: np.ndarray) -> np.ndarray:
    """``(n, 2)`` normalised points :data:`FOLD_FAR` focal lengths out along the directions ``xy``."""
    n = np.hypot(xy[:, 0], xy[:, 1])[:, None]
    return FOLD_FAR * xy / np.where(n > 0, n, 1.0)


def distort_normalized(xn: np.ndarray, dist) -> np.ndarray:
    """Brown-Conrady distortion of ``(n, 2)`` normalised coordinates, as ``cv2.projectPoints``.

    ``x_d = x (1 + k1 r^2 + k2 r^4 + k3 r^6) + 2 p1 x y + p2 (r^2 + 2 x^2)``,
    ``y_d = y (1 + k1 r^2 + k2 r^4 + k3 r^6) + p1 (r^2 + 2 y^2) + 2 p2 x y``
    (Brown 1966; OpenCV's ``calib3d`` documentation), ``dist = [k1, k2, p1, p2, k3]``.  With 8 or 12
    coefficients, OpenCV's rational model divides the radial factor by ``1 + k4 r^2 + k5 r^4 + k6 r^6`` and its
    thin-prism terms add ``s1 r^2 + s2 r^4`` to ``x_d`` and ``s3 r^2 + s4 r^4`` to ``y_d``.
    """
    xn = np.asarray(xn, float).reshape(-1, 2)
    return _distort_jacobian(xn, dist)[0]


def undistort_normalized(xd: np.ndarray, dist, *, start: np.ndarray | None = None, iterations: int = 20,
                         tol: float = 1e-15) -> np.ndarray:
    """Invert :func:`distort_normalized`: the ``(n, 2)`` ideal points whose distortion is ``xd``.

    Newton's method on ``distort(x) - xd = 0`` with the analytic Jacobian,
    vectorised over the points, from ``start`` (default: ``xd``; the pixel
    pipeline passes ``cv2.undistortPoints``' fixed-point estimate).  Stops when
    every step is below ``tol`` (normalised units: 1e-15 is ~1e-12 px).
    Points where the Jacobian is singular (beyond the model's fold, where
    the distortion stops being invertible) keep their last estimate, and a
    point whose residual ends larger than at ``start`` gets ``start`` back.
    """
    xd = np.asarray(xd, float).reshape(-1, 2)
    x0 = xd.copy() if start is None else np.array(start, float).reshape(-1, 2)
    x = x0.copy()
    for _ in range(iterations):
        f, J = _distort_jacobian(x, dist)
        r = f - xd
        det = J[:, 0, 0] * J[:, 1, 1] - J[:, 0, 1] * J[:, 1, 0]
        ok = np.abs(det) > 1e-12
        safe = np.where(ok, det, 1.0)
        dx = np.where(ok, (J[:, 1, 1] * r[:, 0] - J[:, 0, 1] * r[:, 1]) / safe, 0.0)
        dy = np.where(ok, (-J[:, 1, 0] * r[:, 0] + J[:, 0, 0] * r[:, 1]) / safe, 0.0)
        x = x - np.stack([dx, dy], axis=1)
        if max(np.abs(dx).max(initial=0.0), np.abs(dy).max(initial=0.0)) < tol:
            break
    # never worse than the start (Newton can wander off beyond a lens's fold)
    def residual(p):
        return np.linalg.norm(distort_normalized(p, dist) - xd, axis=1)

    back = ~np.isfinite(x).all(axis=1)
    back |= np.where(back, True, residual(np.where(back[:, None], x0, x)) > residual(x0))
    x[back] = x0[back]
    return x


def _pixels_to_normalized(uv: np.ndarray, K: np.ndarray) -> np.ndarray:
    y = (uv[..., 1] - K[1, 2]) / K[1, 1]
    x = (uv[..., 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
    return np.stack([x, y], axis=-1)


def _normalized_to_pixels(xn: np.ndarray, K: np.ndarray) -> np.ndarray:
    return np.stack([K[0, 0] * xn[..., 0] + K[0, 1] * xn[..., 1] + K[0, 2], K[1, 1] * xn[..., 1] + K[1, 2]], axis=-1)


def distort_pixels(uv: np.ndarray, camera: Camera) -> np.ndarray:
    """``(n, 2)`` ideal (distortion-free) pixels of ``camera`` -> its distorted pixels: ``K distort(K^-1 uv)``.

    The inverse of :meth:`Camera.undistort_pixels`; a copy of ``uv`` without distortion.
    """
    uv = np.asarray(uv, float).reshape(-1, 2)
    if not camera.has_distortion:
        return uv.copy()
    return _normalized_to_pixels(camera.distort(_pixels_to_normalized(uv, camera.K)), camera.K)


def pinhole_canvas(camera: Camera, *, max_pad: float = 0.5) -> tuple[Camera, np.ndarray]:
    """``(canvas camera, offset (2,))``: ``camera``'s ideal pinhole on a canvas holding its whole photograph.

    Without distortion: the camera itself and a zero offset.  With it: the
    border of the photograph (64 points a side, on the pixels' outer edges)
    is undistorted (:meth:`Camera.undistort_pixels`), and the canvas is the
    pinhole image grown to their bounding box plus a pixel (at most
    ``max_pad`` of the image size on each side, for lenses whose corners
    undistort towards infinity); ``offset`` is added to pinhole pixels of
    ``camera`` to give canvas pixels (the canvas's principal point is
    ``camera``'s plus ``offset``).
    """
    if not camera.has_distortion:
        return camera, np.zeros(2)
    W, H = int(camera.width), int(camera.height)
    n = 64
    xs, ys = np.linspace(-0.5, W - 0.5, n), np.linspace(-0.5, H - 0.5, n)
    border = np.concatenate([np.c_[xs, np.full(n, -0.5)], np.c_[xs, np.full(n, H - 0.5)],
                             np.c_[np.full(n, -0.5), ys], np.c_[np.full(n, W - 0.5), ys]])
    u = camera.undistort_pixels(border)
    u = u[np.isfinite(u).all(axis=1)]
    lo = np.minimum(u.min(axis=0) if len(u) else np.zeros(2), 0.0)
    hi = np.maximum(u.max(axis=0) if len(u) else np.zeros(2), [W - 1, H - 1])
    pad_lo = np.ceil(np.minimum(-lo, max_pad * np.array([W, H]))).astype(int) + 1
    pad_hi = np.ceil(np.minimum(hi - [W - 1, H - 1], max_pad * np.array([W, H]))).astype(int) + 1
    K = np.array(camera.K, dtype=np.float64)
    K[0, 2] += pad_lo[0]
    K[1, 2] += pad_lo[1]
    c = Camera(camera.name, K, camera.R, camera.t, W + int(pad_lo[0] + pad_hi[0]), H + int(pad_lo[1] + pad_hi[1]))
    return c, pad_lo.astype(np.float64)


def canvas_maps(camera: Camera, canvas: Camera) -> tuple[np.ndarray, np.ndarray]:
    """``(map_x, map_y)`` (h, w) float32: the pixel of ``canvas`` (an ideal pinhole with ``camera``'s pose and
    focal lengths, e.g. :func:`pinhole_canvas`) that each pixel ``q`` of ``camera``'s photograph shows,
    ``K_canvas undistort(K^-1 q)`` (:meth:`Camera.normalized`)."""
    v, u = np.mgrid[0:camera.height, 0:camera.width]
    xn = camera.normalized(np.stack([u.ravel(), v.ravel()], axis=1).astype(float))
    K = canvas.K
    shape = (camera.height, camera.width)
    mx = K[0, 0] * xn[:, 0] + K[0, 1] * xn[:, 1] + K[0, 2]
    my = K[1, 1] * xn[:, 1] + K[1, 2]
    return mx.reshape(shape).astype(np.float32), my.reshape(shape).astype(np.float32)


def remap_to_distorted(image: np.ndarray, maps: tuple[np.ndarray, np.ndarray], *, nearest: bool = False,
                       border_value=None) -> np.ndarray:
    """A canvas image (``(H, W[, c])``) resampled through ``maps`` (:func:`canvas_maps`): the photograph.

    Bilinear (``cv2.remap``; colours, float depths), or ``nearest`` (ids, masks, depths: any dtype, values
    kept; the map rounded half to even, as OpenCV's nearest lookup).  Outside the canvas: the nearest
    border pixel (``border_value`` None) or ``border_value``.  The image's dtype comes back.
    """
    mx, my = maps
    a = np.ascontiguousarray(image)
    if nearest:  # numpy indexing: cv2.remap has no int32 / int64
        c, r = np.rint(mx).astype(np.int64), np.rint(my).astype(np.int64)
        if border_value is None:
            return a[np.clip(r, 0, a.shape[0] - 1), np.clip(c, 0, a.shape[1] - 1)]
        ok = (c >= 0) & (c < a.shape[1]) & (r >= 0) & (r < a.shape[0])
        out = np.empty(mx.shape + a.shape[2:], a.dtype)
        out[:] = border_value
        out[ok] = a[r[ok], c[ok]]
        return out
    if border_value is None:
        return cv2.remap(a, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_REPLICATE)
    return cv2.remap(a, mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=border_value)


# ---------------------------------------------------------------- frames

def similarity(*, scale: float = 1.0, rotation=None, translation=None) -> np.ndarray:
    """The ``(4, 4)`` matrix of ``x -> scale * rotation @ x + translation``."""
    M = np.eye(4)
    M[:3, :3] = scale * (np.eye(3) if rotation is None else np.asarray(rotation, float))
    if translation is not None:
        M[:3, 3] = np.asarray(translation, float)
    return M


def similarity_parts(M) -> tuple[float, np.ndarray, np.ndarray]:
    """``(s, Q, T)`` of a ``(4, 4)`` similarity ``x -> s Q x + T``; ValueError if it is not one."""
    M = np.asarray(M, float)
    if M.shape != (4, 4) or not np.all(np.isfinite(M)):
        raise ValueError("a similarity is a finite 4x4 matrix")
    if np.abs(M[3] - [0, 0, 0, 1]).max() > 1e-9:
        raise ValueError("the last row of a similarity is [0, 0, 0, 1]")
    A = M[:3, :3]
    det = np.linalg.det(A)
    if det <= 0:
        raise ValueError(f"the 3x3 part has determinant {det:.3g}: a similarity keeps orientation (det > 0)")
    s = det ** (1 / 3)
    Q = A / s
    if np.abs(Q.T @ Q - np.eye(3)).max() > 1e-6:
        raise ValueError("the 3x3 part is not a scaled rotation (it shears or scales unevenly)")
    U, _, Vt = np.linalg.svd(Q)
    return float(s), U @ Vt, M[:3, 3].copy()


def transform_camera(cam: Camera, M) -> Camera:
    """The same camera in a frame where world points are ``x' = M x`` (``M`` a similarity ``s Q x + T``).

    With ``x = Q^T (x' - T) / s`` and camera coordinates scaled by ``s``
    (projection is invariant to it): ``R' = R Q^T``, ``t' = s t - R' T``.
    Pixels are unchanged: ``cam.project(X) == transform_camera(cam, M).project(M X)``.
    """
    s, Q, T = similarity_parts(M)
    R = cam.R @ Q.T
    t = s * cam.t - R @ T
    return Camera(name=cam.name, K=cam.K, R=R, t=t, width=cam.width, height=cam.height, dist=cam.dist,
                  image=cam.image)
