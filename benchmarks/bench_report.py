"""Speed of the run report: each figure, the viewer, report.html, and `facelift run` end to end.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_report.py [--case examples/demo/case.json] [--repeats 3]

The surgery runs once; then, ``--repeats`` times, every report step is timed
alone on its result (after one warm-up pass, so the numbers are steady
state: the OpenGL context and fonts are loaded once per process, and that
first-use cost is printed apart).  The baseline measured in the same run is
the surgery itself (``facelift run --no-report``), and ``facelift run`` with
its default report is timed end to end as a user sees it (a fresh process:
imports, context creation and all).  Medians; seconds.

Uses only the public functions of :mod:`facelift.viz.report` and
:mod:`facelift.viz.viewer` that existed before the report was rewritten, so
the same script measures both versions.
"""

from __future__ import annotations

import argparse
import re
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def _t(fn):
    t0 = time.perf_counter()
    fn()
    return time.perf_counter() - t0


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


def cli_time(case_path: Path, extra: list[str], out: Path) -> tuple[float, float | None]:
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "facelift", "run", str(case_path), "-o", str(out), *extra],
                       capture_output=True, text=True, check=True)
    wall = time.perf_counter() - t0
    m = re.search(r"surgery ([0-9.]+) s", p.stdout + p.stderr)
    return wall, float(m.group(1)) if m else None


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
    times: dict[str, list[float]] = {n: [] for n, _ in todo}
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        tmp = Path(tmp)
        first = _t(lambda: todo[0][1](tmp))  # includes the OpenGL context and font loading
        for _, fn in todo:  # warm-up
            fn(tmp)
        for r in range(args.repeats):
            d = tmp / f"r{r}"
            d.mkdir()
            for n, fn in todo:
                times[n].append(_t(lambda: fn(d)))
        sizes = {p.name: p.stat().st_size for p in (tmp / "r0").iterdir()}
        cli = {"--no-report": [], "default": []}
        for r in range(args.repeats):
            for k, extra in (("--no-report", ["--no-report"]), ("default", [])):
                cli[k].append(cli_time(case_path, extra, tmp / f"cli_{k}_{r}"))

    med = {n: statistics.median(v) for n, v in times.items()}
    print(f"report steps on {case_path} ({res.mesh.n_faces:,} result triangles), median of {args.repeats}, seconds")
    print("| step | seconds |\n|---|---:|")
    for n, v in med.items():
        print(f"| {n} | {v:.3f} |")
    print(f"| sum of the figures | {sum(v for n, v in med.items() if n.startswith('fig') and 'eval' not in n):.3f} |")
    print(f"\nfirst figure in a fresh process (context + fonts): {first:.3f} s")
    print("\nfile sizes: " + ", ".join(f"{k} {v / 1e6:.2f} MB" for k, v in sorted(sizes.items())))
    print("\n`facelift run` end to end (fresh process), median of", args.repeats)
    print("| command | wall s | surgery s (its own line) |\n|---|---:|---:|")
    for k, v in cli.items():
        w = statistics.median(x[0] for x in v)
        s = [x[1] for x in v if x[1] is not None]
        print(f"| run {k} | {w:.2f} | {statistics.median(s) if s else float('nan'):.2f} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
