"""Tests of meshmark.params: defaults per method, validation, and replace()."""

from __future__ import annotations

import pytest

from meshmark.errors import MeshmarkError
from meshmark.params import DEFAULT_MAX_RMS, DEFAULT_STRENGTH, DEFAULT_TANGENT_COST, Params


@pytest.mark.parametrize("method", ["salient", "global", "local", "joint"])
def test_defaults_follow_the_method(method):
    p = Params(method=method)
    assert p.strength == DEFAULT_STRENGTH[method]
    assert p.tangent_cost == DEFAULT_TANGENT_COST[method]
    assert p.rms_budget == (DEFAULT_MAX_RMS[method], False)   # the method's, as a target
    if method != "joint":
        assert p.tangent_cost == 1.0    # Cho's radial move: the paper's and Cho's methods unchanged
        assert p.rms_budget[0] is None  # and their strength as the only knob
    else:
        assert p.rms_budget[0] == 0.0006   # the default method's RMS budget, 0.06 % of the diagonal


def test_replace_moves_defaults_to_the_new_method_and_keeps_what_the_user_set():
    g = Params(method="local").replace(method="global")
    assert g.strength == DEFAULT_STRENGTH["global"]
    mine = Params(method="joint", strength=0.07, tangent_cost=0.3).replace(method="global")
    assert (mine.strength, mine.tangent_cost) == (0.07, 0.3)
    assert Params().replace(method="global").tangent_cost == 1.0
    assert Params(method="global").replace(method="joint").tangent_cost == DEFAULT_TANGENT_COST["joint"]
    assert Params().to_dict()["tangent_cost"] == DEFAULT_TANGENT_COST["joint"]
    # the RMS budget: the default follows the method; one the user set (or None) stays, a condition
    assert Params().replace(method="global").rms_budget == (None, False)
    assert Params(method="global").replace(method="joint").rms_budget == (0.0006, False)
    assert Params(max_rms=0.0002).replace(method="global").rms_budget == (0.0002, True)
    assert Params(max_rms=None).replace(strength=0.1).rms_budget == (None, True)
    assert Params().to_dict()["max_rms"] == "default"


def test_method_local_refuses_a_tangent_cost_it_would_not_use():
    with pytest.raises(MeshmarkError, match="move radially"):
        Params(method="local", tangent_cost=0.1)
    with pytest.raises(MeshmarkError, match="move radially"):
        Params(method="joint", tangent_cost=0.3).replace(method="local")


@pytest.mark.parametrize("bad", [0.0, -0.1, 1.5, float("nan")])
def test_a_tangent_cost_outside_0_1_is_refused(bad):
    with pytest.raises(MeshmarkError, match="tangent cost must lie in"):
        Params(tangent_cost=bad)


@pytest.mark.parametrize("bad", [dict(strength=0.6), dict(n_bits=0), dict(method="cho"),
                                 dict(max_rms=2.0), dict(max_rms="low"),
                                 dict(max_rms=float("nan")), dict(local_band=(0.3, 0.2)),
                                 dict(local_reach=0.5), dict(local_reach=(2.0, 2.0)),
                                 dict(local_reach=(2.0, 5.0)), dict(local_reach=()),
                                 dict(local_reach="two"), dict(bin_guard=0.25),
                                 dict(bin_guard=-0.01), dict(bin_guard=float("nan"))])
def test_bad_fields_are_one_line_errors(bad):
    with pytest.raises(MeshmarkError) as info:
        Params(**bad)
    assert "\n" not in str(info.value)


def test_local_reach_takes_one_value_or_several_in_the_embedders_order():
    assert Params().reaches == (1.0,)
    assert Params(local_reach=2).reaches == (2.0,)
    p = Params(local_reach=[2, 1])
    assert p.local_reach == (2, 1) and p.reaches == (2.0, 1.0)   # a list is kept as a tuple
    assert p.to_dict()["local_reach"] == [2, 1]
