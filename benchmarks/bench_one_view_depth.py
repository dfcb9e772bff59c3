"""One-view CPs' 3D error against the truth: bound at the hull's entry, entry + stand-off, and re-read (issue 9, 11).

Usage: ``PYTHONPATH=src python benchmarks/bench_one_view_depth.py [--reread] CASE_DIR ...`` (synthesised captures:
each folder holds ``case.json`` and ``ground_truth/cps.json``, e.g. ``bench_accuracy_raw.py --tuning``'s
``benchmarks/work/cases_raw/t10?`` or ``bench_robustness.py``'s ``benchmarks/work/robustness/configs/*``).
Prints a markdown table: per capture, the one-view CPs' error with ``place_cps(hull_offset=0)`` (the hull alone)
and with the default ``hull_offset="auto"`` (:func:`facelift.surgery.triangulate.hull_standoff`), how many lie in
front of the truth along their ray (towards the camera), and how many the bound decides. Only triangulation runs
(seconds per capture), no surgery.  ``--reread``: a column more, the CPs after the default's re-read from a first
pass of the photo stages (:func:`facelift.surgery.pipeline._reread_depths`: the deformation, the silhouette fit
and one stereo search; a few seconds per capture), inner and seam CPs apart.
"""
import json, sys
from pathlib import Path
import numpy as np
from facelift.io.case import load_case
from facelift.surgery.triangulate import place_cps, _click_rays, hull_intervals, ray_mesh_hits, _hull_offset


def reread(case):
    """``(one, cp, cp2)``: the one-view CPs (template indices) and all CPs before / after the default's re-read."""
    import warnings

    from facelift.surgery import pipeline as P

    T = case.template
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        tri, cp, cp2, _ = P.reread_cps(case)
    return P._one_view(case, T, tri), cp, cp2


def main(argv):
    want_reread = "--reread" in argv
    dirs = [a for a in argv if a != "--reread"]
    extra = " | re-read: inner / seam median / mean mm |" if want_reread else " |"
    print("| capture | one-view CPs | offset mm | median / mean / max mm before | after | in front of the truth before / "
          "after | on the hull's entry (before) / moved by the stand-off (after)" + extra)
    print("|---|---:|---:|---|---|---|---|" + ("---|" if want_reread else ""))
    ALL = {0: [], "auto": []}
    RR = {False: [], True: []}
    for d in map(Path, dirs):
        case = load_case(d / "case.json")
        T = case.template
        truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
        names = [n for n in T.cp_names if n not in case.points_3d]
        Xt = np.array([truth[n] for n in names]) * case.scale
        res = {}
        for ho in (0.0, "auto"):
            tri = place_cps(case.cameras, case.points_2d, names, T.cp_positions(), case.body, given=case.points_3d,
                            template_names=T.cp_names, hull_offset=ho)
            one = np.array([s == "one_view_hull" for s in tri.source])
            views = tuple(sorted(case.points_2d))
            on = [n for n, o in zip(names, one) if o]
            O, D, _ = _click_rays(case.cameras, case.points_2d, on, views)
            entry, _ = hull_intervals(ray_mesh_hits(O, D, case.body.V, case.body.F))
            lam = np.einsum("ij,ij->i", tri.X[one] - O, D); lamt = np.einsum("ij,ij->i", Xt[one] - O, D)
            e = 1e3 * np.linalg.norm(tri.X[one] - Xt[one], axis=1)
            anchors = tri.X[~one & np.array([s == "triangulated" for s in tri.source])]
            res[ho] = (e, int((lam < lamt).sum()), lam, entry, 1e3 * _hull_offset("auto", anchors, case.body))
            ALL[0 if ho == 0.0 else "auto"].append(e)
        (e0, f0, l0, en, off), (e1, f1, l1, _, _) = res[0.0], res["auto"]
        n = len(e0)
        if n == 0:
            print(f"| {d.name} | 0 | | | | | |" + (" |" if want_reread else ""))
            continue
        cell = ""
        if want_reread:
            idx, _, cp2 = reread(case)
            Xa = np.array([truth[n] for n in T.cp_names]) * case.scale
            ext = np.asarray(T.cp_external)[idx]
            e2 = 1e3 * np.linalg.norm(cp2[idx] - Xa[idx], axis=1)
            RR[False].append(e2[~ext]); RR[True].append(e2[ext])
            cell = " " + " ; ".join(f"{np.median(e2[m]):.2f} / {e2[m].mean():.2f}" if m.any() else "-"
                                    for m in (~ext, ext)) + " |"
        b0 = int(np.sum(np.abs(l0 - en) < 1e-7))
        print(f"| {d.name} | {n} | {off:.1f} | {np.median(e0):.2f} / {e0.mean():.2f} / {e0.max():.2f} | "
              f"{np.median(e1):.2f} / {e1.mean():.2f} / {e1.max():.2f} | {f0} / {f1} | {b0} / "
              f"{int(np.sum(np.abs(l1 - l0) > 1e-9))} |" + cell)
    a0, a1 = np.concatenate(ALL[0]), np.concatenate(ALL["auto"])
    cell = ""
    if want_reread and RR[False]:
        i, x = np.concatenate(RR[False]), np.concatenate(RR[True])
        cell = f" **{np.median(i):.2f} / {i.mean():.2f} ; {np.median(x):.2f} / {x.mean():.2f}** |"
    print(f"| **all** | {len(a0)} | | **{np.median(a0):.2f} / {a0.mean():.2f} / {a0.max():.2f}** | "
          f"**{np.median(a1):.2f} / {a1.mean():.2f} / {a1.max():.2f}** | | |" + cell)


if __name__ == "__main__":
    main(sys.argv[1:])
