"""Speed of `facelift run` after the surgery: import, load, write, each figure, the viewer, the report.

    PYTHONPATH=src .venv/bin/python benchmarks/bench_report.py [--case examples/demo/case.json]
        [--repeats 3] [--baseline main] [--out benchmarks/results/report_speed.md]

Two versions of the code are measured in the same run, their repeats
interleaved (so both see the same load on a shared machine): this worktree's
``src`` and the ``--baseline`` git ref's (``git archive REF src`` into a
temporary folder; ``--baseline none`` measures this code only).  For each
version and repeat:

* one fresh process (``--child``) times, in order: ``import facelift.cli``
  and ``facelift.api`` (what the CLI imports for ``run``), loading the case
  (``check_case``: case, body, template, triangulation), the surgery
  (``run``), writing the result without the report (``save_result(...,
  report=False)``: meshes, rig, landmarks, report.json), each figure alone
  (``before_after_figure`` x 3 views, ``photo_figure`` per photograph: each
  call uploads its meshes itself), all the figures together (``figures``:
  the meshes uploaded once), the eval heat map (when the case has a
  ``ground_truth/``), ``viewer.html`` and ``report.html``; the first figure
  call also pays for the OpenGL context and the fonts (reported apart);
* ``facelift run CASE -o OUT`` end to end in a fresh process, as a user sees it.

One untimed ``facelift run`` per version comes first (the baseline's fresh
copy of the sources compiles its numba kernels on first use, ~20 s or more).

Wall and CPU seconds (CPU counts every thread of the process, the software
rasteriser's included; on a loaded machine the wall time follows the load,
the CPU time much less).  Medians over the repeats.  Uses only public
functions that exist in both versions.
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


class _Clock:
    """Laps of wall and CPU time (CPU of every thread of this process)."""

    def __init__(self):
        self.t, self.c = time.perf_counter(), time.process_time()
        self.laps: dict[str, tuple[float, float]] = {}

    def lap(self, name: str) -> None:
        t, c = time.perf_counter(), time.process_time()
        self.laps[name] = (t - self.t, c - self.c)
        self.t, self.c = t, c


def child(case_path: str, out: str) -> dict:
    """One measurement in this (fresh) process; returns {part: (wall, cpu)} and file sizes."""
    clk = _Clock()
    import facelift.api  # noqa: F401  (what `facelift run` imports)
    import facelift.cli  # noqa: F401

    clk.lap("import facelift.cli + api")
    from facelift.api import check_case, run, save_result

    case, _ = check_case(case_path)
    clk.lap("load (case, body, template, CPs)")
    res = run(case)
    clk.lap("surgery")
    outdir = Path(out)
    save_result(res, outdir / "run", report=False)
    clk.lap("write (meshes, rig, landmarks, report.json)")

    from facelift.viz import report as R
    from facelift.viz.viewer import write_viewer

    d = outdir / "parts"
    d.mkdir(parents=True)
    up = res.report["place"]["up"]
    first = True
    for view in R.VIEWS:
        R.before_after_figure(d / f"fig_before_after_{view}.png", before=case.body, after=res.mesh,
                              face_kind=res.face_kind, up=up, view=view)
        clk.lap(f"fig before/after {view} (alone){' + GL context, fonts' if first else ''}")
        first = False
    photos = R._photos_of(res)
    for ph in photos:
        R.photo_figure(d / f"fig_photo_{ph['name']}.png", name=ph["name"], image_path=ph["image_path"],
                       camera=ph["camera"], clicked=ph["clicked"], reprojected=ph["reprojected"])
        clk.lap(f"fig photo {ph['name']} (alone)")
    figs = R.figures(d / "all", before=case.body, after=res.mesh, face_kind=res.face_kind, up=up, photos=photos)
    clk.lap("figures: all of them (meshes uploaded once)")
    gtdir = Path(case_path).parent / "ground_truth"
    if (gtdir / "mesh.ply").is_file():
        from facelift.evaluation.evaluate import face_errors
        from facelift.io.meshes import read_mesh

        gt = read_mesh(gtdir / "mesh.ply", drop_unreferenced=False)
        gt = gt.with_(V=gt.V * case.scale)
        maps = face_errors(case.template, gt, res.mesh, case.body, cameras=list(case.cameras.values()))["_maps"]
        clk.lap("(eval: face errors, not timed)")
        R.error_heatmap_figure(d / "fig_error_heatmap.png", gt=gt, maps=maps, up=up)
        clk.lap("fig error heat map (facelift eval)")
    landmarks = {n: res.mesh.V[int(i)] for n, i in res.landmarks.items()}
    write_viewer(d / "all" / "viewer.html", after=res.mesh, before=case.body, face_kind=res.face_kind,
                 landmarks=landmarks, up=up)
    clk.lap("viewer.html")
    R.write_report(d / "all", report=res.report, figures=figs)
    clk.lap("report.html")
    sizes = {p.name: p.stat().st_size for p in (d / "all").iterdir() if p.is_file()}
    return {"laps": clk.laps, "sizes": sizes, "faces": int(res.mesh.n_faces)}


def _baseline_src(ref: str, tmp: Path) -> Path:
    """``git archive REF src`` extracted under ``tmp``; returns its ``src``."""
    dest = tmp / "baseline"
    dest.mkdir()
    arch = subprocess.run(["git", "-C", str(ROOT), "archive", ref, "src"], capture_output=True, check=True).stdout
    subprocess.run(["tar", "-x", "-C", str(dest)], input=arch, check=True)
    return dest / "src"


def _env(src: Path) -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = str(src)
    return env


def _measure_child(src: Path, case: str, out: Path) -> dict:
    p = subprocess.run([sys.executable, __file__, "--child", "--case", case, "--child-out", str(out)],
                       env=_env(src), capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"child ({src}) failed:\n{p.stderr[-3000:]}")
    return json.loads(p.stdout.strip().splitlines()[-1])


def _measure_cli(src: Path, case: str, out: Path) -> tuple[float, float]:
    """(wall, CPU of the child) of one `facelift run CASE -o OUT`, fresh process."""
    r0 = resource.getrusage(resource.RUSAGE_CHILDREN)
    t0 = time.perf_counter()
    subprocess.run([sys.executable, "-m", "facelift", "run", case, "-o", str(out), "-q"], env=_env(src),
                   capture_output=True, check=True)
    wall = time.perf_counter() - t0
    r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime)


def _med(xs):
    return statistics.median(xs) if xs else float("nan")


def table(results: dict, versions: list[str]) -> list[str]:
    """Markdown rows: part, then (wall, CPU) per version, then the wall ratio this / baseline."""
    parts = list(dict.fromkeys(k for v in versions for r in results[v]["child"] for k in r["laps"]))
    head = "| part | " + " | ".join(f"{v} wall s | {v} CPU s" for v in versions)
    head += " | wall this/baseline |" if len(versions) == 2 else " |"
    rows = [head, "|---|" + "---:|" * (2 * len(versions) + (len(versions) == 2))]

    def med(v, part, i):
        return _med([r["laps"][part][i] for r in results[v]["child"] if part in r["laps"]])

    sums = {v: [0.0, 0.0] for v in versions}
    for part in parts:
        cells = []
        for v in versions:
            w, c = med(v, part, 0), med(v, part, 1)
            cells += [f"{w:.3f}", f"{c:.3f}"]
            if "alone" not in part and "not timed" not in part and "eval" not in part and w == w:
                sums[v][0] += w
                sums[v][1] += c
        ratio = ""
        if len(versions) == 2:
            a, b = med(versions[0], part, 0), med(versions[1], part, 0)
            ratio = f" {a / b:.2f} |" if b and b == b and a == a else " – |"
        rows.append(f"| {part} | " + " | ".join(cells) + (" |" + ratio if ratio else " |"))
    cells = []
    for v in versions:
        cells += [f"**{sums[v][0]:.3f}**", f"**{sums[v][1]:.3f}**"]
    ratio = f" {sums[versions[0]][0] / sums[versions[1]][0]:.2f} |" if len(versions) == 2 else ""
    rows.append("| sum: import, load, surgery, write, figures (all), viewer, report | " + " | ".join(cells)
                + (" |" + ratio if ratio else " |"))
    cells = []
    for v in versions:
        cli = results[v]["cli"]
        cells += [f"**{_med([x[0] for x in cli]):.3f}**", f"**{_med([x[1] for x in cli]):.3f}**"]
    ratio = ""
    if len(versions) == 2:
        a, b = (_med([x[0] for x in results[v]["cli"]]) for v in versions)
        ratio = f" {a / b:.2f} |"
    rows.append("| `facelift run` end to end (fresh process) | " + " | ".join(cells) + (" |" + ratio if ratio else " |"))
    return rows


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--case", default=str(ROOT / "examples/demo/case.json"))
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--baseline", default="main", help="git ref measured as the baseline ('none': no baseline)")
    ap.add_argument("--out", default=None, help="also write the tables as Markdown here")
    ap.add_argument("--child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--child-out", default=None, help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    if args.child:
        print(json.dumps(child(args.case, args.child_out)))
        return 0

    case = str(Path(args.case).resolve())
    with tempfile.TemporaryDirectory(prefix="bench-report-") as tmp:
        tmp = Path(tmp)
        srcs = {"this": ROOT / "src"}
        ref_commit = ""
        if args.baseline != "none":
            srcs[args.baseline] = _baseline_src(args.baseline, tmp)
            ref_commit = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", args.baseline],
                                        capture_output=True, text=True).stdout.strip()
        results = {v: {"child": [], "cli": []} for v in srcs}
        for v, src in srcs.items():  # warm-up, not timed: a fresh copy of the sources compiles its numba kernels
            _measure_cli(src, case, tmp / f"{v}-warmup")
        load0 = os.getloadavg()[0]
        for r in range(args.repeats):
            for v, src in srcs.items():  # interleaved: both versions see the same load
                results[v]["child"].append(_measure_child(src, case, tmp / f"{v}-child-{r}"))
                results[v]["cli"].append(_measure_cli(src, case, tmp / f"{v}-cli-{r}"))
        load1 = os.getloadavg()[0]
    versions = list(srcs)
    faces = results["this"]["child"][0]["faces"]
    lines = [f"`{Path(args.case).name}` ({faces:,} result triangles), median of {args.repeats}, seconds; "
             f"versions: this worktree and `{args.baseline}` ({ref_commit}), repeats interleaved; load average {load0:.1f} at the "
             f"start, {load1:.1f} at the end, on {os.cpu_count()} CPUs.", ""]
    lines += table(results, versions)
    lines += ["", "File sizes (MB): " + "; ".join(
        f"{v}: " + ", ".join(f"{k} {s / 1e6:.2f}" for k, s in sorted(results[v]["child"][0]["sizes"].items())
                              if k.endswith((".html", ".png")))
        for v in versions)]
    text = "\n".join(lines)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
