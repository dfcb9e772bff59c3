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


def _run(case, consts):
    from facelift.surgery import pipeline as pl

    saved = {k: getattr(pl, k) for k in consts}
    try:
        for k, v in consts.items():
            setattr(pl, k, v)
        return pl.run(case)
    finally:
        for k, v in saved.items():
            setattr(pl, k, v)


def main(argv=None) -> int:
    from facelift.evaluation.bench import load_ground_truth
    from facelift.io.case import load_case

    from neck_heatmap import draw_panels, error_panel

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("capture")
    ap.add_argument("out")
    ap.add_argument("--after", default="{}", help="pipeline module constants for the right-hand column (JSON)")
    ap.add_argument("--before", default="{}", help="the same for the left-hand column (default: the default)")
    ap.add_argument("--max-mm", type=float, default=4.0)
    args = ap.parse_args(argv)
    d = Path(args.capture)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    panels = []
    for title, consts in (("before: " + (args.before if args.before != "{}" else "the default"), json.loads(args.before)),
                          ("after: " + args.after, json.loads(args.after))):
        res = _run(case, consts)
        panels.append(error_panel(case, gt, res.mesh, title[:60]))
    draw_panels(args.out, case, gt, res, panels, max_mm=args.max_mm, views=("side", "under"),
                extra_views={"under": (25.0, -55.0)}, view_titles={"front": "side", "threequarter": "under the chin"},
                heading=[f"{d.name}: face error on the true face, the neck from the side and under the chin",
                         "benchmarks/one_view3_heatmap.py; the same samples, one colour scale"])
    return 0


if __name__ == "__main__":
    sys.exit(main())
