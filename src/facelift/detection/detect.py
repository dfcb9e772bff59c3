"""Detect a case's control points in its photographs (issue 13; paper V names manual CPs its main weakness).

For every photograph: the landmark model runs on the photo and on its mirror
image (:mod:`facelift.detection.landmarks`); each run is mapped to the
template's CPs by the calibrated map (:mod:`facelift.detection.mapping`),
the two are averaged, and each CP gets a confidence::

    confidence = P(visible | yaw) * exp(-sigma^2 / (2 tau^2)),
    sigma^2 = e_map(yaw)^2 + (d / 2)^2,    tau = TAU * face width

with ``e_map`` the map's held-out median error at that yaw, ``d`` the
distance between the photo's and the mirror's estimates (the model's own
uncertainty: it disagrees with itself where the face is ambiguous) and
``P(visible)`` the logistic visibility model of the map.  CPs the map cannot
place (``detectable: false``: outside the landmark mesh) or not expected to be
visible are not proposed: the pipeline places them from one view and the
visual hull, or predicts them from the template (``place_cps``).

Lens distortion (issue 16): the map was fitted on distortion-free
photographs, so a photograph whose camera has distortion is first resampled
to the ideal pinhole image of the same ``K`` (:func:`ideal_photo`,
``cv2.remap``: the ideal pixel ``p`` shows what the photograph shows at
``K distort(K^-1 p)``), detected there, and the proposals are carried back to
the photograph's own (distorted) pixels (:func:`to_distorted_pixels`), the
convention of clicks and of ``points_2d``; triangulation then undistorts them
again (:meth:`facelift.geometry.cameras.Camera.normalized`).

Multi-view consistency: the proposals are triangulated (Hartley & Zisserman
DLT + reprojection-error minimisation, :func:`facelift.surgery.triangulate.
triangulate_cps`); a CP whose reprojection error exceeds ``max_reprojection_px``
in a view loses its worst view (with three or more) or its less confident one
(with two), and is triangulated again; each dropped point is reported.

Multi-view proposals (:func:`reproject_missing`): a CP the check keeps in two
photographs or more is triangulated, and its 3D point is projected into the
photographs where the model gave no usable proposal (the map's gate, the
check's drop, low confidence) although the CP is expected visible there; the
projection is proposed there, flagged ``reprojected``.  Measured at 60 degrees
(benchmarks/results/detect.md), where the map's weakest CPs (forehead, under
the chin, throat) are gated or dropped: a triangulation from the sharper
views, reprojected, lands closer than the detector's own proposal.  Such a
proposal carries no information of its own (it lies where the other views put
the CP), so it never changes a triangulation; it gives the user, the
annotation page and ``detect --write`` a position in every photograph.
"""

from __future__ import annotations

import dataclasses
import json
import warnings
from dataclasses import dataclass, field
from pathlib import Path
from typing import Mapping, Sequence

import numpy as np

from facelift.errors import CaseError, InputError, TriangulationError
from facelift.geometry.cameras import distort_pixels as to_distorted_pixels

from . import mapping
from .landmarks import detect_landmarks, mirror_landmarks

__all__ = ["PhotoDetection", "Detections", "detect_photo", "detect_case", "consistent_views", "merge_points",
           "write_points", "best_views", "ideal_photo", "to_distorted_pixels", "reproject_missing", "TAU",
           "MAX_REPROJECTION_PX", "AUTO_MAX_YAW_DEG", "AUTO_TRIANGULATE_CONFIDENCE", "unsure_to_one_view",
           "outline_points", "snap_to_outline", "silhouette_proposals", "SILHOUETTE_MIN_YAW_DEG",
           "SILHOUETTE_MAX_CONFIDENCE", "SILHOUETTE_MAX_PX", "AUTO_SILHOUETTE_CONFIDENCE",
           "silhouette_from_placement", "SILHOUETTE_PLACEMENT_MAX_PX", "ears_from_outline", "AUTO_EAR_OUTLINE",
           "profile_from_outline", "AUTO_PROFILE_OUTLINE", "AUTO_EAR_FOLLOW", "forehead_from_outline",
           "AUTO_FOREHEAD_OUTLINE", "AUTO_CONVEX_LEVEL_CPS", "kept_sd_px", "written_sd_px", "detected_sd_px"]

#: confidence scale: an expected error of TAU face widths (about 8 px on a 400 px face) gives confidence 0.61
TAU = 0.02
#: a view whose reprojection error exceeds this (pixels) is dropped from that CP
MAX_REPROJECTION_PX = 10.0
#: confidence tiers of the views a CP is triangulated from before it is reprojected (:func:`reproject_missing`)
REPROJECT_SOURCE_CONFIDENCE = (0.5, 0.0)
#: ``run --auto`` leaves out photographs whose face is turned more than this from them (the yaw read from the
#: landmarks), unless fewer than two photographs would remain: their proposals pull triangulations off
AUTO_MAX_YAW_DEG = 45.0
#: ``run --auto``: a CP with fewer than two proposals of at least this confidence keeps only its most confident one
#: (placed from it and the visual hull instead of triangulated from unsure views: :func:`unsure_to_one_view`)
AUTO_TRIANGULATE_CONFIDENCE = 0.3
#: ``run --auto`` uses only photographs where both model runs (photo and mirror) find the face (``min_runs``)
AUTO_MIN_RUNS = 2
#: silhouette proposals (:func:`silhouette_proposals`) are made in photographs whose face is turned at least this far
SILHOUETTE_MIN_YAW_DEG = 45.0
#: ... for the midline CPs the model is less sure of than this (a surer proposal is kept as the model made it)
SILHOUETTE_MAX_CONFIDENCE = 0.3
#: ... when the map's position is within this many face widths of the person's outline
SILHOUETTE_MAX_PX = 0.06
#: :func:`silhouette_from_placement` moves a projection onto the outline when within this many face widths of it
SILHOUETTE_PLACEMENT_MAX_PX = 0.025
#: ``run --auto``: the confidence given to a silhouette proposal
AUTO_SILHOUETTE_CONFIDENCE = 0.0
#: ``run --auto``: the tragi and ear lobes moved to the heights the frontal photograph's outline gives them
#: (:func:`ears_from_outline`)
AUTO_EAR_OUTLINE = True
#: ``run --auto``: the jaw angles and the neck's sides follow the ear CPs of their side (:func:`facelift.detection.
#: ears.follow_ears`, with :data:`AUTO_EAR_OUTLINE`)
AUTO_EAR_FOLLOW = True
#: ``run --auto``: the forehead CPs moved to the heights the frontal photograph's outline gives them
#: (:func:`forehead_from_outline`)
AUTO_FOREHEAD_OUTLINE = True
#: ``run --auto``: the CPs (none the user clicked) placed from one photograph at the visual hull's convex level
#: instead of the template's prediction (:func:`facelift.surgery.triangulate.place_cps`' ``level_cps``, through
#: ``case.raw["one_view_convex_level"]``): the throat, which ``--auto`` always leaves to one photograph, lies on the
#: neck section's convex hull (template tightness 0), and the template's prediction there extrapolates below every
#: anchor along a ray that grazes the neck: 6-16 mm too deep on tuning seeds 1 and 2 (benchmarks/results/detect.md)
AUTO_CONVEX_LEVEL_CPS = ("throat",)
#: ``run --auto``: the nose tip, subnasale, lips and chin given at the depth along the frontal ray where it enters
#: the other photographs' keyed persons (:func:`profile_from_outline`)
AUTO_PROFILE_OUTLINE = True
#: ``run --auto``: how far (metres) the stereo refinement searches and moves the mask when CPs were detected and the
#: photographs match sharply (``case.raw[pipeline.STEREO_REACH_KEY]``, :func:`facelift.surgery.stereo.refine_mask`'s
#: ``reach``; its 4 mm were chosen for clicks, within a millimetre of the truth, while the detected CPs lie 2-8 mm
#: off).  Chosen on training seeds 20-27 (benchmarks/results/detect.md, 2026-12-17): 4 / 6 / 9 / 12 mm gave
#: 0.571 / 0.509 / 0.502 / 0.506 mm face error (mean of 8, the interior CPs freed); ungated, 9 mm made three of an
#: independent generator's captures worse (t15_06 1.372 -> 1.526 mm), whose photographs match poorly (0.49-0.55 of
#: the first search's vertices against 0.70-0.85 on ours): the stereo's ``reach_min_matched`` (0.6) leaves them as before
AUTO_STEREO_REACH = 0.009
#: ``run --auto``: the interior CPs it detected (none the user clicked) are not held by the stereo refinement
#: (``case.raw[pipeline.STEREO_FREE_KEY]``): the photographs, not a detection 2-3 mm off, decide the depth round them
AUTO_STEREO_FREE = True


@dataclass(frozen=True)
class PhotoDetection:
    """CPs of one photograph: ``uv (c, 2)`` pixels, ``confidence (c,)``, ``proposed (c,)`` bool, in template order.

    ``found`` is False when the model found no face (then the arrays are empty).
    """

    camera: str
    found: bool
    yaw_deg: float = float("nan")
    face_width_px: float = float("nan")
    uv: np.ndarray = field(default_factory=lambda: np.zeros((0, 2)))
    confidence: np.ndarray = field(default_factory=lambda: np.zeros(0))
    proposed: np.ndarray = field(default_factory=lambda: np.zeros(0, bool))
    expected_px: np.ndarray = field(default_factory=lambda: np.zeros(0))
    #: how many of the two model runs (the photo, its mirror) found the face (1 when only the crop fallback did)
    runs: int = 0
    #: ``(x0, y0, x1, y1)`` (ideal pixels) of the head crop the face was found in (:func:`head_box`), or ``()``
    #: when the model found it in the whole photograph
    crop: tuple = ()


def _mirror_perm(names) -> np.ndarray:
    names = list(names)
    return np.array([names.index(mapping.mirror_name(n)) for n in names])


def detect_photo(rgb: np.ndarray, lmap: mapping.LandmarkMap, *, camera: str = "",
                 max_expected_error: float = mapping.MAX_MEDIAN_ERROR) -> PhotoDetection:
    """Propose every CP of ``lmap`` in one photograph ``rgb (h, w, 3) uint8`` (see the module docstring).

    A CP is proposed when it is detectable, expected visible, inside the image,
    and the map's held-out median error at this yaw is at most
    ``max_expected_error`` face widths.
    """
    h, w = rgb.shape[:2]
    L = detect_landmarks(rgb, fallback=False)
    Mr = detect_landmarks(rgb, mirrored=True, fallback=False)
    runs = int(L is not None) + int(Mr is not None)
    if L is None and Mr is None:  # last resort: the face detector's crop (less accurate, landmarks.py)
        L = detect_landmarks(rgb)
        Mr = detect_landmarks(rgb, mirrored=True) if L is None else None
        runs = int(L is not None or Mr is not None)  # the crop counts as one run
    if L is None and Mr is None:
        return PhotoDetection(camera, False)
    est = []
    for P, mirrored in ((L, False), (Mr, True)):
        if P is None:
            continue
        if not mirrored:
            uv, err = mapping.map_points(P, lmap)
        else:  # the mirror image's landmarks, in its own pixels, give the mirror CPs
            Pf = P.copy()
            Pf[:, 0] = (w - 1) - Pf[:, 0]
            uvf, errf = mapping.map_points(Pf, lmap)
            perm = _mirror_perm(lmap.names)
            uv, err = uvf[perm], errf[perm]
            uv[:, 0] = (w - 1) - uv[:, 0]
        est.append((uv, err))
    uv = np.mean([e[0] for e in est], axis=0)
    err = np.mean([e[1] for e in est], axis=0)
    d = np.linalg.norm(est[0][0] - est[1][0], axis=1) if len(est) == 2 else np.full(len(uv), np.nan)
    ref = L if L is not None else Mr
    if L is not None:
        yaw = float(mapping.estimate_yaw(L))
    else:  # the mirror image's own yaw, negated (Mr, flipped back, has its contour points swapped)
        yaw = -float(mapping.estimate_yaw(mirror_landmarks(Mr, w)))
    _, s = mapping.face_frame(ref)
    s = float(s)
    vis = mapping.visibility(yaw, lmap)
    sigma2 = err ** 2 + np.nan_to_num(d / 2, nan=TAU * s) ** 2
    conf = vis * np.exp(-0.5 * sigma2 / (TAU * s) ** 2)
    conf = np.where(np.isfinite(conf), conf, 0.0)
    inside = (uv[:, 0] >= -0.5) & (uv[:, 0] <= w - 0.5) & (uv[:, 1] >= -0.5) & (uv[:, 1] <= h - 0.5)
    usable = np.isfinite(err) & (err <= max_expected_error * s)
    proposed = lmap.detectable & usable & (vis >= 0.5) & inside
    return PhotoDetection(camera, True, yaw, s, uv, conf, proposed, np.where(np.isfinite(err), err, np.nan), runs)


@dataclass(frozen=True)
class Detections:
    """What :func:`detect_case` found.

    Attributes
    ----------
    points_2d : camera -> {CP -> [u, v]} the proposals kept (pixels, OpenCV convention)
    confidence : camera -> {CP -> c} in [0, 1], for every kept proposal
    photos : camera -> :class:`PhotoDetection` (before the consistency check)
    no_face : cameras whose photograph shows no face the model finds
    left_to_placement : CPs proposed in no photograph (the pipeline places them: one view + hull, or predicted)
    outliers : [{camera, cp, error_px}] proposals dropped by the multi-view check
    low_confidence : [{camera, cp, confidence}] proposals under ``min_confidence``
    one_run : cameras left out because only one model run found the face there (``min_runs=2``)
    turned : cameras left out because the face is turned more than ``max_yaw_deg`` from them
    one_view : [{camera, cp, confidence}] proposals ``run --auto`` leaves out so that an unsure CP is placed from
        its most confident photograph and the hull (:func:`unsure_to_one_view`)
    reprojected : [{camera, cp, confidence}] proposals that are a projection of the CP triangulated from other
        photographs (:func:`reproject_missing`), also in ``points_2d`` and ``confidence``
    silhouette : [{camera, cp, confidence, moved_px}] proposals snapped onto the person's outline in a turned
        photograph (:func:`silhouette_proposals`), also in ``points_2d`` and ``confidence``
    ears : [{camera, cp, moved_px, frontal[, follows]}] ``run --auto``'s ear CPs moved to the heights the frontal
        photograph's outline gives them (:func:`ears_from_outline`); the jaw angles and the neck's sides that
        followed them carry ``follows: "ears"`` (:func:`facelift.detection.ears.follow_ears`)
    profile : [{cp, moved_mm, frontal}] ``run --auto``'s profile CPs given at the depth of the photographs'
        outlines along their frontal ray (:func:`profile_from_outline`; in the case's ``points_3d``)
    forehead : [{camera, cp, moved_px}] ``run --auto``'s forehead CPs moved to the heights the frontal photograph's
        outline gives them (:func:`forehead_from_outline`)
    head_crop : camera -> [x0, y0, x1, y1] photographs whose face the model found only in the crop of the body's
        head (:func:`head_box`: full-body views), in ideal pixels
    """

    points_2d: dict
    confidence: dict
    photos: dict
    no_face: tuple
    left_to_placement: tuple
    outliers: list
    low_confidence: list
    one_run: tuple = ()
    turned: tuple = ()
    reprojected: list = field(default_factory=list)
    one_view: list = field(default_factory=list)
    silhouette: list = field(default_factory=list)
    ears: list = field(default_factory=list)
    profile: list = field(default_factory=list)
    forehead: list = field(default_factory=list)
    head_crop: dict = field(default_factory=dict)

    def to_json(self) -> dict:
        return {"points_2d": self.points_2d, "confidence": self.confidence,
                "flagged": {"no_face": list(self.no_face), "left_to_placement": list(self.left_to_placement),
                            "outliers": self.outliers, "low_confidence": self.low_confidence,
                            "one_run": list(self.one_run), "turned": list(self.turned),
                            "reprojected": self.reprojected, "one_view": self.one_view,
                            "silhouette": self.silhouette, "ears": self.ears,
                            "profile": self.profile, "forehead": self.forehead,
                            "head_crop": self.head_crop}}


def consistent_views(cameras, points: dict, confidence: dict, *, max_reprojection_px: float = MAX_REPROJECTION_PX,
                     max_rounds: int = 8, limits: dict | None = None) -> tuple[dict, list]:
    """Drop proposals that disagree with the other views (see the module docstring).

    Parameters
    ----------
    cameras : name -> Camera
    points, confidence : camera -> {CP -> (u, v)} and camera -> {CP -> c}
    limits : camera -> {CP -> px}, optional: a per-proposal threshold replacing ``max_reprojection_px``
        (the proposal that exceeds its own the most goes first)

    Returns
    -------
    points : the same without the dropped proposals (new dicts)
    outliers : [{"camera", "cp", "error_px"}] in the order they were dropped
    """
    from facelift.surgery.triangulate import triangulate_cps

    pts = {v: dict(p) for v, p in points.items()}
    outliers = []
    for _ in range(max_rounds):
        try:
            tri = triangulate_cps(cameras, pts, drop_frac=0)  # this check drops views itself, and reports them
        except TriangulationError:  # a CP behind a camera: its worst proposals go below, one view at a time
            tri = None
        if tri is None or not tri.names:
            break
        err = np.where(np.isnan(tri.errors), -1.0, tri.errors)  # (c, N)
        lim = np.array([[(limits or {}).get(v, {}).get(cp, max_reprojection_px) for v in tri.views]
                        for cp in tri.names], float).reshape(err.shape)
        ratio = err / lim  # negative where not seen
        bad = np.flatnonzero(ratio.max(axis=1) > 1.0)
        if bad.size == 0:
            break
        for i in bad:
            cp, row = tri.names[i], err[i]
            seen = np.flatnonzero(row >= 0)
            if seen.size >= 3:
                j = int(seen[np.argmax(ratio[i, seen])])
            else:  # two views: both err alike; drop the less confident one
                j = int(min(seen, key=lambda k: confidence[tri.views[k]].get(cp, 0.0)))
            view = tri.views[j]
            outliers.append({"camera": view, "cp": cp, "error_px": round(float(row[j]), 2)})
            del pts[view][cp]
    return pts, outliers


def reproject_missing(cameras, points: dict, confidence: dict, photos: dict, lmap: mapping.LandmarkMap, *,
                      max_reprojection_px: float = MAX_REPROJECTION_PX,
                      source_confidence=REPROJECT_SOURCE_CONFIDENCE) -> tuple[dict, dict, list]:
    """Propose, in every photograph, the CPs triangulated from the others (the module docstring).

    For each tier ``c_min`` of ``source_confidence`` in turn (sharpest first):
    a CP kept in two photographs or more with a confidence of at least
    ``c_min``, all within ``max_reprojection_px`` of its triangulation from
    those, is projected (:meth:`~facelift.geometry.cameras.Camera.project`,
    distortion included) into each photograph whose face was found, where the
    map expects it visible at the photograph's yaw
    (:func:`facelift.detection.mapping.visibility` >= 0.5) and the projection
    lies in the image, in front of the camera.  Its confidence is that
    visibility times the least confidence of its source views; it is proposed
    where the CP has no proposal yet, or one of lower confidence (the model is
    unsure there: that proposal is replaced, and reported).

    Parameters
    ----------
    cameras : name -> Camera
    points, confidence : camera -> {CP -> (u, v)} and camera -> {CP -> c}, after :func:`consistent_views`
    photos : camera -> :class:`PhotoDetection`
    source_confidence : float or sequence of floats, the tiers (see above)

    Returns
    -------
    points, confidence : with the reprojected proposals (new dicts)
    reprojected : [{"camera", "cp", "confidence", "replaced"}] (``replaced``: the confidence of the model's
        proposal it replaced, or None)
    """
    from facelift.surgery.triangulate import triangulate_cps

    pts = {v: dict(p) for v, p in points.items()}
    conf = {v: dict(c) for v, c in confidence.items()}
    row = {n: i for i, n in enumerate(lmap.names)}
    vis = {v: mapping.visibility(ph.yaw_deg, lmap) for v, ph in photos.items() if ph.found and v in cameras}
    added: dict = {}
    for c_min in np.atleast_1d(np.asarray(source_confidence, float)):
        src = {v: {cp: uv for cp, uv in p.items() if confidence[v][cp] >= c_min} for v, p in points.items()}
        try:
            tri = triangulate_cps(cameras, src, drop_frac=0)
        except TriangulationError:  # a CP behind a camera in this tier: nothing reprojected from it
            continue
        if not tri.names:
            continue
        seen = np.isfinite(tri.errors)
        worst = np.where(seen, tri.errors, 0.0).max(axis=1)
        good = (seen.sum(axis=1) >= 2) & (worst <= max_reprojection_px)
        for v, pv in vis.items():
            todo = [i for i, cp in enumerate(tri.names) if good[i] and cp in row and pv[row[cp]] >= 0.5
                    and (v, cp) not in added]
            if not todo:
                continue
            cam = cameras[v]
            X = tri.X[todo]
            uv = cam.project(X)
            ok = (cam.depth(X) > 0) & cam.in_image(uv)
            for k in np.flatnonzero(ok):
                i = todo[k]
                cp = tri.names[i]
                c = round(float(pv[row[cp]] * min(confidence[tri.views[j]][cp] for j in np.flatnonzero(seen[i]))), 3)
                own = conf[v].get(cp) if cp in pts.get(v, {}) else None
                if own is not None and own >= c:
                    continue
                pts.setdefault(v, {})[cp] = [round(float(uv[k, 0]), 2), round(float(uv[k, 1]), 2)]
                conf.setdefault(v, {})[cp] = c
                added[(v, cp)] = {"camera": v, "cp": cp, "confidence": c, "replaced": own}
    return pts, conf, list(added.values())


def _proposals_by_cp(points: dict, confidence: dict) -> dict:
    """CP -> ``[(confidence, camera), ...]`` of its proposals in ``points`` (camera -> {cp: uv}), unsorted."""
    by_cp: dict = {}
    for v, p in points.items():
        for cp in p:
            by_cp.setdefault(cp, []).append((confidence[v][cp], v))
    return by_cp


def unsure_to_one_view(points: dict, confidence: dict, *, min_confidence: float) -> tuple[dict, list]:
    """Keep only the most confident proposal of each CP that has fewer than two of at least ``min_confidence``.

    Two unsure views triangulate a point whose depth error is their pixel
    errors over the baseline's sine (Hartley & Zisserman, 12.6): far off along
    the rays when the views disagree by tens of pixels, as the model does on
    the neck and under the chin.  From one view the pipeline places the CP on
    that view's ray, bounded by the visual hull (``place_cps``), which is
    nearer (benchmarks/results/detect.md).  Returns the kept points (new
    dicts) and ``[{camera, cp, confidence}]`` of the proposals left out.
    """
    pts = {v: dict(p) for v, p in points.items()}
    by_cp = _proposals_by_cp(pts, confidence)
    dropped = []
    for cp, cv in by_cp.items():
        cv.sort(key=lambda t: (-t[0], t[1]))
        if len(cv) >= 2 and sum(c >= min_confidence for c, _ in cv) < 2:
            for c, v in cv[1:]:
                del pts[v][cp]
                dropped.append({"camera": v, "cp": cp, "confidence": c})
    return pts, dropped


def outline_points(person: np.ndarray) -> np.ndarray:
    """(m, 2) float pixel centres ``(u, v)`` of the outer outline of the mask ``person (h, w)`` (bool or 0/1).

    The outer contours of its regions (Suzuki & Abe's border following, ``cv2.findContours`` with
    ``RETR_EXTERNAL``), every pixel kept; empty (0, 2) for an empty mask.
    """
    import cv2

    cs, _ = cv2.findContours(np.ascontiguousarray(person, dtype=np.uint8), cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not cs:
        return np.zeros((0, 2))
    return np.concatenate([c.reshape(-1, 2) for c in cs]).astype(float)


def snap_to_outline(uv: np.ndarray, outline: np.ndarray, *, max_px: float) -> tuple[np.ndarray, np.ndarray]:
    """Move each point of ``uv (n, 2)`` to the nearest point of ``outline (m, 2)`` when it is within ``max_px``.

    The nearest point of a smooth curve lies along the curve's normal through
    that point, so this moves a point along the outline's normal and leaves
    the position along the outline as it was (to within the outline's pixel
    spacing).  Returns ``(snapped (n, 2), distance (n,))``: points farther
    than ``max_px`` (or any point, for an empty outline: distance inf) are
    returned unchanged.
    """
    from scipy.spatial import cKDTree

    uv = np.asarray(uv, float).reshape(-1, 2)
    if len(outline) == 0:
        return uv.copy(), np.full(len(uv), np.inf)
    dist, k = cKDTree(outline).query(uv)
    near = dist <= max_px
    return np.where(near[:, None], outline[k], uv), dist


def silhouette_proposals(photo: PhotoDetection, person: np.ndarray, lmap: mapping.LandmarkMap, *,
                         confidence: float, max_confidence: float = SILHOUETTE_MAX_CONFIDENCE,
                         max_px: float = SILHOUETTE_MAX_PX) -> dict:
    """Midline CPs of a turned photograph placed on the person's outline (issue 13: the face's silhouette).

    In a photograph turned far from frontal the face's midline (forehead,
    nose, chin, under the chin, throat) is the head's profile, the outline of
    the person against the backdrop; there the landmark model is least sure
    (its proposals 10-37 px off at 60 degrees, confidence < 0.2,
    benchmarks/results/detect.md) while the keyed outline
    (:func:`facelift.surgery.silhouette.foreground`) is exact across it.  So
    each detectable midline CP (``mapping.side == 0``) expected visible,
    whose model confidence is below ``max_confidence``, has its map position
    (gated or not) moved onto the outline along the outline's normal
    (:func:`snap_to_outline`) when it lies within ``max_px`` face widths of it;
    the error along the outline stays the model's.

    Returns CP -> ``(uv (2,), confidence, moved_px)``.
    """
    if not photo.found:
        return {}
    vis = mapping.visibility(photo.yaw_deg, lmap)
    mid = np.array([mapping.side(n) == 0 for n in lmap.names])
    todo = np.flatnonzero(mid & lmap.detectable & (vis >= 0.5) & (photo.confidence < max_confidence)
                          & np.isfinite(photo.uv).all(axis=1))
    if todo.size == 0:
        return {}
    snapped, dist = snap_to_outline(photo.uv[todo], outline_points(person), max_px=max_px * photo.face_width_px)
    return {lmap.names[i]: (snapped[k], float(confidence), float(dist[k]))
            for k, i in enumerate(todo) if dist[k] <= max_px * photo.face_width_px}


def silhouette_from_placement(case, points_2d: dict, photos: dict, persons: dict, *, confidence: float,
                              cps=None, max_px: float = SILHOUETTE_PLACEMENT_MAX_PX,
                              min_yaw_deg: float = SILHOUETTE_MIN_YAW_DEG) -> tuple[dict, list]:
    """Midline CPs placed from the other photographs, then moved onto the outline of the turned ones.

    The CPs are placed as the pipeline places them (``triangulate_case``:
    triangulated, one view + hull, or predicted) from ``points_2d``; each
    midline CP (``mapping.side == 0``) is projected into every photograph of
    ``persons`` (camera -> the person's mask) whose face is turned at least
    ``min_yaw_deg`` (``photos``: camera -> :class:`PhotoDetection`) and, when
    the projection lies within ``max_px`` face widths of the outline, moved
    onto it (:func:`snap_to_outline`).  In a turned photograph the profile's
    normal is nearly the frontal views' depth direction, the weak axis of a
    triangulation from near-frontal views or of a one-view placement, while
    the position along the profile comes from the sharper views.  Returns
    ``(points_2d with the proposals added (new dicts), [{camera, cp,
    confidence, moved_px}])``; a CP already proposed in that photograph keeps
    its proposal.  Measured not to lower ``run --auto``'s face error (docs/detect.md).
    """
    from facelift.surgery.pipeline import triangulate_case

    p2 = {v: {cp: np.asarray(uv, float) for cp, uv in p.items()} for v, p in points_2d.items()}
    tri = triangulate_case(dataclasses.replace(case, points_2d=p2))
    rows = [i for i, n in enumerate(tri.names) if (mapping.side(n) == 0 if cps is None else n in cps)]
    out = {v: dict(p) for v, p in points_2d.items()}
    added = []
    for v, person in persons.items():
        ph = photos.get(v)
        if ph is None or not ph.found or abs(ph.yaw_deg) < min_yaw_deg or not rows:
            continue
        cam = case.cameras[v]
        X = tri.X[rows]
        uv = cam.project(X)
        ok = (cam.depth(X) > 0) & cam.in_image(uv)
        snapped, dist = snap_to_outline(uv, outline_points(person), max_px=max_px * ph.face_width_px)
        for k in np.flatnonzero(ok & (dist <= max_px * ph.face_width_px)):
            cp = tri.names[rows[k]]
            if cp in out.get(v, {}):
                continue
            out.setdefault(v, {})[cp] = [round(float(snapped[k, 0]), 2), round(float(snapped[k, 1]), 2)]
            added.append({"camera": v, "cp": cp, "confidence": round(float(confidence), 3),
                          "moved_px": round(float(dist[k]), 2)})
    return out, added


def ears_from_outline(case, points_2d: dict, photos: dict, person, *, follow=None) -> tuple[dict, list]:
    """The ear CPs moved to the heights the frontal photograph's outline gives them (:mod:`facelift.detection.ears`).

    The most frontal photograph of ``photos`` (camera -> :class:`PhotoDetection`;
    ``|yaw|`` at most :data:`facelift.detection.ears.MAX_FRONTAL_YAW_DEG`) is
    read: ``person(camera)`` gives its keyed person mask ``(h, w)`` bool, or
    None (no usable backdrop: nothing is moved).  Each ear CP found there
    (:func:`facelift.detection.ears.ear_targets`) that the user clicked in no
    photograph is placed as the surgery places it (``triangulate_case`` on
    ``points_2d``), moved onto its row's plane
    (:func:`facelift.detection.ears.onto_row_plane`) and reprojected into
    every photograph that proposes it.  The jaw angles and the neck's sides
    the user did not click follow the ear CPs of their side in each
    photograph (:func:`facelift.detection.ears.follow_ears`; ``follow``: base
    -> fraction, default :data:`facelift.detection.ears.FOLLOW`, ``{}``: none).
    Returns ``(points_2d`` with the moved proposals (new dicts), ``[{camera,
    cp, moved_px, frontal}]``; a follower's entry also has ``follows: "ears"``).
    """
    from facelift.surgery.pipeline import triangulate_case

    from . import ears

    out = {v: dict(p) for v, p in points_2d.items()}
    got = _frontal_outline(case, photos, person)
    if got is None:
        return out, []
    front, mask, uv_of, clicked = got
    targets = {cp: t for cp, t in ears.ear_targets(mask, front, uv_of).items()
               if cp not in clicked and any(cp in p for p in out.values())}
    if not targets:
        return out, []
    p2 = {v: {cp: np.asarray(uv, float) for cp, uv in p.items()} for v, p in out.items()}
    tri = triangulate_case(dataclasses.replace(case, points_2d=p2))
    row = {n: i for i, n in enumerate(tri.names)}
    fcam = case.cameras[front.camera]
    moved = []
    for cp, t in targets.items():
        X = ears.onto_row_plane(tri.X[row[cp]][None], fcam, t)
        for v, p in out.items():
            if cp not in p:
                continue
            cam = case.cameras[v]
            uv = cam.project(X)
            if cam.depth(X)[0] <= 0 or not cam.in_image(uv)[0]:
                continue
            d = float(np.linalg.norm(uv[0] - np.asarray(p[cp], float)))
            p[cp] = [round(float(uv[0, 0]), 2), round(float(uv[0, 1]), 2)]
            moved.append({"camera": v, "cp": cp, "moved_px": round(d, 2), "frontal": front.camera})
    for v, p in out.items():  # the CPs below the ear follow it (ears.FOLLOW)
        for cp, uv in ears.follow_ears(points_2d.get(v, {}), p, follow=follow, skip=clicked).items():
            d = float(np.linalg.norm(uv - np.asarray(p[cp], float)))
            p[cp] = [round(float(uv[0]), 2), round(float(uv[1]), 2)]
            moved.append({"camera": v, "cp": cp, "moved_px": round(d, 2), "frontal": front.camera, "follows": "ears"})
    return out, moved


def _frontal_outline(case, photos: dict, person):
    """``(frontal detection, its keyed person mask, CP -> its proposal there, the CPs the user gave)`` for the
    outline rules (:func:`ears_from_outline`, :func:`forehead_from_outline`), or None without a frontal photograph
    (:func:`_frontal`) or its mask."""
    front = _frontal(photos)
    mask = None if front is None else person(front.camera)
    if mask is None:
        return None
    names = list(case.template.cp_names)
    uv_of = {n: front.uv[i] for i, n in enumerate(names) if i < len(front.uv) and np.isfinite(front.uv[i]).all()}
    clicked = {cp for p in case.points_2d.values() for cp in p} | set(case.points_3d)
    return front, mask, uv_of, clicked


def forehead_from_outline(case, points_2d: dict, photos: dict, person) -> tuple[dict, list]:
    """The forehead CPs moved to the heights the frontal photograph's outline gives them
    (:mod:`facelift.detection.forehead`).

    The most frontal photograph of ``photos`` (:func:`_frontal`) is read;
    ``person(camera)`` gives its keyed person mask or None (nothing moved).
    Each forehead CP that the user clicked in no photograph and that is
    proposed in the frontal photograph only has that proposal moved to its
    row (:func:`facelift.detection.forehead.forehead_rows`, the column kept).
    Returns ``(points_2d`` with the moved proposals (new dicts), ``[{camera,
    cp, moved_px}])``.
    """
    from . import forehead

    out = {v: dict(p) for v, p in points_2d.items()}
    got = _frontal_outline(case, photos, person)
    if got is None:
        return out, []
    front, mask, uv_of, clicked = got
    fp = out.get(front.camera, {})
    todo = {cp: fp[cp] for cp in forehead.FRACTION if cp in fp and cp not in clicked
            and not any(cp in p for v, p in out.items() if v != front.camera)}
    moved = []
    for cp, uv in forehead.forehead_rows(mask, uv_of, todo, front.face_width_px).items():
        d = float(np.linalg.norm(uv - np.asarray(fp[cp], float)))
        fp[cp] = [round(float(uv[0]), 2), round(float(uv[1]), 2)]
        moved.append({"camera": front.camera, "cp": cp, "moved_px": round(d, 2)})
    return out, moved


def _frontal(photos: dict):
    """The most frontal found photograph of ``photos`` if its face is turned at most ``ears.MAX_FRONTAL_YAW_DEG``."""
    from . import ears

    found = [ph for ph in photos.values() if ph.found and abs(ph.yaw_deg) <= ears.MAX_FRONTAL_YAW_DEG]
    return min(found, key=lambda ph: abs(ph.yaw_deg)) if found else None


def profile_from_outline(case, points_2d: dict, photos: dict, person) -> tuple[dict, list]:
    """3D positions of the profile CPs at the depth of the photographs' outlines (:mod:`facelift.detection.profile`).

    Each CP of :data:`facelift.detection.profile.GAP_MM` that the user did not
    click (nor give in ``points_3d``) is placed as the surgery places it
    (``triangulate_case`` on ``points_2d``); on the frontal photograph's ray
    through it (the most frontal of ``photos``, :func:`_frontal`) it is put
    at the entry into the keyed persons of the other photographs
    (``person(camera)``: mask or None; :func:`facelift.detection.profile.cone_entry`) taken at least
    :data:`facelift.detection.profile.MIN_ANGLE_DEG` round the face from the frontal one, plus the CP's gap.  Returns ``(CP -> (3,) position, [{cp, moved_mm, frontal}])``;
    a CP whose ray enters no photograph's outline within the search span is left out.
    """
    from facelift.surgery.pipeline import triangulate_case

    from . import profile

    front = _frontal(photos)
    if front is None:
        return {}, []
    clicked = {cp for p in case.points_2d.values() for cp in p} | set(case.points_3d)
    todo = [cp for cp in profile.GAP_MM if cp in case.template.cp_names and cp not in clicked
            and any(cp in p for p in points_2d.values())]
    if not todo:
        return {}, []
    p2 = {v: {cp: np.asarray(uv, float) for cp, uv in p.items()} for v, p in points_2d.items()}
    tri = triangulate_case(dataclasses.replace(case, points_2d=p2))
    row = {n: i for i, n in enumerate(tri.names)}
    C = case.cameras[front.camera].center
    X0 = np.mean([tri.X[row[cp]] for cp in todo], axis=0)
    views = [(case.cameras[v], m) for v in photos if v != front.camera and v in case.cameras
             and profile.turned_enough(X0, C, case.cameras[v].center) for m in [person(v)] if m is not None]
    if not views:
        return {}, []
    given, moved = {}, []
    for cp in todo:
        X = tri.X[row[cp]]
        d = (X - C) / np.linalg.norm(X - C)
        lam0 = float((X - C) @ d)
        lam = profile.cone_entry(C, d, lam0, views)
        if not np.isfinite(lam):
            continue
        lam += 1e-3 * profile.GAP_MM[cp]
        given[cp] = C + lam * d
        moved.append({"cp": cp, "moved_mm": round(1e3 * (lam - lam0), 2), "frontal": front.camera})
    return given, moved


def _shortfall(case, det: Detections, triangulate_confidence: float) -> str | None:
    """What :func:`facelift.io.case.placement_shortfall` says of ``det``'s proposals merged with the user's clicks
    (after :func:`unsure_to_one_view`, as ``auto_case`` keeps them), or None when they can place the mask."""
    from facelift.io.case import placement_shortfall

    pts = det.points_2d
    if triangulate_confidence > 0:
        pts, _ = unsure_to_one_view(pts, det.confidence, min_confidence=triangulate_confidence)
    merged, _, _ = merge_points(case.points_2d, pts)
    T = case.template
    nviews = np.array([sum(cp in p for p in merged.values()) for cp in T.cp_names])
    anchored = np.array([cp in case.points_3d for cp in T.cp_names]) | (nviews >= 2)
    return placement_shortfall(T.cp_positions(), anchored)


#: ``run --auto`` keeps a photograph in which no face is found if its keyed person covers this share of it
MIN_PERSON_SHARE = 0.01


def _persons(case, photos: dict | None):
    """camera -> the keyed person of its photograph (bool mask), or None when its backdrop cannot be keyed; cached."""
    from facelift.surgery.silhouette import foreground

    cache: dict = {}

    def person(v):
        if v not in cache:
            rgb = photos[v] if photos and v in photos else _read_photo(case.cameras[v])
            fg = foreground(rgb)
            cache[v] = fg.alpha >= 0.5 if fg.usable else None
        return cache[v]

    return person


def _ears_of_case(case, merged: dict, det: Detections, person, follow=None) -> tuple[dict, list]:
    """:func:`ears_from_outline` on ``merged`` with the keyed person of the case's photographs (``auto_case``)."""
    try:
        return ears_from_outline(case, merged, det.photos, person, follow=follow)
    except (TriangulationError, CaseError):  # too few CPs to place: the shortfall check of auto_case says so
        return merged, []


def _profile_of_case(case, merged: dict, det: Detections, person) -> tuple[dict, list]:
    """:func:`profile_from_outline` on ``merged`` (``auto_case``); ``({}, [])`` when the CPs cannot be placed."""
    try:
        return profile_from_outline(case, merged, det.photos, person)
    except (TriangulationError, CaseError):
        return {}, []


def ideal_photo(rgb: np.ndarray, cam, box=None) -> np.ndarray:
    """The photograph ``rgb (h, w, 3)`` of ``cam`` as a distortion-free camera with the same ``K`` would take it.

    Each ideal pixel ``p`` samples ``rgb`` bilinearly at ``K distort(K^-1 p)``
    (OpenCV's ``initUndistortRectifyMap`` + ``remap``, written with
    :func:`facelift.geometry.cameras.distort_normalized`); what falls outside
    the photograph is grey.  A camera without distortion gets ``rgb`` back
    (its ``box`` part).  ``box``: ``(x0, y0, x1, y1)``, only that part of the
    ideal image (the same pixels as the whole's).
    """
    import cv2

    if not cam.has_distortion:
        return rgb if box is None else rgb[box[1]:box[3], box[0]:box[2]]
    x0, y0, x1, y1 = (0, 0, rgb.shape[1], rgb.shape[0]) if box is None else box
    h, w = y1 - y0, x1 - x0
    v, u = np.mgrid[y0:y1, x0:x1]
    q = to_distorted_pixels(np.stack([u.ravel(), v.ravel()], axis=1).astype(float), cam)
    mx = q[:, 0].reshape(h, w).astype(np.float32)
    my = q[:, 1].reshape(h, w).astype(np.float32)
    return cv2.remap(np.ascontiguousarray(rgb), mx, my, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT,
                     borderValue=(128, 128, 128))


def _detect_through_lens(rgb, cam, lmap, *, max_expected_error) -> PhotoDetection:
    """:func:`detect_photo` on the ideal image of a distorted camera, proposals back in distorted pixels."""
    d = detect_photo(ideal_photo(rgb, cam), lmap, camera=cam.name, max_expected_error=max_expected_error)
    if not d.found or not cam.has_distortion:
        return d
    uv = to_distorted_pixels(d.uv, cam)
    return dataclasses.replace(d, uv=uv, proposed=d.proposed & cam.in_image(uv))


#: :func:`head_box`: the body's top this far down (metres) is the head and neck (a standing adult's crown to the
#: shoulders is 0.25-0.30 m)
HEAD_CROP_DEPTH_M = 0.32
#: :func:`head_box`: the square crop's side as a multiple of the head region's projected size
HEAD_CROP_MARGIN = 1.4
#: :func:`head_box`: no crop when it would hold more than this share of the photograph (the whole photograph, where
#: the model found nothing, is the same picture)
HEAD_CROP_MAX_SHARE = 0.5


#: :func:`head_box`: only the body's vertices this close (metres) to its vertical axis (the vertices' median) are
#: the head's candidates: hands raised above the head are further out (the face's CPs are 0.07-0.15 m from it on
#: trial 15's and 16's captures, the nodded and leaning ones included)
HEAD_CROP_AXIS_M = 0.2
#: :func:`detect_case` tries the head crop's window this far (metres) below the top of those vertices, in turn,
#: until the model finds a face: hands held above the head put the top window on them
HEAD_CROP_DROPS_M = (0.0, 0.25, 0.5)


def head_box(body_V: np.ndarray, up, cam, *, depth: float = HEAD_CROP_DEPTH_M, margin: float = HEAD_CROP_MARGIN,
             max_share: float = HEAD_CROP_MAX_SHARE, axis_radius: float = HEAD_CROP_AXIS_M,
             drop: float = 0.0) -> tuple | None:
    """``(x0, y0, x1, y1)``: a square of ``cam``'s ideal (distortion-free) image holding the body's head, or None.

    The head is the top ``depth`` metres along ``up`` (a visual hull's crown down to the shoulders; starting
    ``drop`` metres below the top) of the body's vertices within ``axis_radius`` of its vertical axis (through
    their median: arms held out are not the head),
    projected through ``cam``'s pinhole; the square is ``margin`` times the projection's larger side round its
    centre, clipped to the image.  None: no ``up``, the head behind the camera or outside the photograph, a crop
    under 32 pixels, or one holding more than ``max_share`` of the photograph (nothing to gain over the whole).
    Used when the landmark model finds no face in a whole photograph: full-body studio cameras see a face of
    150 px in a 3000 x 4000 photograph, too small a share of the picture for the model's face detector (trial 16).
    """
    from facelift.geometry.cameras import Camera

    if up is None:
        return None
    V = np.asarray(body_V, float)
    up = np.asarray(up, float) / np.linalg.norm(up)
    h = V @ up
    d = V - np.median(V, axis=0)
    d -= np.outer(d @ up, up)
    near = np.einsum("ij,ij->i", d, d) <= axis_radius ** 2
    V, h = V[near], h[near]
    if not len(V):
        return None
    X = V[(h >= h.max() - drop - depth) & (h <= h.max() - drop)]
    pin = Camera(cam.name, cam.K, cam.R, cam.t, cam.width, cam.height)
    X = X[pin.depth(X) > 1e-6]
    if not len(X):
        return None
    uv = pin.project(X)
    lo, hi = uv.min(axis=0), uv.max(axis=0)
    c, side = 0.5 * (lo + hi), margin * float((hi - lo).max())
    x0, y0 = np.floor(c - side / 2).astype(int)
    x1, y1 = np.ceil(c + side / 2).astype(int)
    x0, y0, x1, y1 = max(x0, 0), max(y0, 0), min(x1, cam.width), min(y1, cam.height)
    if x1 - x0 < 32 or y1 - y0 < 32 or (x1 - x0) * (y1 - y0) > max_share * cam.width * cam.height:
        return None
    return int(x0), int(y0), int(x1), int(y1)


def _detect_in_head_box(rgb, cam, lmap, box, *, undistort: bool, max_expected_error) -> PhotoDetection:
    """:func:`detect_photo` on the head crop ``box`` of ``rgb`` (its ideal image when ``undistort`` and the camera
    has distortion), the proposals back in the photograph's own pixels."""
    x0, y0, x1, y1 = box
    lensed = undistort and cam.has_distortion
    crop = ideal_photo(rgb, cam, box) if lensed else rgb[y0:y1, x0:x1]  # the box's part only
    d = detect_photo(np.ascontiguousarray(crop), lmap, camera=cam.name, max_expected_error=max_expected_error)
    if not d.found:
        return d
    uv = d.uv + np.array([x0, y0], float)
    if lensed:
        uv = to_distorted_pixels(uv, cam)
    return dataclasses.replace(d, uv=uv, proposed=d.proposed & cam.in_image(uv), crop=tuple(box))


#: :func:`head_ups`: the body's long axis is its up when the cameras' up is within this angle (degrees) of it
HEAD_UP_AGREE_DEG = 30.0


def head_ups(case) -> list:
    """The ups :func:`head_box` tries, in order: the case's ``up``; else the body's long axis (its vertices'
    principal direction, when it is at least twice the next: a standing person) signed by the cameras' up
    (:func:`facelift.surgery.pipeline.cameras_up`) when they agree within :data:`HEAD_UP_AGREE_DEG`, both of its
    ends when they do not (portrait photographs calibrated on sideways pixels: the cameras' up is horizontal);
    else the cameras' up; ``[]`` when there is none."""
    from facelift.surgery.pipeline import cameras_up

    if getattr(case, "up", None) is not None:
        return [np.asarray(case.up, float)]
    cam_up = cameras_up(case.cameras)
    V = np.asarray(case.body.V, float)
    w, E = np.linalg.eigh(np.cov((V[:: max(1, len(V) // 20000)] - V.mean(0)).T))
    if w[2] < 4 * w[1]:  # (variances: the long side at least twice the next)
        return [] if cam_up is None else [cam_up]
    axis = E[:, 2]
    if cam_up is not None and abs(float(axis @ cam_up)) >= np.cos(np.radians(HEAD_UP_AGREE_DEG)):
        return [axis * np.sign(axis @ cam_up)]
    return [axis, -axis]


def best_views(points: dict, confidence: dict, *, relative: float) -> tuple[dict, list]:
    """Keep, per CP, the views whose confidence is at least ``relative`` times the CP's best (two at least).

    A CP seen sharply in two photographs gains nothing from a third, far
    worse one: triangulation weighs every view alike (the least-squares
    estimate of H&Z 12.5 assumes equal noise), so a view with several times
    the expected error of the others only pulls the point off.  Returns the
    kept points (new dicts) and ``[{camera, cp, confidence}]`` of the views
    dropped (reported with the low-confidence ones).
    """
    pts = {v: dict(p) for v, p in points.items()}
    if relative <= 0:
        return pts, []
    by_cp = _proposals_by_cp(pts, confidence)
    dropped = []
    for cp, cv in by_cp.items():
        cv.sort(reverse=True)
        best = cv[0][0]
        for k, (c, v) in enumerate(cv):
            if k >= 2 and c < relative * best:
                del pts[v][cp]
                dropped.append({"camera": v, "cp": cp, "confidence": c})
    return pts, dropped


def _read_photo(cam) -> np.ndarray:
    from PIL import Image

    with Image.open(cam.image) as im:
        return np.asarray(im.convert("RGB"))


def detect_case(case, *, min_confidence: float = 0.0, max_reprojection_px: float = MAX_REPROJECTION_PX,
                max_expected_error: float = mapping.MAX_MEDIAN_ERROR, photos: dict | None = None,
                undistort: bool = True, relative_confidence: float = 0.0,
                reprojection_scale: float = 0.0, min_runs: int = 1, reproject: bool = True,
                max_yaw_deg: float = float("inf"), silhouette_confidence: float = 0.0,
                silhouette_min_yaw_deg: float = SILHOUETTE_MIN_YAW_DEG) -> Detections:
    """Detect the CPs of ``case`` (a loaded :class:`~facelift.io.case.Case`) in every photograph it names.

    ``photos`` (camera -> RGB array) overrides reading ``cameras.*.image``.
    ``undistort`` (default): photographs of cameras with lens distortion are
    detected on their ideal image (module docstring); ``False`` runs the model
    on the photograph as it is (measured against it in benchmarks/results/detect.md).
    ``relative_confidence``: see :func:`best_views` (0: every view kept).
    ``reprojection_scale``: a proposal is dropped by the multi-view check when
    its reprojection error exceeds ``max(max_reprojection_px, reprojection_scale
    * expected_px)``, its own expected error (the map's held-out median at that
    yaw) scaled; 0: the fixed ``max_reprojection_px`` for every proposal.
    ``min_runs`` (1 or 2): a photograph whose face only one of the two model
    runs finds (the photo or its mirror; it happens at 60 degrees) proposes
    nothing with ``min_runs=2`` (its proposals are 13-23 px off, median;
    ``run --auto`` uses 2, ``detect`` and the annotation page 1).
    ``reproject`` (default): CPs triangulated from the other photographs are
    proposed where the model gave none or a less confident proposal
    (:func:`reproject_missing`; flagged ``reprojected``; ``min_confidence``
    applies to them too: one below it is not proposed, and a proposal it would
    have replaced was less confident still, so not proposed either);
    ``run --auto`` does not ask (they add nothing to a triangulation).
    ``max_yaw_deg``: a photograph whose face is turned more than this from
    it (``|yaw|``, read from the landmarks) proposes nothing and is flagged
    ``turned`` (``run --auto``: :data:`AUTO_MAX_YAW_DEG`).
    ``silhouette_confidence`` > 0: in photographs whose face is turned at least
    ``silhouette_min_yaw_deg`` (a ``turned`` one included), the unsure midline CPs
    are proposed on the person's outline (:func:`silhouette_proposals`, backdrop
    keyed by :func:`facelift.surgery.silhouette.foreground`; a photograph whose
    backdrop cannot be keyed gets none) with this confidence, flagged
    ``silhouette``; 0 (default): none.

    Raises
    ------
    CaseError
        No camera has a photograph.
    TemplateError
        The case's template has no landmark map.
    """
    if not 0.0 <= min_confidence <= 1.0:
        raise InputError(f"--min-confidence {min_confidence:g}: must be between 0 and 1")
    lmap = mapping.load_map(case.template)
    cams = {n: c for n, c in case.cameras.items() if (photos and n in photos) or c.image}
    if not cams:
        raise CaseError(f"{case.path.name}: cameras: no camera has an image to detect CPs in")
    names = lmap.names
    dets, pts, conf, low, snapped = {}, {}, {}, [], []
    ups = None  # the ups a head crop is tried along (head_ups), read once if a photograph needs one
    for n, cam in cams.items():
        rgb = photos[n] if photos and n in photos else _read_photo(cam)
        if undistort:
            d = _detect_through_lens(rgb, cam, lmap, max_expected_error=max_expected_error)
        else:
            d = detect_photo(rgb, lmap, camera=n, max_expected_error=max_expected_error)
        if not d.found and getattr(case, "body", None) is not None:  # a full-body view: try the head's crop
            if ups is None:
                ups = head_ups(case)
            for up, drop in ((u, k) for u in ups for k in HEAD_CROP_DROPS_M):
                box = head_box(case.body.V, up, cam, drop=drop)
                if box is not None:
                    d = _detect_in_head_box(rgb, cam, lmap, box, undistort=undistort,
                                            max_expected_error=max_expected_error)
                    if d.found:
                        break
        dets[n] = d
        pts[n], conf[n] = {}, {}
        if not d.found or d.runs < min_runs:
            continue
        turned = abs(d.yaw_deg) > max_yaw_deg
        snap = {}
        if silhouette_confidence > 0 and abs(d.yaw_deg) >= silhouette_min_yaw_deg:
            from facelift.surgery.silhouette import foreground

            fg = foreground(rgb)
            if fg.usable:
                snap = silhouette_proposals(d, fg.alpha >= 0.5, lmap, confidence=silhouette_confidence)
        for cp, (uv, c, moved) in snap.items():
            pts[n][cp] = [round(float(uv[0]), 2), round(float(uv[1]), 2)]
            conf[n][cp] = round(c, 3)
            snapped.append({"camera": n, "cp": cp, "confidence": round(c, 3), "moved_px": round(moved, 2)})
        if turned:
            continue
        for i in np.flatnonzero(d.proposed):
            if names[i] in snap:
                continue
            c = float(d.confidence[i])
            if c < min_confidence:
                low.append({"camera": n, "cp": names[i], "confidence": round(c, 3)})
                continue
            pts[n][names[i]] = [round(float(d.uv[i, 0]), 2), round(float(d.uv[i, 1]), 2)]
            conf[n][names[i]] = round(c, 3)
    pts, weaker = best_views(pts, conf, relative=relative_confidence)
    low += weaker
    limits = None
    if reprojection_scale > 0:  # a threshold that grows with the map's expected error of each proposal
        limits = {v: {cp: max(max_reprojection_px, reprojection_scale * float(dets[v].expected_px[names.index(cp)]))
                      for cp in p} for v, p in pts.items()}
    kept, outliers = consistent_views({n: case.cameras[n] for n in cams}, pts, conf,
                                      max_reprojection_px=max_reprojection_px, limits=limits)
    conf = {v: {cp: conf[v][cp] for cp in kept[v]} for v in kept}
    reprojected = []
    if reproject:
        used = {n: d for n, d in dets.items() if d.runs >= min_runs and abs(d.yaw_deg) <= max_yaw_deg}  # a photograph left out gets none either
        kept, conf, reprojected = reproject_missing({n: case.cameras[n] for n in cams}, kept, conf, used, lmap,
                                                    max_reprojection_px=max_reprojection_px)
        for r in [r for r in reprojected if r["confidence"] < min_confidence]:  # never a replacement (see above)
            del kept[r["camera"]][r["cp"]], conf[r["camera"]][r["cp"]]
            low.append({k: r[k] for k in ("camera", "cp", "confidence")})
        reprojected = [r for r in reprojected if r["confidence"] >= min_confidence]
    anywhere = {cp for p in kept.values() for cp in p}
    return Detections(points_2d=kept, confidence=conf, photos=dets,
                      no_face=tuple(n for n, d in dets.items() if not d.found),
                      left_to_placement=tuple(n for n in names if n not in anywhere),
                      outliers=outliers, low_confidence=low,
                      one_run=tuple(n for n, d in dets.items() if d.found and d.runs < min_runs),
                      turned=tuple(n for n, d in dets.items() if d.found and d.runs >= min_runs
                                   and abs(d.yaw_deg) > max_yaw_deg),
                      reprojected=reprojected,
                      silhouette=[r for r in snapped if r["cp"] in kept.get(r["camera"], {})],
                      head_crop={n: list(d.crop) for n, d in dets.items() if d.found and d.crop})


def merge_points(clicks: dict, detected: dict, *, overwrite: bool = False) -> tuple[dict, int, int]:
    """The user's ``clicks`` with ``detected`` added (camera -> {CP -> [u, v]}); a user's click wins unless
    ``overwrite``.  Returns ``(merged, n_written, n_kept_clicks)``: the detections written into ``merged`` (new
    CPs, and with ``overwrite`` those replacing a click) and the user's clicks left as they were, all of them, not
    only those a detection met (new dicts; the inputs are not changed)."""
    merged = {v: {cp: list(map(float, uv)) for cp, uv in p.items()} for v, p in clicks.items()}
    total = sum(len(p) for p in clicks.values())
    added = replaced = 0
    for v, p in detected.items():
        dst = merged.setdefault(v, {})
        for cp, uv in p.items():
            if cp in dst and not overwrite:
                continue
            replaced += cp in dst
            dst[cp] = [float(uv[0]), float(uv[1])]
            added += 1
    return merged, added, total - replaced


def write_points(case_path, points_2d: dict, *, sd_px: Mapping[str, Mapping[str, float]] | None = None
                 ) -> tuple[Path, Path]:
    """Replace ``points_2d`` in the case file, atomically, keeping the previous file as ``<case>.bak``.

    Every other field is kept as it was (key order included), but for ``points_2d_sd_px`` (camera -> {CP -> per-axis
    pixel sd} of the detected points, what :func:`facelift.surgery.triangulate.place_cps` weighs them with, as
    ``run --auto`` does: :func:`auto_case`): ``sd_px`` is added to it (the detections written now), and an entry
    whose point is gone or was moved (a user's correction, the annotation page's save) is dropped, so a click never
    keeps a detection's sd (:func:`kept_sd_px`).  Returns ``(case, backup)``.
    """
    from facelift.io.atomic import atomic_write_bytes, atomic_write_json

    path = Path(case_path)
    old = path.read_bytes()
    doc = json.loads(old)
    sd = kept_sd_px(doc.get("points_2d") or {}, points_2d, doc.get("points_2d_sd_px"), sd_px)
    doc["points_2d"] = points_2d
    if sd:
        doc["points_2d_sd_px"] = sd
    else:
        doc.pop("points_2d_sd_px", None)
    backup = path.with_name(path.name + ".bak")
    atomic_write_bytes(backup, old)
    atomic_write_json(path, doc)
    return path, backup


def kept_sd_px(old_points: Mapping, new_points: Mapping, old_sd, new_sd) -> dict:
    """camera -> {CP -> sd}: the detections' pixel sd a case keeps when its ``points_2d`` go from ``old_points`` to
    ``new_points``: ``new_sd`` (the detections written now), and of ``old_sd`` the entries whose point is still
    there, at the same pixel (else it was moved or deleted: a click now, or nothing); non-numeric or non-positive
    values are dropped.  Pure; the inputs are not changed."""
    def num(x):
        try:
            x = float(x)
        except (TypeError, ValueError):
            return None
        return x if np.isfinite(x) and x > 0 else None

    out: dict = {}
    for v, cps in (old_sd or {}).items() if isinstance(old_sd, Mapping) else ():
        for cp, x in (cps or {}).items() if isinstance(cps, Mapping) else ():
            a, b = (old_points.get(v) or {}).get(cp), (new_points.get(v) or {}).get(cp)
            if num(x) is not None and a is not None and b is not None and np.allclose(
                    np.asarray(a, float), np.asarray(b, float), rtol=0.0, atol=1e-9):
                out.setdefault(v, {})[cp] = num(x)
    for v, cps in (new_sd or {}).items():
        for cp, x in cps.items():
            if num(x) is not None and cp in (new_points.get(v) or {}):
                out.setdefault(v, {})[cp] = num(x)
    return {v: dict(sorted(c.items())) for v, c in sorted(out.items()) if c}


def written_sd_px(det, names, clicks: Mapping, *, overwrite: bool = False) -> dict:
    """camera -> {CP -> per-axis pixel sd} of the detections :func:`merge_points` writes over ``clicks`` (all with
    ``overwrite``, else those the user did not click): :func:`detected_sd_px` of them, what ``detect --write`` keeps
    in the case (``points_2d_sd_px``) so that a later ``run`` weighs them as ``run --auto`` does."""
    written = {v: [cp for cp in p if overwrite or cp not in (clicks.get(v) or {})] for v, p in det.points_2d.items()}
    return detected_sd_px(det, names, written)


def auto_case(case, *, min_confidence: float = 0.0, max_reprojection_px: float = MAX_REPROJECTION_PX,
              max_expected_error: float = mapping.MAX_MEDIAN_ERROR, photos: dict | None = None,
              undistort: bool = True, relative_confidence: float = 0.0, reprojection_scale: float = 0.0,
              min_runs: int = AUTO_MIN_RUNS, max_yaw_deg: float = AUTO_MAX_YAW_DEG,
              triangulate_confidence: float = AUTO_TRIANGULATE_CONFIDENCE,
              silhouette_confidence: float = AUTO_SILHOUETTE_CONFIDENCE, silhouette_placement: float = 0.0,
              silhouette_cps=None, silhouette_max_px: float = SILHOUETTE_PLACEMENT_MAX_PX,
              ear_outline: bool = AUTO_EAR_OUTLINE, profile_outline: bool = AUTO_PROFILE_OUTLINE,
              ear_follow: bool = AUTO_EAR_FOLLOW, forehead_outline: bool = AUTO_FOREHEAD_OUTLINE,
              convex_level_cps: Sequence[str] = AUTO_CONVEX_LEVEL_CPS, stereo_reach: float = AUTO_STEREO_REACH,
              stereo_free: bool = AUTO_STEREO_FREE):
    """``case`` with its CPs detected (``facelift run --auto``): the user's clicks, plus every detection.

    A click the user made wins over a detection.  Returns ``(case, detections)``.
    Photographs whose face only one model run finds are left out (``min_runs``, :func:`detect_case`), and so
    are those whose face is turned more than ``max_yaw_deg`` from them (flagged ``turned``), unless fewer than
    two photographs would be left, or the CPs the others show in two photographs or more could not place the mask
    (:func:`facelift.io.case.placement_shortfall`): then every photograph is used, and if that is still short,
    the one-run photographs too (``min_runs=1``).  Measured (benchmarks/results/detect.md): the
    model's 60-degree proposals are about twice as far off as the 30-degree ones, and triangulation weighs
    every view alike, so they pull the CPs off; without them a CP seen in one photograph within the limit is
    placed from it and the visual hull (``place_cps``).  A CP with fewer than two proposals of confidence
    ``triangulate_confidence`` or more keeps only its most confident one (:func:`unsure_to_one_view`, flagged
    ``one_view``; 0 keeps every proposal).  In photographs turned at least :data:`SILHOUETTE_MIN_YAW_DEG`
    (those left out included) the unsure midline CPs are proposed on the person's outline with confidence
    ``silhouette_confidence`` (:func:`detect_case`, flagged ``silhouette``; 0: none).  ``silhouette_placement``
    > 0: the midline CPs (or ``silhouette_cps``) placed from the other photographs are proposed, with this
    confidence, on the outline of the turned photographs where their projection lies within ``silhouette_max_px``
    face widths of it (:func:`silhouette_from_placement`, flagged ``silhouette``).  Both are off by default: on
    seeds 0-4 neither made the face error smaller (benchmarks/results/detect.md, docs/detect.md).
    ``ear_outline``: the tragi and ear lobes the user did not click are moved to the heights the frontal
    photograph's outline gives them (:func:`ears_from_outline`, flagged ``ears``); ``ear_follow``: the jaw angles
    and the neck's sides follow them (:func:`facelift.detection.ears.follow_ears`).  ``forehead_outline``: the
    forehead CPs the user did not click, proposed in the frontal photograph alone, are moved to the heights of the
    head's outline there (:func:`forehead_from_outline`, flagged ``forehead``).  ``profile_outline``: the
    nose tip, subnasale, lips and chin the user did not click are given (``points_3d``, their proposals dropped)
    at the depth along the frontal ray where it enters the other photographs' outlines
    (:func:`profile_from_outline`, flagged ``profile``).  ``convex_level_cps``: those of these CPs the user clicked
    nowhere, when placed from one photograph, are put on their ray at the visual hull's convex level
    (``case.raw["one_view_convex_level"]``, :func:`facelift.surgery.pipeline.triangulate_case`), not at the
    template's prediction (:data:`AUTO_CONVEX_LEVEL_CPS`; ``()``: none).  ``stereo_reach``: when any CP was detected,
    the stereo refinement searches and moves the mask this far (metres; ``case.raw["stereo_reach_m"]``; 0: its default,
    4 mm); ``stereo_free``: the interior CPs detected (none the user clicked) are not held there
    (``case.raw["stereo_free_cps"]``, :func:`stereo_free_cps`).

    Raises
    ------
    CaseError
        One line: no face found in any photograph, or the CPs the detections cannot place the mask without
        (:func:`facelift.io.case.placement_shortfall`; it names the photograph with the fewest). A photograph
        without a face, with others that place the mask, is warned of and kept.
    """
    import dataclasses

    from facelift.io.case import placement_shortfall

    det = detect_case(case, min_confidence=min_confidence, max_reprojection_px=max_reprojection_px,
                      max_expected_error=max_expected_error, photos=photos, undistort=undistort,
                      relative_confidence=relative_confidence, reprojection_scale=reprojection_scale,
                      min_runs=min_runs, reproject=False, max_yaw_deg=max_yaw_deg,
                      silhouette_confidence=silhouette_confidence)
    if det.turned and (sum(1 for v, p in det.points_2d.items() if p and v not in det.turned) < 2
                       or _shortfall(case, det, triangulate_confidence) is not None):  # too few left: every photograph
        det = detect_case(case, min_confidence=min_confidence, max_reprojection_px=max_reprojection_px,
                          max_expected_error=max_expected_error, photos=photos, undistort=undistort,
                          relative_confidence=relative_confidence, reprojection_scale=reprojection_scale,
                          min_runs=min_runs, reproject=False, silhouette_confidence=silhouette_confidence)
    if det.one_run and _shortfall(case, det, triangulate_confidence) is not None:  # still short: one-run photographs too
        det = detect_case(case, min_confidence=min_confidence, max_reprojection_px=max_reprojection_px,
                          max_expected_error=max_expected_error, photos=photos, undistort=undistort,
                          relative_confidence=relative_confidence, reprojection_scale=reprojection_scale,
                          min_runs=1, reproject=False, silhouette_confidence=silhouette_confidence)
    label = case.path.name
    # a photograph without a face found (turned past the landmark model, 75 degrees) proposes no CP but stays in
    # the case: its outline still serves the profile, the silhouette fit and the neck band; the run stops only
    # if the others cannot place the mask (below)
    faceless = [n for n in det.no_face if not case.points_2d.get(n)]
    person = _persons(case, photos)
    for n in faceless:
        img = Path(case.cameras[n].image).name if case.cameras[n].image else "(no image)"
        p = person(n) if case.cameras[n].image else None
        if p is None or p.mean() < MIN_PERSON_SHARE or len(faceless) == len(det.photos):
            # no person keyed in it either (a blank or wrong photograph), or no face anywhere: not a turned head
            raise CaseError(f"{label}: cameras.{n}.image '{img}': no face found, so none of its CPs "
                            f"({len(case.template.cp_names)}) can be detected; click them or drop the camera")
        warnings.warn(f"{label}: cameras.{n}.image '{img}': no face found (a head turned past the landmark model?); "
                      "its CPs come from the other photographs, its outline still serves the silhouette fit and "
                      "the profile")
    if triangulate_confidence > 0:
        kept, one = unsure_to_one_view(det.points_2d, det.confidence, min_confidence=triangulate_confidence)
        det = dataclasses.replace(det, points_2d=kept, one_view=one,
                                  confidence={v: {cp: det.confidence[v][cp] for cp in p} for v, p in kept.items()})
    merged, _, _ = merge_points(case.points_2d, det.points_2d)
    if ear_outline:
        merged, moved = _ears_of_case(case, merged, det, person, None if ear_follow else {})
        det = dataclasses.replace(det, ears=moved)
    if forehead_outline:
        merged, moved = forehead_from_outline(case, merged, det.photos, person)
        det = dataclasses.replace(det, forehead=moved)
    given = {}
    if profile_outline:
        given, prof = _profile_of_case(case, merged, det, person)
        det = dataclasses.replace(det, profile=prof)
        merged = {v: {cp: uv for cp, uv in p.items() if cp not in given} for v, p in merged.items()}
    if silhouette_placement > 0:
        from facelift.surgery.silhouette import foreground

        persons = {}
        for v, ph in det.photos.items():
            if ph.found and abs(ph.yaw_deg) >= SILHOUETTE_MIN_YAW_DEG:
                rgb = photos[v] if photos and v in photos else _read_photo(case.cameras[v])
                fg = foreground(rgb)
                if fg.usable:
                    persons[v] = fg.alpha >= 0.5
        try:
            merged, extra = silhouette_from_placement(case, merged, det.photos, persons, cps=silhouette_cps,
                                                      max_px=silhouette_max_px, confidence=silhouette_placement)
        except (TriangulationError, CaseError):  # too few CPs to place: the shortfall below says so
            extra = []
        det = dataclasses.replace(det, silhouette=det.silhouette + extra)
    p2 = {v: {cp: np.asarray(uv, float) for cp, uv in p.items()} for v, p in merged.items()}
    T = case.template
    nviews = np.array([sum(cp in p for p in p2.values()) for cp in T.cp_names])
    anchored = np.array([cp in case.points_3d or cp in given for cp in T.cp_names]) | (nviews >= 2)
    short = placement_shortfall(T.cp_positions(), anchored)
    if short is not None:
        few = [f"{cp} ({k})" for cp, k, a in zip(T.cp_names, nviews, anchored) if not a]
        worst = min(det.photos.values(), key=lambda d: int(d.proposed.sum()) if d.found else -1)
        more = f", ... ({len(few)} in all)" if len(few) > 8 else ""
        raise CaseError(f"{label}: detection: {short}; photograph '{worst.camera}' has the fewest detections; "
                        f"CPs in fewer than two photographs: {', '.join(few[:8])}{more}")
    points_3d = {**case.points_3d, **{cp: np.asarray(X, float) for cp, X in given.items()}}
    raw = dict(case.raw) if isinstance(case.raw, dict) else {}
    if given:  # the report tells them apart from the user's own points_3d (pipeline.cp_sources)
        raw["points_3d_sources"] = {**raw.get("points_3d_sources", {}), **{cp: "profile" for cp in given}}
    # and the photo figures the detected CPs from the user's clicks (viz.report._photos_of)
    raw["points_2d_detected"] = {v: sorted(cp for cp in p if cp not in (case.points_2d.get(v) or {}))
                                 for v, p in p2.items()}
    # the detections' per-axis pixel sd, from the landmark map's held-out median error (place_cps' sigma_mm)
    raw["points_2d_sd_px"] = detected_sd_px(det, T.cp_names, raw["points_2d_detected"])
    level = [cp for cp in convex_level_cps if not any(cp in (p or {}) for p in case.points_2d.values())]
    if level:
        raw["one_view_convex_level"] = level
    detected = sorted({cp for cps in raw["points_2d_detected"].values() for cp in cps} | set(given))
    if detected and stereo_reach > 0:
        raw["stereo_reach_m"] = float(stereo_reach)
    free = stereo_free_cps(T, detected, case.points_2d, case.points_3d) if stereo_free else []
    if free:
        raw["stereo_free_cps"] = free
    return dataclasses.replace(case, points_2d=p2, points_3d=points_3d, raw=raw), det


def stereo_free_cps(template, detected: Sequence[str], clicks: Mapping, points_3d: Mapping) -> list:
    """The ``detected`` CPs the stereo refinement of ``run --auto`` does not hold: the template's interior ones (not
    :attr:`cp_external`: the seam's CPs stay held by the mask's border) that the user clicked in no photograph and
    gave no ``points_3d``; template CP order."""
    mine = {cp for p in clicks.values() for cp in (p or {})} | set(points_3d)
    det = set(detected)
    return [n for n, ext in zip(template.cp_names, template.cp_external) if n in det and not ext and n not in mine]


def detected_sd_px(det, names, detected: Mapping[str, Sequence[str]]) -> dict:
    """camera -> {CP -> per-axis pixel sd} of the ``detected`` CPs: the photograph's expected error
    (:attr:`PhotoDetection.expected_px`, the landmark map's held-out median at its yaw) over
    :data:`facelift.surgery.triangulate.MEDIAN_TO_SD_2D` (a 2D normal's median radius per sd); CPs without a
    finite expected error are left out (:func:`facelift.surgery.triangulate.place_cps` then uses the click noise)."""
    from facelift.surgery.triangulate import MEDIAN_TO_SD_2D

    row = {n: i for i, n in enumerate(names)}
    out = {}
    for v, cps in detected.items():
        ph = det.photos.get(v)
        e = np.asarray(ph.expected_px, float) if ph is not None else np.zeros(0)
        out[v] = {cp: float(e[row[cp]]) / MEDIAN_TO_SD_2D for cp in cps
                  if row.get(cp, len(e)) < len(e) and np.isfinite(e[row[cp]]) and e[row[cp]] > 0}
    return out
