"""The lower seam's shore, point by point: which side is right, and what the photographs say there (issue 11).

    .venv/bin/python benchmarks/bench_seam4.py CAPTURE_DIR... [--out DIR] [--name seam4_attr_tuning]

Runs the default pipeline on each capture (a folder with ``case.json`` and ``ground_truth/``) with the shore
adaptation's inputs recorded (:func:`facelift.surgery.holes.adapt_shores`) and, for every mask-shore vertex that
is not a CP, reads (the ground truth only to measure):

* its seam segment (pair of consecutive external CPs), the full step ``b`` to the body surface continued into the
  gap (along the body's normal ``n_c``; > 0 outwards) and where the true surface is along the same line (``t``,
  the ray ``m + t n_c`` against the true mesh), so the *ideal share* ``t / b`` (clipped to [0, 1]);
* the evidence: (a) the hull's looseness readings on its outline in the photographs
  (:func:`facelift.surgery.pipeline._hull_looseness`) as true-skin points ``a - L n``: the offset along ``n_c`` of
  the nearest one and its tangential distance; (b) each photograph's grazing angle at the point (``|n_c . ray|``).

Prints / writes a table by segment: the error of the meeting point (mm) with the halfway share, the paper's full
move, the ideal share and the evidence rule (:func:`facelift.surgery.holes.evidence_share`).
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


#: the evidence rule's options measured when the pipeline's :data:`facelift.surgery.pipeline.ADAPT_EVIDENCE` is off
EVIDENCE = {"sigma": 0.01, "reach": 0.02}


def _ray_hits(P, D, V, F, reach=0.04):
    """``(k,)`` signed ``t`` of the hit of ``P + t D`` nearest ``t = 0`` on ``(V, F)`` (nan: none within ``reach``)."""
    import trimesh

    m = trimesh.Trimesh(V, F, process=False)
    t = np.full(len(P), np.nan)
    for sgn in (1.0, -1.0):
        loc, ri, _ = m.ray.intersects_location(P, sgn * D, multiple_hits=True)
        if len(ri) == 0:
            continue
        tt = sgn * np.einsum("ij,ij->i", loc - P[ri], sgn * D[ri])
        ok = np.abs(tt) <= reach
        for r, v in zip(ri[ok], tt[ok]):
            if np.isnan(t[r]) or abs(v) < abs(t[r]):
                t[r] = v
    return t


def run_capture(d: Path) -> dict:
    from facelift.evaluation.bench import load_ground_truth
    from facelift.geometry.mesh import vertex_normals
    from facelift.io.case import load_case
    from facelift.surgery import holes, pipeline as pl
    from facelift.surgery.kinds import FaceKind

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    rec = {}
    orig_adapt, orig_loose = holes.adapt_shores, pl._with_looseness

    def adapt(V, F, face_side, cps, **kw):
        rec["adapt"] = (np.array(V), np.array(F), np.array(face_side), np.array(cps), kw)
        out = orig_adapt(V, F, face_side, cps, **kw)
        rec["after"] = out
        return out

    def loose(case_, cp, placed, deform_options, read_photo):
        o, rep = orig_loose(case_, cp, placed, deform_options, read_photo)
        rec["looseness"] = o["looseness"]
        return o, rep

    holes.adapt_shores, pl._with_looseness = adapt, loose
    try:
        res = pl.run(case)
    finally:
        holes.adapt_shores, pl._with_looseness = orig_adapt, orig_loose
    V, F, side, cps, kw = rec["adapt"]
    Fb, Fm = F[side == FaceKind.BODY], F[side == FaceKind.MASK]
    body_loop, mask_loop = holes._one_shore_each(Fb, Fm)
    is_cp = np.zeros(len(V), bool)
    is_cp[cps] = True
    mv, d_shore, _, _ = holes._shore_steps(V, Fb, body_loop, mask_loop, is_cp, cps, "quadric", 24)
    b = np.linalg.norm(d_shore, axis=1)
    # n_c: the body normal the step is along (sign: outwards); b signed along it
    vn_b = vertex_normals(V, Fb, at=body_loop)
    A_, B_ = V[body_loop], V[np.roll(body_loop, -1)]
    _, j, t, _ = holes._closest_on_segments(V[mv], A_, B_)
    nc = (1 - t)[:, None] * vn_b[body_loop[j]] + t[:, None] * vn_b[np.roll(body_loop, -1)[j]]
    nc /= np.linalg.norm(nc, axis=1, keepdims=True)
    b = np.einsum("ij,ij->i", d_shore, nc)  # the full move's offset along n_c (> 0: out)
    t_true = _ray_hits(V[mv], nc, gt.V, gt.F)
    # evidence (a): the looseness readings as true-skin points
    A, L = rec["looseness"] if isinstance(rec.get("looseness"), tuple) else (np.zeros((0, 3)), np.zeros(0))
    ev = pl._looseness_skin(case.body, (A, L))
    opts = pl.ADAPT_EVIDENCE or EVIDENCE
    share_ev, conf = holes.evidence_share(V[mv], nc, b, ev, default=pl.ADAPT_OPTIONS["step_share"], **opts)
    # segments
    T = case.template
    ext = T.external_loop()
    names = [T.cp_names[i] for i in ext]
    from bench_fill import segment_of

    seg = segment_of(V[mv], res.cp_xyz[ext])
    # evidence (b): each photograph's angle at the point (cos between n_c and the direction to the camera)
    C = np.array([c.center for c in case.cameras.values()])
    to = C[None] - V[mv][:, None]
    cos = np.einsum("kcj,kj->kc", to / np.linalg.norm(to, axis=2, keepdims=True), nc)
    raw = dict(M=V[mv], N=nc, b=b, t=t_true, skin=ev, seg=seg, names=np.array(names), cos=cos)
    rows = []
    for k in range(len(mv)):
        rows.append(dict(seg=f"{names[seg[k]]}-{names[(seg[k] + 1) % len(ext)]}", b=float(b[k] * 1000),
                         seen=int((cos[k] > 0.3).sum()), outline=bool((np.abs(cos[k]) < 0.15).any()),
                         t=float(t_true[k] * 1000) if np.isfinite(t_true[k]) else None,
                         share_ev=float(share_ev[k]), conf=float(conf[k])))
    return {"rows": rows, "readings": int(len(A)), "raw": raw}


def summarise(caps: dict) -> str:
    L = ["| capture | segment | n | step b (mm, > 0 out) | truth t | ideal share (median) | err halfway | err full | "
         "err none | err ideal | err evidence | evidence conf (mean) | photos seeing (cos > 0.3, mean) | on an outline "
         "(some photo's cos < 0.15) |", "|---|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    lower = ("throat-neck_l", "neck_r-throat")
    pooled = {"pooled": {"rows": [r for doc in caps.values() for r in doc["rows"]]}}
    for c, doc in {**caps, **pooled}.items():
        rows = [r for r in doc["rows"] if r["t"] is not None]
        segs = sorted({r["seg"] for r in rows}) if c != "pooled" else []
        for s in segs + ["lower seam", "all"]:
            rs = [r for r in rows if s == "all" or r["seg"] == s or (s == "lower seam" and r["seg"] in lower)]
            if not rs:
                continue
            b = np.array([r["b"] for r in rs])
            t = np.array([r["t"] for r in rs])
            se = np.array([r["share_ev"] for r in rs])
            cf = np.array([r["conf"] for r in rs])
            ideal = np.clip(np.where(np.abs(b) > 1e-6, t / np.where(np.abs(b) > 1e-6, b, 1), 0.5), 0, 1)
            e = lambda sh: float(np.mean(np.abs(sh * b - t)))  # noqa: E731
            L.append(f"| {c} | {s} | {len(rs)} | {np.mean(b):+.2f} | {np.mean(t):+.2f} | {np.median(ideal):.2f} | "
                     f"{e(0.5):.2f} | {e(1.0):.2f} | {e(0.0):.2f} | {e(ideal):.2f} | {e(se):.2f} | {cf.mean():.2f} | "
                     f"{np.mean([r['seen'] for r in rs]):.1f} | {100 * np.mean([r['outline'] for r in rs]):.0f} % |")
    return "\n".join(L) + "\n"


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("captures", nargs="+")
    ap.add_argument("--out", default=None)
    ap.add_argument("--name", default="seam4_attr_tuning")
    args = ap.parse_args(argv)
    caps = {}
    for c in args.captures:
        d = Path(c)
        t0 = time.perf_counter()
        caps[d.name] = run_capture(d)
        if args.out:
            Path(args.out).mkdir(parents=True, exist_ok=True)
            np.savez(Path(args.out) / f"{d.name}_shore.npz", **caps[d.name].pop("raw"))
        else:
            caps[d.name].pop("raw")
        print(d.name, f"{time.perf_counter() - t0:.1f} s", flush=True)
    md = summarise(caps)
    print(md)
    if args.out:
        from facelift.io.atomic import atomic_write_text as write_text

        out = Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        write_text(out / f"{args.name}.md", md)
        write_text(out / f"{args.name}.json", json.dumps(caps))
    return 0


if __name__ == "__main__":
    sys.exit(main())
