"""Where a synthetic capture's face error comes from: by region, by CP source, inside or outside.

    PYTHONPATH=src .venv/bin/python benchmarks/diagnose_capture.py CASE_DIR [--true-cps SOURCE|all] [--tolerance T]

``CASE_DIR`` holds ``case.json`` and ``ground_truth/`` (``facelift synth`` or a
``bench_robustness.py`` configuration under ``--work``/configs).  Prints the subdivision
summary, the mean face error of the result and of the input hull (the samples of
:func:`facelift.evaluation.evaluate.face_errors`), per region (each true-face sample
attributed to the nearest template CP, left and right merged, as in
``bench_accuracy_raw.py``) the unsigned error and the signed one (libigl's signed
distance of the true sample to the result / to the hull: positive = the truth lies
outside, i.e. the result is sunk in there), and each CP's 3D error with its source.

Diagnostic oracles (never a result): ``--true-cps one_view_hull`` replaces the CPs of that
source by the true ones before the surgery (``all``: every CP), so that the error left is
the deformation's, not the CPs'; ``--tolerance`` overrides
:func:`facelift.surgery.subdivide.refine_region`'s stop tolerance (default 1.2).
"""

from __future__ import annotations

import argparse
import functools
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    import bench_accuracy_raw as B
    import igl

    from facelift.evaluation.bench import error_by_kind, load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.io.case import load_case
    from facelift.surgery import pipeline, subdivide

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case_dir")
    ap.add_argument("--true-cps", default=None, help="oracle: replace CPs of this source (or 'all') by the truth")
    ap.add_argument("--tolerance", type=float, default=None, help="refine_region's stop tolerance (oracle)")
    ap.add_argument("--deform-options", default=None, metavar="JSON", help='the deformer\'s keywords, e.g. \'{"outward": true}\'')
    a = ap.parse_args(argv)
    d = Path(a.case_dir)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    if a.tolerance is not None:
        subdivide.refine_region = functools.partial(subdivide.refine_region, tolerance=a.tolerance)
    if a.true_cps:
        orig = pipeline._triangulate

        def oracle(c):
            tri, cp = orig(c)
            cp = cp.copy()
            for i, s in enumerate(tri.source):
                if a.true_cps == "all" or s == a.true_cps:
                    cp[i] = X_true[i]
            return tri, cp

        pipeline._triangulate = oracle
    P, near = B.face_samples(case, gt)
    res = pipeline.run(case, deform_options=json.loads(a.deform_options) if a.deform_options else None)
    R, H = res.mesh, case.body
    e = surface_distance(P, R.V, R.F) * 1000
    ei = surface_distance(P, H.V, H.F) * 1000
    sR = igl.signed_distance(P, R.V.astype(np.float64), R.F.astype(np.int64))[0] * 1000
    sH = igl.signed_distance(P, H.V.astype(np.float64), H.F.astype(np.int64))[0] * 1000
    print(f"valid {res.ok}; subdivision {res.report['counts']['subdivision']}")
    print(f"face mean {e.mean():.3f} mm, input {ei.mean():.3f} mm, ratio {e.mean() / ei.mean():.3f}")
    print("| region | share | result mm | signed | input mm | signed |\n|---|---|---|---|---|---|")
    groups = [B._base(n) for n in T.cp_names]
    for g in dict.fromkeys(groups):
        m = np.isin(near, [i for i, n in enumerate(groups) if n == g])
        if m.any():
            print(f"| {g} | {m.mean():.2f} | {e[m].mean():.2f} | {sR[m].mean():+.2f} | {ei[m].mean():.2f} | "
                  f"{sH[m].mean():+.2f} |")
    src = res.report["cp_sources"]
    err = np.linalg.norm(res.cp_xyz - X_true, axis=1) * 1000
    for s in dict.fromkeys(src[n]["source"] for n in T.cp_names):
        k = [i for i, n in enumerate(T.cp_names) if src[n]["source"] == s]
        print(f"CPs {s}: {len(k)}, 3D error mean {err[k].mean():.2f} mm, max {err[k].max():.2f} mm "
              f"({T.cp_names[k[int(np.argmax(err[k]))]]})")
    print("by kind", json.dumps(error_by_kind(case, gt, res)))
    return 0


if __name__ == "__main__":
    sys.exit(main())
