"""The stereo's disagreement warning names a small face as the likely cause (trial 16's full-body views: the mask
150 px across, "check that each camera's image is its own photograph" was the only advice)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest
from test_stereo import _camera, _photo, _texture, mask  # noqa: F401  (mask: the fixture)

from facelift.surgery import stereo as S


@pytest.mark.parametrize("small_px, named", [(10 ** 6, True), (1, False)])
def test_a_small_face_is_named_when_the_photographs_disagree(mask, monkeypatch, small_px, named):
    V, F = mask
    cams = [dataclasses.replace(_camera(f"c{k}", az), image=f"c{k}.png") for k, az in enumerate((-30, 30))]
    shots = {"c0": _photo(cams[0], _texture(), 1.0), "c1": _photo(cams[1], _texture(seed=7), 1.1)}  # another scene
    monkeypatch.setattr(S, "SMALL_FACE_PX", small_px)
    told = []
    D, rep = S.fit_stereo(cams, V, F, np.zeros(0, np.int64), read_photo=lambda c: shots[c.name],
                          border_margin=0.004, warn=told.append)
    assert np.all(D == 0) and all(t["face_px"] > 20 for t in rep["texture"].values())
    line = next(m for m in told if "agree on only" in m)
    assert ("the face is small in the photographs" in line) == named
    assert "check that each camera's image is its own photograph" in line
