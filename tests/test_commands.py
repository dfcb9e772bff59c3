"""The commands beyond ``--help``: ``facelift synth``, ``eval``, ``view`` and ``bench``, run for real on small inputs.

``synth`` makes one subject at 12 mm voxels (the smallest capture the
surgery handles well, about 10 s); ``bench`` then runs on that very case (put
into its cache the way the benchmark caches it) with two methods; ``eval`` and
``view`` use the demo's shared output folder (``conftest.demo_output``).
"""

from __future__ import annotations

import json
import re
import shutil
import sys
from pathlib import Path

import numpy as np
import pytest

from facelift.cli import main

from conftest import DEMO

GT = DEMO.parent / "ground_truth"

pytestmark = pytest.mark.slow


def _cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    return rc, out, err


def _copy(src: Path, dst: Path) -> Path:
    shutil.copytree(src, dst)
    return dst


# ---------------------------------------------------------------- synth


@pytest.fixture(scope="module")
def synth_case(tmp_path_factory):
    """``facelift synth OUT --voxel 0.012 --seed 1``: (folder, exit code, stdout)."""
    import contextlib
    import io

    out = tmp_path_factory.mktemp("synth") / "seed1"
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["synth", str(out), "--voxel", "0.012", "--seed", "1"])
    return out, rc, buf.getvalue()


def test_synth_writes_a_case_that_loads(synth_case, capsys):
    from facelift.io.case import load_case

    d, rc, stdout = synth_case
    assert rc == 0
    assert f"wrote case {d / 'case.json'}" in stdout
    for rel in ("case.json", "body.ply", "ground_truth/mesh.ply", "ground_truth/cps.json",
                "ground_truth/params.json", "ground_truth/studio.json"):
        assert (d / rel).is_file(), rel
    studio = json.loads((d / "ground_truth" / "studio.json").read_text())
    assert studio["voxel_m"] == 0.012 and studio["seed"] == 1 and studio["units"] == "m"
    case = load_case(d / "case.json")
    assert len(case.cameras) == 4 and len(case.template.cp_names) == 45
    n = studio["metrics"]["vh_triangles"]
    assert case.body.n_faces == n
    assert f"VH {n} triangles" in stdout
    # a coarser hull than the demo's (8 mm voxels): fewer triangles
    assert n < load_case(DEMO).body.n_faces
    rc, out, _ = _cli(capsys, "validate", d / "case.json")
    assert rc == 0 and "ok" in out


def test_synth_bad_subject_is_one_line(tmp_path, capsys):
    rc, _, err = _cli(capsys, "synth", tmp_path / "x", "--subject", tmp_path / "nope.json")
    assert rc == 2
    assert err.startswith("facelift: error:") and "nope.json" in err and err.count("\n") == 1
    assert not (tmp_path / "x").exists()


def test_synth_count_zero_is_refused(tmp_path, capsys, monkeypatch):
    from facelift.capture import synth

    made = []
    monkeypatch.setattr(synth, "synthesize", lambda outdir, **kw: made.append(outdir) or {})
    rc, _, err = _cli(capsys, "synth", tmp_path / "x", "--count", "0")
    assert (rc, made) == (2, []) and "--count" in err


# ---------------------------------------------------------------- eval


@pytest.fixture(scope="module")
def evaluated(demo_output, tmp_path_factory):
    """``facelift eval OUT GT`` on a copy of the demo's output folder: (folder, stdout, viewer before)."""
    import contextlib
    import io

    out = _copy(demo_output.dir, tmp_path_factory.mktemp("eval") / "out")
    buf = io.StringIO()
    with contextlib.redirect_stdout(buf):
        rc = main(["eval", str(out), str(GT)])
    assert rc == 0
    return out, buf.getvalue()


def _viewer_doc(path: Path) -> dict:
    return json.loads(re.search(r'type="application/json">(.*?)</script>', path.read_text(), re.S).group(1))


def test_eval_prints_what_it_writes(evaluated):
    out, stdout = evaluated
    ev = json.loads((out / "eval.json").read_text())
    for key in ("input", "result"):
        e = ev[key]
        line = next(l for l in stdout.splitlines() if l.startswith(key))
        assert (f"mean {e['mean_mm']:.2f} mm, p95 {e['p95_mm']:.2f} mm, max {e['max_mm']:.2f} mm") in line
    # the demo's face: at most half the input's error (the paper's point), over most of the true face
    assert ev["result"]["mean_mm"] <= 0.5 * ev["input"]["mean_mm"]
    assert ev["ratio_mean"] == pytest.approx(ev["result"]["mean_mm"] / ev["input"]["mean_mm"])
    assert ev["visible_only"] and ev["samples"] == ev["result"]["n"] == ev["input"]["n"] > 5000


def test_eval_adds_heat_maps_to_viewer_and_report(evaluated, demo_output):
    from PIL import Image

    out, _ = evaluated
    img = np.asarray(Image.open(out / "fig_error_heatmap.png").convert("RGB"))
    assert img.shape[0] > 200 and img.shape[1] > 200 and len(np.unique(img.reshape(-1, 3), axis=0)) > 50
    before = _viewer_doc(demo_output.dir / "viewer.html")
    after = _viewer_doc(out / "viewer.html")
    assert before["after"].get("err_stats") is None
    assert after["after"]["err_stats"]["n"] > 1000 and after["before"]["err_stats"]["n"] > 100
    ev = json.loads((out / "eval.json").read_text())
    html = (out / "report.html").read_text()
    assert f"{ev['result']['mean_mm']:.2f}" in html and f"{ev['input']['mean_mm']:.2f}" in html
    assert html != (demo_output.dir / "report.html").read_text()


def test_eval_json_no_write_changes_nothing(evaluated, demo_output, capsys):
    out, _ = evaluated
    files = {p.name: p.stat().st_mtime_ns for p in demo_output.dir.iterdir()}
    rc, stdout, _ = _cli(capsys, "eval", demo_output.dir, GT, "--json", "--no-write")
    assert rc == 0
    assert json.loads(stdout) == json.loads((out / "eval.json").read_text())  # deterministic, and what was written
    assert {p.name: p.stat().st_mtime_ns for p in demo_output.dir.iterdir()} == files


def test_eval_wrong_folders_are_one_line_errors(demo_output, tmp_path, capsys):
    rc, _, err = _cli(capsys, "eval", tmp_path, GT)
    assert rc == 2 and "no report.json" in err and err.count("\n") == 1
    rc, _, err = _cli(capsys, "eval", demo_output.dir, tmp_path)
    assert rc == 2 and "no mesh.ply" in err and err.count("\n") == 1


# ---------------------------------------------------------------- view


@pytest.fixture
def browser_calls(monkeypatch):
    """Every ``webbrowser.open`` the viewer makes, recorded instead of opening anything."""
    import webbrowser

    calls = []
    monkeypatch.setattr(webbrowser, "open", lambda url, *a, **k: calls.append(url) or True)
    return calls


def test_view_no_browser_prints_the_viewer(demo_output, browser_calls, capsys, monkeypatch):
    monkeypatch.setenv("BROWSER", "true")  # a browser would be available: --no-browser must still not open it
    rc, out, _ = _cli(capsys, "view", demo_output.dir, "--no-browser")
    assert rc == 0
    assert out.strip() == str((demo_output.dir / "viewer.html").resolve())
    assert browser_calls == []


def test_view_opens_the_viewer_when_a_browser_is_there(demo_output, browser_calls, capsys, monkeypatch):
    monkeypatch.setenv("BROWSER", "true")
    rc, out, _ = _cli(capsys, "view", demo_output.dir)
    assert rc == 0
    assert browser_calls == [(demo_output.dir / "viewer.html").resolve().as_uri()]


def test_view_without_a_display_only_prints(demo_output, browser_calls, capsys, monkeypatch):
    for v in ("BROWSER", "DISPLAY", "WAYLAND_DISPLAY"):
        monkeypatch.delenv(v, raising=False)
    if sys.platform in ("darwin", "win32"):
        pytest.skip("a browser is always assumed there")
    rc, out, _ = _cli(capsys, "view", demo_output.dir)
    assert rc == 0 and out.strip().endswith("viewer.html") and browser_calls == []


def test_view_builds_a_missing_viewer(demo_output, demo_result, tmp_path, browser_calls, capsys):
    """A run folder without viewer.html (e.g. ``--no-report``): ``facelift view`` builds it from the files."""
    out = _copy(demo_output.dir, tmp_path / "out")
    (out / "viewer.html").unlink()
    rc, stdout, _ = _cli(capsys, "view", out, "--no-browser")
    assert rc == 0 and Path(stdout.strip()) == (out / "viewer.html").resolve()
    doc = _viewer_doc(out / "viewer.html")
    assert (doc["after"]["n"], doc["after"]["m"]) == (demo_result.mesh.n_vertices, demo_result.mesh.n_faces)
    assert doc["after"]["kind_counts"] == np.bincount(demo_result.face_kind, minlength=4).tolist()
    assert doc["before"]["m"] == demo_result.case.body.n_faces
    assert sorted(doc["cps"]["names"]) == sorted(demo_result.landmarks)
    rc, _, err = _cli(capsys, "view", tmp_path / "nope", "--no-browser")
    assert rc == 2 and "no such folder" in err


# ---------------------------------------------------------------- bench


def test_bench_smallest_real_configuration(synth_case, tmp_path, capsys, monkeypatch):
    """``facelift bench --subjects 1 --methods input,pyramids_hull0 --voxel 0.012`` on the synthesised case.

    The case goes into the benchmark's cache as the benchmark stores it (same
    settings as its own synthesis: seed 1, 12 mm, default views, 1 px), so the
    run pays only for the surgery; ``pyramids_hull0``'s ``offset=0`` must reach
    the deformer through ``run(deform_options=...)``.
    """
    from facelift.capture import synth
    from facelift.evaluation.bench import CaseSpec
    from facelift.surgery import deform

    d, rc, _ = synth_case
    assert rc == 0
    spec = CaseSpec(seed=1, voxel=0.012)
    work = tmp_path / "work"
    shutil.copytree(d, work / spec.key())
    (work / spec.key() / "bench_spec.json").write_text(json.dumps(spec.as_json(), indent=1, sort_keys=True))

    def no_synthesis(*a, **k):
        raise AssertionError("the cached case was not used")

    monkeypatch.setattr(synth, "synthesize", no_synthesis)
    hull_calls = []
    hull = deform.pyramids_hull_warp

    def spy(*a, **k):
        hull_calls.append(k)
        return hull(*a, **k)

    monkeypatch.setattr(deform, "pyramids_hull_warp", spy)
    rc, out, _ = _cli(capsys, "bench", "--subjects", "1", "--first-seed", "1", "--methods", "input,pyramids_hull0",
                      "--voxel", "0.012", "--no-plot", "-q", "--work", work, "--out", tmp_path / "results")
    assert rc == 0
    assert [k["offset"] for k in hull_calls] == [0.0]  # the warm-up run is plain pyramids
    doc = json.loads((tmp_path / "results" / "accuracy.json").read_text())
    assert doc["settings"]["seeds"] == [1] and doc["settings"]["voxel_m"] == 0.012
    assert [m["key"] for m in doc["methods"]] == ["input", "pyramids_hull0"]
    rows = doc["subjects"][0]["rows"]
    assert rows["pyramids_hull0"]["valid"] and rows["pyramids_hull0"]["error"] is None
    assert rows["pyramids_hull0"]["face"]["mean_mm"] < 0.7 * rows["input"]["face"]["mean_mm"]
    assert rows["input"]["face"] == rows["pyramids_hull0"]["input"]  # the same samples measure both
    md = (tmp_path / "results" / "accuracy.md").read_text()
    s = doc["summary"]["pyramids_hull0"]
    assert f"| {s['median_mean_mm']:.2f} |" in out and f"{s['valid']}/{s['n']}" in out
    assert out.strip() in md


def test_eval_reads_an_input_body_with_unused_vertices(demo_output, tmp_path, capsys):
    """The body as the run read it may hold vertices no face uses (a decimation's folds removed at load, trial 15):
    eval's viewer colours must count them, not crash on a shape mismatch."""
    import trimesh

    out = _copy(demo_output.dir, tmp_path / "out")
    m = trimesh.load(out / "input_body.ply", process=False)
    V = np.vstack([m.vertices, m.vertices[:1] + 0.001])
    trimesh.Trimesh(V, m.faces, process=False).export(out / "input_body.ply")
    assert main(["eval", str(out), str(GT)]) == 0
    assert "error" not in capsys.readouterr().err
