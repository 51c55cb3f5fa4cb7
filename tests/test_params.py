"""station.params: named parameters and the ordered, immutable ParameterSet."""
from __future__ import annotations

import dataclasses
import math

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from station.params import EXCLUDED, FIXED, FREE, STATUSES, Parameter, ParameterSet


def sample() -> ParameterSet:
    return ParameterSet([
        Parameter("r", 0.5, "m", bounds=(0.0, math.inf), description="c.g. depth"),
        Parameter("e", 0.0, "m"),
        Parameter("y_M", 0.25, "m", FIXED, "measured"),
        Parameter("bias_ax", 0.0, "m/s^2", EXCLUDED, "correlated with gravity"),
        Parameter("Iz_B", 1e4, "kg m^2"),
    ])


def test_names_free_names_and_values_keep_the_order_given():
    ps = sample()
    assert ps.names() == ["r", "e", "y_M", "bias_ax", "Iz_B"]
    assert ps.free_names() == ["r", "e", "Iz_B"]
    assert ps.values() == {"r": 0.5, "e": 0.0, "y_M": 0.25, "bias_ax": 0.0, "Iz_B": 1e4}
    assert [p.name for p in ps] == ps.names() and len(ps) == 5
    assert "y_M" in ps and "x_M" not in ps
    assert ps["y_M"] == Parameter("y_M", 0.25, "m", FIXED, "measured")
    with pytest.raises(KeyError):
        ps["x_M"]


def test_with_values_returns_a_copy_and_leaves_the_original():
    ps = sample()
    before = list(ps)
    new = ps.with_values({"e": 0.02, "y_M": 0.3})
    assert new.values() == {"r": 0.5, "e": 0.02, "y_M": 0.3, "bias_ax": 0.0, "Iz_B": 1e4}
    assert list(ps) == before
    # only the value changes: unit, status, reason, bounds and description are kept
    assert new["y_M"] == dataclasses.replace(ps["y_M"], value=0.3)
    assert new["r"] is ps["r"]
    assert new.names() == ps.names()
    # names the set does not hold are ignored, as start values for another variant would be
    assert ps.with_values({"x_M": 1.0}).values() == ps.values()


def test_with_status_returns_a_copy_and_rejects_unknown_names_and_statuses():
    ps = sample()
    before = list(ps)
    fixed = ps.with_status("e", FIXED, "measured separately")
    assert fixed["e"].status == FIXED and fixed["e"].reason == "measured separately"
    assert fixed.free_names() == ["r", "Iz_B"]
    freed = fixed.with_status("e", FREE)
    assert freed["e"] == ps["e"]
    assert list(ps) == before
    with pytest.raises(KeyError):
        ps.with_status("x_M", FREE)
    with pytest.raises(ValueError, match="status must be one of"):
        ps.with_status("e", "estimated")
    assert list(ps) == before


def test_duplicate_names_are_rejected():
    with pytest.raises(ValueError, match="duplicate parameter e"):
        ParameterSet([Parameter("e", 0.0, "m"), Parameter("r", 0.5, "m"), Parameter("e", 1.0, "m")])


@pytest.mark.parametrize("status", ["Free", "estimated", "", None])
def test_invalid_status_is_rejected(status):
    with pytest.raises(ValueError, match=r"parameter e: status must be one of .* found"):
        Parameter("e", 0.0, "m", status)


def test_parameters_and_sets_cannot_be_changed_in_place():
    ps = sample()
    with pytest.raises(dataclasses.FrozenInstanceError):
        ps["r"].value = 1.0
    with pytest.raises(TypeError):
        ps["r"] = Parameter("r", 1.0, "m")
    # the dict values() hands out is the caller's: changing it does not reach the set
    vals = ps.values()
    vals["r"] = 9.0
    assert ps["r"].value == 0.5


# names from a small alphabet (so that some draws collide and are deduplicated), finite floats
_names = st.lists(st.text(alphabet="abcxyz_", min_size=1, max_size=4), min_size=1, max_size=8, unique=True)
_value = st.floats(allow_nan=False, allow_infinity=False)


@settings(derandomize=True, max_examples=200, deadline=None, database=None)
@given(data=st.data())
def test_with_values_then_values_round_trip(data):
    """values() of with_values(d) is the old values updated by d, names, order and every other field
    unchanged; with_values(values()) gives back an equal set."""
    names = data.draw(_names)
    ps = ParameterSet(Parameter(n, data.draw(_value), "m", data.draw(st.sampled_from(STATUSES)))
                      for n in names)
    update = data.draw(st.dictionaries(st.sampled_from(names), _value))
    new = ps.with_values(update)
    assert new.values() == {**ps.values(), **update}
    assert list(new.values()) == names == new.names()
    for p in ps:
        assert new[p.name] == dataclasses.replace(p, value=update.get(p.name, p.value))
    assert list(ps.with_values(ps.values())) == list(ps)
    assert new.free_names() == ps.free_names()
