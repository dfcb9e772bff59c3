"""Robustness sweep (issue 9, item 5): every kind of visual hull, 2-6 photographs, clicks only.

At least 100 configurations over the hull flavours of ``facelift synth --hull``
(raw binary voxels, blurred, Taubin, Laplacian, quadric-decimated; Lewiner or
Lorensen marching cubes), voxels of 5-15 mm, 2-6 photographs with clicks only
(no ``points_3d``), 0-3 px click noise, random and extreme subjects, and faces
that are not MakeHuman morphs (``--bumps``: smooth random bumps of a few mm on
the head before the capture).

Each *capture* (subject, hull flavour, voxel, bumps) is synthesised once with
seven photographs (-60, -45, -30, 0, 30, 45, 60 degrees) and zero noise; each
*configuration* takes a subset of those photographs and draws fresh click
noise from the ground-truth projections (:func:`facelift.capture.synth.derive_case`),
so the photograph count and the noise vary on the same body.

Every configuration gives either a result or a one-line error.  A result is
judged by an **independent** check, not by facelift's own verdict:

* closed, edge-manifold, consistently oriented (trimesh);
* libigl's exact self-intersection finder (``igl.predicates``) on the result
  and on the input body: the result may have no more intersecting pairs than
  its input, and none whose faces lie within 3 cm of the face (the mask);
* no hole-filling patch inside the mask;

and the face error (true face -> mesh, mm) of the result and of the input body.

    PYTHONPATH=src taskset -c 1 .venv/bin/python benchmarks/bench_robustness.py [--limit N] [--quick]

Results are appended to ``benchmarks/results/robustness.jsonl`` one
configuration at a time (a rerun skips the ones already there) and
``benchmarks/results/robustness.md`` is rewritten after each.  Captures are
cached in ``benchmarks/work/robustness``.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: the photographs of every capture; configurations use subsets
CAPTURE_VIEWS = (-60.0, -45.0, -30.0, 0.0, 30.0, 45.0, 60.0)
VIEW_SUBSETS = {
    2: (-30.0, 30.0),
    3: (-45.0, 0.0, 45.0),
    4: (-60.0, -30.0, 30.0, 60.0),
    5: (-60.0, -30.0, 0.0, 30.0, 60.0),
    6: (-60.0, -45.0, -30.0, 30.0, 45.0, 60.0),
}

EXTREMES = {
    # name: (macros, modifiers); unspecified macros are 0.5
    "f_young_thin_asian": ({"gender": 0.0, "age": 0.5, "weight": 0.0, "muscle": 0.3, "height": 0.4,
                            "african": 0.0, "asian": 1.0, "caucasian": 0.0}, {}),
    "m_old_heavy_african": ({"gender": 1.0, "age": 1.0, "weight": 1.0, "muscle": 0.5, "height": 0.6,
                             "african": 1.0, "asian": 0.0, "caucasian": 0.0}, {}),
    "m_muscular_caucasian": ({"gender": 1.0, "age": 0.6, "weight": 0.5, "muscle": 1.0,
                              "african": 0.0, "asian": 0.0, "caucasian": 1.0}, {}),
    "child": ({"gender": 0.3, "age": 0.2, "weight": 0.5}, {}),
    "big_nose": ({"gender": 0.7, "age": 0.7}, {"nose/nose-scale-vert-decr|incr": 1.0,
                                               "nose/nose-scale-horiz-decr|incr": 1.0,
                                               "nose/nose-scale-depth-decr|incr": 1.0, "nose/nose-hump-decr|incr": 1.0,
                                               "nose/nose-volume-decr|incr": 1.0}),
    "small_nose": ({"gender": 0.2, "age": 0.55}, {"nose/nose-scale-vert-decr|incr": -1.0,
                                                  "nose/nose-scale-horiz-decr|incr": -1.0,
                                                  "nose/nose-scale-depth-decr|incr": -1.0,
                                                  "nose/nose-volume-decr|incr": -1.0}),
    "prominent_chin": ({"gender": 0.9, "age": 0.6}, {"chin/chin-prominent-decr|incr": 1.0,
                                                     "chin/chin-prognathism-decr|incr": 1.0,
                                                     "chin/chin-jaw-drop-decr|incr": 1.0, "chin/chin-width-decr|incr": 1.0}),
    "receding_chin": ({"gender": 0.4, "age": 0.8, "weight": 0.7}, {"chin/chin-prominent-decr|incr": -1.0,
                                                                    "chin/chin-prognathism-decr|incr": -1.0,
                                                                    "chin/chin-height-decr|incr": -1.0}),
}

FLAVOURS = (("raw", "lewiner"), ("blur", "lewiner"), ("taubin", "lewiner"), ("laplacian", "lewiner"),
            ("decimated", "lewiner"), ("raw", "lorensen"), ("blur", "lorensen"))
VOXELS_MM = (6, 8, 10, 12, 5, 15, 7, 9, 11, 14)
BUMPS_MM = (0, 3, 0, 5, 2, 0, 4)
#: (photographs, noise px) of the configurations of one capture, cycled with an offset per capture
PHOTO_NOISE = ((3, 1.0), (2, 1.0), (4, 0.0), (5, 2.0), (6, 3.0), (3, 2.0), (4, 1.0), (2, 0.5), (5, 0.0), (3, 3.0))


def extreme_params(name):
    from facelift.capture.subjects import default_params, validate_params

    macros, mods = EXTREMES[name]
    p = default_params()
    p["macros"].update(macros)
    p["modifiers"] = dict(mods)
    return validate_params(p, source=f"robustness subject {name}")


def captures(n: int):
    """``n`` capture settings: subjects, hull flavours, voxels and bumps cycled against each other."""
    names = list(EXTREMES)
    out = []
    for k in range(n):
        subj = names[k // 3] if k % 3 == 2 and k // 3 < len(names) else None
        hull, mc = FLAVOURS[k % len(FLAVOURS)]
        out.append({"key": f"c{k:03d}", "seed": 100 + k, "subject": subj or f"seed {100 + k}",
                    "hull": hull, "mc": mc, "voxel_mm": VOXELS_MM[k % len(VOXELS_MM)],
                    "bumps_mm": BUMPS_MM[k % len(BUMPS_MM)]})
    return out


def configurations(n_captures: int, per_capture: int):
    rows = []
    for k, cap in enumerate(captures(n_captures)):
        for j in range(per_capture):
            photos, noise = PHOTO_NOISE[(k + 3 * j) % len(PHOTO_NOISE)]
            rows.append({**cap, "config": f"{cap['key']}_p{photos}_n{noise:g}", "photos": photos, "noise": noise})
    return rows


def done_when(row: dict) -> bool:
    """Issue 9's "done when" kind of capture: raw or blurred hull, 6-12 mm voxels, 2 or 3 photographs."""
    return row["hull"] in ("raw", "blur") and 6 <= row["voxel_mm"] <= 12 and row["photos"] in (2, 3)


def ensure_capture(work: Path, cap: dict):
    """The capture's folder (synthesised once), or the synthesiser's one-line error."""
    from facelift.capture.synth import synthesize
    from facelift.errors import FaceliftError

    d = work / cap["key"]
    stamp = d / "bench_capture.json"
    want = {k: cap[k] for k in ("seed", "subject", "hull", "mc", "voxel_mm", "bumps_mm")}
    if stamp.is_file() and json.loads(stamp.read_text()) == want:
        return d, None
    err = work / f"{cap['key']}.error.json"
    if err.is_file() and json.loads(err.read_text()).get("capture") == want:
        return None, json.loads(err.read_text())["error"]
    params = extreme_params(cap["subject"]) if cap["subject"] in EXTREMES else None
    work.mkdir(parents=True, exist_ok=True)
    try:
        synthesize(d, seed=cap["seed"], params=params, voxel=cap["voxel_mm"] * 1e-3, views=CAPTURE_VIEWS,
                   noise=0.0, hull=cap["hull"], mc_method=cap["mc"], bumps=cap["bumps_mm"] * 1e-3, min_views=0)
    except FaceliftError as e:
        msg = f"{type(e).__name__}: {str(e).splitlines()[0]}"
        err.write_text(json.dumps({"capture": want, "error": msg}))
        return None, msg
    stamp.write_text(json.dumps(want, sort_keys=True))
    return d, None


def exact_pairs(V, F) -> np.ndarray:
    import igl.predicates

    _, p, _ = igl.predicates.find_self_intersections(np.ascontiguousarray(V, dtype=np.float64),
                                                     np.ascontiguousarray(F, dtype=np.int64), False)
    return np.asarray(p, np.int64).reshape(-1, 2)


def independent_check(res, body, near_m: float = 0.03) -> dict:
    """The result judged without facelift's verdict (trimesh topology, libigl exact predicates)."""
    import trimesh
    from scipy.spatial import cKDTree

    from facelift.surgery.pipeline import FACE_KIND
    from facelift.surgery.verdict import fill_patches_in_mask

    m = res.mesh
    tm = trimesh.Trimesh(m.V, m.F, process=False, validate=False)
    pr, pb = exact_pairs(m.V, m.F), exact_pairs(body.V, body.F)
    mask_v = np.unique(m.F[res.face_kind == FACE_KIND["mask"]])
    near = 0
    if len(pr) and len(mask_v):
        d, _ = cKDTree(m.V[mask_v]).query(m.V[m.F[np.unique(pr)]].reshape(-1, 3))
        near_faces = set(np.unique(pr)[(d.reshape(-1, 3) <= near_m).any(axis=1)].tolist())
        near = int(sum(1 for f, g in pr.tolist() if f in near_faces or g in near_faces))
    islands = fill_patches_in_mask(m.F, res.face_kind)
    ok = bool(tm.is_watertight and tm.is_winding_consistent and len(pr) <= len(pb) and near == 0 and not islands)
    return {"ok": ok, "watertight": bool(tm.is_watertight), "oriented": bool(tm.is_winding_consistent),
            "exact_pairs_result": int(len(pr)), "exact_pairs_input": int(len(pb)), "exact_pairs_near_face": near,
            "fill_patches_in_mask": islands}


def run_config(work: Path, row: dict, deform_options: dict | None = None, stereo_options: dict | None = None) -> dict:
    from facelift.capture.synth import derive_case
    from facelift.errors import FaceliftError
    from facelift.evaluation.bench import load_ground_truth
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    out = dict(row)
    t0 = time.perf_counter()
    d, err = ensure_capture(work / "captures", row)
    out["synth_s"] = round(time.perf_counter() - t0, 1)
    if d is None:
        out["outcome"] = "synth error"
        out["error"] = err
        return out
    names = json.loads((d / "case.json").read_text())["cameras"]
    by_az = {}
    for n in names:  # face_front, face_left_30, face_right_45 ...
        side, _, ang = n.partition("face_")[2].partition("_")
        az = 0.0 if side == "front" else float(ang) * (1 if side == "left" else -1)
        by_az[az] = n
    views = [by_az[a] for a in VIEW_SUBSETS[row["photos"]]]
    case_path = derive_case(d, work / "configs" / row["config"], views=views, noise=row["noise"],
                            seed=row["seed"] * 10 + row["photos"])
    try:
        case = load_case(case_path)
        t1 = time.perf_counter()
        res = run(case, deform_options=deform_options, **({"stereo_options": stereo_options} if stereo_options else {}))
        out["time_s"] = round(time.perf_counter() - t1, 2)
    except FaceliftError as e:
        out["outcome"] = "refused"
        out["error"] = f"{type(e).__name__}: {str(e).splitlines()[0]}"
        return out
    chk = independent_check(res, case.body)
    out["independent"] = chk
    c = res.report["checks"]
    out["facelift_valid"] = bool(res.ok)
    out["facelift_checks"] = {k: c.get(k) for k in ("self_intersections", "self_intersections_new",
                                                    "self_intersections_near_face", "self_intersections_input",
                                                    "degenerate_faces_area", "fill_patches_in_mask")}
    sub = res.report["counts"].get("subdivision", {})
    out["fallback"] = {k: sub.get(k) for k in ("new_vertices", "fallback_limited", "fallback_linear")}
    out["mask_repair"] = res.report["counts"].get("mask_repair")
    gt = load_ground_truth(d, case)
    ev = face_errors(case.template, gt, res.mesh, case.body, cameras=list(case.cameras.values()))
    out["face_mm"] = {"mean": round(ev["result"]["mean_mm"], 3), "p95": round(ev["result"]["p95_mm"], 2)}
    out["input_mm"] = {"mean": round(ev["input"]["mean_mm"], 3), "p95": round(ev["input"]["p95_mm"], 2)}
    out["outcome"] = "valid" if chk["ok"] and res.ok else ("INVALID" if not chk["ok"] else "facelift says invalid")
    return out


def _error_key(e: str) -> str:
    """An error's kind: the exception type and the start of the message."""
    if "clicked in" in e:
        return e.split(":")[0] + ": a CP clicked in one view"
    return " ".join(e.split()[:3]).rstrip(":")


def _error_kinds(rows) -> dict:
    out = {}
    for r in rows:
        if r.get("error"):
            k = _error_key(r["error"])
            out.setdefault(k, []).append(r["config"])
    return out


def _cut(r) -> int:
    """Mask faces the repair stage cut out (``counts.mask_repair.mask_faces_removed``)."""
    return int((r.get("mask_repair") or {}).get("mask_faces_removed") or 0)


def table(rows: list, planned: int, elapsed: float) -> str:
    done = len(rows)
    by = {}
    for r in rows:
        by[r["outcome"]] = by.get(r["outcome"], 0) + 1
    results = [r for r in rows if "independent" in r]
    halved = sum(1 for r in results if r["face_mm"]["mean"] <= 0.5 * r["input_mm"]["mean"])
    lines = [
        "# Robustness sweep (issue 9)",
        "",
        "Hull flavours of `facelift synth --hull` (and `--mc-method lorensen`), voxels 5-15 mm, 2-6 photographs with "
        "clicks only (no `points_3d`), 0-3 px click noise, random and extreme subjects, smooth random head bumps "
        "(`--bumps`, the true face outside the template's family). Each capture is synthesised once with 7 "
        "photographs and noise-free projections; each configuration takes a subset of the photographs and fresh "
        "noise (`facelift.capture.synth.derive_case`). A result is judged independently: watertight and oriented "
        "(trimesh), libigl's exact self-intersection finder on the result and on the input (no more pairs than the "
        "input, none within 3 cm of the face), no hole-filling patch inside the mask. Produced by "
        "`benchmarks/bench_robustness.py`; rows are written as they finish. Times are wall seconds of the surgery on "
        "a shared machine (this run: 2 cores, load average about 16), comparable only within one run.",
        "",
        f"**{done} of {planned} configurations done** (synthesis and surgery {elapsed / 60:.0f} min in all): "
        + ", ".join(f"{v} {k}" for k, v in sorted(by.items()))
        + (f"; {halved} of {len(results)} results have a mean face error at most half the input body's" if results else "")
        + (f"; the repair cut mask faces in {sum(1 for r in results if _cut(r))} of {len(results)} results "
           f"({sum(_cut(r) for r in results)} faces in all)" if results else "")
        + ".",
        "",
        "By photographs: " + "; ".join(
            f"{n}: " + ", ".join(f"{c} {k}" for k, c in sorted(
                {o: sum(1 for r in rows if r["photos"] == n and r["outcome"] == o) for o in by}.items()) if c)
            for n in sorted({r["photos"] for r in rows})) + ".",
        "",
        "Errors by kind: " + ("none" if not _error_kinds(rows) else "") + "; ".join(
            f"{k}: {len(v)} ({', '.join(sorted(v)[:6])}" + (", ..." if len(v) > 6 else "") + ")"
            for k, v in sorted(_error_kinds(rows).items())) + ".",
        "",
        "`refused`: facelift stopped with a one-line error naming the input. `INVALID`: facelift wrote a result and "
        "said it fails a check (exit 1). `synth error`: the capture generator itself failed (not facelift). "
        "Fallback: new vertices of the safe butterfly that were capped / put at the edge midpoint, of all new "
        "vertices. Mask faces cut: by the repair stage at the seam (`counts.mask_repair.mask_faces_removed`; "
        "the face should arrive whole).",
        "",
        "| config | subject | hull | voxel | bumps | photos | noise | outcome | exact pairs result / input | "
        "fallback capped / linear / new | mask faces cut | face mean / p95 mm (input) | time s |",
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|",
    ]
    for r in sorted(rows, key=lambda r: r["config"]):
        hull = r["hull"] + (" (lorensen)" if r["mc"] == "lorensen" else "")
        head = (f"| {r['config']} | {r['subject']} | {hull} | {r['voxel_mm']} mm | {r['bumps_mm']} mm | "
                f"{r['photos']} | {r['noise']:g} px | ")
        if "independent" not in r:
            lines.append(head + f"{r['outcome']}: {r.get('error', '')} | | | | | |")
            continue
        c, fb = r["independent"], r["fallback"]
        lines.append(head + f"{r['outcome']} | {c['exact_pairs_result']} / {c['exact_pairs_input']} | "
                     f"{fb['fallback_limited']} / {fb['fallback_linear']} / {fb['new_vertices']} | {_cut(r)} | "
                     f"{r['face_mm']['mean']:.2f} / {r['face_mm']['p95']:.1f} ({r['input_mm']['mean']:.2f}) | "
                     f"{r['time_s']:.1f} |")
    return "\n".join(lines) + "\n"


def fold_causes(case_json) -> dict:
    """Why plain butterfly folds a hull: properties of the edges around the faces it makes intersect.

    One level of :func:`facelift.surgery.subdivide.butterfly_subdivide` on the
    head region the pipeline refines; the new intersecting pairs (libigl's
    finder agrees, see the tests) point at their parent faces, and the split
    edges of those parents are compared with all split edges: an endpoint of
    irregular valence, a sliver beside the edge (smallest angle < 10 deg), a
    sharp crease (dihedral angle > 30 deg: voxel steps), a butterfly
    displacement above a quarter of the edge length.
    """
    from facelift.geometry.intersections import self_intersections
    from facelift.geometry.quality import triangle_quality
    from facelift.geometry.mesh import mean_edge_length
    from facelift.io.case import load_case
    from facelift.surgery import cut, pipeline, pyramids
    from facelift.surgery import subdivide as sd

    case = load_case(case_json)
    T = case.template
    tri = pipeline.triangulate_case(case)
    cp = pipeline.person_cps(case, tri)
    tcp = T.cp_positions()
    s_, R, _ = pyramids.similarity_from_points(tcp, cp)
    up = case.up if case.up is not None else R @ np.asarray(T.up, float)
    up = up / np.linalg.norm(up)
    body = case.body
    head = cut.head_region(body.V, body.F, cut.guillotine(body.V, body.F, cp[np.argmin(cp @ up)], up), cp)
    V, F = body.V, body.F
    plan = sd._plan(V, F, head)
    V2 = np.concatenate([V, plan.butterfly])
    children = np.flatnonzero(plan.split_faces[plan.face_parent])
    pairs = self_intersections(V2, plan.F2, faces=children)
    par = np.unique(plan.face_parent[pairs]) if len(pairs) else np.zeros(0, np.int64)
    E = plan.edges
    val = np.bincount(F.ravel(), minlength=len(V))
    a, b = V[E[:, 0]], V[E[:, 1]]
    ratio = np.linalg.norm(plan.butterfly - 0.5 * (a + b), axis=1) / np.linalg.norm(b - a, axis=1)
    ma = np.degrees(triangle_quality(V, F)["min_angle"])
    fn = sd._unit_normals(V, F)
    rows, cols = np.nonzero(plan.face_new >= 0)
    ids = plan.face_new[rows, cols]
    o = np.argsort(ids, kind="stable")
    first = np.searchsorted(ids[o], np.arange(len(E)))
    f1, f2 = rows[o][first], rows[o][np.minimum(first + 1, len(o) - 1)]
    dih = np.degrees(np.arccos(np.clip(np.einsum("ij,ij->i", fn[f1], fn[f2]), -1, 1)))
    inv = np.zeros(len(E), bool)
    e_in = plan.face_new[par]
    inv[e_in[e_in >= 0]] = True
    props = {"irregular valence": (val[E[:, 0]] != 6) | (val[E[:, 1]] != 6),
             "sliver beside (< 10 deg)": np.minimum(ma[f1], ma[f2]) < 10,
             "crease > 30 deg": dih > 30, "displacement > |ab| / 4": ratio > 0.25}
    return {"case": str(case_json), "new_pairs": int(len(pairs)), "parents": int(len(par)),
            "edges_involved": int(inv.sum()), "edges": int(len(E)),
            "share_involved": {k: float(v[inv].mean()) if inv.any() else None for k, v in props.items()},
            "share_all": {k: float(v.mean()) for k, v in props.items()},
            "target_edge_mm": float(s_ * mean_edge_length(T.mesh.V, T.mesh.F) * 1e3)}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--captures", type=int, default=26, help="captures (default 26)")
    ap.add_argument("--per-capture", type=int, default=4, help="configurations per capture (default 4)")
    ap.add_argument("--limit", type=int, default=None, help="stop after this many new configurations")
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "robustness"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--quick", action="store_true", help="4 captures x 2 configurations (smoke test)")
    ap.add_argument("--folds", nargs="+", metavar="CASE", help="only measure why plain butterfly folds these cases")
    ap.add_argument("--table-only", action="store_true", help="only rewrite the .md table from the .jsonl rows")
    ap.add_argument("--done-when", action="store_true",
                    help="only issue 9's done-when subset (raw and blurred hulls, 6-12 mm, 2-3 photographs): "
                         "robustness_donewhen.jsonl / .md")
    ap.add_argument("--only", nargs="+", metavar="CONFIG",
                    help="only these configurations (e.g. c020_p3_n1), appended to the .jsonl like any other run")
    ap.add_argument("--deform-options", default=None, metavar="JSON",
                    help='keywords of the default deformer, e.g. \'{"outward": false}\' (with --tag)')
    ap.add_argument("--stereo-options", default=None, metavar="JSON",
                    help='keywords of the stereo refinement, e.g. \'{"lid_search": 0.01}\' (with --tag)')
    ap.add_argument("--tag", default="", help="suffix of the output files' stem (e.g. _before)")
    a = ap.parse_args(argv)
    opts = json.loads(a.deform_options) if a.deform_options else None
    if a.folds:
        print("| case | intersecting pairs after one plain level | split edges of their parents | " + " | ".join(
            ["irregular valence", "sliver beside (< 10 deg)", "crease > 30 deg", "displacement > |ab| / 4"])
              + " |\n|---|---|---|---|---|---|---|")
        for c in a.folds:
            r = fold_causes(c)
            cells = [("-" if r["share_involved"][k] is None else f"{r['share_involved'][k]:.0%}")
                     + f" (all {r['share_all'][k]:.0%})" for k in r["share_all"]]
            print(f"| {Path(c).parent.name} | {r['new_pairs']} | {r['edges_involved']} / {r['edges']} | "
                  + " | ".join(cells) + " |")
        return 0
    if a.table_only:
        stem = "robustness_donewhen" if a.done_when else "robustness"
        out = Path(a.out)
        rows = [json.loads(l) for l in (out / f"{stem}.jsonl").read_text().splitlines() if l.strip()]
        plan = [r for r in configurations(a.captures, a.per_capture) if not a.done_when or done_when(r)]
        elapsed = sum(r.get("synth_s", 0) + r.get("time_s", 0) for r in rows)
        (out / f"{stem}.md").write_text(table(rows, len(plan), elapsed))
        return 0
    if a.quick:
        a.captures, a.per_capture = 4, 2
    work, out = Path(a.work), Path(a.out)
    out.mkdir(parents=True, exist_ok=True)
    stem = ("robustness_donewhen" if a.done_when else "robustness") + a.tag
    log_path = out / f"{stem}.jsonl"
    rows = [json.loads(l) for l in log_path.read_text().splitlines() if l.strip()] if log_path.is_file() else []
    done = {r["config"] for r in rows}
    plan = configurations(a.captures, a.per_capture)
    if a.done_when:
        plan = [r for r in plan if done_when(r)]
    n_planned = len(plan)  # the table counts the whole sweep, --only or not
    if a.only:
        plan = [r for r in plan if r["config"] in set(a.only)]
    t0 = time.perf_counter()
    elapsed0 = sum(r.get("synth_s", 0) + r.get("time_s", 0) for r in rows)
    new = 0
    for row in plan:
        if row["config"] in done:
            continue
        if a.limit is not None and new >= a.limit:
            break
        r = run_config(work, row, opts, json.loads(a.stereo_options) if a.stereo_options else None)
        rows.append(r)
        new += 1
        with log_path.open("a") as fh:
            fh.write(json.dumps(r) + "\n")
        (out / f"{stem}.md").write_text(table(rows, n_planned, elapsed0 + time.perf_counter() - t0))
        print(f"{r['config']:22s} {r['hull']:9s} {r['outcome']:10s} {r.get('error', '')[:100]}", file=sys.stderr,
              flush=True)
    (out / f"{stem}.md").write_text(table(rows, n_planned, elapsed0 + time.perf_counter() - t0))
    return 0


if __name__ == "__main__":
    sys.exit(main())
