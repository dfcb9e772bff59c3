"""The mask that covers the moving face (issue 11): old vs new external loop, and ``refine_holes``.

    .venv/bin/python benchmarks/bench_mask.py OLD_CASES NEW_CASES OLD_PACK [--seeds 1-10] [--out FILE.json]

``OLD_CASES/seedNNN`` and ``NEW_CASES/seedNNN`` are ``facelift synth`` cases of the same seeds
made with the previous template pack (``OLD_PACK``, a copy of the pack folder) and with the
built-in one: same subject, hull, cameras; only the CP set differs.  Every result is measured
on the **same** true face region, the built-in template's mask carried onto the true mesh
(a superset of the old one), and also on the old region, so the two loops are compared on
equal terms.  Variants: ``old`` / ``new`` (default fill) and ``new_refine`` (``refine_holes``),
each with the default deformation (``pyramids_hull``) and the paper's (``pyramids``).
Per result: face mean / p95 (mm), validity, time, the region breakdown
(:func:`facelift.evaluation.bench.error_by_kind`) and the fill triangles' worst shape.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np


def fill_quality(res) -> dict:
    from facelift.geometry.quality import triangle_quality
    from facelift.surgery.kinds import FaceKind

    fk = np.asarray(res.face_kind)
    F = res.mesh.F[fk == FaceKind.FILL]
    if len(F) == 0:
        return {"fill_faces": 0}
    q = triangle_quality(res.mesh.V, F)
    return {"fill_faces": int(len(F)), "fill_min_angle_deg": round(float(np.degrees(q["min_angle"].min())), 3),
            "fill_max_angle_deg": round(float(np.degrees(q["max_angle"].max())), 2),
            "fill_q_min": round(float(q["q"].min()), 4), "fill_q_median": round(float(np.median(q["q"])), 4)}


def _med(x):
    x = [v for v in x if v is not None]
    return float(np.median(x)) if x else None


def _f(x, nd=2):
    return "—" if x is None else f"{x:.{nd}f}"


def tables(rows) -> str:
    """Markdown: per deformation and variant, face error on both regions, where it is, the fill, validity, time."""
    kinds = ("mask", "fill", "bridge", "body")
    out = ["| deform | variant | valid | mean, new region (mm) | worst | p95, new region | mean, old region | p95, old region | "
           + " | ".join(f"{k} share / mean" for k in kinds) + " | fill mean, worst subject | fill p95 | "
           "worst fill triangle: min angle (deg), per-subject median / worst | fill q median | time (s) | fill time (s) |",
           "|---|---|---:|---:|---:|---:|---:|---:|" + "---:|" * len(kinds) + "---:|---:|---:|---:|---:|---:|"]
    for d in dict.fromkeys(r["deform"] for r in rows):
        for v in ("old", "new", "new_refine"):
            R = [r for r in rows if r["deform"] == d and r["variant"] == v]
            ok = [r for r in R if "error" not in r]
            if not R:
                continue
            bk = {k: ([r["by_kind"].get(k, {}).get("share", 0.0) for r in ok],
                      [r["by_kind"].get(k, {}).get("mean_mm") for r in ok]) for k in kinds}
            fm = [r["by_kind"].get("fill", {}).get("mean_mm") for r in ok]
            fm = [x for x in fm if x is not None]
            cells = [f"{_med(bk[k][0]) * 100:.1f} % / {_f(_med(bk[k][1]))}" for k in kinds]
            out.append(
                f"| `{d}` | {v} | {sum(r.get('valid', False) for r in R)}/{len(R)} | "
                f"{_f(_med([r['region_new']['mean_mm'] for r in ok]))} | {_f(max(r['region_new']['mean_mm'] for r in ok))} | "
                f"{_f(_med([r['region_new']['p95_mm'] for r in ok]))} | {_f(_med([r['region_old']['mean_mm'] for r in ok]))} | "
                f"{_f(_med([r['region_old']['p95_mm'] for r in ok]))} | " + " | ".join(cells) + " | "
                f"{_f(max(fm) if fm else None)} | {_f(_med([r['by_kind'].get('fill', {}).get('p95_mm') for r in ok]))} | "
                f"{_f(_med([r.get('fill_min_angle_deg') for r in ok]))} / {_f(min(r.get('fill_min_angle_deg', 180) for r in ok))} | "
                f"{_f(_med([r.get('fill_q_median') for r in ok]))} | {_f(_med([r['time_s'] for r in ok]))} | "
                f"{_f(_med([r['fill_time_s'] for r in ok]), 3)} |")
    out += ["", "Per subject, face error mean / p95 on the new region (mm); `!` = invalid, `x` = failed:", "",
            "| seed | " + " | ".join(f"`{d}` {v}" for d in dict.fromkeys(r["deform"] for r in rows)
                                   for v in ("old", "new", "new_refine")) + " |",
            "|---|" + "---:|" * (3 * len(set(r["deform"] for r in rows)))]
    for seed in sorted(set(r["seed"] for r in rows)):
        cells = []
        for d in dict.fromkeys(r["deform"] for r in rows):
            for v in ("old", "new", "new_refine"):
                r = next((r for r in rows if r["seed"] == seed and r["deform"] == d and r["variant"] == v), None)
                if r is None or "error" in r:
                    cells.append("x")
                else:
                    cells.append(f"{r['region_new']['mean_mm']:.2f} / {r['region_new']['p95_mm']:.1f}"
                                 + ("" if r["valid"] else " !"))
        out.append(f"| {seed} | " + " | ".join(cells) + " |")
    return "\n".join(out) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("old_cases", type=Path)
    ap.add_argument("new_cases", type=Path)
    ap.add_argument("old_pack", type=Path)
    ap.add_argument("--seeds", default="1-10")
    ap.add_argument("--deforms", default="pyramids_hull,pyramids")
    ap.add_argument("--out", type=Path, default=None, help="JSON of every row")
    ap.add_argument("--tables-from", type=Path, default=None, help="only print the tables of a JSON written before")
    args = ap.parse_args(argv)
    if args.tables_from:
        print(tables(json.loads(args.tables_from.read_text())))
        return 0
    from facelift.evaluation.bench import error_by_kind, load_ground_truth
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run
    from facelift.surgery.template import load_template

    a, b = (int(x) for x in args.seeds.split("-"))
    new_t, old_t = load_template("makehuman"), load_template(args.old_pack)
    rows = []
    for seed in range(a, b + 1):
        cases = {"old": load_case(args.old_cases / f"seed{seed:03d}"), "new": load_case(args.new_cases / f"seed{seed:03d}")}
        gt = load_ground_truth(args.new_cases / f"seed{seed:03d}", cases["new"])
        cams = list(cases["new"].cameras.values())
        for deform in args.deforms.split(","):
            for variant, cname, refine in (("old", "old", False), ("new", "new", False), ("new_refine", "new", True)):
                case = cases[cname]
                row = {"seed": seed, "deform": deform, "variant": variant}
                t0 = time.perf_counter()
                try:
                    res = run(case, deform=deform, refine_holes=refine)
                except Exception as e:  # noqa: BLE001 -- recorded, the run goes on
                    row.update(error=f"{type(e).__name__}: {str(e).splitlines()[0]}")
                    rows.append(row)
                    print(json.dumps(row), flush=True)
                    continue
                row["time_s"] = round(time.perf_counter() - t0, 3)
                row["fill_time_s"] = round(res.report.get("timings_s", {}).get("fill", float("nan")), 4)
                row["valid"] = bool(res.ok)
                c = res.report.get("checks", {})
                row["checks"] = {k: c.get(k) for k in ("closed", "edge_manifold", "vertex_manifold", "oriented",
                                                       "self_intersections_new", "euler_characteristic",
                                                       "expected_euler_characteristic", "degenerate_faces_area")}
                for rname, tpl in (("region_new", new_t), ("region_old", old_t)):
                    ev = face_errors(tpl, gt, res.mesh, case.body, cameras=cams)
                    row[rname] = {"mean_mm": round(ev["result"]["mean_mm"], 4), "p95_mm": round(ev["result"]["p95_mm"], 4),
                                  "input_mean_mm": round(ev["input"]["mean_mm"], 4)}
                row["by_kind"] = error_by_kind(case, gt, res, template=new_t)
                row.update(fill_quality(res))
                rows.append(row)
                print(json.dumps(row), flush=True)
    if args.out:
        args.out.write_text(json.dumps(rows, indent=1))
    print(tables(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
