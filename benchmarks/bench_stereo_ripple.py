"""The stereo refinement's ripples: face error (mm) and the central face's normal error (deg), stereo on and off.

    bench_stereo_ripple.py measure CASE_DIR OUT_DIR [OUT_DIR ...]   # one table row per `facelift run` output

Give it the outputs of one capture run several ways (``--no-stereo``, main's stereo, this one) so that
they are compared in the same invocation, on the same samples (benchmarks/results/stereo_ripple.md).
Row: face mean / p95 (mm) | central face mean (mm) | central normals median / p95 (mean) (deg).

The central face: the true face's samples (:func:`facelift.evaluation.evaluate.face_errors`' region, the
photographs' view) within ``CENTRAL_RADIUS`` of the true eye, nose, mouth and cheek CPs (the template's CP
vertices carried onto the ground truth by ``source_vertex``); the normal error is the angle between the
result's face normal nearest each sample and the true one, where the result lies within 1.5 mm of it
(as the trial's ``normals.py``, on samples of the truth instead of the result's faces).
"""

from __future__ import annotations

import argparse
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from facelift.evaluation.evaluate import (normal_angles, sample_surface, surface_distance, true_face_region,
                                          visible_from)
from facelift.io.case import load_case
from facelift.io.meshes import read_mesh

CENTRAL = ("nasion", "nose_tip", "subnasale", "lip_upper", "lip_lower", "eye_inner_l", "eye_inner_r", "eye_outer_l",
           "eye_outer_r", "eyelid_upper_l", "eyelid_upper_r", "eyelid_lower_l", "eyelid_lower_r", "mouth_corner_l",
           "mouth_corner_r", "nose_wing_l", "nose_wing_r", "cheekbone_l", "cheekbone_r", "cheek_l", "cheek_r")
CENTRAL_RADIUS = 0.015
NEAR = 0.0015

_CACHE = {}


def _truth(case_dir: Path):
    if case_dir in _CACHE:
        return _CACHE[case_dir]
    case = load_case(case_dir / "case.json", require_clicks=False)
    gt = read_mesh(case_dir / "ground_truth" / "mesh.ply", drop_unreferenced=False)
    gt = gt.with_(V=gt.V * case.scale)
    t = case.template
    region = true_face_region(t, gt.V, gt.F)
    Fr = gt.F[region]
    P, f = sample_surface(gt.V, Fr, 40000, seed=0)
    vis = visible_from(P, gt.V, gt.F, list(case.cameras.values()), tol=1e-3 * gt.bbox_diagonal())
    names = list(t.cp_names)
    cpv = np.asarray(t.cp_vertex)
    C = gt.V[t.source_vertex[cpv[[names.index(n) for n in CENTRAL]]]]
    from scipy.spatial import cKDTree
    central = cKDTree(C).query(P)[0] <= CENTRAL_RADIUS
    Ng = np.cross(gt.V[Fr[f, 1]] - gt.V[Fr[f, 0]], gt.V[Fr[f, 2]] - gt.V[Fr[f, 0]])
    Ng /= np.linalg.norm(Ng, axis=1, keepdims=True)
    _CACHE[case_dir] = out = (case, P[vis], Ng[vis], central[vis])
    return out


def measure(case_dir, out_dir) -> dict:
    """``{face_mean_mm, face_p95_mm, central_mean_mm, normal_median_deg, normal_p95_deg, normal_mean_deg}``."""
    case, P, Ng, central = _truth(Path(case_dir))
    rep = json.loads((Path(out_dir) / "report.json").read_text())
    from facelift.geometry.units import UNITS
    res = read_mesh(Path(out_dir) / "result.ply")
    V = res.V * UNITS[rep.get("units", "m")]
    d = surface_distance(P, V, res.F)
    c = central & (d < NEAR)
    a = normal_angles(P[c], Ng[c], V, res.F)
    return {"face_mean_mm": 1000 * d.mean(), "face_p95_mm": 1000 * np.percentile(d, 95),
            "central_mean_mm": 1000 * d[central].mean(), "normal_median_deg": float(np.median(a)),
            "normal_p95_deg": float(np.percentile(a, 95)), "normal_mean_deg": float(a.mean()), "n": int(c.sum())}


def fmt(m: dict) -> str:
    return (f"{m['face_mean_mm']:.3f} / {m['face_p95_mm']:.2f} | {m['central_mean_mm']:.3f} | "
            f"{m['normal_median_deg']:.2f} / {m['normal_p95_deg']:.2f} ({m['normal_mean_deg']:.2f})")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    sub = ap.add_subparsers(dest="cmd", required=True)
    m = sub.add_parser("measure")
    m.add_argument("case")
    m.add_argument("outs", nargs="+")
    a = ap.parse_args(argv)
    if a.cmd == "measure":
        for o in a.outs:
            print(f"| {o} | {fmt(measure(a.case, o))} |", flush=True)


if __name__ == "__main__":
    main()
