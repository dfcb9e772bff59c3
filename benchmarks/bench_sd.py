"""Per-CP sigma calibration: the placed CPs' 3D error against the sigma the report tells (benchmarks/results/sd.md).

For each case file with ground truth (``ground_truth/cps.json`` next to it: ``points`` or a flat name -> xyz map,
in the case's units), place the CPs as the pipeline does (:func:`facelift.surgery.pipeline.triangulate_case`),
with the case's clicks (``clicked``) and, with ``--auto``, as ``run --auto`` does on the case with its clicks
removed (:func:`facelift.detection.detect.auto_case`; a case whose name ends in ``noclicks`` is taken as is).
Prints per source the RMS of ``z = |e| / sigma`` with sigma read as the 3D radius (the RMS 3D error it claims,
the convention of ``Triangulation.sigma_mm``; 1: calibrated), the same with sigma read per axis
(``|e| / (sqrt(3) sigma)``, the convention before), the share with ``z > 2``, and the median error.
No deformation: a few seconds per case (a minute with ``--auto``: the landmark model).

    PYTHONPATH=src python benchmarks/bench_sd.py CASE.json [CASE.json ...] [--auto] [--json OUT] [--rows]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
import warnings
from pathlib import Path

import numpy as np


def truth_points(case_file: Path) -> dict:
    d = json.loads((case_file.parent / "ground_truth" / "cps.json").read_text())
    return d["points"] if "points" in d else d


def measure(case_file: Path, *, auto: bool) -> tuple[list[dict], list[str]]:
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    case = load_case(case_file, require_clicks=not auto)
    if auto:
        from facelift.detection.detect import auto_case
        bare = case if case_file.stem.endswith("noclicks") else dataclasses.replace(case, points_2d={})
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            case, _ = auto_case(bare)
    truth = truth_points(case_file)
    tri = triangulate_case(case)
    scale = float(case.scale)
    label = f"{case_file.parent.name}{'_auto' if auto else ''}"
    rows = []
    for i, n in enumerate(tri.names):
        if n not in truth:
            continue
        e = 1e3 * float(np.linalg.norm(tri.X[i] - scale * np.asarray(truth[n], float)))
        sd = float(tri.sigma_mm[i])
        rows.append({"case": label, "cp": n, "source": tri.source[i], "err_mm": e, "sd_mm": sd,
                     "z": e / sd if sd > 0 else float("nan")})
    return rows, list(tri.warnings)


def summary(rows: list[dict]) -> dict:
    out = {}
    for src in sorted({r["source"] for r in rows}):
        z = np.array([r["z"] for r in rows if r["source"] == src])
        e = np.array([r["err_mm"] for r in rows if r["source"] == src])
        z = z[np.isfinite(z)]
        rms = float(np.sqrt(np.mean(z ** 2))) if len(z) else float("nan")
        out[src] = {"n": int(len(e)), "rms_z_radius": rms, "rms_z_per_axis": rms / np.sqrt(3.0),
                    "share_z_gt2": float(np.mean(z > 2)) if len(z) else float("nan"),
                    "median_err_mm": float(np.median(e)), "max_err_mm": float(np.max(e))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+", type=Path, help="case files (ground_truth/ next to each)")
    ap.add_argument("--auto", action="store_true", help="place as run --auto does, on the case without its clicks")
    ap.add_argument("--json", type=Path)
    ap.add_argument("--rows", action="store_true", help="every CP, not only the summary")
    ap.add_argument("--warnings", action="store_true", help="print the placement's warnings")
    a = ap.parse_args(argv)
    rows = []
    for c in a.cases:
        t0, w0 = time.process_time(), time.perf_counter()
        r, warns = measure(c, auto=a.auto)
        rows += r
        if a.rows:
            for x in sorted(r, key=lambda x: -x["z"] if np.isfinite(x["z"]) else 0):
                print(f"{x['case']:10s} {x['cp']:14s} {x['source']:14s} err {x['err_mm']:6.1f} mm  "
                      f"sigma {x['sd_mm']:5.1f}  z {x['z']:5.2f}")
        if a.warnings:
            for w in warns:
                print(f"   {c.parent.name} warning: {w}")
        print(f"# {c.parent.name}: {time.process_time() - t0:.1f} s CPU, {time.perf_counter() - w0:.1f} s wall",
              file=sys.stderr)
    s = summary(rows)
    print("source          n   RMS z (radius)  RMS z (per axis)  z>2   median err  max err")
    for src, v in s.items():
        print(f"{src:14s} {v['n']:3d}   {v['rms_z_radius']:6.2f}          {v['rms_z_per_axis']:6.2f}        "
              f"{100 * v['share_z_gt2']:4.0f} %  {v['median_err_mm']:5.1f} mm   {v['max_err_mm']:5.1f} mm")
    if a.json:
        from facelift.io.atomic import atomic_write_json
        atomic_write_json(a.json, {"rows": rows, "summary": s})
    return 0


if __name__ == "__main__":
    sys.exit(main())
