"""What limits the held-out PSNR of texturing (issue 14): regions, four attempts, and the true geometry.

On the runs of ``bench_texture.py`` (run it first: it leaves ``run_NNN`` and
``subject_NNN`` in ``--work``), each subject's result (with the rig's
eyeballs, as ``facelift texture``) is textured by the pipeline without seam
feathering (``base``, the default before this benchmark) and by variants, all from the same view qualities, and scored on the held-out
photograph per region (:func:`facelift.texture.evaluate.region_scores`):

* ``blend0.7`` / ``blend0.5``: every face blends the views seeing it with at
  least that ratio of its own view's projected area (weights ``(q/q_own)^2``);
* ``feather2`` / ``feather4``: seams feathered over 2 / 4 rings of faces
  (:func:`facelift.texture.bake.seam_feather_weights`; 4 is now the default);
* ``register``: one 2D shift per view from multi-view Lucas-Kanade
  (``_texture_register.py`` beside this file);
* ``gradient``: Waechter et al.'s data term, the projected area times the
  blurred gradient magnitude of the photograph at the face;
* ``no_levelling``: global gains only, no seam levelling;
* ``boost2``: twice the texel density on the template chart;
* ``truth``: the same pipeline on the subject's true body (``ground_truth/mesh.ply``,
  no template UVs: view charts; the result again without template UVs beside it),
  face region = the template faces of the result's face part without the pockets.

    .venv/bin/python benchmarks/bench_texture_ablation.py [--work /tmp/bench_texture] [--subjects 5]
        [--variants base,blend0.7,...] [--out benchmarks/results]

Writes ``texture_ablation.md`` / ``.json`` (atomically).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

HERE = Path(__file__).resolve().parent
ROOT = HERE.parent
VARIANTS = ("base", "blend0.7", "blend0.5", "feather2", "feather4", "register", "gradient", "no_levelling", "boost2")


def load(run: Path) -> dict:
    """The textured result's inputs as ``facelift texture`` builds them (with the rig's eyeballs)."""
    from facelift.api import _eye_meshes, load_case
    from facelift.capture.skin import template_corner_uv, template_pocket_vertices
    from facelift.geometry.cameras import Camera
    from facelift.io.meshes import read_mesh
    from facelift.io.textured import read_photo, read_texture_cameras
    from facelift.texture import atlas as atlas_mod

    rep = json.loads((run / "report.json").read_text())
    case = load_case(rep["case"], check_body=False)
    mesh = read_mesh(run / "result.ply", drop_unreferenced=False)
    V, F = mesh.V * case.scale, mesh.F
    T = case.template
    tv = np.load(run / "template_vertex.npy")
    tuv = atlas_mod.face_template_uv(F, tv, T.mesh.F, template_corner_uv(T))
    tvF = tv[F]
    pocket = (tvF >= 0).all(axis=1) & template_pocket_vertices(T)[np.clip(tvF, 0, None)].all(axis=1)
    n_body = len(F)
    for eV, eF in _eye_meshes(run):
        F = np.vstack([F, eF + len(V)])
        V = np.vstack([V, eV])
    tuv = np.concatenate([tuv, np.full((len(F) - n_body, 3, 2), np.nan)])
    pocket = np.concatenate([pocket, np.zeros(len(F) - n_body, bool)])
    extra, spare = read_texture_cameras(case.dir)
    cams = [c if c.image is None or Path(c.image).is_absolute() else
            Camera(c.name, c.K, c.R, c.t, c.width, c.height, dist=c.dist, image=str(case.dir / c.image))
            for c in case.cameras.values()]
    cams = [c for c in cams if c.image is not None] + extra
    return dict(V=V, F=F, n_body=n_body, tuv=tuv, pocket=pocket, tv=tv, case=case, cams=cams,
                photos=[read_photo(c) for c in cams], hcam=spare[0], hphoto=read_photo(spare[0]))


def gradient_quality(V, F, q, cameras, photos, sigma: float = 3.0) -> np.ndarray:
    """``q`` times the blurred gradient magnitude of each photograph at each face (Waechter et al. 2014, sec. 3)."""
    import cv2

    from facelift.texture.colour import sample_image
    from facelift.texture.raster import pixels

    out = q.copy()
    C = V[F].mean(axis=1)
    for j, (cam, im) in enumerate(zip(cameras, photos)):
        g = cv2.cvtColor(im, cv2.COLOR_RGB2GRAY).astype(np.float32) / 255
        gm = cv2.GaussianBlur(np.hypot(cv2.Sobel(g, cv2.CV_32F, 1, 0), cv2.Sobel(g, cv2.CV_32F, 0, 1)), (0, 0), sigma)
        out[:, j] *= sample_image(gm[..., None], pixels(cam, C))[:, 0]
    return out


def variant(name: str, d: dict, q: np.ndarray, pairs: np.ndarray) -> dict:
    from facelift.texture import colour, evaluate, pipeline

    V, F, cams, photos = d["V"], d["F"], d["cams"], d["photos"]
    kw, cc, qq, extra = {"feather": 0}, cams, q, {}  # base: no feathering (the default before this benchmark)
    if name.startswith("blend"):
        kw["blend"] = float(name[5:])
    elif name.startswith("feather"):
        kw["feather"] = int(name[7:])
    elif name.startswith("boost"):
        kw["face_boost"] = float(name[5:])
    elif name == "no_levelling":
        kw["level_seams"] = False
    elif name == "gradient":
        qq = gradient_quality(V, F, q, cams, photos)
    elif name == "register":
        sys.path.insert(0, str(HERE))
        from _texture_register import shifted_cameras, view_shifts

        gains, _ = colour.global_gains(V, F, q, cams, [colour.blurred(im) for im in photos])
        sh, info = view_shifts(V, F, q, cams, photos, gains, faces=~np.isnan(d["tuv"][:, 0, 0]))
        cc = shifted_cameras(cams, sh)
        extra = {"shifts_px": np.round(sh[np.abs(sh).sum(1) > 0], 2).tolist(), **info}
    t0 = time.perf_counter()
    t = pipeline.texture_mesh(V, F, cc, photos, template_uv=d["tuv"], quality=qq, **kw)
    s = time.perf_counter() - t0
    face = t.atlas.template_face & ~d["pocket"]
    rgb, fid = evaluate.render_textured(V, F, t.uv, t.image, d["hcam"])
    return {"regions": evaluate.region_scores(rgb, d["hphoto"], fid, face, t.labels, pairs),
            "ssim": evaluate.photo_scores(rgb, d["hphoto"], evaluate.face_mask(fid, face))["ssim"],
            "texture_s": round(s, 2), **extra}


def truth(d: dict, subject: Path) -> dict:
    """The pipeline on the true body, and on the result, both without template UVs."""
    from facelift.capture.skin import template_pocket_vertices
    from facelift.io.meshes import read_mesh
    from facelift.texture import pipeline

    g = read_mesh(subject / "ground_truth" / "mesh.ply", drop_unreferenced=False)
    T = d["case"].template
    sv = np.asarray(T.source_vertex)
    nb = d["n_body"]
    F_res = d["F"][:nb]
    tface = ~np.isnan(d["tuv"][:nb, 0, 0])
    tvs = np.unique(d["tv"][F_res[tface]].ravel())
    inface = np.zeros(len(g.V), bool)
    inface[sv[tvs[tvs >= 0]]] = True
    pk = np.zeros(len(g.V), bool)
    pk[sv[template_pocket_vertices(T)]] = True
    out = {}
    for name, V, F, region in (("truth", g.V, g.F, inface[g.F].all(1) & ~pk[g.F].all(1)),
                               ("result_view_charts", d["V"], d["F"], np.r_[tface & ~d["pocket"][:nb],
                                                                            np.zeros(len(d["F"]) - nb, bool)])):
        t = pipeline.texture_mesh(V, F, d["cams"], d["photos"])
        h = pipeline.holdout(V, F, t, d["cams"], d["photos"], d["hcam"], d["hphoto"], face_region=region)
        out[name] = {k: h[k] for k in ("holdout_psnr_db", "baseline_psnr_db", "holdout_ssim", "baseline_ssim",
                                       "face_pixels")}
    return out


def report(rows: dict, variants) -> str:
    subj = sorted(rows)
    lines = ["| variant | " + " | ".join(f"seed {s}" for s in subj)
             + " | median PSNR dB | median minus base dB | band | seam | interior | SSIM |",
             "|" + "---|" * (len(subj) + 7)]
    for v in variants:
        ps = [rows[s][v]["regions"]["all"]["psnr_db"] for s in subj]
        dv = [rows[s][v]["regions"]["all"]["psnr_db"] - rows[s]["base"]["regions"]["all"]["psnr_db"] for s in subj]
        reg = [statistics.median([rows[s][v]["regions"][k]["psnr_db"] for s in subj]) for k in ("band", "seam", "interior")]
        lines.append(f"| {v} | " + " | ".join(f"{p:.2f}" for p in ps) + f" | {statistics.median(ps):.2f} | "
                     f"{statistics.median(dv):+.2f} | " + " | ".join(f"{x:.2f}" for x in reg)
                     + f" | {statistics.median([rows[s][v]['ssim'] for s in subj]):.3f} |")
    share = {k: statistics.median([rows[s]["base"]["regions"][k]["error_share"] for s in subj])
             for k in ("band", "seam", "interior")}
    text = "\n".join(lines) + "\n\nShare of the base texture's squared error (median): " + ", ".join(
        f"{k} {v:.2f}" for k, v in share.items()) + " (pixels: " + ", ".join(
        f"{k} {statistics.median([rows[s]['base']['regions'][k]['pixels'] for s in subj])}" for k in share) + ").\n"
    if all("truth" in rows[s] for s in subj):
        lines = ["| seed | true body: texture dB | true body: per-vertex dB | result (view charts): texture dB | "
                 "result (view charts): per-vertex dB |", "|---|---|---|---|---|"]
        for s in subj:
            t, r = rows[s]["truth"]["truth"], rows[s]["truth"]["result_view_charts"]
            lines.append(f"| {s} | {t['holdout_psnr_db']:.2f} | {t['baseline_psnr_db']:.2f} | "
                         f"{r['holdout_psnr_db']:.2f} | {r['baseline_psnr_db']:.2f} |")
        med = {k: statistics.median([rows[s]["truth"][a][b] for s in subj])
               for k, (a, b) in {"tt": ("truth", "holdout_psnr_db"), "tb": ("truth", "baseline_psnr_db"),
                                 "rt": ("result_view_charts", "holdout_psnr_db"),
                                 "rb": ("result_view_charts", "baseline_psnr_db")}.items()}
        lines.append(f"| **median** | {med['tt']:.2f} | {med['tb']:.2f} | {med['rt']:.2f} | {med['rb']:.2f} |")
        text += "\nThe same pipeline on the true geometry:\n\n" + "\n".join(lines) + "\n"
    return text


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default="/tmp/bench_texture")
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--no-truth", action="store_true")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    a = ap.parse_args(argv)
    from facelift.io.atomic import atomic_write_json, atomic_write_text
    from facelift.texture import labels as labels_mod
    from facelift.texture import views

    variants = [v for v in a.variants.split(",") if v]
    if "base" not in variants:
        variants.insert(0, "base")
    work = Path(a.work)
    rows = {}
    for seed in range(a.subjects):
        d = load(work / f"run_{seed:03d}")
        q = views.view_quality(d["V"], d["F"], d["cams"])[0]
        pairs = labels_mod.face_adjacency(d["F"])
        rows[seed] = {}
        for v in variants:
            rows[seed][v] = variant(v, d, q, pairs)
            print(f"seed {seed} {v}: {rows[seed][v]['regions']['all']['psnr_db']} dB", flush=True)
        if not a.no_truth:
            rows[seed]["truth"] = truth(d, work / f"subject_{seed:03d}")
            print(f"seed {seed} truth: {rows[seed]['truth']}", flush=True)
    load_avg = open("/proc/loadavg").read().split()[0] if Path("/proc/loadavg").exists() else "?"
    text = ("# Texturing: what limits the held-out PSNR (issue 14)\n\n"
            f"{a.subjects} subjects of `bench_texture.py`; held-out face PSNR (dB) per variant, its median, the median "
            "per-subject difference to the default (`base`), the median PSNR per region (band: within 10 px of the "
            "face mask's border; seam: within 2 px of a seam face; interior: the rest) and SSIM. Variants: see "
            f"`benchmarks/bench_texture_ablation.py`. Load average {load_avg} on 2 cores.\n\n" + report(rows, variants))
    out = Path(a.out)
    atomic_write_text(out / "texture_ablation.md", text)
    atomic_write_json(out / "texture_ablation.json", {str(k): v for k, v in rows.items()})
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
