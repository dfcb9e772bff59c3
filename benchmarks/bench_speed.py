"""Speed of facelift at every body size (issue 12): the surgery per stage, peak memory, the run with its
report, and the alternatives a user would pick, as ratios measured in the same run.

    .venv/bin/python benchmarks/bench_speed.py [--repeats 3] [--max-faces 2500000] [--out benchmarks/results]

Bodies: the same synthetic capture (seed 0, the same head and clicks) carved at 16 mm and 8 mm voxels,
and the 8 mm and 5.6 mm bodies split 1-to-4 once, twice (8 mm: 1.1M triangles) or more by flat midpoint
subdivision: the same surface with 4x, 16x the triangles.  Every measurement is a fresh process (its
imports and numba cache loads are not counted in the stage times, they are in the run's wall time):

- surgery: ``pipeline.run`` per stage (median of ``--repeats``), wall and CPU seconds (CPU: every thread
  of the process; the machine is shared, so CPU time is the fairer number), peak resident memory, and the
  main thread's CPU seconds (``time.thread_time``: the stages themselves, without the threads beside them,
  which on an idle machine run on the other core: the nearest a loaded machine gives to the idle wall);
- run: ``facelift run CASE -o OUT`` end to end with its report and viewer (median wall, CPU), the size of
  ``viewer.html``;
- baselines in the same run: reading the body mesh (what any tool pays), the smallest body (growth), and
  the alternatives through the same surgery on the demo-sized body: trimesh's ``nricp_amberg`` as the
  deformer (``--deform nricp``), and the plain subdivide-only pipeline (triangulate, place and refine:
  the body's head subdivided, no new face), as ratios to the default surgery;
- full against incremental checks (``--full-checks``): the checks stage both ways;
- ``--malloc``: the plain command with glibc's malloc as it tunes it (:mod:`facelift.allocator`) and with
  glibc's defaults (``FACELIFT_MALLOC=default``), alternating: wall, user, system, minor faults, peak.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PY = sys.executable

#: the child measuring one surgery in a fresh process: prints one JSON line
CHILD_SURGERY = r"""
import json, resource, sys, time, warnings
try:  # as `facelift run`'s own process does (facelift.allocator; a tree without it runs glibc's defaults)
    from facelift.allocator import tune_malloc
    tune_malloc()
except ImportError:
    pass
try:  # as `facelift run` does (facelift.kernel_cache; a tree without it loads kernels as numba does)
    from facelift.kernel_cache import install
    install()
except ImportError:
    pass
warnings.simplefilter("ignore")
from facelift.io.case import load_case
from facelift.io.meshes import read_mesh
from facelift.surgery.pipeline import run
path, deform, full = sys.argv[1], sys.argv[2], sys.argv[3] == "1"
t = time.perf_counter(); read_mesh(str(__import__("pathlib").Path(path).parent / "body.ply")); read_s = time.perf_counter() - t
case = load_case(path)
c0, t0, m0 = time.process_time(), time.perf_counter(), time.thread_time()
res = run(case, deform=deform, full_checks=full)
cpu, wall, main = time.process_time() - c0, time.perf_counter() - t0, time.thread_time() - m0
print(json.dumps({"timings_s": res.report["timings_s"], "cpu_s": cpu, "wall_s": wall, "read_body_s": read_s, "main_cpu_s": main,
                  "faces": case.body.n_faces, "result_faces": res.mesh.n_faces, "valid": res.ok,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""

#: the child timing ``facelift run`` (with its report) in a fresh process
CHILD_RUN = r"""
import json, resource, sys, time, warnings
try:  # as `facelift run`'s own process does (facelift.allocator; a tree without it runs glibc's defaults)
    from facelift.allocator import tune_malloc
    tune_malloc()
except ImportError:
    pass
c0, t0 = time.process_time(), time.perf_counter()
from facelift.cli import main
rc = main(["run", sys.argv[1], "-o", sys.argv[2], "-q"])
print(json.dumps({"rc": rc, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024}))
"""


#: the source tree the children import (``--src``)
SRC = ROOT / "src"


def _child(code, *args, timeout=3600, src=None):
    env = dict(os.environ, PYTHONPATH=str(src or SRC))
    p = subprocess.run([PY, "-c", code, *map(str, args)], capture_output=True, text=True, env=env, timeout=timeout)
    if p.returncode not in (0, 1) or not p.stdout.strip():
        raise RuntimeError(f"child failed ({p.returncode}): {p.stderr[-2000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def make_cases(work: Path, max_faces: int):
    """The bodies (case.json paths), smallest first, up to about ``max_faces`` triangles."""
    import trimesh

    from facelift.capture.synth import synthesize

    plan = ((0.016, 0, 18e3), (0.008, 0, 71e3), (0.008, 1, 286e3), (0.0056, 1, 578e3), (0.008, 2, 1.14e6),
            (0.0056, 2, 2.31e6), (0.008, 3, 4.58e6))  # (the last past the default --max-faces: issue 12's 4.5M body)
    cases = []
    for voxel, subdiv, approx in plan:
        if approx > max_faces:
            continue
        base = work / f"v{voxel * 1000:.1f}mm"
        if not (base / "case.json").is_file():
            synthesize(base, seed=0, voxel=voxel)
        d = base if subdiv == 0 else work / f"v{voxel * 1000:.1f}mm_x{4 ** subdiv}"
        if subdiv and not (d / "case.json").is_file():
            shutil.copytree(base, d, dirs_exist_ok=True)
            m = trimesh.load(base / "body.ply", process=False)
            V, F = m.vertices, m.faces
            for _ in range(subdiv):
                V, F = trimesh.remesh.subdivide(V, F)
            trimesh.Trimesh(V, F, process=False).export(d / "body.ply")
        cases.append(d / "case.json")
    return cases


def _median_rows(rows):
    stages = list(rows[0]["timings_s"])
    return {
        "faces": rows[0]["faces"], "result_faces": rows[0]["result_faces"], "valid": all(r["valid"] for r in rows),
        "stages_s": {s: statistics.median(r["timings_s"].get(s, 0.0) for r in rows) for s in stages},
        "cpu_s": statistics.median(r["cpu_s"] for r in rows),
        "main_cpu_s": statistics.median(r.get("main_cpu_s", float("nan")) for r in rows),
        "read_body_s": statistics.median(r["read_body_s"] for r in rows),
        "peak_mb": max(r["peak_mb"] for r in rows), "n": len(rows),
    }


def surgery(case, repeats, *, deform="pyramids_hull", full=False, src=None):
    return _median_rows([_child(CHILD_SURGERY, case, deform, int(full), src=src) for _ in range(repeats)])


def compare(cases, repeats, base_src, *, big=8e5, big_repeats=1) -> str:
    """Base code (``base_src``) against this tree's on the same bodies, measured alternately: a markdown table.

    Each measurement is a fresh process; base and new alternate run by run, so that a change of the
    machine's load falls on both.  Per body: the median surgery wall and CPU seconds, per stage wall
    seconds and peak memory of each, and new / base.
    """
    rows = []
    for c in cases:
        base, new = [], []
        from facelift.io.meshes import read_mesh

        reps = big_repeats if read_mesh(Path(c).parent / "body.ply").n_faces > big else repeats
        for _ in range(reps):
            base.append(_child(CHILD_SURGERY, c, "pyramids_hull", 0, src=base_src))
            new.append(_child(CHILD_SURGERY, c, "pyramids_hull", 0))
        b, n = _median_rows(base), _median_rows(new)
        rows.append((Path(c).parent.name, b, n))
        print(f"{Path(c).parent.name}: {n['faces']} triangles: base {b['stages_s']['total']:.2f} s (CPU {b['cpu_s']:.2f}, "
              f"main thread {b['main_cpu_s']:.2f}), new {n['stages_s']['total']:.2f} s (CPU {n['cpu_s']:.2f}, main thread "
              f"{n['main_cpu_s']:.2f}), peak {b['peak_mb']:.0f} -> {n['peak_mb']:.0f} MB; background: base "
              + ", ".join(f"{k} {v:.2f}" for k, v in b["stages_s"].items() if k.endswith("_background")) + "; new "
              + ", ".join(f"{k} {v:.2f}" for k, v in n["stages_s"].items() if k.endswith("_background")), flush=True)
    # the threads beside the stages (``*_background``) overlap them: not columns of the sum
    stages = [k for k in rows[0][2]["stages_s"] if k != "total" and not k.endswith("_background")]
    out = ["| body | triangles | runs | code | " + " | ".join(stages)
           + " | surgery wall | surgery CPU | main-thread CPU | peak MB | valid |",
           "|---|---:|---:|---|" + "---:|" * len(stages) + "---:|---:|---:|---:|---|"]
    for name, b, n in rows:
        for lbl, r in (("base", b), ("new", n)):
            out.append(f"| {name} | {r['faces']} | {r['n']} | {lbl} | "
                       + " | ".join(f"{r['stages_s'].get(k, float('nan')):.3f}" for k in stages)
                       + f" | {r['stages_s']['total']:.2f} | {r['cpu_s']:.2f} | {r['main_cpu_s']:.2f} | {r['peak_mb']:.0f} | "
                       f"{r['valid']} |")
        out.append(f"| | | | new / base | " + " | ".join(
            f"{n['stages_s'].get(k, 0) / max(b['stages_s'].get(k, 0), 1e-9):.2f}" for k in stages)
            + f" | {n['stages_s']['total'] / b['stages_s']['total']:.2f} | {n['cpu_s'] / b['cpu_s']:.2f} | "
            f"{n['main_cpu_s'] / b['main_cpu_s']:.2f} | {n['peak_mb'] / b['peak_mb']:.2f} | |")
    return "\n".join(out)


def run_with_report(case, repeats):
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_speed_") as tmp:
        for i in range(repeats):
            out = Path(tmp) / f"out{i}"
            r = _child(CHILD_RUN, case, out)
            r["viewer_mb"] = (out / "viewer.html").stat().st_size / 1e6 if (out / "viewer.html").is_file() else None
            rows.append(r)
            shutil.rmtree(out, ignore_errors=True)
    return {"wall_s": statistics.median(r["wall_s"] for r in rows), "cpu_s": statistics.median(r["cpu_s"] for r in rows),
            "peak_mb": max(r["peak_mb"] for r in rows), "viewer_mb": rows[-1]["viewer_mb"], "n": len(rows)}


#: the child timing ``facelift run`` with its report per phase (imports, checks, surgery, rig, figures, viewer,
#: report), wall and CPU seconds, by wrapping the functions ``facelift.api.save_result`` calls
CHILD_RUN_PHASES = r"""
import json, os, resource, sys, time
c0, t0 = time.process_time(), time.perf_counter()
import facelift.cli as cli
import facelift.api as api
T = {"imports": [time.perf_counter() - t0, time.process_time() - c0]}
def wrap(mod, name, label):
    f = getattr(mod, name)
    def g(*a, **k):
        w, c = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            x = T.setdefault(label, [0.0, 0.0]); x[0] += time.perf_counter() - w; x[1] += time.process_time() - c
    setattr(mod, name, g)
wrap(api, "check_case", "check case")
wrap(api, "run", "surgery")
wrap(api, "_build_rig", "rig")
wrap(api, "write_mesh", "write meshes")
import facelift.viz.report as rep, facelift.viz.viewer as vw
wrap(rep, "figures", "figures")
wrap(vw, "write_viewer", "viewer")
wrap(rep, "write_report", "report.html")
l0 = os.getloadavg()[0]
rc = cli.main(["run", sys.argv[1], "-o", sys.argv[2], "-q"])
print(json.dumps({"rc": rc, "wall_s": time.perf_counter() - t0, "cpu_s": time.process_time() - c0, "phases": T,
                  "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "load": [l0, os.getloadavg()[0]]}))
"""


def compare_run(cases, repeats, base_src) -> str:
    """``facelift run`` with report and viewer, base code (``base_src``) against this tree's: a markdown table.

    Fresh processes, base and new alternating run by run (a change of the machine's load falls on both);
    per body the median wall and CPU seconds (CPU: every thread of the process), the median of each phase
    (:data:`CHILD_RUN_PHASES`), the peak memory, the load averages seen, and new / base.
    """
    rows = []
    with tempfile.TemporaryDirectory(prefix="bench_run_") as tmp:
        for c in cases:
            runs = {"base": [], "new": []}
            for i in range(repeats):
                for lbl, src in (("base", base_src), ("new", None)):
                    out = Path(tmp) / f"{lbl}{i}"
                    r = _child(CHILD_RUN_PHASES, c, out, src=src)
                    r["viewer_mb"] = (out / "viewer.html").stat().st_size / 1e6
                    runs[lbl].append(r)
                    shutil.rmtree(out, ignore_errors=True)
            med = {lbl: _median_run(rs) for lbl, rs in runs.items()}
            name = "demo" if Path(c).parent.name == "demo" else Path(c).parent.name
            from facelift.io.meshes import read_mesh

            rows.append((name, read_mesh(Path(c).parent / "body.ply").n_faces, med))
            print(f"{name}: run base {med['base']['wall_s']:.2f} s (CPU {med['base']['cpu_s']:.2f}), new "
                  f"{med['new']['wall_s']:.2f} s (CPU {med['new']['cpu_s']:.2f})", flush=True)
    phases = list(rows[0][2]["new"]["phases"])
    out = ["| body | triangles | runs | code | run wall s | run CPU s | " + " | ".join(f"{p} (CPU)" for p in phases)
           + " | peak MB | viewer.html MB | load |",
           "|---|---:|---:|---|---:|---:|" + "---:|" * len(phases) + "---:|---:|---|"]
    for name, nf, med in rows:
        for lbl in ("base", "new"):
            r = med[lbl]
            out.append(f"| {name} | {nf} | {r['n']} | {lbl} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} | "
                       + " | ".join(f"{r['phases'].get(p, [0, 0])[0]:.2f} ({r['phases'].get(p, [0, 0])[1]:.2f})"
                                    for p in phases)
                       + f" | {r['peak_mb']:.0f} | {r['viewer_mb']:.1f} | {r['load']} |")
        b, n = med["base"], med["new"]
        out.append(f"| | | | new / base | {n['wall_s'] / b['wall_s']:.2f} | {n['cpu_s'] / b['cpu_s']:.2f} | "
                   + " | ".join(f"{n['phases'].get(p, [0, 1e-9])[1] / max(b['phases'].get(p, [0, 1e-9])[1], 1e-9):.2f}"
                                for p in phases) + f" | {n['peak_mb'] / b['peak_mb']:.2f} | | |")
    return "\n".join(out)


#: the child budgeting ``facelift run`` with its report: every phase's wall and CPU seconds (functions wrapped where
#: they exist in the tree measured), the imports made by each phase and numba's first calls (cache loads and its
#: one-time set-up) as parts of the phases they happen in, and the wall clock at its first and last line (the
#: parent adds the interpreter's start and exit)
CHILD_RUN_BUDGET = r"""
import time
T_FIRST = time.time()
import builtins, json, os, resource, sys
w00, c00 = time.perf_counter(), time.process_time()
ACC, STACK = {}, []
def add(label, w, c):
    x = ACC.setdefault(label, [0.0, 0.0]); x[0] += w; x[1] += c
_imp, depth = builtins.__import__, [0]
def imp(name, *a, **k):
    if depth[0] or (name in sys.modules and not (len(a) > 2 and a[2])):
        return _imp(name, *a, **k)
    depth[0] += 1; w, c, n0 = time.perf_counter(), time.process_time(), len(sys.modules)
    try:
        return _imp(name, *a, **k)
    finally:
        depth[0] -= 1
        if len(sys.modules) != n0:
            add("  of which imports", time.perf_counter() - w, time.process_time() - c)
builtins.__import__ = imp
def wrap(mod, name, label):
    f = getattr(mod, name, None)
    if f is None:
        return
    def g(*a, **k):
        STACK.append(label); w, c = time.perf_counter(), time.process_time()
        try:
            return f(*a, **k)
        finally:
            STACK.pop(); add(label, time.perf_counter() - w, time.process_time() - c)
    setattr(mod, name, g)
w0, c0 = time.perf_counter(), time.process_time()
import facelift.cli as cli, facelift.api as api
add("imports: facelift.cli + api", time.perf_counter() - w0, time.process_time() - c0)
import numba.core.dispatcher as nd
_cfa, nb_depth = nd.Dispatcher._compile_for_args, [0]
def cfa(self, *a, **k):
    if nb_depth[0]:
        return _cfa(self, *a, **k)
    nb_depth[0] += 1; w, c = time.perf_counter(), time.process_time()
    try:
        return _cfa(self, *a, **k)
    finally:
        nb_depth[0] -= 1; add("  of which numba first calls", time.perf_counter() - w, time.process_time() - c)
nd.Dispatcher._compile_for_args = cfa
import facelift.viz.report as rep, facelift.viz.viewer as vw, facelift.viz.figures as fg, facelift.viz.canvas as cv
for mod, name, label in ((api, "load_case", "load case (case, body, template, photos)"),
                         (api, "triangulate_case", "triangulate + CP checks"), (api, "_check_cps", "triangulate + CP checks"),
                         (api, "run", "surgery"), (api, "write_mesh", "write meshes"), (api, "_build_rig", "rig (solve)"),
                         (api, "_rig_in_background", "rig (solve)"), (api, "_rig_result", "rig (wait)"),
                         (fg, "_upload_before_after", "figures: GL upload"),
                         (fg, "_before_after_canvas", "figures: before/after pictures"),
                         (fg, "photo_canvas", "figures: photo canvases"), (cv.Canvas, "png", "figures: PNG encode + write"),
                         (rep, "figures", "figures (all)"), (vw, "write_viewer", "viewer.html"), (rep, "write_report", "report.html")):
    wrap(mod, name, label)
w1, c1 = time.perf_counter(), time.process_time()
sys.argv = ["facelift", "run", sys.argv[1], "-o", sys.argv[2], "-q"]
def report(rc):
    add("cli.main", time.perf_counter() - w1, time.process_time() - c1)
    out = {"rc": rc, "wall_s": time.perf_counter() - w00, "cpu_s": time.process_time() - c00, "phases": ACC,
           "peak_mb": resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024, "load": os.getloadavg()[0],
           "children_peak_mb": resource.getrusage(resource.RUSAGE_CHILDREN).ru_maxrss / 1024, "t_first": T_FIRST}
    out["t_last"] = time.time()
    print(json.dumps(out), flush=True)
real_exit = getattr(cli, "_exit_now", None)
if real_exit is not None:  # (a tree whose run ends by os._exit: the line is printed on the way out)
    cli._exit_now = lambda rc: (report(rc), real_exit(rc))
rc = cli.main()  # (the process's own command line, as the `facelift` script calls it)
report(rc)
"""

#: the budget table's rows: (label, phase keys summed); "rest of cli.main" is what the phases leave of it
BUDGET_ROWS = (
    ("interpreter start", ("start",)), ("imports: facelift.cli + api", ("imports: facelift.cli + api",)),
    ("load case (case, body, template, photos)", ("load case (case, body, template, photos)",)),
    ("triangulate + CP checks", ("triangulate + CP checks",)), ("surgery", ("surgery",)),
    ("write meshes", ("write meshes",)), ("rig (solve)", ("rig (solve)",)), ("rig (wait)", ("rig (wait)",)),
    ("figures (all)", ("figures (all)",)), ("  figures: GL upload", ("figures: GL upload",)),
    ("  figures: before/after pictures", ("figures: before/after pictures",)),
    ("  figures: photo canvases", ("figures: photo canvases",)), ("  figures: PNG encode + write", ("figures: PNG encode + write",)),
    ("viewer.html", ("viewer.html",)), ("report.html", ("report.html",)), ("rest of cli.main", ("rest",)),
    ("interpreter exit", ("exit",)), ("  of which imports (in the phases above)", ("  of which imports",)),
    ("  of which numba first calls (in the phases above)", ("  of which numba first calls",)),
)


def _timed_process(cmd, env):
    """``(wall s, CPU s of the child, stdout, parent's time.time() at its end)`` of one fresh process."""
    t0 = time.perf_counter()
    p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.PIPE, env=env)
    out, err = p.communicate()
    wall, end = time.perf_counter() - t0, time.time()
    ru = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode not in (0, 1):
        raise RuntimeError(f"child failed ({p.returncode}): {err.decode()[-2000:]}")
    return wall, ru, out.decode(), end


def _run_codes(base_src, modes) -> list:
    """``[(label, src, env extra)]``: ``base_src``'s tree (if given), then this one per mode (``new`` as configured,
    ``serial`` / ``forked``: ``FACELIFT_BACKGROUND=0`` / ``1``), their bytecode compiled as an installed package has it."""
    import compileall

    extra = {"new": {}, "serial": {"FACELIFT_BACKGROUND": "0"}, "forked": {"FACELIFT_BACKGROUND": "1"}}
    for src in {SRC, *([Path(base_src)] if base_src else [])}:
        compileall.compile_dir(str(src), quiet=1)
    return ([("base", Path(base_src), {})] if base_src else []) + [(m, SRC, extra[m]) for m in modes]


def _plain_run(case, out, env) -> tuple[float, float]:
    """``(wall, CPU)`` seconds of one ``python -m facelift run CASE -o OUT -q`` in a fresh process (from outside)."""
    ru0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall, ru, _, _ = _timed_process([PY, "-m", "facelift", "run", str(case), "-o", str(out), "-q"], env)
    return wall, (ru.ru_utime - ru0.ru_utime) + (ru.ru_stime - ru0.ru_stime)


def run_plain(case, repeats, base_src=None, *, modes=("serial", "forked")) -> str:
    """The plain ``facelift run CASE`` only (no budget child), codes alternating run by run: each run's wall,
    CPU and load average, and per code the minimum and median wall (the minimum: the nearest a shared machine
    gives to an idle one) and the median CPU."""
    codes = _run_codes(base_src, modes)
    runs = {lbl: [] for lbl, _, _ in codes}
    with tempfile.TemporaryDirectory(prefix="bench_plain_") as tmp:
        for i in range(repeats):
            for lbl, src, env_extra in codes:
                env = dict(os.environ, PYTHONPATH=str(src), **env_extra)
                out = Path(tmp) / f"{lbl}{i}"
                load = os.getloadavg()[0]
                wall, cpu = _plain_run(case, out, env)
                shutil.rmtree(out, ignore_errors=True)
                runs[lbl].append((wall, cpu, load))
                print(f"{lbl} {i}: {wall:.2f} s wall, {cpu:.2f} s CPU (load {load:.1f})", flush=True)
    out = ["| code | runs | wall s, each run (load average at its start) | min wall s | median wall s | median CPU s |",
           "|---|---:|---|---:|---:|---:|"]
    for lbl, rs in runs.items():
        out.append(f"| {lbl} | {len(rs)} | " + ", ".join(f"{w:.2f} ({l:.1f})" for w, _, l in rs)
                   + f" | {min(r[0] for r in rs):.2f} | {statistics.median(r[0] for r in rs):.2f} | "
                   f"{statistics.median(r[1] for r in rs):.2f} |")
    return "\n".join(out)


def run_budget(case, repeats, base_src=None, *, modes=("new",)) -> str:
    """``facelift run CASE`` with report and viewer as a user runs it, and its wall-time budget (issue 12).

    For each code (``base_src``'s tree, then this one, alternating run by run): the plain command
    (``python -m facelift run CASE -o OUT -q``, a fresh process: wall and CPU seconds from outside, the
    interpreter's start and exit included), then the same in :data:`CHILD_RUN_BUDGET`, per phase.  Medians of
    ``repeats``; the machine's load average noted.  ``modes``: this tree's runs, ``new`` (as configured),
    ``serial`` and ``forked`` (``FACELIFT_BACKGROUND=0`` / ``1``: :data:`facelift.api.BACKGROUND`).
    """
    codes = _run_codes(base_src, modes)
    base_src = base_src if base_src else None
    runs = {lbl: [] for lbl, _, _ in codes}
    with tempfile.TemporaryDirectory(prefix="bench_budget_") as tmp:
        for i in range(repeats):
            for lbl, src, env_extra in codes:
                env = dict(os.environ, PYTHONPATH=str(src), **env_extra)
                out = Path(tmp) / f"{lbl}{i}"
                wall, cpu = _plain_run(case, out, env)
                shutil.rmtree(out, ignore_errors=True)
                t_start = time.time()
                bwall, _, text, t_end = _timed_process([PY, "-c", CHILD_RUN_BUDGET, str(case), str(out)], env)
                shutil.rmtree(out, ignore_errors=True)
                b = json.loads(text.strip().splitlines()[-1])
                ph = {k: v for k, v in b["phases"].items()}
                ph["start"] = [b["t_first"] - t_start, float("nan")]
                ph["exit"] = [t_end - b["t_last"], float("nan")]
                known = sum(v[0] for k, v in ph.items() if not k.startswith("  ") and k not in
                            ("cli.main", "start", "exit", "imports: facelift.cli + api")
                            and not k.startswith("figures:"))
                ph["rest"] = [ph["cli.main"][0] - known, float("nan")]
                runs[lbl].append({"wall_s": wall, "cpu_s": cpu, "load": os.getloadavg()[0], "phases": ph,
                                  "budget_wall_s": bwall, "peak_mb": b["peak_mb"],
                                  "children_peak_mb": b["children_peak_mb"]})
                print(f"{lbl} {i}: run {wall:.2f} s wall, {cpu:.2f} s CPU (load {os.getloadavg()[0]:.1f})", flush=True)
    med = {lbl: {"wall_s": statistics.median(r["wall_s"] for r in rs), "cpu_s": statistics.median(r["cpu_s"] for r in rs),
                 "peak_mb": max(r["peak_mb"] for r in rs), "children_peak_mb": max(r["children_peak_mb"] for r in rs),
                 "load": f"{min(r['load'] for r in rs):.1f}-{max(r['load'] for r in rs):.1f}",
                 "phases": {k: [statistics.median(r["phases"].get(k, [0.0, 0.0])[j] for r in rs) for j in (0, 1)]
                            for k in {k for r in rs for k in r["phases"]}}}
           for lbl, rs in runs.items()}
    cols = [lbl for lbl, _, _ in codes]
    last = cols[-1]
    out = [f"| phase | " + " | ".join(f"{c} wall s | {c} CPU s" for c in cols)
           + (f" | {last} / base wall |" if base_src else " |"),
           "|---|" + "---:|---:|" * len(cols) + ("---:|" if base_src else "")]
    for label, keys in BUDGET_ROWS:
        cells = []
        for c in cols:
            w = sum(med[c]["phases"].get(k, [0.0, 0.0])[0] for k in keys)
            u = sum(med[c]["phases"].get(k, [0.0, 0.0])[1] for k in keys)
            cells.append(f"{w:.3f} | " + ("" if u != u else f"{u:.3f}"))
        ratio = ""
        if base_src:
            wb = sum(med["base"]["phases"].get(k, [0.0, 0.0])[0] for k in keys)
            wn = sum(med[last]["phases"].get(k, [0.0, 0.0])[0] for k in keys)
            ratio = f" {wn / wb:.2f} |" if wb > 1e-3 else " |"
        out.append(f"| {label} | " + " | ".join(cells) + (" |" + ratio if base_src else " |"))
    out.append(f"| **`facelift run` (plain command, from outside)** | " + " | ".join(
        f"**{med[c]['wall_s']:.2f}** | **{med[c]['cpu_s']:.2f}**" for c in cols)
        + (f" | {med[last]['wall_s'] / med['base']['wall_s']:.2f} |" if base_src else " |"))
    out.append(f"| peak resident MB: the process (its forked children) | " + " | ".join(
        f"{med[c]['peak_mb']:.0f} | ({med[c]['children_peak_mb']:.0f})" for c in cols) + (" | |" if base_src else " |"))
    out.append("")
    out.append(f"Load average during the runs: " + ", ".join(f"{c} {med[c]['load']}" for c in cols) + f"; {repeats} "
               "repeats, medians (each row's own median: the rows do not add up exactly).")
    return "\n".join(out)


def _process_usage(cmd, env):
    """``(wall s, CPU s (user + system) of the child, its stdout)``: one fresh process, its own rusage (``os.wait4``)."""
    with tempfile.TemporaryFile() as err:
        t0 = time.perf_counter()
        p = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=err, env=env)
        out = p.stdout.read()
        _, status, ru = os.wait4(p.pid, 0)
        wall = time.perf_counter() - t0
        p.returncode = os.waitstatus_to_exitcode(status)
        if p.returncode not in (0, 1):
            err.seek(0)
            raise RuntimeError(f"child failed ({p.returncode}): {err.read().decode()[-2000:]}")
    return wall, ru.ru_utime + ru.ru_stime, out.decode()


#: ``--blas``: the environments compared (OpenBLAS's own variable, read when numpy / scipy load it)
BLAS_MODES = {"unset": None, "OPENBLAS_NUM_THREADS=1": "1"}


def compare_blas(cases, repeats, *, run_case=None) -> str:
    """OpenBLAS's threads (issue 12): each body's surgery in fresh processes with ``OPENBLAS_NUM_THREADS``
    unset and ``=1``, alternating run by run, and (``run_case``) the plain ``python -m facelift run CASE -o OUT``
    (its report included) the same way: medians of the process's wall and CPU (imports included), the
    surgery's own wall and CPU, peak memory, and ``=1 / unset``.  The variable is removed from the unset
    runs' environment, whatever the caller's."""
    def env_for(v):
        env = dict(os.environ, PYTHONPATH=str(SRC))
        env.pop("OPENBLAS_NUM_THREADS", None)
        if v is not None:
            env["OPENBLAS_NUM_THREADS"] = v
        return env

    rows = []
    for case in cases:
        got = {m: [] for m in BLAS_MODES}
        for _ in range(repeats):
            for m, v in BLAS_MODES.items():
                wall, cpu, out = _process_usage([PY, "-c", CHILD_SURGERY, str(case), "pyramids_hull", "0"], env_for(v))
                r = json.loads(out.strip().splitlines()[-1])
                got[m].append({"wall": wall, "cpu": cpu, "s_wall": r["wall_s"], "s_cpu": r["cpu_s"],
                               "peak": r["peak_mb"], "faces": r["faces"], "valid": r["valid"],
                               "load": os.getloadavg()[0]})
        rows.append((case.parent.name, "surgery", got))
    if run_case is not None:
        got = {m: [] for m in BLAS_MODES}
        with tempfile.TemporaryDirectory(prefix="bench_blas_") as tmp:
            for i in range(repeats):
                for m, v in BLAS_MODES.items():
                    out_dir = Path(tmp) / f"out{i}"
                    wall, cpu, _ = _process_usage([PY, "-m", "facelift", "run", str(run_case), "-o", str(out_dir), "-q"],
                                                  env_for(v))
                    shutil.rmtree(out_dir, ignore_errors=True)
                    got[m].append({"wall": wall, "cpu": cpu, "s_wall": float("nan"), "s_cpu": float("nan"),
                                   "peak": float("nan"), "faces": None, "valid": True, "load": os.getloadavg()[0]})
        rows.append((run_case.parent.name, "facelift run", got))
    med = statistics.median
    lines = ["| body | triangles | what | OPENBLAS_NUM_THREADS | runs | process wall | process CPU | surgery wall "
             "| surgery CPU | peak MB | load | valid |", "|---|---:|---|---|---:|---:|---:|---:|---:|---:|---:|---|"]
    for name, what, got in rows:
        meds = {}
        for m, rs in got.items():
            meds[m] = {k: med(r[k] for r in rs) for k in ("wall", "cpu", "s_wall", "s_cpu", "load")}
            meds[m]["peak"] = max(r["peak"] for r in rs)
            lines.append(f"| {name} | {rs[0]['faces'] or ''} | {what} | {m} | {len(rs)} | {meds[m]['wall']:.2f} | "
                         f"{meds[m]['cpu']:.2f} | {meds[m]['s_wall']:.2f} | {meds[m]['s_cpu']:.2f} | "
                         f"{meds[m]['peak']:.0f} | {meds[m]['load']:.1f} | {all(r['valid'] for r in rs)} |")
        a, b = meds["unset"], meds["OPENBLAS_NUM_THREADS=1"]
        lines.append(f"| | | | =1 / unset | | {b['wall'] / a['wall']:.2f} | {b['cpu'] / a['cpu']:.2f} | "
                     f"{b['s_wall'] / a['s_wall']:.2f} | {b['s_cpu'] / a['s_cpu']:.2f} | | | |")
    return "\n".join(lines)


#: ``--malloc``: the environments compared (:mod:`facelift.allocator`: the command tunes glibc's malloc unless told not to)
MALLOC_MODES = {"glibc default": "default", "tuned": None}


def compare_malloc(cases, repeats, *, report: bool = False) -> str:
    """glibc's malloc as the command tunes it (:func:`facelift.allocator.tune_malloc`) against its defaults
    (``FACELIFT_MALLOC=default``): the plain ``python -m facelift run CASE -o OUT -q`` (``--no-report`` unless
    ``report``) on each body in fresh processes, alternating run by run; medians of wall, user and system CPU and
    minor page faults (``os.wait4``'s rusage of the command), its peak resident memory, and tuned / default."""
    def env_for(v):
        env = dict(os.environ, PYTHONPATH=str(SRC))
        env.pop("FACELIFT_MALLOC", None)
        if v is not None:
            env["FACELIFT_MALLOC"] = v
        return env

    med = statistics.median
    lines = ["| body | malloc | runs | wall s | user s | system s | minor faults | peak MB | load |",
             "|---|---|---:|---:|---:|---:|---:|---:|---:|"]
    for case in cases:
        got = {m: [] for m in MALLOC_MODES}
        with tempfile.TemporaryDirectory(prefix="bench_malloc_") as tmp:
            for i in range(repeats):
                for m, v in MALLOC_MODES.items():
                    out_dir = Path(tmp) / f"out{i}"
                    cmd = [PY, "-m", "facelift", "run", str(case), "-o", str(out_dir), "-q"]
                    load = os.getloadavg()[0]
                    t0 = time.perf_counter()
                    p = subprocess.Popen(cmd + ([] if report else ["--no-report"]), stdout=subprocess.DEVNULL,
                                         stderr=subprocess.DEVNULL, env=env_for(v))
                    _, status, ru = os.wait4(p.pid, 0)
                    wall = time.perf_counter() - t0
                    if os.waitstatus_to_exitcode(status) not in (0, 1):
                        raise RuntimeError(f"{case}: facelift run failed ({os.waitstatus_to_exitcode(status)})")
                    shutil.rmtree(out_dir, ignore_errors=True)
                    got[m].append({"wall": wall, "user": ru.ru_utime, "sys": ru.ru_stime, "faults": ru.ru_minflt,
                                   "peak": ru.ru_maxrss / 1024, "load": load})
        meds = {}
        for m, rs in got.items():
            meds[m] = {k: med(r[k] for r in rs) for k in ("wall", "user", "sys", "faults", "load")}
            meds[m]["peak"] = max(r["peak"] for r in rs)
            x = meds[m]
            lines.append(f"| {case.parent.name} | {m} | {len(rs)} | {x['wall']:.2f} | {x['user']:.2f} | {x['sys']:.2f} | "
                         f"{x['faults']:.0f} | {x['peak']:.0f} | {x['load']:.1f} |")
        a, b = meds["glibc default"], meds["tuned"]
        lines.append(f"| | tuned / default | | {b['wall'] / a['wall']:.2f} | {b['user'] / a['user']:.2f} | "
                     f"{b['sys'] / max(a['sys'], 1e-9):.2f} | {b['faults'] / max(a['faults'], 1):.2f} | "
                     f"{b['peak'] / a['peak']:.2f} | |")
    return "\n".join(lines)


def _median_run(rs):
    phases = list(rs[0]["phases"])
    loads = [x for r in rs for x in r["load"]]
    return {"wall_s": statistics.median(r["wall_s"] for r in rs), "cpu_s": statistics.median(r["cpu_s"] for r in rs),
            "phases": {p: [statistics.median(r["phases"].get(p, [0, 0])[k] for r in rs) for k in (0, 1)] for p in phases},
            "peak_mb": max(r["peak_mb"] for r in rs), "viewer_mb": rs[-1]["viewer_mb"], "n": len(rs),
            "load": f"{min(loads):.1f}-{max(loads):.1f}"}


def _table(results, stages):
    lines = ["| body | triangles | runs | read body (baseline) | " + " | ".join(stages)
             + " | surgery wall | surgery CPU | peak MB | valid |",
             "|---|---:|---:|---:|" + "---:|" * len(stages) + "---:|---:|---:|---|"]
    for name, r in results:
        s = r["surgery"]
        lines.append(f"| {name} | {s['faces']} | {s['n']} | {s['read_body_s']:.3f} | "
                     + " | ".join(f"{s['stages_s'].get(k, float('nan')):.3f}" for k in stages)
                     + f" | {s['stages_s']['total']:.2f} | {s['cpu_s']:.2f} | {s['peak_mb']:.0f} | {s['valid']} |")
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--big-repeats", type=int, default=1, help="repeats for bodies over --big triangles")
    ap.add_argument("--big", type=float, default=8e5, help="bodies over this many triangles are run --big-repeats times")
    ap.add_argument("--max-faces", type=float, default=2.5e6, help="largest body (triangles)")
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "speed"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--no-alternatives", action="store_true")
    ap.add_argument("--src", default=str(ROOT / "src"), help="source tree the measured children import")
    ap.add_argument("--base-src", help="compare the surgery against this source tree (e.g. main's, from git "
                    "archive), base and new alternating, and print only that table")
    ap.add_argument("--run-base-src", help="compare `facelift run` with report against this source tree (base and "
                    "new alternating, per phase) on the demo and the 286k body, and print only that table")
    ap.add_argument("--run-budget", action="store_true", help="the wall-time budget of `facelift run` on the demo, per "
                    "phase (with --run-base-src: against that tree, alternating), and print only that table")
    ap.add_argument("--run-plain", action="store_true", help="like --run-budget, the plain command only: each run's "
                    "wall and load, min and median per code")
    ap.add_argument("--case", help="with --run-budget: the case (default: the demo)")
    ap.add_argument("--budget-modes", default="new", help="with --run-budget: this tree's runs, comma-separated: new "
                    "(as configured), serial, forked (FACELIFT_BACKGROUND=0 / 1)")
    ap.add_argument("--blas", action="store_true", help="OpenBLAS's threads: the surgery of --bodies (default: demo, "
                    "v8.0mm_x4, v8.0mm_x16) and the plain `facelift run` on the demo with OPENBLAS_NUM_THREADS "
                    "unset and =1, alternating")
    ap.add_argument("--malloc", action="store_true", help="glibc's malloc as `facelift run` tunes it against its "
                    "defaults (FACELIFT_MALLOC=default): the plain command --no-report on --bodies (default: demo, "
                    "v8.0mm_x16), alternating; wall, user, system, minor faults, peak")
    ap.add_argument("--malloc-report", action="store_true", help="with --malloc: the command with its report")
    ap.add_argument("--cases", help="with --base-src: compare on these case.json files (comma-separated) instead of "
                    "the generated bodies, e.g. captures with two or three photographs (their one-view CPs' re-read)")
    ap.add_argument("--bodies", help="with --base-src: the bodies to compare, comma-separated folder names "
                    "(default: demo, v5.6mm_x4, v8.0mm_x16), e.g. demo,v8.0mm_x4,v8.0mm_x16")
    a = ap.parse_args(argv)
    global SRC
    SRC = Path(a.src)
    work, out = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    out.mkdir(parents=True, exist_ok=True)
    sys.path.insert(0, str(ROOT / "src"))
    t_all = time.perf_counter()
    _child(CHILD_SURGERY, ROOT / "examples" / "demo" / "case.json", "pyramids_hull", 0)  # numba caches warm
    if a.run_budget or a.run_plain:
        case = Path(a.case) if a.case else ROOT / "examples" / "demo" / "case.json"
        if a.run_base_src:
            _child(CHILD_SURGERY, ROOT / "examples" / "demo" / "case.json", "pyramids_hull", 0, src=a.run_base_src)
        table = (run_plain if a.run_plain else run_budget)(case, a.repeats, a.run_base_src,
                                                          modes=tuple(a.budget_modes.split(",")))
        print(table)
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(out / ("speed_run_plain.md" if a.run_plain else "speed_run_budget.md"), table + "\n")
        return 0
    if a.malloc:
        want = (a.bodies or "demo,v8.0mm_x16").split(",")
        if any(w != "demo" for w in want):
            cases = [ROOT / "examples" / "demo" / "case.json"] + make_cases(work, a.max_faces)
        else:
            cases = [ROOT / "examples" / "demo" / "case.json"]
        table = compare_malloc([c for c in cases if c.parent.name in want], a.repeats, report=a.malloc_report)
        print(table)
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(out / "speed_malloc.md", table + "\n")
        return 0
    if a.run_base_src:
        _child(CHILD_SURGERY, ROOT / "examples" / "demo" / "case.json", "pyramids_hull", 0, src=a.run_base_src)
        big = work / "v8.0mm_x4" / "case.json"
        if not big.is_file():
            make_cases(work, 3e5)
        cases = [ROOT / "examples" / "demo" / "case.json", big]
        table = compare_run(cases, a.repeats, a.run_base_src)
        print(table)
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(out / "speed_run_compare.md", table + "\n")
        return 0
    if a.base_src and a.cases:  # given captures: no generated body is made
        _child(CHILD_SURGERY, ROOT / "examples" / "demo" / "case.json", "pyramids_hull", 0, src=a.base_src)
        table = compare([Path(p) for p in a.cases.split(",")], a.repeats, a.base_src, big=a.big,
                        big_repeats=a.big_repeats)
        print(table)
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(out / "speed_compare_cases.md", table + "\n")
        return 0
    cases = [ROOT / "examples" / "demo" / "case.json"] + make_cases(work, a.max_faces)
    if a.blas:
        want = (a.bodies or "demo,v8.0mm_x4,v8.0mm_x16").split(",")
        table = compare_blas([c for c in cases if c.parent.name in want], a.repeats, run_case=cases[0])
        print(table)
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(out / "speed_blas.md", table + "\n")
        return 0
    if a.base_src:
        _child(CHILD_SURGERY, ROOT / "examples" / "demo" / "case.json", "pyramids_hull", 0, src=a.base_src)
        if a.bodies:
            want = a.bodies.split(",")
            bodies = [c for c in cases if c.parent.name in want]
        else:
            bodies = [c for c in cases if c.parent.name not in ("v8.0mm", "v16.0mm", "v8.0mm_x4")]
        table = compare(bodies, a.repeats, a.base_src, big=a.big, big_repeats=a.big_repeats)
        print(table)
        from facelift.io.atomic import atomic_write_text

        atomic_write_text(out / "speed_compare.md", table + "\n")
        return 0
    results = []
    from facelift.io.meshes import read_mesh

    seen = set()
    for c in cases:
        name = "demo" if c.parent.name == "demo" else c.parent.name
        nf = read_mesh(c.parent / "body.ply").n_faces
        if nf in seen:  # the 8 mm capture is the demo's body
            print(f"{name}: {nf} triangles, the same body as one above: skipped", flush=True)
            continue
        seen.add(nf)
        reps = a.big_repeats if nf > a.big else a.repeats
        r = {"case": str(c), "surgery": surgery(c, reps), "run": run_with_report(c, reps)}
        print(f"{name}: {r['surgery']['faces']} triangles: surgery {r['surgery']['stages_s']['total']:.2f} s "
              f"(CPU {r['surgery']['cpu_s']:.2f}), run {r['run']['wall_s']:.2f} s, "
              f"peak {r['surgery']['peak_mb']:.0f} MB, viewer {r['run']['viewer_mb']:.1f} MB", flush=True)
        results.append((name, r))
        (work / "speed.partial.json").write_text(json.dumps([{"name": n, **x} for n, x in results], indent=1))
    alts = {}
    if not a.no_alternatives:
        dc = cases[0]
        alts["full_checks"] = surgery(dc, a.repeats, full=True)
        alts["nricp"] = surgery(dc, a.repeats, deform="nricp")
        big = [r for n, r in results if r["surgery"]["faces"] > a.big]
        if big:
            alts["full_checks_big"] = surgery(Path(big[-1]["case"]), a.big_repeats, full=True)
    table = tables(results, alts, repeats=a.repeats, big_repeats=a.big_repeats, big=a.big,
                   seconds=time.perf_counter() - t_all)
    print(table)
    from facelift.io.atomic import atomic_write_json, atomic_write_text

    atomic_write_text(out / "speed.md", "# Speed (benchmarks/bench_speed.py)\n\n" + table + "\n")
    atomic_write_json(out / "speed.json", {"results": [{"name": n, **r} for n, r in results],
                                           "alternatives": alts})
    return 0


def tables(results, alts, *, repeats, big_repeats, big=8e5, seconds) -> str:
    """The markdown of ``speed.md`` from the measurements."""
    demo = results[0][1]
    stages = [s for s in demo["surgery"]["stages_s"] if s != "total"]
    lines = [f"Median of {repeats} runs per body ({big_repeats} above {big:,.0f} triangles), seconds, each a fresh "
             "process on this 2-core machine (shared: CPU seconds are the fairer number). "
             f"Bench time {seconds:.0f} s.", "", "### Surgery per stage", ""]
    lines += _table(results, stages)
    lines += ["", "### `facelift run` with report and viewer (fresh process, imports included)", "",
              "| body | triangles | run wall s | run CPU s | peak MB | viewer.html MB |", "|---|---:|---:|---:|---:|---:|"]
    for name, r in results:
        lines.append(f"| {name} | {r['surgery']['faces']} | {r['run']['wall_s']:.2f} | {r['run']['cpu_s']:.2f} | "
                     f"{r['run']['peak_mb']:.0f} | {r['run']['viewer_mb']:.1f} |")
    by_size = sorted(results, key=lambda nr: nr[1]["surgery"]["faces"])
    base = by_size[0][1]["surgery"]
    near70 = min((r for n, r in results), key=lambda r: abs(r["surgery"]["faces"] - 7e4))["surgery"]
    lines += ["", f"### Growth (relative to the {base['faces']}-triangle body, measured in this run)", ""]
    lines += ["| body | triangles | x triangles | surgery x | CPU x | " + " | ".join(stages) + " |",
              "|---|---:|---:|---:|---:|" + "---:|" * len(stages)]
    for name, r in by_size:
        s = r["surgery"]
        lines.append(f"| {name} | {s['faces']} | {s['faces'] / base['faces']:.1f} | "
                     f"{s['stages_s']['total'] / base['stages_s']['total']:.1f} | {s['cpu_s'] / base['cpu_s']:.1f} | "
                     + " | ".join(f"{s['stages_s'].get(k, 0) / max(base['stages_s'].get(k, 0), 1e-9):.1f}" for k in stages)
                     + " |")
    big = sorted((r for n, r in results if 8e5 < r["surgery"]["faces"] < 1.6e6),
                 key=lambda r: abs(r["surgery"]["faces"] - 1e6))  # the body nearest 1M triangles
    lines += ["", "### Targets (issue 12)", ""]
    d = near70
    lines.append(f"- surgery at {d['faces']} triangles: {d['stages_s']['total']:.2f} s wall, {d['cpu_s']:.2f} s CPU "
                 "(target <= 0.4 s)")
    if big:
        b = big[0]["surgery"]
        lines.append(f"- surgery at {b['faces']} triangles: {b['stages_s']['total']:.2f} s wall, {b['cpu_s']:.2f} s CPU "
                     f"(target <= 1.5 s); ratio to {d['faces']}: {b['stages_s']['total'] / d['stages_s']['total']:.1f} "
                     f"wall, {b['cpu_s'] / d['cpu_s']:.1f} CPU (target <= 3); peak {b['peak_mb']:.0f} MB (target < 1500)")
    rd = min((r for n, r in results), key=lambda r: abs(r["surgery"]["faces"] - 7e4))["run"]
    lines.append(f"- `facelift run` with report at {d['faces']} triangles: {rd['wall_s']:.2f} s wall, "
                 f"{rd['cpu_s']:.2f} s CPU (target <= 2 s)")
    lines.append(f"- viewer.html: at most {max(r['run']['viewer_mb'] for n, r in results):.1f} MB (target < 30 MB)")
    if alts:
        s0 = demo["surgery"]
        lines += ["", "### Alternatives on the demo body (same run; ratio = alternative / default)", "",
                  "| what | surgery wall s | CPU s | ratio wall | ratio CPU | checks s | valid |", "|---|---:|---:|---:|---:|---:|---|"]
        sub_only = sum(s0["stages_s"][k] for k in ("triangulate", "place", "refine"))
        rows = [("default (pyramids_hull, incremental checks)", s0)]
        rows += [(lbl, alts[k]) for k, lbl in (("full_checks", "--full-checks"), ("nricp", "trimesh nricp_amberg deformer"))
                 if k in alts]
        for lbl, s in rows:
            lines.append(f"| {lbl} | {s['stages_s']['total']:.2f} | {s['cpu_s']:.2f} | "
                         f"{s['stages_s']['total'] / s0['stages_s']['total']:.2f} | {s['cpu_s'] / s0['cpu_s']:.2f} | "
                         f"{s['stages_s']['checks']:.3f} | {s['valid']} |")
        lines.append(f"| subdivide-only (triangulate + place + refine of the default run) | {sub_only:.2f} | | "
                     f"{sub_only / s0['stages_s']['total']:.2f} | | | |")
        if "full_checks_big" in alts:
            fb = alts["full_checks_big"]
            ib = next((r["surgery"] for n, r in results if r["surgery"]["faces"] == fb["faces"]), None)
            if ib:
                lines.append(f"\nChecks stage at {fb['faces']} triangles (wall): full {fb['stages_s']['checks']:.2f} s, "
                             f"incremental {ib['stages_s']['checks']:.2f} s (this includes waiting for the input's "
                             f"facts, computed in a thread: {ib['stages_s'].get('input_facts_background', 0):.2f} s); "
                             f"surgery CPU: full {fb['cpu_s']:.2f} s, incremental {ib['cpu_s']:.2f} s.")
    return "\n".join(lines)


def retable(path, *, repeats=3, big_repeats=1, big=8e5) -> str:
    """The tables again from a ``speed.json`` (after changing how they are written)."""
    doc = json.loads(Path(path).read_text())
    results = [(r.pop("name"), r) for r in doc["results"]]
    return tables(results, doc["alternatives"], repeats=repeats, big_repeats=big_repeats, big=big, seconds=float("nan"))


if __name__ == "__main__":
    sys.exit(main())
