"""Texturing (issue 14): held-out photo-consistency, seams and time over synthetic subjects.

For each subject (seed), a synthetic capture (``facelift synth``: colour
photographs of a known skin texture, four face views, the twelve-camera
ring at half size, one spare frontal photograph) is run through the surgery
and textured from every photograph but the spare one; the result is
rendered from the spare camera and compared with it on the face
(PSNR, SSIM; :mod:`facelift.texture.evaluate`).  Baselines measured in the
same run on the same result: per-vertex colour from the best view, and
per-face best view without the smoothness term.

    .venv/bin/python benchmarks/bench_texture.py [--subjects 5] [--size 4096] [--work /tmp/bench_texture]
        [--out benchmarks/results]

Writes ``texture.md`` and ``texture.json`` (atomically) and the seam picture
of the first subject (``texture_seams.png``).

``--speed`` (issue 14's "100k triangles from 4-14 images in under 10 s"):
one synthetic capture whose result has 95-105k triangles (seed 1 at 7.7 mm
voxels: 99.6k with its eyeballs) is textured by the whole command,
``facelift texture OUTDIR -q``, from 4, 8 and 14 photographs (the four face
photographs, then ring photographs evenly spread), with this tree's code and
with a baseline tree's (``--base-src``, e.g. main's ``src`` exported with
``git archive``), runs interleaved, median of ``--repeats``; wall and CPU
(user + system of the child, ``getrusage``) and the steps of
``report.json``'s ``timings_s``.  The texture of both is compared (atlas
pixels, held-out PSNR).  The table goes into ``texture.md`` between the
``<!-- speed -->`` markers (the rest of the file is kept) and
``texture_speed.json``.

    .venv/bin/python benchmarks/bench_texture.py --speed --base-src /tmp/base/src [--photos 4,8,14] [--repeats 3]
"""

from __future__ import annotations

import argparse
import json
import os
import resource
import shutil
import statistics
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def one_subject(seed: int, work: Path, size: int) -> dict:
    from facelift.api import save_result, texture_output
    from facelift.capture.synth import synthesize
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case_dir = work / f"subject_{seed:03d}"
    if not (case_dir / "texture.json").is_file():
        synthesize(case_dir, seed=seed)
    out = work / f"run_{seed:03d}"
    if not (out / "template_vertex.npy").is_file():
        res = run(load_case(case_dir / "case.json"))
        save_result(res, out, report=False)
    t0 = time.perf_counter()
    block = texture_output(out, size=size, figures=(seed == 0), no_smoothness_baseline=True)
    block["wall_s"] = round(time.perf_counter() - t0, 2)
    block["seed"] = seed
    block["out"] = str(out)
    return block


def table(rows: list[dict]) -> str:
    cols = [("seed", "seed", "{}"), ("faces", "triangles", "{}"), ("photos", "photos", "{}"),
            ("holdout_psnr_db", "texture PSNR dB", "{:.2f}"), ("baseline_psnr_db", "per-vertex PSNR dB", "{:.2f}"),
            ("holdout_psnr_db_with_eyes", "texture PSNR dB, face with eyes", "{:.2f}"),
            ("no_smoothness_psnr_db", "no-smoothness PSNR dB", "{:.2f}"), ("holdout_ssim", "texture SSIM", "{:.3f}"),
            ("baseline_ssim", "per-vertex SSIM", "{:.3f}"), ("no_smoothness_ssim", "no-smoothness SSIM", "{:.3f}"),
            ("seam_edges_face", "face seam edges", "{}"), ("no_smoothness_seam_edges_face", "face seam edges, no smoothness", "{}"),
            ("unseen_faces", "unseen faces", "{}"), ("texture_s", "texturing s", "{:.1f}")]
    for r in rows:
        r["photos"] = len(r["photographs"])
        r["texture_s"] = r["timings_s"]["total"]
    lines = ["| " + " | ".join(c[1] for c in cols) + " |", "|" + "---|" * len(cols)]
    for r in rows:
        lines.append("| " + " | ".join(c[2].format(r[c[0]]) if r.get(c[0]) is not None else "-" for c in cols) + " |")
    med = {c[0]: statistics.median([r[c[0]] for r in rows if r.get(c[0]) is not None]) for c in cols[1:]
           if any(r.get(c[0]) is not None for r in rows)}
    lines.append("| **median** | " + " | ".join(c[2].format(med[c[0]]) if c[0] in med else "-" for c in cols[1:]) + " |")
    return "\n".join(lines), med


def diffs(rows: list[dict]) -> str:
    """Per-subject PSNR gains of the texture over both baselines, and their medians."""
    out = []
    for key, name in (("baseline_psnr_db", "per-vertex colour"), ("no_smoothness_psnr_db", "no smoothness")):
        d = [r["holdout_psnr_db"] - r[key] for r in rows if r.get(key) is not None]
        if d:
            out.append(f"Texture minus {name}, PSNR per subject: {', '.join(f'{x:+.2f}' for x in d)} dB "
                       f"(median {statistics.median(d):+.2f} dB).")
    return "\n".join(out) + "\n"


def regions(rows: list[dict]) -> str:
    """Median PSNR and share of the squared error per region of the held-out face (texture, per-vertex colour)."""
    lines = ["| method | " + " | ".join(f"{k} PSNR dB | {k} error share" for k in ("band", "seam", "interior")) + " |",
             "|" + "---|" * 7]
    for key, name in (("holdout_regions", "texture"), ("baseline_regions", "per-vertex colour")):
        rs = [r[key] for r in rows if r.get(key)]
        if not rs:
            continue
        cells = []
        for k in ("band", "seam", "interior"):
            cells.append(f"{statistics.median([x[k]['psnr_db'] for x in rs]):.2f}")
            cells.append(f"{statistics.median([x[k]['error_share'] for x in rs]):.2f}")
        lines.append(f"| {name} | " + " | ".join(cells) + " |")
    return "\n".join(lines) + "\n"


SPEED_BEGIN, SPEED_END = "<!-- speed -->", "<!-- /speed -->"
STEPS = ("views", "labels", "atlas", "colour", "bake", "total")


def speed_capture(work: Path, seed: int, voxel: float) -> tuple[Path, Path]:
    """The synthetic case and its surgery result (made once, then reused)."""
    from facelift.api import save_result
    from facelift.capture.synth import synthesize
    from facelift.io.case import load_case
    from facelift.surgery.pipeline import run

    case_dir, out = work / f"subject_{seed:03d}_v{voxel * 1e4:.0f}", work / f"run_{seed:03d}_v{voxel * 1e4:.0f}"
    if not (case_dir / "texture.json").is_file():
        synthesize(case_dir, seed=seed, voxel=voxel)
    if not (out / "template_vertex.npy").is_file():
        save_result(run(load_case(case_dir / "case.json")), out)
    return case_dir, out


def photo_variant(case_dir: Path, run_dir: Path, n: int, tag: str, work: Path) -> Path:
    """A copy of ``run_dir`` whose case textures from ``n`` photographs: the case's own (face) photographs and
    ``n`` minus those of ``texture.json``'s ring, evenly spread (its held-out photograph kept)."""
    case = json.loads((case_dir / "case.json").read_text())
    n_face = sum(1 for c in case["cameras"].values() if c.get("image"))
    tj = json.loads((case_dir / "texture.json").read_text())
    ring = sorted(tj["cameras"])
    k = max(0, min(len(ring), n - n_face))
    keep = [ring[int(i)] for i in np.round(np.linspace(0, len(ring) - 1, k)).astype(int)] if k else []
    cdir = work / f"case_{n}"
    if not cdir.is_dir():
        cdir.mkdir(parents=True)
        for entry in case_dir.iterdir():  # case.json copied: load_case resolves it, and reads texture.json beside it
            if entry.name == "case.json":
                shutil.copy(entry, cdir / entry.name)
            elif entry.name != "texture.json":
                (cdir / entry.name).symlink_to(entry.resolve())
        tj["cameras"] = {name: tj["cameras"][name] for name in keep}
        (cdir / "texture.json").write_text(json.dumps(tj))
    rdir = work / f"run_{n}_{tag}"
    if rdir.exists():
        shutil.rmtree(rdir)
    shutil.copytree(run_dir, rdir)
    rep = json.loads((rdir / "report.json").read_text())
    rep["case"] = str(cdir / "case.json")
    rep.pop("texture", None)
    (rdir / "report.json").write_text(json.dumps(rep))
    return rdir


def timed_texture(src: Path, outdir: Path) -> dict:
    """``facelift texture OUTDIR -q`` in a child process with ``src`` on PYTHONPATH: wall, CPU, the steps."""
    env = dict(os.environ, PYTHONPATH=str(src))
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    load = float(open("/proc/loadavg").read().split()[0])
    t0 = time.perf_counter()
    p = subprocess.run([sys.executable, "-m", "facelift", "texture", str(outdir), "-q"], env=env,
                       capture_output=True, text=True)
    wall = time.perf_counter() - t0
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    if p.returncode != 0:
        raise RuntimeError(f"facelift texture {outdir} (PYTHONPATH={src}) failed: {p.stderr[-2000:]}")
    block = json.loads((outdir / "report.json").read_text())["texture"]
    return {"wall_s": wall, "cpu_s": (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime),
            "user_s": after.ru_utime - before.ru_utime, "system_s": after.ru_stime - before.ru_stime,
            "load": load, "steps": block["timings_s"], "faces": block["faces"],
            "photographs": len(block["photographs"]), "holdout_psnr_db": block.get("holdout_psnr_db"),
            "holdout_ssim": block.get("holdout_ssim"), "baseline_psnr_db": block.get("baseline_psnr_db")}


def same_texture(a: Path, b: Path) -> dict:
    """Atlas pixels of two runs: equal, max abs difference, PSNR (inf when equal)."""
    from PIL import Image

    x = np.asarray(Image.open(a / "textured.png").convert("RGB"), np.float64)
    y = np.asarray(Image.open(b / "textured.png").convert("RGB"), np.float64)
    if x.shape != y.shape:
        return {"equal": False, "max_abs": None, "psnr_db": None}
    mse = float(((x - y) ** 2).mean())
    return {"equal": bool(mse == 0), "max_abs": float(np.abs(x - y).max()),
            "psnr_db": float("inf") if mse == 0 else round(10 * np.log10(255.0 ** 2 / mse), 2),
            "obj_equal": (a / "textured.obj").read_bytes() == (b / "textured.obj").read_bytes()}


#: the functions whose CPU time ``--where`` reports: (module, function, what it is)
WHERE = [("facelift.io.case", "load_case", "reading the case (and its template)"),
         ("facelift.io.textured", "read_photo", "reading the photographs"),
         ("facelift.texture.views", "view_quality", "views: visibility rasters and projected areas"),
         ("facelift.texture.labels", "alpha_expansion", "labels: graph cuts"),
         ("facelift.texture.atlas", "build_atlas", "atlas"),
         ("facelift.texture.colour", "blurred", "colour: blurring the photographs (second thread)"),
         ("facelift.texture.colour", "global_gains", "colour: global gains"),
         ("facelift.texture.colour", "blend_levelling", "colour: seam levelling (the blended views too)"),
         ("facelift.texture.bake", "bake", "bake"),
         ("facelift.texture.pipeline", "texture_mesh", "texture_mesh (all of the above but reading)"),
         ("facelift.texture.pipeline", "holdout", "held-out scores and per-vertex baseline"),
         ("facelift.io.textured", "write_textured_obj", "textured.obj/.mtl/.png (second thread)"),
         ("facelift.texture.figures", "textured_views", "figure: photographs beside renders"),
         ("facelift.texture.figures", "seam_picture", "figure: seams"),
         ("facelift.viz.viewer", "rebuild_viewer", "viewer.html"),
         ("facelift.viz.report", "rebuild_report", "report.html")]


def where(outdir: str) -> int:
    """``--where OUTDIR``: ``facelift texture OUTDIR`` in this process, CPU time (``getrusage``: every thread of
    the process, so a function's figure includes what other threads did meanwhile) and wall per function of
    :data:`WHERE`, and the imports; prints one JSON line."""
    import functools
    import importlib

    def cpu():
        r = resource.getrusage(resource.RUSAGE_SELF)
        return r.ru_utime + r.ru_stime

    c0, w0 = cpu(), time.perf_counter()
    import facelift.api
    import facelift.texture.pipeline
    from facelift.cli import main as cli_main  # the command's own imports, then the texture room's

    assert facelift.api and facelift.texture.pipeline

    imports = cpu() - c0
    acc: dict = {}
    wrapped = {}
    for mod, name, _ in WHERE:
        m = importlib.import_module(mod)
        f = getattr(m, name)

        def g(*args, _f=f, _k=f"{mod}.{name}", **kw):
            c, w = cpu(), time.perf_counter()
            try:
                return _f(*args, **kw)
            finally:
                x = acc.setdefault(_k, [0, 0.0, 0.0])
                x[0] += 1
                x[1] += cpu() - c
                x[2] += time.perf_counter() - w

        wrapped[f] = functools.wraps(f)(g)
        setattr(m, name, wrapped[f])
    for m in list(sys.modules.values()):  # names imported by value elsewhere (from x import f)
        if getattr(m, "__name__", "").startswith("facelift"):
            for k, v in list(vars(m).items()):
                if callable(v) and v in wrapped:
                    setattr(m, k, wrapped[v])
    rc = cli_main(["texture", outdir, "-q"])
    out = {"rc": rc, "imports_cpu_s": round(imports, 3), "total_cpu_s": round(cpu() - c0, 3),
           "total_wall_s": round(time.perf_counter() - w0, 3),
           "functions": {k: {"calls": n, "cpu_s": round(c, 3), "wall_s": round(w, 3)} for k, (n, c, w) in acc.items()}}
    print(json.dumps(out))
    return rc


def where_table(src: Path, outdir: Path) -> tuple[str, dict]:
    """:func:`where` in a child with ``src`` on PYTHONPATH, as a markdown table."""
    env = dict(os.environ, PYTHONPATH=str(src))
    p = subprocess.run([sys.executable, __file__, "--where", str(outdir)], env=env, capture_output=True, text=True)
    if p.returncode != 0:
        raise RuntimeError(f"--where {outdir} failed: {p.stderr[-2000:]}")
    d = json.loads(p.stdout.strip().splitlines()[-1])
    lines = ["| step | calls | CPU s | wall s |", "|---|---|---|---|",
             f"| imports (numpy, scipy, numba, trimesh, cv2, facelift) | 1 | {d['imports_cpu_s']:.2f} | - |"]
    for mod, name, what in WHERE:
        f = d["functions"].get(f"{mod}.{name}")
        if f:
            lines.append(f"| {what} (`{name}`) | {f['calls']} | {f['cpu_s']:.2f} | {f['wall_s']:.2f} |")
    lines.append(f"| **the whole command** | | **{d['total_cpu_s']:.2f}** | **{d['total_wall_s']:.2f}** |")
    return "\n".join(lines), d


def speed(a) -> int:
    """The ``--speed`` mode (module docstring)."""
    from facelift.io.atomic import atomic_write_json, atomic_write_text

    work, out = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    case_dir, run_dir = speed_capture(work, a.seed, a.voxel)
    codes = {"new": ROOT / "src"}
    if a.base_src:
        codes = {"base": Path(a.base_src).resolve(), **codes}
    counts = [int(x) for x in a.photos.split(",")]
    dirs = {(n, tag): photo_variant(case_dir, run_dir, n, tag, work) for n in counts for tag in codes}
    runs = {key: [] for key in dirs}
    for rep in range(a.repeats):
        for n in counts:
            for tag, src in codes.items():
                r = timed_texture(src, dirs[n, tag])
                runs[n, tag].append(r)
                print(f"rep {rep} photos {n} {tag}: wall {r['wall_s']:.2f} s, cpu {r['cpu_s']:.2f} s "
                      f"(load {r['load']:.1f}) {r['steps']}", flush=True)
    rows = []
    for n in counts:
        for tag in codes:
            rs = runs[n, tag]

            def med(k, rs=rs):
                return statistics.median(r[k] for r in rs)

            assert all(r["photographs"] == n for r in rs), f"{n} photographs asked, {rs[0]['photographs']} used"
            rows.append({"photos": n, "code": tag, "faces": rs[0]["faces"], "wall_s": med("wall_s"),
                         "cpu_s": med("cpu_s"), "user_s": med("user_s"), "system_s": med("system_s"),
                         "load": [r["load"] for r in rs],
                         "steps": {k: statistics.median(r["steps"].get(k, 0.0) for r in rs) for k in STEPS},
                         "holdout_psnr_db": rs[-1]["holdout_psnr_db"], "wall_all": [round(r["wall_s"], 2) for r in rs],
                         "cpu_all": [round(r["cpu_s"], 2) for r in rs]})
        if "base" in codes:
            rows[-1]["same_as_base"] = same_texture(dirs[n, "base"], dirs[n, "new"])
    head = ("| photos | code | triangles | wall s | CPU s (user + system) | "
            + " | ".join(f"{k} s" for k in STEPS) + " | held-out PSNR dB | atlas vs base |")
    lines = [head, "|" + "---|" * (head.count("|") - 1)]
    for r in rows:
        same = r.get("same_as_base")
        cmp = "-" if same is None else ("identical" if same["equal"] else f"max diff {same['max_abs']:.0f}, "
                                                                         f"{same['psnr_db']} dB")
        lines.append(f"| {r['photos']} | {r['code']} | {r['faces']} | {r['wall_s']:.2f} | {r['cpu_s']:.2f} "
                     f"({r['user_s']:.2f} + {r['system_s']:.2f}) | "
                     + " | ".join(f"{r['steps'][k]:.2f}" for k in STEPS)
                     + f" | {r['holdout_psnr_db']} | {cmp} |")
    top = max(counts)
    wt, wd = where_table(codes["new"], dirs[top, "new"])
    wload = float(open("/proc/loadavg").read().split()[0])
    loads = [x for r in rows for x in r["load"]]
    text = (f"{SPEED_BEGIN}\n## Speed: `facelift texture OUTDIR` at 100k triangles (issue 14)\n\n"
            f"Synthetic seed {a.seed} at {a.voxel * 1000:g} mm voxels, the whole command (`facelift texture OUTDIR "
            f"-q`: imports, reading, texturing, held-out scores, OBJ/PNG, figures, viewer and report), "
            f"median of {a.repeats} runs, base and new interleaved in the same session; CPU is the child's "
            f"user + system time (all threads); steps are report.json's `timings_s` (wall) of `texture_mesh`. "
            f"Load average {min(loads):.1f}-{max(loads):.1f} on the 2 cores while measuring "
            f"(`benchmarks/bench_texture.py --speed`).\n\n" + "\n".join(lines)
            + f"\n\nWhere the time goes, {top} photographs, this tree's code, one run in-process "
              f"(`bench_texture.py --where OUTDIR`; CPU of all threads while each function ran, so the second "
              f"thread's work shows under whatever the main thread was doing; load {wload:.1f}):\n\n"
            + wt + f"\n{SPEED_END}\n")
    md = out / "texture.md"
    old = md.read_text() if md.exists() else ""
    if SPEED_BEGIN in old and SPEED_END in old:
        new = old[:old.index(SPEED_BEGIN)] + text + old[old.index(SPEED_END) + len(SPEED_END) + 1:]
    else:
        new = old.rstrip("\n") + "\n\n" + text
    atomic_write_text(md, new)
    atomic_write_json(out / "texture_speed.json", {"rows": rows, "seed": a.seed, "voxel": a.voxel, "where": wd})
    print(text)
    return 0


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--subjects", type=int, default=5)
    ap.add_argument("--size", type=int, default=4096)
    ap.add_argument("--work", default="/tmp/bench_texture")
    ap.add_argument("--out", default=str(ROOT / "benchmarks" / "results"))
    ap.add_argument("--speed", action="store_true", help="time the whole command at 100k triangles (docstring)")
    ap.add_argument("--base-src", default=None, help="--speed: the baseline's src folder (timed in the same session)")
    ap.add_argument("--photos", default="4,8,14", help="--speed: photograph counts")
    ap.add_argument("--repeats", type=int, default=3, help="--speed: runs per code and count (median)")
    ap.add_argument("--seed", type=int, default=1, help="--speed: the capture's seed")
    ap.add_argument("--voxel", type=float, default=0.0077, help="--speed: the capture's voxel size, metres")
    ap.add_argument("--where", metavar="OUTDIR", default=None,
                    help="CPU time per function of facelift texture OUTDIR, in-process (one JSON line)")
    a = ap.parse_args(argv)
    if a.where:
        return where(a.where)
    if a.speed:
        if a.work == "/tmp/bench_texture":
            a.work = "/tmp/bench_texture_speed"
        return speed(a)
    work, out = Path(a.work), Path(a.out)
    work.mkdir(parents=True, exist_ok=True)
    rows = []
    for seed in range(a.subjects):
        r = one_subject(seed, work, a.size)
        rows.append(r)
        print(f"seed {seed}: texture {r.get('holdout_psnr_db')} dB / per-vertex {r.get('baseline_psnr_db')} dB / "
              f"no smoothness {r.get('no_smoothness_psnr_db')} dB; face seams {r.get('seam_edges_face')} vs "
              f"{r.get('no_smoothness_seam_edges_face')}; {r['timings_s']}", flush=True)
    md, med = table(rows)
    steps = {k: statistics.median([r["timings_s"][k] for r in rows]) for k in rows[0]["timings_s"]}
    from facelift.io.atomic import atomic_write_bytes, atomic_write_json, atomic_write_text

    load = open("/proc/loadavg").read().split()[0] if Path("/proc/loadavg").exists() else "?"
    text = (f"# Texturing benchmark (issue 14)\n\n{a.subjects} synthetic subjects (seeds 0..{a.subjects - 1}), atlas "
            f"{a.size}, every photograph but the held-out frontal one; PSNR / SSIM on the face of the held-out "
            f"photograph after a per-channel gain fit (the held-out camera's exposure is its own).  Baselines in "
            f"the same run on the same result: per-vertex colour from the best view; per-face best view without "
            f"the smoothness term.\n\n{md}\n\nMedian seconds per step: "
            + ", ".join(f"{k} {v:.2f}" for k, v in steps.items())
            + f" (load average {load} on 2 cores while measuring).\n\n"
            + diffs(rows)
            + "\nWhere the held-out error is (medians over the subjects; band: within 10 px of the face mask's "
              "border; seam: within 2 px of a face on a seam of the texture; interior: the rest):\n\n"
            + regions(rows))
    prev = (out / "texture.md").read_text() if (out / "texture.md").exists() else ""
    if SPEED_BEGIN in prev and SPEED_END in prev:  # the --speed table is kept
        text += "\n" + prev[prev.index(SPEED_BEGIN):prev.index(SPEED_END) + len(SPEED_END)] + "\n"
    atomic_write_text(out / "texture.md", text)
    atomic_write_json(out / "texture.json", {"rows": rows, "median": med, "median_steps_s": steps})
    seams = Path(rows[0]["out"]) / "fig_texture_seams.png"
    if seams.exists():
        atomic_write_bytes(out / "texture_seams.png", seams.read_bytes())
    views = Path(rows[0]["out"]) / "fig_texture_views.png"
    if views.exists():
        atomic_write_bytes(out / "texture_views.png", views.read_bytes())
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
