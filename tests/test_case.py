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
    ("unknown CP", lambda d: d["points_2d"]["face_left"].__setitem__("nose_tpi", [1, 2]), r"points_2d.face_left.nose_tpi: unknown CP 'nose_tpi'; did you mean 'nose_tip'\?"),
    ("CP case", lambda d: d["points_2d"]["face_left"].__setitem__("Nose-Tip", [1, 2]), r"unknown CP 'Nose-Tip'; did you mean 'nose_tip'\?"),
    ("camera typo", lambda d: d["points_2d"].__setitem__("face_lfet", {}), r"unknown camera 'face_lfet'; did you mean 'face_left'\?"),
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
    p = write_mini_case(tmp_path / "mm", units="mm", body="ellipsoid")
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


def test_non_manifold_body(tmp_path, monkeypatch):
    """A stray face on an edge of the surface: its faces removed at load with a warning (the surgery closes the hole,
    session 12); more such faces than a decimation leaves: refused, naming the edge."""
    import trimesh

    import facelift.io.case as case_mod

    p = write_mini_case(tmp_path / "nm")
    s = trimesh.creation.icosphere(2)
    V = s.vertices * [0.25, 0.85, 0.15]
    F = np.vstack([s.faces, s.faces[:1][:, [0, 1]].tolist() and [[s.faces[0, 0], s.faces[0, 1], s.faces[5, 2]]]])
    trimesh.Trimesh(V, F, process=False).export(p.parent / "body.ply")
    with pytest.warns(UserWarning, match=r"non-manifold \(repaired\): 3 faces folded over their neighbours"):
        c = load_case(p)
    assert c.body.n_faces == len(F) - 3 and c.body_boundary_edges > 0
    monkeypatch.setattr(case_mod, "FOLD_FACES_MAX", 0.0)
    with pytest.raises(CaseError, match=r"body 'body.ply': non-manifold edge .* \(1 such edges and 1 such vertices in all, "
                                        r"3 faces folded over their neighbours: more than facelift removes .*repair it first"):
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


# ---------------------------------------------------------------- issue 10: every bad input caught before the work

def _swap_lr(doc):
    for clicks in doc["points_2d"].values():
        for n in [k for k in clicks if k.endswith("_l")]:
            clicks[n], clicks[n[:-2] + "_r"] = clicks[n[:-2] + "_r"], clicks[n]


def _face_away(doc):
    R = np.asarray(doc["cameras"]["face_left"]["R"])
    t = np.asarray(doc["cameras"]["face_left"]["t"])
    flip = np.diag([-1.0, 1.0, -1.0])  # a half turn about the camera's y axis: it now looks the other way
    doc["cameras"]["face_left"]["R"] = (flip @ R).tolist()
    doc["cameras"]["face_left"]["t"] = (flip @ t).tolist()


def _twin_camera(doc):
    doc["cameras"]["face/left"] = dict(doc["cameras"]["face_left"])


STRICT = [
    ("NaN in dist", lambda d: d["cameras"]["face_left"].__setitem__("dist", [float("nan"), 0, 0, 0, 0]),
     r"cameras.face_left.dist\[0\]: NaN is not a finite number"),
    ("inf in K", lambda d: d["cameras"]["face_left"]["K"][0].__setitem__(2, float("inf")), r"cameras.face_left.K\[0\]\[2\]: Infinity"),
    ("NaN in points_3d", _set(["points_3d"], {"nose_tip": [0.0, float("nan"), 0.0]}), r"points_3d.nose_tip\[1\]: NaN"),
    ("NaN click", lambda d: d["points_2d"]["face_left"].__setitem__("chin", [float("nan"), 3.0]), r"points_2d.face_left.chin\[0\]: NaN"),
    ("NaN up", _set(["up"], [0.0, float("nan"), 1.0]), r"up\[1\]: NaN"),
    ("fx 1e308", lambda d: d["cameras"]["face_left"]["K"][0].__setitem__(0, 1e308), r"cameras.face_left.K: fx = 1e\+308 px is not a camera's focal length"),
    ("fx 1e-300", lambda d: d["cameras"]["face_left"]["K"][0].__setitem__(0, 1e-300), r"cameras.face_left.K: fx = 1e-300 px"),
    ("huge dist", lambda d: d["cameras"]["face_left"].__setitem__("dist", [1e300, 0, 0, 0, 0]), r"cameras.face_left.dist: coefficients"),
    ("huge t", lambda d: d["cameras"]["face_left"].__setitem__("t", [1e300, 0, 0]), r"cameras.face_left.t: "),
    ("huge points_3d", _set(["points_3d"], {"nose_tip": [1e300, 0.0, 0.0]}), r"points_3d.nose_tip: not a finite position"),
    ("huge image, no photo", lambda d: (d["cameras"]["face_left"].__setitem__("width", 1_000_000),
                                        d["cameras"]["face_left"].__setitem__("height", 1_000_000)),
     r"cameras.face_left.width: a 1000000x1000000 image is beyond"),
    ("principal point", lambda d: d["cameras"]["face_left"]["K"][0].__setitem__(2, 1e9), r"cameras.face_left.K: principal point"),
    ("names differ by a separator", _twin_camera, r"cameras.face/left: the name differs from camera .face_left."),
    ("mirrored clicks", _swap_lr, r"points_2d: the CPs are the mirror image"),
    ("camera facing away", _face_away, r"cameras.face_left.R: the body lies behind the camera"),
    ("over-long body name", _set(["body"], "b" * 300 + ".ply"), r"body: a path component is 304 bytes long"),
]


@pytest.mark.parametrize("label,mutate,match", STRICT, ids=[c[0] for c in STRICT])
def test_strict_inputs_fail_before_the_work(tmp_path, label, mutate, match):
    """Each of these passed ``validate`` or crashed the run before issue 10; now exit 2, one line, field named."""
    from facelift.api import check_case

    p = write_mini_case(tmp_path / "bad", mutate=mutate)
    with pytest.raises(CaseError, match=match) as e:
        check_case(p)
    assert "\n" not in str(e.value) and str(e.value).startswith("case.json: ")


def _raw(tmp_path, edit):
    p = write_mini_case(tmp_path / "raw")
    p.write_text(edit(p.read_text()))
    return p


RAW = [
    ("5000-digit integer", lambda s: s.replace('"width": 1024', '"width": ' + "9" * 5000, 1),
     r"cameras.face_left.width: an integer of 5000 digits"),
    ("deep nesting (recursion)", lambda s: s.replace('"units": "m"', '"units": "m", "notes": ' + "[" * 100000 + "]" * 100000, 1),
     r"nested more than 16 levels"),
    ("deep nesting (within the parser's reach)", lambda s: s.replace('"units": "m"', '"units": "m", "notes": ' + "[" * 40 + "]" * 40, 1),
     r"notes(\[0\])+: nested more than 16 levels"),
    ("duplicate key", lambda s: s.replace('"nose_tip": [', '"nose_tip": [1, 2], "nose_tip": [', 1),
     r"points_2d.face_left.nose_tip: the key appears twice"),
    ("duplicate top-level key", lambda s: s.replace('"units": "m"', '"units": "m", "units": "mm"', 1), r"units: the key appears twice"),
    ("overflowing float", lambda s: s.replace('"width": 1024', '"width": 1e999', 1), r"cameras.face_left.width: 1e999"),
]


@pytest.mark.parametrize("label,edit,match", RAW, ids=[c[0] for c in RAW])
def test_strict_json(tmp_path, label, edit, match):
    with pytest.raises(CaseError, match=match) as e:
        load_case(_raw(tmp_path, edit))
    assert "\n" not in str(e.value)


def _png_header(path, w, h):
    """A PNG whose header claims w x h pixels (no pixel data: only the header may be read)."""
    import struct
    import zlib

    def chunk(kind, data):
        return struct.pack(">I", len(data)) + kind + data + struct.pack(">I", zlib.crc32(kind + data) & 0xFFFFFFFF)
    ihdr = struct.pack(">IIBBBBB", w, h, 8, 2, 0, 0, 0)
    path.write_bytes(b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", ihdr) + chunk(b"IDAT", zlib.compress(b"")) + chunk(b"IEND", b""))


@pytest.mark.parametrize("kind,match", [
    ("bomb", r"cameras.face_left.image: the photo claims more than 89478485 pixels"),
    ("size", r"cameras.face_left.image: the photo is 512x512 pixels but the camera says .* 1024x1024"),
    ("garbage", r"cameras.face_left.image: 'p.png' is not an image"),
    ("folder", r"cameras.face_left.image: no such file"),
])
def test_photos_checked_from_their_header(tmp_path, kind, match):
    from PIL import Image

    def m(doc):
        doc["cameras"]["face_left"]["image"] = "p.png"
    p = write_mini_case(tmp_path / "ph", mutate=m)
    photo = p.parent / "p.png"
    if kind == "bomb":
        _png_header(photo, 40_000, 40_000)
    elif kind == "size":
        Image.new("RGB", (512, 512)).save(photo)
    elif kind == "garbage":
        photo.write_bytes(b"not an image at all")
    else:
        photo.mkdir()
    with pytest.raises(CaseError, match=match):
        load_case(p)


def test_photo_of_the_right_size_passes(tmp_path):
    from PIL import Image

    p = write_mini_case(tmp_path / "ok", mutate=lambda d: d["cameras"]["face_left"].__setitem__("image", "p.png"))
    Image.new("RGB", (1024, 1024)).save(p.parent / "p.png")
    assert load_case(p).cameras["face_left"].image.endswith("p.png")


def test_over_long_case_path(tmp_path):
    with pytest.raises(CaseError, match="path"):
        load_case(tmp_path / ("c" * 5000) / "case.json")


def test_inside_out_body(tmp_path):
    import trimesh

    p = write_mini_case(tmp_path / "io")
    m = trimesh.load(p.parent / "body.ply", process=False)
    trimesh.Trimesh(m.vertices, m.faces[:, ::-1], process=False).export(p.parent / "body.ply")
    with pytest.raises(CaseError, match=r"body 'body.ply': the mesh is inside out"):
        load_case(p)


def test_body_far_from_the_cameras_names_the_field(tmp_path):
    import trimesh

    from facelift.api import check_case

    p = write_mini_case(tmp_path / "far")
    m = trimesh.load(p.parent / "body.ply", process=False)
    trimesh.Trimesh(m.vertices + [1.2, 0, 0], m.faces, process=False).export(p.parent / "body.ply")
    with pytest.raises(CaseError, match=r"case.json: cameras: CP '.*' triangulates .* m away from the body 'body.ply'"):
        check_case(p)


def test_stl_body_is_welded_not_blamed_on_orientation(tmp_path):
    import trimesh

    p = write_mini_case(tmp_path / "stl", mutate=_set(["body"], "body.stl"))
    m = trimesh.load(p.parent / "body.ply", process=False)
    trimesh.Trimesh(m.vertices, m.faces, process=False).export(p.parent / "body.stl")
    c = load_case(p)
    assert c.body.n_vertices == len(m.vertices) and c.body.n_faces == len(m.faces)


def test_bad_face_index_in_the_body(tmp_path):
    p = write_mini_case(tmp_path / "fi", body="ellipsoid")
    import trimesh

    m = trimesh.load(p.parent / "body.ply", process=False)
    txt = trimesh.exchange.ply.export_ply(m, encoding="ascii").decode().splitlines()
    i = txt.index("end_header") + 1 + len(m.vertices)
    txt[i] = "3 0 1 99999"
    (p.parent / "body.ply").write_text("\n".join(txt) + "\n")
    with pytest.raises(CaseError, match=r"body 'body.ply': face 0 uses vertex 99999, but the file has 642 vertices"):
        load_case(p)


def test_every_cp_in_points_3d_and_no_clicks(tmp_path):
    """A documented case (points_3d for every CP, ``points_2d: {}``) loads and triangulates nothing."""
    from facelift.api import check_case
    from facelift.surgery.template import load_template

    t = load_template("makehuman")
    X = t.cp_positions()

    def m(doc):
        doc["points_3d"] = {n: X[i].tolist() for i, n in enumerate(t.cp_names)}
        doc["points_2d"] = {}
    case, tri = check_case(write_mini_case(tmp_path / "all3d", mutate=m))
    assert len(tri.names) == 0 and len(case.points_3d) == len(t.cp_names)
