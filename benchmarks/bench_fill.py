"""The fill patches and the lower seam, attributed (issue 11: "seams that follow the surface").

    .venv/bin/python benchmarks/bench_fill.py CAPTURE_DIR... [--variants default,refine,adapt:1:4] [--out DIR] [--name fill_tuning]

Runs :func:`facelift.surgery.pipeline.run` on each capture of :mod:`bench_accuracy_raw` (a folder with
``case.json`` and ``ground_truth/``) for each variant (:data:`VARIANTS`: run() keywords) and says where the
true-face samples nearest a fill (or body) triangle are and why they are off (the ground truth is used only to
measure):

* **by seam segment**: each sample's nearest point on the seam (the external CPs' loop, in the template's
  order) names the segment (``throat-neck_l`` ...); per segment the fill's share, mean and *signed* error
  (> 0: the result lies outside the true surface, along the result face's normal), and the same for the mask
  within 6 mm of its shore (is the fill off because its neighbours are?);
* **the fill triangles' size** against their neighbours': each fill triangle's longest edge over the median
  edge of the non-fill faces sharing a vertex with its patch;
* **the seam's shape**: the body shore and the mask shore (loops of the result between body or mask and the
  fill / bridges), their *tortuosity* (length over the length of the loop smoothed by a Gaussian of
  :data:`SMOOTH_MM` along its arc) and the p95 distance of their vertices from the smoothed loop (the teeth).

Writes ``{name}.md`` and ``{name}.json`` into ``--out`` (default: print only).
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "benchmarks"))

#: variant -> run() keywords
VARIANTS = {
    "default": {},
    "refine": {"refine_holes": True},
    "paper_adapt": {"_pipeline": {"ADAPT_OPTIONS": {"step_share": 1.0, "falloff": 4.0}}},
    "shore40": {"_pipeline": {"SHORE_STRAIGHTEN": 0.4}},
}
#: the arc-length Gaussian (mm) the seam's loops are smoothed by to measure their teeth
SMOOTH_MM = 8.0
#: mask samples this close to the mask's shore (mm) are compared with the fill's
NEAR_SHORE_MM = 6.0


def variant_keywords(name: str) -> dict:
    """run() keywords of a variant: a :data:`VARIANTS` key, or ``adapt:SHARE:FALLOFF`` (the shore adaptation's
    ``step_share`` and ``falloff``, :data:`facelift.surgery.pipeline.ADAPT_OPTIONS`; the grid of fill.md)."""
    if name.startswith(("evidence:", "evipts:")):  # the evidence-based share (seam4.md): evidence:SIGMA:REACH (m);
        kind, sigma, reach = name.split(":")  # evipts: the skin points' offsets, not their depths under the body
        return {"_pipeline": {"ADAPT_EVIDENCE": {"sigma": float(sigma), "reach": float(reach)},
                              "ADAPT_EVIDENCE_DEPTH": kind == "evidence"}}
    if name.startswith("adapt:"):
        _, share, falloff = name.split(":")
        return {"_pipeline": {"ADAPT_OPTIONS": {"step_share": float(share), "falloff": float(falloff)}}}
    return VARIANTS[name]


def _samples(case, gt):
    from bench_accuracy_raw import face_samples

    return face_samples(case, gt)


def closest(P, V, F):
    """``(d (s,) m, face (s,), C (s, 3))``: each point's closest point on the mesh (libigl)."""
    import igl

    d2, f, C = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(V),
                                               np.ascontiguousarray(F, dtype=np.int64))
    return np.sqrt(np.maximum(d2, 0)), np.asarray(f, np.int64), np.asarray(C)


def signed_error(P, C, N):
    """``(s,)``: the result point ``C`` against the true point ``P`` along the result normal ``N`` (> 0: outside)."""
    return np.einsum("ij,ij->i", C - P, N)


def segment_of(P, loop_xyz):
    """``(s,) int``: the segment ``k`` (from loop point ``k`` to ``k + 1``, cyclic) nearest to each point."""
    A = loop_xyz
    B = np.roll(loop_xyz, -1, axis=0)
    AB = B - A
    t = np.einsum("skj,kj->sk", P[:, None, :] - A[None], AB) / np.maximum(np.einsum("kj,kj->k", AB, AB), 1e-300)
    X = A[None] + np.clip(t, 0, 1)[..., None] * AB[None]
    return np.argmin(((X - P[:, None, :]) ** 2).sum(-1), axis=1)


def smoothed_loop(X, sigma):
    """A closed polyline ``X (L, 3)`` smoothed by an arc-length Gaussian of width ``sigma`` (same units)."""
    seg = np.linalg.norm(np.roll(X, -1, axis=0) - X, axis=1)
    s = np.concatenate([[0.0], np.cumsum(seg)[:-1]])
    total = float(seg.sum())
    ds = np.abs(s[:, None] - s[None, :])
    ds = np.minimum(ds, total - ds)
    w = np.exp(-0.5 * (ds / sigma) ** 2) * (0.5 * (seg + np.roll(seg, 1)))[None, :]
    return (w @ X) / w.sum(1, keepdims=True)


def loop_teeth(X, sigma):
    """``(tortuosity, p95 distance from the smoothed loop)`` of a closed polyline (same units as ``X``)."""
    S = smoothed_loop(X, sigma)
    L = float(np.linalg.norm(np.roll(X, -1, axis=0) - X, axis=1).sum())
    Ls = float(np.linalg.norm(np.roll(S, -1, axis=0) - S, axis=1).sum())
    return L / max(Ls, 1e-300), float(np.percentile(np.linalg.norm(X - S, axis=1), 95))


def _shore_loops(V, F, kind):
    """The body shore and the mask shore of a result: the longest boundary loop of its body / mask faces."""
    from facelift.surgery.holes import hole_loops
    from facelift.surgery.kinds import FaceKind

    out = {}
    for name, k in (("body", FaceKind.BODY), ("mask", FaceKind.MASK)):
        loops = hole_loops(F[kind == k], V=V)
        out[name] = max(loops, key=len) if loops else np.zeros(0, np.int64)
    return out


def _patch_labels(F, fill):
    """``(m,) int``: the edge-connected component of each fill face (-1 elsewhere)."""
    import scipy.sparse as sp
    from scipy.sparse.csgraph import connected_components

    from facelift.geometry.topology import edge_groups

    idx = np.flatnonzero(fill)
    Ff = F[idx]
    g = edge_groups(Ff)
    pairs = g.order[g.start[g.count == 2]], g.order[g.start[g.count == 2] + 1]
    fa, fb = pairs[0] % len(Ff), pairs[1] % len(Ff)
    A = sp.coo_matrix((np.ones(len(fa)), (fa, fb)), shape=(len(Ff), len(Ff)))
    _, lab = connected_components(A, directed=False)
    out = np.full(len(F), -1)
    out[idx] = lab
    return out


def fill_sizes(V, F, kind) -> dict:
    """The fill triangles' longest edge against their patch's neighbours' median edge (ratios, per face)."""
    from facelift.surgery.kinds import FaceKind

    fill = kind == FaceKind.FILL
    if not fill.any():
        return {"faces": 0}
    lab = _patch_labels(F, fill)
    E = np.linalg.norm(V[F[:, [1, 2, 0]]] - V[F], axis=2)  # (m, 3) edge lengths
    longest = E.max(1)
    ratio = np.full(len(F), np.nan)
    n_lab = lab.max() + 1
    vert_lab = np.full(len(V), -1)
    for k in range(n_lab):  # patches are few (tens)
        fk = lab == k
        vert_lab[:] = -1
        vert_lab[F[fk].ravel()] = k
        nb = (~fill) & (vert_lab[F] == k).any(1)
        ref = float(np.median(E[nb])) if nb.any() else float(np.median(E[fk]))
        ratio[fk] = longest[fk] / ref
    r = ratio[fill]
    return {"faces": int(fill.sum()), "patches": int(n_lab), "ratio_median": float(np.median(r)),
            "ratio_p95": float(np.percentile(r, 95)), "ratio_max": float(r.max()),
            "longest_median_mm": float(np.median(longest[fill]) * 1000),
            "longest_p95_mm": float(np.percentile(longest[fill], 95) * 1000)}


def attribute(case, gt, res, P=None) -> dict:
    """Everything above for one result: by kind and seam segment, fill sizes, the shores' teeth."""
    from facelift.geometry.mesh import face_normals
    from facelift.surgery.kinds import FaceKind

    if P is None:
        P, _ = _samples(case, gt)
    T = case.template
    V, F, kind = res.mesh.V, res.mesh.F, np.asarray(res.face_kind)
    d, f, C = closest(P, V, F)
    N = face_normals(V, F)[f]
    s = signed_error(P, C, N) * 1000
    d = d * 1000
    k = kind[f]
    ext = T.external_loop()
    names = [T.cp_names[i] for i in ext]
    seg = segment_of(P, res.cp_xyz[ext])
    shores = _shore_loops(V, F, kind)
    # distance of each sample's result point to the mask shore (mm)
    from scipy.spatial import cKDTree

    ms = shores["mask"]
    d_shore = cKDTree(V[ms]).query(C)[0] * 1000 if len(ms) else np.full(len(P), np.inf)
    out = {"samples": int(len(P)), "mean_mm": float(d.mean()), "p95_mm": float(np.percentile(d, 95)), "kinds": {}}
    for kn, kv in (("mask", FaceKind.MASK), ("fill", FaceKind.FILL), ("bridge", FaceKind.BRIDGE), ("body", FaceKind.BODY)):
        m = k == kv
        if m.any():
            out["kinds"][kn] = {"share": float(m.mean()), "mean_mm": float(d[m].mean()), "signed_mm": float(s[m].mean()),
                                "outside": float((s[m] > 0).mean())}
    segs = {}
    for j in range(len(ext)):
        name = f"{names[j]}-{names[(j + 1) % len(ext)]}"
        row = {}
        for kn, m in (("fill", k == FaceKind.FILL), ("body", k == FaceKind.BODY),
                      ("mask_near", (k == FaceKind.MASK) & (d_shore < NEAR_SHORE_MM))):
            m = m & (seg == j)
            if m.any():
                row[kn] = [int(m.sum()), float(d[m].mean()), float(s[m].mean())]
        if row:
            segs[name] = row
    out["segments"] = segs
    out["sizes"] = fill_sizes(V, F, kind)
    teeth = {}
    for name, loop in shores.items():
        if len(loop) > 3:
            tort, p95 = loop_teeth(V[loop], SMOOTH_MM / 1000)
            teeth[name] = {"tortuosity": tort, "teeth_p95_mm": p95 * 1000, "vertices": int(len(loop))}
    out["teeth"] = teeth
    out["timings_s"] = {st: res.report["timings_s"].get(st) for st in ("cut", "bridge", "adapt", "fill", "repair", "total")}
    out["valid"] = bool(res.ok)
    return out


def run_capture(d: Path, variants) -> dict:
    from facelift.evaluation.bench import load_ground_truth
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    P, _ = _samples(case, gt)
    out = {}
    for v in variants:
        from facelift.surgery import pipeline as pl

        kw = dict(variant_keywords(v))
        consts = kw.pop("_pipeline", {})  # pipeline module constants for this variant, restored after it
        saved = {k: getattr(pl, k) for k in consts}
        t0 = time.perf_counter()
        try:
            for k, val in consts.items():
                setattr(pl, k, val)
            res = run(case, **kw)
        finally:
            for k, val in saved.items():
                setattr(pl, k, val)
        row = attribute(case, gt, res, P)
        row["wall_s"] = time.perf_counter() - t0
        out[v] = row
    return out


def _fmt(x, nd=2):
    return "—" if x is None else f"{x:.{nd}f}"


def tables(doc: dict) -> str:
    caps = doc["captures"]
    variants = doc["variants"]
    L = [f"# {doc['title']}", "", f"`benchmarks/bench_fill.py`, captures {', '.join(caps)}; {doc['when']}.", ""]
    L += ["| capture | variant | valid | mean / p95 (mm) | fill share / mean / signed (mm) | body share / mean / signed | "
          "fill faces (patches) | fill longest edge / neighbours' median: median, p95, max | body shore tortuosity / "
          "teeth p95 (mm) | mask shore tortuosity / teeth p95 | fill stage (s) |",
          "|---|---|---|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for c, rows in caps.items():
        for v in variants:
            r = rows[v]
            fk, bk = r["kinds"].get("fill"), r["kinds"].get("body")
            sz, th = r["sizes"], r["teeth"]
            L.append(f"| {c} | {v} | {'yes' if r['valid'] else 'NO'} | {r['mean_mm']:.3f} / {r['p95_mm']:.2f} | "
                     + (f"{100 * fk['share']:.1f} % / {fk['mean_mm']:.2f} / {fk['signed_mm']:+.2f}" if fk else "—") + " | "
                     + (f"{100 * bk['share']:.2f} % / {bk['mean_mm']:.2f} / {bk['signed_mm']:+.2f}" if bk else "—") + " | "
                     + (f"{sz['faces']} ({sz['patches']}) | {sz['ratio_median']:.2f}, {sz['ratio_p95']:.2f}, {sz['ratio_max']:.2f}"
                        if sz.get("faces") else "0 | —") + " | "
                     + " | ".join(f"{th[s]['tortuosity']:.3f} / {th[s]['teeth_p95_mm']:.2f}" if s in th else "—"
                                  for s in ("body", "mask"))
                     + f" | {_fmt(r['timings_s'].get('fill'), 3)} |")
    L += ["", "By seam segment (all captures pooled, first variant then the others): samples nearest a fill face, a "
          "body face, and a mask face within 6 mm of the mask's shore: count, mean error, mean signed error (mm; > 0: "
          "the result outside the truth).", ""]
    segs = sorted({s for rows in caps.values() for s in rows[variants[0]]["segments"]})
    L += ["| segment | variant | fill n / mean / signed | body n / mean / signed | mask near shore n / mean / signed |",
          "|---|---|---:|---:|---:|"]
    for sname in segs:
        for v in variants:
            cells = []
            for kn in ("fill", "body", "mask_near"):
                xs = [rows[v]["segments"].get(sname, {}).get(kn) for rows in caps.values()]
                xs = [x for x in xs if x]
                n = sum(x[0] for x in xs)
                if n:
                    mean = sum(x[0] * x[1] for x in xs) / n
                    sg = sum(x[0] * x[2] for x in xs) / n
                    cells.append(f"{n} / {mean:.2f} / {sg:+.2f}")
                else:
                    cells.append("—")
            L.append(f"| {sname} | {v} | " + " | ".join(cells) + " |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("captures", nargs="+")
    ap.add_argument("--variants", default="default")
    ap.add_argument("--out", default=None)
    ap.add_argument("--name", default="fill_tuning")
    ap.add_argument("--title", default="Fill patches and the lower seam (issue 11)")
    args = ap.parse_args(argv)
    variants = args.variants.split(",")
    caps = {}
    for c in args.captures:
        d = Path(c)
        caps[d.name] = run_capture(d, variants)
        print(d.name, {v: (round(r["mean_mm"], 3), round(r["p95_mm"], 2), r["kinds"].get("fill")) for v, r in caps[d.name].items()},
              flush=True)
    import os

    doc = {"title": args.title, "when": time.strftime("%Y-%m-%d %H:%M UTC", time.gmtime()) + f", load {os.getloadavg()[0]:.1f}",
           "variants": variants, "captures": caps}
    md = tables(doc)
    print(md)
    if args.out:
        from facelift.io.atomic import atomic_write_text as write_text

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / f"{args.name}.md", md)
        write_text(out / f"{args.name}.json", json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
