"""Calibrated pinhole cameras with OpenCV conventions.

``x_cam = R @ x_world + t``; camera axes x right, y down, z forward; pixel
``(0, 0)`` is the centre of the top-left pixel; distortion ``[k1, k2, p1, p2, k3]``
(Brown-Conrady, as ``cv2.projectPoints``).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

__all__ = ["Camera", "look_at"]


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
    dist : (5,) float, ``[k1, k2, p1, p2, k3]``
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
        d = np.zeros(5) if self.dist is None else np.asarray(self.dist, float).ravel()
        if d.size < 5:
            d = np.concatenate([d, np.zeros(5 - d.size)])
        object.__setattr__(self, "dist", _ro(d[:5], (5,)))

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
        k1, k2, p1, p2, k3 = self.dist
        x, y = xn[:, 0], xn[:, 1]
        r2 = x * x + y * y
        radial = 1 + k1 * r2 + k2 * r2 * r2 + k3 * r2 ** 3
        xd = x * radial + 2 * p1 * x * y + p2 * (r2 + 2 * x * x)
        yd = y * radial + p1 * (r2 + 2 * y * y) + 2 * p2 * x * y
        return np.stack([xd, yd], axis=1)

    def project(self, X: np.ndarray) -> np.ndarray:
        """``(n, 3)`` world points -> ``(n, 2)`` pixels, with distortion."""
        Xc = self.to_camera(np.atleast_2d(X))
        xn = Xc[:, :2] / Xc[:, 2:3]
        if self.has_distortion:
            xn = self.distort(xn)
        K = self.K
        u = K[0, 0] * xn[:, 0] + K[0, 1] * xn[:, 1] + K[0, 2]
        v = K[1, 1] * xn[:, 1] + K[1, 2]
        return np.stack([u, v], axis=1)

    def normalized(self, uv: np.ndarray) -> np.ndarray:
        """``(n, 2)`` pixels -> undistorted normalised coordinates (``z = 1`` rays).

        Uses OpenCV's iterative inverse of the distortion model.
        """
        uv = np.asarray(uv, float).reshape(-1, 2)
        if not self.has_distortion:
            K = self.K
            y = (uv[:, 1] - K[1, 2]) / K[1, 1]
            x = (uv[:, 0] - K[0, 2] - K[0, 1] * y) / K[0, 0]
            return np.stack([x, y], axis=1)

        out = cv2.undistortPoints(
            uv.reshape(-1, 1, 2), np.ascontiguousarray(self.K), np.ascontiguousarray(self.dist),
            R=np.eye(3), P=np.eye(3),
            criteria=(cv2.TERM_CRITERIA_COUNT | cv2.TERM_CRITERIA_EPS, 100, 1e-15),
        )
        return out.reshape(-1, 2)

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
