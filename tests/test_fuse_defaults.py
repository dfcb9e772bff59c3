"""The fused looseness band's defaults under a caller's deform_options, key by key (review of h-neck7)."""
from __future__ import annotations

import numpy as np
import pytest

from facelift.surgery import pipeline as pl


@pytest.fixture
def options(monkeypatch):
    """``_with_looseness``'s options for given deform_options, the photographs' readings stubbed."""
    monkeypatch.setattr(pl, "_hull_looseness", lambda case, cp, read: (np.zeros((3, 3)), np.full(3, 0.004), ["a"]))
    placed = type("P", (), {"up": np.array([0.0, 1.0, 0.0])})()

    def get(given):
        o, rep = pl._with_looseness(None, np.zeros((3, 3)), placed, given, None)
        return o
    return get


def test_no_options_give_the_fused_default(options):
    o = options(None)
    for k, v in pl.LOOSENESS_FUSE_OPTIONS.items():
        assert o[k] == v
    assert o["looseness_below"][1] == pl.LOOSENESS_RAMP


def test_one_key_changes_that_key_only(options):
    o = options({"looseness_fuse": 0.3})
    assert o["looseness_fuse"] == 0.3
    for k in ("looseness_concave", "looseness_two_sided_max", "looseness_two_sided_drop"):
        assert o[k] == pl.LOOSENESS_FUSE_OPTIONS[k]


@pytest.mark.parametrize("given", [{"looseness_fuse": 0.0}, {"looseness_two_sided": 1.0}])
def test_off_or_the_alternative_take_none_of_them(options, given):
    o = options(given)
    assert not any(k in o for k in pl.LOOSENESS_FUSE_OPTIONS if k not in given)


def test_both_alternatives_are_refused_before_any_work(options, monkeypatch):
    def read(*a):
        raise AssertionError("the photographs were read")
    monkeypatch.setattr(pl, "_hull_looseness", read)
    with pytest.raises(ValueError, match="alternatives"):
        options({"looseness_fuse": 0.5, "looseness_two_sided": 1.0})
