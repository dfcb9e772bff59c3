"""chin_under clicked in no photograph: the template's prediction against the hull's profile (benchmarks/results/pitch.md).

For each capture with ground truth, the clicks of ``chin_under`` are removed from every photograph (as frontal
views hide it) and the CPs placed twice by :func:`facelift.surgery.pipeline.triangulate_case`: with
``CP_CHIN_PROFILE`` off (the template fitted to the anchors, then into the hull) and on
(:func:`facelift.surgery.triangulate.chin_under_from_profile`).  Prints each one's 3-D error, the sd told (per
axis) and ``z = |e| / (sqrt(3) sd)``; then the medians and the RMS of ``z``.  Seconds per capture.

    PYTHONPATH=src python benchmarks/bench_pitch_chin.py CASE_DIR [CASE_DIR ...]
"""
from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np


def main(argv=None) -> int:
    from facelift.io.case import load_case
    from facelift.surgery import pipeline

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("cases", nargs="+", type=Path)
    a = ap.parse_args(argv)
    res = {False: [], True: []}
    print("| capture | template: error / sd (mm) | profile: error / sd (mm) |")
    print("|---|---:|---:|")
    for c in a.cases:
        case = load_case(c / "case.json")
        d = json.loads((c / "ground_truth" / "cps.json").read_text())
        truth = case.scale * np.asarray((d["points"] if "points" in d else d)["chin_under"], float)
        p2 = {v: {n: uv for n, uv in pts.items() if n != "chin_under"} for v, pts in case.points_2d.items()}
        case = dataclasses.replace(case, points_2d=p2)
        cells = []
        for on in (False, True):
            old = pipeline.CP_CHIN_PROFILE
            pipeline.CP_CHIN_PROFILE = on
            try:
                tri = pipeline.triangulate_case(case)
            finally:
                pipeline.CP_CHIN_PROFILE = old
            i = list(tri.names).index("chin_under")
            e = 1e3 * float(np.linalg.norm(tri.X[i] - truth))
            sd = float(tri.sigma_mm[i])
            res[on].append((e, sd))
            cells.append(f"{e:.1f} / {sd:.1f}")
        print(f"| {c.name} | {cells[0]} | {cells[1]} |")
    for on, name in ((False, "template"), (True, "profile")):
        e = np.array([r[0] for r in res[on]])
        z = e / (np.sqrt(3) * np.array([r[1] for r in res[on]]))
        print(f"{name}: median error {np.median(e):.1f} mm, max {e.max():.1f}, RMS z {np.sqrt(np.mean(z ** 2)):.2f}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
