"""A case's ``up`` far from the up the CPs give the head is refused naming ``up`` (trial 16: ``"up": [0, 1, 0]`` on
a Z-up body ended in "hole boundary has 955 vertices ... more than max_boundary=800")."""

from __future__ import annotations

import numpy as np
import pytest
from conftest import write_mini_case

from facelift.errors import CaseError
from facelift.io.case import load_case
from facelift.surgery.pipeline import MAX_UP_ANGLE_DEG, check_case_up, run


def _tilted(deg):
    a = np.radians(deg)
    return np.array([0.0, np.cos(a), np.sin(a)])


@pytest.mark.parametrize("deg", [0.0, 30.0, MAX_UP_ANGLE_DEG - 1])
def test_a_bowed_or_tilted_head_is_not_refused(deg):
    check_case_up(_tilted(deg), np.array([0.0, 1.0, 0.0]))


@pytest.mark.parametrize("deg", [MAX_UP_ANGLE_DEG + 1, 90.0, 180.0])
def test_an_up_far_from_the_heads_is_refused(deg):
    with pytest.raises(CaseError, match=rf"up \[.*\] is {deg:.0f} degrees from the up the CPs give the head"):
        check_case_up(_tilted(deg), np.array([0.0, 1.0, 0.0]))


def test_a_case_with_the_wrong_up_axis_is_refused_before_the_surgery(tmp_path):
    """The mini case's template head is Y-up; ``up`` along Z is 90 degrees off."""
    def wrong(doc):
        doc["up"] = [0, 0, 1]
    with pytest.raises(CaseError, match=r"up \[0\.00, 0\.00, 1\.00\] is 9\d degrees"):
        run(load_case(write_mini_case(tmp_path / "case", mutate=wrong)))


def test_validate_refuses_it_too(tmp_path, capsys):
    """``validate`` and ``run`` share the check (before, ``validate`` said ok and ``run`` failed after closing the
    body's holes along the wrong up)."""
    from facelift.cli import main

    def wrong(doc):
        doc["up"] = [0, 0, 1]
    assert main(["validate", str(write_mini_case(tmp_path / "case", mutate=wrong))]) == 2
    assert "case.json: up [0.00, 0.00, 1.00] is" in capsys.readouterr().err
