"""Binary glTF export (:mod:`facelift.io.gltf`, :mod:`facelift.animation.export`).

Read back with pygltflib; validated with the Khronos glTF validator (npm
``gltf-validator``) and played in three.js in headless Chromium when node and
the project's node_modules (``scripts/setup.sh`` installs them) are there: those
tests skip, saying so, when they are not.
"""

from __future__ import annotations

import functools
import http.server
import json
import shutil
import struct
import subprocess
import threading
from pathlib import Path

import numpy as np
import pytest
import trimesh

from facelift.errors import InputError
from facelift.io.gltf import frame_to_gltf, read_glb_targets, write_glb

ROOT = Path(__file__).resolve().parents[1]
TOOLS = Path(__file__).resolve().parent / "gltf_tools"
NODE_MODULES = ROOT / "node_modules"


def _sphere():
    s = trimesh.creation.icosphere(subdivisions=2, radius=1.0)
    return np.asarray(s.vertices), np.asarray(s.faces)


def _checker(n=8, k=2):
    a = ((np.indices((n, n)) // k).sum(0) % 2).astype(np.uint8) * 255
    return np.dstack([a, 255 - a, np.full_like(a, 128)])


def _accessor_array(gl, blob, i):
    """Decode accessor ``i`` (dense, or zeros plus sparse) to a float/int array of shape (count, k)."""
    import pygltflib as g

    a = gl.accessors[i]
    k = {"SCALAR": 1, "VEC2": 2, "VEC3": 3, "VEC4": 4}[a.type]
    dt = {g.FLOAT: np.float32, g.UNSIGNED_INT: np.uint32}[a.componentType]

    def view(v, count, width, dtype, offset=0):
        bv = gl.bufferViews[v]
        return np.frombuffer(blob, dtype, count * width, bv.byteOffset + (offset or 0)).reshape(count, width)

    out = view(a.bufferView, a.count, k, dt, a.byteOffset).copy() if a.bufferView is not None else np.zeros((a.count, k), dt)
    if a.sparse is not None:
        idx = view(a.sparse.indices.bufferView, a.sparse.count, 1, np.uint32).ravel()
        out[idx] = view(a.sparse.values.bufferView, a.sparse.count, k, dt)
    return out


@pytest.fixture(scope="module")
def small_glb(tmp_path_factory):
    V, F = _sphere()
    D = np.zeros_like(V)
    D[V[:, 2] > 0.5] = [0.0, 0.0, 0.25]
    morphs = {"jawOpen": D, "eyeBlinkLeft": np.zeros_like(V), "mouthSmileLeft": -D}
    eye = {"vertices": 0.1 * V + [2.0, 0.0, 0.0], "faces": F, "pivot": [2.0, 0.0, 0.0],
           "morph_targets": {"eyeLookUpLeft": 0.01 * D}}
    uv = 0.5 * (V[:, :2] + 1)
    p = write_glb(tmp_path_factory.mktemp("glb") / "small.glb", V, F, normals=V * 3, uv=uv, texture=_checker(),
                  morph_targets=morphs, extra_meshes={"eye_left": eye, "teeth_upper": (0.2 * V, F)},
                  nodes={"nose_tip": [0.0, 0.0, 1.0], "chin": [0, -1, 0.5]},
                  root_matrix=frame_to_gltf([0, 0, 1], [0, -1, 0]), vertex_map=np.arange(len(V))[::-1])
    return p, V, F, morphs, uv


def test_round_trip_of_mesh_morph_targets_uv_texture_and_nodes(small_glb):
    import pygltflib as g

    p, V, F, morphs, uv = small_glb
    gl = g.GLTF2().load(str(p))
    blob = gl.binary_blob()
    mesh = next(m for m in gl.meshes if m.name == "result")
    assert mesh.extras["targetNames"] == list(morphs) and mesh.weights == [0.0] * 3
    prim = mesh.primitives[0]
    assert np.allclose(_accessor_array(gl, blob, prim.attributes.POSITION), V.astype(np.float32))
    assert np.array_equal(_accessor_array(gl, blob, prim.indices).reshape(-1, 3), F)
    assert np.allclose(np.linalg.norm(_accessor_array(gl, blob, prim.attributes.NORMAL), axis=1), 1, atol=1e-6)
    assert np.allclose(_accessor_array(gl, blob, prim.attributes.TEXCOORD_0), uv.astype(np.float32))
    vmap = _accessor_array(gl, blob, getattr(prim.attributes, "_FACELIFT_VERTEX"))  # each vertex's source index
    assert np.array_equal(vmap.ravel(), np.arange(len(V))[::-1])
    for t, name in zip(prim.targets, mesh.extras["targetNames"]):
        t = g.Attributes(**t) if isinstance(t, dict) else t
        acc = gl.accessors[t.POSITION]
        got = _accessor_array(gl, blob, t.POSITION).astype(np.float64)
        assert np.array_equal(got, morphs[name].astype(np.float32)), name
        moved = int((np.abs(morphs[name]).max(1) > 0).sum())
        # sparse: only the moved rows are stored, and a target that moves nothing stores none
        assert (acc.sparse.count if acc.sparse else 0) == moved and acc.bufferView is None
        assert np.allclose(acc.min, np.minimum(got.min(0), 0)) and np.allclose(acc.max, np.maximum(got.max(0), 0))
    # the texture is the checker, losslessly
    from io import BytesIO

    from PIL import Image

    img = gl.images[0]
    bv = gl.bufferViews[img.bufferView]
    png = blob[bv.byteOffset:bv.byteOffset + bv.byteLength]
    assert img.mimeType == "image/png" and np.array_equal(np.asarray(Image.open(BytesIO(png))), _checker())
    assert gl.materials[prim.material].pbrMetallicRoughness.baseColorTexture.index == 0
    names = {n.name: n for n in gl.nodes}
    assert {"result", "eye_left", "teeth_upper", "landmarks", "nose_tip", "chin", "facelift"} <= set(names)
    assert names["eye_left"].translation == [2.0, 0.0, 0.0]
    eye_mesh = gl.meshes[names["eye_left"].mesh]
    assert eye_mesh.extras["targetNames"] == ["eyeLookUpLeft"]
    # the eye's vertices are stored relative to its pivot
    ev = _accessor_array(gl, blob, eye_mesh.primitives[0].attributes.POSITION)
    assert np.allclose(ev, 0.1 * V, atol=1e-6)
    # z up, -y front -> glTF y up, +z front (column-major matrix)
    M = np.array(names["facelift"].matrix).reshape(4, 4).T
    assert np.allclose(M[:3, :3] @ [0, 0, 1], [0, 1, 0]) and np.allclose(M[:3, :3] @ [0, -1, 0], [0, 0, 1])
    assert read_glb_targets(p)["result"]["targetNames"] == list(morphs)


def test_a_bad_vertex_map_is_refused(tmp_path):
    V, F = _sphere()
    with pytest.raises(InputError, match="vertex_map"):
        write_glb(tmp_path / "x.glb", V, F, vertex_map=np.arange(len(V) - 1))
    with pytest.raises(InputError, match="vertex_map"):
        write_glb(tmp_path / "x.glb", V, F, vertex_map=-np.ones(len(V), int))
    assert not (tmp_path / "x.glb").exists()


def test_trimesh_reads_it(small_glb):
    p, V, F, *_ = small_glb
    s = trimesh.load(str(p))
    assert isinstance(s, trimesh.Scene) and len(s.geometry) == 3
    assert sum(len(g.faces) for g in s.geometry.values()) == 3 * len(F)


def test_bad_inputs_are_named(tmp_path):
    V, F = _sphere()
    with pytest.raises(InputError, match="morph target 'jawOpen'"):
        write_glb(tmp_path / "a.glb", V, F, morph_targets={"jawOpen": np.zeros((3, 3))})
    with pytest.raises(InputError, match="faces"):
        write_glb(tmp_path / "a.glb", V, F + len(V))
    with pytest.raises(InputError, match="uv"):
        write_glb(tmp_path / "a.glb", V, F, uv=np.zeros((2, 2)))
    with pytest.raises(InputError, match="texture"):
        write_glb(tmp_path / "a.glb", V, F, uv=np.zeros((len(V), 2)), texture=np.zeros((4, 4), np.float64))
    assert not (tmp_path / "a.glb").exists()


# ---------------------------------------------------------------- the Khronos validator and three.js

def _node_tool(package):
    node = shutil.which("node")
    if node is None:
        pytest.skip("node is not installed (Debian nodejs; scripts/setup.sh installs it)")
    if not (NODE_MODULES / package / "package.json").is_file():
        pytest.skip(f"npm package {package} is not installed in {NODE_MODULES} (scripts/setup.sh runs npm ci)")
    return node


def validate(path) -> dict:
    node = _node_tool("gltf-validator")
    out = subprocess.run([node, str(TOOLS / "validate.mjs"), str(path)], cwd=ROOT, capture_output=True, text=True,
                         timeout=120, check=True)
    return json.loads(out.stdout)


def test_small_glb_is_valid(small_glb):
    rep = validate(small_glb[0])
    assert rep["issues"]["numErrors"] == 0 and rep["issues"]["numWarnings"] == 0, rep["issues"]["messages"][:5]
    assert rep["info"]["hasMorphTargets"] and rep["info"]["hasTextures"]


@pytest.fixture(scope="module")
def demo_glb(demo_output, tmp_path_factory):
    """``facelift export`` on the demo's output folder (a copy), as the command line runs it."""
    from facelift.cli import main

    d = tmp_path_factory.mktemp("demo_glb") / "out"
    shutil.copytree(demo_output.dir, d)
    assert main(["export", str(d), "--format", "glb"]) == 0
    return d / "result.glb"


def test_demo_glb_has_the_52_arkit_targets_and_the_helpers(demo_glb):
    from facelift.animation.faceunits import ARKIT_NAMES

    t = read_glb_targets(demo_glb)
    assert t["result"]["targetNames"] == list(ARKIT_NAMES) and t["result"]["n_targets"] == 52
    assert {"eye_left", "eye_right", "teeth_upper", "teeth_lower", "tongue"} <= set(t)
    assert "jawOpen" in t["teeth_lower"]["targetNames"] and "eyeLookUpLeft" in t["eye_left"]["targetNames"]
    assert demo_glb.stat().st_size < 8e6  # sparse targets: 52 expressions cost a few MB


def test_demo_glb_is_valid(demo_glb):
    rep = validate(demo_glb)
    assert rep["issues"]["numErrors"] == 0 and rep["issues"]["numWarnings"] == 0, rep["issues"]["messages"][:5]


@pytest.fixture(scope="module")
def served(demo_glb, tmp_path_factory):
    """A loopback HTTP server for the page, three.js (node_modules) and the demo's glb."""
    _node_tool("three")
    root = tmp_path_factory.mktemp("served")
    (root / "node_modules").symlink_to(NODE_MODULES)
    shutil.copy(TOOLS / "three_morph.html", root / "index.html")
    shutil.copy(demo_glb, root / "demo.glb")

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def log_message(self, *a):
            pass

    srv = http.server.ThreadingHTTPServer(("127.0.0.1", 0), functools.partial(Quiet, directory=str(root)))
    th = threading.Thread(target=srv.serve_forever, daemon=True)
    th.start()
    try:
        yield f"http://127.0.0.1:{srv.server_address[1]}"
    finally:
        srv.shutdown()
        srv.server_close()


@pytest.fixture(scope="module")
def chromium(tmp_path_factory):
    try:
        from selenium import webdriver
        from selenium.webdriver.chrome.service import Service
    except ImportError:
        pytest.skip("selenium is not installed")
    from facelift.viz.viewer import CHROMIUM_FLAGS

    chrome, driver = shutil.which("chromium"), shutil.which("chromedriver")
    if not chrome or not driver:
        pytest.skip("headless Chromium and chromedriver are not installed (apt-get install chromium chromium-driver)")
    opts = webdriver.ChromeOptions()
    opts.binary_location = chrome
    for a in (*CHROMIUM_FLAGS, "--window-size=500,500", "--force-device-scale-factor=1",
              f"--user-data-dir={tmp_path_factory.mktemp('chromium-profile')}"):
        opts.add_argument(a)
    d = webdriver.Chrome(service=Service(driver), options=opts)
    try:
        yield d
    finally:
        d.quit()


def _play(chromium, url, target, timeout=60.0):
    import time

    chromium.get(f"{url}/index.html?glb=demo.glb&target={target}")
    t0 = time.time()
    while time.time() - t0 < timeout:
        r = chromium.execute_script("return window.__result || null")
        if r is not None:
            return r
        time.sleep(0.2)
    raise AssertionError(f"three.js did not finish in {timeout} s: {chromium.get_log('browser')}")


def test_three_js_plays_jaw_open_in_the_mouth_region_only(served, chromium):
    r = _play(chromium, served, "jawOpen")
    assert "error" not in r, r
    assert r["targets"] == 52 and {"result", "teeth_lower", "tongue"} <= set(r["meshes"])
    assert r["covered"] > 20000  # the face fills the frame
    assert r["inside"] > 2000 and r["outside"] == 0, r
    # the moved region is the lower face: below the nasion (GL rows grow upwards), down to below the chin
    # the changed pixels are the lower face: below the nasion (GL rows grow upwards), down past the chin; above
    # the nasion only the band's sub-millimetre tail moves (a few pixels at the temples)
    rows = np.array(r["rows"])
    assert rows.sum() == r["inside"]
    above = rows[int(np.ceil(r["nasion"][1])):].sum()
    assert above < 0.02 * rows.sum(), (above, rows.sum())
    assert r["changed"][1] < r["chin"][1]
