"""A full-body view keyed in the box round the head (trial 16's t16_05: "silhouette not used: the person covers 0 %
of the photograph", the person's share measured against the whole 3000 x 4000 photograph, not the box keyed)."""

from __future__ import annotations

import numpy as np

from facelift.surgery.silhouette import foreground


def _photo(W=3000, H=4000, r=60, c=(1500, 700)):
    """A flat grey backdrop with a disc of skin (the head: about 0.1 % of the photograph)."""
    img = np.empty((H, W, 3), np.uint8)
    img[:] = (128, 130, 132)
    yy, xx = np.ogrid[:H, :W]
    img[(xx - c[0]) ** 2 + (yy - c[1]) ** 2 < r * r] = (205, 160, 135)
    return img


def test_the_person_share_is_of_the_box_keyed():
    img = _photo()
    fg = foreground(img, box=(1300, 500, 400, 400))  # the head's box: the disc is 7 % of it
    assert fg.usable, fg.reason
    assert abs(float((fg.alpha >= 0.5).sum()) - np.pi * 60 ** 2) < 0.05 * np.pi * 60 ** 2
    whole = foreground(img)  # the whole photograph: 0.1 % is no person
    assert not whole.usable and "of the photograph" in whole.reason
    empty = foreground(img, box=(100, 2000, 400, 400))  # a box holding backdrop only
    assert not empty.usable


def test_a_box_over_the_border_is_clipped_not_moved():
    """(review) ``(1300, -390, 400, 400)`` keyed rows 0-400 instead of 0-10; a box wholly outside raised cv2's error."""
    img = _photo(c=(1500, 200))
    fg = foreground(img, box=(1300, -390, 400, 400))  # rows 0..9 of the image only
    assert not (fg.alpha[10:] > 0).any()
    out = foreground(img, box=(5000, 100, 400, 400))
    assert not out.usable and "outside the photograph" in out.reason
