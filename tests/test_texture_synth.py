"""Texturing's ground truth (issue 14) and its command: colour photographs in ``facelift synth``, ``facelift texture``."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from facelift.capture import skin
from facelift.capture.synth import capture
from facelift.surgery.template import load_template


@pytest.fixture(scope="module")
def small_capture():
    return capture(seed=3, image_size=256, voxel=0.016, n_ring=6)


def test_synth_photographs_ring_and_holdout_in_colour(small_capture):
    cap = small_capture
    tex = cap.texture
    assert set(tex["cameras"]) == {f"ring_{i:02d}" for i in range(6)}
    assert set(tex["holdout"]) == {"holdout"} and "holdout" not in cap.case["cameras"]
    assert tex["holdout_azimuth_deg"] == 0.0  # the default views are +-30, +-60: the spare one is frontal
    for name, cam in {**tex["cameras"], **tex["holdout"]}.items():
        assert cam["image"] == f"photos/{name}.png"
        assert cap.photos[name].shape == (cam["height"], cam["width"], 3)
    assert cap.photos["ring_00"].shape[:2] == (800, 600)  # the ring at half its 1200 x 1600
    # colour: the skin is warmer than grey, and every photograph has its own recorded gain
    ph = cap.photos["holdout"].astype(float)
    fg = np.abs(ph - ph[0, 0]).sum(axis=2) > 30
    assert (ph[fg, 0] - ph[fg, 2]).mean() > 15
    gains = tex["ground_truth"]["gains"]
    assert set(gains) == set(cap.photos) and len({tuple(g) for g in gains.values()}) == len(gains)


def test_texture_photos_can_be_left_out():
    cap = capture(seed=3, image_size=128, voxel=0.024, n_ring=4, ring_photos=False, holdout=False)
    assert cap.texture is None and set(cap.photos) == set(cap.case["cameras"])


def test_template_uvs_come_from_makehuman():
    T = load_template("makehuman")
    uv = skin.template_corner_uv(T)
    ok = np.isfinite(uv).all(axis=(1, 2))
    assert ok.mean() > 0.95  # the pocket caps are not MakeHuman triangles
    assert (uv[ok] >= 0).all() and (uv[ok] <= 1).all()
    pockets = skin.template_pocket_vertices(T)
    assert 0 < pockets.sum() < 0.5 * len(pockets)


def test_skin_texture_has_its_features():
    from facelift.capture import makehuman as mh

    S = 512
    brow = np.zeros(mh.BODY_VERTICES)
    t = skin.skin_texture(np.array([0.9, 0.7, 0.6]), brow=brow, brow_color=np.array([0.1, 0.1, 0.1]), seed=0,
                          cavities=(np.array([0]), np.array([1])), size=S)
    assert t.shape == (S, S, 3) and t.min() >= 0 and t.max() <= 1
    lips = skin._uv_image("lips", S) > 0.5
    assert lips.any()
    rg = t[..., 0] / np.maximum(t[..., 1], 1e-6)
    assert rg[lips].mean() > rg[~lips].mean() + 0.3  # lips are redder than the skin
    assert t[..., 1][~lips].std() > 0.02  # blotches, freckles and pores: not a flat colour


@pytest.mark.slow
def test_texture_command_on_the_demo_output(demo_output, tmp_path):
    from facelift.cli import main

    out = tmp_path / "out"
    shutil.copytree(demo_output.dir, out)
    assert main(["texture", str(out), "--texture-size", "512", "-q", "--ply"]) == 0
    for f in ("textured.obj", "textured.mtl", "textured.png", "textured.ply", "fig_texture_views.png",
              "fig_texture_seams.png"):
        assert (out / f).stat().st_size > 0, f
    t = json.loads((out / "report.json").read_text())["texture"]
    assert t["atlas_size"] <= 512 and t["seam_edges_face"] <= t["seam_edges"]
    assert "holdout_psnr_db" not in t  # the demo case has no held-out photograph
    # the rig's eyeballs are textured too: appended after the result's vertices, which keep their order
    from facelift.io.meshes import read_mesh

    res = read_mesh(out / "result.ply", drop_unreferenced=False)
    lines = (out / "textured.obj").read_text().splitlines()
    v = np.array([[float(x) for x in ln.split()[1:4]] for ln in lines if ln.startswith("v ")])
    n_f = sum(ln.startswith("f ") for ln in lines)
    assert (out / "rig.npz").exists() and t["eyeball_faces"] > 100
    assert n_f == res.n_faces + t["eyeball_faces"] and len(v) > res.n_vertices
    assert np.allclose(v[:res.n_vertices], res.V, atol=1e-4)
    from facelift.viz.viewer import read_obj_corner_uv

    assert read_obj_corner_uv(out / "textured.obj", res.F).shape == (res.n_faces, 3, 2)  # `eval` keeps the texture
    assert main(["texture", str(tmp_path / "nothing"), "-q"]) != 0


def test_result_template_vertex_maps_cps_and_mask(demo_result):
    from facelift.surgery.kinds import FaceKind

    res = demo_result
    tv = res.template_vertex
    T = res.case.template
    assert tv.shape == (res.mesh.n_vertices,) and tv.min() == -1
    for name, v in res.landmarks.items():  # every CP vertex comes from its template vertex
        assert tv[v] == T.cp_vertex[T.cp_index(name)], name
    all3 = (tv[res.mesh.F] >= 0).all(axis=1)
    mask = res.face_kind == FaceKind.MASK
    assert (all3 & mask).sum() > 0.95 * mask.sum()
    assert len(np.unique(tv[tv >= 0])) == (tv >= 0).sum()  # no template vertex twice


@pytest.mark.slow
def test_texture_embeds_itself_in_the_runs_glb(demo_output, tmp_path):
    """`run --format glb --texture` (here: export, then texture): result.glb carries the atlas and per-vertex UVs
    (split at the atlas's seams), keeps its 52 morph targets, and its positions are the result's."""
    import trimesh

    from facelift.cli import main
    from facelift.io.gltf import read_glb_targets
    from facelift.io.meshes import read_mesh

    out = tmp_path / "out"
    shutil.copytree(demo_output.dir, out)
    assert main(["export", str(out)]) == 0
    names_before = read_glb_targets(out / "result.glb")
    assert main(["texture", str(out), "--texture-size", "512", "-q"]) == 0
    t = json.loads((out / "report.json").read_text())["texture"]
    assert t["glb"] == "result.glb"
    scene = trimesh.load(out / "result.glb", force="scene", process=False)
    body = max(scene.geometry.values(), key=lambda g: len(g.faces))
    res = read_mesh(out / "result.ply", drop_unreferenced=False)
    assert len(body.faces) == res.n_faces and len(body.vertices) >= res.n_vertices
    uv = body.visual.uv
    assert uv.shape == (len(body.vertices), 2) and (uv >= 0).all() and (uv <= 1).all()
    img = body.visual.material.baseColorTexture
    assert img is not None and min(img.size) >= 64
    after = read_glb_targets(out / "result.glb")
    assert list(after) == list(names_before)  # the same meshes: body, eyes, teeth, tongue
    main_mesh = max(after, key=lambda n: after[n]["n_vertices"])
    assert after[main_mesh]["targetNames"] == names_before[main_mesh]["targetNames"]
    assert len(after[main_mesh]["targetNames"]) == 52 and after[main_mesh]["n_targets"] == 52
    assert after[main_mesh]["n_vertices"] == len(body.vertices) > names_before[main_mesh]["n_vertices"]
    # each split vertex names its result.ply vertex (trial 10: landmarks.json's indices did not apply to it)
    import pygltflib

    gl = pygltflib.GLTF2().load(str(out / "result.glb"))
    prim = max((m.primitives[0] for m in gl.meshes), key=lambda p: gl.accessors[p.attributes.POSITION].count)
    acc = gl.accessors[getattr(prim.attributes, "_FACELIFT_VERTEX")]
    view = gl.bufferViews[acc.bufferView]
    blob = gl.binary_blob()
    vmap = np.frombuffer(blob, np.float32, acc.count, view.byteOffset + (acc.byteOffset or 0)).astype(np.int64)
    pos_acc = gl.accessors[prim.attributes.POSITION]
    pv = gl.bufferViews[pos_acc.bufferView]
    P = np.frombuffer(blob, np.float32, 3 * pos_acc.count, pv.byteOffset + (pos_acc.byteOffset or 0)).reshape(-1, 3)
    assert acc.count == len(body.vertices) and vmap.min() >= 0 and vmap.max() < res.n_vertices
    assert len(np.unique(vmap)) == len(np.unique(res.F))  # every used result vertex appears
    scale = {"m": 1.0, "dm": 0.1, "cm": 0.01, "mm": 0.001}[json.loads((out / "report.json").read_text())["units"]]
    np.testing.assert_allclose(P, res.V[vmap] * scale, atol=1e-6)  # glTF's node matrix aside, the same points
