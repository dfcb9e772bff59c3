"""Where the mask's error is, by the nearest CP (issue 11, "closer between the CPs": measure first).

    .venv/bin/python benchmarks/bench_mask_where.py CASES [--seeds 1-10]

For each ``CASES/seedNNN`` (``facelift synth`` cases made with the built-in template), the
default surgery; every skin vertex of the true face region (the template's mask carried onto
the true mesh, inner pockets excluded, all vertices whether a photograph sees them or not) is
measured against the result (point to surface, mm), weighted by its area (a third of its
faces'), and attributed to the nearest template CP (left and right merged).  Prints the
share of the face, the mean error and the share of all the error per CP neighbourhood.
"""
import numpy as np
from facelift.io.case import load_case
from facelift.surgery.pipeline import run
from facelift.evaluation.bench import load_ground_truth
from facelift.evaluation.evaluate import true_face_region, surface_distance
from facelift.geometry.mesh import face_areas
from facelift.surgery.template import load_template
t = load_template("makehuman")
from facelift.capture import makehuman as mh
skin = np.zeros(mh.N_VERTICES, bool); skin[np.unique(mh.load_base().quads[mh.head_quads(with_cavities=False)])] = True
acc = {}
import argparse
ap = argparse.ArgumentParser()
ap.add_argument("cases")
ap.add_argument("--seeds", default="1-10")
args = ap.parse_args()
lo, hi = (int(x) for x in args.seeds.split("-"))
for seed in range(lo, hi + 1):
    d = f"{args.cases}/seed{seed:03d}"
    case = load_case(d); gt = load_ground_truth(d, case)
    res = run(case)
    region = true_face_region(t, gt.V, gt.F)
    used = np.unique(gt.F[region]); used = used[skin[used]]
    err = surface_distance(gt.V[used], res.mesh.V, res.mesh.F) * 1000
    # vertex area weights
    A = face_areas(gt.V, gt.F[region]); w = np.zeros(len(gt.V)); np.add.at(w, gt.F[region].ravel(), np.repeat(A/3, 3))
    # nearest template CP (on the template, through source_vertex)
    inv = np.full(len(gt.V), -1); inv[t.source_vertex] = np.arange(len(t.source_vertex))
    TV = t.mesh.V[inv[used]]
    C = t.cp_positions()
    near = np.argmin(((TV[:, None] - C[None]) ** 2).sum(-1), 1)
    for k in range(t.n_cps):
        m = near == k
        n = t.cp_names[k][:-2] if t.cp_names[k][-2:] in ("_l", "_r") else t.cp_names[k]
        a = acc.setdefault(n, [0.0, 0.0])
        a[0] += w[used][m].sum(); a[1] += (w[used][m] * err[m]).sum()
    print(seed, "done", flush=True)
tot = sum(a[0] for a in acc.values()); toterr = sum(a[1] for a in acc.values())
rows = sorted(acc.items(), key=lambda kv: -kv[1][1])
print("| nearest CP (l+r merged) | share of the face (area) | mean error (mm) | share of the error |")
print("|---|---:|---:|---:|")
for n, (a, e) in rows:
    print(f"| `{n}` | {a/tot*100:.1f} % | {e/a:.2f} | {e/toterr*100:.1f} % |")
