"""Typed, frozen records validated from plain data (what a TOML or YAML file parses to).

A record class lists its fields as annotations, as a dataclass does; :func:`Field` adds a
default, a description and bounds. Validation is strict: a string is never read as a
number, a bool is neither a number nor an integer, an integer is read as a float, and a
float must be finite. Every problem of an input is collected as an error dict (``loc``,
``type``, ``msg``, ``input``) in the vocabulary pydantic uses, so the config's messages
read as they always have; :class:`ValidationError` carries them all.

This replaces pydantic for the config: building its 17 models and importing pydantic cost
about 0.16 s of every command's start-up; the config module with these classes loads in
about 6 ms.

Examples
--------
>>> from typing import Annotated
>>> class Grid(Record):
...     start: float
...     num: Annotated[int, Field(ge=1)] = 10
>>> Grid.model_validate({"start": 1}).start
1.0
>>> try:
...     Grid.model_validate({"start": "1", "num": 0})
... except ValidationError as exc:
...     [e["msg"] for e in exc.errors()]
['Input should be a valid number', 'Input should be greater than or equal to 1']
"""

from __future__ import annotations

import copy
import functools
import inspect
import math
import operator
import re
import sys
import types
import typing
from collections.abc import Callable
from typing import Annotated, Any, Literal, Self

__all__ = [
    "Field",
    "FieldInfo",
    "Record",
    "ValidationError",
    "field_validator",
    "model_validator",
]

_REQUIRED: Any = type("Required", (), {"__repr__": lambda self: "<required>"})()
_BAD: Any = type("Bad", (), {"__repr__": lambda self: "<invalid>"})()
_CONSTRAINTS = (
    "gt", "ge", "lt", "le", "min_length", "max_length", "multiple_of", "pattern", "discriminator",
)  # fmt: skip


class ValidationError(ValueError):
    """Every problem of one input, as error dicts with ``loc``, ``type``, ``msg``, ``input``."""

    def __init__(self, title: str, errors: list[dict[str, Any]]) -> None:
        self.title, self._errors = title, errors
        lines = [f"  - {'.'.join(map(str, e['loc'])) or '(top level)'}: {e['msg']}" for e in errors]
        super().__init__(f"{len(errors)} validation error(s) for {title}\n" + "\n".join(lines))

    def errors(self) -> list[dict[str, Any]]:
        """The errors, in the order the fields are declared (unknown keys after them)."""
        return list(self._errors)

    def __reduce__(self) -> tuple[type, tuple[str, list[dict[str, Any]]]]:
        return type(self), (self.title, self._errors)


class FieldInfo:
    """A field's default, description and bounds; ``annotation`` is its type, Annotated
    metadata removed."""

    def __init__(
        self, default: Any = _REQUIRED, default_factory: Callable[[], Any] | None = None,
        description: str | None = None, **constraints: Any,
    ) -> None:  # fmt: skip
        unknown = set(constraints) - set(_CONSTRAINTS)
        if unknown:
            raise TypeError(f"Field: unknown constraint(s) {sorted(unknown)}")
        self.default = default
        self.default_factory = default_factory
        self.description = description
        self.constraints = constraints
        self.annotation: Any = None
        self.records: tuple[type[Record], ...] = ()  # the record types the field may hold
        self.check: Callable[[Any, tuple, list], Any] | None = None

    def is_required(self) -> bool:
        return self.default is _REQUIRED and self.default_factory is None

    def get_default(self) -> Any:
        """A fresh default: a record or list default is copied, never shared between records."""
        if self.default_factory is not None:
            return self.default_factory()
        if self.default is None or isinstance(self.default, bool | int | float | str):
            return self.default
        return copy.deepcopy(self.default)

    def __repr__(self) -> str:
        return f"FieldInfo(annotation={self.annotation!r}, description={self.description!r})"


def Field(
    default: Any = _REQUIRED, *, default_factory: Callable[[], Any] | None = None,
    description: str | None = None, **constraints: Any,
) -> Any:  # fmt: skip
    """A field's default (or ``default_factory``), ``description`` and bounds: ``gt``, ``ge``,
    ``lt``, ``le`` (numbers), ``multiple_of`` (integers: a float's remainder is exact),
    ``min_length``, ``max_length`` (lists, dicts, strings), ``pattern`` (strings),
    ``discriminator`` (a union of records told apart by the named key). A union's members are
    tried in order, the first that accepts a value keeping it."""
    return FieldInfo(default, default_factory, description, **constraints)


def field_validator(*names: str, mode: Literal["before", "after"] = "after") -> Callable:
    """Mark ``fn(value, data)`` as a check of the named fields, run ``"before"`` the type's
    check (on the raw input) or ``"after"`` it. ``data`` holds the fields validated so far;
    the check returns the value to keep or raises ValueError."""

    def mark(fn: Callable) -> Callable:
        fn.__shimmy_validates__ = (names, mode)  # type: ignore[attr-defined]
        return fn

    return mark


def model_validator(fn: Callable) -> Callable:
    """Mark ``fn(record)`` as a check of the whole record, run once every field is valid;
    it raises ValueError for a bad combination."""
    fn.__shimmy_validates__ = ((), "record")  # type: ignore[attr-defined]
    return fn


class Record:
    """A frozen record whose fields are validated from a mapping (see the module's doc).

    Its annotations are evaluated when the class is made, in its module's namespace: they
    name module-level types defined before it (no forward references).
    """

    __slots__ = ("__dict__", "_given")  # the fields live in __dict__, which fields only hold
    model_fields: typing.ClassVar[dict[str, FieldInfo]] = {}
    _checks_before: typing.ClassVar[dict[str, list[Callable]]] = {}
    _checks_after: typing.ClassVar[dict[str, list[Callable]]] = {}
    _record_checks: typing.ClassVar[list[Callable]] = []

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        # the Record bases' fields, the most basic first; the class's own after (or in place)
        fields: dict[str, FieldInfo] = {}
        for base in reversed(cls.__mro__[1:]):
            if issubclass(base, Record) and base is not Record:
                fields.update((name, copy.copy(f)) for name, f in base.model_fields.items())
        namespace = vars(sys.modules[cls.__module__])  # annotations name module-level types
        for name, text in inspect.get_annotations(cls).items():
            annotation = eval(text, namespace) if isinstance(text, str) else text
            if (
                name.startswith("_")
                or annotation is typing.ClassVar
                or (typing.get_origin(annotation) is typing.ClassVar)
            ):
                continue
            fields[name] = _field(cls, name, annotation)
        checks = _checks(cls)
        before: dict[str, list[Callable]] = {}
        after: dict[str, list[Callable]] = {}
        record_checks = []
        for fn, names, mode in checks:
            if mode == "record":
                record_checks.append(fn)
            for name in names:
                if name not in fields:
                    raise TypeError(f"{cls.__name__}: a check of {name!r}, which is no field")
                (before if mode == "before" else after).setdefault(name, []).append(fn)
        for field in fields.values():
            field.check = _checker(field.annotation, field.constraints)
            field.records = _records_in(field.annotation)
        cls.model_fields = fields
        cls._checks_before, cls._checks_after = before, after
        cls._record_checks = record_checks

    def __init__(self, **data: Any) -> None:
        errors: list[dict[str, Any]] = []
        record = type(self)._validate(data, (), errors)
        if errors:
            raise ValidationError(type(self).__name__, errors)
        self._fill(record.__dict__, record._given)

    def _fill(self, values: dict[str, Any], given: frozenset[str]) -> None:
        object.__setattr__(self, "__dict__", values)
        object.__setattr__(self, "_given", given)

    @classmethod
    def model_validate(cls, data: Any) -> Self:
        """The record ``data`` describes; raises :class:`ValidationError` with every problem."""
        errors: list[dict[str, Any]] = []
        record = cls._validate(data, (), errors)
        if errors:
            raise ValidationError(cls.__name__, errors)
        return record

    @classmethod
    def _validate(cls, data: Any, loc: tuple, errors: list) -> Any:
        if isinstance(data, cls):
            return data
        if not isinstance(data, dict):
            errors.append(_error("model_type", loc, f"Input should be a valid dictionary or "
                                 f"instance of {cls.__name__}", data))  # fmt: skip
            return _BAD
        count = len(errors)
        values, given = cls._fields_of(data, loc, errors)
        if len(errors) > count:
            return _BAD
        record = object.__new__(cls)
        record._fill(values, given)
        cls._run_record_checks(record, data, loc, errors)
        return _BAD if len(errors) > count else record

    @classmethod
    def _fields_of(cls, data: dict, loc: tuple, errors: list) -> tuple[dict, frozenset]:
        values: dict[str, Any] = {}
        for name, field in cls.model_fields.items():
            if name not in data:
                if field.is_required():
                    errors.append(_error("missing", (*loc, name), "Field required", data))
                else:
                    values[name] = field.get_default()
                continue
            where = (*loc, name)
            value = _checked(cls._checks_before.get(name, ()), data[name], values, where, errors)
            if value is not _BAD:
                value = field.check(value, where, errors)
            if value is not _BAD:
                value = _checked(cls._checks_after.get(name, ()), value, values, where, errors,
                                 shown=data[name])  # fmt: skip
            if value is not _BAD:
                values[name] = value
        for key in data:
            if not isinstance(key, str):
                errors.append(_error("invalid_key", (*loc, key), "Keys should be strings", key))
            elif key not in cls.model_fields:
                errors.append(_error("extra_forbidden", (*loc, key),
                                     "Extra inputs are not permitted", data[key]))  # fmt: skip
        return values, frozenset(k for k in data if k in cls.model_fields)

    @classmethod
    def _run_record_checks(cls, record: Record, data: Any, loc: tuple, errors: list) -> None:
        for fn in cls._record_checks:
            try:
                fn(record)
            except (ValueError, AssertionError) as exc:
                errors.append(_check_error(exc, loc, data))
                return

    def __setattr__(self, name: str, value: Any) -> None:
        raise AttributeError(f"{type(self).__name__} is frozen: {name} cannot be set")

    def __delattr__(self, name: str) -> None:
        raise AttributeError(f"{type(self).__name__} is frozen: {name} cannot be deleted")

    def __getstate__(self) -> dict[str, Any]:
        return {"values": self.__dict__, "given": self._given}

    def __setstate__(self, state: dict[str, Any]) -> None:
        self._fill(state["values"], state["given"])

    def __eq__(self, other: object) -> bool:
        return type(other) is type(self) and other.__dict__ == self.__dict__

    def __hash__(self) -> int:  # as a frozen pydantic model's: unhashable if a field is
        return hash((type(self), tuple(self.__dict__.items())))

    def __repr__(self) -> str:
        shown = ", ".join(f"{k}={v!r}" for k, v in self.__dict__.items())
        return f"{type(self).__name__}({shown})"

    @property
    def model_fields_set(self) -> frozenset[str]:
        """The fields the input gave (the others hold their defaults)."""
        return self._given

    def model_copy(self, *, update: dict[str, Any] | None = None) -> Self:
        """A copy with the fields of ``update`` replaced, validated as a new input is.

        Raises
        ------
        ValidationError
            An updated value the record refuses (unlike pydantic's copy, which checks none).
        """
        return type(self).model_validate({**self.model_dump(exclude_unset=True), **(update or {})})

    def model_dump(
        self, *, mode: str = "python", exclude: set[str] | None = None,
        exclude_unset: bool = False,
    ) -> dict[str, Any]:  # fmt: skip
        """The record as plain dicts, lists and scalars (``mode`` is accepted for
        compatibility: every value is JSON-ready already). ``exclude`` drops top-level
        fields; ``exclude_unset`` keeps only the fields the input gave, at every level."""
        del mode
        skip = exclude or set()
        return {
            k: _dumped(v, exclude_unset)
            for k, v in self.__dict__.items()
            if k not in skip and (not exclude_unset or k in self._given)
        }


def _field(cls: type, name: str, annotation: Any) -> FieldInfo:
    """Field ``name`` of ``cls``: its type without Annotated metadata, its default and
    description from the class attribute or else from an Annotated ``Field``, its bounds
    from both."""
    declared = cls.__dict__.get(name, _REQUIRED)
    field = copy.copy(declared if isinstance(declared, FieldInfo) else FieldInfo(declared))
    annotation, meta = _unannotated(annotation)
    for m in meta:
        if field.is_required() and not isinstance(declared, FieldInfo):
            field.default, field.default_factory = m.default, m.default_factory
        field.description = field.description or m.description
        field.constraints = {**m.constraints, **field.constraints}
    field.annotation = annotation
    if name in cls.__dict__:
        delattr(cls, name)  # the default lives in model_fields, not on the class
    return field


def _checks(cls: type) -> list[tuple[Callable, tuple[str, ...], str]]:
    """The checks of ``cls`` and its bases by attribute name, the most derived definition
    winning (an attribute of the same name that is no check removes the base's)."""
    found: dict[str, tuple[Callable, tuple[str, ...], str]] = {}
    for klass in reversed(cls.__mro__):
        for attr, value in vars(klass).items():
            fn = value.__func__ if isinstance(value, classmethod | staticmethod) else value
            marked = getattr(value, "__shimmy_validates__", None) or getattr(
                fn, "__shimmy_validates__", None
            )
            if marked is None:
                found.pop(attr, None)
                continue
            if isinstance(value, classmethod):
                raise TypeError(
                    f"{cls.__name__}.{attr}: a check is fn(value, data) or fn(record), "
                    "a plain function or a staticmethod, not a classmethod"
                )
            found[attr] = (fn, *marked)
    return list(found.values())


def _dumped(value: Any, exclude_unset: bool) -> Any:
    if isinstance(value, Record):
        return value.model_dump(exclude_unset=exclude_unset)
    if isinstance(value, list):
        return [_dumped(v, exclude_unset) for v in value]
    if isinstance(value, dict):
        return {k: _dumped(v, exclude_unset) for k, v in value.items()}
    return value


# --------------------------------------------------------------------------- type checks


def _error(kind: str, loc: tuple, msg: str, value: Any, **ctx: Any) -> dict[str, Any]:
    error = {"type": kind, "loc": loc, "msg": msg, "input": value}
    if ctx:
        error["ctx"] = ctx
    return error


def _checked(
    checks: typing.Iterable[Callable], value: Any, data: dict, loc: tuple, errors: list,
    shown: Any = _REQUIRED,
) -> Any:  # fmt: skip
    """``value`` through the field's ``checks`` in turn, or _BAD with the first one's error
    appended (its input ``shown``, by default the value that check was given)."""
    for fn in checks:
        try:
            value = fn(value, data)
        except (ValueError, AssertionError) as exc:
            errors.append(_check_error(exc, loc, value if shown is _REQUIRED else shown))
            return _BAD
    return value


def _check_error(exc: Exception, loc: tuple, value: Any) -> dict[str, Any]:
    if isinstance(exc, AssertionError):
        return _error("assertion_error", loc, f"Assertion failed, {exc}", value)
    return _error("value_error", loc, str(exc), value)


def _unannotated(annotation: Any) -> tuple[Any, list[FieldInfo]]:
    """``Annotated[T, Field(...)]`` as T and its Fields."""
    if typing.get_origin(annotation) is Annotated:
        inner, *metadata = typing.get_args(annotation)
        return inner, [m for m in metadata if isinstance(m, FieldInfo)]
    return annotation, []


def _constraints(fields: list[FieldInfo]) -> dict[str, Any]:
    return {k: v for f in fields for k, v in f.constraints.items()}


def _members(annotation: Any) -> tuple[Any, ...] | None:
    if typing.get_origin(annotation) in (typing.Union, types.UnionType):
        return typing.get_args(annotation)
    return None


def _is_record(annotation: Any) -> bool:
    return isinstance(annotation, type) and issubclass(annotation, Record)


def _records_in(annotation: Any) -> tuple[type[Record], ...]:
    annotation, _ = _unannotated(annotation)
    members = _members(annotation) or (annotation,)
    found: list[type[Record]] = []
    for m in members:
        m, _ = _unannotated(m)
        if typing.get_origin(m) is list:
            m, _ = _unannotated(typing.get_args(m)[0])
        found.extend(x for x in (_members(m) or (m,)) if _is_record(x))
    return tuple(found)


def _tag(annotation: Any) -> str:
    """How pydantic names a union member in an error's location."""
    annotation, _ = _unannotated(annotation)
    origin = typing.get_origin(annotation)
    if origin is list:
        return f"list[{_tag(typing.get_args(annotation)[0])}]"
    if origin is dict:
        key, value = typing.get_args(annotation)
        return f"dict[{_tag(key)},{_tag(value)}]"
    if origin is Literal:
        return f"literal[{','.join(map(repr, typing.get_args(annotation)))}]"
    members = _members(annotation)
    if members is not None:
        return f"union[{','.join(_tag(m) for m in members)}]"
    return getattr(annotation, "__name__", str(annotation))


def _number(value: float) -> str:
    """A bound as pydantic prints it: the shortest digits that read back, never an exponent
    (0, 0.1, 0.00001, 1000000000000)."""
    if not isinstance(value, float):
        return str(value)
    from decimal import Decimal

    text = format(Decimal(repr(value)), "f")
    return text.rstrip("0").rstrip(".") if "." in text else text


def _plural(count: int, word: str) -> str:
    return f"{count} {word}" if count == 1 else f"{count} {word}s"


def _checker(annotation: Any, constraints: dict[str, Any]) -> Callable[[Any, tuple, list], Any]:
    """A function ``check(value, loc, errors)``: the value as validated, or _BAD with the
    problems appended to ``errors``."""
    annotation, meta = _unannotated(annotation)
    constraints = {**_constraints(meta), **constraints}
    members = _members(annotation)
    if members is not None:
        if "discriminator" in constraints:
            return _tagged_union(members, constraints["discriminator"])
        if type(None) in members:
            rest = tuple(m for m in members if m is not type(None))
            inner = _checker(
                rest[0] if len(rest) == 1 else functools.reduce(operator.or_, rest), constraints
            )
            return lambda value, loc, errors: None if value is None else inner(value, loc, errors)
        if constraints:
            raise TypeError(f"bounds {sorted(constraints)} on the union {annotation!r}: give "
                            "them to its members")  # fmt: skip
        return _union([(_tag(m), _checker(m, {})) for m in members])
    origin = typing.get_origin(annotation)
    if origin is list:
        return _list_checker(_checker(typing.get_args(annotation)[0], {}), constraints)
    if origin is dict:
        return _dict_checker(_checker(typing.get_args(annotation)[1], {}), constraints)
    if origin is Literal:
        return _literal_checker(typing.get_args(annotation))
    if _is_record(annotation):
        return annotation._validate
    scalar = {float: _float, int: _int, str: _str, bool: _bool}.get(annotation)
    if scalar is None:
        raise TypeError(f"no check for the type {annotation!r}")
    bounds = _bounds(constraints)
    if not bounds:
        return scalar

    def bounded(raw: Any, loc: tuple, errors: list) -> Any:
        value = scalar(raw, loc, errors)
        if value is _BAD:
            return value
        for test in bounds:
            problem = test(value)
            if problem is not None:
                errors.append(_error(problem[0], loc, problem[1], raw))
                return _BAD
        return value

    return bounded


def _bounds(constraints: dict[str, Any]) -> list[Callable[[Any], tuple[str, str] | None]]:
    """The tests of the bounds, in the order pydantic reports them (multiple_of first)."""
    tests: list[Callable[[Any], tuple[str, str] | None]] = []
    c = constraints
    if "multiple_of" in c:
        tests.append(lambda v, b=c["multiple_of"]: None if v % b == 0 else
                     ("multiple_of", f"Input should be a multiple of {_number(b)}"))  # fmt: skip
    if "le" in c:
        tests.append(lambda v, b=c["le"]: None if v <= b else
                     ("less_than_equal", f"Input should be less than or equal to {_number(b)}"))  # fmt: skip
    if "lt" in c:
        tests.append(lambda v, b=c["lt"]: None if v < b else
                     ("less_than", f"Input should be less than {_number(b)}"))  # fmt: skip
    if "ge" in c:
        tests.append(lambda v, b=c["ge"]: None if v >= b else
                     ("greater_than_equal", f"Input should be greater than or equal to {_number(b)}"))  # fmt: skip
    if "gt" in c:
        tests.append(lambda v, b=c["gt"]: None if v > b else
                     ("greater_than", f"Input should be greater than {_number(b)}"))  # fmt: skip
    if "min_length" in c:
        tests.append(lambda v, b=c["min_length"]: None if len(v) >= b else
                     ("string_too_short", f"String should have at least {_plural(b, 'character')}"))  # fmt: skip
    if "max_length" in c:
        tests.append(lambda v, b=c["max_length"]: None if len(v) <= b else
                     ("string_too_long", f"String should have at most {_plural(b, 'character')}"))  # fmt: skip
    if "pattern" in c:
        # an end anchor is the string's end, not before a final newline as re's $ also is
        text = c["pattern"]
        pattern = re.compile(
            text[:-1] + r"\Z" if text.endswith("$") and not text.endswith("\\$") else text
        )
        tests.append(lambda v: None if pattern.search(v) else
                     ("string_pattern_mismatch", f"String should match pattern '{c['pattern']}'"))  # fmt: skip
    return tests


def _float(value: Any, loc: tuple, errors: list) -> Any:
    # a number is what has __float__ (numpy scalars, Decimal), except bools, text and arrays
    number = None
    if not isinstance(value, bool | str | bytes | bytearray) and getattr(value, "ndim", 0) == 0:
        try:
            number = float(value)
        except (TypeError, ValueError, OverflowError):
            number = None
    if number is None:
        errors.append(_error("float_type", loc, "Input should be a valid number", value))
        return _BAD
    if not math.isfinite(number):
        errors.append(_error("finite_number", loc, "Input should be a finite number", value))
        return _BAD
    return number


def _int(value: Any, loc: tuple, errors: list) -> Any:
    if isinstance(value, bool) or not isinstance(value, int):
        errors.append(_error("int_type", loc, "Input should be a valid integer", value))
        return _BAD
    return int(value)


def _str(value: Any, loc: tuple, errors: list) -> Any:
    if not isinstance(value, str):
        errors.append(_error("string_type", loc, "Input should be a valid string", value))
        return _BAD
    return str(value)


def _bool(value: Any, loc: tuple, errors: list) -> Any:
    if not isinstance(value, bool):
        errors.append(_error("bool_type", loc, "Input should be a valid boolean", value))
        return _BAD
    return value


def _literal_checker(choices: tuple[Any, ...]) -> Callable[[Any, tuple, list], Any]:
    shown = [repr(c) for c in choices]
    expected = shown[0] if len(shown) == 1 else f"{', '.join(shown[:-1])} or {shown[-1]}"

    def check(value: Any, loc: tuple, errors: list) -> Any:
        for choice in choices:
            if type(value) is type(choice) and value == choice:
                return choice
        errors.append(_error("literal_error", loc, f"Input should be {expected}", value,
                             expected=expected))  # fmt: skip
        return _BAD

    return check


def _too_many_or_few(
    count: int, constraints: dict[str, Any], what: str, loc: tuple, value: Any, errors: list
) -> bool:
    """Whether ``count`` items break the bounds; if so the error is appended."""
    low, high = constraints.get("min_length"), constraints.get("max_length")
    if low is not None and count < low:
        kind, bound, side = "too_short", low, "least"
    elif high is not None and count > high:
        kind, bound, side = "too_long", high, "most"
    else:
        return False
    message = f"{what} should have at {side} {_plural(bound, 'item')} after validation, not {count}"
    errors.append(_error(kind, loc, message, value))
    return True


def _list_checker(item: Callable, constraints: dict[str, Any]) -> Callable:
    at_most = {k: v for k, v in constraints.items() if k == "max_length"}

    def check(value: Any, loc: tuple, errors: list) -> Any:
        if not isinstance(value, list):
            errors.append(_error("list_type", loc, "Input should be a valid list", value))
            return _BAD
        # too long is refused before the items are looked at, as pydantic does
        if _too_many_or_few(len(value), at_most, "List", loc, value, errors):
            return _BAD
        count = len(errors)
        out = [item(v, (*loc, i), errors) for i, v in enumerate(value)]
        if len(errors) > count or _too_many_or_few(len(out), constraints, "List", loc, value,
                                                   errors):  # fmt: skip
            return _BAD
        return out

    return check


def _dict_checker(item: Callable, constraints: dict[str, Any]) -> Callable:
    def check(value: Any, loc: tuple, errors: list) -> Any:
        if not isinstance(value, dict):
            errors.append(_error("dict_type", loc, "Input should be a valid dictionary", value))
            return _BAD
        count = len(errors)
        out = {}
        for k, v in value.items():
            if not isinstance(k, str):
                errors.append(_error("string_type", (*loc, k, "[key]"),
                                     "Input should be a valid string", k))  # fmt: skip
            out[k] = item(v, (*loc, k), errors)
        if len(errors) > count or _too_many_or_few(len(out), constraints, "Dictionary", loc,
                                                   value, errors):  # fmt: skip
            return _BAD
        return out

    return check


def _union(members: list[tuple[str, Callable]]) -> Callable:
    def check(value: Any, loc: tuple, errors: list) -> Any:
        tried: list[dict[str, Any]] = []
        for tag, member in members:
            attempt: list[dict[str, Any]] = []
            result = member(value, (*loc, tag), attempt)
            if not attempt:
                return result
            tried.extend(attempt)
        errors.extend(tried)
        return _BAD

    return check


#: Modules whose types' values a tagged union reads no tag from (pydantic asks any other
#: object for the tag as an attribute).
_NOT_OBJECTS = ("builtins", "datetime", "collections")


def _tagged_union(members: tuple[Any, ...], key: str) -> Callable:
    by_tag: dict[Any, type[Record]] = {}
    for m in members:
        for tag in typing.get_args(m.model_fields[key].annotation):
            by_tag[tag] = m
    expected = ", ".join(repr(t) for t in by_tag)

    def check(value: Any, loc: tuple, errors: list) -> Any:
        if isinstance(value, tuple(by_tag.values())):
            return value
        if not isinstance(value, dict) and type(value).__module__ in _NOT_OBJECTS:
            errors.append(_error("model_attributes_type", loc, "Input should be a valid "
                                 "dictionary or object to extract fields from", value))  # fmt: skip
            return _BAD
        found = key in value if isinstance(value, dict) else hasattr(value, key)
        if not found:
            errors.append(_error("union_tag_not_found", loc, "Unable to extract tag using "
                                 f"discriminator '{key}'", value, discriminator=f"'{key}'"))  # fmt: skip
            return _BAD
        tag = value[key] if isinstance(value, dict) else getattr(value, key)
        cls = by_tag.get(tag) if isinstance(tag, str) else None
        if cls is None:
            errors.append(_error("union_tag_invalid", loc, f"Input tag '{tag}' found using "
                                 f"'{key}' does not match any of the expected tags: {expected}",
                                 value, discriminator=f"'{key}'", tag=str(tag),
                                 expected_tags=expected))  # fmt: skip
            return _BAD
        return cls._validate(value, (*loc, tag), errors)

    return check
