"""The face's profile (nose, lips, chin) before and after the silhouette fit, with the true surface: a picture.

    PYTHONPATH=src .venv/bin/python benchmarks/silhouette_profile.py CASE_DIR OUT.png [--lateral 0,15]

Runs :func:`facelift.surgery.pipeline.run` on ``CASE_DIR`` (``case.json`` and ``ground_truth/``)
with ``silhouette=False`` and ``True`` and draws the sections of the true surface, the input hull
and both results by the midsagittal plane (through the nose tip, orthogonal to the ears' axis
tragus_l - tragus_r) and by parallel planes ``--lateral`` mm to the side, from the nasion to the
throat, with the profile CPs; the legend gives each result's face error (``face_errors``).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))
from chin_profile import section  # the same plane section

PROFILE_CPS = ("nasion", "nose_tip", "subnasale", "lip_upper", "lip_lower", "chin", "chin_under")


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
    ap.add_argument("--lateral", default="0,15", help="comma-separated plane offsets (mm) to the subject's left")
    a = ap.parse_args(argv)
    d = Path(a.case_dir)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
    X = {n: np.asarray(truth[n], float) * case.scale for n in T.cp_names}
    side = X["tragus_l"] - X["tragus_r"]
    side /= np.linalg.norm(side)
    up = X["nasion"] - X["chin"]
    up -= (up @ side) * side
    up /= np.linalg.norm(up)
    front = np.cross(side, up)
    if (X["nose_tip"] - 0.5 * (X["tragus_l"] + X["tragus_r"])) @ front < 0:
        front = -front
    o = X["nose_tip"]
    curves = [("truth", gt.V, gt.F, "k", 2.0, "-"), ("visual hull (input)", case.body.V, case.body.F, "tab:gray", 1.2, "-")]
    for sil, label, colour in ((False, "default", "tab:blue"), (True, "default + --silhouette", "tab:red")):
        res = run(case, silhouette=sil)
        ev = face_errors(T, gt, res.mesh, case.body, cameras=list(case.cameras.values()))
        curves.append((f"{label}: face {ev['result']['mean_mm']:.2f} / p95 {ev['result']['p95_mm']:.2f} mm",
                       res.mesh.V, res.mesh.F, colour, 1.2, "-"))
    lats = [float(v) / 1000 for v in a.lateral.split(",")]
    fig, axes = plt.subplots(1, len(lats), figsize=(5 * len(lats), 7), dpi=120, squeeze=False)
    for ax, lateral in zip(axes[0], lats):
        for label, V, F, c, lw, ls in curves:
            s = section(V, F, o + lateral * side, side, front, up) * 1000
            ax.add_collection(LineCollection(s, colors=c, linewidths=lw, linestyles=ls, label=label))
        if lateral == 0:
            for n in PROFILE_CPS:
                p = (X[n] - o) * 1000
                ax.plot(p @ front, p @ up, "k+", ms=8)
                ax.annotate(n, (p @ front, p @ up), fontsize=7, xytext=(3, 3), textcoords="offset points")
        ax.set_xlim(-45, 10)
        ax.set_ylim(-75, 40)
        ax.set_aspect("equal")
        ax.grid(alpha=0.3)
        ax.set_xlabel("front (mm, from the true nose tip)")
        ax.set_ylabel("up (mm)")
        ax.set_title(f"{d.name}: section {1000 * lateral:.0f} mm from the midsagittal plane", fontsize=9)
    axes[0, 0].legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(a.out)
    print(f"wrote {a.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
