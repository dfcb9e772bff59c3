"""The forehead CPs' height from the head's outline in the frontal photograph (issue 13: the external loop's CPs).

The landmark model's face mesh ends at the hairline region, so the map
places the forehead CPs (``forehead``, ``forehead_l``, ``forehead_r``) by
extrapolation from the brows and the eyes: in the frontal photograph ``run
--auto`` puts them 8-27 px off the true projections, mostly vertically and
shared by the three (benchmarks/results/detect.md, 2026-12-16 23:30: -8..-18 px
on four tuning subjects, +10..+27 on the fifth).  The frontal photograph
also shows the top of the head against the backdrop (the keyed person,
:func:`facelift.surgery.silhouette.foreground`), and the forehead CPs lie at
a steady fraction of the way from it down to the brows: so the head's
height, which no landmark sees, gives them theirs.

Rules (the rows are image rows of the frontal photograph):

* the crown row ``y_c`` of a CP: the first person row of the column the CP
  is read in (the nasion's column for ``forehead``, the CP's own proposal's
  column for the sides; :func:`crown_row`);
* the base row ``y_b``: the map's position of the nasion (``forehead``) or
  of the brow's middle on the CP's side (``brow_mid_l`` / ``_r``), which the
  model places within 3-4 px;
* the CP's row is ``y_c + f (y_b - y_c)`` with ``f`` from :data:`FRACTION`
  (the mean of the true CPs' fractions on the synthetic subjects of seeds
  20-27, made for this, not the tuning ones: 0.22 for the midline, sd 0.04 of
  a 0.70 face-width span; 0.18 for both sides, sd 0.04-0.05 of 0.42), and its
  frontal proposal goes to that row, its column kept (:func:`forehead_rows`);
* a row more than :data:`MAX_MOVE` face widths from the proposal is not
  used (the outline's top is then not the skull: hair, a hat, a cropped
  photograph).

Measured on the tuning seeds 0-4 against the true projections: the sides
17.3 -> 10.0 and 15.8 -> 6.9 px, the midline 11.8 -> 11.7 px (its fraction
there is 0.18, not 0.22).  The three move together all the same: they share
the model's vertical error, and the face follows the external loop as a
whole; moving the sides alone left seed 9 0.22 mm worse
(benchmarks/results/detect.md, 2026-12-16 23:45).

Only CPs proposed in the frontal photograph alone are moved (``run --auto``
places them from it and the visual hull); the surgery then places each on
its new ray, on the skin.  Hair changes the crown: on the synthetic and
studio-like subjects (bald) the outline's top is the skull.
"""

from __future__ import annotations

import numpy as np

__all__ = ["FRACTION", "MAX_MOVE", "crown_row", "forehead_rows"]

#: CP -> (the base CP whose row ends the span, the CP's fraction of the way from the crown row down to it)
FRACTION = {"forehead": ("nasion", 0.22), "forehead_l": ("brow_mid_l", 0.18), "forehead_r": ("brow_mid_r", 0.18)}
#: a forehead row farther than this (face widths) from the proposal's row is not used
MAX_MOVE = 0.1


def crown_row(person: np.ndarray, column: float) -> float | None:
    """The first row of ``person (h, w)`` bool that is the person's in ``column`` (rounded), or None."""
    c = int(round(float(column)))
    if not 0 <= c < person.shape[1]:
        return None
    rows = np.flatnonzero(person[:, c])
    return float(rows[0]) if rows.size else None


def forehead_rows(person: np.ndarray, uv_of: dict, proposals: dict, face_width_px: float, *, fractions=None,
                  max_move: float = MAX_MOVE) -> dict:
    """CP name -> ``(u, v)``: the frontal proposal of each forehead CP moved to its row (module docstring).

    ``person (h, w)`` bool: the keyed person in the frontal photograph;
    ``uv_of``: CP name -> (u, v) of the map's positions there (the base CPs
    and the nasion are read from it); ``proposals``: CP name -> (u, v) of the
    forehead CPs to move (their columns are kept).  A CP whose base, column
    or crown is missing, or whose row lies more than ``max_move`` face widths
    from its proposal's, is left out.
    """
    fr = FRACTION if fractions is None else fractions
    out = {}
    for cp, (base, f) in fr.items():
        if cp not in proposals or base not in uv_of or "nasion" not in uv_of:
            continue
        u, v = (float(x) for x in proposals[cp])
        col = float(uv_of["nasion"][0]) if cp == "forehead" else u
        top = crown_row(person, col)
        yb = float(uv_of[base][1])
        if top is None or not np.isfinite(yb) or yb <= top:
            continue
        row = top + float(f) * (yb - top)
        if abs(row - v) <= max_move * float(face_width_px):
            out[cp] = np.array([u, row])
    return out
