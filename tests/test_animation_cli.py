"""``facelift animate``, ``facelift export`` and ``run --format glb`` on the demo's output."""

from __future__ import annotations

import shutil

import numpy as np
import pytest
from PIL import Image

from facelift.cli import main


@pytest.fixture
def out(demo_output, tmp_path):
    d = tmp_path / "out"
    shutil.copytree(demo_output.dir, d)
    return d


def test_run_writes_the_rig(demo_output):
    assert (demo_output.dir / "rig.npz").is_file()


def test_animate_changes_the_lower_face_only(out, tmp_path, capsys):
    a, b = tmp_path / "neutral.png", tmp_path / "jaw.png"
    assert main(["animate", str(out), "-o", str(a), "--size", "300x340"]) == 0
    assert main(["animate", str(out), "--weights", "jawOpen=0.8", "-o", str(b), "--size", "300x340"]) == 0
    assert "jawOpen=0.8" in capsys.readouterr().out
    A, B = (np.asarray(Image.open(p).convert("RGB")).astype(int) for p in (a, b))
    assert A.shape == (340, 300, 3)
    diff = np.abs(A - B).sum(2) > 30
    rows = np.flatnonzero(diff.any(1))
    iris = np.flatnonzero(((A[..., 2] - A[..., 0]) > 40).any(1))  # the blue irises, at rest
    assert len(iris) > 3
    # the mouth and jaw, below the eyes; the jaw's outline at the cheeks' rim moves at the irises' lowest
    # row by a pixel or two (the hinge is in front of the ear), nothing else above it
    assert diff.sum() > 500 and diff[: iris.max() + 1].sum() <= 0.002 * diff.sum()


def test_animate_blink_changes_one_eye(out, tmp_path):
    a, b = tmp_path / "n.png", tmp_path / "b.png"
    main(["animate", str(out), "-o", str(a), "--size", "300x340"])
    main(["animate", str(out), "--weights", "eyeBlinkLeft", "-o", str(b), "--size", "300x340"])
    A, B = (np.asarray(Image.open(p).convert("RGB")).astype(int) for p in (a, b))
    cols = np.flatnonzero((np.abs(A - B).sum(2) > 30).any(0))
    assert len(cols) > 10
    # the subject's left eye is on the image's right in a front view
    assert cols.min() > 0.45 * A.shape[1]


@pytest.mark.parametrize("args, msg", [
    (["--weights", "jawOpn=1"], "unknown blend shape 'jawOpn'"),
    (["--weights", "jawOpen=abc"], "NAME=NUMBER"),
    (["--size", "big"], "WIDTHxHEIGHT"),
])
def test_animate_bad_input_exits_2(out, tmp_path, capsys, args, msg):
    png = tmp_path / "x.png"
    assert main(["animate", str(out), "-o", str(png), *args]) == 2
    assert msg in capsys.readouterr().err
    assert not png.exists()


def test_export_needs_a_rig(out, tmp_path, capsys):
    (out / "rig.npz").unlink()
    assert main(["export", str(out), "--format", "glb"]) == 2
    assert "no animation rig" in capsys.readouterr().err
    assert main(["export", str(tmp_path), "--format", "glb"]) == 2
    assert main(["export", str(out), "-o", str(tmp_path / "x.obj")]) == 2


def test_save_result_glb_is_the_animated_one(demo_result, tmp_path):
    from facelift.api import save_result
    from facelift.io.gltf import read_glb_targets

    save_result(demo_result, tmp_path / "o", formats=["glb"], report=False)
    t = read_glb_targets(tmp_path / "o" / "result.glb")
    assert t["result"]["n_targets"] == 52 and t["result"]["n_vertices"] == demo_result.mesh.n_vertices
    assert {"eye_left", "eye_right", "teeth_upper", "teeth_lower", "tongue"} <= set(t)


def test_animate_adds_the_expressions_to_report_and_viewer(out, tmp_path, capsys):
    """Issue 15: the first `facelift animate` of a run writes fig_expressions.png (template above the result, six
    expressions) and puts it into report.html, and the viewer gets its sliders; a second one changes nothing."""
    from facelift.viz.expressions import EXPRESSIONS, FIGURE

    assert not (out / FIGURE).exists() and '"morphs":{' not in (out / "viewer.html").read_text()
    assert main(["animate", str(out), "--weights", "jawOpen=1", "-o", str(tmp_path / "s.png"), "--size", "64x64"]) == 0
    assert "added the expressions to report.html, viewer.html" in capsys.readouterr().out
    img = np.asarray(Image.open(out / FIGURE).convert("RGB")).astype(int)
    h, w, _ = img.shape
    assert w > 6 * 150 and h > 2 * 150  # 6 columns, 2 rows
    assert len(EXPRESSIONS) == 6
    # neutral and jawOpen columns differ in the lower half of each row (the mouth), hardly at the top (the skull)
    pw, top, left = (w - 34) // 6, 26, 34
    ph = (h - top) // 2
    for r in range(2):
        a = img[top + r * ph: top + (r + 1) * ph, left: left + pw]
        b = img[top + r * ph: top + (r + 1) * ph, left + pw: left + 2 * pw]
        d = np.abs(a - b).sum(2) > 40
        assert d[ph // 2:].sum() > 200 and d[: ph // 4].sum() < 0.02 * d.sum(), r
    html = (out / "report.html").read_text()
    assert 'id="expressions"' in html and "fig_expressions.png" in html
    assert '"morphs":{"names":["jawOpen"' in (out / "viewer.html").read_text()
    before = (out / "report.html").stat().st_mtime_ns
    assert main(["animate", str(out), "-o", str(tmp_path / "t.png"), "--size", "64x64"]) == 0
    assert "added the expressions" not in capsys.readouterr().out
    assert (out / "report.html").stat().st_mtime_ns == before
