"""Signed-error heat maps on the true surface round the chin, from below and from the side.

    .venv/bin/python benchmarks/throat_heatmap.py CASE_DIR OUT.png input[:title] DUMP.npz[:title] ... [--vmax 5]

Each dump is an npz from throat_diagnose.py --dump (V, F of a result).  The true mesh's vertices are coloured by the signed
distance to each result along the true normal (red: result outside / too fat, blue: inside / too thin).
"""
import sys
from pathlib import Path

import numpy as np
from PIL import Image, ImageDraw


def signed_at(Pt, Nt, V, F):
    from facelift.evaluation.tail import signed_errors
    return signed_errors(Pt, Nt, V, F) * 1000


def rgb(s, vmax):
    x = np.clip(s / vmax, -1, 1)
    out = np.ones((len(s), 3))
    pos = x > 0
    out[pos, 1] = 1 - x[pos]
    out[pos, 2] = 1 - x[pos]
    neg = ~pos
    out[neg, 0] = 1 + x[neg]
    out[neg, 1] = 1 + x[neg]
    return out


def main():
    args = sys.argv[1:]
    vmax = 5.0
    if "--vmax" in args:
        i = args.index("--vmax")
        vmax = float(args[i + 1])
        args = args[:i] + args[i + 2:]
    d, out, dumps = Path(args[0]), args[1], args[2:]
    from facelift.evaluation.bench import load_ground_truth
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl
    from facelift.viz.render import Renderer, view_camera
    from facelift.viz import figures as fg
    import trimesh

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    Vt, Ft = np.asarray(gt.V), np.asarray(gt.F)
    Nt = trimesh.Trimesh(Vt, Ft, process=False).vertex_normals
    panels = []
    for spec in dumps:
        path, _, title = spec.partition(":")
        if path == "input":
            V, F = np.asarray(case.body.V), np.asarray(case.body.F)
            title = title or "input hull"
        else:
            z = np.load(path)
            V, F = z["V"], z["F"]
            title = title or Path(path).stem
        panels.append((title, signed_at(Vt, Nt, V, F)))
    z = np.load([p for p in dumps if not p.startswith("input")][0].partition(":")[0])
    up = pl._place(T, z["cp_xyz"], case.up).up
    cpn = list(T.cp_names)
    cp = z["cp_true"]
    chin = cp[cpn.index("chin_under")]
    front = cp[cpn.index("nose_tip")] - 0.5 * (cp[cpn.index("tragus_l")] + cp[cpn.index("tragus_r")])
    front = front - (front @ up) * up
    front /= np.linalg.norm(front)
    # only the region round the chin: gt vertices within 9 cm of chin_under
    box = chin + np.array([0, 0, 0.0]) + 0.075 * fg._CUBE
    views = [("front", 0.0, 0.0), ("below", 0.0, -55.0), ("side", 90.0, -5.0), ("3/4 below", 40.0, -30.0)]
    r = Renderer.get()
    size = (420, 420)
    ims = []
    near = np.linalg.norm(Vt - chin, axis=1) < 0.16
    Fn = Ft[near[Ft].all(1)]
    for title, s in panels:
        col = []
        g = r.upload(Vt, Fn, colors=rgb(s, vmax))
        for vn, az, el in views:
            cam = view_camera(box, azimuth_deg=az, elevation_deg=el, up=up, front=front, size=size, fov_deg=25.0,
                              margin=0.02)
            col.append(fg._picture(r, g, cam, wireframe=False, tinted=True))
        g.release()
        ims.append((title, s, col))
    W, Hh = size
    canvas = Image.new("RGB", (W * len(ims), Hh * len(views) + 60), "white")
    dr = ImageDraw.Draw(canvas)
    for j, (title, s, col) in enumerate(ims):
        m = np.linalg.norm(Vt - chin, axis=1) < 0.05
        dr.text((j * W + 5, 5), title, fill="black")
        dr.text((j * W + 5, 20), f"near chin: mean |e| {np.abs(s[m]).mean():.2f} signed {s[m].mean():+.2f} mm", fill="black")
        for i, im in enumerate(col):
            canvas.paste(Image.fromarray(np.asarray(im)).resize(size), (j * W, 40 + i * Hh))
    dr.text((5, Hh * len(views) + 42), f"{d.name}: signed distance true->result along the true normal; red = result "
            f"outside (too fat), blue = inside (too thin); +-{vmax} mm; rows: " + ", ".join(v[0] for v in views),
            fill="black")
    canvas.save(out)
    print("wrote", out)


if __name__ == "__main__":
    main()
