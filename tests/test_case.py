"""Case loading: every malformed-input class gets a one-line error naming the field."""

import json

import numpy as np
import pytest

from facelift.errors import CaseError
from facelift.io.case import load_case

from conftest import write_mini_case


def test_valid_case_loads(mini_case):
    c = load_case(mini_case)
    assert set(c.cameras) == {"face_left", "face_right"}
    assert len(c.points_2d["face_left"]) == len(c.template.cp_names)
    assert c.scale == 1.0


@pytest.mark.parametrize("units,scale", [("mm", 1e-3), ("cm", 1e-2), ("dm", 0.1)])
def test_units_are_converted_to_metres(tmp_path, units, scale):
    ref = load_case(write_mini_case(tmp_path / "m"))
    c = load_case(write_mini_case(tmp_path / units, units=units))
    assert np.allclose(c.body.V, ref.body.V, atol=1e-6)
    assert np.allclose(c.cameras["face_left"].t, ref.cameras["face_left"].t)


def _bad(tmp_path, mutate, match):
    p = write_mini_case(tmp_path / "bad", mutate=mutate)
    with pytest.raises(CaseError, match=match) as e:
        load_case(p)
    assert "\n" not in str(e.value)
    return str(e.value)


def _set(path, value):
    def m(doc):
        d = doc
        for k in path[:-1]:
            d = d[k]
        d[path[-1]] = value
    return m


def _del(path):
    def m(doc):
        d = doc
        for k in path[:-1]:
            d = d[k]
        del d[path[-1]]
    return m


CASES = [
    ("version", _set(["facelift_case"], 2), r"facelift_case: unsupported format version 2"),
    ("unknown unit", _set(["units"], "inch"), r"units: 'inch' is not one of"),
    ("missing body", _del(["body"]), r"missing field 'body'"),
    ("body file missing", _set(["body"], "nope.ply"), r"body 'nope.ply'.*no such file"),
    ("body format", _set(["body"], "case.json"), r"unsupported mesh format '.json'"),
    ("unknown template", _set(["template"], "nobody"), r"template:"),
    ("unknown camera", lambda d: d["points_2d"].__setitem__("cam9", {}), r"points_2d.cam9: unknown camera 'cam9'"),
    ("unknown CP", lambda d: d["points_2d"]["face_left"].__setitem__("nose_tpi", [1, 2]), r"points_2d.face_left.nose_tpi: unknown CP 'nose_tpi'"),
    ("too few CPs clicked twice",
     lambda d: d["points_2d"].__setitem__("face_right", {k: d["points_2d"]["face_right"][k] for k in ("nose_tip", "chin", "nasion")}),
     r"points_2d: 3 CP\(s\) have a 3D position from two or more photographs; at least \d+ .*clicked in one photograph: forehead, subnasale"),
    ("one view", lambda d: d["points_2d"].pop("face_right"), r"at least two calibrated views"),
    ("non-rotation R", lambda d: d["cameras"]["face_left"].__setitem__("R", [[1, 0, 0], [0, 1, 0], [0, 0, -1]]), r"cameras.face_left.R: not a rotation matrix"),
    ("scaled R", lambda d: d["cameras"]["face_left"].__setitem__("R", (2 * np.eye(3)).tolist()), r"cameras.face_left.R: not a rotation matrix"),
    ("negative focal", lambda d: d["cameras"]["face_left"]["K"][0].__setitem__(0, -5.0), r"cameras.face_left.K: focal lengths must be positive"),
    ("K last row", lambda d: d["cameras"]["face_left"]["K"].__setitem__(2, [0, 0, 2]), r"cameras.face_left.K: must be upper triangular"),
    ("far outside image", lambda d: d["points_2d"]["face_left"].__setitem__("chin", [5000, 10]), r"points_2d.face_left.chin: .* is far outside the 1024x1024 image"),
    ("bad point shape", lambda d: d["points_2d"]["face_left"].__setitem__("chin", [1, 2, 3]), r"points_2d.face_left.chin"),
    ("extra field", _set(["colour"], "red"), r"Additional properties are not allowed \('colour'"),
    ("camera missing K", _del(["cameras", "face_left", "K"]), r"cameras.face_left: missing field 'K'"),
    ("width type", _set(["cameras", "face_left", "width"], "1024"), r"cameras.face_left.width"),
    ("image missing", _set(["cameras", "face_left", "image"], "photos/none.png"), r"cameras.face_left.image: no such file"),
    ("unknown 3D CP", _set(["points_3d"], {"foo": [0, 0, 0]}), r"points_3d.foo: unknown CP 'foo'"),
    ("zero up", _set(["up"], [0, 0, 0]), r"up: must be a non-zero vector"),
]


@pytest.mark.parametrize("label,mutate,match", CASES, ids=[c[0] for c in CASES])
def test_malformed_cases(tmp_path, label, mutate, match):
    _bad(tmp_path, mutate, match)


def test_inconsistent_units_suggests_the_right_one(tmp_path):
    p = write_mini_case(tmp_path / "mm", units="mm")
    doc = json.loads(p.read_text())
    doc["units"] = "m"
    p.write_text(json.dumps(doc))
    with pytest.raises(CaseError, match=r'units: with units "m" the body is 1.7\d* *k?m? ?.*did you mean "mm"'):
        load_case(p)


def test_camera_t_in_other_units(tmp_path):
    def m(doc):
        doc["cameras"]["face_left"]["t"] = (np.asarray(doc["cameras"]["face_left"]["t"]) * 1000).tolist()
    _bad(tmp_path, m, r"cameras.face_left.t: the camera is .* m from a")


def test_invalid_json_names_line(tmp_path):
    p = write_mini_case(tmp_path / "j")
    p.write_text(p.read_text()[:-10])
    with pytest.raises(CaseError, match=r"case.json:\d+:\d+: invalid JSON"):
        load_case(p)


def test_non_manifold_body(tmp_path):
    import trimesh

    p = write_mini_case(tmp_path / "nm")
    s = trimesh.creation.icosphere(2)
    V = s.vertices * [0.25, 0.85, 0.15]
    F = np.vstack([s.faces, s.faces[:1][:, [0, 1]].tolist() and [[s.faces[0, 0], s.faces[0, 1], s.faces[5, 2]]]])
    trimesh.Trimesh(V, F, process=False).export(p.parent / "body.ply")
    with pytest.raises(CaseError, match=r"body 'body.ply': non-manifold"):
        load_case(p)


def test_points_3d_skip_triangulation(tmp_path):
    from facelift.surgery.template import load_template

    t = load_template("makehuman")
    X = t.cp_positions()

    def m(doc):
        doc["points_3d"] = {"nose_tip": X[t.cp_index("nose_tip")].tolist()}
        doc["points_2d"]["face_right"].pop("nose_tip")
    c = load_case(write_mini_case(tmp_path / "p3", mutate=m))
    assert np.allclose(c.points_3d["nose_tip"], X[t.cp_index("nose_tip")])


from hypothesis import HealthCheck, given, settings, strategies as st

_json = st.recursive(st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False, width=32)
                     | st.text(max_size=6), lambda c: st.lists(c, max_size=4) | st.dictionaries(st.text(max_size=6), c, max_size=4),
                     max_leaves=8)
_paths = st.sampled_from([["units"], ["body"], ["template"], ["cameras", "face_left"], ["cameras", "face_left", "K"],
                          ["cameras", "face_left", "R"], ["cameras", "face_left", "t"], ["cameras", "face_left", "dist"],
                          ["points_2d"], ["points_2d", "face_left"], ["points_2d", "face_left", "nose_tip"],
                          ["points_3d"], ["up"], ["facelift_case"]])


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(path=_paths, value=_json)
def test_any_malformed_field_is_a_case_error(tmp_path_factory, path, value):
    """Whatever a field holds, loading ends in success or a one-line CaseError, never another exception."""
    p = write_mini_case(tmp_path_factory.mktemp("h"), mutate=_set(path, value))
    try:
        load_case(p)
    except CaseError as e:
        assert "\n" not in str(e)
