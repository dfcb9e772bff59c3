"""Heat maps of the lower seam: the halfway shore against the evidence-based share (issue 11, seam4.md).

    .venv/bin/python benchmarks/seam4_heatmap.py CAPTURE_DIR OUT.png [--max-mm 4]

Runs the default pipeline on a capture of :mod:`bench_accuracy_raw` (a folder with ``case.json`` and
``ground_truth/``) with :data:`facelift.surgery.pipeline.ADAPT_EVIDENCE` off (the halfway share everywhere) and
on (the default), and draws the true face coloured by the distance to each result, side by side, from the side
and three-quarter, on one colour scale (:func:`neck_heatmap.draw_panels`).
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    from neck_heatmap import draw_panels, error_panel

    from facelift.evaluation.bench import load_ground_truth
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture")
    ap.add_argument("out")
    ap.add_argument("--max-mm", type=float, default=4.0)
    args = ap.parse_args(argv)
    d = Path(args.capture)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    panels = []
    saved = pl.ADAPT_EVIDENCE
    try:
        for title, ev in (("before: the halfway shore", None), ("after: the share from the evidence", saved)):
            pl.ADAPT_EVIDENCE = ev
            res = pl.run(case)
            panels.append(error_panel(case, gt, res.mesh, title))
    finally:
        pl.ADAPT_EVIDENCE = saved
    draw_panels(args.out, case, gt, res, panels, max_mm=args.max_mm, view_titles={"front": "side"},
                heading=[f"{d.name}: face error on the true face, the lower seam from the side",
                         "benchmarks/seam4_heatmap.py; the same samples, one colour scale"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
