"""Face accuracy on studio-like captures, by region and by CP source (issue 11).

    .venv/bin/python benchmarks/bench_accuracy_raw.py [--work DIR] [--out benchmarks/results] [--methods ...]
                                                      [--captures e201,e202] [--tuning]

The captures (:data:`CAPTURES`) are the kind issue 9 and 11 ask about: raw (and blurred,
Laplacian-smoothed, Taubin, decimated) visual hulls from 6 to 12 mm voxels, two or three
photographs, clicks only, 1 px click noise, and on half of them smooth random bumps (up to
2-4 mm) on the head, so that the face is not a MakeHuman morph.  Their seeds (201-212) are
not the ones the seam pull was tuned on (:data:`TUNING`, seeds 101-104, run with
``--tuning``); :data:`EXTREME` (``--extreme``, seeds 301-306) checks validity further out.  Every method runs through :func:`facelift.surgery.pipeline.run` on the same
case; only the keywords differ (:data:`METHODS`).

Per subject and method: the face error (true face surface seen by a photograph -> result, mm,
:func:`facelift.evaluation.evaluate.face_errors`' samples), validity, wall time; the error by
region, each sample attributed to the nearest template CP (left and right merged), and by
the kind of the nearest result face (:func:`facelift.evaluation.bench.error_by_kind`); the CPs'
3D error against the true CPs, by source (triangulated, one view + hull, predicted) and by
whether the CP is on the seam (external).  Writes ``accuracy_raw.md`` and
``accuracy_raw.json`` into ``--out``.  About 12 subjects x 7 methods x 5-15 s.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]

#: name -> synthesize() keywords: the evaluation captures (seed, hull, voxel, views, bumps in metres)
CAPTURES = {
    "e201": dict(seed=201, hull="raw", voxel=0.008, views=(-45, 0, 45)),
    "e202": dict(seed=202, hull="raw", voxel=0.010, views=(-40, 40)),
    "e203": dict(seed=203, hull="raw", voxel=0.006, views=(-60, 0, 60), bumps=0.003),
    "e204": dict(seed=204, hull="raw", voxel=0.012, views=(-35, 35), bumps=0.004),
    "e205": dict(seed=205, hull="blur", voxel=0.008, views=(-45, 10, 50)),
    "e206": dict(seed=206, hull="taubin", voxel=0.008, views=(-30, 30)),
    "e207": dict(seed=207, hull="laplacian", voxel=0.010, views=(-50, 0, 50), bumps=0.003),
    "e208": dict(seed=208, hull="raw", voxel=0.008, views=(-30, 30, 70)),
    "e209": dict(seed=209, hull="decimated", voxel=0.008, views=(-45, 45), bumps=0.002),
    "e210": dict(seed=210, hull="raw", voxel=0.006, views=(-40, 40), bumps=0.003),
    "e211": dict(seed=211, hull="raw", voxel=0.012, views=(-60, -20, 40)),
    "e212": dict(seed=212, hull="blur", voxel=0.010, views=(-45, 0, 45), bumps=0.004),
}
#: the captures the seam pull's band width and the hull used by the constraint were chosen on
TUNING = {
    "t101": dict(seed=101, hull="raw", voxel=0.008, views=(-45, 0, 45)),
    "t102": dict(seed=102, hull="raw", voxel=0.010, views=(-40, 40), bumps=0.003),
    "t103": dict(seed=103, hull="blur", voxel=0.006, views=(-50, 0, 50)),
    "t104": dict(seed=104, hull="taubin", voxel=0.012, views=(-30, 30), bumps=0.003),
}

#: hooded upper lids (``synthesize(lids="hooded")``: the fold hangs forward and down over the lid, as the independent
#: generator's of trial 14 did; issue 11, benchmarks/results/lids.md): for choosing the lid's rules, like the tuning set
HOODED = {
    "h401": dict(seed=401, hull="raw", voxel=0.008, views=(-45, 0, 45), lids="hooded", lid_strength=0.008),
    "h402": dict(seed=402, hull="raw", voxel=0.010, views=(-40, 40), bumps=0.003, lids="hooded", lid_strength=0.010),
    "h403": dict(seed=403, hull="blur", voxel=0.006, views=(-50, 0, 50), lids="hooded", lid_strength=0.006),
    "h404": dict(seed=404, hull="taubin", voxel=0.012, views=(-30, 30), bumps=0.003, lids="hooded", lid_strength=0.012),
    "h405": dict(seed=405, hull="raw", voxel=0.008, views=(-35, 40), lids="hooded", lid_strength=0.008),
    "h406": dict(seed=406, hull="decimated", voxel=0.008, views=(-60, -10, 45), bumps=0.002, lids="hooded",
                 lid_strength=0.010),
}

#: more extreme captures, for validity: 15 and 5 mm voxels, 2-3 px click noise, narrow and wide photograph pairs
EXTREME = {
    "x301": dict(seed=301, hull="raw", voxel=0.015, views=(-45, 45)),
    "x302": dict(seed=302, hull="raw", voxel=0.008, views=(-30, 30), noise=3.0),
    "x303": dict(seed=303, hull="decimated", voxel=0.012, views=(-60, 0, 60), bumps=0.004),
    "x304": dict(seed=304, hull="laplacian", voxel=0.006, views=(-25, 25), noise=2.0),
    "x305": dict(seed=305, hull="blur", voxel=0.010, views=(-60, 60), bumps=0.003),
    "x306": dict(seed=306, hull="raw", voxel=0.005, views=(-50, -10, 30)),
}

#: key -> (label, run() keywords); ``input`` is the visual hull itself
METHODS = {
    "input": ("the input body (visual hull) alone", None),
    "pyramids": ("the paper (pyramids, seam CPs snapped onto the hull)", {"deform": "pyramids"}),
    "pyramids_pull": ("pyramids, body pulled onto the measured seam CPs", {"deform": "pyramids", "seam": "pull"}),
    "tps": ("TPS warp, body pulled onto the seam CPs", {"deform": "tps"}),
    "pyramids_hull_snap": ("0.2 default: pyramids + hull constraint, seam CPs snapped",
                           {"deform": "pyramids_hull", "seam": "snap", "deform_options": {"outward": False}, "silhouette": False, "stereo": False}),
    "pyramids_hull_in": ("pyramids + hull constraint inwards only (the default until the outward pull), seam pulled",
                         {"deform_options": {"outward": False}, "silhouette": False, "stereo": False}),
    "pyramids_hull_nosil": ("pyramids + hull constraint (also outwards where the hull is tight), body pulled onto "
                            "the seam CPs, no silhouette fit (the default until the fit)", {"silhouette": False, "stereo": False}),
    "pyramids_hull_nomvs": ("pyramids + hull constraint, body pulled onto the seam CPs, the face's contours fitted "
                            "to the photographs' silhouettes, no stereo refinement (the default until it)",
                            {"stereo": False}),
    "pyramids_hull": ("default: pyramids_hull_nomvs + multi-view photo-consistency refinement of the mask "
                      "(surgery.stereo: patch NCC along the normals) + the one-view CPs' depths re-read from a "
                      "first pass of the photo stages (pipeline._reread_depths) + the band along the seam below the face held as deep "
                      "inside the hull as its looseness read on its outline in the photographs (pipeline._with_looseness)", {}),
    "pyramids_hull_thin0": ("default with the stereo's thin tissue (lids, lips, nose wings) not held "
                            "(stereo.refine_mask(thin=0); benchmarks/results/eyelid.md)", {"stereo_options": {"thin": 0.0}}),
    "pyramids_hull_heldlids": ("session 11's default before the lids were freed: every lid held as thin tissue by the "
                               "stereo (stereo_options free_lids 0; benchmarks/results/eyelid.md)",
                               {"stereo_options": {"free_lids": 0.0}}),
    "pyramids_hull_lids": ("the lids (within 12 mm of the eye CPs) not held as thin tissue by the stereo (the default since "
                           "session 11: stereo_options free_lids, pipeline.lid_vertices; benchmarks/results/eyelid.md)",
                           {"stereo_options": {"free_lids": 0.012}}),
    "pyramids_hull_wide8": ("experiment (lids.md): the stereo's first search +-8 mm, then 3 and 1.5 mm, moves up to 8 mm",
                            {"stereo_options": {"search": (0.008, 0.003, 0.0015), "max_move": 0.008}}),
    "pyramids_hull_lidsearch": ("default + the upper lids searched +-10 mm by the stereo's first pass and moved up to "
                                "10 mm, consistent among themselves (stereo_options lid_search 0.010; lids.md)",
                                {"stereo_options": {"lid_search": 0.010}}),
    "pyramids_hull_lidsearch7": ("the same at 7 mm", {"stereo_options": {"lid_search": 0.007}}),
    "pyramids_hull_rim": ("default + one-view CPs on another photograph's occluding contour moved along their ray "
                          "onto its silhouette (stereo.place_on_rims, moves <= 3 mm)",
                          {"cp_depth": True, "cp_depth_options": {"max_move": 0.003}}),
    "pyramids_hull_rim10": ("pyramids_hull_rim with moves <= 10 mm", {"cp_depth": True, "cp_depth_options": {"max_move": 0.010}}),
    "pyramids_hull_bound": ("default + one-view CPs in front of another photograph's silhouette cone moved back "
                            "along their ray to where it enters the cone (stereo.place_on_rims(bound_only=True))",
                            {"cp_depth": True, "cp_depth_options": {"bound_only": True}}),
    "pyramids_hull_band6": ("default + stereo moves 6-12 mm from the mask's border kept where NCC >= 0.85",
                            {"stereo_options": {"band_margin": 0.006, "band_min_ncc": 0.85}}),
    "pyramids_hull_band6_9": ("default + stereo moves 6-12 mm from the mask's border kept where NCC >= 0.9",
                              {"stereo_options": {"band_margin": 0.006, "band_min_ncc": 0.9}}),
    "pyramids_hull_band3": ("default + stereo moves 3-12 mm from the mask's border kept where NCC >= 0.85",
                            {"stereo_options": {"band_margin": 0.003, "band_min_ncc": 0.85}}),
    "pyramids_hull_noreread": ("the default without the one-view CPs' re-read depths (the default until it)",
                               {"cp_reread": False}),
    "pyramids_hull_reread": ("default + one-view CPs' depths re-read from a first pass of the silhouette fit and "
                             "stereo with them free (pipeline._reread_depths; the default now)", {"cp_reread": True}),
    "pyramids_hull_reread_sil2": ("pyramids_hull_reread, two silhouette fits in the first pass (one: the default "
                                  "since session 13)",
                                  {"cp_reread": True, "_reread_pass": {"silhouette_options": {"iterations": 2}}}),
    "pyramids_hull_reread_full": ("the re-read's first pass of sessions 11-12 (the band below the seam pulled, three "
                                  "silhouette fits: pipeline.REREAD_PASS_FULL; benchmarks/results/reread_light.md)",
                                  {"cp_reread": True, "_reread_pass": {"silhouette_options": {}, "band_pull": True}}),
    "pyramids_hull_reread_noseam": ("the re-read without moving the seam one-view CPs (held on the mask's border) by "
                                    "the first pass's moves round them", {"cp_reread": True, "_reread_pass": {"seam_radius": 0.0}}),
    "pyramids_hull_reread_seam2": ("the re-read with the seam one-view CPs moved by the first pass's moves within "
                                   "2 cm (3 cm: the default)", {"cp_reread": True, "_reread_pass": {"seam_radius": 0.02}}),
    "pyramids_hull_reread_seam15": ("the same within 1.5 cm",
                                    {"cp_reread": True, "_reread_pass": {"seam_radius": 0.015}}),
    "pyramids_hull_hs0": ("the default without the hull's low-pass (the hull-driven moves follow its voxel steps and "
                          "facets; the default until it)", {"deform_options": {"hull_smooth": 0.0}}),
    "pyramids_hull_hs1": ("the default with the hull's low-pass at 1 median head edge (0.5: the default)",
                          {"deform_options": {"hull_smooth_edges": 1.0}}),
    "pyramids_hull_hs2": ("the default with the hull's low-pass at 2 median head edges",
                          {"deform_options": {"hull_smooth_edges": 2.0}}),
    "pyramids_hull_butterfly": ("the default with the head refined by the paper's butterfly (safe rule; the "
                                "default until session 9) instead of midpoints", {"_pipeline": {"REFINE_SCHEME": "butterfly"}}),
    "pyramids_hull_noout": ("default without the outward pull", {"deform_options": {"outward": False}}),
    "pyramids_hull_release": ("the outward pull's border hold released along the lower seam, where the looseness band "
                              "weighs > 0.5 (deform.pyramids_hull_warp's outward_release_band; neck5.md)",
                              {"deform_options": {"outward_release_band": 0.5}}),
    "pyramids_hull_concave": ("the looseness band's depth plus the template's depth inside its section's convex hull "
                              "(deform.pyramids_hull_warp's looseness_concave 1; neck5.md)",
                              {"deform_options": {"looseness_concave": 1.0, "looseness_fuse": 0.0}}),
    "pyramids_hull_two": ("the looseness band held at its depth from both sides: mask points deeper than it moved out "
                          "to it (deform.pyramids_hull_warp's looseness_two_sided 1; neck6.md)",
                          {"deform_options": {"looseness_two_sided": 1.0}}),
    "pyramids_hull_two_concave": ("pyramids_hull_two at the reading plus the section's concavity (looseness_concave 1)",
                                  {"deform_options": {"looseness_two_sided": 1.0, "looseness_concave": 1.0}}),
    "pyramids_hull_two_concave12": ("pyramids_hull_two_concave, the outward move fading out over 12 mm of excess (8: default)",
                                    {"deform_options": {"looseness_two_sided": 1.0, "looseness_concave": 1.0,
                                                        "looseness_two_sided_max": 0.012}}),
    "pyramids_hull_two_concave24": ("pyramids_hull_two_concave, fading out over 24 mm of excess",
                                    {"deform_options": {"looseness_two_sided": 1.0, "looseness_concave": 1.0,
                                                        "looseness_two_sided_max": 0.024}}),
    "pyramids_hull_two_concave12_drop25": ("pyramids_hull_two_concave12, the outward move only from 25 mm below the "
                                           "barycenter (fading in over 20 mm: the ears spared; looseness_two_sided_drop)",
                                           {"deform_options": {"looseness_two_sided": 1.0, "looseness_concave": 1.0,
                                                               "looseness_two_sided_max": 0.012,
                                                               "looseness_two_sided_drop": 0.025}}),
    "pyramids_hull_s10": ("session 10's default: the looseness band at the reading, not fused (looseness_fuse 0; "
                          "neck7.md)", {"deform_options": {"looseness_fuse": 0.0}}),
    "pyramids_hull_fuse5": ("the looseness band's prior (reading + the template's concavity) fused with the pyramids' "
                            "depth, k = 0.5, the reading a bound; 12 mm fade, from 25 mm below the barycenter "
                            "(looseness_fuse; neck7.md)",
                            {"deform_options": {"looseness_fuse": 0.5, "looseness_concave": 1.0,
                                                "looseness_two_sided_max": 0.012, "looseness_two_sided_drop": 0.025}}),
    "pyramids_hull_fuse5_nc": ("pyramids_hull_fuse5 without the concavity: the prior is the reading (neck7.md)",
                               {"deform_options": {"looseness_fuse": 0.5, "looseness_two_sided_max": 0.012,
                                                   "looseness_two_sided_drop": 0.025, "looseness_concave": 0.0}}),
    "pyramids_hull_fuse5_c05": ("pyramids_hull_fuse5 with half the template's concavity in the prior "
                                "(looseness_concave 0.5; neck7.md)",
                                {"deform_options": {"looseness_fuse": 0.5, "looseness_concave": 0.5,
                                                    "looseness_two_sided_max": 0.012,
                                                    "looseness_two_sided_drop": 0.025}}),
    "pyramids_hull_release2": ("pyramids_hull_release where the band weighs > 0.2",
                               {"deform_options": {"outward_release_band": 0.2}}),
    "pyramids_hull_sr125": ("default with the seam pull's band 1.25 spacings wide", {"seam_radius": 1.25}),
    "pyramids_hull_sr05": ("default with the seam pull's band 0.5 spacings wide", {"seam_radius": 0.5}),
    "pyramids_hull_bandcp0": ("the default without the body band's fade beside the seam CPs (pipeline.BAND_CP_FADE 0; "
                              "the default until it, session 8)", {"_pipeline": {"BAND_CP_FADE": 0.0}}),
    "pyramids_hull_noloose": ("the default without the hull's looseness read in the photographs (the default until "
                              "it, session 8)", {"deform_options": {"looseness": None}}),
    "pyramids_hull_loose_mask": ("the looseness for the mask's band alone (5 cm), not the body's",
                                 {"deform_options": {"looseness_body": 0.0}}),
    "pyramids_hull_loose_body": ("the looseness for the body's band alone (5 cm beyond the seam), not the mask's",
                                 {"deform_options": {"looseness_band": 0.0}}),
    "pyramids_hull_loose_all": ("the looseness along the whole seam (not only below the barycenter)",
                                {"deform_options": {"looseness_below": None}}),
    "pyramids_hull_loose_prior": ("the default with the CP-wide offset as the looseness everywhere (the photographs' "
                                  "readings ignored: looseness_weight 1e9)", {"deform_options": {"looseness_weight": 1e9}}),
    "pyramids_hull_loose_body3": ("the default with the body's band 3 cm wide", {"deform_options": {"looseness_body": 0.03}}),
    "pyramids_hull_loose_body7": ("the default with the body's band 7 cm wide", {"deform_options": {"looseness_body": 0.07}}),
    "pyramids_hull_cpmean": ("the default with the one-view CPs at their bounded posterior's mean along the ray "
                             "(pipeline.CP_DEPTH_RULE 'mean'; the mode: the default)", {"_pipeline": {"CP_DEPTH_RULE": "mean"}}),
    "pyramids_hull_rayfit": ("the default with the template -> person similarity fitted to the anchors and the "
                             "one-view CPs' rays together (triangulate.similarity_with_rays, pipeline.CP_RAY_FIT)",
                             {"_pipeline": {"CP_RAY_FIT": True}}),
    "pyramids_hull_norayfit": ("the default with the similarity fitted to the anchors alone (the default until "
                               "CP_RAY_FIT)", {"_pipeline": {"CP_RAY_FIT": False}}),
    "pyramids_hull_rayfit_mean": ("pyramids_hull_rayfit with the one-view CPs at their bounded posterior's mean",
                                  {"_pipeline": {"CP_RAY_FIT": True, "CP_DEPTH_RULE": "mean"}}),
    "pyramids_hull_level": ("the default + the lower face's one-view CPs the template puts on its section's convex "
                            "hull (jaw line, jaw angles, cheekbones) placed on their ray as deep inside the hull as the "
                            "convex anchors' third quartile (triangulate.convex_level; pipeline.CP_CONVEX_LEVEL "
                            "'below', CP_CONVEX_STAT 'q3')", {"_pipeline": {"CP_CONVEX_LEVEL": "below"}}),
    "pyramids_hull_level_median": ("pyramids_hull_level at the anchors' median depth less the template's "
                                   "(pipeline.CP_CONVEX_STAT 'median')",
                                   {"_pipeline": {"CP_CONVEX_LEVEL": "below", "CP_CONVEX_STAT": "median"}}),
    "pyramids_hull_level_all": ("pyramids_hull_level for every convex one-view CP (brows, temples and forehead too; "
                                "pipeline.CP_CONVEX_LEVEL True)", {"_pipeline": {"CP_CONVEX_LEVEL": True}}),
    "pyramids_hull_refine": ("pyramids_hull_nosil + --refine-holes (Liepa refinement and fairing)",
                             {"refine_holes": True, "silhouette": False, "stereo": False}),
}


#: pipeline.REREAD_PASS as imported (restored before each method, which may override it with ``_reread_pass``)
_REREAD_PASS: dict = {}


def ensure(work: Path, name: str, kw: dict) -> Path:
    """The case folder of capture ``name``, synthesised unless cached with the same settings."""
    from facelift.capture.synth import synthesize

    d = work / name
    stamp = d / "bench_raw_spec.json"
    want = json.loads(json.dumps(kw))
    if (d / "case.json").is_file() and stamp.is_file() and json.loads(stamp.read_text()) == want:
        return d
    synthesize(d, **kw)
    stamp.write_text(json.dumps(want, sort_keys=True))
    return d


def _base(name: str) -> str:
    return name[:-2] if name[-2:] in ("_l", "_r") else name


def face_samples(case, gt, *, n=20000, normals=False):
    """Visible true-face samples: ``(P (s, 3), nearest template CP (s,))`` (the samples of face_errors).

    ``normals``: also their true unit normals ``(s, 3)``, third.
    """
    from facelift.evaluation.evaluate import sample_surface, true_face_region, visible_from

    T = case.template
    region = true_face_region(T, gt.V, gt.F)
    Fr = gt.F[region]
    P, f = sample_surface(gt.V, Fr, n, seed=0)
    vis = visible_from(P, gt.V, gt.F, list(case.cameras.values()), tol=1e-3 * gt.bbox_diagonal())
    if vis.sum() > 0.2 * len(P):
        P, f = P[vis], f[vis]
    inv = np.full(len(gt.V), -1)
    inv[T.source_vertex] = np.arange(len(T.source_vertex))
    TV = T.mesh.V[inv[Fr[f, 0]]]
    near = np.argmin(((TV[:, None] - T.cp_positions()[None]) ** 2).sum(-1), axis=1)
    if not normals:
        return P, near
    N = np.cross(gt.V[Fr[f, 1]] - gt.V[Fr[f, 0]], gt.V[Fr[f, 2]] - gt.V[Fr[f, 0]])
    return P, near, N / np.maximum(np.linalg.norm(N, axis=1, keepdims=True), 1e-300)


#: the tail's breakdown (:func:`tail_rows`): samples above each capture's p-th percentile of the face error
TAIL_Q = 95.0


def tail_rows(e, e_signed, labels: dict, *, q: float = TAIL_Q) -> dict:
    """Per label kind (``labels``: name -> (s,) labels): :func:`facelift.evaluation.tail.share_by_label` of the samples
    above the ``q``-th percentile, plus ``"side"`` (outside / inside: the result in front of or behind the truth)."""
    from facelift.evaluation.tail import above_quantile, share_by_label

    tail = above_quantile(e, q)
    out = {k: share_by_label(v, tail, e) for k, v in labels.items()}
    out["side"] = share_by_label(np.where(e_signed > 0, "outside", "inside"), tail, e)
    out["threshold_mm"] = float(np.percentile(e, q))
    return out


def run_one(d: Path, methods, *, dump: Path | None = None) -> dict:
    from facelift.errors import FaceliftError
    from facelift.evaluation.tail import incidence_bins, signed_errors, view_cosines, visible_per_camera
    from facelift.evaluation.bench import error_by_kind, load_ground_truth
    from facelift.evaluation.evaluate import normal_angles, surface_distance
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import FACE_KIND, run

    case = load_case(d / "case.json")
    gt = load_ground_truth(d, case)
    T = case.template
    truth = json.loads((d / "ground_truth" / "cps.json").read_text())
    truth = truth.get("points", truth)  # another generator's flat {name: xyz} (trial 14)
    X_true = np.array([truth[n] for n in T.cp_names]) * case.scale
    P, near, Nt = face_samples(case, gt, normals=True)
    groups = [_base(n) for n in T.cp_names]
    cams = list(case.cameras.values())
    seen = visible_per_camera(P, gt.V, gt.F, cams, tol=1e-3 * gt.bbox_diagonal())
    cos = view_cosines(P, Nt, np.array([c.center for c in cams]), seen)
    views = incidence_bins(cos)
    region_label = np.array(groups)[near]
    out = {}
    for key in methods:
        kw = METHODS[key][1]
        row = {}
        if kw is None:
            mesh, t = case.body, None
            row["valid"] = None
        else:
            t0 = time.perf_counter()
            kw = dict(kw)
            from facelift.surgery import pipeline as _pl

            _REREAD_PASS.setdefault("default", dict(_pl.REREAD_PASS))
            _pl.REREAD_PASS = {**_REREAD_PASS["default"], **kw.pop("_reread_pass", {})}  # a module constant, not a keyword
            consts = kw.pop("_pipeline", {})  # pipeline module constants for this method, restored after it
            saved = {k: getattr(_pl, k) for k in consts}
            try:
                for k, v in consts.items():
                    setattr(_pl, k, v)
                res = run(case, **kw)
            except FaceliftError as e:
                out[key] = {"error": f"{type(e).__name__}: {str(e).splitlines()[0]}"}
                continue
            finally:
                for k, v in saved.items():
                    setattr(_pl, k, v)
            t = time.perf_counter() - t0
            mesh = res.mesh
            row["valid"] = bool(res.ok)
            row["mask_faces_removed"] = res.report["counts"]["mask_repair"].get("mask_faces_removed")
            row["seam_snapped"] = res.report.get("seam_snapped", [])
            src = res.report["cp_sources"]
            err = np.linalg.norm(res.cp_xyz - X_true, axis=1) * 1000
            row["cp"] = {n: [src[n]["source"], bool(T.cp_external[i]), round(float(err[i]), 3)]
                         for i, n in enumerate(T.cp_names)}
            row["by_kind"] = error_by_kind(case, gt, res)
        e = surface_distance(P, mesh.V, mesh.F) * 1000
        row.update(time_s=t, mean_mm=float(e.mean()), p95_mm=float(np.percentile(e, 95)))
        near3 = e < 3.0  # the normal's error where the surface is near the truth (evaluate.normal_angles)
        if near3.any():
            row["normal_p95_deg"] = float(np.percentile(normal_angles(P[near3], Nt[near3], mesh.V, mesh.F), 95))
        reg = {}
        for g in dict.fromkeys(groups):
            m = np.isin(near, [i for i, n in enumerate(groups) if n == g])
            reg[g] = [float(m.mean()), float(e[m].mean()) if m.any() else None]
        row["region"] = reg
        if kw is not None:
            import igl

            es = signed_errors(P, Nt, mesh.V, mesh.F) * 1000
            _, face, _ = igl.point_mesh_squared_distance(np.ascontiguousarray(P), np.ascontiguousarray(mesh.V),
                                                         np.ascontiguousarray(mesh.F, dtype=np.int64))
            kinds = {v: k for k, v in FACE_KIND.items()}
            kind = np.array([kinds[int(k)] for k in np.asarray(res.face_kind)[face]])
            cp_src = np.array([src.get(n, {}).get("source", "given") + (" ext" if T.cp_external[i] else "")
                               for i, n in enumerate(T.cp_names)])[near]
            row["tail"] = tail_rows(e, es, {"region": region_label, "kind": kind, "view": views, "cp_source": cp_src})
            if dump is not None:
                dump.mkdir(parents=True, exist_ok=True)
                np.savez_compressed(dump / f"{d.name}_{key}.npz", P=P, N=Nt, e=e, es=es, near=near, kind=kind,
                                    cos=cos, cp_src=cp_src, cp_xyz=res.cp_xyz, cp_true=X_true,
                                    V=mesh.V, F=mesh.F, face_kind=np.asarray(res.face_kind))
        out[key] = row
    return out


def _med(x):
    x = [v for v in x if v is not None]
    return statistics.median(x) if x else float("nan")


def _removed(x) -> str:
    x = [v for v in x if v is not None]
    return f"{statistics.median(x):g} / {max(x)}" if x else "—"


def tables(doc: dict) -> str:
    """The markdown of ``accuracy_raw.md`` from the JSON document."""
    subs, methods = doc["subjects"], doc["methods"]
    L = [f"# Face accuracy on studio-like captures (issue 11): by region and by CP source", "",
         f"`benchmarks/bench_accuracy_raw.py`, {len(subs)} captures ({doc['set']}): "
         + "; ".join(f"`{n}` {c['hull']} {c['voxel'] * 1000:g} mm, views {','.join(str(v) for v in c['views'])}"
                     + (f", bumps {c['bumps'] * 1000:g} mm" if c.get("bumps") else "")
                     for n, c in doc["captures"].items()) + ".",
         "1 px click noise, clicks only. Face error: true face surface seen by a photograph -> mesh (mm).", ""]
    L += ["| method | median mean (mm) | median p95 (mm) | worst mean | median ratio to input | ratio <= 0.5 | "
          "valid | mask faces the repair removed (median / max) | median time (s) | median normal p95 (deg) |",
          "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|"]
    for k in methods:
        rows = [s["rows"].get(k, {}) for s in subs.values()]
        ok = [r for r in rows if "mean_mm" in r]
        ratio = [r["mean_mm"] / s["rows"]["input"]["mean_mm"] for r, s in zip(rows, subs.values()) if "mean_mm" in r]
        val = [r["valid"] for r in ok if r.get("valid") is not None]
        L.append(f"| `{k}`: {METHODS[k][0]} | {_med([r['mean_mm'] for r in ok]):.2f} | "
                 f"{_med([r['p95_mm'] for r in ok]):.2f} | {max(r['mean_mm'] for r in ok):.2f} | "
                 f"{_med(ratio):.2f} | {f'{sum(x <= 0.5 for x in ratio)}/{len(ratio)}' if k != 'input' else '—'} | "
                 f"{(str(sum(val)) + '/' + str(len(val))) if val else '—'} | "
                 f"{_removed([r.get('mask_faces_removed') for r in ok])} | "
                 f"{format(_med([r['time_s'] for r in ok]), '.2f') if k != 'input' else '—'} | "
                 f"{format(_med([r.get('normal_p95_deg') for r in ok]), '.1f')} |")
    L += ["", "Per capture: mean / p95 (mm); `!` invalid, `x` failed.", "",
          "| capture | " + " | ".join(f"`{k}`" for k in methods) + " |", "|---|" + "---:|" * len(methods)]
    for n, s in subs.items():
        cells = []
        for k in methods:
            r = s["rows"].get(k, {})
            cells.append("x" if "mean_mm" not in r else
                         f"{r['mean_mm']:.2f} / {r['p95_mm']:.1f}{' !' if r.get('valid') is False else ''}")
        L.append(f"| {n} | " + " | ".join(cells) + " |")
    groups = list(next(iter(subs.values()))["rows"]["input"]["region"])
    share = {g: statistics.mean(s["rows"]["input"]["region"][g][0] for s in subs.values()) for g in groups}
    L += ["", "By region: each sample attributed to the nearest template CP (l+r merged); share of the face "
          "(mean over captures) and mean error (mm, mean over captures), seam (external) CPs marked *.", "",
          "| region | share | " + " | ".join(f"`{k}`" for k in methods) + " |", "|---|---:|" + "---:|" * len(methods)]
    ext = set(doc["external_groups"])

    def reg_mean(k, g):
        v = [s["rows"][k]["region"][g][1] for s in subs.values() if "region" in s["rows"].get(k, {})]
        v = [x for x in v if x is not None]
        return statistics.mean(v) if v else float("nan")

    ref = "pyramids_hull" if "pyramids_hull" in methods else methods[-1]
    for g in sorted(groups, key=lambda g: -share[g] * reg_mean(ref, g)):
        L.append(f"| `{g}`{'*' if g in ext else ''} | {share[g] * 100:.1f} % | "
                 + " | ".join(f"{reg_mean(k, g):.2f}" for k in methods) + " |")
    L += ["", "By the kind of the nearest result face: share / mean (mm), medians over captures.", "",
          "| method | mask | fill | bridge | body |", "|---|---:|---:|---:|---:|"]
    for k in methods:
        if k == "input":
            continue
        cells = []
        for kind in ("mask", "fill", "bridge", "body"):
            v = [s["rows"][k]["by_kind"].get(kind) for s in subs.values() if "by_kind" in s["rows"].get(k, {})]
            v = [x for x in v if x]
            cells.append(f"{_med([x['share'] for x in v]) * 100:.1f} % / {_med([x['mean_mm'] for x in v]):.2f}"
                         if v else "—")
        L.append(f"| `{k}` | " + " | ".join(cells) + " |")
    L += ["", "CP 3D error against the true CPs (mm, median; count), by source and seam (ext) or not:", "",
          "| method | " + " | ".join(f"{s}{' ext' if e else ''}" for s, e in doc["cp_classes"]) + " |",
          "|---|" + "---:|" * len(doc["cp_classes"])]
    for k in methods:
        if k == "input":
            continue
        by = {}
        for s in subs.values():
            for n, (src, e, err) in s["rows"].get(k, {}).get("cp", {}).items():
                by.setdefault((src, e), []).append(err)
        L.append(f"| `{k}` | " + " | ".join(
            f"{statistics.median(by[c]):.2f} ({len(by[c])})" if c in by else "—"
            for c in map(tuple, doc["cp_classes"])) + " |")
    L += tail_tables(doc)
    return "\n".join(L) + "\n"


_TAIL_KINDS = {"region": "by region (nearest template CP, l+r merged; seam CPs *)",
               "kind": "by the kind of the nearest result face", "side": "by side (the result outside / inside the truth)",
               "view": "by the best photograph's incidence (cosine of the true normal and the direction to it: "
                       "grazing < 0.5 <= oblique < 0.8 <= frontal) / the number of photographs that see the sample",
               "cp_source": "by the source of the nearest CP (one_view_hull: clicked in one photograph; ext: a seam CP)"}


def tail_tables(doc: dict) -> list:
    """The markdown lines of the tail's breakdown: the samples above each capture's p95, by label (:func:`tail_rows`).

    Per label: its share of the tail and of the face, and the tail's mean error there, means over captures."""
    subs = doc["subjects"]
    methods = [k for k in doc["methods"] if k != "input" and any("tail" in s["rows"].get(k, {}) for s in subs.values())]
    if not methods:
        return []
    ref = "pyramids_hull" if "pyramids_hull" in methods else methods[0]
    ext = set(doc["external_groups"])
    L = ["", f"Samples above each capture's p{TAIL_Q:g} (the tail): share of the tail, share of the face, and the "
         "tail's mean error (mm) per label, means over captures; sorted by the tail's share under "
         f"`{ref}`; the p{TAIL_Q:g} itself: " + ", ".join(
             f"`{k}` {statistics.mean(s['rows'][k]['tail']['threshold_mm'] for s in subs.values() if 'tail' in s['rows'].get(k, {})):.2f} mm"
             for k in methods) + " (mean)."]
    for lk, title in _TAIL_KINDS.items():
        labs = {}
        for k in methods:
            for s in subs.values():
                for g, v in s["rows"].get(k, {}).get("tail", {}).get(lk, {}).items():
                    labs.setdefault(g, {}).setdefault(k, []).append(v)

        def mean_of(g, k, i, n=len(subs)):
            v = labs[g].get(k, [])
            if i < 2:  # shares: a capture without the label counts 0
                return sum(x[i] for x in v) / n
            v = [x[i] for x in v if x[i] is not None]
            return statistics.mean(v) if v else float("nan")

        order = sorted(labs, key=lambda g: -mean_of(g, ref, 0))
        L += ["", f"Tail {title}:", "", "| label | face share | " + " | ".join(f"`{k}` tail share / mean" for k in methods)
              + " |", "|---|---:|" + "---:|" * len(methods)]
        for g in order:
            if max(mean_of(g, k, 0) for k in methods) < 0.005 and lk == "region":
                continue
            L.append(f"| `{g}`{'*' if lk == 'region' and g in ext else ''} | {mean_of(g, ref, 1) * 100:.1f} % | "
                     + " | ".join(f"{mean_of(g, k, 0) * 100:.1f} % / {mean_of(g, k, 2):.2f}" for k in methods) + " |")
    return L


def main(argv=None) -> int:
    from facelift.io.atomic import atomic_write_text
    from facelift.surgery.template import load_template

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--work", default=str(ROOT / "benchmarks" / "work" / "cases_raw"))
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--methods", default=",".join(METHODS))
    ap.add_argument("--captures", default=None, help="comma-separated capture names (default all)")
    ap.add_argument("--tuning", action="store_true", help="the tuning captures instead (written as accuracy_raw_tuning)")
    ap.add_argument("--extreme", action="store_true", help="the extreme captures instead (written as accuracy_raw_extreme)")
    ap.add_argument("--hooded", action="store_true", help="the hooded-lid captures instead (written as accuracy_raw_hooded)")
    ap.add_argument("--stem", default=None, help="write STEM.md / STEM.json instead of the set's default name")
    ap.add_argument("--merge", action="store_true",
                    help="keep the other methods' rows of the existing .json (only --methods are rerun)")
    ap.add_argument("--dump", default=None, help="also write each run's per-sample arrays (npz) into this folder")
    args = ap.parse_args(argv)
    pool = TUNING if args.tuning else EXTREME if args.extreme else HOODED if args.hooded else CAPTURES
    which = "tuning" if args.tuning else "extreme" if args.extreme else "hooded" if args.hooded else "evaluation"
    names = list(pool) if args.captures is None else args.captures.split(",")
    methods = ["input"] + [m for m in args.methods.split(",") if m != "input"]
    work = Path(args.work)
    work.mkdir(parents=True, exist_ok=True)
    T = load_template("makehuman")
    subs = {}
    for n in names:
        d = ensure(work, n, pool[n])
        subs[n] = {"rows": run_one(d, methods, dump=Path(args.dump) if args.dump else None)}
        print(n, " ".join(f"{k} {r.get('mean_mm', float('nan')):.2f}" for k, r in subs[n]["rows"].items()), flush=True)
    classes = sorted({(src, e) for s in subs.values() for r in s["rows"].values() for src, e, _ in r.get("cp", {}).values()})
    doc = {"set": which, "captures": {n: pool[n] for n in names},
           "methods": methods, "subjects": subs, "cp_classes": [list(c) for c in classes],
           "external_groups": sorted({_base(n) for n, e in zip(T.cp_names, T.cp_external) if e})}
    stem = args.stem or ("accuracy_raw" if which == "evaluation" else f"accuracy_raw_{which}")
    out = Path(args.out)
    if args.merge and (out / f"{stem}.json").is_file():
        old = json.loads((out / f"{stem}.json").read_text())
        keep = [m for m in old["methods"] if m not in methods]
        for n in names:
            if n in old["subjects"]:
                subs[n]["rows"] = {**{k: old["subjects"][n]["rows"][k] for k in keep}, **subs[n]["rows"]}
        doc["methods"] = [m for m in METHODS if m in set(old["methods"]) | set(methods)]
        doc["cp_classes"] = sorted({tuple(c) for c in old["cp_classes"]} | set(classes))
        doc["cp_classes"] = [list(c) for c in doc["cp_classes"]]
    atomic_write_text(out / f"{stem}.json", json.dumps(doc, separators=(",", ":")))  # compact: about 280 kB for 12 captures
    atomic_write_text(out / f"{stem}.md", tables(doc))
    print(f"wrote {out / stem}.md")
    return 0


if __name__ == "__main__":
    sys.exit(main())
