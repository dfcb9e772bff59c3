"""One-view CPs on grazing rays: where their depth error comes from, and what each depth rule would give (issue 11).

Usage: ``PYTHONPATH=src python benchmarks/bench_one_view3.py [--json OUT] CASE_DIR ...`` (synthesised captures with
``ground_truth/cps.json``, e.g. ``bench_accuracy_raw.py --tuning``'s ``t10?`` folders).

Per CP clicked in one photograph (the seam CPs marked ``*``): its 3D error split along its click's ray and across it,
the sigma ``place_cps`` claims (with the stand-off taken as exact, as before, and with its own sd,
:func:`facelift.surgery.triangulate.standoff_sd`), the angle between its ray and the hull's normal where the ray enters the hull, which
rule placed it (``prediction``: the template's; ``entry+standoff``: the hull's bound), the truth's depth
inside the hull, the looseness the photographs read on the hull's outline near it
(:func:`facelift.surgery.pipeline._hull_looseness`, :func:`facelift.surgery.deform.local_looseness`), the error of
the re-read (:func:`facelift.surgery.pipeline._reread_depths`), and the along-ray error of candidate rules:
``lev``, the ray's first point as deep inside the hull as the read looseness
(:func:`facelift.surgery.triangulate.level_depth`), with its honest sigma (:func:`facelift.surgery.triangulate.level_sigma`).
Only triangulation, the readings and the re-read's first pass run (seconds per capture), no surgery.  Prints a
markdown table (mm, degrees; along the ray > 0: behind the truth, away from the camera) and summaries: the rules'
along-ray errors and how well each sigma describes the error (RMS of error / sigma, counts beyond 2 and 3 sigma).
"""
from __future__ import annotations

import json
import sys
import warnings
from pathlib import Path

import numpy as np


def attribute(d: Path) -> list[dict]:
    from facelift.io.case import load_case
    from facelift.surgery import deform as deform_mod
    from facelift.surgery import pipeline as P
    from facelift.surgery import triangulate as tr

    case = load_case(d / "case.json")
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
    Xt = np.array([truth[n] for n in T.cp_names]) * case.scale
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tri, cp, cp2, rep = P.reread_cps(case)
    one = P._one_view(case, T, tri)
    if len(one) == 0:
        return []
    names = [T.cp_names[i] for i in one]
    views = tuple(sorted(case.points_2d))
    O, D, J = tr.click_rays(case.cameras, case.points_2d, names, views)
    hull = case.body
    entry, exit_ = tr.hull_intervals(tr.ray_mesh_hits(O, D, hull.V, hull.F))
    E = O + np.nan_to_num(entry)[:, None] * D
    (_, _, N), (S_t, _, _) = tr._hull_query(hull, E, Xt[one])
    cos = np.abs(np.einsum("ij,ij->i", N, D)) / np.maximum(np.linalg.norm(N, axis=1), 1e-300)
    src = {r["cp"]: r for r in tri.table()}
    A, L, _ = P._hull_looseness(case, cp, P._photo_reader())
    anchors = np.array([src[n]["source"] == "triangulated" for n in T.cp_names])
    S_a = tr._hull_query(hull, cp[anchors])[0][0]
    offset = deform_mod.hull_offset_from_cps(cp[anchors], hull.V, hull.F, tol=1e-6, depths=S_a)
    Lr = deform_mod.local_looseness(cp[one], A, np.clip(L, 0, None), width=0.02, prior=offset, prior_weight=1.0)
    (_, _, N_e), = tr._hull_query(hull, O + np.nan_to_num(entry)[:, None] * D)
    off_cp = tr._hull_offset("auto", cp[anchors], hull, depths=S_a)  # place_cps' offset (the anchors' first quartile)
    standoff = tr.hull_standoff(O, D, entry, exit_, hull, off_cp, normals=N_e[np.isfinite(entry)])
    # the same placement with the offset given (not "auto"): the sd as claimed before the bound's own sd (standoff_sd)
    exact = tr.place_cps(case.cameras, case.points_2d, [n for n in T.cp_names if n not in case.points_3d],
                         T.cp_positions(), hull, given=case.points_3d, template_names=T.cp_names, hull_offset=off_cp)
    sig_exact = dict(zip(exact.names, exact.sigma_mm))
    prof = tr.ray_depth_profile(O, D, entry, exit_, hull)
    lev = tr.level_depth(prof, Lr)
    sig_lev = tr.level_sigma(prof, Lr, 0.5 * Lr)
    rows = []
    for k, i in enumerate(one):
        n = T.cp_names[i]
        lam_t = float(D[k] @ (Xt[i] - O[k]))
        along0 = float(D[k] @ (cp[i] - O[k])) - lam_t
        across = float(np.linalg.norm((Xt[i] - O[k]) - lam_t * D[k]))
        along1 = float(D[k] @ (cp2[i] - O[k])) - lam_t
        lam0 = float(D[k] @ (cp[i] - O[k]))
        rule = ("entry+standoff" if np.isfinite(entry[k]) and abs(lam0 - entry[k] - standoff[k]) < 1e-7 else
                "prediction")
        rows.append({"capture": d.name, "cp": n, "seam": bool(T.cp_external[i]), "view": views[J[k]],
                     "sigma_mm": src[n]["sigma_mm"], "incidence_deg": float(np.degrees(np.arccos(np.clip(cos[k], 0, 1)))),
                     "sigma_exact_bound_mm": sig_exact[n], "rule": rule,
                     "entry_to_truth_mm": 1e3 * (lam_t - entry[k]), "truth_inside_mm": -1e3 * float(S_t[k]),
                     "read_looseness_mm": 1e3 * float(Lr[k]), "offset_mm": 1e3 * offset,
                     "slab_mm": 1e3 * float(exit_[k] - entry[k]),
                     "along_mm": 1e3 * along0, "across_mm": 1e3 * across, "reread_along_mm": 1e3 * along1,
                     "level_along_mm": 1e3 * float(lev[k] - lam_t), "level_sigma_mm": 1e3 * float(sig_lev[k]),
                     "max_inside_mm": 1e3 * float(np.nanmax(prof[1][k])) if np.isfinite(prof[1][k]).any() else np.nan})
    return rows


def main(argv):
    out = None
    if "--json" in argv:
        i = argv.index("--json")
        out = Path(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    rows = []
    for d in map(Path, argv):
        rows += attribute(d)
    cols = ["capture", "cp", "view", "incidence_deg", "sigma_exact_bound_mm", "sigma_mm", "rule", "along_mm", "across_mm", "reread_along_mm",
            "entry_to_truth_mm", "truth_inside_mm", "read_looseness_mm", "max_inside_mm", "level_along_mm",
            "level_sigma_mm"]
    print("| " + " | ".join(cols) + " |")
    print("|---|---|---|" + "---:|" * (len(cols) - 3))
    for r in rows:
        cells = [r["capture"], r["cp"] + ("*" if r["seam"] else ""), r["view"]]
        cells += [r[c] if isinstance(r[c], str) else f"{r[c]:.1f}" for c in cols[3:]]
        print("| " + " | ".join(cells) + " |")
    for seam in (False, True):
        s = [r for r in rows if r["seam"] == seam]
        if not s:
            continue
        for k in ("along_mm", "reread_along_mm", "level_along_mm"):
            a = np.abs([r[k] for r in s])
            print(f"{'seam' if seam else 'inner'} {k}: median |.| {np.median(a):.2f}, mean {a.mean():.2f}, max {a.max():.2f} (n={len(s)})")
    e = np.array([r["along_mm"] for r in rows])
    for k in ("sigma_exact_bound_mm", "sigma_mm"):
        z = e / np.array([r[k] for r in rows])
        print(f"{k}: RMS of along-ray error / sigma {np.sqrt(np.mean(z ** 2)):.2f}, |z| > 2: "
              f"{int(np.sum(np.abs(z) > 2))} of {len(z)}, |z| > 3: {int(np.sum(np.abs(z) > 3))}")
    if out is not None:
        out.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
