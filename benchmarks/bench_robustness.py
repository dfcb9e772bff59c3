"""Robustness sweep (issue 4): click noise 0-3 px, 2-6 photographs, voxels 5-15 mm, 20+ varied subjects.

Every configuration must give a valid result (closed, edge- and vertex-manifold,
oriented, no self-intersection, no degenerate face, the body's Euler
characteristic) or a clear error that names the input at fault.  One row per
configuration: the synthesis outcome, then for each method valid / INVALID /
the error line, the wall time and the face error (mean / p95 mm).

    .venv/bin/python benchmarks/bench_robustness.py [--methods pyramids,pyramids_hull] [--quick]

Writes ``benchmarks/results/robustness.md`` and ``robustness.json``.  Cases
are cached in ``benchmarks/work/cases`` (shared with the accuracy benchmark).

Groups (one axis varied at a time around the defaults: 8 mm voxels, four
photographs at -60, -30, 30, 60 degrees, 1 px noise):

* ``subjects``: seeds 1..20 (random adults) and 7 hand-made extremes (sex,
  age, weight, ancestry, very large / small noses, prominent / receding chins);
* ``noise``: 0, 0.5, 2, 3 px on seeds 1-3;
* ``views``: 2 photographs at +-15, +-30, +-45, +-60 degrees, 3 (-45, 0, 45 and -60, 0, 60), 5, 6 on
  seeds 1-3; where the synthesiser refuses 2 photographs (a CP seen once), the
  same two cameras are cut out of the 4-view capture and facelift itself is
  given the case, to show its own error;
* a subject the synthesiser refuses with the default views (a CP seen once)
  is tried again with five views (-60, -30, 0, 30, 60), as its message says;
* ``voxel``: 5, 10, 12, 15 mm on seeds 1-3.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

EXTREMES = {
    # name: (macros, modifiers); unspecified macros are 0.5, races default equal
    "f_young_thin_asian": ({"gender": 0.0, "age": 0.5, "weight": 0.0, "muscle": 0.3, "height": 0.4,
                            "african": 0.0, "asian": 1.0, "caucasian": 0.0}, {}),
    "m_old_heavy_african": ({"gender": 1.0, "age": 1.0, "weight": 1.0, "muscle": 0.5, "height": 0.6,
                             "african": 1.0, "asian": 0.0, "caucasian": 0.0}, {}),
    "m_muscular_caucasian": ({"gender": 1.0, "age": 0.6, "weight": 0.5, "muscle": 1.0,
                              "african": 0.0, "asian": 0.0, "caucasian": 1.0}, {}),
    "big_nose": ({"gender": 0.7, "age": 0.7}, {"nose/nose-scale-vert-decr|incr": 1.0, "nose/nose-scale-horiz-decr|incr": 1.0,
                                               "nose/nose-scale-depth-decr|incr": 1.0, "nose/nose-hump-decr|incr": 1.0,
                                               "nose/nose-volume-decr|incr": 1.0}),
    "small_nose": ({"gender": 0.2, "age": 0.55}, {"nose/nose-scale-vert-decr|incr": -1.0, "nose/nose-scale-horiz-decr|incr": -1.0,
                                                  "nose/nose-scale-depth-decr|incr": -1.0, "nose/nose-volume-decr|incr": -1.0}),
    "prominent_chin": ({"gender": 0.9, "age": 0.6}, {"chin/chin-prominent-decr|incr": 1.0, "chin/chin-prognathism-decr|incr": 1.0,
                                                     "chin/chin-jaw-drop-decr|incr": 1.0, "chin/chin-width-decr|incr": 1.0}),
    "receding_chin": ({"gender": 0.4, "age": 0.8, "weight": 0.7}, {"chin/chin-prominent-decr|incr": -1.0,
                                                                    "chin/chin-prognathism-decr|incr": -1.0,
                                                                    "chin/chin-height-decr|incr": -1.0}),
}

VIEW_SETS = ((-15.0, 15.0), (-30.0, 30.0), (-45.0, 45.0), (-60.0, 60.0), (-45.0, 0.0, 45.0), (-60.0, 0.0, 60.0),
             (-60.0, -30.0, 0.0, 30.0, 60.0),
             (-75.0, -45.0, -15.0, 15.0, 45.0, 75.0))


def extreme_params(name):
    from facelift.capture.subjects import default_params, validate_params

    macros, mods = EXTREMES[name]
    p = default_params()
    p["macros"].update(macros)
    p["modifiers"] = dict(mods)
    return validate_params(p, source=f"robustness subject {name}")


def configurations(quick=False):
    from facelift.evaluation.bench import CaseSpec

    out = []
    seeds = range(1, 6) if quick else range(1, 21)
    for s in seeds:
        out.append(("subjects", f"seed {s}", CaseSpec(seed=s)))
    for k, name in enumerate(EXTREMES if not quick else list(EXTREMES)[:2]):
        out.append(("subjects", name, CaseSpec(seed=1000 + k, name=name,
                                              params_json=json.dumps(extreme_params(name), sort_keys=True))))
    few = (1,) if quick else (1, 2, 3)
    for s in few:
        for n in (0.0, 0.5, 2.0, 3.0):
            out.append(("noise", f"seed {s}, {n:g} px", CaseSpec(seed=s, noise=n)))
    for s in few:
        for v in VIEW_SETS:
            out.append(("views", f"seed {s}, {len(v)} views {','.join(f'{a:g}' for a in v)}", CaseSpec(seed=s, views=v)))
    for s in few:
        for vx in (0.005, 0.010, 0.012, 0.015):
            out.append(("voxel", f"seed {s}, {vx * 1000:g} mm", CaseSpec(seed=s, voxel=vx)))
    return out


def subset_case(src_dir: Path, dst_dir: Path, keep_views) -> Path:
    """A copy of ``src_dir/case.json`` with only the cameras ``keep_views`` (paths point back into ``src_dir``)."""
    import os

    doc = json.loads((src_dir / "case.json").read_text())
    rel = os.path.relpath(src_dir, dst_dir)
    doc["body"] = f"{rel}/{doc['body']}"
    doc["cameras"] = {k: {**c, **({"image": f"{rel}/{c['image']}"} if "image" in c else {})}
                      for k, c in doc["cameras"].items() if k in keep_views}
    doc["points_2d"] = {k: v for k, v in doc["points_2d"].items() if k in keep_views}
    dst_dir.mkdir(parents=True, exist_ok=True)
    (dst_dir / "case.json").write_text(json.dumps(doc, indent=1, sort_keys=True))
    return dst_dir / "case.json"


def run_config(work: Path, group, label, spec, methods, log):
    from facelift.evaluation.bench import METHODS, ensure_case, load_ground_truth, run_method, subject_info
    from facelift.errors import FaceliftError
    from facelift.io.case import load_case

    row = {"group": group, "label": label, "spec": spec.as_json() | {"params": None}, "key": spec.key(),
           "synth": "ok", "runs": {}}
    t0 = time.perf_counter()
    case_dir = None
    try:
        case_dir = ensure_case(work, spec)
    except FaceliftError as e:
        row["synth"] = f"{type(e).__name__}: {str(e).splitlines()[0]}"
    row["synth_s"] = round(time.perf_counter() - t0, 2)
    source = "synth"
    if case_dir is None and spec.views is not None and len(spec.views) == 2:
        # the synthesiser refused: give facelift the same two cameras cut out of the 4-view capture
        from facelift.evaluation.bench import CaseSpec

        try:
            base = ensure_case(work, CaseSpec(seed=spec.seed, voxel=spec.voxel, noise=spec.noise))
            names = [n for n in json.loads((base / "case.json").read_text())["cameras"]
                     if n.endswith(f"_{abs(spec.views[0]):g}")]
            if len(names) == 2:
                sub = subset_case(base, work / f"{spec.key()}_subset", names)
                case_dir, source = sub.parent, f"cameras {', '.join(names)} of the 4-view capture"
                row["gt_dir"] = str(base)
        except FaceliftError as e:
            row["subset_error"] = str(e).splitlines()[0]
    if case_dir is None:
        log(f"{group:8s} {label:40s} synth: {row['synth']}")
        return row
    row["source"] = source
    try:
        case = load_case(case_dir / "case.json")
    except FaceliftError as e:
        row["load_error"] = f"{type(e).__name__}: {str(e).splitlines()[0]}"
        log(f"{group:8s} {label:40s} facelift: {row['load_error']}")
        return row
    gt_dir = Path(row.get("gt_dir", case_dir))
    gt = load_ground_truth(gt_dir, case)
    row["subject"] = subject_info(gt_dir)["label"]
    for m in METHODS:
        if m.key not in methods:
            continue
        res, r = run_method(case, m, spec=spec, gt=gt)
        if res is not None and r["checks"] and r["checks"].get("self_intersections") \
                and r["checks"].get("self_intersections_new") is None:
            r["new_self_intersections"] = new_self_intersections(res)
        row["runs"][m.key] = r
        f = r["face"]
        log(f"{group:8s} {label:40s} {m.key:14s} "
            + ("valid" if r["valid"] else (r["error"] or "INVALID " + _bad(r)))
            + (f"  {r['time_s']:.2f} s" if r["time_s"] is not None else "")
            + (f"  face {f['mean_mm']:.2f} / {f['p95_mm']:.1f} mm (input {r['input']['mean_mm']:.2f})" if f else ""))
    return row


def new_self_intersections(res) -> int:
    """Intersecting face pairs of a result that involve a face the surgery made (not body/body pairs)."""
    from facelift.geometry.intersections import self_intersections

    pairs = self_intersections(res.mesh.V, res.mesh.F)
    if len(pairs) == 0:
        return 0
    k = res.face_kind[pairs]
    return int(((k[:, 0] != 0) | (k[:, 1] != 0)).sum())


def _bad(r) -> str:
    from facelift.evaluation.bench import invalid_reasons

    return "(" + invalid_reasons(r) + ")"


def tables(doc) -> str:
    methods = doc["methods"]
    rows = doc["rows"]
    lines = []
    n = len(rows)
    for m in methods:
        runs = [r["runs"][m] for r in rows if m in r["runs"]]
        valid = sum(r["valid"] for r in runs)
        failed = sum(1 for r in runs if r["error"])
        invalid = [r for r in runs if not r["valid"] and not r["error"]]
        inherited = sum(1 for r in invalid if r.get("new_self_intersections") == 0
                        and all((r["checks"] or {}).get(k) for k in ("closed", "edge_manifold", "vertex_manifold",
                                                                      "oriented")))
        carried = [r for r in runs if r["valid"] and (r["checks"] or {}).get("self_intersections_from_input")]
        lines.append(f"- `{m}`: {len(runs)} runs: {valid} valid, {failed} refused with an error, "
                     f"{len(invalid)} invalid" + (f" ({inherited} of them only through self-intersections already "
                                                  "in the input body)" if invalid else "")
                     + (f"; {len(carried)} valid results keep self-intersecting face pairs of their input body "
                        "(away from the face; counted in `self_intersections_from_input`, none made by the surgery)"
                        if carried else ""))
    no_run = [r for r in rows if not r["runs"]]
    lines.append(f"- {len(no_run)} of {n} configurations stopped before the surgery with an error naming the input "
                 "(listed below)")
    head = "| group | configuration | subject | " + " | ".join(f"`{m}`" for m in methods) + " |"
    out = ["\n".join(lines), ""]
    for g in ("subjects", "noise", "views", "voxel"):
        grp = [r for r in rows if r["group"] == g]
        if not grp:
            continue
        out += [f"## {g}", "", head, "|---|---|---|" + "---|" * len(methods)]
        for r in grp:
            cells = []
            if not r["runs"]:
                msg = r.get("load_error") or r["synth"]
                where = "facelift" if r.get("load_error") else "synth"
                extra = ""
                if r.get("load_error"):
                    extra = f" (synth: {r['synth']}; facelift given {r['source']})"
                cells = [f"{where}: {msg}{extra}"] + [""] * (len(methods) - 1)
            else:
                for m in methods:
                    x = r["runs"].get(m)
                    if x is None:
                        cells.append("")
                        continue
                    t = f"{x['time_s']:.1f} s" if x["time_s"] is not None else ""
                    if x["error"]:
                        cells.append(f"error: {x['error']} ({t})")
                        continue
                    f = x["face"]
                    fe = f", face {f['mean_mm']:.2f} / {f['p95_mm']:.1f} mm (input {x['input']['mean_mm']:.2f})" if f else ""
                    cells.append(("valid" if x["valid"] else "**INVALID** " + _bad(x)) + f", {t}{fe}")
                if r.get("source", "synth") != "synth":
                    cells[0] += f" [synth: {r['synth']}; facelift given {r['source']}]"
            out.append(f"| {g} | {r['label']} | {r.get('subject', '')} | " + " | ".join(cells) + " |")
        out.append("")
    return "\n".join(out)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--methods", default="pyramids,pyramids_hull0,pyramids_hull")
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "cases"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--quick", action="store_true", help="a few configurations only (smoke test)")
    ap.add_argument("--groups", default="subjects,noise,views,voxel")
    a = ap.parse_args(argv)
    from facelift.evaluation.bench import METHODS, WORKAROUNDS

    methods = [m.strip() for m in a.methods.split(",") if m.strip()]
    known = {m.key for m in METHODS}
    if set(methods) - known:
        ap.error(f"unknown methods {sorted(set(methods) - known)}")
    groups = set(a.groups.split(","))
    work, out = Path(a.work), Path(a.out)
    out.mkdir(parents=True, exist_ok=True)

    def log(msg):
        print(msg, file=sys.stderr, flush=True)

    t0 = time.perf_counter()
    rows = []
    for g, lab, spec in configurations(quick=a.quick):
        if g not in groups:
            continue
        rows.append(run_config(work, g, lab, spec, methods, log))
        if g == "subjects" and not rows[-1]["runs"] and spec.views is None:
            # the synthesiser's message says to add views: do so (a frontal one)
            from dataclasses import replace

            rows.append(run_config(work, g, f"{lab}, 5 views", replace(spec, views=(-60.0, -30.0, 0.0, 30.0, 60.0)),
                                   methods, log))
    doc = {"facelift_bench": 1, "benchmark": "robustness", "methods": methods, "rows": rows,
           "workarounds": sorted(WORKAROUNDS), "total_s": round(time.perf_counter() - t0, 1)}
    md = ("# Robustness sweep\n\nOne axis varied at a time around the defaults (8 mm voxels, photographs at "
          "-60, -30, 30, 60 degrees, 1 px click noise). Each cell: validity of the result (closed, edge- and "
          "vertex-manifold, oriented, no self-intersection, no degenerate face, Euler characteristic of the "
          "body), wall time of `facelift.surgery.pipeline.run`, face error mean / p95 in mm (the input body's mean in "
          f"brackets). Total {doc['total_s']:.0f} s.\n\n" + tables(doc))
    (out / "robustness.md").write_text(md)
    (out / "robustness.json").write_text(json.dumps(doc, indent=1))
    print(md)
    return 0


if __name__ == "__main__":
    sys.exit(main())
