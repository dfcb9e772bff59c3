"""Issue 12, session 14: `facelift run` around the surgery.

- ``facelift --help`` and a run refused for its case file import none of the heavy modules (numpy, scipy, numba,
  OpenCV, Pillow, moderngl, trimesh, jinja2): each check runs the real command in a fresh process under
  ``python -X importtime`` and reads what it imported;
- the refused runs say what ``load_case`` says (one line, exit 2);
- the report's jinja2 templates are compiled once and kept in the cache folder: the page is the same text with
  the cache, without it, from a damaged entry, and with a cache folder that cannot be written.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

#: top-level packages a refused command must not import (each costs 0.02-0.6 s of a fresh process)
HEAVY = ("numpy", "scipy", "numba", "llvmlite", "cv2", "PIL", "moderngl", "trimesh", "jinja2", "igl")


def _imports(args, cwd=None):
    """``(exit code, stderr lines that are not import times, top-level modules imported)`` of ``python -m facelift
    ARGS`` in a fresh process."""
    env = dict(os.environ, PYTHONPATH=str(ROOT / "src"))
    p = subprocess.run([sys.executable, "-X", "importtime", "-m", "facelift", *args], capture_output=True, text=True,
                       env=env, cwd=cwd, timeout=120)
    mods, other = set(), []
    for line in p.stderr.splitlines():
        if line.startswith("import time:"):
            name = line.split("|")[-1].strip()
            mods.add(name.split(".")[0])
        else:
            other.append(line)
    return p.returncode, other, mods


def test_the_import_check_sees_the_heavy_modules_of_a_run_that_loads(tmp_path):
    """(The check itself: ``facelift validate`` of the demo imports them, so their absence below means something.)"""
    rc, _, mods = _imports(["validate", str(ROOT / "examples/demo/case.json")])
    assert rc == 0
    assert {"numpy", "scipy", "numba"} <= mods


@pytest.mark.parametrize("args", [["--help"], ["run", "--help"], ["--version"]])
def test_help_imports_no_heavy_module(args):
    rc, _, mods = _imports(args)
    assert rc == 0
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))


def _bad_cases(tmp_path):
    demo = json.loads((ROOT / "examples/demo/case.json").read_text())
    (tmp_path / "not_json.json").write_text("{ this is not json")
    (tmp_path / "no_version.json").write_text(json.dumps({"units": "m"}))
    wrong = dict(demo, units="furlongs")
    (tmp_path / "bad_units.json").write_text(json.dumps(wrong))
    (tmp_path / "empty_dir").mkdir()
    return {
        "missing": (tmp_path / "missing.json", r"missing\.json: no such case file"),
        "not JSON": (tmp_path / "not_json.json", r"not_json\.json:1:3: invalid JSON"),
        "not a case": (tmp_path / "no_version.json", r"missing field 'facelift_case'"),
        "schema": (tmp_path / "bad_units.json", r"bad_units\.json: units: 'furlongs' is not one of"),
        "folder": (tmp_path / "empty_dir", r"a folder without case\.json"),
    }


@pytest.mark.parametrize("which", ["missing", "not JSON", "not a case", "schema", "folder"])
def test_a_run_refused_for_its_case_file_imports_no_heavy_module_and_says_what_load_case_says(tmp_path, which):
    from facelift.errors import CaseError
    from facelift.io.case import load_case

    path, message = _bad_cases(tmp_path)[which]
    with pytest.raises(CaseError) as got:
        load_case(path)
    rc, err, mods = _imports(["run", str(path), "-o", str(tmp_path / "out")])
    assert rc == 2
    assert err == [f"facelift: error: {got.value}"]
    import re

    assert re.search(message, err[0]), err
    assert not mods & set(HEAVY), sorted(mods & set(HEAVY))
    assert not (tmp_path / "out").exists()


def test_the_case_file_is_validated_once_per_text(tmp_path, monkeypatch):
    """`facelift run` reads the case file twice (the early check, then load_case): the schema is asked once; an
    edited file is asked again."""
    from facelift.io import case_json

    calls = []
    real = case_json.check_case_json
    monkeypatch.setattr(case_json, "check_case_json", lambda doc, **kw: (calls.append(1), real(doc, **kw))[1])
    monkeypatch.setattr(case_json, "_VALID", [None])
    doc = json.loads((ROOT / "examples/demo/case.json").read_text())
    p = tmp_path / "case.json"
    p.write_text(json.dumps(doc))
    case_json.case_document(p)
    case_json.case_document(p)
    assert len(calls) == 1
    p.write_text(json.dumps(dict(doc, units="furlongs")))
    from facelift.errors import CaseError

    with pytest.raises(CaseError, match="furlongs"):
        case_json.case_document(p)
    assert len(calls) == 2


# ---------------------------------------------------------------- the templates' bytecode cache

def _page():
    from facelift.viz.report import render_report

    rep = {"facelift_report": 1, "case": "c.json", "counts": {"n_faces": 3}, "checks": {"closed": True},
           "timings_s": {"cut": 0.1}}
    return render_report(rep, {}, viewer=False)


def _fresh_environment():
    from facelift.viz import templating

    templating._environment.cache_clear()


def test_templates_are_compiled_once_into_the_cache_and_render_the_same(tmp_path, monkeypatch):
    monkeypatch.setenv("FACELIFT_CACHE_DIR", str(tmp_path / "cache"))
    _fresh_environment()
    first = _page()
    entries = sorted((tmp_path / "cache" / "jinja2").glob("template-*.cache"))
    assert len(entries) >= 2  # the page and its sections
    stamps = {e: e.stat().st_mtime_ns for e in entries}

    import jinja2

    compiled = []
    real = jinja2.Environment.compile
    monkeypatch.setattr(jinja2.Environment, "compile", lambda self, *a, **k: (compiled.append(1), real(self, *a, **k))[1])
    _fresh_environment()
    assert _page() == first
    assert compiled == []  # every template came from the cache
    assert {e: e.stat().st_mtime_ns for e in entries} == stamps

    monkeypatch.setenv("FACELIFT_NO_CACHE", "1")
    _fresh_environment()
    assert _page() == first
    assert compiled  # compiled without the cache
    _fresh_environment()


def test_a_damaged_entry_or_a_folder_that_cannot_be_written_costs_the_cache_not_the_page(tmp_path, monkeypatch):
    monkeypatch.setenv("FACELIFT_NO_CACHE", "1")
    _fresh_environment()
    want = _page()
    monkeypatch.delenv("FACELIFT_NO_CACHE")
    monkeypatch.setenv("FACELIFT_CACHE_DIR", str(tmp_path / "cache"))
    _fresh_environment()
    _page()
    for e in (tmp_path / "cache" / "jinja2").glob("template-*.cache"):
        e.write_bytes(e.read_bytes()[: len(e.read_bytes()) // 2])  # truncated
    _fresh_environment()
    assert _page() == want
    blocked = tmp_path / "file"
    blocked.write_text("a file where the cache folder would be")
    monkeypatch.setenv("FACELIFT_CACHE_DIR", str(blocked))
    _fresh_environment()
    assert _page() == want
    _fresh_environment()
