"""Issue 12, eleventh pass: the disk cache of derived arrays (keyed, invalidated, atomic) and the MakeHuman
files read through it give the arrays the parsers give, bit for bit."""

from __future__ import annotations

import os

import numpy as np
import pytest

from facelift.io import cache as cache_mod
from facelift.io.cache import cache_path, cached_arrays, content_key


@pytest.fixture
def cache_dir(tmp_path, monkeypatch):
    d = tmp_path / "cache"
    monkeypatch.setenv("FACELIFT_CACHE_DIR", str(d))
    monkeypatch.delenv("FACELIFT_NO_CACHE", raising=False)
    return d


def _builder(calls, value):
    def build():
        calls.append(1)
        return {"x": np.asarray(value), "names": np.array(["a", "bc"]), "flag": np.array([True, False])}
    return build


def test_content_key_depends_on_every_source_version_and_boundaries():
    k = content_key(b"ab", b"c", version=1)
    assert k == content_key(b"ab", b"c", version=1)
    assert k != content_key(b"a", b"bc", version=1)  # the sources' boundaries count
    assert k != content_key(b"ab", b"c", version=2)
    assert k != content_key(b"ab", b"d", version=1)
    assert content_key("é", version=1) == content_key("é".encode(), version=1)


def test_cached_arrays_builds_once_then_reads_the_same_arrays(cache_dir):
    calls = []
    x = np.array([0.1, 1 / 3, -2.5e-300, np.pi])
    key = content_key(b"src", version=1)
    a = cached_arrays("t", key, _builder(calls, x))
    b = cached_arrays("t", key, _builder(calls, x))
    assert len(calls) == 1
    assert cache_path("t", key).is_file()
    for got in (a, b):
        assert got["x"].tobytes() == x.tobytes() and got["x"].dtype == x.dtype
        assert got["names"].tolist() == ["a", "bc"] and got["flag"].dtype == bool
        assert not got["x"].flags.writeable


def test_another_key_or_kind_builds_again(cache_dir):
    calls = []
    cached_arrays("t", content_key(b"one", version=1), _builder(calls, [1]))
    got = cached_arrays("t", content_key(b"two", version=1), _builder(calls, [2]))  # an edited source
    assert got["x"].tolist() == [2]
    cached_arrays("u", content_key(b"one", version=1), _builder(calls, [3]))
    assert len(calls) == 3


@pytest.mark.parametrize("damage", ["truncate", "garbage", "other_key"])
def test_a_damaged_or_foreign_entry_is_rebuilt(cache_dir, damage):
    calls = []
    key = content_key(b"src", version=1)
    cached_arrays("t", key, _builder(calls, [1.0]))
    p = cache_path("t", key)
    if damage == "truncate":
        p.write_bytes(p.read_bytes()[:50])
    elif damage == "garbage":
        p.write_bytes(b"not an npz at all")
    else:  # an entry of another key copied under this name
        other = content_key(b"other", version=1)
        cached_arrays("t", other, _builder(calls, [9.0]))
        cache_path("t", other).replace(p)
        calls.clear()
        calls.append(1)
    got = cached_arrays("t", key, _builder(calls, [1.0]))
    assert got["x"].tolist() == [1.0]
    assert len(calls) == 2
    assert cached_arrays("t", key, _builder(calls, [1.0]))["x"].tolist() == [1.0] and len(calls) == 2  # fixed


def test_written_atomically_and_a_failed_write_costs_only_the_entry(cache_dir, monkeypatch):
    calls = []
    key = content_key(b"src", version=1)
    cached_arrays("t", key, _builder(calls, [1]))
    assert sorted(os.listdir(cache_dir)) == [cache_path("t", key).name]  # no temporary file left beside it

    def refuse(path, data):
        raise PermissionError(13, "read-only", str(path))

    monkeypatch.setattr(cache_mod, "atomic_write_bytes", refuse)
    key2 = content_key(b"other", version=1)
    got = cached_arrays("t", key2, _builder(calls, [2]))  # no exception: the run goes on
    assert got["x"].tolist() == [2] and not cache_path("t", key2).exists()


def test_no_cache_builds_every_time_and_writes_nothing(cache_dir, monkeypatch):
    monkeypatch.setenv("FACELIFT_NO_CACHE", "1")
    calls = []
    key = content_key(b"src", version=1)
    for _ in range(2):
        assert cached_arrays("t", key, _builder(calls, [1]))["x"].tolist() == [1]
    assert len(calls) == 2 and not cache_dir.exists()


def test_object_arrays_are_refused(cache_dir):
    with pytest.raises(ValueError, match="object"):
        cached_arrays("t", content_key(b"x", version=1), lambda: {"o": np.array([None, 1], dtype=object)})


# ------------------------------------------------------------------ the MakeHuman files through the cache

def _anny():
    from facelift.capture import makehuman as mh

    try:
        mh.data_dir()
    except Exception as e:  # (no anny data: nothing to compare)
        pytest.skip(f"no MakeHuman data: {e}")
    return mh


def test_base_obj_through_the_cache_is_the_parsers_bit_for_bit(cache_dir):
    mh = _anny()
    path = mh.data_dir() / "mpfb2" / "3dobjs" / "base.obj"
    ref = mh._parse_obj(path)
    for _ in range(2):  # built (and stored), then read back
        got = mh._parse_obj_cached(path)
        for f in ("V", "quads", "uv"):
            a, b = getattr(got, f), getattr(ref, f)
            assert a.dtype == b.dtype and a.shape == b.shape and a.tobytes() == b.tobytes(), f
            assert not a.flags.writeable
        assert list(got.groups) == list(ref.groups)
        assert all(got.groups[n].dtype == np.int64 and np.array_equal(got.groups[n], ref.groups[n]) for n in ref.groups)
    assert len(list(cache_dir.glob("makehuman-obj-*.npz"))) == 1


def test_faceunits_through_the_cache_are_read_targets_bit_for_bit(cache_dir):
    mh = _anny()
    from facelift.animation import faceunits as fu

    fu._faceunits_bundle.cache_clear()
    fu.faceunit.cache_clear()
    try:
        for _ in range(2):
            fu._faceunits_bundle.cache_clear()
            fu.faceunit.cache_clear()
            for n in fu.ARKIT_NAMES:
                i, d = fu.faceunit(n)
                ri, rd = mh._read_target_cached.__wrapped__(str(fu.faceunit_path(n).resolve()))
                assert i.dtype == ri.dtype and i.tobytes() == ri.tobytes(), n
                assert d.dtype == rd.dtype and d.shape == rd.shape and d.tobytes() == rd.tobytes(), n
                assert not i.flags.writeable and not d.flags.writeable
        assert len(list(cache_dir.glob("makehuman-faceunits-*.npz"))) == 1
    finally:
        fu._faceunits_bundle.cache_clear()
        fu.faceunit.cache_clear()


# ------------------------------------------------------------------ the command's allocator (facelift.allocator)

_TOUCH = r"""
import json, resource, sys
import numpy as np
from facelift.allocator import tune_malloc
on = tune_malloc()
def touch():  # page faults of filling a fresh 64 MB array, freed after
    a = np.empty(8 << 20)
    f0 = resource.getrusage(resource.RUSAGE_SELF).ru_minflt
    a.fill(1.0)
    f = resource.getrusage(resource.RUSAGE_SELF).ru_minflt - f0
    del a
    return f
print(json.dumps({"on": on, "again": tune_malloc(), "faults": [touch() for _ in range(4)]}))
"""


def _touch(mode):
    import json
    import subprocess
    import sys

    env = dict(os.environ, FACELIFT_MALLOC=mode)
    p = subprocess.run([sys.executable, "-c", _TOUCH], capture_output=True, text=True, env=env, timeout=60)
    assert p.returncode == 0, p.stderr[-2000:]
    return json.loads(p.stdout.strip().splitlines()[-1])


def test_tuned_malloc_reuses_freed_pages_and_default_leaves_glibc_alone():
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("glibc only")
    default, tuned = _touch("default"), _touch("on")
    assert default["on"] is False and default["again"] is False
    if not tuned["on"]:
        pytest.skip("not glibc")
    assert tuned["again"] is True  # once per process, the first answer after
    # glibc's default: each 64 MB array is a fresh mmap, faulted in again; tuned: the freed heap block is reused
    assert min(default["faults"][1:]) > 0
    assert max(tuned["faults"][1:]) <= 2


def test_importing_facelift_leaves_the_allocator_alone():
    """Only the process's own ``facelift run`` tunes it (:func:`facelift.cli.cmd_run`, ``main`` without ``argv``)."""
    import json
    import subprocess
    import sys

    if not sys.platform.startswith("linux"):
        pytest.skip("glibc only")
    code = _TOUCH.replace("on = tune_malloc()", "import facelift, facelift.api, facelift.cli\n"
                          "facelift.cli.main(['validate', '/nonexistent/case.json'])\non = None") \
                 .replace('"again": tune_malloc(), ', "")
    p = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120,
                       env={k: v for k, v in os.environ.items() if k != "FACELIFT_MALLOC"})
    assert p.returncode == 0, p.stderr[-2000:]
    got = json.loads(p.stdout.strip().splitlines()[-1])
    assert min(got["faults"][1:]) > 0  # glibc's defaults: every fresh 64 MB array faulted in again


# ------------------------------------------------------------------ validate(groups=): one sort of the edges

def _meshes():
    import trimesh

    from facelift.geometry.mesh import Mesh

    s = trimesh.creation.icosphere(subdivisions=2)
    V, F = np.asarray(s.vertices), np.asarray(s.faces)
    out = {"sphere": Mesh(V, F), "open": Mesh(V, F[5:])}
    rng = np.random.default_rng(3)
    P = rng.random((7, 3))  # two tetrahedra sharing vertex 0 (an hourglass: a bow-tie vertex)
    hg = np.array([[0, 1, 2], [0, 2, 3], [0, 3, 1], [1, 3, 2], [0, 4, 5], [0, 5, 6], [0, 6, 4], [4, 6, 5]])
    out["hourglass"] = Mesh(P, hg)
    out["fin"] = Mesh(P, np.array([[0, 1, 2], [0, 2, 1], [0, 1, 3]]))  # edge (0, 1) in three faces
    return out


@pytest.mark.parametrize("name", ["sphere", "open", "hourglass", "fin"])
def test_validate_with_the_callers_groups_gives_the_same_verdict(name):
    from facelift.errors import MeshError
    from facelift.geometry.mesh import validate
    from facelift.geometry.topology import edge_face_counts, edge_groups, non_manifold_vertices

    m = _meshes()[name]

    def verdict(**kw):
        try:
            validate(m, require=("nonempty", "manifold"), **kw)
            return "ok"
        except MeshError as e:
            return str(e)

    got = verdict(groups=edge_groups(m.F))
    assert got == verdict()
    # the verdict the single helpers give
    bad_e = (edge_face_counts(m.F)[1] > 2).any()
    bad_v = len(non_manifold_vertices(m.F, m.n_vertices)) > 0
    assert (got == "ok") == (not bad_e and not bad_v)
    assert ("edge" in got) == bad_e and ("vertex" in got) == (bad_v and not bad_e)


def test_load_case_counts_the_boundary_from_the_shared_groups(tmp_path):
    from conftest import write_mini_case

    from facelift.geometry.topology import edge_face_counts
    from facelift.io.case import load_case

    case = load_case(write_mini_case(tmp_path))
    assert case.body_boundary_edges == int((edge_face_counts(case.body.F)[1] == 1).sum())


# ------------------------------------------------------------------ Mesh shares what nobody can write, copies the rest

def test_mesh_shares_frozen_owned_arrays_and_copies_everything_else():
    from facelift.geometry.mesh import Mesh

    V = np.random.default_rng(0).random((4, 3))
    F = np.array([[0, 1, 2], [0, 2, 3]])
    m = Mesh(V, F)
    assert m.V is not V and m.F is not F  # writable: copied, so that writing the original changes nothing
    V[0] = 9.0
    assert m.V[0, 0] != 9.0 and not m.V.flags.writeable
    m2 = m.with_(V=m.V * 2)
    assert m2.F is m.F  # another mesh's (read-only, owns its memory): shared
    view = m.V[:, :]  # a read-only view: its base decides, copied
    base = np.array(V)
    ro_view = base.view()
    ro_view.setflags(write=False)
    m3 = Mesh(ro_view, F)
    assert m3.V is not ro_view
    base[1] = 7.0  # written through the writable base: the mesh keeps its copy
    assert m3.V[1, 0] != 7.0
    fresh = np.array(V)
    fresh.setflags(write=False)
    assert Mesh(fresh, F).V is fresh
    assert Mesh(view, F).V is not view


def test_compact_freezes_its_fresh_arrays_and_keeps_the_values():
    from facelift.surgery.pipeline import _compact

    V = np.arange(18, dtype=float).reshape(6, 3)
    F = np.array([[0, 2, 3], [3, 2, 5]])
    mesh, cps = _compact(V, F, np.array([4]))
    assert mesh.V.tolist() == V[[0, 2, 3, 4, 5]].tolist()
    assert mesh.F.tolist() == [[0, 1, 2], [2, 1, 4]] and cps.tolist() == [3]
    assert not mesh.V.flags.writeable and not mesh.F.flags.writeable


def test_no_home_no_cache_but_the_arrays(monkeypatch):
    from pathlib import Path

    monkeypatch.delenv("FACELIFT_CACHE_DIR", raising=False)
    monkeypatch.delenv("XDG_CACHE_HOME", raising=False)
    monkeypatch.delenv("FACELIFT_NO_CACHE", raising=False)

    def no_home():
        raise RuntimeError("Could not determine home directory.")

    monkeypatch.setattr(Path, "home", staticmethod(no_home))
    calls = []
    assert cache_mod.cache_enabled() is False
    got = cached_arrays("t", content_key(b"x", version=1), _builder(calls, [5]))
    assert got["x"].tolist() == [5] and len(calls) == 1


def test_the_key_follows_the_builders_code_and_an_entry_missing_an_array_is_built_again(cache_dir, tmp_path):
    """Review: two branches sharing one cache folder, one with a changed parser and no format bump, read each
    other's entries; an entry with the right key but other arrays crashed the reader (KeyError)."""
    import types

    mod = types.ModuleType("fake_parser")
    src = tmp_path / "fake_parser.py"
    src.write_text("def parse(): return 1\n")
    mod.__file__ = str(src)
    k1 = content_key(b"data", version=1, code=(mod,))
    src.write_text("def parse(): return 2\n")
    assert content_key(b"data", version=1, code=(mod,)) != k1
    assert content_key(b"data", version=1, code=(content_key,)) != content_key(b"data", version=1)
    calls = []
    cached_arrays("k", k1, lambda: {"other": np.zeros(2)})  # an entry under this key with the wrong arrays
    got = cached_arrays("k", k1, _builder(calls, [1, 2]), names=("x", "names", "flag"))
    assert calls == [1] and got["x"].tolist() == [1, 2]
    got = cached_arrays("k", k1, _builder(calls, [1, 2]), names=("x", "names", "flag"))
    assert calls == [1]  # the good entry written in its place is read
