"""From face landmarks to a template's control points: the calibrated landmark map.

The landmarks of a face-landmark model do not mean what a template's CPs mean
(MediaPipe's "mouth corner" is not the template's ``mouth_corner_l``; nothing
marks a tragus), so a lookup table of one landmark per CP lands 10-40 px off
(FACTS.md).  The map is instead a **locally affine combination** of landmarks
per CP, fitted once on synthetic captures whose true projections are known
(scripts/fit_landmark_map.py) and stored as data next to the template
(``landmark_map.json``, :func:`load_map`).

Model, for CP ``c`` in a photograph whose head yaw is ``psi``::

    p_c  =  sum_i  w_{c,i}(psi) * l_i ,      sum_i w_{c,i}(psi) = 1

with ``l_i`` the 2D landmarks of the ``K`` landmarks nearest the CP (in the
face frame, over the training photos).  Weights summing to one make the map
invariant to translation, rotation and scale of the face in the image, and
under weak perspective a CP that is a fixed affine combination of 3D
landmarks projects to the same combination of their projections
(Hartley & Zisserman, *Multiple View Geometry*, 2nd ed., sec. 6.3.4: affine
cameras preserve affine combinations).  Weights are fitted per yaw bin
(kernel-weighted least squares, a Gaussian of ``BIN_WIDTH_DEG`` around each
bin, a ridge toward the bin's mean weights) and interpolated linearly in yaw,
because the model's landmarks slide differently on the near and far side of
a turned face.  Training samples are doubled by mirroring each photograph
(left CPs become right ones), so the map is symmetric.

The yaw is read from the landmarks: ``psi = -atan2(z_454 - z_234, u_454 -
u_234)`` (the face-contour points in front of the ears; positive when the
camera is on the subject's left).  A CP is *visible* when ``side * psi >=
threshold`` (``side`` +1 for left CPs, -1 for right ones, midline CPs: both
sides), the threshold fitted to the capture's depth-test labels; a CP is proposed
only at yaws where the map's held-out median error is at most
``MAX_MEDIAN_ERROR`` face widths (the external loop outside the landmark mesh
fails this: the forehead's sides and the neck, seen from some angles); a CP
that fails it at every yaw is ``detectable: false`` and never proposed.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from facelift.errors import TemplateError

__all__ = ["LandmarkMap", "load_map", "write_map", "fit_map", "face_frame", "estimate_yaw", "map_points",
           "mirror_name", "side", "MAP_FILE", "BINS_DEG"]

MAP_FILE = "landmark_map.json"
#: yaw bins (degrees) at which weights are fitted; between bins the estimates are interpolated linearly
BINS_DEG = (-60.0, -45.0, -30.0, -15.0, 0.0, 15.0, 30.0, 45.0, 60.0)
BIN_WIDTH_DEG = 10.0
#: landmarks per CP
N_NEAREST = 48
#: ridge, relative to the mean squared landmark spread (face-width units)
RIDGE = 1e-3
#: a CP whose held-out median error exceeds this fraction of the face width in some bin is not proposed there
MAX_MEDIAN_ERROR = 0.05
LEFT_CONTOUR, RIGHT_CONTOUR = 454, 234


def mirror_name(n: str) -> str:
    """``eye_inner_l`` <-> ``eye_inner_r``; midline names unchanged."""
    if n.endswith("_l"):
        return n[:-2] + "_r"
    if n.endswith("_r"):
        return n[:-2] + "_l"
    return n


def _side(n: str) -> int:
    return 1 if n.endswith("_l") else -1 if n.endswith("_r") else 0


def side(name: str) -> int:
    """The side of a CP from its name: 1 for ``*_l``, -1 for ``*_r``, 0 for a midline CP."""
    return _side(name)


def face_frame(L: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Centroid ``(..., 2)`` and face width ``(...)`` of landmarks ``L (..., n, 3)``.

    The width is the 3D distance between the contour points 234 and 454 (u, v
    and MediaPipe's z, all in pixels), nearly independent of yaw.
    """
    c = L[..., :2].mean(axis=-2)
    s = np.linalg.norm(L[..., LEFT_CONTOUR, :] - L[..., RIGHT_CONTOUR, :], axis=-1)
    return c, s


def estimate_yaw(L: np.ndarray) -> np.ndarray:
    """Head yaw in degrees ``(...)`` of landmarks ``(..., n, 3)``: positive when the camera is on the subject's left."""
    d = L[..., LEFT_CONTOUR, :] - L[..., RIGHT_CONTOUR, :]
    return -np.degrees(np.arctan2(d[..., 2], d[..., 0]))


@dataclass(frozen=True)
class LandmarkMap:
    """The calibrated map of one template (see the module docstring).

    Attributes
    ----------
    names : (c,) CP names, template order
    index : (c, K) int landmark indices per CP
    weights : (c, B, K) float weights per CP and yaw bin (each row sums to 1)
    bins : (B,) yaw bins, degrees
    error : (c, B) held-out median error per CP and bin, fraction of the face width (nan: no data)
    threshold : (c,) visibility threshold on ``side * yaw`` (degrees); -inf: always visible
    detectable : (c,) bool, False for CPs the model cannot place (never proposed)
    meta : dict (detector, training set, notes)
    """

    names: tuple
    index: np.ndarray
    weights: np.ndarray
    bins: np.ndarray
    error: np.ndarray
    threshold: np.ndarray
    detectable: np.ndarray
    meta: dict


def _bin_blend(yaw: np.ndarray, bins: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Lower bin, upper bin and the upper's share ``(...)`` for linear interpolation in yaw (clamped)."""
    y = np.clip(yaw, bins[0], bins[-1])
    hi = np.clip(np.searchsorted(bins, y, side="right"), 1, len(bins) - 1)
    lo = hi - 1
    a = (y - bins[lo]) / (bins[hi] - bins[lo])
    return lo, hi, a


def map_points(L: np.ndarray, m: LandmarkMap, yaw: float | None = None) -> tuple[np.ndarray, np.ndarray]:
    """CP positions ``(c, 2)`` pixels and expected error ``(c,)`` (pixels) from landmarks ``L (n, 3)``.

    ``yaw`` defaults to :func:`estimate_yaw` of ``L``.
    """
    yaw = float(estimate_yaw(L)) if yaw is None else float(yaw)
    lo, hi, a = _bin_blend(np.asarray(yaw), m.bins)
    W = (1 - a) * m.weights[:, lo] + a * m.weights[:, hi]  # (c, K)
    P = np.einsum("ck,ckd->cd", W, L[m.index, :2])
    _, s = face_frame(L)
    err = (1 - a) * m.error[:, lo] + a * m.error[:, hi]
    return P, err * s


def visibility(yaw: float, m: LandmarkMap, *, softness_deg: float = 5.0) -> np.ndarray:
    """(c,) probability that each CP is visible at ``yaw``: a logistic step at the fitted threshold."""
    side = np.array([_side(n) for n in m.names])
    x = np.where(side == 0, abs(yaw), side * yaw)  # midline CPs: symmetric
    with np.errstate(over="ignore"):
        return 1.0 / (1.0 + np.exp(-(x - m.threshold) / softness_deg))


# ------------------------------------------------------------------ fitting

def _mirror_samples(L, M, P, H, names):
    """The mirrored twin of every photograph: landmarks of the flipped image (``M`` flipped back to its own
    pixels is the flip of ``M``), targets and hidden flags of the mirror CPs.  Widths cancel out (affine map)."""
    perm = np.array([names.index(mirror_name(n)) for n in names])
    flip = np.array([-1.0, 1.0, 1.0])
    return M * flip, P[:, perm] * flip[:2], H[:, perm]


def _nearest(Ln: np.ndarray, Pn: np.ndarray, ok: np.ndarray, k: int) -> np.ndarray:
    """(k,) landmarks nearest a CP, by mean normalised distance over the photos where it is seen."""
    d = np.linalg.norm(Ln[ok, :, :2] - Pn[ok, None, :], axis=-1).mean(0)
    return np.argsort(d[:468])[:k]  # the face mesh, not the iris points


def _solve_affine(G: np.ndarray, p: np.ndarray, wt: np.ndarray, ridge: float) -> np.ndarray:
    """argmin_w sum_j wt_j |G_j w - p_j|^2 + ridge |w - 1/K|^2 subject to sum w = 1 (KKT system).

    G : (n, 2, K) landmark coordinates, p : (n, 2) targets, wt : (n,) sample weights.
    """
    K = G.shape[-1]
    A = np.einsum("n,ndk,ndl->kl", wt, G, G) + ridge * wt.sum() * np.eye(K)
    b = np.einsum("n,ndk,nd->k", wt, G, p) + ridge * wt.sum() / K
    S = np.zeros((K + 1, K + 1))
    S[:K, :K], S[:K, K], S[K, :K] = A, 1.0, 1.0
    return np.linalg.solve(S, np.append(b, 1.0))[:K]


def _fit_threshold(x: np.ndarray, visible: np.ndarray) -> float:
    """The threshold on ``x`` that best separates visible (x >= thr) from hidden labels; -inf when none hidden."""
    if visible.all():
        return -np.inf
    cand = np.unique(np.concatenate([x, [x.min() - 1, x.max() + 1]]))
    errs = [(np.sum(visible & (x < c)) + np.sum(~visible & (x >= c)), -c) for c in cand]
    _, c = min(errs)
    return float(-c)


def fit_map(lm, lm_mirror, proj, hidden, azimuth, seed, names, *, template: str, n_nearest: int = N_NEAREST,
            ridge: float = RIDGE, holdout_every: int = 4) -> LandmarkMap:
    """Fit the map on training photographs (see the module docstring).

    Parameters
    ----------
    lm, lm_mirror : (n, 478, 3) landmarks of each photograph and of its mirror (nan rows: no face found)
    proj : (n, c, 2) true projections of the CPs; hidden : (n, c) bool (the capture's depth test)
    azimuth : (n,) nominal view azimuths (recorded, not used: the yaw is read from the landmarks)
    seed : (n,) subject of each photo; subjects with ``seed % holdout_every == 0`` measure ``error``
    """
    found = ~np.isnan(lm[:, 0, 0]) & ~np.isnan(lm_mirror[:, 0, 0])
    L, M, P, H, S = lm[found], lm_mirror[found], proj[found], hidden[found].astype(bool), seed[found]
    Lm, Pm, Hm = _mirror_samples(L, M, P, H, list(names))
    L, P, H, S = np.concatenate([L, Lm]), np.concatenate([P, Pm]), np.concatenate([H, Hm]), np.concatenate([S, S])
    yaw = estimate_yaw(L)
    c0, s = face_frame(L)
    Ln = (L[..., :2] - c0[:, None]) / s[:, None, None]
    Pn = (P - c0[:, None]) / s[:, None, None]
    train = S % holdout_every != 0
    bins = np.asarray(BINS_DEG)
    C, B = len(names), len(bins)
    index = np.zeros((C, n_nearest), int)
    weights = np.zeros((C, B, n_nearest))
    error = np.full((C, B), np.nan)
    threshold = np.zeros(C)
    for c, n in enumerate(names):
        vis = ~H[:, c]
        idx = _nearest(Ln, Pn[:, c], vis & train, n_nearest)
        index[c] = idx
        G = np.swapaxes(Ln[:, idx], 1, 2)  # (n, 2, K)
        for b, yb in enumerate(bins):
            kern = np.exp(-0.5 * ((yaw - yb) / BIN_WIDTH_DEG) ** 2) * vis
            weights[c, b] = _solve_affine(G[train], Pn[train, c], kern[train], ridge)
        side = _side(n)
        x = np.abs(yaw) if side == 0 else side * yaw
        threshold[c] = _fit_threshold(x, vis)
    # held-out error per bin, from the interpolated map (what run time does)
    m0 = LandmarkMap(tuple(names), index, weights, bins, np.zeros((C, B)), threshold, np.ones(C, bool), {})
    test = ~train
    lo, hi, a = _bin_blend(yaw[test], bins)
    Wt = (1 - a)[None, :, None] * weights[:, lo] + a[None, :, None] * weights[:, hi]  # (c, nt, K)
    pred = np.einsum("ctk,ctkd->ctd", Wt, np.moveaxis(Ln[test][:, index], 0, 1))
    res = np.linalg.norm(pred - np.moveaxis(Pn[test], 0, 1), axis=-1)  # (c, nt)
    nearest_bin = np.abs(yaw[test][:, None] - bins[None]).argmin(1)
    for b in range(B):
        for c in range(C):
            sel = (nearest_bin == b) & ~H[test][:, c]
            if sel.sum() >= 3:
                error[c, b] = float(np.median(res[c, sel]))
    detectable = np.any(np.nan_to_num(error, nan=np.inf) <= MAX_MEDIAN_ERROR, axis=1)
    meta = {"template": template, "photos": int(found.sum()), "photos_without_face": int((~found).sum()),
            "subjects": sorted({int(x) for x in seed}), "heldout_subjects": sorted({int(x) for x in seed
                                                                                     if x % holdout_every == 0}),
            "n_nearest": n_nearest, "ridge": ridge, "bin_width_deg": BIN_WIDTH_DEG,
            "max_median_error": MAX_MEDIAN_ERROR}
    return LandmarkMap(m0.names, index, weights, bins, error, threshold, detectable, meta)


# ------------------------------------------------------------------ the data file

def write_map(path, m: LandmarkMap) -> Path:
    """Write ``m`` as ``landmark_map.json`` (atomic)."""
    from facelift.io.atomic import atomic_write_json

    from .landmarks import model_version

    cps = {}
    for c, n in enumerate(m.names):
        cps[n] = {"landmarks": [int(i) for i in m.index[c]],
                  "weights": [[round(float(w), 6) for w in row] for row in m.weights[c]],
                  "heldout_median_error": [None if np.isnan(e) else round(float(e), 5) for e in m.error[c]],
                  "visible_if_side_yaw_at_least_deg": None if not np.isfinite(m.threshold[c])
                  else round(float(m.threshold[c]), 2),
                  "detectable": bool(m.detectable[c])}
    doc = {"facelift_landmark_map": 1,
           "detector": model_version(),
           "description": ("Per CP: landmark indices of the MediaPipe 478-point face mesh and, per yaw bin, affine "
                           "weights (summing to 1) giving the CP's pixel position; heldout_median_error is a "
                           "fraction of the face width (contour points 234-454); a CP is visible when "
                           "side * yaw >= its threshold (side +1 left, -1 right; |yaw| for midline CPs). "
                           "Fitted by scripts/fit_landmark_map.py; method in facelift.detection.mapping."),
           "yaw_bins_deg": [float(b) for b in m.bins],
           **m.meta,
           "control_points": cps}
    return atomic_write_json(path, doc)


def load_map(template) -> LandmarkMap:
    """The landmark map of ``template`` (a loaded template): ``landmark_map.json`` in its folder.

    Raises
    ------
    TemplateError
        The template has no map (its CPs cannot be detected) or the file is malformed.
    """
    tpath = getattr(template, "path", None)
    path = None if tpath is None else Path(tpath).parent / MAP_FILE
    if path is None or not path.is_file():
        raise TemplateError(f"template '{template.name}': no {MAP_FILE} next to it: its CPs cannot be detected "
                            "(fit one with scripts/fit_landmark_map.py)")
    try:
        doc = json.loads(path.read_text())
        cps = doc["control_points"]
        names = tuple(template.cp_names)
        missing = [n for n in names if n not in cps]
        if missing:
            raise TemplateError(f"{path}: control_points: no entry for CP '{missing[0]}'")
        bins = np.asarray(doc["yaw_bins_deg"], float)
        index = np.array([cps[n]["landmarks"] for n in names], int)
        weights = np.array([cps[n]["weights"] for n in names], float)
        error = np.array([[np.nan if e is None else e for e in cps[n]["heldout_median_error"]] for n in names],
                         float)
        thr = np.array([-np.inf if cps[n]["visible_if_side_yaw_at_least_deg"] is None
                        else cps[n]["visible_if_side_yaw_at_least_deg"] for n in names], float)
        det = np.array([bool(cps[n]["detectable"]) for n in names])
    except (KeyError, TypeError, ValueError) as e:
        raise TemplateError(f"{path}: malformed landmark map ({type(e).__name__}: {e})") from None
    if weights.shape != (len(names), len(bins), index.shape[1]) or index.min() < 0 or index.max() >= 478:
        raise TemplateError(f"{path}: control_points: weights must be (CPs, yaw bins, landmarks) and indices in 0..477")
    if not np.allclose(weights.sum(-1), 1.0, atol=1e-3):
        raise TemplateError(f"{path}: control_points: weights must sum to 1 (an affine combination)")
    weights = weights / weights.sum(-1, keepdims=True)  # exactly affine after the file's rounding
    meta = {k: v for k, v in doc.items() if k not in ("control_points", "yaw_bins_deg")}
    return LandmarkMap(names, index, weights, bins, error, thr, det, meta)
