"""The report's expressions row (issue 15): the result and the template at a few ARKit expressions.

``fig_expressions.png``: two rows of exact offscreen renders
(:func:`facelift.viz.render.render`), the template on top and the result
below, one column per expression of :data:`EXPRESSIONS` (neutral, jaw open,
smile, blink, brows up, pucker), each row through one camera so that only the
expression changes between panels.  The result is posed by its rig
(:func:`facelift.animation.rig.posed_scene`: blendshapes, eyes, teeth,
tongue); the template by the same MakeHuman targets on its own vertices
(:func:`facelift.animation.faceunits.template_deltas`) with its helpers at
rest but for their jaw morphs.  Made when a run has blendshapes and asks for
them (``facelift run --format glb``, ``facelift animate``): rendering 12
panels costs about a second.
"""

from __future__ import annotations

from pathlib import Path

import numpy as np

__all__ = ["EXPRESSIONS", "FIGURE", "CAPTION", "expressions_figure"]

#: column title -> ARKit weights
EXPRESSIONS = {
    "neutral": {},
    "jawOpen": {"jawOpen": 1.0},
    "mouthSmile": {"mouthSmileLeft": 1.0, "mouthSmileRight": 1.0},
    "eyeBlink": {"eyeBlinkLeft": 1.0, "eyeBlinkRight": 1.0},
    "browInnerUp": {"browInnerUp": 1.0},
    "mouthPucker": {"mouthPucker": 1.0},
}
#: the figure's file name in a run's output folder (its key in ``report.json``'s figures: ``expressions``)
FIGURE = "fig_expressions.png"
#: the report's caption of the figure
CAPTION = ("the template (top) and the result (bottom) at ARKit expressions, weight 1, carried onto the result by its "
           "blendshapes (eyes, teeth and tongue included); one camera per row")
_PANEL = (200, 240)


def _template_scene(template, weights: dict):
    """The template head posed with ``weights`` and its helpers, as one coloured mesh: ``(V, F, colours)``."""
    from facelift.animation.faceunits import HELPERS, helper_deltas, helper_mesh, template_deltas
    from facelift.animation.rig import COLORS

    V = np.array(template.mesh.V, float, copy=True)
    for n, w in weights.items():
        V += w * template_deltas(template, n)
    Vs, Fs, Cs, off = [V], [np.asarray(template.mesh.F)], [np.tile(COLORS["skin"], (len(V), 1))], len(V)
    for name in HELPERS:
        hv, hf, source = helper_mesh(name)
        hv = np.array(hv, float, copy=True)
        if "eye" not in name:
            for n, w in weights.items():
                hv += w * helper_deltas(n, source)
        kind = "eye" if "eye" in name else "teeth" if "teeth" in name else "tongue"
        c = np.tile(COLORS[kind], (len(hv), 1))
        if kind == "eye":
            ctr = hv.mean(0)
            r = np.linalg.norm(hv - ctr, axis=1).max()
            c[(hv - ctr) @ np.asarray(template.front, float) > 0.92 * r] = COLORS["iris"]
        Vs.append(hv)
        Fs.append(hf + off)
        Cs.append(c)
        off += len(hv)
    return np.vstack(Vs), np.vstack(Fs), np.vstack(Cs)


def _row(scenes, frame, up, front):
    from facelift.viz.render import render, view_camera

    cam = view_camera(frame, azimuth_deg=20.0, elevation_deg=5.0, up=up, front=front, size=_PANEL, fov_deg=25.0,
                      margin=0.05)
    return [render(V, F, cam, colors=C)[0] for V, F, C in scenes]


def expressions_figure(path, *, V, F, rig, template=None, expressions=None) -> Path:
    """Write the expressions figure (see the module notes) to ``path``; returns ``path``.

    Parameters
    ----------
    V, F : the result mesh (metres, as the rig)
    rig : :class:`facelift.animation.rig.Rig` of that result
    template : :class:`facelift.surgery.template.Template` with expression data; None: the result's row only
    expressions : {column title: weights}, default :data:`EXPRESSIONS` (targets the rig lacks are left out)
    """
    from facelift.animation.rig import posed_scene
    from facelift.viz.canvas import Canvas

    exprs = {k: w for k, w in (expressions or EXPRESSIONS).items() if set(w) <= set(rig.names)}
    face = np.asarray(V)[rig.template_vertex >= 0]
    rows = []
    if template is not None:
        Tface = np.asarray(template.mesh.V)[np.unique(rig.template_vertex[rig.template_vertex >= 0])]
        rows.append(("template", _row([_template_scene(template, w) for w in exprs.values()], Tface,
                                      template.up, template.front)))
    rows.append(("result", _row([posed_scene(rig, V, F, w) for w in exprs.values()], face, rig.up, rig.front)))
    pw, ph = _PANEL
    left, top = 34, 26
    cv = Canvas(left + pw * len(exprs), top + ph * len(rows))
    for j, title in enumerate(exprs):
        tw, _ = cv.text_size(title, 10, bold=True)
        cv.text(left + j * pw + (pw - tw) / 2, 6, title, 10, bold=True, color="#111111")
    for i, (label, imgs) in enumerate(rows):
        cv.vertical_text(8, top + i * ph + ph / 2, label, 10, color="#111111")
        for j, img in enumerate(imgs):
            cv.paste(img, left + j * pw, top + i * ph)
    return cv.png(path, compress_level=3)
