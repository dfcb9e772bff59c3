import json
import os

import numpy as np
import pytest
import trimesh
from hypothesis import given, settings, strategies as st

from facelift.errors import InputError, MeshError
from facelift.io.atomic import atomic_write_json, staged_dir
from facelift.io.meshes import read_mesh, write_mesh
from facelift.geometry.mesh import Mesh


def test_roundtrip_formats_keep_order(tmp_path):
    s = trimesh.creation.icosphere(2)
    m = Mesh(s.vertices, s.faces)
    for ext in ("ply", "obj", "glb"):
        r = read_mesh(write_mesh(tmp_path / f"m.{ext}", m))
        assert np.allclose(r.V, m.V, atol=1e-6) and np.array_equal(r.F, m.F), ext


def test_quads_triangulated_and_unreferenced_dropped(tmp_path):
    p = tmp_path / "q.obj"
    p.write_text("v 0 0 0\nv 1 0 0\nv 1 1 0\nv 0 1 0\nv 5 5 5\nf 1 2 3 4\n")
    with pytest.warns(UserWarning, match="dropped 1 unreferenced"):
        m = read_mesh(p)
    assert m.F.shape == (2, 3) and m.n_vertices == 4


@pytest.mark.parametrize("content,match", [
    (b"", "empty|no triangle mesh"),
    (b"ply\nformat binary_little_endian 1.0\nelement vertex 3\n", "truncated PLY|empty|no triangle"),
    (b"v 0 0 0\nv 1 0 0\n", "empty|no triangle|cannot read it as OBJ"),
])
def test_bad_mesh_files(tmp_path, content, match):
    ext = ".obj" if content.startswith(b"v") or content == b"" else ".ply"
    p = tmp_path / f"bad{ext}"
    p.write_bytes(content)
    with pytest.raises((InputError, MeshError), match=match):
        read_mesh(p)


def test_missing_and_unsupported(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_mesh(tmp_path / "none.ply")
    (tmp_path / "a.xyz").write_text("1 2 3\n")
    with pytest.raises(InputError, match="unsupported mesh format '.xyz'"):
        read_mesh(tmp_path / "a.xyz")


def test_staged_dir_is_all_or_nothing(tmp_path):
    final = tmp_path / "out"
    with staged_dir(final) as d:
        atomic_write_json(d / "a.json", {"x": 1})
    assert json.loads((final / "a.json").read_text()) == {"x": 1}
    with pytest.raises(RuntimeError):
        with staged_dir(final) as d:
            atomic_write_json(d / "a.json", {"x": 2})
            raise RuntimeError("boom")
    assert json.loads((final / "a.json").read_text()) == {"x": 1}
    assert sorted(os.listdir(tmp_path)) == ["out"]
    assert oct(os.stat(final / "a.json").st_mode & 0o777) != "0o600"


@settings(max_examples=40, deadline=None)
@given(st.dictionaries(st.text(min_size=1, max_size=8),
                       st.one_of(st.integers(), st.floats(allow_nan=True, allow_infinity=True), st.text(max_size=5)),
                       max_size=6))
def test_json_writer_always_writes_valid_json(tmp_path_factory, doc):
    p = tmp_path_factory.mktemp("j") / "d.json"
    atomic_write_json(p, doc)
    back = json.loads(p.read_text())  # NaN/inf become null: still strict JSON
    assert set(back) == {str(k) for k in doc}


def _ascii_ply(mesh) -> list:
    return trimesh.exchange.ply.export_ply(mesh, encoding="ascii").decode().splitlines()


@pytest.mark.parametrize("face,match", [("3 0 1 9999", "face 0 uses vertex 9999, but the file has 42 vertices"),
                                        ("3 0 -1 2", "face 0 uses vertex -1")])
def test_face_index_out_of_range(tmp_path, face, match):
    s = trimesh.creation.icosphere(1)
    lines = _ascii_ply(s)
    lines[lines.index("end_header") + 1 + len(s.vertices)] = face
    (tmp_path / "b.ply").write_text("\n".join(lines) + "\n")
    with pytest.raises(MeshError, match=match):
        read_mesh(tmp_path / "b.ply")


def test_absurd_coordinates(tmp_path):
    s = trimesh.creation.icosphere(1)
    V = s.vertices.copy()
    V[3] = [1e9, 0, 0]
    trimesh.Trimesh(V, s.faces, process=False).export(tmp_path / "b.ply")
    with pytest.raises(MeshError, match="vertex 3 lies 1e\\+09 units from the origin"):
        read_mesh(tmp_path / "b.ply")


def test_obj_relative_indices_count_back_from_the_line(tmp_path):
    """A streaming exporter's OBJ (each face's vertices written just before it, ``f -3/-1/-1 ...``; one quad) reads
    as the same mesh as its absolute-index form (trimesh alone counted back from the file's end: garbage)."""
    s = trimesh.creation.icosphere(2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    rel, ab = ["o hull"], []
    for i, f in enumerate(F):
        rel += ["v %r %r %r" % tuple(V[j].tolist()) for j in f] + ["vt 0.5 0.5", "vn 0 0 1", "f -3/-1/-1 -2/-1/-1 -1/-1/-1"]
        ab += ["v %r %r %r" % tuple(V[j].tolist()) for j in f] + [f"f {3 * i + 1} {3 * i + 2} {3 * i + 3}"]
    rel += ["v 0 0 5", "v 1 0 5", "v 1 1 5", "v 0 1 5", "f -4 -3 -2 -1"]
    ab += ["v 0 0 5", "v 1 0 5", "v 1 1 5", "v 0 1 5", f"f {3 * len(F) + 1} {3 * len(F) + 2} {3 * len(F) + 3} {3 * len(F) + 4}"]
    (tmp_path / "rel.obj").write_text("\n".join(rel) + "\n")
    (tmp_path / "abs.obj").write_text("\n".join(ab) + "\n")
    a, b = read_mesh(tmp_path / "rel.obj"), read_mesh(tmp_path / "abs.obj")
    assert a.n_faces == len(F) + 2 and a.n_vertices == 3 * len(F) + 4
    assert np.array_equal(a.F, b.F) and np.allclose(a.V, b.V)
    assert np.allclose(a.V[a.F[:len(F)]], V[F])


def test_ply_and_obj_soups_are_welded_with_a_warning(tmp_path):
    """A body whose every triangle has its own three vertices (an exporter splitting vertices) is welded like an STL,
    with a warning; before, each triangle was a hole and the run's first stage filled them one by one for minutes."""
    s = trimesh.creation.icosphere(2)
    soup = trimesh.Trimesh(s.vertices[s.faces].reshape(-1, 3), np.arange(3 * len(s.faces)).reshape(-1, 3), process=False)
    for ext in ("ply", "obj"):
        soup.export(tmp_path / f"s.{ext}")
        with pytest.warns(UserWarning, match="share no vertex"):
            m = read_mesh(tmp_path / f"s.{ext}")
        assert m.n_vertices == len(s.vertices) and m.n_faces == len(s.faces)
        assert np.allclose(m.V[m.F], s.vertices[s.faces], atol=1e-6)


def test_stl_soup_is_welded_in_first_appearance_order(tmp_path):
    s = trimesh.creation.icosphere(2)
    s.export(tmp_path / "s.stl")
    m = read_mesh(tmp_path / "s.stl")
    assert m.n_vertices == len(s.vertices) and m.n_faces == len(s.faces)
    from facelift.geometry.mesh import validate

    validate(m, require=("nonempty", "manifold"))  # one connected, oriented surface again
    assert np.allclose(m.V[m.F], s.vertices[s.faces], atol=1e-6)


def test_staged_dir_writes_the_marker(tmp_path):
    from facelift.io.atomic import MARKER

    with staged_dir(tmp_path / "o", command="unit test") as d:
        (d / "x").write_text("1")
    doc = json.loads((tmp_path / "o" / MARKER).read_text())
    assert doc["facelift_output"] == 1 and doc["command"] == "unit test"


@pytest.mark.parametrize("cut,match", [
    (0.5, r"truncated or damaged PLY: the header declares 42 vertices and 80 faces"),
    (0.999, r"truncated or damaged PLY: the header declares 42 vertices and 80 faces"),
    ("header", r"truncated PLY: the header has no 'end_header' line"),
])
def test_truncated_ply_says_so_in_one_line(tmp_path, cut, match):
    """A cut-off binary PLY names the file and what is wrong, never the reader's internals (review finding)."""
    s = trimesh.creation.icosphere(1)
    data = write_mesh(tmp_path / "whole.ply", Mesh(s.vertices, s.faces)).read_bytes()
    n = data.index(b"end_header") - 5 if cut == "header" else int(len(data) * cut)
    p = tmp_path / "cut.ply"
    p.write_bytes(data[:n])
    with pytest.raises(InputError, match=match) as e:
        read_mesh(p)
    msg = str(e.value)
    assert "\n" not in msg and msg.startswith(str(p)) and "Error" not in msg and "!" not in msg


def _trimesh_ply(V, F, **kw) -> bytes:
    return trimesh.Trimesh(V, F, process=False, validate=False).export(file_type="ply", **kw)


def test_light_ply_writer_writes_trimeshs_bytes(tmp_path):
    """write_mesh's PLY (plyfile's header, numpy records: no trimesh import) is trimesh's file byte for byte."""
    rng = np.random.default_rng(3)
    s = trimesh.creation.icosphere(3)
    for V, F in ((s.vertices, s.faces), (rng.normal(size=(7, 3)) * 1e3, rng.integers(0, 7, (11, 3))),
                 (np.zeros((3, 3)), np.array([[0, 1, 2]]))):
        got = write_mesh(tmp_path / "m.ply", Mesh(V, F)).read_bytes()
        assert got == _trimesh_ply(V, F, encoding="binary")


def test_light_ply_reader_reads_what_trimesh_reads(tmp_path):
    """read_ply_triangles gives trimesh's arrays on the layouts it takes, and declines the others (None)."""
    from facelift.io.meshes import read_ply_triangles

    rng = np.random.default_rng(4)
    s = trimesh.creation.icosphere(2)
    V, F = s.vertices * 0.3 + 0.1, s.faces
    plain = tmp_path / "plain.ply"
    plain.write_bytes(_trimesh_ply(V, F, encoding="binary"))
    # float64 coordinates, big-endian, uint32 indices after a uchar count, extra vertex and face properties
    hdr = (f"ply\nformat binary_big_endian 1.0\nelement vertex {len(V)}\nproperty double x\nproperty double y\n"
           f"property double z\nproperty uchar red\nelement face {len(F)}\nproperty list uchar uint vertex_index\n"
           "property float quality\nend_header\n").encode()
    vr = np.empty(len(V), [("x", ">f8"), ("y", ">f8"), ("z", ">f8"), ("red", "u1")])
    vr["x"], vr["y"], vr["z"], vr["red"] = V[:, 0], V[:, 1], V[:, 2], 7
    fr = np.empty(len(F), [("n", "u1"), ("i", ">u4", (3,)), ("q", ">f4")])
    fr["n"], fr["i"], fr["q"] = 3, F, rng.random(len(F))
    other = tmp_path / "other.ply"
    other.write_bytes(hdr + vr.tobytes() + fr.tobytes())
    for p in (plain, other):
        want = trimesh.load(str(p), process=False, maintain_order=True)
        Vg, Fg = read_ply_triangles(p)
        assert Vg.dtype == np.float64 and Fg.dtype == np.int64
        assert np.array_equal(Vg, np.asarray(want.vertices, float)) and np.array_equal(Fg, want.faces), p.name
        assert np.array_equal(read_mesh(p).V, Vg)
    ascii_ = tmp_path / "ascii.ply"
    ascii_.write_bytes(_trimesh_ply(V, F, encoding="ascii"))
    quads = tmp_path / "quads.ply"
    quads.write_bytes(b"ply\nformat binary_little_endian 1.0\nelement vertex 4\nproperty float x\nproperty float y\n"
                      b"property float z\nelement face 1\nproperty list uchar int vertex_indices\nend_header\n"
                      + np.array([[0, 0, 0], [1, 0, 0], [1, 1, 0], [0, 1, 0]], "<f4").tobytes()
                      + b"\x04" + np.arange(4, dtype="<i4").tobytes())
    cut = tmp_path / "cut.ply"
    cut.write_bytes(plain.read_bytes()[:-20])
    for p in (ascii_, quads, cut):
        assert read_ply_triangles(p) is None, p.name
    assert np.array_equal(read_mesh(ascii_).F, F)  # (trimesh reads the ones it declines)
    assert read_mesh(quads).F.shape == (2, 3)
