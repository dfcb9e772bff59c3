"""Synthetic captures: a complete case with ground truth, faithful, deterministic, atomic."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest

from facelift.geometry.cameras import Camera
from facelift.errors import InputError
from facelift.io.meshes import read_mesh
from facelift.geometry.mesh import validate
from facelift.viz.render import render
from facelift.capture.synth import DEFAULT_VIEWS, synthesize, synthesize_many

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def case0(tmp_path_factory):
    out = tmp_path_factory.mktemp("synth") / "case"
    summary = synthesize(out, seed=0)
    return out, summary


def _load(d: Path):
    case = json.loads((d / "case.json").read_text())
    gt = json.loads((d / "ground_truth" / "cps.json").read_text())
    cams = {n: Camera(n, c["K"], c["R"], c["t"], c["width"], c["height"], dist=c["dist"])
            for n, c in case["cameras"].items()}
    return case, gt, cams


def test_case_files_and_format(case0):
    d, summary = case0
    for rel in ("case.json", "body.ply", "ground_truth/mesh.ply", "ground_truth/cps.json",
                "ground_truth/params.json", "ground_truth/studio.json"):
        assert (d / rel).is_file(), rel
    case, gt, cams = _load(d)
    assert set(case) == {"facelift_case", "units", "body", "template", "cameras", "points_2d"}
    assert case["facelift_case"] == 1 and case["units"] == "m" and case["template"] == "makehuman"
    assert set(cams) == {"face_right_60", "face_right_30", "face_left_30", "face_left_60"}
    assert len(DEFAULT_VIEWS) == 4
    for n, c in case["cameras"].items():
        assert (d / c["image"]).is_file() and c["dist"] == [0.0] * 5
        R = np.asarray(c["R"])
        assert np.allclose(R @ R.T, np.eye(3), atol=1e-12) and np.linalg.det(R) > 0
        from PIL import Image

        im = Image.open(d / c["image"])
        assert im.size == (c["width"], c["height"]) == (1024, 1024) and im.mode == "RGB"
        # the camera is 0.6 to 1.0 m from the face
        dist = np.linalg.norm(cams[n].center - np.mean(list(gt["points"].values()), axis=0))
        assert 0.45 < dist < 1.1
    assert summary["n_cps"] == len(gt["points"]) == 45


def test_case_loads_with_the_case_reader(case0):
    from facelift.io.case import load_case

    d, _ = case0
    c = load_case(d / "case.json")
    assert c.units == "m" and len(c.cameras) == 4


def test_body_is_a_studio_frame_visual_hull_containing_the_truth(case0):
    import igl

    d, summary = case0
    vh = read_mesh(d / "body.ply")
    true = read_mesh(d / "ground_truth" / "mesh.ply")
    validate(vh, require=("nonempty", "manifold", "closed", "oriented", "single_component"), name="body.ply")
    assert vh.n_faces == summary["vh_triangles"] and 30000 < vh.n_faces < 150000
    # studio frame: z up, floor at z = 0; not MakeHuman's frame (y up, feet at y = -0.8)
    assert true.n_vertices == 13380
    assert abs(true.V[:, 2].min()) < 1e-6 and 1.3 < true.V[:, 2].max() < 2.2
    assert vh.V[:, 2].min() > -0.02
    # every true vertex inside the VH or within one voxel of it
    voxel = json.loads((d / "ground_truth" / "studio.json").read_text())["voxel_m"]
    w = igl.winding_number(vh.V, vh.F, true.V)
    d2, _, _ = igl.point_mesh_squared_distance(true.V, vh.V, vh.F)
    assert np.all((w > 0.5) | (np.sqrt(d2) < voxel))
    assert summary["true_to_vh_mm"]["mean"] < 10


def test_no_eye_sockets_in_the_body(case0):
    """Concavities cannot be seen by silhouettes: the VH passes in front of the eyes."""
    d, _ = case0
    _, gt, _ = _load(d)
    vh = read_mesh(d / "body.ply")
    import igl

    eyes = np.array([gt["points"][n] for n in ("eye_inner_l", "eye_inner_r", "eyelid_upper_l", "eyelid_upper_r")])
    w = igl.winding_number(vh.V, vh.F, eyes)
    assert np.all(w > 0.5)  # the true eye region is inside the VH: it was filled


def test_clicks_reproject_within_noise_and_hidden_are_not_clicked(case0):
    d, _ = case0
    case, gt, cams = _load(d)
    res = []
    seen = {n: 0 for n in gt["points"]}
    for cam_name, pts in case["points_2d"].items():
        cam = cams[cam_name]
        hidden = set(gt["hidden"][cam_name])
        assert not hidden & set(pts)
        assert set(pts) | hidden == set(gt["points"])
        for n, uv in pts.items():
            X = np.asarray(gt["points"][n])[None]
            res.append(np.asarray(uv) - cam.project(X)[0])
            seen[n] += 1
    res = np.array(res)
    rms = np.sqrt((res ** 2).mean())
    assert 0.7 < rms < 1.3  # noise sigma 1 px per coordinate
    assert np.abs(res).max() < 5.0
    assert min(seen.values()) >= 2  # every CP in at least two views
    # a lateral CP is hidden from the far side, seen from the near side
    assert "tragus_l" in gt["hidden"]["face_right_60"] and "tragus_l" in case["points_2d"]["face_left_60"]


def test_hidden_cps_are_behind_the_surface(case0):
    """Independent depth test on the true mesh: clicked CPs are on the visible surface,
    CPs hidden far behind another part of the head are not clicked."""
    d, _ = case0
    case, gt, cams = _load(d)
    true = read_mesh(d / "ground_truth" / "mesh.ply")
    for cam_name, cam in cams.items():
        _, z = render(true.V, true.F, cam)
        for n, X in gt["points"].items():
            uv = cam.project(np.asarray(X)[None])[0]
            u, v = np.round(uv).astype(int)
            if not (0 <= u < cam.width and 0 <= v < cam.height):
                assert n not in case["points_2d"][cam_name]
                continue
            depth = cam.depth(np.asarray(X)[None])[0]
            gap = depth - z[v, u]  # > 0: something is in front of the CP
            if gap > 0.03 * depth:
                assert n not in case["points_2d"][cam_name], (cam_name, n, gap)
            if n in case["points_2d"][cam_name]:
                assert gap < 0.021 * depth


def test_photo_depth_is_exact_at_true_vertices(case0):
    """Project the true mesh's vertices: nothing is rendered behind a vertex that is in view."""
    d, _ = case0
    _, _, cams = _load(d)
    true = read_mesh(d / "ground_truth" / "mesh.ply")
    cam = cams["face_left_30"]
    _, z = render(true.V, true.F, cam)
    uv = cam.project(true.V)
    depth = cam.depth(true.V)
    ui = np.round(uv).astype(int)
    ok = (ui[:, 0] >= 1) & (ui[:, 0] < cam.width - 1) & (ui[:, 1] >= 1) & (ui[:, 1] < cam.height - 1)
    # the smallest depth around the vertex's pixel is never behind the vertex (beyond
    # the surface slope over 1.5 px), and visible vertices match the depth map
    zz = np.stack([z[ui[ok, 1] + dv, ui[ok, 0] + du] for du in (-1, 0, 1) for dv in (-1, 0, 1)]).min(0)
    px = depth[ok] / cam.K[0, 0]
    assert np.all(zz <= depth[ok] + 6 * px)
    visible = np.abs(z[ui[ok, 1], ui[ok, 0]] - depth[ok]) < 6 * px
    assert visible.mean() > 0.2


def test_ground_truth_content(case0):
    d, _ = case0
    params = json.loads((d / "ground_truth" / "params.json").read_text())
    studio = json.loads((d / "ground_truth" / "studio.json").read_text())
    from facelift.capture.subjects import random_params

    assert params == random_params(0)
    assert len(studio["ring"]) == 12 and studio["voxel_m"] == 0.008
    R = np.asarray(studio["makehuman_to_studio"]["R"])
    assert np.allclose(R @ [0, 1, 0], [0, 0, 1])  # MakeHuman's up is the studio's z


def test_same_seed_same_bytes(case0, tmp_path):
    d, _ = case0
    synthesize(tmp_path / "again", seed=0)
    files = sorted(p.relative_to(d) for p in d.rglob("*") if p.is_file())
    assert files == sorted(p.relative_to(tmp_path / "again") for p in (tmp_path / "again").rglob("*") if p.is_file())
    for rel in files:
        assert (d / rel).read_bytes() == (tmp_path / "again" / rel).read_bytes(), rel


def test_units_other_seed_and_many(tmp_path, case0):
    d, _ = case0
    small = dict(voxel=0.02, image_size=512, n_ring=8)
    out = synthesize_many(tmp_path / "many", 2, first_seed=0, units="mm", **small)
    assert [o["seed"] for o in out] == [0, 1]
    idx = json.loads((tmp_path / "many" / "index.json").read_text())
    assert [c["dir"] for c in idx["cases"]] == ["subject_000", "subject_001"]
    a = tmp_path / "many" / "subject_000"
    case = json.loads((a / "case.json").read_text())
    assert case["units"] == "mm"
    true_mm = read_mesh(a / "ground_truth" / "mesh.ply")
    true_m = read_mesh(d / "ground_truth" / "mesh.ply")
    assert np.allclose(true_mm.V, 1000 * true_m.V, atol=1e-3)  # float32 PLY
    cam_m = json.loads((d / "case.json").read_text())["cameras"]
    # same seed: same camera rotation whatever the units
    n = next(iter(case["cameras"]))
    assert np.allclose(case["cameras"][n]["R"], cam_m[n]["R"])
    # different seeds: different people
    p0 = json.loads((a / "ground_truth" / "params.json").read_text())
    p1 = json.loads((tmp_path / "many" / "subject_001" / "ground_truth" / "params.json").read_text())
    assert p0 != p1
    with pytest.raises(InputError):
        synthesize_many(tmp_path / "x", 2, params={})


def test_explicit_subject_and_failures_leave_nothing(tmp_path):
    from facelift.capture.subjects import default_params

    small = dict(voxel=0.02, image_size=512, n_ring=8)
    s = synthesize(tmp_path / "default_person", seed=3, params=default_params(), **small)
    assert json.loads((tmp_path / "default_person" / "ground_truth" / "params.json").read_text())["macros"][
        "gender"] == 0.5
    assert s["n_cps"] == 45
    # a single frontal photograph cannot give every CP two views: clear error, nothing written
    with pytest.raises(InputError, match="fewer than two photographs"):
        synthesize(tmp_path / "bad", seed=3, views=[0], **small)
    assert not (tmp_path / "bad").exists()
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]
    for kw in ({"units": "inch"}, {"noise": -1}, {"voxel": 0}, {"views": []}, {"views": [30, 30]}):
        with pytest.raises(InputError):
            synthesize(tmp_path / "bad", seed=3, **{**small, **kw})


def test_default_capture_records_no_new_options(case0):
    d, _ = case0
    studio = json.loads((d / "ground_truth" / "studio.json").read_text())
    assert not {"hull", "marching_cubes", "bumps_m", "distortion"} & set(studio)


def test_head_bumps_are_smooth_bounded_and_on_the_head():
    from facelift.capture import makehuman as mh
    from facelift.capture.subjects import head_bumps, random_params, subject_vertices

    V = subject_vertices(random_params(5))
    assert not head_bumps(V, 5, 0.0).any()
    d = head_bumps(V, 5, 0.004) * 0.1  # metres
    assert np.array_equal(d, head_bumps(V, 5, 0.004) * 0.1)  # deterministic
    n = np.linalg.norm(d, axis=1)
    head = np.unique(mh.load_base().quads[mh.head_quads(with_cavities=False)])
    assert 0.001 < n[head].max() < 3 * 0.004  # a few mm (bumps may overlap)
    feet = V[:, 1] < V[:, 1].min() + 0.5 * np.ptp(V[:, 1])  # the lower half of the body (decimetres)
    assert n[feet].max() < 1e-6
    assert not np.array_equal(d, head_bumps(V, 6, 0.004) * 0.1)


def test_hull_flavour_bumps_and_cps_seen_once(tmp_path):
    from facelift.surgery.template import load_template
    from facelift.capture.synth import derive_case
    from facelift.geometry.intersections import self_intersections
    from facelift.io.case import load_case

    small = dict(voxel=0.02, image_size=512, n_ring=8)
    with pytest.raises(InputError, match="fewer than two photographs"):  # the strict count, when asked for
        synthesize(tmp_path / "two", seed=3, views=[-30, 30], min_views=2, **small)
    with pytest.raises(InputError, match="hull"):
        synthesize(tmp_path / "bad", seed=3, hull="smooth", **small)
    s = synthesize(tmp_path / "two", seed=3, views=[-30, 30], hull="blur", bumps=0.004, min_views=1, **small)
    d = tmp_path / "two"
    studio = json.loads((d / "ground_truth" / "studio.json").read_text())
    assert studio["hull"] == "blur" and studio["bumps_m"] == 0.004 and "marching_cubes" not in studio
    case = json.loads((d / "case.json").read_text())
    assert "points_3d" not in case  # clicks only
    seen = {}
    for cam in case["points_2d"].values():
        for n in cam:
            seen[n] = seen.get(n, 0) + 1
    assert min(seen.values()) == 1 and s["n_cps"] == len(load_template("makehuman").cp_names)
    # the bumps fold nothing: the bumped truth intersects itself no more than the MakeHuman body does
    from facelift.capture.subjects import random_params, subject_body

    gt = read_mesh(d / "ground_truth" / "mesh.ply")
    plain = subject_body(random_params(3))
    assert not np.allclose(np.sort(gt.V[:, 2]) - gt.V[:, 2].min(), np.sort(plain.V[:, 1]) - plain.V[:, 1].min(),
                           atol=1e-4)
    assert len(self_intersections(gt.V, gt.F)) <= len(self_intersections(plain.V, plain.F))
    # a subset of the photographs with fresh noise: clicks from the true projections
    p = derive_case(d, tmp_path / "one", views=["face_left"], noise=0.0)
    doc = json.loads(p.read_text())
    proj = json.loads((d / "ground_truth" / "cps.json").read_text())["projections"]["face_left"]
    assert list(doc["cameras"]) == ["face_left"] and doc["points_2d"]["face_left"]
    for n, uv in doc["points_2d"]["face_left"].items():
        assert np.allclose(uv, proj[n], atol=1e-4)
    assert set(doc["points_2d"]["face_left"]) == set(case["points_2d"]["face_left"])
    from facelift.errors import CaseError

    with pytest.raises(CaseError, match="view"):  # one photograph: facelift refuses the case, in one line
        load_case(p)
