"""facelift.evaluation.bench without running a benchmark: methods, their options, and the tables on a tiny doc."""

from __future__ import annotations

from types import SimpleNamespace

import pytest

from facelift.errors import SurgeryError
from facelift.evaluation import bench
from facelift.evaluation.bench import METHODS, CaseSpec, accuracy_tables, invalid_reasons, run_method, summarize


def _fake_run(calls, *, fail_on=None):
    def run(case, **kw):
        calls.append(kw)
        if kw.get("deform") == fail_on:
            raise SurgeryError("no template triangle lies inside the pyramids")
        return SimpleNamespace(ok=True, report={"checks": {"valid": True, "closed": True}, "timings_s": {"total": 0.5}},
                               mesh=SimpleNamespace(n_faces=10))
    return run


def test_every_method_reaches_run_with_its_options(monkeypatch):
    """run_method calls run(case, deform=..., deform_options=...): no module attribute is rebound."""
    from facelift.surgery import deform, pipeline

    calls = []
    monkeypatch.setattr(pipeline, "run", _fake_run(calls))
    before = {n: getattr(deform, n) for n in deform.__all__}
    case = SimpleNamespace(cameras={})
    spec = CaseSpec(seed=1, voxel=0.012)
    for m in METHODS:
        if m.deform is None:
            continue
        res, row = run_method(case, m, spec=spec, evaluate=False)
        assert row["valid"] and row["error"] is None and row["time_s"] >= 0
        want = {"deform": m.deform, "deform_options": m.hull_kwargs(spec), **({"seam": m.seam} if m.seam else {}),
                **dict(m.extra)}
        assert calls[-1] == want
        assert {n: getattr(deform, n) for n in deform.__all__} == before
    by_key = {m.key: m.hull_kwargs(spec) for m in METHODS}
    assert by_key["pyramids_hull_q"] == {"offset": pytest.approx(0.003)}  # a quarter of the 12 mm voxel
    assert by_key["pyramids_hull0"] == {"offset": 0.0}
    assert by_key["pyramids_band"] == {"clamp": False, "band": 0.1, "offset": 0.0}
    assert by_key["pyramids_hull"] == by_key["pyramids"] == by_key["tps"] == {}
    assert dict(next(m for m in METHODS if m.key == "pyramids_hull_nosil").extra) == {"silhouette": False}
    seams = {m.key: m.seam for m in METHODS}
    assert seams["pyramids_pull"] == "pull" and seams["pyramids_hull_snap"] == "snap" and seams["pyramids"] is None


def test_a_failing_method_is_a_row_not_a_crash(monkeypatch):
    from facelift.surgery import pipeline

    monkeypatch.setattr(pipeline, "run", _fake_run([], fail_on="tps"))
    res, row = run_method(SimpleNamespace(cameras={}), next(m for m in METHODS if m.key == "tps"), evaluate=False)
    assert res is None and not row["valid"]
    assert row["error"] == "SurgeryError: no template triangle lies inside the pyramids"


def _row(mean, p95, inp, *, valid=True, time_s=1.0, error=None, checks=None):
    face = None if mean is None else {"mean_mm": mean, "median_mm": mean, "p95_mm": p95, "max_mm": 2 * p95}
    return {"valid": valid, "error": error, "time_s": time_s, "checks": checks or {"valid": valid},
            "face": face, "input": {"mean_mm": inp, "median_mm": inp, "p95_mm": 3 * inp, "max_mm": 9 * inp}}


@pytest.fixture
def doc():
    """Two subjects, the input and two methods; subject 2's tps result is invalid, subject 3's synthesis failed."""
    methods = [m for m in METHODS if m.key in ("input", "pyramids", "tps")]
    not_closed = {"valid": False, "closed": False, "edge_manifold": True, "self_intersections": 4,
                  "self_intersections_new": 1, "euler_characteristic": 1, "expected_euler_characteristic": 2,
                  "components": 1}
    subjects = [
        {"seed": 1, "key": "k1", "subject": {"label": "f 28 y"},
         "rows": {"input": _row(4.0, 10.0, 4.0, time_s=None), "pyramids": _row(2.0, 5.0, 4.0, time_s=1.0),
                  "tps": _row(3.0, 6.0, 4.0, time_s=2.0)}},
        {"seed": 2, "key": "k2", "subject": {"label": "m 71 y"},
         "rows": {"input": _row(3.0, 8.0, 3.0, time_s=None), "pyramids": _row(1.0, 4.0, 3.0, time_s=3.0),
                  "tps": _row(None, None, 3.0, valid=False, time_s=0.5, error="SurgeryError: boom",
                              checks=not_closed)}},
        {"seed": 3, "key": "k3", "synth_error": "subject: the chin is outside the photographs", "rows": {}},
    ]
    d = {"settings": {"seeds": [1, 2, 3], "voxel_m": 0.012, "views_deg": None, "noise_px": 1.0},
         "methods": [{"key": m.key, "label": m.label, "deform": m.deform} for m in methods],
         "subjects": subjects, "workarounds": []}
    d["summary"] = summarize(subjects, methods)
    return d


def test_summary_known_values(doc):
    s = doc["summary"]
    assert s["pyramids"]["median_mean_mm"] == 1.5 and s["pyramids"]["worst_mean_mm"] == 2.0
    assert s["pyramids"]["median_ratio"] == pytest.approx((0.5 + 1 / 3) / 2)
    assert s["pyramids"]["at_most_half"] == 2 and s["pyramids"]["valid"] == 2
    assert s["pyramids"]["median_time_s"] == 2.0 and s["pyramids"]["max_time_s"] == 3.0
    assert (s["tps"]["n"], s["tps"]["results"], s["tps"]["valid"]) == (2, 1, 1)
    assert s["tps"]["errors"] == ["SurgeryError: boom"] and s["tps"]["median_mean_mm"] == 3.0
    assert s["input"]["median_time_s"] is None


def test_tables_show_every_case(doc):
    md = accuracy_tables(doc)
    assert "seeds 1..3 (2 subjects), 12 mm voxels" in md
    assert "| `pyramids`: facelift as in the paper (pyramids) | 1.50 | 4.50 | 2.00 | 0.42 | 0.50 | 2/2 | 2/2 | 2.00 | 3.00 |" in md
    assert "| 1 | f 28 y | 4.00 / 10.0 | 2.00 / 5.0 | 3.00 / 6.0 |" in md
    assert "| 2 | m 71 y | 3.00 / 8.0 | 1.00 / 4.0 | x |" in md  # the failed run
    assert "| 2 | 3.00 valid | 0.50 failed: SurgeryError: boom |" in md
    assert "seed 3: synthesis failed: subject: the chin is outside the photographs" in md
    assert "Workarounds" not in md


def test_invalid_reasons_name_each_failed_check(doc):
    row = doc["subjects"][1]["rows"]["tps"]
    why = invalid_reasons(row)
    assert why == ("not closed, 1 self-intersecting face pairs made by the surgery, "
                   "Euler characteristic 1 (body: 2), 1 components")
    assert invalid_reasons({"checks": {}}) == "see the json"


def test_bench_rejects_unknown_methods(tmp_path):
    from facelift.errors import InputError

    with pytest.raises(InputError, match="unknown method"):
        bench.accuracy_benchmark(seeds=[1], methods=("pyramids", "magic"), work=tmp_path)
