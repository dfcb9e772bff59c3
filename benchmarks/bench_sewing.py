"""Speed of the sewing stages (paper III-C): each sewing function timed alone on the demo case.

One run of :func:`facelift.surgery.pipeline.run` on ``examples/demo/case.json``
records the arguments that each sewing function receives from the pipeline
(``bridge.attach_cps``, ``bridge.bridge``, ``holes.adapt_shores``,
``holes.fill_holes``, ``holes.repair_intersections`` and
``checks.mesh_checks`` on the final mesh; nested calls, e.g. the
``fill_holes`` inside ``repair_intersections``, are not recorded
separately).  Each function is then called again with those arguments,
``--repeats`` times (default 5), and the median is reported, together with
the whole-mesh ``checks.self_intersections`` and the pipeline's own
per-stage times (median of ``--repeats`` runs).

    .venv/bin/python benchmarks/bench_sewing.py [--repeats 5] [--baseline REV_OR_DIR] [--out benchmarks/results]

Baseline in the same run: ``--baseline REV`` (a git revision, read with
``git show``) or ``--baseline DIR`` (a folder holding the old ``holes.py``,
``bridge.py`` and ``checks.py``) builds a shadow copy of the package,
``facelift_baseline``, with those three files replaced (under
``benchmarks/work/sewing``, git-ignored), times it on the same arguments
and checks that old and new code return the same outputs (``same`` column).
The code before the optimisation is ``--baseline 0250e02`` (the sewing
files of that commit); its first run compiles its numba kernels (about a
minute).

Without ``--baseline``, the table compares against these numbers, measured
earlier (NOT in the same run): on 2026-12-13 by this script with the
pre-optimisation files (those of 0250e02) as the baseline, on the 2-core
project machine while another helper's benchmark was running (load about
2), median of 5, seconds; the "after" column is that same run's:

========================  ======  =====
function                  before  after
========================  ======  =====
attach_cps                 0.047  0.029
bridge                     0.230  0.075
adapt_shores               0.645  0.092
fill_holes                 1.343  0.085
repair_intersections       0.402  0.051
mesh_checks (no self-i.)   0.386  0.068
self_intersections (all)   0.200  0.111
pipeline: bridge           0.279  0.102
pipeline: adapt            0.706  0.099
pipeline: fill             1.335  0.085
pipeline: repair           0.406  0.055
pipeline: checks           0.601  0.212
pipeline: total            3.622  0.845
========================  ======  =====

(The pipeline calls ``mesh_checks`` without the self-intersection test and
runs ``self_intersections`` on the whole mesh itself; both are in its
``checks`` stage.)

Writes ``sewing.md`` and ``sewing.json`` into ``--out``.
"""

from __future__ import annotations

import argparse
import copy
import filecmp
import importlib
import json
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
DEMO = ROOT / "examples" / "demo" / "case.json"
SEWING = (("bridge", "attach_cps"), ("bridge", "bridge"), ("holes", "adapt_shores"), ("holes", "fill_holes"),
          ("holes", "repair_intersections"), ("checks", "mesh_checks"))
STAGES = ("bridge", "adapt", "fill", "repair", "checks", "total")
FILES = ("holes.py", "bridge.py", "checks.py")

#: The numbers of the docstring table (seconds), measured before the optimisation, not in the same run.
BEFORE = {
    "attach_cps": 0.047, "bridge": 0.230, "adapt_shores": 0.645, "fill_holes": 1.343,
    "repair_intersections": 0.402, "mesh_checks": 0.386, "self_intersections (all)": 0.200,
    "pipeline: bridge": 0.279, "pipeline: adapt": 0.706, "pipeline: fill": 1.335, "pipeline: repair": 0.406,
    "pipeline: checks": 0.601, "pipeline: total": 3.622,
}


def shadow_package(baseline: str, work: Path) -> str:
    """Build ``facelift_baseline`` (the current package with the old sewing files) and return its name."""
    dst = work / "shadow" / "facelift_baseline"
    src = ROOT / "src" / "facelift"
    old = {}
    p = Path(baseline)
    for f in FILES:
        if p.is_dir():
            old[f] = (p / f).read_text()
        else:
            old[f] = subprocess.run(["git", "-C", str(ROOT), "show", f"{baseline}:src/facelift/{f}"], check=True,
                                    capture_output=True, text=True).stdout
    # copy only what changed (numba's cache is keyed by the source files' time stamps)
    for s in src.rglob("*"):
        if "__pycache__" in s.parts or s.is_dir():
            continue
        d = dst / s.relative_to(src)
        d.parent.mkdir(parents=True, exist_ok=True)
        if s.relative_to(src).as_posix() in FILES:
            if not d.exists() or d.read_text() != old[s.name]:
                d.write_text(old[s.name])
        elif not d.exists() or not filecmp.cmp(s, d, shallow=False):
            shutil.copy2(s, d)
    sys.path.insert(0, str(dst.parent))
    return "facelift_baseline"


def record_calls(pkg: str):
    """Arguments of the top-level sewing calls in one pipeline run of ``pkg`` on the demo case."""
    pipeline = importlib.import_module(f"{pkg}.pipeline")
    case = importlib.import_module(f"{pkg}.io.case").load_case(DEMO)
    calls, depth, saved = [], [0], []
    for mod, name in SEWING:
        m = importlib.import_module(f"{pkg}.{mod}")
        f = getattr(m, name)

        def wrapper(*a, _f=f, _name=name, **k):
            if depth[0] == 0:
                calls.append((_name, copy.deepcopy(a), copy.deepcopy(k)))
            depth[0] += 1
            try:
                return _f(*a, **k)
            finally:
                depth[0] -= 1

        saved.append((m, name, f))
        setattr(m, name, wrapper)
    try:
        res = pipeline.run(case)
    finally:
        for m, name, f in saved:
            setattr(m, name, f)
    return calls, res


def same(a, b) -> bool:
    if isinstance(a, np.ndarray) or isinstance(b, np.ndarray):
        a, b = np.asarray(a), np.asarray(b)
        return a.shape == b.shape and a.dtype == b.dtype and np.array_equal(a, b, equal_nan=a.dtype.kind == "f")
    if isinstance(a, dict):
        return isinstance(b, dict) and a.keys() == b.keys() and all(same(a[k], b[k]) for k in a)
    if isinstance(a, (tuple, list)):
        return isinstance(b, (tuple, list)) and len(a) == len(b) and all(same(x, y) for x, y in zip(a, b))
    if isinstance(a, float) and isinstance(b, float) and a != a and b != b:
        return True
    return a == b


def time_functions(pkg: str, calls, repeats: int):
    """Median seconds per sewing function (and the whole-mesh self-intersection test), and the outputs."""
    out, results = {}, {}
    for name, a, k in calls:
        mod = next(m for m, n in SEWING if n == name)
        f = getattr(importlib.import_module(f"{pkg}.{mod}"), name)
        f(*copy.deepcopy(a), **copy.deepcopy(k))  # warm: numba cache loads, imports
        ts = []
        for _ in range(repeats):
            aa, kk = copy.deepcopy(a), copy.deepcopy(k)
            t0 = time.perf_counter()
            r = f(*aa, **kk)
            ts.append(time.perf_counter() - t0)
        out[name] = statistics.median(ts)
        results[name] = r
    V, F = next(a for n, a, _ in calls if n == "mesh_checks")[:2]
    si = importlib.import_module(f"{pkg}.checks").self_intersections
    si(V, F)
    ts = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        r = si(V, F)
        ts.append(time.perf_counter() - t0)
    out["self_intersections (all)"] = statistics.median(ts)
    results["self_intersections (all)"] = r
    return out, results


def time_pipeline(pkg: str, repeats: int):
    pipeline = importlib.import_module(f"{pkg}.pipeline")
    case = importlib.import_module(f"{pkg}.io.case").load_case(DEMO)
    pipeline.run(case)
    rows = [pipeline.run(case).report["timings_s"] for _ in range(repeats)]
    return {f"pipeline: {s}": statistics.median(r[s] for r in rows) for s in STAGES}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", help="git revision or folder with the old holes.py, bridge.py, checks.py")
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "sewing"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    work, outdir = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    outdir.mkdir(parents=True, exist_ok=True)

    calls, res = record_calls("facelift")
    new, new_out = time_functions("facelift", calls, a.repeats)
    new.update(time_pipeline("facelift", a.repeats))
    if a.baseline:
        pkg = shadow_package(a.baseline, work)
        old, old_out = time_functions(pkg, calls, a.repeats)
        old.update(time_pipeline(pkg, a.repeats))
        label = f"before: {a.baseline}, this run"
        agree = {k: same(new_out[k], old_out[k]) for k in new_out}
    else:
        old, label, agree = BEFORE, "before: docstring numbers, measured earlier, NOT this run", {}
    lines = [f"Sewing stages on the demo case, median of {a.repeats}, seconds ({label}).", "",
             "| function | before | after | speed-up | same output |", "|---|---:|---:|---:|---|"]
    for k in new:
        o = old.get(k, float("nan"))
        s = {True: "yes", False: "NO"}.get(agree.get(k), "-")
        lines.append(f"| {k} | {o:.3f} | {new[k]:.3f} | {o / max(new[k], 1e-9):.1f}x | {s} |")
    lines += ["", f"demo (first run in this process) {res.summary_line()}"]
    table = "\n".join(lines)
    print(table)
    (outdir / "sewing.md").write_text(table + "\n")
    (outdir / "sewing.json").write_text(json.dumps(
        {"repeats": a.repeats, "baseline": a.baseline, "after_s": new, "before_s": old, "same_output": agree,
         "valid": bool(res.ok)}, indent=2))
    if agree and not all(agree.values()):
        print("the baseline gives different outputs for: " + ", ".join(k for k, v in agree.items() if not v))
        return 1
    return 0


if __name__ == "__main__":
    sys.exit(main())
