"""The throat, chin_under, neck, chin and jaw regions by stage on one capture (issue 11; throat_s13.md).

    .venv/bin/python benchmarks/throat_diagnose.py CASE_DIR [variants...] [--dump DIR]

Per variant (VARIANTS: run() keywords): face mean / p95, and per region the mean error, the mean signed error
(> 0: the result outside the truth) and the share outside; the nearest result face kind in throat and
chin_under; the CPs' 3D errors.  The input (visual hull) first.  --dump writes each result for throat_heatmap.py.
"""
import json
import sys
import time
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
import bench_accuracy_raw as B  # noqa

VARIANTS = {
    "pyramids": {"deform": "pyramids"},
    "hull_nosil": {"silhouette": False, "stereo": False, "deform_options": {"looseness": None}},
    "hull_nosil_loose": {"silhouette": False, "stereo": False},
    "nostereo": {"stereo": False},
    "noloose": {"deform_options": {"looseness": None}},
    "nofuse": {"deform_options": {"looseness_fuse": 0.0}},
    "default": {},
    "s12": {"deform_options": {"chin_fuse": 0.0}},
    "s13": {},
}
REG = ("throat", "chin_under", "neck", "chin", "jaw")


def main():
    d = Path(sys.argv[1])
    argv = sys.argv[2:]
    dump = None
    if "--dump" in argv:
        i = argv.index("--dump")
        dump = Path(argv[i + 1])
        argv = argv[:i] + argv[i + 2:]
    names = argv or list(VARIANTS)
    import igl
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.evaluation.tail import signed_errors
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    P, near, Nt = B.face_samples(case, gt, normals=True)
    groups = np.array([B._base(n) for n in T.cp_names])[near]
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())
    truth = truth.get("points", truth)
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    H = case.body
    eh = surface_distance(P, H.V, H.F) * 1000
    sh = signed_errors(P, Nt, H.V, H.F) * 1000
    rows = {"input": (eh, sh, None, None)}
    for k in names:
        t0 = time.process_time()
        res = pl.run(case, **VARIANTS[k])
        e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
        s = signed_errors(P, Nt, res.mesh.V, res.mesh.F) * 1000
        _, face, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(res.mesh.V),
                                                     np.ascontiguousarray(res.mesh.F, dtype=np.int64))
        kind = np.asarray(res.face_kind)[face]
        rows[k] = (e, s, kind, res)
        print(f"# {k}: {time.process_time() - t0:.1f} s cpu, valid {res.ok}", flush=True)
        if dump is not None:
            dump.mkdir(parents=True, exist_ok=True)
            np.savez_compressed(dump / f"{d.name}_{k}.npz", P=P, N=Nt, e=e, es=s, groups=groups, kind=kind,
                                V=res.mesh.V, F=res.mesh.F, face_kind=np.asarray(res.face_kind),
                                cp_xyz=res.cp_xyz, cp_true=X_true, eh=eh, sh=sh)
    print(f"## {d.name}")
    print("| variant | face mean | p95 | " + " | ".join(f"{r} mean / signed / out% " for r in REG) + "|")
    for k, (e, s, kind, res) in rows.items():
        cells = []
        for r in REG:
            m = groups == r
            cells.append(f"{e[m].mean():.2f} / {s[m].mean():+.2f} / {100 * (s[m] > 0).mean():.0f}")
        print(f"| {k} | {e.mean():.3f} | {np.percentile(e, 95):.2f} | " + " | ".join(cells) + " |")
    # kinds in the throat region for the default
    for k, (e, s, kind, res) in rows.items():
        if kind is None:
            continue
        out = []
        for r in ("throat", "chin_under"):
            m = groups == r
            for kk, nm in enumerate(("body", "mask", "bridge", "fill")):
                mm = m & (kind == kk)
                if mm.any():
                    out.append(f"{r}:{nm} {100 * mm.sum() / m.sum():.0f}% {e[mm].mean():.2f}/{s[mm].mean():+.2f}")
        print(f"{k} kinds: " + "; ".join(out))
    res = rows[names[-1]][3]
    src = res.report["cp_sources"]
    err = np.linalg.norm(res.cp_xyz - X_true, axis=1) * 1000
    for n in ("throat", "chin_under", "chin", "neck_l", "neck_r", "jaw_l", "jaw_r"):
        i = T.cp_names.index(n)
        print(f"cp {n}: {src[n]['source']} ext={bool(T.cp_external[i])} err {err[i]:.2f} mm")


if __name__ == "__main__":
    main()
