"""Declarative input files: each TOML table is a typed struct with its constraints, read field by field.

`read_table(data, Struct, path, problems)` checks a parsed table against a `msgspec.Struct` type: unknown
fields, required fields, and each field's type and range (its `Annotated[..., Meta(...)]`) through
`msgspec.convert`, so that every problem of a file is collected (not only the first) and said as
`field: message [rule]`. Nested tables, arrays of tables and tagged unions of tables (`[[events]]`
with a `type`) are read the same way. A field's `Meta(extra={"x-expect": "..."})` replaces the generic
wording ("must be <expect>, got <value>"), `extra={"x-rule": "R3"}` adds the paper's rule, `"x-missing"`
words a missing field, `"x-non-empty"` makes an empty array of tables a problem (the structs are in
`nutmon.schemas.documents`; the x- keys are ignored by JSON Schema).

What a type cannot say (the paper's restrictions between fields) stays with the file formats, as named
rules: `spacecraft_file.PAPER_RULES`, `scenario.SCENARIO_RULES`.
"""

from __future__ import annotations

import math
import re
import types
import typing
from functools import cache
from pathlib import Path
from typing import Any, TypeVar

import msgspec

from nutmon.schemas.errors import InputFileError

__all__ = ["Problems", "finite", "problem", "read_input_text", "read_table", "value_or_none"]

Problems = list[str]
S = TypeVar("S", bound=msgspec.Struct)
_BAD = object()  # a value that failed (its problem is already listed)


def problem(path: str, message: str, rule: str | None = None) -> str:
    """One problem line: `field: message [rule]`."""
    return f"{path}: {message}" + (f" [{rule}]" if rule else "")


def _join(path: str, key: str) -> str:
    return f"{path}.{key}" if path else key


def _g(text: str) -> str:
    """A bound from msgspec's message (e.g. '0.0', '1') as %g."""
    try:
        return f"{float(text):g}"
    except ValueError:
        return text


def _shown(value: Any) -> str:
    return repr(int(value) if isinstance(value, float) and value.is_integer() else value)


def _literal_choices(tp: Any) -> tuple[Any, ...]:
    tp = _unannotated(tp)
    if typing.get_origin(tp) is typing.Literal:
        return typing.get_args(tp)
    if isinstance(tp, type) and issubclass(tp, str) and hasattr(tp, "__members__"):  # a StrEnum
        return tuple(m.value for m in tp.__members__.values())
    return ()


def _unannotated(tp: Any) -> Any:
    while typing.get_origin(tp) is typing.Annotated:
        tp = typing.get_args(tp)[0]
    return tp


def _required_part(tp: Any) -> Any:
    """`X` of an optional `X | None` (TOML has no null: None only stands for "absent"), else tp."""
    base = _unannotated(tp)
    if typing.get_origin(base) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(base) if a is not type(None)]
        if len(args) == 1:
            return args[0]
    return tp


def _extra(tp: Any) -> dict[str, Any]:
    """The `extra` of every Meta on an Annotated type (outermost wins)."""
    out: dict[str, Any] = {}
    while typing.get_origin(tp) is typing.Annotated:
        tp, *metas = typing.get_args(tp)
        for m in metas:
            if isinstance(m, msgspec.Meta) and m.extra:
                out = {**m.extra, **out}
    return out


def _explain(exc: msgspec.ValidationError, value: Any, tp: Any) -> str:
    """msgspec's message in the words of the file formats: 'must be positive, got -5'."""
    text = str(exc)
    base = _unannotated(tp)
    if m := re.match(r"Expected `(?:float|int)` (>=|>|<=|<) (\S+?)(?: - at .*)?$", text):
        op, bound = m.group(1), _g(m.group(2))
        if op == ">" and bound == "0":
            what = "positive"
        else:
            what = {">=": "at least", ">": "greater than", "<=": "at most", "<": "below"}[op] + f" {bound}"
        return f"must be {what}, got {_shown(value)}"
    if choices := _literal_choices(base):
        if len(choices) == 2:
            return f'must be "{choices[0]}" or "{choices[1]}", got {value!r}'
        return f"must be one of {', '.join(map(str, choices))}, got {value!r}"
    origin = typing.get_origin(base)
    if base is float or base is int:
        return f"must be a number, got {value!r}"
    if base is bool:
        return f"must be true or false, got {value!r}"
    if base is str:
        if "length >= 1" in text:
            return f"must be a non-empty string, got {value!r}"
        return f"must be a string, got {value!r}"
    if origin is tuple:
        args = typing.get_args(base)
        return f"must be a list of {len(args)} numbers, got {value!r}"
    return f"{text}, got {value!r}"


def finite(value: Any) -> bool:
    """True if every float in value (nested tuples and lists) is finite."""
    if isinstance(value, float):
        return math.isfinite(value)
    if isinstance(value, tuple | list):
        return all(finite(v) for v in value)
    return True


def _struct_of(tp: Any) -> type[msgspec.Struct] | None:
    """The struct of a table type (`X` or an optional `X | None`, TOML having no null), else None."""
    tp = _unannotated(tp)
    if typing.get_origin(tp) in (typing.Union, types.UnionType):
        args = [a for a in typing.get_args(tp) if a is not type(None)]
        if len(args) != 1:
            return None
        tp = _unannotated(args[0])
    return tp if isinstance(tp, type) and issubclass(tp, msgspec.Struct) else None


def _tagged_union(tp: Any) -> tuple[str, dict[str, type[msgspec.Struct]]] | None:
    """(tag field, {tag value: struct}) for a union of tagged structs."""
    tp = _unannotated(tp)
    if typing.get_origin(tp) not in (typing.Union, types.UnionType):
        return None
    members = [a for a in typing.get_args(tp) if _struct_of(a) is not None]
    if not members:
        return None
    configs = [a.__struct_config__ for a in members]
    if configs[0].tag_field is None:
        return None
    return configs[0].tag_field, {c.tag: a for c, a in zip(configs, members, strict=True)}


def _read_value(value: Any, tp: Any, where: str, problems: Problems, hint_keys: frozenset[str]) -> Any:
    struct = _struct_of(tp)
    if struct is not None:
        out = read_table(value, struct, where, problems, hint_keys)
        return _BAD if out is None else out
    base = _unannotated(tp)
    if typing.get_origin(base) is list and (
        _struct_of(typing.get_args(base)[0]) or _tagged_union(typing.get_args(base)[0])
    ):
        item_type = typing.get_args(base)[0]
        if not isinstance(value, list) or (not value and "x-non-empty" in _extra(tp)):
            problems.append(
                problem(where, _extra(tp).get("x-non-empty", "must be an array of tables ([[...]])"))
            )
            return _BAD
        items = [_read_value(v, item_type, f"{where}[{i}]", problems, hint_keys) for i, v in enumerate(value)]
        return _BAD if any(v is _BAD for v in items) else items
    union = _tagged_union(tp)
    if union is not None:
        tag_field, choices = union
        if not isinstance(value, dict):
            problems.append(problem(where, f"must be a table, got {type(value).__name__}"))
            return _BAD
        tag = value.get(tag_field)
        if tag not in choices:
            problems.append(
                problem(_join(where, tag_field), f"must be one of {', '.join(choices)}, got {tag!r}")
            )
            return _BAD
        body = {k: v for k, v in value.items() if k != tag_field}
        out = read_table(body, choices[tag], where, problems, hint_keys, also_allowed=(tag_field,))
        return _BAD if out is None else out
    extra = _extra(_required_part(tp))
    try:
        out = msgspec.convert(value, tp, strict=True)
    except msgspec.ValidationError as exc:
        why = _explain(exc, value, _required_part(tp))
        message = f"must be {extra['x-expect']}, got {value!r}" if "x-expect" in extra else why
        problems.append(problem(where, message, extra.get("x-rule")))
        return _BAD
    if tp is not Any and not finite(out):  # Any: a field its format checks itself
        message = f"must be {extra['x-expect']}" if "x-expect" in extra else "must be finite"
        problems.append(problem(where, f"{message}, got {value!r}", extra.get("x-rule")))
        return _BAD
    return out


@cache
def _fields(cls: type) -> tuple[msgspec.structs.FieldInfo, ...]:
    """A table struct's fields: msgspec works them out from the annotations on every call, and a
    monitor reads a description per spacecraft it meets."""
    return msgspec.structs.fields(cls)


def read_table(
    data: Any,
    cls: type[S],
    path: str,
    problems: Problems,
    hint_keys: frozenset[str] = frozenset(),
    also_allowed: tuple[str, ...] = (),
) -> S | None:
    """`data` as a `cls`, or None with every problem appended to `problems`. None data is a missing
    table. `hint_keys`: top-level keys, hinted at when found inside a table (TOML puts keys that come
    after a [table] header into that table)."""
    if data is None:
        problems.append(problem(path, "required table missing"))
        return None
    if not isinstance(data, dict):
        problems.append(problem(path or "(document)", f"must be a table, got {type(data).__name__}"))
        return None
    fields = _fields(cls)
    allowed = sorted({f.encode_name for f in fields} | set(also_allowed))
    for key in sorted(set(data) - set(allowed)):
        hint = " (top-level keys must come before the first [table])" if path and key in hint_keys else ""
        problems.append(problem(_join(path, key), f"unknown field (allowed: {', '.join(allowed)}){hint}"))
    values: dict[str, Any] = {}
    ok = True
    for f in fields:
        where = _join(path, f.encode_name)
        if f.encode_name not in data:
            if f.required:
                default = "required table missing" if _struct_of(f.type) else "required field missing"
                problems.append(problem(where, _extra(f.type).get("x-missing", default)))
                ok = False
            continue
        value = _read_value(data[f.encode_name], f.type, where, problems, hint_keys)
        if value is _BAD:
            ok = False
        else:
            values[f.name] = value
    if not ok:
        return None
    try:
        return cls(**values)
    except (TypeError, ValueError) as exc:  # a struct's own __post_init__ check
        problems.append(problem(path or "(document)", str(exc)))
        return None


def value_or_none(data: Any, path: tuple[str, ...], tp: Any) -> Any:
    """The value at `path` of a parsed document as `tp`, or None if it is absent or not a valid `tp`
    (its problem is reported by `read_table`): the input of a rule between fields."""
    for key in path:
        if not isinstance(data, dict) or key not in data:
            return None
        data = data[key]
    try:
        out = msgspec.convert(data, tp, strict=True)
    except msgspec.ValidationError:
        return None
    return out if finite(out) else None


def read_input_text(path: Path, error: type[InputFileError], not_found_hint: str = "") -> str:
    """The text of an input file, or `error` naming the file: missing (with a hint), unreadable, not UTF-8."""
    try:
        return path.read_text(encoding="utf-8")
    except FileNotFoundError:
        raise error([f"(file): {path} does not exist{not_found_hint}"], str(path)) from None
    except (OSError, UnicodeDecodeError) as exc:
        raise error([f"(file): cannot read {path}: {exc}"], str(path)) from None
