"""The config's validation (shimmy_cli.io.schema) against pydantic's strict mode, the oracle
whose rules and messages it keeps: the same values accepted, the same values returned, the
same errors (type, location, message) for everything else."""

from __future__ import annotations

import collections
import datetime
import decimal
import fractions
import math
import pickle
import re
import types
import typing
from typing import Annotated, Any, Literal

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from shimmy_cli.io import schema
from shimmy_cli.io.config import ShimmyConfig, parse_config
from tests.conftest import CONFIGS

pydantic = pytest.importorskip("pydantic")

# each field's type, written once for either library's Field
FIELDS: dict[str, Any] = {
    "number": lambda F: float,
    "integer": lambda F: int,
    "text": lambda F: str,
    "flag": lambda F: bool,
    "positive": lambda F: Annotated[float, F(gt=0)],
    "velocity": lambda F: Annotated[float, F(ge=0, le=1e12)],
    "steps": lambda F: Annotated[int, F(ge=16, le=4096, multiple_of=2)],
    "tolerance": lambda F: Annotated[float, F(gt=0, lt=0.1)],
    "wide": lambda F: Annotated[float, F(gt=1e-5, le=1e16)],  # bounds printed without exponents
    "optional": lambda F: float | None,
    "optional_positive": lambda F: Annotated[float, F(gt=0)] | None,
    "numbers": lambda F: list[float],
    "pair": lambda F: Annotated[list[float], F(min_length=2, max_length=2)],
    "entries": lambda F: list[float | str],
    "matrix": lambda F: list[list[float | str]],
    "table": lambda F: dict[str, float],
    "some": lambda F: Annotated[dict[str, float], F(min_length=1)],
    "name_or_vector": lambda F: str | list[float],
    "state": lambda F: dict[str, float] | Literal["harmonic_balance"] | None,
    "choice": lambda F: Literal["a", "b", "c"],
    "choices": lambda F: list[Literal["a", "b"]],
    "label": lambda F: Annotated[
        str, F(min_length=1, max_length=5, pattern=r"^[^\x00-\x1f\x7f]+$")
    ],
    "velocities": lambda F: Annotated[list[Annotated[float, F(ge=0)]], F(min_length=1)],
}


def _ours(annotation: Any) -> type:
    return type("Ours", (schema.Record,), {"__annotations__": {"x": annotation},
                                            "__module__": __name__})  # fmt: skip


def _theirs(annotation: Any) -> type:
    config = pydantic.ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    return pydantic.create_model("Theirs", __config__=config, x=(annotation, ...))


PAIRS = {
    key: (_ours(make(schema.Field)), _theirs(make(pydantic.Field))) for key, make in FIELDS.items()
}

scalars = st.one_of(
    st.none(), st.booleans(), st.integers(-(10**20), 10**20), st.integers(-5, 5000),
    st.floats(allow_nan=True, allow_infinity=True), st.sampled_from([0.0, -0.0, 1e12, 0.1, 2.0]),
    st.text(max_size=6), st.sampled_from(["a", "b", "c", "harmonic_balance", "", "1.5", "\x01"]),
    st.integers(-3, 3).map(np.int64), st.floats(-10, 10).map(np.float64),
    st.floats(-10, 10, width=32).map(np.float32), st.just(10**400),
)  # fmt: skip
values = st.recursive(
    scalars,
    lambda inner: st.one_of(
        st.lists(inner, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=3), st.integers(0, 3)), inner, max_size=3),
    ),
    max_leaves=8,
)


def outcome(cls: type, data: Any) -> tuple:
    """What validating ``{"x": data}`` gives: the value (with its type) or the errors."""
    try:
        x = cls.model_validate({"x": data}).x
    except (schema.ValidationError, pydantic.ValidationError) as exc:
        return ("errors", [(e["type"], tuple(e["loc"]), e["msg"]) for e in exc.errors()])
    return ("value", _typed(x))


def _typed(x: Any) -> Any:
    if isinstance(x, list):
        return [_typed(v) for v in x]
    if isinstance(x, dict):
        return {k: _typed(v) for k, v in x.items()}
    if isinstance(x, float) and math.isnan(x):
        return ("nan",)
    return (type(x).__name__, x)


@pytest.mark.parametrize("key", list(FIELDS))
@settings(max_examples=100, deadline=None)
@given(data=values)
def test_a_field_validates_as_pydantic_does(key, data):
    ours, theirs = PAIRS[key]
    assert outcome(ours, data) == outcome(theirs, data)


@pytest.mark.parametrize("key", ["number", "steps", "pair", "matrix", "state", "label", "wide"])
@pytest.mark.parametrize(
    "data",
    [True, "1", 3, 3.5, -1, 10**400, float("nan"), np.bool_(True), np.array(1.5),
     np.array([1.5]), [1, 2, 3], [[1, "x"], [None]], {"a": 1, 2: "b"}, "harmonic_balance",
     "toolong", "a\x01", "", "ab\n", "\n", bytearray(b"1.5"), 1 + 2j, 1e-6, 1e17, 1e16],
)  # fmt: skip
def test_the_edge_values_validate_as_pydantic_does(key, data):
    ours, theirs = PAIRS[key]
    assert outcome(ours, data) == outcome(theirs, data)


class Inner(schema.Record):
    kind: Literal["inner"]
    size: Annotated[float, schema.Field(gt=0)]
    label: str | None = None


class Other(schema.Record):
    kind: Literal["other"]
    count: int = 3


class Outer(schema.Record):
    first: float
    inner: Inner | None = None
    items: list[Inner] = schema.Field(default_factory=list)
    either: Annotated[Inner | Other, schema.Field(discriminator="kind")]


class PInner(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    kind: Literal["inner"]
    size: Annotated[float, pydantic.Field(gt=0)]
    label: str | None = None


class POther(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    kind: Literal["other"]
    count: int = 3


class POuter(pydantic.BaseModel):
    model_config = pydantic.ConfigDict(extra="forbid", strict=True, allow_inf_nan=False)
    first: float
    inner: PInner | None = None
    items: list[PInner] = pydantic.Field(default_factory=list)
    either: Annotated[PInner | POther, pydantic.Field(discriminator="kind")]


def record_outcome(cls: type, data: Any) -> tuple:
    try:
        return ("value", cls.model_validate(data).model_dump())
    except (schema.ValidationError, pydantic.ValidationError) as exc:
        # the oracle's classes are P<name>: the same names in the messages
        msgs = [re.sub(r"instance of P(\w+)", r"instance of \1", e["msg"]) for e in exc.errors()]
        return (
            "errors",
            [(e["type"], tuple(e["loc"]), m) for e, m in zip(exc.errors(), msgs, strict=True)],
        )


inner_like = st.fixed_dictionaries(
    {"kind": st.sampled_from(["inner", "other", "x", 3])},
    optional={"size": values, "label": values, "count": values, "bogus": values},
)
records = st.fixed_dictionaries(
    {},
    optional={"first": values, "inner": st.one_of(values, inner_like),
              "items": st.lists(st.one_of(inner_like, values), max_size=3),
              "either": st.one_of(inner_like, values), "extra": values, 7: values},
)  # fmt: skip


@settings(max_examples=400, deadline=None)
@given(data=st.one_of(records, values))
def test_nested_records_validate_as_pydantic_does(data):
    assert record_outcome(Outer, data) == record_outcome(POuter, data)


def test_a_record_is_frozen_equal_by_value_and_pickles():
    config = parse_config((CONFIGS / "nose_gear.toml").read_text())
    again = parse_config((CONFIGS / "nose_gear.toml").read_text())
    assert config == again and config is not again
    with pytest.raises(AttributeError, match="frozen"):
        config.model.inertia = 1.0  # type: ignore[misc]
    assert pickle.loads(pickle.dumps(config)) == config
    assert set(config.model.model_fields_set) == set(config.model.model_dump(exclude_unset=True))
    assert ShimmyConfig.model_validate(config.model_dump(mode="json")) == config


def test_defaults_are_fresh_copies():
    a = Outer.model_validate({"first": 1, "either": {"kind": "other"}})
    b = Outer.model_validate({"first": 2, "either": {"kind": "other"}})
    assert a.items == [] and a.items is not b.items
    # a record default holds a list: each config gets its own, and the class keeps its own
    one, two = (parse_config((CONFIGS / "nose_gear.toml").read_text()) for _ in range(2))
    default = ShimmyConfig.model_fields["critical_speed"].default
    assert one.critical_speed == two.critical_speed == default
    one.critical_speed.velocity_range.append(99.0)
    assert two.critical_speed.velocity_range == default.velocity_range == [1.0, 10000.0]


def test_records_hash_as_frozen_pydantic_models_do():
    from shimmy_cli.io.config import ExecutorSettings

    assert hash(ExecutorSettings()) == hash(ExecutorSettings.model_validate({}))
    with pytest.raises(TypeError):  # a field holds a list
        hash(parse_config((CONFIGS / "nose_gear.toml").read_text()))


def test_a_validation_error_pickles_with_its_errors():
    with pytest.raises(schema.ValidationError) as caught:
        ShimmyConfig.model_validate({"model": {"kind": "nose-gear"}})
    again = pickle.loads(pickle.dumps(caught.value))
    assert again.errors() == caught.value.errors() and str(again) == str(caught.value)


def test_checks_are_inherited_overridden_and_refused_as_classes_are():
    class Base(schema.Record):
        x: float

        @schema.field_validator("x")
        @staticmethod
        def _small(value, data):
            if value > 10:
                raise ValueError("over 10")
            return value

    class Wider(Base):
        @staticmethod  # either order of the decorators
        @schema.field_validator("x")
        def _small(value, data):
            assert value <= 100, "over 100"
            return value

    class Other(schema.Record):
        y: int = 1

    class Both(Base, Other):
        pass

    assert Wider.model_validate({"x": 50}).x == 50.0  # the override, not the base's check
    with pytest.raises(schema.ValidationError) as caught:
        Wider.model_validate({"x": 500})
    assert caught.value.errors()[0]["type"] == "assertion_error"
    assert list(Both.model_fields) == ["y", "x"] and Both.model_validate({"x": 1}).y == 1
    with pytest.raises(schema.ValidationError, match="over 10"):
        Both.model_validate({"x": 50})
    with pytest.raises(TypeError, match="classmethod"):

        class Wrong(schema.Record):
            x: int

            @schema.field_validator("x")
            @classmethod
            def _check(cls, value, data):
                return value


def test_an_annotated_field_keeps_its_default_and_description():
    class Grid(schema.Record):
        num: Annotated[int, schema.Field(3, description="values", ge=1)]
        rest: typing.ClassVar[int] = 5

    assert Grid.model_validate({}).num == 3 and list(Grid.model_fields) == ["num"]
    assert Grid.model_fields["num"].description == "values"
    assert Grid(num=2).model_copy().model_dump(exclude_unset=True) == {"num": 2}


def test_a_copy_is_validated_and_leaves_the_original_alone():
    config = parse_config((CONFIGS / "nose_gear.toml").read_text())
    trail = config.model.model_copy(update={"mechanical_trail": 4.0})
    assert trail.mechanical_trail == 4.0 and config.model.mechanical_trail == 3.0
    assert trail.model_dump() == {**config.model.model_dump(), "mechanical_trail": 4.0}
    with pytest.raises(schema.ValidationError) as caught:
        config.model.model_copy(update={"inertia": -1.0})
    assert [e["loc"] for e in caught.value.errors()] == [("inertia",)]


@pytest.mark.parametrize(
    "value",
    [1 + 2j, bytearray(b"x"), range(3), len, ..., datetime.date(2020, 1, 1), iter([1]),
     frozenset(), object(), fractions.Fraction(1, 2), np.float64(1.0), decimal.Decimal(1),
     collections.OrderedDict(kind="inner"), collections.Counter(),
     types.SimpleNamespace(kind="inner"), types.SimpleNamespace(kind="x"),
     types.SimpleNamespace()],
)  # fmt: skip
def test_a_tagged_union_reads_a_tag_from_what_pydantic_does(value):
    data = {"first": 1.0, "either": value}
    assert record_outcome(Outer, data) == record_outcome(POuter, data)


def test_bounds_on_a_union_of_two_types_are_refused_not_dropped():
    with pytest.raises(TypeError, match="give them to its members"):

        class Loose(schema.Record):
            x: Annotated[float | str, schema.Field(gt=0)]
