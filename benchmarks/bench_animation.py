"""Expression fidelity of the carried blendshapes against ground truth (issue 15).

    .venv/bin/python benchmarks/bench_animation.py [--subjects 5] [--first-seed 1] [--out benchmarks/results]

On synthetic subjects (``facelift.evaluation.bench`` cases, cached in
``benchmarks/work/cases``) the truth of every expression is known: the
subjects are MakeHuman meshes, and the faceunit targets live on that mesh, so
the true expression is ``GT + R (0.1 d)`` (``R``: the subject's placement in the
studio).  For each subject the pipeline runs once (default options) and the 52
targets are carried onto the result by each method of
:func:`facelift.animation.blendshapes.carry_deltas`, against a baseline
measured in the same run: the template's deltas moved by the least-squares
similarity of the CPs alone (``similarity``: rotated and scaled, no local map).

Two numbers per target (mm; medians over subjects):

* **delta error**: mean ``|D_result(v) - D_true(v)|`` over the result's face
  vertices that the target moves on the truth (correspondence through
  ``template_vertex`` and the template's ``source_vertex``), and the same
  relative to the mean true displacement;
* **face error added**: mean distance from the *expressed* true face to the
  *expressed* result, minus the same at neutral (how much the expression adds
  to the reconstruction's own error).

Writes ``animation.md`` and ``animation.json`` under ``--out``.

``--intersections`` measures instead what issue 15 asks of the seam: the face pairs that cross at weight 1
of each single target and of each common combination (:data:`facelift.animation.blendshapes.COMBOS`), found by
the project's own check (:func:`facelift.animation.measure.new_self_intersections`), before the band's
contact ties (``contact=0, rounds=0``: the falloff band as it was) and after (the default), on the demo, 3
synthetic subjects and 3 studio-like raw-hull captures (``bench_accuracy_raw.CAPTURES`` e201, e202, e204).
Pairs "beyond the mask" have a body, bridge or fill face (the band's); the others are mask on mask, the
MakeHuman targets' own (lips and lids pressed through each other on the template as well).  Writes
``animation_intersections.md`` / ``.json``; ``animation.md`` then includes its table.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
METHODS = ("pyramids", "jacobian", "deformer", "similarity")
CONTACTS = ("lid gap L at eyeBlinkLeft=1", "lid gap R at eyeBlinkRight=1", "lip gap at jawOpen=mouthClose=1",
            "lip gap at jawOpen=mouthClose=0.5")
KEY_TARGETS = ("jawOpen", "mouthSmileLeft", "eyeBlinkLeft", "browInnerUp", "mouthPucker", "cheekPuff", "mouthClose",
               "eyeLookUpLeft")


def _truth(case_dir, case):
    from facelift.evaluation.bench import load_ground_truth

    gt = load_ground_truth(case_dir, case)
    studio = json.loads((Path(case_dir) / "ground_truth" / "studio.json").read_text())
    R = np.asarray(studio["makehuman_to_studio"]["R"], float)
    return gt, R


def _contacts(res, method) -> dict:
    """Lid and lip gaps (mm) where the targets close them, with the rig of ``method``."""
    from facelift.animation.measure import lid_gap_mm, lip_gap_mm
    from facelift.animation.rig import build_rig

    rig = build_rig(res, method=method)
    V, F, lm = res.mesh.V, res.mesh.F, res.landmarks
    lips = [lm["lip_upper"], lm["lip_lower"]]
    vals = (lid_gap_mm(rig, V, F, {"eyeBlinkLeft": 1.0}, "eye_left"),
            lid_gap_mm(rig, V, F, {"eyeBlinkRight": 1.0}, "eye_right"),
            lip_gap_mm(rig, V, F, {"jawOpen": 1.0, "mouthClose": 1.0}, lips),
            lip_gap_mm(rig, V, F, {"jawOpen": 0.5, "mouthClose": 0.5}, lips))
    return dict(zip(CONTACTS, vals))


def _subject(case_dir, names, n_samples):
    from facelift.animation.blendshapes import blendshapes
    from facelift.animation.faceunits import faceunit
    from facelift.evaluation.evaluate import sample_surface, surface_distance, true_face_region
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case = load_case(Path(case_dir) / "case.json")
    t0 = time.perf_counter()
    res = run(case)
    t_run = time.perf_counter() - t0
    gt, R = _truth(case_dir, case)
    T, tv = case.template, res.template_vertex
    region = true_face_region(T, gt.V, gt.F)
    Fr = gt.F[region]
    rows = np.flatnonzero(tv >= 0)
    src = T.source_vertex[tv[rows]]
    V = res.mesh.V
    # one set of sample points on the true face (barycentric, so they follow the expression)
    rng = np.random.default_rng(0)
    from facelift.geometry.mesh import face_areas

    a = face_areas(gt.V, Fr)
    fs = rng.choice(len(Fr), size=n_samples, p=a / a.sum())
    r1, r2 = rng.random(n_samples), rng.random(n_samples)
    w = np.stack([1 - np.sqrt(r1), np.sqrt(r1) * (1 - r2), np.sqrt(r1) * r2], 1)
    def samples(Vg):
        return np.einsum("nk,nkj->nj", w, Vg[Fr[fs]])
    neutral_face = surface_distance(samples(gt.V), V, res.mesh.F).mean()
    truths = {}
    for n in names:
        idx, d = faceunit(n)
        Dt = np.zeros_like(gt.V)
        ok = idx < len(gt.V)
        Dt[idx[ok]] = 0.1 * d[ok] @ R.T
        truths[n] = Dt
    out = {"case": Path(case_dir).name, "run_s": t_run, "neutral_face_mm": 1000 * neutral_face, "methods": {},
           "helpers": _helper_errors(res, R, names)}
    for m in METHODS:
        t0 = time.perf_counter()
        bs = blendshapes(res, names=names, method=m)
        t_m = time.perf_counter() - t0
        per = {}
        for n in names:
            Dt = truths[n][src]
            moved = np.linalg.norm(Dt, axis=1) > 1e-6
            if not moved.any():
                per[n] = {"delta_mm": float("nan"), "delta_rel": float("nan"), "true_mm": 0.0,
                          "face_added_mm": float("nan")}
                continue
            Dr = bs.dense(n)
            err = np.linalg.norm(Dr[rows][moved] - Dt[moved], axis=1)
            true_mag = np.linalg.norm(Dt[moved], axis=1)
            face = surface_distance(samples(gt.V + truths[n]), V + Dr, res.mesh.F).mean()
            per[n] = {"delta_mm": 1000 * float(err.mean()), "delta_rel": float(err.mean() / true_mag.mean()),
                      "true_mm": 1000 * float(true_mag.mean()), "face_added_mm": 1000 * float(face - neutral_face)}
        out["methods"][m] = {"time_s": t_m, "targets": per, "contacts": _contacts(res, m)}
    return out


def _helper_errors(res, R, names) -> dict:
    """Helper morphs (teeth, tongue, eyes) against the truth: mean |predicted - true| delta (mm) per morph.

    The truth of a helper's delta is ``R (0.1 d)`` (MakeHuman targets add the same offsets on every subject);
    eyeballs are rotated about their own centre, so the comparison there includes the eye's placement.
    """
    from facelift.animation.faceunits import helper_deltas, helper_mesh
    from facelift.animation.helpers import place_helpers

    out = {}
    for method in ("pyramids", "similarity"):
        for hname, h in place_helpers(res.deformation, names=names, method=method).items():
            _, _, source = helper_mesh(hname)
            for n, d in h.morphs.items():
                true = helper_deltas(n, source) @ R.T
                e = out.setdefault(f"{hname}:{n}", {"true_mm": 1000 * float(np.linalg.norm(true, axis=1).mean())})
                e[f"{method}_mm"] = 1000 * float(np.linalg.norm(d - true, axis=1).mean())
    return out


def _median(xs):
    xs = [x for x in xs if x is not None and x == x]  # NaN (None read back from json): a target that moves no face vertex (tongueOut)
    return float(statistics.median(xs)) if xs else float("nan")


def _tables(results, names) -> str:
    lines = ["# Expression fidelity (issue 15)", "",
             f"{len(results)} synthetic subjects ({', '.join(r['case'] for r in results)}), 8 mm voxels, 4 photographs, "
             "1 px click noise; the pipeline's default options.  `benchmarks/bench_animation.py` (module docstring "
             "says how the truth is known).  Medians over subjects.", "",
             "## All 52 targets", "",
             "| method | median delta error (mm) | median relative delta error | median face error added (mm) | "
             "worst target (relative) | time (s) |", "|---|---:|---:|---:|---|---:|"]
    for m in METHODS:
        per_t = {n: (_median([r["methods"][m]["targets"][n]["delta_mm"] for r in results]),
                     _median([r["methods"][m]["targets"][n]["delta_rel"] for r in results]),
                     _median([r["methods"][m]["targets"][n]["face_added_mm"] for r in results])) for n in names}
        worst = max(names, key=lambda n: per_t[n][1])
        lines.append(f"| `{m}` | {_median([v[0] for v in per_t.values()]):.2f} | "
                     f"{_median([v[1] for v in per_t.values()]):.2f} | {_median([v[2] for v in per_t.values()]):.2f} | "
                     f"{worst} ({per_t[worst][1]:.2f}) | {_median([r['methods'][m]['time_s'] for r in results]):.2f} |")
    lines += ["", "`similarity` is the baseline: the template's deltas scaled and rotated by the CPs' similarity, "
              "without the local map.", "", "## Contacts: lids and lips closed (gap in mm, median and max over subjects)",
              "", "| method | " + " | ".join(CONTACTS) + " |", "|---|" + "---:|" * len(CONTACTS)]
    for m in METHODS:
        if "contacts" not in results[0]["methods"][m]:
            continue
        cells = []
        for c in CONTACTS:
            xs = [r["methods"][m]["contacts"][c] for r in results]
            cells.append(f"{_median(xs):.1f} / {max(xs):.1f}")
        lines.append(f"| `{m}` | " + " | ".join(cells) + " |")
    lines += ["", "## Key targets (delta error mm / relative / face error added mm)", "",
              "| target | true mean (mm) | " + " | ".join(f"`{m}`" for m in METHODS) + " |",
              "|---|---:|" + "---:|" * len(METHODS)]
    for n in (k for k in KEY_TARGETS if k in names):
        cells = []
        for m in METHODS:
            t = [r["methods"][m]["targets"][n] for r in results]
            cells.append(f"{_median([x['delta_mm'] for x in t]):.2f} / {_median([x['delta_rel'] for x in t]):.2f} / "
                         f"{_median([x['face_added_mm'] for x in t]):+.2f}")
        true = _median([r["methods"]["pyramids"]["targets"][n]["true_mm"] for r in results])
        lines.append(f"| {n} | {true:.2f} | " + " | ".join(cells) + " |")
    keys = sorted(results[0].get("helpers", {}))
    if keys:
        lines += ["", "## Eyes, teeth, tongue (their morphs against the truth; eyes are rotated either way)", "",
                  "| helper: target | true mean (mm) | delta error, `pyramids` (default) (mm) | `similarity` (mm) |",
                  "|---|---:|---:|---:|"]
        for k in keys:
            if not k.split(":")[1] in KEY_TARGETS + ("tongueOut", "jawForward"):
                continue
            lines.append(f"| {k} | {_median([r['helpers'][k]['true_mm'] for r in results]):.2f} | "
                         f"{_median([r['helpers'][k]['pyramids_mm'] for r in results]):.2f} | "
                         f"{_median([r['helpers'][k]['similarity_mm'] for r in results]):.2f} |")
    lines += ["", f"Neutral face error (the reconstruction's own, mean mm): median "
              f"{_median([r['neutral_face_mm'] for r in results]):.2f}; surgery median "
              f"{_median([r['run_s'] for r in results]):.1f} s.", ""]
    return "\n".join(lines)


#: the subjects of ``--intersections``: name -> how to get the case (``demo``, a seed, or a raw capture)
INTERSECTION_SUBJECTS = ("demo", "seed1", "seed2", "seed3", "e201", "e202", "e204", "e208", "e210")


def _intersection_case(name, work):
    from facelift.evaluation.bench import CaseSpec, ensure_case

    if name == "demo":
        return ROOT / "examples" / "demo"
    if name.startswith("seed"):
        return Path(ensure_case(work, CaseSpec(seed=int(name[4:]))))
    sys.path.insert(0, str(ROOT / "benchmarks"))
    import bench_accuracy_raw

    return bench_accuracy_raw.ensure(Path(work), name, bench_accuracy_raw.CAPTURES[name])


def _crossings(res, bs, weights) -> dict:
    """``{"all": pairs, "beyond": pairs with a non-mask face}`` at weight 1 of ``weights``."""
    from facelift.animation.measure import new_self_intersections
    from facelift.surgery.kinds import FaceKind

    D = sum(w * bs.dense(n) for n, w in weights.items())
    P = new_self_intersections(res.mesh.V, res.mesh.F, D)[1.0]
    return {"all": int(len(P)), "beyond": int((res.face_kind[P] != FaceKind.MASK).any(1).sum()) if len(P) else 0}


def _intersection_subject(name, work) -> dict:
    from facelift.animation.blendshapes import COMBOS, blendshapes
    from facelift.animation.faceunits import ARKIT_NAMES
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    res = run(load_case(_intersection_case(name, work) / "case.json"))
    weights = {n: {n: 1.0} for n in ARKIT_NAMES} | {"+".join(c): c for c in COMBOS}
    out = {"case": name, "variants": {}}
    for label, kw in (("before", {"contact": 0.0, "rounds": 0}), ("after", {})):
        t0 = time.process_time()
        bs = blendshapes(res, **kw)
        cpu = time.process_time() - t0
        out["variants"][label] = {"cpu_s": cpu, "pairs": {k: _crossings(res, bs, w) for k, w in weights.items()}}
    return out


def _intersection_table(results) -> str:
    keys = list(results[0]["variants"]["before"]["pairs"])
    raw = ", ".join(r["case"] for r in results if r["case"].startswith("e"))
    lines = ["## Self-intersection at weight 1: before / after the band's contact ties", "",
             f"Subjects: {', '.join(r['case'] for r in results)} (demo; synthetic seeds, 8 mm voxels; raw-hull "
             f"captures {raw} of `bench_accuracy_raw.py`).  New crossing face pairs at weight 1 "
             "(`new_self_intersections`), summed over the subjects: pairs *beyond the mask* (a body, bridge or "
             "fill face: the band's) before -> after, and all pairs (mask on mask included: the template's own) "
             "before -> after.  Only the targets and combinations with a pair in either variant are listed.", "",
             "| target or combination | beyond the mask: before -> after | subjects with any (before -> after) | "
             "all pairs: before -> after |", "|---|---:|---:|---:|"]
    tb = ta = 0
    for k in keys:
        b = [r["variants"]["before"]["pairs"][k] for r in results]
        a = [r["variants"]["after"]["pairs"][k] for r in results]
        bb, ab = sum(x["beyond"] for x in b), sum(x["beyond"] for x in a)
        tb, ta = tb + bb, ta + ab
        if not (bb or ab or sum(x["all"] for x in b) or sum(x["all"] for x in a)):
            continue
        lines.append(f"| {k} | {bb} -> {ab} | {sum(x['beyond'] > 0 for x in b)} -> {sum(x['beyond'] > 0 for x in a)} | "
                     f"{sum(x['all'] for x in b)} -> {sum(x['all'] for x in a)} |")
    cpu = [(r["variants"]["before"]["cpu_s"], r["variants"]["after"]["cpu_s"]) for r in results]
    lines += ["", f"Total beyond the mask, {len(keys)} targets and combinations x {len(results)} subjects: {tb} -> "
              f"{ta}.  Carrying all 52 targets (CPU s, median over subjects): {_median([c[0] for c in cpu]):.2f} "
              f"without the ties, {_median([c[1] for c in cpu]):.2f} with them (the contact search, the "
              "crossing checks of 52 targets + 13 combinations, one re-solve where something crossed).", ""]
    return "\n".join(lines)


def _intersections_main(args) -> int:
    from facelift.io.atomic import atomic_write_json, atomic_write_text

    results = []
    prev = Path(args.out) / "animation_intersections.json"
    if args.append and prev.is_file():  # add subjects to an earlier run's (each subject is measured whole)
        results = [r for r in json.loads(prev.read_text())["subjects"] if r["case"] not in (args.only or ())]
    for name in args.only or INTERSECTION_SUBJECTS:
        r = _intersection_subject(name, args.work)
        results.append(r)
        b = sum(x["beyond"] for x in r["variants"]["before"]["pairs"].values())
        a = sum(x["beyond"] for x in r["variants"]["after"]["pairs"].values())
        print(f"{name}: pairs beyond the mask {b} -> {a}", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    md = _intersection_table(results)
    atomic_write_json(out / "animation_intersections.json", {"subjects": results})
    atomic_write_text(out / "animation_intersections.md", "# Seam intersections of the blendshapes (issue 15)\n\n" + md)
    print(md)
    return 0


def main(argv=None):
    from facelift.animation.faceunits import ARKIT_NAMES
    from facelift.evaluation.bench import CaseSpec, ensure_case
    from facelift.io.atomic import atomic_write_json, atomic_write_text

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--first-seed", type=int, default=1)
    ap.add_argument("--samples", type=int, default=4000, help="true-face sample points per subject")
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "cases"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--tables-only", action="store_true", help="rewrite animation.md from animation.json")
    ap.add_argument("--intersections", action="store_true",
                    help="count the seam's crossings at weight 1 before/after the contact ties instead")
    ap.add_argument("--append", action="store_true", help="--intersections: keep the other subjects of --out's json")
    ap.add_argument("--only", nargs="*", help=f"--intersections: these subjects (of {', '.join(INTERSECTION_SUBJECTS)})")
    args = ap.parse_args(argv)
    if args.intersections:
        return _intersections_main(args)
    results = []
    if args.tables_only:
        results = json.loads((Path(args.out) / "animation.json").read_text())["subjects"]
    for seed in range(args.first_seed, args.first_seed + args.subjects) if not args.tables_only else ():
        d = ensure_case(args.work, CaseSpec(seed=seed))
        r = _subject(d, ARKIT_NAMES, args.samples)
        results.append(r)
        p = r["methods"]["pyramids"]["targets"]
        print(f"{r['case']}: run {r['run_s']:.1f} s; pyramids median delta error "
              f"{_median([v['delta_mm'] for v in p.values()]):.2f} mm", flush=True)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    md = _tables(results, ARKIT_NAMES)
    inter = out / "animation_intersections.json"
    if inter.is_file():
        md += "\n" + _intersection_table(json.loads(inter.read_text())["subjects"])
    atomic_write_text(out / "animation.md", md)
    atomic_write_json(out / "animation.json", {"subjects": results})
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
