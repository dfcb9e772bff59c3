"""Heat maps of the neck: main's looseness band against ``looseness_concave`` (issue 11, neck5.md).

    .venv/bin/python benchmarks/neck5_heatmap.py CAPTURE_DIR OUT.png [--max-mm 4] [--concave 1.0]

Runs the default pipeline on a capture (a folder with ``case.json`` and ``ground_truth/``) as is and with
``deform_options={"looseness_concave": K}``, and draws the true face coloured by the distance to each result, side
by side, from the side and three-quarter, on one colour scale (:func:`neck_heatmap.draw_panels`).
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
    ap.add_argument("--concave", type=float, default=1.0)
    args = ap.parse_args(argv)
    d = Path(args.capture)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    panels = []
    for title, opts in (("main: the band at the reading", None),
                        (f"looseness_concave {args.concave:g}: plus the section's concavity",
                         {"looseness_concave": args.concave})):
        res = pl.run(case, deform_options=opts)
        panels.append(error_panel(case, gt, res.mesh, title))
    draw_panels(args.out, case, gt, res, panels, max_mm=args.max_mm, view_titles={"front": "side"},
                heading=[f"{d.name}: face error on the true face, the neck from the side",
                         "benchmarks/neck5_heatmap.py; the same samples, one colour scale"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
