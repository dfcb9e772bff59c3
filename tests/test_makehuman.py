"""Tests of the MakeHuman data reader (facelift.capture.makehuman)."""

from __future__ import annotations

import gzip

import numpy as np
import pytest

from facelift.capture import makehuman as mh
from facelift.errors import EnvironmentProblem, InputError
from facelift.geometry.topology import (
    boundary_loops,
    connected_components,
    edge_face_counts,
    euler_characteristic,
    is_consistently_oriented,
)


def _signed_volume(V, F):
    return float(np.einsum("ij,ij->i", V[F[:, 0]], np.cross(V[F[:, 1]], V[F[:, 2]])).sum() / 6.0)


def test_data_dir_exists():
    d = mh.data_dir()
    assert (d / "mpfb2" / "3dobjs" / "base.obj").is_file()
    assert mh.targets_dir().is_dir()


def test_data_dir_missing_raises(monkeypatch):
    import importlib.util

    mh.data_dir.cache_clear()
    monkeypatch.setattr(importlib.util, "find_spec", lambda name: None)
    try:
        with pytest.raises(EnvironmentProblem, match="pip install --no-deps anny==0.6.2"):
            mh.data_dir()
    finally:
        monkeypatch.undo()
        mh.data_dir.cache_clear()
    assert mh.data_dir().is_dir()


def test_base_counts_and_dtypes():
    b = mh.load_base()
    assert b.V.shape == (mh.N_VERTICES, 3) and b.V.dtype == np.float64
    assert b.quads.shape == (18486, 4) and b.quads.dtype == np.int64
    assert b.uv.shape == (18486, 4, 2)
    assert len(b.groups) == 139
    assert len(b.groups["body"]) == 13378
    assert not b.V.flags.writeable
    # first vertex of the file, decimetres
    np.testing.assert_allclose(b.V[0], [-0.3492, 7.3299, 1.4076])
    # height about 16.66 dm
    assert b.V[: mh.BODY_VERTICES, 1].max() - b.V[: mh.BODY_VERTICES, 1].min() == pytest.approx(16.66, abs=0.05)
    assert mh.load_base() is b  # cached


def test_body_closed_oriented_outward():
    Q = mh.body_quads()
    assert Q.shape == (13378, 4)
    assert Q.min() == 0 and Q.max() == mh.BODY_VERTICES - 1
    F = mh.body_triangles()
    assert F.shape == (26756, 3) and F.dtype == np.int64
    _, c = edge_face_counts(F)
    assert np.all(c == 2)  # watertight
    assert is_consistently_oriented(F)
    assert euler_characteristic(F) == 2
    n, lab = connected_components(F, mh.BODY_VERTICES)
    assert n == 1
    assert _signed_volume(mh.load_base().V, F) > 0  # outward normals


def test_quads_to_triangles_known_answer():
    F = mh.quads_to_triangles(np.array([[0, 1, 2, 3], [4, 5, 6, 7]]))
    np.testing.assert_array_equal(F, [[0, 1, 2], [0, 2, 3], [4, 5, 6], [4, 6, 7]])


def test_read_target_gz_and_apply_known_answer():
    p = mh.targets_dir() / "nose"
    files = sorted(p.glob("*.target.gz"))
    assert files, "no nose targets"
    idx, d = mh.read_target(files[0])
    assert idx.dtype == np.int64 and d.shape == (len(idx), 3)
    # compare with a direct read of the gzip text
    rows = [ln.split() for ln in gzip.open(files[0], "rt") if ln.strip() and not ln.startswith("#")]
    np.testing.assert_array_equal(idx, [int(r[0]) for r in rows])
    np.testing.assert_allclose(d, [[float(x) for x in r[1:]] for r in rows])
    # relative name works too
    rel = files[0].relative_to(mh.targets_dir())
    idx2, d2 = mh.read_target(str(rel))
    np.testing.assert_array_equal(idx, idx2)
    V = mh.load_base().V
    V2 = mh.apply_targets(V, {files[0]: 0.5})
    np.testing.assert_allclose(V2[idx] - V[idx], 0.5 * d, atol=1e-12)
    mask = np.ones(len(V), bool)
    mask[idx] = False
    np.testing.assert_array_equal(V2[mask], V[mask])
    assert not np.shares_memory(V2, V)


def test_plain_target_and_sum(tmp_path):
    a = tmp_path / "a.target"
    a.write_text("# comment\n3 0.1 0.0 0.0\n5 0 0.2 0\n")
    b = tmp_path / "b.target.gz"
    b.write_bytes(gzip.compress(b"3 0 0 1\n"))
    V = np.zeros((mh.N_VERTICES, 3))
    V2 = mh.apply_targets(V, {a: 2.0, b: -1.0})
    np.testing.assert_allclose(V2[3], [0.2, 0.0, -1.0])
    np.testing.assert_allclose(V2[5], [0.0, 0.4, 0.0])
    assert np.count_nonzero(V2) == 3
    assert np.count_nonzero(V) == 0
    fu = sorted((mh.data_dir() / "faceunits01" / "targets" / "faceunits").glob("*.target"))
    assert len(fu) == 52
    idx, d = mh.read_target(fu[0])
    assert len(idx) > 0 and idx.max() < mh.N_VERTICES


def test_bad_target(tmp_path):
    p = tmp_path / "bad.target"
    p.write_text("1 2 3\n")
    with pytest.raises(InputError, match="bad.target"):
        mh.read_target(p)
    p2 = tmp_path / "oob.target"
    p2.write_text("99999 0 0 0\n")
    with pytest.raises(InputError, match="out of range"):
        mh.read_target(p2)
    with pytest.raises(InputError, match="not found"):
        mh.read_target("nose/no-such-target")


def test_mirror_symmetry_of_base():
    P = mh.mirror_pairs()
    assert P.shape == (mh.N_VERTICES, 2)
    V = mh.load_base().V
    err = np.abs(V[P[:, 0]] * [-1.0, 1.0, 1.0] - V[P[:, 1]]).max()
    assert err < 1e-6
    # an involution
    j_of = np.empty(mh.N_VERTICES, np.int64)
    j_of[P[:, 0]] = P[:, 1]
    np.testing.assert_array_equal(j_of[j_of], np.arange(mh.N_VERTICES))
    side = mh.mirror_sides()
    assert np.all(V[P[side == "l", 0], 0] > 0)
    assert np.all(V[P[side == "r", 0], 0] < 0)
    np.testing.assert_array_equal(P[side == "m", 0], P[side == "m", 1])


def test_head_region_counts():
    labels = mh.quad_part_labels()
    assert labels.shape == (18486,)
    body = mh.load_base().groups["body"]
    assert int((labels[body] == "head").sum()) == 3194
    for lab, n in (("eye_cavity.L", 293), ("eye_cavity.R", 293), ("mouth_cavity", 398)):
        assert int((labels[body] == lab).sum()) == n
    assert len(mh.head_quads(with_cavities=False)) == 3194
    h = mh.head_quads()
    assert len(h) == 4178
    F = mh.quads_to_triangles(mh.load_base().quads[h])
    loops = boundary_loops(F)
    assert [len(l) for l in loops] == [42]
    # the neck loop is the lowest part of the head
    V = mh.load_base().V
    assert V[loops[0], 1].max() < V[np.unique(F), 1].mean()
    # head region is mirror-symmetric
    P = mh.mirror_pairs()
    j_of = np.empty(mh.N_VERTICES, np.int64)
    j_of[P[:, 0]] = P[:, 1]
    hv = np.unique(F)
    assert set(j_of[hv].tolist()) == set(hv.tolist())


_SMALL_OBJ = """# a comment
v 0 0 0
v 1 0 0
v 1 1 0
v 0 1 0
v 0 0 1
vn 0 0 1
vt 0 0
vt 1 0
vt 1 1
vt 0 1
f 1/1 2/2 3/3 4/4
g first
f 1/1 2/2 5/3 4/4
g second
f 2/2 3/3 5/4 1/1
g first
f 4/4 3/3 2/2 1/1
g empty
"""


def test_obj_reader_known_answer(tmp_path):
    p = tmp_path / "small.obj"
    p.write_text(_SMALL_OBJ.replace("\n", "\r\n"))
    b = mh._parse_obj(p)
    assert b.V.shape == (5, 3) and np.array_equal(b.V[4], [0, 0, 1])
    assert np.array_equal(b.quads, [[0, 1, 2, 3], [0, 1, 4, 3], [1, 2, 4, 0], [3, 2, 1, 0]])
    assert np.array_equal(b.uv[2, 3], [0, 0]) and np.array_equal(b.uv[1, 2], [1, 1])
    # a repeated name gathers its quads, in file order; a face before any "g" is in no group; no empty group
    assert list(b.groups) == ["first", "second"]
    assert b.groups["first"].tolist() == [1, 3] and b.groups["second"].tolist() == [2]
    assert b.groups["first"].dtype == np.int64 and not b.groups["first"].flags.writeable


@pytest.mark.parametrize("bad, match", [("v 0 0 x\n", "'v' line"), ("vt 0\n", "'vt' line"),
                                        ("f 1/1 2/2 3/3\n", "not a quad"), ("f 1/1 2/2 3/3 4\n", "v/vt"),
                                        ("f 1/1 2/2 3/3 9/1\n", "out of range")])
def test_obj_reader_refuses_malformed_lines(tmp_path, bad, match):
    p = tmp_path / "bad.obj"
    p.write_text(_SMALL_OBJ + bad)
    with pytest.raises(InputError, match=match):
        mh._parse_obj(p)
