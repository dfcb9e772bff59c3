"""Which CPs cause the ``run --auto`` face error (issue 13): an oracle ablation, one CP group at a time.

    .venv/bin/python benchmarks/bench_detect_groups.py [--seeds 0,1,2,3,4] [--variants ...] [--name detect_groups]

Measurement only: ground truth is read here, never at run time.  On the
cached captures of ``bench_detect.py`` (``benchmarks/work/detect``),
``run --auto``'s detections (``auto_case`` with its defaults: photographs
turned more than 45 degrees left out, unsure CPs from one view + the hull)
are run through the surgery and ``facelift eval`` with one group changed at
a time:

* ``true-G``: the group's detections replaced by the case's clicks (the true
  projections plus 1 px noise) in every photograph where it was clicked
  (the group's CPs are then triangulated like the clicked case's);
* ``drop-G``: the group's detections removed, so the pipeline places its CPs
  from one view and the hull or predicts them (``place_cps``);
* ``cdrop-G``: the clicked case without the group's clicks;
* ``auto:key=value:...``: ``auto_case`` with other options (e.g.
  ``auto:max_yaw_deg=inf``);
* ``noise:S``: the clicks with Gaussian noise of S px more per coordinate
  (seeded): how much the face error moves with CP noise alone.

Groups: neck (neck_l/r, throat, chin_under), ear (ear lobes, tragi), jaw (jaw,
jaw angles), forehead (forehead, its sides, temples), inner (every other CP),
outer (the first four together).  Besides the face error, each CP's 3D error
(mm, against the true CPs) as the pipeline places it (``triangulate_case``)
for ``clicked`` and ``auto``.  Writes ``benchmarks/results/NAME.md`` and
``.json``.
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

GROUPS = {
    "neck": ["neck_l", "neck_r", "throat", "chin_under"],
    "ear": ["ear_lobe_l", "ear_lobe_r", "tragus_l", "tragus_r"],
    "jaw": ["jaw_l", "jaw_r", "jaw_angle_l", "jaw_angle_r"],
    "forehead": ["forehead", "forehead_l", "forehead_r", "temple_l", "temple_r"],
}
VARIANTS = "clicked,auto,true-inner,true-forehead,true-jaw,true-ear,true-neck,true-outer"


def points_for(variant: str, clicks: dict, auto: dict, groups: dict) -> dict:
    """camera -> {CP -> [u, v]} of one variant (see the module docstring)."""
    kind, _, g = variant.partition("-")
    if kind == "clicked":
        return clicks
    if kind == "auto" or kind.startswith("auto:"):
        return auto
    if kind.startswith("noise:"):
        rng = np.random.default_rng(int(1000 * float(kind.split(":")[1])))
        return {v: {cp: [float(x) for x in np.add(uv, rng.normal(scale=float(kind.split(":")[1]), size=2))]
                    for cp, uv in sorted(p.items())} for v, p in sorted(clicks.items())}
    if g not in groups:
        raise ValueError(f"variant '{variant}': unknown group '{g}'")
    base = clicks if kind == "cdrop" else auto
    pts = {v: {cp: uv for cp, uv in p.items() if cp not in groups[g]} for v, p in base.items()}
    if kind == "true":
        for v, p in clicks.items():
            for cp in groups[g]:
                if cp in p:
                    pts.setdefault(v, {})[cp] = p[cp]
    elif kind not in ("drop", "cdrop"):
        raise ValueError(f"variant '{variant}': unknown kind '{kind}'")
    return pts


def auto_options(variant: str) -> dict:
    """``auto:key=value:...`` -> :func:`auto_case` keywords (floats)."""
    out = {}
    for part in variant.split(":")[1:]:
        k, _, v = part.partition("=")
        out[k] = float(v)
    return out


def cp_errors(case, X_true: dict) -> dict:
    """CP -> [3D error mm, source] as the pipeline places it."""
    from facelift.surgery.pipeline import triangulate_case

    tri = triangulate_case(case)
    return {n: [float(np.linalg.norm(tri.X[i] - X_true[n]) * 1e3), tri.source[i]] for i, n in enumerate(tri.names)}


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--variants", default=VARIANTS)
    p.add_argument("--name", default="detect_groups")
    p.add_argument("--work", type=Path, default=ROOT / "benchmarks/work/detect")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results")
    a = p.parse_args(argv)
    import bench_detect as b

    from facelift.detection.detect import auto_case
    from facelift.io.atomic import atomic_write_json, atomic_write_text
    from facelift.io.case import load_case

    variants = a.variants.split(",")
    res: dict = {}
    cp3d: dict = {}
    for seed in [int(s) for s in a.seeds.split(",")]:
        d = b.capture(a.work, seed)
        case = load_case(d / "case.json")
        gt = json.loads((d / "ground_truth/cps.json").read_text())
        X_true = {n: np.asarray(v, float) * case.scale for n, v in gt["points"].items()}
        bare = dataclasses.replace(case, points_2d={})
        as_lists = (lambda P: {v: {cp: list(map(float, uv)) for cp, uv in q.items()} for v, q in P.items()})
        dets = {}
        clicks = as_lists(case.points_2d)
        allg = [c for g in GROUPS.values() for c in g]
        groups = dict(GROUPS, inner=[c for c in case.template.cp_names if c not in allg], outer=allg)
        for var in variants:
            key = var.split("-")[0] if not var.startswith("auto:") else var
            if key not in ("clicked", "cdrop") and not key.startswith("noise:") and key not in dets:
                auto, _ = auto_case(bare, **auto_options(key if key.startswith("auto:") else "auto"))
                dets[key] = as_lists(auto.points_2d)
            det = dets.get(key if key.startswith("auto:") else "auto", {})
            pts = points_for(var, clicks, det, groups)
            c2 = dataclasses.replace(case, points_2d={v: {cp: np.asarray(uv) for cp, uv in q.items()}
                                                      for v, q in pts.items()})
            if var in ("clicked", "auto") or var.startswith("auto:"):
                cp3d.setdefault(var, {})[str(seed)] = cp_errors(c2, X_true)
            try:
                r = b.run_case(c2, a.work / "out" / f"groups_{seed:03d}_{var.replace(':', '_')}", d / "ground_truth")
            except Exception as e:  # a failed surgery is a result, recorded
                r = {"error": f"{type(e).__name__}: {e}"[:160]}
            res.setdefault(str(seed), {})[var] = r
            print(seed, var, r, file=sys.stderr, flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    doc = {"variants": variants, "groups": GROUPS, "face_error": res, "cp3d_mm": cp3d}
    atomic_write_json(a.out / f"{a.name}.json", doc)
    atomic_write_text(a.out / f"{a.name}.md", report(doc))
    print(report(doc))
    return 0


def _group_of(cp: str) -> str:
    return next((g for g, cps in GROUPS.items() if cp in cps), "inner")


def report(doc: dict) -> str:
    res, variants, cp3d = doc["face_error"], doc["variants"], doc.get("cp3d_mm", {})
    L = ["# Which CPs cause the --auto face error (benchmarks/bench_detect_groups.py)", "",
         "Oracle ablation, measurement only. Face error (mm, mean, `facelift eval`) of `run --auto`'s detections "
         "(`auto_case` defaults) with one CP group replaced by the clicks in every photograph (`true-G`) or removed "
         "(`drop-G`: placed from one view and the hull, or predicted), and of the clicked case without a group "
         "(`cdrop-G`); `*`: the run's verdict is invalid. `share`: the part of the gap auto - clicked that the "
         "group's clicks close, (auto - true-G) / (auto - clicked), from the means.", "",
         "| seed | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    for s, r in res.items():
        L.append(f"| {s} | " + " | ".join(
            (f"{r[v]['mean_mm']:.2f}" + ("" if r[v].get("valid") else "*")) if "mean_mm" in r.get(v, {}) else "failed"
            for v in variants) + " |")
    full = [s for s, r in res.items() if all("mean_mm" in r.get(v, {}) for v in variants)]
    if full:
        mean = {v: float(np.mean([res[s][v]["mean_mm"] for s in full])) for v in variants}
        L.append(f"| mean ({len(full)}) | " + " | ".join(f"{mean[v]:.2f}" for v in variants) + " |")
        if "clicked" in mean and "auto" in mean and mean["auto"] > mean["clicked"]:
            gap = mean["auto"] - mean["clicked"]
            L.append("| share of the gap | " + " | ".join(
                f"{(mean['auto'] - mean[v]) / gap:+.0%}" if v.startswith("true-") else "" for v in variants) + " |")
    if "clicked" in cp3d and "auto" in cp3d:
        seeds = sorted(set(cp3d["clicked"]) & set(cp3d["auto"]))
        names = list(cp3d["clicked"][seeds[0]])
        rows = []
        for n in names:
            ec = [cp3d["clicked"][s][n][0] for s in seeds]
            ea = [cp3d["auto"][s][n][0] for s in seeds]
            src = "".join({"triangulated": "t", "one_view_hull": "1", "predicted": "p"}.get(cp3d["auto"][s][n][1], "?")
                          for s in seeds)
            rows.append((np.mean(ea), n, np.mean(ec), src, np.max(ea)))
        L += ["", f"3D error of each CP (mm, mean over seeds {', '.join(seeds)}) as the pipeline places it "
              "(`triangulate_case`) against the true CP; `auto` source per seed: t triangulated, 1 one view + hull, "
              "p predicted; sorted by the --auto error:", "",
              "| CP | group | clicked | auto | auto worst | auto source |", "|---|---|---|---|---|---|"]
        for ea, n, ec, src, mx in sorted(rows, reverse=True):
            L.append(f"| {n} | {_group_of(n)} | {ec:.1f} | {ea:.1f} | {mx:.1f} | {src} |")
        L += ["", "Per group (mean 3D error, mm): " + ", ".join(
            f"{g} clicked {np.mean([r[2] for r in rows if _group_of(r[1]) == g]):.1f} / auto "
            f"{np.mean([r[0] for r in rows if _group_of(r[1]) == g]):.1f}" for g in list(GROUPS) + ["inner"]) + "."]
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
