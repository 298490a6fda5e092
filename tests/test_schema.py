"""meso_gym.schema: a mapping as a typed dataclass, every bad key named."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Literal

import pytest

from meso_gym.schema import ConfigError, field_docs, from_mapping, setting


@dataclass(frozen=True, kw_only=True)
class Inner:
    """A nested block."""

    rate: float = setting("A rate (1/s).", 1.0, gt=0.0, le=10.0)
    flag: bool = setting("A switch.", False)


def _even(value):
    if not isinstance(value, int) or value % 2:
        raise ValueError(f"must be an even integer, got {value!r}")
    return value


@dataclass(frozen=True, kw_only=True)
class Outer:
    """A top-level block."""

    count: int = setting("How many (required).", ge=1)
    seed: int | None = setting("A seed; null: none.", None, ge=0)
    kind: Literal["a", "b"] = setting("Which kind.", "a")
    even: int = setting("An even number.", 2, check=_even)
    inner: Inner = setting("The nested block.", factory=Inner)
    tags: list = setting("Free tags.", factory=list)


def test_a_mapping_becomes_the_dataclass_with_defaults_and_conversions():
    out = from_mapping(Outer, {"count": 1.0e3, "inner": {"rate": 2}, "tags": None})
    assert out == Outer(count=1000, inner=Inner(rate=2.0))
    assert isinstance(out.count, int) and isinstance(out.inner.rate, float)
    assert from_mapping(Outer, {"count": 1, "inner": None, "seed": None}).inner == Inner()


BAD = [
    ({"count": 1, "colour": 1},
     r"config key 'colour': is unknown \(unknown key\(s\) \['colour'\] in the top level; "
     r"valid keys are \['count', 'seed', 'kind', 'even', 'inner', 'tags'\]\)"),
    ({"count": 1, "inner": {"rat": 1}}, r"'inner.rat': is unknown .*\['rat'\] in inner; valid keys are \["),
    ({}, r"'count': is required \(the top level has no 'count'\)"),
    ({"count": 0}, r"'count': must be a positive integer, got 0"),
    ({"count": 2.5}, r"'count': must be a positive integer, got 2.5"),
    ({"count": True}, r"'count': must be a positive integer, got True"),
    ({"count": "1e3"}, r"'count': must be a positive integer, got '1e3' \(YAML reads 1e3 as a string: did you"
                       r" mean 1000\?"),
    ({"count": 1, "seed": -1}, r"'seed': must be a non-negative integer or null, got -1"),
    ({"count": 1, "kind": "c"}, r"'kind': must be one of \['a', 'b'\], got 'c'"),
    ({"count": 1, "even": 3}, r"'even': must be an even integer, got 3"),
    ({"count": 1, "inner": {"rate": 0}}, r"'inner.rate': must be a finite number > 0.0 and <= 10.0, got 0"),
    ({"count": 1, "inner": {"flag": "yes"}}, r"'inner.flag': must be true or false, got 'yes'"),
    ({"count": 1, "inner": [1]}, r"'inner': must be a mapping with keys \['rate', 'flag'\], got \[1\]"),
    ({"count": 1, "tags": "a"}, r"'tags': must be a list, got 'a'"),
]


@pytest.mark.parametrize("data, message", BAD)
def test_a_bad_key_is_named_with_what_it_must_be(data, message):
    with pytest.raises(ConfigError, match=message):
        from_mapping(Outer, data)


def test_the_error_keeps_the_dotted_key_and_the_problem():
    with pytest.raises(ConfigError) as info:
        from_mapping(Outer, {"count": 1, "inner": {"rate": 11}})
    assert info.value.key == "inner.rate"
    assert info.value.problem == "must be a finite number > 0.0 and <= 10.0, got 11"


def test_the_top_level_can_be_named_and_messages_relabelled():
    with pytest.raises(ConfigError, match=r"config key 'sweep.colour': .* in sweep;") as info:
        from_mapping(Outer, {"count": 1, "colour": 1}, root="sweep")
    again = ConfigError(info.value.key, info.value.problem, "sweep config key")
    assert str(again).startswith("sweep config key 'sweep.colour': is unknown")


def test_field_docs():
    assert field_docs(Inner) == {"rate": "A rate (1/s).", "flag": "A switch."}
