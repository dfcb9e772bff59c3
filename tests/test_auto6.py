"""Issue 13, h-auto6: ``run --auto`` lets the stereo refinement reach further and leaves the detected interior CPs
free in it (``case.raw["stereo_reach_m"]``, ``["stereo_free_cps"]``); clicked runs never carry the keys."""

from __future__ import annotations

import dataclasses
from types import SimpleNamespace

import numpy as np
import pytest

from facelift.surgery import pipeline as pl

from conftest import DEMO


def _template(names, external):
    return SimpleNamespace(cp_names=list(names), cp_external=np.asarray(external, bool))


def test_stereo_free_cps_are_the_detected_interior_cps_the_user_left_alone():
    from facelift.detection.detect import stereo_free_cps

    T = _template(["nose_tip", "temple_l", "eye_inner_l", "chin", "throat"], [0, 1, 0, 0, 1])
    detected = ["throat", "chin", "nose_tip", "temple_l", "eye_inner_l"]
    # the seam's CPs (external) stay held; a CP clicked anywhere or given in points_3d stays held
    assert stereo_free_cps(T, detected, {}, {}) == ["nose_tip", "eye_inner_l", "chin"]
    assert stereo_free_cps(T, detected, {"v0": {"chin": [1, 2]}, "v1": None}, {"nose_tip": [0, 0, 0]}) == ["eye_inner_l"]
    assert stereo_free_cps(T, [], {}, {}) == []


def test_reach_options_only_with_the_key_and_explicit_options_win():
    none = SimpleNamespace(raw={})
    assert pl._reach_options(none, None) is None
    assert pl._reach_options(SimpleNamespace(raw=None), {"iterations": 2}) == {"iterations": 2}
    case = SimpleNamespace(raw={pl.STEREO_REACH_KEY: 0.009})
    assert pl._reach_options(case, None) == {"reach": 0.009}
    assert pl._reach_options(case, {"reach": 0.002})["reach"] == 0.002  # the caller's options win


def test_stereo_free_indices_in_template_order():
    T = _template(["a", "b", "c"], [0, 0, 0])
    assert pl._stereo_free(SimpleNamespace(raw={}), T).tolist() == []
    assert pl._stereo_free(SimpleNamespace(raw={pl.STEREO_FREE_KEY: ["c", "a", "zz"]}), T).tolist() == [0, 2]


def test_auto_case_sets_the_reach_and_free_cps_only_for_detections():
    from facelift.detection.detect import AUTO_STEREO_REACH, auto_case
    from facelift.io.case import load_case

    case = load_case(DEMO)
    assert pl.STEREO_REACH_KEY not in (case.raw or {}) and pl.STEREO_FREE_KEY not in (case.raw or {})
    bare = dataclasses.replace(case, points_2d={})
    auto, _ = auto_case(bare)
    assert auto.raw[pl.STEREO_REACH_KEY] == pytest.approx(AUTO_STEREO_REACH) and AUTO_STEREO_REACH > 0.004
    free = auto.raw[pl.STEREO_FREE_KEY]
    T = case.template
    ext = {n for n, e in zip(T.cp_names, T.cp_external) if e}
    assert free and not set(free) & ext and {"eye_inner_l", "mouth_corner_r"} <= set(free)
    # a click of the user keeps its CP held
    v = next(iter(case.points_2d))
    mine = dataclasses.replace(case, points_2d={v: {"eye_inner_l": case.points_2d[v]["eye_inner_l"]}})
    auto2, _ = auto_case(mine)
    assert "eye_inner_l" not in auto2.raw[pl.STEREO_FREE_KEY]
    auto3, _ = auto_case(bare, stereo_reach=0.0, stereo_free=False)
    assert pl.STEREO_REACH_KEY not in auto3.raw and pl.STEREO_FREE_KEY not in auto3.raw


def test_the_stereo_stage_releases_the_free_cps_and_reaches_further(monkeypatch):
    """``_surgery`` hands ``case.raw[STEREO_FREE_KEY]``'s CPs to the stereo refinement as released (not held), and
    ``STEREO_REACH_KEY``'s reach as its search and largest move; the CPs' vertices then move with the photographs."""
    seen = {}
    real, real_fit = pl._stereo, pl.stereo_mod.fit_stereo

    def spy(case, T, *a, release=(), **k):
        seen["release"] = np.asarray(release).tolist()
        return real(case, T, *a, release=release, **k)

    def spy_fit(cameras, V, F, cp_vertex, *a, **k):
        seen["held"] = len(cp_vertex)
        seen["reach"] = k.get("reach")
        return real_fit(cameras, V, F, cp_vertex, *a, **k)

    monkeypatch.setattr(pl, "_stereo", spy)
    monkeypatch.setattr(pl.stereo_mod, "fit_stereo", spy_fit)
    from facelift.io.case import load_case

    case = load_case(DEMO)
    T = case.template
    names = ["eye_inner_l", "nose_wing_r"]
    res0 = pl.run(case, silhouette=False, cp_reread=False)
    held0 = seen["held"]
    assert seen["release"] == [] and seen["reach"] is None
    raw = {**(case.raw or {}), pl.STEREO_FREE_KEY: names, pl.STEREO_REACH_KEY: 0.009}
    res = pl.run(dataclasses.replace(case, raw=raw), silhouette=False, cp_reread=False)
    assert res.ok and res0.ok
    assert seen["release"] == sorted(T.cp_names.index(n) for n in names)
    assert seen["held"] == held0 - len(names) and seen["reach"] == 0.009
    st = res.report["stereo"]
    assert st["reach_mm"] == 9.0 and st["reach_matched_share"] >= 0.6  # the demo's photographs match sharply


def test_the_reach_is_not_used_where_the_photographs_match_poorly():
    """Below ``reach_min_matched`` of the first search's vertices matched, the stereo searches as without a reach:
    the same mask to the bit (here forced with a share no capture reaches)."""
    from facelift.io.case import load_case

    case = load_case(DEMO)
    raw = {**(case.raw or {}), pl.STEREO_REACH_KEY: 0.009}
    kw = dict(silhouette=False, cp_reread=False)
    plain = pl.run(case, **kw)
    gated = pl.run(dataclasses.replace(case, raw=raw), stereo_options={"reach_min_matched": 1.01}, **kw)
    assert "reach_mm" not in gated.report["stereo"] and gated.report["stereo"]["reach_matched_share"] < 1.01
    np.testing.assert_array_equal(plain.mesh.V, gated.mesh.V)
    np.testing.assert_array_equal(plain.mesh.F, gated.mesh.F)
    wide = pl.run(dataclasses.replace(case, raw=raw), **kw)
    assert wide.report["stereo"]["reach_mm"] == 9.0
    assert not np.array_equal(plain.mesh.V, wide.mesh.V)
