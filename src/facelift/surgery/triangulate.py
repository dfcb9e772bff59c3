"""3D control points from clicks (paper III-A, Hartley & Zisserman), in two photographs and up.

Each CP clicked in at least two calibrated photographs gets a 3D position:
a linear (DLT) estimate from all the views that see it, then a Gauss-Newton /
Levenberg-Marquardt minimisation of the total squared reprojection error.
Clicks are first undistorted with each camera's distortion model, so the
refinement works on ideal pinhole pixels.  Everything is vectorised over CPs:
views that do not see a CP simply get zero weight.

The paper clicks every CP in two photographs; with two or three photographs
the side CPs (tragus, temple, jaw angle) are seen by one photograph only, and
some by none.  :func:`place_cps` gives them positions too (sources in
:data:`SOURCES`):

* ``triangulated``: clicked in >= 2 photographs (above);
* ``one_view_hull``: clicked in one photograph: on its viewing ray, at the
  depth the template predicts (:func:`fit_template_predictor`, fitted to the
  triangulated CPs), but not in front of the ray's first hit of the visual
  hull: the hull contains the person (:func:`depth_on_ray`);
* ``predicted``: clicked nowhere: the template CP carried to the person by
  the same predictor, and into the hull if it falls outside (:func:`into_hull`).

Each placed CP carries an uncertainty, ``sigma_mm``: the RMS 3D error (mm) it expects, for every source (a radius,
not a per-axis sd).  A triangulated CP's comes from its clicks' pixel sd through its rays; a one-view CP's from
the leave-one-out residuals of the predictor at the triangulated CPs along its ray (and, held by the hull's
stand-off, from that bound's own uncertainty: :func:`standoff_sd`) and from its click's or detection's pixel sd
across the ray (:func:`lateral_sd`); a predicted CP's from :func:`predicted_sd`.  Calibration:
``benchmarks/results/sd.md``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace
from typing import Mapping, Sequence

import numpy as np
from scipy.spatial import cKDTree

from facelift.geometry.cameras import Camera
from facelift.geometry.distance import signed_distance
from facelift.errors import FaceliftError, TriangulationError
# the placement minimum is a case rule (load_case refuses below it); re-exported here
from facelift.io.case import MIN_ANCHORS, MIN_SPAN, placement_shortfall

__all__ = ["inconsistent_cameras", "Triangulation", "SOURCES", "triangulate_dlt", "refine_points", "triangulate_cps", "triangulation_angles",
           "ray_mesh_hits", "hull_intervals", "fit_template_predictor", "depth_on_ray", "depth_from_surface", "click_rays", "hull_standoff", "into_hull", "place_cps",
           "outside_hull", "predicted_sd", "chin_under_from_profile", "plane_section_points", "prediction_spread", "predicted_warnings", "ray_depth_profile", "level_depth", "level_sigma", "similarity_with_rays", "standoff_sd",
           "click_noise_px", "click_sd_px", "legacy_sigma_mm", "lateral_sd", "triangulated_radius",
           "occluded_warnings", "graze_length", "graze_sd", "graze_warnings", "many_predicted_warning", "GRAZE_TOL_M", "GRAZE_WARN_M", "MEDIAN_TO_SD_2D",
           "placement_shortfall", "MIN_ANCHORS", "MIN_SPAN"]

#: Where a CP's 3D position comes from (``Triangulation.source``).
SOURCES = ("triangulated", "one_view_hull", "predicted")


@dataclass(frozen=True)
class Triangulation:
    """Triangulated CPs and their diagnostics.

    Attributes
    ----------
    names : tuple of str, CP names (row order)
    views : tuple of str, camera names (column order)
    X : (c, 3) float, 3D positions (metres)
    errors : (c, N) float, reprojection error in pixels per CP and view (NaN where not clicked)
    angle_deg : (c,) float, largest angle between two viewing rays of the CP (NaN if seen once or never)
    warnings : list of str
    source : tuple of str, one of :data:`SOURCES` per CP (default all ``triangulated``)
    sigma_mm : (c,) float, the RMS 3D error of the position in mm, the same for every source (the radius
        ``sqrt(trace Cov)``, not a per-axis sd: ``|error| / sigma`` has RMS 1 when honest): ``triangulated``
        from the clicks' pixel sd propagated through the rays (:func:`triangulated_radius`), ``one_view_hull``
        the depth's sd along the ray and the click's or detection's pixel sd across it (:func:`lateral_sd`),
        ``predicted`` sqrt(3) times the per-axis :func:`predicted_sd` (NaN when unknown)
    trust_sigma_mm : (c,) float or None, the depth sd (mm) the seam's trust rule was measured with
        (:data:`facelift.surgery.pipeline.SEAM_TRUST_SIGMAS`): ``triangulated`` the clicks' lateral error over
        the rays' sine, ``one_view_hull`` the depth's sd along the ray from the anchors' residuals, no lateral
        part, ``predicted`` per axis (:func:`legacy_sigma_mm`).  Not a calibrated error (``sigma_mm`` is); kept
        so the geometry the rule makes stays what it was measured to be.  None: ``sigma_mm``.
    ambiguous : CPs whose dropped click the other clicks could not single out (:func:`triangulate_cps`'
        ``prior``)
    """

    names: tuple
    views: tuple
    X: np.ndarray
    errors: np.ndarray
    angle_deg: np.ndarray
    warnings: list = field(default_factory=list)
    source: tuple = ()
    sigma_mm: np.ndarray | None = None
    trust_sigma_mm: np.ndarray | None = None
    ambiguous: tuple = ()

    def __post_init__(self):
        if not self.source:
            object.__setattr__(self, "source", ("triangulated",) * len(self.names))
        if self.sigma_mm is None:
            object.__setattr__(self, "sigma_mm", np.full(len(self.names), np.nan))
        if self.trust_sigma_mm is None:
            object.__setattr__(self, "trust_sigma_mm", self.sigma_mm)

    @property
    def rms_px(self) -> np.ndarray:
        """(c,) root-mean-square reprojection error of each CP over its views."""
        n = np.sum(~np.isnan(self.errors), axis=1)
        with np.errstate(invalid="ignore", divide="ignore"):
            return np.sqrt(np.nansum(self.errors ** 2, axis=1) / n)  # NaN for a CP clicked nowhere

    def table(self) -> list[dict]:
        """One JSON-able row per CP.

        The columns are converted once each (``tolist``: the same Python floats as ``float`` of each element),
        not element by element with the RMS recomputed per row (issue 12: 5 tables a ``facelift run``)."""
        c = len(self.names)
        errors = np.reshape(np.asarray(self.errors, dtype=np.float64), (c, len(self.views)))
        err = [[None if e != e else e for e in row] for row in errors.tolist()]  # (NaN != NaN: not clicked)
        n_views = (~np.isnan(errors)).sum(axis=1).tolist()
        xyz = np.reshape(np.asarray(self.X, dtype=np.float64), (c, 3)).tolist()
        rms, ang, sig = (_nums(a, c) for a in (self.rms_px, self.angle_deg, self.sigma_mm))
        return [{"cp": n, "xyz": xyz[i], "n_views": n_views[i], "rms_px": rms[i], "angle_deg": ang[i],
                 "source": self.source[i], "sigma_mm": sig[i], "errors_px": dict(zip(self.views, err[i]))}
                for i, n in enumerate(self.names)]


def _num(x):
    """float, or None for NaN (JSON has no NaN)."""
    x = float(x)
    return None if np.isnan(x) else x


def _nums(a, n: int) -> list:
    """:func:`_num` of each of the first ``n`` values of ``a``, as a list."""
    return [None if x != x else x for x in np.asarray(a, dtype=np.float64).reshape(-1)[:n].tolist()]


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


#: :func:`triangulate_cps` warns of a reprojection error above ``warn_px`` and above this many times the case's own
#: reprojection noise (:func:`reprojection_warn_limit`)
WARN_SIGMAS = 4.5


def reprojection_warn_limit(err, warn_px: float, *, sigmas: float = None, min_count: int = 12) -> float:
    """The reprojection error (px) above which :func:`triangulate_cps` warns: ``warn_px``, or ``sigmas`` (default
    :data:`WARN_SIGMAS`) times the residuals' noise where that is larger.

    A case's residuals are about Rayleigh-distributed with the clicks' noise ``s`` (median ``1.1774 s``), so a
    fixed 3 px limit warns of noise: with 1 px clicks ``P(r > 3 s) = exp(-4.5)``, 1 %, about one false warning a case
    of 45 CPs in 3 photographs (trial 12: "3.3 px: a wrong click?"), and `run --auto`'s detections (4-8 px
    median) warn of most CPs. ``P(r > 4.5 s) = exp(-10.1)``: 0.006 false warnings a case; a wrong click is
    tens of pixels off. ``s`` is read from the residuals' median (at least ``min_count`` of them; fewer: ``warn_px``).
    """
    e = np.asarray(err, float)
    e = e[np.isfinite(e)]
    if len(e) < min_count:
        return float(warn_px)
    s = float(np.median(e)) / 1.1774
    return float(max(warn_px, (WARN_SIGMAS if sigmas is None else sigmas) * s))


def _click_arrays(cams: Sequence[Camera], views: Sequence[str], points_2d, names: Sequence[str]):
    """``(uv, seen, xn, ideal)`` of the clicks of ``names`` (rows) in ``views`` (columns, cameras ``cams``): pixels
    (NaN where not clicked), which are clicked, undistorted normalised coordinates (0 where not) and undistorted
    pixels (NaN where not)."""
    uv = np.full((len(names), len(views), 2), np.nan)
    for j, v in enumerate(views):
        pv = points_2d[v]
        for i, n in enumerate(names):
            if n in pv:
                uv[i, j] = pv[n]
    seen = ~np.isnan(uv[..., 0])
    xn, ideal = np.zeros_like(uv), np.full_like(uv, np.nan)
    for j, cam in enumerate(cams):
        m = seen[:, j]
        if m.any():
            xn[m, j] = cam.normalized(uv[m, j])
            ideal[m, j] = cam.undistort_pixels(uv[m, j])
    return uv, seen, xn, ideal


def triangulate_cps(cameras: Mapping[str, Camera], points_2d: Mapping[str, Mapping[str, Sequence[float]]],
                    names: Sequence[str] | None = None, *, warn_px: float = 3.0,
                    min_angle_deg: float = 5.0, drop_frac: float = 0.02,
                    prior: Mapping[str, Sequence[float]] | None = None) -> Triangulation:
    """Triangulate every CP clicked in at least two views; a wrong click among three or more is dropped.

    Parameters
    ----------
    cameras : name -> Camera
    points_2d : camera name -> {CP name -> (u, v) pixels}
    names : CPs to triangulate (default: every CP clicked in >= 2 views, sorted)
    warn_px : a CP whose reprojection error exceeds this in any view gets a warning
    min_angle_deg : a CP whose rays meet at less than this angle gets a warning
    drop_frac : a CP clicked in three or more views is triangulated again
        without each view in turn (leave one out); a view whose click lies more
        than ``drop_frac`` of its image's larger side (20 px on 1024 px
        photographs) from where the others put the CP, while the others agree
        within half that, is dropped (NaN in ``errors``) with a warning: a
        wrong click among several is outvoted, never silently averaged in.
        With two views a wrong click cannot be told from the right one: it
        only gets the ``warn_px`` warning.  ``0`` disables the drop.
    prior : CP name -> (3,) where the rest of the face puts the CP (:func:`place_cps` gives it), optional:
        when leaving out any of several views makes a CP's other clicks agree (a click wrong along the
        views' epipolar lines), the view whose leave-one-out point lies nearest it is the one dropped
        (:func:`_drop_wrong_clicks`); without it, the farthest.  Either way the warning says so, and
        ``Triangulation.ambiguous`` names the CP.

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
    uv, seen, xn, uv_ideal = _click_arrays(cams, views, points_2d, names)
    K, R, t = _stack(cams)
    if c == 0:
        return Triangulation(names, views, np.zeros((0, 3)), np.zeros((0, N)), np.zeros(0), [])
    X = triangulate_dlt(xn, seen, R, t)
    X = refine_points(X, uv_ideal, seen, K, R, t)
    dropped = []
    if drop_frac > 0:
        limit = drop_frac * np.array([max(cam.width, cam.height) for cam in cams], float)
        P = None
        if prior:
            P = np.full((c, 3), np.nan)
            for i, n in enumerate(names):
                if n in prior:
                    P[i] = prior[n]
        X, seen, dropped = _drop_wrong_clicks(X, xn, uv_ideal, seen, K, R, t, limit, prior=P)
        uv_ideal = np.where(seen[..., None], uv_ideal, np.nan)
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
    warnings = [_dropped_warning(names[i], views, j, e, k, lim, others, dist)
                for i, j, e, k, lim, others, dist in dropped]
    ambiguous = tuple(sorted({names[d[0]] for d in dropped if d[5]}))
    warn_lim = reprojection_warn_limit(err, warn_px)
    for i, n in enumerate(names):
        e = err[i]
        if np.nanmax(e) > warn_lim:
            j = int(np.nanargmax(e))
            noise = f", {WARN_SIGMAS:g} times this case's reprojection noise" if warn_lim > warn_px else ""
            used = np.flatnonzero(np.isfinite(e))
            if len(used) == 2:  # two views share the residual: either click can be the wrong one
                a, b = used
                warnings.append(f"CP '{n}': reprojection error {e[a]:.1f} / {e[b]:.1f} px in views '{views[a]}' / "
                                f"'{views[b]}' (> {warn_lim:.1f} px{noise}): a wrong click or detection in one of "
                                f"them (two views cannot tell which)?")
            else:
                warnings.append(f"CP '{n}': reprojection error {e[j]:.1f} px in view '{views[j]}' (> {warn_lim:.1f} px"
                                f"{noise}): a wrong click or detection?")
    narrow = [i for i in range(len(names)) if ang[i] < min_angle_deg]
    tenth = lambda a: f"{np.floor(10 * a) / 10:.1f}"  # (4.96 reads 4.9, not "5.0 (< 5)")
    if len(narrow) > 3:  # one line, not one per CP (nearly parallel photographs: every CP)
        warnings.append(f"{len(narrow)} CPs' rays meet at less than {min_angle_deg:g} deg (median "
                        f"{tenth(np.median(ang[narrow]))}): their depth is poorly determined ("
                        + ", ".join(f"'{names[i]}'" for i in narrow[:6]) + (", ..." if len(narrow) > 6 else "") + ")")
    else:
        warnings.extend(f"CP '{names[i]}': its rays meet at {tenth(ang[i])} deg (< {min_angle_deg:g}): the depth is poorly "
                        "determined" for i in narrow)
    return Triangulation(names, views, X, err, ang, warnings, ambiguous=ambiguous)


def _dropped_warning(name, views, j, e, k, lim, others, dist) -> str:
    """The warning of a click :func:`_drop_wrong_clicks` dropped, saying how the view was chosen."""
    head = f"CP '{name}': click in view '{views[j]}' dropped: it is {e:.0f} px from where the other {k} views put the CP"
    if not others:
        return f"{head} (> {lim:.0f} px): a wrong click or detection?"
    alt = ", ".join(f"'{views[o]}'" for o in others)
    if dist:
        rest = " and ".join(f"{d:.0f}" for d in dist[1:])
        return (f"{head}; leaving out {alt} instead would make the others agree too (a click wrong along the "
                f"photographs' epipolar lines), so the view was chosen by where the rest of the face puts the CP: "
                f"{dist[0]:.0f} mm from it without '{views[j]}', {rest} mm without {alt}: check these clicks")
    return (f"{head}; leaving out {alt} instead would make the others agree too (a click wrong along the "
            f"photographs' epipolar lines): which one is wrong cannot be told, check the clicks in '{views[j]}', {alt}")


def inconsistent_cameras(cameras: Mapping[str, Camera], points_2d: Mapping[str, Mapping[str, Sequence[float]]], *,
                         drop_frac: float = 0.02, min_cps: int = 6, hull=None, hull_ratio: float = 0.5) -> dict:
    """Camera name -> ``(median px, n clicks)`` for a camera whose clicks as a whole disagree with the others'.

    A camera whose calibration is wrong (moved, turned, another camera's) or
    whose photograph was clicked as another's puts every click off by tens of
    pixels.  Click by click (:func:`triangulate_cps`' ``drop_frac``) the wrong
    camera then outvotes a right one wherever it has a partner, and its CPs
    triangulate centimetres off with a small residual.  So, with three cameras
    or more, each camera is left out in turn and the CPs clicked in three views
    or more triangulated from the others.  Errors are in units of each camera's
    ``drop_frac`` of its image's larger side (20 px on 1024 px photographs).
    The others *agree* when their median error is under 1/4 of that; a camera
    is wrong when leaving it out is the only leave-out after which the others
    agree and its own clicks lie a median of more than that (``min_cps`` CPs or
    more).  When several leave-outs make the others agree (three cameras: a
    camera shifted along the others' epipolar lines, or two cameras close
    together, one of them wrong, agree with each other), the clicks cannot
    tell; the visual hull (``hull``, a closed Mesh) then may: the CPs
    triangulated without the wrong camera lie on the person, a few millimetres
    from the hull, those with it centimetres off (e201 and e211 with a camera
    moved 2 cm: 2.4 / 4.7 mm against 8-19 mm).  The leave-out whose CPs lie
    nearest the hull, under ``hull_ratio`` of the next, decides; its camera is
    named if its own clicks are off.  Otherwise the cameras whose own clicks are
    off are all returned (two or more: ambiguous, the caller keeps them) or
    none (one: it could be a right camera far from two close ones).  Two
    cameras: nothing can be told.
    """
    views = tuple(sorted(v for v in points_2d if v in cameras))
    if len(views) < 3:
        return {}
    key = ("leave_camera_out", _clicks_key(cameras, points_2d), float(drop_frac), int(min_cps))
    got = _memo_get(key)
    if got is None:
        got = _memo_put(key, _leave_camera_out(cameras, points_2d, views, drop_frac, min_cps))
    agree, off, points = got
    if not off:
        return {}
    if len(agree) == 1:
        return {views[j]: off[j] for j in agree if j in off}
    if hull is not None:  # which leave-out puts the CPs on the person
        near = {j: float(np.median(np.abs(_hull_query(hull, points[j])[0][0]))) for j in agree}
        order = sorted(near, key=near.get)
        if near[order[0]] < hull_ratio * near[order[1]]:
            return {views[order[0]]: off[order[0]]} if order[0] in off else {}
    return {views[j]: v for j, v in off.items()} if len(off) > 1 else {}


def _leave_camera_out(cameras, points_2d, views, drop_frac, min_cps):
    """:func:`inconsistent_cameras`' leave-outs: ``(agree, off, points)``, the cameras whose absence makes the others
    agree (indices into ``views``), those whose own clicks are then off (index -> ``(median px, n clicks)``) and the
    CPs triangulated without each agreeing camera (index -> (k, 3)).  Depends on the clicks and cameras alone: asked
    by :func:`facelift.api.check_case` and again by :func:`facelift.surgery.pipeline.run` (kept, :func:`_memo_get`)."""
    N = len(views)
    counts: dict[str, int] = {}
    for v in views:
        for n in points_2d[v]:
            counts[n] = counts.get(n, 0) + 1
    names = sorted(n for n, k in counts.items() if k >= 3)
    if len(names) < min_cps:
        return [], {}, {}
    cams = [cameras[v] for v in views]
    uv, seen, xn, ideal = _click_arrays(cams, views, points_2d, names)
    K, R, t = _stack(cams)
    limit = drop_frac * np.array([max(cam.width, cam.height) for cam in cams], float)
    agree, off, points = [], {}, {}
    for j in range(N):
        keep = seen.copy()
        keep[:, j] = False
        rows = np.flatnonzero(seen[:, j] & (keep.sum(1) >= 2))
        if len(rows) < min_cps:
            continue
        X = refine_points(triangulate_dlt(xn[rows], keep[rows], R, t), ideal[rows], keep[rows], K, R, t)
        p, Xc = _project_ideal(X, K, R, t)
        front = np.all((Xc[..., 2] > 0) | ~seen[rows], axis=1)  # a CP behind a camera says nothing here
        if front.sum() < min_cps:
            continue
        e = np.linalg.norm(p - ideal[rows], axis=2)[front] / limit[None]
        k = keep[rows][front]
        if float(np.median(e[k])) <= 0.25:
            agree.append(j)
            points[j] = X[front]
            own = float(np.median(e[:, j]))
            if own > 1.0:
                off[j] = (own * float(limit[j]), int(front.sum()))
    for X in points.values():
        X.setflags(write=False)
    return agree, off, points


#: answers of :func:`inconsistent_cameras`' leave-outs and :func:`swapped_pairs` kept by a digest of every input they
#: read (:func:`_clicks_key`): ``facelift run`` asks both in :func:`facelift.api.check_case` and again in
#: :func:`facelift.surgery.pipeline.run`, with the same cameras and clicks (issue 12); the last :data:`_MEMO_SIZE`
_MEMO: dict = {}
_MEMO_SIZE = 8


def _memo_get(key):
    return _MEMO.get(key)


def _memo_put(key, value):
    while len(_MEMO) >= _MEMO_SIZE:
        _MEMO.pop(next(iter(_MEMO)))
    _MEMO[key] = value
    return value


def _clicks_key(cameras: Mapping[str, Camera], points_2d, *arrays) -> bytes:
    """A digest of the clicks ``points_2d`` (every view's names and pixels, in order), of the cameras they name (name,
    ``K``, ``R``, ``t``, ``dist``, size: all a camera's geometry) and of ``arrays`` (bytes, dtype and shape)."""
    import hashlib

    h = hashlib.blake2b(digest_size=20)

    def put(a):
        a = np.ascontiguousarray(a)
        h.update(repr((a.dtype.str, a.shape)).encode())
        h.update(memoryview(a).cast("B"))

    for v in sorted(points_2d):
        h.update(repr(("view", v)).encode())
        cam = cameras.get(v)
        if cam is not None:
            h.update(repr((cam.name, int(cam.width), int(cam.height))).encode())
            for a in (cam.K, cam.R, cam.t, cam.dist):
                put(np.asarray(a, dtype=np.float64))
        for n, p in points_2d[v].items():
            h.update(repr(("cp", n)).encode())
            put(np.asarray(p, dtype=np.float64))
    for a in arrays:
        put(a)
    return h.digest()


def mirror_names(names: Sequence[str]) -> dict:
    """CP name -> its mirror's (``x_l`` <-> ``x_r``) for the names whose mirror is among ``names``."""
    have = set(names)
    out = {}
    for n in names:
        for a, b in (("_l", "_r"), ("_r", "_l")):
            if n.endswith(a) and n[: -len(a)] + b in have:
                out[n] = n[: -len(a)] + b
    return out


def swapped_pairs(cameras: Mapping[str, Camera], points_2d: Mapping[str, Mapping[str, Sequence[float]]],
                  template_names: Sequence[str], template_cps: np.ndarray, *, drop_frac: float = 0.02,
                  agree: float = 0.7, prior_ratio: float = 3.0) -> dict:
    """Camera name -> ``[(left CP, right CP, px as clicked, px swapped), ...]``: the left and right CPs of a pair
    clicked the wrong way round in that photograph (``eye_outer_l`` on the right eye and ``eye_outer_r`` on the
    left: a person who clicked from their own point of view).

    With three photographs or more.  A pair clicked in a photograph and in two others is triangulated from the
    others (DLT, H&Z 12.2) and reprojected into it: swapped when each of its clicks lies more than ``drop_frac`` of
    the image's larger side (20 px on 1024 px photographs) from its own CP and within ``agree`` of that from its
    mirror's (0.7: a swap is missed at 3 px of click noise with 0.35; review of session 12).  A pair the others do not
    both see (the far eye's corners) is placed by the template fitted (a similarity, Umeyama) to the CPs triangulated
    without this photograph's left and right clicks: swapped when each click lies more than ``drop_frac`` from its
    own CP, ``prior_ratio`` times nearer its mirror's and within ``drop_frac`` of it (a mirrored photograph is not a
    swap).  Swapping
    a right photograph's pair puts it off, so only the wrong photograph is named.  With two photographs nothing is
    told: a horizontal rig's epipolar lines run through both eyes' corners (the whole case mirrored is caught by the
    template fit's handedness: :func:`facelift.api.check_case`).
    """
    views = tuple(sorted(v for v in points_2d if v in cameras))
    if len(views) < 3:
        return {}
    key = ("swapped_pairs", _clicks_key(cameras, points_2d, np.asarray(template_cps, dtype=np.float64)),
           tuple(template_names), float(drop_frac), float(agree), float(prior_ratio))
    got = _memo_get(key)
    if got is None:
        got = _memo_put(key, _swapped_pairs(cameras, points_2d, views, template_names, template_cps,
                                            drop_frac=drop_frac, agree=agree, prior_ratio=prior_ratio))
    return {v: list(rows) for v, rows in got.items()}  # (rows of numbers and names: the caller's own lists)


def _swapped_pairs(cameras, points_2d, views, template_names, template_cps, *, drop_frac, agree, prior_ratio) -> dict:
    """:func:`swapped_pairs` without its memo."""
    from facelift.surgery.pyramids import similarity_from_points

    N = len(views)
    names = list(template_names)
    row = {n: i for i, n in enumerate(names)}
    template_cps = np.asarray(template_cps, float)
    mirror = mirror_names(names)
    pairs = sorted({tuple(sorted((a, b))) for a, b in mirror.items()})
    cams = [cameras[v] for v in views]
    K, R, t = _stack(cams)

    def dlt(clicks, cps):
        _, seen, xn, _ = _click_arrays(cams, views, clicks, cps)
        return triangulate_dlt(xn, seen, R, t)

    out = {}
    for j, v in enumerate(views):
        limit = drop_frac * max(cams[j].width, cams[j].height)
        prior = None
        for a, b in pairs:
            if a not in points_2d[v] or b not in points_2d[v]:
                continue
            others = [k for k in range(N) if k != j and a in points_2d[views[k]] and b in points_2d[views[k]]]
            if len(others) >= 2:
                X = dlt({w: (points_2d[w] if k in others else {}) for k, w in enumerate(views)}, [a, b])
                ratio = None
            else:
                if prior is None:  # the template fitted to the CPs without this photograph's left and right clicks
                    clicks = {w: ({n: x for n, x in points_2d[w].items() if n not in mirror} if w == v else points_2d[w])
                              for w in views}
                    anchors = [n for n in names if sum(n in clicks[w] for w in views) >= 2]
                    if len(anchors) < 6:
                        prior = False
                    else:
                        try:
                            sc, Rs, ts = similarity_from_points(template_cps[[row[n] for n in anchors]], dlt(clicks, anchors))
                            prior = (sc, Rs, ts)
                        except FaceliftError:
                            prior = False
                if prior is False:
                    continue
                sc, Rs, ts = prior
                X = sc * template_cps[[row[a], row[b]]] @ Rs.T + ts
                ratio = prior_ratio
            p, Xc = _project_ideal(X, K, R, t)
            if np.any(Xc[:, j, 2] <= 0):
                continue
            q = cams[j].undistort_pixels(np.array([points_2d[v][a], points_2d[v][b]], float))
            as_is = np.linalg.norm(p[:, j] - q, axis=1)
            swapped = np.linalg.norm(p[:, j] - q[::-1], axis=1)
            ok = swapped.max() < (agree * limit if ratio is None else min(limit, as_is.min() / ratio))
            if as_is.min() > limit and ok:
                out.setdefault(v, []).append((a, b, float(as_is.mean()), float(swapped.mean())))
    return out


def _drop_wrong_clicks(X, xn, uv, seen, K, R, t, limit, prior=None):
    """Leave-one-out test of every CP seen in >= 3 views (see :func:`triangulate_cps`, ``drop_frac``).

    For each view ``j`` the CPs clicked in it (and in >= 2 others) are
    triangulated from the other views; the click in ``j`` is an outlier when
    it lies farther than ``limit[j]`` pixels from that point's projection while
    the other views agree with it within ``limit / 2``.  Per CP at most one
    view goes per round, and rounds repeat while a CP keeps three views.

    Which one: when a single view is an outlier, that view.  When several are
    (the CP's clicks are inconsistent, but leaving out any of them makes the
    rest agree: three photographs in a row and a click wrong along their
    epipolar lines, where any two views triangulate exactly), the clicks alone
    cannot tell.  The farthest leave-one-out offset is then often the *right*
    click (a wrong middle view's error, amplified by the narrow pair's depth,
    lands farthest in the outer view: trial 14's c84, a mouth corner 40 px off
    in the frontal photograph, dropped the correct 30-degree click and came out
    44 mm off).  So ``prior`` ((c, 3), NaN rows unknown: where the rest of the
    face puts each CP, :func:`place_cps`' template fit to the other CPs) decides:
    the view whose leave-one-out point lies nearest it goes.  Without a prior the
    farthest goes, and the warning names every view that could be wrong.

    Returns ``(X, seen, dropped)``: ``dropped`` lists ``(cp, view, px, n_others, limit, others, dist_mm)``:
    ``others`` the other views that could as well be the wrong one (empty when the clicks tell),
    ``dist_mm`` the distances from ``prior`` of each candidate's point (the dropped view's first; () without).
    """
    seen = seen.copy()
    dropped = []
    c, N = seen.shape
    prior = None if prior is None else np.asarray(prior, float)
    for _ in range(N):
        cand = seen.sum(1) >= 3
        if not cand.any():
            break
        off = np.full((c, N), -np.inf)
        X_loo = np.full((c, N, 3), np.nan)
        for j in range(N):
            m = cand & seen[:, j]
            if not m.any():
                continue
            s_j = seen[m].copy()
            s_j[:, j] = False
            Xj = refine_points(triangulate_dlt(xn[m], s_j, R, t), uv[m], s_j, K, R, t)
            pj, _ = _project_ideal(Xj, K, R, t)
            e = np.linalg.norm(pj - uv[m], axis=2)
            others_ok = np.where(s_j, e <= 0.5 * limit[None], True).all(1)
            bad = others_ok & (e[:, j] > limit[j])
            off[np.flatnonzero(m)[bad], j] = e[bad, j]
            X_loo[np.flatnonzero(m)[bad], j] = Xj[bad]
        hit = np.isfinite(off).any(1)
        if not hit.any():
            break
        for i in np.flatnonzero(hit):
            cands = np.flatnonzero(np.isfinite(off[i]))
            j = int(np.argmax(off[i]))
            dist = ()
            if len(cands) > 1 and prior is not None and np.all(np.isfinite(prior[i])):
                d = np.linalg.norm(X_loo[i, cands] - prior[i], axis=1)
                j = int(cands[np.argmin(d)])
                dist = tuple(1e3 * float(x) for x in [d[cands == j][0], *d[cands != j]])
            seen[i, j] = False
            others = tuple(int(k) for k in cands if k != j)
            dropped.append((int(i), j, float(off[i, j]), int(seen[i].sum()), float(limit[j]), others, dist))
        redo = hit
        X = X.copy()
        X[redo] = refine_points(triangulate_dlt(xn[redo], seen[redo], R, t), uv[redo], seen[redo], K, R, t)
    return X, seen, dropped


# --------------------------------------------------------------------------
# CPs seen in fewer than two photographs


def ray_mesh_hits(origins: np.ndarray, directions: np.ndarray, V: np.ndarray, F: np.ndarray) -> list[np.ndarray]:
    """Distances along each ray to every crossing of a triangle mesh.

    Parameters
    ----------
    origins : (r, 3) float
    directions : (r, 3) float, unit vectors
    V : (n, 3) float, F : (m, 3) int

    Returns
    -------
    list of r arrays, each the sorted distances ``lam > 0`` where
    ``origin + lam * direction`` crosses a triangle (crossings closer than
    1e-9 of the mesh size merged: a ray through a shared edge counts once).

    Notes
    -----
    Moller-Trumbore on the triangles whose bounding sphere the ray's line
    meets (one vectorised pass over the faces per ray; there are tens of rays).
    The face centres' offsets from an origin and their squared lengths are
    computed once per distinct origin (the rays of one camera share them) and
    the spheres' squared radii once: the same numbers as per ray (issue 12).
    The last mesh's crossings are kept per ray (:data:`_HITS_MEMO`): a ray
    asked again on the same ``V`` and ``F`` is not cast again.
    """
    O = np.reshape(np.asarray(origins, float), (-1, 3))
    Dr = np.reshape(np.asarray(directions, float), (-1, 3))
    digest = _mesh_digest(V, F)
    if _HITS_MEMO.get("mesh") != digest:
        _HITS_MEMO.clear()
        _HITS_MEMO.update(mesh=digest, rays={})
    known = _HITS_MEMO["rays"]
    keys = [o.tobytes() + d.tobytes() for o, d in zip(O, Dr)]
    todo = list({key: i for i, key in reversed(list(enumerate(keys))) if key not in known}.values())  # first of each
    if todo:
        for i, h in zip(todo, _ray_mesh_hits(O[todo], Dr[todo], V, F)):
            known[keys[i]] = h
    return [known[key].copy() for key in keys]


#: the crossings :func:`ray_mesh_hits` found on the last mesh it was given: ``{"mesh": digest, "rays": {ray bytes:
#: crossings}}``.  The re-read of the one-view CPs' depths (``pipeline._reread_depths``) casts the rays
#: :func:`place_cps` cast through the same body (issue 12); a ray asked again on the same mesh (the same bytes of
#: ``V`` and ``F``) gets the crossings found the first time (a copy), any other is computed.
_HITS_MEMO: dict = {}


def _mesh_digest(V, F) -> bytes:
    """A digest of the bytes, dtypes and shapes of ``V`` and ``F`` (what :func:`ray_mesh_hits`' memo is keyed by)."""
    import hashlib

    h = hashlib.blake2b(digest_size=20)
    for a in (np.ascontiguousarray(V, dtype=float), np.ascontiguousarray(F, dtype=np.int64)):
        h.update(repr(a.shape).encode())
        h.update(memoryview(a).cast("B"))
    return h.digest()


def _ray_mesh_hits(origins, directions, V, F) -> list[np.ndarray]:
    """:func:`ray_mesh_hits` without its memo."""
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    A, B, C = V[F[:, 0]], V[F[:, 1]], V[F[:, 2]]
    ctr = (A + B + C) / 3.0
    rad = np.sqrt(np.max([np.einsum("ij,ij->i", P - ctr, P - ctr) for P in (A, B, C)], axis=0))
    reach2 = (rad * (1 + 1e-9) + 1e-12) ** 2
    size = float(np.ptp(V, axis=0).max()) if len(V) else 1.0
    O = np.reshape(np.asarray(origins, float), (-1, 3))
    Dr = np.reshape(np.asarray(directions, float), (-1, 3))
    out = [np.zeros(0)] * len(O)
    by_origin = {}  # origin's bytes -> its rays, in order (one origin's offsets in memory at a time)
    for i, o in enumerate(O):
        by_origin.setdefault(o.tobytes(), []).append(i)
    for rays in by_origin.values():
        w = ctr - O[rays[0]]
        ww = np.einsum("ij,ij->i", w, w)
        sub = _in_cone(w, ww, reach2, Dr[rays]) if len(rays) > 1 else None
        for i in rays:
            out[i] = _crossings(O[i], Dr[i], w, ww, reach2, rad, V, F, size, sub)
    return out


def _in_cone(w, ww, reach2, D) -> np.ndarray | None:
    """The faces (indices, ascending) whose bounding sphere can meet a ray of one origin along any of ``D`` (k, 3),
    a superset of those :func:`_crossings`' sphere test keeps; None: all (the rays spread beyond 60 degrees).

    The rays lie within ``theta`` of their mean direction ``a``; a sphere of radius ``r`` whose centre ``w``
    (from the origin, ``L = |w|``) lies within ``r`` of a ray's line and in front is within ``theta + asin(r / L)`` of
    ``a``: ``w . a >= L cos(theta + phi)``, ``sin phi = r / L``, with margins far above the rounding (1e-6 rad,
    1e-9 of ``L``).  A sphere the line meets with its centre behind the origin lies within ``sqrt 2 r`` of it:
    the faces within ``2 r`` are kept.  The rays are then tested on these faces only, by the same arithmetic
    (issue 12: two-photograph captures cast 20-25 rays a camera through the whole body)."""
    a = D.sum(axis=0)
    a = a / np.linalg.norm(a)
    theta = float(np.arccos(np.clip(D @ a, -1.0, 1.0)).max()) + 1e-6
    if not theta < np.pi / 3:
        return None
    L = np.sqrt(ww)
    R = np.sqrt(reach2)
    s = np.minimum(R / np.maximum(L, 1e-300), 1.0)
    bound = np.cos(theta) * np.sqrt(1.0 - s * s) - np.sin(theta) * s  # cos(theta + phi), theta + phi < 150 degrees
    return np.flatnonzero((L <= 2.0 * R) | (w @ a >= L * (bound - 1e-9)))


def _crossings(o, d, w, ww, reach2, rad, V, F, size, sub=None) -> np.ndarray:
    """One ray's crossings (:func:`ray_mesh_hits`): ``w`` the face centres less ``o``, ``ww`` their squared lengths,
    ``reach2`` the bounding spheres' squared radii (widened), ``(V, F)`` the mesh; ``sub``: the faces to test
    (:func:`_in_cone`; None: all)."""
    if sub is None:
        along = w @ d
        perp2 = ww - along ** 2
        cand = np.flatnonzero((perp2 <= reach2) & (along + rad > 0))
    else:
        along = w[sub] @ d
        perp2 = ww[sub] - along ** 2
        cand = sub[(perp2 <= reach2[sub]) & (along + rad[sub] > 0)]
    if len(cand) == 0:
        return np.zeros(0)
    Fc = F[cand]
    A = V[Fc[:, 0]]
    e1, e2 = V[Fc[:, 1]] - A, V[Fc[:, 2]] - A  # (B - A, C - A: the same differences as of every face)
    p = np.cross(d, e2)
    det = np.einsum("ij,ij->i", e1, p)
    ok = np.abs(det) > 1e-300
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)
    s = o - A
    u = np.einsum("ij,ij->i", s, p) * inv
    q = np.cross(s, e1)
    v = (q @ d) * inv
    lam = np.einsum("ij,ij->i", e2, q) * inv
    eps = 1e-12
    hit = ok & (u >= -eps) & (v >= -eps) & (u + v <= 1 + eps) & (lam > 0)
    lam = np.sort(lam[hit])
    if len(lam) > 1:
        lam = lam[np.concatenate([[True], np.diff(lam) > 1e-9 * size])]
    return lam


def hull_intervals(hits: Sequence[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """``(entry, exit)`` (r,) of each ray's first passage through a closed mesh (NaN: no hit / no exit)."""
    entry = np.array([h[0] if len(h) else np.nan for h in hits])
    exit_ = np.array([h[1] if len(h) > 1 else np.nan for h in hits])
    return entry, exit_


def inside_on_ray(lam: np.ndarray, hits: Sequence[np.ndarray], standoff: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lam, gap)``: depths along rays moved out of the gaps between the hull's passages, and where they were.

    A ray can leave the visual hull and enter it again (under the chin: through the chin, out, into the neck);
    the person lies inside the hull, so a CP placed in such a gap (the template's depth there: trial 14's c87,
    a chin_under 13 mm off between the chin's exit and the neck's entry) is certainly wrong.  It goes to the
    next passage, ``standoff`` inside its entry (at most halfway into it): the CP is seen, so it lies where the
    ray meets the person, and beyond the gap is where the template put it (review: never back to the previous
    passage's exit, which would need the flesh behind it no thicker than the stand-off).  ``gap`` (r,) bool: the
    rays whose CP was in a gap.  Rays with fewer than four crossings, or an odd number (a tangent hit), have no
    gap."""
    lam = np.array(lam, float)
    gap = np.zeros(len(lam), bool)
    for i, h in enumerate(hits):
        if len(h) < 4 or len(h) % 2 or not np.isfinite(lam[i]):  # (an odd count: a tangent hit, no sure pairing)
            continue
        h = np.asarray(h, float).reshape(-1, 2)  # (passage, [in, out])
        inside = (h[:, 0] <= lam[i]) & (lam[i] <= h[:, 1])
        if inside.any() or lam[i] < h[0, 0] or lam[i] > h[-1, 1]:
            continue
        k = int(np.searchsorted(h[:, 0], lam[i]))  # the passage after the gap; k - 1 the one before
        so = float(standoff[i]) if np.isfinite(standoff[i]) else 0.0
        lam[i] = h[k, 0] + min(so, 0.5 * (h[k, 1] - h[k, 0]))
        gap[i] = True
    return lam, gap


# Gaussian RBF width for the residual field, as a fraction of the RMS radius of
# the template CPs (0.03 m on the 40-CP makehuman template), and its ridge.
_RBF_WIDTH = 0.45
_RBF_RIDGE = 1e-3


def _rbf(A: np.ndarray, B: np.ndarray, width: float) -> np.ndarray:
    d2 = np.sum((A[:, None, :] - B[None, :, :]) ** 2, axis=2)
    return np.exp(-d2 / (width * width))


#: :func:`similarity_with_rays`: at most this many alternations (each a foot-point step and one Umeyama solve),
#: and the relative change of the feet's positions (of the template's size) below which it stops
RAY_FIT_ITERATIONS = 50
RAY_FIT_TOL = 1e-9


def similarity_with_rays(T_points: np.ndarray, X_points: np.ndarray, T_rays: np.ndarray, O: np.ndarray,
                         D: np.ndarray, *, iterations: int = RAY_FIT_ITERATIONS):
    """Least-squares similarity ``X ~ s R T + t`` from point pairs and from points known to lie on rays.

    The anchors (CPs clicked in two photographs or more) give 3D pairs ``T_i -> X_i``; a CP clicked in one
    photograph gives only its click's ray ``O_j + lam d_j``: the template point ``T_j`` must map onto it.
    Minimises ``sum_i |s R T_i + t - X_i|^2 + sum_j dist(s R T_j + t, ray_j)^2`` (every click weighted alike,
    as the click noise is) by alternation, as ICP does for point-to-line distances (Besl & McKay 1992;
    Umeyama 1991 for each step): the mapped ``T_j``'s foot on its ray is its target, the similarity is refitted
    to all the pairs, until the feet stop moving.  Each step lowers the sum, so it converges; it starts from
    the anchors' own fit.  Along its ray a one-view CP pulls nothing (its foot is where it already is), so it
    constrains what the anchors alone leave loose: the rotation and scale that carry the template's sides
    (jaw, ears, neck), far from the central face the anchors cover.  Not in the paper (issue 11,
    ``benchmarks/results/one_view3.md``).

    Parameters
    ----------
    T_points, X_points : (k, 3) float, anchor pairs (k >= 3, not collinear)
    T_rays : (q, 3) float, template points that lie on the rays ``O + lam D`` (q may be 0)
    O, D : (q, 3) float, ray origins and unit directions

    Returns
    -------
    ``(s, R, t)`` as :func:`facelift.surgery.pyramids.similarity_from_points`
    """
    from facelift.surgery.pyramids import similarity_from_points

    T_points = np.asarray(T_points, float)
    X_points = np.asarray(X_points, float)
    s, R, t = similarity_from_points(T_points, X_points)
    Tq = np.reshape(np.asarray(T_rays, float), (-1, 3))
    if len(Tq) == 0:
        return s, R, t
    O = np.reshape(np.asarray(O, float), (-1, 3))
    D = np.reshape(np.asarray(D, float), (-1, 3))
    A = np.vstack([T_points, Tq])
    size = float(np.linalg.norm(np.ptp(A, axis=0))) or 1.0
    feet = None
    for _ in range(int(iterations)):
        P = s * Tq @ R.T + t
        new = O + np.einsum("ij,ij->i", P - O, D)[:, None] * D
        if feet is not None and np.max(np.abs(new - feet)) < RAY_FIT_TOL * size:
            break
        feet = new
        s, R, t = similarity_from_points(A, np.vstack([X_points, feet]))
    return s, R, t


def fit_template_predictor(template_anchor: np.ndarray, person_anchor: np.ndarray, *, method: str = "rbf",
                           width: float | None = None, rays=None, leave_one_out: bool = True):
    """Map template CP positions to the person's, fitted to the anchored CPs.

    Parameters
    ----------
    template_anchor : (k, 3) float, template positions of the anchored CPs
    person_anchor : (k, 3) float, their 3D positions on the person
    method : ``"similarity"`` (Umeyama's least-squares similarity, as used
        to place the template, paper III-A) or ``"rbf"`` (that similarity
        plus a smooth residual field: Gaussian radial basis functions centred
        on the anchors, which fades back to the similarity away from them)
    width : RBF width in template units (default 0.45 x the RMS radius of
        ``template_anchor``)
    rays : ``(T_q (q, 3), O (q, 3), D (q, 3))``, optional: template points that lie on known rays (CPs
        clicked in one photograph); the similarity is then fitted to the anchors and those rays together
        (:func:`similarity_with_rays`), the residual field to the anchors alone
    leave_one_out : compute ``loo`` (default); False: ``loo`` is NaN (one fit, no refits)

    Returns
    -------
    predict : callable, (q, 3) template positions -> (q, 3) person positions
    loo : (k, 3) float, leave-one-out residuals ``person_anchor[i] - predict_without_i(template_anchor[i])``

    Notes
    -----
    ``X ~ s R T + t`` (:func:`facelift.surgery.pyramids.similarity_from_points`);
    with ``rbf``, ``X ~ s R T + t + sum_j w_j exp(-|T - T_j|^2 / h^2)``,
    ``(K + 1e-3 I) w = X_j - (s R T_j + t)``.
    """
    if method not in ("similarity", "rbf"):
        raise ValueError(f"unknown predictor {method!r} (similarity or rbf)")
    T = np.asarray(template_anchor, float)
    X = np.asarray(person_anchor, float)
    if width is None:
        width = _RBF_WIDTH * float(np.sqrt(np.mean(np.sum((T - T.mean(0)) ** 2, axis=1))))

    predict = _fitted(T, X, method, width, rays)
    loo = np.zeros_like(X) if leave_one_out else np.full_like(X, np.nan)
    if leave_one_out:
        for i, f in enumerate(_refits(T, X, method, width, rays)):
            # (None: the rest collinear: this anchor is needed, its residual unknown)
            loo[i] = np.nan if f is None else X[i] - f(T[i:i + 1])[0]
    return predict, loo


def _fitted(Tk, Xk, method, width, rays):
    """:func:`fit_template_predictor`'s predictor fitted to the anchors ``Tk -> Xk`` (raises FaceliftError when they
    are degenerate)."""
    from facelift.surgery.pyramids import similarity_from_points

    s, R, t = similarity_from_points(Tk, Xk) if rays is None else similarity_with_rays(Tk, Xk, *rays)
    if method == "similarity":
        return lambda Q: s * Q @ R.T + t
    res = Xk - (s * Tk @ R.T + t)
    w = np.linalg.solve(_rbf(Tk, Tk, width) + _RBF_RIDGE * np.eye(len(Tk)), res)
    return lambda Q: s * Q @ R.T + t + _rbf(np.asarray(Q, float), Tk, width) @ w


def _refits(T, X, method, width, rays) -> list:
    """The predictors :func:`_fitted` to the anchors without each one in turn (None where the rest are degenerate).

    The leave-one-out residuals of :func:`fit_template_predictor` and the jackknife of :func:`prediction_spread` refit
    the same anchors with the same width (:func:`place_cps` asks both of its anchors): the fits are made once and
    kept by a digest of their inputs (:data:`_MEMO`; issue 12), each query then evaluated as before."""
    T = np.asarray(T, float)
    X = np.asarray(X, float)
    parts = [T, X, np.asarray(float(width))]
    if rays is not None:
        parts += [np.asarray(a, float) for a in rays]
    key = ("refits", method, rays is None, _clicks_key({}, {}, *parts))
    got = _memo_get(key)
    if got is not None:
        return got
    fits = []
    for i in range(len(T)):  # k is tens: a loop over anchors, each fit a 3x3 SVD and a k x k solve
        keep = np.arange(len(T)) != i
        try:
            fits.append(_fitted(T[keep], X[keep], method, width, rays))
        except FaceliftError:
            fits.append(None)
    return _memo_put(key, fits)


def into_hull(points: np.ndarray, hull, *, query=None) -> np.ndarray:
    """Points outside the visual hull moved to its closest point; the others unchanged.

    The hull contains the person, so a predicted CP outside it is wrong by at
    least its distance to the hull; its closest hull point is nearer the
    truth (``benchmarks/results/views.md`` compares predicted CPs with and
    without this step).

    Parameters
    ----------
    points : (q, 3) float
    hull : Mesh, closed
    query : ``(S, C)``, the points' signed distances and closest points if already asked (:func:`_hull_query`)

    Returns
    -------
    (q, 3) float
    """
    P = np.ascontiguousarray(points, dtype=np.float64)
    if len(P) == 0:
        return P
    S, C = query if query is not None else _hull_query(hull, P)[0][:2]
    return np.where((S > 0)[:, None], C, P)


def _hull_query(hull, *points):
    """``[(S, C, N), ...]``: ``igl.signed_distance`` (pseudonormal sign) of each point set, in one query.

    The hull's pseudonormals and tree are built once for all of them (on a 1.14M-triangle
    body each build is about 2 s); each point's answer does not depend on the others asked with it.
    Built on the faces near the points only (:func:`facelift.geometry.distance.signed_distance`: on 54-84k-triangle
    hulls 5-7 % of them; issue 12): the same distances and signs as on the whole hull, and the same closest
    points and normals but where a point is equally near two faces (at their shared edge or vertex), whose
    closest points may then differ in the last bit (1e-18 m, 10 of t101's 693 points).
    """
    sets = [np.ascontiguousarray(np.reshape(P, (-1, 3)), dtype=np.float64) for P in points]
    Q = np.ascontiguousarray(np.vstack(sets)) if sets else np.zeros((0, 3))
    if len(Q) == 0:
        return [(np.zeros(0), np.zeros((0, 3)), np.zeros((0, 3))) for _ in sets]
    S, _, C, N = signed_distance(Q, hull.V, hull.F)
    C, N = np.reshape(C, (-1, 3)), np.reshape(N, (-1, 3))
    out, i = [], 0
    for P in sets:
        out.append((S[i:i + len(P)], C[i:i + len(P)], N[i:i + len(P)]))
        i += len(P)
    return out


def outside_hull(points: np.ndarray, hull) -> np.ndarray:
    """(q,) how far each point lies outside the visual hull (metres; negative: inside).

    A visual hull contains the person (Laurentini 1994), so CPs measured on
    the person lie inside it, up to the click noise; many CPs far outside say
    that the body is not the visual hull of the photographed person (another
    subject, a wrong frame), which no surgery can repair
    (:func:`facelift.api.check_case` refuses such a case).

    Parameters
    ----------
    points : (q, 3) float
    hull : Mesh, closed, outward oriented

    Returns
    -------
    (q,) float, libigl's signed distance (pseudonormal sign: positive outside)
    """
    import igl

    P = np.ascontiguousarray(np.reshape(points, (-1, 3)), dtype=np.float64)
    if len(P) == 0:
        return np.zeros(0)
    S, _, _, _ = igl.signed_distance(P, np.ascontiguousarray(hull.V, dtype=np.float64),
                                     np.ascontiguousarray(hull.F, dtype=np.int64),
                                     sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    return np.asarray(S, float)


def depth_on_ray(lam_pred: np.ndarray, sigma: np.ndarray, entry: np.ndarray,
                 standoff: np.ndarray | float = 0.0, *, estimate: str = "mode",
                 bound_sd: np.ndarray | float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Depth of a one-view CP along its ray: the prediction, bounded by the visual hull.

    Parameters
    ----------
    lam_pred : (r,) float, the predicted depth (distance from the camera centre)
    sigma : (r,) float, its standard deviation
    entry : (r,) float, the ray's first hit of the hull (NaN if it misses)
    standoff : (r,) float or float, >= 0, how far behind ``entry`` the person
        is known to start along the ray (:func:`hull_standoff`; 0: the hull
        alone)
    estimate : ``"mode"`` (default) or ``"mean"``: the bounded posterior's mode or mean
    bound_sd : (r,) float or float, > 0, or None: how uncertain the stand-off itself is (metres along the
        ray; :func:`standoff_sd`).  None: the bound is taken as exact (the sd below)

    Returns
    -------
    lam : (r,) float, ``max(entry + standoff, lam_pred)`` (the mode), or ``lam_pred + sigma z`` (the mean)
    sd : (r,) float, standard deviation of the depth given the bound; with ``bound_sd``, the root-mean-square
        distance of ``lam`` from the depth under the posterior with an uncertain bound (below)

    Notes
    -----
    The hull contains the person, so the true depth ``lam >= entry``, and
    ``lam >= entry + standoff`` where the hull is known to be loose.  With
    the prediction ``lam ~ N(lam_pred, sigma^2)`` the posterior is that
    normal truncated to the bound ``b = entry + standoff``: ``[b, inf)``; its
    mode is ``max(b, lam_pred)`` and its standard deviation, with
    ``a = (b - lam_pred) / sigma``,
    ``z = phi(a) / (1 - Phi(a))``, is ``sigma sqrt(1 + a z - z^2)``.

    The stand-off is an estimate (the hull's looseness over the incidence cosine), as uncertain as the
    looseness is over that cosine: along a grazing ray a bound taken as exact claims a small sd for a CP
    that sits on it many millimetres off (on the evaluation captures of ``bench_accuracy_raw.py``, 9 of 164
    one-view CPs more than 3 sd off, ``benchmarks/results/one_view3.md``).  With ``bound_sd = s_b`` the
    posterior is ``p(x) ~ N(x; lam_pred, sigma^2) Phi((x - b) / s_b)`` on ``x >= entry`` (the hull's own
    bound stays hard: it contains the person), and ``sd = sqrt(E_p[(x - lam)^2])`` (numerically, on
    :data:`_POSTERIOR_SAMPLES` points): the placed depth ``lam`` is unchanged, its error honest.
    """
    from scipy.stats import norm

    lam_pred = np.asarray(lam_pred, float)
    sigma = np.asarray(sigma, float)
    hard = np.asarray(entry, float)
    entry = hard + np.asarray(standoff, float)
    bounded = np.isfinite(entry)
    lam = np.where(bounded, np.fmax(entry, lam_pred), lam_pred)
    with np.errstate(over="ignore", invalid="ignore"):
        a = np.where(bounded, (entry - lam_pred) / np.maximum(sigma, 1e-300), -np.inf)
    a = np.minimum(a, 30.0)  # far behind the prediction: sd ~ sigma / a, below 3 % of sigma from here on
    z = np.exp(norm.logpdf(a) - norm.logsf(a))
    z = np.where(np.isfinite(a), z, 0.0)
    aa = np.where(np.isfinite(a), a, 0.0)
    sd = sigma * np.sqrt(np.clip(1.0 + aa * z - z * z, 0.0, 1.0))
    if estimate == "mean":
        lam = np.where(bounded & np.isfinite(a), lam_pred + sigma * z, lam)
    elif estimate != "mode":
        raise ValueError(f"estimate must be 'mode' or 'mean', got {estimate!r}")
    if bound_sd is not None:
        sb = np.broadcast_to(np.asarray(bound_sd, float), lam.shape)
        soft = bounded & np.isfinite(sigma) & (sigma > 0) & np.isfinite(sb) & (sb > 0)
        if soft.any():
            sd = np.array(sd, copy=True)
            sd[soft] = _soft_bound_rms(lam_pred[soft], sigma[soft], entry[soft], sb[soft],
                                       np.broadcast_to(hard, lam.shape)[soft], lam[soft])
    return lam, sd


#: :func:`depth_on_ray`'s samples of the posterior with an uncertain bound, over -+8 sd round the prediction and the bound
_POSTERIOR_SAMPLES = 2001


def _soft_bound_rms(mu, sigma, b, sb, hard, at) -> np.ndarray:
    """(r,) ``sqrt(E[(x - at)^2])`` under ``p(x) ~ N(x; mu, sigma^2) Phi((x - b) / sb)`` on ``x >= hard`` (sampled)."""
    from scipy.stats import norm

    w = 8.0 * np.maximum(sigma, sb)
    lo = np.maximum(np.minimum(mu, b) - w, hard)
    hi = np.maximum(np.maximum(mu, b) + w, lo + 1e-9)
    x = lo[:, None] + np.linspace(0.0, 1.0, _POSTERIOR_SAMPLES)[None] * (hi - lo)[:, None]
    logp = norm.logpdf(x, mu[:, None], sigma[:, None]) + norm.logcdf((x - b[:, None]) / sb[:, None])
    p = np.exp(logp - logp.max(axis=1, keepdims=True))
    return np.sqrt(np.sum(p * (x - at[:, None]) ** 2, axis=1) / np.sum(p, axis=1))


def standoff_sd(anchor_depths: np.ndarray, cos: np.ndarray) -> np.ndarray:
    """(r,) how uncertain :func:`hull_standoff` is along each ray (metres): the looseness' spread over the cosine.

    The stand-off is the hull's looseness (one number for the head: the anchors' first quartile depth inside
    it) over the incidence cosine; the looseness varies over the head as the anchors' depths do, so its
    uncertainty is their spread, the interquartile range over 1.349 (a normal's sd), and along the ray
    that over the same floored cosine (:data:`_STANDOFF_MIN_COS`): a grazing ray's stand-off is the least
    certain.  NaN with fewer than two depths.

    Parameters
    ----------
    anchor_depths : (k,) float, the anchors' depths inside the hull (metres, >= 0)
    cos : (r,) float, ``|n . d|`` at each ray's entry (:func:`_incidence_cos`)
    """
    dep = np.asarray(anchor_depths, float)
    dep = dep[np.isfinite(dep)]
    cos = np.asarray(cos, float)
    if len(dep) < 2:
        return np.full(cos.shape, np.nan)
    q1, q3 = np.percentile(dep, [25.0, 75.0])
    return (q3 - q1) / 1.349 / np.maximum(cos, _STANDOFF_MIN_COS)


def _incidence_cos(N: np.ndarray, D: np.ndarray) -> np.ndarray:
    """(r,) ``|n . d| / |n|``: the cosine between each ray and the hull's normal where it enters."""
    N = np.reshape(np.asarray(N, float), (-1, 3))
    return np.abs(np.einsum("ij,ij->i", N, D)) / np.maximum(np.linalg.norm(N, axis=1), 1e-300)


def depth_from_surface(O: np.ndarray, D: np.ndarray, X: np.ndarray, entry: np.ndarray | None = None) -> np.ndarray:
    """Depth along each ray of a point that a surface fit moved: ``max(d . (X - C), entry)``.

    A CP clicked in one photograph lies on its click's ray ``C + lam d``; when a
    fit to the other photographs (their silhouettes and patches, with the CP
    free) has moved the surface point ``X`` that was the CP, the CP's depth is
    read from ``X`` along the ray and the lateral part of the move dropped (the
    click fixes it).  The visual hull contains the person, so the depth is no
    nearer than the ray's first hit ``entry`` (Laurentini 1994).

    Parameters
    ----------
    O, D : (r, 3) float, ray origins (camera centres) and unit directions
    X : (r, 3) float, the moved surface points
    entry : (r,) float, the rays' first hits of the hull (NaN: none, no bound), or None

    Returns
    -------
    (r,) float, the depths ``lam``
    """
    lam = np.einsum("ij,ij->i", np.asarray(X, float) - O, D)
    if entry is None:
        return lam
    entry = np.asarray(entry, float)
    return np.where(np.isfinite(entry), np.fmax(lam, entry), lam)


#: cosine floor of :func:`hull_standoff`: a grazing ray's stand-off is at most 1 / 0.3 ~ 3.3 x the offset
_STANDOFF_MIN_COS = 0.3


def hull_standoff(O: np.ndarray, D: np.ndarray, entry: np.ndarray, exit_: np.ndarray, hull,
                  offset: float | np.ndarray, *, normals=None) -> np.ndarray:
    """How far behind its first hit of the hull a ray meets the person, when the hull is ``offset`` too big.

    Parameters
    ----------
    O, D : (r, 3) float, ray origins and unit directions
    entry, exit_ : (r,) float, the ray's first passage through the hull (:func:`hull_intervals`; NaN: none)
    hull : Mesh, closed, outward oriented
    offset : float or (r,) float, >= 0, the hull's looseness (distance from the person's
        skin out to the hull, :func:`facelift.surgery.deform.hull_offset_from_cps`), one or one per ray
    normals : the hull's (pseudo)normals at the entry points ``O + entry D`` of the rays that hit
        it (``igl.signed_distance``'s ``N``, :func:`_hull_query`), if already asked

    Returns
    -------
    (r,) float, ``min(offset / max(cos, 0.3), (exit - entry) / 2)`` with
    ``cos = |n . d|``, ``n`` the hull's normal at the entry; 0 where the ray
    misses the hull.

    Notes
    -----
    A visual hull contains the person (Laurentini 1994), so where it is
    ``offset`` out from the skin along its normal a ray entering it at
    incidence ``cos`` reaches the skin about ``offset / cos`` further on
    (a plane ``offset`` inside the tangent plane).  The cosine is floored at
    0.3 for grazing rays, where the plane approximation fails, and the
    stand-off is capped at half the ray's passage so that a thin part of the
    hull (an ear) is never crossed.  ``benchmarks/results/one_view_depth.md``
    measures it on the tuning captures.
    """
    import igl

    entry = np.asarray(entry, float)
    out = np.zeros(len(entry))
    ok = np.isfinite(entry)
    offset = np.broadcast_to(np.asarray(offset, float), entry.shape)
    if not np.any(offset[ok] > 0):
        return out
    if normals is None:
        E = O[ok] + entry[ok, None] * D[ok]
        _, _, _, N = igl.signed_distance(np.ascontiguousarray(E, dtype=np.float64),
                                         np.ascontiguousarray(hull.V, dtype=np.float64),
                                         np.ascontiguousarray(hull.F, dtype=np.int64),
                                         sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)
    else:
        N = normals
    cos = _incidence_cos(N, D[ok])
    s = np.maximum(offset[ok], 0.0) / np.maximum(cos, _STANDOFF_MIN_COS)
    half = 0.5 * (np.asarray(exit_, float)[ok] - entry[ok])
    out[ok] = np.where(np.isfinite(half), np.minimum(s, np.maximum(half, 0.0)), s)
    return out


def click_rays(cameras: Mapping[str, Camera], points_2d, names, views):
    """``(O, D, J)``: camera centre (r, 3), unit direction (r, 3) and view index (r,) of the first click of each named CP.

    ``views``: the camera names in column order (sorted ``points_2d`` keys); a CP's first view clicking it is used.
    """
    O, D, J = [], [], []
    for n in names:
        j = next(j for j, v in enumerate(views) if n in points_2d[v])
        cam = cameras[views[j]]
        xn = cam.normalized(np.asarray(points_2d[views[j]][n], float)[None])[0]
        d = cam.R.T @ np.array([xn[0], xn[1], 1.0])
        O.append(cam.center)
        D.append(d / np.linalg.norm(d))
        J.append(j)
    return np.reshape(O, (-1, 3)), np.reshape(D, (-1, 3)), np.asarray(J, np.int64)


_click_rays = click_rays  # the name used before it was public


#: a 2D normal's median error radius over its per-axis sd, ``sqrt(2 ln 2)``: a detection's expected (median) pixel
#: error (:attr:`facelift.detection.detect.PhotoDetection.expected_px`) over this is its per-axis sd
MEDIAN_TO_SD_2D = float(np.sqrt(2.0 * np.log(2.0)))
#: a click's per-axis pixel sd when the case's own reprojection noise cannot be measured (too few triangulated CPs)
CLICK_SD_PX_DEFAULT = 1.0


def click_noise_px(tri: Triangulation) -> float:
    """The clicks' per-axis pixel sd measured on the triangulated CPs: the pooled reprojection RMS corrected for the
    3 fitted degrees of freedom, ``sigma_px^2 = sum e^2 / (2 n - 3 c)`` (Hartley & Zisserman 5.1.3); NaN without
    degrees of freedom."""
    seen = ~np.isnan(tri.errors)
    dof = 2 * int(seen.sum()) - 3 * len(tri.names)
    return float(np.sqrt(np.nansum(tri.errors ** 2) / dof)) if dof > 0 else float("nan")


def click_sd_px(names: Sequence[str], views: Sequence[str], points_2d_sd_px, default_px: float) -> np.ndarray:
    """(c, N) per-axis pixel sd of each CP's click or detection in each view: ``points_2d_sd_px[view][cp]`` where
    given and finite (a detection's expected error, :func:`facelift.detection.detect.auto_case`), else
    ``default_px`` (the case's measured click noise, :func:`click_noise_px`)."""
    S = np.full((len(names), len(views)), float(default_px))
    for j, v in enumerate(views):
        given = (points_2d_sd_px or {}).get(v) or {}
        for i, n in enumerate(names):
            x = given.get(n)
            if x is not None and np.isfinite(float(x)) and float(x) > 0:
                S[i, j] = float(x)
    return S


def lateral_sd(sd_px: np.ndarray, depth: np.ndarray, focal: np.ndarray) -> np.ndarray:
    """Per-axis sd (metres) across the viewing ray of a point ``depth`` metres in front of a camera of focal length
    ``focal`` pixels, clicked with a per-axis pixel sd ``sd_px``: the pinhole's ``sd_px depth / focal``
    (Hartley & Zisserman 6.1).  Broadcasts."""
    return np.asarray(sd_px, float) * np.asarray(depth, float) / np.asarray(focal, float)


def triangulated_radius(X: np.ndarray, centers: np.ndarray, seen: np.ndarray, lateral: np.ndarray) -> np.ndarray:
    """(c,) the RMS 3D error (metres; the radius ``sqrt(trace Cov)``) of points triangulated from clicks.

    First-order error propagation (Hartley & Zisserman 12.2, 5.2.1): a click with lateral sd ``l_j`` (metres at the
    point, :func:`lateral_sd`) constrains the two directions across its ray, information
    ``(I - d_j d_j^T) / l_j^2``; ``Cov = (sum_j (I - d_j d_j^T) / l_j^2)^-1`` over the views that see the point.
    Two rays at angle ``theta`` with equal ``l``: ``trace Cov = l^2 (2 / sin^2 theta + 1 / 2)``.

    X : (c, 3); centers : (N, 3) camera centres; seen : (c, N) bool; lateral : (c, N) metres (ignored where unseen).
    NaN for a point seen fewer than twice.
    """
    X = np.asarray(X, float).reshape(-1, 3)
    d = X[:, None, :] - np.asarray(centers, float)[None]
    d /= np.linalg.norm(d, axis=2, keepdims=True)
    # a lateral sd of 0 (exact clicks: a zero residual) floored at a nanometre, so the information stays finite
    lat = np.maximum(np.where(seen, np.nan_to_num(np.asarray(lateral, float), nan=1.0), 1.0), 1e-9)
    w = np.where(seen, 1.0 / lat ** 2, 0.0)
    M = np.einsum("cj,ab->cab", w, np.eye(3)) - np.einsum("cj,cja,cjb->cab", w, d, d)
    ok = seen.sum(axis=1) >= 2
    out = np.full(len(X), np.nan)
    if ok.any():
        ev = np.linalg.eigvalsh(M[ok])
        # rays from one direction (the depth undetermined): an infinite radius, not a huge finite one
        flat = ev[:, 0] <= 1e-12 * ev[:, -1]
        with np.errstate(divide="ignore"):
            r = np.sqrt(np.sum(1.0 / np.maximum(ev, 1e-300), axis=1))
        out[ok] = np.where(flat, np.inf, r)
    return out


def legacy_sigma_mm(tri: Triangulation, cameras: Mapping[str, Camera]) -> np.ndarray:
    """(c,) the triangulated CPs' sigma (mm) before ``benchmarks/results/sd.md``: the pooled click noise's lateral
    error ``sigma_px z / f`` over ``sin(ray angle)``, shrunk by ``sqrt(2 / n_views)`` (roughly the depth sd alone;
    ``|e| / sigma`` RMS 1.6 as a radius).  What :attr:`Triangulation.trust_sigma_mm` holds for them."""
    c = len(tri.names)
    if c == 0:
        return np.zeros(0)
    seen = ~np.isnan(tri.errors)
    n_obs = int(seen.sum())
    dof = 2 * n_obs - 3 * c
    sigma_px = float(np.sqrt(np.nansum(tri.errors ** 2) / dof)) if dof > 0 else np.nan
    cams = [cameras[v] for v in tri.views]
    z = np.stack([cam.depth(tri.X) for cam in cams], axis=1)
    f = np.array([0.5 * (cam.K[0, 0] + cam.K[1, 1]) for cam in cams])
    lateral = np.nanmean(np.where(seen, z / f[None, :], np.nan), axis=1) * sigma_px
    s = np.sin(np.radians(np.clip(tri.angle_deg, 1.0, 90.0)))
    return 1e3 * lateral / s * np.sqrt(2.0 / seen.sum(axis=1))


def _triangulated_sigma_mm(tri: Triangulation, cameras: Mapping[str, Camera], sd_px=None) -> np.ndarray:
    """(c,) the RMS 3D error (mm, the radius) of triangulated CPs (:func:`triangulated_radius`).

    A click's pixel sd is the case's measured click noise (:func:`click_noise_px`), or a detection's own expected
    error where ``sd_px`` ((c, N), :func:`click_sd_px`) says, whichever is larger (a detector's bias is consistent
    across views: the reprojection residuals do not see it).
    """
    c = len(tri.names)
    if c == 0:
        return np.zeros(0)
    seen = ~np.isnan(tri.errors)
    noise = click_noise_px(tri)
    noise = CLICK_SD_PX_DEFAULT if not np.isfinite(noise) else noise
    S = np.full(seen.shape, noise) if sd_px is None else np.maximum(np.asarray(sd_px, float), noise)
    cams = [cameras[v] for v in tri.views]
    z = np.stack([cam.depth(tri.X) for cam in cams], axis=1)
    f = np.array([0.5 * (cam.K[0, 0] + cam.K[1, 1]) for cam in cams])
    lat = lateral_sd(S, z, f[None, :])
    return 1e3 * triangulated_radius(tri.X, np.stack([cam.center for cam in cams]), seen, lat)


#: :func:`place_cps`: a one-view CP's depth sd along its ray from the prediction at least :func:`predicted_sd` (per
#: axis) there, the sd a CP clicked nowhere gets at that place, not only the residuals' RMS along the ray (the
#: residuals are the anchors', and the template fits the side of the face worst; benchmarks/results/sd.md)
ONE_VIEW_PREDICTED_SD = True
#: :func:`place_cps`: a one-view CP this many times the anchors' deepest depth inside the visual hull behind the
#: hull's first hit along its ray is warned of (benchmarks/results/sd.md: the trial's c33, a fist at the chin:
#: chin_under 49 mm, throat 54; the deepest otherwise a tragus under hair, 39 mm, on c32; the anchors' deepest
#: 12-13 mm)
OCCLUDED_DEPTH = 3.0
#: :func:`place_cps`: the least depth behind the hull's first hit (metres) :func:`occluded_warnings` warns of
OCCLUDED_MIN_M = 0.030


#: :func:`graze_length`: a ray within this distance (metres) of the hull's surface is taken as touching it (a raw
#: voxel hull's terraces, a mesher's rounding); with :data:`GRAZE_WARN_M`, chosen on trial 15's t15_01-10, i11_01-12
#: and t101-t104 (312 one-view CPs, benchmarks/results/graze_s13.md): the warning named 7 CPs, the two placed more
#: than 10 mm off among them
GRAZE_TOL_M = 0.002
#: :func:`place_cps`: a one-view CP held at the hull's bound whose ray grazes the hull for longer than this
#: (metres) before entering it is warned of
GRAZE_WARN_M = 0.010
#: :func:`graze_length` looks this far (metres) in front of a ray's first hit
GRAZE_REACH_M = 0.040
#: :func:`graze_length`'s sampling step (metres)
GRAZE_STEP_M = 0.0005


def _graze_back(reach: float, step: float) -> np.ndarray:
    """The distances back from a ray's first hit that :func:`graze_points` samples and :func:`graze_length` reads."""
    return np.arange(0.0, reach + 0.5 * step, step)


def graze_points(O: np.ndarray, D: np.ndarray, entry: np.ndarray, *, reach: float = GRAZE_REACH_M,
                 step: float = GRAZE_STEP_M) -> np.ndarray:
    """(h, s, 3) the points :func:`graze_length` asks the hull's distance of: every ``step`` back from each hitting
    ray's ``entry`` (rows: the rays with a finite ``entry``, in order) up to ``reach``."""
    entry = np.asarray(entry, float)
    hit = np.flatnonzero(np.isfinite(entry))
    back = _graze_back(reach, step)
    return O[hit, None, :] + (entry[hit, None, None] - back[None, :, None]) * D[hit, None, :]


def graze_length(O: np.ndarray, D: np.ndarray, entry: np.ndarray, hull, *, tol: float = GRAZE_TOL_M,
                 reach: float = GRAZE_REACH_M, step: float = GRAZE_STEP_M, distances=None) -> np.ndarray:
    """(r,) how far (metres) each ray runs within ``tol`` of the hull's surface right before its first hit.

    A ray that meets the hull head on is within ``tol`` of it for about ``tol / cos`` before the hit; one that
    runs along it (tangent to a cheek, along a voxel hull's terrace) stays that close for centimetres, and the hull
    is only as exact as its voxels: the person may touch the ray anywhere along that stretch, so the first hit
    says little about the depth of a CP seen from there.  Sampled every ``step`` back from ``entry`` up to
    ``reach`` (returned when the ray is that close all the way); NaN where the ray misses the hull.
    ``distances``: the hull's signed distances at :func:`graze_points` if already asked (``hull`` is then unused).
    """
    entry = np.asarray(entry, float)
    out = np.full(len(entry), np.nan)
    hit = np.flatnonzero(np.isfinite(entry))
    if len(hit) == 0:
        return out
    back = _graze_back(reach, step)
    if distances is None:
        (distances, _, _), = _hull_query(hull, graze_points(O, D, entry, reach=reach, step=step).reshape(-1, 3))
    away = np.reshape(distances, (len(hit), len(back))) > tol
    first = np.where(away.any(axis=1), np.argmax(away, axis=1), len(back) - 1)
    out[hit] = back[first]
    return out


def graze_sd(sd: np.ndarray, length: np.ndarray, *, limit: float = GRAZE_WARN_M) -> np.ndarray:
    """(r,) a one-view CP's sd (metres) with its ray's grazing stretch where :func:`graze_warnings` names it
    (``length`` > ``limit``; NaN: not held): the person may touch the ray anywhere along the stretch in front of the
    CP, which sits at its end, so the RMS distance of a uniform over it from that end, ``length / sqrt 3``, in
    quadrature.  Elsewhere ``sd`` unchanged (a head-on hit's own tolerance is the hull's looseness, already in
    ``sd``).  An empirical widening of the tail more than a model: on the choosing captures of ``graze_s13.md``
    the one-view CPs' error / sigma RMS went 0.80 -> 0.68, none above 3 (two before)."""
    g = np.nan_to_num(np.asarray(length, float))
    return np.where(g > limit, np.sqrt(np.asarray(sd, float) ** 2 + g ** 2 / 3.0), sd)


def graze_warnings(names: Sequence[str], views: Sequence[str], length: np.ndarray, *,
                   limit: float = GRAZE_WARN_M, tol: float = GRAZE_TOL_M) -> list[str]:
    """One line per CP clicked in one photograph, held at the visual hull's first hit along its ray, whose ray
    grazes the hull for longer than ``limit`` metres before that hit (``length`` (r,) metres, :func:`graze_length`;
    NaN: not held or no hit)."""
    out = []
    for n, v, g in zip(names, views, np.asarray(length, float)):
        if np.isfinite(g) and g > limit:
            mm = f"{int(np.ceil(1e3 * g - 1e-6))} mm" + (" or more" if g >= GRAZE_REACH_M - 1e-9 else "")
            out.append(f"CP '{n}': its ray in view '{v}' grazes the visual hull (within {1e3 * tol:.0f} mm of its "
                       f"surface for {mm} before entering it), so the hull says little about its depth; "
                       f"placed where the ray enters the hull, it may be that far off along the ray or more: click "
                       f"'{n}' in a second photograph that sees it")
    return out


def occluded_warnings(names: Sequence[str], views: Sequence[str], behind: np.ndarray, *, limit: float) -> list[str]:
    """One line per CP clicked in one photograph that lies more than ``limit`` metres behind the visual hull's first
    hit along its ray (``behind`` (r,) metres, NaN where the ray misses): the hull in front of it is something else
    (a hand, hair, a prop), so its depth is the template's prediction alone and its sigma may be optimistic."""
    out = []
    for n, v, b in zip(names, views, np.asarray(behind, float)):
        if np.isfinite(b) and b > limit:
            out.append(f"CP '{n}': placed {1e3 * b:.0f} mm behind the visual hull's surface along its ray in view "
                       f"'{v}' (something in front of it there: a hand, hair, a prop?); its depth is the template's "
                       f"guess alone: check photograph '{v}' and click '{n}' in a second photograph that sees it")
    return out


def place_cps(cameras: Mapping[str, Camera], points_2d: Mapping[str, Mapping[str, Sequence[float]]],
              names: Sequence[str], template_cps: np.ndarray, hull, *, given: Mapping[str, np.ndarray] | None = None,
              template_names: Sequence[str] | None = None, predictor: str = "rbf", warn_px: float = 3.0,
              min_angle_deg: float = 5.0, hull_offset: float | str = "auto", depth_rule: str = "mode",
              ray_fit: bool = False, template_tightness: np.ndarray | None = None,
              level_cps: np.ndarray | None = None, convex_stat: str = "median",
              chin_profile: bool = False, points_2d_sd_px: Mapping[str, Mapping[str, float]] | None = None,
              occluded_depth: float = OCCLUDED_DEPTH, level_ceiling: bool = False) -> Triangulation:
    """3D positions for the named CPs, whatever the number of photographs that show them.

    Paper III-A (triangulation), extended to CPs seen in fewer than two photographs.

    Parameters
    ----------
    cameras : name -> Camera
    points_2d : camera name -> {CP name -> (u, v) pixels}
    names : CPs to place (those without ``given`` positions)
    template_cps : (c_t, 3) float, the template's CP positions, rows in ``template_names`` order
    hull : Mesh, the visual hull (the case's body), same frame as the cameras
    given : CP name -> (3,) known 3D positions (``points_3d``): anchors, not placed
    template_names : names of the rows of ``template_cps`` (default ``names``)
    predictor : ``"rbf"`` or ``"similarity"``, see :func:`fit_template_predictor`
    hull_offset : how much too big the hull is, in metres, for the one-view
        CPs' bound; ``"auto"`` (default): the first quartile of the anchors'
        depths inside it (:func:`facelift.surgery.deform.hull_offset_from_cps`,
        capped at 3 % of their bounding-box diagonal); 0: the hull alone
    depth_rule : ``"mode"`` (default: ``max(bound, prediction)``) or ``"mean"`` (the bounded posterior's mean,
        :func:`depth_on_ray`)
    ray_fit : fit the template -> person similarity to the anchors and the one-view CPs' rays together
        (:func:`similarity_with_rays`) instead of the anchors alone
    template_tightness : (c_t,) float or None, the template CPs' depth inside the convex hull of their
        head's horizontal section (:func:`facelift.surgery.deform.slice_tightness`, template units), rows in
        ``template_names`` order: a one-view CP the template puts on that hull (depth below
        :data:`CONVEX_TOL` once scaled to the person) is placed on its ray as deep inside the visual hull as
        the hull's looseness read at the anchors (:func:`convex_level`), not at the template's prediction.
        None (default): the prediction bounded by the hull for every one-view CP.  Needs ``hull_offset="auto"``.
    level_cps : (c_t,) bool or None, the template CPs that ``template_tightness`` may place so (default all;
        the pipeline: those below the template's barycenter, :data:`facelift.surgery.pipeline.CP_CONVEX_LEVEL`)
    convex_stat : the looseness :func:`convex_level` reads at the anchors: ``"median"`` or ``"q3"``
    level_ceiling : with ``template_tightness``, the level only bounds those CPs' depth from behind (``min`` of
        the placed depth and the level, where the placed depth is within the ray's first passage through the hull:
        :func:`_on_convex_level`'s ``ceiling``); False (default): the level replaces it
    chin_profile : a ``chin_under`` clicked nowhere is read from the hull's profile between the ``chin`` and
        ``throat`` anchors (:func:`chin_under_from_profile`, moved in by the hull's looseness), not predicted by
        the template; off by default (the pipeline: :data:`facelift.surgery.pipeline.CP_CHIN_PROFILE`)
    points_2d_sd_px : camera name -> {CP name -> per-axis pixel sd} of the detected CPs (``run --auto``:
        ``case.raw["points_2d_sd_px"]``, :func:`facelift.detection.detect.auto_case`); the others (clicks) at the
        case's measured click noise (:func:`click_noise_px`).  Report-only: it changes ``sigma_mm``, never ``X``.
    occluded_depth : a CP clicked in one photograph placed more than this many times the anchors' deepest depth
        inside the visual hull (at least :data:`OCCLUDED_MIN_M`) behind the hull's first hit along its ray gets a
        warning (something stands between the camera and the CP: a hand, hair; its depth is the template's alone)

    Returns
    -------
    Triangulation, rows in ``names`` order, with ``source`` and ``sigma_mm``: every source's sigma is the RMS 3D
    error it expects (the radius ``sqrt(trace Cov)``, mm), so ``|error| / sigma`` has RMS 1 when it is honest.

    Raises
    ------
    TriangulationError
        Fewer anchors (CPs clicked in >= 2 photographs, or given) than
        :func:`placement_shortfall` accepts, naming the CPs clicked in one
        photograph or none; a triangulated CP behind a camera.

    Notes
    -----
    1. CPs clicked in >= 2 photographs: :func:`triangulate_cps`.
    2. Template -> person map fitted to the anchors, with leave-one-out
       residuals ``r_i`` (:func:`fit_template_predictor`).
    3. A CP clicked in one photograph lies on the ray ``C + lam d`` of its
       click.  The predictor gives ``lam_pred = d . (X_pred - C)`` with
       ``sigma^2 = mean_i (r_i . d)^2``; the hull (which contains the
       person) bounds ``lam >= entry + standoff``, its first hit plus the
       hull's looseness over the incidence cosine (:func:`hull_standoff`):
       :func:`depth_on_ray`.  The stand-off is itself uncertain, by the
       anchors' depth spread over the same cosine (:func:`standoff_sd`), and
       the sd told (``sigma_mm``) includes it: a CP truncated to its bound
       along a grazing ray no longer claims to be well placed
       (``benchmarks/results/one_view3.md``).  ``ray_fit``: the similarity of
       step 2 also fitted to these rays (:func:`similarity_with_rays`).  The sigma told is the radius
       ``sqrt(sd_depth^2 + 2 (s z / f)^2)``: the depth's (with ``sigma`` at least :func:`predicted_sd` there,
       :data:`ONE_VIEW_PREDICTED_SD`) and, across the ray, the click's or detection's pixel sd ``s`` at its depth
       ``z`` over the focal length ``f`` (:func:`lateral_sd`).  A CP far behind the hull's first hit along its ray
       (:data:`OCCLUDED_DEPTH`) is warned of (:func:`occluded_warnings`: a hand or hair in front of it).
    4. A CP clicked nowhere: ``X_pred``, moved to the hull's closest point
       if it lies outside (:func:`into_hull`); its sd :func:`predicted_sd` (the residuals, as a rate of the
       distance to the anchors, at least those of the nearest anchors) with the fit's jackknife spread
       (:func:`prediction_spread`) in quadrature; above :data:`PREDICTED_WARN_SD_MM` a warning names it
       (:func:`predicted_warnings`).
    """
    names = tuple(names)
    given = {k: np.asarray(v, float) for k, v in (given or {}).items()}
    template_names = tuple(names if template_names is None else template_names)
    row = {n: i for i, n in enumerate(template_names)}
    template_cps = np.asarray(template_cps, float)
    views = tuple(sorted(points_2d))
    counts = {n: sum(n in points_2d[v] for v in views) for n in names}
    multi = [n for n in names if counts[n] >= 2]
    one = [n for n in names if counts[n] == 1]
    none = [n for n in names if counts[n] == 0]

    anchored = np.array([n in given or (n in counts and counts[n] >= 2) for n in template_names])
    short = placement_shortfall(template_cps, anchored)
    if short is not None and (one or none):
        raise TriangulationError(_shortfall_message(short, one, none))
    tri = triangulate_cps(cameras, points_2d, multi, warn_px=warn_px, min_angle_deg=min_angle_deg)
    prior, fit = _face_fit(template_cps, row, given, tri, predictor)  # (fit: of tri's anchors, whichever tri is last)
    if tri.ambiguous and prior:  # which click of an inconsistent CP is wrong: the one that leaves it off the face
        tri = triangulate_cps(cameras, points_2d, multi, warn_px=warn_px, min_angle_deg=min_angle_deg,
                              prior={n: prior[n] for n in tri.ambiguous if n in prior})
        prior, fit = _face_fit(template_cps, row, given, tri, predictor)
    set_aside, hints = [], []
    for _ in range(SET_ASIDE_ROUNDS if SET_ASIDE_SUSPECTS else 0):
        # a two-view CP whose clicks disagree (the reprojection error proves one wrong) and whose wrong click the
        # face singles out: placed from its other click alone, one per round.  A suspect the clicks do not prove
        # wrong ("epipolar": the prior alone says so) is only hinted at: on uneven rigs (a front and a 45-degree
        # view) the template's own 10-14 mm error at the jaw or a mouth corner looks the same (review of session 11)
        suspects = prior_click_suspects(tri, prior, cameras, points_2d, warn_px=warn_px)
        epi = [x for x in suspects if x["why"] == "epipolar" and x["cp"] not in {h["cp"] for h in hints}]
        if epi and EPIPOLAR_HINTS:  # the likeliest only: a wrong CP bends the fit at its neighbours too
            hints.append(_likeliest_suspect(epi, tri, prior, template_cps, row, given, predictor, cameras, points_2d))
        proven = [x for x in suspects if x["why"] == "reprojection"]
        if not proven:
            break
        pick = _likeliest_suspect(proven, tri, prior, template_cps, row, given, predictor, cameras, points_2d)
        # the CP keeps its other click only (a click dropped earlier as an outlier must not come back)
        cand = {v: ({n: p for n, p in pv.items() if n != pick["cp"]} if v != pick["other"] else pv)
                for v, pv in points_2d.items()}
        counts_c = {n: sum(n in cand[v] for v in views) for n in names}
        anchored = np.array([n in given or (n in counts_c and counts_c[n] >= 2) for n in template_names])
        if placement_shortfall(template_cps, anchored) is not None:  # too few anchors without it: a warning only
            hints.append({**pick, "why": "kept"})
            break
        set_aside.append(pick)
        points_2d, counts = cand, counts_c
        multi = [n for n in names if counts[n] >= 2]
        one = [n for n in names if counts[n] == 1]
        tri = triangulate_cps(cameras, points_2d, multi, warn_px=warn_px, min_angle_deg=min_angle_deg,
                              prior={n: prior[n] for n in tri.ambiguous if n in prior} or None)
        prior, fit = _face_fit(template_cps, row, given, tri, predictor)
    tri.warnings.extend(_suspect_warning(x) for x in set_aside)
    tri.warnings.extend(_hint_warning(x) for x in hints if x["cp"] not in {y["cp"] for y in set_aside})
    noise = click_noise_px(tri)
    noise = CLICK_SD_PX_DEFAULT if not np.isfinite(noise) else noise
    sig_tri = _triangulated_sigma_mm(tri, cameras, click_sd_px(tri.names, tri.views, points_2d_sd_px, noise))
    trust_tri = legacy_sigma_mm(tri, cameras)
    if not one and not none:
        return _in_order(Triangulation(tri.names, tri.views, tri.X, tri.errors, tri.angle_deg, tri.warnings,
                                       tri.source, sig_tri, trust_tri), names, cameras, recompute_sigma=False)

    anchor_names = list(given) + list(tri.names)
    T_anchor = template_cps[[row[n] for n in anchor_names]]
    X_anchor = np.vstack([np.reshape([given[n] for n in given], (-1, 3)), tri.X])
    O, D, J = _click_rays(cameras, points_2d, one, views)
    rays = (template_cps[[row[n] for n in one]], O, D) if (ray_fit and one) else None
    if rays is None and fit is not None:  # the face prior's fit: the same anchors, the same predictor
        predict, loo_all = fit
    else:
        predict, loo_all = fit_template_predictor(T_anchor, X_anchor, method=predictor, rays=rays)
    loo = loo_all[np.all(np.isfinite(loo_all), axis=1)]
    warnings = list(tri.warnings)

    X_one = np.zeros((len(one), 3))
    sd_one = np.zeros(len(one))
    if one:
        Xp = predict(template_cps[[row[n] for n in one]])
        lam_pred = np.einsum("ij,ij->i", Xp - O, D)
        sigma = np.sqrt(np.mean((loo @ D.T) ** 2, axis=0)) if len(loo) else np.full(len(one), np.nan)
        hits = ray_mesh_hits(O, D, hull.V, hull.F)
        entry, exit_ = hull_intervals(hits)
        # the anchors' depths (the hull's looseness), the rays' entry normals and the unclicked CPs' closest
        # points: one signed-distance query of the hull (its tree built once, not three times)
        hit = np.isfinite(entry)
        auto = isinstance(hull_offset, str) and len(X_anchor) > 0
        X_none = predict(template_cps[[row[n] for n in none]]) if none else np.zeros((0, 3))
        (S_a, _, _), (_, _, N_e), (S_n, C_n, _), (S_g, _, _) = _hull_query(
            hull, X_anchor if auto else np.zeros((0, 3)), O[hit] + entry[hit, None] * D[hit], X_none,
            graze_points(O, D, entry))  # (the rays' grazing too: the hull's tree is built once)
        offset = _hull_offset(hull_offset, X_anchor, hull, depths=S_a if auto else None)
        standoff = hull_standoff(O, D, entry, exit_, hull, offset, normals=N_e)
        bound_sd = None
        if auto and offset > 0:  # the stand-off is as uncertain as the looseness it reads, over the cosine
            bound_sd = np.full(len(one), np.nan)
            bound_sd[hit] = standoff_sd(np.maximum(-np.asarray(S_a, float), 0.0), _incidence_cos(N_e, D[hit]))
        lam, sd_one = depth_on_ray(lam_pred, sigma, entry, standoff, estimate=depth_rule, bound_sd=bound_sd)
        trust_one = sd_one  # the seam's trust rule's sd (Triangulation.trust_sigma_mm): this one, as measured
        if ONE_VIEW_PREDICTED_SD and depth_rule == "mode":  # the mode is the prediction's or the bound's: X unchanged
            T_one = template_cps[[row[n] for n in one]]
            s_pred = predicted_sd(T_anchor, loo_all, T_one, local=PREDICTED_LOCAL_ANCHORS,
                                  spread=prediction_spread(T_anchor, X_anchor, T_one, method=predictor, rays=rays))
            wider = np.fmax(sigma, s_pred)
            if np.any(wider != sigma):
                _, sd_one = depth_on_ray(lam_pred, wider, entry, standoff, estimate=depth_rule, bound_sd=bound_sd)
        if template_tightness is not None and auto:
            tt = np.asarray(template_tightness, float)
            level = dict(stat=convex_stat, eligible=None if level_cps is None else
                         np.asarray(level_cps, bool)[[row[n] for n in one]], ceiling=level_ceiling)
            args = (O, D, entry, exit_, hull, T_anchor, X_anchor, -np.asarray(S_a, float),
                    tt[[row[n] for n in anchor_names]], tt[[row[n] for n in one]])
            lam0 = lam
            lam, sd_one = _on_convex_level(lam0, sd_one, *args, **level)
            _, trust_one = _on_convex_level(lam0, trust_one, *args, **level)
        lam, in_gap = inside_on_ray(lam, hits, standoff)  # never between two of the hull's passages
        X_one = O + lam[:, None] * D
        # across the ray: the click's or detection's pixel sd at the CP's depth (two axes), with the depth's sd
        cams = [cameras[views[j]] for j in J]
        z = np.array([cam.depth(X_one[i:i + 1])[0] for i, cam in enumerate(cams)])
        f = np.array([0.5 * (cam.K[0, 0] + cam.K[1, 1]) for cam in cams])
        s_px = click_sd_px(one, views, points_2d_sd_px, noise)[np.arange(len(one)), J]
        sd_one = np.sqrt(sd_one ** 2 + 2.0 * lateral_sd(s_px, z, f) ** 2)
        if auto and len(S_a):
            deep = occluded_depth * max(float(np.max(np.maximum(-np.asarray(S_a, float), 0.0))), 0.0)
            limit = max(deep, OCCLUDED_MIN_M)
            # past the first passage and moved out of a gap, or as deep as an occluder's limit: said as a passage
            beyond = np.isfinite(exit_) & (lam > exit_) & (in_gap | (lam - entry > limit))
            for i in np.flatnonzero(beyond):
                warnings.append(f"CP '{one[i]}': its ray in view '{views[J[i]]}' leaves the visual hull "
                                f"{1e3 * (exit_[i] - entry[i]):.0f} mm after entering it and enters it again "
                                f"(something in front of the face there, a hand or a prop, or a fold such as under "
                                f"the chin); placed in the next passage, {1e3 * (lam[i] - entry[i]):.0f} mm behind "
                                f"the first surface (the template's depth{', moved out of the gap' if in_gap[i] else ''}"
                                f"): click '{one[i]}' in a second photograph that sees it to fix its depth")
            front = ~beyond
            warnings += occluded_warnings([n for n, f in zip(one, front) if f], [views[j] for j, f in zip(J, front) if f],
                                          (lam - entry)[front], limit=limit)
        with np.errstate(invalid="ignore"):  # held at the hull's bound, in front of the template's depth
            held = np.isfinite(entry) & (lam_pred < entry + standoff)
        if held.any():
            g = np.where(held, graze_length(O, D, entry, hull, distances=S_g), np.nan)
            warnings += graze_warnings(one, [views[j] for j in J], g)
            # the reported sigma only: the seam's trust sd (trust_one) stays as measured, the result unchanged
            sd_one = graze_sd(sd_one, g)
        for i in np.flatnonzero(~np.isfinite(entry)):
            warnings.append(f"CP '{one[i]}': its ray in view '{views[J[i]]}' misses the visual hull "
                            f"(a wrong click or detection, or the body and the cameras disagree); placed at the predicted depth")
        with np.errstate(invalid="ignore"):
            far = np.flatnonzero((entry - lam_pred > np.fmax(3 * sigma, 0.005)))
        for i in far:
            warnings.append(f"CP '{one[i]}': the template puts it {1e3 * (entry[i] - lam_pred[i]):.0f} mm in front of "
                            f"the visual hull along its ray in view '{views[J[i]]}'; placed "
                            f"{1e3 * standoff[i]:.1f} mm behind the hull's surface "
                            f"(the template's shape predicts it poorly there; if the result looks wrong there, check "
                            f"the click, and that the body is the visual hull of the photographed person)")
    if one:  # asked with the one-view CPs' queries
        X_none = into_hull(X_none, hull, query=(S_n, C_n))
    else:
        X_none = predict(template_cps[[row[n] for n in none]]) if none else np.zeros((0, 3))
        X_none = into_hull(X_none, hull)
    if none:  # the residuals near each and the fit's own spread there (benchmarks/results/pitch.md)
        Tn = template_cps[[row[n] for n in none]]
        sd_none = predicted_sd(T_anchor, loo_all, Tn, local=PREDICTED_LOCAL_ANCHORS,
                               spread=prediction_spread(T_anchor, X_anchor, Tn, method=predictor, rays=rays))
        if chin_profile and "chin_under" in none and {"chin", "throat"} <= set(anchor_names):
            X_none, sd_none = _chin_from_profile(X_none, sd_none, none, anchor_names, T_anchor, X_anchor,
                                                 template_names, template_cps, hull,
                                                 offset if one else hull_offset)  # the looseness read once
        sd_none = np.sqrt(3.0) * sd_none  # per axis -> the radius
        warnings += predicted_warnings(none, 1e3 * sd_none, limit_mm=np.sqrt(3.0) * PREDICTED_WARN_SD_MM)
        warnings += many_predicted_warning(none, len(names))
    else:
        sd_none = np.zeros(0)

    all_names = tri.names + tuple(one) + tuple(none)
    X = np.vstack([tri.X, X_one, X_none])
    err = np.full((len(all_names), len(views)), np.nan)
    err[: len(tri.names)] = tri.errors
    if one:
        for i, (n, j) in enumerate(zip(one, J)):
            cam = cameras[views[j]]
            err[len(tri.names) + i, j] = np.linalg.norm(
                cam.project(X_one[i:i + 1])[0] - np.asarray(points_2d[views[j]][n], float))
    ang = np.concatenate([tri.angle_deg, np.full(len(one) + len(none), np.nan)])
    source = tri.source + ("one_view_hull",) * len(one) + ("predicted",) * len(none)
    sig = np.concatenate([sig_tri, 1e3 * sd_one, 1e3 * sd_none])
    trust = np.concatenate([trust_tri, 1e3 * (trust_one if one else np.zeros(0)), 1e3 * sd_none / np.sqrt(3.0)])
    out = Triangulation(all_names, views, X, err, ang, warnings, source, sig, trust)
    return _in_order(out, names, cameras, recompute_sigma=False)


def _face_fit(template_cps, row, given, tri: Triangulation, predictor: str):
    """``(prior, fit)``: triangulated CP name -> where the template fitted to every *other* anchor puts it (leave
    one out), and the fit itself, ``(predict, loo)`` of :func:`fit_template_predictor` over the anchors ``given``
    then ``tri``'s CPs (the fit :func:`place_cps` places the one-view CPs with, when it fits no rays).
    ``({}, None)`` when the fit cannot be made (too few anchors, or collinear)."""
    anchor_names = list(given) + list(tri.names)
    if len(tri.names) == 0 or len(anchor_names) < 4:
        return {}, None
    T_anchor = template_cps[[row[n] for n in anchor_names]]
    X_anchor = np.vstack([np.reshape([given[n] for n in given], (-1, 3)), tri.X])
    try:
        predict, loo = fit_template_predictor(T_anchor, X_anchor, method=predictor)
    except FaceliftError:
        return {}, None
    P = X_anchor - loo
    k0 = len(given)
    return {n: P[k0 + i] for i, n in enumerate(tri.names) if np.all(np.isfinite(P[k0 + i]))}, (predict, loo)


def _face_prior(template_cps, row, given, tri: Triangulation, predictor: str) -> dict:
    """:func:`_face_fit`'s prior alone."""
    return _face_fit(template_cps, row, given, tri, predictor)[0]


#: :func:`place_cps`: a two-view CP's click that :func:`prior_click_suspects` names is set aside (the CP placed from its
#: other click, as if clicked once); False: kept (the warning alone)
SET_ASIDE_SUSPECTS = True
#: at most this many clicks set aside so per case (one per round, the priors refitted between)
SET_ASIDE_ROUNDS = 3
#: :func:`place_cps`: a two-view CP the face alone singles out (``why`` "epipolar": no reprojection error) is warned
#: of.  Off: on uneven rigs (a front and a 40-50 degree view, 1 px clicks as made) the template's own error at the
#: jaw, the chin, a mouth corner (10-14 mm, 3-4.7 times the median CP) looks the same as a 40 px click along the
#: epipolar line (trial 14's c85w nose tip: 17 mm, 4.3 times), and 4 of 10 such captures were warned of falsely
#: (review of session 11, /tmp/review11b); with two views that error stays undetected
EPIPOLAR_HINTS = False

#: :func:`prior_click_suspects`: a triangulated CP this far (mm) and this many times the median CP from where the
#: rest of the face puts it, one of whose clicks lies this many times farther from there than its others
PRIOR_WARN_MM = 10.0
PRIOR_WARN_REL = 3.0
PRIOR_WARN_RATIO = 3.0


def prior_click_suspects(tri: Triangulation, prior: Mapping[str, np.ndarray], cameras: Mapping[str, Camera],
                         points_2d, *, warn_px: float = 3.0, limit_frac: float = 0.02,
                         min_mm: float = PRIOR_WARN_MM, rel: float = PRIOR_WARN_REL,
                         ratio: float = PRIOR_WARN_RATIO) -> list[dict]:
    """Clicks of CPs triangulated from two photographs that the rest of the face singles out as wrong.

    Two photographs always triangulate two clicks exactly when one of them is
    wrong along the pair's epipolar line (a horizontal error on a horizontal
    rig): the CP then lies centimetres off in depth with a reprojection error
    of zero (trial 14's c85w: a nose tip 40 px off in one of two views came out
    16 mm off, silently).  And when the error is across the epipolar line, the
    reprojection error shows it, shared by both views: it cannot say which.
    The rest of the face can: ``prior`` puts each CP where the template fitted
    to the other CPs puts it (:func:`_face_prior`); the right click lies near
    the prior's projection (its error is the prior's, a few pixels), the wrong
    one its error away.  A click is named when it lies more than ``limit_frac``
    of its image's larger side (20 px on 1024 px photographs) and ``ratio``
    times the other click from the prior's projection, and either (``why``
    ``"epipolar"``) the CP lies more than ``min_mm`` and ``rel`` times the
    median CP from the prior, or (``"reprojection"``) the reprojection error
    warns (:func:`reprojection_warn_limit`).  The prior's own error (the throat's
    15-34 mm on every capture: the template's extrapolation at the mask's edge)
    shows in both views alike and is not a click's.  On 31 captures of two
    generators with their clicks as made, none is named
    (``benchmarks/results/wrong_clicks.md``).

    Returns a list of ``{"cp", "view", "other", "mm", "median_mm", "px", "other_px", "why"}``.
    """
    names = [n for n in tri.names if n in prior]
    if len(names) < 4:
        return []
    rows = [tri.names.index(n) for n in names]
    P = np.stack([prior[n] for n in names])
    d = 1e3 * np.linalg.norm(tri.X[rows] - P, axis=1)
    med = float(np.median(d))
    warn_lim = reprojection_warn_limit(tri.errors, warn_px)
    out = []
    for k, (n, i) in enumerate(zip(names, rows)):
        used = [j for j, v in enumerate(tri.views) if np.isfinite(tri.errors[i, j]) and n in points_2d.get(v, {})]
        far = d[k] > max(min_mm, rel * med)
        reproj = bool(np.nanmax(tri.errors[i]) > warn_lim)
        if len(used) != 2 or not (far or reproj):
            continue
        off = np.array([np.linalg.norm(cameras[tri.views[j]].project(P[k:k + 1])[0]
                                       - np.asarray(points_2d[tri.views[j]][n], float)) for j in used])
        a, b = (0, 1) if off[0] >= off[1] else (1, 0)
        cam = cameras[tri.views[used[a]]]
        if off[a] > limit_frac * max(cam.width, cam.height) and off[a] > ratio * off[b]:
            out.append({"cp": n, "view": tri.views[used[a]], "other": tri.views[used[b]], "mm": float(d[k]),
                        "median_mm": med, "px": float(off[a]), "other_px": float(off[b]),
                        "why": "reprojection" if reproj else "epipolar"})
    return out


def _likeliest_suspect(suspects: list[dict], tri: Triangulation, prior, template_cps, row, given, predictor, cameras,
                       points_2d) -> dict:
    """The one of :func:`prior_click_suspects`' clicks whose setting aside leaves the face most consistent
    (``prior``: :func:`_face_fit`'s of ``tri``).

    A wrong CP bends the template fitted to it near itself, so its neighbours' priors move too and their right
    clicks can be named as well (a lip 17 mm off named the chin's click, 26 mm).  Each suspect is tried: its CP
    moved to the point of its other click's ray nearest its prior, the priors refitted, and the CPs' squared
    distances from them (each capped at 30 mm) summed; the suspect with the smallest sum goes first.
    """
    if len(suspects) == 1:
        return suspects[0]
    best, best_score = suspects[0], np.inf
    for sus in suspects:
        i = tri.names.index(sus["cp"])
        O, D, _ = click_rays(cameras, {sus["other"]: points_2d[sus["other"]]}, [sus["cp"]], (sus["other"],))
        lam = max(float((prior[sus["cp"]] - O[0]) @ D[0]), 0.0)
        X = tri.X.copy()
        X[i] = O[0] + lam * D[0]
        moved = Triangulation(tri.names, tri.views, X, tri.errors, tri.angle_deg)
        P = _face_prior(template_cps, row, given, moved, predictor)
        d = np.array([np.linalg.norm(X[k] - P[n]) for k, n in enumerate(tri.names) if n in P])
        score = float(np.sum(np.minimum(d, 0.03) ** 2))
        if score < best_score:
            best, best_score = sus, score
    return best


def _suspect_warning(s: dict) -> str:
    """The warning of a click :func:`place_cps` set aside (:func:`prior_click_suspects`, ``why`` "reprojection")."""
    return (f"CP '{s['cp']}': click in view '{s['view']}' dropped: the two clicks' reprojection error says one of them "
            f"is wrong, and it is {s['px']:.0f} px from where the other CPs put the CP on the template's face, the "
            f"click in '{s['other']}' {s['other_px']:.0f} px; placed on its ray in '{s['other']}' from that click "
            f"alone: a wrong click or detection in '{s['view']}'?")


def _hint_warning(s: dict) -> str:
    """The warning of a two-view CP the face alone singles out (kept as triangulated)."""
    if s["why"] == "kept":
        return (f"CP '{s['cp']}': its clicks in '{s['view']}' and '{s['other']}' disagree; the one in '{s['view']}' "
                f"is {s['px']:.0f} px from where the other CPs put the CP (the other {s['other_px']:.0f} px), but "
                f"without it too few CPs are left to place the mask: kept; check it")
    return (f"CP '{s['cp']}': {s['mm']:.0f} mm from where the other CPs put it on the template's face (the median "
            f"CP {s['median_mm']:.0f} mm); two photographs agree with any click along their epipolar line, so no "
            f"reprojection error can show a wrong one: check its clicks in '{s['view']}' ({s['px']:.0f} px from the "
            f"face's prediction) and '{s['other']}' ({s['other_px']:.0f} px), or a face unlike the template there")


#: :func:`place_cps` with ``template_tightness``: a CP whose template depth inside its section's convex hull is below
#: this (metres, on the person's scale) is on that hull (the template's jaw line, cheekbones, brows, temples, forehead)
CONVEX_TOL = 5e-4


def convex_level(anchor_depths: np.ndarray, anchor_tightness: np.ndarray, *, stat: str = "median") -> tuple[float, float]:
    """``(L, sd)``: how deep inside the visual hull the skin lies where the template says the hull touches it.

    A ring of cameras carves each horizontal section down towards its convex hull (Laurentini 1994), so where
    the skin is on that hull (depth ``t ~ 0``, :func:`facelift.surgery.deform.slice_tightness`) the visual
    hull stands off it by its own looseness only (voxels, the finite ring), and where the skin is ``t`` deep
    in a concavity by about ``t`` more.  The anchors (CPs triangulated from >= 2 photographs) measure it:
    ``r_i = depth_i - t_i`` (their depth inside the visual hull minus the template's own at them); ``L`` is
    their median (``stat="median"``) or the third quartile of the depths of the anchors with ``t_i`` below
    :data:`CONVEX_TOL` (``"q3"``), ``sd`` the residuals' interquartile range / 1.349.  Metres.

    Parameters
    ----------
    anchor_depths : (a,) float, the anchors' depths inside the hull (minus its signed distance, > 0 inside)
    anchor_tightness : (a,) float, the template's depth inside its section's hull at them, person's scale
    """
    d = np.asarray(anchor_depths, float)
    t = np.asarray(anchor_tightness, float)
    ok = np.isfinite(d) & np.isfinite(t)
    d, t = d[ok], t[ok]
    if len(d) == 0:
        return float("nan"), float("nan")
    r = d - t
    q1, q3 = np.percentile(r, [25, 75])
    sd = max(float(q3 - q1) / 1.349, 1e-4)
    if stat == "median":
        return float(np.median(r)), sd
    if stat == "q3":
        cvx = t < CONVEX_TOL
        return float(np.percentile(d[cvx] if cvx.any() else r, 75)), sd
    raise ValueError(f"stat must be 'median' or 'q3', got {stat!r}")


def _on_convex_level(lam, sd, O, D, entry, exit_, hull, T_anchor, X_anchor, anchor_depths, t_anchor, t_one, *,
                     stat="median", eligible=None, ceiling=False):
    """:func:`place_cps`' one-view CPs on the template's section hull put at :func:`convex_level` along their ray
    (:func:`level_depth`, its sd :func:`level_sigma`); the others' ``lam``, ``sd`` unchanged.

    ``ceiling``: the level only bounds the depth from behind, ``min(lam, level)``, and only where ``lam`` lies
    within the ray's first passage through the hull (``lam <= exit``): a CP the template puts beyond it sits behind
    something else the ray crossed first (a hand, :func:`occluded_warnings`), whose level it is not."""
    A = np.asarray(T_anchor, float)
    B = np.asarray(X_anchor, float)
    scale = float(np.sqrt(((B - B.mean(0)) ** 2).sum() / max(((A - A.mean(0)) ** 2).sum(), 1e-300))) if len(A) > 1 else 1.0
    L, sL = convex_level(anchor_depths, scale * np.asarray(t_anchor, float), stat=stat)
    on = (scale * np.asarray(t_one, float) < CONVEX_TOL) & np.isfinite(entry) & np.isfinite(exit_)
    if eligible is not None:
        on &= np.asarray(eligible, bool)
    if not on.any() or not np.isfinite(L):
        return lam, sd
    prof = ray_depth_profile(O[on], D[on], entry[on], exit_[on], hull)
    Lv = np.full(on.sum(), max(L, 0.0))
    at = level_depth(prof, Lv)
    s_at = level_sigma(prof, Lv, np.full(on.sum(), sL))
    lam, sd = np.array(lam, float), np.array(sd, float)
    good = np.isfinite(at)
    if ceiling:
        good &= (at < lam[on]) & (lam[on] <= np.asarray(exit_, float)[on])
    idx = np.flatnonzero(on)[good]
    lam[idx] = at[good]
    sd[idx] = np.where(np.isfinite(s_at[good]), s_at[good], sd[idx])
    return lam, sd


#: :func:`place_cps`: a CP clicked nowhere is also told as unsure as the leave-one-out residuals of this many anchors
#: nearest to it (:func:`predicted_sd`'s ``local``; ``benchmarks/results/pitch.md``)
PREDICTED_LOCAL_ANCHORS = 4
#: :func:`place_cps`: a CP clicked nowhere whose sd (mm, per axis) exceeds this is named in a warning
#: (:func:`predicted_warnings`)
PREDICTED_WARN_SD_MM = 3.0
#: :func:`many_predicted_warning`: this many CPs clicked in no photograph or more are said in one line (trial 16: 8
#: of 45 clicked gave 2.15 / 4.83 mm against 0.82 / 2.40 with all, 10 missing 1.41 / 4.45 against 0.99 / 2.74,
#: with no warning; our studio-like and trial 15's captures leave 0-2 unclicked)
MANY_PREDICTED = 8


def many_predicted_warning(none: Sequence[str], n_cps: int, *, limit: int = MANY_PREDICTED) -> list[str]:
    """One line when ``limit`` CPs or more of the ``n_cps`` placed are clicked in no photograph (``none``): the
    face round them follows the template's shape, not the person's (paper III-B: the CPs are what the mask is
    reshaped by), whatever each one's own sd says."""
    if len(none) < limit:
        return []
    return [f"{len(none)} of the {n_cps} CPs are clicked in no photograph ({', '.join(none[:6])}"
            f"{', ...' if len(none) > 6 else ''}): they are placed by the template fitted to the others, so the face "
            f"round them follows the template's shape, not the person's; click them where a photograph sees them "
            f"for a closer face"]
#: :func:`predicted_warnings`: where a photograph must look from to see a CP that frontal views hide
PREDICTED_HINTS = {"chin_under": "under the chin (a camera lower than the chin, or the head raised)",
                   "throat": "under the chin (a camera lower than the chin, or the head raised)"}


def predicted_sd(template_anchor, loo, template_query, *, local: int | None = None,
                 spread: np.ndarray | None = None) -> np.ndarray:
    """(q,) one standard deviation (metres, per axis) of CPs predicted from the anchors (:func:`fit_template_predictor`).

    The leave-one-out residuals measure the predictor where an anchor has
    neighbours; a CP predicted far from every anchor (the jaw, under the chin,
    when no photograph shows them) is extrapolated, and its error grows with
    that distance.  So the residuals are read as a rate: ``|loo_i| / d_i``,
    with ``d_i`` the template distance from anchor ``i`` to its nearest other
    anchor (the gap its prediction bridged), its median ``k``; a query ``d``
    from its nearest anchor gets ``max(rms(loo), k d) / sqrt(3)``.  (The RMS
    alone claimed 1-3 mm for CPs placed 8-13 mm off on an independent
    generator's captures.)  NaN without two finite residuals.

    ``local`` (an int): that sd is at least the RMS of the residuals of the ``local`` anchors nearest the query,
    over ``sqrt(3)``: where the template fits the person worst (the throat under a pitched head, the chin), the CPs
    it predicts there are the least sure.  ``spread`` ((q,) metres per axis, :func:`prediction_spread`): the
    fit's own uncertainty at each query (its rotation about the anchors' centroid times the query's lever arm,
    its scale, the residual field), added in quadrature.  Both off by default (the RMS / rate rule alone);
    :func:`place_cps` uses both (``benchmarks/results/pitch.md``: the error / sd RMS 1.70 -> ~1 on the trial's c31).
    """
    T = np.asarray(template_anchor, float)
    loo = np.asarray(loo, float)
    Q = np.asarray(template_query, float).reshape(-1, 3)
    ok = np.all(np.isfinite(loo), axis=1)
    if ok.sum() < 2 or len(T) < 2:
        return np.full(len(Q), np.nan)
    tree = cKDTree(T)
    d_i = tree.query(T[ok], k=2)[0][:, 1]
    e_i = np.linalg.norm(loo[ok], axis=1)
    rms = float(np.sqrt(np.mean(e_i ** 2)))
    rate = float(np.median(e_i / np.maximum(d_i, 1e-12)))
    d_q = tree.query(Q)[0] if len(Q) else np.zeros(0)
    sd = np.maximum(rms, rate * d_q) / np.sqrt(3.0)
    if local and len(Q):
        k = int(min(local, ok.sum()))
        near = cKDTree(T[ok]).query(Q, k=k)[1].reshape(len(Q), k)
        sd = np.maximum(sd, np.sqrt(np.mean(e_i[near] ** 2, axis=1)) / np.sqrt(3.0))
    if spread is not None:
        sd = np.sqrt(sd ** 2 + np.nan_to_num(np.asarray(spread, float), nan=0.0) ** 2)
    return sd


def prediction_spread(template_anchor: np.ndarray, person_anchor: np.ndarray, template_query: np.ndarray, *,
                      method: str = "rbf", width: float | None = None, rays=None) -> np.ndarray:
    """(q,) the jackknife sd (metres, per axis) of :func:`fit_template_predictor`'s predictions at the queries.

    The template is refitted without each anchor in turn; the spread of the ``k`` predictions of a query,
    ``sqrt((k - 1) / k * sum_i |p_(i) - p_bar|^2 / 3)`` (Quenouille-Tukey jackknife; Efron & Tibshirani 1993,
    ch. 11), is how much the fit itself moves it: a rotation the anchors pin poorly (all near the face's front,
    the head pitched) moves a CP by its lever arm from them, so the chin's underside or the neck, far from
    the anchors, moves most.  The anchors' noise and misfit enter through the refits; a bias common to all
    of them does not (:func:`predicted_sd` adds the residuals' own terms).  Not in the paper.  Fits whose
    remaining anchors are degenerate are skipped; NaN with fewer than 3 refits.
    """
    T = np.asarray(template_anchor, float)
    X = np.asarray(person_anchor, float)
    Q = np.asarray(template_query, float).reshape(-1, 3)
    k = len(T)
    if width is None and k:  # the full fit's RBF width for every refit, as its leave-one-out residuals use
        width = _RBF_WIDTH * float(np.sqrt(np.mean(np.sum((T - T.mean(0)) ** 2, axis=1))))
    if method not in ("similarity", "rbf"):
        raise ValueError(f"unknown predictor {method!r} (similarity or rbf)")
    P = [f(Q) for f in _refits(T, X, method, width, rays) if f is not None] if k else []  # (the leave-one-out's)
    if len(P) < 3 or len(Q) == 0:
        return np.full(len(Q), np.nan)
    P = np.asarray(P)
    n = len(P)
    return np.sqrt((n - 1) / n * np.sum((P - P.mean(axis=0)) ** 2, axis=(0, 2)) / 3.0)


def predicted_warnings(names: Sequence[str], sd_mm: np.ndarray, *, limit_mm: float = PREDICTED_WARN_SD_MM) -> list[str]:
    """One line per CP clicked in no photograph whose expected error ``sd_mm`` (mm, as the caller states it: the
    pipeline passes the 3D radius, ``sigma_mm``, with ``limit_mm`` = sqrt(3) :data:`PREDICTED_WARN_SD_MM`, i.e. 3 mm
    per axis) is above ``limit_mm``: which photograph would place it (``PREDICTED_HINTS``; by default one that sees it)."""
    out = []
    for n, sd in zip(names, np.asarray(sd_mm, float)):
        if np.isfinite(sd) and sd > limit_mm:
            out.append(f"CP '{n}' predicted with an expected error of {sd:.1f} mm (clicked in no photograph: the "
                       f"template fitted to the others): click it in a photograph that sees "
                       f"{PREDICTED_HINTS.get(n, 'it')}")
    return out


def _left_axis(template_names, template_cps) -> np.ndarray:
    """(3,) the template's left-right direction: the mean of ``X_l - X_r`` over its CPs named in ``_l`` / ``_r`` pairs."""
    row = {n: i for i, n in enumerate(template_names)}
    P = np.asarray(template_cps, float)
    d = [P[row[n]] - P[row[n[:-2] + "_r"]] for n in template_names if n.endswith("_l") and n[:-2] + "_r" in row]
    return np.mean(d, axis=0) if d else np.array([1.0, 0.0, 0.0])


def _chin_from_profile(X_none, sd_none, none, anchor_names, T_anchor, X_anchor, template_names, template_cps, hull,
                       hull_offset):
    """:func:`place_cps`' ``chin_profile``: the unclicked ``chin_under``'s row from :func:`chin_under_from_profile`."""
    from facelift.surgery.pyramids import similarity_from_points

    _, R, _ = similarity_from_points(T_anchor, X_anchor)
    at = {n: i for i, n in enumerate(anchor_names)}
    inset = _hull_offset(hull_offset, X_anchor, hull)
    X, sd = chin_under_from_profile(X_anchor[at["chin"]], X_anchor[at["throat"]],
                                    R @ _left_axis(template_names, template_cps), hull, inset=inset)
    if not np.all(np.isfinite(X)):
        return X_none, sd_none
    X_none, sd_none = np.array(X_none, float), np.array(sd_none, float)
    i = list(none).index("chin_under")
    X_none[i], sd_none[i] = X, sd
    return X_none, sd_none


def plane_section_points(V: np.ndarray, F: np.ndarray, origin: np.ndarray, normal: np.ndarray) -> np.ndarray:
    """(m, 3) float: where the edges of the triangles ``F`` cross the plane through ``origin`` normal to ``normal``.

    Each crossing edge gives the point ``a + (b - a) d_a / (d_a - d_b)`` (``d`` the signed distances to the plane),
    once per face it bounds (the section's points, unordered, for :func:`chin_under_from_profile`).
    """
    V = np.asarray(V, float)
    F = np.asarray(F, np.int64)
    n = np.asarray(normal, float) / np.linalg.norm(normal)
    d = (V - np.asarray(origin, float)) @ n
    pts = []
    for i, j in ((0, 1), (1, 2), (2, 0)):
        a, b = F[:, i], F[:, j]
        x = (d[a] > 0) != (d[b] > 0)
        a, b = a[x], b[x]
        w = d[a] / (d[a] - d[b])
        pts.append(V[a] + (V[b] - V[a]) * w[:, None])
    return np.vstack(pts) if pts else np.zeros((0, 3))


#: :func:`chin_under_from_profile`: the chord's share searched (its ends excluded), the bins along it, and how far
#: outside the chord (a share of its length) a section point may lie and still be the under-chin's surface
CHIN_PROFILE_SPAN = (0.05, 0.95)
CHIN_PROFILE_BINS = 40
CHIN_PROFILE_OUTSIDE = 0.2
#: :func:`chin_under_from_profile`'s sd (per axis) as a share of the chin -> throat chord (its residual to the truth,
#: measured on tuning t101-t104, synth turned heads p501-p504 and the trial's c31: ``benchmarks/results/pitch.md``)
CHIN_PROFILE_SD = 0.035


def chin_under_from_profile(chin: np.ndarray, throat: np.ndarray, left: np.ndarray, hull, *,
                            inset: float = 0.0) -> tuple[np.ndarray, float]:
    """``(X, sd)``: the CP under the chin read from the visual hull's profile between the chin and the throat.

    A ring of cameras sees the face's profile from the side, so the hull's midsagittal section follows the
    chin, the under-chin and the throat to within its voxels; where the under-chin turns down into the neck
    (the cervicomental angle) that section lies deepest under the chord from the chin to the throat (both
    anchors, triangulated).  The template puts its CP on a straight chin-neck slope and, fitted to the face's
    anchors, predicts it 7-21 mm forward of the truth along that slope on every capture measured, pitched or
    not (its sd told 2-4 mm); the profile's deepest point under the chord is 3-8 mm from it
    (``benchmarks/results/pitch.md``).  Not in the paper (which clicks every CP).

    The plane holds the chord and is normal to ``left`` (the fitted template's left-right axis, made normal to
    the chord); the section's points (:func:`plane_section_points`) are binned along the chord, within
    :data:`CHIN_PROFILE_SPAN`; in each bin the surface is the point nearest the chord on the body's side (at most
    :data:`CHIN_PROFILE_OUTSIDE` of the chord outside it); the bin whose surface lies deepest gives ``X``,
    moved ``inset`` further in (the hull's looseness: it bridges the angle).  ``sd``
    :data:`CHIN_PROFILE_SD` x the chord (metres, per axis).  NaN (and NaN sd) when the section has no such
    point (the chord inside the body: no angle to read).

    Parameters
    ----------
    chin, throat : (3,) float, the anchors' positions
    left : (3,) float, the head's left-right direction
    hull : Mesh, the visual hull
    inset : metres, how far inside the hull the skin lies there
    """
    Xc, Xt = np.asarray(chin, float), np.asarray(throat, float)
    u = Xt - Xc
    L = float(np.linalg.norm(u))
    nan = (np.full(3, np.nan), float("nan"))
    if L <= 0:
        return nan
    ea = u / L
    lft = np.asarray(left, float) - (np.asarray(left, float) @ ea) * ea
    if np.linalg.norm(lft) < 1e-9:
        return nan
    lft /= np.linalg.norm(lft)
    mid = (Xc + Xt) / 2
    (S, C, _), = _hull_query(hull, mid[None])
    if not S[0] > 0:  # the chord's middle inside the body: the profile bulges past it, no angle to read
        return nan
    pts = plane_section_points(hull.V, hull.F, mid, lft)
    # the in-plane normal of the chord pointing into the body: towards the hull's point nearest the chord's middle
    nrm = np.cross(lft, ea)
    if (C[0] - mid) @ nrm < 0:
        nrm = -nrm
    a = (pts - Xc) @ ea / L
    h = (pts - Xc) @ nrm
    lo, hi = CHIN_PROFILE_SPAN
    keep = (a > lo) & (a < hi) & (h > -CHIN_PROFILE_OUTSIDE * L) & (h < 0.5 * L)
    if not keep.any():
        return nan
    P, a, h = pts[keep], a[keep], h[keep]
    b = np.minimum(((a - lo) / (hi - lo) * CHIN_PROFILE_BINS).astype(np.int64), CHIN_PROFILE_BINS - 1)
    # per bin the point nearest the chord (the smallest h), then the deepest of those
    order = np.lexsort((h, b))
    first = order[np.r_[True, b[order][1:] != b[order][:-1]]]
    best = first[np.argmax(h[first])]
    if h[best] <= 0:  # the profile bulges past the chord everywhere: no angle under it
        return nan
    return P[best] + float(inset) * nrm, CHIN_PROFILE_SD * L


def _hull_offset(hull_offset, anchors: np.ndarray, hull, *, depths=None) -> float:
    """The hull's looseness for :func:`place_cps`: given, or estimated from the anchors.

    ``depths``: the anchors' signed distances to the hull if already asked (:func:`_hull_query`).
    """
    from facelift.surgery.deform import hull_offset_from_cps

    if isinstance(hull_offset, str):
        if hull_offset != "auto":
            raise ValueError(f"hull_offset must be a length or 'auto', got {hull_offset!r}")
        if len(anchors) == 0:
            return 0.0
        diag = float(np.linalg.norm(np.ptp(anchors, axis=0)))
        hdiag = float(np.linalg.norm(np.ptp(np.asarray(hull.V, float), axis=0)))
        return min(hull_offset_from_cps(anchors, hull.V, hull.F, tol=1e-6 * hdiag, depths=depths), 0.03 * diag)
    if not np.isfinite(hull_offset) or hull_offset < 0:
        raise ValueError(f"hull_offset must be >= 0, got {hull_offset!r}")
    return float(hull_offset)


def _in_order(tri: Triangulation, names: Sequence[str], cameras, *, recompute_sigma: bool = True) -> Triangulation:
    """The rows of ``tri`` in ``names`` order (with the triangulated CPs' sigma when asked); every other field kept."""
    if recompute_sigma:
        tri = replace(tri, sigma_mm=_triangulated_sigma_mm(tri, cameras), trust_sigma_mm=legacy_sigma_mm(tri, cameras))
    idx = {n: i for i, n in enumerate(tri.names)}
    order = np.array([idx[n] for n in names], np.int64)
    return replace(tri, names=tuple(names), X=tri.X[order], errors=tri.errors[order], angle_deg=tri.angle_deg[order],
                   source=tuple(tri.source[i] for i in order), sigma_mm=tri.sigma_mm[order],
                   trust_sigma_mm=tri.trust_sigma_mm[order])


def _shortfall_message(short: str, one: Sequence[str], none: Sequence[str]) -> str:
    """One line: what is missing to place the mask, and which CPs need another photograph."""
    parts = []
    if one:
        parts.append("clicked in one photograph: " + ", ".join(one))
    if none:
        parts.append("clicked in none: " + ", ".join(none))
    return f"points_2d: {short} to place the mask; click more CPs in a second photograph ({'; '.join(parts)})"


# --------------------------------------------------------------------------
# The depth of a one-view CP where its ray grazes the hull (issue 11, benchmarks/results/one_view3.md)

#: :func:`ray_depth_profile`'s samples along each ray's first passage through the hull (evenly spaced, ends included)
PROFILE_SAMPLES = 256


def ray_depth_profile(O: np.ndarray, D: np.ndarray, entry: np.ndarray, exit_: np.ndarray, hull, *,
                      samples: int = PROFILE_SAMPLES) -> tuple[np.ndarray, np.ndarray]:
    """How deep inside the visual hull each ray runs: ``(lam (r, s), depth (r, s))`` over its first passage.

    ``depth`` is minus the hull's signed distance (positive inside) at ``O + lam D``, ``lam`` evenly spaced from
    ``entry`` to ``exit_`` (``samples`` points; NaN rows for a ray that misses the hull or has no exit).
    One signed-distance query of the hull for every sample (``igl.signed_distance``, pseudonormal sign).
    """
    entry = np.asarray(entry, float)
    exit_ = np.asarray(exit_, float)
    r = len(entry)
    ok = np.isfinite(entry) & np.isfinite(exit_) & (exit_ > entry)
    t = np.linspace(0.0, 1.0, samples)
    lam = np.full((r, samples), np.nan)
    depth = np.full((r, samples), np.nan)
    if not ok.any():
        return lam, depth
    lam[ok] = entry[ok, None] + t[None] * (exit_ - entry)[ok, None]
    Q = O[ok, None, :] + lam[ok][:, :, None] * D[ok, None, :]
    S = _hull_query(hull, Q.reshape(-1, 3))[0][0]
    depth[ok] = -np.reshape(S, (-1, samples))
    return lam, depth


def _first_reach(lam: np.ndarray, depth: np.ndarray, level: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """``(lam_at, reached)``: where each profile row first reaches ``level`` (linear between samples); NaN / False
    where it never does."""
    r, s = depth.shape
    above = np.nan_to_num(depth, nan=-np.inf) >= level[:, None]
    reached = above.any(axis=1)
    k = np.argmax(above, axis=1)
    km = np.maximum(k - 1, 0)
    rows = np.arange(r)
    d0, d1 = depth[rows, km], depth[rows, k]
    l0, l1 = lam[rows, km], lam[rows, k]
    with np.errstate(invalid="ignore", divide="ignore"):
        f = np.where((k > 0) & (d1 > d0), (level - d0) / (d1 - d0), 1.0)
    out = np.where(reached, l0 + np.clip(f, 0.0, 1.0) * (l1 - l0), np.nan)
    return out, reached


def level_depth(profile, looseness: np.ndarray) -> np.ndarray:
    """(r,) the depth ``lam`` along each ray of its first point ``looseness`` inside the hull (the hull shrunk by it).

    A visual hull contains the person (Laurentini 1994) and is ``L`` too big where its looseness is ``L``: the
    person's skin is the hull's inner level set at ``L``, and a ray through the skin (a click) meets it first
    where the ray gets ``L`` deep.  A ray that never gets that deep (it grazes the shrunk hull, or the
    looseness is overestimated) gets the depth of its deepest point: the nearest it comes.  NaN where
    ``profile`` has no samples (the ray misses the hull).

    Parameters
    ----------
    profile : ``(lam, depth)`` (r, s), :func:`ray_depth_profile`
    looseness : (r,) float, metres, >= 0
    """
    lam, depth = profile
    L = np.asarray(looseness, float)
    at, reached = _first_reach(lam, depth, L)
    deepest = np.nanargmax(np.nan_to_num(depth, nan=-np.inf), axis=1)
    return np.where(reached, at, lam[np.arange(len(L)), deepest])


def level_sigma(profile, looseness: np.ndarray, looseness_sd: np.ndarray) -> np.ndarray:
    """(r,) one standard deviation (metres) of :func:`level_depth` along each ray, from the looseness' own.

    Half the length of the ray's first passage through the hull's slab between the level sets
    ``L - sd`` and ``L + sd`` (``sd = looseness_sd``): where the ray crosses the skin head-on this is
    ``sd / cos`` (``cos`` between the ray and the skin's normal); where it grazes it, the slab is long
    and so is the sigma; where the ray never gets ``L + sd`` deep, the slab runs to where the ray leaves the
    ``L - sd`` level set again (its far side).  NaN where the ray never gets ``L - sd`` deep or misses the hull.
    """
    lam, depth = profile
    L = np.asarray(looseness, float)
    sd = np.asarray(looseness_sd, float) * np.ones_like(L)
    lo, ok_lo = _first_reach(lam, depth, np.maximum(L - sd, 0.0))
    hi, ok_hi = _first_reach(lam, depth, L + sd)
    # never L + sd deep: the far side of the L - sd slab (the last sample still that deep)
    inside = np.nan_to_num(depth, nan=-np.inf) >= np.maximum(L - sd, 0.0)[:, None]
    last = lam.shape[1] - 1 - np.argmax(inside[:, ::-1], axis=1)
    far = lam[np.arange(len(L)), last]
    hi = np.where(ok_hi, hi, far)
    return np.where(ok_lo, 0.5 * (hi - lo), np.nan)
