"""A wrong click: is it caught, is the right view named, and where does the CP end up? (trial 14's c84 / c85w)

Each capture's clicks, then one click at a time moved by ``--px`` pixels (horizontally, left and right, and
vertically), through :func:`facelift.surgery.pipeline.triangulate_case` (the CP placement every run makes).
Per perturbation: whether a warning names the CP, whether the view it names (a dropped click's, or the one a
warning blames) is the moved one, and the CP's 3D error against the capture's ground truth (``ground_truth/
cps.json``), against the same CP from the unmoved clicks.  The baseline (``--base-src``, e.g. a ``git archive``
of main) runs in the same invocation, in a child process each, alternating per capture.

    python benchmarks/bench_wrong_clicks.py --src src --base-src /tmp/base/src \\
        --cases /tmp/acc/cases_raw/e203/case.json,examples/demo/case.json --out benchmarks/results/wrong_clicks.md

Medians over the perturbations; no timing is claimed here.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
from pathlib import Path

import numpy as np

CPS = ("nose_tip", "mouth_corner_l", "mouth_corner_r", "eye_outer_l", "eye_inner_r", "chin", "brow_mid_r",
       "nose_wing_l", "lip_upper", "cheekbone_l")


def _named_view(warnings, cp, views):
    """The view a warning about ``cp`` blames (a dropped click's, else the first view it names), or None;
    and whether any warning names the CP at all."""
    hits = [w for w in warnings if w.startswith(f"CP '{cp}'")]
    for w in hits:
        if "dropped" in w:
            return w.split("click in view '")[1].split("'")[0], True
    for w in hits:
        named = [v for v in views if f"'{v}'" in w]
        if len(named) == 1:
            return named[0], True
    return None, bool(hits)


def worker(case_path: str, px: float) -> list[dict]:
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    case = load_case(case_path)
    gt = json.loads((Path(case_path).parent / "ground_truth" / "cps.json").read_text())
    if "points" in gt:  # facelift synth's: {"points": {...}, "units": ...}; other generators' a flat mapping
        units, gt = gt.get("units", "m"), gt["points"]
    else:
        units = case.raw.get("units", "m")
    s = 1e-3 if units == "mm" else 1.0
    gt = {k: np.asarray(v, float) * s for k, v in gt.items() if isinstance(v, list) and len(v) == 3}
    base = triangulate_case(case)
    row0 = {n: i for i, n in enumerate(base.names)}
    rows = []
    views = sorted(case.points_2d)
    for cp in CPS:
        seen = [v for v in views if cp in case.points_2d[v]]
        if len(seen) < 2 or cp not in gt or cp not in row0:
            continue
        e0 = 1e3 * float(np.linalg.norm(base.X[row0[cp]] - gt[cp]))
        for v in seen:
            for d in ((px, 0.0), (-px, 0.0), (0.0, px)):
                pts = {w: dict(p) for w, p in case.points_2d.items()}
                u, vv = pts[v][cp]
                pts[v][cp] = [u + d[0], vv + d[1]]
                c2 = case.with_points_2d(pts) if hasattr(case, "with_points_2d") else _replace(case, pts)
                tri = triangulate_case(c2)
                i = tri.names.index(cp)
                named, warned = _named_view(tri.warnings, cp, views)
                rows.append({"case": Path(case_path).parent.name, "cp": cp, "view": v, "n_views": len(seen),
                             "dir": "h" if d[1] == 0 else "v", "warned": warned, "named": named,
                             "right": named == v, "err_mm": 1e3 * float(np.linalg.norm(tri.X[i] - gt[cp])),
                             "err0_mm": e0})
    return rows


def _replace(case, pts):
    import dataclasses

    return dataclasses.replace(case, points_2d=pts)


def _child(src: str, case: str, px: float) -> list[dict]:
    env = dict(os.environ, PYTHONPATH=str(Path(src).resolve()))
    r = subprocess.run([sys.executable, __file__, "--worker", case, "--px", str(px)], env=env,
                       capture_output=True, text=True, check=True)
    return json.loads(r.stdout.strip().splitlines()[-1])


def _summary(rows: list[dict], n_views) -> str:
    sel = [r for r in rows if (r["n_views"] >= 3) == (n_views == 3)]
    if not sel:
        return "— | — | — | — | —"
    out = []
    for dr in ("h", "v"):
        s = [r for r in sel if r["dir"] == dr]
        if not s:
            out.append("—")
            continue
        out.append(f"{sum(r['warned'] for r in s)}/{len(s)} warned, {sum(r['right'] for r in s)}/{len(s)} right view")
    errs = np.array([r["err_mm"] for r in sel])
    e0 = np.array([r["err0_mm"] for r in sel])
    return (f"{out[0]} | {out[1]} | {np.median(errs):.1f} / {np.percentile(errs, 90):.1f} / {errs.max():.1f} | "
            f"{np.median(e0):.1f} | {sum(r['err_mm'] > 10 for r in sel)}/{len(sel)}")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--worker", help=argparse.SUPPRESS)
    ap.add_argument("--src", default="src")
    ap.add_argument("--base-src")
    ap.add_argument("--cases", help="comma-separated case.json paths (each with ground_truth/cps.json)")
    ap.add_argument("--px", type=float, default=40.0)
    ap.add_argument("--out")
    a = ap.parse_args(argv)
    if a.worker:
        import warnings

        warnings.simplefilter("ignore")
        print(json.dumps(worker(a.worker, a.px)))
        return 0
    codes = [("new", a.src)] + ([("base", a.base_src)] if a.base_src else [])
    rows = {k: [] for k, _ in codes}
    for case in a.cases.split(","):
        for k, src in codes:
            rows[k] += _child(src, case, a.px)
            print(f"{k} {case}: {len(rows[k])} perturbations so far", file=sys.stderr)
    lines = [f"# A wrong click of {a.px:g} px (benchmarks/bench_wrong_clicks.py)", "",
             "Captures: " + ", ".join(Path(c).parent.name for c in a.cases.split(",")) + ".  One click moved at a "
             "time (horizontally both ways, vertically), through the CP placement of every run.  `right view`: the "
             "view a warning blames (a dropped click's, or the one it names) is the moved one.  CP error: the moved "
             "CP's 3D error against the ground truth, median / p90 / max mm; `unmoved`: the median of the same CPs "
             "from the clicks as they are; `> 10 mm`: perturbations leaving the CP more than 10 mm off.", "",
             "| code | views | horizontal | vertical | CP error (mm) | unmoved | > 10 mm |", "|---|---|---|---|---|---|---|"]
    for k, _ in codes:
        for nv, label in ((3, ">= 3"), (2, "2")):
            lines.append(f"| {k} | {label} | {_summary(rows[k], nv)} |")
    text = "\n".join(lines) + "\n"
    print(text)
    if a.out:
        Path(a.out).write_text(text)
        Path(a.out).with_suffix(".json").write_text(json.dumps(rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
