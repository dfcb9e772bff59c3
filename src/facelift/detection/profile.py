"""The depth of the face's profile CPs from the photographs' outlines (issue 13: the face's silhouette).

``run --auto`` triangulates the nose tip, subnasale, lips and chin from the
frontal and 30-degree photographs, or places the nose tip from one of them;
along the frontal ray their error is mostly depth (chin 6-7 mm on two of
the tuning seeds 0-4, nose tip 5-7 mm on three): the views' shared pixel
errors over a 30-degree baseline.  In a photograph turned far from the
face these CPs are the head's profile against the backdrop, so the depth
along the frontal ray at which the ray enters every photograph's keyed
person (the intersection of their silhouette cones, the visual hull at the
photographs' resolution: Laurentini 1994) is the profile's depth there,
within a pixel.  A profile CP is put at that entry plus :data:`GAP_MM`,
the mean distance behind it of the true CP on the tuning seeds (the CP is
not the ray's first contact with the profile; clamped at 0: a CP is never
in front of the cones).  Measured on seeds 0-4 along the triangulated CPs'
frontal rays: chin entry 1.4-3.8 mm in front of the true CP (the
triangulation: -6.2..+6.7 mm), lower lip 1.5-4.3, upper lip 1.2-2.6,
subnasale 0.8-2.3, nose tip -0.6..+1.2 mm but for one subject (+5.3: the
ray misses the tip).

Only photographs taken at least :data:`MIN_ANGLE_DEG` from the frontal one
(the angle at the face between the two cameras' centres) are read: nearer
the front the far cheek, not the midline, can be the outline (on the
studio-like captures of an independent generator, a capture whose side
photographs are 56 degrees round the face had its entries 4-12 mm in
front of the CPs; the synthetic "60-degree" photographs are 66-69
degrees round the face, a 68-degree studio pair 0-7 mm nearer the true
CPs than the triangulation), and at 30 degrees the person covers the
whole search span.  Without such a photograph nothing is moved.
"""

from __future__ import annotations

import numpy as np

__all__ = ["GAP_MM", "SPAN", "STEP", "MIN_ANGLE_DEG", "cone_entry", "turned_enough"]

#: how far (mm) behind the entry into the silhouette cones each profile CP lies (tuning seeds 0-4, mean, >= 0)
GAP_MM = {"nose_tip": 0.0, "subnasale": 1.5, "lip_upper": 1.9, "lip_lower": 2.5, "chin": 2.6}
#: the entry is searched within this distance (metres) of the CP's placed depth, either side
SPAN = 0.03
#: ... in steps of this (metres)
STEP = 2e-4
#: a photograph is read when its camera is at least this far round the face from the frontal one (degrees)
MIN_ANGLE_DEG = 60.0


def turned_enough(X: np.ndarray, front_center: np.ndarray, center: np.ndarray, *,
                  min_angle_deg: float = MIN_ANGLE_DEG) -> bool:
    """Whether the camera at ``center`` sees the point ``X (3,)`` at least ``min_angle_deg`` round from the frontal one."""
    a = np.asarray(front_center, float) - X
    b = np.asarray(center, float) - X
    c = float(a @ b / (np.linalg.norm(a) * np.linalg.norm(b)))
    return float(np.degrees(np.arccos(np.clip(c, -1.0, 1.0)))) >= min_angle_deg


def cone_entry(C: np.ndarray, d: np.ndarray, lam0: float, views, *, span: float = SPAN, step: float = STEP) -> float:
    """Depth ``lam`` at which the ray ``C + lam d`` enters every view's person, searched in ``lam0 +- span``.

    ``views``: ``[(camera, person (h, w) bool), ...]``.  Each view whose person
    the ray is outside of at ``lam0 - span`` and inside of somewhere in the
    span gives its first inside depth (the points are projected with the
    camera's lens and rounded to the nearest pixel); the entry into their
    intersection is the largest.  NaN when no view gives one.
    """
    lams = lam0 + np.arange(-span, span + 0.5 * step, step)
    P = np.asarray(C, float)[None] + lams[:, None] * np.asarray(d, float)[None]
    entries = []
    for cam, person in views:
        h, w = person.shape
        ahead = cam.depth(P) > 0
        uv = np.round(cam.project(P)).astype(np.int64)
        ok = ahead & (uv[:, 0] >= 0) & (uv[:, 0] < w) & (uv[:, 1] >= 0) & (uv[:, 1] < h)
        inside = np.zeros(len(lams), bool)
        inside[ok] = person[uv[ok, 1], uv[ok, 0]]
        if inside.any() and not inside[0]:
            entries.append(float(lams[np.argmax(inside)]))
    return max(entries) if entries else float("nan")
