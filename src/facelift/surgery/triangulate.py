"""N-view triangulation of control points (paper III-A, Hartley & Zisserman).

Each CP clicked in at least two calibrated photographs gets a 3D position:
a linear (DLT) estimate from all the views that see it, then a Gauss-Newton /
Levenberg-Marquardt minimisation of the total squared reprojection error.
Clicks are first undistorted with each camera's distortion model, so the
refinement works on ideal pinhole pixels.  Everything is vectorised over CPs:
views that do not see a CP simply get zero weight.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Mapping, Sequence

import numpy as np

from facelift.geometry.cameras import Camera
from facelift.errors import TriangulationError

__all__ = ["Triangulation", "triangulate_dlt", "refine_points", "triangulate_cps", "triangulation_angles"]


@dataclass(frozen=True)
class Triangulation:
    """Triangulated CPs and their diagnostics.

    Attributes
    ----------
    names : tuple of str, CP names (row order)
    views : tuple of str, camera names (column order)
    X : (c, 3) float, 3D positions (metres)
    errors : (c, N) float, reprojection error in pixels per CP and view (NaN where not clicked)
    angle_deg : (c,) float, largest angle between two viewing rays of the CP
    warnings : list of str
    """

    names: tuple
    views: tuple
    X: np.ndarray
    errors: np.ndarray
    angle_deg: np.ndarray
    warnings: list = field(default_factory=list)

    @property
    def rms_px(self) -> np.ndarray:
        """(c,) root-mean-square reprojection error of each CP over its views."""
        with np.errstate(invalid="ignore"):
            return np.sqrt(np.nanmean(self.errors ** 2, axis=1))

    def table(self) -> list[dict]:
        """One JSON-able row per CP."""
        rows = []
        for i, n in enumerate(self.names):
            per = {v: (None if np.isnan(self.errors[i, j]) else float(self.errors[i, j]))
                   for j, v in enumerate(self.views)}
            rows.append({"cp": n, "xyz": [float(x) for x in self.X[i]],
                         "n_views": int(np.sum(~np.isnan(self.errors[i]))),
                         "rms_px": float(self.rms_px[i]), "angle_deg": float(self.angle_deg[i]),
                         "errors_px": per})
        return rows


def _stack(cameras: Sequence[Camera]):
    R = np.stack([c.R for c in cameras])  # (N,3,3)
    t = np.stack([c.t for c in cameras])  # (N,3)
    K = np.stack([c.K for c in cameras])  # (N,3,3)
    return K, R, t


def triangulate_dlt(xn: np.ndarray, seen: np.ndarray, R: np.ndarray, t: np.ndarray) -> np.ndarray:
    """Linear triangulation from normalised image coordinates.

    Parameters
    ----------
    xn : (c, N, 2) float, undistorted normalised coordinates (``K^-1`` applied)
    seen : (c, N) bool, which views observe each point
    R : (N, 3, 3), t : (N, 3), world -> camera

    Returns
    -------
    X : (c, 3) float

    Notes
    -----
    For each view with ``P = [R | t]`` and observation ``(x, y)`` the rows
    ``x P_3 - P_1`` and ``y P_3 - P_2`` of ``A`` satisfy ``A X~ = 0``; ``X~`` is
    the right singular vector of the smallest singular value (H&Z 12.2).
    Rows are normalised so every view weighs the same.
    """
    P = np.concatenate([R, t[:, :, None]], axis=2)  # (N,3,4)
    r1 = xn[..., 0:1] * P[None, :, 2, :] - P[None, :, 0, :]  # (c,N,4)
    r2 = xn[..., 1:2] * P[None, :, 2, :] - P[None, :, 1, :]
    A = np.concatenate([r1, r2], axis=1)  # (c,2N,4)
    w = np.concatenate([seen, seen], axis=1).astype(float)[..., None]
    A = A * w
    nrm = np.linalg.norm(A, axis=2, keepdims=True)
    A = A / np.where(nrm > 0, nrm, 1.0)
    _, _, Vt = np.linalg.svd(A)
    Xh = Vt[:, -1, :]
    return Xh[:, :3] / Xh[:, 3:4]


def _project_ideal(X, K, R, t):
    """(c,3) points -> (c,N,2) ideal pixels and (c,N,3) camera coordinates."""
    Xc = np.einsum("nij,cj->cni", R, X) + t[None]
    z = Xc[..., 2]
    x = Xc[..., 0] / z
    y = Xc[..., 1] / z
    u = K[None, :, 0, 0] * x + K[None, :, 0, 1] * y + K[None, :, 0, 2]
    v = K[None, :, 1, 1] * y + K[None, :, 1, 2]
    return np.stack([u, v], axis=-1), Xc


def refine_points(X0: np.ndarray, uv: np.ndarray, seen: np.ndarray, K, R, t, *,
                  iterations: int = 30, tol: float = 1e-12) -> np.ndarray:
    """Minimise the squared reprojection error of each point (batched Levenberg-Marquardt).

    Parameters
    ----------
    X0 : (c, 3) initial points
    uv : (c, N, 2) ideal (undistorted) pixel observations
    seen : (c, N) bool
    K, R, t : (N,3,3), (N,3,3), (N,3)

    Notes
    -----
    ``min_X sum_i ||pi_i(X) - q_i||^2`` (H&Z 12.5, the maximum-likelihood
    estimate under Gaussian click noise).  The Jacobian of the pinhole
    projection is analytic; each point's 3x3 normal equations are solved in
    one batched call.
    """
    X = np.array(X0, dtype=float, copy=True)
    w = seen.astype(float)
    lam = np.full(len(X), 1e-3)

    def cost(Xq):
        p, _ = _project_ideal(Xq, K, R, t)
        r = (p - uv) * w[..., None]
        r = np.nan_to_num(r)
        return np.sum(r ** 2, axis=(1, 2)), r

    c0, r = cost(X)
    for _ in range(iterations):
        p, Xc = _project_ideal(X, K, R, t)
        z = Xc[..., 2]
        # d(u,v)/d(Xc): [[fx/z, s/z, -(fx x + s y)/z^2 ...]]
        fx = K[None, :, 0, 0]
        s = K[None, :, 0, 1]
        fy = K[None, :, 1, 1]
        x = Xc[..., 0]
        y = Xc[..., 1]
        du = np.stack([fx / z, s / z, -(fx * x + s * y) / z ** 2], axis=-1)  # (c,N,3)
        dv = np.stack([np.zeros_like(z), fy / z, -fy * y / z ** 2], axis=-1)
        Jc = np.stack([du, dv], axis=2)  # (c,N,2,3) wrt camera coords
        J = np.einsum("cnij,njk->cnik", Jc, R) * w[..., None, None]  # wrt world
        J = np.nan_to_num(J)
        JtJ = np.einsum("cnij,cnik->cjk", J, J)
        Jtr = np.einsum("cnij,cni->cj", J, r)
        converged = np.zeros(len(X), bool)
        for _try in range(8):
            A = JtJ + lam[:, None, None] * (np.eye(3)[None] * np.maximum(np.diagonal(JtJ, axis1=1, axis2=2), 1e-12)[:, None, :])
            dX = -np.linalg.solve(A, Jtr[..., None])[..., 0]
            c1, r1 = cost(X + dX)
            better = c1 <= c0
            X = np.where(better[:, None], X + dX, X)
            r = np.where(better[:, None, None], r1, r)
            step = np.linalg.norm(dX, axis=1)
            converged |= better & (step <= tol * (1 + np.linalg.norm(X, axis=1)))
            c0 = np.where(better, c1, c0)
            lam = np.where(better, lam * 0.3, lam * 10.0)
            if np.all(better):
                break
        if np.all(converged):
            break
    return X


def triangulation_angles(X: np.ndarray, centers: np.ndarray, seen: np.ndarray) -> np.ndarray:
    """(c,) largest angle in degrees between the rays from each point to the cameras that see it."""
    d = centers[None, :, :] - X[:, None, :]  # (c,N,3)
    d = d / np.linalg.norm(d, axis=2, keepdims=True)
    cos = np.einsum("cni,cmi->cnm", d, d)
    pair = seen[:, :, None] & seen[:, None, :]
    cos = np.where(pair, cos, 1.0)
    return np.degrees(np.arccos(np.clip(cos.min(axis=(1, 2)), -1, 1)))


def triangulate_cps(cameras: Mapping[str, Camera], points_2d: Mapping[str, Mapping[str, Sequence[float]]],
                    names: Sequence[str] | None = None, *, warn_px: float = 3.0,
                    min_angle_deg: float = 5.0) -> Triangulation:
    """Triangulate every CP clicked in at least two views.

    Parameters
    ----------
    cameras : name -> Camera
    points_2d : camera name -> {CP name -> (u, v) pixels}
    names : CPs to triangulate (default: every CP clicked in >= 2 views, sorted)
    warn_px : a CP whose reprojection error exceeds this in any view gets a warning
    min_angle_deg : a CP whose rays meet at less than this angle gets a warning

    Raises
    ------
    TriangulationError
        A requested CP seen in fewer than two views, or triangulated behind a camera.
    """
    views = tuple(sorted(points_2d))
    for v in views:
        if v not in cameras:
            raise TriangulationError(f"points_2d: unknown camera '{v}'")
    counts: dict[str, int] = {}
    for v in views:
        for n in points_2d[v]:
            counts[n] = counts.get(n, 0) + 1
    if names is None:
        names = sorted(n for n, k in counts.items() if k >= 2)
    names = tuple(names)
    for n in names:
        if counts.get(n, 0) < 2:
            raise TriangulationError(
                f"points_2d: CP '{n}' is clicked in {counts.get(n, 0)} view(s); at least 2 are needed")
    cams = [cameras[v] for v in views]
    c, N = len(names), len(views)
    uv = np.full((c, N, 2), np.nan)
    for j, v in enumerate(views):
        pv = points_2d[v]
        for i, n in enumerate(names):
            if n in pv:
                uv[i, j] = pv[n]
    seen = ~np.isnan(uv[..., 0])
    K, R, t = _stack(cams)
    xn = np.zeros_like(uv)
    uv_ideal = np.zeros_like(uv)
    for j, cam in enumerate(cams):
        m = seen[:, j]
        if m.any():
            xn[m, j] = cam.normalized(uv[m, j])
            uv_ideal[m, j] = cam.undistort_pixels(uv[m, j])
    uv_ideal[~seen] = np.nan
    if c == 0:
        return Triangulation(names, views, np.zeros((0, 3)), np.zeros((0, N)), np.zeros(0), [])
    X = triangulate_dlt(xn, seen, R, t)
    X = refine_points(X, uv_ideal, seen, K, R, t)
    p, Xc = _project_ideal(X, K, R, t)
    behind = (Xc[..., 2] <= 0) & seen
    if behind.any():
        i, j = np.argwhere(behind)[0]
        raise TriangulationError(
            f"points_2d: CP '{names[i]}' triangulates behind camera '{views[j]}' (check the clicks and the camera pose)")
    err = np.linalg.norm(p - uv_ideal, axis=2)
    err[~seen] = np.nan
    centers = np.stack([cam.center for cam in cams])
    ang = triangulation_angles(X, centers, seen)
    warnings = []
    for i, n in enumerate(names):
        e = err[i]
        if np.nanmax(e) > warn_px:
            j = int(np.nanargmax(e))
            warnings.append(f"CP '{n}': reprojection error {e[j]:.1f} px in view '{views[j]}' (> {warn_px:g} px): a wrong click?")
        if ang[i] < min_angle_deg:
            warnings.append(f"CP '{n}': its rays meet at {ang[i]:.1f} deg (< {min_angle_deg:g}): the depth is poorly determined")
    return Triangulation(names, views, X, err, ang, warnings)
