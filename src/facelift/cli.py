"""The ``facelift`` command line.  Thin: parse, load, call the pipeline, save, report.

Exit codes (:mod:`facelift.errors`): 0 valid, 1 written but invalid (the
failed checks named on stderr), 2 bad input or unusable output path (one
line naming file and field; nothing written), 3 the environment (disk full,
permissions, EGL), 4 an internal error (one line and a bug-report hint; set
``FACELIFT_TRACEBACK=1`` for the traceback).
"""

from __future__ import annotations

import argparse
import json
import sys
import threading
import time
import warnings
from pathlib import Path

from facelift.errors import (EXIT_ENVIRONMENT, EXIT_INPUT, EXIT_INTERNAL, EXIT_INVALID, EXIT_OK, FaceliftError,
                             InputError)

__all__ = ["main", "build_parser", "EXIT_CODES"]

EXIT_CODES = f"""exit codes:
  {EXIT_OK}  success (run: the result is written and valid; validate: the case is valid)
  {EXIT_INVALID}  the result is written but fails a validity check (named on stderr; see report.json)
  {EXIT_INPUT}  bad input or unusable output path: one line naming the file and field; nothing is written
  {EXIT_ENVIRONMENT}  the environment: disk full, permission denied, a missing system component (EGL)
  {EXIT_INTERNAL}  internal error (a bug in facelift): one line and where to report it
"""
BUG_HINT = "this is a bug in facelift; please report it with the command line (FACELIFT_TRACEBACK=1 shows the traceback)"


#: every warning line this process printed, in order (``run`` copies them into report.json's ``warnings``)
_PRINTED_WARNINGS: list[str] = []


def _print_warning(message, category, filename, lineno, file=None, line=None):
    clear = "\r\x1b[K" if sys.stderr.isatty() else ""  # over a live progress line (redrawn after)
    print(f"{clear}facelift: warning: {message}", file=sys.stderr)
    _PRINTED_WARNINGS.append(str(message))


class Progress:
    """Stage progress of a run on stderr: a live line on a terminal, plain lines otherwise.

    On a terminal one line is redrawn in place, ``[k/N] stage  elapsed``
    (ticking while a stage runs), and cleared at the end; with ``verbose``
    every stage's time stays on its own line.  Not on a terminal (a log, a
    pipe, CI): plain lines, one per stage that took at least ``threshold``
    seconds (every stage with ``verbose``), nothing redrawn.  ``quiet``: nothing.
    Called as :func:`facelift.surgery.pipeline.run`'s ``progress``:
    ``(stage, "start"|"end", seconds)``.
    """

    def __init__(self, *, quiet=False, verbose=False, threshold=1.0, stages=(), stream=None, live=None,
                 tick=0.25):
        self.quiet, self.verbose, self.threshold = quiet, verbose, threshold
        self.stream = sys.stderr if stream is None else stream
        self._live = self.stream.isatty() if live is None else bool(live)
        self.stages = list(stages)
        self.tick = tick
        self._t_run = time.perf_counter()
        self._current = None  # (stage, start time)
        self._lock = threading.Lock()
        self._ticker = None

    def _index(self, stage):
        if stage not in self.stages:
            self.stages.append(stage)
        return self.stages.index(stage) + 1

    def _draw(self):
        with self._lock:
            if self._current is None:
                return
            stage, t0 = self._current
            now = time.perf_counter()
            line = (f"facelift: [{self._index(stage)}/{len(self.stages)}] {stage:<12} {now - t0:6.1f} s"
                    f"  (total {now - self._t_run:5.1f} s)")
            print(f"\r{line}\x1b[K", end="", file=self.stream, flush=True)

    def _run_ticker(self, stop):
        while not stop.wait(self.tick):
            self._draw()

    def __call__(self, stage: str, event: str, seconds: float | None = None):
        if self.quiet:
            return
        if event == "start":
            self._index(stage)
            self._current = (stage, time.perf_counter())
            if self._live:
                self._draw()
                if self._ticker is None:
                    stop = threading.Event()
                    th = threading.Thread(target=self._run_ticker, args=(stop,), daemon=True)
                    th.start()
                    self._ticker = (th, stop)
        elif event == "end":
            with self._lock:
                self._current = None
                if self._live:
                    print("\r\x1b[K", end="", file=self.stream, flush=True)
                if self.verbose or (seconds or 0) >= self.threshold:
                    print(f"  {stage:<14} {seconds:7.3f} s", file=self.stream, flush=True)

    def close(self):
        """Stop the ticking and clear the live line."""
        if self._ticker is not None:
            th, stop = self._ticker
            stop.set()
            th.join()
            self._ticker = None
        if self._live and not self.quiet:
            with self._lock:
                self._current = None
                print("\r\x1b[K", end="", file=self.stream, flush=True)


# ---------------------------------------------------------------- commands

def _warn_triangulation(tri, label: str) -> None:
    for w in tri.warnings:
        print(f"facelift: warning: {label}: points_2d: {w}", file=sys.stderr)
        _PRINTED_WARNINGS.append(f"{label}: points_2d: {w}")


def _surgery_context(e: FaceliftError, case) -> FaceliftError:
    """A stage's error, prefixed with the case file when it names none."""
    msg = str(e)
    if case is not None and not msg.startswith(case.path.name) and str(case.path) not in msg:
        return type(e)(f"{case.path.name}: {msg}")
    return e


def _kernels_compiled() -> bool:
    """Whether numba's on-disk cache holds facelift's compiled kernels (any index file where numba writes them:
    ``NUMBA_CACHE_DIR``, else each module's ``__pycache__``); a fresh install compiles them on its first run."""
    import os

    pkg = Path(__file__).resolve().parent
    root = os.environ.get("NUMBA_CACHE_DIR")
    where = ([Path(root)] if root else  # numba's in-tree locator, then its user-wide one (a read-only install)
             [pkg / "geometry" / "__pycache__", pkg / "surgery" / "__pycache__", Path.home() / ".cache" / "numba"])
    try:
        return any(next(d.rglob("*.nbi"), None) is not None for d in where if d.is_dir())
    except OSError:
        return True  # unreadable: say nothing


def cmd_run(args) -> int:
    from facelift.io.case_json import case_document

    _exit_when_done()
    case_document(args.case)  # a missing, malformed or non-v1 case file: load_case's own error, before the imports
    from facelift.api import check_case, failed_checks, report_head_start, run, save_result

    if not args.quiet and not _kernels_compiled():
        print("facelift: first run on this install: compiling the geometry kernels (once, about 30 s; "
              "scripts/setup.sh does it ahead)", file=sys.stderr)
    _freeze_imports()
    if _OWN_PROCESS:  # the process's own `run` keeps the memory it frees for its next arrays (fewer page faults,
        from facelift.allocator import tune_malloc  # the same results; not the servers of `annotate` and `view`)

        tune_malloc()
    from facelift.kernel_cache import install as fast_kernel_loads  # numba's cached kernels loaded without

    fast_kernel_loads()  # its compiler's set-up (the same machine code, the same results; issue 12)

    t0 = time.perf_counter()
    n_warned = len(_PRINTED_WARNINGS)
    case, det = _auto_case(args) if args.auto else (args.case, None)
    case, tri = check_case(case, output=args.output)  # everything, before any work
    if not args.quiet:
        _warn_triangulation(tri, case.path.name)
    from facelift.surgery.pipeline import STAGES

    stages = STAGES
    if not args.no_report:
        from facelift.viz.report import REPORT_STAGES

        stages = STAGES + REPORT_STAGES
    progress = Progress(quiet=args.quiet, verbose=args.verbose, stages=stages)
    head = None if args.no_report else report_head_start(case, tri)  # (the photo figures, beside the surgery)
    if not args.no_report:  # the figures' OpenGL context made on a thread while the surgery runs (after the fork)
        from facelift.viz.figures import prepare_renderer

        prepare_renderer()
    import contextlib

    from facelift.io.textured import decoded_photos

    # the report's photo figures drawn here: from the photographs the surgery decoded
    photos_once = decoded_photos() if head is None and not args.no_report else contextlib.nullcontext()
    try:
        with photos_once:
            try:
                res = run(case, deform=args.deform, hole_weight=args.hole_weight, refine_holes=args.refine_holes,
                          seam=args.seam, progress=progress, full_checks=args.full_checks,
                          deform_options={"outward": False} if getattr(args, "no_outward", False) else None,
                          silhouette=getattr(args, "silhouette", None), stereo=getattr(args, "stereo", None),
                          cp_reread=getattr(args, "reread", None), triangulation=tri)
            except FaceliftError as e:
                raise _surgery_context(e, case) from None
            import dataclasses

            if det is not None:
                res = dataclasses.replace(res, report={**res.report, "detection": det.to_json()})
            # every warning this run printed (the case's, the triangulation's, the stages'), as printed
            res = dataclasses.replace(res, report={**res.report, "warnings": list(_PRINTED_WARNINGS[n_warned:])})
            out = save_result(res, args.output, formats=args.format or [], report=not args.no_report,
                              progress=progress, head_start=head)
    finally:
        progress.close()
        if head is not None:
            head.cancel()  # (nothing left to kill once save_result took its result)
    if getattr(args, "texture", False):
        _texture(out, args)
    if not args.quiet:
        print(res.summary_line())
        print(f"wrote {out} in {time.perf_counter() - t0:.2f} s")
    if not res.ok:
        print(f"facelift: result INVALID: {'; '.join(failed_checks(res.report.get('checks', {})))} "
              f"(written to {out}; see report.json)", file=sys.stderr)
    return EXIT_OK if res.ok else EXIT_INVALID


def _auto_case(args):
    """``run --auto``: the case with its CPs detected (exit 2 naming the photograph when detection fails)."""
    from facelift.detection.detect import AUTO_MAX_YAW_DEG, auto_case
    from facelift.io.atomic import check_output_dir
    from facelift.io.case import case_inputs, load_case

    case = load_case(args.case, require_clicks=False)
    check_output_dir(args.output, inputs=case_inputs(case))  # before the detection's work
    case, det = auto_case(case, min_confidence=args.min_confidence)
    if not args.quiet:
        n = sum(len(p) for p in det.points_2d.values())
        print(f"detected {n} CPs in {len(det.points_2d)} photographs"
              + (f"; {len(det.outliers)} dropped by the multi-view check" if det.outliers else "")
              + (f"; left out, the face turned more than {AUTO_MAX_YAW_DEG:g} degrees from them: "
                 f"{', '.join(det.turned)}" if det.turned else "")
              + (f"; {len({o['cp'] for o in det.one_view})} unsure CPs placed from their most confident photograph"
                 if det.one_view else "")
              + (f"; {len({o['cp'] for o in det.ears if 'follows' not in o})} ear CPs moved to the heights of the "
                 "frontal photograph's outline" if det.ears else "")
              + (f" ({len({o['cp'] for o in det.ears if 'follows' in o})} CPs below the ears moved with them)"
                 if any('follows' in o for o in det.ears) else "")
              + (f"; {len(det.forehead)} forehead CPs moved to the heights of the head's outline" if det.forehead
                 else "")
              + (f"; {len(det.profile)} profile CPs at the depth of the photographs' outlines" if det.profile else "")
              + (f"; left to placement: {', '.join(det.left_to_placement)}" if det.left_to_placement else ""),
              file=sys.stderr)
    return case, det


def cmd_detect(args) -> int:
    from facelift.detection.detect import detect_case, merge_points, write_points, written_sd_px
    from facelift.io.case import load_case

    case = load_case(args.case, require_clicks=False)
    det = detect_case(case, min_confidence=args.min_confidence, max_reprojection_px=args.max_reprojection,
                      reproject=not args.no_reproject)
    if len(det.no_face) == len(det.photos):
        raise InputError(f"{case.path.name}: no face found in any photograph ({', '.join(det.no_face)})")
    for n in det.no_face:
        print(f"facelift: warning: {case.path.name}: cameras.{n}.image: no face found", file=sys.stderr)
    if args.json:
        print(json.dumps(det.to_json(), indent=2))
    else:
        _print_detections(det, case)
    if args.write:
        clicks = case.raw.get("points_2d", {})
        merged, written, kept = merge_points(clicks, det.points_2d, overwrite=args.overwrite)
        path, backup = write_points(case.path, merged, sd_px=written_sd_px(det, case.template.cp_names, clicks,
                                                                        overwrite=args.overwrite))
        total = sum(len(p) for p in clicks.values())
        print(f"wrote {path} ({written} detections written, {total - kept} of them over your clicks; "
              f"{kept} of your {total} clicks kept{'' if args.overwrite or not kept else ' (--overwrite replaces them)'}"
              f"; previous file: {backup.name})", file=sys.stderr if args.json else sys.stdout)
    return 0


def cmd_annotate(args) -> int:
    if not 0 <= args.port <= 65535:
        raise InputError(f"annotate: --port {args.port}: must be between 0 and 65535")
    if args.template:
        from facelift.annotation.template_server import TemplateAnnotationServer

        if args.case or not args.output:
            raise InputError("annotate --template MESH: give -o PACK (the template pack to write) and no CASE")
        srv = TemplateAnnotationServer(args.template, args.output, base=args.base, port=args.port)
        print(f"placing the CPs of '{args.base}' on {args.template} at {srv.url}  (Ctrl-C to stop; Save writes "
              f"{Path(args.output) / 'template.json'})", flush=True)
    else:
        from facelift.annotation.server import AnnotationServer

        if not args.case:
            raise InputError("annotate: give a CASE (or --template MESH -o PACK)")
        srv = AnnotationServer(args.case, port=args.port, detect=not args.no_detect)
        print(f"annotating {srv.case_path} at {srv.url}  (Ctrl-C to stop; Save writes the case, keeping "
              f"{srv.case_path.name}.bak)", flush=True)
    if not args.no_browser:
        import webbrowser

        webbrowser.open(srv.url)
    try:
        srv.serve_forever()
    except KeyboardInterrupt:
        pass
    return 0


def _print_detections(det, case) -> None:
    print(f"{'photograph':<22}{'face':>6}{'yaw':>7}{'CPs':>5}{'mean conf':>11}")
    for n, d in det.photos.items():
        conf = list(det.confidence.get(n, {}).values())
        print(f"{n:<22}{'yes' if d.found else 'NO':>6}{d.yaw_deg:>7.1f}{len(det.points_2d.get(n, {})):>5}"
              f"{(sum(conf) / len(conf)) if conf else float('nan'):>11.2f}")
    if getattr(det, "head_crop", None):
        print("face found only in the crop of the body's head (a full-body view): " + ", ".join(det.head_crop))
    for o in det.outliers:
        print(f"dropped {o['cp']} in {o['camera']}: reprojection error {o['error_px']:.1f} px (multi-view check)")
    for o in det.low_confidence:
        print(f"not proposed {o['cp']} in {o['camera']}: confidence {o['confidence']:.2f} (--min-confidence)")
    by_cam: dict = {}
    for r in getattr(det, "reprojected", []):
        by_cam.setdefault(r["camera"], []).append(r["cp"] + ("*" if r["replaced"] is not None else ""))
    for n, cps in by_cam.items():
        print(f"reprojected into {n} from the other photographs (* replacing a less confident detection): "
              + ", ".join(cps))
    if det.left_to_placement:
        print("left to the pipeline's placement (one view + hull, or predicted): " + ", ".join(det.left_to_placement))
def _texture(outdir, args) -> dict:
    """``facelift texture`` on a run output (also ``run --texture``); prints one summary line."""
    from facelift.api import texture_output

    t0 = time.perf_counter()
    block = texture_output(outdir, size=args.texture_size, smoothness=args.smoothness, ply=args.ply)
    if not args.quiet:
        h = (f"; held-out {block['holdout_camera']}: {block['holdout_psnr_db']:.2f} dB, SSIM {block['holdout_ssim']:.3f} "
             f"(per-vertex colour {block['baseline_psnr_db']:.2f} dB)" if "holdout_psnr_db" in block else "")
        print(f"texture: {len(block['photographs'])} photographs, {block['seam_edges']} seam edges "
              f"({block['seam_edges_face']} on the face), {block['unseen_faces']} faces unseen (filled){h}; "
              f"{time.perf_counter() - t0:.1f} s")
    return block


def cmd_texture(args) -> int:
    _texture(Path(args.outdir), args)
    return EXIT_OK


def _texture_options(p) -> None:
    p.add_argument("--texture-size", type=int, default=4096, metavar="N", help="atlas side in texels (default: %(default)s)")
    p.add_argument("--smoothness", type=float, default=None,
                   help="Potts weight of view selection (default 0.5; 0: every face its best view)")
    p.add_argument("--ply", action="store_true", help="also write textured.ply with vertex colours")


def cmd_validate(args) -> int:
    import numpy as np

    from facelift.api import check_case
    from facelift.geometry.mesh import connected_components

    case, tri = check_case(args.case, output=args.output)
    _warn_triangulation(tri, case.path.name)
    n2 = sum(len(v) for v in case.points_2d.values())
    ncomp, lab = connected_components(case.body.F, case.body.n_vertices)
    holes = ""
    if ncomp > 1:  # pieces of a few triangles (a speck the meshing left): told, kept as they are
        sizes = np.bincount(np.asarray(lab)[case.body.F[:, 0]], minlength=ncomp)
        specks = sizes[(sizes > 0) & (sizes < max(20, 0.001 * case.body.n_faces))]
        if len(specks):
            holes += (f", {len(specks)} of them tiny ({', '.join(str(int(k)) for k in sorted(specks)[:4])}"
                      f"{', ...' if len(specks) > 4 else ''} triangles; kept as they are)")
    if not case.body_known_closed():  # closed by run's first stage: tried here, so that a hole it cannot close fails now
        from facelift.surgery.pipeline import cameras_up, close_body

        try:
            _, found = close_body(case.body, up=case.up if case.up is not None else cameras_up(case.cameras))
        except FaceliftError as e:
            raise InputError(f"{case.path.name}: {e}") from None
        if found:
            holes = f", {len(found)} hole{'s' if len(found) > 1 else ''} that run closes"
    print(f"{case.path}: ok — body {case.body.n_vertices} vertices / {case.body.n_faces} triangles "
          f"({case.units}, {ncomp} component{'s' if ncomp != 1 else ''}{holes}), template '{case.template.name}' "
          f"({len(case.template.cp_names)} CPs), "
          f"{len(case.cameras)} cameras, {n2} clicks, {len(case.points_3d)} 3D points")
    return 0


def cmd_triangulate(args) -> int:
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import triangulate_case

    from facelift.surgery.pipeline import consistent_cameras

    case, _ = consistent_cameras(load_case(args.case))  # as `run` and `validate`: a camera all off is left out
    tri = triangulate_case(case)
    if args.json:
        print(json.dumps({"views": list(tri.views), "cps": tri.table(), "warnings": tri.warnings}, indent=2))
        return 0
    views = list(tri.views)

    def num(x, spec):
        return "-" if x is None else format(x, spec)

    widths = [max(10, len(v)) for v in views]  # whole camera names: face_left_30 and face_left_60 differ at the end
    head = (f"{'CP':<22}{'source':<15}{'views':>6}{'angle':>8}{'rms px':>8}{'sd mm':>8}  "
            + "  ".join(f"{v:>{w}}" for v, w in zip(views, widths)))
    print(head)
    for row in tri.table():
        # a CP clicked once sits on its ray: its reprojection error is zero by construction, not a measurement
        measured = row["source"] == "triangulated"
        errs = "  ".join(f"{num(row['errors_px'][v] if measured else None, '.2f'):>{w}}" for v, w in zip(views, widths))
        print(f"{row['cp']:<22}{row['source']:<15}{row['n_views']:>6}{num(row['angle_deg'], '.1f'):>8}"
              f"{num(row['rms_px'] if measured else None, '.2f'):>8}{num(row['sigma_mm'], '.1f'):>8}  {errs}")
    counts = {s: tri.source.count(s) for s in dict.fromkeys(tri.source)}
    print("sources: " + ", ".join(f"{k} {v}" for k, v in counts.items())
          + "; sd mm: the RMS 3D error the CP expects (a radius, every source); px errors only for "
            "triangulated CPs (a CP clicked once lies on its ray: zero by construction)")
    for w in tri.warnings:
        print(f"warning: {w}")
    return 0


def cmd_template(args) -> int:
    from facelift.surgery.template import builtin_templates, export_template, load_template, template_summary

    if args.template_cmd == "list":
        for n in builtin_templates():
            t = load_template(n)
            print(f"{n:<16}{len(t.cp_names):>4} CPs {len(t.pyramids):>4} pyramids {t.mesh.n_vertices:>7} vertices")
        return 0
    if args.template_cmd == "show":
        t = load_template(args.name)
        s = template_summary(t)
        if args.json:
            print(json.dumps(s, indent=2))
        else:
            print(f"template {s['name']}: {t.mesh.n_vertices} vertices, {t.mesh.n_faces} triangles")
            print(f"{'CP':<22}{'external':>9}   x, y, z (m)")
            for name, ext, xyz in zip(t.cp_names, t.cp_external, t.cp_positions()):
                print(f"{name:<22}{'yes' if ext else '':>9}   {xyz[0]:+.4f} {xyz[1]:+.4f} {xyz[2]:+.4f}")
            print(f"{len(t.pyramids)} pyramids; barycenter = " +
                  " + ".join(f"{w:g}*{n}" for n, w in zip(t.cp_names, t.bary_weights) if w != 0))
        return 0
    if args.template_cmd == "export":
        import os

        from facelift.io.atomic import staged_dir
        src = load_template(args.name).path  # its template.json (raises if there is no such template)
        inputs = [("the template", src.parent)] if src is not None else []
        with staged_dir(args.dir, command="template export", inputs=inputs) as tmp:
            export_template(args.name, tmp / ".pack")  # export_template wants an empty folder
            for f in (tmp / ".pack").iterdir():
                os.replace(f, tmp / f.name)
            (tmp / ".pack").rmdir()
        print(f"exported template '{args.name}' to {Path(args.dir) / 'template.json'}")
        return 0
    raise AssertionError(args.template_cmd)


def _check_synth_args(args) -> None:
    """Option values ``synth`` cannot work with: exit 2 naming the option, before any work."""
    import math

    from facelift.io.atomic import check_output_dir

    if not (math.isfinite(args.voxel) and 0.002 <= args.voxel <= 0.1):
        raise InputError(f"synth: --voxel {args.voxel:g}: must be between 0.002 and 0.1 m")
    if not (math.isfinite(args.noise) and 0 <= args.noise <= 50):
        raise InputError(f"synth: --noise {args.noise:g}: must be between 0 and 50 px")
    if args.views:
        try:
            views = [float(v) for v in args.views.split(",")]
        except ValueError:
            raise InputError(f"synth: --views '{args.views}': comma-separated numbers (degrees) expected") from None
        if len(views) < 2 or not all(math.isfinite(v) and -180 <= v <= 180 for v in views):
            raise InputError(f"synth: --views '{args.views}': at least two azimuths between -180 and 180 degrees")
    if args.count is not None and not 1 <= args.count <= 1000:
        raise InputError(f"synth: --count {args.count}: must be between 1 and 1000")
    if getattr(args, "distortion", None):
        from facelift.capture.lens import parse_distortion

        parse_distortion(args.distortion)
    check_output_dir(args.outdir, inputs=[("the subject file", args.subject)] if args.subject else ())


def _parse_turn(text: str):
    """``--turn YAW,PITCH`` -> (yaw, pitch) degrees (InputError naming the option otherwise)."""
    try:
        yaw, pitch = (float(x) for x in text.split(","))
    except ValueError:
        raise InputError(f"synth: --turn {text!r}: expected YAW,PITCH in degrees, e.g. 25,15") from None
    return yaw, pitch


def cmd_synth(args) -> int:
    from facelift.capture.synth import synthesize, synthesize_many

    _check_synth_args(args)
    kw = dict(voxel=args.voxel, noise=args.noise, units=args.units, hull=args.hull, mc_method=args.mc_method,
              bumps=args.bumps * 1e-3, min_views=args.min_views, lids=getattr(args, "lids", "makehuman"),
              lid_strength=getattr(args, "lid_strength", 8.0) * 1e-3)
    if getattr(args, "no_texture_photos", False):
        kw.update(ring_photos=False, holdout=False)
    if getattr(args, "distortion", None):
        kw["distortion"] = args.distortion
    if getattr(args, "turn", None):
        kw["turn"] = _parse_turn(args.turn)
    if getattr(args, "backdrop", "flat") != "flat":
        kw["backdrop"] = args.backdrop
    if args.views:
        kw["views"] = [float(v) for v in args.views.split(",")]
    if args.subject:
        from facelift.capture.subjects import load_params

        kw["params"] = load_params(args.subject)
    if args.count and args.count > 1:
        synthesize_many(args.outdir, args.count, first_seed=args.seed, **kw)
        print(f"wrote {args.count} cases under {args.outdir}")
    else:
        s = synthesize(args.outdir, seed=args.seed, **kw)
        print(f"wrote case {Path(args.outdir) / 'case.json'}" + (f" ({s.get('summary', '')})" if isinstance(s, dict) and s.get("summary") else ""))
    return 0


def cmd_eval(args) -> int:
    from facelift.evaluation.evaluate import evaluate_run

    if args.no_write:
        rep = evaluate_run(args.outdir, args.ground_truth, write=False)
    else:  # eval adds files to the result folder: stage a copy and swap it in, like any output
        import shutil

        from facelift.io.atomic import MARKER, check_output_dir, staged_dir

        outdir = Path(args.outdir)
        if not (outdir / "report.json").is_file():
            raise InputError(f"{outdir}: no report.json (is this the output folder of `facelift run`?)")
        check_output_dir(outdir, inputs=[("the ground truth", args.ground_truth)], accept_legacy=True)
        with staged_dir(outdir, command="run + eval", inputs=[("the ground truth", args.ground_truth)],
                        accept_legacy=True) as tmp:
            shutil.copytree(outdir, tmp, dirs_exist_ok=True, symlinks=True,
                            ignore=lambda d, names: [MARKER] if Path(d) == outdir else [])
            rep = evaluate_run(tmp, args.ground_truth, write=True)
    if args.json:
        print(json.dumps(rep, indent=2))
    else:
        for k in ("input", "result"):
            e = rep[k]
            nrm = e.get("normal")
            print(f"{k:<7} face error: mean {e['mean_mm']:.2f} mm, p95 {e['p95_mm']:.2f} mm, max {e['max_mm']:.2f} mm"
                  + (f"; normals off by median {nrm['median_deg']:.1f}, p95 {nrm['p95_deg']:.1f} deg" if nrm else ""))
    return 0


def cmd_import_cameras(args) -> int:
    from facelift.interop.cases import import_cameras, parse_transform

    transform = parse_transform(args.transform) if args.transform else None
    out, cams, warns, checks = import_cameras(args.format, args.path, args.output, body=args.body, photos=args.photos,
                                              scale=args.scale, transform=transform, units=args.units,
                                              template=args.template, clicks=args.clicks)
    for w in warns:
        print(f"facelift: warning: {w}", file=sys.stderr)
    ious = [c.iou for c in checks if c.iou is not None]
    sil = f"; silhouette IoU {min(ious):.2f}..{max(ious):.2f}" if ious else ""
    ndist = sum(c.has_distortion for c in cams)
    print(f"wrote {out}: {len(cams)} cameras ({ndist} with distortion) from {args.format} '{args.path}'{sil}")
    return EXIT_OK


def cmd_batch(args) -> int:
    from facelift.batch.runner import run_batch

    return run_batch(args.cases, args.output, scheduler=args.scheduler, workers=args.workers, force=args.force,
                     report=args.report, deform=args.deform)


def cmd_view(args) -> int:
    from facelift.viz.viewer import open_viewer

    p = open_viewer(args.outdir, browser=not args.no_browser)
    print(p)
    return 0


def cmd_bench(args) -> int:
    from facelift.evaluation.bench import main as bench_main

    return int(bench_main(args.bench_args) or 0)


def _load_rigged(outdir):
    """``(V metres, F, rig, landmarks in metres, metres per unit)`` of a `facelift run` output folder."""
    from facelift.animation.rig import RIG_FILE, read_rig
    from facelift.api import landmarks_metres
    from facelift.io.meshes import read_mesh

    outdir = Path(outdir)
    if not (outdir / "result.ply").is_file():
        raise InputError(f"{outdir}: no result.ply (is this the output folder of `facelift run`?)")
    rig = read_rig(outdir / RIG_FILE)
    mesh = read_mesh(outdir / "result.ply", drop_unreferenced=False)
    lms, scale = landmarks_metres(outdir)
    if mesh.n_vertices != rig.blendshapes.n_vertices:
        raise InputError(f"{outdir / 'result.ply'}: {mesh.n_vertices} vertices, but {RIG_FILE} was made for "
                         f"{rig.blendshapes.n_vertices} (a result from another run?)")
    return mesh.V * scale, mesh.F, rig, lms, scale


def cmd_export(args) -> int:
    from facelift.animation.export import write_rig_glb

    V, F, rig, lms, _ = _load_rigged(args.outdir)
    out = Path(args.output) if args.output else Path(args.outdir) / "result.glb"
    if out.suffix.lower() != ".glb":
        raise InputError(f"{out}: --format glb writes a .glb file")
    write_rig_glb(out, V, F, rig, landmarks=lms)
    print(f"wrote {out} ({len(rig.names)} blend shapes, {', '.join(rig.helpers)}, {len(lms)} CP nodes)")
    return 0


def cmd_animate(args) -> int:
    import numpy as np

    from facelift.animation.rig import parse_weights, posed_scene
    from facelift.viz.render import render, save_png, view_camera

    weights = parse_weights(args.weights)
    out = Path(args.output)
    if out.suffix.lower() != ".png":
        raise InputError(f"{out}: -o must name a .png file")
    try:
        w, h = (int(x) for x in args.size.lower().split("x"))
    except ValueError:
        raise InputError(f"--size '{args.size}': WIDTHxHEIGHT expected, e.g. 800x900") from None
    if not (16 <= w <= 4096 and 16 <= h <= 4096):
        raise InputError(f"--size '{args.size}': each side between 16 and 4096 pixels")
    V, F, rig, _, _ = _load_rigged(args.outdir)
    rig.check_weights(weights)
    Vs, Fs, C = posed_scene(rig, V, F, weights)
    face = V[rig.template_vertex >= 0]
    views = {"front": [0.0], "left": [35.0], "right": [-35.0], "both": [0.0, 35.0]}[args.view]
    imgs = [render(Vs, Fs, view_camera(face, azimuth_deg=a, up=rig.up, front=rig.front, size=(w, h), fov_deg=25.0,
                                       margin=0.06), colors=C)[0] for a in views]
    save_png(out, np.hstack(imgs))
    print(f"wrote {out} ({', '.join(f'{k}={v:g}' for k, v in weights.items()) or 'neutral'})")
    shown = _show_expressions(Path(args.outdir), V, F, rig)
    if shown:
        print(f"added the expressions to {', '.join(shown)} in {args.outdir}")
    return 0


def _show_expressions(outdir: Path, V, F, rig) -> list:
    """Issue 15: the first `facelift animate` of a run puts its expressions into the report (a row of renders,
    ``fig_expressions.png``) and the viewer (sliders); later ones leave them.  A viewer with `facelift eval`'s
    error maps is left as it is (rebuilding it from disk would drop them).  Returns the files rewritten."""
    from facelift.viz.expressions import FIGURE, expressions_figure

    if (outdir / FIGURE).is_file() or not (outdir / "report.json").is_file():
        return []
    template = None
    try:
        from facelift.surgery.template import load_template

        template = load_template(json.loads((outdir / "report.json").read_text()).get("template") or "makehuman")
        if template.source_vertex is None:
            template = None
    except (FaceliftError, OSError, ValueError):
        template = None
    expressions_figure(outdir / FIGURE, V=V, F=F, rig=rig, template=template)
    from facelift.viz.report import rebuild_report

    rebuild_report(outdir)
    done = ["report.html"]
    if (outdir / "viewer.html").is_file() and not (outdir / "eval.json").is_file():
        from facelift.viz.viewer import rebuild_viewer

        rebuild_viewer(outdir)
        done.append("viewer.html")
    return done


def build_parser() -> argparse.ArgumentParser:
    from facelift import __version__

    p = argparse.ArgumentParser(prog="facelift", description=(
        "Give a low-resolution reconstructed body a high-definition face: reshape a neutral head to "
        "control points clicked in calibrated photos, sew it in, close every hole."),
        epilog=EXIT_CODES + "\nOUTDIR must be new, empty or an earlier facelift output (it holds .facelift-output), "
               "and must not hold the case or its inputs.", formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--version", action="version", version=f"facelift {__version__}")
    sub = p.add_subparsers(dest="cmd", required=True, metavar="COMMAND")

    r = sub.add_parser("run", help="run the whole pipeline on a case", description="Run the face-lift surgery on CASE and write OUTDIR/result.ply, landmarks.json, report.json (+ report.html, viewer.html).")
    r.add_argument("case", help="case.json (or a folder holding one)")
    r.add_argument("-o", "--output", required=True,
                   help="output folder: new, empty or an earlier facelift output (replaced atomically in one rename)")
    r.add_argument("--format", action="append", choices=["obj", "glb"], help="also write result.obj / result.glb (repeatable)")
    r.add_argument("--no-report", action="store_true", help="skip report.html, figures and viewer.html")
    r.add_argument("--deform", choices=["pyramids_hull", "pyramids", "tps", "nricp"], default="pyramids_hull",
                   help="how the template is reshaped: pyramids_hull (default: the paper's pyramids, then nothing left "
                        "outside the visual hull), pyramids (exactly the paper), or tps / nricp for comparison")
    r.add_argument("--no-outward", action="store_true",
                   help="with --deform pyramids_hull: the hull constraint inwards only (the default before 0.3), without the "
                        "outward pull where the visual hull is tight")
    r.add_argument("--seam", choices=["pull", "snap"], default=None,
                   help="how the face's border meets the body: pull (default, but for --deform pyramids: the body "
                        "around the seam moved onto the clicked border CPs) or snap (the paper: those CPs moved "
                        "onto the body)")
    r.add_argument("--silhouette", action=argparse.BooleanOptionalAction, default=None,
                   help="fit the face's profile (nose, lips, chin) to the photographs' silhouettes against the "
                        "backdrop after the transform (default: on); photographs it cannot key are skipped "
                        "with a warning")
    r.add_argument("--stereo", action=argparse.BooleanOptionalAction, default=None,
                   help="refine the face between the CPs by multi-view photo-consistency (the skin's texture "
                        "matched across the photographs along the surface normals) after the silhouette fit "
                        "(default: on with the default deformer); photographs without skin texture are skipped")
    r.add_argument("--reread", action=argparse.BooleanOptionalAction, default=None,
                   help="re-read the depth of each CP clicked in one photograph from a first pass of the silhouette "
                        "fit and stereo with it free, then run the surgery from there (default: on with the photo "
                        "stages)")
    r.add_argument("--hole-weight", choices=["equilateral", "liepa"], default="equilateral", help="hole triangulation weight (default: %(default)s)")
    r.add_argument("--refine-holes", action="store_true", help="refine and fair the hole patches (Liepa 2003)")
    r.add_argument("--auto", action="store_true",
                   help="detect the CPs in the photographs first (your clicks win); exit 2 naming the photograph "
                        "when detection fails")
    r.add_argument("--min-confidence", type=float, default=0.0, metavar="C",
                   help="with --auto: use only detections of confidence >= C (0..1, default %(default)s)")
    r.add_argument("--full-checks", action="store_true",
                   help="check the whole result and the whole input (default: the changed region against the "
                        "input's carried facts; same verdict, faster on big bodies)")
    r.add_argument("-q", "--quiet", action="store_true")
    r.add_argument("-v", "--verbose", action="store_true", help="print every stage's time")
    r.add_argument("--texture", action="store_true",
                   help="also texture the result from the photographs (as facelift texture OUTDIR)")
    _texture_options(r)
    r.set_defaults(func=cmd_run)

    dt = sub.add_parser("detect", help="detect the CPs in the photographs of a case",
                        description="Propose every CP of the template in every photograph of CASE, with a "
                                    "confidence (MediaPipe face mesh, offline, and a calibrated map per template); "
                                    "views that disagree after triangulation are dropped and reported.")
    dt.add_argument("case", help="case.json (or a folder holding one)")
    dt.add_argument("--write", action="store_true",
                    help="merge the detections into the case's points_2d (atomic; the previous file is kept as "
                         "CASE.bak); your clicks are kept")
    dt.add_argument("--overwrite", action="store_true", help="with --write: detections replace your clicks")
    dt.add_argument("--json", action="store_true", help='print {"points_2d": ..., "confidence": ..., "flagged": ...}')
    dt.add_argument("--min-confidence", type=float, default=0.0, metavar="C",
                    help="propose only CPs of confidence >= C (0..1, default %(default)s)")
    dt.add_argument("--max-reprojection", type=float, default=10.0, metavar="PX",
                    help="drop a view of a CP whose reprojection error exceeds PX pixels (default %(default)s)")
    dt.add_argument("--no-reproject", action="store_true",
                    help="only the model's own proposals: no CP triangulated from the other photographs is "
                         "reprojected where the model gives none or a less confident one")
    dt.set_defaults(func=cmd_detect)

    an = sub.add_parser("annotate", help="check and correct the CPs of a case in the browser",
                        description="Serve a local page (127.0.0.1, a random port, a token in the URL) showing every "
                                    "photograph of CASE with its CPs (detections pre-placed, coloured by confidence): "
                                    "drag, place, delete, zoom, pan; reprojection errors after every change; Save "
                                    "writes points_2d atomically and keeps CASE.bak.")
    an.add_argument("case", nargs="?", help="case.json (or a folder holding one)")
    an.add_argument("--template", metavar="MESH",
                    help="instead: place the CPs of --base on your own head mesh MESH (click vertices in 3D) and "
                         "write a template pack into -o PACK")
    an.add_argument("-o", "--output", metavar="PACK", help="with --template: the template pack folder to write")
    an.add_argument("--base", default="makehuman", help="with --template: the template whose CPs, pyramids and "
                                                        "barycenter the pack copies (default %(default)s)")
    an.add_argument("--port", type=int, default=0, help="port on 127.0.0.1 (default: a random free one)")
    an.add_argument("--no-detect", action="store_true", help="show only the case's clicks, no detections")
    an.add_argument("--no-browser", action="store_true", help="only print the URL")
    an.set_defaults(func=cmd_annotate)
    tx = sub.add_parser("texture", help="texture a run's result from its case's photographs",
                        description="Texture OUTDIR/result.ply from the case's photographs (and texture.json's): "
                                    "writes textured.obj/.mtl/.png, report.json \"texture\" (held-out PSNR/SSIM "
                                    "when the case has a held-out photograph) and fig_texture_*.png.")
    tx.add_argument("outdir", help="a facelift run output folder")
    _texture_options(tx)
    tx.add_argument("-q", "--quiet", action="store_true")
    tx.set_defaults(func=cmd_texture)

    v = sub.add_parser("validate", help="check a case without running it",
                       description="Run the checks `facelift run` makes before any work (exit 0 valid, 2 not).")
    v.add_argument("case")
    v.add_argument("-o", "--output", help="also check that OUTDIR may receive the result")
    v.set_defaults(func=cmd_validate)

    t = sub.add_parser("triangulate", help="3D CPs of a case: source (triangulated / one view + hull / predicted), "
                       "uncertainty and reprojection errors")
    t.add_argument("case")
    t.add_argument("--json", action="store_true")
    t.set_defaults(func=cmd_triangulate)

    tp = sub.add_parser("template", help="list, show or export templates")
    tsub = tp.add_subparsers(dest="template_cmd", required=True, metavar="SUBCOMMAND")
    tsub.add_parser("list", help="built-in templates")
    ts = tsub.add_parser("show", help="CPs, pyramids and barycenter of a template")
    ts.add_argument("name", help="built-in name or path to template.json")
    ts.add_argument("--json", action="store_true")
    te = tsub.add_parser("export", help="copy a template pack to DIR to start your own")
    te.add_argument("name")
    te.add_argument("dir")
    tp.set_defaults(func=cmd_template)

    s = sub.add_parser("synth", help="synthesise a capture (visual-hull body, photos, clicks, ground truth)")
    s.add_argument("outdir")
    s.add_argument("--seed", type=int, default=0)
    s.add_argument("--subject", help="subject parameter JSON (overrides the seed's random subject)")
    s.add_argument("--voxel", type=float, default=0.008, help="voxel size in metres (default %(default)s)")
    s.add_argument("--views", help="comma-separated photo azimuths in degrees (default -60,-30,30,60)")
    s.add_argument("--noise", type=float, default=1.0, help="click noise sigma in pixels (default %(default)s)")
    s.add_argument("--units", choices=["m", "dm", "cm", "mm"], default="m")
    s.add_argument("--count", type=int, default=1, help="write COUNT subjects (seeds SEED..SEED+COUNT-1)")
    s.add_argument("--hull", choices=["taubin", "raw", "blur", "laplacian", "decimated", "raw-decimated"], default="taubin",
                   help="how the visual hull is meshed: taubin (default: signed distance, Taubin-smoothed), raw "
                        "(binary voxels, marching cubes, nothing else), blur (binary voxels, light Gaussian blur), "
                        "laplacian (raw, then Laplacian smoothing), decimated (taubin, then quadric decimation), raw-decimated "
                        "(raw, then one plain quadric decimation as a user's tool does: folds and non-manifold edges kept)")
    s.add_argument("--mc-method", choices=["lewiner", "lorensen"], default="lewiner",
                   help="scikit-image marching-cubes method (default %(default)s)")
    s.add_argument("--bumps", type=float, default=0.0, metavar="MM",
                   help="add smooth random bumps up to MM millimetres to the head before the capture "
                        "(the ground truth has them; default 0: none)")
    s.add_argument("--lids", choices=["makehuman", "hooded"], default="makehuman",
                   help="the upper lids: MakeHuman's (default), or hooded: the fold between the lid and the brow "
                        "hangs forward and down over the lid (no MakeHuman morph; docs/synth.md)")
    s.add_argument("--lid-strength", type=float, default=8.0, metavar="MM",
                   help="with --lids hooded: the fold's largest drop, millimetres (default %(default)s; 0..15)")
    s.add_argument("--no-texture-photos", action="store_true",
                   help="skip the ring and held-out photographs (texture.json) that only texturing uses")
    s.add_argument("--distortion", metavar="K1,K2,P1,P2[,K3[,K4,K5,K6[,S1..S4]]]|PRESET",
                   help="photograph the face through a lens with this OpenCV distortion (also written in case.json; "
                        "clicks and ground-truth projections are distorted pixels): 4, 5, 8 or 12 coefficients in "
                        "OpenCV's order (k4..k6 the rational model's, s1..s4 thin prism), or a preset: mild, strong, "
                        "rational")
    s.add_argument("--turn", metavar="YAW,PITCH", default=None,
                   help="turn the head against the body by YAW degrees (about the vertical) and PITCH (+: chin "
                        "down) before the capture, blended over the neck (default: facing the body's way)")
    s.add_argument("--backdrop", choices=["flat", "gradient", "vignette", "shadow", "uneven"], default="flat",
                   help="the backdrop behind the person: flat (default), gradient (light falling off), vignette (the "
                        "lens darkening the corners), shadow (the person's soft shadow on it), uneven (all three)")
    s.add_argument("--min-views", type=int, default=None, metavar="N",
                   help="refuse when a CP is clicked in fewer than N photographs (default: write the case whenever "
                        "facelift can place its CPs, which needs 4 CPs seen in two photographs, spread over the face)")
    s.set_defaults(func=cmd_synth)

    e = sub.add_parser("eval", help="face accuracy of a run against ground truth")
    e.add_argument("outdir", help="output folder of `facelift run`")
    e.add_argument("ground_truth", help="ground_truth/ folder of a synthetic case")
    e.add_argument("--json", action="store_true")
    e.add_argument("--no-write", action="store_true", help="do not write OUTDIR/eval.json and heat maps")
    e.set_defaults(func=cmd_eval)

    b = sub.add_parser("bench", help="accuracy benchmark against the alternatives (see benchmarks/README.md)",
                       add_help=False)
    b.add_argument("bench_args", nargs=argparse.REMAINDER, help="options of the benchmark (--help for them)")
    b.set_defaults(func=cmd_bench)

    ic = sub.add_parser("import-cameras", help="write a case from COLMAP, OpenCV, Metashape or Meshroom cameras",
                        description="Read the calibration of another tool and write a facelift case (cameras in "
                                    "OpenCV conventions, an empty points_2d per camera). See docs/cameras.md.")
    ic.add_argument("format", choices=["colmap", "opencv", "metashape", "meshroom"])
    ic.add_argument("path", help="colmap: the model folder; opencv: a .yml/.xml file or folder; metashape: the .xml; "
                                 "meshroom: cameras.sfm")
    ic.add_argument("-o", "--output", required=True, help="the case file to write (case.json; replaced atomically)")
    ic.add_argument("--body", help="the body mesh (PLY, OBJ, GLB) in --units; checked against the photos' silhouettes")
    ic.add_argument("--photos", help="folder of the photographs (matched by image file name, else camera name)")
    ic.add_argument("--scale", type=float, default=1.0,
                    help="multiply the cameras' world coordinates by S first (e.g. 0.001 for mm -> m)")
    ic.add_argument("--transform", metavar="M",
                    help="4x4 similarity (16 numbers, row major, or a file of them) taking the scaled camera world "
                         "into the body's frame")
    ic.add_argument("--units", choices=["m", "dm", "cm", "mm"], default="m", help="units of the body (and the case)")
    ic.add_argument("--template", default="makehuman", help="template of the case (default %(default)s)")
    ic.add_argument("--clicks", metavar="CASE", help="take points_2d / points_3d from this case file")
    ic.set_defaults(func=cmd_import_cameras)

    bt = sub.add_parser("batch", help="run many cases on a Dask cluster (local by default)",
                        description="Run every CASE into OUTROOT/<case folder name>/ with dask.distributed; "
                                    "OUTROOT/summary.csv and summary.md list them. Exit 0 only when every case "
                                    "succeeded. See docs/batch.md.")
    bt.add_argument("cases", nargs="+", help="case.json files (or folders holding one)")
    bt.add_argument("-o", "--output", required=True, help="OUTROOT: one result folder per case, and the summaries")
    bt.add_argument("--scheduler", metavar="ADDRESS", help="an existing Dask scheduler (tcp://host:8786); default: a "
                                                           "local cluster")
    bt.add_argument("--workers", type=int, help="local cluster size (default: one per core, one thread each)")
    bt.add_argument("--force", action="store_true", help="re-run cases already done with the same inputs")
    bt.add_argument("--report", action="store_true", help="also write report.html and the viewer for every case")
    bt.add_argument("--deform", choices=["pyramids_hull", "pyramids", "tps", "nricp"], default="pyramids_hull")
    bt.set_defaults(func=cmd_batch)
    x = sub.add_parser("export", help="write a run's animation-ready glTF (52 ARKit blend shapes, eyes, teeth, tongue)",
                       description="Write OUTDIR/result.glb from a run's result.ply, rig.npz and landmarks.json: "
                                   "morph targets named as ARKit names them, eyes, teeth and tongue as meshes of "
                                   "their own, CPs as named nodes (metres, y up).")
    x.add_argument("outdir", help="output folder of `facelift run`")
    x.add_argument("--format", choices=["glb"], default="glb", help="file format (default %(default)s)")
    x.add_argument("-o", "--output", help="file to write (default OUTDIR/result.glb)")
    x.set_defaults(func=cmd_export)

    a = sub.add_parser("animate", help="render a still of a run with blend shape weights",
                       description="Render OUTDIR's result posed with ARKit blend shape weights, e.g. "
                                   "--weights jawOpen=0.6,eyeBlinkLeft=1 (a name alone means weight 1).")
    a.add_argument("outdir", help="output folder of `facelift run`")
    a.add_argument("--weights", default="", help="NAME=WEIGHT,... (ARKit names; default: neutral)")
    a.add_argument("-o", "--output", required=True, help="PNG file to write")
    a.add_argument("--view", choices=["front", "left", "right", "both"], default="front")
    a.add_argument("--size", default="800x900", help="WIDTHxHEIGHT of each view (default %(default)s)")
    a.set_defaults(func=cmd_animate)

    w = sub.add_parser("view", help="open the interactive viewer of a run")
    w.add_argument("outdir")
    w.add_argument("--no-browser", action="store_true", help="only print the viewer's path")
    w.set_defaults(func=cmd_view)
    return p


def main(argv=None) -> int:
    """The command line; ``argv`` None: the process's own (the ``facelift`` script, ``python -m facelift``).

    Then the interpreter exits right after, and the garbage collector is frozen first
    (:func:`_before_exit`): its collections while the interpreter tears the modules down took 0.3-0.8 s of
    a ``facelift run`` (issue 12).
    """
    if argv is None:
        global _OWN_PROCESS
        _OWN_PROCESS = True
        try:
            rc = _main(sys.argv[1:])
        finally:
            _before_exit()
        if _FAST_EXIT:
            _exit_now(rc)
        return rc
    return _main(list(argv))


#: whether :func:`main` runs the process's own command line (then the process ends with the command)
_OWN_PROCESS = False
#: whether the command asked to end the process without the interpreter's teardown (:func:`_exit_when_done`)
_FAST_EXIT = False


def _exit_when_done() -> None:
    """A command whose work is all done when it returns (its files written and closed, its children reaped, no
    thread or service left that needs an orderly end: ``run``) ends the process's own command line with
    :func:`_exit_now`."""
    global _FAST_EXIT
    _FAST_EXIT = _OWN_PROCESS and _fast_exit_allowed()


def _fast_exit_allowed() -> bool:
    """Not under a profiler, tracer or coverage (their reports are written at exit), nor with
    ``FACELIFT_FAST_EXIT=0``; ``atexit`` handlers registered by other code would be skipped too."""
    import os

    if os.environ.get("FACELIFT_FAST_EXIT", "1") == "0":
        return False
    if sys.getprofile() is not None or sys.gettrace() is not None:
        return False
    return not any(m in sys.modules for m in ("coverage", "cProfile", "profile", "pytest_cov"))


def _exit_now(rc: int) -> None:
    """Flush stdout and stderr and end the process at once (``os._exit``): the interpreter's teardown (clearing
    ~1,000 modules, finalizers, the EGL context) took 0.04-0.07 s of the demo's ``facelift run`` after the GC
    freeze (issue 12, third pass).  Not for commands with services to stop at exit (``batch``'s Dask cluster,
    the servers of ``annotate`` and ``view``)."""
    import os

    for stream in (sys.stdout, sys.stderr):
        try:
            stream.flush()
        except (OSError, ValueError):  # a closed pipe: nothing more can be said
            pass
    os._exit(int(rc))


def _freeze_imports() -> None:
    """In the process's own command line, freeze the objects of the modules imported so far
    (:func:`gc.freeze`): they live as long as the process, and the run's collections skip them."""
    if _OWN_PROCESS:
        import gc

        gc.freeze()


def _before_exit() -> None:
    """Freeze the garbage collector's objects (:func:`gc.freeze`): the exit's collections skip them.

    At exit CPython collects garbage while it clears the modules: on the ~170,000 objects a ``facelift
    run`` leaves (numba's typing tables, scipy, the caches) that was 0.3-0.8 s before the process ended,
    0.06-0.15 s frozen (measured on the demo); frozen after the run's imports as well, the run's own
    collections took 0.11 s instead of 0.14-0.19.  Only for the process's own command line: the interpreter
    ends next, and frozen objects are never collected.
    """
    import gc

    gc.freeze()


def _main(argv: list) -> int:
    warnings.showwarning = _print_warning
    # `synth --views -30,30` / `--distortion -0.2,...`: argparse takes "-30,30" for an option; glue it on
    glued, i = [], 0
    while i < len(argv):
        if (argv[i] in ("--views", "--distortion") and i + 1 < len(argv) and argv[i + 1][:1] == "-"
                and argv[i + 1][1:2] in "0123456789."):
            glued.append(f"{argv[i]}={argv[i + 1]}")
            i += 2
        else:
            glued.append(argv[i])
            i += 1
    argv = glued
    parser = build_parser()
    if argv[:1] == ["bench"]:  # the benchmark parses its own options (--help included)
        args = argparse.Namespace(func=cmd_bench, bench_args=argv[1:])
    else:
        args = parser.parse_args(argv)
    old_term = _terminate_cleanly()
    try:
        return int(args.func(args) or 0)
    except FaceliftError as e:
        msg = str(e).splitlines()[0] if str(e) else type(e).__name__
        print(f"facelift: error: {msg}", file=sys.stderr)
        return e.exit_code
    except BrokenPipeError:
        return 0
    except OSError as e:  # disk full, permission denied, ...: nothing half-written is left behind
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"facelift: error: {where}{e.strerror or e} (nothing was written; the previous result is untouched)",
              file=sys.stderr)
        return EXIT_ENVIRONMENT
    except MemoryError:
        print("facelift: error: out of memory (nothing was written)", file=sys.stderr)
        return EXIT_ENVIRONMENT
    except _Terminated:
        print("facelift: terminated (nothing was written; the previous result is untouched)", file=sys.stderr)
        return 143
    except KeyboardInterrupt:
        print("facelift: interrupted (nothing was written; the previous result is untouched)", file=sys.stderr)
        return 130
    except Exception as e:  # a bug: one line, its own exit code, never 1
        import os

        if os.environ.get("FACELIFT_TRACEBACK"):
            import traceback

            traceback.print_exc()
        first = (str(e).splitlines() or [""])[0][:200]
        print(f"facelift: internal error: {type(e).__name__}: {first}; {BUG_HINT}", file=sys.stderr)
        return EXIT_INTERNAL
    finally:
        _restore_term(old_term)


class _Terminated(KeyboardInterrupt):
    """SIGTERM, raised where the process is so that staged outputs are removed on the way out."""


def _terminate_cleanly():
    """SIGTERM unwinds like Ctrl-C, so a staged output is removed instead of left behind."""
    import signal
    import threading

    if threading.current_thread() is not threading.main_thread():
        return None

    def handler(signum, frame):
        raise _Terminated

    try:
        return signal.signal(signal.SIGTERM, handler)
    except (ValueError, OSError):
        return None


def _restore_term(old) -> None:
    import signal

    if old is not None:
        try:
            signal.signal(signal.SIGTERM, old)
        except (ValueError, OSError):
            pass


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
