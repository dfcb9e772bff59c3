"""Where the seam band's error comes from (issue 11): measurement only, ground truth used only here.

    .venv/bin/python benchmarks/bench_band.py [--work DIR] [--out benchmarks/results] [--tuning]
                                              [--captures t101,t102] [--variants default,oracle_ov,...]

On the captures of :mod:`bench_accuracy_raw` (the same synthesis, cached in ``--work``), the
default pipeline is run and then again with some CPs replaced by the true ones (an oracle
ablation: :func:`facelift.surgery.pipeline._triangulate` wrapped, nothing else changes):

- ``oracle_ov``: the CPs placed from one photograph + the hull (``one_view_hull``) -> true;
- ``oracle_ext``: every seam (external) CP -> true;
- ``oracle_all``: every CP -> true (what is left is the template's shape between CPs,
  the hull and the fills).

Per region of the band (the seam CPs' regions and the jaw, jaw angle and under the chin:
each true-face sample attributed to its nearest template CP, as in ``bench_accuracy_raw``):
the mean error per variant and, for the default, where the samples' closest result points
lie: on a body / fill / bridge face, or on a mask face at a distance from the mask's border
(the seam) of < 4, 4-12 or >= 12 mm (12 mm: the stereo stage's border margin), and the signed error
by region.  Writes ``band_attribution[_tuning].md`` and ``.json``; ``--groups``: the one-view CPs of
one group (:data:`GROUPS`) true at a time instead (``band_groups[_tuning].md``); ``--neck``: the neck's regions
(:data:`NECK`) split by where their samples' closest result points lie, signed, and how deep the truth and the
result lie inside the visual hull, for the default and :data:`NECK_VARIANTS` (``neck_attribution[_tuning].md``).
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

import bench_accuracy_raw as bar  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
BAND = ("neck", "throat", "ear_lobe", "tragus", "forehead", "temple", "jaw", "jaw_angle", "chin_under")
VARIANTS = {
    "default": "the default pipeline (stereo on)",
    "oracle_ov": "one-view (+hull) CPs replaced by the true CPs",
    "oracle_ext": "every seam (external) CP replaced by the true one",
    "oracle_all": "every CP replaced by the true one",
}
BINS = ("body", "fill", "bridge", "mask<4", "mask4-12", "mask>=12")


def _oracle(which, X_true, T):
    """A ``pipeline._triangulate`` replacement: the CPs of ``which`` (a predicate on (source, external)) set to the truth."""
    from facelift.surgery import pipeline as pl

    real = pl._triangulate

    def tri_oracle(case):
        tri, cp = real(case)
        src = {r["cp"]: r["source"] for r in tri.table()}
        cp = cp.copy()
        for i, n in enumerate(T.cp_names):
            if which(src.get(n, "given"), bool(T.cp_external[i])):
                cp[i] = X_true[i]
        return tri, cp
    return real, tri_oracle


def where(res, P):
    """(s,) bin index into :data:`BINS` and (s,) distance (mm) of each sample's closest result point to the mask border."""
    import igl
    from scipy.spatial import cKDTree

    from facelift.surgery.kinds import FaceKind

    V, F = res.mesh.V, np.asarray(res.mesh.F, np.int64)
    kind = np.asarray(res.face_kind)
    _, face, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(V), F)
    face = np.asarray(face, np.int64)
    in_mask = np.zeros(len(V), bool)
    in_mask[F[kind == FaceKind.MASK].ravel()] = True
    in_other = np.zeros(len(V), bool)
    in_other[F[kind != FaceKind.MASK].ravel()] = True
    seam = np.flatnonzero(in_mask & in_other)
    d = cKDTree(V[seam]).query(C)[0] * 1000
    k = kind[face]
    b = np.where(k == FaceKind.BODY, 0, np.where(k == FaceKind.FILL, 1, np.where(k == FaceKind.BRIDGE, 2,
                 np.where(d < 4, 3, np.where(d < 12, 4, 5)))))
    return b, d


def signed_by_region(P, gt, res, reg) -> dict:
    """Region -> [mean signed error (mm; > 0: the result outside the true surface), share outside]."""
    import igl

    from facelift.geometry.mesh import face_normals

    _, fg, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(gt.V),
                                               np.ascontiguousarray(gt.F, dtype=np.int64))
    Nt = face_normals(gt.V, gt.F)[np.asarray(fg, np.int64)]
    _, _, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(res.mesh.V),
                                              np.ascontiguousarray(res.mesh.F, dtype=np.int64))
    s = np.einsum("ij,ij->i", C - P, Nt) * 1000
    return {g: [float(s[reg == g].mean()), float((s[reg == g] > 0).mean())] for g in BAND if (reg == g).any()}


#: ``--groups``: one-view CP groups (base names, l+r merged) made true one group at a time
GROUPS = {"ear_lobe": ("ear_lobe",), "neck": ("neck",), "jaw": ("jaw",), "jaw_angle": ("jaw_angle",),
          "forehead_temple_tragus": ("forehead", "temple", "tragus"),
          "inner": ("brow_outer", "cheekbone", "eye_outer", "mouth_corner", "nose_wing")}


def run_groups(d: Path) -> dict:
    """Per :data:`GROUPS` key (and ``none``): mean / p95 (mm) with that group's one-view CPs true, the others as placed."""
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    P, _ = bar.face_samples(case, gt)
    base = [bar._base(n) for n in T.cp_names]
    out = {}
    for key, names in {"none": (), **GROUPS}.items():
        real = pl._triangulate
        real_tri = real

        def tri_o(case, names=names):
            tri, cp = real_tri(case)
            src = {r["cp"]: r["source"] for r in tri.table()}
            cp = cp.copy()
            for i, n in enumerate(T.cp_names):
                if base[i] in names and src.get(n) == "one_view_hull":
                    cp[i] = X_true[i]
            return tri, cp
        pl._triangulate = tri_o
        try:
            res = pl.run(case)
        finally:
            pl._triangulate = real
        e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
        out[key] = [float(e.mean()), float(np.percentile(e, 95))]
    return out


def groups_table(doc) -> str:
    subs = doc["subjects"]
    L = [f"# One-view CP groups made true one at a time ({doc['set']} captures: {', '.join(subs)})", "",
         "`benchmarks/bench_band.py --groups`: the default pipeline with one group's one-view CPs (l+r) replaced by "
         "the true CPs, the others as placed. mm.", "",
         "| group | median mean / p95 | mean change of the mean | of the p95 | captures better / worse (0.005 mm) |",
         "|---|---:|---:|---:|---:|"]
    for g in ["none", *GROUPS]:
        dm = [s[g][0] - s["none"][0] for s in subs.values()]
        dp = [s[g][1] - s["none"][1] for s in subs.values()]
        L.append(f"| {', '.join(GROUPS[g]) if g in GROUPS else 'none (the default)'} | {statistics.median(s[g][0] for s in subs.values()):.3f} / "
                 f"{statistics.median(s[g][1] for s in subs.values()):.2f} | {statistics.mean(dm):+.3f} | "
                 f"{statistics.mean(dp):+.2f} | {sum(x < -0.005 for x in dm)} / {sum(x > 0.005 for x in dm)} |")
    return "\n".join(L) + "\n"


#: ``--neck``: the regions and the variants (run() keywords) split
NECK = ("neck", "throat", "chin_under", "jaw_angle")
NECK_VARIANTS = {"default": ("the default pipeline", {}),
                 "noloose": ("the default without the hull's looseness read in the photographs (the default until "
                             "session 8)", {"deform_options": {"looseness": None}})}


def run_neck(d: Path) -> dict:
    """Per :data:`NECK_VARIANTS` key: mean / p95 and, per :data:`NECK` region and :data:`BINS` bin, the share of
    the region's samples, their mean error and mean signed error (mm, > 0: outside the truth); per region the
    median depth inside the visual hull of the true samples and of their closest result points (mm)."""
    import igl

    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    P, near = bar.face_samples(case, gt)
    reg = np.array([bar._base(n) for n in T.cp_names])[near]
    bV, bF = np.ascontiguousarray(case.body.V), np.ascontiguousarray(case.body.F, dtype=np.int64)
    depth_true = -igl.signed_distance(np.ascontiguousarray(P), bV, bF)[0] * 1000
    out = {}
    for v, (_, kw) in NECK_VARIANTS.items():
        res = pl.run(case, **kw)
        e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
        _, _, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(res.mesh.V),
                                                  np.ascontiguousarray(res.mesh.F, dtype=np.int64))
        depth_res = -igl.signed_distance(np.ascontiguousarray(C), bV, bF)[0] * 1000
        _, fg, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(gt.V),
                                                   np.ascontiguousarray(gt.F, dtype=np.int64))
        from facelift.geometry.mesh import face_normals

        sgn = np.einsum("ij,ij->i", C - P, face_normals(gt.V, gt.F)[np.asarray(fg, np.int64)]) * 1000
        b, _ = where(res, P)
        row = {"mean_mm": float(e.mean()), "p95_mm": float(np.percentile(e, 95)), "valid": bool(res.ok), "region": {}}
        for g in NECK:
            m = reg == g
            if not m.any():
                continue
            bins = {}
            for j, name in enumerate(BINS):
                k = m & (b == j)
                bins[name] = [float(k.sum() / m.sum()), float(e[k].mean()) if k.any() else None,
                              float(sgn[k].mean()) if k.any() else None]
            row["region"][g] = {"share": float(m.mean()), "mean": float(e[m].mean()), "signed": float(sgn[m].mean()),
                                "depth_true": float(np.median(depth_true[m])), "depth_result": float(np.median(depth_res[m])),
                                "bins": bins}
        out[v] = row
    return out


def neck_table(doc) -> str:
    subs = doc["subjects"]
    L = [f"# The neck's regions, attributed ({doc['set']} captures: {', '.join(subs)})", "",
         "`benchmarks/bench_band.py --neck`; ground truth used for measurement only. Each true-face sample of a region "
         "(nearest template CP, l+r merged) goes to the kind of its closest result face, the mask's split by the "
         "distance to the mask's border (the seam). Cells: share of the region's samples / mean error / mean signed "
         "error (mm, > 0: the result outside the true surface), means over captures. Depth: median depth inside the "
         "visual hull of the true samples and of their closest result points (mm).", ""]
    for v, (label, _) in NECK_VARIANTS.items():
        rows = [s[v] for s in subs.values()]
        L += [f"## `{v}`: {label}", "",
              f"median mean / p95 {statistics.median(r['mean_mm'] for r in rows):.3f} / "
              f"{statistics.median(r['p95_mm'] for r in rows):.2f} mm; per capture "
              + ", ".join(f"{n} {s[v]['mean_mm']:.3f} / {s[v]['p95_mm']:.2f}" for n, s in subs.items()), "",
              "| region | share | mean | signed | depth true / result | " + " | ".join(BINS) + " |",
              "|---|---:|---:|---:|---:|" + "---:|" * len(BINS)]
        for g in NECK:
            rr = [r["region"][g] for r in rows if g in r["region"]]
            cells = []
            for name in BINS:
                sh = statistics.mean(x["bins"][name][0] for x in rr)
                er = [x["bins"][name][1] for x in rr if x["bins"][name][1] is not None]
                sg = [x["bins"][name][2] for x in rr if x["bins"][name][2] is not None]
                cells.append(f"{sh * 100:.0f} % / {statistics.mean(er):.2f} / {statistics.mean(sg):+.2f}"
                             if er and sh > 0.005 else f"{sh * 100:.0f} %")
            L.append(f"| `{g}` | {statistics.mean(x['share'] for x in rr) * 100:.1f} % | "
                     f"{statistics.mean(x['mean'] for x in rr):.2f} | {statistics.mean(x['signed'] for x in rr):+.2f} | "
                     f"{statistics.mean(x['depth_true'] for x in rr):.1f} / {statistics.mean(x['depth_result'] for x in rr):.1f} | "
                     + " | ".join(cells) + " |")
        L.append("")
    return "\n".join(L)


def run_capture(d: Path, variants) -> dict:
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import surface_distance
    from facelift.io.case import load_case
    from facelift.surgery import pipeline as pl

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())["points"]
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    P, near = bar.face_samples(case, gt)
    groups = np.array([bar._base(n) for n in T.cp_names])
    reg = groups[near]
    preds = {"default": None,
             "oracle_ov": lambda s, e: s == "one_view_hull",
             "oracle_ext": lambda s, e: e,
             "oracle_all": lambda s, e: True}
    out = {}
    for v in variants:
        real = pl._triangulate
        if preds[v] is not None:
            _, pl._triangulate = _oracle(preds[v], X_true, T)
        try:
            res = pl.run(case)
        finally:
            pl._triangulate = real
        e = surface_distance(P, res.mesh.V, res.mesh.F) * 1000
        row = {"mean_mm": float(e.mean()), "p95_mm": float(np.percentile(e, 95)), "valid": bool(res.ok),
               "region": {g: [float((reg == g).mean()), float(e[reg == g].mean()) if (reg == g).any() else None]
                          for g in BAND}}
        src = {n: s["source"] for n, s in res.report["cp_sources"].items()}
        row["one_view_ext"] = [n for i, n in enumerate(T.cp_names) if T.cp_external[i] and src.get(n) == "one_view_hull"]
        if v == "default":
            row["signed_mm"] = signed_by_region(P, gt, res, reg)
            b, dist = where(res, P)
            row["bins"] = {g: {BINS[j]: [float((b[reg == g] == j).mean()),
                                         float(e[reg == g][b[reg == g] == j].mean()) if (b[reg == g] == j).any() else None]
                               for j in range(len(BINS))} for g in BAND}
            row["seam_dist_median_mm"] = {g: float(np.median(dist[reg == g])) for g in BAND if (reg == g).any()}
            err = np.linalg.norm(res.cp_xyz - X_true, axis=1) * 1000
            row["cp_err"] = {n: [src.get(n), bool(T.cp_external[i]), float(err[i])] for i, n in enumerate(T.cp_names)}
        out[v] = row
    return out


def tables(doc) -> str:
    subs, variants = doc["subjects"], doc["variants"]
    L = [f"# The seam band's error, attributed ({doc['set']} captures: {', '.join(subs)})", "",
         "`benchmarks/bench_band.py`; ground truth used for measurement only. Means over captures (mm).", "",
         "| variant | median mean | median p95 | valid | " + " | ".join(f"`{g}`" for g in BAND) + " |",
         "|---|---:|---:|---:|" + "---:|" * len(BAND)]
    for v in variants:
        rows = [s[v] for s in subs.values()]

        def rm(g):
            x = [r["region"][g][1] for r in rows if r["region"][g][1] is not None]
            return statistics.mean(x) if x else float("nan")
        L.append(f"| `{v}`: {VARIANTS[v]} | {statistics.median(r['mean_mm'] for r in rows):.3f} | "
                 f"{statistics.median(r['p95_mm'] for r in rows):.2f} | {sum(r['valid'] for r in rows)}/{len(rows)} | "
                 + " | ".join(f"{rm(g):.2f}" for g in BAND) + " |")
    L += ["", "Per capture, mean / p95 (mm):", "", "| capture | " + " | ".join(f"`{v}`" for v in variants) + " |",
          "|---|" + "---:|" * len(variants)]
    for n, s in subs.items():
        L.append(f"| {n} | " + " | ".join(f"{s[v]['mean_mm']:.2f} / {s[v]['p95_mm']:.2f}" for v in variants) + " |")
    L += ["", "Default: where each band region's samples' closest result points lie: share / mean error (mm), "
          "means over captures; mask split by distance to the mask's border (the seam).", "",
          "| region | share of face | median seam distance (mm) | " + " | ".join(BINS) + " |",
          "|---|---:|---:|" + "---:|" * len(BINS)]
    for g in BAND:
        cells = []
        for b in BINS:
            sh = statistics.mean(s["default"]["bins"][g][b][0] for s in subs.values())
            er = [s["default"]["bins"][g][b][1] for s in subs.values() if s["default"]["bins"][g][b][1] is not None]
            cells.append(f"{sh * 100:.0f} % / {statistics.mean(er):.2f}" if er and sh > 0.005 else f"{sh * 100:.0f} %")
        share = statistics.mean(s["default"]["region"][g][0] for s in subs.values())
        sd = statistics.median(s["default"]["seam_dist_median_mm"].get(g, float("nan")) for s in subs.values())
        L.append(f"| `{g}` | {share * 100:.1f} % | {sd:.1f} | " + " | ".join(cells) + " |")
    L += ["", "Default: signed error by region (mm, > 0: the result outside the true surface; mean over captures) "
          "and the share of samples outside:", "", "| region | signed mean | outside | per capture |", "|---|---:|---:|---|"]
    for g in BAND:
        v = [s["default"]["signed_mm"][g] for s in subs.values() if g in s["default"].get("signed_mm", {})]
        if v:
            L.append(f"| `{g}` | {statistics.mean(x[0] for x in v):+.2f} | {statistics.mean(x[1] for x in v) * 100:.0f} % | "
                     + " ".join(f"{x[0]:+.1f}" for x in v) + " |")
    L += ["", "Seam CPs placed from one photograph + the hull, per capture (default; 3D error, mm):", ""]
    for n, s in subs.items():
        ce = s["default"]["cp_err"]
        ov = [(k, v[2]) for k, v in ce.items() if v[0] == "one_view_hull" and v[1]]
        L.append(f"- {n}: " + (", ".join(f"{k} {x:.1f}" for k, x in ov) if ov else "none"))
    return "\n".join(L) + "\n"



def _write_doc(out: Path, stem: str, tuning: bool, subs: dict, table) -> int:
    """``stem[_tuning].json`` and its ``table(doc)`` as ``.md`` in ``out``, atomically; 0."""
    doc = {"set": "tuning" if tuning else "evaluation", "subjects": subs}
    stem = f"{stem}_tuning" if tuning else stem
    atomic_write_text(out / f"{stem}.json", json.dumps(doc, separators=(",", ":")))
    atomic_write_text(out / f"{stem}.md", table(doc))
    print(f"wrote {out / stem}.md")
    return 0

def main(argv=None) -> int:
    from facelift.io.atomic import atomic_write_text

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "cases_raw"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--tuning", action="store_true")
    ap.add_argument("--captures", default=None)
    ap.add_argument("--variants", default=",".join(VARIANTS))
    ap.add_argument("--groups", action="store_true", help="the one-view groups one at a time (band_groups[_tuning].md)")
    ap.add_argument("--neck", action="store_true", help="the neck's regions split by result kind, signed "
                                                         "(neck_attribution[_tuning].md)")
    args = ap.parse_args(argv)
    pool = bar.TUNING if args.tuning else bar.CAPTURES
    names = list(pool) if args.captures is None else args.captures.split(",")
    if args.neck:
        subs = {}
        for n in names:
            subs[n] = run_neck(bar.ensure(Path(args.work), n, pool[n]))
            print(n, " ".join(f"{k} {v['mean_mm']:.3f}/{v['p95_mm']:.2f}" for k, v in subs[n].items()), flush=True)
        return _write_doc(Path(args.out), "neck_attribution", args.tuning, subs, neck_table)
    if args.groups:
        subs = {}
        for n in names:
            subs[n] = run_groups(bar.ensure(Path(args.work), n, pool[n]))
            print(n, " ".join(f"{k} {v[0]:.3f}/{v[1]:.2f}" for k, v in subs[n].items()), flush=True)
        return _write_doc(Path(args.out), "band_groups", args.tuning, subs, groups_table)
    variants = args.variants.split(",")
    work = Path(args.work)
    subs = {}
    for n in names:
        subs[n] = run_capture(bar.ensure(work, n, pool[n]), variants)
        print(n, " ".join(f"{v} {r['mean_mm']:.3f}/{r['p95_mm']:.2f}" for v, r in subs[n].items()), flush=True)
    doc = {"set": "tuning" if args.tuning else "evaluation", "variants": variants, "subjects": subs}
    stem = "band_attribution_tuning" if args.tuning else "band_attribution"
    out = Path(args.out)
    atomic_write_text(out / f"{stem}.json", json.dumps(doc, separators=(",", ":")))
    atomic_write_text(out / f"{stem}.md", tables(doc))
    print(f"wrote {out / stem}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
