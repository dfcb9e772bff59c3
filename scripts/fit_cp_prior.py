"""Fit the CP shape prior of the makehuman template on synthetic subjects (issue 13).

    python scripts/fit_cp_prior.py [--seeds 1000:1200] [--out src/facelift/data/templates/makehuman/cp_shape_prior.json]

Each seed's subject (``facelift.capture.subjects.random_params``, the
distribution of ``facelift synth``; seeds disjoint from the benchmarks' 0..99)
gives the template's true CPs (the MakeHuman vertices the template's CPs come
from, metres).  Every fifth subject is held out to measure each CP's
prediction error from the inner CPs (those outside the external loop, jaw and
under the chin).  Method: :mod:`facelift.detection.shape_prior`.
"""

from __future__ import annotations

import argparse
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
#: CPs the landmark model places badly (benchmarks/results/detect_groups.md): predicted, not given
LOOP = ("neck_l", "neck_r", "throat", "chin_under", "ear_lobe_l", "ear_lobe_r", "tragus_l", "tragus_r", "jaw_l",
        "jaw_r", "jaw_angle_l", "jaw_angle_r", "forehead", "forehead_l", "forehead_r", "temple_l", "temple_r")


def _seeds(s: str) -> list[int]:
    a, _, b = s.partition(":")
    return list(range(int(a), int(b))) if b else [int(a)]


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--seeds", default="1000:1200")
    p.add_argument("--out", type=Path, default=ROOT / "src/facelift/data/templates/makehuman/cp_shape_prior.json")
    a = p.parse_args(argv)
    from facelift.capture import subjects
    from facelift.detection.shape_prior import fit_prior, write_prior
    from facelift.surgery.template import load_template

    tpl = load_template("makehuman")
    src = np.asarray(tpl.source_vertex)[np.asarray(tpl.cp_vertex)]
    seeds = _seeds(a.seeds)
    t0 = time.time()
    X = np.stack([subjects.subject_vertices(subjects.random_params(s))[src] * 0.1 for s in seeds])  # dm -> m
    print(f"{len(seeds)} subjects in {time.time() - t0:.0f} s", file=sys.stderr)
    held = np.array([s % 5 == 0 for s in seeds])
    group = np.array([n not in LOOP for n in tpl.cp_names])
    prior = fit_prior(X, tpl.cp_names, heldout=held, fit_group=group,
                      meta={"template": "makehuman", "subjects": [seeds[0], seeds[-1]], "heldout": "seed % 5 == 0",
                            "fit_group": [n for n, g in zip(tpl.cp_names, group) if g]})
    write_prior(a.out, prior)
    for n, e in zip(tpl.cp_names, prior.heldout_rms_mm):
        print(f"{n:16s} {e:5.2f} mm{'' if n in LOOP else '  (given)'}")
    print(f"wrote {a.out}: {len(prior.variances)} modes")
    return 0


if __name__ == "__main__":
    sys.exit(main())
