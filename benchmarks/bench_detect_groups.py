"""Which CPs cause the ``run --auto`` face error (issue 13): one CP group at a time.

    .venv/bin/python benchmarks/bench_detect_groups.py [--seeds 0,1,2,3,4] [--variants ...]

On the cached captures of ``bench_detect.py`` (``benchmarks/work/detect``),
``run --auto``'s detections (``auto_case``, all photographs: ``max_yaw_deg``
infinite, the setting before the turned photographs were left out) are run
through the surgery and ``facelift eval`` with one group changed at a time:

* ``true-G``: the group's detections replaced by the case's clicks (the true
  projections plus 1 px noise) in every photograph where it was clicked;
* ``drop-G``: the group's detections removed, so the pipeline places its CPs
  from one view and the hull or predicts them (``place_cps``);
* ``cdrop-G``: the clicked case without the group's clicks.

Groups: neck (neck_l/r, throat, chin_under), ear (ear lobes, tragi), jaw (jaw,
jaw angles), forehead (forehead, its sides, temples), inner (every other CP),
outer (the first four together).  Writes ``benchmarks/results/detect_groups.md``
and ``.json``.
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
VARIANTS = ("clicked,auto,true-inner,true-forehead,true-jaw,true-ear,true-neck,drop-ear,drop-jaw,drop-neck,"
            "drop-outer,cdrop-neck")


def points_for(variant: str, clicks: dict, auto: dict, groups: dict) -> dict:
    """camera -> {CP -> [u, v]} of one variant (see the module docstring)."""
    kind, _, g = variant.partition("-")
    if kind == "clicked":
        return clicks
    if kind == "auto":
        return auto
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


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--variants", default=VARIANTS)
    p.add_argument("--work", type=Path, default=ROOT / "benchmarks/work/detect")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results")
    a = p.parse_args(argv)
    import bench_detect as b

    from facelift.detection.detect import auto_case
    from facelift.io.atomic import atomic_write_json, atomic_write_text
    from facelift.io.case import load_case

    variants = a.variants.split(",")
    res: dict = {}
    for seed in [int(s) for s in a.seeds.split(",")]:
        d = b.capture(a.work, seed)
        case = load_case(d / "case.json")
        auto, _ = auto_case(dataclasses.replace(case, points_2d={}), max_yaw_deg=float("inf"))
        as_lists = (lambda P: {v: {cp: list(map(float, uv)) for cp, uv in q.items()} for v, q in P.items()})
        clicks, det = as_lists(case.points_2d), as_lists(auto.points_2d)
        allg = [c for g in GROUPS.values() for c in g]
        groups = dict(GROUPS, inner=[c for c in case.template.cp_names if c not in allg], outer=allg)
        for var in variants:
            pts = points_for(var, clicks, det, groups)
            c2 = dataclasses.replace(case, points_2d={v: {cp: np.asarray(uv) for cp, uv in q.items()}
                                                      for v, q in pts.items()})
            try:
                r = b.run_case(c2, a.work / "out" / f"groups_{seed:03d}_{var}", d / "ground_truth")
            except Exception as e:  # a failed surgery is a result, recorded
                r = {"error": f"{type(e).__name__}: {e}"[:160]}
            res.setdefault(str(seed), {})[var] = r
            print(seed, var, r, file=sys.stderr, flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(a.out / "detect_groups.json", {"variants": variants, "groups": GROUPS, "face_error": res})
    atomic_write_text(a.out / "detect_groups.md", report(res, variants))
    print(report(res, variants))
    return 0


def report(res: dict, variants) -> str:
    L = ["# Which CPs cause the --auto face error (benchmarks/bench_detect_groups.py)", "",
         "Face error (mm, mean, `facelift eval`) of `run --auto`'s detections (all photographs) with one CP group "
         "replaced by the clicks (`true-G`) or removed (`drop-G`: placed from one view and the hull, or predicted), "
         "and of the clicked case without a group (`cdrop-G`); `*`: the run's verdict is invalid.", "",
         "| seed | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    for s, r in res.items():
        L.append(f"| {s} | " + " | ".join(
            (f"{r[v]['mean_mm']:.2f}" + ("" if r[v].get("valid") else "*")) if "mean_mm" in r.get(v, {}) else "failed"
            for v in variants) + " |")
    full = [s for s, r in res.items() if all("mean_mm" in r.get(v, {}) for v in variants)]
    if full:
        L.append(f"| mean ({len(full)}) | " + " | ".join(
            f"{np.mean([res[s][v]['mean_mm'] for s in full]):.2f}" for v in variants) + " |")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
