import json
import subprocess
import sys

import pytest

from facelift.cli import main

from conftest import write_mini_case


def run_cli(capsys, *argv):
    rc = main(list(argv))
    out = capsys.readouterr()
    return rc, out.out, out.err


def test_validate_ok(capsys, mini_case):
    rc, out, err = run_cli(capsys, "validate", str(mini_case))
    assert rc == 0
    assert "ok" in out and "45 CPs" in out


def test_bad_case_is_one_line_exit_2(capsys, tmp_path):
    p = write_mini_case(tmp_path / "c", mutate=lambda d: d["points_2d"]["face_left"].__setitem__("nose_tpi", [1, 2]))
    rc, out, err = run_cli(capsys, "validate", str(p))
    assert rc == 2
    assert err.count("\n") == 1 and err.startswith("facelift: error: ")
    assert "nose_tpi" in err and "Traceback" not in err


def test_missing_case_file(capsys, tmp_path):
    rc, _, err = run_cli(capsys, "run", str(tmp_path / "nope.json"), "-o", str(tmp_path / "out"))
    assert rc == 2 and "no such case file" in err
    assert not (tmp_path / "out").exists()


def test_triangulate_table_and_json(capsys, mini_case):
    rc, out, _ = run_cli(capsys, "triangulate", str(mini_case))
    assert rc == 0 and "nose_tip" in out and "rms px" in out
    rc, out, _ = run_cli(capsys, "triangulate", str(mini_case), "--json")
    doc = json.loads(out)
    assert len(doc["cps"]) == 45
    assert max(r["rms_px"] for r in doc["cps"]) < 1e-6


def test_template_commands(capsys, tmp_path):
    rc, out, _ = run_cli(capsys, "template", "list")
    assert rc == 0 and "makehuman" in out
    rc, out, _ = run_cli(capsys, "template", "show", "makehuman", "--json")
    assert rc == 0 and json.loads(out)["name"] == "makehuman"
    rc, out, _ = run_cli(capsys, "template", "show", "makehuman")
    assert "nose_tip" in out
    rc, out, _ = run_cli(capsys, "template", "export", "makehuman", str(tmp_path / "mine"))
    assert rc == 0 and (tmp_path / "mine" / "template.json").is_file()
    rc, _, err = run_cli(capsys, "template", "show", str(tmp_path / "mine"))
    assert rc == 0
    rc, _, err = run_cli(capsys, "template", "show", "nonexistent")
    assert rc == 2 and err.startswith("facelift: error:")


def test_entry_point_help():
    r = subprocess.run([sys.executable, "-m", "facelift", "--help"], capture_output=True, text=True)
    assert r.returncode == 0
    for cmd in ("run", "validate", "triangulate", "template", "synth", "eval", "view"):
        assert cmd in r.stdout


@pytest.mark.parametrize("cmd", ["run", "validate", "triangulate", "template", "synth", "eval", "view", "bench", "detect",
                                 "annotate"])
def test_every_command_has_help(cmd):
    r = subprocess.run([sys.executable, "-m", "facelift", cmd, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage:" in r.stdout


# ---------------------------------------------------------------- exit codes (issue 10)

def test_help_documents_the_exit_codes():
    r = subprocess.run([sys.executable, "-m", "facelift", "--help"], capture_output=True, text=True)
    for code in ("0  success", "1  the result is written but fails", "2  bad input", "3  the environment",
                 "4  internal error"):
        assert code in r.stdout, code


def test_unexpected_exception_is_one_line_exit_4(capsys, mini_case, monkeypatch):
    import facelift.api

    def boom(*a, **k):
        raise ZeroDivisionError("division by zero")
    monkeypatch.setattr(facelift.api, "check_case", boom)
    rc, out, err = run_cli(capsys, "validate", str(mini_case))
    assert rc == 4 and err.count("\n") == 1
    assert err.startswith("facelift: internal error: ZeroDivisionError") and "report" in err


@pytest.mark.parametrize("errno_name", ["ENOSPC", "EACCES"])
def test_environment_errors_exit_3(capsys, mini_case, tmp_path, monkeypatch, errno_name):
    import errno
    import os

    import facelift.api

    def full(*a, **k):
        raise OSError(getattr(errno, errno_name), os.strerror(getattr(errno, errno_name)), str(tmp_path / "out" / "result.ply"))
    monkeypatch.setattr(facelift.api, "run", full)
    rc, _, err = run_cli(capsys, "run", str(mini_case), "-o", str(tmp_path / "out"))
    assert rc == 3 and err.count("\n") == 1 and "nothing was written" in err
    assert not (tmp_path / "out").exists()


def test_wrong_click_warning_on_the_terminal(capsys, tmp_path):
    def m(doc):
        doc["points_2d"]["face_left"]["nose_tip"][1] += 40.0  # across the epipolar line
    p = write_mini_case(tmp_path / "w", mutate=m)
    rc, out, err = run_cli(capsys, "validate", str(p))
    assert rc == 0 and "1 component" in out
    assert "facelift: warning: case.json: points_2d: CP 'nose_tip'" in err  # the face tells which of two views
    assert "click in view 'face_left' dropped" in err and "a wrong click or detection in 'face_left'?" in err


@pytest.mark.slow
def test_invalid_result_names_the_failed_check(capsys, mini_case, tmp_path, monkeypatch):
    """A result with extra components (the checks of the mini case's result made to say so): exit 1, and stderr says why."""
    import dataclasses

    import facelift.api

    real = facelift.api.run

    def broken(*a, **k):
        res = real(*a, **k)
        checks = {**res.report["checks"], "valid": False, "euler_characteristic": 20, "components": 10}
        return dataclasses.replace(res, report={**res.report, "checks": checks})
    monkeypatch.setattr(facelift.api, "run", broken)
    rc, out, err = run_cli(capsys, "run", str(mini_case), "-o", str(tmp_path / "out"), "--no-report", "-q")
    assert rc == 1
    line = [l for l in err.splitlines() if l.startswith("facelift: result INVALID: ")]
    assert len(line) == 1 and "Euler characteristic" in line[0] and "components" in line[0]
    assert (tmp_path / "out" / "result.ply").is_file()


def test_surgery_errors_name_the_case(capsys, mini_case, tmp_path, monkeypatch):
    import facelift.api
    from facelift.errors import SurgeryError

    def fail(*a, **k):
        raise SurgeryError("body: no body triangle lies above the guillotine plane near the CPs")
    monkeypatch.setattr(facelift.api, "run", fail)
    rc, _, err = run_cli(capsys, "run", str(mini_case), "-o", str(tmp_path / "out"))
    assert rc == 2 and err.startswith("facelift: error: case.json: body: no body triangle")


def test_validate_checks_the_output_path_too(capsys, mini_case):
    rc, _, err = run_cli(capsys, "validate", str(mini_case), "-o", str(mini_case.parent))
    assert rc == 2 and "holds the case" in err
    rc, _, _ = run_cli(capsys, "validate", str(mini_case), "-o", str(mini_case.parent / "out"))
    assert rc == 0 and not (mini_case.parent / "out").exists()


def test_a_fresh_install_is_told_that_the_first_run_compiles(tmp_path, monkeypatch):
    """Trial 10: the first run took 45 s (25 s of it numba compiling) without a word."""
    from facelift.cli import _kernels_compiled

    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path))
    assert not _kernels_compiled()
    (tmp_path / "facelift_geometry").mkdir()
    (tmp_path / "facelift_geometry" / "topology.f-1.py311.nbi").write_bytes(b"")
    assert _kernels_compiled()


def test_validate_names_a_speck_among_the_bodys_components(tmp_path, capsys):
    """Trial 11: `validate` said "2 components" of a body whose second was 4 triangles the meshing left."""
    import trimesh

    from conftest import write_mini_case

    p = write_mini_case(tmp_path / "c")
    body = trimesh.load(p.parent / "body.ply", process=False)
    speck = trimesh.creation.box(extents=(0.002, 0.002, 0.002))
    speck.apply_translation(body.vertices.min(0) - 0.05)
    trimesh.util.concatenate([body, speck]).export(p.parent / "body.ply")
    assert main(["validate", str(p)]) == 0
    out = capsys.readouterr().out
    assert "2 components, 1 of them tiny (12 triangles; kept as they are)" in out
