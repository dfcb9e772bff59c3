"""The ears' height from the head's outline in the frontal photograph (issue 13: the external loop's CPs).

The landmark model has no point on the ear, so ``run --auto`` places the
tragi and ear lobes from one 30-degree photograph, with errors of 15-20 px
that are mostly vertical and shared by every way of guessing them from the
face (the map, the CP shape prior: correlation 0.85-0.9 on the tuning seeds,
benchmarks/results/detect.md).  In a frontal photograph, though, both ears
stand out of the head's outline against the backdrop (the keyed person,
:func:`facelift.surgery.silhouette.foreground`): going down the outline on
one side, it steps out where the ear begins and back in below the lobe.
Those two rows measure the ear's vertical extent in the photograph, which
no landmark sees.  This module reads them and moves the ear CPs' 3D
placement to the heights they imply (the same idea as the silhouette
stage's: the outline is exact where the model is blind; Laurentini 1994 for
the outline as a constraint on the person).

Rules (per side; the rows are image rows of the frontal photograph):

* the outline's extent ``e(y)``: how far out from the face's centre column
  the outermost person pixel of row ``y`` lies, over a band from above the
  eyes to the mouth (:func:`outline_extent`);
* the ear's bottom ``y_b``: the row before the steepest inward step of
  ``e`` going down; its top ``y_t``: the row before the steepest outward
  step above it (:func:`ear_rows`); both steps at least
  :data:`MIN_STEP` face widths, the ear between :data:`EAR_LENGTH` face
  widths long, or the side is left alone;
* each ear CP lies at the fraction :data:`CP_FRACTION` of the way down
  from the top to the bottom: the ear lobe at 0.97, the tragus at 0.29 (the
  means of the true CPs' rows in the frontal photographs of the tuning
  seeds 0-4, both sides: 0.91-1.01 and 0.23-0.34 per subject);
* a CP placed at ``X`` (as the pipeline places it: triangulated, or one view
  and the hull) is moved along the frontal camera's image-down axis ``e``
  onto the plane through the camera centre ``C`` that projects to its row,
  ``n . (X + s e - C) = 0`` with ``n = R^T (0, 1, -y_n)`` (``y_n``: the
  row's normalised coordinate, distortion removed), and reprojected into the
  photographs that propose it (:func:`onto_row_plane`); the surgery then
  places it on the new ray, on the skin.

The CPs below the ear that the model also places from a 30-degree
photograph share its vertical error there (the jaw angle and the neck's
side: correlation 0.80 and 0.93 with the ear CPs' mean vertical error on the
tuning seeds 0-4, both sides), so their proposals follow the ear CPs of
their side in each photograph by a fraction of the ear CPs' mean move
(:data:`FOLLOW`, :func:`follow_ears`; least squares on those seeds: 0.54 for
the jaw angle, 0.78 for the neck, both taken as 0.5; the temples and the jaw,
correlation 0.24 and 0.50, are left alone).
"""

from __future__ import annotations

import numpy as np

__all__ = ["outline_extent", "ear_rows", "row_plane", "onto_row_plane", "ear_targets", "MIN_STEP", "EAR_LENGTH",
           "CP_FRACTION", "MAX_FRONTAL_YAW_DEG", "FOLLOW", "EAR_BASES", "follow_ears"]

#: the ear's steps out of and back into the outline are at least this many face widths (one row to the next)
MIN_STEP = 0.01
#: the ear's length, top to bottom row, in face widths (outside: no ear read on that side)
EAR_LENGTH = (0.2, 0.6)
#: where each ear CP lies between the ear's top (0) and bottom (1) row in the frontal photograph
CP_FRACTION = {"ear_lobe": 0.97, "tragus": 0.29}
#: CPs that follow the ear CPs of their side: the fraction of the ear CPs' mean move their proposals make
FOLLOW = {"jaw_angle": 0.5, "neck": 0.5}
#: the ear CPs whose moves the followers follow
EAR_BASES = ("tragus", "ear_lobe")
#: the photograph read is the most frontal one, if its face is turned at most this far (both ears on the outline)
MAX_FRONTAL_YAW_DEG = 10.0


def outline_extent(person: np.ndarray, rows: np.ndarray, center_u: float, sign: int) -> np.ndarray:
    """(r,) how far (pixels) the outermost person pixel of each row lies from ``center_u`` on one side.

    ``person (h, w)`` bool; ``rows (r,)`` int image rows; ``sign`` +1 for the
    side of larger ``u``, -1 for the other.  NaN for a row with no person
    pixel on that side (or outside the image).
    """
    person = np.asarray(person, bool)
    h, w = person.shape
    rows = np.asarray(rows, int)
    d = (np.arange(w) - float(center_u)) * sign
    inside = (rows >= 0) & (rows < h)
    M = np.zeros((len(rows), w), bool)
    M[inside] = person[rows[inside]] & (d > 0)[None]
    ext = np.max(np.where(M, d[None], -np.inf), axis=1)
    return np.where(M.any(axis=1), ext, np.nan)


def ear_rows(extent: np.ndarray, rows: np.ndarray, face_width_px: float, *, min_step: float = MIN_STEP,
             length=EAR_LENGTH) -> tuple[float, float] | None:
    """``(top_row, bottom_row)`` of the ear on one side's outline extent (module docstring), or None.

    ``extent (r,)`` from :func:`outline_extent` over consecutive ``rows (r,)``.
    None when the steps are below ``min_step`` face widths, the ear's length
    is outside ``length`` face widths, or the extent has gaps next to them.
    """
    ext = np.asarray(extent, float)
    dx = np.diff(ext)
    if dx.size < 2 or not np.isfinite(dx).any():
        return None
    step = min_step * face_width_px
    dxf = np.where(np.isfinite(dx), dx, 0.0)
    jb = int(np.argmin(dxf))
    if -dxf[jb] < step or jb == 0:
        return None
    jt = int(np.argmax(dxf[:jb]))
    if dxf[jt] < step:
        return None
    top, bottom = float(rows[jt]), float(rows[jb])
    ear = (bottom - top) / face_width_px
    if not (length[0] <= ear <= length[1]):
        return None
    return top, bottom


def row_plane(cam, uv) -> tuple[np.ndarray, np.ndarray]:
    """``(n (3,), C (3,))``: the plane through ``cam``'s centre of the points seen in the image row of pixel ``uv``.

    The row of the ideal (undistorted) image through ``uv`` is the line
    ``y_n = const`` of normalised coordinates; its back-projection is the
    plane ``(0, 1, -y_n) . x_cam = 0``, i.e. ``n = R^T (0, 1, -y_n)`` through ``C``.
    """
    yn = float(cam.normalized(np.asarray(uv, float).reshape(1, 2))[0, 1])
    n = cam.R.T @ np.array([0.0, 1.0, -yn])
    return n / np.linalg.norm(n), cam.center


def onto_row_plane(X: np.ndarray, cam, uv) -> np.ndarray:
    """(k, 3) points ``X (k, 3)`` moved along ``cam``'s image-down axis onto the plane of the row of ``uv``.

    ``X + s e`` with ``e = R[1]`` (the camera's y axis in the world) and
    ``s = -n . (X - C) / (n . e)`` (:func:`row_plane`): the move changes
    each point's row in ``cam`` to that of ``uv`` and nothing else of its
    position in ``cam``'s image but the perspective.
    """
    X = np.atleast_2d(np.asarray(X, float))
    n, C = row_plane(cam, uv)
    e = cam.R[1]
    s = -((X - C) @ n) / float(n @ e)
    return X + s[:, None] * e


def ear_targets(person: np.ndarray, photo, uv_of: dict, *, min_step: float = MIN_STEP, length=EAR_LENGTH,
                fractions=None) -> dict:
    """CP name -> ``(u, v)`` pixel of the frontal photograph whose row is the CP's height (module docstring).

    ``person (h, w)`` bool: the keyed person in the photograph; ``photo``: its
    :class:`~facelift.detection.detect.PhotoDetection`; ``uv_of``: CP name ->
    (u, v) of the photograph's proposals, which must hold ``eye_outer_l``,
    ``eye_outer_r``, ``nasion`` and ``mouth_corner_l`` / ``_r`` (the band
    and the sides are read from them; without them: ``{}``).  ``u`` is the
    outline's column at the ear's middle (only the row is used).
    """
    need = ("eye_outer_l", "eye_outer_r", "nasion", "mouth_corner_l", "mouth_corner_r")
    if not photo.found or any(k not in uv_of for k in need):
        return {}
    fw = float(photo.face_width_px)
    P = {k: np.asarray(uv_of[k], float) for k in need}
    cx = float(P["nasion"][0])
    y0 = min(P["eye_outer_l"][1], P["eye_outer_r"][1]) - 0.25 * fw
    y1 = max(P["mouth_corner_l"][1], P["mouth_corner_r"][1]) + 0.05 * fw
    rows = np.arange(int(np.floor(y0)), int(np.ceil(y1)) + 1)
    left_sign = 1 if P["eye_outer_l"][0] > P["eye_outer_r"][0] else -1
    fr = CP_FRACTION if fractions is None else fractions
    out = {}
    for suffix, sign in (("_l", left_sign), ("_r", -left_sign)):
        ext = outline_extent(person, rows, cx, sign)
        r = ear_rows(ext, rows, fw, min_step=min_step, length=length)
        if r is None:
            continue
        top, bottom = r
        mid = int(round(0.5 * (top + bottom))) - rows[0]
        u = cx + sign * float(ext[mid]) if np.isfinite(ext[mid]) else cx
        for base, f in fr.items():
            out[base + suffix] = (u, top + f * (bottom - top))
    return out


def follow_ears(before: dict, after: dict, *, follow=None, skip=frozenset()) -> dict:
    """The followers' proposals in one photograph moved with the ear CPs of their side (module docstring).

    ``before`` / ``after``: CP name -> ``(u, v)`` of the photograph's proposals
    before and after the ear CPs were moved; on each side (``_l``, ``_r``)
    the ear CPs (:data:`EAR_BASES`) in both give their mean move ``m (2,)``,
    and each follower ``base + side`` of ``follow`` (base -> fraction ``k``;
    default :data:`FOLLOW`) proposed in ``before`` and not in ``skip`` goes to
    ``before + k m``.  Returns CP name -> new ``(2,)`` position (only the moved
    followers; a side whose ear CPs did not move gives none).
    """
    fr = FOLLOW if follow is None else follow
    out = {}
    for suffix in ("_l", "_r"):
        ears = [b + suffix for b in EAR_BASES if b + suffix in before and b + suffix in after]
        if not ears:
            continue
        m = np.mean([np.asarray(after[c], float) - np.asarray(before[c], float) for c in ears], axis=0)
        if not np.any(m):
            continue
        for base, k in fr.items():
            cp = base + suffix
            if cp in before and cp not in skip:
                out[cp] = np.asarray(before[cp], float) + float(k) * m
    return out
