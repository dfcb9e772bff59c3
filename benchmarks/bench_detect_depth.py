"""Where the one-view CPs of ``run --auto`` lie along their rays (issue 13): a measurement, not a method.

    .venv/bin/python benchmarks/bench_detect_depth.py [--seeds 20,21,22,23,24] [--caps 0,1]

For each CP ``run --auto`` places from one photograph and the hull
(``place_cps``: depth ``max(hull entry + standoff, predicted)``), on the
cached captures of ``bench_detect.py``: its signed depth error along the ray
(mm, + too deep) and how far behind the ray's first hit of the visual hull the
true CP lies (mean and sd over the seeds).  Then, patching
``facelift.surgery.triangulate.depth_on_ray`` in this process only, the face
error when every such depth is capped at ``entry + standoff + k sigma`` for each
``k`` of ``--caps`` (``sigma``: the predictor's sd along the ray).  Ground truth
is read here only.  Writes ``benchmarks/results/detect_depth.md``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="20,21,22,23,24")
    p.add_argument("--caps", default="0,1")
    p.add_argument("--work", type=Path, default=ROOT / "benchmarks/work/detect")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results")
    a = p.parse_args(argv)
    import bench_detect as b

    import facelift.surgery.triangulate as T
    from facelift.detection.detect import auto_case
    from facelift.io.atomic import atomic_write_text
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    orig = T.depth_on_ray

    def capped(k):
        def f(lam_pred, sigma, entry, standoff=0.0):
            lam, sd = orig(lam_pred, sigma, entry, standoff)
            bound = np.asarray(entry, float) + np.asarray(standoff, float)
            return np.where(np.isfinite(bound), np.fmin(lam, bound + k * np.asarray(sigma, float)), lam), sd
        return f

    caps = [float(x) for x in a.caps.split(",")]
    depth, faces = {}, []
    for s in [int(x) for x in a.seeds.split(",")]:
        d = b.capture(a.work, s)
        case = load_case(d / "case.json")
        gt = json.loads((d / "ground_truth/cps.json").read_text())
        Xt = {n: np.asarray(v, float) * case.scale for n, v in gt["points"].items()}
        auto, _ = auto_case(dataclasses.replace(case, points_2d={}))
        tri = triangulate_case(auto)
        views = tuple(sorted(auto.points_2d))
        for i, n in enumerate(tri.names):
            if tri.source[i] != "one_view_hull":
                continue
            O, D, _ = T._click_rays(auto.cameras, auto.points_2d, [n], views)
            entry, _ = T.hull_intervals(T.ray_mesh_hits(O, D, case.body.V, case.body.F))
            lam_t = D[0] @ (Xt[n] - O[0])
            depth.setdefault(n, []).append((1e3 * (D[0] @ (tri.X[i] - O[0]) - lam_t), 1e3 * (lam_t - entry[0])))
        row = {"seed": s}
        for k in [None] + caps:
            T.depth_on_ray = orig if k is None else capped(k)
            row["now" if k is None else f"cap {k:g}"] = b.run_case(auto, a.work / "out" / f"depth_{s:03d}_{k}",
                                                                   d / "ground_truth")["mean_mm"]
        T.depth_on_ray = orig
        faces.append(row)
        print(row, file=sys.stderr, flush=True)
    keys = ["now"] + [f"cap {k:g}" for k in caps]
    L = ["# Depth of the one-view CPs of --auto (benchmarks/bench_detect_depth.py)", "",
         f"Seeds {a.seeds}. Per CP placed from one photograph and the hull: n (seed-CP pairs), mean |depth error| "
         "along the ray and its signed mean (+: too deep), and how far behind the ray's first hit of the visual hull "
         "the true CP lies (mean, sd), mm:", "",
         "| CP | n | abs depth error | signed | true CP behind the hull entry | sd |", "|---|---|---|---|---|---|"]
    for n, v in sorted(depth.items(), key=lambda kv: -np.mean(np.abs(np.array(kv[1])[:, 0]))):
        v = np.array(v)
        L.append(f"| {n} | {len(v)} | {np.mean(np.abs(v[:, 0])):.1f} | {np.mean(v[:, 0]):+.1f} | "
                 f"{np.mean(v[:, 1]):.1f} | {np.std(v[:, 1]):.1f} |")
    L += ["", "Face error (mm) of `run --auto` with the one-view depths as `place_cps` makes them (`now`) and capped at "
          "the hull bound + k sigma (`cap k`; a patch in this process, not a product option):", "",
          "| seed | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    L += [f"| {r['seed']} | " + " | ".join(f"{r[k]:.3f}" for k in keys) + " |" for r in faces]
    L.append("| mean | " + " | ".join(f"{np.mean([r[k] for r in faces]):.3f}" for k in keys) + " |")
    atomic_write_text(a.out / "detect_depth.md", "\n".join(L) + "\n")
    print("\n".join(L))
    return 0


if __name__ == "__main__":
    sys.exit(main())
