"""Where the ``run --auto`` face error comes from, on the current pipeline (issue 13): oracles and candidate fixes.

    .venv/bin/python benchmarks/bench_detect_oracle.py [--seeds 0,1,2,3,4] [--variants ...] [--name detect_oracle]

Measurement only: ground truth is read here (for the oracles and the
errors), never at run time.  On the cached captures of ``bench_detect.py``
(``benchmarks/work/detect``), ``run --auto``'s detections (``auto_case``
with its defaults) go through the surgery and ``facelift eval`` with one
change at a time:

* ``clicked``, ``auto``: the case's clicks; the detections as they are.
* ``true-outer`` / ``true-inner``: the external loop's (forehead, temples,
  tragi, ear lobes, jaw, jaw angles, neck, throat, under the chin) or the
  other CPs' detections replaced by the clicks in every photograph.
* ``true-outer-kept``: as ``true-outer``, with clicks only in the photographs
  ``--auto`` uses (those turned 45 degrees or less): what a user clicking the
  external loop on the annotation page, after detection, would give.
* ``true:G[+G...]`` / ``kept:G[+G...]``: as ``true-outer`` / ``true-outer-kept`` for the named groups
  (``neck``, ``ear``, ``jaw``, ``forehead``) or single CPs only: how much of the gap each group carries.
* ``drop:G[+G...]``: the named groups' or CPs' detections removed, so the pipeline predicts them from the
  template and the other CPs (``place_cps``).
* ``true2d-one``: each external-loop CP that ``--auto`` leaves to one
  photograph keeps that photograph only, with the click there: its lateral
  error gone, its depth still the pipeline's one-view placement
  (``place_cps``: on the ray, behind the visual hull).
* ``ray-truth``: each CP left to one photograph is given (``points_3d``) at
  the point of its detected ray nearest the true CP: the depth right, the
  lateral error kept (the point leaves the skin where the ray misses it).
* ``pdm``: each CP left to one photograph is given at the template's CP shape
  prior's prediction from the triangulated CPs
  (:func:`facelift.detection.shape_prior.predict`; idea 1 of the brief);
  ``pdm-mean``: halfway between that and the pipeline's one-view placement.
* ``mirror-mean``: each side CP left to one photograph is given at the mean of
  its one-view placement and its partner's (``jaw_l`` / ``jaw_r``) mirrored
  across the face's plane (fitted to the triangulated side pairs): the
  subjects are nearly symmetric, so errors the two sides do not share halve.
* ``no-ears``: ``run --auto`` without the ear CPs moved to the heights of the
  frontal photograph's outline (``auto_case(ear_outline=False)``,
  :func:`facelift.detection.detect.ears_from_outline`; on by default);
  ``no-profile``: without the profile CPs at the depth of the outlines
  (``profile_outline=False``, :func:`facelift.detection.detect.profile_from_outline`);
  ``no-outline``: neither (``run --auto`` before both); ``no-follow``: the ear rule without the jaw angles and
  the neck's sides following the ear CPs (``ear_follow=False``, :func:`facelift.detection.ears.follow_ears`);
  ``no-level``: without the throat at the visual hull's convex level (``auto_case(convex_level_cps=())``);
  ``no-forehead``: without the forehead CPs at the heights of the frontal outline (``forehead_outline=False``,
  :func:`facelift.detection.detect.forehead_from_outline`); ``no-reach``: the stereo refinement with its own 4 mm
  reach and every CP held (``auto_case(stereo_reach=0, stereo_free=False)``: ``run --auto`` before 2026-12-17
  04:30); ``no-free``: the wider reach with every CP held.
* ``nose-tri``: the nose tip triangulated from all its proposals instead of
  being left to one photograph when fewer than two are confident.
* ``front-entry:K[:CP+CP...]``: each CP (or each named CP) left to the
  frontal photograph is given on its ray at the visual hull's entry plus K mm
  (a per-view depth rule, emulated here; the pipeline's one-view depth is the
  template's prediction bounded by the hull).

Besides the face error: the mean 3D CP error (given CPs at their given
position), the part of the --auto excess (auto - clicked) on the true face
by the nearest true CP's group (area-weighted, the visible face region the
evaluator samples), and, for the CPs left to one photograph, where the true
CP and the placed one lie along the ray behind the hull's entry.  Writes
``benchmarks/results/NAME.md`` and ``.json``.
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
OUTER = [c for g in GROUPS.values() for c in g]
VARIANTS = ("clicked,auto,true-outer,true-inner,true2d-one,ray-truth,pdm,pdm-mean,nose-tri,front-entry:0,"
            "front-entry:2")


def group_of(cp: str) -> str:
    return next((g for g, cps in GROUPS.items() if cp in cps), "inner")


def _rays(case, pts: dict, names):
    """Camera centres, unit directions, camera names and hull entries (m) of the one proposal of each named CP."""
    from facelift.surgery.triangulate import hull_intervals, ray_mesh_hits

    O, D, V = [], [], []
    for n in names:
        v = next(v for v, p in sorted(pts.items()) if n in p)
        cam = case.cameras[v]
        xn = cam.normalized(np.asarray(pts[v][n], float)[None])[0]
        d = cam.R.T @ np.array([xn[0], xn[1], 1.0])
        O.append(cam.center)
        D.append(d / np.linalg.norm(d))
        V.append(v)
    O, D = np.reshape(O, (-1, 3)), np.reshape(D, (-1, 3))
    entry, _ = hull_intervals(ray_mesh_hits(O, D, case.body.V, case.body.F)) if len(O) else (np.zeros(0), None)
    return O, D, V, entry


def mirror_plane(X: np.ndarray, names, source) -> tuple[np.ndarray, float]:
    """The face's mirror plane ``n . x = d`` from the triangulated side pairs (``_l`` / ``_r``): ``(n (3,), d)``."""
    from facelift.detection.mapping import mirror_name

    pairs = [(names.index(a), names.index(mirror_name(a))) for a in names
             if a.endswith("_l") and source[names.index(a)] == "triangulated"
             and source[names.index(mirror_name(a))] == "triangulated"]
    L, R = X[[i for i, _ in pairs]], X[[j for _, j in pairs]]
    n = np.mean(L - R, axis=0)
    n /= np.linalg.norm(n)
    return n, float(np.mean((L + R) / 2 @ n))


def variant_case(var: str, case, bare, auto_pts: dict, X_true: np.ndarray, auto_given: dict | None = None,
                 auto_raw: dict | None = None):
    """The case of one variant: ``(case, given)`` with ``given`` the CPs put in ``points_3d`` (``auto_given``:
    those ``run --auto`` gives, the profile CPs: kept unless the variant clicks them; ``auto_raw``: its
    ``case.raw``, the detections' sd and the CPs it places at the convex level, kept but for ``clicked`` and
    ``no-level``)."""
    from facelift.detection.detect import auto_case
    from facelift.detection.mapping import mirror_name
    from facelift.surgery.pipeline import triangulate_case

    names = list(case.template.cp_names)
    clicks = case.points_2d
    kind, _, arg = var.partition(":")
    pts = {v: dict(p) for v, p in auto_pts.items()}
    given = dict(auto_given or {})
    if kind == "clicked":
        return case, {}
    if kind in ("true-outer", "true-inner", "true-outer-kept", "true", "kept"):
        cps = ([n for n in names if n not in OUTER] if kind == "true-inner" else
               [c for g in arg.split("+") for c in (GROUPS[g] if g in GROUPS else [g])] if kind in ("true", "kept")
               else OUTER)
        given = {n: X for n, X in given.items() if n not in cps}
        kept = {v for v, p in auto_pts.items() if p}  # the photographs --auto did not leave out
        pts = {v: {c: u for c, u in p.items() if c not in cps} for v, p in pts.items()}
        for v, p in clicks.items():
            if kind in ("true-outer-kept", "kept") and v not in kept:
                continue
            for c in cps:
                if c in p:
                    pts.setdefault(v, {})[c] = np.asarray(p[c], float)
    elif kind == "drop":
        cps = [c for g in arg.split("+") for c in (GROUPS[g] if g in GROUPS else [g])]
        pts = {v: {c: u for c, u in p.items() if c not in cps} for v, p in pts.items()}
    elif kind == "no-level":  # run --auto without the convex level for the throat (AUTO_CONVEX_LEVEL_CPS)
        auto_raw = {k: v for k, v in (auto_raw or {}).items() if k != "one_view_convex_level"}
    elif kind == "no-reach":  # run --auto with the stereo's own reach, every CP held (AUTO_STEREO_REACH, _FREE)
        auto_raw = {k: v for k, v in (auto_raw or {}).items() if k not in ("stereo_reach_m", "stereo_free_cps")}
    elif kind == "no-free":  # the wider reach, every CP held (AUTO_STEREO_FREE off)
        auto_raw = {k: v for k, v in (auto_raw or {}).items() if k != "stereo_free_cps"}
    elif kind in ("no-ears", "no-profile", "no-outline", "no-follow", "no-forehead"):
        off = {"no-ears": {"ear_outline": False}, "no-profile": {"profile_outline": False},
               "no-outline": {"ear_outline": False, "profile_outline": False},
               "no-follow": {"ear_follow": False}, "no-forehead": {"forehead_outline": False}}[kind]
        full, _ = auto_case(bare, **off)
        pts = {v: {c: np.asarray(u, float) for c, u in p.items()} for v, p in full.points_2d.items()}
        given = dict(full.points_3d)
    elif kind == "nose-tri":
        full, _ = auto_case(bare, triangulate_confidence=0.0)
        for v, p in full.points_2d.items():
            if "nose_tip" in p:
                pts.setdefault(v, {})["nose_tip"] = np.asarray(p["nose_tip"], float)
    elif kind != "auto":
        if given and kind in ("pdm", "pdm-mean", "mirror-mean"):
            raise ValueError(f"variant '{var}': reads the triangulation in template order; needs no given CPs "
                             "(run --auto with profile_outline=False)")
        tri = triangulate_case(dataclasses.replace(case, points_2d=pts, points_3d=given))
        one = [n for n, s in zip(tri.names, tri.source) if s == "one_view_hull"]
        if kind == "true2d-one":
            for n in one:
                v = next(v for v, p in pts.items() if n in p)
                if n in OUTER and n in clicks.get(v, {}):
                    pts[v][n] = np.asarray(clicks[v][n], float)
        elif kind == "ray-truth":
            O, D, _, _ = _rays(case, pts, one)
            for k, n in enumerate(one):
                lam = float((X_true[names.index(n)] - O[k]) @ D[k])
                given[n] = O[k] + lam * D[k]
        elif kind in ("pdm", "pdm-mean"):
            from facelift.detection.shape_prior import load_prior, predict

            t = np.array(tri.source) == "triangulated"  # rows in template CP order (no points_3d here)
            X = tri.X
            P = predict(load_prior(case.template), X[t], t)
            for n in one:
                i = names.index(n)
                given[n] = P[i] if kind == "pdm" else 0.5 * (P[i] + X[i])
        elif kind == "mirror-mean":
            X = tri.X  # rows in template CP order (no points_3d here)
            n_hat, d0 = mirror_plane(X, names, tri.source)
            for n in one:
                m = mirror_name(n)
                if m != n and m in one:
                    Xm = X[names.index(m)]
                    given[n] = 0.5 * (X[names.index(n)] + Xm - 2.0 * (Xm @ n_hat - d0) * n_hat)
        elif kind == "front-entry":
            mm, _, only = arg.partition(":")
            O, D, V, entry = _rays(case, pts, one)
            for k, n in enumerate(one):
                if V[k] == "face_front" and np.isfinite(entry[k]) and (not only or n in only.split("+")):
                    given[n] = O[k] + (entry[k] + float(mm) * 1e-3) * D[k]
        else:
            raise ValueError(f"variant '{var}': unknown")
    pts = {v: {c: u for c, u in p.items() if c not in given} for v, p in pts.items()}
    return dataclasses.replace(case, points_2d=pts, points_3d=given,
                               **({"raw": auto_raw} if auto_raw is not None else {})), given


def cp_errors(case, given: dict, X_true: np.ndarray) -> dict:
    """CP -> [3D error mm, source] as the pipeline places it (``given``: at the given position)."""
    from facelift.surgery.pipeline import triangulate_case

    tri = triangulate_case(case)
    out = {n: [float(np.linalg.norm(tri.X[i] - X_true[case.template.cp_names.index(n)]) * 1e3), tri.source[i]]
           for i, n in enumerate(tri.names)}
    for n, X in given.items():
        out[n] = [float(np.linalg.norm(np.asarray(X) - X_true[case.template.cp_names.index(n)]) * 1e3), "given"]
    return out


def area_errors(outdir: Path, case, gt_dir: Path, X_true: np.ndarray):
    """Per true-face vertex: the result's error (mm), its area weight in the evaluated region (sums to 1), and
    the index of its nearest true CP."""
    from facelift.evaluation.evaluate import face_errors, true_face_region
    from facelift.geometry.mesh import face_areas
    from facelift.io.meshes import read_mesh

    result = read_mesh(outdir / "result.ply")
    g = read_mesh(gt_dir / "mesh.ply", drop_unreferenced=False)
    g = g.with_(V=g.V * case.scale)
    region = true_face_region(case.template, g.V, g.F)
    m = face_errors(case.template, g, result, case.body, cameras=list(case.cameras.values()), region=region,
                    n_samples=4000)["_maps"]
    Fr = g.F[region]
    va = np.zeros(len(g.V))
    np.add.at(va, Fr.ravel(), np.repeat(face_areas(g.V, Fr) / 3.0, 3))
    w = va[m["vertices"]] * m["counted"]
    V = g.V[m["vertices"]]
    near = np.argmin(np.sum((V[:, None, :] - X_true[None]) ** 2, axis=2), axis=1)
    return np.asarray(m["result_mm"], float), w / w.sum(), near


def one_view_depths(case, auto_pts: dict, X_true: np.ndarray, auto_given: dict | None = None,
                    auto_raw: dict | None = None) -> dict:
    """CP -> [(true, placed) depth behind the hull's entry along its ray, mm, camera] for the one-view CPs
    (placed as ``run --auto`` places them: with its ``case.raw``, ``auto_raw``, when given)."""
    from facelift.surgery.pipeline import triangulate_case

    names = list(case.template.cp_names)
    tri = triangulate_case(dataclasses.replace(case, points_2d=auto_pts, points_3d=dict(auto_given or {}),
                                               **({"raw": auto_raw} if auto_raw is not None else {})))
    one = [n for n, s in zip(tri.names, tri.source) if s == "one_view_hull"]
    O, D, V, entry = _rays(case, auto_pts, one)
    out = {}
    for k, n in enumerate(one):
        lt = float((X_true[names.index(n)] - O[k]) @ D[k])
        lp = float((tri.X[list(tri.names).index(n)] - O[k]) @ D[k])
        out[n] = [1e3 * (lt - entry[k]), 1e3 * (lp - entry[k]), V[k]]
    return out


EARS = ("tragus_l", "tragus_r", "ear_lobe_l", "ear_lobe_r")


def ear_pixel_errors(bare, auto_pts: dict, gt: dict) -> dict:
    """CP -> [(camera, px before, px after, v before, v after)] of the ear CPs' proposals, against the true
    projections: ``run --auto`` without the outline's heights (before) and with them (``auto_pts``, after)."""
    from facelift.detection.detect import auto_case

    before, _ = auto_case(bare, ear_outline=False)
    out = {}
    for cp in EARS:
        for v, p in auto_pts.items():
            if cp in p and cp in before.points_2d.get(v, {}):
                t = np.asarray(gt["projections"][v][cp], float)
                e0, e1 = np.asarray(before.points_2d[v][cp], float) - t, np.asarray(p[cp], float) - t
                out.setdefault(cp, []).append([v, float(np.linalg.norm(e0)), float(np.linalg.norm(e1)),
                                               float(e0[1]), float(e1[1])])
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="0,1,2,3,4")
    p.add_argument("--variants", default=VARIANTS)
    p.add_argument("--name", default="detect_oracle")
    p.add_argument("--work", type=Path, default=ROOT / "benchmarks/work/detect")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results")
    a = p.parse_args(argv)
    import bench_detect as b

    from facelift.detection.detect import auto_case
    from facelift.io.atomic import atomic_write_json, atomic_write_text
    from facelift.io.case import load_case

    variants = a.variants.split(",")
    res, cp3d, excess, depths, ear_px, px = {}, {}, {}, {}, {}, {}
    for seed in [int(s) for s in a.seeds.split(",")]:
        d = b.capture(a.work, seed)
        case = load_case(d / "case.json")
        names = list(case.template.cp_names)
        gt = json.loads((d / "ground_truth/cps.json").read_text())
        X_true = np.array([gt["points"][n] for n in names], float) * case.scale
        bare = dataclasses.replace(case, points_2d={})
        auto, _ = auto_case(bare)
        auto_pts = {v: {cp: np.asarray(uv, float) for cp, uv in q.items()} for v, q in auto.points_2d.items()}
        auto_given = dict(auto.points_3d)
        depths[str(seed)] = one_view_depths(case, auto_pts, X_true, auto_given, dict(auto.raw))
        px[str(seed)] = {cp: float(np.mean([np.linalg.norm(p[cp] - np.asarray(gt["projections"][v][cp], float))
                                            for v, p in auto_pts.items() if cp in p]))
                         for cp in names if any(cp in p for p in auto_pts.values())}
        if "no-ears" in variants:
            ear_px[str(seed)] = ear_pixel_errors(bare, auto_pts, gt)
        errs = {}
        for var in variants:
            out = a.work / "out" / f"oracle_{seed:03d}_{var.replace(':', '_')}"
            try:
                c2, given = variant_case(var, case, bare, auto_pts, X_true, auto_given, dict(auto.raw))
                cp3d.setdefault(var, {})[str(seed)] = cp_errors(c2, given, X_true)
                r = b.run_case(c2, out, d / "ground_truth")
                if var in ("clicked", "auto"):
                    errs[var] = area_errors(out, case, d / "ground_truth", X_true)
            except Exception as e:  # a failed surgery is a result, recorded
                r = {"error": f"{type(e).__name__}: {e}"[:160]}
            res.setdefault(str(seed), {})[var] = r
            print(seed, var, r, file=sys.stderr, flush=True)
        if len(errs) == 2:
            (ec, w, near), (ea, _, _) = errs["clicked"], errs["auto"]
            x = (ea - ec) * w
            excess[str(seed)] = {"clicked": float(np.sum(ec * w)), "auto": float(np.sum(ea * w)),
                                 **{g: float(x[np.isin(near, [names.index(c) for c in names if group_of(c) == g])]
                                             .sum()) for g in list(GROUPS) + ["inner"]},
                                 "area": {g: float(w[np.isin(near, [names.index(c) for c in names if group_of(c) == g])]
                                                   .sum()) for g in list(GROUPS) + ["inner"]}}
    a.out.mkdir(parents=True, exist_ok=True)
    doc = {"variants": variants, "groups": GROUPS, "face_error": res, "cp3d_mm": cp3d, "excess_mm": excess,
           "one_view_depth_mm": depths, "ear_px": ear_px, "auto_px": px}
    atomic_write_json(a.out / f"{a.name}.json", doc)
    atomic_write_text(a.out / f"{a.name}.md", report(doc))
    print(report(doc))
    return 0


def _within(res, v, limit=1.25):
    ok = [s for s, r in res.items() if "mean_mm" in r.get(v, {}) and "mean_mm" in r.get("clicked", {})]
    return sum(res[s][v]["mean_mm"] <= limit * res[s]["clicked"]["mean_mm"] for s in ok), len(ok)


def report(doc: dict) -> str:
    res, variants = doc["face_error"], doc["variants"]
    seeds = list(res)
    L = ["# Where the --auto face error comes from (benchmarks/bench_detect_oracle.py)", "",
         f"Seeds {', '.join(seeds)}. Measurement only (oracles read the ground truth). Face error (mm, mean, "
         "`facelift eval`) per variant (the module docstring says what each changes); `*`: the run's verdict is "
         "invalid; the ratio to `clicked` per subject, and how many subjects are within 1.25x.", "",
         "| seed | " + " | ".join(variants) + " |", "|---" * (len(variants) + 1) + "|"]
    for s in seeds:
        r = res[s]
        L.append(f"| {s} | " + " | ".join(
            (f"{r[v]['mean_mm']:.2f}" + ("" if r[v].get("valid") else "*")) if "mean_mm" in r.get(v, {}) else "failed"
            for v in variants) + " |")
    full = [s for s in seeds if all("mean_mm" in res[s].get(v, {}) for v in variants)]
    if full and "clicked" in variants:
        mean = {v: float(np.mean([res[s][v]["mean_mm"] for s in full])) for v in variants}
        ratio = {v: float(np.mean([res[s][v]["mean_mm"] / res[s]["clicked"]["mean_mm"] for s in full]))
                 for v in variants}
        L.append(f"| mean ({len(full)}) | " + " | ".join(f"{mean[v]:.3f}" for v in variants) + " |")
        L.append("| mean ratio to clicked | " + " | ".join(f"{ratio[v]:.2f}x" for v in variants) + " |")
        L.append("| within 1.25x | " + " | ".join("{} / {}".format(*_within(res, v)) for v in variants) + " |")
        if "auto" in mean and mean["auto"] > mean["clicked"]:
            gap = mean["auto"] - mean["clicked"]
            L.append("| share of the gap closed | " + " | ".join(
                f"{(mean['auto'] - mean[v]) / gap:+.0%}" if v not in ("clicked", "auto") else "" for v in variants)
                + " |")
    cp3d = doc.get("cp3d_mm", {})
    if cp3d:
        L += ["", "Mean 3D CP error (mm, over the CPs and seeds; given CPs at their given position), and per group:",
              "", "| variant | all | " + " | ".join(list(GROUPS) + ["inner"]) + " |",
              "|---" * (len(GROUPS) + 3) + "|"]
        for v in variants:
            if v not in cp3d:
                continue
            per = cp3d[v]
            allm = np.mean([np.mean([e for e, _ in per[s].values()]) for s in per])
            gm = [np.mean([per[s][c][0] for s in per for c in per[s] if group_of(c) == g]) for g in list(GROUPS) + ["inner"]]
            L.append(f"| {v} | {allm:.2f} | " + " | ".join(f"{x:.1f}" for x in gm) + " |")
    px = doc.get("auto_px", {})
    if px and "auto" in cp3d and "clicked" in cp3d:
        a3, c3 = cp3d["auto"], cp3d["clicked"]
        seeds3 = [s for s in a3 if s in c3 and s in px]
        cps = sorted({c for s in seeds3 for c in a3[s]}, key=lambda c: -np.mean([a3[s][c][0] for s in seeds3
                                                                               if c in a3[s]]))
        L += ["", "Per CP, `auto` against `clicked`: the 3D error (mm, mean over the seeds) as the pipeline places it, "
              "`auto`'s worst seed, its source per seed (t triangulated, o one view + hull, g given: the profile "
              "rule, p predicted) and its proposals' pixel error (mean over the photographs `--auto` proposes it "
              "in, then over the seeds; against the true projections); sorted by the `auto` 3D error:", "",
              "| CP | group | clicked mm | auto mm | auto worst | source | auto px |", "|---|---|---|---|---|---|---|"]
        for c in cps:
            e = [a3[s][c][0] for s in seeds3 if c in a3[s]]
            src = "".join({"one_view_hull": "o"}.get(a3[s][c][1], a3[s][c][1][:1]) for s in seeds3 if c in a3[s])
            pe = [px[s][c] for s in seeds3 if c in px[s]]
            L.append(f"| {c} | {group_of(c)} | {np.mean([c3[s][c][0] for s in seeds3 if c in c3[s]]):.1f} | "
                     f"{np.mean(e):.1f} | {np.max(e):.1f} | {src} | {np.mean(pe):.1f} |" if pe else
                     f"| {c} | {group_of(c)} | {np.mean([c3[s][c][0] for s in seeds3 if c in c3[s]]):.1f} | "
                     f"{np.mean(e):.1f} | {np.max(e):.1f} | {src} | - |")
    ex = doc.get("excess_mm", {})
    if ex:
        gs = list(GROUPS) + ["inner"]
        L += ["", "Where on the true face the --auto excess lies: the part of (auto - clicked) of the face's mean "
              "error (mm, area-weighted over the evaluated vertices) on the vertices whose nearest true CP is in each "
              "group; the last row: each group's share of the evaluated area:", "",
              "| seed | clicked | auto | " + " | ".join(gs) + " |", "|---" * (len(gs) + 3) + "|"]
        for s, e in ex.items():
            L.append(f"| {s} | {e['clicked']:.2f} | {e['auto']:.2f} | " + " | ".join(f"{e[g]:+.3f}" for g in gs) + " |")
        L.append("| mean | {:.2f} | {:.2f} | ".format(np.mean([e["clicked"] for e in ex.values()]),
                                                 np.mean([e["auto"] for e in ex.values()]))
                 + " | ".join(f"{np.mean([e[g] for e in ex.values()]):+.3f}" for g in gs) + " |")
        L.append("| area share | | | " + " | ".join(f"{np.mean([e['area'][g] for e in ex.values()]):.0%}" for g in gs)
                 + " |")
    ear = doc.get("ear_px", {})
    if ear:
        L += ["", "The ear CPs' proposals (pixels from the true projection, in the photographs `--auto` proposes them "
              "in) without (`no-ears`) and with the frontal outline's heights (`auto`); per seed, and the mean; "
              "in brackets the vertical part (v):", "",
              "| CP | " + " | ".join(ear) + " | mean |", "|---" * (len(ear) + 2) + "|"]
        for cp in EARS:
            rows = [r for s in ear for r in ear[s].get(cp, [])]
            if not rows:
                continue
            cells = ["; ".join(f"{r[1]:.1f} -> {r[2]:.1f}" for r in ear[s].get(cp, [])) or "-" for s in ear]
            L.append(f"| {cp} | " + " | ".join(cells) + f" | {np.mean([r[1] for r in rows]):.1f} -> "
                     f"{np.mean([r[2] for r in rows]):.1f} ({np.mean(np.abs([r[3] for r in rows])):.1f} -> "
                     f"{np.mean(np.abs([r[4] for r in rows])):.1f}) |")
    dep = doc.get("one_view_depth_mm", {})
    if dep:
        by: dict = {}
        for s, dd in dep.items():
            for n, (lt, lp, v) in dd.items():
                by.setdefault(n, []).append((lt, lp, v))
        L += ["", "CPs `--auto` leaves to one photograph: how far behind the visual hull's entry along the ray the "
              "true CP lies (its projection onto the ray; mean, sd) and where the pipeline places it (mean), mm; n seed-CP pairs, and the "
              "photographs (f frontal, l/r 30 degrees):", "",
              "| CP | n | true behind entry | sd | placed behind entry | photographs |", "|---|---|---|---|---|---|"]
        for n, rows in sorted(by.items(), key=lambda kv: kv[0]):
            t = np.array([r[0] for r in rows])
            pl = np.array([r[1] for r in rows])
            code = "".join({"face_front": "f"}.get(r[2], r[2][5]) for r in rows)
            L.append(f"| {n} | {len(rows)} | {np.nanmean(t):.1f} | {np.nanstd(t):.1f} | {np.nanmean(pl):.1f} | {code} |")
    return "\n".join(L) + "\n"


if __name__ == "__main__":
    sys.exit(main())
