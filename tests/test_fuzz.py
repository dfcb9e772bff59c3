"""Property-based fuzzing of the whole command (issue 10): a mutated case or body never ends in a traceback.

Each example mutates a valid case file (its JSON text) or a valid body (an
ASCII PLY), then runs ``facelift run``.  It must end in exit 0 or 1 with a
complete result, or exit 2 with one line on stderr, and an exit 2 must leave
the previous result byte for byte as it was.  The fixture is the small
ellipsoid case of ``conftest.py`` (a full run takes a few seconds), and the
example counts are bounded so that the file runs in well under a minute.
"""

import hashlib
import re
import shutil
from pathlib import Path

import pytest
from hypothesis import HealthCheck, event, given, settings, strategies as st

from facelift.cli import main
from facelift.io.atomic import MARKER

from conftest import write_mini_case

pytestmark = pytest.mark.slow

_NUMBER = re.compile(r"-?\d+(?:\.\d+)?(?:[eE][-+]?\d+)?")
_KEY = re.compile(r'"(\w+)":')
BAD_VALUES = ["NaN", "Infinity", "-Infinity", "1e308", "1e-300", "0", "-1", "1e999", "9" * 5000, "null", '"x"',
              "[]", "{}", "[" * 40 + "1" + "]" * 40, "true", "2.5", "1e6"]


def _snapshot(folder: Path) -> dict:
    return {str(p.relative_to(folder)): hashlib.sha1(p.read_bytes()).hexdigest()
            for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture(scope="module")
def base(tmp_path_factory):
    root = tmp_path_factory.mktemp("fuzz")
    case = write_mini_case(root / "case")
    prev = root / "prev"  # a previous result: any later exit 2 must leave it exactly as it is
    prev.mkdir()
    (prev / MARKER).write_text('{"facelift_output": 1, "version": "0", "command": "run"}\n')
    (prev / "report.json").write_text('{"facelift_report": 1}\n')
    shutil.copy(case.parent / "body.ply", prev / "result.ply")
    return root, case


def _run_and_check(capsys, case: Path, out: Path):
    before = _snapshot(out)
    rc = main(["run", str(case), "-o", str(out), "--no-report", "-q"])
    err = capsys.readouterr().err
    assert "Traceback" not in err and "internal error" not in err, err
    assert rc in (0, 1, 2), (rc, err)
    if rc == 2:
        lines = [l for l in err.splitlines() if l.startswith("facelift: error: ")]
        assert len(lines) == 1, err
        assert _snapshot(out) == before, "an exit 2 changed the previous result"
    else:
        assert (out / MARKER).is_file() and (out / "result.ply").is_file() and (out / "report.json").is_file()
    assert not [p for p in out.parent.iterdir() if p.name.startswith(".facelift-")]
    event(f"exit {rc}")
    return rc


@st.composite
def json_mutation(draw, text: str):
    kind = draw(st.sampled_from(["number", "number", "number", "nudge", "duplicate", "delete", "truncate"]))
    if kind == "nudge":  # a plausible edit: the case stays valid and the whole pipeline runs
        spans = [m.span() for m in _NUMBER.finditer(text)]
        a, b = spans[draw(st.integers(0, len(spans) - 1))]
        return text[:a] + repr(float(text[a:b]) * (1 + 1e-7)) + text[b:]
    if kind == "number":
        spans = [m.span() for m in _NUMBER.finditer(text)]
        a, b = spans[draw(st.integers(0, len(spans) - 1))]
        return text[:a] + draw(st.sampled_from(BAD_VALUES)) + text[b:]
    if kind == "duplicate":
        spans = [m.span() for m in _KEY.finditer(text)]
        a, b = spans[draw(st.integers(0, len(spans) - 1))]
        return text[:a] + text[a:b] + " 0, " + text[a:]
    if kind == "delete":
        a = draw(st.integers(0, len(text) - 1))
        return text[:a] + text[a + draw(st.integers(1, 20)):]
    return text[:draw(st.integers(0, len(text) - 1))]


@settings(max_examples=25, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_mutated_case_never_tracebacks(capsys, base, data):
    root, case = base
    text = case.read_text()
    mutated = data.draw(json_mutation(text))
    work = root / "work_case"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(case.parent, work)
    (work / "case.json").write_text(mutated)
    _run_and_check(capsys, work / "case.json", root / "prev")


@st.composite
def ply_mutation(draw, lines: list):
    out = list(lines)
    head = out.index("end_header")
    kind = draw(st.sampled_from(["token", "token", "token", "count", "delete", "duplicate", "truncate"]))
    if kind == "count":
        i = draw(st.sampled_from([k for k in range(head) if out[k].startswith("element")]))
        w = out[i].split()
        w[2] = draw(st.sampled_from(["0", "1", str(int(w[2]) + 1), str(int(w[2]) - 1), "99999999", "-3"]))
        out[i] = " ".join(w)
    elif kind == "token":
        i = draw(st.integers(head + 1, len(out) - 1))
        w = out[i].split()
        j = draw(st.integers(0, len(w) - 1))
        w[j] = draw(st.sampled_from(["nan", "inf", "-1", "1e300", "99999", "0", "x", "1e-3", "642", w[j] + "1"]))
        out[i] = " ".join(w)
    elif kind == "delete":
        del out[draw(st.integers(head + 1, len(out) - 1))]
    elif kind == "duplicate":
        i = draw(st.integers(head + 1, len(out) - 1))
        out.insert(i, out[i])
    else:
        out = out[:draw(st.integers(1, len(out) - 1))]
    return "\n".join(out) + "\n"


@settings(max_examples=25, deadline=None, database=None,
          suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow, HealthCheck.data_too_large])
@given(data=st.data())
def test_mutated_body_never_tracebacks(capsys, base, data):
    import trimesh

    root, case = base
    m = trimesh.load(case.parent / "body.ply", process=False)
    lines = trimesh.exchange.ply.export_ply(m, encoding="ascii").decode().splitlines()
    work = root / "work_body"
    shutil.rmtree(work, ignore_errors=True)
    shutil.copytree(case.parent, work)
    (work / "body.ply").write_text(data.draw(ply_mutation(lines)))
    _run_and_check(capsys, work / "case.json", root / "prev")


def test_a_body_the_face_lies_outside_of_is_refused_and_nothing_is_written(capsys, tmp_path):
    """The ellipsoid body that most CPs lie 5-10 cm outside of (not the visual hull of that face): the repair
    used to cut the face apart (3981-4808 mask faces) and write an INVALID result; now exit 2 naming the body."""
    case = write_mini_case(tmp_path / "case", body="ellipsoid")
    rc = main(["run", str(case), "-o", str(tmp_path / "out"), "--no-report", "-q"])
    err = capsys.readouterr().err
    lines = [l for l in err.splitlines() if l.startswith("facelift: error: ")]
    assert rc == 2 and len(lines) == 1, err
    assert "body: 37 of 45 CPs lie more than 10 mm outside the body 'body.ply'" in lines[0]
    assert not (tmp_path / "out").exists()
