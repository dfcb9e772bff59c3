"""CP error per source and face error with two, three and four photographs (issue 9, item 4).

    .venv/bin/python benchmarks/bench_views.py [--subjects 12] [--first-seed 0] [--no-run]

For each subject one synthetic capture (``facelift synth``, 1 px click noise)
is made with seven face photographs (-60, -45, -30, 0, 30, 45, 60 degrees)
and cached in ``benchmarks/work/views``; each rig keeps a subset of them
(same subject, same visual hull: a paired comparison; a subset is what
``synth --views`` writes for those angles, up to the draw of the camera
distances and the click noise).  Per rig:

1. **CP error per source** (mm, 3D, against the true CPs): triangulated,
   one view + hull, and for each CP with its clicks removed, predicted.
   For the one-view CPs the table also gives the alternatives the chosen
   rule was picked against: the hull's first hit alone, the similarity's
   depth on the ray, and that depth bounded by the hull.
2. **How honest the uncertainty is**: the share of one-view and predicted
   CPs whose error along the ray (resp. per axis) is within 2 sigma.
3. **Face error** (``facelift eval``'s measure, the same visible region for
   every rig: seen from all seven photographs) and validity of ``run``.
4. **The minimum** (``MIN_ANCHORS``, ``MIN_SPAN``): with only k CPs
   clicked twice (random subsets, spatial clusters, named regions; the
   others clicked once), CP error and face error against k and the anchors'
   spread.

Writes ``benchmarks/results/views.md`` and ``views.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ALL_VIEWS = (-60, -45, -30, 0, 30, 45, 60)
RIGS = {
    "2 photos (-30, 30)": (-30, 30),
    "2 photos (-45, 45)": (-45, 45),
    "3 photos (-30, 0, 30)": (-30, 0, 30),
    "3 photos (-45, 0, 45)": (-45, 0, 45),
    "4 photos (-60, -30, 30, 60), the default": (-60, -30, 30, 60),
}


def cam_name(az: float) -> str:
    return "face_front" if az == 0 else f"face_{'left' if az > 0 else 'right'}_{abs(az):g}"


def capture(work: Path, seed: int, voxel: float, noise: float) -> Path:
    from facelift.capture.synth import synthesize

    d = work / f"seed_{seed:03d}"
    if not (d / "case.json").is_file():
        synthesize(d, seed=seed, views=ALL_VIEWS, voxel=voxel, noise=noise)
    return d


def rig_case(full, views):
    """The loaded 7-photo case cut down to the cameras of ``views`` (clicks in the others dropped)."""
    keep = {cam_name(v) for v in views}
    return dataclasses.replace(full, cameras={k: c for k, c in full.cameras.items() if k in keep},
                               points_2d={k: p for k, p in full.points_2d.items() if k in keep})


def one_view_alternatives(case, tri, truth):
    """3D error (mm) of the one-view CPs for each candidate depth rule, same rays."""
    from facelift.surgery.triangulate import (_click_rays, fit_template_predictor, hull_intervals, ray_mesh_hits)

    T = case.template
    tcp = T.cp_positions()
    src = dict(zip(tri.names, tri.source))
    one = [n for n in tri.names if src[n] == "one_view_hull"]
    if not one:
        return {}
    anchors = [n for n in tri.names if src[n] == "triangulated"]
    Xa = tri.X[[tri.names.index(n) for n in anchors]]
    Ta = tcp[[T.cp_index(n) for n in anchors]]
    views = tuple(sorted(case.points_2d))
    O, D, _ = _click_rays(case.cameras, case.points_2d, one, views)
    entry, _ = hull_intervals(ray_mesh_hits(O, D, case.body.V, case.body.F))
    Tq = tcp[[T.cp_index(n) for n in one]]
    Xt = truth[[T.cp_index(n) for n in one]]
    lam_t = np.einsum("ij,ij->i", Xt - O, D)
    out = {"truth behind hull entry (mm)": 1e3 * (lam_t - entry)}

    def err(lam):
        return 1e3 * np.linalg.norm(O + lam[:, None] * D - Xt, axis=1)

    out["hull entry"] = err(entry)
    for m in ("similarity", "rbf"):
        pred, _ = fit_template_predictor(Ta, Xa, method=m)
        lam = np.einsum("ij,ij->i", pred(Tq) - O, D)
        out[f"{m} depth on ray"] = err(lam)
        out[f"{m} depth, behind hull"] = err(np.fmax(entry, lam))
    return out


def predicted_errors(case, tri, truth, method, *, hull=True):
    """Each CP's error (mm) when predicted from the triangulated CPs but itself (and moved into the hull, as
    ``place_cps`` does), and whether each coordinate is within 2 sd."""
    from facelift.surgery.triangulate import fit_template_predictor, into_hull

    T = case.template
    tcp = T.cp_positions()
    anchors = [n for n, s in zip(tri.names, tri.source) if s == "triangulated"]
    ia = [T.cp_index(n) for n in anchors]
    Xa = tri.X[[tri.names.index(n) for n in anchors]]
    errs, within = [], []
    for n in T.cp_names:
        keep = [k for k, a in enumerate(anchors) if a != n]
        pred, loo = fit_template_predictor(tcp[[ia[k] for k in keep]], Xa[keep], method=method)
        p = pred(tcp[[T.cp_index(n)]])
        e = (into_hull(p, case.body) if hull else p)[0] - truth[T.cp_index(n)]
        sigma = np.sqrt(np.nanmean(np.sum(loo ** 2, axis=1)) / 3.0)
        errs.append(1e3 * np.linalg.norm(e))
        within.append(np.mean(np.abs(e) <= 2 * sigma))
    return np.array(errs), np.array(within)


def face_error(case, result, gt, cams):
    from facelift.evaluation.evaluate import face_errors

    out = face_errors(case.template, gt, result.mesh, case.body, cameras=cams)
    return out["result"]["mean_mm"], out["input"]["mean_mm"]


def per_rig(full, views, truth, gt, run_pipeline):
    from facelift.surgery.pipeline import run, triangulate_case

    case = rig_case(full, views)
    t0 = time.perf_counter()
    tri = triangulate_case(case)
    t_place = time.perf_counter() - t0
    T = case.template
    X = tri.X
    e = 1e3 * np.linalg.norm(X - truth[[T.cp_index(n) for n in tri.names]], axis=1)
    rec = {"views": list(views), "place_s": t_place, "by_source": {}}
    src = np.array(tri.source)
    for s in ("triangulated", "one_view_hull", "predicted"):
        m = src == s
        rec["by_source"][s] = {"n": int(m.sum()), "err_mm": e[m].tolist(), "sigma_mm": tri.sigma_mm[m].tolist(),
                               "cps": [n for n, k in zip(tri.names, m) if k]}
    # along-ray z-scores of the one-view CPs
    m = src == "one_view_hull"
    if m.any():
        from facelift.surgery.triangulate import _click_rays

        one = [n for n, k in zip(tri.names, m) if k]
        O, D, _ = _click_rays(case.cameras, case.points_2d, one, tuple(sorted(case.points_2d)))
        along = np.einsum("ij,ij->i", X[m] - truth[[T.cp_index(n) for n in one]], D) * 1e3
        rec["one_view_within_2sd"] = float(np.mean(np.abs(along) <= 2 * tri.sigma_mm[m]))
    rec["alternatives"] = {k: v.tolist() for k, v in one_view_alternatives(case, tri, truth).items()}
    for method in ("similarity", "rbf"):
        pe, within = predicted_errors(case, tri, truth, method)
        rec[f"predicted_{method}_mm"] = pe.tolist()
        rec[f"predicted_{method}_within_2sd"] = float(np.mean(within))
    rec["predicted_rbf_no_hull_mm"] = predicted_errors(case, tri, truth, "rbf", hull=False)[0].tolist()
    if run_pipeline:
        t0 = time.perf_counter()
        try:
            res = run(case)
            rec["valid"] = bool(res.ok)
            rec["face_mm"], rec["input_face_mm"] = face_error(case, res, gt, list(full.cameras.values()))
        except Exception as exc:  # a benchmark records failures, it does not stop at them
            rec["valid"] = False
            rec["error"] = f"{type(exc).__name__}: {exc}"
        rec["run_s"] = time.perf_counter() - t0
    return rec


NAMED_PATTERNS = {
    "midline": ("forehead", "nasion", "nose_tip", "subnasale", "lip_upper", "lip_lower", "chin", "chin_under"),
    "eyes": ("eye_inner_l", "eye_inner_r", "eye_outer_l", "eye_outer_r", "eyelid_upper_l", "eyelid_upper_r",
             "eyelid_lower_l", "eyelid_lower_r"),
    "nose and mouth": ("nose_tip", "subnasale", "nose_wing_l", "nose_wing_r", "lip_upper", "lip_lower",
                       "mouth_corner_l", "mouth_corner_r"),
    "one side": ("eye_inner_l", "eye_outer_l", "eyelid_upper_l", "eyelid_lower_l", "mouth_corner_l", "nose_wing_l",
                 "brow_inner_l", "brow_mid_l", "cheek_l", "cheekbone_l"),
}


def anchor_patterns(T, twice, rng, ks, trials):
    """(label, k, anchor names): random subsets, spatial clusters (k nearest CPs of a random CP), named regions."""
    tcp = T.cp_positions()
    P = tcp[[T.cp_index(n) for n in twice]]
    out = []
    for k in ks:
        for trial in range(trials):
            if trial % 2 == 0:
                out.append(("random", k, rng.choice(twice, size=min(k, len(twice)), replace=False).tolist()))
            else:
                c = P[rng.integers(len(twice))]
                near = np.argsort(np.linalg.norm(P - c, axis=1))[:k]
                out.append(("cluster", k, [twice[i] for i in near]))
    for label, names in NAMED_PATTERNS.items():
        names = [n for n in names if n in twice]
        out.append((label, len(names), names))
    return out


def minimum_experiment(full, truth, gt, rng, ks, trials, run_pipeline):
    """k anchors (clicked in every 3-photo view that sees them), every other CP clicked once.

    The placement minimum is switched off while measuring (to see below it);
    ``accepted`` records what :func:`placement_shortfall` says of each pattern.
    """
    from facelift.errors import FaceliftError
    from facelift.io import case as rule  # where the placement minimum lives (load_case and place_cps read it)
    from facelift.io.case import placement_shortfall, principal_extents
    from facelift.surgery.pipeline import run, triangulate_case

    case3 = rig_case(full, (-45, 0, 45))
    T = case3.template
    tcp = T.cp_positions()
    full_ext = principal_extents(tcp)
    views = sorted(case3.points_2d)
    twice = [n for n in T.cp_names if sum(n in case3.points_2d[v] for v in views) >= 2]
    rows = []
    for label, k, anchors in anchor_patterns(T, twice, rng, ks, trials):
        anchors = set(anchors)
        p2 = {v: {} for v in views}
        for n in T.cp_names:
            seen = [v for v in views if n in case3.points_2d[v]]
            for v in (seen if n in anchors else seen[:1]):
                p2[v][n] = case3.points_2d[v][n]
        case = dataclasses.replace(case3, points_2d=p2)
        ext = principal_extents(tcp[[T.cp_index(n) for n in anchors]])[1:] / full_ext[1:]
        anchored = np.array([n in anchors for n in T.cp_names])
        row = {"pattern": label, "k": k, "span": ext.tolist(), "accepted": placement_shortfall(tcp, anchored) is None}
        saved = rule.MIN_ANCHORS, rule.MIN_SPAN
        rule.MIN_ANCHORS, rule.MIN_SPAN = 3, 0.0  # measure below the minimum too
        try:
            tri = triangulate_case(case)
            e = 1e3 * np.linalg.norm(tri.X - truth[[T.cp_index(n) for n in tri.names]], axis=1)
            row["cp_mean_mm"] = float(e.mean())
            row["cp_max_mm"] = float(e.max())
            if run_pipeline:
                res = run(case)
                row["valid"] = bool(res.ok)
                row["face_mm"] = face_error(case, res, gt, list(full.cameras.values()))[0]
        except FaceliftError as exc:
            row["refused"] = str(exc)
        except Exception as exc:
            row["error"] = f"{type(exc).__name__}: {exc}"
        finally:
            rule.MIN_ANCHORS, rule.MIN_SPAN = saved
        rows.append(row)
    return rows


def _stats(a, *, low=False):
    a = np.asarray([x for x in a if x is not None and np.isfinite(x)], float)
    if len(a) == 0:
        return "–"
    if low:
        return f"min {a.min():.1f}, p5 {np.percentile(a, 5):.1f}, median {np.median(a):.1f}"
    return f"{a.mean():.1f} / {np.median(a):.1f} / {np.percentile(a, 95):.1f} / {a.max():.1f}"


def summary_lines(recs: dict) -> list[str]:
    """The comparisons the tables support, computed from them (no number typed in)."""
    base_rig = next(r for r in recs if r.startswith("4 photos"))
    base = [r["face_mm"] for r in recs[base_rig] if "face_mm" in r]
    out = ["Summary (computed from the tables below):", ""]
    for rig, rs in recs.items():
        if rig == base_rig:
            continue
        f = [r["face_mm"] for r in rs if "face_mm" in r]
        one = [x for r in rs for x in r["by_source"]["one_view_hull"]["err_mm"]]
        entry = [x for r in rs for x in r["alternatives"].get("hull entry", [])]
        bits = []
        if f and base:
            bits.append(f"face error {np.mean(f):.2f} mm vs {np.mean(base):.2f} mm with the 4 photos "
                        f"({100 * (np.mean(f) / np.mean(base) - 1):+.0f}%), {sum(bool(r.get('valid')) for r in rs)}/"
                        f"{len(rs)} valid")
        if one and entry:
            bits.append(f"one-view CPs {np.mean(one):.1f} mm mean 3D error ({np.mean(entry):.1f} mm at the hull's "
                        f"first hit alone)")
        out.append(f"- {rig}: " + "; ".join(bits))
    return out


def write_markdown(path: Path, recs: dict, mins: list, args, elapsed: float):
    from facelift.io.case import MIN_ANCHORS, MIN_SPAN

    L = ["# CPs from two, three and four photographs (issue 9, item 4)", "",
         f"`benchmarks/bench_views.py --subjects {args.subjects} --first-seed {args.first_seed}`: "
         f"{args.subjects} synthetic subjects (seeds {args.first_seed}..{args.first_seed + args.subjects - 1}), "
         f"{args.voxel * 1000:g} mm voxels, {args.noise:g} px click noise, one 7-photo capture per subject cut "
         f"down to each rig (same person and hull for every rig). {elapsed / 60:.1f} min.", "",
         *summary_lines(recs), "",
         "## CP error in 3D per source (mm: mean / median / p95 / max over CPs and subjects)", "",
         "| rig | triangulated | one view + hull | predicted (clicks removed) | one-view within 2 sd | "
         "predicted within 2 sd | CPs per source (tri / one / none) |",
         "|---|---|---|---|---|---|---|"]
    for rig, rs in recs.items():
        def cat(key, src):
            return [x for r in rs for x in r["by_source"][src][key]]
        n = [np.mean([r["by_source"][s]["n"] for r in rs]) for s in ("triangulated", "one_view_hull", "predicted")]
        w1 = [r.get("one_view_within_2sd") for r in rs if "one_view_within_2sd" in r]
        L.append(f"| {rig} | {_stats(cat('err_mm', 'triangulated'))} | {_stats(cat('err_mm', 'one_view_hull'))} | "
                 f"{_stats([x for r in rs for x in r['predicted_rbf_mm']])} | "
                 f"{(100 * np.mean(w1)):.0f}% | {100 * np.mean([r['predicted_rbf_within_2sd'] for r in rs]):.0f}% | "
                 f"{n[0]:.1f} / {n[1]:.1f} / {n[2]:.1f} |" if w1 else
                 f"| {rig} | {_stats(cat('err_mm', 'triangulated'))} | – | "
                 f"{_stats([x for r in rs for x in r['predicted_rbf_mm']])} | – | "
                 f"{100 * np.mean([r['predicted_rbf_within_2sd'] for r in rs]):.0f}% | {n[0]:.1f} / {n[1]:.1f} / {n[2]:.1f} |")
    L += ["", "Predicted: every CP in turn with its clicks removed, predicted from the other triangulated CPs "
          "(similarity + RBF residual field, the default, then into the hull). Within 2 sd: share of one-view CPs whose error along "
          "the ray is within twice the reported `sigma_mm`, and of predicted coordinates within twice theirs.", "",
          "## Depth rule for one-view CPs (3D error, mm: mean / median / p95 / max)", "",
          "| rig | hull entry | similarity depth on ray | similarity, behind hull | rbf depth on ray | "
          "**rbf, behind hull (used)** | truth behind hull entry |", "|---|---|---|---|---|---|---|"]
    keys = ["hull entry", "similarity depth on ray", "similarity depth, behind hull", "rbf depth on ray",
            "rbf depth, behind hull", "truth behind hull entry (mm)"]
    for rig, rs in recs.items():
        if not any(r["alternatives"] for r in rs):
            continue
        L.append(f"| {rig} | " + " | ".join(_stats([x for r in rs for x in r["alternatives"].get(k, [])],
                                                   low=k.startswith("truth")) for k in keys) + " |")
    L += ["", "Predicted CPs (clicks removed; mean / median / p95 / max): similarity alone, similarity + RBF "
          "(both moved into the hull where they fall outside), and similarity + RBF left where it falls:", ""]
    for rig, rs in recs.items():
        L.append(f"- {rig}: similarity {_stats([x for r in rs for x in r['predicted_similarity_mm']])}; "
                 f"rbf {_stats([x for r in rs for x in r['predicted_rbf_mm']])}; rbf, not moved into the hull "
                 f"{_stats([x for r in rs for x in r.get('predicted_rbf_no_hull_mm', [])])}")
    if any("face_mm" in r or "valid" in r for rs in recs.values() for r in rs):
        L += ["", "## Face error (`facelift eval`'s measure, mm) and validity", "",
              "| rig | valid | face error mean (over subjects) | worst subject | input body | run s (median) |",
              "|---|---|---|---|---|---|"]
        for rig, rs in recs.items():
            f = [r["face_mm"] for r in rs if "face_mm" in r]
            L.append(f"| {rig} | {sum(bool(r.get('valid')) for r in rs)}/{len(rs)} | "
                     f"{np.mean(f):.2f} | {np.max(f):.2f} | {np.mean([r['input_face_mm'] for r in rs if 'input_face_mm' in r]):.2f} | "
                     f"{np.median([r.get('run_s', np.nan) for r in rs]):.1f} |" if f else f"| {rig} | 0/{len(rs)} | – | – | – | – |")
        errs = [f"{rig}: {r['error']}" for rig, rs in recs.items() for r in rs if "error" in r]
        if errs:
            L += ["", "Failures:", ""] + [f"- {e}" for e in errs]
    if mins:
        inp = np.mean([r["input_face_mm"] for rs in recs.values() for r in rs if "input_face_mm" in r] or [np.nan])
        L += ["", f"## The minimum: MIN_ANCHORS = {MIN_ANCHORS}, MIN_SPAN = {MIN_SPAN}", "",
              "Photos -45, 0, 45; k anchors keep all their clicks, every other CP keeps one click (so it is placed "
              "on its ray behind the hull). Anchors: random subsets, spatial clusters (the k CPs nearest a random "
              "one) and named regions. Spread: RMS extent of the anchors' template positions along their second "
              "principal axis, as a fraction of all 40 CPs'. CP error over all 40 CPs; face error where the "
              f"surgery ran (the input body's is {inp:.2f} mm). The minimum is switched off while measuring.", "",
              "| spread | patterns | k | CP mean error (mean / median / p95 / max) | face error mean | face error max | "
              "valid |", "|---|---|---|---|---|---|---|"]

        def line(label, ms):
            ok = [m for m in ms if "cp_mean_mm" in m]
            fe = [m["face_mm"] for m in ms if "face_mm" in m]
            ks = sorted({m["k"] for m in ms})
            return (f"| {label} | {len(ms)} | {ks[0]}-{ks[-1]} | {_stats([m['cp_mean_mm'] for m in ok])} | "
                    + (f"{np.mean(fe):.2f} | {np.max(fe):.2f}" if fe else "– | –")
                    + f" | {sum(bool(m.get('valid')) for m in ms)}/{sum('valid' in m for m in ms)} |")

        for lo, hi in ((0, 0.2), (0.2, 0.3), (0.3, 0.4), (0.4, 0.5), (0.5, 9)):
            for kk, name in (((3,), "k = 3"), ((4, 5, 6, 8, 10, 12), "k >= 4")):
                ms = [m for m in mins if lo <= m["span"][0] < hi and (m["k"] in kk or (kk != (3,) and m["k"] > 3))]
                if ms:
                    L.append(line(f"{lo:g}-{hi:g}, {name}", ms))
        L += ["", "| accepted by the rule | patterns | CP mean error | face error mean | face error max | valid |",
              "|---|---|---|---|---|---|"]
        for acc in (True, False):
            ms = [m for m in mins if m["accepted"] == acc]
            fe = [m["face_mm"] for m in ms if "face_mm" in m]
            L.append(f"| {'yes' if acc else 'no (refused)'} | {len(ms)} | "
                     f"{_stats([m['cp_mean_mm'] for m in ms if 'cp_mean_mm' in m])} | "
                     + (f"{np.mean(fe):.2f} | {np.max(fe):.2f}" if fe else "– | –")
                     + f" | {sum(bool(m.get('valid')) for m in ms)}/{sum('valid' in m for m in ms)} |")
        fa = [m["face_mm"] for m in mins if m["accepted"] and "face_mm" in m]
        fr = [m["face_mm"] for m in mins if not m["accepted"] and "face_mm" in m]
        nf = sum("refused" in m or "error" in m for m in mins if not m["accepted"])
        if fa and fr:
            L += ["", f"Below the rule the face error reaches {max(fr):.2f} mm, worse than the visual hull itself "
                  f"({inp:.2f} mm), and {nf} pattern(s) fail in the surgery; within it, at most {max(fa):.2f} mm "
                  f"(mean {np.mean(fa):.2f})."]
            by_spread = [m for m in mins if not m["accepted"] and m["k"] >= MIN_ANCHORS and "face_mm" in m]
            if by_spread:
                w = max(by_spread, key=lambda m: m["span"][0] if m["face_mm"] > inp else -1)
                if w["face_mm"] > inp:
                    L += ["", f"Refused for their spread alone, the widest pattern worse than the hull has spread "
                          f"{w['span'][0]:.3f} ({w['face_mm']:.2f} mm): a lower threshold would admit it. The rule is "
                          "conservative: some refused patterns measured well (below)."]
        L += ["", "Named regions (spread; face error per subject):", ""]
        for label in NAMED_PATTERNS:
            ms = [m for m in mins if m["pattern"] == label]
            if ms:
                L.append(f"- {label} ({ms[0]['k']} anchors, spread {ms[0]['span'][0]:.2f}, "
                         f"{'accepted' if ms[0]['accepted'] else 'refused'}): "
                         + ", ".join(f"{m['face_mm']:.2f}" for m in ms if "face_mm" in m) + " mm")
    path.write_text("\n".join(L) + "\n")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=12)
    ap.add_argument("--first-seed", type=int, default=0)
    ap.add_argument("--voxel", type=float, default=0.008)
    ap.add_argument("--noise", type=float, default=1.0)
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "views"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--no-run", action="store_true", help="CP errors only, no surgery")
    ap.add_argument("--min-trials", type=int, default=6, help="random anchor subsets per k and subject")
    ap.add_argument("--min-subjects", type=int, default=6, help="subjects in the minimum experiment")
    ap.add_argument("--from-json", help="rewrite views.md from a views.json of an earlier run (no computation)")
    args = ap.parse_args(argv)
    import warnings

    out = Path(args.out)
    if args.from_json:
        doc = json.loads(Path(args.from_json).read_text())
        meta = doc.get("meta", {})
        for k in ("subjects", "first_seed", "voxel", "noise"):
            setattr(args, k, meta.get(k, getattr(args, k)))
        write_markdown(out / "views.md", doc["rigs"], doc["minimum"], args, meta.get("elapsed_s", float("nan")))
        print((out / "views.md").read_text())
        return 0

    from facelift.io.case import load_case
    from facelift.io.meshes import read_mesh

    warnings.simplefilter("ignore")
    t_all = time.perf_counter()
    work = Path(args.work)
    recs = {r: [] for r in RIGS}
    mins = []
    rng = np.random.default_rng(12345)
    for seed in range(args.first_seed, args.first_seed + args.subjects):
        d = capture(work, seed, args.voxel, args.noise)
        full = load_case(d)
        gtj = json.loads((d / "ground_truth" / "cps.json").read_text())
        truth = np.array([gtj["points"][n] for n in full.template.cp_names]) * full.scale
        gt = read_mesh(d / "ground_truth" / "mesh.ply", drop_unreferenced=False)
        gt = gt.with_(V=gt.V * full.scale)
        for rig, views in RIGS.items():
            recs[rig].append(per_rig(full, views, truth, gt, not args.no_run))
            r = recs[rig][-1]
            print(f"seed {seed} {rig}: one-view {np.mean(r['by_source']['one_view_hull']['err_mm'] or [np.nan]):.1f} mm"
                  + (f", face {r.get('face_mm', float('nan')):.2f} mm, valid {r.get('valid')}" if not args.no_run else ""),
                  file=sys.stderr, flush=True)
        if seed - args.first_seed < args.min_subjects:
            mins += minimum_experiment(full, truth, gt, rng, (3, 4, 5, 6, 8), args.min_trials, not args.no_run)
    elapsed = time.perf_counter() - t_all
    out.mkdir(parents=True, exist_ok=True)
    meta = {"subjects": args.subjects, "first_seed": args.first_seed, "voxel": args.voxel, "noise": args.noise,
            "elapsed_s": elapsed}
    (out / "views.json").write_text(json.dumps({"meta": meta, "rigs": recs, "minimum": mins}, separators=(",", ":")))
    write_markdown(out / "views.md", recs, mins, args, elapsed)
    print((out / "views.md").read_text())
    return 0


if __name__ == "__main__":
    sys.exit(main())
