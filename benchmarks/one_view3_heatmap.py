"""Heat maps of the neck from the side and under the chin: the default against a variant (issue 11, one_view3.md).

    .venv/bin/python benchmarks/one_view3_heatmap.py CAPTURE_DIR OUT.png [--after JSON] [--max-mm 4]

Runs the default pipeline on a capture of :mod:`bench_accuracy_raw` (a folder with ``case.json`` and
``ground_truth/``) and again with ``--after``'s :mod:`facelift.surgery.pipeline` module constants (a JSON object,
e.g. ``'{"CP_RAY_FIT": true}'``; restored after), colours the true face by the
distance to each result (:func:`facelift.evaluation.evaluate.face_errors`, the photographs' visibility) and draws
them side by side from the side and from under the chin, on one colour scale.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))  # neck_heatmap's panels


def main(argv=None) -> int:
    from neck_heatmap import compare, parser, run_with

    ap = parser(__doc__)
    ap.add_argument("--after", default="{}", help="pipeline module constants for the right-hand column (JSON)")
    ap.add_argument("--before", default="{}", help="the same for the left-hand column (default: the default)")
    args = ap.parse_args(argv)
    before, after = json.loads(args.before), json.loads(args.after)
    return compare(args.capture, args.out,
                   [(("before: " + (args.before if args.before != "{}" else "the default"))[:60],
                     lambda c: run_with(c, before)),
                    (("after: " + args.after)[:60], lambda c: run_with(c, after))],
                   max_mm=args.max_mm, what="the neck from the side and under the chin",
                   script="one_view3_heatmap.py", views=("side", "under"), extra_views={"under": (25.0, -55.0)},
                   view_titles={"front": "side", "threequarter": "under the chin"})


if __name__ == "__main__":
    sys.exit(main())
