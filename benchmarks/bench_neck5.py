"""The neck region, CP by CP: where its error comes from and what the photographs say there (issue 11, h-neck5).

    .venv/bin/python benchmarks/bench_neck5.py CAPTURE_DIR... [--out DIR] [--name neck5_attr]

For each capture (a folder with ``case.json`` and ``ground_truth/``; the ground truth only measures) and each
CP clicked in one photograph (``one_view_hull``), the default pipeline's stages up to ``reread``
(:func:`facelift.surgery.pipeline.reread_cps`' path) and the error of the CP's depth along its click's ray
(> 0: behind the truth, seen from the camera) with main's rule and with the alternatives measured in
``benchmarks/results/neck5.md``:

* ``level_offset``: the first point of the ray as deep inside the hull as the CP-wide looseness (the anchors'
  first quartile, :func:`facelift.surgery.triangulate.level_depth`);
* ``level_local``: ... as deep as the looseness read on the hull's outline near the CP
  (:func:`facelift.surgery.deform.local_looseness`, 20 mm kernel);
* ``deeper_local``: main's depth, but no nearer than the stand-off the local looseness asks at the ray's entry
  (:func:`facelift.surgery.triangulate.hull_standoff` with it instead of the CP-wide one).

Then the default run and, for the samples of the true face nearest ``neck_l`` / ``neck_r`` / ``throat``: mean and
signed error (> 0: the result outside the truth), the share nearest the mask / fill / body, the true and the
result's depth inside the hull (medians), and which photographs see the true CP (cosine of the view to the true
normal; hidden: -).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

REGIONS = ("neck_l", "neck_r", "throat")


def _truth_cps(d: Path, names, scale) -> np.ndarray:
    doc = json.loads((d / "ground_truth" / "cps.json").read_text())
    doc = doc.get("points", doc)  # trial 12's generator writes the names at the top
    return np.array([doc[n] for n in names], dtype=float) * scale


def one_capture(d: Path) -> dict:
    import igl

    from bench_accuracy_raw import face_samples
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.evaluation.tail import signed_errors, view_cosines, visible_per_camera
    from facelift.io.case import load_case
    from facelift.surgery import deform as dm, pipeline as pl
    from facelift.surgery.triangulate import (click_rays, hull_intervals, hull_standoff, level_depth,
                                              ray_depth_profile, ray_mesh_hits, _hull_offset)

    case = load_case(d / "case.json")
    T = case.template
    gt = load_ground_truth(d, case)
    Xt = _truth_cps(d, T.cp_names, case.scale)
    H, HF = np.asarray(case.body.V, float), np.asarray(case.body.F, np.int64)
    # the stages up to reread, as run() does them with its defaults
    tri, cp = pl._triangulate(case)
    placed = pl._place(T, cp, case.up)
    ref = pl._refine(case.body, cp, placed, max_levels=3, scheme=pl.REFINE_SCHEME)
    part, _ = pl._head_part(ref, cp, placed.up)
    loose, _ = pl._with_looseness(case, cp, placed, None, pl._photo_reader())
    opts = dict(seam="pull", seam_radius=0.75, deform="pyramids_hull", deform_options=loose, silhouette=True,
                silhouette_options=None, stereo=True, stereo_options=None, photos=None)
    cp2, _ = pl._reread_depths(case, T, tri, cp, placed, ref, part, opts)
    one = pl._one_view(case, T, tri)
    names = [T.cp_names[i] for i in one]
    cps = {}
    if len(one):
        O, D, J = click_rays(case.cameras, case.points_2d, names, tuple(sorted(case.points_2d)))
        entry, exit_ = hull_intervals(ray_mesh_hits(O, D, H, HF))
        anchors = np.array([cp[T.cp_names.index(n)] for n, s in zip(tri.names, tri.source) if s == "triangulated"])
        off = _hull_offset("auto", anchors, case.body)
        A, L = loose["looseness"]
        L = np.clip(L, 0.0, None)
        lam_t = np.einsum("ij,ij->i", Xt[one] - O, D)
        lam = np.einsum("ij,ij->i", cp2[one] - O, D)
        prof = ray_depth_profile(O, D, entry, exit_, case.body)
        L_cp = dm.local_looseness(cp2[one], A, L, width=0.02, prior=off, prior_weight=1.0)
        L_en = dm.local_looseness(O + entry[:, None] * D, A, L, width=0.02, prior=off, prior_weight=1.0)
        rules = {"main": lam, "level_offset": level_depth(prof, np.full(len(one), off)),
                 "level_local": level_depth(prof, L_cp),
                 "deeper_local": np.maximum(lam, entry + hull_standoff(O, D, entry, exit_, case.body, L_en))}
        for k, n in enumerate(names):
            cps[n] = {"external": bool(T.cp_external[one[k]]), "behind_entry_mm": 1e3 * (lam_t[k] - entry[k]),
                      "error_3d_mm": 1e3 * float(np.linalg.norm(cp2[one[k]] - Xt[one[k]])),
                      **{r: 1e3 * float(v[k] - lam_t[k]) for r, v in rules.items()}}
    res = pl.run(case)
    P, near, Nt = face_samples(case, gt, normals=True)
    e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
    es = signed_errors(P, Nt, res.mesh.V, res.mesh.F) * 1000
    _, face, Q = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(res.mesh.V),
                                                 np.ascontiguousarray(res.mesh.F, dtype=np.int64))
    kinds = {v: k for k, v in pl.FACE_KIND.items()}
    kind = np.array([kinds[int(k)] for k in np.asarray(res.face_kind)[face]])
    cams = list(case.cameras.values())
    ri = [T.cp_names.index(n) for n in REGIONS]
    _, fi, _ = igl.point_mesh_squared_distance(Xt[ri], gt.V, np.asarray(gt.F, np.int64))
    Fn = gt.F[fi]
    Ncp = np.cross(gt.V[Fn[:, 1]] - gt.V[Fn[:, 0]], gt.V[Fn[:, 2]] - gt.V[Fn[:, 0]])
    Ncp /= np.linalg.norm(Ncp, axis=1, keepdims=True)
    seen = visible_per_camera(Xt[ri], gt.V, gt.F, cams, tol=1e-3 * gt.bbox_diagonal())
    cos = view_cosines(Xt[ri], Ncp, np.array([c.center for c in cams]), seen)
    regions = {}
    for j, (n, i) in enumerate(zip(REGIONS, ri)):
        m = near == i
        if not m.any():
            continue
        st = -igl.signed_distance(P[m], H, HF)[0]
        sr = -igl.signed_distance(Q[m], H, HF)[0]
        regions[n] = {"mean_mm": float(e[m].mean()), "signed_mm": float(es[m].mean()),
                      "kind": {k: float(np.mean(kind[m] == k)) for k in ("mask", "fill", "body")},
                      "truth_depth_mm": 1e3 * float(np.median(st)), "result_depth_mm": 1e3 * float(np.median(sr)),
                      "source": dict(zip(tri.names, tri.source)).get(n, "given"),
                      "clicked_in": [v for v in sorted(case.points_2d) if n in case.points_2d[v]],
                      "seen_cos": {c.name: (round(float(cos[j, k]), 2) if seen[j, k] else None) for k, c in enumerate(cams)}}
    return {"mean_mm": float(e.mean()), "p95_mm": float(np.percentile(e, 95)), "cps": cps, "regions": regions}


def tables(doc: dict) -> str:
    L = ["# The neck region, CP by CP (`benchmarks/bench_neck5.py`)", "",
         "## One-view CPs' depth along their ray (mm, > 0: behind the truth)", "",
         "| capture | CP | truth behind the hull's entry | 3D error (main) | main | level_offset | level_local | deeper_local |",
         "|---|---|---:|---:|---:|---:|---:|---:|"]
    agg: dict = {}
    for cap, r in doc.items():
        for n, c in r["cps"].items():
            L.append(f"| {cap} | {n} | {c['behind_entry_mm']:.1f} | {c['error_3d_mm']:.2f} | {c['main']:+.2f} | "
                     f"{c['level_offset']:+.2f} | {c['level_local']:+.2f} | {c['deeper_local']:+.2f} |")
            for g in ("all", "neck" if n.startswith("neck") else None):
                if g:
                    for k in ("main", "level_offset", "level_local", "deeper_local"):
                        agg.setdefault((g, k), []).append(abs(c[k]))
    L += ["", "| mean abs (mm) | main | level_offset | level_local | deeper_local |", "|---|---:|---:|---:|---:|"]
    for g in ("neck", "all"):
        if (g, "main") in agg:
            L.append(f"| {g} ({len(agg[(g, 'main')])}) | " + " | ".join(
                f"{np.nanmean(agg[(g, k)]):.2f}" for k in ("main", "level_offset", "level_local", "deeper_local")) + " |")
    L += ["", "## The regions (default run)", "",
          "| capture | region | mean | signed | mask / fill / body | truth / result depth in the hull | CP source | clicked in | seen (cos) |",
          "|---|---|---:|---:|---|---|---|---|---|"]
    for cap, r in doc.items():
        for n, g in r["regions"].items():
            k = g["kind"]
            L.append(f"| {cap} | {n} | {g['mean_mm']:.2f} | {g['signed_mm']:+.2f} | "
                     f"{100 * k['mask']:.0f} / {100 * k['fill']:.0f} / {100 * k['body']:.0f} % | "
                     f"{g['truth_depth_mm']:.2f} / {g['result_depth_mm']:.2f} | {g['source']} | "
                     f"{', '.join(g['clicked_in'])} | "
                     + ", ".join(f"{v}: {'-' if c is None else c}" for v, c in g["seen_cos"].items()) + " |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("captures", nargs="+", type=Path)
    ap.add_argument("--out", type=Path, default=ROOT / "benchmarks" / "results")
    ap.add_argument("--name", default="neck5_attr")
    a = ap.parse_args(argv)
    from facelift.io.atomic import atomic_write_text

    doc = {}
    for d in a.captures:
        doc[d.name] = one_capture(d)
        print(d.name, f"{doc[d.name]['mean_mm']:.3f} / {doc[d.name]['p95_mm']:.2f} mm", flush=True)
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_text(a.out / f"{a.name}.json", json.dumps(doc, indent=1))
    atomic_write_text(a.out / f"{a.name}.md", tables(doc))
    print(tables(doc))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
