"""Heat maps of the neck, seen from the side: the default before and after the hull's looseness (issue 11).

    .venv/bin/python benchmarks/neck_heatmap.py CAPTURE_DIR OUT.png [--max-mm 4]

Runs the default pipeline on a capture of :mod:`bench_accuracy_raw` (a folder with ``case.json`` and
``ground_truth/``) with and without ``deform_options={"looseness": None}``, colours the true face by the
distance to each result (:func:`facelift.evaluation.evaluate.face_errors`, the photographs' visibility) and
draws them side by side, from the side and three-quarter, on one colour scale.
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np


def error_panel(case, gt, mesh, title: str):
    """``(title lines, per-vertex error on gt (nan: not counted), the counted region's vertices)`` of one result."""
    from facelift.evaluation.evaluate import face_errors

    fe = face_errors(case.template, gt, mesh, case.body, cameras=list(case.cameras.values()))
    m = fe["_maps"]
    e = np.full(gt.n_vertices, np.nan)
    c = np.asarray(m["counted"], bool)
    e[np.asarray(m["vertices"])[c]] = np.asarray(m["result_mm"])[c]
    return ([title, f"mean {fe['result']['mean_mm']:.2f}, p95 {fe['result']['p95_mm']:.2f}, "
                    f"max {fe['result']['max_mm']:.2f} mm"], e, np.asarray(m["vertices"]))


def draw_panels(out, case, gt, res, panels, *, max_mm: float, heading: list, views=("side", "threequarter"),
                extra_views=None, view_titles=None) -> None:
    """The panels' heat maps on the true face, one column each, a row per view, one colour scale, written to ``out``.

    ``extra_views``: name -> (azimuth, elevation) added to :data:`facelift.viz.figures.VIEWS`; ``view_titles``:
    the row titles by :func:`facelift.viz.figures._compose_heatmap`'s names (``front``, ``threequarter``); both
    restored after.
    """
    from facelift.surgery import pipeline as pl
    from facelift.viz import figures as fg
    from facelift.viz.render import Renderer

    up = pl._place(case.template, res.cp_xyz, case.up).up
    idx = panels[0][2]
    region = np.zeros(gt.n_vertices, np.int8)
    region[idx] = 1
    front = fg._norm(fg.default_front(gt, region[gt.F].min(1), up))
    lo, hi = gt.V[idx].min(0), gt.V[idx].max(0)
    hh = 0.62 * float((hi - lo).max())
    corners = 0.5 * (lo + hi) - 0.15 * hh * front + hh * fg._CUBE
    r = Renderer.get()
    gpus = [r.upload(gt.V, gt.F, colors=fg._error_rgb(e, max_mm)) for _, e, _ in panels]
    saved = dict(fg.VIEWS), dict(fg._VIEW_TITLES)
    fg.VIEWS = {**saved[0], **(extra_views or {})}
    fg._VIEW_TITLES = {**saved[1], **(view_titles or {})}
    try:
        images = [[fg._picture(r, g, fg._camera(corners, view=view, up=up, front=front, size=(440, 480)),
                               wireframe=False, tinted=True) for g in gpus] for view in views]
        cv = fg._compose_heatmap(images, [t for t, _, _ in panels], panel=(440, 480), vmax=max_mm, heading=heading,
                                 footnote=f"Colour scale 0 to {max_mm:g} mm (larger: top colour). "
                                          "Grey: not counted (unseen by the photographs).")
    finally:
        for g in gpus:
            g.release()
        fg.VIEWS, fg._VIEW_TITLES = saved
    cv.png(Path(out))
    print(f"wrote {out}")


def run_with(case, consts=None, **kw):
    """``pipeline.run(case, **kw)`` with :mod:`facelift.surgery.pipeline` module constants ``consts`` set for the
    run (restored after)."""
    from facelift.surgery import pipeline as pl

    consts = consts or {}
    saved = {k: getattr(pl, k) for k in consts}
    try:
        for k, v in consts.items():
            setattr(pl, k, v)
        return pl.run(case, **kw)
    finally:
        for k, v in saved.items():
            setattr(pl, k, v)


def parser(doc: str) -> argparse.ArgumentParser:
    """The heat-map scripts' arguments: ``capture``, ``out``, ``--max-mm``."""
    ap = argparse.ArgumentParser(description=doc.splitlines()[0])
    ap.add_argument("capture")
    ap.add_argument("out")
    ap.add_argument("--max-mm", type=float, default=4.0)
    return ap


def compare(capture, out, variants, *, max_mm: float, what: str, script: str, **draw) -> int:
    """Run each ``(title, run(case) -> Result)`` of ``variants`` on the capture folder (``case.json`` and
    ``ground_truth/``) and draw their face errors side by side (:func:`draw_panels`; ``draw``: its view options,
    default the side and three-quarter)."""
    from facelift.evaluation.bench import load_ground_truth
    from facelift.io.case import load_case

    d = Path(capture)
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    panels = []
    for title, run in variants:
        res = run(case)
        panels.append(error_panel(case, gt, res.mesh, title))
    draw = {"view_titles": {"front": "side"}, **draw}
    draw_panels(out, case, gt, res, panels, max_mm=max_mm,
                heading=[f"{d.name}: face error on the true face, {what}",
                         f"benchmarks/{script}; the same samples, one colour scale"], **draw)
    return 0


def main(argv=None) -> int:
    args = parser(__doc__).parse_args(argv)
    return compare(args.capture, args.out,
                   [("before: no looseness", lambda c: run_with(c, deform_options={"looseness": None})),
                    ("after: the default", run_with)],
                   max_mm=args.max_mm, what="the neck from the side", script="neck_heatmap.py")


if __name__ == "__main__":
    sys.exit(main())
