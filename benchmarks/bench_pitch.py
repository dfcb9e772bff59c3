"""Predicted CPs' error against their sd (issue: sigma under a pitched / turned head, benchmarks/results/pitch.md).

For each capture with ground truth (``ground_truth/cps.json``: ``points`` or a flat name -> xyz map), place the CPs
as the pipeline does (:func:`facelift.surgery.pipeline.triangulate_case`) and print, per CP not triangulated,
its 3D error, its reported sd (mm) and ``z``: ``|e| / (sqrt(3) sd)`` for a predicted CP (its sd is per axis),
``|e| / sd`` for one placed on its click's ray (its sd is along the ray, the error mostly too); then per source
the RMS of ``z`` (1: calibrated) and the share with ``z > 2``.  A few seconds per capture (no deformation).

    PYTHONPATH=src python benchmarks/bench_pitch.py CASE_DIR [CASE_DIR ...] [--json OUT]
"""
from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def truth_points(case_dir: Path) -> dict:
    d = json.loads((case_dir / "ground_truth" / "cps.json").read_text())
    return d["points"] if "points" in d else d


def measure(case_dir: Path) -> list[dict]:
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    case = load_case(case_dir / "case.json")
    truth = truth_points(case_dir)
    tri = triangulate_case(case)
    scale = float(case.scale)  # the truth is in the case's units, the placement in metres
    rows = []
    for i, n in enumerate(tri.names):
        if tri.source[i] == "triangulated" or n not in truth:
            continue
        e = 1e3 * float(np.linalg.norm(tri.X[i] - scale * np.asarray(truth[n], float)))
        sd = float(tri.sigma_mm[i])
        rows.append({"case": case_dir.name, "cp": n, "source": tri.source[i], "err_mm": e, "sd_mm": sd,
                     "z": e / ((np.sqrt(3.0) if tri.source[i] == "predicted" else 1.0) * sd) if sd > 0 else float("nan")})
    return rows, tri.warnings


def summary(rows: list[dict]) -> dict:
    out = {}
    for src in sorted({r["source"] for r in rows}):
        z = np.array([r["z"] for r in rows if r["source"] == src])
        e = np.array([r["err_mm"] for r in rows if r["source"] == src])
        z = z[np.isfinite(z)]
        out[src] = {"n": int(len(e)), "rms_z": float(np.sqrt(np.mean(z ** 2))) if len(z) else float("nan"),
                    "share_z_gt2": float(np.mean(z > 2)) if len(z) else float("nan"),
                    "median_err_mm": float(np.median(e)), "max_err_mm": float(np.max(e))}
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+", type=Path)
    ap.add_argument("--json", type=Path)
    ap.add_argument("--quiet", action="store_true", help="the summary only")
    a = ap.parse_args(argv)
    rows = []
    for c in a.cases:
        t0 = time.process_time()
        r, warns = measure(c)
        rows += r
        if not a.quiet:
            for x in r:
                print(f"{x['case']:6s} {x['cp']:14s} {x['source']:14s} err {x['err_mm']:6.1f} mm  sd {x['sd_mm']:5.1f}"
                      f"  z {x['z']:5.2f}")
            for w in warns:
                if "sd" in w and "predicted" in w:
                    print("   warning:", w)
        print(f"# {c.name}: {time.process_time() - t0:.1f} s CPU", file=sys.stderr)
    s = summary(rows)
    for src, v in s.items():
        print(f"{src:14s} n {v['n']:3d}  RMS z {v['rms_z']:5.2f}  z>2 {100 * v['share_z_gt2']:4.0f} %  "
              f"median err {v['median_err_mm']:5.1f} mm  max {v['max_err_mm']:5.1f} mm")
    if a.json:
        a.json.write_text(json.dumps({"rows": rows, "summary": s}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
