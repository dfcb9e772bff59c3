"""The face's midsagittal profile (truth, visual hull, results) around the chin: a picture, not a measurement.

    PYTHONPATH=src .venv/bin/python benchmarks/chin_profile.py CASE_DIR OUT.png [--options JSON ...] [--labels ...]

Runs :func:`facelift.surgery.pipeline.run` on ``CASE_DIR`` (``case.json`` and ``ground_truth/``)
once per ``--options`` (the deformer's keywords; default ``{}`` and ``{"outward": true}``) and
draws the section of each result, of the input hull and of the true surface by the plane through
the chin CP orthogonal to the ears' axis (tragus_l - tragus_r), and by a parallel plane 20 mm to the
side (the jaw), with the CPs near it.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


def section(V, F, origin, normal, e_front, e_up):
    """2-D segments (k, 2, 2) of the mesh's section by the plane, in (front, up) coordinates."""
    import trimesh

    seg = trimesh.intersections.mesh_plane(trimesh.Trimesh(V, F, process=False), normal, origin)
    return np.stack([(seg - origin) @ e_front, (seg - origin) @ e_up], axis=-1)


def main(argv=None) -> int:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.collections import LineCollection

    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("case_dir")
    ap.add_argument("out")
    ap.add_argument("--options", nargs="*", default=['{"outward": false}', "{}"])
    ap.add_argument("--labels", nargs="*", default=["inwards only (before)", "default: + outward pull"])
    a = ap.parse_args(argv)
    d = Path(a.case_dir)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
    X = {n: np.asarray(truth[n], float) * case.scale for n in T.cp_names}
    side = X["tragus_l"] - X["tragus_r"]
    side /= np.linalg.norm(side)
    up = np.asarray(case.up, float) if getattr(case, "up", None) is not None else np.array([0.0, 0.0, 1.0])
    up = up - (up @ side) * side
    up /= np.linalg.norm(up)
    front = np.cross(side, up)
    if (X["nose_tip"] - 0.5 * (X["tragus_l"] + X["tragus_r"])) @ front < 0:
        front = -front
    o = X["chin"]
    curves = [("truth", gt.V, gt.F, "k", 2.0), ("visual hull (input)", case.body.V, case.body.F, "tab:gray", 1.2)]
    colours = iter(["tab:red", "tab:blue", "tab:green", "tab:orange"])
    for opt, label in zip(a.options, a.labels + a.options[len(a.labels):]):
        res = run(case, deform_options=json.loads(opt))
        ev = face_errors(T, gt, res.mesh, case.body, cameras=list(case.cameras.values()))
        curves.append((f"{label}: face {ev['result']['mean_mm']:.2f} mm", res.mesh.V, res.mesh.F, next(colours), 1.2))
    fig, axes = plt.subplots(1, 2, figsize=(10, 5.5), dpi=120)
    for ax, lateral in zip(axes, (0.0, 0.02)):
        for label, V, F, c, lw in curves:
            s = section(V, F, o + lateral * side, side, front, up) * 1000
            ax.add_collection(LineCollection(s, colors=c, linewidths=lw, label=label))
        if lateral == 0:
            for n in ("lip_lower", "chin", "chin_under"):
                p = (X[n] - o) * 1000
                ax.plot(p @ front, p @ up, "k+", ms=8)
                ax.annotate(n, (p @ front, p @ up), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlim(-40, 10)
        ax.set_ylim(-30, 20)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("front (mm, from the true chin CP)")
        ax.set_ylabel("up (mm)")
        ax.set_title(f"{d.name}: profile {1000 * lateral:.0f} mm from the chin CP's sagittal plane", fontsize=9)
    axes[0].legend(fontsize=7, loc="upper left")
    fig.tight_layout()
    fig.savefig(a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
