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
    from neck_heatmap import compare, parser, run_with

    ap = parser(__doc__)
    ap.add_argument("--concave", type=float, default=1.0)
    args = ap.parse_args(argv)
    return compare(args.capture, args.out,
                   [("main: the band at the reading", run_with),
                    (f"looseness_concave {args.concave:g}: plus the section's concavity",
                     lambda c: run_with(c, deform_options={"looseness_concave": args.concave,
                                                                           "looseness_fuse": 0.0}))],
                   max_mm=args.max_mm, what="the neck from the side", script="neck5_heatmap.py")

if __name__ == "__main__":
    sys.exit(main())
