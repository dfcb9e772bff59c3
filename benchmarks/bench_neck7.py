"""The neck strip against the true skin, with and without the band (issue 11, h-neck7): for each capture and variant
the face mean / p95 and the neck / throat regions, and for ``neck_l`` / ``neck_r`` where the result lies and what the
hull's looseness readings say there.

    .venv/bin/python benchmarks/bench_neck7.py VARIANTS CAPTURE_DIR... > rows.jsonl

``VARIANTS``: comma-separated keys of :data:`VARIANTS` (``main`` = session 10's default, ``default`` = today's).  A capture is a folder with
``case.json`` and ``ground_truth/`` (the ground truth only measures).  One JSON row per capture (stdout).  Per neck
side (the samples of the true face nearest the CP, as :mod:`bench_neck5`): mean and signed error (> 0: the result
outside the person), the true and the result's median depth inside the hull, the band's reading at the true
samples (``reading_mm``: :func:`facelift.surgery.deform.local_looseness` of the pipeline's readings, 20 mm kernel,
prior the CP-wide offset; ``support``: the kernel's summed weight, against the prior's 1), and per photograph the
readings within :data:`NEAR` of the true CP (count, median mm).  ``cp``: the CP's source and its depth in the hull
against the truth's (> 0: deeper).  Results: benchmarks/results/neck7.md.
"""

from __future__ import annotations

import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

from bench_neck6 import VARIANTS as _V6  # noqa: E402

#: key -> ``deform_options`` (bench_neck6's, plus this session's).  ``main``: session 10's default (the band at the
#: reading, no fusion: ``looseness_fuse`` 0); ``default``: the pipeline's own (since neck7 the fused band, ``fuse5_c05``)
VARIANTS = dict(_V6)
VARIANTS.update({
    "main": {"looseness_fuse": 0.0},
    "default": None,
    "tcdm20": {**_V6["tcd25"], "looseness_measured_radius": 0.02},
    "tcdm30": {**_V6["tcd25"], "looseness_measured_radius": 0.03},
    "tcd25_c05": {**_V6["tcd25"], "looseness_concave": 0.5},
    "fuse5": {"looseness_fuse": 0.5, "looseness_concave": 1.0, "looseness_two_sided_max": 0.012,
              "looseness_two_sided_drop": 0.025},
    "fuse5_nc": {"looseness_fuse": 0.5, "looseness_two_sided_max": 0.012, "looseness_two_sided_drop": 0.025,
                 "looseness_concave": 0.0},
    "fuse10": {"looseness_fuse": 1.0, "looseness_concave": 1.0, "looseness_two_sided_max": 0.012,
               "looseness_two_sided_drop": 0.025},
    "fuse3": {"looseness_fuse": 0.3, "looseness_concave": 1.0, "looseness_two_sided_max": 0.012,
              "looseness_two_sided_drop": 0.025},
    "fuse5_c05": {"looseness_fuse": 0.5, "looseness_concave": 0.5, "looseness_two_sided_max": 0.012,
                  "looseness_two_sided_drop": 0.025},
    "td25": {"looseness_two_sided": 1.0, "looseness_two_sided_max": 0.012, "looseness_two_sided_drop": 0.025},
})
SIDES = ("neck_l", "neck_r")
REGIONS = ("neck", "throat", "chin_under", "jaw_angle", "ear_lobe", "tragus")
#: the readings counted near a true neck CP (metres)
NEAR = 0.02


def _hull_depth(Q, H, HF):
    import igl

    return -igl.signed_distance(np.ascontiguousarray(Q), H, HF, sign_type=igl.SIGNED_DISTANCE_TYPE_PSEUDONORMAL)[0]


def readings_per_view(case, cp):
    """camera name -> ``(anchors (k, 3), depth (k,))``: :func:`pipeline._hull_looseness` with that photograph only."""
    from facelift.surgery import pipeline as pl

    out = {}
    for name, cam in case.cameras.items():
        one = dataclasses.replace(case, cameras={name: cam})
        A, L, _ = pl._hull_looseness(one, cp, pl._photo_reader())
        out[name] = (A, L)
    return out


def one_capture(d: Path, keys) -> dict:
    import igl

    from bench_accuracy_raw import _base, face_samples
    from bench_neck5 import _truth_cps
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.evaluation.tail import signed_errors
    from facelift.io.case import load_case
    from facelift.surgery import deform as dm, pipeline as pl

    case = load_case(d / "case.json")
    T = case.template
    gt = load_ground_truth(d, case)
    Xt = _truth_cps(d, T.cp_names, case.scale)
    H, HF = np.ascontiguousarray(case.body.V, dtype=float), np.ascontiguousarray(case.body.F, dtype=np.int64)
    tri, cp = pl._triangulate(case)
    placed = pl._place(T, cp, case.up)
    loose, _ = pl._with_looseness(case, cp, placed, None, pl._photo_reader())
    A, L = loose["looseness"]
    per_view = readings_per_view(case, cp)
    P, near, Nt = face_samples(case, gt, normals=True)
    groups = np.array([_base(n) for n in T.cp_names])[near]
    dt = _hull_depth(P, H, HF)
    src = dict(zip(tri.names, tri.source))
    out = {"cap": d.name, "views": len(case.cameras)}
    inner = ~np.asarray(T.cp_external, bool)
    side_info = {}
    for s in SIDES:
        i = T.cp_names.index(s)
        m = near == i
        if not m.any():
            continue
        offset = dm.hull_offset_from_cps(cp[inner], H, HF, tol=1e-6)
        Lr = dm.local_looseness(P[m], A, np.clip(L, 0, None), width=0.02, prior=offset, prior_weight=1.0)
        K = np.exp(-np.sum((P[m][:, None] - A[None]) ** 2, axis=2) / 0.02 ** 2).sum(1) if len(A) else np.zeros(m.sum())
        views = {}
        for v, (Av, Lv) in per_view.items():
            k = np.linalg.norm(Av - Xt[i], axis=1) < NEAR if len(Av) else np.zeros(0, bool)
            views[v] = [int(k.sum()), round(1e3 * float(np.median(Lv[k])), 2) if k.any() else None]
        side_info[s] = {"truth_depth": round(1e3 * float(np.median(dt[m])), 2),
                        "reading": round(1e3 * float(np.median(Lr)), 2), "support": round(float(np.median(K)), 2),
                        "offset": round(1e3 * offset, 2), "views": views, "source": src.get(s, "given"),
                        "clicked_in": [v for v in sorted(case.points_2d) if s in case.points_2d[v]],
                        "truth_cp_depth": round(1e3 * float(_hull_depth(Xt[i:i + 1], H, HF)[0]), 2)}
    out["sides"] = side_info
    for k in keys:
        t0 = time.process_time()
        res = pl.run(case, deform_options=VARIANTS[k])
        e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
        es = signed_errors(P, Nt, res.mesh.V, res.mesh.F) * 1000
        _, _, Q = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(res.mesh.V),
                                                  np.ascontiguousarray(res.mesh.F, dtype=np.int64))
        row = dict(mean=round(float(e.mean()), 3), p95=round(float(np.percentile(e, 95)), 2),
                   **{r: round(float(e[groups == r].mean()), 2) for r in REGIONS if (groups == r).any()},
                   valid=bool(res.ok), cpu=round(time.process_time() - t0, 1))
        for s in side_info:
            i = T.cp_names.index(s)
            m = near == i
            row[s] = dict(mean=round(float(e[m].mean()), 2), signed=round(float(es[m].mean()), 2),
                          result_depth=round(1e3 * float(np.median(_hull_depth(Q[m], H, HF))), 2),
                          cp_depth=round(1e3 * float(_hull_depth(res.cp_xyz[i:i + 1], H, HF)[0]), 2))
        out[k] = row
    return out


def main(argv=None) -> int:
    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    keys = argv[0].split(",")
    bad = [k for k in keys if k not in VARIANTS]
    if bad:
        print(f"bench_neck7: unknown variant {bad[0]!r} (known: {', '.join(VARIANTS)})", file=sys.stderr)
        return 2
    for d in map(Path, argv[1:]):
        print(json.dumps(one_capture(d, keys)), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
