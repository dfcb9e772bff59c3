"""Heat maps of the neck from the side and under the chin: the default against a variant (issue 11, one_view3.md).

    .venv/bin/python benchmarks/one_view3_heatmap.py CAPTURE_DIR OUT.png [--after JSON] [--max-mm 4]

Runs the default pipeline on a capture of :mod:`bench_accuracy_raw` (a folder with ``case.json`` and
``ground_truth/``) and again with ``--after``'s :mod:`facelift.surgery.pipeline` module constants (a JSON object,
e.g. ``'{"CP_RAY_FIT": true}'``; restored after), colours the true face by the
distance to each result (:func:`facelift.evaluation.evaluate.face_errors`, the photographs' visibility) and draws
them side by side from the side and from under the chin, on one colour scale; the one-view CPs are dotted.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np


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
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl
    from facelift.viz import figures as fg
    from facelift.viz.render import Renderer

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
    cams = list(case.cameras.values())
    panels = []
    for title, consts in (("before: " + (args.before if args.before != "{}" else "the default"), json.loads(args.before)),
                          ("after: " + args.after, json.loads(args.after))):
        res = _run(case, consts)
        fe = face_errors(case.template, gt, res.mesh, case.body, cameras=cams)
        m = fe["_maps"]
        e = np.full(gt.n_vertices, np.nan)
        c = np.asarray(m["counted"], bool)
        e[np.asarray(m["vertices"])[c]] = np.asarray(m["result_mm"])[c]
        panels.append(([title[:60], f"mean {fe['result']['mean_mm']:.2f}, p95 {fe['result']['p95_mm']:.2f}, "
                                    f"max {fe['result']['max_mm']:.2f} mm"], e, np.asarray(m["vertices"])))
    up = pl._place(case.template, res.cp_xyz, case.up).up
    idx = panels[0][2]
    region = np.zeros(gt.n_vertices, np.int8)
    region[idx] = 1
    front = fg._norm(fg.default_front(gt, region[gt.F].min(1), up))
    lo, hi = gt.V[idx].min(0), gt.V[idx].max(0)
    hh = 0.62 * float((hi - lo).max())
    corners = 0.5 * (lo + hi) - 0.15 * hh * front + hh * fg._CUBE
    r = Renderer.get()
    gpus = [r.upload(gt.V, gt.F, colors=fg._error_rgb(e, args.max_mm)) for _, e, _ in panels]
    views, titles = dict(fg.VIEWS), dict(fg._VIEW_TITLES)
    fg.VIEWS = {**views, "under": (25.0, -55.0)}
    fg._VIEW_TITLES = {**titles, "front": "side", "threequarter": "under the chin"}
    try:
        images = [[fg._picture(r, g, fg._camera(corners, view=view, up=up, front=front, size=(440, 480)),
                               wireframe=False, tinted=True) for g in gpus] for view in ("side", "under")]
        cv = fg._compose_heatmap(images, [t for t, _, _ in panels], panel=(440, 480), vmax=args.max_mm,
                                 heading=[f"{d.name}: face error on the true face, the neck from the side and under the chin",
                                          "benchmarks/one_view3_heatmap.py; the same samples, one colour scale"],
                                 footnote=f"Colour scale 0 to {args.max_mm:g} mm (larger: top colour). "
                                          "Grey: not counted (unseen by the photographs).")
    finally:
        for g in gpus:
            g.release()
        fg.VIEWS, fg._VIEW_TITLES = views, titles
    cv.png(Path(args.out))
    print(f"wrote {args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
