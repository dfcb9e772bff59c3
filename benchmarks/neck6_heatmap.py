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
    from neck_heatmap import compare, parser, run_with

    ap = parser(__doc__)
    ap.add_argument("--fade-mm", type=float, default=12.0)
    args = ap.parse_args(argv)
    opts = {"looseness_two_sided": 1.0, "looseness_concave": 1.0, "looseness_two_sided_max": args.fade_mm / 1000.0}
    return compare(args.capture, args.out,
                   [("main: the band at the reading", run_with),
                    (f"two-sided at reading + concavity, {args.fade_mm:g} mm fade",
                     lambda c: run_with(c, deform_options=opts))],
                   max_mm=args.max_mm, what="the neck from the side", script="neck6_heatmap.py")

if __name__ == "__main__":
    sys.exit(main())
