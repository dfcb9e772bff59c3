"""Issue 12, session 12: `facelift run`'s work done once (the same results as doing it again)."""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest


def _counting(monkeypatch):
    from facelift.surgery import pipeline

    calls = []
    real = pipeline.triangulate_case

    def counted(case, **kw):
        calls.append(case)
        return real(case, **kw)

    monkeypatch.setattr(pipeline, "triangulate_case", counted)
    return calls


def test_run_uses_check_cases_triangulation_and_gives_the_same_result(mini_case, monkeypatch):
    from facelift.api import check_case
    from facelift.surgery import pipeline

    case, tri = check_case(mini_case)
    calls = _counting(monkeypatch)
    again = pipeline.run(case)
    assert len(calls) == 1  # triangulated here
    given = pipeline.run(case, triangulation=tri)
    assert len(calls) == 1  # not again: check_case's was used
    assert np.array_equal(given.mesh.V, again.mesh.V) and np.array_equal(given.mesh.F, again.mesh.F)
    assert np.array_equal(given.cp_xyz, again.cp_xyz)
    assert given.report["triangulation"] == again.report["triangulation"]
    assert given.report["checks"]["valid"] == again.report["checks"]["valid"]


def test_run_triangulates_again_when_the_case_is_not_the_one_triangulated(mini_case, monkeypatch):
    from facelift.api import check_case
    from facelift.surgery import pipeline

    case, tri = check_case(mini_case)
    calls = _counting(monkeypatch)
    pipeline.run(mini_case, triangulation=tri)  # a path: loaded here, another case object
    assert len(calls) == 1
    # another case's triangulation (other CPs to place) is refused, not used
    T = case.template
    fewer = dataclasses.replace(tri, names=tuple(tri.names[1:]))
    with pytest.raises(ValueError, match="not this case's"):
        pipeline._triangulate(case, fewer)
    assert pipeline._triangulate(case, tri)[0] is tri
    assert len(T.cp_names) >= len(tri.names)
