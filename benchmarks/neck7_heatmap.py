"""Heat maps of the neck: session 10's band at the reading against the fused band (issue 11, neck7.md).

    .venv/bin/python benchmarks/neck7_heatmap.py CAPTURE_DIR OUT.png [--max-mm 4]

Runs the pipeline on a capture (a folder with ``case.json`` and ``ground_truth/``) with bench_neck7's ``main``
(session 10's default) and ``fuse5_c05`` (today's default) deform options, and draws the true face
coloured by the distance to each result, side by side, from the side and three-quarter, on one colour scale (:func:`neck_heatmap.draw_panels`).
"""

from __future__ import annotations

import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def main(argv=None) -> int:
    from bench_neck7 import VARIANTS
    from neck_heatmap import compare, parser, run_with

    args = parser(__doc__).parse_args(argv)
    return compare(args.capture, args.out,
                   [("main (s10): the band at the reading",
                     lambda c: run_with(c, deform_options=VARIANTS["main"])),
                    ("default (fuse5_c05): the prior fused, k = 0.5",
                     lambda c: run_with(c, deform_options=VARIANTS["fuse5_c05"]))],
                   max_mm=args.max_mm, what="the neck from the side", script="neck7_heatmap.py")


if __name__ == "__main__":
    sys.exit(main())
