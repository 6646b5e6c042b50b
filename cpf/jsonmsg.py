"""Typed JSON messages: a dataclass is the message, and its JSON Schema and its checker are made
from its fields, so the two cannot disagree.

A message class is a keyword-only dataclass with ``__slots__`` under ``@message(title,
description)`` (not frozen: a frozen dataclass costs five times as much to build, and the agent
builds one per tick); each field gives its meaning (and units) with ``doc``::

    @message("cpf.Clock", "Lockstep tick.")
    @dataclass(kw_only=True, slots=True)
    class Clock:
        k: int = doc("control tick")                                  # required
        t_s: float = doc("mission time [s]")
        delivered: dict[str, int] | None = doc("per receiver", default=None)   # optional

Field types: ``int``, ``float`` (a finite number; an integer is one too), ``bool``, ``str``
(``enum=``: one of those), ``list[int]``, ``list[float]`` (``n=``: exactly n of them),
``tuple[float, ...]`` (``n=``) or ``tuple[float, float, float]`` (an array of that length),
``dict[str, int]``, ``dict[str, float]``, ``dict`` (any object), and any of them ``| None``
with a default: an optional field, absent from the wire when None (never null). Extra keys a
message carries are allowed and ignored.

``encode(msg)``: compact JSON, keys in field order (orjson; floats in shortest round-trip form).
``problem(cls, obj)``: why a decoded JSON object is not a ``cls`` (None if it is), checked by
predicates compiled once per class: a few microseconds for telemetry, no validation library on
the hot paths. ``json_schema(cls)``: the JSON Schema the recorder writes into its files (the
subset ``cpf.wire.schema_problem`` reads). ``JsonDecoder(cls)``: bytes -> ``cls`` or None, with
every refusal counted by reason (``rejected``); it never raises.
"""

from __future__ import annotations

import dataclasses
import functools
import types
import typing
from collections import Counter
from dataclasses import dataclass, field
from typing import Any, Callable, Generic, TypeVar

import orjson

T = TypeVar("T")
_MISSING = dataclasses.MISSING


def doc(description: str, *, n: int | None = None, enum: tuple[str, ...] | None = None,
        default: Any = _MISSING) -> Any:
    """A message field: its description (meaning, units), for a list its length ``n``, for a
    string its allowed values ``enum``; ``default`` (None) makes it optional."""
    meta = {"description": description, "n": n, "enum": enum}
    if default is _MISSING:
        return field(metadata=meta)
    return field(default=default, metadata=meta)


def message(title: str, description: str) -> Callable[[type[T]], type[T]]:
    """Class decorator: the schema's title and description of a message dataclass."""

    def mark(cls: type[T]) -> type[T]:
        cls.__message__ = (title, description)
        return cls

    return mark


# ---- one rule per field type: its schema fragment and its predicate -------------------------

def _is_int(v) -> bool:
    return type(v) is int


def _is_number(v) -> bool:
    t = type(v)
    return t is int or (t is float and v - v == 0.0)      # finite: inf - inf and nan are nan


def _numbers(v) -> bool:
    """A list (or tuple) of finite numbers (the hot case: inlined, no call per element)."""
    return all([(type(x) is float and x - x == 0.0) or type(x) is int for x in v])


def _integers(v) -> bool:
    return all([type(x) is int for x in v])


def _is_str(v) -> bool:
    return type(v) is str


def _is_bool(v) -> bool:
    return type(v) is bool


def _is_object(v) -> bool:
    return type(v) is dict


_SCALARS = {int: ("integer", _is_int), float: ("number", _is_number), str: ("string", _is_str),
            bool: ("boolean", _is_bool)}


def _rule(tp, meta: dict) -> tuple[dict, Callable[[Any], bool], str]:
    """(schema fragment, predicate, what is expected) of one field type (not None-able)."""
    desc = {"description": meta["description"]} if meta.get("description") else {}
    if tp in _SCALARS:
        name, pred = _SCALARS[tp]
        enum = meta.get("enum")
        if enum:
            allowed = frozenset(enum)
            return ({"type": name, "enum": list(enum), **desc},
                    lambda v: type(v) is str and v in allowed, f"one of {list(enum)}")
        return {"type": name, **desc}, pred, "a finite number" if tp is float else name
    origin, args = typing.get_origin(tp), typing.get_args(tp)
    if tp is dict:
        return {"type": "object", **desc}, _is_object, "object"
    if origin is list and args and args[0] in (int, float):
        item_name = _SCALARS[args[0]][0]
        item = _integers if args[0] is int else _numbers
        n = meta.get("n")
        if n is None:
            return ({"type": "array", "items": {"type": item_name}, **desc},
                    lambda v: type(v) is list and item(v), f"an array of {item_name}s")
        return ({"type": "array", "items": {"type": item_name}, "minItems": n, "maxItems": n, **desc},
                lambda v: type(v) is list and len(v) == n and item(v),
                f"an array of {n} {item_name}s")
    if origin is tuple and args and all(a is float for a in args if a is not Ellipsis):
        n = meta.get("n") if args[-1] is Ellipsis else len(args)
        return ({"type": "array", "items": {"type": "number"}, "minItems": n, "maxItems": n, **desc},
                lambda v: type(v) in (list, tuple) and len(v) == n and _numbers(v),
                f"an array of {n} numbers")
    if origin is dict and args and args[0] is str and args[1] in (int, float):
        value_name = _SCALARS[args[1]][0]
        values = _integers if args[1] is int else _numbers
        return ({"type": "object", "additionalProperties": {"type": value_name}, **desc},
                lambda v: type(v) is dict and values(v.values()),
                f"an object of {value_name}s")
    raise TypeError(f"message field type {tp!r} is not one cpf.jsonmsg knows")


def _unwrap_optional(tp) -> tuple[Any, bool]:
    if isinstance(tp, types.UnionType) or typing.get_origin(tp) is typing.Union:
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(typing.get_args(tp)) == 2:
            return args[0], True
    return tp, False


@dataclass(frozen=True)
class _Spec:
    names: tuple[str, ...]              # wire order
    optional: frozenset[str]
    required: tuple[str, ...]
    checks: dict[str, Callable[[Any], bool]]
    expected: dict[str, str]            # what each field must be, for the refusal's reason
    schema: dict


@functools.cache
def _spec(cls: type) -> _Spec:
    if not hasattr(cls, "__message__"):
        raise TypeError(f"{cls.__name__} is not a message class (@cpf.jsonmsg.message)")
    hints = typing.get_type_hints(cls)
    names, optional, required, checks, expected, props = [], set(), [], {}, {}, {}
    for f in dataclasses.fields(cls):
        tp, is_optional = _unwrap_optional(hints[f.name])
        if is_optional and f.default is not None:
            raise TypeError(f"{cls.__name__}.{f.name}: an optional field defaults to None")
        fragment, checks[f.name], expected[f.name] = _rule(tp, dict(f.metadata))
        names.append(f.name)
        (optional.add(f.name) if is_optional else required.append(f.name))
        props[f.name] = fragment
    title, description = cls.__message__
    schema = {"title": title, "description": description, "type": "object",
              "properties": props, "required": required}
    return _Spec(tuple(names), frozenset(optional), tuple(required), checks, expected, schema)


# ---- the three uses ---------------------------------------------------------------------

def json_schema(cls: type) -> dict:
    """The JSON Schema of a message class (a fresh copy)."""
    return orjson.loads(orjson.dumps(_spec(cls).schema))


def problem(cls: type, obj: Any) -> str | None:
    """Why ``obj`` (a decoded JSON value) is not a ``cls`` message, or None when it is."""
    if type(obj) is not dict:
        return "message: expected object"
    spec = _spec(cls)
    for name in spec.required:
        if name not in obj:
            missing = [n for n in spec.required if n not in obj]
            return f"message: missing {', '.join(missing)}"
    checks = spec.checks
    for key, value in obj.items():
        check = checks.get(key)
        if check is not None and not check(value):
            return f"{key}: expected {spec.expected[key]}"
    return None


def from_obj(cls: type[T], obj: dict) -> T:
    """The message of a checked object (``problem(cls, obj)`` is None); extra keys are ignored."""
    spec = _spec(cls)
    return cls(**{name: obj[name] for name in spec.names if name in obj})


def to_obj(msg) -> dict:
    """The message as the JSON object it is on the wire: fields in order, optional ones that are
    None left out."""
    spec = _spec(type(msg))
    out = {}
    for name in spec.names:
        value = getattr(msg, name)
        if value is not None or name not in spec.optional:
            out[name] = value
    return out


def encode(msg) -> bytes:
    """The wire bytes of a message (compact UTF-8 JSON)."""
    return orjson.dumps(to_obj(msg))


@dataclass
class JsonDecoder(Generic[T]):
    """bytes -> a ``cls`` message, or None with the refusal counted under its reason
    (``not_json_object``, or ``unfit``: not of the class); never raises."""

    cls: type[T]
    rejected: Counter = field(default_factory=Counter)
    accepted: int = 0
    last_problem: str | None = None     # why the last refused object did not fit

    def decode(self, data: bytes) -> T | None:
        try:
            obj = orjson.loads(data)
        except (orjson.JSONDecodeError, TypeError):
            obj = None
        if type(obj) is not dict:
            self.rejected["not_json_object"] += 1
            return None
        why = problem(self.cls, obj)
        if why is not None:
            self.rejected["unfit"] += 1
            self.last_problem = why
            return None
        self.accepted += 1
        return from_obj(self.cls, obj)
