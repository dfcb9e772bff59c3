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
    from neck_heatmap import compare, parser, run_with

    args = parser(__doc__).parse_args(argv)
    return compare(args.capture, args.out,
                   [("before: the halfway shore", lambda c: run_with(c, {"ADAPT_EVIDENCE": None})),
                    ("after: the share from the evidence", run_with)],
                   max_mm=args.max_mm, what="the lower seam from the side", script="seam4_heatmap.py")

if __name__ == "__main__":
    sys.exit(main())
