"""facelift.evaluation.evaluate.evaluate_run: known answers on the demo's ground truth."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from facelift.errors import InputError
from facelift.evaluation.evaluate import evaluate_run
from facelift.io.meshes import read_mesh, write_mesh

from conftest import DEMO

GT = DEMO.parent / "ground_truth"


def _run_folder(path, *, result, units="m"):
    """A minimal output folder of ``facelift run``: report.json naming the demo case, and ``result``."""
    path.mkdir()
    (path / "report.json").write_text(json.dumps({"case": str(DEMO), "units": units}))
    result(path / "result.ply")
    return path


def test_the_truth_itself_has_no_error(tmp_path):
    """Result = the true mesh, written in millimetres: every distance is the PLY's float32 rounding."""
    gt = read_mesh(GT / "mesh.ply", drop_unreferenced=False)
    assert json.loads(DEMO.read_text())["units"] == "m"
    out = _run_folder(tmp_path / "run", units="mm",
                      result=lambda p: write_mesh(p, gt.with_(V=gt.V * 1000.0)))
    ev = evaluate_run(out, GT, write=False)
    assert ev["result"]["max_mm"] < 1e-3  # float32 millimetres at 2 m: 1e-4 mm
    assert ev["input"]["mean_mm"] > 2.0  # the visual hull is millimetres off
    assert ev["ratio_mean"] < 1e-3
    assert ev["visible_only"] and ev["samples"] > 5000 and ev["region_faces"] > 1000
    assert sorted(p.name for p in out.iterdir()) == ["report.json", "result.ply"]  # write=False writes nothing


def test_the_input_body_has_the_input_error(tmp_path):
    """Result = the input body: the same points measured against the same surface, so equal statistics."""
    out = _run_folder(tmp_path / "run", result=lambda p: shutil.copyfile(DEMO.parent / "body.ply", p))
    ev = evaluate_run(out, GT, write=False)
    assert ev["result"] == ev["input"]
    assert ev["ratio_mean"] == pytest.approx(1.0, abs=1e-12)


def test_agrees_with_the_pipeline_result_in_memory(demo_output, demo_result):
    """On the demo's saved output, the numbers of face_errors on the in-memory result (float32 rounding apart)."""
    from facelift.evaluation.evaluate import face_errors

    ev = evaluate_run(demo_output.dir, GT, write=False)
    case = demo_result.case
    gt = read_mesh(GT / "mesh.ply", drop_unreferenced=False)
    ref = face_errors(case.template, gt.with_(V=gt.V * case.scale), demo_result.mesh, case.body,
                      cameras=list(case.cameras.values()))
    for k in ("mean_mm", "median_mm", "p95_mm", "max_mm"):
        assert ev["result"][k] == pytest.approx(ref["result"][k], abs=1e-3)
        assert ev["input"][k] == ref["input"][k]
    assert ev["result"]["mean_mm"] <= 0.5 * ev["input"]["mean_mm"]
    # the heat map reads the summary's own numbers and knows which of its vertices the summary counts
    maps = ref["_maps"]
    assert maps["summary"] == {"result": ref["result"], "input": ref["input"]}
    assert maps["counted"].shape == maps["vertices"].shape and 0.3 < maps["counted"].mean() < 1.0
    assert "pockets excluded" in maps["region"]


def test_missing_files_are_named(tmp_path):
    with pytest.raises(InputError, match="no report.json"):
        evaluate_run(tmp_path, GT)
    out = _run_folder(tmp_path / "run", result=lambda p: shutil.copyfile(DEMO.parent / "body.ply", p))
    with pytest.raises(InputError, match="no mesh.ply"):
        evaluate_run(out, tmp_path)
    assert np.all([p.name != "eval.json" for p in out.iterdir()])


def test_another_persons_ground_truth_is_refused(tmp_path):
    """A ground truth that does not lie on the case's body (another capture's, here the demo's moved by 20 cm)
    is refused in one line naming it, before anything is measured or written."""
    gt = read_mesh(GT / "mesh.ply", drop_unreferenced=False)
    other = tmp_path / "other_gt"
    other.mkdir()
    write_mesh(other / "mesh.ply", gt.with_(V=gt.V + np.array([0.2, 0.0, 0.0])))
    out = _run_folder(tmp_path / "run", result=lambda p: shutil.copyfile(DEMO.parent / "body.ply", p))
    with pytest.raises(InputError, match="another capture's ground truth") as e:
        evaluate_run(out, other)
    assert "\n" not in str(e.value) and str(other) in str(e.value)
    assert sorted(p.name for p in out.iterdir()) == ["report.json", "result.ply"]


def test_eval_after_a_body_whose_fin_was_dropped(tmp_path):
    """Trial 15 (t15_04, a decimated hull): the load drops a zero-thickness fin and leaves its vertex unreferenced in
    ``input_body.ply``; ``facelift eval`` read it back without that vertex and failed ("write_viewer: error_before
    has shape (29053,), expected (29054,)") after a valid run."""
    import trimesh

    from facelift.cli import main

    d = tmp_path / "fin"
    shutil.copytree(DEMO.parent, d)
    m = trimesh.load(d / "body.ply", process=False)
    a, b = (int(x) for x in m.faces[0, :2])
    V = np.vstack([m.vertices, m.vertices[[a, b]].mean(0) + [0.0, 0.0, -0.3]])  # a fin hanging from a foot edge
    c = len(V) - 1
    F = np.vstack([m.faces, [[a, b, c], [b, a, c]]])
    trimesh.Trimesh(V, F, process=False).export(d / "body.ply")
    out = tmp_path / "out"
    assert main(["run", str(d / "case.json"), "-o", str(out), "-q"]) == 0
    assert len(read_mesh(out / "input_body.ply", drop_unreferenced=False).V) == len(V)  # the fin's vertex kept
    assert main(["eval", str(out), str(d / "ground_truth")]) == 0
    assert json.loads((out / "eval.json").read_text())["result"]["mean_mm"] < 1.0
