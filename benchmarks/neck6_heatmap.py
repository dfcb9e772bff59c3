"""Heat maps of the neck: main's looseness band against the two-sided band (issue 11, neck6.md).

    .venv/bin/python benchmarks/neck6_heatmap.py CAPTURE_DIR OUT.png [--max-mm 4] [--fade-mm 12]

Runs the default pipeline on a capture (a folder with ``case.json`` and ``ground_truth/``) as is and with
``deform_options={"looseness_two_sided": 1, "looseness_concave": 1, "looseness_two_sided_max": FADE}``, and draws the true face coloured by the distance to each result, side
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
    ap.add_argument("--fade-mm", type=float, default=12.0)
    args = ap.parse_args(argv)
    d = Path(args.capture)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    panels = []
    for title, opts in (("main: the band at the reading", None),
                        (f"two-sided at reading + concavity, {args.fade_mm:g} mm fade",
                         {"looseness_two_sided": 1.0, "looseness_concave": 1.0,
                          "looseness_two_sided_max": args.fade_mm / 1000.0})):
        res = pl.run(case, deform_options=opts)
        panels.append(error_panel(case, gt, res.mesh, title))
    draw_panels(args.out, case, gt, res, panels, max_mm=args.max_mm, view_titles={"front": "side"},
                heading=[f"{d.name}: face error on the true face, the neck from the side",
                         "benchmarks/neck6_heatmap.py; the same samples, one colour scale"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
