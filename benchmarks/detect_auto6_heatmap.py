"""Heat maps of ``run --auto``: the stereo refinement at its own 4 mm reach, every CP held, against the wider reach
with the detected interior CPs free (issue 13, h-auto6; ``benchmarks/results/detect.md``, 2026-12-17).

    .venv/bin/python benchmarks/detect_auto6_heatmap.py CAPTURE_DIR OUT.png [--max-mm 3]

Runs ``run --auto`` (the case's clicks removed) on a capture folder (``case.json`` and ``ground_truth/``, e.g. a
seed of ``bench_detect.py``) with ``auto_case(stereo_reach=0, stereo_free=False)`` and with the defaults, and draws the true face coloured by the distance to each result, from the front and
three-quarter, on one colour scale (:func:`neck_heatmap.draw_panels`).
"""

from __future__ import annotations

import dataclasses
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))


def _auto(**kw):
    def go(case):
        from facelift.api import run
        from facelift.detection.detect import auto_case

        return run(auto_case(dataclasses.replace(case, points_2d={}), **kw)[0])
    return go


def main(argv=None) -> int:
    from neck_heatmap import compare, parser

    args = parser(__doc__).parse_args(argv)
    return compare(args.capture, args.out,
                   [("--auto, stereo reach 4 mm, CPs held", _auto(stereo_reach=0.0, stereo_free=False)),
                    ("--auto now: reach 9 mm, interior CPs free", _auto())],
                   max_mm=args.max_mm, what="run --auto's stereo reach", script="detect_auto6_heatmap.py",
                   views=("front", "threequarter"), view_titles={"front": "front"})


if __name__ == "__main__":
    sys.exit(main())
