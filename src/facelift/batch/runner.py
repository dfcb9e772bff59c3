"""``facelift batch``: many cases on a Dask cluster (dask.distributed), one atomic result folder each.

* Each case runs as one task (:func:`run_case`) on a worker: the same steps
  as ``facelift run`` (``api.check_case``, ``api.run``, ``api.save_result``,
  which stages the folder and swaps it in by one rename), then the face
  error when the case's folder holds ``ground_truth/``.  Its outcome is a
  record (:data:`COLUMNS`); a failure in one case is recorded and never
  stops the others.
* Output: ``OUTROOT/<name of the case's folder>/`` (``-2``, ``-3``... when two
  collide, in the order given), and ``OUTROOT/summary.csv`` +
  ``summary.md``, written atomically once every case has an outcome.
* Re-runs: each result folder holds ``batch.json``, the record and the
  *input hash* (:func:`input_hash`: the case file, every file it names, the
  options and facelift's version).  A case whose folder holds a result with
  the same hash is skipped (``done``) unless ``force``.
* Worker deaths: a task whose worker dies (killed, out of memory) is run
  again once on another worker (the local cluster's scheduler is started
  with ``distributed.scheduler.allowed-failures = 1``); a second death
  records the case as failed.  An existing scheduler keeps its own setting.
* The local cluster (default): one worker process per core, one thread
  each, the machine's memory shared out equally (``memory_limit="auto"``).

Exit code: 0 when every case succeeded (ran or was already done and
valid), 1 otherwise (the summary says which and why), 2 for bad
arguments, 3 when the scheduler cannot be reached.
"""

from __future__ import annotations

import csv
import hashlib
import io
import json
import os
import signal
import sys
import time
from dataclasses import dataclass
from pathlib import Path

from facelift.errors import EnvironmentProblem, FaceliftError, InputError

__all__ = ["run_batch", "run_case", "plan_batch", "input_hash", "output_names", "write_summary", "Job", "COLUMNS",
           "KILL_ENV"]

#: summary columns
COLUMNS = ("case", "status", "exit_code", "face_mean_mm", "face_p95_mm", "seconds", "cpu_seconds", "attempts", "worker",
           "input", "error")
#: fault injection for tests: a case name whose first attempt SIGKILLs its worker process
KILL_ENV = "FACELIFT_BATCH_KILL"
RECORD = "batch.json"
#: how long to try reaching an existing scheduler
CONNECT_TIMEOUT = "5s"
STATE = ".batch"  # OUTROOT/.batch/<name>.attempts: one line per attempt (worker pid)


@dataclass(frozen=True)
class Job:
    case: Path  # the case file
    name: str  # the output folder's name under OUTROOT
    outdir: Path
    key: str  # input hash


def case_file(p) -> Path:
    p = Path(p)
    return p / "case.json" if p.is_dir() else p


def output_names(cases) -> list[str]:
    """The output folder name of each case: its folder's name, ``-2``, ``-3``... on a collision (first come first)."""
    names, used = [], set()
    for c in cases:
        base = case_file(c).resolve().parent.name or "case"
        name, k = base, 2
        while name in used:
            name, k = f"{base}-{k}", k + 1
        used.add(name)
        names.append(name)
    return names


def _referenced_files(case: Path) -> list[Path]:
    """The files a case names (body, photos, a template given by path), read loosely: a bad case hashes too."""
    try:
        doc = json.loads(case.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return []
    if not isinstance(doc, dict):
        return []
    base = case.parent
    out = []
    if isinstance(doc.get("body"), str):
        out.append(base / doc["body"])
    tref = doc.get("template")
    if isinstance(tref, str) and ("/" in tref or tref.endswith(".json")):
        out.append(base / tref)
    for cam in (doc.get("cameras") or {}).values() if isinstance(doc.get("cameras"), dict) else ():
        if isinstance(cam, dict) and isinstance(cam.get("image"), str):
            out.append(base / cam["image"])
    return out


def input_hash(case, options: dict) -> str:
    """SHA-256 of facelift's version, the options, the case file and every file it names (missing ones by name)."""
    from facelift import __version__

    case = Path(case)
    h = hashlib.sha256()
    h.update(json.dumps({"facelift": __version__, "options": options}, sort_keys=True).encode())
    for p in [case, *_referenced_files(case)]:
        h.update(str(p.name).encode() + b"\0")
        try:
            with open(p, "rb") as f:
                for chunk in iter(lambda: f.read(1 << 20), b""):
                    h.update(chunk)
        except OSError:
            h.update(b"<missing>")
    return h.hexdigest()


def _previous(job: Job) -> dict | None:
    """The record of an earlier run of the same inputs whose result is in place, or None."""
    from facelift.io.atomic import MARKER

    rec = job.outdir / RECORD
    if not (rec.is_file() and (job.outdir / MARKER).is_file() and (job.outdir / "result.ply").is_file()):
        return None
    try:
        prev = json.loads(rec.read_text())
    except (OSError, ValueError):
        return None
    if prev.get("input") != job.key or prev.get("status") not in ("ok", "invalid"):
        return None
    return prev


def plan_batch(cases, outroot, options: dict) -> list[Job]:
    """One :class:`Job` per case (in order), with its output folder and input hash."""
    outroot = Path(outroot)
    files = [case_file(c) for c in cases]
    return [Job(f, n, outroot / n, input_hash(f, options)) for f, n in zip(files, output_names(files))]


def _note_attempt(outroot: Path, name: str) -> int:
    """Append this process's pid to the case's attempt log; return the attempt number (1 = first)."""
    d = outroot / STATE
    d.mkdir(exist_ok=True)
    with open(d / f"{name}.attempts", "a") as f:
        f.write(f"{os.getpid()}\n")
    with open(d / f"{name}.attempts") as f:
        return sum(1 for _ in f)


def _attempts(outroot: Path, name: str) -> int:
    try:
        with open(outroot / STATE / f"{name}.attempts") as f:
            return sum(1 for _ in f)
    except OSError:
        return 0


def _face_error(outdir: Path, case: Path) -> tuple[float | None, float | None]:
    gt = case.parent / "ground_truth"
    if not (gt / "mesh.ply").is_file():
        return None, None
    from facelift.evaluation.evaluate import evaluate_run

    rep = evaluate_run(outdir, gt, write=False)
    return float(rep["result"]["mean_mm"]), float(rep["result"]["p95_mm"])


def run_case(case: str, outdir: str, name: str, key: str, options: dict) -> dict:
    """Run one case into ``outdir`` (atomically); return its record.  Runs on a Dask worker.

    Never raises for a faulty case: a :class:`FaceliftError` or any other
    exception becomes ``status = "failed"`` with its one-line message and the
    exit code ``facelift run`` would have given.
    """
    from facelift.io.atomic import atomic_write_json

    case_p, out_p = Path(case), Path(outdir)
    outroot = out_p.parent
    attempt = _note_attempt(outroot, name)
    if os.environ.get(KILL_ENV) == name and attempt == 1:
        os.kill(os.getpid(), signal.SIGKILL)  # fault injection: the worker dies mid-batch
    import warnings

    t0, c0 = time.perf_counter(), time.process_time()
    rec = {"case": name, "path": str(case_p), "input": key, "attempts": attempt, "worker": f"pid {os.getpid()}",
           "face_mean_mm": None, "face_p95_mm": None, "error": ""}
    caught: list = []
    try:
        from facelift.api import check_case, failed_checks, run, save_result

        with warnings.catch_warnings(record=True) as caught:  # kept in batch.json, not printed by the workers
            warnings.simplefilter("always")
            c, tri = check_case(case_p, output=out_p)
            res = run(c, deform=options.get("deform", "pyramids_hull"), triangulation=tri)
        # (nothing forked beside it: the batch keeps every core busy with cases, and cpu_seconds stays this process's)
        save_result(res, out_p, report=bool(options.get("report")), command="batch", background=False)
        rec["status"] = "ok" if res.ok else "invalid"
        rec["exit_code"] = 0 if res.ok else 1
        if not res.ok:
            rec["error"] = "result INVALID: " + "; ".join(failed_checks(res.report.get("checks", {})))
        try:
            rec["face_mean_mm"], rec["face_p95_mm"] = _face_error(out_p, case_p)
        except FaceliftError as e:
            rec["error"] = (rec["error"] + "; " if rec["error"] else "") + f"evaluation: {e}"
    except FaceliftError as e:
        rec.update(status="failed", exit_code=e.exit_code, error=str(e).splitlines()[0] if str(e) else type(e).__name__)
    except MemoryError:
        rec.update(status="failed", exit_code=3, error="out of memory")
    except Exception as e:  # a bug: recorded, the batch goes on
        first = (str(e).splitlines() or [""])[0][:200]
        rec.update(status="failed", exit_code=4, error=f"internal error: {type(e).__name__}: {first}")
    rec["seconds"] = round(time.perf_counter() - t0, 2)
    rec["cpu_seconds"] = round(time.process_time() - c0, 2)  # this process's CPU: what the case costs, whatever the load
    rec["warnings"] = [str(w.message).splitlines()[0][:300] for w in caught]
    if rec["status"] in ("ok", "invalid"):
        atomic_write_json(out_p / RECORD, rec)
    return rec


# ---------------------------------------------------------------- summary

def _cell(v) -> str:
    if v is None:
        return ""
    if isinstance(v, float):
        return f"{v:.2f}"
    return str(v)


def write_summary(outroot, records: list[dict]) -> tuple[Path, Path]:
    """``summary.csv`` and ``summary.md`` (one row per case, :data:`COLUMNS`), each written atomically."""
    from facelift.io.atomic import atomic_write_text

    outroot = Path(outroot)
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(COLUMNS)
    for r in records:
        w.writerow([_cell(r.get(c)) for c in COLUMNS])
    csv_p = atomic_write_text(outroot / "summary.csv", buf.getvalue())
    n_ok = sum(r["status"] in ("ok", "done") for r in records)
    lines = [f"# facelift batch: {n_ok} of {len(records)} cases succeeded", "",
             "| " + " | ".join(COLUMNS[:-2]) + " | error |", "|" + "---|" * (len(COLUMNS) - 1)]
    for r in records:
        err = _cell(r.get("error")).replace("|", "\\|")
        lines.append("| " + " | ".join(_cell(r.get(c)) for c in COLUMNS[:-2]) + f" | {err} |")
    md_p = atomic_write_text(outroot / "summary.md", "\n".join(lines) + "\n")
    return csv_p, md_p


# ---------------------------------------------------------------- the cluster

def _client(scheduler: str | None, workers: int | None):
    """A Dask client: on ``scheduler``, or on a new local cluster of ``workers`` processes (one thread each)."""
    import logging

    import dask
    from distributed import Client, LocalCluster

    if scheduler:
        try:
            return Client(scheduler, timeout=CONNECT_TIMEOUT), None
        except (OSError, TimeoutError) as e:
            raise EnvironmentProblem(f"--scheduler {scheduler}: cannot reach the Dask scheduler "
                                     f"({type(e).__name__}: {str(e).splitlines()[0][:100] if str(e) else ''})") from None
    n = workers or os.cpu_count() or 1
    dask.config.set({"distributed.scheduler.allowed-failures": 1})  # a task whose worker dies runs once more
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True, memory_limit="auto",
                           dashboard_address=None, silence_logs=logging.CRITICAL)
    return Client(cluster), cluster


def _lost(job: Job, exc: BaseException, outroot: Path) -> dict:
    from distributed import KilledWorker

    if isinstance(exc, KilledWorker):
        err = "the worker running it died twice (killed, or over its memory limit)"
    else:
        err = f"lost: {type(exc).__name__}: {(str(exc).splitlines() or [''])[0][:160]}"
    return {"case": job.name, "path": str(job.case), "input": job.key, "status": "failed", "exit_code": 4,
            "error": err, "attempts": _attempts(outroot, job.name), "worker": "", "seconds": None, "cpu_seconds": None,
            "face_mean_mm": None, "face_p95_mm": None}


def _check_args(cases, outroot: Path, workers) -> None:
    if not cases:
        raise InputError("batch: no case given")
    if workers is not None and not 1 <= workers <= 512:
        raise InputError(f"batch: --workers {workers}: must be between 1 and 512")
    if outroot.exists() and not outroot.is_dir():
        raise InputError(f"batch: -o {outroot}: is a file, not a folder")
    from facelift.io.atomic import MARKER

    if (outroot / MARKER).is_file():
        raise InputError(f"batch: -o {outroot}: is the result folder of one run; give a folder for all the results")


def run_batch(cases, outroot, *, scheduler: str | None = None, workers: int | None = None, force: bool = False,
              report: bool = False, deform: str = "pyramids_hull", progress=None) -> int:
    """Run ``cases`` into ``outroot`` on Dask; write the summaries; return the exit code (0: all succeeded)."""
    from distributed import as_completed

    outroot = Path(outroot)
    _check_args(cases, outroot, workers)
    options = {"report": bool(report), "deform": deform}
    jobs = plan_batch(cases, outroot, options)
    outroot.mkdir(parents=True, exist_ok=True)
    say = progress or (lambda line: print(line, file=sys.stderr, flush=True))
    records: dict[str, dict] = {}
    todo = []
    for j in jobs:
        prev = None if force else _previous(j)
        if prev is not None:
            records[j.name] = {**prev, "status": "done" if prev["status"] == "ok" else prev["status"],
                               "seconds": prev.get("seconds")}
        else:
            todo.append(j)
            (outroot / STATE / f"{j.name}.attempts").unlink(missing_ok=True)
    say(f"batch: {len(jobs)} cases, {len(jobs) - len(todo)} already done, {len(todo)} to run")
    t0 = time.perf_counter()
    if todo:
        client, cluster = _client(scheduler, workers)
        try:
            nw = len(client.scheduler_info().get("workers", {}))
            say(f"batch: {nw} worker(s) on {'scheduler ' + scheduler if scheduler else 'a local cluster'}")
            futures = {client.submit(run_case, str(j.case), str(j.outdir), j.name, j.key, options,
                                     key=f"facelift-{j.name}-{j.key[:12]}", pure=False): j for j in todo}
            for k, fut in enumerate(as_completed(futures), 1):
                j = futures[fut]
                try:
                    rec = fut.result()
                except Exception as e:  # KilledWorker, a lost connection
                    rec = _lost(j, e, outroot)
                rec["attempts"] = max(rec.get("attempts") or 0, _attempts(outroot, j.name))
                records[j.name] = rec
                secs = f"{rec['seconds']:.1f} s" if rec.get("seconds") is not None else ""
                say(f"[{k}/{len(todo)}] {j.name}: {rec['status']} {secs}"
                    + (f" (attempt {rec['attempts']})" if rec["attempts"] > 1 else "")
                    + (f": {rec['error']}" if rec["status"] == "failed" else ""))
        finally:
            client.close()
            if cluster is not None:
                cluster.close()
    ordered = [records[j.name] for j in jobs]
    csv_p, _ = write_summary(outroot, ordered)
    bad = [r for r in ordered if r["status"] not in ("ok", "done")]
    ran = len(todo)
    dt = time.perf_counter() - t0
    rate = f"; {ran / dt * 60:.1f} cases/min" if ran and dt > 0 else ""
    print(f"batch: {len(ordered) - len(bad)} of {len(ordered)} cases succeeded{rate}; summary in {csv_p}")
    return 0 if not bad else 1
