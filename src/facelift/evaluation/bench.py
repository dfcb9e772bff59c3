"""Face accuracy of facelift against the alternatives on synthetic captures (``facelift bench``).

On the same synthetic captures (default
settings: 8 mm voxels, four photographs, 1 px click noise; seeds fixed), side
by side in one run, the face error (mean and p95, mm; true face surface ->
mesh, :func:`facelift.evaluation.evaluate.face_errors`), the validity of the result
(:func:`facelift.geometry.quality.mesh_checks`: closed, manifold, oriented, no
self-intersection) and the wall time of every method:

``input``            the visual-hull body alone (what the user has without us)
``pyramids``         facelift as in the paper (III-B pyramids)
``tps``              thin-plate-spline warp through the same CPs, same surgery
``nricp``            non-rigid ICP (Amberg 2007) onto the body, CPs as landmarks, same surgery
``pyramids_band``    pyramids, then the outer band of the mask pulled onto the hull (no gain)
``pyramids_hull0``   pyramids, then the hull constraint: no part of the face outside the hull
``pyramids_hull``    the same, with the hull's excess size estimated from the CPs (the default
                     of ``deform="pyramids_hull"``)
``pyramids_hull_q``  the same, with that excess told: a quarter voxel (how synth carves)

(:mod:`facelift.surgery.deform`).  Every method runs through :func:`facelift.surgery.pipeline.run`;
only the deformation differs.  Synthesised cases are cached under the work
folder, keyed by their settings.

    facelift bench [--subjects 10] [--first-seed 1] [--methods pyramids,tps] [--out benchmarks/results]

writes ``accuracy.md`` (tables), ``accuracy.json`` (every number) and
``accuracy.png`` (plot) into ``--out``, plus pictures of the worst subject.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from facelift.errors import FaceliftError, InputError
from facelift.io.atomic import atomic_write_text

__all__ = ["CaseSpec", "Method", "METHODS", "ensure_case", "load_ground_truth", "run_method", "subject_info",
           "accuracy_benchmark", "write_accuracy", "main"]


# --------------------------------------------------------------------------
# cases


@dataclass(frozen=True)
class CaseSpec:
    """Settings of one synthetic capture (:func:`facelift.capture.synth.synthesize`)."""

    seed: int
    voxel: float = 0.008
    views: tuple | None = None  # None: synth's default (-60, -30, 30, 60)
    noise: float = 1.0
    name: str | None = None  # label of a hand-made subject (then ``params`` is used)
    params_json: str | None = field(default=None, repr=False)  # subject parameters, JSON text

    def key(self) -> str:
        views = "default" if self.views is None else ",".join(f"{v:g}" for v in self.views)
        subj = self.name or f"seed{self.seed:03d}"
        return f"{subj}_v{self.voxel * 1000:g}mm_n{self.noise:g}px_views{views}"

    def as_json(self) -> dict:
        return {"seed": self.seed, "voxel": self.voxel, "views": None if self.views is None else list(self.views),
                "noise": self.noise, "name": self.name,
                "params": None if self.params_json is None else json.loads(self.params_json)}


def ensure_case(work, spec: CaseSpec) -> Path:
    """The case folder for ``spec`` under ``work``, synthesised unless already cached.

    Raises the synthesiser's :class:`~facelift.errors.InputError` (also when a
    cached attempt failed with these settings: the error is cached too).
    """
    from facelift.capture.synth import synthesize

    work = Path(work)
    d = work / spec.key()
    want = spec.as_json()
    stamp = d / "bench_spec.json"
    if (d / "case.json").is_file() and stamp.is_file() and json.loads(stamp.read_text()) == want:
        return d
    err = work / f"{spec.key()}.error.json"
    if err.is_file():
        doc = json.loads(err.read_text())
        if doc.get("spec") == want:
            raise InputError(doc["error"])
    work.mkdir(parents=True, exist_ok=True)
    try:
        synthesize(d, seed=spec.seed, params=want["params"], voxel=spec.voxel, views=spec.views,
                   noise=spec.noise)
    except FaceliftError as e:
        err.write_text(json.dumps({"spec": want, "error": str(e).splitlines()[0]}, indent=1))
        raise
    stamp.write_text(json.dumps(want, indent=1, sort_keys=True))
    return d


def load_ground_truth(case_dir, case):
    """The true body of a synthetic case (metres)."""
    from facelift.io.meshes import read_mesh

    gt = read_mesh(Path(case_dir) / "ground_truth" / "mesh.ply", drop_unreferenced=False)
    return gt.with_(V=gt.V * case.scale)


def _age_years(a: float) -> float:
    """MakeHuman's age slider in years (0 -> 1, 0.1875 -> 11, 0.5 -> 25, 1 -> 90)."""
    return float(np.interp(a, [0.0, 0.1875, 0.5, 1.0], [1.0, 11.0, 25.0, 90.0]))


def _modifier_name(name: str, value: float) -> str:
    """``chin/chin-height-decr|incr`` at -0.8 -> ``chin-height-decr``."""
    mod = name.split("/", 1)[-1]
    if "|" not in mod:
        return mod
    left, right = mod.split("|", 1)
    return left if value < 0 else left.rsplit("-", 1)[0] + "-" + right


def subject_info(case_dir) -> dict:
    """Who the subject is (from ``ground_truth/params.json``): sex, age, weight, main ancestry, extremes."""
    p = json.loads((Path(case_dir) / "ground_truth" / "params.json").read_text())
    m = p["macros"]
    races = {r: m.get(r, 0.0) for r in ("african", "asian", "caucasian")}
    extremes = {_modifier_name(k, v): v for k, v in p.get("modifiers", {}).items() if abs(v) >= 0.7}
    anc = max(races, key=races.get)
    return {"gender": m.get("gender"), "age": m.get("age"), "weight": m.get("weight"), "muscle": m.get("muscle"),
            "ancestry": anc, "races": races, "extremes": extremes,
            "label": (f"{'m' if m.get('gender', 0.5) >= 0.5 else 'f'} {_age_years(m.get('age', 0.5)):.0f} y, "
                      f"weight {m.get('weight', 0.5):.2f}, {anc} {races[anc]:.0%}"
                      + ("".join(f", {k}" for k in sorted(extremes))))}


# --------------------------------------------------------------------------
# methods


@dataclass(frozen=True)
class Method:
    """One way to get a face: ``deform`` of :func:`facelift.surgery.pipeline.run`, or None for the input body."""

    key: str
    label: str
    deform: str | None
    hull: tuple = ()  # deform_options of run() (pyramids_hull_warp's keywords); "voxel/4" resolves per case
    seam: str | None = None  # run()'s seam ("pull" or "snap"); None: run()'s default for the deform
    extra: tuple = ()  # more keywords of run(), as (name, value) pairs (e.g. ("silhouette", True))

    def run_kwargs(self, spec: CaseSpec | None) -> dict:
        """The keywords of :func:`facelift.surgery.pipeline.run` for a case of ``spec``."""
        kw = {"deform": self.deform, "deform_options": self.hull_kwargs(spec)}
        if self.seam is not None:
            kw["seam"] = self.seam
        kw.update(dict(self.extra))
        return kw

    def hull_kwargs(self, spec: CaseSpec | None) -> dict:
        """The ``deform_options`` of :func:`facelift.surgery.pipeline.run` for a case of ``spec``."""
        kw = dict(self.hull)
        if kw.get("offset") == "voxel/4":
            kw["offset"] = 0.25 * (spec.voxel if spec is not None else 0.008)
        return kw


METHODS = (
    Method("input", "input body (visual hull) alone", None),
    Method("pyramids", "facelift as in the paper (pyramids)", "pyramids"),
    Method("pyramids_pull", "ours: the paper's pyramids, the body pulled onto the measured seam CPs", "pyramids",
           seam="pull"),
    Method("tps", "TPS warp through the CPs + same surgery", "tps"),
    Method("nricp", "non-rigid ICP onto the body + same surgery", "nricp"),
    Method("pyramids_band", "ours (negative): pyramids + outer band pulled onto the hull", "pyramids_hull",
           (("clamp", False), ("band", 0.1), ("offset", 0.0))),
    Method("pyramids_hull0", "ours: pyramids + hull constraint, onto the hull itself", "pyramids_hull",
           (("offset", 0.0),)),
    Method("pyramids_hull_snap", "ours (0.2 default): pyramids + hull constraint, seam CPs snapped onto the hull",
           "pyramids_hull", seam="snap"),
    Method("pyramids_hull_in", "ours (default before 0.3): pyramids + hull constraint inwards only, hull offset "
           "estimated from the CPs, body pulled onto the measured seam CPs", "pyramids_hull", (("outward", False),)),
    Method("pyramids_hull", "ours (default): pyramids + hull constraint, also outwards where the hull is tight, "
           "body pulled onto the measured seam CPs, the face's contours fitted to the photographs' silhouettes, "
           "then refined by multi-view photo-consistency",
           "pyramids_hull"),
    Method("pyramids_hull_q", "ours: pyramids + hull constraint, offset = voxel/4 (told by the studio)",
           "pyramids_hull", (("offset", "voxel/4"),)),
    Method("pyramids_hull_nosil", "ours: the default without the silhouette fit (--no-silhouette; the default "
           "until the fit)", "pyramids_hull", extra=(("silhouette", False),)),
    Method("pyramids_hull_nomvs", "ours: the default without the stereo refinement (--no-stereo; the default "
           "until it)", "pyramids_hull", extra=(("stereo", False),)),
)
METHOD_KEYS = tuple(m.key for m in METHODS)

#: names of workarounds a run needed (none since the pipeline has the pyramids_hull hook)
WORKAROUNDS: set = set()


_CHECK_KEYS = ("valid", "closed", "boundary_edges", "edge_manifold", "vertex_manifold", "oriented",
               "self_intersections", "degenerate_faces_area", "components", "euler_characteristic",
               "expected_euler_characteristic", "landmarks_valid", "cp_max_shift_mm", "self_intersections_new",
               "self_intersections_from_input")


def run_method(case, method: Method, *, spec: CaseSpec | None = None, gt=None, evaluate: bool = True):
    """Run one method on a loaded case; return ``(Result or None, row dict)``.

    The row holds ``valid``, ``error`` (one line, or None), ``time_s`` (wall
    time of :func:`facelift.surgery.pipeline.run`), ``checks`` and, with ``gt``,
    ``face`` (result mean / p95 / max mm) and ``input`` (the body's).
    """
    from facelift.geometry.quality import mesh_checks
    from facelift.evaluation.evaluate import face_errors
    from facelift.surgery.pipeline import run

    row = {"method": method.key, "valid": False, "error": None, "time_s": None, "checks": None,
           "face": None, "input": None}
    cams = list(case.cameras.values())
    if method.deform is None:
        t0 = time.perf_counter()
        c = mesh_checks(case.body.V, case.body.F)
        c["valid"] = bool(c["closed"] and c["edge_manifold"] and c["vertex_manifold"] and c["oriented"]
                          and c["degenerate_faces_area"] == 0 and c["self_intersections"] == 0)
        row.update(valid=c["valid"], checks={k: c.get(k) for k in _CHECK_KEYS},
                   check_time_s=time.perf_counter() - t0)
        if gt is not None and evaluate:
            ev = face_errors(case.template, gt, case.body, case.body, cameras=cams)
            # (the normals' error is the result's, on the samples near it: the input row, as each row's input, has none)
            row["face"], row["input"] = _short(ev["result"], normal=False), _short(ev["input"], normal=False)
        return None, row
    res = None
    t0 = time.perf_counter()
    try:
        res = run(case, **method.run_kwargs(spec))
    except FaceliftError as e:
        row["error"] = f"{type(e).__name__}: {str(e).splitlines()[0] if str(e) else ''}"
    row["time_s"] = time.perf_counter() - t0
    if res is None:
        return None, row
    c = res.report.get("checks", {})
    row.update(valid=bool(res.ok), checks={k: c.get(k) for k in _CHECK_KEYS},
               stages_s={k: round(v, 4) for k, v in res.report.get("timings_s", {}).items()},
               result_faces=int(res.mesh.n_faces))
    if gt is not None and evaluate:
        ev = face_errors(case.template, gt, res.mesh, case.body, cameras=cams)
        row["face"], row["input"] = _short(ev["result"]), _short(ev["input"], normal=False)
        row["ratio_mean"] = ev["ratio_mean"]
        row["error_by_kind"] = error_by_kind(case, gt, res)
    return res, row


def error_by_kind(case, gt, res, *, n_samples: int = 20000, seed: int = 0, template=None) -> dict:
    """Where the face error is: the true-face samples grouped by the kind of their closest result face.

    The samples are those of :func:`facelift.evaluation.evaluate.face_errors` (same
    region, sampling and visibility).  Returns ``{kind: {"share": fraction of
    samples, "mean_mm": their mean error, "p95_mm": ...}}`` for the kinds of
    :data:`facelift.surgery.pipeline.FACE_KIND` (body, mask, bridge, fill).  ``template``
    (default the case's) defines the true face region, so that results made with
    different templates can be compared on the same region.
    """
    import igl

    from facelift.evaluation.evaluate import sample_surface, true_face_region, visible_from
    from facelift.surgery.pipeline import FACE_KIND

    region = true_face_region(case.template if template is None else template, gt.V, gt.F)
    P, _ = sample_surface(gt.V, gt.F[region], n_samples, seed=seed)
    cams = list(case.cameras.values())
    if cams:
        vis = visible_from(P, gt.V, gt.F, cams, tol=1e-3 * gt.bbox_diagonal())
        if vis.sum() > 0.2 * len(P):
            P = P[vis]
    d2, face, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(res.mesh.V),
                                                  np.ascontiguousarray(res.mesh.F, dtype=np.int64))
    d = np.sqrt(np.maximum(d2, 0)) * 1000
    kind = np.asarray(res.face_kind)[np.asarray(face, np.int64)]
    out = {}
    for name, k in FACE_KIND.items():
        m = kind == k
        if m.any():
            out[name] = {"share": round(float(m.mean()), 4), "mean_mm": round(float(d[m].mean()), 3),
                         "p95_mm": round(float(np.percentile(d[m], 95)), 3)}
    return out


def invalid_reasons(row: dict) -> str:
    """Why a result is not valid, from its row's ``checks`` (and ``new_self_intersections`` if computed)."""
    c = row.get("checks") or {}
    bad = [f"not {k.replace('_', '-')}" for k in ("closed", "edge_manifold", "vertex_manifold", "oriented")
           if c.get(k) is False]
    if c.get("self_intersections"):
        n_new = c.get("self_intersections_new", row.get("new_self_intersections"))
        if n_new is None:
            bad.append(f"{c['self_intersections']} self-intersecting face pairs")
        elif n_new:
            bad.append(f"{n_new} self-intersecting face pairs made by the surgery")
    if c.get("degenerate_faces_area"):
        bad.append(f"{c['degenerate_faces_area']} degenerate faces")
    if c.get("expected_euler_characteristic") is not None and c.get("euler_characteristic") != c["expected_euler_characteristic"]:
        bad.append(f"Euler characteristic {c.get('euler_characteristic')} (body: {c['expected_euler_characteristic']}), "
                   f"{c.get('components')} components")
    if c.get("landmarks_valid") is False:
        bad.append("landmark indices invalid")
    return ", ".join(bad) or "see the json"


def _short(stats: dict, *, normal: bool = True) -> dict:
    out = {k: round(float(stats[k]), 4) for k in ("mean_mm", "median_mm", "p95_mm", "max_mm")}
    if normal and stats.get("normal"):
        out["normal_p95_deg"] = round(float(stats["normal"]["p95_deg"]), 2)
    return out


# --------------------------------------------------------------------------
# the accuracy benchmark


def accuracy_benchmark(*, seeds, methods=METHOD_KEYS, work, voxel=0.008, views=None, noise=1.0,
                       log=print) -> dict:
    """Run every method on every subject; return the JSON-able results (no files written)."""
    from facelift.io.case import load_case

    chosen = [m for m in METHODS if m.key in methods]
    unknown = set(methods) - set(METHOD_KEYS)
    if unknown:
        raise InputError(f"bench: unknown method(s) {sorted(unknown)} (known: {', '.join(METHOD_KEYS)})")
    subjects = []
    warmed = False
    for seed in seeds:
        spec = CaseSpec(seed=int(seed), voxel=voxel, views=None if views is None else tuple(views), noise=noise)
        t0 = time.perf_counter()
        entry = {"seed": int(seed), "key": spec.key(), "rows": {}}
        try:
            d = ensure_case(work, spec)
        except FaceliftError as e:
            entry["synth_error"] = str(e).splitlines()[0]
            log(f"seed {seed}: synth failed: {entry['synth_error']}")
            subjects.append(entry)
            continue
        entry["synth_s"] = round(time.perf_counter() - t0, 2)
        entry["subject"] = subject_info(d)
        case = load_case(d / "case.json")
        gt = load_ground_truth(d, case)
        if not warmed:  # imports, numba compilation, EGL context: not part of anyone's time
            run_method(case, METHODS[1], spec=spec, gt=gt, evaluate=False)
            warmed = True
        for m in chosen:
            _, row = run_method(case, m, spec=spec, gt=gt)
            entry["rows"][m.key] = row
            f = row["face"]
            log(f"seed {seed:3d} {m.key:16s} "
                + (f"mean {f['mean_mm']:6.2f} p95 {f['p95_mm']:6.2f} mm " if f else "")
                + (f"{row['time_s']:6.2f} s " if row["time_s"] is not None else "")
                + ("valid" if row["valid"] else f"INVALID {row['error'] or row['checks']}"))
        subjects.append(entry)
    return {"facelift_bench": 1, "benchmark": "accuracy",
            "settings": {"seeds": [int(s) for s in seeds], "voxel_m": voxel,
                         "views_deg": None if views is None else list(views), "noise_px": noise},
            "methods": [{"key": m.key, "label": m.label, "deform": m.deform, "hull_kwargs": m.hull_kwargs(None), "seam": m.seam}
                        for m in chosen],
            "workarounds": sorted(WORKAROUNDS), "subjects": subjects, "summary": summarize(subjects, chosen)}


def summarize(subjects, methods) -> dict:
    out = {}
    for m in methods:
        rows = [s["rows"][m.key] for s in subjects if m.key in s.get("rows", {})]
        ok = [r for r in rows if r["face"] is not None]
        means = [r["face"]["mean_mm"] for r in ok]
        p95 = [r["face"]["p95_mm"] for r in ok]
        ratios = [r["face"]["mean_mm"] / r["input"]["mean_mm"] for r in ok]
        times = [r["time_s"] for r in rows if r["time_s"] is not None]
        out[m.key] = {
            "n": len(rows), "results": len(ok), "valid": sum(bool(r["valid"]) for r in rows),
            "errors": [r["error"] for r in rows if r["error"]],
            "median_mean_mm": _med(means), "mean_mean_mm": float(np.mean(means)) if means else None,
            "median_p95_mm": _med(p95), "worst_mean_mm": max(means) if means else None,
            "median_ratio": _med(ratios), "worst_ratio": max(ratios) if ratios else None,
            "at_most_half": sum(r <= 0.5 for r in ratios),
            "median_time_s": _med(times), "max_time_s": max(times) if times else None,
        }
    return out


def _med(x):
    return float(statistics.median(x)) if len(x) else None


def _f(x, nd=2, dash="—"):
    return dash if x is None else f"{x:.{nd}f}"


def accuracy_tables(doc: dict) -> str:
    """The markdown of ``accuracy.md``: summary, per-subject errors, per-subject time and validity."""
    methods = doc["methods"]
    S = doc["summary"]
    subs = [s for s in doc["subjects"] if s.get("rows")]
    st = doc["settings"]
    lines = [f"Synthetic captures, seeds {st['seeds'][0]}..{st['seeds'][-1]} ({len(subs)} subjects), "
             f"{st['voxel_m'] * 1000:g} mm voxels, views {st['views_deg'] or 'default (-60, -30, 30, 60)'}, "
             f"{st['noise_px']:g} px click noise. Face error: true face surface (visible in the photographs) "
             "to the mesh, mm. Time: wall time of `facelift.surgery.pipeline.run` (all stages incl. checks), s.", "",
             "| method | median mean (mm) | median p95 (mm) | worst mean (mm) | median ratio to input | "
             "worst ratio | ratio <= 0.5 | valid | median time (s) | max time (s) |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for m in methods:
        s = S[m["key"]]
        inp = m["deform"] is None
        lines.append(f"| `{m['key']}`: {m['label']} | {_f(s['median_mean_mm'])} | {_f(s['median_p95_mm'])} | "
                     f"{_f(s['worst_mean_mm'])} | {'1' if inp else _f(s['median_ratio'])} | "
                     f"{'1' if inp else _f(s['worst_ratio'])} | {'—' if inp else str(s['at_most_half']) + '/' + str(s['results'])} | "
                     f"{s['valid']}/{s['n']} | {'—' if inp else _f(s['median_time_s'])} | {'—' if inp else _f(s['max_time_s'])} |")
    lines += ["", "Per subject: face error mean / p95 (mm); `!` marks an invalid result, `x` a failed run.", "",
              "| seed | subject | " + " | ".join(f"`{m['key']}`" for m in methods) + " |",
              "|---|---|" + "---:|" * len(methods)]
    for s in subs:
        cells = []
        for m in methods:
            r = s["rows"].get(m["key"])
            if r is None:
                cells.append("")
            elif r["face"] is None:
                cells.append("x")
            else:
                cells.append(f"{r['face']['mean_mm']:.2f} / {r['face']['p95_mm']:.1f}" + ("" if r["valid"] else " !"))
        lines.append(f"| {s['seed']} | {s['subject']['label']} | " + " | ".join(cells) + " |")
    med = []
    for m in methods:
        s = S[m["key"]]
        med.append(f"**{_f(s['median_mean_mm'])} / {_f(s['median_p95_mm'], 1)}**")
    lines.append("| median | | " + " | ".join(med) + " |")
    runs = [m for m in methods if m["deform"] is not None]
    lines += region_table(subs, runs)
    lines += ["", "Per subject: wall time (s) and validity (closed, edge- and vertex-manifold, oriented, "
              "no self-intersection, no degenerate face).", "",
              "| seed | " + " | ".join(f"`{m['key']}`" for m in runs) + " |", "|---|" + "---:|" * len(runs)]
    for s in subs:
        cells = []
        for m in runs:
            r = s["rows"].get(m["key"])
            if r is None:
                cells.append("")
                continue
            t = _f(r["time_s"])
            if r["error"]:
                cells.append(f"{t} failed: {r['error']}")
            elif r["valid"]:
                cells.append(f"{t} valid")
            else:
                cells.append(f"{t} INVALID ({invalid_reasons(r)})")
        lines.append(f"| {s['seed']} | " + " | ".join(cells) + " |")
    fails = [s for s in doc["subjects"] if s.get("synth_error")]
    for s in fails:
        lines.append(f"\nseed {s['seed']}: synthesis failed: {s['synth_error']}")
    if doc.get("workarounds"):
        lines += ["", "Workarounds used in this run: " + ", ".join(doc["workarounds"])
                  + " (see `benchmarks/README.md`)."]
    return "\n".join(lines) + "\n"


def region_breakdown(rows) -> dict:
    """Median over subjects of each kind's share of the true face and its mean error (``error_by_kind`` rows).

    A kind absent from a result counts as share 0 there (and no error).
    """
    out = {}
    for kind in ("mask", "fill", "bridge", "body"):
        shares = [(r.get("error_by_kind") or {}).get(kind, {}).get("share", 0.0) for r in rows]
        means = [r["error_by_kind"][kind]["mean_mm"] for r in rows if kind in (r.get("error_by_kind") or {})]
        wmax = max(means) if means else None
        out[kind] = {"median_share": _med(shares), "median_mean_mm": _med(means), "worst_mean_mm": wmax}
    return out


def region_table(subs, runs) -> list[str]:
    """Markdown lines: where the error is, per method (share of the true face and mean error by result-face kind)."""
    rows_by = {m["key"]: [s["rows"][m["key"]] for s in subs if m["key"] in s["rows"]
                          and s["rows"][m["key"]].get("error_by_kind")] for m in runs}
    if not any(rows_by.values()):
        return []
    kinds = ("mask", "fill", "bridge", "body")
    lines = ["", "Where the error is: each true-face sample attributed to the kind of the result face nearest to "
             "it (`error_by_kind`); median over subjects of the kind's share of the face, and of its mean error "
             "(mm; worst subject in brackets).", "",
             "| method | " + " | ".join(f"{k} share | {k} mean (mm)" for k in kinds) + " |",
             "|---|" + "---:|---:|" * len(kinds)]
    for m in runs:
        if not rows_by[m["key"]]:
            continue
        b = region_breakdown(rows_by[m["key"]])
        cells = []
        for k in kinds:
            cells.append(f"{b[k]['median_share'] * 100:.1f} %")
            cells.append("—" if b[k]["median_mean_mm"] is None
                         else f"{b[k]['median_mean_mm']:.2f} ({b[k]['worst_mean_mm']:.2f})")
        lines.append(f"| `{m['key']}` | " + " | ".join(cells) + " |")
    return lines


def accuracy_plot(doc: dict, path) -> Path:
    """Per-subject mean and p95 face error per method, and time per method (PNG)."""
    import matplotlib

    matplotlib.use("Agg", force=False)
    from matplotlib.figure import Figure

    methods = doc["methods"]
    subs = [s for s in doc["subjects"] if s.get("rows")]
    seeds = [s["seed"] for s in subs]
    x = np.arange(len(subs))
    fig = Figure(figsize=(13, 8.5))
    axes = [fig.add_subplot(2, 2, 1), fig.add_subplot(2, 2, 2)]
    ax_t = fig.add_subplot(2, 1, 2)
    wbar = 0.8 / max(len(methods), 1)
    colors = ["#7f7f7f", "#1f77b4", "#ff7f0e", "#2ca02c", "#bcbd22", "#d62728", "#9467bd", "#8c564b"]
    for ax, stat, title in ((axes[0], "mean_mm", "mean face error (mm)"), (axes[1], "p95_mm", "p95 face error (mm)")):
        for k, m in enumerate(methods):
            vals = [s["rows"][m["key"]]["face"][stat] if s["rows"].get(m["key"], {}).get("face") else np.nan
                    for s in subs]
            ax.bar(x + (k - (len(methods) - 1) / 2) * wbar, vals, wbar, label=m["key"], color=colors[k % len(colors)])
        top = np.nanmax([s["rows"][m["key"]]["face"][stat] for s in subs for m in methods
                         if s["rows"].get(m["key"], {}).get("face")] or [1.0])
        ax.set_ylim(0, 1.45 * top)  # room for the legend
        ax.set_xticks(x, [str(s) for s in seeds])
        ax.set_xlabel("subject (seed)")
        ax.set_title(title)
        ax.grid(True, axis="y", alpha=0.3)
    axes[0].legend(fontsize=8, ncol=4, loc="upper center")
    runs = [m for m in methods if m["deform"] is not None]
    data = [[s["rows"][m["key"]]["time_s"] for s in subs if s["rows"].get(m["key"], {}).get("time_s") is not None]
            for m in runs]
    ax_t.boxplot(data, tick_labels=[m["key"] for m in runs], orientation="horizontal")
    ax_t.set_xscale("log")
    ax_t.set_xlabel("wall time per subject (s, log)")
    ax_t.grid(True, axis="x", alpha=0.3, which="both")
    fig.suptitle("facelift vs alternatives on synthetic captures "
                 f"({doc['settings']['voxel_m'] * 1000:g} mm voxels, {doc['settings']['noise_px']:g} px noise)")
    fig.tight_layout()
    path = Path(path)
    fig.savefig(path, dpi=80)
    return path


def worst_subject_figures(doc: dict, work, out, *, method: str = "pyramids", also=("pyramids_hull",)) -> dict:
    """Pictures of the subject with the worst error ratio of ``method`` (and of ``also`` on the same subject).

    Per method: ``accuracy_worst_<method>_heatmap.png`` (error on the true
    face, input body and result, 0..12 mm) and, for ``method``,
    ``accuracy_worst_<method>_result.png`` (face kinds: body, mask, bridge, fill).
    """
    from facelift.evaluation.evaluate import face_errors
    from facelift.io.case import load_case
    from facelift.viz.report import before_after_figure, error_heatmap_figure

    subs = [s for s in doc["subjects"] if s.get("rows", {}).get(method, {}).get("face")]
    if not subs:
        return {}
    worst = max(subs, key=lambda s: s["rows"][method]["face"]["mean_mm"] / s["rows"][method]["input"]["mean_mm"])
    d = Path(work) / worst["key"]
    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    st = doc["settings"]
    spec = CaseSpec(seed=worst["seed"], voxel=st["voxel_m"], noise=st["noise_px"],
                    views=None if st["views_deg"] is None else tuple(st["views_deg"]))
    out = Path(out)
    made = {"seed": worst["seed"], "method": method, "ratio": worst["rows"][method]["face"]["mean_mm"]
            / worst["rows"][method]["input"]["mean_mm"], "files": []}
    for key in (method, *[a for a in also if a in worst["rows"]]):
        m = next(mm for mm in METHODS if mm.key == key)
        res, _ = run_method(case, m, spec=spec, gt=None, evaluate=False)
        if res is None:
            continue
        ev = face_errors(case.template, gt, res.mesh, case.body, cameras=list(case.cameras.values()))
        ev["_maps"]["max_mm"] = 12.0
        up = res.report["place"]["up"]
        made["files"].append(str(error_heatmap_figure(out / f"accuracy_worst_{key}_heatmap.png", maps=ev["_maps"],
                                                      gt=gt, up=up, panel=(400, 440))))
        if key == method:
            made["files"].append(str(before_after_figure(out / f"accuracy_worst_{key}_result.png", before=case.body,
                                                         after=res.mesh, face_kind=res.face_kind, up=up,
                                                         panel=(340, 370))))
    for f in made["files"]:
        _shrink_png(f)
    made["files"] = [Path(f).name for f in made["files"]]
    return made


def _shrink_png(path) -> None:
    """Re-save a PNG with a 256-colour palette (benchmark results stay small in the repository)."""
    from PIL import Image

    img = Image.open(path).convert("RGB")
    img.quantize(colors=256, method=Image.Quantize.FASTOCTREE).save(path, optimize=True)


def write_accuracy(doc: dict, out, *, plot: bool = True) -> dict:
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / "accuracy.md", "json": out / "accuracy.json"}
    # each file appears whole or not at all: a killed benchmark leaves the previous table
    atomic_write_text(paths["md"], "# Face accuracy: facelift vs alternatives\n\n" + accuracy_tables(doc))
    atomic_write_text(paths["json"], json.dumps(doc, indent=1))
    if plot:
        paths["png"] = accuracy_plot(doc, out / "accuracy.png")
        _shrink_png(paths["png"])
    return paths


def main(argv=None) -> int:
    """``facelift bench``: the accuracy benchmark (see the module docstring)."""
    ap = argparse.ArgumentParser(prog="facelift bench", description=(
        "Face accuracy, validity and time of facelift and the alternatives on synthetic captures."))
    ap.add_argument("--subjects", type=int, default=10, help="number of subjects (default %(default)s)")
    ap.add_argument("--first-seed", type=int, default=1, help="seed of the first subject (default %(default)s)")
    ap.add_argument("--methods", default=",".join(METHOD_KEYS),
                    help=f"comma-separated, of {', '.join(METHOD_KEYS)} (default: all)")
    ap.add_argument("--voxel", type=float, default=0.008, help="VH voxel size, m (default %(default)s)")
    ap.add_argument("--views", help="photo azimuths, comma-separated degrees (default -60,-30,30,60)")
    ap.add_argument("--noise", type=float, default=1.0, help="click noise sigma, px (default %(default)s)")
    ap.add_argument("--work", default="benchmarks/work/cases", help="cache of synthesised cases (default %(default)s)")
    ap.add_argument("--out", default="benchmarks/results", help="output folder (default %(default)s)")
    ap.add_argument("--no-plot", action="store_true", help="skip accuracy.png and the worst-case pictures")
    ap.add_argument("-q", "--quiet", action="store_true")
    a = ap.parse_args(argv)
    if a.subjects < 1:
        ap.error("--subjects must be >= 1")
    views = None if not a.views else [float(v) for v in a.views.split(",")]
    methods = tuple(m.strip() for m in a.methods.split(",") if m.strip())
    log = (lambda *x: None) if a.quiet else (lambda *x: print(*x, file=sys.stderr, flush=True))
    t0 = time.perf_counter()
    doc = accuracy_benchmark(seeds=range(a.first_seed, a.first_seed + a.subjects), methods=methods, work=a.work,
                             voxel=a.voxel, views=views, noise=a.noise, log=log)
    Path(a.out).mkdir(parents=True, exist_ok=True)
    if not a.no_plot:
        try:
            doc["worst"] = worst_subject_figures(doc, a.work, a.out)
        except FaceliftError as e:
            doc["worst"] = {"error": str(e)}
    doc["total_s"] = round(time.perf_counter() - t0, 1)
    paths = write_accuracy(doc, a.out, plot=not a.no_plot)
    print(accuracy_tables(doc))
    print("wrote " + ", ".join(str(p) for p in paths.values()), file=sys.stderr)
    return 0


if __name__ == "__main__":
    sys.exit(main())
