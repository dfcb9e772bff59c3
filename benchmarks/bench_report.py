"""Speed of the run report: each figure, the viewer, report.html, and `facelift run` end to end.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_report.py [--case examples/demo/case.json] [--repeats 3]

The surgery runs once; then, ``--repeats`` times, every report step is timed
alone on its result (after one warm-up pass, so the numbers are steady
state: the OpenGL context and fonts are loaded once per process, and that
first-use cost is printed apart).  Wall and CPU time both: on a shared
machine the wall time follows the load, the CPU time (every thread of the
process, the software rasteriser's included) much less.  The baseline measured in the same run is
the surgery itself (``facelift run --no-report``), and ``facelift run`` with
its default report is timed end to end as a user sees it (a fresh process:
imports, context creation and all).  Medians; seconds.

Uses only the public functions of :mod:`facelift.viz.report` and
:mod:`facelift.viz.viewer` that existed before the report was rewritten, so
the same script measures both versions.
"""

from __future__ import annotations

import argparse
import os
import re
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _t(fn) -> tuple[float, float]:
    """(wall, CPU) seconds of ``fn()``; CPU counts every thread of this process (llvmpipe's too)."""
    t0, c0 = time.perf_counter(), time.process_time()
    fn()
    return time.perf_counter() - t0, time.process_time() - c0


def steps(case, res, gt_maps):
    """[(name, thunk(outdir))] for every step of build_report, plus the heat map of `facelift eval`."""
    from facelift.viz import report as R
    from facelift.viz.viewer import write_viewer

    up = res.report["place"]["up"]
    body = case.body
    out = []
    for view in R.VIEWS:
        out.append((f"fig before/after {view}", lambda d, v=view: R.before_after_figure(
            d / f"fig_before_after_{v}.png", before=body, after=res.mesh, face_kind=res.face_kind, up=up, view=v)))
    for ph in R._photos_of(res):
        out.append((f"fig photo {ph['name']}", lambda d, p=ph: R.photo_figure(
            d / f"fig_photo_{p['name']}.png", name=p["name"], image_path=p["image_path"], camera=p["camera"],
            clicked=p["clicked"], reprojected=p["reprojected"])))
    if gt_maps is not None:
        gt, maps = gt_maps
        out.append(("fig error heat map (eval)", lambda d: R.error_heatmap_figure(
            d / "fig_error_heatmap.png", gt=gt, maps=maps, up=up)))
    landmarks = {n: res.mesh.V[int(i)] for n, i in res.landmarks.items()}
    out.append(("viewer.html", lambda d: write_viewer(d / "viewer.html", after=res.mesh, before=body,
                                                      face_kind=res.face_kind, landmarks=landmarks, up=up)))
    out.append(("report.html", lambda d: R.write_report(d, report=res.report, figures={
        p.stem[4:]: p for p in sorted(d.glob("fig_*.png"))})))
    out.append(("build_report (all of the above but eval)", lambda d: R.build_report(d, res)))
    return out


def cli_time(case_path: Path, extra: list[str], out: Path) -> tuple[float, float, float | None]:
    """(wall, CPU of the child process, the surgery time it prints) of one `facelift run`."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "facelift", "run", str(case_path), "-o", str(out), *extra],
                       capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    cpu = (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)
    m = re.search(r"surgery ([0-9.]+) s", p.stdout + p.stderr)
    return wall, cpu, float(m.group(1)) if m else None


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default=str(ROOT / "examples/demo/case.json"))
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args(argv)

    from facelift.io.case import load_case
    from facelift.io.meshes import read_mesh
    from facelift.surgery.pipeline import run

    case_path = Path(args.case)
    case = load_case(case_path)
    res = run(case)
    gt_maps = None
    gtdir = case_path.parent / "ground_truth"
    if (gtdir / "mesh.ply").is_file():
        from facelift.evaluation.evaluate import face_errors

        gt = read_mesh(gtdir / "mesh.ply", drop_unreferenced=False)
        gt = gt.with_(V=gt.V * case.scale)
        gt_maps = (gt, face_errors(case.template, gt, res.mesh, case.body, cameras=list(case.cameras.values()))["_maps"])
    todo = steps(case, res, gt_maps)
    times: dict[str, list[tuple[float, float]]] = {n: [] for n, _ in todo}
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        tmp = Path(tmp)
        first = _t(lambda: todo[0][1](tmp))  # includes the OpenGL context and font loading
        for _, fn in todo:  # warm-up
            fn(tmp)
        for r in range(args.repeats):
            d = tmp / f"r{r}"
            d.mkdir()
            for n, fn in todo:
                times[n].append(_t(lambda fn=fn, d=d: fn(d)))
        sizes = {p.name: p.stat().st_size for p in (tmp / "r0").iterdir()}
        cli = {"--no-report": [], "default": []}
        for r in range(args.repeats):
            for k, extra in (("--no-report", ["--no-report"]), ("default", [])):
                cli[k].append(cli_time(case_path, extra, tmp / f"cli_{k}_{r}"))

    med = {n: (statistics.median(w for w, _ in v), statistics.median(c for _, c in v)) for n, v in times.items()}
    load = os.getloadavg()[0]
    print(f"report steps on {case_path} ({res.mesh.n_faces:,} result triangles), median of {args.repeats}, seconds; "
          f"load average {load:.1f} on {os.cpu_count()} CPUs")
    print("| step | wall s | CPU s |\n|---|---:|---:|")
    for n, (w, c) in med.items():
        print(f"| {n} | {w:.3f} | {c:.3f} |")
    fig = [v for n, v in med.items() if n.startswith("fig") and "eval" not in n]
    print(f"| sum of the figures (each alone) | {sum(w for w, _ in fig):.3f} | {sum(c for _, c in fig):.3f} |")
    print(f"\nfirst figure in a fresh process (context + fonts): {first[0]:.3f} s wall, {first[1]:.3f} s CPU")
    print("\nfile sizes: " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(sizes.items())))
    print(f"\n`facelift run` end to end (fresh process), median of {args.repeats}")
    print("| command | wall s | CPU s | surgery s (its own line) |\n|---|---:|---:|---:|")
    for k, v in cli.items():
        s_ = [x[2] for x in v if x[2] is not None]
        print(f"| run {k} | {statistics.median(x[0] for x in v):.2f} | {statistics.median(x[1] for x in v):.2f} | "
              f"{statistics.median(s_) if s_ else float('nan'):.2f} |")
    print(f"\nload average at the end: {os.getloadavg()[0]:.1f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
