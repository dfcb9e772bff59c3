"""Synthetic people: MakeHuman macro combination, local modifiers, parameter files."""

from __future__ import annotations

import json

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from facelift.capture import makehuman as mh
from facelift.capture import subjects as S
from facelift.errors import InputError
from facelift.geometry.mesh import validate


def test_default_person_uses_eight_macro_files():
    w = S.macro_target_weights({})
    assert len(w) == 8
    assert sum(w.values()) == pytest.approx(2.0)
    assert w["macrodetails/universal-female-young-averagemuscle-averageweight"] == pytest.approx(0.5)
    assert w["macrodetails/caucasian-male-young"] == pytest.approx(1 / 6)
    # height and proportions at 0.5 apply no target; the average cup/firmness file does not exist
    assert not any(k.startswith(("macrodetails/height", "macrodetails/proportions", "breast")) for k in w)


def test_file_weight_is_product_of_factor_weights():
    m = {"gender": 0.3, "age": 0.75, "muscle": 0.25, "weight": 1.0, "height": 0.25, "proportions": 0.9,
         "cupsize": 0.5, "firmness": 0.5, "african": 2.0, "asian": 0.0, "caucasian": 2.0}
    w = S.macro_target_weights(m)
    # female 0.7, young 0.5 / old 0.5, minmuscle 0.5 / averagemuscle 0.5, maxweight 1
    assert w["macrodetails/universal-female-young-minmuscle-maxweight"] == pytest.approx(0.7 * 0.5 * 0.5 * 1.0)
    assert w["macrodetails/universal-male-old-averagemuscle-maxweight"] == pytest.approx(0.3 * 0.5 * 0.5)
    # minheight 0.5
    assert w["macrodetails/height/female-old-minmuscle-maxweight-minheight"] == pytest.approx(0.7 * 0.5 * 0.5 * 0.5)
    # idealproportions 0.8
    assert w["macrodetails/proportions/male-young-averagemuscle-maxweight-idealproportions"] == pytest.approx(
        0.3 * 0.5 * 0.5 * 0.8)
    # races normalised: african 0.5, asian 0
    assert w["macrodetails/african-female-old"] == pytest.approx(0.5 * 0.7 * 0.5)
    assert not any(k.startswith("macrodetails/asian-") for k in w)
    assert not any("minweight" in k or "averageweight" in k for k in w)


def test_age_anchors():
    w = S.macro_target_weights({"age": 0.1875, "gender": 1.0})
    assert w["macrodetails/caucasian-male-child"] == pytest.approx(1 / 3)
    assert not any("baby" in k or "young" in k for k in w)
    w = S.macro_target_weights({"age": 0.0, "gender": 0.0})
    assert w["macrodetails/universal-female-baby-averagemuscle-averageweight"] == pytest.approx(1.0)


@settings(max_examples=25, deadline=None)
@given(st.lists(st.floats(0.0, 1.0), min_size=8, max_size=8),
       st.lists(st.floats(0.01, 1.0), min_size=3, max_size=3))
def test_partition_of_unity(vals, race):
    m = dict(zip(S.MACROS, vals))
    m.update(dict(zip(S.RACES, race)))
    w = S.macro_target_weights(m)
    uni = sum(v for k, v in w.items() if k.startswith("macrodetails/universal-"))
    rga = sum(v for k, v in w.items() if k.count("/") == 1 and k.startswith("macrodetails/")
              and not k.startswith("macrodetails/universal-"))
    assert uni == pytest.approx(1.0, abs=1e-9)
    assert rga == pytest.approx(1.0, abs=1e-9)
    assert all(v > 0 for v in w.values())


def test_modifier_table():
    t = S.modifier_table()
    assert len(t) == 139
    assert t["nose/nose-hump-decr|incr"] == ("nose/nose-hump-decr", "nose/nose-hump-incr")
    assert t["nose/nose-trans-backward|forward"] == ("nose/nose-trans-backward", "nose/nose-trans-forward")
    assert t["eyes/r-eye-bag-decr|incr"] == ("eyes/r-eye-bag-decr", "eyes/r-eye-bag-incr")
    assert t["eyes/l-eye-eyefold-concave|convex"] == ("eyes/l-eye-eyefold-concave", "eyes/l-eye-eyefold-convex")
    assert t["head/head-oval"] == (None, "head/head-oval")
    assert {k.split("/")[0] for k in t} == set(S.FACE_GROUPS)


def test_local_modifier_adds_its_target_linearly():
    base = S.default_params()
    V0 = S.subject_vertices(base)
    p = json.loads(json.dumps(base))
    p["modifiers"] = {"nose/nose-hump-decr|incr": -0.4, "head/head-oval": 0.5}
    V1 = S.subject_vertices(p)
    ref = mh.apply_targets(V0, {"nose/nose-hump-decr": 0.4, "head/head-oval": 0.5})
    assert np.allclose(V1, ref, atol=1e-9)
    assert S.target_weights(p)["nose/nose-hump-decr"] == pytest.approx(0.4)


def test_default_person_is_not_base_mesh():
    V = S.subject_vertices(S.default_params())
    d = np.linalg.norm(V[: mh.BODY_VERTICES] - mh.load_base().V[: mh.BODY_VERTICES], axis=1)
    assert 0.5 < d.max() < 0.7  # decimetres: 50 to 70 mm (FACTS: up to 63 mm)


def test_subject_body_mesh():
    m = S.subject_body(S.random_params(3))
    assert m.V.shape == (13380, 3) and m.F.shape == (26756, 3)
    h = np.ptp(m.V[:, 1])
    assert 1.35 < h < 2.15  # metres, y up
    validate(m, require=("nonempty", "manifold", "closed", "oriented", "single_component"))


def test_random_params_deterministic_valid_and_varied():
    a, b = S.random_params(7), S.random_params(7)
    assert a == b
    assert json.loads(json.dumps(a)) == a
    assert S.validate_params(a)["macros"] == a["macros"]
    seen_extreme = False
    for s in range(30):
        p = S.random_params(s)
        m = p["macros"]
        assert 0.45 <= m["age"] <= 0.95 and 0.3 <= m["height"] <= 0.7
        assert abs(sum(m[r] for r in S.RACES) - 1) < 1e-3
        assert all(-1 <= v <= 1 for v in p["modifiers"].values())
        seen_extreme |= any(abs(v) >= 0.7 for k, v in p["modifiers"].items() if k.startswith(("nose/", "chin/")))
    assert seen_extreme
    assert S.random_params(0) != S.random_params(1)


def test_two_seeds_give_different_faces():
    Va = S.subject_vertices(S.random_params(0))
    Vb = S.subject_vertices(S.random_params(1))
    d = S.face_displacement(Va, Vb)
    assert d["mean"] * 100 > 1.5  # mm
    assert d["max"] * 100 > 5.0
    same = S.face_displacement(Va, Va)
    assert same["max"] < 1e-9


def test_face_displacement_removes_rigid_motion_and_scale():
    V = S.subject_vertices(S.random_params(2))
    a = 0.4
    R = np.array([[np.cos(a), 0, np.sin(a)], [0, 1, 0], [-np.sin(a), 0, np.cos(a)]])
    W = V @ R.T + [1.0, -2.0, 3.0]
    assert S.face_displacement(V, W)["max"] < 1e-9
    assert S.face_displacement(V, 1.1 * W)["max"] > 1e-3
    assert S.face_displacement(V, 1.1 * W, similarity=True)["max"] < 1e-9
    assert len(S.face_vertices()) > 1000


@pytest.mark.parametrize("bad, words", [
    ({"macros": {"gender": 0.5}, "colour": 1}, "unknown key 'colour'"),
    ({"macros": {"sex": 0.5}}, "unknown macro 'sex'"),
    ({"macros": {"age": 1.5}}, "macros.age = 1.5 is outside"),
    ({"macros": {"age": "old"}}, "macros.age must be a number"),
    ({"macros": {"african": 0, "asian": 0, "caucasian": 0}}, "must be > 0"),
    ({"modifiers": {"nose/nose-huge": 1}}, "unknown modifier 'nose/nose-huge'"),
    ({"modifiers": {"head/head-oval": -0.5}}, "outside [0.0, 1.0]"),
    ({"facelift_subject": 2}, "facelift_subject must be 1"),
    ([1, 2], "expected a JSON object"),
])
def test_validate_params_errors(bad, words):
    with pytest.raises(InputError) as e:
        S.validate_params(bad, source="p.json")
    assert words in str(e.value) and "p.json" in str(e.value)


def test_load_params_files(tmp_path):
    p = tmp_path / "subject.json"
    S.save_params(p, S.random_params(4))
    assert S.load_params(p)["macros"] == S.random_params(4)["macros"]
    (tmp_path / "bad.json").write_text("{not json")
    with pytest.raises(InputError, match=r"bad.json:1:2: invalid JSON"):
        S.load_params(tmp_path / "bad.json")
    with pytest.raises(InputError, match="missing.json: cannot read"):
        S.load_params(tmp_path / "missing.json")
    (tmp_path / "partial.json").write_text('{"macros": {"gender": 1.0}}')
    q = S.load_params(tmp_path / "partial.json")
    assert q["macros"]["gender"] == 1.0 and q["macros"]["age"] == 0.5 and q["modifiers"] == {}
