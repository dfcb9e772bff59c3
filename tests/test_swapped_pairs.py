"""Left and right clicked the wrong way round in one photograph (trial 15: four pairs swapped in one of three
photographs gave an invalid result with a torn mouth): found and swapped back, with a warning naming the
photograph and the pairs (api._unswap_pairs, triangulate.swapped_pairs)."""

import dataclasses
import warnings
from pathlib import Path

import pytest

from facelift.api import _unswap_pairs
from facelift.io.case import load_case
from facelift.surgery.triangulate import mirror_names, swapped_pairs

DEMO = Path(__file__).resolve().parents[1] / "examples" / "demo" / "case.json"


@pytest.fixture(scope="module")
def demo():
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        return load_case(DEMO)


def _swap(case, view, pairs=None):
    p2 = {v: dict(p) for v, p in case.points_2d.items()}
    m = mirror_names(case.template.cp_names)
    for a, b in m.items():
        if a.endswith("_l") and (pairs is None or a[:-2] in pairs) and a in p2[view] and b in p2[view]:
            p2[view][a], p2[view][b] = case.points_2d[view][b], case.points_2d[view][a]
    return dataclasses.replace(case, points_2d=p2)


def test_clean_clicks_are_left_alone(demo):
    assert swapped_pairs(demo.cameras, demo.points_2d, demo.template.cp_names, demo.template.cp_positions()) == {}
    assert _unswap_pairs(demo, "case.json") is demo


@pytest.mark.parametrize("pairs", [None, ("eye_inner", "mouth_corner")])
def test_a_photographs_swapped_pairs_are_swapped_back(demo, pairs):
    view = "face_left_30"  # (a 60-degree view sees one of each inner pair only: a wrong click, not a swap)
    bad = _swap(demo, view, pairs)
    with pytest.warns(UserWarning, match=rf"points_2d\.{view}: left and right clicked the wrong way round, swapped back"):
        fixed = _unswap_pairs(bad, "case.json")
    assert fixed.points_2d == {v: dict(p) for v, p in demo.points_2d.items()}
    if pairs:
        found = swapped_pairs(bad.cameras, bad.points_2d, bad.template.cp_names, bad.template.cp_positions())
        assert {a[:-2] for a, _, _, _ in found[view]} == set(pairs)


def test_two_photographs_tell_nothing(demo):
    two = sorted(demo.points_2d)[:2]
    case = dataclasses.replace(demo, points_2d={v: demo.points_2d[v] for v in two},
                               cameras={v: demo.cameras[v] for v in two})
    bad = _swap(case, two[0])
    assert swapped_pairs(bad.cameras, bad.points_2d, bad.template.cp_names, bad.template.cp_positions()) == {}


def test_the_python_api_swaps_back_too(demo):
    """``facelift.run(load_case(p))`` does not go through ``check_case``: the pipeline swaps back itself (review of
    session 12: the API path returned ok with a CP 16.8 mm off)."""
    import numpy as np

    from facelift.surgery.pipeline import run

    bad = _swap(demo, "face_left_30")
    with pytest.warns(UserWarning, match=r"points_2d\.face_left_30: left and right clicked the wrong way round"):
        res = run(bad, check_intersections=False)
    ref = run(demo, check_intersections=False)
    assert np.abs(res.cp_xyz - ref.cp_xyz).max() < 1e-9
