"""Output safety (issue 10): OUTDIR never destroys inputs or foreign data, and a result appears in one rename.

Each refusal is exit 2 with one line before any work; each kill (fault
injection at a named step, ``FACELIFT_FAULT``) leaves OUTDIR holding either
the whole previous result or the whole new one, and the next run removes the
leftovers.
"""

import hashlib
import json
import os
import signal
import subprocess
import sys
from pathlib import Path

import pytest

from facelift.cli import main
from facelift.errors import OutputError
from facelift.io.atomic import FAULT_EXIT, MARKER, check_output_dir, clean_leftovers, staged_dir

from conftest import write_mini_case

SRC = str(Path(__file__).resolve().parents[1] / "src")


def snapshot(folder: Path) -> dict:
    """Relative path -> sha1 of every file under ``folder`` (symlinks by their target)."""
    out = {}
    for p in sorted(Path(folder).rglob("*")):
        rel = str(p.relative_to(folder))
        if p.is_symlink():
            out[rel] = "->" + os.readlink(p)
        elif p.is_file():
            out[rel] = hashlib.sha1(p.read_bytes()).hexdigest()
    return out


def run_cli(capsys, *argv):
    rc = main([str(a) for a in argv])
    out = capsys.readouterr()
    return rc, out.out, out.err


def one_line_error(err: str) -> bool:
    return err.count("\n") == 1 and err.startswith("facelift: error: ") and "Traceback" not in err


# ---------------------------------------------------------------- OUTDIR refusals (exit 2, before any work)

def test_output_into_the_case_folder_is_refused_and_the_case_kept(capsys, mini_case):
    before = snapshot(mini_case.parent)
    rc, _, err = run_cli(capsys, "run", mini_case, "-o", mini_case.parent)
    assert rc == 2 and one_line_error(err)
    assert "holds the case" in err
    assert snapshot(mini_case.parent) == before


def test_output_into_an_ancestor_of_an_input_is_refused(capsys, tmp_path):
    case = write_mini_case(tmp_path / "studio" / "subject" / "case")
    before = snapshot(tmp_path / "studio")
    rc, _, err = run_cli(capsys, "run", case, "-o", tmp_path / "studio")
    assert rc == 2 and one_line_error(err)
    assert snapshot(tmp_path / "studio") == before


def test_input_check_resolves_symlinks_and_ignores_the_marker(capsys, tmp_path):
    """A case reached through a link, in a folder that *is* a facelift output (synth writes one): still refused."""
    case = write_mini_case(tmp_path / "real")
    (tmp_path / "real" / MARKER).write_text("{}")
    (tmp_path / "link").symlink_to(tmp_path / "real")
    before = snapshot(tmp_path / "real")
    rc, _, err = run_cli(capsys, "run", tmp_path / "link" / "case.json", "-o", tmp_path / "real")
    assert rc == 2 and "holds the case" in err
    assert snapshot(tmp_path / "real") == before


@pytest.mark.parametrize("kind", ["file", "symlink", "foreign", "parent_file", "empty", "dot", "long"])
def test_unusable_output_paths(capsys, mini_case, tmp_path, monkeypatch, kind):
    target = tmp_path / "target"
    if kind == "file":
        target.write_text("precious")
        out = target
    elif kind == "symlink":
        (tmp_path / "elsewhere").mkdir()
        (tmp_path / "elsewhere" / MARKER).write_text("{}")
        (tmp_path / "elsewhere" / "keep.txt").write_text("keep")
        target.symlink_to(tmp_path / "elsewhere")
        out = target
    elif kind == "foreign":
        target.mkdir()
        (target / "thesis.tex").write_text("years of work")
        out = target
    elif kind == "parent_file":
        target.write_text("a file")
        out = target / "out"
    elif kind == "empty":
        out = ""
    elif kind == "dot":
        target.mkdir()
        (target / MARKER).write_text("{}")  # even an earlier output: it is the folder we are in
        monkeypatch.chdir(target)
        out = "."
    else:
        out = tmp_path / ("x" * 5000)
    before = snapshot(tmp_path)
    rc, _, err = run_cli(capsys, "run", mini_case, "-o", out)
    assert rc == 2 and one_line_error(err), err
    assert snapshot(tmp_path) == before  # nothing written, nothing moved, no .partial / .old left behind
    assert not [p for p in os.listdir(tmp_path) if p.startswith(".")]


def test_read_only_parent_is_refused(capsys, mini_case, tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    if subprocess.run(["chattr", "+i", str(ro)], capture_output=True).returncode != 0:
        pytest.skip("chattr +i not available here (root ignores chmod)")
    try:
        rc, _, err = run_cli(capsys, "run", mini_case, "-o", ro / "out")
        assert rc == 2 and "not writable" in err
    finally:
        subprocess.run(["chattr", "-i", str(ro)])


def test_check_output_dir_rules(tmp_path):
    assert check_output_dir(tmp_path / "new") == tmp_path / "new"          # fresh
    (tmp_path / "empty").mkdir()
    check_output_dir(tmp_path / "empty")                                    # empty folder
    (tmp_path / "old").mkdir()
    (tmp_path / "old" / MARKER).write_text("{}")
    (tmp_path / "old" / "result.ply").write_text("x")
    check_output_dir(tmp_path / "old")                                     # earlier output
    with pytest.raises(OutputError, match="holds the body"):
        check_output_dir(tmp_path / "old", inputs=[("the body", tmp_path / "old" / "result.ply")])
    (tmp_path / "legacy").mkdir()
    (tmp_path / "legacy" / "report.json").write_text('{"facelift_report": 1}')
    with pytest.raises(OutputError, match="not a facelift output"):
        check_output_dir(tmp_path / "legacy")
    check_output_dir(tmp_path / "legacy", accept_legacy=True)              # eval only


def test_synth_refuses_a_file_and_a_foreign_folder(capsys, tmp_path):
    f = tmp_path / "notes.txt"
    f.write_text("mine")
    rc, _, err = run_cli(capsys, "synth", f)
    assert rc == 2 and one_line_error(err) and f.read_text() == "mine"
    (tmp_path / "photos").mkdir()
    (tmp_path / "photos" / "holiday.png").write_bytes(b"\x89PNG")
    rc, _, err = run_cli(capsys, "synth", tmp_path / "photos")
    assert rc == 2 and "not a facelift output" in err
    assert (tmp_path / "photos" / "holiday.png").read_bytes() == b"\x89PNG"


@pytest.mark.parametrize("argv,match", [
    (["--voxel", "nan"], "--voxel"), (["--voxel", "1e-5"], "--voxel"), (["--views", "a,b"], "--views"),
    (["--views", "30"], "--views"), (["--noise", "inf"], "--noise"), (["--count", "0"], "--count"),
])
def test_synth_bad_options_exit_2_before_work(capsys, tmp_path, argv, match):
    rc, _, err = run_cli(capsys, "synth", tmp_path / "s", *argv)
    assert rc == 2 and one_line_error(err) and match in err
    assert not (tmp_path / "s").exists()


def test_template_export_is_marked_and_replaceable_but_never_over_its_source(capsys, tmp_path):
    dest = tmp_path / "mine"
    rc, _, _ = run_cli(capsys, "template", "export", "makehuman", dest)
    assert rc == 0 and (dest / MARKER).is_file() and (dest / "template.json").is_file()
    rc, _, err = run_cli(capsys, "template", "export", "makehuman", dest)   # an earlier output: replaced
    assert rc == 0, err
    before = snapshot(dest)
    rc, _, err = run_cli(capsys, "template", "export", str(dest), dest)     # its own source: refused
    assert rc == 2 and "holds the template" in err and snapshot(dest) == before
    rc, _, _ = run_cli(capsys, "template", "show", str(dest))
    assert rc == 0


# ---------------------------------------------------------------- one atomic step, killed at each step

HELPER = r"""
import sys
from pathlib import Path
from facelift.io.atomic import staged_dir
out, tag = Path(sys.argv[1]), sys.argv[2]
if len(sys.argv) > 3:
    from facelift.cli import _terminate_cleanly
    _terminate_cleanly()
with staged_dir(out, command="test") as tmp:
    for i in range(20):
        (tmp / f"part{i}.txt").write_text(tag)
    if len(sys.argv) > 3:
        print("ready", flush=True)
        sys.stdin.read()
"""


def _write(out: Path, tag: str, *, fault: str | None = None, env=None, term=False):
    e = dict(os.environ, PYTHONPATH=SRC, **(env or {}))
    e.pop("FACELIFT_FAULT", None)
    if fault:
        e["FACELIFT_FAULT"] = fault
    argv = [sys.executable, "-c", HELPER, str(out), tag] + (["term"] if term else [])
    if term:
        return subprocess.Popen(argv, env=e, stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True)
    return subprocess.run(argv, env=e, capture_output=True, text=True)


def _tags(out: Path) -> set:
    return {p.read_text() for p in out.glob("part*.txt")}


def _prepare(tmp_path) -> Path:
    out = tmp_path / "out"
    r = _write(out, "old")
    assert r.returncode == 0, r.stderr
    assert _tags(out) == {"old"} and (out / MARKER).is_file()
    return out


@pytest.mark.parametrize("mode", ["exchange", "fallback"])
@pytest.mark.parametrize("step,expect", [("staged", "old"), ("written", "old"), ("swap", "old"), ("swapped", "new"),
                                         ("journal", "old"), ("between", None)])
def test_kill_at_each_step_never_mixes_nor_loses(tmp_path, mode, step, expect):
    env = {"FACELIFT_NO_RENAMEAT2": "1"} if mode == "fallback" else {}
    if step in ("journal", "between") and mode == "exchange":
        pytest.skip("the exchange has no journal and no step between two renames")
    out = _prepare(tmp_path)
    r = _write(out, "new", fault=step, env=env)
    assert r.returncode == FAULT_EXIT, r.stderr
    if expect is not None:
        assert out.is_dir() and _tags(out) == {expect} and len(list(out.glob("part*.txt"))) == 20
    else:  # the fallback's documented window: OUTDIR missing, the old result beside it
        assert not out.exists()
    leftovers = [p for p in os.listdir(tmp_path) if p.startswith(".facelift-")]
    assert leftovers  # the kill left something behind ...
    # the next run cleans up (and, after the fallback's window, first puts the old result back)
    removed = clean_leftovers(tmp_path)
    assert out.is_dir() and _tags(out) == {expect or "old"}
    assert sorted(os.listdir(tmp_path)) == ["out"], (removed, os.listdir(tmp_path))
    r = _write(out, "newer", env=env)
    assert r.returncode == 0 and _tags(out) == {"newer"} and sorted(os.listdir(tmp_path)) == ["out"]


def test_kill_leaves_a_leftover_that_the_next_run_removes(tmp_path):
    out = _prepare(tmp_path)
    r = _write(out, "new", fault="written")
    assert r.returncode == FAULT_EXIT
    left = [p for p in os.listdir(tmp_path) if p.startswith(".facelift-tmp-")]
    assert len(left) == 1
    r = _write(out, "newer")
    assert r.returncode == 0 and _tags(out) == {"newer"} and sorted(os.listdir(tmp_path)) == ["out"]


def test_exception_inside_removes_the_staging_folder(tmp_path):
    out = _prepare(tmp_path)
    r = _write(out, "new", fault="written:raise")
    assert r.returncode == 1 and "fault injected" in r.stderr
    assert _tags(out) == {"old"} and sorted(os.listdir(tmp_path)) == ["out"]


def test_sigterm_mid_run_removes_the_staging_folder(tmp_path):
    out = _prepare(tmp_path)
    p = _write(out, "new", term=True)
    assert p.stdout.readline().strip() == "ready"  # staged and written, waiting: no sleep involved
    p.send_signal(signal.SIGTERM)
    p.communicate(timeout=60)
    assert _tags(out) == {"old"} and sorted(os.listdir(tmp_path)) == ["out"]


def test_live_runs_staging_is_not_cleaned(tmp_path):
    out = _prepare(tmp_path)
    p = _write(out, "new", term=True)
    try:
        assert p.stdout.readline().strip() == "ready"
        assert clean_leftovers(tmp_path) == []          # its PID is alive
        assert any(n.startswith(".facelift-tmp-") for n in os.listdir(tmp_path))
    finally:
        p.stdin.close()
        p.wait(timeout=60)
    assert _tags(out) == {"new"} and sorted(os.listdir(tmp_path)) == ["out"]


def test_two_runs_racing_leave_one_whole_result(tmp_path):
    out = tmp_path / "out"
    with staged_dir(out, command="a") as a:
        (a / "who").write_text("a")
        with staged_dir(out, command="b") as b:   # a second run finishes first
            (b / "who").write_text("b")
        assert (out / "who").read_text() == "b"
    assert (out / "who").read_text() == "a"       # the last to finish wins, whole
    assert sorted(os.listdir(tmp_path)) == ["out"]


def test_exchange_needs_no_second_rename(tmp_path, monkeypatch):
    """On Linux the swap is one renameat2(RENAME_EXCHANGE): os.rename is never called."""
    if not sys.platform.startswith("linux"):
        pytest.skip("renameat2 is Linux only")
    out = _prepare(tmp_path)

    def no_rename(*a, **k):
        raise AssertionError("os.rename called: not a single exchange")
    monkeypatch.setattr(os, "rename", no_rename)
    with staged_dir(out, command="test") as tmp:
        (tmp / "part0.txt").write_text("swapped")
    assert (out / "part0.txt").read_text() == "swapped" and not (out / "part1.txt").exists()


# ---------------------------------------------------------------- end to end: the demo, twice into one OUTDIR

@pytest.mark.slow
def test_run_replaces_its_own_output_and_marks_it(capsys, tmp_path):
    demo = Path(__file__).resolve().parents[1] / "examples" / "demo" / "case.json"
    out = tmp_path / "out"
    rc, _, err = run_cli(capsys, "run", demo, "-o", out, "--no-report", "-q")
    assert rc == 0, err
    marker = json.loads((out / MARKER).read_text())
    assert marker["facelift_output"] == 1 and marker["command"] == "run"
    first = snapshot(out)
    rc, _, err = run_cli(capsys, "run", demo, "-o", out, "--no-report", "-q")
    assert rc == 0, err
    assert snapshot(out).keys() == first.keys()
    assert sorted(os.listdir(tmp_path)) == ["out"]


# ---------------------------------------------------------------- eval adds files to a result: staged too

def _fake_result(folder: Path, *, marked=True):
    folder.mkdir()
    if marked:
        (folder / MARKER).write_text('{"facelift_output": 1, "version": "0", "command": "run"}\n')
    (folder / "report.json").write_text('{"facelift_report": 1}\n')
    (folder / "result.ply").write_text("mesh")


@pytest.mark.parametrize("marked", [True, False])
def test_eval_writes_through_a_staged_copy(capsys, tmp_path, monkeypatch, marked):
    import facelift.evaluation.evaluate as ev

    out = tmp_path / "out"
    _fake_result(out, marked=marked)
    (tmp_path / "gt").mkdir()
    seen = {}

    def fake_eval(outdir, gt, *, write=True):
        seen["dir"] = Path(outdir)
        assert (Path(outdir) / "result.ply").read_text() == "mesh"   # a full copy of the result
        (Path(outdir) / "eval.json").write_text("{}")
        e = {"mean_mm": 1.0, "p95_mm": 2.0, "max_mm": 3.0}
        return {"input": e, "result": e}
    monkeypatch.setattr(ev, "evaluate_run", fake_eval)
    rc, _, err = run_cli(capsys, "eval", out, tmp_path / "gt")
    assert rc == 0, err
    assert seen["dir"] != out and (out / "eval.json").is_file() and (out / "result.ply").read_text() == "mesh"
    assert (out / MARKER).is_file() and sorted(os.listdir(tmp_path)) == ["gt", "out"]


def test_eval_failure_leaves_the_result_as_it_was(capsys, tmp_path, monkeypatch):
    import facelift.evaluation.evaluate as ev
    from facelift.errors import InputError

    out = tmp_path / "out"
    _fake_result(out)
    (tmp_path / "gt").mkdir()
    before = snapshot(out)

    def bad(outdir, gt, *, write=True):
        (Path(outdir) / "eval.json").write_text("half")
        raise InputError("gt: no mesh.ply")
    monkeypatch.setattr(ev, "evaluate_run", bad)
    rc, _, err = run_cli(capsys, "eval", out, tmp_path / "gt")
    assert rc == 2 and snapshot(out) == before and sorted(os.listdir(tmp_path)) == ["gt", "out"]


def test_eval_refuses_ground_truth_inside_the_result(capsys, tmp_path):
    out = tmp_path / "out"
    _fake_result(out)
    (out / "gt").mkdir()
    rc, _, err = run_cli(capsys, "eval", out, out / "gt")
    assert rc == 2 and "holds the ground truth" in err


# ---------------------------------------------------------------- no body component is dropped

@pytest.mark.slow
def test_a_second_body_component_is_carried_through(tmp_path):
    """Before issue 10 a separate sphere next to the feet vanished and the result was 'INVALID' with no reason."""
    import numpy as np
    import shutil
    import trimesh

    from facelift.api import load_case, run

    demo = Path(__file__).resolve().parents[1] / "examples" / "demo"
    case_dir = tmp_path / "demo"
    shutil.copytree(demo, case_dir, ignore=shutil.ignore_patterns("photos", "ground_truth"))
    doc = json.loads((case_dir / "case.json").read_text())
    for c in doc["cameras"].values():
        c.pop("image", None)
    (case_dir / "case.json").write_text(json.dumps(doc))
    body = trimesh.load(case_dir / "body.ply", process=False)
    ball = trimesh.creation.icosphere(2, radius=0.1)
    ball.apply_translation([0.6, 0.3, 0.0])
    trimesh.util.concatenate([body, ball]).export(case_dir / "body.ply")

    res = run(load_case(case_dir / "case.json"))
    checks = res.report["checks"]
    assert res.ok, checks
    assert checks["components"] == 2
    assert checks["euler_characteristic"] == checks["expected_euler_characteristic"]  # the body's plus the ball's 2
    # every vertex of the ball is in the result, unmoved (up to the PLY's float32)
    from scipy.spatial import cKDTree

    d, _ = cKDTree(res.mesh.V).query(np.asarray(ball.vertices))
    assert d.max() < 1e-6


# ---------------------------------------------------------------- a really full disk

@pytest.fixture
def tiny_disk(tmp_path):
    """A 96 KiB tmpfs (root only; skipped elsewhere)."""
    d = tmp_path / "tiny"
    d.mkdir()
    r = subprocess.run(["mount", "-t", "tmpfs", "-o", "size=96k", "tmpfs", str(d)], capture_output=True)
    if r.returncode != 0:
        pytest.skip("cannot mount a tmpfs here")
    try:
        yield d
    finally:
        subprocess.run(["umount", str(d)], capture_output=True)


@pytest.mark.slow
def test_full_disk_is_exit_3_and_keeps_the_previous_result(capsys, mini_case, tiny_disk):
    out = tiny_disk / "out"
    out.mkdir()
    (out / MARKER).write_text('{"facelift_output": 1, "version": "0", "command": "run"}\n')
    (out / "result.ply").write_text("the previous result")
    before = snapshot(out)
    rc, _, err = run_cli(capsys, "run", mini_case, "-o", out, "--no-report", "-q")
    errors = [l for l in err.splitlines() if l.startswith("facelift: error: ")]  # stage warnings may precede
    assert rc == 3 and len(errors) == 1 and "No space left on device" in errors[0] and "Traceback" not in err
    assert snapshot(out) == before and sorted(os.listdir(tiny_disk)) == ["out"]
