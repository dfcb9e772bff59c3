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


@pytest.mark.parametrize("cmd", ["run", "validate", "triangulate", "template", "synth", "eval", "view", "bench"])
def test_every_command_has_help(cmd):
    r = subprocess.run([sys.executable, "-m", "facelift", cmd, "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "usage:" in r.stdout
