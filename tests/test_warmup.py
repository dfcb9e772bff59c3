"""Setup's warm-up compiles and caches every numba kernel (issue 12: kernels compiled on a user's first run)."""

import os
import subprocess
import sys
from pathlib import Path

import pytest

from facelift import warmup

ROOT = Path(__file__).resolve().parents[1]


def test_entry_kernels_are_the_kernels_python_calls():
    ks = warmup.entry_kernels()
    assert len(ks) == len(set(ks)) >= 40
    # the two session 14 found compiling on a user's first run
    assert ("facelift.geometry.quality", "_sheet_pairs_of_rows") in ks
    assert ("facelift.geometry.topology", "_count_components") in ks
    # called only by other kernels (compiled into theirs), or inlined: no cache entry of their own
    assert ("facelift.geometry.intersections", "_boxes_meet") not in ks
    assert ("facelift.surgery.neighbours", "_sort_run_kernel") not in ks
    from numba.core.registry import CPUDispatcher

    for mod, name in ks:
        d = warmup._dispatcher(mod, name)
        assert isinstance(d, CPUDispatcher), (mod, name)
        assert d.targetoptions.get("inline", "never") != "always", (mod, name)
        assert type(d._cache).__name__ == "FunctionCache", (mod, name)  # cache=True


def test_two_view_case_keeps_two_cameras(tmp_path):
    import json

    p = warmup._two_view_case(ROOT / "examples" / "demo" / "case.json", tmp_path / "two.json")
    doc = json.loads(p.read_text())
    assert len(doc["cameras"]) == 2 and set(doc["points_2d"]) == set(doc["cameras"])
    assert all(Path(c["image"]).is_file() for c in doc["cameras"].values())


def _run(code_or_args, env, *, module=False):
    cmd = [sys.executable] + (["-m"] if module else ["-c"]) + list(code_or_args)
    return subprocess.run(cmd, env=env, cwd=ROOT, capture_output=True, text=True, timeout=1800)


def test_check_fails_on_an_empty_cache(tmp_path):
    env = dict(os.environ, NUMBA_CACHE_DIR=str(tmp_path / "numba"),
               PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    check = _run(["facelift.warmup", "--check"], env, module=True)
    assert check.returncode == 1 and "no cache entry for" in check.stderr


@pytest.mark.slow
def test_setup_cached_every_kernel_and_a_run_compiles_none(tmp_path):
    """Setup's warm-up (``scripts/setup.sh`` runs it on every install) left every kernel Python calls with a cache
    entry where this checkout's numba looks, and a fresh process running a two-photograph capture with its report
    and every size through the kernels compiles none.  (The warm-up from an empty cache is setup's own run: 1-2
    minutes, too long for the suite; ``--check`` failing on an empty cache is the test above.)"""
    env = dict(os.environ, PYTHONPATH=os.pathsep.join([str(ROOT / "src"), os.environ.get("PYTHONPATH", "")]))
    env.pop("NUMBA_CACHE_DIR", None)
    check = _run(["facelift.warmup", "--check", "-v"], env, module=True)
    assert check.returncode == 0, check.stderr[-2000:]
    n = len(warmup.entry_kernels())
    assert f"{n} of {n} kernels cached" in check.stderr
    code = ("import sys; from facelift.geometry import topology; topology.COMPILED_MIN = 0\n"
            "from facelift import cli, warmup\n"
            f"two = warmup._two_view_case(warmup._demo_case(), __import__('pathlib').Path({str(tmp_path)!r}) / 't.json')\n"
            f"rc = cli.main(['run', str(two), '-o', {str(tmp_path / 'out')!r}, '-q'])\n"
            "print('compiled', warmup.compiled_here())\n")
    r = _run([code], env)
    assert r.returncode == 0, r.stderr[-2000:]
    assert "compiled []" in r.stdout, r.stdout
