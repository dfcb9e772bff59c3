"""Keying the person off a real studio's backdrop (facelift.surgery.silhouette.foreground, issue 11, session 13).

A studio's backdrop is never flat: light falls off across it, the lens vignettes, the person casts a soft
shadow on it.  Known answers: a head (an ellipsoid) and shoulders (touching the bottom of the image) on a
grey backdrop made uneven by :func:`facelift.capture.skin.uneven_backdrop` (what ``facelift synth
--backdrop`` does) are keyed to within a pixel of their true outline; what cannot be keyed (a cluttered
room, a backdrop the colour of skin) is refused with its reason.
"""

from __future__ import annotations

import numpy as np
import pytest

from facelift.capture.skin import BACKDROP_KINDS, uneven_backdrop
from facelift.geometry.cameras import look_at
from facelift.surgery import silhouette as S

from conftest import ellipsoid_alpha

GREY = np.array([107.0, 115.0, 128.0])  # a studio's mid-grey, a little blue (as trial 15's generator's)
SKIN = np.array([196.0, 148.0, 118.0])


@pytest.fixture(scope="module")
def person():
    """``(alpha (h, w) true coverage, rgb of the person on a flat backdrop, depth (inf on the backdrop))``."""
    cam = look_at("front", [0.0, 0.0, -0.6], [0.0, 0.0, 0.0], [0.0, -1.0, 0.0], f=900.0, width=560, height=480)
    head = ellipsoid_alpha(cam, np.array([0.080, 0.105, 0.090]))
    h, w = head.shape
    yy, xx = np.mgrid[0:h, 0:w].astype(float)
    half = 60.0 + 1.1 * (yy - 380.0)  # shoulders widening to the bottom border, antialiased over a pixel
    torso = np.clip(half - np.abs(xx - w / 2) + 0.5, 0.0, 1.0) * np.clip(yy - 380.0 + 0.5, 0.0, 1.0)
    alpha = np.maximum(head, torso)
    shade = 0.75 + 0.25 * np.cos(np.clip((xx - w / 2) / 120.0, -1.5, 1.5))  # the skin's shading, darker at the sides
    skin = SKIN * shade[..., None]
    rgb = alpha[..., None] * skin + (1 - alpha[..., None]) * GREY
    depth = np.where(alpha > 0.0, 0.6, np.inf)
    return alpha, rgb, depth


def _photo(rgb, seed=0, noise=2.0):
    rng = np.random.default_rng(seed)
    return np.clip(np.rint(rgb + rng.normal(0, noise, rgb.shape)), 0, 255).astype(np.uint8)


def _outline_error(fg, alpha):
    """(pixels keyed wrongly off the true outline's band, pixels keyed wrongly on it, band size)."""
    wrong = (fg.alpha >= 0.5) != (alpha >= 0.5)
    edge = (alpha > 0.02) & (alpha < 0.98)
    return int(wrong[~edge].sum()), int(wrong[edge].sum()), int(edge.sum())


@pytest.mark.parametrize("kind", ["flat", "gradient", "vignette", "shadow", "uneven"])
def test_an_uneven_backdrop_is_keyed_to_the_true_outline(person, kind):
    alpha, rgb, depth = person
    img = uneven_backdrop(_photo(rgb), depth, kind)
    fg = S.foreground(img)
    assert fg.usable, fg.reason
    assert fg.confidence > 0.7
    off, on, band = _outline_error(fg, alpha)
    assert off <= 3, f"{off} pixels keyed wrongly away from the outline"
    assert on <= 0.5 * band


def test_the_one_colour_model_of_before_refuses_a_gradient_and_vignetting(person):
    """What the smooth model is for: the same photograph keyed with one backdrop colour (degree 0) is refused."""
    alpha, rgb, depth = person
    img = uneven_backdrop(_photo(rgb), depth, "uneven")
    flat = S.foreground(img, degree=0)
    assert not flat.usable
    assert S.foreground(img).usable


def test_a_soft_shadow_on_the_backdrop_is_not_the_person(person):
    """Without the shadow's allowance (``shadow=1``) the shadow beside the head is keyed as the person."""
    alpha, rgb, depth = person
    img = uneven_backdrop(_photo(rgb), depth, "shadow", shadow=0.3)
    fg = S.foreground(img)
    assert fg.usable
    off, _, _ = _outline_error(fg, alpha)
    assert off <= 3
    hard = S.foreground(img, shadow=1.0)  # keyed or refused, the shadow is where the person is not
    grown = int(((hard.alpha >= 0.5) & (alpha < 0.02)).sum())
    assert not hard.usable or grown > 100, grown


def test_the_uneven_backdrop_of_a_box_is_keyed_too(person):
    """The pipeline keys a box around the face; the backdrop's model is the whole image's border's."""
    alpha, rgb, depth = person
    img = uneven_backdrop(_photo(rgb), depth, "uneven")
    box = (150, 60, 260, 300)
    fg = S.foreground(img, box=box)
    assert fg.usable, fg.reason
    x0, y0, w, h = box
    inside = np.zeros(alpha.shape, bool)
    inside[y0:y0 + h, x0:x0 + w] = True
    wrong = ((fg.alpha >= 0.5) != (alpha >= 0.5)) & inside & ~((alpha > 0.02) & (alpha < 0.98))
    assert wrong.sum() <= 3
    assert not (fg.alpha[~inside] > 0).any()


def test_a_cluttered_room_is_refused_with_its_reason(person):
    alpha, rgb, depth = person
    rng = np.random.default_rng(3)
    h, w = alpha.shape
    room = np.full((h, w, 3), np.nan)
    # furniture, doors, shelves: blocks of unrelated colours, 40-120 px, over the whole background
    for _ in range(120):
        y, x = rng.integers(0, h), rng.integers(0, w)
        bh, bw = rng.integers(40, 120, 2)
        room[y:y + bh, x:x + bw] = rng.uniform(20, 235, 3)
    room[:] = np.where(np.isnan(room).any(axis=2, keepdims=True), GREY, room)
    img = _photo(alpha[..., None] * rgb + (1 - alpha[..., None]) * room)
    fg = S.foreground(img)
    assert not fg.usable
    assert "backdrop" in fg.reason and ("not uniform" in fg.reason or "textured" in fg.reason)


def test_a_backdrop_the_colour_of_skin_is_refused(person):
    alpha, rgb, depth = person
    skin_bg = alpha[..., None] * rgb + (1 - alpha[..., None]) * (SKIN * 0.95)
    fg = S.foreground(_photo(skin_bg))
    assert not fg.usable
    assert any(why in fg.reason for why in ("hard to tell from the backdrop", "no person in front", "person covers"))


def test_uneven_backdrop_leaves_the_person_but_for_the_vignetting(person):
    alpha, rgb, depth = person
    img = _photo(rgb)
    on = np.isfinite(depth)
    for kind in ("gradient", "shadow"):
        out = uneven_backdrop(img, depth, kind)
        assert np.array_equal(out[on], img[on])
        assert not np.array_equal(out[~on], img[~on])
    vig = uneven_backdrop(img, depth, "vignette").astype(float)
    assert vig[0, 0].sum() < 0.8 * img[0, 0].astype(float).sum()  # the corners darkened
    assert abs(vig[240, 280].sum() - img[240, 280].astype(float).sum()) <= 3  # not the centre
    assert uneven_backdrop(img, depth, "flat") is img
    assert set(BACKDROP_KINDS) == {"flat", "gradient", "vignette", "shadow", "uneven"}
    with pytest.raises(ValueError, match="backdrop must be one of"):
        uneven_backdrop(img, depth, "sunset")


def test_synth_refuses_an_unknown_backdrop_before_any_work(tmp_path):
    from facelift.capture.synth import capture
    from facelift.errors import InputError

    with pytest.raises(InputError, match="synth: backdrop must be one of"):
        capture(seed=1, backdrop="sunset")
