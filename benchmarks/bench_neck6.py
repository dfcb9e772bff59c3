"""The two-sided looseness band (issue 11, the neck; h-neck6): face mean / p95 and the neck, throat, chin_under and
jaw_angle regions' means for main and the band's variants, capture by capture, in one process.

    .venv/bin/python benchmarks/bench_neck6.py VARIANTS CAPTURE_DIR... > rows.jsonl

``VARIANTS``: comma-separated keys of :data:`VARIANTS` (``main`` = the default).  A capture is a folder with
``case.json`` and ``ground_truth/`` (``facelift synth`` or ``bench_accuracy_raw.py``'s captures); the ground truth only
measures.  One JSON row per capture (stdout).  Regions as ``bench_accuracy_raw.py``'s (samples of the true face
seen by a photograph, attributed to the nearest template CP, l+r merged).  Results: benchmarks/results/neck6.md.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

#: key -> ``deform_options`` (deform.pyramids_hull_warp's keywords over the pipeline's)
VARIANTS = {
    "main": None,
    "conc": {"looseness_concave": 1.0, "looseness_fuse": 0.0},
    "two": {"looseness_two_sided": 1.0},
    "two_conc": {"looseness_two_sided": 1.0, "looseness_concave": 1.0},
    "tc12": {"looseness_two_sided": 1.0, "looseness_concave": 1.0, "looseness_two_sided_max": 0.012},
    "tc16": {"looseness_two_sided": 1.0, "looseness_concave": 1.0, "looseness_two_sided_max": 0.016},
    "tc24": {"looseness_two_sided": 1.0, "looseness_concave": 1.0, "looseness_two_sided_max": 0.024},
    "tcd25": {"looseness_two_sided": 1.0, "looseness_concave": 1.0, "looseness_two_sided_max": 0.012,
              "looseness_two_sided_drop": 0.025},
}
REGIONS = ("neck", "throat", "chin_under", "jaw_angle")


def main(argv=None) -> int:
    from bench_accuracy_raw import _base, face_samples

    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    argv = sys.argv[1:] if argv is None else argv
    if len(argv) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    keys = argv[0].split(",")
    bad = [k for k in keys if k not in VARIANTS]
    if bad:
        print(f"bench_neck6: unknown variant {bad[0]!r} (known: {', '.join(VARIANTS)})", file=sys.stderr)
        return 2
    for d in map(Path, argv[1:]):
        case = load_case(d / "case.json")
        gt = load_ground_truth(d, case)
        P, near = face_samples(case, gt)
        groups = np.array([_base(n) for n in case.template.cp_names])[near]
        out = {"cap": d.name}
        for k in keys:
            t0 = time.process_time()
            res = run(case, deform_options=VARIANTS[k])
            e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
            out[k] = dict(mean=round(float(e.mean()), 3), p95=round(float(np.percentile(e, 95)), 2),
                          **{r: round(float(e[groups == r].mean()), 2) for r in REGIONS},
                          valid=bool(res.ok), cpu=round(time.process_time() - t0, 1))
        print(json.dumps(out), flush=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
