"""What the scenario and vehicle-file schemas share: a base model that takes numbers only as
numbers and text only of a sane length, and errors on one line.

pydantic in its lax mode takes ``true`` for 1 wherever a number is expected (``duration_s:
true`` would be a one-second mission, ``turn: true`` a left turn); :class:`CheckedModel`
refuses a boolean in every field whose type is a number (int, float, a literal of numbers, a
tuple of them), and a string longer than ``MAX_TEXT_CHARS`` in every field that takes text (a
name, a file name, a template's name), before pydantic converts anything. Fields typed
``bool`` take booleans as before.
"""

from __future__ import annotations

import types
from typing import Annotated, Any, Literal, Union, get_args, get_origin

from pydantic import BaseModel, ValidationError, model_validator

MAX_TEXT_CHARS = 4096          # any text of a configuration file (PATH_MAX) [characters]
MAX_PROBLEMS = 10              # problems named in one error line
MAX_KEY_CHARS = 60             # of a key in an error line [characters]
MAX_MESSAGE_CHARS = 200        # of one problem's reason [characters]

_UNIONS = (Union, types.UnionType)


def _is_number_type(tp: Any) -> bool:
    """Whether ``tp`` takes numbers and no booleans (int, float, a literal of numbers, an
    optional one)."""
    origin, args = get_origin(tp), get_args(tp)
    if origin is Annotated:
        return _is_number_type(args[0])
    if origin in _UNIONS:
        return bool not in args and any(_is_number_type(a) for a in args)
    if origin is Literal:
        return all(isinstance(a, (int, float)) and not isinstance(a, bool) for a in args)
    return tp in (int, float)


class Refused:
    """A value :class:`CheckedModel` will not let pydantic convert: it stands in the input in
    the value's place, so the field's own validation fails there (with the key's location) and
    ``format_validation_error`` gives ``reason``."""

    __slots__ = ("reason",)

    def __init__(self, reason: str):
        self.reason = reason

    def __repr__(self) -> str:
        return f"Refused({self.reason!r})"


def _refuse(tp: Any, value: Any, max_chars: int = MAX_TEXT_CHARS) -> Any:
    """``value`` for a field of type ``tp``, with a :class:`Refused` in place of what pydantic
    would let pass and should not: a boolean where a number is expected, text beyond
    ``max_chars`` (looked for in the items of tuples and the keys and values of mappings the
    type declares). Models in the type check their own fields."""
    origin, args = get_origin(tp), get_args(tp)
    if origin is Annotated:
        return _refuse(args[0], value, max_chars)
    if isinstance(value, bool):
        return Refused("expected a number, got a boolean") if _is_number_type(tp) else value
    if isinstance(value, str):
        if len(value) > max_chars and (tp is str or (origin in _UNIONS and str in args)):
            return Refused(f"text of {len(value)} characters (at most {max_chars})")
        return value
    if origin in _UNIONS:
        for member in args:
            checked = _refuse(member, value, max_chars)
            if checked is not value:
                return checked
        return value
    if origin is tuple and isinstance(value, (list, tuple)):
        items = [args[0]] * len(value) if len(args) == 2 and args[1] is Ellipsis else args
        checked = [_refuse(t, v) for t, v in zip(items, value)] + list(value[len(items):])
        return checked if any(c is not v for c, v in zip(checked, value)) else value
    if origin is dict and isinstance(value, dict) and len(args) == 2:
        if any(_refuse(args[0], k) is not k for k in value):
            return Refused(f"a key of more than {MAX_TEXT_CHARS} characters")
        checked = {k: _refuse(args[1], v) for k, v in value.items()}
        return checked if any(checked[k] is not v for k, v in value.items()) else value
    return value


class CheckedModel(BaseModel):
    """A schema section: no boolean for a number, no text beyond MAX_TEXT_CHARS (module
    docstring); the rest is each field's own type and bounds."""

    @model_validator(mode="before")
    @classmethod
    def _numbers_are_numbers(cls, data: Any) -> Any:
        if not isinstance(data, dict):
            return data
        out = data
        for name, field in cls.model_fields.items():
            if name in data:
                limit = min([MAX_TEXT_CHARS] + [m.max_length for m in field.metadata
                                                if getattr(m, "max_length", None) is not None])
                checked = _refuse(field.annotation, data[name], limit)
                if checked is not data[name]:
                    out = dict(out) if out is data else out
                    out[name] = checked
        return out


def format_validation_error(err: ValidationError, prefix: str = "",
                            hidden: frozenset[str] = frozenset(),
                            mappings: frozenset[str] = frozenset()) -> str:
    """All problems on one line: ``key.path: reason; ...``. Location parts in ``hidden``
    (union tags, synthetic levels) are left out so keys read as written in the file, except
    right after a field named in ``mappings`` (there the part is a key the file chose, such as
    a path template named ``helix``). At most MAX_PROBLEMS problems, each key part cut to
    MAX_KEY_CHARS (a file may hold thousands of wrong keys, or one of a megabyte)."""
    lines = []
    problems = err.errors()
    for item in problems[:MAX_PROBLEMS]:
        loc = [str(part) if len(str(part)) <= MAX_KEY_CHARS else str(part)[:MAX_KEY_CHARS] + "..."
               for part in item["loc"]]
        key = ".".join(part for n, part in enumerate(loc)
                       if part not in hidden or (n > 0 and loc[n - 1] in mappings))
        if prefix:
            key = f"{prefix}.{key}" if key else prefix
        msg = item["msg"].removeprefix("Value error, ")
        if len(msg) > MAX_MESSAGE_CHARS:       # pydantic quotes the input (a tag of a megabyte)
            msg = msg[:MAX_MESSAGE_CHARS] + "..."
        if isinstance(item.get("input"), Refused):
            msg = item["input"].reason
        elif item["type"] == "extra_forbidden":
            msg = "unknown key"
        elif item["type"] in ("union_tag_invalid", "union_tag_not_found"):
            ctx = item.get("ctx") or {}     # a discriminated union: name the tag and the choices
            tag = str(ctx.get("discriminator", "type")).strip("'")
            key = f"{key}.{tag}" if key else tag
            expected = str(ctx.get("expected_tags", "")).replace("'", "")
            given = str(ctx.get("tag"))
            given = given if len(given) <= MAX_KEY_CHARS else given[:MAX_KEY_CHARS] + "..."
            msg = (f"{given!r} is not one of {expected}" if item["type"] == "union_tag_invalid"
                   else "missing" + (f" (one of {expected})" if expected else ""))
        lines.append(f"{key}: {msg}" if key else msg)
    if len(problems) > MAX_PROBLEMS:
        lines.append(f"and {len(problems) - MAX_PROBLEMS} more")
    return "; ".join(lines)
