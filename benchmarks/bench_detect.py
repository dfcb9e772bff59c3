"""Automatic CP detection against the true projections, and the face error it gives (issue 13).

    .venv/bin/python benchmarks/bench_detect.py [--subjects 5] [--first-seed 0] [--variants G:C:R,...] [--no-run]

For each subject one synthetic capture (``facelift synth``: 1 px click noise,
five photographs at -60, -30, 0, 30, 60 degrees) is made and cached in
``benchmarks/work/detect``.  Seeds 0.. are disjoint from the map's training
subjects (1000..1039, scripts/fit_landmark_map.py).

1. **Per-CP pixel error** of the detections kept by ``facelift detect``
   (after the multi-view check) against the noise-free true projections,
   over the CPs the capture's depth test says a person can see, grouped by
   view angle (0, 30, 60 degrees): median, p95, the share of visible CPs
   proposed, hidden CPs proposed, photographs without a face (failure rate);
   with the multi-view proposals (``reproject_missing``, the default of
   ``facelift detect``) and, from the same model runs, without them (the
   model's own proposals only).
2. **Confidence against error**: median error per confidence bin.
3. **Face error** (``facelift eval``'s measure) of ``run`` with the clicked
   CPs and of ``run --auto`` on the same case with its clicks removed, for
   each setting (``max_expected_error`` in face widths, ``min_confidence``,
   ``max_reprojection_px``); the ratio of the means is the issue's target
   (<= 1.25).

Writes ``benchmarks/results/detect.md`` and ``detect.json``.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
VIEWS = (-60, -30, 0, 30, 60)
REASONS = ("no face", "not detectable", "expected hidden", "gate", "outside", "multi-view check", "confidence")


def capture(work: Path, seed: int, views=VIEWS, distortion=None) -> Path:
    """The cached case of ``seed`` (made once; no texture photographs: detection does not use them)."""
    from facelift.capture.synth import synthesize

    d = work / f"seed_{seed:03d}"
    if not (d / "case.json").is_file():
        synthesize(d, seed=seed, views=list(views), noise=1.0, ring_photos=False, holdout=False,
                   distortion=distortion)
    return d


def angle_of(cam: str) -> int:
    return 0 if cam == "face_front" else int(cam.rsplit("_", 1)[-1])


def _why_not(ph, i, cp, det, lmap, gate, reprojected=frozenset()) -> str | None:
    """Why CP ``i`` of photo ``ph`` is not among the detector's kept proposals (None: it is; a reprojected proposal
    is not the detector's: its row says why the detector gave none)."""
    from facelift.detection.mapping import visibility

    if cp in det.points_2d.get(ph.camera, {}) and (ph.camera, cp) not in reprojected:
        return None
    if not ph.found:
        return "no face"
    if not lmap.detectable[i]:
        return "not detectable"
    if visibility(ph.yaw_deg, lmap)[i] < 0.5:
        return "expected hidden"
    if not (np.isfinite(ph.expected_px[i]) and ph.expected_px[i] <= gate * ph.face_width_px):
        return "gate"
    if not ph.proposed[i]:
        return "outside"
    if any(o["camera"] == ph.camera and o["cp"] == cp for o in det.outliers):
        return "multi-view check"
    return "confidence"


def pixel_errors(case, det, gt, gate=None) -> list[dict]:
    """One row per (photo, visible CP): angle, proposed, error px, confidence, why not proposed; plus hidden CPs
    proposed."""
    from facelift.detection.mapping import MAX_MEDIAN_ERROR, load_map

    lmap = load_map(case.template)
    gate = MAX_MEDIAN_ERROR if gate is None else gate
    rep = {(r["camera"], r["cp"]): r.get("replaced") is not None for r in getattr(det, "reprojected", [])}
    rows = []
    for v, ph in det.photos.items():
        hidden = set(gt["hidden"][v])
        for i, cp in enumerate(case.template.cp_names):
            kept = det.points_2d.get(v, {})
            e = float(np.linalg.norm(np.subtract(kept[cp], gt["projections"][v][cp]))) if cp in kept else None
            raw = bool(ph.found and ph.proposed[i])
            e_raw = float(np.linalg.norm(ph.uv[i] - gt["projections"][v][cp])) if raw else None
            rows.append({"camera": v, "angle": angle_of(v), "cp": cp, "visible": cp not in hidden,
                         "proposed": cp in kept, "error_px": e, "confidence": det.confidence.get(v, {}).get(cp),
                         "found": ph.found, "proposed_raw": raw, "error_raw_px": e_raw,
                         "reprojected": (v, cp) in rep, "replaced": rep.get((v, cp), False), "why_not": _why_not(ph, i, cp, det, lmap, gate, rep)})
    return rows


def with_reprojection(case, det0):
    """``det0`` (``detect_case(..., reproject=False)``) with the multi-view proposals added, as ``detect_case`` adds
    them by default (:func:`facelift.detection.detect.reproject_missing`), without running the model again."""
    from facelift.detection.detect import reproject_missing
    from facelift.detection.mapping import load_map

    cams = {n: case.cameras[n] for n in det0.photos}
    kept, conf, rep = reproject_missing(cams, det0.points_2d, det0.confidence, det0.photos, load_map(case.template))
    return dataclasses.replace(det0, points_2d=kept, confidence=conf, reprojected=rep)


def run_case(case, out: Path, gt_dir: Path) -> dict:
    from facelift.api import run, save_result
    from facelift.evaluation.evaluate import evaluate_run

    t = time.perf_counter()
    res = run(case)
    save_result(res, out, report=False)
    e = evaluate_run(out, gt_dir, write=False)
    return {"mean_mm": e["result"]["mean_mm"], "p95_mm": e["result"]["p95_mm"], "valid": res.ok,
            "seconds": round(time.perf_counter() - t, 1)}


def variant_options(g: str) -> dict:
    """``GATE:MIN_CONFIDENCE:MAX_REPROJECTION_PX[:key=value...]`` -> :func:`auto_case` options."""
    parts = g.split(":")
    gate, conf, reproj = (float(x) for x in parts[:3])
    kw = {"max_expected_error": gate, "min_confidence": conf, "max_reprojection_px": reproj}
    for extra in parts[3:]:
        k, _, v = extra.partition("=")
        kw[k] = float(v)
    return kw


def _add_cp3d(acc: dict, case, X_true: dict) -> None:
    """Append each CP's 3D error (mm) as the pipeline places it (triangulated, one view + hull, or predicted)."""
    from facelift.surgery.pipeline import triangulate_case

    tri = triangulate_case(case)
    for i, n in enumerate(tri.names):
        acc.setdefault(n, []).append([float(np.linalg.norm(tri.X[i] - X_true[n]) * 1e3), tri.source[i]])


def summarise(rows: list[dict]) -> dict:
    out = {}
    for a in sorted({r["angle"] for r in rows}):
        sel = [r for r in rows if r["angle"] == a]
        vis = [r for r in sel if r["visible"]]
        err = np.array([r["error_px"] for r in vis if r["proposed"]])
        raw = np.array([r["error_raw_px"] for r in vis if r["proposed_raw"]])
        photos = {(r["seed"], r["camera"]) for r in sel}
        failed = {(r["seed"], r["camera"]) for r in sel if not r["found"]}
        out[a] = {"photos": len(photos), "no_face": len(failed), "visible": len(vis),
                  "proposed_share": float(np.mean([r["proposed"] for r in vis])) if vis else float("nan"),
                  "median_px": float(np.median(err)) if err.size else float("nan"),
                  "p95_px": float(np.percentile(err, 95)) if err.size else float("nan"),
                  "hidden_proposed": sum(1 for r in sel if r["proposed"] and not r["visible"]),
                  "proposed_share_before_check": float(np.mean([r["proposed_raw"] for r in vis])) if vis else None,
                  "median_px_before_check": float(np.median(raw)) if raw.size else None,
                  "p95_px_before_check": float(np.percentile(raw, 95)) if raw.size else None,
                  "why_not": _counts(r["why_not"] for r in vis if not r["proposed"]),
                  "missing": _counts(r["cp"] for r in vis if not r["proposed"])}
    return out


def _counts(items) -> dict:
    """item -> count, most frequent first."""
    c: dict = {}
    for x in items:
        c[x] = c.get(x, 0) + 1
    return dict(sorted(c.items(), key=lambda kv: -kv[1]))


def per_cp(rows: list[dict]) -> dict:
    out = {}
    for cp in dict.fromkeys(r["cp"] for r in rows):
        e = [r["error_px"] for r in rows if r["cp"] == cp and r["visible"] and r["proposed"]]
        v = [r for r in rows if r["cp"] == cp and r["visible"]]
        out[cp] = {"median_px": float(np.median(e)) if e else None, "proposed": len(e), "visible": len(v),
                   "reprojected": sum(1 for r in v if r.get("reprojected"))}
    return out


def confidence_bins(rows: list[dict]) -> list[dict]:
    r = [x for x in rows if x["proposed"] and x["visible"]]
    c = np.array([x["confidence"] for x in r])
    e = np.array([x["error_px"] for x in r])
    rp = np.array([bool(x.get("reprojected")) for x in r], bool)
    out = []
    for lo, hi in ((0, 0.2), (0.2, 0.4), (0.4, 0.6), (0.6, 0.8), (0.8, 1.01)):
        m = (c >= lo) & (c < hi)
        out.append({"bin": f"{lo:.1f}-{min(hi, 1):.1f}", "n": int(m.sum()),
                    "median_px": float(np.median(e[m])) if m.any() else None,
                    "p95_px": float(np.percentile(e[m], 95)) if m.any() else None,
                    "reprojected_n": int((m & rp).sum()),
                    "reprojected_median_px": float(np.median(e[m & rp])) if (m & rp).any() else None})
    return out


def main(argv=None) -> int:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--subjects", type=int, default=5)
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--variants", default="0.05:0:10,0.05:0.3:10,0.05:0.5:10,0.05:0:5",
                   help="run --auto settings to compare, GATE:MIN_CONFIDENCE:MAX_REPROJECTION_PX, comma-separated "
                        "(gate: max_expected_error in face widths)")
    p.add_argument("--skip-clicked", action="store_true", help="reuse the clicked runs' numbers of detect.json")
    p.add_argument("--no-run", action="store_true",
                   help="pixel errors only, no surgery (the face errors of an earlier detect.json are kept)")
    p.add_argument("--views", default=",".join(map(str, VIEWS)), help="photo azimuths (default %(default)s)")
    p.add_argument("--name", default="detect", help="results/NAME.md and NAME.json (default %(default)s)")
    p.add_argument("--work", type=Path, default=None, help="case cache (default benchmarks/work/NAME)")
    p.add_argument("--out", type=Path, default=ROOT / "benchmarks/results")
    p.add_argument("--distortion", default=None,
                   help="make the captures with `synth --distortion` (e.g. strong); use its own --name")
    p.add_argument("--compare", default=None, metavar="NAME",
                   help="also tabulate this run against results/NAME.json (e.g. detect_distorted against detect)")
    a = p.parse_args(argv)
    from facelift.detection.detect import auto_case, detect_case
    from facelift.detection.mapping import MAX_MEDIAN_ERROR
    from facelift.io.atomic import atomic_write_json, atomic_write_text
    from facelift.io.case import load_case

    gates = [v for v in a.variants.split(",")]
    views = [int(v) for v in a.views.split(",")]
    a.work = a.work or ROOT / "benchmarks/work" / a.name
    old, earlier = {}, {}
    if (a.skip_clicked or a.no_run) and (a.out / f"{a.name}.json").is_file():
        earlier = json.loads((a.out / f"{a.name}.json").read_text())
        old = {f["seed"]: f["clicked"] for f in earlier["face_error"]}
    if a.no_run and earlier:
        gates = earlier.get("variants", gates)
    rows, rows0, faces, times, cp3d = [], [], [], [], {}
    for seed in range(a.first_seed, a.first_seed + a.subjects):
        d = capture(a.work, seed, views, distortion=a.distortion)
        case = load_case(d / "case.json")
        gt = json.loads((d / "ground_truth/cps.json").read_text())
        t = time.perf_counter()
        det0 = detect_case(case, reproject=False)
        times.append((time.perf_counter() - t) / len(det0.photos))
        det = with_reprojection(case, det0)
        rows0 += [dict(r, seed=seed) for r in pixel_errors(case, det0, gt)]
        rows += [dict(r, seed=seed) for r in pixel_errors(case, det, gt)]
        print(f"seed {seed}: detected in {times[-1]:.2f} s a photo; outliers {len(det.outliers)}", file=sys.stderr)
        if a.no_run:
            continue
        f = {"seed": seed, "clicked": old.get(seed) or run_case(case, a.work / "out" / f"seed_{seed:03d}_clicked",
                                                                d / "ground_truth")}
        bare = dataclasses.replace(case, points_2d={})
        X_true = {n: np.asarray(v, float) * case.scale for n, v in gt["points"].items()}
        cp3d.setdefault("clicked", {})
        _add_cp3d(cp3d["clicked"], case, X_true)
        for g in gates:
            try:
                auto, _ = auto_case(bare, **variant_options(g))
                _add_cp3d(cp3d.setdefault(f"auto_{g}", {}), auto, X_true)
                f[f"auto_{g}"] = run_case(auto, a.work / "out" / f"seed_{seed:03d}_auto", d / "ground_truth")
            except Exception as e:  # a failed detection or surgery is a result, recorded
                f[f"auto_{g}"] = {"error": f"{type(e).__name__}: {e}"}
        faces.append(f)
        print(f"seed {seed}: {json.dumps(f)}", file=sys.stderr)
    summary = summarise(rows)
    for ang, s0 in summarise(rows0).items():  # the model's own proposals, same runs
        summary[ang]["model_only"] = {k: s0[k] for k in ("proposed_share", "median_px", "p95_px", "hidden_proposed",
                                                       "why_not", "missing")}
        rep = np.array([r["error_px"] for r in rows if r["angle"] == ang and r["visible"] and r["reprojected"]])
        summary[ang]["reprojected"] = {"n": int(rep.size), "replaced": sum(1 for r in rows if r["angle"] == ang and
                                                                         r["visible"] and r.get("replaced")),
                                     "median_px": float(np.median(rep)) if rep.size else None}
    res = {"subjects": list(range(a.first_seed, a.first_seed + a.subjects)), "views_deg": views,
           "default_gate": MAX_MEDIAN_ERROR, "by_angle": summary, "per_cp": per_cp(rows),
           "confidence": confidence_bins(rows), "seconds_per_photo_median": float(np.median(times)),
           "variants": gates, "face_error": faces if not a.no_run else earlier.get("face_error", []),
           "cp3d_mm": cp3d if not a.no_run else earlier.get("cp3d_mm", {}), "distortion": a.distortion}
    if a.compare and (a.out / f"{a.compare}.json").is_file():
        res["compare"] = {"name": a.compare, **{k: v for k, v in json.loads((a.out / f"{a.compare}.json").read_text())
                                                  .items() if k in ("by_angle", "face_error", "distortion")}}
    a.out.mkdir(parents=True, exist_ok=True)
    atomic_write_json(a.out / f"{a.name}.json", res)
    atomic_write_text(a.out / f"{a.name}.md", report(res, gates))
    print(report(res, gates))
    return 0


def report(res: dict, gates) -> str:
    L = ["# Automatic CP detection (benchmarks/bench_detect.py)", "",
         f"Subjects (synthetic, `facelift synth`, seeds {res['subjects'][0]}..{res['subjects'][-1]}), photographs "
         f"1024x1024 at {', '.join(map(str, res['views_deg']))} degrees; errors against the noise-free true "
         "projections, over the CPs the capture's depth test marks visible. Proposals after the multi-view check, "
         f"default gate {res['default_gate']:g} face widths. Detection: {res['seconds_per_photo_median']:.2f} s a "
         "photograph (median; two model runs: the photo and its mirror). `proposed`: what `facelift detect` proposes, "
         "the multi-view proposals included (a CP triangulated from the photographs where the model is sure, "
         "reprojected where it gives none or a less confident one: `reproject_missing`); `model only`: the same "
         "model runs without them.", "",
         "| view | photos | no face | visible CPs | proposed | median px | p95 px | hidden CPs proposed | "
         "of which reprojected (replacing the model's): n, median px | model only: proposed, median / p95 px | "
         "model only, before the multi-view check: proposed, median / p95 px |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for ang, s in res["by_angle"].items():
        m, rp = s.get("model_only"), s.get("reprojected")
        mo = (f"{100 * m['proposed_share']:.0f} %, {m['median_px']:.1f} / {m['p95_px']:.1f}" if m else "-")
        rc = (f"{rp['n']} ({rp['replaced']}), {'-' if rp['median_px'] is None else format(rp['median_px'], '.1f')}"
              if rp else "-")
        L.append(f"| {ang} deg | {s['photos']} | {s['no_face']} | {s['visible']} | {100 * s['proposed_share']:.0f} % | "
                 f"{s['median_px']:.1f} | {s['p95_px']:.1f} | {s['hidden_proposed']} | {rc} | {mo} | "
                 f"{100 * s['proposed_share_before_check']:.0f} %, {s['median_px_before_check']:.1f} / "
                 f"{s['p95_px_before_check']:.1f} |")
    L += ["", "Why the model proposes no visible CP (model only; counts per view angle; `expected hidden`: the map's "
          "visibility model says the CP is hidden at that yaw; `gate`: the map's held-out error there exceeds the "
          "gate; `multi-view check`: dropped for its reprojection error), and what stays missing with the "
          "multi-view proposals:", "",
          "| view | " + " | ".join(REASONS) + " | most often missing (model only) | still missing |",
          "|---" * (len(REASONS) + 3) + "|"]
    for ang, s in res["by_angle"].items():
        m = s.get("model_only", s)
        w = m.get("why_not", {})
        miss = ", ".join(f"{k} {v}" for k, v in list(m.get("missing", {}).items())[:6])
        still = ", ".join(f"{k} {v}" for k, v in list(s.get("missing", {}).items())[:6]) if "model_only" in s else "-"
        L.append(f"| {ang} deg | " + " | ".join(str(w.get(r, 0)) for r in REASONS) + f" | {miss} | {still or 'none'} |")
    L += ["", "Confidence against error (visible, proposed CPs, all views):", "",
          "| confidence | n | median px | p95 px | reprojected: n, median px |", "|---|---|---|---|---|"]
    for b in res["confidence"]:
        fmt = (lambda x: "-" if x is None else f"{x:.1f}")
        L.append(f"| {b['bin']} | {b['n']} | {fmt(b['median_px'])} | {fmt(b['p95_px'])} | "
                 f"{b.get('reprojected_n', '-')}, {fmt(b.get('reprojected_median_px'))} |")
    L += ["", "Per CP (median px over the views where it is visible and proposed; proposed / visible; of the proposed, "
          "how many are multi-view proposals):", "",
          "| CP | median px | proposed / visible | reprojected |", "|---|---|---|---|"]
    for cp, s in res["per_cp"].items():
        L.append(f"| {cp} | {'-' if s['median_px'] is None else format(s['median_px'], '.1f')} | "
                 f"{s['proposed']} / {s['visible']} | {s.get('reprojected', '-')} |")
    if res["face_error"]:
        keys = ["clicked"] + [f"auto_{g}" for g in gates]
        L += ["", "Face error (mm, `facelift eval`): `run` with the case's clicks against `run --auto` on the same "
              "case with its clicks removed, per setting `auto_GATE:MIN_CONFIDENCE:MAX_REPROJECTION_PX`:", "",
              "| seed | " + " | ".join(f"{k} mean / p95" for k in keys) + " |", "|---" * (len(keys) + 1) + "|"]
        for f in res["face_error"]:
            cells = []
            for k in keys:
                e = f.get(k, {})
                cells.append(f"{e['mean_mm']:.2f} / {e['p95_mm']:.2f}{'' if e.get('valid') else ' (invalid)'}"
                             if "mean_mm" in e else f"failed: {e.get('error', '?')[:60]}")
            L.append(f"| {f['seed']} | " + " | ".join(cells) + " |")
        for k in keys[1:]:
            ok = [f for f in res["face_error"] if "mean_mm" in f.get(k, {})]
            if ok:
                r = [f[k]["mean_mm"] / f["clicked"]["mean_mm"] for f in ok]
                L.append(f"\n`{k}`: mean face error {np.mean([f[k]['mean_mm'] for f in ok]):.2f} mm against "
                         f"{np.mean([f['clicked']['mean_mm'] for f in ok]):.2f} mm clicked; ratio per subject "
                         f"{', '.join(f'{x:.2f}' for x in r)} (worst {max(r):.2f}); {len(ok)} / "
                         f"{len(res['face_error'])} subjects ran.")
    L += cp3d_report(res.get("cp3d_mm", {}))
    if res.get("compare"):
        L += compare_report(res, res["compare"], gates)
    return "\n".join(L) + "\n"


def cp3d_report(cp3d: dict) -> list[str]:
    """Per-CP 3D error (mm, mean over subjects) as the pipeline places the CPs: clicked against each --auto."""
    if not cp3d or "clicked" not in cp3d:
        return []
    keys = list(cp3d)
    L = ["", "3D error of each CP as the pipeline places it (`triangulate_case`: triangulated, one view + hull, "
         "or predicted), mm, mean over the subjects; for --auto also how often it was triangulated "
         "(t), placed from one view (1) or predicted (p). Sorted by the first --auto setting's error:", "",
         "| CP | " + " | ".join(keys) + " |", "|---" * (len(keys) + 1) + "|"]
    first = keys[1] if len(keys) > 1 else keys[0]
    names = sorted(cp3d["clicked"], key=lambda n: -np.mean([e for e, _ in cp3d[first].get(n, [[0, ""]])]))
    code = {"triangulated": "t", "one_view_hull": "1", "predicted": "p"}
    for n in names:
        cells = []
        for k in keys:
            v = cp3d[k].get(n)
            if not v:
                cells.append("-")
                continue
            src = "".join(code.get(s, "?") for _, s in v)
            cells.append(f"{np.mean([e for e, _ in v]):.1f}" + ("" if k == "clicked" else f" ({src})"))
        L.append(f"| {n} | " + " | ".join(cells) + " |")
    means = [f"{k} {np.mean([np.mean([e for e, _ in v]) for v in cp3d[k].values()]):.2f}" for k in keys]
    L.append(f"\nMean over the CPs: {', '.join(means)} mm.")
    return L


def _face_means(faces, key):
    ok = [f for f in faces if "mean_mm" in f.get(key, {}) and "mean_mm" in f.get("clicked", {})]
    if not ok:
        return "-", "-"
    return (f"{np.mean([f[key]['mean_mm'] for f in ok]):.2f}",
            f"{max(f[key]['mean_mm'] / f['clicked']['mean_mm'] for f in ok):.2f} ({len(ok)}/{len(faces)})")


def compare_report(res: dict, other: dict, gates) -> list[str]:
    """This run (e.g. distorted photographs) against ``other`` (the same subjects, e.g. undistorted)."""
    me = f"distortion {res.get('distortion')}" if res.get("distortion") else "this run"
    them = f"distortion {other.get('distortion')}" if other.get("distortion") else f"`{other['name']}`"
    L = ["", f"## Against `{other['name']}` (same subjects and cameras): {them} vs {me}", "",
         "| view | proposed | median px | p95 px | no face |", "|---|---|---|---|---|"]
    for ang, s in res["by_angle"].items():
        o = other["by_angle"].get(str(ang), other["by_angle"].get(ang))  # JSON keys are strings
        if not o:
            continue
        L.append(f"| {ang} deg | {100 * o['proposed_share']:.0f} % / {100 * s['proposed_share']:.0f} % | "
                 f"{o['median_px']:.1f} / {s['median_px']:.1f} | {o['p95_px']:.1f} / {s['p95_px']:.1f} | "
                 f"{o['no_face']} / {s['no_face']} |")
    keys = ["clicked"] + [f"auto_{g}" for g in gates]
    L += ["", "| face error, mean mm (worst ratio to clicked, subjects) | " + f"{them} | {me} |", "|---|---|---|"]
    for k in keys:
        a, ra = _face_means(other.get("face_error", []), k)
        b, rb = _face_means(res.get("face_error", []), k)
        L.append(f"| {k} | {a}" + ("" if k == "clicked" else f" (worst {ra})") + f" | {b}"
                 + ("" if k == "clicked" else f" (worst {rb})") + " |")
    return L


if __name__ == "__main__":
    sys.exit(main())
